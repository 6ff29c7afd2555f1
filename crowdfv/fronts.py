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

__all__ = ["contours", "smoothed_field", "contour_length", "contour_area", "Fronts", "track_fronts", "PACKED_FRACTION"]

#: a cell counts as packed when rho >= rho_max * PACKED_FRACTION
PACKED_FRACTION = 1.0 - 1e-6
#: the Gaussian kernel's half-width in sigmas (scipy.ndimage's default ``truncate``)
_TRUNCATE = 4.0


def contours(field, level, *, x0, y0, h, smoothing=1.0, solid=None, solid_value=None, background=None):
    """Closed contours of ``field`` at ``level``, in metres, as a list of ``(m, 2)`` arrays (x, y).

    ``smoothing`` is the Gaussian sigma in cells (0: none). ``solid`` cells
    take ``solid_value`` (default: below the level) so fronts close along walls.
    ``background``: the smoothed field of a ``field`` that is 0 on every floor
    cell (:func:`smoothed_field` of zeros, the same ``solid``, ``solid_value``
    and ``smoothing``); given, the smoothing is done only on the bounding box of
    the cells where ``field`` is not 0, plus a margin, and the contours are the
    same, to the last bit, as without it.
    """
    # deferred: scikit-image is slow to import, and only front tracking needs it
    from skimage.measure import find_contours

    low = float(level) - 1.0 if solid_value is None else solid_value
    f = smoothed_field(field, low=low, smoothing=smoothing, solid=solid, background=background)
    f = np.pad(f, 1, mode="constant", constant_values=min(low, float(f.min()) - 1.0))
    out = []
    for c in find_contours(f, level):
        xy = np.column_stack([x0 + (c[:, 1] - 1 + 0.5) * h, y0 + (c[:, 0] - 1 + 0.5) * h])
        out.append(xy)
    return out


def smoothed_field(field, *, low, smoothing=1.0, solid=None, background=None):
    """The field whose level sets are the fronts: ``field`` with ``low`` on ``solid``, Gaussian-smoothed, ``low`` on ``solid``.

    ``smoothing`` is the Gaussian sigma in cells (0: none; ``mode="nearest"`` at the box's edges).
    With ``background`` (this function's result for a field that is 0 on the floor), only the
    bounding box of the floor cells where ``field`` is not 0 is smoothed, on a sub-array reaching
    two kernel radii beyond it; outside one radius the result is ``background``, inside it the
    same sums in the same order as on the whole grid: the array is equal to the whole-grid one.

    >>> f = np.zeros((30, 40)); f[10:14, 5:9] = 1.0
    >>> solid = np.zeros(f.shape, bool); solid[:, -2:] = True
    >>> bg = smoothed_field(np.zeros(f.shape), low=-0.5, solid=solid)
    >>> bool(np.array_equal(smoothed_field(f, low=-0.5, solid=solid, background=bg),
    ...                     smoothed_field(f, low=-0.5, solid=solid)))
    True
    """
    # deferred: scipy.ndimage is slow to import, and only front tracking needs it
    from scipy.ndimage import gaussian_filter

    f = np.asarray(field, dtype=float)
    if smoothing <= 0:
        return f if solid is None else np.where(solid, low, f)
    if background is None:
        if solid is not None:
            f = np.where(solid, low, f)
        f = gaussian_filter(f, sigma=smoothing, mode="nearest", truncate=_TRUNCATE)
        return f if solid is None else np.where(solid, low, f)
    active = f != 0 if solid is None else (f != 0) & ~solid
    if not active.any():
        return background
    r = int(_TRUNCATE * float(smoothing) + 0.5) + 1  # the kernel's radius in scipy, plus one cell to spare
    rows, cols = np.flatnonzero(active.any(axis=1)), np.flatnonzero(active.any(axis=0))
    n = f.shape
    lo = (max(rows[0] - 2 * r, 0), max(cols[0] - 2 * r, 0))
    hi = (min(rows[-1] + 1 + 2 * r, n[0]), min(cols[-1] + 1 + 2 * r, n[1]))
    box = np.s_[lo[0]:hi[0], lo[1]:hi[1]]
    sub = f[box] if solid is None else np.where(solid[box], low, f[box])
    sub = gaussian_filter(sub, sigma=smoothing, mode="nearest", truncate=_TRUNCATE)
    if solid is not None:
        sub = np.where(solid[box], low, sub)
    # the exact part: one radius inside the sub-array, except where it ends at the grid's edge
    a = [r if lo[k] > 0 else 0 for k in (0, 1)]
    b = [hi[k] - lo[k] - (r if hi[k] < n[k] else 0) for k in (0, 1)]
    out = background.copy()
    out[lo[0] + a[0]:lo[0] + b[0], lo[1] + a[1]:lo[1] + b[1]] = sub[a[0]:b[0], a[1]:b[1]]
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
    """:class:`Fronts` of a density field ``rho`` on ``grid``.

    The smoothed walls (the field of an empty floor) are computed once per grid and level
    (kept in :attr:`crowdfv.grid.Grid.memo`); each call smooths only the crowd's bounding box.
    """
    solid = ~grid.floor
    kw = dict(x0=grid.x0, y0=grid.y0, h=grid.h, smoothing=smoothing, solid=solid)
    pk = ed = []
    if rho.max(initial=0.0) >= rho_max * PACKED_FRACTION:
        packed = (rho >= rho_max * PACKED_FRACTION).astype(float)
        pk = contours(packed, 0.5, **kw, background=_background(grid, low=0.5 - 1.0, smoothing=smoothing))
    lvl = edge_fraction * rho_ref
    if rho_ref > 0 and rho.max() > lvl:
        ed = contours(rho, lvl, **kw, background=_background(grid, low=lvl - 1.0, smoothing=smoothing))
    return Fronts(t=float(t), packed=pk, edge=ed)


def _background(grid, *, low, smoothing):
    """:func:`smoothed_field` of an empty floor on ``grid`` (computed once per grid, ``low`` and ``smoothing``)."""
    key = ("fronts.background", float(low), float(smoothing))
    if key not in grid.memo:
        bg = smoothed_field(np.zeros(grid.shape), low=low, smoothing=smoothing, solid=~grid.floor)
        bg.flags.writeable = False
        grid.memo[key] = bg
    return grid.memo[key]
