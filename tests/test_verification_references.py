"""Invariant checks of the exact / semi-exact references in ``crowdfv.verification``.

The references are tested against properties they must have, not against themselves:
mass conservation by quadrature of the density profiles, the paper's discrete recurrence
versus the continuous front, first integrals of the annulus ODE, continuity across phase
switches, closed forms of sub-cases, limits, scalings, and metric properties of W1.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import wasserstein_distance

from crowdfv import verification as v

GX, GW = np.polynomial.legendre.leggauss(16)


def piecewise_quad(f, breaks):
    """Gauss-Legendre on each piece between sorted break points (exact for the linear
    pieces ``r * rho`` of these profiles, so any error is the profile's)."""
    pts = np.unique(np.asarray(breaks, dtype=float))
    total = 0.0
    for lo, hi in zip(pts[:-1], pts[1:]):
        x = 0.5 * (hi - lo) * GX + 0.5 * (hi + lo)
        total += 0.5 * (hi - lo) * float(np.sum(GW * f(x)))
    return total


# ---------------------------------------------------------------------------
# 1D wall
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("rho0, rho_max, speed", [(0.5, 1.0, 1.0), (1.3, 4.0, 1.4), (0.05, 1.0, 0.7)])
def test_wall_mass_conserved_by_quadrature(rho0, rho_max, speed):
    length = 3.0
    for t in [0.0, 0.3, 1.0, 2.0, 2.9, 5.0, 50.0]:
        b = float(v.wall_front(t, rho0=rho0, speed=speed, rho_max=rho_max, length=length))
        dens = lambda x: v.wall_density(x, t, rho0=rho0, length=length, speed=speed, rho_max=rho_max)  # noqa: B023 - used within this iteration
        m = piecewise_quad(dens, [0.0, min(speed * t, length), length - b, length])
        assert m == pytest.approx(rho0 * length, rel=1e-13)


def test_wall_front_formula_cap_and_limits():
    t = np.linspace(0.0, 10.0, 101)
    b = v.wall_front(t, rho0=0.25, length=2.0)
    free = 0.25 * t / 0.75
    np.testing.assert_allclose(b, np.minimum(free, 0.5))
    # cap is reached exactly when the rear edge meets the layer: b + t = length
    t_cap = 2.0 * 0.75
    assert float(v.wall_front(t_cap, rho0=0.25, length=2.0)) + t_cap == pytest.approx(2.0)
    assert np.all(np.diff(b) >= 0)
    # rho0 -> 0: no layer; rho0 = rho_max: packed from the start
    assert float(v.wall_front(5.0, rho0=1e-12, length=2.0)) < 1e-10
    np.testing.assert_allclose(v.wall_front([0.0, 1.0], rho0=2.0, rho_max=2.0, length=3.0), 3.0)
    with pytest.raises(ValueError):
        v.wall_front(1.0, rho0=1.0)
    with pytest.raises(ValueError):
        v.wall_front(1.0, rho0=1.5)
    # general units: same as the normalised problem in speed * t
    np.testing.assert_allclose(v.wall_front(t, rho0=1.0, rho_max=4.0, speed=2.0, length=2.0),
                               v.wall_front(2.0 * t, rho0=0.25, length=2.0))


# ---------------------------------------------------------------------------
# disk, no exit
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("rho0, rho_max, speed", [(0.4, 1.0, 1.0), (2.0, 5.0, 1.3), (0.01, 1.0, 1.0)])
def test_disk_mass_conserved_by_quadrature(rho0, rho_max, speed):
    R = 10.0
    m0 = v.exact_mass_disk(rho0=rho0, radius=R)
    for t in [0.0, 1.0, 3.0, 6.0, 7.0, 20.0]:
        b = float(v.disk_front(t, rho0=rho0, radius=R, speed=speed, rho_max=rho_max))
        f = lambda r: 2 * np.pi * r * v.disk_density(r, t, rho0=rho0, radius=R, speed=speed, rho_max=rho_max)  # noqa: B023 - used within this iteration
        m = piecewise_quad(f, [0.0, b, max(b, min(R - speed * t, R)), R])
        assert m == pytest.approx(m0, rel=1e-12)
        cm = v.disk_cumulative_mass([R], t, rho0=rho0, radius=R, speed=speed, rho_max=rho_max)[0]
        assert cm == pytest.approx(m0, rel=1e-12)
        # cumulative mass is the integral of the density
        r_mid = 0.5 * (b + R)
        part = piecewise_quad(f, [0.0, min(b, r_mid), min(max(b, min(R - speed * t, R)), r_mid), r_mid])
        cmid = v.disk_cumulative_mass([r_mid], t, rho0=rho0, radius=R, speed=speed, rho_max=rho_max)[0]
        assert cmid == pytest.approx(part, rel=1e-12, abs=1e-12 * m0)


def test_disk_front_continuous_and_capped():
    R, rho0 = 10.0, 0.4
    q = math.sqrt(rho0)
    t_cap = R * (1 - q)  # b + t = R
    eps = 1e-9
    b_lo, b_hi = v.disk_front([t_cap - eps, t_cap + eps], rho0=rho0, radius=R)
    assert b_hi - b_lo < 1e-8
    assert b_hi == pytest.approx(q * R)
    b = v.disk_front(np.linspace(0, 30, 301), rho0=rho0, radius=R)
    assert np.all(np.diff(b) >= 0) and b.max() == pytest.approx(q * R)
    np.testing.assert_allclose(v.disk_front([0.0, 3.0], rho0=1.0, radius=R), R)
    assert float(v.disk_front(5.0, rho0=1e-14, radius=R)) < 1e-6


@pytest.mark.parametrize("rho0, tau, speed", [(0.4, 0.01, 1.0), (0.25, 0.37, 1.0), (0.81, 0.05, 2.0), (0.04, 0.2, 0.5)])
def test_disk_recurrence_is_exact_at_steps(rho0, tau, speed):
    R = 10.0
    k = np.arange(0, int(2 * R / (speed * tau)) + 2)  # beyond the time everyone is packed
    b_k = v.disk_recurrence(k, tau=tau, rho0=rho0, radius=R, speed=speed)
    np.testing.assert_allclose(b_k, v.disk_front(k * tau, rho0=rho0, radius=R, speed=speed),
                               rtol=1e-12, atol=1e-12)
    # the paper reads the recurrence as a midpoint scheme for b' = F(b, t)
    T = speed * k * tau
    un = b_k + T < R
    F = lambda b, t: rho0 * (b + t) / (b - rho0 * (b + t))
    j = np.nonzero(un[1:] & un[:-1])[0] + 1
    j = j[j >= 1]
    lhs = (b_k[j] - b_k[j - 1]) / (speed * tau)
    rhs = F(0.5 * (b_k[j] + b_k[j - 1]), 0.5 * (T[j] + T[j - 1]))
    np.testing.assert_allclose(lhs, rhs, rtol=1e-9)


# ---------------------------------------------------------------------------
# annulus / wedge with exit
# ---------------------------------------------------------------------------
@functools.cache
def _cached(items):
    return v.annulus_solution([0.0], **dict(items))


def solved(case):
    """One ODE solve per case; other times through the dense output ``sol.at``."""
    return _cached(tuple(sorted(case.items())))


CASES = [
    dict(rho0=0.5, a=0.2, radius=1.0),  # NOTES prototype case
    dict(rho0=0.4, a=1.0, radius=10.0),  # paper's figure
    dict(rho0=1.0, a=1.0, radius=10.0),  # paper's saturated test
    dict(rho0=2.0, a=0.5, radius=3.0, rho_max=5.0, speed=1.3),  # general units
    dict(rho0=0.97, a=0.3, radius=2.0, half_angle=math.pi / 6),  # funnel
]


@pytest.mark.parametrize("case", CASES)
def test_annulus_mass_balance_and_monotone_evacuation(case):
    sol = solved(case)
    t = np.linspace(0.0, 1.05 * sol.t_empty, 400)
    assert np.max(np.abs(sol.mass_balance_residual(t))) < 1e-8
    _, evac, _ = sol.at(t)
    assert evac[0] == 0.0
    assert np.all(np.diff(evac) >= -1e-12 * sol.initial_mass)
    assert np.all(evac <= sol.initial_mass)
    _, e_end, q_end = sol.at([sol.t_empty, 1.01 * sol.t_empty])
    np.testing.assert_allclose(e_end, sol.initial_mass, rtol=1e-8)
    assert q_end[1] == 0.0
    hw = case.get("half_angle", math.pi)
    m0 = v.exact_mass_annulus(rho0=case["rho0"], a=case["a"], radius=case["radius"], half_angle=hw)
    assert sol.initial_mass == pytest.approx(m0, rel=1e-14)


@pytest.mark.parametrize("case", CASES[:2] + CASES[3:4])
def test_annulus_density_quadrature_plus_evacuated_is_initial_mass(case):
    sol0 = solved(case)
    a, R, s = case["a"], case["radius"], case.get("speed", 1.0)
    for t in np.linspace(0.0, sol0.t_empty, 9):
        b = float(sol0.at(t)[0])
        f = lambda r: 2 * np.pi * r * sol0.density(r, t)  # noqa: B023 - used within this iteration
        m = piecewise_quad(f, [a, b, max(b, min(R - s * t, R)), R])
        e = float(sol0.at(t)[1])
        assert m + e == pytest.approx(sol0.initial_mass, rel=1e-8)
        assert float(sol0.cumulative_mass(R, t)) == pytest.approx(m, rel=1e-12, abs=1e-14)


def test_annulus_normalised_mass_balance_identity():
    """The brief's form: (b^2 - a^2) - r0 (b + t)^2 = -r0 a^2 - E/pi during phase (ii)."""
    rho0, a, R = 0.4, 1.0, 10.0
    sol = solved(CASES[1])
    t = np.linspace(sol.t0, sol.t_packed, 200)
    b, E, _ = sol.at(t)
    lhs = (b**2 - a**2) - rho0 * (b + t) ** 2
    rhs = -rho0 * a**2 - E / np.pi
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-8 * rho0 * R**2)


