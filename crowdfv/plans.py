"""Floor plans from CAD and GIS files: DXF (ezdxf) and GeoJSON, into scene shapes.

``[domain] plan = "floor.dxf"`` (or ``.geojson``) adds the plan's walls,
obstacles, exits and floor to the scene's own shapes. Which entities are
which is said by layer::

    [domain.layers]
    wall = ["A-WALL", "WALLS"]     # layer names, or globs
    exit = ["EXIT"]
    floor = ["ROOM*"]
    obstacle = ["COLUMNS"]         # solid, like walls
    ignore = ["A-ANNO"]            # left out on purpose: no warning

A GeoJSON feature's layer is its ``layer`` property; without
``[domain.layers]`` the layers ``wall``, ``exit``, ``floor`` and ``obstacle``
mean themselves. A feature's ``name`` property names a room or an exit (and a
``capacity`` property gives an exit a door capacity). In a DXF, a TEXT or
MTEXT on a floor or exit layer names the outline it lies in.

Geometry, by role:

* walls and obstacles: closed outlines (closed polylines, circles, hatches,
  polygons) are solid areas; open ones (lines, arcs, open polylines) are walls
  of zero thickness, which cut every face they cross (:mod:`crowdfv.walls`);
* exits and floor: closed outlines only;
* without any floor entity the floor is every face the walls and exits close
  (faces narrower than :data:`MIN_ROOM_WIDTH`, the inside of a wall drawn as
  two lines, are not floor); a plan whose walls close no face is an error.

DXF units come from ``$INSUNITS`` (``domain.plan_units`` overrides it and is
required when the drawing is unitless); GeoJSON is in metres unless
``domain.plan_units`` says otherwise. Blocks (INSERT) are expanded, entities
on layer ``0`` inside a block taking the INSERT's layer. Every entity that is
not used is counted, in one ``UserWarning`` line per layer (except on the
layers mapped to ``ignore``). Every problem is
a one-line :class:`PlanError`, which the scene loader reports as a
:class:`~crowdfv.scene.SceneError` on ``domain.plan`` (or the key named).

Examples
--------
>>> import json, pathlib, tempfile
>>> room = {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, 3], [0, 3], [0, 0]]]}
>>> door = {"type": "Polygon", "coordinates": [[[3.8, 1], [4.2, 1], [4.2, 2], [3.8, 2], [3.8, 1]]]}
>>> fc = {"type": "FeatureCollection", "features": [
...     {"type": "Feature", "geometry": room, "properties": {"layer": "floor", "name": "hall"}},
...     {"type": "Feature", "geometry": door, "properties": {"layer": "exit", "name": "door"}}]}
>>> path = pathlib.Path(tempfile.mkdtemp()) / "floor.geojson"
>>> _ = path.write_text(json.dumps(fc))
>>> plan = read_plan(path, layers={}, units=None, bounds=(0, 0, 4.2, 3))
>>> [n for _, n in plan.floor], [n for _, _, n in plan.exit], plan.floor[0][0].area
(['hall'], ['door'], 12.0)
"""

from __future__ import annotations

import fnmatch
import functools
import json
import math
import warnings
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

import shapely
import shapely.affinity
import shapely.geometry

from .shapes import invalid_reason

__all__ = ["read_plan", "PlanGeometry", "PlanError", "PLAN_ROLES", "PLAN_UNITS", "MIN_ROOM_WIDTH"]

#: roles of a plan's layers (``[domain.layers]``); obstacles are solid like walls; ``ignore``: layers
#: left out on purpose (annotation, furniture that people walk around in reality), without a warning
PLAN_ROLES = ("wall", "exit", "floor", "obstacle", "ignore")
#: ``[domain] plan_units``: metres per drawing unit
PLAN_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "in": 0.0254, "ft": 0.3048}

#: faces the walls close that are narrower than this (m) are the insides of walls, not floor
MIN_ROOM_WIDTH = 0.3
#: arcs, circles and bulges are flattened to chords within this distance (m) of the curve
FLATTEN_TOLERANCE = 0.005
#: a plan whose extent exceeds the box by more than this fraction of the box's size is refused
OVERSIZE = 0.5
#: DXF $INSUNITS codes of the units crowdfv names (others are converted by ezdxf)
_INSUNITS_NAMES = {1: "in", 2: "ft", 4: "mm", 5: "cm", 6: "m"}
#: DXF entities turned into geometry (INSERT is expanded; TEXT/MTEXT name outlines)
_CURVES = ("LINE", "LWPOLYLINE", "POLYLINE", "ARC", "CIRCLE", "ELLIPSE", "SPLINE")


