"""The benchmark scene of issue 16, the whole-run benchmark and the peer's geometry (no JuPedSim needed)."""

import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from crowdfv.bench.peer import PeerParams, _split, mask_rectangles, peer_geometry
from crowdfv.bench.runs import COLUMNS, RunSpec, bench_runs
from crowdfv.cli import main
from crowdfv.grid import build_grid, initial_density
from crowdfv.output.netcdf import read_fields
from crowdfv.scene import load_scene

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
ELSEWHERE = Path(tempfile.gettempdir())


def _rect_area(r):
    return (r[2] - r[0]) * (r[3] - r[1])


# ---------------------------------------------------------------------------------------------
# examples/hall10k.toml
# ---------------------------------------------------------------------------------------------
def test_the_benchmark_hall_holds_ten_thousand_persons_and_four_capped_doors():
    scene = load_scene(EXAMPLES / "hall10k.toml")
    assert scene.domain.bounds == (0.0, 0.0, 60.0, 60.0) and scene.domain.cell == 0.2
    assert (scene.crowd.max_density, scene.crowd.speed) == (5.0, 1.3)
    assert len(scene.domain.exit) == 4 and all(e.capacity == 1.33 for e in scene.domain.exit)
    assert scene.run.t_end >= 600 and scene.run.stop_when_evacuated
    grid = build_grid(scene)
    assert grid.shape == (300, 300)
    rho = initial_density(scene, grid)
    assert rho.sum() * grid.cell_area == pytest.approx(10_000, rel=1e-12)
    assert set(np.unique(rho)) == {0.0, 4.0}
    packed = rho > 0  # the central 50 m x 50 m square
    assert grid.xc[packed].min() > 5 and grid.xc[packed].max() < 55
    assert grid.yc[packed].min() > 5 and grid.yc[packed].max() < 55
    # each door a 0.5 m deep strip in the middle of a wall, capped
    for e in scene.domain.exit:
        x0, y0, x1, y1 = e.shape.bbox
        assert sorted([x1 - x0, y1 - y0]) == pytest.approx([0.5, 3.0])
        assert (x0 + x1) / 2 in (0.25, 30.0, 59.75) and (y0 + y1) / 2 in (0.25, 30.0, 59.75)
    assert np.isfinite(grid.capacity[grid.exit]).all()


# ---------------------------------------------------------------------------------------------
# crowdfv bench run
# ---------------------------------------------------------------------------------------------
def test_bench_run_times_whole_runs_with_outputs_on(tmp_path):
    specs = [RunSpec(scene="room.toml", cell=0.25, output_every=every, t_end=2.0) for every in (1.0, 0.5)]
    lines = []
    rows = bench_runs(specs, warmup=0, out=lines.append, keep=tmp_path)
    assert lines[0] == "| " + " | ".join(COLUMNS) + " |" and len(lines) == 2 + len(specs) + 2
    assert "load average" in lines[-1]
    assert lines[-2].startswith("yardstick") and lines[-2].count("room.toml 1,640 cells") == len(specs)
    for spec, row, folder in zip(specs, rows, sorted(tmp_path.iterdir())):
        summary = json.loads((folder / "summary.json").read_text())
        # the row is the run's own summary, and the run had fields and fronts at the asked cadence
        assert (row.steps, row.pressure_steps) == (summary["steps"], summary["components"]["pressure_steps"])
        assert row.simulated_seconds == 2.0 and row.cells == 41 * 40
        assert summary["parameters"]["run"]["output_every"] == spec.output_every
        outputs = round(2.0 / spec.output_every) + 1
        fields = read_fields(folder / "fields.nc")
        assert np.asarray(fields["rho"]).shape == (outputs, 40, 41)
        assert len(list((folder / "fronts").glob("*.npz"))) == outputs
        assert row.wall_seconds > 0 and row.peak_rss_mb > 10 and row.lcp_fallbacks >= 0
        assert row.ms_per_step == pytest.approx(1e3 * row.wall_seconds / row.steps)


def test_bench_run_from_the_command_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "crowdfv", "bench", "run", "room.toml", "--cell", "0.25",
                        "--t-end", "1", "--output-every", "0.5", "--warmup", "0.5"],
                       capture_output=True, text=True, cwd=ELSEWHERE, timeout=300)
    assert r.returncode == 0, r.stderr
    table = r.stdout.strip().splitlines()
    assert len(table) == 5 and table[3].startswith("yardstick") and table[2].startswith("| room.toml | 1,640 | 0.5 |")
    assert "warm-up to t = 0.5 s" in r.stderr


