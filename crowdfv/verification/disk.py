"""Disk, everyone walks to the centre, no exit: closed forms and the paper's recurrence."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._common import _positive, _ratio, _time
from .metrics import l1_error, radial_front, radial_w1_error

__all__ = ["disk_cumulative_mass", "disk_density", "disk_front", "disk_recurrence", "exact_mass_disk"]


def disk_front(t: Any, *, rho0: float, radius: float, speed: float = 1.0,
               rho_max: float = 1.0) -> np.ndarray:
    """Radius ``b(t)`` of the packed disk when everyone walks to the centre (no exit).

    Mass conservation ``b^2 - r0 (b + s t)^2 = 0`` gives
    ``b = sqrt(r0) s t / (1 - sqrt(r0))`` while ``b + s t <= R``, afterwards
    ``sqrt(r0) R`` (the paper's section 5, case ``a = 0``).

    Parameters
    ----------
    t : array_like
        Times (s).
    rho0 : float
        Initial uniform density, ``0 <= rho0 <= rho_max``.
    radius : float
        Disk radius ``R`` (m).
    speed, rho_max : float
        Desired speed (m/s) and packing density.

    Returns
    -------
    numpy.ndarray
        ``b(t)`` (m), shaped like ``t``.

    Examples
    --------
    >>> print(np.round(disk_front([0.0, 1.0, 100.0], rho0=0.25, radius=10.0), 6))
    [0. 1. 5.]
    """
    r0 = _ratio(rho0, rho_max)
    radius = _positive("radius", radius)
    speed = _positive("speed", speed)
    t = _time(t)
    q = math.sqrt(r0)
    if q == 1.0:
        return np.full_like(t, radius)
    return np.minimum(q * speed * t / (1.0 - q), q * radius)


def disk_density(r: Any, t: float, *, rho0: float, radius: float, speed: float = 1.0,
                 rho_max: float = 1.0) -> np.ndarray:
    """Exact radial density of the disk problem of :func:`disk_front`.

    ``rho_max`` on ``[0, b)``, ``rho0 (1 + s t / r)`` on ``[b, R - s t]``, ``0`` beyond.

    Examples
    --------
    >>> print(np.round(disk_density([0.5, 2.0, 9.5], 1.0, rho0=0.25, radius=10.0), 6))
    [1.    0.375 0.   ]
    """
    r = np.asarray(r, dtype=float)
    b = float(disk_front(t, rho0=rho0, radius=radius, speed=speed, rho_max=rho_max))
    st = speed * float(t)
    rear = radius - st
    with np.errstate(divide="ignore", invalid="ignore"):
        free = float(rho0) * (1.0 + st / np.where(r > 0, r, 1.0))
    rho = np.where((r >= b) & (r <= rear), free, 0.0)
    rho = np.where((r >= 0) & (r < b), float(rho_max), rho)
    return rho


def exact_mass_disk(*, rho0: float, radius: float) -> float:
    """Initial number of persons ``pi R^2 rho0`` of the uniform disk.

    Examples
    --------
    >>> print(round(exact_mass_disk(rho0=2.0, radius=1.0), 6))
    6.283185
    """
    return math.pi * float(radius) ** 2 * float(rho0)


def disk_cumulative_mass(r: Any, t: float, *, rho0: float, radius: float, speed: float = 1.0,
                         rho_max: float = 1.0) -> np.ndarray:
    """Persons within radius ``r`` at time ``t`` for the disk problem (closed form).

    ``M(r) = pi rho_max min(r,b)^2 + pi rho0 [(rr + s t)^2 - (b + s t)^2]`` with
    ``rr = clip(r, b, R - s t)``; its differences over bin edges give exact bin masses
    for :func:`radial_w1_binned`.

    Examples
    --------
    >>> m = disk_cumulative_mass([10.0], 3.0, rho0=0.25, radius=10.0)
    >>> print(np.round(m / exact_mass_disk(rho0=0.25, radius=10.0), 10))
    [1.]
    """
    r = np.asarray(r, dtype=float)
    b = float(disk_front(t, rho0=rho0, radius=radius, speed=speed, rho_max=rho_max))
    st = speed * float(t)
    rear = radius - st
    rp = np.clip(r, 0.0, b)
    m = math.pi * rho_max * rp**2
    if rear > b:
        rr = np.clip(r, b, rear)
        m = m + math.pi * rho0 * ((rr + st) ** 2 - (b + st) ** 2)
    return m


def disk_recurrence(k: Any, *, tau: float, rho0: float, radius: float, speed: float = 1.0,
                    rho_max: float = 1.0) -> np.ndarray:
    """Packed radius ``b_tau^k`` of the paper's minimizing-movement scheme (disk, no exit).

    Solves, step by step, the quadratic
    ``(b^k)^2 - r0 (b^k + s k tau)^2 = (b^{k-1})^2 - r0 (b^{k-1} + s (k-1) tau)^2``,
    ``b^0 = 0``, for its positive root; once the free zone ``[b, R - s k tau]`` would be
    empty everyone is packed and ``b = sqrt(r0) R``. The paper proves that the scheme is
    exact at ``t = k tau``; the result equals :func:`disk_front` at those times.

    Parameters
    ----------
    k : array_like of int
        Step indices ``>= 0``.
    tau : float
        Time step (s).
    rho0, radius, speed, rho_max : float
        As in :func:`disk_front`.

    Returns
    -------
    numpy.ndarray
        ``b_tau^k`` (m), shaped like ``k``.

    Examples
    --------
    >>> print(np.round(disk_recurrence([0, 10, 20], tau=0.1, rho0=0.25, radius=10.0), 10))
    [0. 1. 2.]
    """
    r0 = _ratio(rho0, rho_max)
    radius = _positive("radius", radius)
    tau = _positive("tau", tau)
    k = np.asarray(k)
    if np.any(k < 0) or not np.all(np.equal(np.mod(k, 1), 0)):
        raise ValueError("k must be non-negative integers")
    kmax = int(np.max(k)) if k.size else 0
    cap = math.sqrt(r0) * radius
    if r0 == 1.0:
        return np.full(k.shape, radius)
    b = np.zeros(kmax + 1)
    for j in range(1, kmax + 1):
        tp, tj = speed * (j - 1) * tau, speed * j * tau
        bp = b[j - 1]
        if bp >= cap or bp + tp >= radius:
            b[j] = cap
            continue
        c = bp * bp - r0 * (bp + tp) ** 2  # invariant of the step
        disc = max(r0 * tj * tj + (1.0 - r0) * c, 0.0)
        bj = (r0 * tj + math.sqrt(disc)) / (1.0 - r0)
        b[j] = cap if bj + tj >= radius else bj
    return b[k.astype(int)]


def errors(sim, samples):
    """Errors ``L1``, ``front`` and ``W1`` of a simulation snapshot ``sim`` of ``examples/verification/disk.toml``."""
    sc = sim.scene
    rho0 = sc.crowd.group[0].density
    R = sc.domain.floor[0].r
    kw = dict(rho0=rho0, radius=R, speed=sc.crowd.speed, rho_max=sim.rho_max)
    t = sim.t
    r = np.hypot(sim.grid.xc, sim.grid.yc)
    exact = np.where(sim.grid.floor, disk_density(r, t, **kw), 0.0)
    b = float(disk_front(t, **kw))
    level = 0.5 * (sim.rho_max + rho0 * (1 + sc.crowd.speed * t / max(b, 1e-9)))
    front = radial_front(sim, level)
    w1 = radial_w1_error(sim, lambda rr: disk_cumulative_mass(rr, t, **kw))
    return {"L1": l1_error(sim, exact), "front": abs(front - b), "W1": w1}
