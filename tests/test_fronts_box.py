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


def _end_at_faces_one_by_one(c, floor):
    """The loop :func:`crowdfv.fronts._end_at_faces` runs, asked of every pair of vertices."""
    import math

    ny, nx = floor.shape

    def on_line(v):
        return abs(v - round(v)) < 1e-9

    def is_floor(j, i):
        return 0 <= j < ny and 0 <= i < nx and bool(floor[j, i])

    def foot(p, q):
        for a in (0, 1):
            b = 1 - a
            if not on_line(p[a]) or on_line(p[b]) or not on_line(q[a] - 0.5):
                continue
            side = q[a] - p[a]
            if abs(abs(side) - 0.5) > 1e-9:
                continue
            k = int(math.floor(p[b] + 0.5))
            inner = [int(round(p[a])), k]
            outer = [int(round(p[a] + 2 * side)), k]
            if a == 1:
                inner.reverse()
                outer.reverse()
            if is_floor(*inner) and not is_floor(*outer):
                r = np.empty(2)
                r[a], r[b] = q[a], p[b]
                return r
        return None

    out = [c[0]]
    for p, q in zip(c[:-1], c[1:]):
        r = foot(p, q)
        if r is None:
            r = foot(q, p)
        if r is not None:
            out.append(r)
        out.append(q)
    return np.array(out)


@pytest.mark.parametrize("seed", range(6))
def test_the_feet_on_wall_faces_are_those_of_the_vertex_by_vertex_loop(seed):
    from skimage.measure import find_contours

    from crowdfv.fronts import _end_at_faces, _wall_values

    rng = np.random.default_rng(seed)
    ny, nx = rng.integers(10, 50, size=2)
    floor = np.pad(rng.random((ny, nx)) > 0.15, 1, constant_values=False)
    f = np.where(floor, rng.random(floor.shape) * (rng.random(floor.shape) < 0.6), 0.0)
    f = _wall_values(f, floor, 0.5)
    feet = 0
    for c in find_contours(f, 0.5):
        got, want = _end_at_faces(c, floor), _end_at_faces_one_by_one(c, floor)
        assert np.array_equal(got, want)
        feet += len(want) - len(c)
    assert feet > 0  # some contours met a wall face


def test_a_crowd_in_a_corner_is_contoured_on_its_own_box(monkeypatch):
    """Marching squares runs on the box of the cells above the level, not on the grid: the same contours,
    to the last bit, as the whole grid gives (the vertices are computed again on the grid's indices)."""
    import skimage.measure

    from crowdfv.scene import parse_scene

    scene = parse_scene({
        "domain": {"bounds": [0, 0, 20, 16], "cell": 0.1,
                   "wall": [{"rect": [2.0, 1.5, 2.5, 2.5]}, {"rect": [0.0, 4.0, 1.0, 4.3]}],
                   "exit": [{"rect": [0.0, 0.0, 0.3, 0.1]}]},
        "crowd": {"max_density": 5.0, "speed": 1.3, "group": [{"rect": [0.2, 0.2, 3.5, 3.8], "density": 4.0}]},
        "run": {"t_end": 20, "output_every": 1.0}})
    sim = Simulation(scene)
    seen = []
    real = skimage.measure.find_contours

    def spy(image, *args, **kwargs):
        seen.append(np.shape(image))
        return real(image, *args, **kwargs)

    monkeypatch.setattr(skimage.measure, "find_contours", spy)
    grid = sim.grid
    kw = dict(grid=grid, rho_max=sim.rho_max, rho_ref=4.0, smoothing=1.0, edge_fraction=0.5)
    packed_seen = walls_met = 0
    for t in (0.5, 2.0, 4.0, 6.0):
        sim.advance_to(t)
        seen.clear()
        fr = track_fronts(sim.t, sim.rho, **kw)
        boxes = list(seen)
        pk, ed = whole_grid(sim.rho, **kw)
        assert same(fr.packed, pk) and same(fr.edge, ed)  # every point, to the last bit
        assert len(ed) >= 1 and boxes  # there was an edge to compare, found on boxes
        # the crowd sits in the lower left corner: each box is a small part of the (padded) grid
        assert all(a * b < 0.1 * (grid.ny + 2) * (grid.nx + 2) for a, b in boxes)
        packed_seen += bool(pk)
        xs = np.concatenate(ed)[:, 0]
        walls_met += bool(np.isclose(xs.min(), grid.x0, atol=1e-12))  # the edge runs along the box's wall
    assert packed_seen == walls_met == 4