@pytest.mark.parametrize("argv, message", [
    (["bench", "run", "nosuch.toml"], "crowdfv bench run: nosuch.toml: no such scene file"),
    (["bench", "peer"], "crowdfv bench peer: expected one SCENE, got 0"),
    (["bench", "step", "room.toml"], "crowdfv bench step: takes no SCENE argument"),
    (["bench", "run", "--warmup", "-1"], "crowdfv bench run: --warmup: expected seconds >= 0"),
    (["bench", "peer", "room.toml", "--seed", "-1"], "crowdfv bench peer: --seed: expected an integer >= 0"),
])
def test_bench_bad_input_is_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {message}") and err.count("\n") == 1


# ---------------------------------------------------------------------------------------------
# the peer's geometry, without JuPedSim
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("shape, p", [((1, 1), 0.5), ((7, 5), 0.5), ((30, 40), 0.7), ((25, 25), 0.1)])
def test_mask_rectangles_cover_the_mask_exactly_once(shape, p, rng):
    mask = rng.random(shape) < p
    rects = mask_rectangles(mask)
    cover = np.zeros(shape, dtype=int)
    for i0, j0, i1, j1 in rects:
        assert 0 <= i0 < i1 <= shape[1] and 0 <= j0 < j1 <= shape[0]
        cover[j0:j1, i0:i1] += 1
    assert np.array_equal(cover, mask.astype(int))


def test_split_keeps_the_total():
    assert _split(10, [1, 1, 1]) == [4, 3, 3]
    assert sum(_split(9_999, [0.3, 2.0, 7.7])) == 9_999


def test_peer_geometry_of_the_room_puts_the_exit_stage_behind_the_door():
    scene = load_scene(EXAMPLES / "room.toml")
    g = peer_geometry(scene, params=PeerParams(behind=1.0, stage_depth=0.5))
    (door,) = g.doors
    assert door.outward == (1, 0)  # the floor is on the left of the door in the right wall
    assert door.cells == pytest.approx((10.0, 4.5, 10.2, 5.5))
    assert door.stage == pytest.approx((11.2, 4.5, 11.7, 5.5))
    assert door.corridor == pytest.approx((10.2, 4.5, 11.7, 5.5))
    grid = g.grid
    walk_cells = int((grid.floor | grid.exit).sum())
    assert sum(map(_rect_area, g.walkable)) == pytest.approx(walk_cells * grid.cell_area + _rect_area(door.corridor))
    # the pillar is not walkable: no rectangle reaches into it
    for x0, y0, x1, y1 in g.walkable:
        assert x1 <= 7.0 + 1e-9 or x0 >= 8.0 - 1e-9 or y1 <= 4.5 + 1e-9 or y0 >= 5.5 - 1e-9
    assert g.persons == round(g.persons_continuum) == round(initial_density(scene, grid).sum() * grid.cell_area)


def test_peer_geometry_of_the_benchmark_hall_sends_everyone_to_the_nearest_door():
    scene = load_scene(EXAMPLES / "hall10k.toml")
    g = peer_geometry(scene)
    assert g.persons == 10_000 and len(g.groups) == 1
    (rects, n), = g.groups
    assert sum(map(_rect_area, rects)) == pytest.approx(2500.0)
    outward = sorted(d.outward for d in g.doors)
    assert outward == [(-1, 0), (0, -1), (0, 1), (1, 0)]
    x0, y0, x1, y1 = scene.domain.bounds
    for d in g.doors:  # stages lie outside the hall, 1 m beyond its wall, as wide as the door's cells
        sx0, sy0, sx1, sy1 = d.stage
        assert sx1 <= x0 - 1.0 + 1e-9 or sx0 >= x1 + 1.0 - 1e-9 or sy1 <= y0 - 1.0 + 1e-9 or sy0 >= y1 + 1.0 - 1e-9
    # the distance to each door is geodesic and finite on the floor; the nearest door is the expected one
    grid = g.grid
    assert all(np.isfinite(D[grid.floor]).all() for D in g.distances)
    nearest = np.argmin(np.stack(g.distances), axis=0)
    for (x, y), direction in (((55.0, 30.0), (1, 0)), ((3.0, 29.0), (-1, 0)), ((31.0, 58.0), (0, 1))):
        j, i = int(y / grid.h), int(x / grid.h)
        assert g.doors[nearest[j, i]].outward == direction
        xc, yc = grid.xc[j, i], grid.yc[j, i]  # straight in front of the door: the distance to its inner face
        inner = (59.4, 0.6)  # the door strips' cells reach 0.1 m beyond them at 0.2 m cells
        assert g.distances[nearest[j, i]][j, i] == pytest.approx(
            min(inner[0] - xc, xc - inner[1], yc - inner[1], inner[0] - yc), abs=0.02)


