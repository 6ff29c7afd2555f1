"""Write the office floor of examples/office/ as a DXF (ezdxf, millimetres) and as GeoJSON (metres).

A 40 m x 20 m floor: six offices off a 2 m corridor on the south side, two
meeting rooms, an open-plan area with columns, desks and a curved counter on
the north side, and two stairwells (the exits) at opposite corners. Doors
are 1.0 m (offices, meeting rooms) and 1.2 m (stairs, open plan).

The DXF is drawn as an architect would: walls as closed outlines (solid),
a glazed partition as LINEs (zero thickness), round columns as CIRCLEs,
desks as one block INSERTed many times, a meeting table with round ends
(bulges), a counter as an open arc-shaped polyline, room outlines to the wall
centrelines with their names as TEXT, stairwells on the EXIT layer drawn
over their doors, and annotation that the importer ignores (and counts).
The GeoJSON holds the same geometry in metres (curves flattened as the
importer flattens them), so the two give the same grid
(tests/test_office.py).

Usage::

    python examples/office/make_office.py [OUT_DIR]      # default: next to this script
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import ezdxf
from ezdxf import path as ezpath

from crowdfv.plans import FLATTEN_TOLERANCE

MM = 1e-3  # metres per drawing unit (the importer scales by the same factor)
W_EXT, W_INT = 300, 200  # wall thicknesses, mm
ROOMS = []  # (name, [(x, y), ...]) in mm, to the wall centrelines
LAYERS = {"A-WALL": 7, "A-GLAZ": 4, "S-COLS": 8, "FURN-DESK": 3, "FURN-TABLE": 3, "FURN-COUNTER": 3,
          "ROOM": 2, "EXIT": 1, "A-ANNO": 6}


def rect(x0, y0, x1, y1):
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def wall_with_doors(x0, x1, y0, y1, doors):
    """A horizontal wall [x0, x1] x [y0, y1] cut by door intervals [(a, b), ...]: its rectangles."""
    out, x = [], x0
    for a, b in sorted(doors):
        if a > x:
            out.append(rect(x, y0, a, y1))
        x = b
    if x < x1:
        out.append(rect(x, y0, x1, y1))
    return out


def plan():
    """The floor as lists of outlines by layer (mm); curves as DXF entity specs."""
    walls = [rect(-W_EXT, -W_EXT, 40000 + W_EXT, 0), rect(-W_EXT, 20000, 40000 + W_EXT, 20000 + W_EXT),
             rect(-W_EXT, 0, 0, 20000), rect(40000, 0, 40000 + W_EXT, 20000)]
    # south: six 6 m offices and stair B; partitions centred on x = 6, 12, ..., 36 m
    walls += [rect(6000 * k - W_INT // 2, 0, 6000 * k + W_INT // 2, 7800) for k in range(1, 7)]
    office_doors = [(6000 * k + 4400, 6000 * k + 5400) for k in range(6)]
    stair_b_door = (37400, 38600)
    walls += wall_with_doors(0, 40000, 7800, 8000, office_doors + [stair_b_door])
    # north: stair A, two meeting rooms, the open plan
    stair_a_door, meeting_door, open_doors = (1400, 2600), (6000, 7000), [(16000, 17200), (30000, 31200)]
    walls += wall_with_doors(0, 40000, 10000, 10200, [stair_a_door, meeting_door] + open_doors)
    walls.append(rect(3900, 10200, 4100, 20000))  # stair A | meeting rooms
    walls.append(rect(4100, 14900, 10000, 15100))  # meeting 1 | meeting 2
    glazing = [((10000, 10200), (10000, 17000)), ((10000, 18000), (10000, 20000))]  # meeting 2's door at y 17-18 m
    columns = [(x, y) for x in (14000, 20000, 26000, 32000, 38000) for y in (13400, 17000)]
    desks_open = [(x, y) for x in (11000, 15600, 21000, 25600, 31000, 35600) for y in (14400, 18000)]
    desks_office = [(6000 * k + 1000, 3000) for k in range(6)]
    for k in range(6):
        ROOMS.append((f"office {k + 1}", rect(6000 * k, 0, 6000 * (k + 1), 7900)))
    ROOMS.append(("corridor", rect(0, 7900, 40000, 10100)))
    ROOMS.append(("meeting 1", rect(4000, 10100, 10000, 15000)))
    ROOMS.append(("meeting 2", rect(4000, 15000, 10000, 20000)))
    ROOMS.append(("open plan", rect(10000, 10100, 40000, 20000)))
    a0, a1 = stair_a_door
    b0, b1 = stair_b_door
    exits = [("stair A", [(0, 10200), (a0, 10200), (a0, 10100), (a1, 10100), (a1, 10200), (3900, 10200),
                          (3900, 20000), (0, 20000)]),
             ("stair B", [(36100, 0), (40000, 0), (40000, 7800), (b1, 7800), (b1, 7900), (b0, 7900), (b0, 7800),
                          (36100, 7800)])]
    return dict(walls=walls, glazing=glazing, columns=columns, desks_open=desks_open, desks_office=desks_office,
                exits=exits)


def write_dxf(p, path):
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = 4  # millimetres
    for name, colour in LAYERS.items():
        doc.layers.add(name, color=colour)
    msp = doc.modelspace()
    for w in p["walls"]:
        msp.add_lwpolyline(w, close=True, dxfattribs={"layer": "A-WALL"})
    for a, b in p["glazing"]:
        msp.add_line(a, b, dxfattribs={"layer": "A-GLAZ"})
    for c in p["columns"]:
        msp.add_circle(c, 250, dxfattribs={"layer": "S-COLS"})
    big = doc.blocks.new("DESK-4")
    big.add_lwpolyline(rect(0, 0, 3200, 1600), close=True)  # layer 0: takes the INSERT's layer
    small = doc.blocks.new("DESK-1")
    small.add_lwpolyline(rect(0, 0, 1600, 800), close=True)
    for xy in p["desks_open"]:
        msp.add_blockref("DESK-4", xy, dxfattribs={"layer": "FURN-DESK"})
    for xy in p["desks_office"]:
        msp.add_blockref("DESK-1", xy, dxfattribs={"layer": "FURN-DESK"})
    # a meeting table with round ends (bulge 1: half circles) and a curved counter (an open arc)
    table = msp.add_lwpolyline([(5800, 12000, 0), (8200, 12000, 1), (8200, 13200, 0), (5800, 13200, 1)],
                               format="xyb", close=True, dxfattribs={"layer": "FURN-TABLE"})
    counter = msp.add_lwpolyline([(20000, 11800, 0.3), (24000, 11800, 0)], format="xyb",
                                 dxfattribs={"layer": "FURN-COUNTER"})
    for name, outline in ROOMS:
        msp.add_lwpolyline(outline, close=True, dxfattribs={"layer": "ROOM"})
        cx = sum(x for x, _ in outline) / len(outline)
        cy = sum(y for _, y in outline) / len(outline)
        msp.add_text(name, dxfattribs={"layer": "ROOM", "insert": (cx, cy), "height": 300})
    for name, outline in p["exits"]:
        msp.add_lwpolyline(outline, close=True, dxfattribs={"layer": "EXIT"})
        msp.add_text(name, dxfattribs={"layer": "EXIT", "insert": (outline[0][0] + 500, outline[0][1] + 500),
                                       "height": 300})
    msp.add_text("LEVEL 3 - GENERAL ARRANGEMENT", dxfattribs={"layer": "A-ANNO", "insert": (0, 21000), "height": 500})
    dim = msp.add_linear_dim(base=(0, -1500), p1=(0, 0), p2=(40000, 0), dxfattribs={"layer": "A-ANNO"})
    dim.render()
    doc.saveas(path)
    return table, counter


def write_geojson(p, path, table, counter):
    feats = []

    def poly(layer, outline, **props):
        ring = [[x * MM, y * MM] for x, y in list(outline) + [outline[0]]]
        feats.append({"type": "Feature", "properties": {"layer": layer, **props},
                      "geometry": {"type": "Polygon", "coordinates": [ring]}})

    def flat(entity):  # the importer's flattening of a curve, in drawing units
        return [(v.x, v.y) for v in ezpath.make_path(entity).flattening(FLATTEN_TOLERANCE / MM)]

    for w in p["walls"]:
        poly("wall", w)
    for a, b in p["glazing"]:
        feats.append({"type": "Feature", "properties": {"layer": "wall"},
                      "geometry": {"type": "LineString",
                                   "coordinates": [[a[0] * MM, a[1] * MM], [b[0] * MM, b[1] * MM]]}})
    circle = ezdxf.new().modelspace().add_circle((0, 0), 250)
    ring = flat(circle)
    for cx, cy in p["columns"]:
        poly("obstacle", [(cx + x, cy + y) for x, y in ring[:-1]])
    for x, y in p["desks_open"]:
        poly("obstacle", rect(x, y, x + 3200, y + 1600))
    for x, y in p["desks_office"]:
        poly("obstacle", rect(x, y, x + 1600, y + 800))
    poly("obstacle", flat(table)[:-1])
    feats.append({"type": "Feature", "properties": {"layer": "obstacle"},
                  "geometry": {"type": "LineString", "coordinates": [[x * MM, y * MM] for x, y in flat(counter)]}})
    for name, outline in ROOMS:
        poly("floor", outline, name=name)
    for name, outline in p["exits"]:
        poly("exit", outline, name=name)
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}, indent=None) + "\n")


def main(out_dir=None):
    out = Path(out_dir) if out_dir else Path(__file__).parent
    out.mkdir(parents=True, exist_ok=True)
    ROOMS.clear()
    p = plan()
    table, counter = write_dxf(p, out / "office.dxf")
    write_geojson(p, out / "office.geojson", table, counter)
    return out / "office.dxf", out / "office.geojson"


if __name__ == "__main__":
    for f in main(sys.argv[1] if len(sys.argv) > 1 else None):
        print(f"wrote {f} ({f.stat().st_size / 1024:.0f} KiB)")
