"""Comparison tools and the error functionals of the convergence study.

:func:`radial_profile`, :func:`radial_w1` and :func:`radial_w1_binned` compare radial mass
distributions. :func:`l1_error`, :func:`radial_front` and :func:`radial_w1_error` measure a
simulation snapshot (an object with ``rho``, ``t``, ``grid``, ``scene``, ``rho_max`` and
``initial_mass``) against an exact solution; the names of the study's errors are :data:`METRICS`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["METRICS", "l1_error", "radial_front", "radial_profile", "radial_w1", "radial_w1_binned", "radial_w1_error"]

#: the errors of the convergence study, in the order of its table
METRICS = ("L1", "front", "evac", "W1")


def radial_profile(x: Any, y: Any, rho: Any, *, center: tuple[float, float], edges: Any,
                   cell_area: Any) -> np.ndarray:
    """Bin a 2D cell field into the mass of each radial bin ``edges[i] <= r < edges[i+1]``.

    Each cell is assigned whole to the bin of its centre (an error of order one cell
    width in the radial CDF).

    Parameters
    ----------
    x, y : array_like
        Cell-centre coordinates (m), any shape.
    rho : array_like
        Cell densities (persons/m^2), same shape.
    center : (float, float)
        Centre of the radial coordinate.
    edges : array_like
        Increasing bin edges (m).
    cell_area : float or array_like
        Cell areas (m^2).

    Returns
    -------
    numpy.ndarray
        Persons per bin, length ``len(edges) - 1``.

    Examples
    --------
    >>> xs, ys = np.meshgrid(np.arange(-0.95, 1.0, 0.1), np.arange(-0.95, 1.0, 0.1))
    >>> m = radial_profile(xs, ys, np.ones_like(xs), center=(0.0, 0.0),
    ...                    edges=[0.0, 0.5, 10.0], cell_area=0.01)
    >>> print(np.round(m, 2))
    [0.8 3.2]
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    rho = np.asarray(rho, dtype=float)
    r = np.hypot(x - center[0], y - center[1])
    mass = rho * np.broadcast_to(np.asarray(cell_area, dtype=float), rho.shape)
    hist, _ = np.histogram(r.ravel(), bins=np.asarray(edges, dtype=float), weights=mass.ravel())
    return hist


def radial_w1(r_a: Any, m_a: Any, r_b: Any, m_b: Any, *, normalize: bool = False) -> float:
    """Wasserstein-1 distance between two radially symmetric distributions (radial atoms).

    The distributions put masses ``m_a`` on the circles ``r_a`` and ``m_b`` on ``r_b``.
    For radially symmetric measures the planar W1 equals the 1D W1 of the radial
    marginals (``|x - y| >= ||x| - |y||``, and the radial map attains it), so it is
    ``int |F_a(r) - F_b(r)| dr`` with the radial CDFs ``F``, computed exactly here.

    If the total masses differ (and ``normalize`` is False) the same integral is returned
    over ``[min r, max r]``: the W1 cost when the mass defect is put at the largest radius.
    The result is in persons x metres; divide by the mass for a length. With
    ``normalize=True`` both are scaled to unit mass first (result in metres).

    Examples
    --------
    >>> print(round(radial_w1([1.0, 2.0], [1.0, 1.0], [1.5, 2.5], [1.0, 1.0]), 12))
    1.0
    >>> print(round(radial_w1([1.0], [3.0], [1.0], [3.0]), 12))
    0.0
    """
    r_a = np.ravel(np.asarray(r_a, dtype=float))
    r_b = np.ravel(np.asarray(r_b, dtype=float))
    m_a = np.ravel(np.asarray(m_a, dtype=float))
    m_b = np.ravel(np.asarray(m_b, dtype=float))
    if r_a.shape != m_a.shape or r_b.shape != m_b.shape:
        raise ValueError("radii and masses must have matching shapes")
    if normalize:
        m_a = m_a / m_a.sum()
        m_b = m_b / m_b.sum()
    r = np.concatenate([r_a, r_b])
    m = np.concatenate([m_a, -m_b])
    order = np.argsort(r, kind="stable")
    r, m = r[order], m[order]
    diff = np.cumsum(m)[:-1]  # F_a - F_b on [r_i, r_{i+1})
    return float(np.sum(np.abs(diff) * np.diff(r)))


