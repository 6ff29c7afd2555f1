"""Walls that survive any cell size: thin walls separate, doors stay open or are refused, nothing leaks."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crowdfv.grid import build_grid
from crowdfv.scene import SceneError, parse_scene
from crowdfv.simulation import Simulation
from crowdfv.walls import cell_components

CELLS = (0.05, 0.1, 0.2, 0.3)
DOOR = (1.0, 2.0)  # the 1 m door of the partition, y in [1, 2]


def partition(h, *, door=True, thickness=0.1, extra=None):
    """6 m x 3 m: room A (crowd) | partition at x = 3 m | room B with the exit strip at x in [5.7, 6]."""
    a, b = 3.0 - thickness / 2, 3.0 + thickness / 2
    walls = ([{"rect": [a, 0.0, b, DOOR[0]]}, {"rect": [a, DOOR[1], b, 3.0]}] if door
             else [{"rect": [a, 0.0, b, 3.0]}])
    data = {"domain": {"bounds": [0.0, 0.0, 6.0, 3.0], "cell": h, "wall": walls,
                       "exit": [{"rect": [5.7, 0.0, 6.0, 3.0]}]},
            "crowd": {"max_density": 5.0, "speed": 1.3,
                      "group": [{"rect": [0.0, 0.0, 2.8, 3.0], "density": 4.0}]},
            "run": {"t_end": 60.0, "cfl": 1.0, "output_every": 60.0},
            "output": {"fields": False, "fronts": False}}
    for k, v in (extra or {}).items():
        data[k].update(v)
    return parse_scene(data)


def test_a_10cm_wall_stays_a_wall_at_every_cell_size():
    for h in (0.05, 0.1, 0.2, 0.25, 0.3, 0.5):
        g = build_grid(partition(h, door=False, extra={"domain": {"exit": [{"rect": [5.5, 0, 6, 3]}]}}))
        labels, n = cell_components(g.floor | g.exit)
        assert n == 2, h  # room A and room B, never joined
        assert np.all((~g.floor[:, : int(3.0 / h) + 1]).any(axis=1)), h  # every row is cut by the wall


def _door_width(g):
    """Free width (m) of the grid's door: the longest run of walkable cells in the partition's columns."""
    cols = (~(g.floor | g.exit)).sum(axis=0).argmax()  # the partition's (first) column
    free = (g.floor | g.exit)[:, cols]
    return float(free.sum() * g.h)


def test_a_partition_door_gives_the_same_evacuation_time_at_every_cell_size():
    """T90 at 0.1-0.3 m within the first-order discretisation error of the 0.05 m result (measured: 1.4 %,
    4.3 % and 2.4 % at 0.1, 0.2 and 0.3 m); a leaking wall is 23 % faster at 0.2 m. The grid's door is
    the real one to within half a cell at each jamb."""
    times = {}
    for h in CELLS:
        sim = Simulation(partition(h))
        sim.run()
        times[h] = sim.evacuation_times[0.9]
        assert abs(_door_width(sim.grid) - (DOOR[1] - DOOR[0])) <= h + 1e-9, h
        assert sim.evacuated > 0.999 * sim.initial_mass
    ref = times[0.05]
    for h in CELLS[1:]:
        assert abs(times[h] - ref) <= 0.4 * h * ref, (h, times)  # 0.4 h: relative error per metre of cell


@pytest.mark.parametrize("h", CELLS)
def test_no_door_nobody_crosses(h):
    """The crowd in room A, the only exit in room B: the scene is refused at every cell size."""
    with pytest.raises(SceneError, match="cannot reach any target"):
        Simulation(partition(h, door=False))


def test_a_door_the_grid_closes_is_refused():
    s = partition(0.3, extra={"domain": {"wall": [{"rect": [2.95, 0.0, 3.05, 1.4]}, {"rect": [2.95, 1.6, 3.05, 3.0]}]}})
    with pytest.raises(SceneError, match=r"domain: an opening near \(3.* m, 1.5 m\) is narrower than the grid"):
        build_grid(s)
    assert build_grid(s.replace(domain__cell=0.05)).floor.any()  # 0.2 m is fine at 5 cm cells


@settings(max_examples=40, deadline=None)
@given(angle=st.floats(0.0, np.pi), thick=st.floats(0.0, 0.3), h=st.sampled_from([0.07, 0.1, 0.17, 0.25, 0.4]),
       shift=st.floats(-0.5, 0.5))
def test_a_slanted_thin_wall_across_the_box_always_separates(angle, thick, h, shift):
    """A wall (a polygon of any thickness up to 0.3 m, any slope) across a 4 m x 4 m box never leaks."""
    c = np.array([2.0 + shift, 2.0])
    d = np.array([np.cos(angle), np.sin(angle)])
    n = np.array([-d[1], d[0]]) * max(thick, 1e-3) / 2
    a, b = c - 4 * d, c + 4 * d
    poly = [list(a - n), list(b - n), list(b + n), list(a + n)]
    s = parse_scene({"domain": {"bounds": [0, 0, 4, 4], "cell": h, "wall": [{"polygon": poly}]},
                     "run": {"t_end": 1}})
    g = build_grid(s)
    side = (g.xc - c[0]) * n[0] + (g.yc - c[1]) * n[1]
    labels, count = cell_components(g.floor)
    for k in range(1, count + 1):
        s_k = side[labels == k]
        assert (s_k > 0).all() or (s_k < 0).all()  # each component stays on one side
