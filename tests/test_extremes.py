"""Numerical stability at the extremes: every test checks mass, 0 <= rho <= rho_max, no NaN, p >= 0."""

import json
import subprocess
import sys

import numpy as np
import pytest

from crowdfv.scene import SceneError, parse_scene
from crowdfv.simulation import Simulation, simulate
from tests.test_simulation import check_state

ROOM = {"bounds": [0, 0, 4, 3], "cell": 0.1, "exit": [{"rect": [3.9, 1.2, 4.0, 1.8]}]}


def scene(domain=None, crowd=None, run=None, **more):
    data = {"domain": {**ROOM, **(domain or {})}, "crowd": {"max_density": 1.0, **(crowd or {})},
            "run": {"t_end": 2.0, **(run or {})}, **more}
    return parse_scene(data)


def run_checked(sc, steps=None, until=None):
    sim = Simulation(sc)
    n = 0
    while (steps is not None and n < steps) or (until is not None and sim.t < until - 1e-12):
        sim.step()
        check_state(sim)
        n += 1
    return sim


@pytest.mark.parametrize("density", [1e-12, 0.5, 0.999, 1.0])
@pytest.mark.parametrize("scheme", ["upwind", "muscl"])
def test_uniform_crowds_from_nearly_empty_to_packed(density, scheme):
    sim = run_checked(scene(crowd={"group": [{"rect": [0, 0, 4, 3], "density": density}]},
                            run={"scheme": scheme}), steps=80)
    assert sim.evacuated > 0  # the room drains through the door


def test_density_of_1e_minus_12_scales_linearly_with_a_density_of_1e_minus_3():
    # nothing packs: the model is linear below rho_max, to round-off, at any scale
    a = run_checked(scene(crowd={"group": [{"rect": [0, 0, 2, 3], "density": 1e-12}]}), steps=40)
    b = run_checked(scene(crowd={"group": [{"rect": [0, 0, 2, 3], "density": 1e-3}]}), steps=40)
    np.testing.assert_allclose(a.rho * 1e9, b.rho, rtol=1e-9, atol=1e-18)


@pytest.mark.parametrize("cfl", [0.01, 1.0])
@pytest.mark.parametrize("scheme", ["upwind", "muscl"])
def test_smallest_and_largest_cfl(cfl, scheme):
    sc = scene(crowd={"group": [{"rect": [0, 0, 3, 3], "density": 0.9}]}, run={"scheme": scheme, "cfl": cfl})
    sim = Simulation(sc)
    steps = 0
    while sim.t < 0.3 and steps < 2000:
        sim.step()
        check_state(sim)
        steps += 1
    assert sim.t >= 0.3


def test_cfl_above_one_is_refused():
    with pytest.raises(SceneError, match=r"run\.cfl: must lie in \(0, 1\]"):
        scene(run={"cfl": 1.01})


GEOMETRIES = {
    "one-cell door": {"exit": [{"rect": [3.9, 1.4, 4.0, 1.5]}]},
    "one-cell corridor": {"wall": [{"rect": [2.0, 0.0, 3.0, 1.4]}, {"rect": [2.0, 1.5, 3.0, 3.0]}],
                          "exit": [{"rect": [3.9, 1.4, 4.0, 1.5]}]},
    "obstacle touching the exit": {"wall": [{"rect": [3.5, 1.0, 3.9, 1.5]}]},
    "exit in a corner": {"exit": [{"rect": [3.9, 0.0, 4.0, 0.1]}]},
    "diagonal obstacle": {"wall": [{"polygon": [[1.5, 0.5], [2.5, 1.5], [2.4, 1.6], [1.4, 0.6]]}]},
}


@pytest.mark.parametrize("name", list(GEOMETRIES))
def test_awkward_geometries_keep_the_invariants(name):
    sc = scene(domain=GEOMETRIES[name], crowd={"group": [{"rect": [0, 0, 4, 3], "density": 0.8}]})
    sim = run_checked(sc, until=2.0)  # the crowd touches every wall
    assert sim.evacuated > 0
    assert sim.counters["pressure_steps"] > 0


def test_a_three_by_three_floor():
    sc = parse_scene({"domain": {"bounds": [0, 0, 4, 3], "cell": 1.0, "wall": [{"rect": [3, 0, 4, 3]}],
                                 "exit": [{"rect": [3, 1, 4, 2]}]},
                      "crowd": {"group": [{"rect": [0, 0, 3, 3], "density": 0.9}]}, "run": {"t_end": 5.0}})
    sim = Simulation(sc)
    assert int(sim.grid.floor.sum()) == 9
    for _ in range(50):
        sim.step()
        check_state(sim)
    assert sim.inside < 0.05 * sim.initial_mass