@pytest.mark.parametrize("case", CASES)
def test_annulus_phases_continuous(case):
    sol = solved(case)
    eps = 1e-9 * max(sol.t_empty, 1.0)
    for ts in [sol.t0, sol.t_packed]:
        if not (0 < ts < sol.t_empty):
            continue
        b, e, q = sol.at([ts - eps, ts + eps])
        assert abs(b[1] - b[0]) < 1e-6 * case["radius"]
        assert abs(e[1] - e[0]) < 1e-6 * sol.initial_mass
        assert q[1] == pytest.approx(q[0], rel=1e-4)  # outflow is continuous too
    # outflow is dE/dt
    t = np.linspace(0.02, 0.98, 11) * sol.t_empty
    h = 1e-6 * sol.t_empty
    _, ep, q = sol.at(t + h)
    _, em, _ = sol.at(t - h)
    _, _, q = sol.at(t)
    np.testing.assert_allclose((ep - em) / (2 * h), q, rtol=1e-5)


def test_annulus_free_phase_and_initial_slope():
    rho0, a, R = 0.5, 0.2, 1.0
    sol = v.annulus_solution(np.linspace(0, 0.2, 21), rho0=rho0, a=a, radius=R)
    assert sol.t0 == pytest.approx(a * (1 / rho0 - 1))
    np.testing.assert_allclose(sol.evacuated, np.pi * rho0 * ((a + sol.t) ** 2 - a**2), rtol=1e-14)
    np.testing.assert_allclose(sol.front, a)
    np.testing.assert_allclose(sol.outflow_ratio, rho0 * (1 + sol.t / a), rtol=1e-14)
    # slope b'(t0+) from the linearised Phi: (1-r0) beta^2 + (1/2 - 2 r0) beta - r0 = 0
    c, p = 1 - rho0, 0.5 - 2 * rho0
    beta = (-p + math.sqrt(p * p + 4 * c * rho0)) / (2 * c)
    h = 1e-4
    b1, b2 = sol.at([sol.t0 + h, sol.t0 + 2 * h])[0]
    assert (4 * (b1 - a) - (b2 - a)) / (2 * h) == pytest.approx(beta, rel=1e-5)  # Richardson
    # and it is the limit of the paper's Phi along the trajectory
    t = sol.t0 + 1e-3
    b = float(sol.at(t)[0])
    rf = rho0 * (1 + t / b)
    phi = (rf - (b - a) / (b * math.log(b / a))) / (1 - rf)
    assert (float(sol.at(t + 1e-7)[0]) - float(sol.at(t - 1e-7)[0])) / 2e-7 == pytest.approx(phi, rel=1e-6)


