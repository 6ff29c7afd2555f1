"""Fronts computed on the crowd's box: the same contours, to the last bit, as on the whole grid."""

from pathlib import Path

import numpy as np
import pytest

from crowdfv import load_scene
from crowdfv.fronts import PACKED_FRACTION, contours, track_fronts
from crowdfv.simulation import Simulation

ROOT = Path(__file__).resolve().parent.parent


def whole_grid(rho, *, grid, rho_max, rho_ref, smoothing, edge_fraction):
    """The fronts as :func:`track_fronts` computes them without a memo: everything on the whole grid."""
    kw = dict(x0=grid.x0, y0=grid.y0, h=grid.h, smoothing=smoothing, solid=~grid.floor)
    packed = (rho >= rho_max * PACKED_FRACTION).astype(float)
    pk = contours(packed, 0.5, **kw) if packed.any() else []
    lvl = edge_fraction * rho_ref
    ed = contours(rho, lvl, **kw) if (rho_ref > 0 and rho.max() > lvl) else []
    return pk, ed


def same(a, b):
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("smoothing", [0.5, 1.0, 2.3])
@pytest.mark.parametrize("seed", range(8))
def test_the_box_gives_the_whole_grid_contours(seed, smoothing):
    rng = np.random.default_rng(seed)
    ny, nx = rng.integers(20, 90, size=2)
    solid = rng.random((ny, nx)) < 0.05
    if rng.integers(0, 2):
        solid[:, rng.integers(0, nx)] = True  # a wall across
    f = np.zeros((ny, nx))
    # a crowd somewhere, at the grid's edge for some seeds, with a few denser cells in it
    j0, i0 = (rng.integers(0, ny), rng.integers(0, nx)) if seed % 2 else (0, nx - 6)
    blob = np.s_[j0:j0 + rng.integers(2, 15), i0:i0 + rng.integers(2, 15)]
    f[blob] = 1.0 + rng.random() * 2.0
    f[blob] += 2.0 * (rng.random(f[blob].shape) < 0.3)
    memo = {}
    kw = dict(x0=0.3, y0=-1.0, h=0.1, smoothing=smoothing, solid=solid)
    n = 0
    for level in (0.5, 1.2, 2.5):
        a, b = contours(f, level, **kw, memo=memo), contours(f, level, **kw)
        assert same(a, b)
        n += len(b)
    assert n > 0  # there were contours to compare
    assert len(memo) == 3  # the walls' arrays: once per level


def test_fronts_along_a_run_are_those_of_the_whole_grid():
    sim = Simulation(load_scene(ROOT / "examples" / "room.toml", overrides=["domain.cell=0.2"]))
    ref = min(g.density for g in sim.scene.crowd.group)
    seen_packed = 0
    for t in np.arange(1.0, 25.0, 3.0):
        sim.advance_to(t)
        kw = dict(grid=sim.grid, rho_max=sim.rho_max, rho_ref=ref, smoothing=1.0, edge_fraction=0.5)
        fr = track_fronts(sim.t, sim.rho, **kw)
        pk, ed = whole_grid(sim.rho, **kw)
        assert same(fr.packed, pk) and same(fr.edge, ed)
        seen_packed += bool(pk)
    assert seen_packed >= 2  # the packed front was there to compare
