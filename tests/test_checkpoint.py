"""Checkpoints are data: an npz of arrays and a JSON header, never unpickled; bad files get one line."""

import io
import json
import pickle
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from crowdfv import checkpoint as ck
from crowdfv.checkpoint import (CHECKPOINT_NAME, LEGACY_CHECKPOINT_NAME, Checkpointer, StateError, flatten,
                                unflatten)
from crowdfv.congestion import lcp, linear, operator, problem
from crowdfv.output import standard_handlers
from crowdfv.scene import SceneError, load_scene
from crowdfv.simulation import Simulation

ROOT = Path(__file__).resolve().parent.parent
HALL = ROOT / "examples" / "hall.toml"
SETS = ["--set", "domain.cell=0.25", "--set", "run.t_end=24", "--set", "run.output_every=2"]


def crowdfv(*args):
    return [sys.executable, "-m", "crowdfv", *map(str, args)]


class _Marker:
    """Unpickling this creates the file ``path`` (what a planted pickle could do, harmlessly)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (Path.touch, (Path(self.path),))


def _evil_pickle(marker):
    return pickle.dumps({"format": 1, "sim": _Marker(marker)})


@pytest.fixture(scope="module")
def hall():
    return load_scene(HALL, overrides=SETS[1::2])


@pytest.fixture(scope="module")
def saved(tmp_path_factory, hall):
    """A real checkpoint of the hall a few steps in, with its handlers' states."""
    out = tmp_path_factory.mktemp("saved")
    sim = Simulation(hall)
    hs = standard_handlers(out, hall)
    for h in hs:
        h.start(sim)
    rows = [sim.row()]
    for h in hs:
        h.output(sim, rows[0])
    for _ in range(3):
        sim.step()
    Checkpointer(out / CHECKPOINT_NAME).save(sim, rows, hs, wall_seconds=1.5)
    for h in hs:
        h.finish(sim, sim.summary(1.5))
    return out / CHECKPOINT_NAME


