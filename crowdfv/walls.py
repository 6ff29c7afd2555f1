"""Walls that survive any cell size: conservative rasterisation of thin walls, and the opening check.

A cell belongs to a wall when its centre lies inside the wall (the rule of
every shape, :mod:`crowdfv.shapes`). That rule keeps a wall whose thickness
is at least about one cell (every row and column of centres crossing it has
a centre inside), but a wall thinner than a cell can fall between two rows
of centres and vanish: a 10 cm partition at 0.25 m cells leaves no wall cell
and people walk through it. A DXF ``LINE`` has no thickness at all.

The rule here, applied by :func:`crowdfv.grid.build_grid`:

* The *thin* part of the walls (the part a disk of diameter
  :data:`THIN_CELLS` cells cannot sweep, found by a morphological opening
  with mitred corners, so square corners of thick walls are not thin) and
  every zero-thickness wall (lines, arcs) is rasterised *conservatively*:
  every cell the wall touches is solid (for areas: whose interior the wall's
  interior meets; for lines: whose closed square the line meets). A chain of
  face-neighbour cells that avoids every such cell is a connected set that
  avoids the wall, so it cannot cross the wall: the wall separates at every
  cell size, its two sides never leak into each other.
* Thick walls keep the cell-centre rule, so scenes whose walls are at least
  1.5 cells thick rasterise exactly as before.
* Exits still win over walls (doors are cut into walls).
* A gap between walls (a door) loses up to one cell at each jamb. A gap the
  grid closes altogether would silently disconnect two rooms; instead
  :func:`check_openings` compares the connected parts of the continuous floor
  with those of the grid and raises a one-line :class:`~crowdfv.scene.SceneError`
  naming where the opening is and the cell size that closes it.

Examples
--------
>>> import shapely
>>> wall = shapely.box(2.95, 0.0, 3.05, 3.0)       # a 10 cm partition
>>> bool(thin_part(wall, h=0.25).equals(wall))      # thinner than 1.5 cells: all of it is thin
True
>>> thin_part(shapely.box(0.0, 0.0, 1.0, 3.0), h=0.25).is_empty
True
>>> touched_cells(wall, x0=0.0, y0=0.0, h=0.25, nx=24, ny=12).sum(axis=0).nonzero()[0].tolist()
[11, 12]
"""

from __future__ import annotations

import numpy as np
import shapely

__all__ = ["THIN_CELLS", "thin_part", "touched_cells", "check_openings", "cell_components"]

#: walls thinner than this many cells are rasterised conservatively (the centre rule keeps walls
#: of one cell and more; the margin covers slanted walls and round-off at the sides)
THIN_CELLS = 1.5
#: parts of a wall smaller than this fraction of a cell's area are round-off of the opening
_SLIVER = 1e-9
#: areas are shrunk by this fraction of a cell before their touched cells are found (round-off)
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


def touched_cells(geom, *, x0, y0, h, nx, ny):
    """Cells (``(ny, nx)`` mask) that ``geom`` touches: for areas, the cells whose interior its interior
    meets; for lines and points, the cells whose closed square it meets."""
    out = np.zeros((ny, nx), dtype=bool)
    if geom is None or geom.is_empty:
        return out
    for piece in _chunks(geom, h):
        if piece.area > 0:  # round-off of a wall that ends on a grid line must not touch the next cell
            shrunk = piece.buffer(-_ROUNDOFF * h, join_style="mitre")
            piece = shrunk if not shrunk.is_empty else piece.boundary
        bx0, by0, bx1, by1 = piece.bounds
        i0 = max(0, int(np.floor((bx0 - x0) / h)) - 1)
        i1 = min(nx, int(np.floor((bx1 - x0) / h)) + 2)
        j0 = max(0, int(np.floor((by0 - y0) / h)) - 1)
        j1 = min(ny, int(np.floor((by1 - y0) / h)) + 2)
        if i0 >= i1 or j0 >= j1:
            continue
        ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1))
        cells = shapely.box(x0 + ii * h, y0 + jj * h, x0 + (ii + 1) * h, y0 + (jj + 1) * h)
        shapely.prepare(piece)
        hit = shapely.intersects(piece, cells)
        if piece.area > 0:
            hit &= ~shapely.touches(piece, cells)  # interiors meet, not only the boundaries
        out[j0:j1, i0:i1] |= hit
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
