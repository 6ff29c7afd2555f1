"""Argument checks and series shared by the exact references of :mod:`crowdfv.verification`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def _ratio(rho0: float, rho_max: float, *, allow_zero: bool = True) -> float:
    """Return ``r0 = rho0 / rho_max`` after checking ``0 <= rho0 <= rho_max``."""
    if not rho_max > 0:
        raise ValueError(f"rho_max must be positive, got {rho_max!r}")
    if not (0.0 <= rho0 <= rho_max):
        raise ValueError(f"need 0 <= rho0 <= rho_max, got rho0={rho0!r}, rho_max={rho_max!r}")
    if not allow_zero and rho0 == 0:
        raise ValueError("rho0 must be positive here")
    return float(rho0) / float(rho_max)


def _positive(name: str, value: float) -> float:
    if not value > 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return float(value)


def _time(t: Any) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if np.any(t < 0):
        raise ValueError("times must be >= 0")
    return t


def _xlog_excess(x: np.ndarray | float) -> np.ndarray:
    """Return ``x / log1p(x) - 1`` accurately, including near ``x = 0`` (value 0)."""
    x = np.asarray(x, dtype=float)
    small = np.abs(x) < 1e-3
    xs = np.where(small, x, 0.0)
    series = xs * (1 / 2 + xs * (-1 / 12 + xs * (1 / 24 + xs * (-19 / 720 + xs * (3 / 160)))))
    xl = np.where(small, 1.0, x)
    direct = xl / np.log1p(xl) - 1.0
    return np.where(small, series, direct)


def _xlog_excess_scalar(x: float) -> float:
    """Scalar :func:`_xlog_excess` (for ODE right-hand sides)."""
    if abs(x) < 1e-3:
        return x * (1 / 2 + x * (-1 / 12 + x * (1 / 24 + x * (-19 / 720 + x * (3 / 160)))))
    return x / math.log1p(x) - 1.0
