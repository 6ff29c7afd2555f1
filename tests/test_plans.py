"""Floor plans: WKT shapes in the scene, GeoJSON and DXF plans, and their one-line errors."""

import json
import warnings

import numpy as np
import pytest
import shapely
import shapely.affinity

from crowdfv.grid import build_grid
from crowdfv.scene import SceneError, load_scene, parse_scene
from crowdfv.simulation import Simulation
from crowdfv.walls import cell_components

ROOM_WITH_HOLE = "POLYGON ((0 0, 6 0, 6 4, 0 4, 0 0), (2 1, 4 1, 4 3, 2 3, 2 1))"


def scene(domain, **sections):
    data = {"domain": {"bounds": [0, 0, 6, 4], "cell": 0.25, **domain}, "run": {"t_end": 1.0}}
    data.update(sections)
    return parse_scene(data)


# ---------------------------------------------------------------------------- WKT
def test_a_wkt_polygon_with_a_hole_and_a_multipolygon_exit():
    s = scene({"floor": [{"polygon_wkt": ROOM_WITH_HOLE, "name": "ring"}],
               "exit": [{"polygon_wkt": "MULTIPOLYGON (((0 0, 0.5 0, 0.5 0.5, 0 0.5, 0 0)), "
                                        "((5.5 3.5, 6 3.5, 6 4, 5.5 4, 5.5 3.5)))", "name": "corners"}]})
    g = build_grid(s)
    hole = (g.xc > 2) & (g.xc < 4) & (g.yc > 1) & (g.yc < 3)
    assert not (g.floor | g.exit)[hole].any() and g.floor[~hole].sum() == g.floor.sum()
    assert g.exit.sum() == 8  # 2 x 2 cells in each corner
    assert s.domain.rooms[0][0] == "ring" and s.domain.exit[0].name == "corners"
    assert s.to_dict()["domain"]["floor"][0] == {"polygon_wkt": ROOM_WITH_HOLE, "name": "ring"}


def test_a_wkt_line_wall_separates_at_every_cell_size():
    for h in (0.05, 0.1, 0.2, 0.3, 0.4):
        s = scene({"cell": h, "wall": [{"line_wkt": "LINESTRING (3.01 0, 2.93 4)"}],
                   "exit": [{"rect": [5.7, 0, 6, 4]}]},
                  crowd={"group": [{"rect": [0, 0, 1, 4], "density": 0.5}]})
        labels, n = cell_components(build_grid(s).floor)
        assert n == 2, h
        with pytest.raises(SceneError, match="cannot reach any target"):
            Simulation(s)


@pytest.mark.parametrize("entry,key,what", [
    ({"floor": [{"polygon_wkt": "POLYGON ((0 0, 2 2, 2 0, 0 2, 0 0))"}]}, "domain.floor[0].polygon_wkt",
     "the polygon intersects itself at (1, 1)"),
    ({"floor": [{"polygon": [[0, 0], [2, 2], [2, 0], [0, 2]]}]}, "domain.floor[0].polygon",
     "the polygon intersects itself at (1, 1)"),
    ({"floor": [{"polygon_wkt": "POLYGON ((0 0, 1 0"}]}, "domain.floor[0].polygon_wkt", "not a WKT geometry"),
    ({"floor": [{"polygon_wkt": "LINESTRING (0 0, 1 1)"}]}, "domain.floor[0].polygon_wkt",
     "expected POLYGON or MULTIPOLYGON, got LINESTRING"),
    ({"floor": [{"line_wkt": "LINESTRING (0 0, 1 1)"}]}, "domain.floor[0].line_wkt", "allowed only as domain.wall"),
    ({"wall": [{"line_wkt": 3}]}, "domain.wall[0].line_wkt", "expected a WKT string"),
    ({"exit": [{"rect": [0, 0, 1, 1], "name": ""}]}, "domain.exit[0].name", "non-empty string"),
    ({"layers": {"walls": ["A"]}}, "domain.layers.walls", "unknown role (did you mean 'wall'?)"),
])
def test_bad_wkt_and_names_give_one_line_errors(entry, key, what):
    with pytest.raises(SceneError) as info:
        scene(entry)
    msg = str(info.value)
    assert "\n" not in msg and f": {key}: " in msg and what in msg, msg


# ---------------------------------------------------------------------------- GeoJSON
def feature(layer, geom, **props):
    if isinstance(geom, str):
        geom = shapely.geometry.mapping(shapely.from_wkt(geom))
    return {"type": "Feature", "geometry": geom, "properties": {"layer": layer, **props}}


