"""Annulus with the exit on the inner circle (the paper's convergent corridor, section 5)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any
from collections.abc import Callable

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.special import spence

from ._common import _positive, _ratio, _time, _xlog_excess, _xlog_excess_scalar
from .metrics import l1_error, radial_front, radial_w1_error

__all__ = [
    "AnnulusRecurrence",
    "AnnulusSolution",
    "annulus_recurrence",
    "annulus_solution",
    "door_bound_flow",
    "exact_mass_annulus",
    "logarithmic_mean",
    "packed_ring_emptying_time",
]

_PHASE2_METHOD = "Radau"


def logarithmic_mean(a: Any, b: Any) -> np.ndarray:
    """Logarithmic mean ``(b - a) / ln(b / a)`` of positive numbers (``a`` when ``b = a``).

    In the packed ring ``a < r < b`` of the convergent corridor the radial velocity is
    ``-c / r`` with ``c = logarithmic_mean(a, b)`` (normalised units), so the outflow
    through the exit circle is ``2 pi rho_max speed c``.

    Parameters
    ----------
    a, b : array_like
        Positive radii.

    Returns
    -------
    numpy.ndarray
        The logarithmic mean, computed without cancellation when ``b`` is close to ``a``.

    Examples
    --------
    >>> print(round(float(logarithmic_mean(1.0, math.e)), 6))
    1.718282
    >>> print(float(logarithmic_mean(2.0, 2.0)))
    2.0
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return a * (1.0 + _xlog_excess((b - a) / a))


def door_bound_flow(*, door_width: float, speed: float = 1.0, rho_max: float = 1.0) -> float:
    """Upper bound ``door_width * rho_max * speed`` (persons/s) of a naive door-capacity model.

    The hard-congestion model is *not* capped by it: the pressure vanishes on the exit,
    so its gradient accelerates people through the door (see :class:`AnnulusSolution`,
    ``outflow_ratio``).

    Examples
    --------
    >>> print(round(door_bound_flow(door_width=1.2, speed=1.5, rho_max=4.0), 9))
    7.2
    """
    return float(door_width) * float(rho_max) * float(speed)


def exact_mass_annulus(*, rho0: float, a: float, radius: float, half_angle: float = math.pi) -> float:
    """Initial number of persons ``half_angle (R^2 - a^2) rho0`` of the uniform annulus/wedge.

    Examples
    --------
    >>> print(round(exact_mass_annulus(rho0=1.0, a=1.0, radius=2.0), 6))
    9.424778
    """
    return float(half_angle) * (float(radius) ** 2 - float(a) ** 2) * float(rho0)


def packed_ring_emptying_time(*, a: float, b: float, speed: float = 1.0) -> float:
    """Time for a fully packed ring ``[a, b]`` (nobody behind it) to leave through ``r = a``.

    Phase (iii) of the convergent corridor, ``b' = -s (b - a) / (b ln(b/a))``, separates:
    ``dt = -b ln(b/a) / (s (b - a)) db``. With ``u = b/a`` and scipy's
    ``spence(u) = int_1^u ln(v)/(1 - v) dv`` the integral is

    ``T(b) = a [u ln u - u + 1 - spence(u)] / s``.

    (Derived here, not in the paper; checked against the ODE in the tests.) For the
    paper's saturated test case (``rho0 = rho_max``) this is the total evacuation time.

    Examples
    --------
    >>> print(round(packed_ring_emptying_time(a=1.0, b=1.0), 12))
    0.0
    >>> print(round(packed_ring_emptying_time(a=1.0, b=1.0 + 1e-6), 9))
    1e-06
    """
    a = _positive("a", a)
    if b < a:
        raise ValueError("need b >= a")
    u = float(b) / a
    return a * (u * math.log(u) - u + 1.0 - float(spence(u))) / _positive("speed", speed)


