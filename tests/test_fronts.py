"""Fronts meet walls at their faces (crowdfv.fronts): no gap before a wall, no overshoot into it."""

from __future__ import annotations

import numpy as np
import pytest

from crowdfv.fronts import track_fronts
from crowdfv.grid import build_grid
from crowdfv.scene import parse_scene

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