@pytest.mark.parametrize("override, key", [
    ("desired.targets=[{point=[5.0, 5.0]}]", "desired.targets"),
    ("domain.exit=[]", "domain.exit"),
])
def test_peer_geometry_refuses_what_it_cannot_convert(override, key):
    from crowdfv.scene import SceneError

    overrides = [override, "desired.targets=[{point=[5.0, 5.0]}]"] if key == "domain.exit" else [override]
    with pytest.raises(SceneError, match=key.replace(".", r"\.")):
        peer_geometry(load_scene(EXAMPLES / "room.toml", overrides=overrides))


def test_peer_geometry_is_one_polygon_in_shapely():
    shapely = pytest.importorskip("shapely", reason="shapely comes with the bench extra (JuPedSim); not installed")
    from crowdfv.bench.peer import to_polygon

    for name in ("room.toml", "hall10k.toml"):
        g = peer_geometry(load_scene(EXAMPLES / name))
        walk = to_polygon(g.walkable)
        assert walk.geom_type == "Polygon"
        assert walk.area == pytest.approx(sum(map(_rect_area, g.walkable)))
        for d in g.doors:
            assert walk.contains(shapely.box(*d.stage))
        for rects, _ in g.groups:
            assert walk.contains(to_polygon(rects))
    room = to_polygon(peer_geometry(load_scene(EXAMPLES / "room.toml")).walkable)
    assert len(room.interiors) == 1 and math.isclose(shapely.Polygon(room.interiors[0]).area, 1.0)


@pytest.mark.slow  # needs the optional bench extra: pip install -e '.[bench]', then python -m pytest -m slow
def test_a_small_room_empties_in_jupedsim_when_it_is_installed():
    pytest.importorskip("jupedsim", reason="JuPedSim is the optional bench extra (pip install 'crowdfv[bench]')")
    from crowdfv.bench.peer import place_agents, run_jupedsim
    from crowdfv.scene import parse_scene

    scene = parse_scene({"domain": {"bounds": [0, 0, 4, 2], "cell": 0.25, "exit": [{"rect": [3.75, 0.5, 4.0, 1.5]}]},
                         "crowd": {"max_density": 5, "speed": 1.3, "group": [{"rect": [0, 0, 2, 2], "density": 2.0}]},
                         "run": {"t_end": 30}})
    g = peer_geometry(scene)
    xy, door = place_agents(g, params=PeerParams(seed=3))
    assert xy.shape == (8, 2) and (door == 0).all()
    assert (xy >= 0.15 - 1e-9).all() and (xy[:, 0] <= 2 - 0.15 + 1e-9).all() and (xy[:, 1] <= 2 - 0.15 + 1e-9).all()
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    assert d[np.triu_indices(8, 1)].min() >= 0.35 - 1e-9
    run = run_jupedsim(scene, g, params=PeerParams(seed=3, horizon=30.0))
    assert run.persons == 8 and run.evacuated == 8
    # nobody walks faster than the desired speed: the last one needs at least its distance to the stage
    assert g.doors[0].stage[0] == 5.0
    assert run.everyone_out is not None and (5.0 - xy[:, 0].min()) / 1.3 <= run.everyone_out < 30
    assert run.updates > 0 and run.half_out is not None and run.half_out < run.everyone_out


def test_the_yardstick_is_timed_on_the_scenes_own_arrays(monkeypatch):
    """bench run's yardstick is bench perf's: the upwind step on the simulation's density and
    velocity (it once timed random data in a fresh process, 2.7 times slower on this machine)."""
    from crowdfv.bench import perf
    from crowdfv.simulation import Simulation

    seen = []
    monkeypatch.setattr(perf, "yardstick_upwind", lambda rho, ux, uy, dt, h: seen.append((rho, ux, uy, dt, h)))
    sim = Simulation(load_scene(EXAMPLES / "room.toml"))
    assert perf.yardstick_of_simulation_ms(sim, repeat=3) >= 0
    assert len(seen) == 4  # one untimed call, then the timed ones
    assert all(r is sim.rho and a is sim.ux and b is sim.uy and (dt, h) == (sim.dt_stable, sim.grid.h)
               for r, a, b, dt, h in seen)
