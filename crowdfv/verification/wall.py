"""1D crowd walking into a wall: the packed layer grows from the wall (exact)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._common import _positive, _ratio, _time
from .metrics import l1_error

__all__ = ["wall_density", "wall_front"]


def wall_front(t: Any, *, rho0: float, speed: float = 1.0, rho_max: float = 1.0,
               length: float | None = None) -> np.ndarray:
    """Thickness ``b(t)`` of the packed layer of a 1D crowd walking into a wall.

    The crowd has uniform density ``rho0`` on ``[0, length]`` and walks at ``speed``
    towards a wall at ``x = length``. Mass conservation ``rho_max b + rho0 (length - b -
    speed t) = rho0 length`` gives ``b(t) = r0 speed t / (1 - r0)``, ``r0 = rho0/rho_max``,
    until the rear ``speed t`` meets the layer; then everyone is packed and
    ``b = r0 length``.

    Parameters
    ----------
    t : array_like
        Times (s), ``>= 0``.
    rho0 : float
        Initial density (persons/m), ``0 <= rho0 <= rho_max``; ``rho0 = rho_max`` needs
        ``length`` (the crowd is packed from the start, ``b = length``).
    speed : float
        Desired speed (m/s).
    rho_max : float
        Packing density (persons/m).
    length : float, optional
        Length of the initially occupied segment; if omitted the layer grows forever.

    Returns
    -------
    numpy.ndarray
        ``b(t)`` in metres, shaped like ``t``.

    Examples
    --------
    >>> print(np.round(wall_front([0.0, 1.0, 10.0], rho0=0.5, length=4.0), 6))
    [0. 1. 2.]
    >>> print(np.round(wall_front(2.0, rho0=1.0, rho_max=4.0, speed=1.5), 6))
    1.0
    """
    r0 = _ratio(rho0, rho_max)
    speed = _positive("speed", speed)
    t = _time(t)
    if r0 == 1.0:
        if length is None:
            raise ValueError("rho0 == rho_max needs a finite length")
        return np.full_like(t, float(length))
    b = r0 * speed * t / (1.0 - r0)
    if length is not None:
        b = np.minimum(b, r0 * _positive("length", length))
    return b


def wall_density(x: Any, t: float, *, rho0: float, length: float, speed: float = 1.0,
                 rho_max: float = 1.0) -> np.ndarray:
    """Exact density of the 1D crowd walking into a wall (see :func:`wall_front`).

    ``0`` on ``[0, speed t)``, ``rho0`` on the free part ``[speed t, length - b)``,
    ``rho_max`` on ``[length - b, length]``, ``0`` outside ``[0, length]``.

    Parameters
    ----------
    x : array_like
        Positions (m).
    t : float
        Time (s).
    rho0, length, speed, rho_max : float
        As in :func:`wall_front`.

    Returns
    -------
    numpy.ndarray
        Density (persons/m), shaped like ``x``.

    Examples
    --------
    >>> print(wall_density([0.5, 1.5, 3.5], 1.0, rho0=0.5, length=4.0))
    [0.  0.5 1. ]
    """
    x = np.asarray(x, dtype=float)
    t = float(t)
    b = float(wall_front(t, rho0=rho0, speed=speed, rho_max=rho_max, length=length))
    rear = speed * t
    inside = (x >= 0) & (x <= length)
    rho = np.where(x >= rear, float(rho0), 0.0)
    rho = np.where(x >= length - b, float(rho_max), rho)
    return np.where(inside, rho, 0.0)


def errors(sim, samples):
    """Errors ``L1`` and ``front`` of a simulation snapshot ``sim`` of ``examples/verification/wall.toml``."""
    sc = sim.scene
    rho0 = sc.crowd.group[0].density
    L = sc.domain.bounds[2]
    t = sim.t
    exact = wall_density(sim.grid.xc, t, rho0=rho0, length=L, speed=sc.crowd.speed, rho_max=sim.rho_max)
    exact = np.where(sim.grid.floor, exact, 0.0)
    b = float(wall_front(t, rho0=rho0, length=L, speed=sc.crowd.speed, rho_max=sim.rho_max))
    prof = sim.rho[sim.grid.floor.any(axis=1)].mean(axis=0)
    x = sim.grid.xc[0]
    mid = 0.5 * (sim.rho_max + rho0)
    above = np.flatnonzero(prof >= mid)
    front = math.nan
    if above.size:
        k = above[0]
        if k > 0:
            front = L - (x[k - 1] + (mid - prof[k - 1]) / (prof[k] - prof[k - 1]) * (x[k] - x[k - 1]))
    return {"L1": l1_error(sim, exact), "front": abs(front - b)}
