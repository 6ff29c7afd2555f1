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

import dataclasses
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

    ``memo``: a dict that belongs to this ``solid`` (:attr:`crowdfv.grid.Grid.memo`). Given
    (and ``level >= 0``), the arrays that depend on the walls alone are kept in it, the smoothing
    runs only on the bounding box of the cells where ``field`` is not 0, plus a margin, and
    marching squares only on the box of the cells above the level: the same contours, to the
    last bit, as on the whole grid (:func:`_contours_on_box`).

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
    if memo is not None and smoothing > 0 and lvl >= 0:
        box = _box(f != 0)
        return _contours_on_box(None if box is None else f[box], lvl, shape=f.shape, box=box, x0=x0, y0=y0, h=h,
                                smoothing=smoothing, floor=None if solid is None else ~np.asarray(solid, dtype=bool),
                                memo=memo)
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


@dataclass(frozen=True, eq=False)
class _Walls:
    """What :func:`_contours_on_box` keeps per grid, smoothing and level (in :attr:`crowdfv.grid.Grid.memo`).

    On the padded box (one solid cell around the grid) unless said. ``floor``: the floor mask;
    ``deep``: the solid cells without a floor cell among their 4 neighbours; ``weight``: the
    smoothed floor (1 where that is 0: the normalisation's divisor); ``ring``: the solid cells
    with a floor neighbour, as rows and columns (``(k,)`` each), and ``near_floor`` (``(k, 4)``):
    which of their neighbours above, below, left and right are floor; ``values``, ``above``
    (the padded box's size) and ``cells`` (the grid's): scratch buffers, so that an output
    allocates no array of the grid's size. All these are shared by the levels of one grid and
    smoothing; a level's own are ``margin`` and ``low``, the wall values of :func:`_wall_values`.
    """

    floor: np.ndarray
    deep: np.ndarray
    weight: np.ndarray
    ring_rows: np.ndarray
    ring_cols: np.ndarray
    near_floor: np.ndarray
    values: np.ndarray
    above: np.ndarray
    cells: np.ndarray
    margin: float
    low: float


#: the 4 neighbours (row, column offsets) in the order of :attr:`_Walls.near_floor`
_NEAR = ((-1, 0), (1, 0), (0, -1), (0, 1))


def _walls_only(shape, floor, smoothing, level, memo):
    """The :class:`_Walls` of a grid of ``shape`` with this ``floor`` (None: all), computed once (kept in ``memo``).

    One entry per level; an entry of the same grid and smoothing at another level lends it its
    arrays, which do not depend on the level.
    """
    from scipy.ndimage import gaussian_filter  # deferred: slow to import, and only front tracking needs it

    key = ("fronts.walls", tuple(shape), float(smoothing), float(level))
    if key in memo:
        return memo[key]
    margin, low = 1e-6 * max(abs(level), 1.0), level - 1.0 - abs(level)  # as _wall_values
    other = next((v for k, v in memo.items() if k[:3] == key[:3]), None)
    if other is None:
        floor = np.ones(shape, dtype=bool) if floor is None else np.asarray(floor, dtype=bool)
        floor = np.pad(floor, 1, mode="constant", constant_values=False)
        weight = gaussian_filter(floor.astype(float), sigma=smoothing, mode="constant", truncate=_TRUNCATE)
        weight = np.where(weight > 0, weight, 1.0)
        ny, nx = floor.shape
        near_any = np.zeros(floor.shape, dtype=bool)
        near_any[1:, :] |= floor[:-1, :]
        near_any[:-1, :] |= floor[1:, :]
        near_any[:, 1:] |= floor[:, :-1]
        near_any[:, :-1] |= floor[:, 1:]
        rj, ri = np.nonzero(~floor & near_any)
        near_floor = np.zeros((rj.size, 4), dtype=bool)
        for n, (dj, di) in enumerate(_NEAR):
            j, i = rj + dj, ri + di
            inside = (j >= 0) & (j < ny) & (i >= 0) & (i < nx)
            near_floor[inside, n] = floor[j[inside], i[inside]]
        deep = ~floor & ~near_any
        for a in (floor, deep, weight, rj, ri, near_floor):
            a.flags.writeable = False
        other = _Walls(floor=floor, deep=deep, weight=weight, ring_rows=rj, ring_cols=ri, near_floor=near_floor,
                       values=np.zeros(floor.shape), above=np.zeros(floor.shape, dtype=bool),
                       cells=np.zeros(tuple(shape), dtype=bool), margin=margin, low=low)
    memo[key] = dataclasses.replace(other, margin=margin, low=low)
    return memo[key]


