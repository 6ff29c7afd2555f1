"""Transport schemes and limiters: conservation, positivity, orders, and equality with FiPy's own upwind term.

The compiled kernels against the numpy formulas: ``tests/test_transport_kernels.py``.
"""

import numpy as np
import pytest

from crowdfv import transport as tr
from crowdfv.transport import hancock, limiters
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


# ---------------------------------------------------------------------------
# MUSCL-Hancock (one stage)
# ---------------------------------------------------------------------------
def _reference_hancock(rho, ux, uy, dt, h, *, open_x, open_y, limiter):
    """The MUSCL-Hancock step of :func:`crowdfv.transport.make_muscl`, written plainly."""
    lam = dt / h
    ny, nx = rho.shape
    u = ux.astype(float).copy()
    u[:, [0, -1]] = 0.0
    v = uy.astype(float).copy()
    v[[0, -1], :] = 0.0
    ox = open_x.copy()
    ox[:, [0, -1]] = False
    oy = open_y.copy()
    oy[[0, -1], :] = False
    dx = np.zeros((ny, nx + 1))
    dx[:, 1:-1] = np.diff(rho, axis=1)
    dy = np.zeros((ny + 1, nx))
    dy[1:-1, :] = np.diff(rho, axis=0)
    sx = 0.5 * limiter(dx[:, :-1] * ox[:, :-1], dx[:, 1:] * ox[:, 1:])  # half slopes
    sy = 0.5 * limiter(dy[:-1] * oy[:-1], dy[1:] * oy[1:])
    # half step of each cell with its own face values rho +- s
    flux_out = (u[:, 1:] * (rho + sx) - u[:, :-1] * (rho - sx) + v[1:] * (rho + sy) - v[:-1] * (rho - sy))
    q = rho - 0.5 * lam * flux_out
    c0 = 1.0 - 0.5 * lam * (u[:, 1:] - u[:, :-1] + v[1:] - v[:-1])
    sigma = lam * (np.maximum(u[:, 1:], 0) - np.minimum(u[:, :-1], 0) + np.maximum(v[1:], 0) - np.minimum(v[:-1], 0))
    kappa = np.where(sigma > 0, 1.0 / np.where(sigma > 0, sigma, 1.0), 2.0)
    pad = np.pad(rho, 1, mode="edge")
    nbrs = [rho, pad[1:-1, :-2], pad[1:-1, 2:], pad[:-2, 1:-1], pad[2:, 1:-1]]
    lo = np.minimum.reduce(nbrs) * np.clip(c0, 0.0, 1.0)
    hi = np.minimum(np.maximum.reduce(nbrs) * np.maximum(c0, 1.0), kappa * rho)

    def face(e):
        return np.minimum(np.maximum(e, lo), hi)

    eR, eL, eT, eB = face(q + sx), face(q - sx), face(q + sy), face(q - sy)
    fx = np.zeros((ny, nx + 1))
    fx[:, 1:-1] = np.maximum(u[:, 1:-1], 0) * eR[:, :-1] + np.minimum(u[:, 1:-1], 0) * eL[:, 1:]
    fy = np.zeros((ny + 1, nx))
    fy[1:-1] = np.maximum(v[1:-1], 0) * eT[:-1] + np.minimum(v[1:-1], 0) * eB[1:]
    return rho - lam * (fx[:, 1:] - fx[:, :-1] + fy[1:] - fy[:-1])


def _random_case(rng, ny, nx, *, divergence_free=False, closed=0.2):
    if divergence_free:  # from a stream function on the nodes: discrete div u = 0 in every cell
        psi = rng.normal(size=(ny + 1, nx + 1))
        psi[[0, -1], :] = 0.0
        psi[:, [0, -1]] = 0.0
        ux = psi[1:, :] - psi[:-1, :]
        uy = psi[:, :-1] - psi[:, 1:]
    else:
        ux = rng.normal(size=(ny, nx + 1))
        uy = rng.normal(size=(ny + 1, nx))
        ux[:, [0, -1]] = 0.0
        uy[[0, -1], :] = 0.0
    open_x = rng.random((ny, nx + 1)) >= closed
    open_y = rng.random((ny + 1, nx)) >= closed
    rho = rng.random((ny, nx)) ** rng.choice([1, 4])
    rho[rng.random((ny, nx)) < 0.2] = 0.0  # empty cells next to full ones
    return rho, ux, uy, open_x, open_y


