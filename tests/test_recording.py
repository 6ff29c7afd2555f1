"""Rerun recordings: read back, compared with the run's own outputs; recording off never imports rerun."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from crowdfv.cli import main
from crowdfv.output import read_timeseries
from crowdfv.output import read_fields

ROOT = Path(__file__).resolve().parent.parent
ROOM = ROOT / "examples" / "room.toml"
COARSE = ["--set", "domain.cell=0.25", "--set", "run.t_end=6"]


def rerun_cli():
    exe = Path(sys.executable).with_name("rerun")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "rerun"]


def read_rrd(path):
    """Entity -> list of (time in s or None for static, {column: value}) rows, and the blueprint's chunks."""
    import pyarrow as pa
    import rerun.chunk as rc

    reader = rc.RrdReader(str(path))
    rows, timelines = {}, set()
    for ch in reader.stream():
        rb = ch.to_record_batch()
        timelines.update(ch.timeline_names)
        names = [n for n in rb.schema.names if ":" in n]
        # the timeline is a duration in ns: read the integers (timedelta has only microseconds)
        t = (rb.column("time").cast(pa.int64()).to_pylist() if "time" in rb.schema.names else [None] * rb.num_rows)
        cols = {n: rb.column(n).to_pylist() for n in names}
        for k in range(rb.num_rows):
            rows.setdefault(ch.entity_path, []).append(
                (None if t[k] is None else t[k] * 1e-9, {n: cols[n][k] for n in names}))
    blueprint = []
    for entry in reader.blueprints():
        for ch in reader.stream(store=entry):
            rb = ch.to_record_batch()
            blueprint.append((ch.entity_path, {n: rb.column(n).to_pylist() for n in rb.schema.names if ":" in n}))
    return rows, timelines, blueprint


def temporal(rows, entity, component):
    out = sorted((t, r[component]) for t, r in rows.get(entity, []) if t is not None and r.get(component) is not None)
    return [t for t, _ in out], [v for _, v in out]


def decode_image(value_buffer, value_format):
    fmt = value_format[0]
    dtype = {6: np.uint8, 8: np.uint16}.get(fmt["channel_datatype"])   # rerun ChannelDatatype U8 = 6, U16 = 8
    assert dtype is not None, fmt
    raw = np.frombuffer(bytes(value_buffer[0]), dtype=np.uint8).view(dtype)
    return raw.reshape(fmt["height"], fmt["width"])[::-1]  # image rows from the top -> row = y upwards


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    d = tmp_path_factory.mktemp("cmp")
    rrd = d / "cmp.rrd"
    assert main(["compare", str(ROOM), "--out", str(d / "out"), "--record", str(rrd), *COARSE, "--quiet"]) == 0
    return d / "out", rrd, read_rrd(rrd)