def _box(active):
    """``(rows, cols)`` slices of the bounding box of the True cells of ``active``, or None."""
    rows = np.flatnonzero(active.any(axis=1))
    if not rows.size:
        return None
    cols = np.flatnonzero(active.any(axis=0))
    return slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)


def _contours_on_box(f, lvl, *, shape, box, x0, y0, h, smoothing, floor, memo):
    """:func:`contours` on the field's bounding box only; the same contours, to the last bit, as on the whole grid.

    ``f``: the field's values on ``box`` (a pair of slices of the grid of ``shape``, or None for a
    field that is 0 everywhere), the field being 0 outside it; ``lvl >= 0``; ``floor``: the
    grid's floor cells (None: all; the others are solid).

    The field is 0 outside the box ``B`` of its nonzero floor cells. The smoothed field
    (a convolution with zero padding) is then exactly 0 beyond one kernel radius ``r`` of
    ``B``, and the wall values (which read the 4 neighbours) differ from those of an empty
    floor only within ``r + 1``. So ``B`` grown by ``r + 3`` is smoothed with the same
    zero padding (the same sums, in the same order, as on the whole box), and its interior
    (one cell in, except at the box's edge) takes the values the whole box would have there:
    the normalised smoothed field on the floor, the walls next to the floor their values from
    their neighbours (:func:`_wall_values`, on those cells only), the other walls theirs.
    Outside that interior every value is an empty floor's, below every level >= 0, so marching
    squares runs on the bounding box of the cells above the level grown by one (inside the
    interior): no other square has a corner above the level, and the squares inside are visited
    in the same order. Its vertices are recomputed on the whole box's indices, with the formula
    of :func:`skimage.measure.find_contours` (``c0 + (level - a) / (b - a)`` along the cell
    edge from ``a`` at ``c0`` to ``b``), so they are those of the whole box to the last bit.

    >>> f = np.zeros((40, 50)); f[10:15, 20:26] = 3.0; f[12, 22] = 5.0
    >>> solid = np.zeros(f.shape, bool); solid[:, 30] = True; solid[25:, :] = True
    >>> kw = dict(x0=0.0, y0=0.0, h=0.1, smoothing=1.0, solid=solid)
    >>> a, b = contours(f, 2.0, **kw, memo={}), contours(f, 2.0, **kw)
    >>> len(a) == len(b) and all(np.array_equal(p, q) for p, q in zip(a, b))
    True
    """
    from scipy.ndimage import gaussian_filter  # deferred: slow to import, and only front tracking needs it
    from skimage.measure import find_contours  # deferred: scikit-image is slow to import (fronts only)

    walls = _walls_only(shape, floor, smoothing, lvl, memo)
    if box is None:
        return []
    floor = walls.floor
    grown = _grown(box, smoothing, floor.shape)
    inner, field, above = _fill(f, box, grown, walls, smoothing, lvl, gaussian_filter)
    cut = _box(above)
    if cut is None:
        return []
    # the squares with a corner above the level, in the interior's indices: the cut grown by one
    r0, r1 = max(cut[0].start - 1, 0), min(cut[0].stop + 1, field.shape[0])
    c0, c1 = max(cut[1].start - 1, 0), min(cut[1].stop + 1, field.shape[1])
    at = (inner[0].start + r0, inner[1].start + c0)  # where the part starts on the padded box
    res = []
    for c in find_contours(field[r0:r1, c0:c1], lvl):
        c = _end_at_faces(_on_whole_box(c, field, (r0, c0), at, lvl), floor)
        res.append(np.column_stack([x0 + (c[:, 1] - 1 + 0.5) * h, y0 + (c[:, 0] - 1 + 0.5) * h]))
    return res


def _grown(box, smoothing, padded_shape):
    """The box (slices of the grid) grown by the kernel's radius plus 3, in padded indices, clipped."""
    m = int(_TRUNCATE * float(smoothing) + 0.5) + 3  # scipy's kernel radius, plus 3 (see _contours_on_box)
    rows, cols = box
    a0, a1 = max(rows.start + 1 - m, 0), min(rows.stop + 1 + m, padded_shape[0])
    b0, b1 = max(cols.start + 1 - m, 0), min(cols.stop + 1 + m, padded_shape[1])
    return slice(a0, a1), slice(b0, b1)