class PlanError(ValueError):
    """A bad plan: ``key`` (``domain.plan``, ``domain.layers.wall``, ...) and a one-line ``message``
    (the scene loader turns it into a :class:`~crowdfv.scene.SceneError`)."""

    def __init__(self, key, message):
        self.key, self.message = key, message
        super().__init__(f"{key}: {message}")


@dataclass(frozen=True)
class PlanGeometry:
    """A plan as shapely geometry in metres: ``floor`` and ``exit`` as ``(geometry, name)`` and
    ``(geometry, capacity, name)`` (None where not given), ``wall`` walls and obstacles."""

    path: Path
    floor: tuple = ()
    wall: tuple = ()
    exit: tuple = ()


class _Item:
    """One entity of a plan: its layer, geometry (drawing units), kind and properties."""

    __slots__ = ("layer", "geom", "kind", "props")

    def __init__(self, layer, geom, kind, props=None):
        self.layer, self.geom, self.kind, self.props = layer, geom, kind, props or {}


def read_plan(path, *, layers, units, bounds, key="domain.plan") -> PlanGeometry:
    """Read a DXF or GeoJSON plan into :class:`PlanGeometry` (metres); a bad plan raises :class:`PlanError`.

    ``layers`` maps roles (:data:`PLAN_ROLES`) to layer names or globs;
    ``units`` a key of :data:`PLAN_UNITS` or None; ``bounds`` the scene's box
    (the plan must roughly fit it).
    """
    path = Path(path)
    name = path.name

    def fail(msg, k=key):
        raise PlanError(k, f"{name}: {msg}")

    if not path.exists():
        raise PlanError(key, f"no such file: {path}")
    suffix = path.suffix.lower()
    if suffix in (".geojson", ".json"):
        items, ignored, scale = _read_geojson(path, units, fail)
        default = {role: [role] for role in PLAN_ROLES if role != "ignore"}
    elif suffix == ".dxf":
        items, ignored, scale = _read_dxf(path, units, fail)
        default = None
    else:
        fail(f"unknown plan format {path.suffix!r} (a .dxf or a .geojson file)")
    found = sorted({it.layer for it in items} | set(ignored))
    if not layers:
        if default is None:
            fail(f"a DXF plan needs [domain.layers] (wall = [...], exit = [...], floor = [...]); "
                 f"its layers: {', '.join(found) or 'none'}", "domain.layers")
        role_of = {lay: lay for lay in found if lay in default}
    else:
        role_of = {}
        for role, globs in layers.items():
            for g in globs:
                hits = [lay for lay in found if fnmatch.fnmatchcase(lay, g)]
                if not hits:
                    fail(f"no layer matches {g!r}; its layers: {', '.join(found) or 'none'}", f"domain.layers.{role}")
                for lay in hits:
                    role_of.setdefault(lay, role)
    return _assemble(items, ignored, role_of, scale=scale, bounds=bounds, fail=fail, name=name, path=path)


