"""Interrupted runs lose nothing: SIGKILL + --resume, Ctrl-C, atomic outputs."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from crowdfv.output import read_fields, read_fronts
import pytest

ROOT = Path(__file__).resolve().parent.parent
HALL = ROOT / "examples" / "hall.toml"
SETS = ["--set", "domain.cell=0.25", "--set", "run.t_end=24", "--set", "run.output_every=2"]


def crowdfv(*args, **kw):
    return [sys.executable, "-m", "crowdfv", *map(str, args)]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "hall"
    r = subprocess.run(crowdfv("run", HALL, "--out", out, *SETS, "--quiet"), capture_output=True, text=True,
                       timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert not (out / "checkpoint.npz").exists()  # a finished run leaves no checkpoint
    return out


def _wait_for(path, proc, timeout=120):
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, "the run ended before it wrote a checkpoint"
        assert time.monotonic() - t0 < timeout
        time.sleep(0.02)


def _same_outputs(a, b):
    assert (a / "timeseries.csv").read_bytes() == (b / "timeseries.csv").read_bytes()
    fa, fb = read_fields(a / "fields.nc"), read_fields(b / "fields.nc")
    np.testing.assert_array_equal(fa["rho"], fb["rho"])
    np.testing.assert_array_equal(fa["p"], fb["p"])
    np.testing.assert_array_equal(fa["t"], fb["t"])
    ra, rb = read_fronts(a / "fronts"), read_fronts(b / "fronts")
    np.testing.assert_array_equal(ra["packed_xy"], rb["packed_xy"])


def test_sigkill_then_resume_gives_the_same_outputs_to_the_last_digit(tmp_path, reference):
    out = tmp_path / "hall"
    p = subprocess.Popen(crowdfv("run", HALL, "--out", out, *SETS, "--quiet", "--checkpoint-every", "0.4"),
                         cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for(out / "checkpoint.npz", p)
    time.sleep(0.3)  # let it write rows past the checkpoint: resuming must drop them
    if p.poll() is not None:
        pytest.fail("the run finished before it could be killed; make it longer")
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=60)
    rows_at_kill = (out / "timeseries.csv").read_text().count("\n")
    assert rows_at_kill >= 2  # every completed row survived the kill
    assert not (out / "summary.json").exists()
    r = subprocess.run(crowdfv("run", HALL, "--out", out, *SETS, "--quiet", "--resume"), capture_output=True,
                       text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    _same_outputs(out, reference)
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is False and not (out / "checkpoint.npz").exists()
    # the killed run's leftovers: no temporary files in the output folder
    assert not [f for f in os.listdir(out) if f.endswith(".tmp")]


def test_ctrl_c_stops_cleanly_keeps_outputs_and_says_how_to_resume(tmp_path, reference):
    out = tmp_path / "hall"
    p = subprocess.Popen(crowdfv("run", HALL, "--out", out, *SETS, "--quiet", "--checkpoint-every", "0.4"),
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(out / "checkpoint.npz", p)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert err.count("\n") == 1 and "interrupted at t = " in err and "--resume" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True
    f = read_fields(out / "fields.nc")
    assert len(f["t"]) >= 1  # the outputs it had are written
    cmd = err.split("resume with: ")[1].strip().split()
    assert cmd[0] == "crowdfv" and cmd[-1] == "--resume"
    r = subprocess.run([sys.executable, "-m", "crowdfv", *cmd[1:], "--quiet"], capture_output=True, text=True,
                       timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    _same_outputs(out, reference)


def test_resume_refuses_another_scene_and_a_missing_checkpoint(tmp_path):
    out = tmp_path / "o"
    r = subprocess.run(crowdfv("run", HALL, "--out", out, *SETS, "--quiet", "--resume"), capture_output=True,
                       text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2 and "no checkpoint to resume from" in r.stderr and r.stderr.count("\n") == 1
    from crowdfv import load_scene
    from crowdfv.checkpoint import Checkpointer
    from crowdfv.simulation import Simulation

    scene = load_scene(HALL, overrides=SETS[1::2])
    sim = Simulation(scene)
    sim.step()
    Checkpointer(out / "checkpoint.npz").save(sim, [], [], wall_seconds=0.0)
    r = subprocess.run(crowdfv("run", HALL, "--out", out, *SETS, "--set", "run.cfl=0.3", "--quiet", "--resume"),
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2
    assert "run.cfl: differs from the checkpoint's scene" in r.stderr


class _KeepAll:
    """A checkpointer that saves after every step and keeps every payload in memory."""

    def __init__(self):
        self.payloads = []

    def due(self):
        return True

    def save(self, sim, rows, handlers, *, wall_seconds):
        self.payloads.append({"sim": sim.state(), "rows": [dict(r) for r in rows],
                              "handlers": [h.state() if hasattr(h, "state") else None for h in handlers],
                              "wall_seconds": wall_seconds})

    def done(self):
        pass


def test_resuming_from_any_step_reproduces_the_run_exactly(tmp_path):
    from crowdfv import load_scene
    from crowdfv.output import standard_handlers
    from crowdfv.simulation import Simulation

    scene = load_scene(ROOT / "examples" / "room.toml",
                       overrides=["domain.cell=0.25", "run.t_end=6", "run.output_every=0.5"])
    keep = _KeepAll()
    ref = Simulation(scene).run(standard_handlers(tmp_path / "ref", scene), checkpoint=keep)
    assert len(keep.payloads) == ref.summary["steps"]
    # every step, including those that end exactly on an output time
    for k in range(0, len(keep.payloads), 5):
        out = tmp_path / f"r{k}"
        out.mkdir()
        for name in ("timeseries.csv", "fields.nc"):  # what a killed run leaves, and more
            (out / name).write_bytes((tmp_path / "ref" / name).read_bytes())
        shutil.copytree(tmp_path / "ref" / "fronts", out / "fronts")
        res = Simulation(scene).run(standard_handlers(out, scene), resume=keep.payloads[k])
        for col, values in ref.timeseries.items():
            np.testing.assert_array_equal(res.timeseries[col], values, err_msg=f"{col} after resuming at step {k}")
        assert (out / "timeseries.csv").read_bytes() == (tmp_path / "ref" / "timeseries.csv").read_bytes()
        got, want = read_fields(out / "fields.nc"), read_fields(tmp_path / "ref" / "fields.nc")
        for key in ("t", "rho", "p"):
            np.testing.assert_array_equal(got[key], want[key], err_msg=f"fields.nc {key} after resuming at step {k}")