def two_rooms(door=True):
    """8 m x 4 m: outer walls (a ring polygon), a partition (a line) with a 1 m door, an exit in the right wall."""
    part = ["LINESTRING (4 0, 4 1.5)", "LINESTRING (4 2.5, 4 4)"] if door else ["LINESTRING (4 0, 4 4)"]
    feats = [feature("wall", "POLYGON ((-0.2 -0.2, 8.2 -0.2, 8.2 4.2, -0.2 4.2, -0.2 -0.2), "
                             "(0 0, 8 0, 8 4, 0 4, 0 0))"),
             *[feature("wall", w) for w in part],
             feature("exit", "POLYGON ((8 1.5, 8.2 1.5, 8.2 2.5, 8 2.5, 8 1.5))", name="east door"),
             feature("furniture", {"type": "Point", "coordinates": [1, 1]}),
             feature("furniture", {"type": "Point", "coordinates": [2, 1]})]
    return {"type": "FeatureCollection", "features": feats}


def plan_scene(tmp_path, fc, *, cell=0.2, extra="", name="floor.geojson"):
    (tmp_path / name).write_text(json.dumps(fc) if not isinstance(fc, str) else fc)
    (tmp_path / "scene.toml").write_text(f"""
[domain]
bounds = [-0.2, -0.2, 8.2, 4.2]
cell = {cell}
plan = "{name}"
{extra}
[crowd]
max_density = 5.0
[[crowd.group]]
rect = [0.5, 0.5, 3.5, 3.5]
density = 2.0
[run]
t_end = 1.0
""")
    return tmp_path / "scene.toml"


def test_a_geojson_plan_closes_its_floor_and_counts_what_it_ignores(tmp_path):
    path = plan_scene(tmp_path, two_rooms())
    with pytest.warns(UserWarning, match=r"floor.geojson: layer 'furniture': 2 entities ignored \(2 Point\)"):
        s = load_scene(path)
    assert s.domain.plan.path == tmp_path / "floor.geojson"
    assert [e.name for e in s.domain.all_exit] == ["east door"]
    g = build_grid(s)
    labels, n = cell_components(g.floor | g.exit)
    assert n == 1  # both rooms, through the door, and the exit
    assert g.floor.sum() * g.cell_area == pytest.approx(8 * 4, abs=8 * 0.2 + 4 * 0.2)  # less the partition's cells
    assert not g.floor[(g.xc < 0) | (g.xc > 8) | (g.yc < 0) | (g.yc > 4)].any()  # outside is not floor
    assert s.to_dict()["domain"]["plan"] == str(tmp_path / "floor.geojson")
    fc = two_rooms()
    fc["features"][3]["properties"]["capacity"] = 1.3  # the exit's door capacity
    with pytest.warns(UserWarning, match="furniture"):
        g = build_grid(load_scene(plan_scene(tmp_path, fc)))
    assert g.capped.any() and np.all(g.capacity[g.capped] == 1.3)


def test_a_geojson_plan_without_a_door_is_refused_as_unreachable(tmp_path):
    with pytest.warns(UserWarning, match="furniture"):
        s = load_scene(plan_scene(tmp_path, two_rooms(door=False)))
    with pytest.raises(SceneError, match="cannot reach any target"):
        Simulation(s)


def test_geojson_layers_map_by_glob(tmp_path):
    fc = two_rooms()
    for f in fc["features"]:
        f["properties"]["layer"] = {"wall": "A-WALL-EXT", "exit": "STAIR"}.get(f["properties"]["layer"], "X")
    with pytest.warns(UserWarning, match="layer 'X'"):
        s = load_scene(plan_scene(tmp_path, fc, extra='[domain.layers]\nwall = ["A-WALL*"]\nexit = ["STAIR"]'))
    assert len(s.domain.all_wall) == 3 and len(s.domain.all_exit) == 1


def _error(path):
    with pytest.raises(SceneError) as info, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the ignored furniture's warning, when the error comes later
        load_scene(path)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