def _assemble(items, ignored, role_of, *, scale, bounds, fail, name, path):
    ignored = defaultdict(Counter, {k: Counter(v) for k, v in ignored.items()})
    by_role = defaultdict(list)
    labels = defaultdict(list)  # texts on floor/exit layers: (point, text)
    for it in items:
        role = role_of.get(it.layer)
        if role == "ignore":
            continue
        if role is None:
            ignored[it.layer][it.kind] += 1
            continue
        g = shapely.affinity.scale(it.geom, scale, scale, origin=(0, 0)) if scale != 1.0 else it.geom
        if it.kind == "TEXT":
            if role in ("floor", "exit"):
                labels[role].append((g, it.props["name"]))
            else:
                ignored[it.layer][it.kind] += 1
            continue
        area = g.geom_type in ("Polygon", "MultiPolygon")
        if not area and role in ("floor", "exit"):
            ignored[it.layer][f"open {it.kind}"] += 1
            continue
        if g.geom_type not in ("Polygon", "MultiPolygon", "LineString", "MultiLineString", "LinearRing"):
            ignored[it.layer][it.kind] += 1
            continue
        if area:
            why = invalid_reason(g)
            if why:
                fail(f"{it.kind} on layer {it.layer!r}: {why}")
            if g.area <= 0:
                ignored[it.layer][f"zero-area {it.kind}"] += 1
                continue
        elif g.length <= 0:
            ignored[it.layer][f"zero-length {it.kind}"] += 1
            continue
        by_role[role].append((g, it))
    for layer, counts in sorted(ignored.items()):
        if counts and role_of.get(layer) != "ignore":
            total = sum(counts.values())
            what = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
            warnings.warn(f"{name}: layer {layer!r}: {total} entit{'y' if total == 1 else 'ies'} ignored ({what})",
                          UserWarning, stacklevel=4)
    everything = [g for role in by_role for g, _ in by_role[role]]
    if not everything:
        fail("no wall, exit or floor entity on the mapped layers")
    x0, y0, x1, y1 = shapely.union_all(everything).bounds
    bx0, by0, bx1, by1 = bounds
    mx, my = OVERSIZE * (bx1 - bx0), OVERSIZE * (by1 - by0)
    if x0 < bx0 - mx or y0 < by0 - my or x1 > bx1 + mx or y1 > by1 + my:
        fail(f"the plan spans [{x0:.4g}, {y0:.4g}, {x1:.4g}, {y1:.4g}] m, far larger than domain.bounds "
             f"{list(bounds)} (wrong units? set domain.plan_units, or enlarge domain.bounds)")

    def named(role, g, it):
        n = it.props.get("name")
        if n is None:
            for pt, text in labels.get(role, ()):
                if g.intersects(pt):
                    n = text
                    break
        return None if n is None else str(n)

    walls = [g for role in ("wall", "obstacle") for g, _ in by_role[role]]
    exits = []
    for g, it in by_role["exit"]:
        cap = it.props.get("capacity")
        if cap is not None and (isinstance(cap, bool) or not isinstance(cap, (int, float)) or not cap > 0):
            fail(f"exit on layer {it.layer!r}: capacity must be a number > 0, got {cap!r}")
        exits.append((g, None if cap is None else float(cap), named("exit", g, it)))
    floor = [(g, named("floor", g, it)) for g, it in by_role["floor"]]
    if not floor:
        faces = _closed_faces(walls, [e[0] for e in exits])
        if faces.is_empty:
            fail("the walls close no floor (no room is closed by walls and exits: a gap in the outer walls, "
                 "or an exit not drawn over its door?); or map a floor layer in [domain.layers]")
        floor = [(f, None) for f in shapely.get_parts(faces)]
    return PlanGeometry(path=path, floor=tuple(floor), wall=tuple(walls), exit=tuple(exits))


def _closed_faces(walls, exits):
    """Faces closed by the walls' and exits' outlines, outside walls and exits, at least MIN_ROOM_WIDTH wide."""
    lines = [shapely.boundary(g) if g.area > 0 else g for g in walls + exits]
    if not lines:
        return shapely.Polygon()
    noded = shapely.union_all(lines)
    faces = shapely.get_parts(shapely.polygonize(shapely.get_parts(noded)))
    solid = shapely.union_all([g for g in walls + exits if g.area > 0])
    keep = []
    for f in faces:
        if not solid.is_empty and solid.contains(f.representative_point()):
            continue
        if f.buffer(-MIN_ROOM_WIDTH / 2, join_style="mitre").is_empty:
            continue
        keep.append(f)
    if not keep:
        return shapely.Polygon()
    return shapely.union_all(keep).difference(solid) if not solid.is_empty else shapely.union_all(keep)


# ----------------------------------------------------------------------------
# GeoJSON
# ----------------------------------------------------------------------------
def _read_geojson(path, units, fail):
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        fail(f"cannot read the GeoJSON ({err.__class__.__name__}: {err})")
    if (not isinstance(data, dict) or data.get("type") != "FeatureCollection"
            or not isinstance(data.get("features"), list)):
        fail("expected a GeoJSON FeatureCollection")
    items, ignored = [], defaultdict(Counter)
    for k, feat in enumerate(data["features"]):
        props = feat.get("properties") or {} if isinstance(feat, dict) else {}
        layer = str(props.get("layer", "")) if isinstance(props, dict) else ""
        geom = feat.get("geometry") if isinstance(feat, dict) else None
        if not geom:
            ignored[layer]["feature without geometry"] += 1
            continue
        try:
            g = shapely.geometry.shape(geom)
        except (ValueError, TypeError, KeyError, AttributeError, shapely.errors.ShapelyError) as err:
            fail(f"feature {k}: not a GeoJSON geometry ({err})")
        kind = g.geom_type
        if kind in ("Point", "MultiPoint", "GeometryCollection"):
            ignored[layer][kind] += 1
            continue
        items.append(_Item(layer, g, kind, {n: props[n] for n in ("name", "capacity") if n in props}))
    return items, ignored, PLAN_UNITS[units] if units else 1.0


