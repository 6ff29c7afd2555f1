"""Grids (crowdfv.grid): cell masks, face masks, exit cells, FiPy face order."""

import numpy as np
import pytest

from crowdfv.grid import Grid, build_grid, exit_cells, face_neighbours, fipy_face_vector, initial_density, open_faces
from crowdfv.scene import parse_scene


def _scene(**domain):
    d = {"bounds": [0, 0, 4, 2], "cell": 0.25, "exit": [{"rect": [3.75, 0.5, 4.0, 1.5]}],
         "wall": [{"rect": [2.0, 0.0, 2.25, 1.0]}], **domain}
    return parse_scene({"domain": d, "crowd": {"group": [{"rect": [0, 0, 1, 2], "density": 0.5}]},
                        "run": {"t_end": 1}})


def test_every_cell_is_exactly_one_of_floor_exit_solid():
    g = build_grid(_scene())
    assert g.shape == (8, 16) and g.cell_area == 0.0625
    kinds = g.floor.astype(int) + g.exit.astype(int) + g.solid.astype(int)
    assert np.all(kinds == 1)
    assert g.exit.sum() == 4 and g.solid.sum() == 4
    assert g.xc.shape == g.shape and g.xc[0, 0] == 0.125 and g.yc[-1, 0] == 1.875


def test_open_faces_are_the_faces_between_two_floor_cells():
    rng = np.random.default_rng(3)
    for _ in range(20):
        floor = rng.random((int(rng.integers(1, 7)), int(rng.integers(1, 7)))) < 0.7
        ox, oy = open_faces(floor)
        ny, nx = floor.shape
        assert ox.shape == (ny, nx + 1) and oy.shape == (ny + 1, nx)
        assert not ox[:, [0, -1]].any() and not oy[[0, -1], :].any()  # the box is closed
        for j in range(ny):
            for i in range(1, nx):
                assert ox[j, i] == (floor[j, i - 1] and floor[j, i])
        for j in range(1, ny):
            for i in range(nx):
                assert oy[j, i] == (floor[j - 1, i] and floor[j, i])
        tx, ty = open_faces(floor.T.copy())  # the transpose swaps x and y faces
        np.testing.assert_array_equal(tx, oy.T)
        np.testing.assert_array_equal(ty, ox.T)


def test_exit_cells_split_the_exits_by_capacity():
    g = build_grid(_scene(exit=[{"rect": [3.75, 0.0, 4.0, 0.5], "capacity": 1.33}, {"rect": [3.75, 1.5, 4.0, 2.0]}]))
    absorb, capped = exit_cells(g)
    assert set(absorb).isdisjoint(capped)
    np.testing.assert_array_equal(np.sort(np.concatenate([absorb, capped])), np.flatnonzero(g.exit.ravel()))
    np.testing.assert_array_equal(capped, np.flatnonzero(g.capped.ravel()))
    assert np.all(np.isfinite(g.capacity.ravel()[capped])) and np.all(g.capacity.ravel()[capped] == 1.33)
    assert absorb.size == 2 and capped.size == 2
    assert all(a.dtype.kind == "i" for a in (absorb, capped))


def test_the_simulation_uses_the_grid_masks():
    from crowdfv.simulation import Simulation

    sim = Simulation(_scene())
    for mine, theirs in zip((sim.open_x, sim.open_y), open_faces(sim.grid.floor)):
        np.testing.assert_array_equal(mine, theirs)
    absorb, capped = exit_cells(sim.grid)
    np.testing.assert_array_equal(sim._absorb, absorb)
    np.testing.assert_array_equal(sim._capped, capped)


def test_face_neighbours_and_from_masks():
    m = np.zeros((3, 4), bool)
    m[1, 1] = True
    nb = face_neighbours(m)
    assert nb.sum() == 4 and not nb[1, 1] and nb[0, 1] and nb[2, 1] and nb[1, 0] and nb[1, 2]
    g = Grid.from_masks(np.ones((2, 3), bool), np.ones((2, 3), bool), h=0.5)
    assert not g.exit.any()  # a cell is floor or exit, not both
    assert not g.capped.any()


def test_fipy_face_order_is_y_faces_first():
    xf = np.arange(2 * 4).reshape(2, 4)  # (ny, nx + 1) for nx = 3
    yf = 100 + np.arange(3 * 3).reshape(3, 3)  # (ny + 1, nx)
    v = fipy_face_vector(xf, yf)
    assert v.size == xf.size + yf.size
    np.testing.assert_array_equal(v[: yf.size], yf.ravel())
    np.testing.assert_array_equal(v[yf.size:], xf.ravel())


def test_initial_density_is_the_groups_on_the_floor():
    sc = _scene()
    g = build_grid(sc)
    rho = initial_density(sc, g)
    assert rho.shape == g.shape
    assert np.all(rho[~g.floor] == 0) and np.all((rho == 0) | (rho == 0.5))
    assert rho.sum() * g.cell_area == pytest.approx(0.5 * 1.0 * 2.0)