def radial_w1_binned(edges: Any, m_a: Any, m_b: Any, *, normalize: bool = False) -> float:
    """Wasserstein-1 distance between two radial mass histograms on common bin edges.

    The CDFs are taken piecewise linear in ``r`` inside each bin (mass spread uniformly in
    ``r``); ``int |F_a - F_b| dr`` is then integrated exactly (sign changes inside a bin
    included). Use with :func:`radial_profile` for a simulation and with differences of a
    closed-form cumulative mass (e.g. :func:`disk_cumulative_mass`,
    :meth:`AnnulusSolution.cumulative_mass`) for the exact solution.

    Examples
    --------
    >>> edges = np.arange(0.0, 5.0)
    >>> print(round(radial_w1_binned(edges, [1, 0, 0, 0], [0, 1, 0, 0]), 12))
    1.0
    >>> print(round(radial_w1_binned(edges, [1, 1, 0, 0], [1, 1, 0, 0]), 12))
    0.0
    """
    edges = np.asarray(edges, dtype=float)
    m_a = np.asarray(m_a, dtype=float)
    m_b = np.asarray(m_b, dtype=float)
    if m_a.shape != (edges.size - 1,) or m_b.shape != m_a.shape:
        raise ValueError("need len(m) == len(edges) - 1")
    if normalize:
        m_a = m_a / m_a.sum()
        m_b = m_b / m_b.sum()
    d = np.concatenate([[0.0], np.cumsum(m_a - m_b)])  # F_a - F_b at the edges
    d0, d1 = d[:-1], d[1:]
    h = np.diff(edges)
    same = d0 * d1 >= 0
    area_same = 0.5 * h * (np.abs(d0) + np.abs(d1))
    denom = np.where(same, 1.0, np.abs(d0) + np.abs(d1))
    area_cross = 0.5 * h * (d0 * d0 + d1 * d1) / denom
    return float(np.sum(np.where(same, area_same, area_cross)))


# ---------------------------------------------------------------------------
# error functionals on a simulation snapshot
# ---------------------------------------------------------------------------
def l1_error(sim, exact):
    """``sum |rho - exact| h^2 / initial mass`` over the floor cells of ``sim``."""
    g = sim.grid
    return float(np.sum(np.abs(sim.rho - exact)[g.floor]) * g.cell_area / sim.initial_mass)


def radial_front(sim, level, *, r_min=0.0):
    """Radius where the radially averaged density falls below ``level``, scanning out from ``r_min``."""
    g = sim.grid
    r = np.hypot(g.xc, g.yc)[g.floor]
    rho = sim.rho[g.floor]
    edges = np.arange(r_min, r.max() + g.h, g.h)
    mass, _ = np.histogram(r, bins=edges, weights=rho)
    count, _ = np.histogram(r, bins=edges)
    ok = count > 0
    mid = 0.5 * (edges[1:] + edges[:-1])[ok]
    avg = mass[ok] / count[ok]
    below = np.flatnonzero(avg < level)
    if below.size == 0 or below[0] == 0:
        return math.nan
    k = below[0]
    return float(mid[k - 1] + (avg[k - 1] - level) / (avg[k - 1] - avg[k]) * (mid[k] - mid[k - 1]))


def radial_w1_error(sim, cumulative):
    """W1 distance (m) between the radial masses of ``sim`` and an exact cumulative mass ``cumulative(r)``."""
    g = sim.grid
    edges = np.arange(0.0, 1.0 + 2 * g.h, g.h)
    m_sim = radial_profile(g.xc, g.yc, np.where(g.floor, sim.rho, 0.0), center=(0.0, 0.0), edges=edges,
                           cell_area=g.cell_area)
    m_ex = np.diff(np.array([float(cumulative(r)) for r in edges]))
    return float(radial_w1_binned(edges, m_sim, m_ex, normalize=True))
