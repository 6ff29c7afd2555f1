"""Front tracking (crowdfv.fronts): contour geometry, the packed front and the crowd edge."""

import math

import numpy as np
import pytest

from crowdfv.fronts import PACKED_FRACTION, Fronts, contour_area, contour_length, contours, track_fronts
from crowdfv.grid import Grid, build_grid
from crowdfv.scene import parse_scene


def _disk_field(radius, *, n=60, h=0.1):
    x = (np.arange(n) + 0.5) * h - n * h / 2
    X, Y = np.meshgrid(x, x)
    return np.hypot(X, Y) <= radius, -n * h / 2


def test_length_and_area_of_polygons():
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [0, 0]], float)
    assert contour_length(square) == 8.0 and contour_area(square) == 4.0
    assert contour_area(square[::-1]) == 4.0  # orientation does not matter
    shifted = square + [3.5, -1.25]
    assert contour_length(shifted) == pytest.approx(8.0) and contour_area(shifted) == pytest.approx(4.0)
    k = np.linspace(0, 2 * np.pi, 2001)
    circle = np.column_stack([np.cos(k), np.sin(k)])
    assert contour_length(circle) == pytest.approx(2 * np.pi, rel=1e-5)
    assert contour_area(circle) == pytest.approx(np.pi, rel=1e-5)


@pytest.mark.parametrize("smoothing", [0.0, 1.0])
def test_the_contour_of_a_disk_is_one_closed_circle_within_a_cell(smoothing):
    h = 0.1
    inside, x0 = _disk_field(1.0, h=h)
    cs = contours(inside.astype(float), 0.5, x0=x0, y0=x0, h=h, smoothing=smoothing)
    assert len(cs) == 1
    c = cs[0]
    np.testing.assert_array_equal(c[0], c[-1])  # closed
    r = np.hypot(*c.T)
    assert np.all(np.abs(r - 1.0) <= h)
    assert contour_area(c) == pytest.approx(np.pi, rel=2 * h)


def test_a_field_touching_the_box_still_gives_closed_contours():
    f = np.ones((4, 5))
    (c,) = contours(f, 0.5, x0=0.0, y0=0.0, h=1.0, smoothing=0.0)
    np.testing.assert_array_equal(c[0], c[-1])
    # inside the box, around every cell centre
    assert c[:, 0].min() >= 0.0 and c[:, 0].max() <= 5.0 and c[:, 1].min() >= 0.0 and c[:, 1].max() <= 4.0
    assert c[:, 0].min() < 0.5 and c[:, 0].max() > 4.5 and c[:, 1].min() < 0.5 and c[:, 1].max() > 3.5


def test_track_fronts_packed_zone_and_edge():
    inside, x0 = _disk_field(1.0)
    n = inside.shape[0]
    grid = Grid.from_masks(np.ones((n, n), bool), np.zeros((n, n), bool), h=0.1, x0=x0, y0=x0)
    rho = np.where(inside, 1.0, 0.0)
    ring, _ = _disk_field(1.5)
    rho = np.where(ring & ~inside, 0.4, rho)
    f = track_fronts(2.5, rho, grid=grid, rho_max=1.0, rho_ref=0.4)
    assert isinstance(f, Fronts) and f.t == 2.5
    assert len(f.packed) == 1 and len(f.edge) == 1
    L_packed, A_packed = f.summary("packed")
    L_edge, A_edge = f.summary("edge")
    assert L_packed == pytest.approx(2 * math.pi * 1.0, rel=0.1)
    assert A_edge > A_packed and L_edge > L_packed
    assert A_edge == pytest.approx(math.pi * 1.5 ** 2, rel=0.1)


def test_no_fronts_without_packed_cells_or_crowd():
    grid = Grid.from_masks(np.ones((6, 6), bool), np.zeros((6, 6), bool), h=0.5)
    below = np.full((6, 6), PACKED_FRACTION * 0.999)
    f = track_fronts(0.0, below, grid=grid, rho_max=1.0, rho_ref=0.5)
    assert f.packed == [] and len(f.edge) == 1
    empty = track_fronts(0.0, np.zeros((6, 6)), grid=grid, rho_max=1.0, rho_ref=0.5)
    assert empty.packed == [] and empty.edge == [] and empty.summary("packed") == (0.0, 0.0)
    no_ref = track_fronts(0.0, below, grid=grid, rho_max=1.0, rho_ref=0.0)
    assert no_ref.edge == []


def test_fronts_close_along_walls():
    floor = np.ones((10, 10), bool)
    floor[:, 5] = False  # a wall splits the room
    grid = Grid.from_masks(floor, np.zeros_like(floor), h=1.0)
    rho = np.where(floor, 1.0, 0.0)
    f = track_fronts(0.0, rho, grid=grid, rho_max=1.0, rho_ref=1.0, smoothing=0.0)
    assert len(f.packed) == 2  # one packed zone on each side of the wall
    assert all(np.all(c[0] == c[-1]) for c in f.packed)


