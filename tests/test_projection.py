"""The Projector: bounds, working-set growth, warm start, fallback, and its state."""

import numpy as np
import pytest

from crowdfv import congestion as cg
from crowdfv.congestion import projection
from crowdfv.grid import Grid


def _room(ny=12, nx=16):
    floor = np.ones((ny, nx), bool)
    ex = np.zeros_like(floor)
    ex[ny // 2, nx - 1] = True  # one door on the east wall
    floor &= ~ex
    return Grid.from_masks(floor, ex, h=0.5)


def _crowd(grid, rng, *, peak=1.4):
    rho = np.where(grid.floor, rng.uniform(0.2, 0.9, grid.shape), 0.0)
    rho[3:8, 9:14] = np.where(grid.floor[3:8, 9:14], rng.uniform(1.0, peak, (5, 5)), 0.0)  # over-full near the door
    return rho


def _project(pr, rho, dt=0.1):
    bounds = pr.bounds(rho, hi=float(rho.max()), dt=dt)
    assert bounds is not None
    proj = pr.project(rho, bounds)
    assert proj.failure is None
    new = rho.copy()
    new.ravel()[pr.operator.cells[proj.z.rows]] += proj.delta
    return proj, new


def test_a_projection_keeps_the_bounds_and_the_mass(rng):
    grid = _room()
    pr = cg.Projector(grid, rho_max=1.0)
    rho = _crowd(grid, rng)
    proj, new = _project(pr, rho)
    z = proj.z.values
    out = float(np.dot(pr.operator.exit_faces[proj.z.rows], z))
    assert np.all(z >= 0) and proj.lcp.converged and not proj.fallback
    assert new.max() <= 1.0 + 1e-9 and new.min() >= -1e-12
    np.testing.assert_allclose(new.sum() + out, rho.sum(), rtol=1e-12)
    assert np.all(new.ravel()[pr.operator.cells[proj.z.rows[z > 0]]] >= 1.0 - 1e-9)  # pressure only where packed
    assert pr.bounds(new, hi=float(new.max()), dt=0.1) is None


def test_nothing_over_full_needs_no_projection_and_builds_no_operator(rng):
    grid = _room()
    pr = cg.Projector(grid, rho_max=1.0)
    rho = np.where(grid.floor, rng.uniform(0.0, 0.99, grid.shape), 0.0)
    assert pr.bounds(rho, hi=float(rho.max()), dt=0.1) is None
    assert pr._op is None and not pr.pressure().any()


def test_accept_warm_starts_and_reset_forgets(rng):
    grid = _room()
    pr = cg.Projector(grid, rho_max=1.0)
    rho = _crowd(grid, rng)
    proj, _ = _project(pr, rho)
    pr.accept(proj, 0.1)
    p = pr.pressure()
    assert np.all(p >= 0) and p.any()
    np.testing.assert_array_equal(p.ravel()[pr.operator.cells[proj.z.rows]],
                                  proj.z.values * (grid.cell_area / (0.1 * 1.0)))
    again, _ = _project(pr, rho)  # the same problem from its own solution: nothing left to do
    assert again.lcp.iterations <= 1
    np.testing.assert_allclose(again.z.at(proj.z.rows), proj.z.values, atol=1e-9)
    pr.accept(again, 0.1)
    assert pr._z_older is proj.z and pr.z is again.z
    pr.reset()
    assert pr.z is None and pr._z_older is None and pr._z_dt is None and not pr.pressure().any()


def test_the_working_set_grows_to_the_projection_on_the_floor(monkeypatch, rng):
    grid = _room(24, 30)
    rho = np.where(grid.floor, 0.95, 0.0)
    rho[8:16, 10:18] = 1.3  # the packed zone spreads well past one cell around the over-full block
    monkeypatch.setattr(projection, "WORKING_WIDTH", 10**6)
    ref, want = _project(cg.Projector(grid, rho_max=1.0), rho)
    assert ref.growths == 0
    monkeypatch.setattr(projection, "WORKING_WIDTH", 1)
    proj, got = _project(cg.Projector(grid, rho_max=1.0), rho)
    assert proj.growths > 0
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_after_a_growth_the_working_set_starts_wide_and_narrows_a_cell_a_step(monkeypatch):
    grid = _room(24, 30)
    rho = np.where(grid.floor, 0.95, 0.0)
    rho[8:16, 10:18] = 1.3
    monkeypatch.setattr(projection, "WORKING_WIDTH", 1)
    pr = cg.Projector(grid, rho_max=1.0)
    cold, _ = _project(pr, rho)
    assert cold.growths > 0
    pr.accept(cold, 0.1)  # a cold start grows because its set lacks the packed zone: not kept
    assert pr._width is None
    spread = rho.copy()
    spread[6:18, 8:20] = np.maximum(spread[6:18, 8:20], 1.3)  # the over-full block now reaches further
    first, _ = _project(pr, spread)
    assert first.growths > 0 and first.width == projection.GROWTH ** first.growths
    pr.accept(first, 0.1)
    again, _ = _project(pr, spread)  # the same spread: the set is wide enough from the start
    assert again.growths == 0 and again.width == first.width
    widths = []
    for _ in range(first.width + 1):
        pr.accept(again, 0.1)
        widths.append(pr._width)
    assert widths == list(range(first.width - 1, 1, -1)) + [None] * 3  # one cell a step, down to WORKING_WIDTH
    pr.reset()
    assert pr._width is None


def test_a_breakdown_is_the_fallback_solvers_job(rng):
    def broken(problem, *, z0=None, inner=None):
        raise np.linalg.LinAlgError("singular")

    grid = _room()
    pr = cg.Projector(grid, rho_max=1.0, lcp_solver=broken)
    proj, new = _project(pr, _crowd(grid, rng))
    assert proj.fallback and proj.lcp.method == "policy_iteration"
    assert new.max() <= 1.0 + 1e-9


def test_a_fallback_that_does_not_converge_is_a_failure(rng):
    def hopeless(problem, *, z0=None, inner=None):
        z = np.zeros(problem.c.size)
        return cg.LCPResult(z=z, w=problem.c.copy(), converged=False, iterations=1, inner_iterations=0,
                            residual=0.5, active=0, method="hopeless")

    grid = _room()
    pr = cg.Projector(grid, rho_max=1.0, lcp_solver=hopeless, fallback_solver=hopeless)
    rho = _crowd(grid, rng)
    proj = pr.project(rho, pr.bounds(rho, hi=float(rho.max()), dt=0.1))
    assert proj.z is None and proj.delta is None and proj.fallback
    assert "did not converge" in proj.failure and "0.5" in proj.failure


@pytest.mark.parametrize("steps", [1, 2])
def test_state_and_restore_continue_bit_for_bit(rng, steps):
    grid = _room()
    rho = _crowd(grid, rng)
    a = cg.Projector(grid, rho_max=1.0)
    for _ in range(steps):
        proj, rho = _project(a, rho * 1.05)
        a.accept(proj, 0.1)
    saved = a.state()
    assert set(saved) == {"z", "_z_older", "_z_dt", "_z_older_dt", "_width", "lcp_cache"}
    b = cg.Projector(grid, rho_max=1.0)
    b.restore(saved)
    saved["z"].values[:] = -1.0  # the state is a copy
    assert np.all(b.z.values >= 0)
    nxt_a, rho_a = _project(a, rho * 1.05)
    nxt_b, rho_b = _project(b, rho * 1.05)
    assert np.array_equal(rho_a, rho_b) and np.array_equal(nxt_a.z.values, nxt_b.z.values)


def _packed_room(n=250):
    """A 10 m room at n cells across, a block at rho_max in front of its 2 m door from the start."""
    from crowdfv.scene import parse_scene

    h = 10.0 / n
    return parse_scene({"domain": {"bounds": [0, 0, 10, 10], "cell": h, "exit": [{"rect": [10 - h, 4, 10, 6]}]},
                        "crowd": {"max_density": 5.0, "speed": 1.3,
                                  "group": [{"rect": [4, 1, 10 - h, 9], "density": 5.0},
                                            {"rect": [0, 1, 4, 9], "density": 2.0}]},
                        "run": {"t_end": 10.0}})


def test_irregular_steps_keep_the_warm_start_good():
    """Landing steps of 1e-6 dt and 0.3 dt, long and short steps alternating: no fallback, and the
    active-set iterations of every full step within 1 of the same step in a run of regular steps."""
    from crowdfv.simulation import Simulation

    scene = _packed_room()
    regular, irregular = Simulation(scene), Simulation(scene)
    dt = regular.dt_stable
    for _ in range(3):  # warm both up identically
        regular.step()
        irregular.step()
    its_regular = [regular.step().lcp.iterations for _ in range(8)]
    its_irregular = []
    for short in (1e-6, 0.3, 1e-6, 0.5, 0.3, 1e-6, 0.7, 0.3):
        a = irregular.step(dt=short * dt)
        b = irregular.step()  # the full step after a short one: the case that fell back
        assert not a.fallback and not b.fallback
        its_irregular.append(b.lcp.iterations)
    assert irregular.counters["fallbacks"] == 0
    assert max(its_irregular) <= max(its_regular) + 1, (its_irregular, its_regular)


def test_a_fallback_from_a_bad_warm_start_costs_about_one_warm_step():
    """A deliberately bad warm start (the last pressure times 1000) and an LCP solver allowed only the
    iterations of a warm step: the step falls back, and the fallback (a cold active set from the
    packed rows, multigrid inner solves at 250^2) lands on the same projection, within the KKT
    tolerance, for a few inner solves more than a warm step, where the active set from the over-full
    rows takes several times its iterations."""
    import functools

    from crowdfv.congestion.lcp import DIRECT_FALLBACK_ROWS
    from crowdfv.congestion.linear import AMG_ROWS

    from crowdfv.simulation import Simulation

    scene = _packed_room()
    sim, twin = Simulation(scene), Simulation(scene)
    for _ in range(4):
        sim.step()
        twin.step()
    warm = sim.step()
    twin.step()
    assert not warm.fallback and warm.lcp.method == "active_set"
    pr = sim.projector
    pr.z = cg.RowValues(pr.z.rows, 1000.0 * pr.z.values)
    pr._z_older = None
    pr.lcp_solver = functools.partial(cg.active_set, max_iter=warm.lcp.iterations)
    captured = {}

    def spy(problem, *, z0=None, inner=cg.auto_inner):
        captured["problem"] = problem
        return cg.fallback(problem, z0=z0, inner=inner)

    pr.fallback_solver = spy
    before = sim.inside + sim.evacuated
    info = sim.step()
    ref = twin.step()
    rho_max = scene.crowd.max_density
    assert info.fallback and not ref.fallback
    assert info.lcp.method == "cold_active_set" and info.lcp.converged
    assert info.lcp.residual <= 1e-10 * rho_max
    assert sim.rho.max() <= rho_max * (1 + 1e-9) and sim.rho.min() >= -1e-9 * rho_max
    assert abs(sim.inside + sim.evacuated - before) <= 1e-12 * before
    assert np.abs(sim.rho - twin.rho).max() <= 1e-9 * rho_max  # the LCP has one solution
    assert captured["problem"].c.size > max(DIRECT_FALLBACK_ROWS, AMG_ROWS)  # the multigrid path
    # the cost: iterations and inner (CG) iterations against the warm step's, and against the old start
    assert info.lcp.iterations <= ref.lcp.iterations + 3, (info.lcp.iterations, ref.lcp.iterations)
    assert info.lcp.inner_iterations <= 2 * ref.lcp.inner_iterations, (info.lcp.inner_iterations,
                                                                       ref.lcp.inner_iterations)
    over_full_start = cg.active_set(captured["problem"], z0=None, sweeps=0, max_iter=500)
    assert over_full_start.converged and over_full_start.iterations >= 3 * info.lcp.iterations