@pytest.mark.parametrize("case", CASES)
def test_annulus_packed_phase_closed_form(case):
    sol = solved(case)
    a, s = case["a"], case.get("speed", 1.0)
    b_p = float(sol.at(sol.t_packed)[0])
    t_left = v.packed_ring_emptying_time(a=a, b=b_p, speed=s)
    assert sol.t_packed + t_left == pytest.approx(sol.t_empty, rel=1e-9)
    # along phase (iii): t_empty - t = T(b(t))
    for t in np.linspace(sol.t_packed, sol.t_empty, 7)[1:-1]:
        b = float(sol.at(t)[0])
        assert sol.t_empty - t == pytest.approx(v.packed_ring_emptying_time(a=a, b=b, speed=s), rel=1e-7)
    if case["rho0"] == case.get("rho_max", 1.0):
        assert sol.t0 == 0.0 and sol.front[0] == case["radius"]
        assert sol.t_empty == pytest.approx(v.packed_ring_emptying_time(a=a, b=case["radius"], speed=s), rel=1e-9)


def test_annulus_limits():
    a, R = 0.2, 1.0
    # rho0 <= a/R: the crowd is gone before congestion, E is the free-flow parabola
    for rho0 in [1e-6, 0.1, 0.2]:
        t = np.linspace(0, 1.0, 51)
        sol = v.annulus_solution(t, rho0=rho0, a=a, radius=R)
        assert math.isinf(sol.t0) and math.isnan(sol.t_packed)
        assert sol.t_empty == pytest.approx(R - a)
        tt = np.minimum(t, R - a)
        np.testing.assert_allclose(sol.evacuated_fraction, ((a + tt) ** 2 - a**2) / (R**2 - a**2), rtol=1e-12)
        assert np.all(sol.outflow_ratio <= 1.0 + 1e-12)
    # continuity in rho0 at the onset threshold a/R and at saturation
    lo = v.annulus_solution([0.0], rho0=a / R + 1e-9, a=a, radius=R)
    assert lo.t_empty == pytest.approx(R - a, rel=1e-6)
    hi = v.annulus_solution([0.0], rho0=1 - 1e-9, a=a, radius=R)
    sat = v.annulus_solution([0.0], rho0=1.0, a=a, radius=R)
    assert hi.t_empty == pytest.approx(sat.t_empty, rel=1e-6)


