"""Straight corridor: a rigid block walks into the exit, nothing is compressed (exact)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ._common import _positive, _ratio, _time

__all__ = ["corridor_evacuated", "corridor_outflow"]


def _corridor_check(rho0: float, x_start: float, x_end: float, exit_x: float,
                    rho_max: float, speed: float) -> None:
    _ratio(rho0, rho_max)
    _positive("speed", speed)
    if not x_start < x_end <= exit_x:
        raise ValueError("need x_start < x_end <= exit_x")


def corridor_evacuated(t: Any, *, rho0: float, x_start: float, x_end: float, exit_x: float,
                       width: float, speed: float = 1.0, rho_max: float = 1.0) -> np.ndarray:
    """Persons ``E(t)`` through the exit of a straight corridor (rigid block, no congestion).

    A block of uniform density ``rho0 <= rho_max`` on ``[x_start, x_end]`` walks at
    ``speed`` towards the exit at ``exit_x >= x_end``; in 1D nothing is compressed, so
    ``E(t) = width rho0 clip(speed t - (exit_x - x_end), 0, x_end - x_start)``.

    Examples
    --------
    >>> print(corridor_evacuated([0.0, 1.0, 2.0, 9.0], rho0=2.0, x_start=0.0, x_end=2.0,
    ...                          exit_x=3.0, width=1.5, rho_max=4.0))
    [0. 0. 3. 6.]
    """
    _corridor_check(rho0, x_start, x_end, exit_x, rho_max, speed)
    t = _time(t)
    passed = np.clip(speed * t - (exit_x - x_end), 0.0, x_end - x_start)
    return float(width) * float(rho0) * passed


def corridor_outflow(t: Any, *, rho0: float, x_start: float, x_end: float, exit_x: float,
                     width: float, speed: float = 1.0, rho_max: float = 1.0) -> np.ndarray:
    """Outflow ``dE/dt`` (persons/s): ``width rho0 speed`` while the block passes, else 0.

    Examples
    --------
    >>> print(corridor_outflow([0.5, 1.5, 3.5], rho0=2.0, x_start=0.0, x_end=2.0,
    ...                        exit_x=3.0, width=1.5, rho_max=4.0))
    [0. 3. 0.]
    """
    _corridor_check(rho0, x_start, x_end, exit_x, rho_max, speed)
    t = _time(t)
    t_in = (exit_x - x_end) / speed
    t_out = (exit_x - x_start) / speed
    return np.where((t >= t_in) & (t < t_out), float(width) * float(rho0) * speed, 0.0)


def errors(sim, samples):
    """Error ``evac`` of a run of ``examples/verification/corridor.toml`` (``samples``: ``(t, fraction)`` pairs)."""
    sc = sim.scene
    g0 = sc.crowd.group[0]
    ts = np.array([s[0] for s in samples])
    frac = np.array([s[1] for s in samples])
    width = sc.domain.bounds[3] - sc.domain.bounds[1]
    kw = dict(rho0=g0.density, x_start=g0.shape.x0, x_end=g0.shape.x1, exit_x=sc.domain.exit[0].shape.x0,
              width=width, speed=sc.crowd.speed, rho_max=sim.rho_max)
    E = corridor_evacuated(ts, **kw)
    m0 = g0.density * (g0.shape.x1 - g0.shape.x0) * width
    return {"evac": float(np.max(np.abs(frac - E / m0)))}
