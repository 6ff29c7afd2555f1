"""Door width = the door's opening: the capped flow is capacity x opening, however deep the exit strip is drawn."""

import json

import numpy as np
import pytest

from crowdfv.grid import build_grid, door_openings, face_neighbours
from crowdfv.scene import parse_scene
from crowdfv.simulation import Simulation, simulate
from tests.test_simulation import check_state

CAP = 1.33


def door_scene(depth, h, *, exit_rect=None, t_end=6.0):
    """A 4 m x 3 m box, a dense crowd on its left 3 m, a capped 1 m door at the right edge (no wall around it).

    The exit strip ``[4 - depth, 1.07] x [4, 2.07]`` sticks ``depth`` into the room: floor lies above and below it.
    """
    rect = exit_rect or [4.0 - depth, 1.07, 4.0, 2.07]
    return parse_scene({"domain": {"bounds": [0, 0, 4, 3], "cell": h, "exit": [{"rect": rect, "capacity": CAP}]},
                        "crowd": {"max_density": 5.0, "speed": 1.3, "group": [{"rect": [0, 0, 3, 3], "density": 3.0}]},
                        "run": {"t_end": t_end, "output_every": 1.0}})


def capped_flow(scene, *, start=3.0, end=6.0):
    """Mean outflow (persons/s) on [start, end], once the jam sits in front of the door, checking the state
    each step."""
    sim = Simulation(scene)
    sim.advance_to(start)
    e0, t0 = sim.evacuated, sim.t
    while sim.t < end - 1e-12:
        sim.step()
        check_state(sim)
    assert sim.max_kkt_residual <= 1e-10 * sim.rho_max
    return (sim.evacuated - e0) / (sim.t - t0), sim


def test_the_same_door_drawn_shallow_or_deep_passes_the_same_flow():
    thin, _ = capped_flow(door_scene(0.1, 0.1))
    deep, sim = capped_flow(door_scene(0.5, 0.1))
    assert deep == pytest.approx(thin, rel=0.01)
    # the deep strip has 1 m facing the room and two 0.5 m sides: only the opening counts
    (door,) = door_openings(sim.grid)
    assert door.face_length == pytest.approx(2.0) and door.width == pytest.approx(1.0)
    assert sim.operator.door_width.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("h", [0.05, 0.1, 0.2])
def test_the_capped_flow_is_capacity_times_the_opening_at_every_cell_size(h):
    flow, _ = capped_flow(door_scene(0.5, h), start=1.5, end=3.0)
    assert flow == pytest.approx(CAP * 1.0, rel=0.05)


def test_the_budget_is_shared_among_the_strip_cells_by_their_floor_faces():
    grid = build_grid(door_scene(0.5, 0.1))
    (door,) = door_openings(grid)
    share = door.share()
    assert share.sum() == pytest.approx(door.width)
    np.testing.assert_allclose(share / door.faces, door.width / door.faces.sum())
    # every cell that touches the floor gets a share, and the strip's inner cells none
    np.testing.assert_array_equal(door.cells, np.flatnonzero((grid.capped & face_neighbours(grid.floor)).ravel()))
    assert door.cells.size < np.count_nonzero(grid.capped)


@pytest.mark.parametrize("where,rect,faces", [
    ("corner", [3.0, 2.0, 4.0, 3.0], 2.0),        # floor to its left and below it
    ("open floor", [1.5, 1.0, 2.5, 2.0], 4.0),    # floor on all four sides
])
def test_an_exit_in_a_corner_or_in_open_floor_says_which_width_it_uses(tmp_path, where, rect, faces):
    res = simulate(door_scene(None, 0.1, exit_rect=rect, t_end=0.5), out_dir=tmp_path)
    (door,) = json.loads((tmp_path / "summary.json").read_text())["doors"]
    assert res.summary["doors"] == [door]
    assert door["width_m"] == pytest.approx(1.0)
    assert door["all_floor_faces_m"] == pytest.approx(faces)
    assert door["x_normal_faces_y_extent_m"] == pytest.approx(1.0)
    assert door["y_normal_faces_x_extent_m"] == pytest.approx(1.0)
    assert door["measured"].startswith("projection: ")
    assert door["capacity"] == CAP and door["max_flow"] == pytest.approx(CAP * 1.0)


def test_a_run_without_capped_exits_lists_no_door(tmp_path):
    sc = parse_scene({"domain": {"bounds": [0, 0, 2, 1], "cell": 0.25, "exit": [{"rect": [1.75, 0, 2, 1]}]},
                      "crowd": {"group": [{"rect": [0, 0, 1, 1], "density": 1.0}]}, "run": {"t_end": 0.25}})
    assert simulate(sc).summary["doors"] == []


def _validation_scenes():
    from crowdfv.validation.kretz import bottleneck_scene
    from crowdfv.validation.standard._common import case_scene, with_capacity
    for w in (0.4, 0.6, 1.2):
        yield f"bottleneck b={w}", bottleneck_scene(w, cell=0.1, capacity=1.8)
    yield "rimea09_4exits", with_capacity(case_scene("rimea09_4exits.toml", 0.2), 1.33)
    yield "nist_5_2", case_scene("nist_5_2.toml", 0.1)


@pytest.mark.parametrize("name,scene", list(_validation_scenes()), ids=lambda v: v if isinstance(v, str) else "")
def test_a_door_cut_into_a_wall_keeps_its_faces_times_h_exactly(name, scene):
    """Where every floor face of the door counts (the validation scenes' doors), each cell's width is its faces x h,
    to the last bit: the budgets, hence every figure of ``crowdfv validate``, are those of counting faces."""
    from crowdfv.congestion.operator import CongestionOperator
    from crowdfv.grid import floor_faces

    g = build_grid(scene)
    op = CongestionOperator.from_grid(g)
    fx, fy = floor_faces(g.capped, g.floor)
    faces_h = ((fx + fy) * g.h).ravel()[op.cells][op.capped]
    assert op.capped.any()
    np.testing.assert_array_equal(op.door_width[op.capped], faces_h)
    for door in door_openings(g):
        assert door.width == pytest.approx(door.face_length)