def _inner(grown, padded_shape):
    """The grown box one cell in (except at the padded box's edge): the cells whose values it decides."""
    (a0, a1), (b0, b1) = (grown[0].start, grown[0].stop), (grown[1].start, grown[1].stop)
    return (slice(a0 + (1 if a0 > 0 else 0), a1 - (1 if a1 < padded_shape[0] else 0)),
            slice(b0 + (1 if b0 > 0 else 0), b1 - (1 if b1 < padded_shape[1] else 0)))


def _scratch(buffer, shape):
    """A C-contiguous ``shape`` view of the start of ``buffer`` (no larger than it)."""
    return buffer.reshape(-1)[:shape[0] * shape[1]].reshape(shape)


def _fill(f, box, grown, walls, smoothing, lvl, gaussian_filter):
    """The field of the whole padded box on the interior of the grown box, in the scratch buffers.

    ``f``: the field on ``box`` (grid indices; bool or float). Returns ``(inner, field, above)``:
    the interior (padded slices), the field there (a view of ``walls.values``: the floor's
    normalised smoothed field, :func:`_wall_values` on the walls) and its floor cells above
    ``lvl`` (a view of ``walls.above``). No array of the box's size is allocated.
    """
    floor, weight = walls.floor, walls.weight
    (a0, a1), (b0, b1) = (grown[0].start, grown[0].stop), (grown[1].start, grown[1].stop)
    sub = _scratch(walls.values, (a1 - a0, b1 - b0))
    sub[...] = 0.0
    rows, cols = box
    # the box in the grown box's indices (grid row j is padded row j + 1)
    sub[rows.start + 1 - a0:rows.stop + 1 - a0, cols.start + 1 - b0:cols.stop + 1 - b0] = f
    np.copyto(sub, 0.0, where=~floor[a0:a1, b0:b1])  # the field on the floor only
    gaussian_filter(sub, sigma=smoothing, mode="constant", truncate=_TRUNCATE, output=sub)
    np.divide(sub, weight[a0:a1, b0:b1], out=sub)  # normalised over the floor (the walls: below)
    inner = _inner(grown, floor.shape)
    # the walls next to the floor in the interior, from their floor neighbours (all within the grown box)
    rj, ri, near = walls.ring_rows, walls.ring_cols, walls.near_floor
    k = np.flatnonzero((rj >= inner[0].start) & (rj < inner[0].stop) & (ri >= inner[1].start) & (ri < inner[1].stop))
    best = np.full(k.size, -np.inf)
    for n, (dj, di) in enumerate(_NEAR):
        j = np.clip(rj[k] + dj - a0, 0, sub.shape[0] - 1)
        i = np.clip(ri[k] + di - b0, 0, sub.shape[1] - 1)
        best = np.maximum(best, np.where(near[k, n], sub[j, i], -np.inf))
    ring = np.minimum(2.0 * lvl - best, lvl - walls.margin)  # as _wall_values (each has a floor neighbour)
    part = (slice(inner[0].start - a0, inner[0].stop - a0), slice(inner[1].start - b0, inner[1].stop - b0))
    field = sub[part]
    above = _scratch(walls.above, field.shape)
    np.greater(field, lvl, out=above)
    np.logical_and(above, floor[inner], out=above)
    np.copyto(field, walls.low, where=walls.deep[inner])
    sub[rj[k] - a0, ri[k] - b0] = ring
    return inner, field, above


def _on_whole_box(c, field, origin, at, lvl):
    """Vertices ``c`` of marching squares on ``field[origin:]``, on the padded box's indices (it starts at ``at``).

    A vertex lies on the edge between two cell centres: one coordinate is a whole number, the
    other ``k + t`` (``k`` the edge's first cell, ``0 <= t < 1``). The whole number is moved
    (exact); ``k + t`` is computed again as :func:`skimage.measure.find_contours` computes it on
    the whole array, ``(k + at) + (level - a) / (b - a)``, from the values ``a``, ``b`` at the
    edge's ends. A vertex on a cell centre (both whole) just moves.
    """
    if at == (0, 0):
        return c
    shift = np.array([float(at[0]), float(at[1])])
    res = c + shift
    for axis in (0, 1):  # the coordinate that is not a whole number
        v = c[:, axis]
        k = np.floor(v)
        off = np.flatnonzero(v != k)
        if not off.size:
            continue
        other = c[off, 1 - axis].astype(np.int64) + origin[1 - axis]  # the whole coordinate, in field's indices
        first = k[off].astype(np.int64) + origin[axis]
        if axis == 0:
            a, b = field[first, other], field[first + 1, other]
        else:
            a, b = field[other, first], field[other, first + 1]
        res[off, axis] = (k[off] + shift[axis]) + (lvl - a) / (b - a)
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
    P, Q = c[:-1], c[1:]
    # the pairs that may have a foot (the first tests of both orders), then the foot of (P, Q), else of (Q, P)
    maybe = np.zeros(len(P), dtype=bool)
    for p, q in ((P, Q), (Q, P)):
        for a in (0, 1):
            maybe |= (_on_line(p[:, a]) & ~_on_line(p[:, 1 - a]) & _on_line(q[:, a] - 0.5)
                      & (np.abs(np.abs(q[:, a] - p[:, a]) - 0.5) <= 1e-9))
    k = np.flatnonzero(maybe)
    if not k.size:
        return np.array(c)
    found, feet = _feet(P[k], Q[k], floor)
    back, feet_back = _feet(Q[k], P[k], floor)
    feet = np.where(found[:, None], feet, feet_back)
    at = found | back
    return np.insert(c, k[at] + 1, feet[at], axis=0) if at.any() else np.array(c)


