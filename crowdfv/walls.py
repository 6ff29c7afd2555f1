"""Walls that survive any cell size: thin walls cut every face they cross, and the opening check.

A cell belongs to a wall when its centre lies inside the wall (the rule of
every shape, :mod:`crowdfv.shapes`). That rule keeps a wall whose thickness
is at least about one cell (every row and column of centres crossing it has
a centre inside), but a wall thinner than a cell can fall between two rows
of centres and vanish: a 10 cm partition at 0.25 m cells leaves no wall cell
and people walk through it. A DXF ``LINE`` has no thickness at all.

The rule here, applied by :func:`crowdfv.grid.build_grid`:

* Along the *thin* part of the walls (the part a square of
  :data:`THIN_CELLS` cells cannot sweep, found by a morphological opening
  with mitred corners, so square corners of thick walls are not thin) and
  along every zero-thickness wall (lines, arcs), every pair of face-neighbour
  cells whose centre-to-centre segment meets the wall gets one solid cell
  (the one nearer the wall), unless the centre rule made one of them solid
  already (:func:`crossing_cells`). A walk from centre to centre through free
  cells then never meets the wall, so it cannot cross it: the wall separates
  at every cell size. Where the centre rule already separates nothing is
  added, and thick walls keep the centre rule alone, so the example scenes
  rasterise exactly as before.
* Exits still win over walls (doors are cut into walls first; an exit cell
  is never the one made solid, its neighbour is).
* A gap between walls (a door) keeps its width to within half a cell at each
  jamb, as with the centre rule. A gap the grid closes altogether would
  silently disconnect two rooms; instead :func:`check_openings` compares the
  connected parts of the continuous floor with those of the grid and raises a
  one-line :class:`~crowdfv.scene.SceneError` naming where the opening is and
  the cell size that closes it.

Examples
--------
>>> import shapely
>>> wall = shapely.box(2.95, 0.0, 3.05, 3.0)       # a 10 cm partition
>>> bool(thin_part(wall, h=0.25).equals(wall))      # thinner than 1.5 cells: all of it is thin
True
>>> thin_part(shapely.box(0.0, 0.0, 1.0, 3.0), h=0.25).is_empty
True
>>> none = np.zeros((12, 24), dtype=bool)
>>> cut = crossing_cells(wall, blocked=none, keep=none, x0=0.0, y0=0.0, h=0.25, nx=24, ny=12)
>>> cut.sum(axis=0).nonzero()[0].tolist(), int(cut.sum())        # one column, every row
([11], 12)
"""

from __future__ import annotations

import numpy as np
import shapely

__all__ = ["THIN_CELLS", "thin_part", "crossing_cells", "check_openings", "cell_components"]

#: walls thinner than this many cells are rasterised conservatively (the centre rule keeps walls
#: of one cell and more; the margin covers slanted walls and round-off at the sides)
THIN_CELLS = 1.5
#: parts of a wall smaller than this fraction of a cell's area are round-off of the opening
_SLIVER = 1e-9
#: areas are shrunk by this fraction of a cell before the segments that meet them are found (round-off)
_ROUNDOFF = 1e-6
#: wall pieces are split into chunks of at most this many cells across before their cells are tested
_CHUNK_CELLS = 32


def thin_part(walls, *, h):
    """The part of the area ``walls`` thinner than :data:`THIN_CELLS` cells of side ``h``.

    The opening (erosion, then dilation, mitred corners) by half that
    thickness keeps what a square of that side can sweep; the rest is thin.
    """
    if walls is None or walls.is_empty:
        return shapely.Polygon()
    r = 0.5 * THIN_CELLS * h
    opened = walls.buffer(-r, join_style="mitre").buffer(r, join_style="mitre")
    thin = walls.difference(opened)
    parts = [p for p in shapely.get_parts(thin) if p.area > _SLIVER * h * h]
    return shapely.union_all(parts) if parts else shapely.Polygon()


def _chunks(geom, h):
    """Pieces of ``geom`` with small bounding boxes (lines into segments, areas by a grid of tiles)."""
    step = _CHUNK_CELLS * h
    for part in shapely.get_parts(geom):
        if part.is_empty:
            continue
        if part.geom_type in ("LineString", "LinearRing"):
            coords = shapely.get_coordinates(shapely.segmentize(part, step))
            for a, b in zip(coords[:-1], coords[1:]):
                yield shapely.LineString([a, b])
            continue
        x0, y0, x1, y1 = part.bounds
        if max(x1 - x0, y1 - y0) <= step:
            yield part
            continue
        for xa in np.arange(x0, x1, step):
            for ya in np.arange(y0, y1, step):
                piece = part.intersection(shapely.box(xa, ya, xa + step, ya + step))
                if not piece.is_empty and piece.area > 0:
                    yield piece