def test_annulus_units_and_wedge_scaling():
    a, R = 0.5, 3.0
    t = np.linspace(0.0, 4.0, 41)
    ref = v.annulus_solution(1.3 * t, rho0=0.4, a=a, radius=R)
    gen = v.annulus_solution(t, rho0=2.0, rho_max=5.0, speed=1.3, a=a, radius=R)
    np.testing.assert_allclose(gen.front, ref.front, rtol=1e-12)
    np.testing.assert_allclose(gen.evacuated, 5.0 * ref.evacuated, rtol=1e-12)
    np.testing.assert_allclose(gen.outflow, 5.0 * 1.3 * ref.outflow, rtol=1e-12)
    assert gen.t_empty * 1.3 == pytest.approx(ref.t_empty, rel=1e-12)
    alpha = math.pi / 5
    w = v.annulus_sector(t, rho0=2.0, rho_max=5.0, speed=1.3, a=a, radius=R, half_angle=alpha)
    np.testing.assert_allclose(w.evacuated, gen.evacuated * alpha / math.pi, rtol=1e-12)
    np.testing.assert_allclose(w.evacuated_fraction, gen.evacuated_fraction, rtol=1e-12)
    np.testing.assert_allclose(w.outflow_ratio, gen.outflow_ratio, rtol=1e-12)
    assert w.door_width == pytest.approx(2 * alpha * a)
    assert w.door_bound_flow == pytest.approx(2 * alpha * a * 5.0 * 1.3)