@pytest.mark.parametrize("limiter", list(tr.LIMITERS.values()), ids=list(tr.LIMITERS))
def test_fast_limiter_kernels_equal_the_limiters(limiter, rng):
    a = rng.normal(size=(7, 300))
    b = rng.normal(size=(7, 300))
    a[:, :50] = 0.0
    b[:, 40:60] = 0.0
    b[:, 100:120] = a[:, 100:120]
    b[:, 120:140] = -a[:, 120:140]
    out, t1, t2 = (np.full(a.shape, np.nan) for _ in range(3))
    limiters.limiter_kernel(limiter)(a, b, out, t1, t2)
    np.testing.assert_allclose(out, limiter(a, b), rtol=1e-15, atol=0)


@pytest.mark.parametrize("block", [1 << 15, 40, 1])
def test_muscl_equals_the_plain_reference_step(block, rng, monkeypatch):
    monkeypatch.setattr(hancock, "_BLOCK_CELLS", block)  # blocks of 4 rows with 40 and 1: every edge case of a block
    for ny, nx in [(1, 9), (9, 1), (2, 2), (11, 13), (30, 7)]:
        rho, ux, uy, open_x, open_y = _random_case(rng, ny, nx)
        for limiter in tr.LIMITERS.values():
            scheme = tr.make_muscl(limiter)
            for factor in (0.5, 2.0):  # the stable step and a step four times too long
                dt = tr.stable_dt(ux, uy, 0.3, cfl=1.0, cfl_factor=factor)
                ours = scheme(rho, ux, uy, dt, 0.3, open_x=open_x, open_y=open_y)
                ref = _reference_hancock(rho, ux, uy, dt, 0.3, open_x=open_x, open_y=open_y, limiter=limiter)
                np.testing.assert_allclose(ours, ref, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("limiter", list(tr.LIMITERS.values()), ids=list(tr.LIMITERS))
def test_muscl_is_positive_and_conservative_on_random_data(limiter, rng):
    scheme = tr.make_muscl(limiter)
    for trial in range(60):
        ny, nx = rng.integers(1, 16, size=2)
        rho, ux, uy, open_x, open_y = _random_case(rng, ny, nx)
        # the stable step, and (the cap of the face values) any longer step too
        for factor in (scheme.cfl_factor, 1.0, 10.0):
            dt = tr.stable_dt(ux, uy, 0.5, cfl=1.0, cfl_factor=factor)
            new = scheme(rho, ux, uy, dt, 0.5, open_x=open_x, open_y=open_y)
            scale = max(rho.max(), 1e-300)
            assert new.min() >= -1e-15 * scale, (trial, factor, new.min())
            assert abs(new.sum() - rho.sum()) <= 1e-14 * max(rho.sum(), 1.0)


@pytest.mark.parametrize("limiter", list(tr.LIMITERS.values()), ids=list(tr.LIMITERS))
def test_muscl_keeps_the_maximum_principle_without_compression(limiter, rng):
    """Divergence-free flow transports densities: no new maxima or minima at the stable step."""
    scheme = tr.make_muscl(limiter)
    for _ in range(60):
        ny, nx = rng.integers(1, 16, size=2)
        rho, ux, uy, open_x, open_y = _random_case(rng, ny, nx, divergence_free=True)
        dt = tr.stable_dt(ux, uy, 1.0, cfl=1.0, cfl_factor=scheme.cfl_factor)
        if not np.isfinite(dt):
            continue
        new = scheme(rho, ux, uy, dt, 1.0, open_x=open_x, open_y=open_y)
        assert new.max() <= rho.max() * (1 + 1e-14)
        assert new.min() >= rho.min() - 1e-15 * rho.max()


def test_muscl_with_a_zero_limiter_is_upwind(rng):
    """Without slopes the face values are the cell values (where the flow neither compresses nor expands)."""
    def zero(a, b):
        return np.zeros(np.broadcast(a, b).shape)

    scheme = tr.make_muscl(zero)
    for _ in range(20):
        ny, nx = rng.integers(1, 16, size=2)
        rho, ux, uy, open_x, open_y = _random_case(rng, ny, nx, divergence_free=True, closed=0.0)
        dt = tr.stable_dt(ux, uy, 0.25, cfl=1.0, cfl_factor=scheme.cfl_factor)
        if not np.isfinite(dt):
            continue
        np.testing.assert_allclose(scheme(rho, ux, uy, dt, 0.25, open_x=open_x, open_y=open_y),
                                   tr.upwind(rho, ux, uy, dt, 0.25), rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("axis", [0, 1])
def test_muscl_uses_zero_slopes_next_to_closed_faces(axis):
    """Flow to +x through a closed face with velocity (an exit face): no slope looks across it."""
    rho = np.array([[0.5, 1.0, 2.0, 3.0, 3.5, 4.0]])
    ux = np.zeros((1, 7))
    ux[0, 1:-1] = 1.0
    uy = np.zeros((2, 6))
    open_x = np.zeros((1, 7), bool)
    open_x[0, 1:-1] = True
    open_y = np.zeros((2, 6), bool)

    def step(r, op):
        if axis == 1:
            return tr.muscl(r, ux, uy, 0.25, 1.0, open_x=op, open_y=open_y)
        t = np.ascontiguousarray  # the same problem along y: x-faces become y-faces
        return tr.muscl(t(r.T), t(uy.T), t(ux.T), 0.25, 1.0, open_x=t(open_y.T), open_y=t(op.T)).T

    closed = open_x.copy()
    closed[0, 3] = False  # between cells 2 and 3
    a = step(rho, closed)
    other = rho.copy()
    other[0, 3:] = [2.5, 2.6, 2.7]  # still >= rho[2]: the bounds of the face values do not move
    b = step(other, closed)
    np.testing.assert_array_equal(a[0, :3], b[0, :3])  # nothing upstream sees the cells across
    # cell 2 sends u * rho_2 (zero slope): its change is inflow - outflow with outflow exactly 0.25 * 2
    inflow = a[0, 2] - rho[0, 2] + 0.25 * 2.0
    assert inflow > 0.25 * 1.0  # cell 1 sends a second-order (larger) face value
    # cell 3 has a zero slope too (its backward difference crosses the face): it gets and sends u * rho
    np.testing.assert_allclose(a[0, 3], rho[0, 3] + 0.25 * 2.0 - 0.25 * 3.0, rtol=1e-15)
    # with the face open, the slope of cell 2 sees cell 3
    assert step(rho, open_x)[0, 2] != a[0, 2]


def _bump_1d(scheme, n, *, variable, T=0.25):
    """A Gaussian bump advected to the right on [0, 1]: L1 error of the cell averages at time T."""
    h = 1.0 / n
    xf = np.arange(n + 1) * h
    speed = (lambda x: 1.0 + 0.5 * np.sin(2 * np.pi * x)) if variable else (lambda x: np.ones_like(x))
    ux = np.zeros((1, n + 1))
    ux[0, 1:-1] = speed(xf[1:-1])
    uy = np.zeros((2, n))
    dt = tr.stable_dt(ux, uy, h, cfl=0.9, cfl_factor=scheme.cfl_factor)
    steps = int(np.ceil(T / dt))
    dt = T / steps
    bump = lambda x: np.exp(-((x - 0.3) / 0.08) ** 2)  # noqa: E731
    gx, gw = np.polynomial.legendre.leggauss(6)
    xs = (np.arange(n)[:, None] + 0.5 + 0.5 * gx[None, :]) * h  # quadrature points of each cell
    rho = (bump(xs) @ (0.5 * gw))[None, :]
    for _ in range(steps):
        rho = scheme(rho, ux, uy, dt, h, open_x=ux != 0, open_y=np.zeros((2, n), bool))
    # exact: u rho is constant along dx/dt = u; the foot by RK4 backwards in time
    X, k = xs.copy(), 200
    for _ in range(k):
        d = -T / k
        k1 = speed(X); k2 = speed(X + 0.5 * d * k1); k3 = speed(X + 0.5 * d * k2); k4 = speed(X + d * k3)  # noqa: E702
        X = X + d / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    exact = (bump(X) * speed(X) / speed(xs)) @ (0.5 * gw)
    return np.sum(np.abs(rho[0] - exact)) * h


@pytest.mark.parametrize("variable", [False, True], ids=["constant", "variable"])
@pytest.mark.parametrize("limiter", [tr.mc, tr.vanleer], ids=["mc", "vanleer"])
def test_muscl_hancock_is_second_order_in_1d(limiter, variable):
    """Smooth bump, constant and varying speed: L1 order about 2 (the div u term of the predictor)."""
    scheme = tr.make_muscl(limiter)
    rk2 = tr.make_muscl(limiter, integrator=tr.Integrator.SSP_RK2)
    errs = [_bump_1d(scheme, n, variable=variable) for n in (100, 200, 400)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 1.8), orders
    assert errs[-1] <= 1.1 * _bump_1d(rk2, 400, variable=variable)


def _bump_2d(scheme, n, angle=0.6, T=0.25):
    h = 1.0 / n
    c, s = np.cos(angle), np.sin(angle)
    ux = np.zeros((n, n + 1))
    ux[:, 1:-1] = c
    uy = np.zeros((n + 1, n))
    uy[1:-1, :] = s
    x = (np.arange(n) + 0.5) * h
    X, Y = np.meshgrid(x, x)
    bump = lambda X, Y: np.exp(-((X - 0.3) ** 2 + (Y - 0.3) ** 2) / 0.1**2)  # noqa: E731
    dt = tr.stable_dt(ux, uy, h, cfl=1.0, cfl_factor=0.5)
    steps = int(np.ceil(T / dt))
    dt = T / steps
    rho = bump(X, Y)
    for _ in range(steps):
        rho = scheme(rho, ux, uy, dt, h, open_x=ux != 0, open_y=uy != 0)
    return np.sum(np.abs(rho - bump(X - c * T, Y - s * T))) * h * h


def test_muscl_hancock_is_second_order_in_oblique_flow():
    """Flow at 34 degrees to the grid: the transverse terms of the predictor keep the unsplit step second order."""
    scheme = tr.make_muscl(tr.mc)
    errs = [_bump_2d(scheme, n) for n in (50, 100, 200)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 1.8), orders
    assert errs[-1] <= _bump_2d(tr.make_muscl(tr.mc, integrator=tr.Integrator.SSP_RK2), 200)


def test_ssp_rk2_integrator_is_the_two_stage_scheme(rng):
    rho, ux, uy, open_x, open_y = _random_case(rng, 8, 11)
    dt = tr.stable_dt(ux, uy, 1.0, cfl=1.0, cfl_factor=0.5)
    scheme = tr.make_muscl(tr.vanleer, integrator=tr.Integrator.SSP_RK2)
    assert scheme.__name__ == "muscl_vanleer_ssp_rk2" and scheme.cfl_factor == 0.5

    def rate(r):
        return tr.divergence(*tr.muscl_fluxes(r, ux, uy, open_x=open_x, open_y=open_y, limiter=tr.vanleer), 1.0)

    r1 = rho - dt * rate(rho)
    np.testing.assert_array_equal(scheme(rho, ux, uy, dt, 1.0, open_x=open_x, open_y=open_y),
                                  0.5 * rho + 0.5 * (r1 - dt * rate(r1)))
    with pytest.raises(TypeError, match="Integrator"):
        tr.make_muscl(tr.minmod, integrator="ssp_rk2")


def test_default_muscl_scheme():
    assert tr.muscl.__name__ == "muscl_minmod" and tr.muscl.cfl_factor == 0.5
    assert tr.muscl.integrator is tr.Integrator.HANCOCK
    assert tr.make_muscl(tr.superbee).__name__ == "muscl_superbee"


def test_muscl_coefficient_cache_follows_the_arrays(rng):
    """Cached per velocity field: other arrays (even of the same shape, or at the same address) are not stale.

    The cache is the numpy step's (limiters without a compiled kernel); the compiled kernels keep none.
    """
    import gc

    rho, ux, uy, open_x, open_y = _random_case(rng, 6, 7)
    dt = tr.stable_dt(ux, uy, 1.0, cfl=1.0, cfl_factor=0.5)
    numpy_muscl = hancock.numpy_hancock(tr.minmod)

    def both(ux, uy, open_x, open_y, dt):
        ours = numpy_muscl(rho, ux, uy, dt, 1.0, open_x=open_x, open_y=open_y)
        ref = _reference_hancock(rho, ux, uy, dt, 1.0, open_x=open_x, open_y=open_y, limiter=tr.minmod)
        np.testing.assert_allclose(ours, ref, rtol=1e-13, atol=1e-15)

    both(ux, uy, open_x, open_y, dt)
    both(ux, uy, open_x, open_y, 0.5 * dt)  # a halved step
    both(-ux, uy, open_x, open_y, dt)  # new arrays
    both(ux, uy, ~open_x, open_y, dt)
    for _ in range(3):  # arrays freed and new ones made, maybe at the same addresses
        both(ux * rng.uniform(0.5, 1.0), uy * rng.uniform(0.5, 1.0), open_x.copy(), open_y.copy(), dt)
        gc.collect()
    key = tuple(id(a) for a in (ux, uy, open_x, open_y))
    assert key in hancock._cache
    del ux
    gc.collect()
    hancock._geometry(*(np.zeros((1, 2)), np.zeros((2, 1)), np.zeros((1, 2), bool), np.zeros((2, 1), bool)))
    assert key not in hancock._cache  # released with the arrays
    assert len(hancock._cache) <= hancock._CACHE_SIZE
