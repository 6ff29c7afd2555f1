"""Front tracking: the packed zone's boundary and the crowd's edge as sub-cell contours.

Both fronts are level sets of smooth functions built from the state, not
of raw density (whose values near rho_max give hundreds of noise islands):

- packed front: the 1/2 level of the Gaussian-smoothed indicator of packed
  cells (``rho >= rho_max (1 - 1e-6)``);
- crowd edge: the level ``edge_fraction * rho_ref`` of the smoothed density.

Contours come from :func:`skimage.measure.find_contours` (marching squares,
linear interpolation between cell centres: sub-cell positions), on a field
padded with one cell of "outside" so that every contour closes.

Examples
--------
>>> import numpy as np
>>> x = (np.arange(40) + 0.5) * 0.1 - 2.0
>>> X, Y = np.meshgrid(x, x)
>>> packed = np.hypot(X, Y) <= 1.0
>>> cs = contours(packed.astype(float), 0.5, x0=-2.0, y0=-2.0, h=0.1, smoothing=1.0)
>>> len(cs), round(float(np.hypot(*cs[0].T).mean()), 1)
(1, 1.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["contours", "contour_length", "contour_area", "Fronts", "track_fronts", "PACKED_FRACTION"]

#: a cell counts as packed when rho >= rho_max * PACKED_FRACTION
PACKED_FRACTION = 1.0 - 1e-6


def contours(field, level, *, x0, y0, h, smoothing=1.0, solid=None, solid_value=None):
    """Closed contours of ``field`` at ``level``, in metres, as a list of ``(m, 2)`` arrays (x, y).

    ``smoothing`` is the Gaussian sigma in cells (0: none). ``solid`` cells
    take ``solid_value`` (default: below the level) so fronts close along walls.
    """
    from scipy.ndimage import gaussian_filter  # deferred: slow to import, and only front tracking needs it
    from skimage.measure import find_contours  # deferred: scikit-image is slow to import (fronts only)

    f = np.asarray(field, dtype=float)
    low = float(level) - 1.0 if solid_value is None else solid_value
    if solid is not None:
        f = np.where(solid, low, f)
    if smoothing > 0:
        f = gaussian_filter(f, sigma=smoothing, mode="nearest")
        if solid is not None:
            f = np.where(solid, low, f)
    f = np.pad(f, 1, mode="constant", constant_values=min(low, float(f.min()) - 1.0))
    out = []
    for c in find_contours(f, level):
        xy = np.column_stack([x0 + (c[:, 1] - 1 + 0.5) * h, y0 + (c[:, 0] - 1 + 0.5) * h])
        out.append(xy)
    return out


def contour_length(xy):
    """Length of a polyline (closed when its ends coincide).

    >>> contour_length(np.array([[0, 0], [1, 0], [1, 1], [0, 0]], float)).round(4)
    np.float64(3.4142)
    """
    return np.sum(np.hypot(*np.diff(xy, axis=0).T))


def contour_area(xy):
    """Area enclosed by a closed polyline (shoelace, absolute value).

    >>> float(contour_area(np.array([[0, 0], [2, 0], [2, 1], [0, 1], [0, 0]], float)))
    2.0
    """
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * abs(np.dot(x[:-1], y[1:]) - np.dot(y[:-1], x[1:]))


@dataclass(frozen=True)
class Fronts:
    """Contours of one output time: ``packed`` and ``edge``, lists of ``(m, 2)`` arrays."""

    t: float
    packed: list
    edge: list

    def summary(self, kind):
        cs = getattr(self, kind)
        return (float(sum(contour_length(c) for c in cs)), float(sum(contour_area(c) for c in cs)))


def track_fronts(t, rho, *, grid, rho_max, rho_ref, smoothing=1.0, edge_fraction=0.5):
    """:class:`Fronts` of a density field ``rho`` on ``grid``."""
    solid = ~grid.floor
    packed = (rho >= rho_max * PACKED_FRACTION).astype(float)
    kw = dict(x0=grid.x0, y0=grid.y0, h=grid.h, smoothing=smoothing, solid=solid)
    pk = contours(packed, 0.5, **kw) if packed.any() else []
    lvl = edge_fraction * rho_ref
    ed = contours(rho, lvl, **kw) if (rho_ref > 0 and rho.max() > lvl) else []
    return Fronts(t=float(t), packed=pk, edge=ed)