def test_bad_geojson_plans_give_one_line_errors(tmp_path):
    fc = two_rooms()
    msg = _error(plan_scene(tmp_path, fc, extra='[domain.layers]\nwall = ["WALLS"]'))
    assert "domain.layers.wall: floor.geojson: no layer matches 'WALLS'; its layers: exit, furniture, wall" in msg
    fc_gap = two_rooms()
    fc_gap["features"][0] = feature("wall", "LINESTRING (0 0, 8 0, 8 4, 0 4)")  # the left side open
    assert "the walls close no floor" in _error(plan_scene(tmp_path, fc_gap))
    fc_mm = two_rooms()  # a drawing in millimetres read as metres
    for f in fc_mm["features"]:
        g = shapely.affinity.scale(shapely.geometry.shape(f["geometry"]), 1000, 1000, origin=(0, 0))
        f["geometry"] = shapely.geometry.mapping(g)
    assert "far larger than domain.bounds" in _error(plan_scene(tmp_path, fc_mm))
    with pytest.warns(UserWarning, match="furniture"):
        assert load_scene(plan_scene(tmp_path, fc_mm, extra='plan_units = "mm"')).domain.all_wall
    fc_bad = two_rooms()
    bowtie = {"type": "Polygon", "coordinates": [[[0, 0], [2, 2], [2, 0], [0, 2], [0, 0]]]}
    fc_bad["features"].append(feature("wall", bowtie))
    assert "Polygon on layer 'wall': the polygon intersects itself at (1, 1)" in _error(plan_scene(tmp_path, fc_bad))
    with pytest.raises(SceneError, match="floor.geojson: cannot read the GeoJSON"):
        load_scene(plan_scene(tmp_path, "{not json"))
    path = plan_scene(tmp_path, fc)
    (tmp_path / "floor.geojson").unlink()
    with pytest.raises(SceneError, match="domain.plan: no such file"):
        load_scene(path)


# ---------------------------------------------------------------------------- DXF
ezdxf = pytest.importorskip("ezdxf")

DXF_LAYERS = '[domain.layers]\nwall = ["A-WALL"]\nexit = ["EXIT"]\nobstacle = ["COLUMNS", "FURN*"]'


def two_rooms_dxf(path, *, units=4, door=True):
    """The rooms of two_rooms() drawn in millimetres with most entity kinds: a HATCH ring, a LINE, a
    bulged LWPOLYLINE, an ARC, a CIRCLE, a closed POLYLINE, a block INSERTed twice, TEXT."""
    doc = ezdxf.new()
    doc.header["$INSUNITS"] = units
    msp = doc.modelspace()
    hatch = msp.add_hatch(dxfattribs={"layer": "A-WALL"})
    hatch.paths.add_polyline_path([(-200, -200), (8200, -200), (8200, 4200), (-200, 4200)], is_closed=True)
    hatch.paths.add_polyline_path([(0, 0), (8000, 0), (8000, 4000), (0, 4000)], is_closed=True)
    msp.add_line((4000, 0), (4000, 1500), dxfattribs={"layer": "A-WALL"})
    if door:  # the upper part of the partition bows into room B: a bulge of 0.2
        msp.add_lwpolyline([(4000, 2500, 0.2), (4000, 4000, 0)], format="xyb", dxfattribs={"layer": "A-WALL"})
    else:
        msp.add_line((4000, 1500), (4000, 4000), dxfattribs={"layer": "A-WALL"})
    msp.add_arc((6000, 4000), 500, 210, 330, dxfattribs={"layer": "A-WALL"})  # a curved screen, free-standing
    msp.add_circle((2000, 2000), 200, dxfattribs={"layer": "COLUMNS"})
    msp.add_ellipse((6000, 2000), major_axis=(400, 0), ratio=0.5, dxfattribs={"layer": "COLUMNS"})  # closed
    msp.add_polyline2d([(6500, 500), (7000, 500), (7000, 800), (6500, 800)], close=True,
                       dxfattribs={"layer": "COLUMNS"})
    desk = doc.blocks.new("DESK")
    desk.add_lwpolyline([(0, 0), (800, 0), (800, 400), (0, 400)], close=True)  # layer 0: takes the INSERT's
    msp.add_blockref("DESK", (500, 3000), dxfattribs={"layer": "FURNITURE"})
    msp.add_blockref("DESK", (5000, 500), dxfattribs={"layer": "FURNITURE", "rotation": 90})
    msp.add_lwpolyline([(8000, 1500), (8200, 1500), (8200, 2500), (8000, 2500)], close=True,
                       dxfattribs={"layer": "EXIT"})
    msp.add_text("east door", dxfattribs={"layer": "EXIT", "insert": (8100, 2000)})
    msp.add_text("Level 1", dxfattribs={"layer": "A-ANNO", "insert": (100, 100)})
    msp.add_text("scale 1:100", dxfattribs={"layer": "A-ANNO", "insert": (100, 300)})
    doc.saveas(path)
    return path