def _resume(out, *extra, timeout=120):
    return subprocess.run(crowdfv("run", HALL, "--out", out, *SETS, *extra, "--quiet", "--resume"),
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _one_line(r, *words):
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("error: ") and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in r.stderr, r.stderr


# ----------------------------------------------------------------------
# a planted pickle runs nothing
# ----------------------------------------------------------------------
def test_the_planted_pickle_would_run_code(tmp_path):
    # the test below is only meaningful if unpickling its file does create the marker
    marker = tmp_path / "ran"
    pickle.loads(_evil_pickle(marker))
    assert marker.exists()


@pytest.mark.parametrize("name", [CHECKPOINT_NAME, LEGACY_CHECKPOINT_NAME])
def test_resume_refuses_a_planted_pickle_and_runs_none_of_it(tmp_path, name):
    out = tmp_path / "shared"
    out.mkdir()
    marker = tmp_path / "ran"
    (out / name).write_bytes(_evil_pickle(marker))
    r = _resume(out)
    _one_line(r, str(out / name))
    assert "not loaded" in r.stderr
    assert not marker.exists()
    assert not (out / "summary.json").exists()  # nothing ran


def test_an_npz_holding_a_pickled_object_array_is_refused_unopened(tmp_path, saved):
    # a valid header, and one member an object array whose pickle would create the marker
    marker = tmp_path / "ran"
    with np.load(saved, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    members["a0"] = np.array([_Marker(marker)], dtype=object)
    bad = tmp_path / CHECKPOINT_NAME
    with open(bad, "wb") as fh:
        np.savez(fh, **members)  # (numpy pickles the object array into the archive)
    with pytest.raises(SceneError, match="corrupted checkpoint") as err:
        Checkpointer.load(bad, load_scene(HALL, overrides=SETS[1::2]))
    assert str(bad) in str(err.value) and "\n" not in str(err.value)
    assert not marker.exists()


def test_a_header_naming_another_class_is_refused(tmp_path, saved, hall):
    with np.load(saved, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    header = json.loads(members["header"].tobytes())
    header["state"] = {"object": "subprocess.Popen", "fields": [["args", "touch ran"]]}
    members["header"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    bad = tmp_path / CHECKPOINT_NAME
    with open(bad, "wb") as fh:
        np.savez(fh, **members)
    with pytest.raises(SceneError, match="'subprocess.Popen' is not one a checkpoint may hold"):
        Checkpointer.load(bad, hall)


# ----------------------------------------------------------------------
# truncated, corrupted, foreign, another scene / version / format
# ----------------------------------------------------------------------
@pytest.mark.parametrize("keep", [0, 3, 100, 0.5, 0.99])
def test_a_truncated_checkpoint_gets_one_line(tmp_path, saved, hall, keep):
    data = saved.read_bytes()
    n = keep if isinstance(keep, int) else int(keep * len(data))
    bad = tmp_path / CHECKPOINT_NAME
    bad.write_bytes(data[:n])
    with pytest.raises(SceneError) as err:
        Checkpointer.load(bad, hall)
    msg = str(err.value)
    assert msg.startswith(str(bad)) and "\n" not in msg
    assert ("not a crowdfv checkpoint" in msg) if n < 4 else ("truncated or corrupted" in msg)


@pytest.mark.parametrize("where", [0.3, 0.6, 0.9])
def test_a_corrupted_checkpoint_gets_one_line(tmp_path, saved, hall, where):
    data = bytearray(saved.read_bytes())
    i = int(where * len(data))
    data[i:i + 8] = bytes(b ^ 0x5A for b in data[i:i + 8])
    bad = tmp_path / CHECKPOINT_NAME
    bad.write_bytes(bytes(data))
    with pytest.raises(SceneError, match="corrupted") as err:
        Checkpointer.load(bad, hall)
    assert str(err.value).startswith(str(bad)) and "\n" not in str(err.value)


def test_a_truncated_checkpoint_gets_one_line_from_the_cli(tmp_path, saved):
    out = tmp_path / "o"
    out.mkdir()
    data = saved.read_bytes()
    (out / CHECKPOINT_NAME).write_bytes(data[: len(data) // 2])
    _one_line(_resume(out), str(out / CHECKPOINT_NAME), "truncated or corrupted checkpoint")


@pytest.mark.parametrize("content", [b"", b"hello", np.lib.format.MAGIC_PREFIX + b"\x01\x00"])
def test_a_file_that_is_not_ours_gets_one_line(tmp_path, hall, content):
    bad = tmp_path / CHECKPOINT_NAME
    bad.write_bytes(content)
    with pytest.raises(SceneError, match="not a crowdfv checkpoint"):
        Checkpointer.load(bad, hall)
    other = tmp_path / "other.npz"  # an npz, but not a checkpoint
    np.savez(other, x=np.arange(3))
    with pytest.raises(SceneError, match="not a crowdfv checkpoint"):
        Checkpointer.load(other, hall)


def test_a_checkpoint_of_another_version_or_format_is_refused(tmp_path, hall, monkeypatch):
    sim = Simulation(hall)
    sim.step()
    path = tmp_path / CHECKPOINT_NAME
    Checkpointer(path).save(sim, [], [], wall_seconds=0.0)
    assert Checkpointer.load(path, hall)["sim"]["steps"] == 1  # (the file itself is fine)
    monkeypatch.setattr(ck, "__version__", "0.0.1")
    with pytest.raises(SceneError, match=r"written by crowdfv .*, this is crowdfv 0.0.1"):
        Checkpointer.load(path, hall)
    monkeypatch.undo()
    monkeypatch.setattr(ck, "CHECKPOINT_FORMAT", 99)
    with pytest.raises(SceneError, match="checkpoint format 2, this crowdfv reads format 99"):
        Checkpointer.load(path, hall)


def test_a_checkpoint_of_another_scene_names_the_key(tmp_path, hall):
    sim = Simulation(hall)
    sim.step()
    path = tmp_path / CHECKPOINT_NAME
    Checkpointer(path).save(sim, [], [], wall_seconds=0.0)
    with pytest.raises(SceneError, match="run.cfl: differs from the checkpoint's scene"):
        Checkpointer.load(path, hall.replace(run__cfl=0.3))


def test_the_checkpoint_is_written_atomically_and_holds_only_data(tmp_path, saved):
    assert not [f for f in saved.parent.iterdir() if f.name.endswith(".tmp")]
    with zipfile.ZipFile(saved) as z:
        for name in z.namelist():  # every member an .npy of a plain dtype: loads without pickle
            assert name.endswith(".npy")
    with np.load(saved, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(arrays["header"].tobytes())
    assert header["format"] == ck.CHECKPOINT_FORMAT and header["crowdfv"] == ck.__version__
    assert len(header["scene_sha256"]) == 64


# ----------------------------------------------------------------------
# the serialiser
# ----------------------------------------------------------------------
def _small_thresholds(monkeypatch, rows):
    """Every compiled and multigrid path of the projection from ``rows`` rows on, as on a large floor."""
    for module, name in ((linear, "AMG_ROWS"), (operator, "STENCIL_ROWS"), (operator, "COMPILED_DILATION_CELLS"),
                         (lcp, "COMPILED_PREDICTOR_ROWS"), (problem, "MERGE_ROWS")):
        monkeypatch.setattr(module, name, rows)


def _same(a, b, where="state"):
    """Equal to the bit, of the same types, with the same sharing of arrays (ids mapped one to one)."""
    assert type(a) is type(b), where
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f") and a.tobytes() == b.tobytes(), where
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]")
    elif hasattr(a, "__dict__"):
        _same(a.__getstate__(), b.__getstate__(), f"{where}.")
    else:
        assert a == b or (a != a and b != b), where


def test_round_trip_of_a_moved_hierarchy_continues_bit_for_bit(tmp_path, monkeypatch):
    sc = load_scene(ROOT / "examples" / "room.toml", overrides=["domain.cell=0.1", "run.t_end=3"])
    _small_thresholds(monkeypatch, 60)
    ref = Simulation(sc)
    ref.advance_to(2.6)
    live = ref.state(copy=False)
    h = live["lcp_cache"]["geometric"]
    assert h._updates >= 2  # a hierarchy moved several packed steps in a row
    path = tmp_path / CHECKPOINT_NAME
    Checkpointer(path).save(ref, [], [], wall_seconds=0.0)
    back = Checkpointer.load(path, sc)["sim"]
    _same(ref.state(), back)
    g = back["lcp_cache"]["geometric"]
    assert g._arrays.D is g._flat.D  # one array saved once, rebuilt as one
    assert np.shares_memory(g._levels[1].D, g._flat.D)  # views of the flat stencils stay views
    ref.advance_to(3.0)
    again = Simulation(sc)
    again.restore(back)
    again.advance_to(3.0)
    assert np.array_equal(again.rho, ref.rho) and np.array_equal(again.p, ref.p)
    assert again.steps == ref.steps and again.counters["inner_iterations"] == ref.counters["inner_iterations"]


def test_flatten_rebuilds_plain_values_exactly():
    state = {"f": [0.1, -0.0, float("inf"), float("-inf"), 1e300], 1: None, 0.5: True, None: "x",
             "t": (1, (2,)), "i": np.int64(7), "b": np.bool_(True), "a": np.arange(4, dtype=np.int8).reshape(2, 2),
             "e": np.zeros((0, 3)), "nan": float("nan")}
    skeleton, arrays = flatten(state)
    json.dumps(skeleton, allow_nan=False)  # the skeleton is strict JSON
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as z:
        back = unflatten(json.loads(json.dumps(skeleton)), {k: z[k] for k in z.files})
    _same(state, back)
    assert str(back["f"][1]) == "-0.0"


@pytest.mark.parametrize("bad", [print, object(), {(1, 2): 3}, np.array([None]), {"f": lambda: 0}, b"bytes",
                                 Path("x")])
def test_flatten_refuses_what_is_not_data(bad):
    with pytest.raises(StateError):
        flatten({"x": bad})


@pytest.mark.parametrize("skeleton", [
    {"object": "builtins.eval", "fields": []},
    {"namedtuple": "os.path", "values": []},
    {"array": "nope"},
    {"object": "crowdfv.congestion.problem.RowValues", "fields": [["__class__", 1]]},
    {"object": "crowdfv.congestion.problem.RowValues", "fields": [["rows", 1]]},  # a dataclass's fields only
    {"namedtuple": "crowdfv.congestion.multigrid.Frame", "values": [1, 2]},
    {"views": {"v0": {"view": "a0", "offset": 8, "shape": [100], "strides": [8]}}, "root": {"array": "v0"}},
    {"tuple": "abc"},
    {"exec": "print(1)"},
])
def test_unflatten_refuses_skeletons_it_did_not_write(skeleton):
    with pytest.raises(StateError):
        unflatten(skeleton, {"a0": np.zeros(4)})


@pytest.mark.parametrize("ca", [{"neighbourhood": "moore", "friction": 0.5, "k_d": 2.0},
                                {"neighbourhood": "von_neumann", "k_d": 0.0}])
def test_the_automaton_resumes_bit_for_bit_from_a_checkpoint_file(tmp_path, ca):
    # the automaton's state (lattice, persons, dynamic field, random state) as a data checkpoint
    from baselines.ca import CASimulation
    from crowdfv.checkpoint import read_checkpoint, write_checkpoint
    from crowdfv.scene import parse_scene

    scene = parse_scene({
        "domain": {"bounds": [0, 0, 10, 10], "cell": 0.4, "wall": [{"rect": [9.6, 0.0, 10.0, 10.0]}],
                   "exit": [{"rect": [9.6, 4.4, 10.0, 5.6]}]},
        "crowd": {"max_density": 6.25, "speed": 1.3, "group": [{"rect": [0.0, 0.0, 9.6, 10.0], "density": 1.4}]},
        "run": {"t_end": 60.0}, "ca": ca})
    ref = CASimulation(scene, seed=3)
    for _ in range(20):
        ref.step()
    path = tmp_path / CHECKPOINT_NAME
    write_checkpoint(path, {"sim": ref.state(), "rows": [], "handlers": [], "wall_seconds": 0.0}, scene)
    for _ in range(40):
        ref.step()
    again = CASimulation(scene, seed=4)  # another seed: everything random comes from the checkpoint
    again.restore(read_checkpoint(path, scene)["sim"])
    for _ in range(40):
        again.step()
    assert ref.evacuated > 0 and (again.steps, again.evacuated, again.n0) == (ref.steps, ref.evacuated, ref.n0)
    assert np.array_equal(again.ids, ref.ids) and np.array_equal(again.cells(), ref.cells())
    assert np.array_equal(again.dynamic_field, ref.dynamic_field)
    assert again.rng.random() == ref.rng.random()


def test_the_checkpoint_benchmark_measures_a_real_file():
    from crowdfv.bench.checkpoint import checkpoint_cost

    r = checkpoint_cost(100, steps=2, repeat=1)
    assert r["cells"] == 10_000 and r["packed_percent"] > 0
    assert r["mib"] > 10_000 * 8 / 2**20  # at least the density field
    assert r["write_s"] > 0 and r["read_s"] > 0