def _feet(p, q, floor):
    """The foot on a wall face of each pair ``(p[n], q[n])`` of :func:`_end_at_faces`, as ``(found, feet)``.

    For the axis ``a`` along which ``p`` sits on a line of cell centres (the first of 0, 1 that
    fits): ``q`` half a cell away on that axis, on the face between the floor cell next to ``p``
    and the cell beyond it, which is not floor. The foot is ``q``'s coordinate on ``a`` and
    ``p``'s on the other.
    """
    ny, nx = floor.shape
    found = np.zeros(len(p), dtype=bool)
    feet = np.zeros((len(p), 2))

    def is_floor(j, i):
        inside = (j >= 0) & (j < ny) & (i >= 0) & (i < nx)
        return inside & floor[np.clip(j, 0, ny - 1), np.clip(i, 0, nx - 1)]

    for a in (0, 1):
        b = 1 - a
        side = q[:, a] - p[:, a]
        fits = (_on_line(p[:, a]) & ~_on_line(p[:, b]) & _on_line(q[:, a] - 0.5)
                & (np.abs(np.abs(side) - 0.5) <= 1e-9) & ~found)
        k = np.floor(p[:, b] + 0.5).astype(np.int64)  # the cell whose face the foot lies on
        inner = np.round(p[:, a]).astype(np.int64)
        outer = np.round(p[:, a] + 2 * side).astype(np.int64)
        if a == 0:
            hit = fits & is_floor(inner, k) & ~is_floor(outer, k)
        else:
            hit = fits & is_floor(k, inner) & ~is_floor(k, outer)
        feet[hit, a] = q[hit, a]
        feet[hit, b] = p[hit, b]
        found |= hit
    return found, feet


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
    :attr:`crowdfv.grid.Grid.memo`), each output smooths only the crowd's (the packed cells')
    bounding box and contours only the box of the cells above the level: the same contours, to
    the last bit, as on the whole grid (:func:`contours` with ``memo``, :func:`_contours_on_box`).
    """
    lvl = edge_fraction * rho_ref
    edge = rho_ref > 0 and rho.max() > lvl
    if smoothing <= 0 or lvl < 0:  # no box to save: the whole grid (contours' own path)
        kw = dict(x0=grid.x0, y0=grid.y0, h=grid.h, smoothing=smoothing, solid=~grid.floor, memo=grid.memo)
        packed = (rho >= rho_max * PACKED_FRACTION).astype(float)
        pk = contours(packed, 0.5, **kw) if packed.any() else []
        return Fronts(t=float(t), packed=pk, edge=contours(rho, lvl, **kw) if edge else [])
    kw = dict(shape=rho.shape, x0=grid.x0, y0=grid.y0, h=grid.h, smoothing=smoothing, floor=grid.floor,
              memo=grid.memo)
    cells = _walls_only(rho.shape, grid.floor, smoothing, 0.5, grid.memo).cells  # a scratch mask, the grid's shape
    box = _box(np.greater_equal(rho, rho_max * PACKED_FRACTION, out=cells))  # the packed cells' box
    pk = _contours_on_box(cells[box], 0.5, box=box, **kw) if box is not None else []  # the indicator (bool) on it
    ed = []
    if edge:
        box = _box(np.not_equal(rho, 0.0, out=cells))
        ed = _contours_on_box(rho[box], lvl, box=box, **kw)
    return Fronts(t=float(t), packed=pk, edge=ed)
