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

from dataclasses import dataclass

import numpy as np
import shapely

__all__ = ["Rect", "Disk", "Polygon", "Point", "Shape", "polygon_self_intersects"]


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
        """Boolean array: which points ``(x, y)`` lie inside (crossing number).

        >>> tri = Polygon(((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)))
        >>> tri.contains(np.array([0.2, 0.8]), np.array([0.2, 0.8]))
        array([ True, False])
        """
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        inside = np.zeros(np.broadcast(x, y).shape, dtype=bool)
        v = np.asarray(self.vertices, dtype=float)
        xj, yj = v[-1]
        for xi, yi in v:
            crosses = (yi > y) != (yj > y)
            with np.errstate(divide="ignore", invalid="ignore"):
                x_cross = (xj - xi) * (y - yi) / (yj - yi) + xi
            inside ^= crosses & (x < x_cross)
            xj, yj = xi, yi
        return inside

    @property
    def bbox(self):
        v = np.asarray(self.vertices, dtype=float)
        return (float(v[:, 0].min()), float(v[:, 1].min()), float(v[:, 0].max()), float(v[:, 1].max()))

    @property
    def area(self):
        v = np.asarray(self.vertices, dtype=float)
        x, y = v[:, 0], v[:, 1]
        return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))

    @property
    def geometry(self):
        """The polygon as a shapely polygon."""
        return shapely.Polygon(self.vertices)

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


Shape = Rect | Disk | Polygon | Point


def _segments_cross(p1, p2, p3, p4):
    def orient(a, b, c):
        return np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    d1, d2 = orient(p3, p4, p1), orient(p3, p4, p2)
    d3, d4 = orient(p1, p2, p3), orient(p1, p2, p4)
    return d1 * d2 < 0 and d3 * d4 < 0


def polygon_self_intersects(vertices) -> bool:
    """True when two non-adjacent edges of the closed polygon cross.

    >>> polygon_self_intersects([(0, 0), (1, 1), (1, 0), (0, 1)])
    True
    >>> polygon_self_intersects([(0, 0), (1, 0), (1, 1), (0, 1)])
    False
    """
    v = [tuple(map(float, p)) for p in vertices]
    n = len(v)
    for i in range(n):
        a, b = v[i], v[(i + 1) % n]
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            c, d = v[j], v[(j + 1) % n]
            if _segments_cross(a, b, c, d):
                return True
    return False