# contours that end at walls (the room with a pillar)

RHO_MAX = 5.0


@pytest.fixture(scope="module")
def grid():
    """The room of examples/room.toml: box edges, a right wall with a door, a pillar [7, 8] x [4.5, 5.5]."""
    scene = parse_scene({
        "domain": {"bounds": [0.0, 0.0, 10.2, 10.0], "cell": 0.1,
                   "wall": [{"rect": [10.0, 0.0, 10.2, 10.0]}, {"rect": [7.0, 4.5, 8.0, 5.5]}],
                   "exit": [{"rect": [10.0, 4.5, 10.2, 5.5]}]},
        "crowd": {"max_density": RHO_MAX, "group": [{"rect": [0.5, 0.5, 5.0, 9.5], "density": 2.5}]},
        "run": {"t_end": 1.0},
    })
    return build_grid(scene)


def depth_into_solid(xy, grid):
    """How far each point lies inside a solid cell or outside the box (m); 0 on the floor and on faces."""
    h = grid.h
    u = (xy[:, 0] - grid.x0) / h
    v = (xy[:, 1] - grid.y0) / h
    out_box = np.maximum.reduce([-u, u - grid.nx, -v, v - grid.ny, np.zeros_like(u)]) * h
    i = np.clip(np.floor(u).astype(int), 0, grid.nx - 1)
    j = np.clip(np.floor(v).astype(int), 0, grid.ny - 1)
    fu, fv = u - i, v - j
    inside = np.minimum.reduce([fu, 1 - fu, fv, 1 - fv]) * h       # distance to the cell's nearest face
    return np.maximum(out_box, np.where(grid.floor[j, i], 0.0, inside))


def test_packed_front_runs_to_the_walls_and_along_their_faces(grid):
    rho = np.where(grid.floor & (grid.xc >= 6.0), RHO_MAX, 0.0)     # packed from x = 6 m to the right wall
    fr = track_fronts(0.0, rho, grid=grid, rho_max=RHO_MAX, rho_ref=2.5, smoothing=1.0)
    xy = np.concatenate(fr.packed)
    tol = 1e-6 * grid.h
    assert depth_into_solid(xy, grid).max() <= tol
    # the free front is the line x = 6 from the bottom edge of the box to its top edge, not half a cell short
    front = xy[(xy[:, 0] < 6.5) & (xy[:, 1] > tol) & (xy[:, 1] < 10.0 - tol)]
    assert np.abs(front[:, 0] - 6.0).max() <= 0.02 * grid.h
    for corner in ([6.0, 0.0], [6.0, 10.0]):                        # where the front meets the box's edges
        assert np.hypot(*(xy - corner).T).min() <= 0.02 * grid.h
    # the packed zone's boundary runs on the right wall's face (x = 10) and around the pillar's faces
    assert xy[:, 0].max() == pytest.approx(10.0, abs=tol)
    hole = [c for c in fr.packed if 6.9 < c[:, 0].min() and c[:, 0].max() < 8.1]
    assert len(hole) == 1
    np.testing.assert_allclose([hole[0][:, 0].min(), hole[0][:, 0].max(), hole[0][:, 1].min(),
                                hole[0][:, 1].max()], [7.0, 8.0, 4.5, 5.5], atol=tol)


def test_crowd_edge_stops_at_the_pillar_and_the_box(grid):
    # a crowd from the bottom edge of the box up to y = 8 m, against the pillar's left face
    rho = np.where(grid.floor & (grid.xc >= 4.0) & (grid.xc <= 7.0) & (grid.yc <= 8.0), 2.5, 0.0)
    fr = track_fronts(0.0, rho, grid=grid, rho_max=RHO_MAX, rho_ref=2.5, smoothing=1.0)
    assert len(fr.edge) == 1
    xy = fr.edge[0]
    tol = 1e-6 * grid.h
    assert depth_into_solid(xy, grid).max() <= tol                  # never into the pillar or out of the box
    assert xy[:, 1].min() == pytest.approx(0.0, abs=tol)            # on the box's bottom edge
    # along the pillar's left face (y in [4.5, 5.5]) the edge is the face itself
    face = xy[(xy[:, 1] > 4.6) & (xy[:, 1] < 5.4) & (xy[:, 0] > 6.5)]
    assert face.size and np.abs(face[:, 0] - 7.0).max() <= tol
    # elsewhere the crowd's right edge is at the edge of its cells (x = 7), as far from the pillar as the face
    right = xy[(xy[:, 1] > 1.0) & (xy[:, 1] < 4.0) & (xy[:, 0] > 6.5)]
    assert np.abs(right[:, 0] - 7.0).max() <= 0.02 * grid.h
