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
    f = np.asarray(field, dtype=float)
    low = float(level) - 1.0 if solid_value is None else solid_value
    if background is None or smoothing <= 0:
        f = smoothed_field(f, low=low, smoothing=smoothing, solid=solid)
        return _trace(np.pad(f, 1, mode="constant", constant_values=min(low, float(f.min()) - 1.0)), level,
                      x0=x0, y0=y0, h=h)
    box = _box(f != 0 if solid is None else (f != 0) & ~solid, smoothing)
    return _trace(_padded(background, box, lambda sl: f[sl], low=low, smoothing=smoothing, solid=solid), level,
                  x0=x0, y0=y0, h=h)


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
    f = np.asarray(field, dtype=float)
    if smoothing <= 0:
        return f if solid is None else np.where(solid, low, f)
    if background is None:
        return _smooth(f, low=low, smoothing=smoothing, solid=solid)
    box = _box(f != 0 if solid is None else (f != 0) & ~solid, smoothing)
    if box is None:
        return background
    out = background.copy()
    _fill(out, f[box[0][0]:box[0][1], box[1][0]:box[1][1]], box, low=low, smoothing=smoothing, solid=solid)
    return out


def _smooth(f, *, low, smoothing, solid):
    # deferred: scipy.ndimage is slow to import, and only front tracking needs it
    from scipy.ndimage import gaussian_filter

    if solid is not None:
        f = np.where(solid, low, f)
    f = gaussian_filter(f, sigma=smoothing, mode="nearest", truncate=_TRUNCATE)
    return f if solid is None else np.where(solid, low, f)


def _radius(smoothing):
    """The Gaussian kernel's radius in cells as scipy.ndimage computes it, plus one to spare."""
    return int(_TRUNCATE * float(smoothing) + 0.5) + 1


def _box(active, smoothing):
    """``((j0, j1), (i0, i1))``: the bounding box of ``active`` grown by two kernel radii (clipped), or None."""
    rows = np.flatnonzero(active.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(active.any(axis=0))
    r2 = 2 * _radius(smoothing)
    n = active.shape
    return (max(rows[0] - r2, 0), min(rows[-1] + 1 + r2, n[0])), (max(cols[0] - r2, 0), min(cols[-1] + 1 + r2, n[1]))


def _fill(out, sub, box, *, low, smoothing, solid):
    """Smooth ``sub`` (the field on ``box``) and write it into ``out`` (the background) where it is exact.

    Exact: one radius inside the box, except where the box ends at the grid's edge; beyond
    one radius of the field's support the whole-grid result is the background itself.
    """
    (j0, j1), (i0, i1) = box
    r = _radius(smoothing)
    sub = _smooth(sub, low=low, smoothing=smoothing, solid=None if solid is None else solid[j0:j1, i0:i1])
    n = out.shape
    a0, a1 = (r if j0 > 0 else 0), (r if i0 > 0 else 0)
    b0, b1 = (j1 - j0) - (r if j1 < n[0] else 0), (i1 - i0) - (r if i1 < n[1] else 0)
    out[j0 + a0:j0 + b0, i0 + a1:i0 + b1] = sub[a0:b0, a1:b1]


def _padded(background, box, sub_of, *, low, smoothing, solid):
    """The smoothed field padded by one cell of "outside" (as ``np.pad`` would), from ``sub_of(box slices)``."""
    n = background.shape
    fpad = np.empty((n[0] + 2, n[1] + 2))
    inner = fpad[1:-1, 1:-1]
    inner[...] = background
    if box is not None:
        _fill(inner, sub_of(np.s_[box[0][0]:box[0][1], box[1][0]:box[1][1]]), box, low=low, smoothing=smoothing,
              solid=solid)
    c = min(low, float(inner.min()) - 1.0)
    fpad[0, :] = fpad[-1, :] = c
    fpad[:, 0] = fpad[:, -1] = c
    return fpad


def _trace(fpad, level, *, x0, y0, h):
    """Contours (metres) of a field padded by one cell."""
    # deferred: scikit-image is slow to import, and only front tracking needs it
    from skimage.measure import find_contours

    out = []
    for c in find_contours(fpad, level):
        out.append(np.column_stack([x0 + (c[:, 1] - 1 + 0.5) * h, y0 + (c[:, 0] - 1 + 0.5) * h]))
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
    (kept in :attr:`crowdfv.grid.Grid.memo`); each call smooths only the bounding box of the
    floor cells where ``rho`` is not 0 (plus two kernel radii): the same contours, to the last
    bit, as smoothing the whole grid.
    """
    solid = ~grid.floor
    kw = dict(x0=grid.x0, y0=grid.y0, h=grid.h)
    thr = rho_max * PACKED_FRACTION
    lvl = edge_fraction * rho_ref
    want_packed = bool(rho.max(initial=0.0) >= thr)
    want_edge = bool(rho_ref > 0 and rho.max() > lvl)
    if smoothing <= 0:
        pk = contours((rho >= thr).astype(float), 0.5, **kw, smoothing=0, solid=solid) if want_packed else []
        ed = contours(rho, lvl, **kw, smoothing=0, solid=solid) if want_edge else []
        return Fronts(t=float(t), packed=pk, edge=ed)
    box = _box((rho != 0) & grid.floor, smoothing) if (want_packed or want_edge) else None
    pk = ed = []
    if want_packed:
        low = 0.5 - 1.0
        pk = _trace(_padded(_background(grid, low=low, smoothing=smoothing), box,
                            lambda sl: (rho[sl] >= thr).astype(float), low=low, smoothing=smoothing, solid=solid),
                    0.5, **kw)
    if want_edge:
        low = lvl - 1.0
        ed = _trace(_padded(_background(grid, low=low, smoothing=smoothing), box, lambda sl: rho[sl],
                            low=low, smoothing=smoothing, solid=solid), lvl, **kw)
    return Fronts(t=float(t), packed=pk, edge=ed)


def _background(grid, *, low, smoothing):
    """:func:`smoothed_field` of an empty floor on ``grid`` (computed once per grid, ``low`` and ``smoothing``)."""
    key = ("fronts.background", float(low), float(smoothing))
    if key not in grid.memo:
        bg = smoothed_field(np.zeros(grid.shape), low=low, smoothing=smoothing, solid=~grid.floor)
        bg.flags.writeable = False
        grid.memo[key] = bg
    return grid.memo[key]