# ----------------------------------------------------------------------------
# DXF
# ----------------------------------------------------------------------------
def _read_dxf(path, units, fail):
    try:
        import ezdxf
        from ezdxf import path as ezpath
        from ezdxf import units as ezunits
    except ImportError:
        fail("reading DXF plans needs ezdxf: pip install 'crowdfv[plans]'")
    try:
        doc = ezdxf.readfile(str(path))
    except (OSError, ezdxf.DXFError, UnicodeDecodeError, ValueError) as err:
        fail(f"cannot read the DXF ({err.__class__.__name__}: {str(err).splitlines()[0] if str(err) else ''})")
    if units:
        scale = PLAN_UNITS[units]
    else:
        code = int(doc.header.get("$INSUNITS", 0))
        if code == 0:
            fail("the drawing has no units ($INSUNITS = 0, unitless); set domain.plan_units "
                 f"({', '.join(PLAN_UNITS)})", "domain.plan_units")
        try:
            scale = float(ezunits.conversion_factor(code, 6))
        except (KeyError, ValueError, IndexError):
            fail(f"unknown $INSUNITS = {code}; set domain.plan_units ({', '.join(PLAN_UNITS)})", "domain.plan_units")
    tol = FLATTEN_TOLERANCE / scale
    items, ignored = [], defaultdict(Counter)
    for e, layer in _expand(doc.modelspace()):
        kind = e.dxftype()
        try:
            if kind in ("TEXT", "MTEXT"):
                text = e.plain_text() if kind == "MTEXT" else e.dxf.text
                p = e.dxf.insert
                items.append(_Item(layer, shapely.Point(p.x, p.y), "TEXT", {"name": text.strip()}))
            elif kind in _CURVES:
                if kind == "POLYLINE" and not (e.is_2d_polyline or e.is_3d_polyline):
                    ignored[layer]["POLYLINE mesh"] += 1
                    continue
                pts = [(v.x, v.y) for v in ezpath.make_path(e).flattening(tol)]
                closed = _is_closed(e, kind, pts)
                items.append(_Item(layer, _outline(pts, closed), kind))
            elif kind == "HATCH":
                rings = [[(v.x, v.y) for v in p.flattening(tol)] for p in ezpath.from_hatch(e)]
                polys = [shapely.Polygon(r) for r in rings if len(r) >= 3]
                g = functools.reduce(shapely.symmetric_difference, polys) if polys else None  # even-odd
                if g is None or g.is_empty:
                    ignored[layer]["empty HATCH"] += 1
                    continue
                items.append(_Item(layer, g, kind))
            else:
                ignored[layer][kind] += 1
        except (ValueError, TypeError, AttributeError, ezdxf.DXFError) as err:
            fail(f"{kind} on layer {layer!r}: cannot read its geometry ({err})")
    return items, ignored, scale


def _expand(space, layer=None, depth=0):
    """Entities of a layout with INSERTs expanded (recursively); layer ``0`` in a block takes the INSERT's."""
    for e in space:
        lay = e.dxf.layer if e.dxf.hasattr("layer") else "0"
        if layer is not None and lay == "0":
            lay = layer
        if e.dxftype() == "INSERT" and depth < 16:
            yield from _expand(e.virtual_entities(), lay, depth + 1)
        else:
            yield e, lay


def _is_closed(e, kind, pts):
    if kind == "CIRCLE":
        return True
    if kind == "LWPOLYLINE":
        if e.closed:
            return True
    elif kind == "POLYLINE":
        if e.is_closed:
            return True
    elif kind in ("ELLIPSE", "SPLINE"):
        pass
    else:
        return False
    return len(pts) > 3 and math.dist(pts[0], pts[-1]) <= 1e-9 * max(1.0, max(abs(c) for p in pts for c in p))


def _outline(pts, closed):
    if closed:
        if pts[0] != pts[-1]:
            pts = pts + [pts[0]]
        return shapely.Polygon(pts) if len(pts) >= 4 else shapely.LineString(pts)
    return shapely.LineString(pts) if len(pts) >= 2 else shapely.Point(pts[0])