def crossing_cells(geom, *, blocked, keep, x0, y0, h, nx, ny):
    """Cells to make solid so that no pair of face neighbours joins across ``geom`` (``(ny, nx)`` mask).

    For every pair of face-neighbour cells whose centre-to-centre segment
    meets ``geom``, and neither of which is ``blocked`` already (walls by the
    centre rule), the cell whose centre is nearer to ``geom`` becomes solid
    (the lower one on a tie); a ``keep`` cell (an exit) is never chosen, its
    neighbour is. Every walk from centre to centre through free cells then
    avoids ``geom``, so it cannot cross it; and where the centre rule already
    separates, nothing is added.
    """
    out = np.zeros((ny, nx), dtype=bool)
    if geom is None or geom.is_empty:
        return out
    for piece in _chunks(geom, h):
        if piece.area > 0:  # round-off of a wall that ends on a grid line must not reach the next centre
            shrunk = piece.buffer(-_ROUNDOFF * h, join_style="mitre")
            piece = shrunk if not shrunk.is_empty else piece.boundary
        bx0, by0, bx1, by1 = piece.bounds
        i0 = max(0, int(np.floor((bx0 - x0) / h - 0.5)) - 1)
        i1 = min(nx, int(np.floor((bx1 - x0) / h + 0.5)) + 2)
        j0 = max(0, int(np.floor((by0 - y0) / h - 0.5)) - 1)
        j1 = min(ny, int(np.floor((by1 - y0) / h + 0.5)) + 2)
        if i1 - i0 < 1 or j1 - j0 < 1:
            continue
        shapely.prepare(piece)
        jj, ii = np.mgrid[j0:j1, i0:i1]
        stop = blocked | out
        for dj, di in ((0, 1), (1, 0)):
            a_j, a_i = jj[: jj.shape[0] - dj, : jj.shape[1] - di], ii[: ii.shape[0] - dj, : ii.shape[1] - di]
            a_j, a_i = a_j.ravel(), a_i.ravel()
            b_j, b_i = a_j + dj, a_i + di
            free = ~(stop[a_j, a_i] | stop[b_j, b_i]) & ~(keep[a_j, a_i] & keep[b_j, b_i])
            a_j, a_i, b_j, b_i = a_j[free], a_i[free], b_j[free], b_i[free]
            if a_j.size == 0:
                continue
            ax, ay = x0 + (a_i + 0.5) * h, y0 + (a_j + 0.5) * h
            bx, by = x0 + (b_i + 0.5) * h, y0 + (b_j + 0.5) * h
            segs = shapely.linestrings(np.stack([np.stack([ax, ay], -1), np.stack([bx, by], -1)], 1))
            hit = shapely.intersects(piece, segs)
            if not hit.any():
                continue
            a_j, a_i, b_j, b_i = a_j[hit], a_i[hit], b_j[hit], b_i[hit]
            da = shapely.distance(piece, shapely.points(ax[hit], ay[hit]))
            db = shapely.distance(piece, shapely.points(bx[hit], by[hit]))
            pick_a = (da <= db) & ~keep[a_j, a_i] | keep[b_j, b_i]
            out[a_j[pick_a], a_i[pick_a]] = True
            out[b_j[~pick_a], b_i[~pick_a]] = True
    return out


def cell_components(mask):
    """4-connected (face-neighbour) components of a boolean mask: ``(labels, count)``."""
    from scipy import ndimage

    return ndimage.label(mask)


def check_openings(free, floor, *, x0, y0, h, source, key="domain"):
    """Refuse a grid whose floor splits or joins the connected parts of the continuous ``free`` area.

    ``free`` is the walkable area (floor minus walls, exits included) as a
    shapely geometry; ``floor`` the grid's walkable cells (floor and exits).
    A part of ``free`` covered by two grid components means an opening (a door)
    narrower than the grid can represent at this cell size; a grid component
    spanning two parts of ``free`` means a wall leaks.
    """
    from .scene import SceneError

    labels, n = cell_components(floor)
    if n == 0 or free is None or free.is_empty:
        return
    parts = [p for p in shapely.get_parts(free) if p.area > 0]
    jj, ii = np.nonzero(floor)
    xc = x0 + (ii + 0.5) * h
    yc = y0 + (jj + 0.5) * h
    lab = labels[jj, ii]
    part_of = np.full(lab.shape, -1)
    for k, p in enumerate(parts):
        shapely.prepare(p)
        part_of[shapely.intersects_xy(p, xc, yc) & (part_of < 0)] = k
    for k, p in enumerate(parts):
        comps = np.unique(lab[part_of == k])
        if comps.size < 2:
            continue
        sizes = [(np.count_nonzero(labels == c), c) for c in comps]
        sizes.sort(reverse=True)
        a, b = (_cells_geometry(labels == c, x0=x0, y0=y0, h=h) for _, c in sizes[:2])
        gap = _narrowest(p, a, b, h=h)
        raise SceneError(source, key, f"an opening near ({gap.x:.3g} m, {gap.y:.3g} m) is narrower than "
                         f"the grid can represent at cell = {h:g} m (walls are rasterised so that they never "
                         f"leak, and the grid closes this gap); use a smaller domain.cell or widen the opening")
    for c in np.unique(lab):
        ks = np.unique(part_of[(lab == c) & (part_of >= 0)])
        if ks.size > 1:
            j, i = jj[lab == c][0], ii[lab == c][0]
            raise SceneError(source, key, f"walls leak at cell = {h:g} m: the floor around "
                             f"({x0 + (i + 0.5) * h:.3g} m, {y0 + (j + 0.5) * h:.3g} m) joins parts of the "
                             "plan that the walls separate; use a smaller domain.cell")


def _narrowest(part, a, b, *, h):
    """Where the free area ``part`` is narrower than a cell between the cell sets ``a`` and ``b``."""
    r = 0.5 * h
    narrow = part.difference(part.buffer(-r, join_style="mitre").buffer(r, join_style="mitre"))
    near = [q for q in shapely.get_parts(narrow) if q.distance(a) < h and q.distance(b) < h]
    if near:
        return max(near, key=lambda q: q.area).representative_point()
    return shapely.shortest_line(a, b).centroid


def _cells_geometry(mask, *, x0, y0, h):
    jj, ii = np.nonzero(mask)
    return shapely.union_all(shapely.box(x0 + ii * h, y0 + jj * h, x0 + (ii + 1) * h, y0 + (jj + 1) * h))
