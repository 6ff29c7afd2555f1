"""Front tracking (crowdfv.fronts): contour geometry, the packed front and the crowd edge."""

import math

import numpy as np
import pytest

from crowdfv.fronts import PACKED_FRACTION, Fronts, contour_area, contour_length, contours, track_fronts
from crowdfv.grid import Grid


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
