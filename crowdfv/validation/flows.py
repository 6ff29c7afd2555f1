"""How flows are measured: crossing times, steady and peak flows, door widths on a grid, the capacity fit (pure).

The *steady flow* of a run (:func:`steady_flow`) is the slope of the evacuated count between the
times at which 10 % and 60 % (:data:`FLOW_WINDOW`) of the initial crowd have left, the crossing
times (:func:`crossing_time`) interpolated linearly between samples. The *peak flow*
(:func:`peak_flow`) is the largest mean flow over any 1 s window.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["FLOW_WINDOW", "crossing_time", "door_width", "fit_capacity", "peak_flow", "steady_flow"]

#: evacuated fractions between which :func:`steady_flow` takes the slope
FLOW_WINDOW = (0.1, 0.6)


def fit_capacity(widths, flows):
    """The specific capacity ``c`` (persons/(m s)) of ``flow = c * width`` by least squares.

    ``c = sum(b J) / sum(b^2)``, minimising ``sum (J - c b)^2`` over all rows.

    >>> fit_capacity([0.4, 0.8], [0.8, 1.6])
    2.0
    """
    b = np.asarray(widths, dtype=float)
    j = np.asarray(flows, dtype=float)
    return float(np.dot(b, j) / np.dot(b, b))


def crossing_time(t, count, level):
    """First time at which ``count`` reaches ``level``, interpolated linearly between samples; nan if never.

    >>> crossing_time([0, 1, 2], [0, 2, 4], 3)
    1.5
    >>> crossing_time([0, 1], [0, 1], 5)
    nan
    """
    t = np.asarray(t, dtype=float)
    c = np.asarray(count, dtype=float)
    idx = np.flatnonzero(c >= level)
    if idx.size == 0:
        return float("nan")
    k = int(idx[0])
    if k == 0 or c[k] == c[k - 1]:
        return float(t[k])
    return float(t[k - 1] + (level - c[k - 1]) / (c[k] - c[k - 1]) * (t[k] - t[k - 1]))


def steady_flow(t, evacuated, total, window=FLOW_WINDOW):
    """Slope of the evacuated count between the fractions ``window`` of ``total`` (persons/s).

    ``(hi - lo) total / (t_hi - t_lo)`` with the crossing times of
    :func:`crossing_time`; nan when ``hi`` is never reached.

    >>> steady_flow([0, 10, 20], [0, 5, 10], total=10.0)
    0.5
    """
    lo, hi = window
    t_lo = crossing_time(t, evacuated, lo * total)
    t_hi = crossing_time(t, evacuated, hi * total)
    if not (math.isfinite(t_lo) and math.isfinite(t_hi)) or t_hi <= t_lo:
        return float("nan")
    return (hi - lo) * total / (t_hi - t_lo)


def peak_flow(t, evacuated, window=1.0):
    """Largest mean flow over any ``window`` seconds (persons/s), windows starting at the samples.

    >>> peak_flow([0, 1, 2, 3], [0, 1, 4, 5], window=1.0)
    3.0
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(evacuated, dtype=float)
    start = t[t + window <= t[-1] + 1e-12]
    if start.size == 0:
        return float("nan")
    return float(np.max((np.interp(start + window, t, e) - np.interp(start, t, e)) / window))


def door_width(grid):
    """The doors' width as the grid has them: faces between exit and floor cells, times ``h`` (m).

    >>> from crowdfv.grid import Grid
    >>> floor = np.zeros((3, 3), bool); floor[:, :2] = True
    >>> exit = np.zeros((3, 3), bool); exit[1:, 2] = True
    >>> door_width(Grid.from_masks(floor, exit, h=0.5))
    1.0
    """
    f, e = grid.floor, grid.exit
    faces = (np.count_nonzero(e[:, 1:] & f[:, :-1]) + np.count_nonzero(e[:, :-1] & f[:, 1:])
             + np.count_nonzero(e[1:, :] & f[:-1, :]) + np.count_nonzero(e[:-1, :] & f[1:, :]))
    return float(faces * grid.h)