@dataclass(frozen=True, eq=False)
class AnnulusSolution:
    """Semi-exact solution of the convergent corridor with exit (paper, section 5).

    Domain ``a <= r <= radius`` (a full annulus, or a wedge ``|theta| <= half_angle``),
    exit on ``r = a``, ``D(r) = r``, uniform initial density ``rho0``.

    Attributes
    ----------
    t : numpy.ndarray
        Times (s) at which the arrays are given.
    front : numpy.ndarray
        Outer radius ``b(t)`` (m) of the packed ring ``[a, b]``; ``a`` when there is none.
    evacuated : numpy.ndarray
        Persons ``E(t)`` who left through the exit (whole annulus or wedge).
    evacuated_fraction : numpy.ndarray
        ``E(t) / initial_mass``.
    outflow : numpy.ndarray
        ``dE/dt`` (persons/s).
    outflow_ratio : numpy.ndarray
        ``outflow / door_bound_flow``; above 1 whenever the packed ring exists.
    t0 : float
        Congestion onset ``a (1/r0 - 1) / speed`` (``inf`` if the crowd is gone before,
        i.e. ``r0 <= a/radius``; ``0`` if ``rho0 = rho_max``).
    t_packed : float
        Time the rear edge ``radius - speed t`` meets the front (start of phase (iii));
        ``nan`` without congestion.
    t_empty : float
        Time the last person leaves.
    initial_mass : float
        Initial number of persons.
    door_width : float
        Length ``2 half_angle a`` of the exit arc (m).
    door_bound_flow : float
        ``door_width * rho_max * speed`` (persons/s).
    """

    t: np.ndarray
    front: np.ndarray
    evacuated: np.ndarray
    evacuated_fraction: np.ndarray
    outflow: np.ndarray
    outflow_ratio: np.ndarray
    t0: float
    t_packed: float
    t_empty: float
    initial_mass: float
    door_width: float
    door_bound_flow: float
    rho0: float
    a: float
    radius: float
    speed: float
    rho_max: float
    half_angle: float
    _evaluate: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]] = field(
        repr=False, compare=False)

    def at(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(front, evacuated, outflow)`` at other times ``t`` (dense output)."""
        return self._evaluate(_time(t))

    def density(self, r: Any, t: float) -> np.ndarray:
        """Exact radial density at time ``t``: ``rho_max`` on ``[a, b)``,
        ``rho0 (1 + s t / r)`` on ``[b, R - s t]``, ``0`` elsewhere."""
        r = np.asarray(r, dtype=float)
        b = float(self.at(float(t))[0])
        st = self.speed * float(t)
        rear = self.radius - st
        free = self.rho0 * (1.0 + st / np.where(r > 0, r, 1.0))
        rho = np.where((r >= max(b, self.a)) & (r <= rear), free, 0.0)
        return np.where((r >= self.a) & (r < b), self.rho_max, rho)

    def cumulative_mass(self, r: Any, t: float) -> np.ndarray:
        """Persons in ``a <= |x| <= r`` at time ``t`` (closed form given ``b(t)``)."""
        r = np.asarray(r, dtype=float)
        b = float(self.at(float(t))[0])
        st = self.speed * float(t)
        rear = self.radius - st
        w = self.half_angle
        rp = np.clip(r, self.a, b)
        m = w * self.rho_max * (rp**2 - self.a**2)
        if rear > b:
            rr = np.clip(r, b, rear)
            m = m + w * self.rho0 * ((rr + st) ** 2 - (b + st) ** 2)
        return m

    def mass_balance_residual(self, t: Any = None) -> np.ndarray:
        """``(remaining + evacuated - initial) / initial`` at ``t`` (default ``self.t``), ~0.

        ``remaining`` is the closed-form mass of the density profile given the integrated
        front, ``evacuated`` the integrated ``E``: the two are integrated independently.
        """
        t = self.t if t is None else _time(t)
        evac = self.at(t)[1]
        rem = np.array([float(self.cumulative_mass(self.radius, ti)) for ti in np.ravel(t)])
        return (rem.reshape(np.shape(t)) + evac - self.initial_mass) / self.initial_mass


def annulus_solution(t: Any, *, rho0: float, a: float, radius: float, speed: float = 1.0,
                     rho_max: float = 1.0, rtol: float = 1e-10,
                     half_angle: float = math.pi) -> AnnulusSolution:
    """Convergent corridor with the exit on the inner circle (paper, section 5, ``a > 0``).

    Normalised units (``rho_max = 1``, ``s = 1``, ``r0 = rho0/rho_max``), full annulus:

    (i) ``t < t0 = a (1/r0 - 1)``: free flow, density ``r0 (1 + t/r)`` on ``[a, R - t]``,
        ``E' = 2 pi r0 (a + t)``, i.e. ``E = pi r0 ((a + t)^2 - a^2)``.
    (ii) packed ring ``[a, b]`` with free crowd behind: in the ring ``u_r = -c/r``, and
        ``p(a) = p(b) = 0`` gives ``c = (b - a)/ln(b/a)``; ``E' = 2 pi c``; the front
        follows the paper's ``b' = Phi(t, b) = (rho_f - c/b)/(1 - rho_f)``,
        ``rho_f = r0 (1 + t/b)`` (Rankine-Hugoniot).
    (iii) once ``b >= R - t`` (everyone packed): ``b' = -c/b`` until ``b = a``.

    ``(b, E)`` are integrated together with ``solve_ivp`` (events for the phase switches;
    Radau in phase (ii), which is stiff near ``t0``: perturbations of ``b`` decay at the rate
    ``(1/2 + k) / (k (t - t0))``, ``k = (sqrt(1 + 8 r0) - 1)/4``; DOP853 in phase (iii));
    the mass balance ``(b^2 - a^2) - r0 (b + t)^2 = -r0 a^2 - E/pi`` is a first
    integral of phase (ii) and is *not* imposed, so it checks the integration. At ``t0``
    the right-hand side ``Phi`` is 0/0; the integration starts at ``t0 + h`` from the
    exact initial slope ``b'(t0+) = beta``, the positive root of
    ``(1 - r0) beta^2 + (1/2 - 2 r0) beta - r0 = 0`` (linearising ``Phi``). If
    ``rho0 = rho_max`` the crowd is packed from ``t = 0`` (phase (iii) from ``b = R``).

    General units: times are ``t_hat / speed``, masses ``rho_max`` times the normalised
    ones, and a wedge of half-angle ``alpha`` carries ``alpha/pi`` of everything.

    Parameters
    ----------
    t : array_like
        Times (s) at which to report.
    rho0 : float
        Initial uniform density, ``0 < rho0 <= rho_max``.
    a : float
        Exit radius (m), ``> 0``.
    radius : float
        Outer radius ``R > a`` (m).
    speed, rho_max : float
        Desired speed (m/s), packing density (persons/m^2).
    rtol : float
        Relative tolerance of ``solve_ivp`` (``atol = 1e-12 R`` for ``b`` and ``1e-12 R^2`` for
        the normalised ``E``, i.e. 1e-12 for ``R = 1``).
    half_angle : float
        Half opening angle ``alpha`` in ``(0, pi]``; ``pi`` is the full annulus.

    Returns
    -------
    AnnulusSolution

    Examples
    --------
    >>> sol = annulus_solution([0.0, 0.5, 2.0], rho0=0.5, a=0.2, radius=1.0)
    >>> print(round(sol.t0, 6), np.round(sol.front, 4), np.round(sol.evacuated_fraction, 4))
    0.2 [0.2    0.5298 0.2   ] [0.     0.4986 1.    ]
    >>> print(bool(sol.outflow_ratio[1] > 1), round(sol.t_empty, 4))
    True 0.9336
    """
    r0 = _ratio(rho0, rho_max, allow_zero=False)
    a = _positive("a", a)
    radius = _positive("radius", radius)
    speed = _positive("speed", speed)
    if radius <= a:
        raise ValueError("need radius > a")
    if not (0 < half_angle <= math.pi):
        raise ValueError("half_angle must be in (0, pi]")
    t = _time(t)
    R = radius
    atol = np.array([1e-12 * R, 1e-12 * R * R])  # (b - a, E) in normalised units
    two_pi = 2.0 * math.pi
    m0_hat = math.pi * r0 * (R * R - a * a)  # normalised, full annulus

    # ---- phases in scaled time ------------------------------------------------------
    segments: list[tuple[str, float, float, Any]] = []  # (kind, start, end, payload)
    if r0 < 1.0:
        t0 = a * (1.0 / r0 - 1.0)
    else:
        t0 = 0.0
    if r0 < 1.0 and t0 >= R - a:  # the crowd is gone before any congestion
        t_packed = math.nan
        t_empty = R - a
        segments.append(("free", 0.0, t_empty, None))
        t0_report = math.inf
    else:
        t0_report = t0
        if r0 < 1.0:
            segments.append(("free", 0.0, t0, None))
            e_t0 = math.pi * r0 * ((a + t0) ** 2 - a * a)
            c1 = 1.0 - r0
            p = 0.5 - 2.0 * r0
            beta = (-p + math.sqrt(p * p + 4.0 * c1 * r0)) / (2.0 * c1)
            span = R - a - t0
            h = min(1e-9 * max(a, 1.0), 1e-3 * span / (1.0 + beta))

            def rhs2(tau: float, y: np.ndarray) -> list[float]:
                db = y[0]
                # delta_b >= 0 on the solution; clip trial values of implicit stages
                exc = _xlog_excess_scalar(max(db / a, -0.5))
                num = r0 * db + r0 * tau - a * exc  # b (rho_f - c/b)
                den = c1 * db - r0 * tau  # b (1 - rho_f)
                return [num / den, two_pi * a * (1.0 + exc)]

            def rear_event(tau: float, y: np.ndarray) -> float:
                return y[0] + tau - span

            rear_event.terminal = True  # type: ignore[attr-defined]
            rear_event.direction = 1  # type: ignore[attr-defined]
            db0 = beta * h
            e0 = e_t0 + math.pi * (r0 * (db0 + h) * (2 * a + db0 + 2 * t0 + h) - db0 * (2 * a + db0))
            # delta_b > 0 in phase (ii), so the rear event comes at tau <= span
            sol2 = solve_ivp(rhs2, (h, span), [db0, e0], method=_PHASE2_METHOD,
                             rtol=rtol, atol=atol, events=rear_event, dense_output=True,
                             first_step=h)
            if sol2.status == -1:
                raise RuntimeError(f"phase (ii) integration failed: {sol2.message}")
            if sol2.t_events[0].size:
                tau_end = float(sol2.t_events[0][0])
                e_start = float(sol2.y_events[0][0][1])
            else:  # pragma: no cover - rounding: the event sits at the end point
                tau_end = float(sol2.t[-1])
                e_start = float(sol2.y[1, -1])
            t_packed = t0 + tau_end
            segments.append(("start", t0, t0 + h, (beta, e_t0, h, sol2)))
            segments.append(("ii", t0 + h, t_packed, sol2))
            # on the event manifold b = R - t exactly (when b' is huge, i.e. rho0 -> rho_max,
            # the event time's round-off would otherwise put b visibly past the rear edge)
            b_start = R - t_packed
        else:
            t_packed = 0.0
            b_start, e_start = R, 0.0

        def rhs3(tt: float, y: np.ndarray) -> list[float]:
            db = y[0]
            exc = _xlog_excess_scalar(max(db / a, -0.5))
            c = a * (1.0 + exc)
            return [-c / (a + db), two_pi * c]

        def exit_event(tt: float, y: np.ndarray) -> float:
            return y[0]

        exit_event.terminal = True  # type: ignore[attr-defined]
        exit_event.direction = -1  # type: ignore[attr-defined]
        t_guess = packed_ring_emptying_time(a=a, b=b_start)
        sol3 = solve_ivp(rhs3, (t_packed, t_packed + 1.5 * t_guess + 1e-3 * a),
                         [b_start - a, e_start], method="DOP853", rtol=rtol, atol=atol,
                         events=exit_event, dense_output=True, max_step=0.25 * t_guess + 1e-3 * a)
        if sol3.status != 1:
            raise RuntimeError(f"phase (iii) integration failed: {sol3.message}")
        t_empty = float(sol3.t_events[0][0])
        segments.append(("iii", t_packed, t_empty, sol3))

    scale_m = rho_max * half_angle / math.pi  # normalised full-annulus mass -> persons
    door_width = 2.0 * half_angle * a
    bound = door_bound_flow(door_width=door_width, speed=speed, rho_max=rho_max)

    def evaluate(t_phys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        th = np.asarray(t_phys, dtype=float) * speed
        flat = np.ravel(th)
        b = np.full(flat.shape, a)
        e = np.full(flat.shape, m0_hat)
        q = np.zeros(flat.shape)
        done = np.zeros(flat.shape, dtype=bool)
        for kind, _s0, s1, pay in segments:
            sel = (~done) & (flat <= s1)
            if not np.any(sel):
                continue
            ts = flat[sel]
            if kind == "free":
                e[sel] = math.pi * r0 * ((a + ts) ** 2 - a * a)
                q[sel] = two_pi * r0 * (a + ts)
            elif kind == "start":
                beta, e_t0, _, _ = pay
                tau = ts - t0
                db = beta * tau
                b[sel] = a + db
                e[sel] = e_t0 + math.pi * (r0 * (db + tau) * (2 * a + db + 2 * t0 + tau)
                                           - db * (2 * a + db))
                q[sel] = two_pi * logarithmic_mean(a, a + db)
            else:
                ys = pay.sol(ts - t0) if kind == "ii" else pay.sol(ts)
                db = np.maximum(ys[0], 0.0)
                b[sel] = a + db
                e[sel] = ys[1]
                q[sel] = two_pi * logarithmic_mean(a, a + db)
            done |= sel
        if r0 == 1.0:
            b[flat == 0.0] = R
        e = np.minimum(e, m0_hat)
        shape = th.shape
        return (b.reshape(shape), (scale_m * e).reshape(shape),
                (scale_m * speed * q).reshape(shape))

    front, evac, outflow = evaluate(t)
    m0 = scale_m * m0_hat
    return AnnulusSolution(
        t=t, front=front, evacuated=evac, evacuated_fraction=evac / m0, outflow=outflow,
        outflow_ratio=outflow / bound, t0=t0_report / speed, t_packed=t_packed / speed,
        t_empty=t_empty / speed, initial_mass=m0, door_width=door_width,
        door_bound_flow=bound, rho0=float(rho0), a=a, radius=R, speed=speed,
        rho_max=float(rho_max), half_angle=float(half_angle), _evaluate=evaluate)


# ---------------------------------------------------------------------------
# discrete minimizing movement with exit (the paper's r_e recurrence)
# ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class AnnulusRecurrence:
    """Steps of the discrete minimizing-movement scheme with exit (see :func:`annulus_recurrence`).

    Attributes
    ----------
    t : numpy.ndarray
        ``k tau`` (s), ``k = 0..n``.
    front : numpy.ndarray
        ``b_tau^k`` (m).
    exit_radius : numpy.ndarray
        ``r_e`` of the step ending at ``k`` (``nan`` at ``k = 0``): the people in
        ``[a, r_e]`` at step ``k - 1`` leave at step ``k``.
    evacuated : numpy.ndarray
        Persons evacuated after ``k`` steps (whole annulus or wedge).
    """

    t: np.ndarray
    front: np.ndarray
    exit_radius: np.ndarray
    evacuated: np.ndarray


def _gl(n: int = 24) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    return x, w


def annulus_recurrence(n: int, *, tau: float, rho0: float, a: float, radius: float,
                       speed: float = 1.0, rho_max: float = 1.0,
                       half_angle: float = math.pi) -> AnnulusRecurrence:
    """Discrete minimizing-movement scheme of the convergent corridor with exit.

    The paper (section 5) states the structure of ``rho_tau^k`` (packed ring ``[a, b^k)``,
    free ``r0 (1 + k tau / r)`` on ``[b^k, R - k tau)``) and the mass recurrence
    ``(b^k)^2 - a^2 - r0 (b^k + k tau)^2 = (b^{k-1})^2 - r_e^2 - r0 (b^{k-1} + (k-1) tau)^2``
    but leaves ``r_e`` "the minimum of an integral expression". Here (normalised units)
    the radial map of one step is: ``[a, r_e] -> a`` (exit), ``[r_e, r_c]`` -> the packed
    ring by the monotone (area-preserving) map ``t(r)^2 = a^2 + M(r) - M(r_e)``
    (``M(r) = int_a^r 2 rho s ds``), ``r -> r - tau`` beyond ``r_c``, with continuity
    ``t(r_c) = r_c - tau = b^k``. Differentiating the step cost
    ``int (D(t(r)) + |r - t(r)|^2/(2 tau)) rho r dr`` with respect to ``r_e`` (the
    boundary terms cancel because ``t(r_e) = a`` and ``t(r_c) = r_c - tau``) gives the
    first-order condition

    ``I(r_e) = int_{r_e}^{r_c} (1 - (r - t(r))/tau) rho(r) r / t(r) dr = 0``,

    the discrete counterpart of ``int_a^b p'(r) dr = 0``, solved with ``brentq``. This
    derivation is ours (not in the paper); the tests check that ``b_tau`` converges to the
    continuous front with order about 1, as the paper reports for ``rho0 = 1``.

    Parameters
    ----------
    n : int
        Number of steps.
    tau : float
        Time step (s).
    rho0, a, radius, speed, rho_max, half_angle : float
        As in :func:`annulus_solution`.

    Returns
    -------
    AnnulusRecurrence

    Examples
    --------
    >>> rec = annulus_recurrence(20, tau=0.05, rho0=1.0, a=1.0, radius=2.0)
    >>> sol = annulus_solution([1.0], rho0=1.0, a=1.0, radius=2.0)
    >>> print(bool(abs(rec.front[-1] - sol.front[0]) < 0.02))
    True
    """
    r0 = _ratio(rho0, rho_max, allow_zero=False)
    a = _positive("a", a)
    R = _positive("radius", radius)
    tau_h = _positive("tau", tau) * _positive("speed", speed)  # scaled step length
    if R <= a:
        raise ValueError("need radius > a")
    xg, wg = _gl(24)

    b_arr = np.empty(n + 1)
    re_arr = np.full(n + 1, math.nan)
    e_arr = np.zeros(n + 1)
    b = a if r0 < 1.0 else R
    b_arr[0] = b
    e_hat = 0.0
    for k in range(1, n + 1):
        tp = (k - 1) * tau_h  # time of the previous step (scaled)
        rear = R - tp  # free crowd on [b, rear) at step k-1

        def mass(r: float, b: float = b, tp: float = tp, rear: float = rear) -> float:
            """M(r) = int_a^r 2 rho s ds at step k-1 (normalised, /pi)."""
            if r <= b:
                return r * r - a * a
            m = b * b - a * a
            if rear > b:
                rr = min(r, rear)
                m += r0 * ((rr + tp) ** 2 - (b + tp) ** 2)
            return m

        total = mass(max(rear, b))
        if total <= 0.0:
            b_arr[k:] = a
            e_arr[k:] = e_hat
            break
        # free step feasible? (no packed ring and the shifted density stays <= 1 at r = a)
        if b <= a and r0 * (1.0 + k * tau_h / a) <= 1.0:
            r_e = min(a + tau_h, rear)
            e_hat += mass(r_e)
            b_arr[k], re_arr[k], e_arr[k] = a, r_e, e_hat
            continue

        def rho_at(r: np.ndarray, b: float = b, tp: float = tp) -> np.ndarray:
            return np.where(r < b, 1.0, r0 * (1.0 + tp / r))

        def r_c_of(r_e: float, b: float = b, rear: float = rear, tp: float = tp) -> float:
            """Rear ``r_c`` of the pre-image of the packed ring (``r_e`` if there is none).

            ``phi(r) = t(r)^2 - (r - tau)^2`` increases on the packed part and is concave on
            the free part; ``r_c`` is its last zero (``t(r_c) = r_c - tau``), or the rear edge.
            """
            base = a * a - mass(r_e)
            top = max(rear, b)

            def phi(r: float) -> float:
                return base + mass(r) - (r - tau_h) ** 2

            s = max(r_e, b)
            if top <= s:
                return max(top, r_e)
            if phi(top) >= 0.0:
                return top
            r_star = (r0 * tp + tau_h) / (1.0 - r0) if r0 < 1.0 else top
            r_max = min(max(r_star, s), top)
            if phi(r_max) <= 0.0:
                return s  # ring detached from the free crowd (or no ring: s == r_e)
            return brentq(phi, r_max, top, xtol=1e-15, rtol=1e-15)

        def cond(r_e: float) -> float:
            """``I(r_e)``; a tiny negative number when no packed ring forms (too many exit)."""
            r_c = r_c_of(r_e)
            if r_c <= r_e:
                return -1e-300
            base = a * a - mass(r_e)
            pieces = [(r_e, min(b, r_c)), (max(r_e, b), r_c)]  # noqa: B023 - used within this iteration
            s = 0.0
            for lo, hi in pieces:
                if hi <= lo:
                    continue
                r = 0.5 * (hi - lo) * xg + 0.5 * (hi + lo)
                mm = np.array([mass(float(ri)) for ri in r])
                tt = np.sqrt(np.maximum(base + mm, a * a))
                s += 0.5 * (hi - lo) * float(np.sum(wg * (1.0 - (r - tt) / tau_h) * rho_at(r) * r / tt))
            return s

        lo = a + tau_h
        hi_max = max(rear, b)
        if lo >= hi_max:
            r_e = hi_max
        else:
            hi = min(a + 2.0 * tau_h, hi_max)
            while cond(hi) > 0.0 and hi < hi_max:
                hi = min(a + 2.0 * (hi - a), hi_max)
            if cond(hi) > 0.0:
                r_e = hi_max
            elif cond(lo) <= 0.0:
                r_e = lo
            else:
                r_e = brentq(cond, lo, hi, xtol=1e-14, rtol=1e-15)
        if r_e >= hi_max:
            e_hat += total
            b_arr[k:] = a
            re_arr[k] = r_e
            e_arr[k:] = e_hat
            break
        r_c = r_c_of(r_e)
        b_new = math.sqrt(max(a * a + mass(r_c) - mass(r_e), a * a))
        e_hat += mass(r_e)
        b = b_new
        b_arr[k], re_arr[k], e_arr[k] = b, r_e, e_hat
    scale_m = rho_max * half_angle / math.pi
    t = np.arange(n + 1) * tau
    return AnnulusRecurrence(t=t, front=b_arr, exit_radius=re_arr, evacuated=scale_m * math.pi * e_arr)


# ---------------------------------------------------------------------------
# errors of a simulation of the annulus (and of the wedge, see crowdfv.verification.funnel)
# ---------------------------------------------------------------------------
#: inner (exit) and outer radius (m) of examples/verification/annulus.toml and funnel.toml
EXIT_RADIUS = 0.2
OUTER_RADIUS = 1.0


def sector_errors(sim, samples, *, half_angle):
    """Errors of a snapshot ``sim`` of the annulus (``half_angle = pi``) or a wedge of it.

    ``L1`` and ``evac`` (from ``samples``, pairs ``(t, evacuated fraction)``) always; ``front``
    and ``W1`` for the full annulus while its packed ring is wider than two cells.
    """
    sc = sim.scene
    rho0 = sc.crowd.group[0].density
    a = EXIT_RADIUS
    R = OUTER_RADIUS
    ts = np.array([s[0] for s in samples])
    sol = annulus_solution(ts, rho0=rho0, a=a, radius=R, speed=sc.crowd.speed, rho_max=sim.rho_max,
                           half_angle=half_angle)
    frac = np.array([s[1] for s in samples])
    t = sim.t
    r = np.hypot(sim.grid.xc, sim.grid.yc)
    exact = np.where(sim.grid.floor, sol.density(r, t), 0.0)
    b = float(sol.at(t)[0])
    out = {"L1": l1_error(sim, exact), "evac": float(np.max(np.abs(frac - sol.evacuated_fraction)))}
    if b > a + 2 * sim.grid.h and half_angle == math.pi:
        level = 0.5 * (sim.rho_max + rho0 * (1 + sc.crowd.speed * t / b))
        out["front"] = abs(radial_front(sim, level, r_min=a) - b)
        out["W1"] = radial_w1_error(sim, lambda rr: sol.cumulative_mass(rr, t))
    return out


def errors(sim, samples):
    """Errors of a simulation snapshot ``sim`` of ``examples/verification/annulus.toml`` (see :func:`sector_errors`)."""
    return sector_errors(sim, samples, half_angle=math.pi)
