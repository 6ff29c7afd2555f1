"""Front tracking: the packed zone's boundary and the crowd's edge as sub-cell contours.

Both fronts are level sets of smooth functions built from the state, not
of raw density (whose values near rho_max give hundreds of noise islands):

- packed front: the 1/2 level of the Gaussian-smoothed indicator of packed
  cells (``rho >= rho_max (1 - 1e-6)``);
- crowd edge: the level ``edge_fraction * rho_ref`` of the smoothed density.

Contours come from :func:`skimage.measure.find_contours` (marching squares,
linear interpolation between cell centres: sub-cell positions). Walls
(solid cells) and the outside of the box neither add to the smoothing nor
dilute it (normalised convolution over the floor), and a solid cell next
to the floor takes the mirror value ``2 level - f`` of its largest floor
neighbour ``f`` (kept below the level), so that a contour meets a wall at
the wall's face: a front ends at walls instead of half a cell short, and a
crowd's edge along a wall runs on its face, not into it. A ring of solid
cells around the box closes every contour.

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

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["contours", "contour_length", "contour_area", "Fronts", "track_fronts", "PACKED_FRACTION"]

#: a cell counts as packed when rho >= rho_max * PACKED_FRACTION
PACKED_FRACTION = 1.0 - 1e-6


def contours(field, level, *, x0, y0, h, smoothing=1.0, solid=None, memo=None):
    """Closed contours of ``field`` at ``level``, in metres, as a list of ``(m, 2)`` arrays (x, y).

    ``smoothing`` is the Gaussian sigma in cells (0: none), a normalised
    convolution over the floor (the cells not ``solid``). Solid cells and
    the outside of the box are walls: a contour meets them at their faces
    (see the module docstring).

    ``memo``: a dict that belongs to this ``solid`` (:attr:`crowdfv.grid.Grid.memo`). Given,
    the arrays that depend on the walls alone are kept in it, and the smoothing runs only on
    the bounding box of the floor cells where ``field`` is not 0, plus a margin: the same
    contours, to the last bit, as smoothing the whole grid (:func:`_contours_on_box`).

    >>> f = np.zeros((3, 6)); f[:, :2] = 1.0                 # the left 2 columns above the level
    >>> solid = np.zeros((3, 6), bool); solid[:, 3] = True   # a wall in column 3
    >>> c, = contours(f, 0.5, x0=0.0, y0=0.0, h=1.0, smoothing=0.0, solid=solid)
    >>> float(c[:, 0].min()), float(c[:, 0].max()), float(c[:, 1].min()), float(c[:, 1].max())
    (0.0, 2.0, 0.0, 3.0)
    """
    from scipy.ndimage import gaussian_filter  # deferred: slow to import, and only front tracking needs it
    from skimage.measure import find_contours  # deferred: scikit-image is slow to import (fronts only)

    lvl = float(level)
    f = np.asarray(field, dtype=float)
    if memo is not None and smoothing > 0:
        return _contours_on_box(f, lvl, x0=x0, y0=y0, h=h, smoothing=smoothing, solid=solid, memo=memo)
    floor = np.ones(f.shape, dtype=bool) if solid is None else ~np.asarray(solid, dtype=bool)
    floor = np.pad(floor, 1, mode="constant", constant_values=False)   # the box's outside is a wall
    f = np.where(floor, np.pad(f, 1, mode="constant", constant_values=0.0), 0.0)
    if smoothing > 0:
        weight = gaussian_filter(floor.astype(float), sigma=smoothing, mode="constant")
        f = gaussian_filter(f, sigma=smoothing, mode="constant")
        f = np.where(floor, f / np.where(weight > 0, weight, 1.0), 0.0)
    f = _wall_values(f, floor, lvl)
    out = []
    for c in find_contours(f, lvl):
        c = _end_at_faces(c, floor)
        xy = np.column_stack([x0 + (c[:, 1] - 1 + 0.5) * h, y0 + (c[:, 0] - 1 + 0.5) * h])
        out.append(xy)
    return out


#: the Gaussian kernel's half-width in sigmas (scipy.ndimage's default ``truncate``)
_TRUNCATE = 4.0


def _walls_only(shape, solid, smoothing, level, memo):
    """``(floor, weight, empty)`` on the padded box: the floor mask, the smoothed floor and the field of an
    empty floor."""
    from scipy.ndimage import gaussian_filter  # deferred: slow to import, and only front tracking needs it

    key = ("fronts.walls", tuple(shape), float(smoothing), float(level))
    if key not in memo:
        floor = np.ones(shape, dtype=bool) if solid is None else ~np.asarray(solid, dtype=bool)
        floor = np.pad(floor, 1, mode="constant", constant_values=False)
        weight = gaussian_filter(floor.astype(float), sigma=smoothing, mode="constant", truncate=_TRUNCATE)
        empty = _wall_values(np.zeros(floor.shape), floor, level)
        for a in (floor, weight, empty):
            a.flags.writeable = False
        memo[key] = (floor, weight, empty)
    return memo[key]


def _contours_on_box(f, lvl, *, x0, y0, h, smoothing, solid, memo):
    """:func:`contours` with the smoothing on the field's bounding box only; the same contours bit for bit.

    The field is 0 outside the box ``B`` of its nonzero floor cells. The smoothed field
    (a convolution with zero padding) is then exactly 0 beyond one kernel radius ``r`` of
    ``B``, and the wall values (which read the 4 neighbours) differ from those of an empty
    floor only within ``r + 1``. So ``B`` grown by ``r + 3`` is smoothed with the same
    zero padding (the same sums, in the same order, as on the whole box), and its interior
    (one cell in, except at the box's edge) replaces the empty floor's field there.

    >>> f = np.zeros((40, 50)); f[10:15, 20:26] = 3.0; f[12, 22] = 5.0
    >>> solid = np.zeros(f.shape, bool); solid[:, 30] = True; solid[25:, :] = True
    >>> kw = dict(x0=0.0, y0=0.0, h=0.1, smoothing=1.0, solid=solid)
    >>> a, b = contours(f, 2.0, **kw, memo={}), contours(f, 2.0, **kw)
    >>> len(a) == len(b) and all(np.array_equal(p, q) for p, q in zip(a, b))
    True
    """
    from scipy.ndimage import gaussian_filter  # deferred: slow to import, and only front tracking needs it
    from skimage.measure import find_contours  # deferred: scikit-image is slow to import (fronts only)

    floor, weight, empty = _walls_only(f.shape, solid, smoothing, lvl, memo)
    active = f != 0 if solid is None else (f != 0) & ~np.asarray(solid, dtype=bool)
    rows = np.flatnonzero(active.any(axis=1))
    out = empty
    if rows.size:
        cols = np.flatnonzero(active.any(axis=0))
        m = int(_TRUNCATE * float(smoothing) + 0.5) + 3  # scipy's kernel radius, plus 3 (see above)
        N = floor.shape
        # the grown box in padded indices (field row j is padded row j + 1), clipped to the padded box
        a0, a1 = max(rows[0] + 1 - m, 0), min(rows[-1] + 2 + m, N[0])
        b0, b1 = max(cols[0] + 1 - m, 0), min(cols[-1] + 2 + m, N[1])
        sub = np.zeros((a1 - a0, b1 - b0))
        r0, r1 = max(a0 - 1, 0), min(a1 - 1, f.shape[0])
        c0, c1 = max(b0 - 1, 0), min(b1 - 1, f.shape[1])
        sub[r0 + 1 - a0:r1 + 1 - a0, c0 + 1 - b0:c1 + 1 - b0] = f[r0:r1, c0:c1]
        fl, w = floor[a0:a1, b0:b1], weight[a0:a1, b0:b1]
        sub = np.where(fl, sub, 0.0)
        sub = gaussian_filter(sub, sigma=smoothing, mode="constant", truncate=_TRUNCATE)
        sub = _wall_values(np.where(fl, sub / np.where(w > 0, w, 1.0), 0.0), fl, lvl)
        i0, j0 = (1 if a0 > 0 else 0), (1 if b0 > 0 else 0)
        i1, j1 = (a1 - a0) - (1 if a1 < N[0] else 0), (b1 - b0) - (1 if b1 < N[1] else 0)
        out = empty.copy()
        out[a0 + i0:a0 + i1, b0 + j0:b0 + j1] = sub[i0:i1, j0:j1]
    res = []
    for c in find_contours(out, lvl):
        c = _end_at_faces(c, floor)
        res.append(np.column_stack([x0 + (c[:, 1] - 1 + 0.5) * h, y0 + (c[:, 0] - 1 + 0.5) * h]))
    return res


def _wall_values(f, floor, level):
    """``f`` on the floor; on a solid cell ``min(2 level - max of its floor neighbours, level - margin)``.

    Linear interpolation between a floor cell of value ``a >= level`` and its
    solid neighbour of value ``2 level - a`` crosses the level half-way, at
    the face between them. Solid cells without a floor neighbour (4-way) get
    ``level - 1 - |level|``; every solid cell stays below the level, so
    contours close along walls.
    """
    ny, nx = f.shape
    best = np.full(f.shape, -np.inf)
    g = np.where(floor, f, -np.inf)
    best[1:, :] = np.maximum(best[1:, :], g[:-1, :])
    best[:-1, :] = np.maximum(best[:-1, :], g[1:, :])
    best[:, 1:] = np.maximum(best[:, 1:], g[:, :-1])
    best[:, :-1] = np.maximum(best[:, :-1], g[:, 1:])
    margin = 1e-6 * max(abs(level), 1.0)
    low = level - 1.0 - abs(level)
    wall = np.where(np.isfinite(best), np.minimum(2.0 * level - best, level - margin), low)
    return np.where(floor, f, wall)


def _end_at_faces(c, floor):
    """Square off the corner where a contour leaves the floor for a wall face.

    ``c`` holds marching-squares vertices ``(row, col)`` in cell-centre
    index coordinates. Where a vertex ``P`` crossing between two floor
    cells of a row (column) next to a wall is followed (or preceded) by a
    vertex ``Q`` on that wall's face, the segment ``P Q`` cuts the corner
    of the cell; the foot of ``P`` on the face, ``R``, is put between them,
    so the front meets the wall at its own position along it.
    """
    if len(c) < 2:
        return c
    ny, nx = floor.shape

    def on_line(v):
        return abs(v - round(v)) < 1e-9

    def is_floor(j, i):
        return 0 <= j < ny and 0 <= i < nx and bool(floor[j, i])

    def foot(p, q):
        for a in (0, 1):                       # a: the axis along which p sits on a line of cell centres
            b = 1 - a
            if not on_line(p[a]) or on_line(p[b]) or not on_line(q[a] - 0.5):
                continue
            side = q[a] - p[a]
            if abs(abs(side) - 0.5) > 1e-9:
                continue
            k = int(math.floor(p[b] + 0.5))        # the cell whose face the foot lies on
            inner = [int(round(p[a])), k]
            outer = [int(round(p[a] + 2 * side)), k]
            if a == 1:
                inner.reverse()
                outer.reverse()
            if is_floor(*inner) and not is_floor(*outer):
                r = np.empty(2)
                r[a], r[b] = q[a], p[b]
                return r
        return None

    # the pairs that may have a foot (foot's first tests, on all pairs at once); foot decides on them
    P, Q = c[:-1], c[1:]
    maybe = np.zeros(len(P), dtype=bool)
    for p, q in ((P, Q), (Q, P)):
        for a in (0, 1):
            maybe |= (_on_line(p[:, a]) & ~_on_line(p[:, 1 - a]) & _on_line(q[:, a] - 0.5)
                      & (np.abs(np.abs(q[:, a] - p[:, a]) - 0.5) <= 1e-9))
    at, feet = [], []
    for k in np.flatnonzero(maybe):
        r = foot(P[k], Q[k])
        if r is None:
            r = foot(Q[k], P[k])
        if r is not None:
            at.append(k + 1)
            feet.append(r)
    return np.insert(c, at, feet, axis=0) if at else np.array(c)


def _on_line(v):
    """``on_line`` of :func:`_end_at_faces` on an array: within 1e-9 of a whole number."""
    return np.abs(v - np.round(v)) < 1e-9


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

    The arrays that depend on the walls alone are computed once per grid (kept in
    :attr:`crowdfv.grid.Grid.memo`), and each output smooths only the crowd's bounding box:
    the same contours, to the last bit, as on the whole grid (:func:`contours` with ``memo``).
    """
    solid = ~grid.floor
    packed = (rho >= rho_max * PACKED_FRACTION).astype(float)
    kw = dict(x0=grid.x0, y0=grid.y0, h=grid.h, smoothing=smoothing, solid=solid, memo=grid.memo)
    pk = contours(packed, 0.5, **kw) if packed.any() else []
    lvl = edge_fraction * rho_ref
    ed = contours(rho, lvl, **kw) if (rho_ref > 0 and rho.max() > lvl) else []
    return Fronts(t=float(t), packed=pk, edge=ed)
