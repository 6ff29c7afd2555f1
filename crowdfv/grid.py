"""Scene -> FiPy grid and cell masks.

The simulated box is covered by a FiPy :class:`~fipy.meshes.Grid2D` of
square cells of side ``h``. FiPy numbers cells with x fastest, so a cell
vector reshaped to ``(ny, nx)`` is indexed ``[j, i]`` (row = y, column = x);
every array of this package uses that layout. Faces follow FiPy's order:
the ``(ny + 1) * nx`` horizontal faces (normal y) first, then the
``ny * (nx + 1)`` vertical ones (normal x); :func:`fipy_face_vector`
packs our ``(ny, nx + 1)`` x-face and ``(ny + 1, nx)`` y-face arrays in that
order.

Each cell is exactly one of: floor (people walk), exit (absorbing,
pressure 0) or solid (walls, obstacles, outside the floor).

Examples
--------
>>> from crowdfv.scene import parse_scene
>>> scene = parse_scene({"domain": {"bounds": [0, 0, 2, 1], "cell": 0.5,
...     "exit": [{"rect": [1.5, 0.0, 2.5, 1.0]}]}, "run": {"t_end": 1}})
>>> g = build_grid(scene)
>>> g.shape, int(g.floor.sum()), int(g.exit.sum())
((2, 4), 6, 2)
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely

from .scene import Scene, SceneError
from .walls import check_openings, crossing_cells, thin_part

__all__ = ["Grid", "build_grid", "face_neighbours", "open_faces", "exit_cells", "initial_density", "fipy_face_vector",
           "MAP_LEGEND", "read_floor_plan", "DoorOpening", "door_openings", "floor_faces"]

#: Colour legend of PNG floor plans (``[domain] map``), as in cromosim:
#: white floor, black walls, red exits. Other colours are an error.
#: lines (zero-thickness walls) cut the continuous floor as strips this fraction of the box wide
_LINE_WIDTH = 1e-9

MAP_LEGEND = {"floor": (255, 255, 255), "wall": (0, 0, 0), "exit": (255, 0, 0)}


@dataclass(frozen=True, eq=False)
class Grid:
    """A rasterised scene: geometry and cell masks (arrays of shape ``(ny, nx)``)."""

    x0: float
    y0: float
    h: float
    nx: int
    ny: int
    floor: np.ndarray
    exit: np.ndarray
    source: str = "<grid>"
    #: door capacity (persons per metre per second) of each exit cell; nan: uncapped (p = 0)
    capacity: np.ndarray | None = None

    @property
    def capped(self):
        """Exit cells with a door capacity."""
        if self.capacity is None:
            return np.zeros(self.shape, dtype=bool)
        return self.exit & np.isfinite(self.capacity)

    @property
    def shape(self):
        return (self.ny, self.nx)

    @property
    def cell_area(self):
        return self.h * self.h

    @property
    def solid(self):
        """Cells nobody can enter: walls, obstacles, outside the floor."""
        return ~(self.floor | self.exit)

    @cached_property
    def xc(self):
        """x of cell centres, ``(ny, nx)``."""
        return np.broadcast_to(self.x0 + (np.arange(self.nx) + 0.5) * self.h, self.shape)

    @cached_property
    def yc(self):
        """y of cell centres, ``(ny, nx)``."""
        return np.broadcast_to((self.y0 + (np.arange(self.ny) + 0.5) * self.h)[:, None], self.shape)

    @cached_property
    def mesh(self):
        """The FiPy ``Grid2D`` of this grid (built on first use: FiPy is slow to import)."""
        from fipy import Grid2D  # deferred: FiPy is slow to import and only the FiPy view needs it

        return Grid2D(dx=self.h, dy=self.h, nx=self.nx, ny=self.ny) + ((self.x0,), (self.y0,))

    @cached_property
    def memo(self):
        """A dict for arrays derived from this grid alone, computed once by whoever needs them
        (keyed by the caller, e.g. :func:`crowdfv.fronts.track_fronts`'s smoothed wall background)."""
        return {}

    def cell_at(self, j, i):
        """Centre of cell ``[j, i]`` in metres, as a string for messages."""
        return f"({self.x0 + (i + 0.5) * self.h:.3g} m, {self.y0 + (j + 0.5) * self.h:.3g} m)"

    @classmethod
    def from_masks(cls, floor, exit, *, h=1.0, x0=0.0, y0=0.0):
        """A grid straight from boolean masks (tests, benchmarks).

        >>> g = Grid.from_masks(np.ones((2, 3), bool), np.zeros((2, 3), bool), h=0.5)
        >>> g.nx, g.ny, g.cell_area
        (3, 2, 0.25)
        """
        floor = np.asarray(floor, dtype=bool)
        exit = np.asarray(exit, dtype=bool) & ~floor
        return cls(x0=float(x0), y0=float(y0), h=float(h), nx=floor.shape[1], ny=floor.shape[0],
                   floor=floor, exit=exit)


def fipy_face_vector(xface, yface):
    """Pack ``(ny, nx+1)`` x-face and ``(ny+1, nx)`` y-face arrays in FiPy's face order."""
    return np.concatenate([np.ravel(yface), np.ravel(xface)])


def read_floor_plan(path, *, source, key="domain.map"):
    """Read a PNG plan into masks ``(floor, wall, exit)`` with row 0 at the *bottom*.

    Colours must be exactly those of :data:`MAP_LEGEND` (alpha ignored).
    """
    from PIL import Image, UnidentifiedImageError  # deferred: only scenes with a PNG floor plan need Pillow

    try:
        with Image.open(path) as im:
            rgb = np.asarray(im.convert("RGB"))
    except FileNotFoundError:
        raise SceneError(source, key, f"no such file: {path}") from None
    except (UnidentifiedImageError, OSError, ValueError) as err:
        raise SceneError(source, key, f"cannot read the image {path}: {err}") from None
    masks = {name: np.all(rgb == np.array(colour, dtype=rgb.dtype), axis=-1) for name, colour in MAP_LEGEND.items()}
    known = masks["floor"] | masks["wall"] | masks["exit"]
    if not known.all():
        r, c = np.argwhere(~known)[0]
        colour = tuple(int(v) for v in rgb[r, c])
        raise SceneError(source, key, f"{path}: pixel (row {r}, column {c}) has colour {colour}, "
                         "outside the legend (floor white, wall black, exit red)")
    return masks["floor"][::-1], masks["wall"][::-1], masks["exit"][::-1]


def _union(shapes, x, y):
    out = np.zeros(x.shape, dtype=bool)
    for s in shapes:
        out |= s.contains(x, y)
    return out


def _wall_geometry(walls):
    """The walls as shapely geometry: ``(areas, lines)`` (lines: walls of zero thickness)."""
    geoms = [w.geometry for w in walls]
    areas = [g for g in geoms if g.area > 0]
    lines = [g for g in geoms if g.area == 0]
    return shapely.union_all(areas), shapely.union_all(lines)


def _exit_key(d, k):
    """The scene key of exit ``k`` of ``d.all_exit``, for messages."""
    if k < len(d.exit):
        return f"domain.exit[{k}]"
    e = d.all_exit[k]
    return f"domain.plan: exit {e.name!r}" if e.name else f"domain.plan: exit {k - len(d.exit)}"


def _free_geometry(d, wall_area, wall_lines):
    """The walkable area of the scene as geometry: (floor or box) and exits, minus walls not cut by exits."""
    box = shapely.box(*d.bounds)
    base = shapely.union_all([s.geometry for s in d.all_floor]) if d.all_floor else box
    exits = shapely.union_all([e.shape.geometry for e in d.all_exit])
    eps = _LINE_WIDTH * max(d.bounds[2] - d.bounds[0], d.bounds[3] - d.bounds[1])
    solid = shapely.union_all([wall_area, wall_lines.buffer(eps, cap_style="flat")]).difference(exits)
    return base.union(exits).intersection(box).difference(solid)


def build_grid(scene: Scene, *, cell: float | None = None) -> Grid:
    """Rasterise the scene's domain on square cells of side ``cell`` (default ``domain.cell / run.refine``).

    The mesh covers the box with ``ceil(width / h)`` by ``ceil(height / h)``
    cells; a cell whose centre falls outside the box is solid. Floor =
    (floor shapes, or the box) minus walls minus exits; exit cells are exit
    cells even under a wall (doors are cut into walls).
    """
    src = scene.source
    d = scene.domain
    h = float(cell if cell is not None else d.cell / scene.run.refine)
    x0, y0, x1, y1 = d.bounds
    nx = max(1, math.ceil((x1 - x0) / h - 1e-9))
    ny = max(1, math.ceil((y1 - y0) / h - 1e-9))
    if nx * ny > 50_000_000:
        raise SceneError(src, "domain.cell", f"{h:g} m gives {nx} x {ny} cells, more than 5e7; use a coarser cell")
    if nx * ny < 1 or (nx < 2 and ny < 2):
        raise SceneError(src, "domain.cell", f"{h:g} m leaves a single cell in the box; use a finer cell")
    xc = np.broadcast_to(x0 + (np.arange(nx) + 0.5) * h, (ny, nx))
    yc = np.broadcast_to((y0 + (np.arange(ny) + 0.5) * h)[:, None], (ny, nx))
    in_box = (xc <= x1) & (yc <= y1)

    if d.map is not None:
        mfloor, mwall, mexit = read_floor_plan(d.map, source=src)
        py, px = mfloor.shape
        ci = np.clip(((xc - x0) / (x1 - x0) * px).astype(int), 0, px - 1)
        cj = np.clip(((yc - y0) / (y1 - y0) * py).astype(int), 0, py - 1)
        base_floor, map_wall, map_exit = mfloor[cj, ci], mwall[cj, ci], mexit[cj, ci]
    else:
        base_floor = np.ones((ny, nx), dtype=bool)
        map_wall = map_exit = np.zeros((ny, nx), dtype=bool)
    if d.all_floor:
        base_floor = base_floor & _union(d.all_floor, xc, yc) if d.map is not None else _union(d.all_floor, xc, yc)

    exit = map_exit.copy()
    capacity = None
    for k, e in enumerate(d.all_exit):
        cells = e.shape.contains(xc, yc) & in_box
        if not cells.any():
            raise SceneError(src, _exit_key(d, k), f"covers no cell centre at cell = {h:g} m "
                             "(the exit vanishes from the grid; use a smaller domain.cell)")
        exit |= cells
        if e.capacity is not None:
            if capacity is None:
                capacity = np.full((ny, nx), np.nan)
            capacity[cells] = np.fmin(capacity[cells], e.capacity)  # overlapping doors: the tighter one
    exit &= in_box
    wall = map_wall | _union(d.all_wall, xc, yc)
    wall_area, wall_lines = _wall_geometry(d.all_wall)
    if d.all_wall:  # thin walls and lines, less the doors cut into them, cut every face they cross (crowdfv.walls)
        doors = shapely.union_all([e.shape.geometry for e in d.all_exit])
        thin = shapely.union_all([thin_part(wall_area.difference(doors), h=h), wall_lines.difference(doors)])
        wall |= crossing_cells(thin, blocked=wall | ~in_box, keep=exit, x0=x0, y0=y0, h=h, nx=nx, ny=ny)
    floor = base_floor & ~wall & ~exit & in_box
    grid = Grid(x0=float(x0), y0=float(y0), h=h, nx=nx, ny=ny, floor=floor, exit=exit, source=src,
                capacity=capacity)
    if not floor.any():
        raise SceneError(src, "domain", "no floor cell is left (walls and exits cover the whole floor)")
    if d.map is None and d.all_wall:
        check_openings(_free_geometry(d, wall_area, wall_lines), floor | exit, x0=x0, y0=y0, h=h, source=src)
    # an exit must touch the floor through a face, otherwise nobody can leave through it
    touch = face_neighbours(floor)
    for k, e in enumerate(d.all_exit):
        cells = e.shape.contains(xc, yc) & exit
        if not (cells & touch).any():
            raise SceneError(src, _exit_key(d, k), f"touches no floor cell at cell = {h:g} m "
                             "(a door closed by the grid; use a smaller domain.cell or move the exit)")
    return grid


def face_neighbours(mask):
    """Cells that share a face with a cell of ``mask``."""
    out = np.zeros_like(mask)
    out[1:, :] |= mask[:-1, :]
    out[:-1, :] |= mask[1:, :]
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    return out


def open_faces(floor):
    """Faces people may cross: ``(open_x, open_y)``, the faces between two floor cells.

    Shapes ``(ny, nx + 1)`` and ``(ny + 1, nx)``; the faces of the box, and
    those next to a solid or an exit cell, are closed.

    >>> ox, oy = open_faces(np.array([[True, True, False]]))
    >>> ox.astype(int).tolist(), oy.astype(int).tolist()
    ([[0, 1, 0, 0]], [[0, 0, 0], [0, 0, 0]])
    """
    ny, nx = floor.shape
    open_x = np.zeros((ny, nx + 1), dtype=bool)
    open_x[:, 1:-1] = floor[:, :-1] & floor[:, 1:]
    open_y = np.zeros((ny + 1, nx), dtype=bool)
    open_y[1:-1, :] = floor[:-1, :] & floor[1:, :]
    return open_x, open_y


def floor_faces(mask, floor):
    """Faces between each cell of ``mask`` and the floor: ``(x_faces, y_faces)``, counts per cell.

    ``x_faces`` counts the faces with normal x (floor to the left or right),
    ``y_faces`` those with normal y (floor below or above); both are 0 off ``mask``.

    >>> fx, fy = floor_faces(np.array([[False, True]]), np.array([[True, False]]))
    >>> fx.tolist(), fy.tolist()
    ([[0, 1]], [[0, 0]])
    """
    left = np.zeros(mask.shape, dtype=np.int64)
    below = np.zeros(mask.shape, dtype=np.int64)
    left[:, 1:] += floor[:, :-1]
    left[:, :-1] += floor[:, 1:]
    below[1:, :] += floor[:-1, :]
    below[:-1, :] += floor[1:, :]
    return np.where(mask, left, 0), np.where(mask, below, 0)


@dataclass(frozen=True, eq=False)
class DoorOpening:
    """The opening of one capped exit (a connected component of capped exit cells).

    ``width`` (m) is what a door capacity multiplies: the projection of the
    component's faces to the floor, the larger of the y-extent of its x-normal
    floor faces and the x-extent of its y-normal floor faces (rows resp. columns
    that have such a face, times ``h``). It does not depend on how deep the exit
    strip is drawn, and the 0.5 m sides of a strip that sticks into the room do
    not count. ``cells`` are the flat indices of the component's cells that touch
    the floor and ``faces`` their floor faces; the component's budget
    ``capacity * width * dt`` is shared among them in proportion to ``faces``.
    """

    cells: np.ndarray
    faces: np.ndarray
    width: float
    #: how ``width`` was measured: ``"x-normal faces"`` (their y-extent) or ``"y-normal faces"`` (their x-extent)
    measured: str
    #: the y-extent of the x-normal floor faces and the x-extent of the y-normal ones (m)
    extents: tuple
    #: all faces to the floor times ``h`` (m), what the width would be if every face counted
    face_length: float
    #: the component's cell centres' bounding box ``(x0, y0, x1, y1)`` (m), to tell the doors apart
    box: tuple
    #: the cell side (m) and the opening in cells (``width / h``)
    h: float
    opening: int

    def share(self):
        """Width per cell (m) of :attr:`cells`: ``width`` shared in proportion to the floor faces.

        Computed as ``faces * h * (opening cells / floor faces)``: a door whose every floor face
        counts (one cut into a wall) gets exactly ``faces * h`` per cell.
        """
        return self.faces * self.h * (self.opening / self.faces.sum())

    def to_dict(self):
        """A JSON-ready record: the width, how it was measured, the cell count and the box."""
        return {"width_m": self.width, "measured": f"projection: {'y' if self.measured[0] == 'x' else 'x'}-extent "
                f"of its {self.measured} to the floor",
                "x_normal_faces_y_extent_m": self.extents[0], "y_normal_faces_x_extent_m": self.extents[1],
                "all_floor_faces_m": self.face_length, "cells": int(self.cells.size),
                "box": [round(float(v), 12) for v in self.box]}


def door_openings(grid) -> tuple:
    """The :class:`DoorOpening` of each capped exit of ``grid`` (components 4-connected, in label order).

    >>> import dataclasses
    >>> floor = np.zeros((5, 4), bool); floor[:, :2] = True; floor[[0, 4], 2:] = True
    >>> exit = np.zeros((5, 4), bool); exit[1:4, 2:] = True    # a 1.5 m door, its strip 1 m deep into the room
    >>> g = Grid.from_masks(floor, exit, h=0.5)
    >>> g = dataclasses.replace(g, capacity=np.where(exit, 1.5, np.nan))
    >>> (d,) = door_openings(g)
    >>> d.width, d.measured, d.extents, d.face_length
    (1.5, 'x-normal faces', (1.5, 1.0), 3.5)
    >>> d.faces.tolist(), round(float(d.share().sum()), 12)
    ([2.0, 1.0, 1.0, 2.0, 1.0], 1.5)
    """
    from scipy import ndimage  # deferred: only scenes with door capacities need it

    capped = grid.capped
    if not capped.any():
        return ()
    fx, fy = floor_faces(capped, grid.floor)
    labels, n = ndimage.label(capped, structure=ndimage.generate_binary_structure(2, 1))
    h = grid.h
    out = []
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        comp = labels[sl] == k
        cx, cy = np.where(comp, fx[sl], 0), np.where(comp, fy[sl], 0)
        n_y = int(np.count_nonzero(cx.any(axis=1)))  # rows with an x-normal face
        n_x = int(np.count_nonzero(cy.any(axis=0)))  # columns with a y-normal face
        ext_y, ext_x = n_y * h, n_x * h
        faces = (cx + cy).ravel()
        touching = np.flatnonzero(faces > 0)
        jj, ii = np.divmod(touching, comp.shape[1])
        flat = np.ravel_multi_index((jj + sl[0].start, ii + sl[1].start), grid.shape)
        js, is_ = np.nonzero(comp)
        box = (grid.x0 + (is_.min() + 0.5) * h, grid.y0 + (js.min() + 0.5) * h,
               grid.x0 + (is_.max() + 0.5) * h, grid.y0 + (js.max() + 0.5) * h)
        order = np.argsort(flat)
        out.append(DoorOpening(cells=flat[order], faces=faces[touching][order].astype(float),
                               width=max(ext_y, ext_x),
                               measured="x-normal faces" if ext_y >= ext_x else "y-normal faces",
                               extents=(ext_y, ext_x), face_length=float(faces.sum() * h), box=box,
                               h=float(h), opening=max(n_y, n_x)))
    return tuple(out)


def exit_cells(grid):
    """Flat indices (into ``ravel()`` of a field) of the exit cells: ``(absorb, capped)``.

    ``absorb``: the exits without a door capacity (they empty right after
    the transport); ``capped``: the exits with one (see :attr:`Grid.capped`).

    >>> g = Grid.from_masks([[True, True, False]], [[False, False, True]])
    >>> [a.tolist() for a in exit_cells(g)]
    [[2], []]
    """
    capped = grid.capped
    return np.flatnonzero((grid.exit & ~capped).ravel()), np.flatnonzero(capped.ravel())


def initial_density(scene: Scene, grid: Grid) -> np.ndarray:
    """The initial crowd on floor cells: the groups' densities added up, ``(ny, nx)``.

    Raises :class:`SceneError` where groups add up above ``crowd.max_density``
    and warns (``UserWarning``) when the crowd is empty.
    """
    crowd = scene.crowd
    rho = np.zeros(grid.shape)
    for k, g in enumerate(crowd.group):
        cells = g.shape.contains(grid.xc, grid.yc) & grid.floor
        if not cells.any() and g.density > 0:
            raise SceneError(scene.source, f"crowd.group[{k}]", f"covers no floor cell at cell = {grid.h:g} m")
        rho[cells] += g.density
    over = rho > crowd.max_density * (1 + 1e-12)
    if over.any():
        j, i = np.argwhere(over)[0]
        raise SceneError(scene.source, "crowd.group", f"overlapping groups add up to {rho[j, i]:g} persons/m^2 at "
                         f"{grid.cell_at(j, i)}, above crowd.max_density = {crowd.max_density:g}")
    if not rho.any():
        warnings.warn(f"{scene.source}: crowd: the crowd is empty (nobody on the floor)", UserWarning, stacklevel=2)
    return rho