@pytest.mark.parametrize("half_angle", [math.pi, math.pi / 8])
def test_annulus_outflow_exceeds_door_bound_when_packed(half_angle):
    sol = v.annulus_solution(np.linspace(0, 30, 3001), rho0=0.4, a=1.0, radius=10.0, half_angle=half_angle)
    packed = (sol.t > sol.t0 + 1e-6) & (sol.t < sol.t_empty - 1e-6)
    assert np.all(sol.outflow_ratio[packed] > 1.0)
    free = sol.t < sol.t0
    assert np.all(sol.outflow_ratio[free] < 1.0)
    # the ratio is the logarithmic mean over a: (b - a) / (a ln(b/a))
    b = sol.front[packed]
    np.testing.assert_allclose(sol.outflow_ratio[packed], (b - 1.0) / np.log(b), rtol=1e-9)
    assert sol.outflow_ratio.max() > 2.0


def test_logarithmic_mean_accuracy():
    a = 0.7
    for d in [1e-12, 1e-8, 1e-4, 9.99e-4, 1.001e-3, 0.3, 5.0]:
        b = a * (1 + d)
        exact = a * d / math.log1p(d) if d > 1e-3 else a * (1 + d / 2 - d * d / 12 + d**3 / 24)
        assert float(v.logarithmic_mean(a, b)) == pytest.approx(exact, rel=1e-13)
    assert float(v.logarithmic_mean(a, a)) == a


# ---------------------------------------------------------------------------
# discrete minimizing movement with exit (r_e recurrence)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("rho0, a, R, T", [(1.0, 1.0, 10.0, 1.0), (0.5, 0.2, 1.0, 0.6)])
def test_annulus_recurrence_converges_order_one(rho0, a, R, T):
    ref = solved(dict(rho0=rho0, a=a, radius=R)).at([T])[0]
    errs = []
    for tau in [0.05, 0.025, 0.0125]:
        rec = v.annulus_recurrence(int(round(T / tau)), tau=tau, rho0=rho0, a=a, radius=R)
        errs.append(abs(rec.front[-1] - ref[0]))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 0.8) and np.all(orders < 1.2)
    assert errs[-1] < 0.01 * R


def test_annulus_recurrence_mass_and_free_phase():
    rho0, a, R, tau = 0.4, 1.0, 10.0, 0.05
    rec = v.annulus_recurrence(300, tau=tau, rho0=rho0, a=a, radius=R)
    ref = v.annulus_solution(rec.t, rho0=rho0, a=a, radius=R)
    m0 = ref.initial_mass
    k_free = rec.t < ref.t0 - tau
    # before congestion the scheme is the exact free transport
    np.testing.assert_allclose(rec.front[k_free], a)
    np.testing.assert_allclose(rec.evacuated[k_free], ref.evacuated[k_free], rtol=1e-12, atol=1e-12)
    # discrete mass balance: packed ring + free crowd + evacuated = initial
    for k in range(0, 301, 25):
        t, b = rec.t[k], rec.front[k]
        free = rho0 * (R**2 - (b + t) ** 2) if b < R - t else 0.0  # rear edge R - t moved from R
        rem = np.pi * ((b**2 - a**2) + free)
        assert rem + rec.evacuated[k] == pytest.approx(m0, rel=1e-10)
    assert np.all(np.diff(rec.evacuated) >= 0)
    assert rec.evacuated[-1] == pytest.approx(m0, rel=1e-10)  # t = 15 > t_empty
    assert np.max(np.abs(rec.front - ref.front)) < 4 * tau  # O(tau), worst at the phase switches


# ---------------------------------------------------------------------------
# straight corridor
# ---------------------------------------------------------------------------
def test_corridor_block():
    kw = dict(rho0=1.5, x_start=1.0, x_end=4.0, exit_x=6.0, width=2.0, speed=1.2, rho_max=5.0)
    t = np.linspace(0, 10, 100001)
    e = v.corridor_evacuated(t, **kw)
    q = v.corridor_outflow(t, **kw)
    total = 2.0 * 1.5 * 3.0
    assert e[0] == 0 and e[-1] == pytest.approx(total)
    assert np.all(np.diff(e) >= 0)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (q[1:] + q[:-1]) * np.diff(t))])
    np.testing.assert_allclose(cum, e, atol=1e-3 * total)
    assert q.max() == pytest.approx(2.0 * 1.5 * 1.2)
    assert np.count_nonzero(q) * (t[1] - t[0]) == pytest.approx(3.0 / 1.2, rel=1e-3)
    packed = v.corridor_outflow([3.0], **{**kw, "rho0": 5.0})
    assert packed[0] == pytest.approx(v.door_bound_flow(door_width=2.0, speed=1.2, rho_max=5.0))
    with pytest.raises(ValueError):
        v.corridor_evacuated(1.0, **{**kw, "exit_x": 3.0})


