"""The solver against the paper's closed forms (section 5, NOTES.md), at moderate grids."""

import math

import numpy as np
import pytest

from crowdfv import verification as ref
from crowdfv.simulation import Simulation
from tests.conftest import make_scene


def _run_to(sim, times, probe):
    out = []
    for t in times:
        sim.advance_to(t)
        out.append(probe(sim))
    return out


@pytest.mark.parametrize("scheme", ["upwind", "muscl"])
def test_wall_front_thickness(scheme):
    """1D crowd into a wall: packed layer b(t) = rho0 t / (1 - rho0) (speed 1, rho_max 1)."""
    L, h, w = 10.0, 0.05, 0.15
    scene = make_scene(
        domain={"bounds": [0, 0, L, w], "cell": h},
        crowd={"group": [{"rect": [0, 0, L, w], "density": 0.5}]},
        desired={"targets": [{"rect": [L - h, 0, L, w]}]},
        run={"scheme": scheme, "t_end": 4.0},
    )
    sim = Simulation(scene)
    times = [1.0, 2.0, 3.0, 4.0]
    got = _run_to(sim, times, lambda s: s.congested_area / w)
    exact = ref.wall_front(np.array(times), rho0=0.5, length=L)
    assert np.all(np.abs(np.array(got) - exact) <= 1.5 * h), (got, exact)
    # the density profile: L1 error small next to the total mass
    x = sim.grid.xc[0]
    prof = ref.wall_density(x, 4.0, rho0=0.5, length=L)
    err = np.sum(np.abs(sim.rho[1] - prof)) * h
    assert err < 0.04 * np.sum(prof) * h
    assert sim.rho.max() <= 1.0 * (1 + 1e-12)


def test_packed_disk_radius_and_front_contour():
    """Everyone walks to the centre of a disk: b(t) = sqrt(rho0) t / (1 - sqrt(rho0))."""
    R, h, rho0 = 1.0, 0.02, 0.25
    scene = make_scene(
        domain={"bounds": [-R, -R, R, R], "cell": h, "floor": [{"disk": [0, 0, R]}]},
        crowd={"group": [{"disk": [0, 0, R], "density": rho0}]},
        desired={"targets": [{"point": [0.0, 0.0]}]},
        run={"t_end": 0.8},
    )
    sim = Simulation(scene)
    for t in (0.2, 0.4, 0.8):
        sim.advance_to(t)
        b = float(ref.disk_front(t, rho0=rho0, radius=R))
        b_area = math.sqrt(sim.congested_area / math.pi)
        assert abs(b_area - b) <= 1.5 * h, (t, b_area, b)
        fr = sim.fronts()
        assert len(fr.packed) == 1
        r_contour = float(np.hypot(*fr.packed[0].T).mean())
        assert abs(r_contour - b) <= h, (t, r_contour, b)
    # after t = 0.5 everyone is packed: b = sqrt(rho0) R = 0.5, and nobody moves any more
    assert sim.rho.max() <= 1 + 1e-12
    assert abs(sim.inside - sim.initial_mass) < 1e-12 * sim.initial_mass


def test_annulus_with_exit_against_the_ode():
    """Convergent corridor with exit (rho0 0.5, a 0.2, R 1), 100 cells across."""
    a, R, rho0, h = 0.2, 1.0, 0.5, 0.02
    scene = make_scene(
        domain={"bounds": [-R, -R, R, R], "cell": h, "floor": [{"disk": [0, 0, R]}],
                "exit": [{"disk": [0, 0, a]}]},
        crowd={"group": [{"disk": [0, 0, R], "density": rho0}]},
        run={"t_end": 1.5},
    )
    sim = Simulation(scene)
    times = np.linspace(0.05, 1.5, 30)
    sol = ref.annulus_solution(times, rho0=rho0, a=a, radius=R)
    got_frac, got_front = [], []
    for t in times:
        sim.advance_to(t)
        got_frac.append(sim.evacuated / sim.initial_mass)
        got_front.append(math.sqrt(sim.congested_area / math.pi + a * a))
    err = np.max(np.abs(np.array(got_frac) - sol.evacuated_fraction))
    assert err < 0.05, err  # NOTES: 4.8 % at 100 cells across for first-order upwind (measured 4.1 %)
    assert abs(sim.evacuated / sim.initial_mass - 1.0) < 1e-3  # t_empty = 0.93 s: everyone is out
    # the packed ring, once its density jump is marked (early on the free density near the exit
    # is close to rho_max, and the smeared edge reaches it a few cells ahead of the exact front)
    ring = (times >= 0.45) & (sol.front > a + h)
    assert ring.sum() >= 8
    assert np.max(np.abs(np.array(got_front)[ring] - sol.front[ring])) <= 2.0 * h
    assert abs(sim.inside + sim.evacuated - sim.initial_mass) < 1e-12 * sim.initial_mass