def test_a_dxf_plan_in_millimetres_with_every_entity_kind(tmp_path):
    two_rooms_dxf(tmp_path / "floor.dxf")
    with pytest.warns(UserWarning, match=r"floor.dxf: layer 'A-ANNO': 2 entities ignored \(2 TEXT\)"):
        s = load_scene(_dxf_scene(tmp_path, DXF_LAYERS))
    d = s.domain
    assert [e.name for e in d.all_exit] == ["east door"]
    assert len(d.all_wall) == 1 + 3 + 3 + 2  # hatch, line, bulged polyline, arc; circle, ellipse, polyline; 2 desks
    assert d.all_wall[5].area == pytest.approx(np.pi * 0.4 * 0.2, rel=0.02)  # the ellipse, flattened to 5 mm
    g = build_grid(s)
    labels, n = cell_components(g.floor | g.exit)
    assert n == 1
    solid = ~(g.floor | g.exit)

    def at(x, y):
        return solid[int((y + 0.2) / g.h), int((x + 0.2) / g.h)]

    assert at(2.0, 2.0) and at(6.7, 0.6) and at(6.3, 2.0)  # the column (CIRCLE), the closed POLYLINE, the ELLIPSE
    assert at(0.9, 3.2) and at(4.8, 0.9)  # both desks (INSERT; the second rotated by 90 degrees)
    assert (at(3.95, 0.7) or at(4.05, 0.7)) and not (at(3.95, 2.0) or at(4.05, 2.0))  # the LINE, and its door
    assert at(4.0 + 1.5 * 0.2 / 2, 3.25) or at(4.0 + 0.2 * 0.75, 3.25)  # the bulge bows into room B
    assert at(6.0, 3.5)  # the ARC's lowest point
    assert g.floor.sum() > 0 and not g.floor[(g.xc < 0) | (g.xc > 8)].any()


def _dxf_scene(tmp_path, layers, *, units_key=""):
    (tmp_path / "scene.toml").write_text(f"""
[domain]
bounds = [-0.2, -0.2, 8.2, 4.2]
cell = 0.1
plan = "floor.dxf"
{units_key}
{layers}
[crowd]
max_density = 5.0
[[crowd.group]]
rect = [0.5, 0.5, 1.5, 2.5]
density = 2.0
[run]
t_end = 1.0
""")
    return tmp_path / "scene.toml"


def test_bad_dxf_plans_give_one_line_errors(tmp_path):
    two_rooms_dxf(tmp_path / "floor.dxf")
    msg = _error(_dxf_scene(tmp_path, '[domain.layers]\nwall = ["WALLS"]'))
    assert ("domain.layers.wall: floor.dxf: no layer matches 'WALLS'; its layers: A-ANNO, A-WALL, COLUMNS, EXIT, "
            "FURNITURE") in msg
    assert "domain.layers: floor.dxf: a DXF plan needs [domain.layers]" in _error(_dxf_scene(tmp_path, ""))
    two_rooms_dxf(tmp_path / "floor.dxf", units=0)
    assert "domain.plan_units: floor.dxf: the drawing has no units" in _error(_dxf_scene(tmp_path, DXF_LAYERS))
    with pytest.warns(UserWarning, match="A-ANNO"):
        assert load_scene(_dxf_scene(tmp_path, DXF_LAYERS, units_key='plan_units = "mm"')).domain.all_exit
    two_rooms_dxf(tmp_path / "floor.dxf", units=6)  # millimetre numbers said to be metres
    assert "far larger than domain.bounds" in _error(_dxf_scene(tmp_path, DXF_LAYERS))
    (tmp_path / "floor.dxf").write_text("0\nSECTION\n2\nNONSENSE\n")
    assert "domain.plan: floor.dxf: cannot read the DXF" in _error(_dxf_scene(tmp_path, DXF_LAYERS))


def test_a_dxf_door_the_grid_closes_is_refused(tmp_path):
    two_rooms_dxf(tmp_path / "floor.dxf", door=False)
    with pytest.warns(UserWarning, match="A-ANNO"):
        s = load_scene(_dxf_scene(tmp_path, DXF_LAYERS))
    with pytest.raises(SceneError, match="cannot reach any target"):
        Simulation(s)
