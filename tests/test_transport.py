"""Transport kernels: conservation, positivity, and equality with FiPy's own upwind term."""

import numpy as np
import pytest

from crowdfv import transport as tr
from crowdfv.grid import Grid, fipy_face_vector
from crowdfv.desired import face_velocity, geodesic_distance
from crowdfv.simulation import Simulation
from tests.conftest import make_scene


def _obstacle_grid():
    ny, nx = 9, 13
    floor = np.ones((ny, nx), bool)
    floor[3:6, 5:7] = False  # an obstacle
    ex = np.zeros_like(floor)
    ex[4, nx - 1] = True
    floor &= ~ex
    return Grid.from_masks(floor, ex, h=0.25, x0=1.0, y0=-2.0)


def test_numpy_upwind_equals_fipy_explicit_upwind_term(rng):
    from fipy import CellVariable, ExplicitUpwindConvectionTerm, FaceVariable, TransientTerm

    g = _obstacle_grid()
    D = geodesic_distance(g, target=g.exit)
    ux, uy = face_velocity(g, D, speed=1.3)
    rho = np.where(g.floor, rng.uniform(0.0, 1.0, g.shape), 0.0)
    dt = 0.8 * tr.stable_dt(ux, uy, g.h, cfl=1.0)

    ours = tr.upwind(rho, ux, uy, dt, g.h)

    mesh = g.mesh
    ny, nx = g.shape
    vx = fipy_face_vector(ux, np.zeros((ny + 1, nx)))
    vy = fipy_face_vector(np.zeros((ny, nx + 1)), uy)
    velocity = FaceVariable(mesh=mesh, rank=1, value=np.vstack([vx, vy]))
    var = CellVariable(mesh=mesh, value=rho.ravel().copy())
    eq = TransientTerm() + ExplicitUpwindConvectionTerm(coeff=velocity) == 0
    eq.solve(var=var, dt=dt)
    theirs = np.asarray(var.value).reshape(g.shape)
    assert np.max(np.abs(ours - theirs)) < 1e-14
    assert np.max(np.abs(ours)) > 0.1  # the comparison is not between zeros


def test_fipy_face_order_matches_our_layout():
    g = _obstacle_grid()
    fc = np.asarray(g.mesh.faceCenters)
    ny, nx = g.shape
    xf = np.broadcast_to(g.x0 + np.arange(nx + 1) * g.h, (ny, nx + 1))
    yf = np.broadcast_to(g.y0 + (np.arange(ny) + 0.5)[:, None] * g.h, (ny, nx + 1))
    xh = np.broadcast_to(g.x0 + (np.arange(nx) + 0.5) * g.h, (ny + 1, nx))
    yh = np.broadcast_to(g.y0 + np.arange(ny + 1)[:, None] * g.h, (ny + 1, nx))
    np.testing.assert_allclose(fc[0], fipy_face_vector(xf, xh))
    np.testing.assert_allclose(fc[1], fipy_face_vector(yf, yh))
    cc = np.asarray(g.mesh.cellCenters)
    np.testing.assert_allclose(cc[0], g.xc.ravel())
    np.testing.assert_allclose(cc[1], g.yc.ravel())


@pytest.mark.parametrize("scheme", [tr.upwind, tr.muscl, tr.make_muscl(tr.vanleer), tr.make_muscl(tr.superbee),
                                    tr.make_muscl(tr.mc)])
def test_schemes_conserve_and_stay_positive_at_the_stable_dt(scheme, rng):
    g = _obstacle_grid()
    D = geodesic_distance(g, target=g.exit)
    ux, uy = face_velocity(g, D, speed=1.0)
    fl = g.floor
    open_x = np.zeros((g.ny, g.nx + 1), bool); open_x[:, 1:-1] = fl[:, :-1] & fl[:, 1:]
    open_y = np.zeros((g.ny + 1, g.nx), bool); open_y[1:-1, :] = fl[:-1, :] & fl[1:, :]
    rho = np.where(fl, rng.uniform(0, 1, g.shape) ** 4, 0.0)  # rough data, many near-zero cells
    dt = tr.stable_dt(ux, uy, g.h, cfl=1.0, cfl_factor=scheme.cfl_factor)
    for _ in range(20):
        new = scheme(rho, ux, uy, dt, g.h, open_x=open_x, open_y=open_y)
        # conservation: what left the floor sits in the exit cells
        assert abs(new.sum() - rho.sum()) < 1e-12 * rho.sum()
        assert new.min() >= -1e-15
        assert np.all(new[g.solid] == 0.0)
        new[g.exit] = 0.0
        rho = new


def test_limiters_are_tvd_bounded(rng):
    a = rng.normal(size=1000)
    b = rng.normal(size=1000)
    for lim in tr.LIMITERS.values():
        s = lim(a, b)
        same = a * b > 0
        assert np.all(s[~same] == 0.0)
        # the face values rho +- s/2 stay between the neighbours: |s| <= 2 min(|a|, |b|)
        assert np.all(np.abs(s) <= 2 * np.minimum(np.abs(a), np.abs(b)) + 1e-15)
        assert np.all(np.sign(s[same]) == np.sign(a[same]))


def test_muscl_is_second_order_on_smooth_data():
    """Uniform flow in a periodic-like long channel: error ratio under refinement."""
    errs = []
    for n in (50, 100, 200):
        h = 1.0 / n
        x = (np.arange(n) + 0.5) * h
        rho0 = np.exp(-((x - 0.3) / 0.08) ** 2)
        rho = rho0[None, :].copy()
        ux = np.zeros((1, n + 1)); ux[:, 1:-1] = 1.0
        uy = np.zeros((2, n))
        open_x = np.zeros((1, n + 1), bool); open_x[:, 1:-1] = True
        open_y = np.zeros((2, n), bool)
        dt = 0.4 * h
        steps = int(round(0.2 / dt))
        res = {}
        for name, scheme in (("upwind", tr.upwind), ("muscl", tr.make_muscl(tr.mc))):
            r = rho.copy()
            for _ in range(steps):
                r = scheme(r, ux, uy, dt, h, open_x=open_x, open_y=open_y)
            exact = np.exp(-((x - 0.3 - steps * dt) / 0.08) ** 2)
            res[name] = np.sum(np.abs(r[0] - exact)) * h
        errs.append(res)
    order_up = np.log2(errs[1]["upwind"] / errs[2]["upwind"])
    order_mu = np.log2(errs[1]["muscl"] / errs[2]["muscl"])
    assert 0.7 < order_up < 1.2
    assert order_mu > 1.6
    assert errs[2]["muscl"] < errs[2]["upwind"] / 5


def test_simulation_exposes_fipy_variables():
    scene = make_scene(domain={"exit": [{"rect": [3.8, 0.8, 4.0, 1.2]}]},
                       crowd={"group": [{"rect": [0, 0, 2, 2], "density": 0.5}]})
    sim = Simulation(scene)
    rho = sim.density_variable
    assert rho.mesh is sim.mesh
    np.testing.assert_allclose(np.asarray(rho.value), sim.rho.ravel())
    u = sim.velocity_variable
    assert np.asarray(u.value).shape == (2, sim.mesh.numberOfFaces)
