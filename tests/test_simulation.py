"""Invariants of whole runs: mass, bounds, pressure sign and support, components, failures."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from crowdfv import congestion as cg
from crowdfv.congestion import lcp, linear, multigrid, operator, problem, projection
from crowdfv.scene import SceneError, load_scene, parse_scene
from crowdfv.simulation import Simulation, SolverError, simulate
from tests.conftest import make_scene

ROOT = Path(__file__).resolve().parent.parent


def check_state(sim, tol=1e-12):
    rho_max = sim.rho_max
    assert np.isfinite(sim.rho).all()
    assert sim.rho.min() >= -tol * rho_max
    assert sim.rho.max() <= rho_max * (1 + 1e-9)
    assert np.all(sim.rho[~sim.grid.floor] == 0.0)
    assert sim.p.min() >= 0.0
    # the pressure lives on the packed zone only (and on doors working at their capacity)
    g = sim.grid
    assert np.all(sim.p[g.floor & (sim.rho < rho_max * (1 - 1e-6))] == 0.0)
    assert np.all(sim.p[~g.floor & ~g.capped] == 0.0)
    m0 = sim.initial_mass
    assert abs(sim.inside + sim.evacuated - m0) <= 1e-12 * max(m0, 1.0)


@st.composite
def scenes(draw):
    """Random rooms: obstacles, exits down to one cell, crowds touching walls."""
    nx = draw(st.integers(4, 24))
    ny = draw(st.integers(3, 16))
    h = 0.25
    W, H = nx * h, ny * h
    walls = []
    for _ in range(draw(st.integers(0, 3))):
        x0 = draw(st.integers(1, nx - 2)) * h
        y0 = draw(st.integers(0, ny - 1)) * h
        walls.append({"rect": [x0, y0, x0 + draw(st.integers(1, 3)) * h, y0 + draw(st.integers(1, 4)) * h]})
    door = draw(st.integers(1, ny)) * h
    y_door = draw(st.integers(0, ny - 1)) * h
    exits = [{"rect": [W - h, y_door, W, min(H, y_door + door)]}]
    groups = [{"rect": [0, 0, draw(st.integers(1, nx)) * h, H],
               "density": draw(st.sampled_from([1e-12, 0.3, 0.5, 0.9, 0.999, 1.0]))}]
    rho_max = draw(st.sampled_from([1.0, 5.0]))
    for g in groups:
        g["density"] *= rho_max
    return {
        "domain": {"bounds": [0, 0, W, H], "cell": h, "wall": walls, "exit": exits},
        "crowd": {"max_density": rho_max, "speed": draw(st.sampled_from([0.5, 1.0, 1.3])), "group": groups},
        "run": {"t_end": 3.0, "cfl": draw(st.sampled_from([0.1, 0.5, 1.0])),
                "scheme": draw(st.sampled_from(["upwind", "muscl"]))},
    }


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=scenes())
def test_random_scenes_keep_every_invariant(data):
    try:
        scene = parse_scene(data)
        sim = Simulation(scene)
    except SceneError:
        return  # unreachable floor behind random walls: a valid refusal, tested elsewhere
    for _ in range(60):
        sim.step()
        check_state(sim)


@pytest.mark.parametrize("scheme", ["upwind", "muscl"])
def test_room_run_invariants_every_step(scheme):
    scene = make_scene(domain={"bounds": [0, 0, 6, 4], "cell": 0.1, "wall": [{"rect": [3, 1.5, 3.5, 2.5]}],
                               "exit": [{"rect": [5.9, 1.6, 6.0, 2.4]}]},
                       crowd={"max_density": 5.0, "speed": 1.3, "group": [{"rect": [0, 0, 3, 4], "density": 4.0}]},
                       run={"scheme": scheme})
    sim = Simulation(scene)
    packed_seen = False
    while sim.t < 4.0:
        info = sim.step()
        check_state(sim)
        if info.pressure:
            packed_seen = True
            assert info.lcp.converged and info.lcp.residual < 1e-10
    assert packed_seen


def test_a_scene_that_never_packs_never_calls_the_lcp(monkeypatch):
    def forbidden(*a, **k):
        raise AssertionError("the LCP was called")

    scene = make_scene(domain={"exit": [{"rect": [3.8, 0.0, 4.0, 2.0]}]},
                       crowd={"group": [{"rect": [0, 0, 1, 2], "density": 0.3}]}, run={"t_end": 5.0})
    sim = Simulation(scene, lcp_solver=forbidden)
    res = sim.run()
    s = res.summary
    assert s["components"]["lcp"] is False and s["components"]["pressure_steps"] == 0
    assert sim.projector._op is None  # the congestion operator was never even built
    assert s["evacuation_times"]["50%"] is not None


def test_a_scene_without_exits_has_no_exit_bookkeeping():
    scene = make_scene(crowd={"group": [{"rect": [0, 0, 2, 2], "density": 0.5}]},
                       desired={"targets": [{"point": [3.0, 1.0]}]}, run={"t_end": 3.0})
    res = simulate(scene)
    s = res.summary
    assert s["components"]["exit_accounting"] is False
    assert s["evacuated"] == 0.0
    assert all(v is None for v in s["evacuation_times"].values())
    # everyone packs at the target and stays
    assert res.simulation.congested_area > 0
    assert abs(res.simulation.inside - res.simulation.initial_mass) < 1e-12 * res.simulation.initial_mass


def test_a_fully_packed_closed_room_stays_still():
    scene = make_scene(crowd={"group": [{"rect": [0, 0, 4, 2], "density": 1.0}]},
                       desired={"targets": [{"point": [3.9, 1.0]}]}, run={"t_end": 1.0})
    sim = Simulation(scene)
    for _ in range(30):
        sim.step()
        check_state(sim)
    np.testing.assert_allclose(sim.rho[sim.grid.floor], 1.0, atol=1e-10)


def test_a_fully_packed_room_with_an_exit_drains():
    scene = make_scene(domain={"exit": [{"rect": [3.8, 0.8, 4.0, 1.2]}]},
                       crowd={"group": [{"rect": [0, 0, 4, 2], "density": 1.0}]}, run={"t_end": 30.0})
    res = simulate(scene)
    sim = res.simulation
    assert sim.inside < 1e-3 * sim.initial_mass
    assert res.summary["evacuation_times"]["90%"] is not None
    check_state(sim)


def test_a_failing_solver_never_hands_back_rho_above_rho_max():
    def broken(problem, *, z0=None, inner=None):
        z = np.zeros(problem.c.size)  # "converged" but did nothing
        return cg.LCPResult(z=z, w=problem.c.copy(), converged=True, iterations=1, inner_iterations=0,
                            residual=0.0, active=0, method="broken")

    scene = make_scene(domain={"exit": [{"rect": [3.8, 0.8, 4.0, 1.2]}]},
                       crowd={"group": [{"rect": [0, 0, 4, 2], "density": 1.0}]}, run={"max_dt_halvings": 3})
    sim = Simulation(scene, lcp_solver=broken)
    before = sim.rho.copy()
    with pytest.raises(SolverError, match=r"t = 0 s: .*after 3 halvings\): rho = 1\.\d+ at \(3\.7 m, \d\.\d+ m\)"):
        sim.step()
    np.testing.assert_array_equal(sim.rho, before)  # the state was not touched


def test_a_non_converging_solver_falls_back_and_says_so():
    capped = lambda problem, *, z0=None, inner=cg.auto_inner: cg.active_set(problem, z0=z0, inner=inner, max_iter=1)
    scene = make_scene(domain={"exit": [{"rect": [3.8, 0.8, 4.0, 1.2]}]},
                       crowd={"group": [{"rect": [0, 0, 4, 2], "density": 0.95}]}, run={"t_end": 2.0})
    res = simulate(scene, lcp_solver=capped)
    assert res.summary["components"]["lcp_fallbacks"] > 0
    check_state(res.simulation)


def test_an_inner_solver_that_breaks_down_is_replaced_by_the_fallback():
    def broken_inner(M, b, x0=None, *, rows=None, atol=None, context=None):
        raise RuntimeError("Factor is exactly singular")

    scene = make_scene(domain={"exit": [{"rect": [3.8, 0.8, 4.0, 1.2]}]},
                       crowd={"group": [{"rect": [0, 0, 4, 2], "density": 0.95}]}, run={"t_end": 2.0})
    res = simulate(scene, inner=broken_inner)
    assert res.summary["components"]["lcp_fallbacks"] == res.summary["components"]["pressure_steps"] > 0
    check_state(res.simulation)


def test_outputs_land_on_output_times_and_t_end():
    scene = make_scene(domain={"exit": [{"rect": [3.8, 0.8, 4.0, 1.2]}]},
                       crowd={"group": [{"rect": [0, 0, 2, 2], "density": 0.5}]},
                       run={"t_end": 1.3, "output_every": 0.5})
    res = simulate(scene)
    np.testing.assert_allclose(res.timeseries["t"], [0.0, 0.5, 1.0, 1.3], atol=0)


def test_a_solver_that_fails_at_large_dt_is_rescued_by_halving():
    """Adversarial: the LCP solver hands back nothing whenever the over-fill is large (a large dt)."""

    def fragile(problem, *, z0=None, inner=cg.auto_inner):
        if -problem.c.min() > 0.02:  # too much to project: pretend to converge, do nothing
            z = np.zeros(problem.c.size)
            return cg.LCPResult(z=z, w=problem.c.copy(), converged=True, iterations=1, inner_iterations=0,
                                residual=0.0, active=0, method="fragile")
        return cg.active_set(problem, z0=z0, inner=inner)

    scene = make_scene(domain={"exit": [{"rect": [3.8, 0.8, 4.0, 1.2]}]},
                       crowd={"group": [{"rect": [0, 0, 4, 2], "density": 1.0}]}, run={"t_end": 0.5, "cfl": 1.0})
    res = simulate(scene, lcp_solver=fragile)
    assert res.summary["components"]["dt_halvings"] > 0
    check_state(res.simulation)


@pytest.mark.parametrize("width", [1, 3])
def test_the_projection_on_a_working_set_is_the_projection_on_the_floor(monkeypatch, width):
    sc = load_scene(ROOT / "examples" / "room.toml", overrides=["domain.cell=0.2", "run.t_end=7"])
    monkeypatch.setattr(projection, "WORKING_WIDTH", 10**6)  # the whole floor every step
    ref = Simulation(sc)
    ref.advance_to(7.0)
    monkeypatch.setattr(projection, "WORKING_WIDTH", width)
    sim = Simulation(sc)
    sim.advance_to(7.0)
    assert sim.counters["pressure_steps"] > 50
    assert ref.counters["working_set_growths"] == 0
    if width == 1:  # the packed zone spreads past one cell around the last one: the set must grow
        assert sim.counters["working_set_growths"] > 0
    np.testing.assert_allclose(sim.rho, ref.rho, rtol=0, atol=1e-9 * sim.rho_max)
    np.testing.assert_allclose(sim.evacuated, ref.evacuated, rtol=1e-12)
    np.testing.assert_allclose(sim.p, ref.p, rtol=0, atol=1e-8 * max(1.0, ref.p.max()))


def _small_thresholds(monkeypatch, rows):
    """Every compiled and multigrid path of the projection from ``rows`` rows on, as on a large floor."""
    for module, name in ((linear, "AMG_ROWS"), (operator, "STENCIL_ROWS"), (operator, "COMPILED_DILATION_CELLS"),
                         (lcp, "COMPILED_PREDICTOR_ROWS"), (problem, "MERGE_ROWS")):
        monkeypatch.setattr(module, name, rows)


def test_moved_hierarchies_give_the_projection_of_fresh_ones(monkeypatch):
    # the room at 10 cm with the multigrid path from 60 rows on: its hierarchy follows the packed
    # zone from step to step (moved in place, CongestionOperator.stencil's cache) or is built afresh
    sc = load_scene(ROOT / "examples" / "room.toml", overrides=["domain.cell=0.1", "run.t_end=4"])
    _small_thresholds(monkeypatch, 60)
    moves = []
    real = cg.GeometricSA.from_stencil.__func__

    def spy(cls, grid, rows, **k):
        h = real(cls, grid, rows, **k)
        moves.append(h._updates)
        return h

    monkeypatch.setattr(cg.GeometricSA, "from_stencil", classmethod(spy))
    sim = Simulation(sc)
    sim.advance_to(4.0)
    assert sum(m > 0 for m in moves) > 0.5 * len(moves) > 20
    monkeypatch.setattr(multigrid, "MAX_UPDATES", 0)  # always afresh
    moves.clear()
    ref = Simulation(sc)
    ref.advance_to(4.0)
    assert moves and not any(moves)
    np.testing.assert_allclose(sim.rho, ref.rho, rtol=0, atol=1e-9 * sim.rho_max)
    np.testing.assert_allclose(sim.p, ref.p, rtol=0, atol=1e-8 * max(1.0, ref.p.max()))


def test_blas_runs_on_one_thread_inside_the_projection_only():
    from threadpoolctl import threadpool_info

    def blas_threads():
        return {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}

    seen = []

    def spy(problem, *, z0=None, inner=cg.auto_inner):
        seen.append(blas_threads())
        return cg.active_set(problem, z0=z0, inner=inner)

    from threadpoolctl import threadpool_limits

    if not blas_threads():
        pytest.skip("threadpoolctl sees no BLAS library")
    sc = load_scene(ROOT / "examples" / "room.toml", overrides=["domain.cell=0.2"])
    sim = Simulation(sc, lcp_solver=spy)
    with threadpool_limits(limits=2, user_api="blas"):  # the user's own setting
        while not seen:
            sim.step()  # the user's own loop, not run()
        assert blas_threads() == {2}
    assert seen[0] == {1}


def test_state_and_restore_carry_the_moved_hierarchy(monkeypatch):
    # above AMG_ROWS the projection moves the floor's last hierarchy: a restored run must move the
    # same one to continue bit for bit
    sc = load_scene(ROOT / "examples" / "room.toml", overrides=["domain.cell=0.1", "run.t_end=3"])
    _small_thresholds(monkeypatch, 60)
    ref = Simulation(sc)
    ref.advance_to(2.0)
    saved = ref.state()
    assert "geometric" in saved["lcp_cache"]
    ref.advance_to(3.0)
    again = Simulation(sc)
    again.restore(saved)
    again.advance_to(3.0)
    assert np.array_equal(again.rho, ref.rho) and np.array_equal(again.p, ref.p)


def test_a_solver_set_on_the_simulation_solves_the_next_projection():
    """``sim.lcp_solver = f`` after construction reaches the projector (once it did not: the
    projector kept the solver it was built with)."""
    sim = Simulation(load_scene(ROOT / "examples" / "room.toml", overrides=["domain.cell=0.25"]))
    calls = []

    def spy(problem, **kw):
        calls.append(problem.c.size)
        return cg.active_set(problem, **kw)

    sim.lcp_solver = spy
    assert sim.projector.lcp_solver is spy and sim.lcp_solver is spy
    while not calls and sim.t < 10:
        sim.step()
    assert calls  # the room packs at its door within 10 s, and the spy solved that step