def test_to_the_end_of_evacuation_and_no_drift_afterwards():
    sc = scene(crowd={"group": [{"rect": [0, 0, 3, 3], "density": 0.9}]},
               run={"t_end": 40.0, "output_every": 5.0, "stop_when_evacuated": False})
    res = simulate(sc)
    ts = res.timeseries
    t100 = res.summary["evacuation_times"]["100%"]
    assert t100 is not None and t100 < 25.0
    after = ts["t"] >= t100 + 5.0
    assert after.sum() >= 2
    assert np.all(ts["inside"][after] <= 1e-4 * ts["inside"][0])
    assert np.all(np.abs(ts["mass_error"]) < 1e-13)
    assert np.all(np.diff(ts["evacuated"]) >= -1e-15)  # nobody comes back
    assert abs(ts["evacuated"][-1] - ts["inside"][0]) < 1e-4 * ts["inside"][0]
    check_state(res.simulation)


def test_a_run_ends_once_everyone_is_out_with_a_last_row_then():
    sc = scene(crowd={"group": [{"rect": [0, 0, 3, 3], "density": 0.9}]}, run={"t_end": 40.0, "output_every": 5.0})
    res = simulate(sc)
    ts, s = res.timeseries, res.summary
    t100 = s["evacuation_times"]["100%"]
    assert s["stopped"] == "evacuated" and t100 < ts["t"][-1] < 40.0
    assert ts["t"][-1] == s["t"] == res.simulation.t and np.all(np.diff(ts["t"]) > 0)
    assert ts["inside"][-1] <= 1e-4 * ts["inside"][0]
    np.testing.assert_allclose(ts["t"][:-1], 5.0 * np.arange(ts["t"].size - 1))
    # the fixed horizon on request: the same rows up to the stop, then on to t_end
    full = simulate(sc.replace(run__stop_when_evacuated=False))
    assert full.summary["stopped"] == "t_end" and full.timeseries["t"][-1] == 40.0
    np.testing.assert_array_equal(full.timeseries["evacuated"][:ts["t"].size - 1], ts["evacuated"][:-1])
    # no exits: nothing to stop for
    closed = simulate(scene(domain={"exit": []}, crowd={"group": [{"rect": [0, 0, 4, 3], "density": 0.3}]},
                            desired={"targets": [{"point": [2.0, 1.5]}]}, run={"t_end": 3.0}))
    assert closed.summary["stopped"] == "t_end" and closed.timeseries["t"][-1] == 3.0


@pytest.mark.parametrize("cfl", [0.5, 1.0])
def test_targets_without_exits_pack_and_stay(cfl):
    sc = scene(domain={"exit": []}, crowd={"group": [{"rect": [0, 0, 4, 3], "density": 0.3}]},
               desired={"targets": [{"point": [2.0, 1.5]}]}, run={"t_end": 12.0, "scheme": "upwind", "cfl": cfl})
    sim = run_checked(sc, until=10.0)
    packed = sim.congested_area
    rho = sim.rho.copy()
    sim2 = sim
    for _ in range(50):
        sim2.step()
        check_state(sim2)
    # everyone has packed around the target: the packed disk holds all but a layer one cell thick
    # along its boundary, and nothing moves any more
    r = np.sqrt(sim.initial_mass / np.pi)
    assert sim.initial_mass - packed * 1.0 <= 2 * np.pi * r * sim.grid.h * 1.0
    np.testing.assert_allclose(sim2.rho, rho, atol=1e-4)  # the smeared tail settles (1e-6 by t = 16 s)
    assert sim2.evacuated == 0.0 and abs(sim2.inside - sim2.initial_mass) < 1e-12


def test_a_two_thousand_square_grid(tmp_path):
    """4e6 cells: it runs, keeps mass, and stays well inside the memory of the machine (measured RSS)."""
    code = ("from crowdfv.bench.memory import bench_memory; import json, sys; "
            "r = bench_memory(n=2000, steps=3, out=lambda s: None); print(json.dumps(r))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    row = json.loads(r.stdout.strip().splitlines()[-1])
    assert row["cells"] == 4_000_000
    assert row["mass_error"] < 1e-12 and row["max_density"] <= 5.0 * (1 + 1e-9)
    assert row["peak_rss_mb"] < 1500  # measured 557 MB (crowdfv bench memory --n 2000)


@pytest.mark.slow
def test_ten_thousand_steps_keep_mass_and_bounds():
    """crowdfv bench longrun --steps 10000: the figures the README states."""
    from crowdfv.bench.longrun import bench_longrun

    for row in bench_longrun(steps=10_000, out=lambda s: None):
        assert row["mass_drift"] < 1e-12, row
        assert row["rho_excess"] < 1e-12 and row["rho_min"] >= 0.0, row
