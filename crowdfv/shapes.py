"""Geometric shapes of scene files: rectangles, disks, polygons and points.

A cell belongs to a shape when its centre lies inside (boundary included
for rectangles and disks). Every shape is a frozen dataclass with a
vectorised :meth:`contains` and a bounding box.

Examples
--------
>>> import numpy as np
>>> Rect(0.0, 0.0, 2.0, 1.0).contains(np.array([1.0, 3.0]), np.array([0.5, 0.5]))
array([ True, False])
>>> Disk(0.0, 0.0, 1.0).area
3.141592653589793
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

import numpy as np
import shapely

__all__ = ["Rect", "Disk", "Polygon", "Point", "Region", "Named", "Shape", "polygon_self_intersects", "invalid_reason"]


def _intersects_xy(geom, x, y):
    """``shapely.intersects_xy`` on the points inside the geometry's bounding box only (the rest: False)."""
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    x0, y0, x1, y1 = geom.bounds
    sel = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    out = np.zeros(x.shape, dtype=bool)
    out[sel] = shapely.intersects_xy(geom, x[sel], y[sel])
    return out


#: segments per quarter circle of a disk's polygon (:attr:`Disk.geometry`)
DISK_SEGMENTS = 32


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle ``[x0, x1] x [y0, y1]``."""

    x0: float
    y0: float
    x1: float
    y1: float

    kind = "rect"

    def contains(self, x, y):
        """Boolean array: which points ``(x, y)`` lie in the closed rectangle."""
        return (x >= self.x0) & (x <= self.x1) & (y >= self.y0) & (y <= self.y1)

    @property
    def bbox(self):
        return (self.x0, self.y0, self.x1, self.y1)

    @property
    def area(self):
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    @property
    def geometry(self):
        """The rectangle as a shapely polygon."""
        return shapely.box(self.x0, self.y0, self.x1, self.y1)

    def to_toml(self):
        return {"rect": [self.x0, self.y0, self.x1, self.y1]}


@dataclass(frozen=True)
class Disk:
    """Closed disk of centre ``(cx, cy)`` and radius ``r``."""

    cx: float
    cy: float
    r: float

    kind = "disk"

    def contains(self, x, y):
        """Boolean array: which points ``(x, y)`` lie in the closed disk."""
        return (x - self.cx) ** 2 + (y - self.cy) ** 2 <= self.r**2

    @property
    def bbox(self):
        return (self.cx - self.r, self.cy - self.r, self.cx + self.r, self.cy + self.r)

    @property
    def area(self):
        return float(np.pi * self.r**2)

    @property
    def geometry(self):
        """The disk as a shapely polygon (inscribed, :data:`DISK_SEGMENTS` sides a quarter)."""
        return shapely.Point(self.cx, self.cy).buffer(self.r, quad_segs=DISK_SEGMENTS)

    def to_toml(self):
        return {"disk": [self.cx, self.cy, self.r]}


@dataclass(frozen=True)
class Polygon:
    """Simple polygon given by its vertices (even-odd rule, not closed twice)."""

    vertices: tuple[tuple[float, float], ...]

    kind = "polygon"

    def contains(self, x, y):
        """Boolean array: which points ``(x, y)`` lie in the closed polygon (shapely, vectorised).

        >>> tri = Polygon(((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)))
        >>> tri.contains(np.array([0.2, 0.8]), np.array([0.2, 0.8]))
        array([ True, False])
        """
        return _intersects_xy(self.geometry, x, y)

    @property
    def bbox(self):
        v = np.asarray(self.vertices, dtype=float)
        return (float(v[:, 0].min()), float(v[:, 1].min()), float(v[:, 0].max()), float(v[:, 1].max()))

    @property
    def area(self):
        v = np.asarray(self.vertices, dtype=float)
        x, y = v[:, 0], v[:, 1]
        return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))

    @functools.cached_property
    def geometry(self):
        """The polygon as a (prepared) shapely polygon."""
        g = shapely.Polygon(self.vertices)
        shapely.prepare(g)
        return g

    def to_toml(self):
        return {"polygon": [list(p) for p in self.vertices]}


@dataclass(frozen=True)
class Point:
    """A single point; only meaningful as a target of the desired velocity."""

    x: float
    y: float

    kind = "point"

    def contains(self, x, y):
        """Points never contain cell centres: a point target is rasterised separately."""
        return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape, dtype=bool)

    @property
    def bbox(self):
        return (self.x, self.y, self.x, self.y)

    @property
    def area(self):
        return 0.0

    @property
    def geometry(self):
        return shapely.Point(self.x, self.y)

    def to_toml(self):
        return {"point": [self.x, self.y]}


@dataclass(frozen=True)
class Region:
    """Any shapely geometry: polygons with holes, multipolygons, or lines (walls of zero thickness).

    Areas contain the points inside or on their boundary (as :class:`Rect`);
    lines contain no cell centre (as walls they cut every face they cross, see
    :mod:`crowdfv.walls`).

    >>> r = Region(shapely.from_wkt("POLYGON ((0 0, 4 0, 4 4, 0 4, 0 0), (1 1, 3 1, 3 3, 1 3, 1 1))"))
    >>> r.contains(np.array([0.5, 2.0]), np.array([0.5, 2.0])), r.area
    (array([ True, False]), 12.0)
    >>> r.to_toml()["polygon_wkt"][:14]
    'POLYGON ((0 0,'
    """

    geom: object

    kind = "region"

    def __post_init__(self):
        shapely.prepare(self.geom)

    @property
    def geometry(self):
        return self.geom

    @property
    def is_line(self):
        return self.geom.area == 0

    def contains(self, x, y):
        if self.is_line:
            return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape, dtype=bool)
        return _intersects_xy(self.geom, x, y)

    @property
    def bbox(self):
        return tuple(float(v) for v in self.geom.bounds)

    @property
    def area(self):
        return float(self.geom.area)

    def to_toml(self):
        key = "line_wkt" if self.is_line else "polygon_wkt"
        return {key: shapely.to_wkt(self.geom, rounding_precision=-1)}


@dataclass(frozen=True)
class Named:
    """A shape with a name (a named room): everything of the shape, and ``name``.

    >>> room = Named(Rect(0.0, 0.0, 2.0, 1.0), "hall")
    >>> room.area, room.to_toml()
    (2.0, {'rect': [0.0, 0.0, 2.0, 1.0], 'name': 'hall'})
    """

    shape: object
    name: str

    @property
    def kind(self):
        return self.shape.kind

    @property
    def geometry(self):
        return self.shape.geometry

    def contains(self, x, y):
        return self.shape.contains(x, y)

    @property
    def bbox(self):
        return self.shape.bbox

    @property
    def area(self):
        return self.shape.area

    def to_toml(self):
        return {**self.shape.to_toml(), "name": self.name}


Shape = Rect | Disk | Polygon | Point | Region | Named


def polygon_self_intersects(vertices) -> bool:
    """True when the closed polygon's boundary crosses or touches itself (shapely's ``is_simple``).

    >>> polygon_self_intersects([(0, 0), (1, 1), (1, 0), (0, 1)])
    True
    >>> polygon_self_intersects([(0, 0), (1, 0), (1, 1), (0, 1)])
    False
    """
    return not shapely.LinearRing([tuple(map(float, p)) for p in vertices]).is_simple


def invalid_reason(geom):
    """Why a shapely geometry is not a valid area (a self-intersection and where), or None.

    >>> invalid_reason(shapely.from_wkt("POLYGON ((0 0, 1 1, 1 0, 0 1, 0 0))"))
    'the polygon intersects itself at (0.5, 0.5)'
    >>> invalid_reason(shapely.box(0, 0, 1, 1)) is None
    True
    """
    if shapely.is_valid(geom):
        return None
    reason = shapely.is_valid_reason(geom)
    m = re.match(r"([A-Za-z -]+)\[([-+0-9.eE]+) ([-+0-9.eE]+)", reason)
    if not m:
        return f"the geometry is not valid ({reason})"
    what = m.group(1).strip().lower()
    self_crossing = "self-intersection" in what or "self intersection" in what
    what = "intersects itself" if self_crossing else f"is not valid ({what})"
    return f"the polygon {what} at ({float(m.group(2)):.6g}, {float(m.group(3)):.6g})"
