"""Wedge (funnel) with the exit arc on the inner circle: the annulus solution on a sector."""

from __future__ import annotations

import math
from typing import Any

from .annulus import AnnulusSolution, annulus_solution, sector_errors

__all__ = ["annulus_sector"]


def annulus_sector(t: Any, *, rho0: float, a: float, radius: float, half_angle: float,
                   speed: float = 1.0, rho_max: float = 1.0, rtol: float = 1e-10) -> AnnulusSolution:
    """Wedge (funnel) ``a <= r <= radius``, ``|theta| <= half_angle``, exit arc at ``r = a``.

    Same solution as :func:`annulus_solution`; masses and flows carry ``half_angle/pi``.

    Examples
    --------
    >>> w = annulus_sector([0.5], rho0=0.5, a=0.2, radius=1.0, half_angle=math.pi / 4)
    >>> full = annulus_solution([0.5], rho0=0.5, a=0.2, radius=1.0)
    >>> print(round(float(w.evacuated[0] / full.evacuated[0]), 12), round(w.door_width, 6))
    0.25 0.314159
    """
    return annulus_solution(t, rho0=rho0, a=a, radius=radius, speed=speed, rho_max=rho_max,
                            rtol=rtol, half_angle=half_angle)


#: half-angle (rad) of the wedge of examples/verification/funnel.toml
HALF_ANGLE = math.pi / 4


def errors(sim, samples):
    """Errors of a simulation snapshot ``sim`` of ``examples/verification/funnel.toml`` (no ``front``, ``W1``)."""
    return sector_errors(sim, samples, half_angle=HALF_ANGLE)