# ---------------------------------------------------------------------------
# radial comparison tools
# ---------------------------------------------------------------------------
def test_radial_w1_identity_shift_and_scipy():
    rng = np.random.default_rng(1)
    r = rng.uniform(0, 5, 40)
    m = rng.uniform(0, 2, 40)
    assert v.radial_w1(r, m, r, m) == 0.0
    assert v.radial_w1(r, m, r + 0.3, m) == pytest.approx(0.3 * m.sum(), rel=1e-12)
    assert v.radial_w1(r, m, r + 0.3, m, normalize=True) == pytest.approx(0.3, rel=1e-12)
    r2, m2 = rng.uniform(0, 5, 25), rng.uniform(0, 1, 25)
    ref = wasserstein_distance(r, r2, m, m2)
    assert v.radial_w1(r, m, r2, m2, normalize=True) == pytest.approx(ref, rel=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=6, max_size=6),
       st.lists(st.floats(0, 1), min_size=6, max_size=6),
       st.lists(st.floats(0, 1), min_size=6, max_size=6))
def test_radial_w1_binned_is_a_metric(ma, mb, mc):
    edges = np.linspace(0.0, 3.0, 7)
    ma, mb, mc = (np.array(x) + 1e-3 for x in (ma, mb, mc))
    ma, mb, mc = (x / x.sum() for x in (ma, mb, mc))
    d = v.radial_w1_binned
    assert d(edges, ma, ma) == 0.0
    assert d(edges, ma, mb) == pytest.approx(d(edges, mb, ma), rel=1e-12, abs=1e-15)
    assert d(edges, ma, mc) <= d(edges, ma, mb) + d(edges, mb, mc) + 1e-12
    # against a fine atomic discretisation of the uniform-in-r bins
    n = 400
    ra = np.concatenate([np.linspace(lo, hi, n, endpoint=False) + (hi - lo) / (2 * n)
                         for lo, hi in zip(edges[:-1], edges[1:])])
    w = lambda m: np.repeat(m / n, n)
    assert d(edges, ma, mb) == pytest.approx(v.radial_w1(ra, w(ma), ra, w(mb)), abs=1e-4)


def test_radial_w1_binned_shift():
    edges = np.linspace(0.0, 10.0, 101)
    m = np.zeros(100)
    m[10:30] = 1.0
    shifted = np.roll(m, 7)  # shift by 0.7
    assert v.radial_w1_binned(edges, m, shifted) == pytest.approx(0.7 * m.sum(), rel=1e-12)


def test_radial_profile_of_sampled_disk_density_is_w1_close_to_exact():
    R, rho0, t = 1.0, 0.36, 0.2
    h = 0.01
    c = np.arange(-1.1 + h / 2, 1.1, h)
    x, y = np.meshgrid(c, c, indexing="ij")
    rho = v.disk_density(np.hypot(x, y), t, rho0=rho0, radius=R)
    edges = np.linspace(0.0, 1.2, 61)
    m_sim = v.radial_profile(x, y, rho, center=(0.0, 0.0), edges=edges, cell_area=h * h)
    m_ex = np.diff(v.disk_cumulative_mass(edges, t, rho0=rho0, radius=R))
    m0 = v.exact_mass_disk(rho0=rho0, radius=R)
    assert m_sim.sum() == pytest.approx(m0, rel=2e-2)
    assert m_ex.sum() == pytest.approx(m0, rel=1e-12)
    w1 = v.radial_w1_binned(edges, m_sim, m_ex, normalize=True)
    assert w1 < 2 * h
    # a wrong front (the disk at another time) is clearly farther
    m_wrong = np.diff(v.disk_cumulative_mass(edges, 0.3, rho0=rho0, radius=R))
    assert v.radial_w1_binned(edges, m_wrong, m_ex, normalize=True) > 5 * w1