def test_compare_recording_entities_timeline_and_blueprint(compared):
    out, rrd, (rows, timelines, blueprint) = compared
    for entity in ("/fv/density", "/fv/pressure", "/fv/map", "/fv/fronts/packed", "/fv/fronts/edge",
                   "/ca/density", "/ca/persons", "/ca/map",
                   *(f"/fv/series/{s}" for s in ("inside", "evacuated", "exit_flow", "congested_area",
                                                 "lcp_iterations")),
                   *(f"/ca/series/{s}" for s in ("inside", "evacuated", "exit_flow", "congested_area"))):
        assert entity in rows, entity
    assert timelines == {"time"}                                  # one timeline: simulated seconds, nothing else
    # walls and exits: static layers
    assert all(t is None for t, _ in rows["/fv/map"]) and all(t is None for t, _ in rows["/ca/map"])

    names = {}
    for _path, cols in blueprint:
        if "ViewBlueprint:display_name" in cols:
            names[cols["ViewBlueprint:display_name"][0][0]] = cols["ViewBlueprint:class_identifier"][0][0]
    assert names["Continuum: density (persons/m²)"] == "2D"
    assert names["Automaton: persons, density (persons/m²)"] == "2D"
    assert names["Evacuated (persons)"] == "TimeSeries"
    queries = [q for _, cols in blueprint for q in (cols.get("ViewContents:query") or [[]])[0]]
    assert any("/fv/series/evacuated" in q for q in queries) and any("/ca/series/evacuated" in q for q in queries)
    kinds = [cols["ContainerBlueprint:container_kind"][0] for _, cols in blueprint
             if "ContainerBlueprint:container_kind" in cols]
    assert len(kinds) >= 3                                        # vertical(horizontal(tabs, view), tabs)

    r = subprocess.run([*rerun_cli(), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_compare_recording_frames_match_the_runs(compared):
    from baselines.ca import ca_lattice
    from crowdfv.compare import coarse_grained_density
    from crowdfv.grid import build_grid
    from crowdfv.recording import quantisation_step
    from crowdfv.scene import load_scene

    out, rrd, (rows, _, _) = compared
    f = read_fields(out / "fv" / "fields.nc")
    rho_max = float(f["rho_max"])
    assert rho_max == pytest.approx(1 / 0.4**2)                  # the automaton's one person per cell
    t, bufs = temporal(rows, "/fv/density", "DepthImage:buffer")
    _, fmts = temporal(rows, "/fv/density", "DepthImage:format")
    np.testing.assert_allclose(t, f["t"], atol=1e-9)                # a frame at every output (the default cadence)
    step = quantisation_step(rho_max)
    for k in (0, len(t) // 2, len(t) - 1):
        rho = decode_image(bufs[k], fmts[k]) * step
        assert np.abs(rho - f["rho"][k]).max() <= 0.5 * step * (1 + 1e-6)
    _, pb = temporal(rows, "/fv/pressure", "DepthImage:buffer")
    _, pf = temporal(rows, "/fv/pressure", "DepthImage:format")
    _, pm = temporal(rows, "/fv/pressure", "DepthImage:meter")
    p = decode_image(pb[-1], pf[-1]) / pm[-1][0]
    assert np.abs(p - f["p"][-1]).max() <= 1e-4 * f["p"][-1].max() + 1e-12
    assert f["p"][-1].max() > 0

    ts = read_timeseries(out / "fv" / "timeseries.csv")
    tt, ev = temporal(rows, "/fv/series/evacuated", "Scalars:scalars")
    np.testing.assert_allclose(tt, ts["t"], atol=1e-9)
    np.testing.assert_allclose([v[0] for v in ev], ts["evacuated"], rtol=1e-12)
    _, packed = temporal(rows, "/fv/fronts/packed", "LineStrips2D:strips")
    assert len(packed) == len(t) and any(len(s) > 0 for s in packed)

    # the automaton: persons and its coarse-grained density on the continuum grid, at its own row times
    a = np.load(out / "ca" / "agents.npz")
    tc, pos = temporal(rows, "/ca/persons", "Points2D:positions")
    np.testing.assert_allclose(tc, a["t"], atol=1e-9)
    for k in range(len(tc)):
        xy = np.array(pos[k], dtype=float).reshape(-1, 2)
        np.testing.assert_allclose(sorted(map(tuple, xy * [1, -1])), sorted(map(tuple, a["xy"][a["offsets"][k]:
                                                                                            a["offsets"][k + 1]])),
                                   atol=1e-5)
    scene = load_scene(ROOM, overrides=["domain.cell=0.25", "run.t_end=6"])
    lattice, _ = ca_lattice(scene)
    grid = build_grid(scene)
    _, cb = temporal(rows, "/ca/density", "DepthImage:buffer")
    _, cf = temporal(rows, "/ca/density", "DepthImage:format")
    k = len(tc) - 1
    occ = np.zeros(lattice.shape, bool)
    xy = a["xy"][a["offsets"][k]:a["offsets"][k + 1]]
    occ[np.floor((xy[:, 1] - lattice.y0) / lattice.h).astype(int), np.floor((xy[:, 0] - lattice.x0) / lattice.h)
        .astype(int)] = True
    expected = coarse_grained_density(occ, lattice, grid)
    ca_step = quantisation_step(1 / lattice.cell_area)
    assert np.abs(decode_image(cb[k], cf[k]) * ca_step - expected).max() <= 0.5 * ca_step * (1 + 1e-6)
    assert expected.max() > 0
    tcs, cev = temporal(rows, "/ca/series/evacuated", "Scalars:scalars")
    cts = read_timeseries(out / "ca" / "timeseries.csv")
    np.testing.assert_allclose([v[0] for v in cev], cts["evacuated"])


def test_record_every_decimates_frames_not_series(tmp_path):
    rrd = tmp_path / "room.rrd"
    assert main(["run", str(ROOM), "--out", str(tmp_path / "o"), "--record", str(rrd), "--record-every", "2",
                 *COARSE, "--quiet"]) == 0
    rows, timelines, blueprint = read_rrd(rrd)
    t, _ = temporal(rows, "/fv/density", "DepthImage:buffer")
    assert t == pytest.approx([0.0, 2.0, 4.0, 6.0], abs=1e-9)
    ts, _ = temporal(rows, "/fv/series/inside", "Scalars:scalars")
    assert ts == pytest.approx([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0], abs=1e-9)
    assert "/ca/persons" not in rows and timelines == {"time"}
    assert any("ViewBlueprint:display_name" in c for _, c in blueprint)


def test_ca_ensemble_recording(tmp_path):
    rrd = tmp_path / "ca.rrd"
    assert main(["run", str(ROOM), "--model", "ca", "--runs", "2", "--out", str(tmp_path / "o"), "--record",
                 str(rrd), *COARSE, "--quiet"]) == 0
    rows, _, _ = read_rrd(rrd)
    ens = read_timeseries(tmp_path / "o" / "ensemble.csv")
    t, mean = temporal(rows, "/ca/ensemble/mean", "Scalars:scalars")
    np.testing.assert_allclose(t, ens["t"], atol=1e-9)
    np.testing.assert_allclose([m[0] for m in mean], ens["mean_evacuated"])
    _, upper = temporal(rows, "/ca/ensemble/upper", "Scalars:scalars")
    np.testing.assert_allclose([u[0] for u in upper], ens["mean_evacuated"] + ens["std_evacuated"])
    first = read_timeseries(tmp_path / "o" / "run-000" / "timeseries.csv")   # the persons are those of run 0
    _, ev = temporal(rows, "/ca/series/evacuated", "Scalars:scalars")
    np.testing.assert_allclose([v[0] for v in ev], first["evacuated"])
    assert "/fv/density" not in rows


@pytest.mark.parametrize("argv, words", [
    (["--record-every", "2"], "--record-every needs --record"),
    (["--record", "x.txt"], "ending in .rrd"),
    (["--record", "x.rrd", "--record-every", "0.5"], "finer than run.output_every"),
    (["--record", "x.rrd", "--record-every", "-1"], "positive"),
    (["--record", "x.rrd", "--resume"], "--resume"),
    (["--record", "a-file/x.rrd"], "cannot write"),
    (["--record", "x.rrd", "--model", "ca", "--record-every", "0.1"], "finer than run.output_every"),
])
def test_bad_recording_flags_are_one_line_errors(tmp_path, capsys, argv, words):
    (tmp_path / "a-file").write_text("not a folder")
    argv = [str(tmp_path / a) if a.endswith(".rrd") else a for a in argv]
    assert main(["run", str(ROOM), "--out", str(tmp_path / "o"), *COARSE, *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and words in err, err
    assert not list(tmp_path.rglob("*.rrd"))


def test_without_record_rerun_is_never_imported(tmp_path):
    code = (
        "import sys\n"
        "from crowdfv.cli import main\n"
        f"room, out = {str(ROOM)!r}, {str(tmp_path)!r}\n"
        "coarse = ['--set', 'domain.cell=0.25', '--set', 'run.t_end=6', '--quiet']\n"
        "assert main(['run', room, '--out', out + '/fv', *coarse]) == 0\n"
        "assert main(['run', room, '--model', 'ca', '--out', out + '/ca', *coarse]) == 0\n"
        "assert main(['compare', room, '--out', out + '/cmp', *coarse]) == 0\n"
        "assert main(['plot', out + '/cmp']) == 0\n"
        "print(sorted(m for m in sys.modules if m == 'rerun' or m.startswith('rerun.')))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_quantisation_error_is_at_most_half_a_step():
    from crowdfv.recording import dequantise, quantisation_step, quantise

    rng = np.random.default_rng(1)
    for dtype in (np.uint8, np.uint16):
        rho = rng.uniform(0, 6.25, 10_000)
        rho[:3] = [0.0, 6.25, 6.25 * (1 + 1e-12)]
        q = quantise(rho, 6.25, dtype)
        assert q.dtype == dtype and q[0] == 0 and q[1] == np.iinfo(dtype).max
        assert np.abs(dequantise(q, 6.25) - np.minimum(rho, 6.25)).max() <= 0.5 * quantisation_step(6.25, dtype) * (
            1 + 1e-9)


def test_summary_of_recorded_run_is_unchanged(tmp_path):
    """Recording is an observer: the run's outputs are those of a run without it."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["run", str(ROOM), "--out", str(a), *COARSE, "--quiet"]) == 0
    assert main(["run", str(ROOM), "--out", str(b), *COARSE, "--quiet", "--record", str(tmp_path / "b.rrd")]) == 0
    assert (a / "timeseries.csv").read_text() == (b / "timeseries.csv").read_text()
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert sa["evacuated"] == sb["evacuated"] and sa["steps"] == sb["steps"]


def _component(rows, entity, name):
    vals = [r[name] for _, r in rows.get(entity, []) if r.get(name) is not None]
    assert vals, (entity, name)
    return vals[-1]


def test_compare_recording_layers_walls_over_the_density(compared):
    """Walls and exits: an opaque segmentation image above the density, below fronts and persons."""
    from baselines.ca import ca_lattice
    from crowdfv.grid import build_grid
    from crowdfv.recording import DRAW_ORDER, MAP_CLASSES, map_classes
    from crowdfv.scene import load_scene

    out, rrd, (rows, _, _) = compared
    scene = load_scene(ROOM, overrides=["domain.cell=0.25", "run.t_end=6"])
    grids = {"/fv/map": build_grid(scene), "/ca/map": ca_lattice(scene)[0]}
    for entity, grid in grids.items():
        assert not any("Image:buffer" in r for _, r in rows[entity])          # no RGBA image to blend
        assert _component(rows, entity, "SegmentationImage:opacity") == [1.0]
        assert _component(rows, entity, "SegmentationImage:draw_order") == [DRAW_ORDER["map"]]
        cls = decode_image(_component(rows, entity, "SegmentationImage:buffer"),
                           _component(rows, entity, "SegmentationImage:format"))
        np.testing.assert_array_equal(cls, map_classes(grid))
        assert {1, 2} <= set(np.unique(cls).tolist())                           # walls and a door
        ctx = _component(rows, entity, "AnnotationContext:context")[0]
        got = {c["class_id"]: (c["class_description"]["info"]["label"], c["class_description"]["info"]["color"])
               for c in ctx}
        want = {i: (label, int.from_bytes(bytes(rgba), "big")) for i, label, rgba in MAP_CLASSES}
        assert got == want and want[0][1] & 0xFF == 0                           # the floor is transparent
    order = {
        "density": _component(rows, "/fv/density", "DepthImage:draw_order")[0],
        "pressure": _component(rows, "/fv/pressure", "DepthImage:draw_order")[0],
        "ca_density": _component(rows, "/ca/density", "DepthImage:draw_order")[0],
        "fronts": _component(rows, "/fv/fronts/packed", "LineStrips2D:draw_order")[0],
        "persons": _component(rows, "/ca/persons", "Points2D:draw_order")[0],
    }
    assert max(order["density"], order["pressure"], order["ca_density"]) < DRAW_ORDER["map"] < order["fronts"] \
        < order["persons"]


def test_compare_recording_same_instants_and_same_crowd(compared):
    """Both panels show the same instant at every frame, and both models start with the same persons."""
    from baselines.ca import crowd_size

    from baselines.ca import output_times
    from crowdfv.scene import load_scene

    out, rrd, (rows, _, _) = compared
    times = output_times(load_scene(ROOM, overrides=["domain.cell=0.25", "run.t_end=6"]).run)
    fv = read_timeseries(out / "fv" / "timeseries.csv")
    ca = read_timeseries(out / "ca" / "timeseries.csv")
    np.testing.assert_array_equal(ca["t"], times)                                # the continuum's output times
    np.testing.assert_array_equal(fv["t"], times[:len(fv["t"])])                 # (it may stop once all are out)
    t_fv, _ = temporal(rows, "/fv/density", "DepthImage:buffer")
    t_ca, pos = temporal(rows, "/ca/persons", "Points2D:positions")
    t_cad, _ = temporal(rows, "/ca/density", "DepthImage:buffer")
    np.testing.assert_allclose(t_ca, times, atol=1e-9)
    np.testing.assert_allclose(t_cad, times, atol=1e-9)
    np.testing.assert_allclose(t_fv, fv["t"], atol=1e-9)

    s_fv = json.loads((out / "fv" / "summary.json").read_text())
    s_ca = json.loads((out / "ca" / "summary.json").read_text())
    cmp = json.loads((out / "comparison.json").read_text())
    m0 = s_fv["initial_mass"]
    n = crowd_size(m0)
    assert abs(n - m0) <= 0.5 and n > 0
    assert s_ca["initial_persons"] == n and s_ca["continuum_persons"] == pytest.approx(m0, rel=1e-12)
    assert cmp["initial"]["fv_mass"] == pytest.approx(m0) and cmp["initial"]["ca_persons"] == n
    assert len(pos[0]) == n                                                      # persons drawn at t = 0
    _, inside = temporal(rows, "/ca/series/inside", "Scalars:scalars")
    assert inside[0] == [n]


def test_blueprint_opens_on_evacuated_with_a_free_legend_corner(compared):
    out, rrd, (rows, _, blueprint) = compared
    views = {path.rsplit("/", 1)[-1]: cols["ViewBlueprint:display_name"][0][0] for path, cols in blueprint
             if "ViewBlueprint:display_name" in cols}
    tabs = [cols for _, cols in blueprint if cols.get("ContainerBlueprint:active_tab")]
    plots = [c for c in tabs if any(views.get(v.split("/")[-1]) == "Evacuated (persons)"
                                    for v in c["ContainerBlueprint:contents"][0])]
    assert len(plots) == 1
    contents = plots[0]["ContainerBlueprint:contents"][0]
    active = plots[0]["ContainerBlueprint:active_tab"][0][0]
    assert views[active.split("/")[-1]] == "Evacuated (persons)" == views[contents[0].split("/")[-1]]
    corners = {views[path.split("/")[2]]: cols["PlotLegend:corner"][0][0] for path, cols in blueprint
               if "PlotLegend:corner" in cols}
    import rerun.blueprint as rrb

    assert corners["Evacuated (persons)"] == rrb.Corner2D.RightBottom.value    # the curves rise from bottom left
    assert corners["Inside (persons)"] == rrb.Corner2D.RightTop.value          # they fall to bottom right
