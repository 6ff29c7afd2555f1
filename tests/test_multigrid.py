"""The compiled geometric multigrid: the stencil kernels against scipy, a moved hierarchy against a fresh one."""

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

from crowdfv import congestion as cg
from crowdfv.congestion import _kernels, lcp, multigrid, operator
from crowdfv.congestion import _multigrid_kernels as mg
from crowdfv.grid import Grid


def _floor(seed, ny, nx, *, holes=0.08):
    rng = np.random.default_rng(seed)
    floor = rng.uniform(size=(ny, nx)) > holes
    floor[:, nx // 2] &= np.arange(ny) % 7 != 3  # a wall with gaps
    ex = np.zeros_like(floor)
    ex[ny // 2, nx - 1] = True
    floor &= ~ex
    return cg.CongestionOperator.from_grid(Grid.from_masks(floor, ex, h=0.5)), rng


def _blob(op, rng, centre, radius, *, holes=0.0):
    """Rows (sorted) of the floor within ``radius`` cells of ``centre``, a few random ones dropped."""
    jj, ii = op.coords
    inside = (jj - centre[0]) ** 2 + (ii - centre[1]) ** 2 <= radius ** 2
    inside &= rng.uniform(size=inside.size) >= holes
    return np.flatnonzero(inside & (op.L.diagonal() > 0))  # (a cell walled in on 4 sides has no equation)


def _capped_floor(seed, ny, nx):
    """A floor like :func:`_floor` whose exit is a capped door on the east wall: its rows are numbered after the
    floor's, so sorted rows are not in grid order."""
    rng = np.random.default_rng(seed)
    floor = rng.uniform(size=(ny, nx)) > 0.08
    ex = np.zeros_like(floor)
    ex[ny // 2 - 3:ny // 2 + 3, nx - 1] = True
    floor &= ~ex
    capacity = np.where(ex, 1.33, np.nan)
    grid = dataclasses.replace(Grid.from_masks(floor, ex, h=0.5), capacity=capacity)
    op = cg.CongestionOperator.from_grid(grid)
    assert op.capped.sum() == 6
    return op, rng


def test_principal_csr_is_scipy_principal_submatrix():
    op, rng = _floor(3, 60, 70)
    capped, _ = _capped_floor(5, 40, 50)
    door = np.flatnonzero(capped.capped)
    near = np.setdiff1d(_blob(capped, rng, (20, 45), 8), door)
    assert np.any(np.diff(capped.stencil.pos[np.concatenate([near, door])]) < 0)  # (sorted rows, not grid order)
    cases = [(op, rows) for rows in (np.arange(op.n), _blob(op, rng, (30, 30), 20, holes=0.1),
                                     _blob(op, rng, (5, 60), 9))]
    cases += [(op, cases[1][1][::-1]), (op, rng.permutation(cases[1][1])),  # (any order)
              (capped, np.concatenate([near, door])), (capped, rng.permutation(np.concatenate([near, door])))]
    for op, rows in cases:
        st = op.stencil
        indptr, indices, data, boundary = _kernels.principal_csr(st.D, st.E, st.N, st.width, st.pos, st.jj, st.ii,
                                                                 rows)
        assert indices.dtype == indptr.dtype == np.int32
        mine = sp.csr_matrix((data, indices, indptr), shape=(rows.size, rows.size))
        assert np.shares_memory(mine.indices, indices)  # (no copy)
        ref = op.L[rows][:, rows].tocsr()
        ref.sort_indices()
        assert mine.has_sorted_indices
        assert np.array_equal(mine.indptr, ref.indptr) and np.array_equal(mine.indices, ref.indices)
        assert np.array_equal(mine.data, ref.data)
        assert np.array_equal(boundary, (np.diff(ref.indptr) - 1) < op.degree[rows])


def test_restrict_reads_large_sets_off_the_stencil(monkeypatch):
    op, rng = _floor(4, 50, 50)
    rows = _blob(op, rng, (25, 20), 18, holes=0.05)
    monkeypatch.setattr(operator, "STENCIL_ROWS", 100)  # the stencil path above 100 rows
    fast = op.restrict(rows)
    monkeypatch.setattr(operator, "STENCIL_ROWS", 10**9)
    slow = op.restrict(rows)
    assert (fast.M != slow.M).nnz == 0 and np.array_equal(fast.boundary, slow.boundary)


@pytest.mark.parametrize("width", [0, 1, 3])
def test_compiled_working_set_is_the_numpy_one(monkeypatch, width):
    op, rng = _floor(9, 70, 80)
    seed = np.zeros(op.shape, bool)
    seed[20:45, 10:50] = rng.uniform(size=(25, 40)) < 0.3
    seed[60, 75] = True
    monkeypatch.setattr(operator, "COMPILED_DILATION_CELLS", 10**9)
    ref = op.working_set(seed, width=width)
    monkeypatch.setattr(operator, "COMPILED_DILATION_CELLS", 10)
    fast = op.working_set(seed, width=width)
    assert ref.n > 250 and np.array_equal(fast.rows, ref.rows)


def test_compiled_working_set_sorts_capped_exit_rows(monkeypatch):
    from crowdfv.scene import load_scene
    from crowdfv.simulation import Simulation
    from pathlib import Path

    sc = load_scene(Path(__file__).parents[1] / "examples" / "room.toml", overrides=["domain.cell=0.1"])
    ex = sc.domain.exit[0]
    sc = sc.replace(domain__exit=(dataclasses.replace(ex, capacity=1.33),))
    op = Simulation(sc).operator
    assert op.capped.any()
    seed = np.ones(op.shape, bool)
    monkeypatch.setattr(operator, "COMPILED_DILATION_CELLS", 10**9)
    ref = op.working_set(seed, width=1)
    monkeypatch.setattr(operator, "COMPILED_DILATION_CELLS", 10)
    fast = op.working_set(seed, width=1)
    assert np.any(fast.rows >= op.floor_rows) and np.array_equal(fast.rows, ref.rows)


def test_gather_sorted_matches_a_binary_search():
    rng = np.random.default_rng(0)
    src = np.unique(rng.integers(0, 5000, 3000))
    vals = rng.normal(size=src.size)
    rows = np.unique(rng.integers(0, 5000, 2500))
    pos = np.minimum(np.searchsorted(src, rows), src.size - 1)
    ref = np.where(src[pos] == rows, vals[pos], 0.0)
    assert np.array_equal(_kernels.gather_sorted(src, vals, rows), ref)
    assert np.array_equal(_kernels.gather_sorted(src[:0], vals[:0], rows), np.zeros(rows.size))


@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_predictor_is_the_numpy_one(monkeypatch, seed):
    op, rng = _floor(seed, 80, 80)
    rs = np.clip(rng.normal(1.0, 0.35, op.n), 0, None)
    prob = op.problem(rs, rho_max=1.0)
    z0 = np.where(rng.uniform(size=op.n) < 0.5, rng.uniform(0, 3, op.n), 0.0) - 0.1
    jj, ii = op.coords
    blob = np.where((jj - 40) ** 2 + (ii - 35) ** 2 < 25 ** 2, rng.uniform(0, 3, op.n), 0.0)  # one free boundary
    for guess, width, moved in ((z0, 2, 100), (blob, 0, 0), (blob, 1, 30), (blob, 2, 60), (blob, 3, 90)):
        monkeypatch.setattr(lcp, "COMPILED_PREDICTOR_ROWS", 10**9)
        ref = cg.predict(prob, guess.copy(), sweeps=4, width=width)
        monkeypatch.setattr(lcp, "COMPILED_PREDICTOR_ROWS", 10)
        fast = cg.predict(prob, guess.copy(), sweeps=4, width=width)
        assert (ref != np.maximum(guess, 0)).sum() > moved  # the sweeps moved many rows
        np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-13)


def _same_hierarchy(a, b, rng):
    """Two hierarchies of the same rows act the same: V-cycles and CG solves agree."""
    assert a.sizes == b.sizes
    r = rng.normal(size=a.sizes[0])
    np.testing.assert_allclose(a(r), b(r), rtol=1e-9, atol=1e-9 * np.abs(b(r)).max())
    xa, ia = a.solve(r, None, atol=1e-10)
    xb, ib = b.solve(r, None, atol=1e-10)
    assert abs(ia - ib) <= 1
    np.testing.assert_allclose(xa, xb, atol=1e-8 * np.abs(xb).max())


def test_a_moved_hierarchy_equals_a_fresh_one(monkeypatch):
    monkeypatch.setattr(multigrid, "MAX_COARSE", 20)  # several levels on a small floor
    op, rng = _floor(11, 120, 120)
    grid = op.stencil
    assert grid.cache is not None
    grid.cache.clear()
    # a packed zone that grows, shifts, loses a few rows (and so whole blocks), then shrinks
    c = (60, 50)
    sets = [_blob(op, rng, c, 40), _blob(op, rng, c, 41), _blob(op, rng, (61, 50), 41, holes=0.01),
            _blob(op, rng, (61, 51), 42), _blob(op, rng, (61, 51), 40), _blob(op, rng, (61, 51), 40, holes=0.3)]
    moved = []
    for rows in sets:
        h = cg.GeometricSA.from_stencil(grid.rows(np.arange(op.n)), rows)
        fresh = cg.GeometricSA.from_stencil(dataclasses.replace(grid, cache=None), rows)
        moved.append(h._updates)
        _same_hierarchy(h, fresh, rng)
        # the operator of its finest level is the principal submatrix
        x = rng.normal(size=rows.size)
        M = op.L[rows][:, rows]
        r = M @ x
        np.testing.assert_allclose(h.solve(r, None, atol=1e-11)[0], x, atol=1e-8)
    assert moved[:5] == [0, 1, 2, 3, 4]  # moved in place while a quarter or less of the rows changed
    assert moved[5] == 0  # a third of the rows gone: built afresh


def test_work_arrays_kept_from_solve_to_solve_change_no_bit():
    import copy

    op, rng = _floor(8, 90, 90)
    grid = op.stencil
    grid.cache.clear()
    h = cg.GeometricSA.from_stencil(grid, _blob(op, rng, (45, 45), 35))
    h.solve(rng.normal(size=h.sizes[0]), None, atol=1e-1)  # a loose solve: large values left in its work arrays
    for rows in (_blob(op, rng, (45, 45), 35, holes=0.01), _blob(op, rng, (45, 45), 35, holes=0.01)):  # holes
        h = cg.GeometricSA.from_stencil(grid, rows)
        assert h._updates > 0 and h._work is not None
        clean = copy.deepcopy(h)  # (without the work arrays: zeros)
        assert getattr(clean, "_work", None) is None
        b, x0 = rng.normal(size=rows.size), rng.normal(size=rows.size)
        (xa, ia), (xb, ib) = h.solve(b, x0, atol=1e-10), clean.solve(b, x0, atol=1e-10)
        assert ia == ib and np.array_equal(xa, xb)


def test_a_row_without_an_equation_is_refused():
    op, rng = _floor(11, 120, 120)
    lone = np.flatnonzero(op.L.diagonal() == 0)
    assert lone.size and not op.stencil.equations
    bad = np.sort(np.concatenate([_blob(op, rng, (60, 50), 10), lone[:1]]))
    with pytest.raises(ValueError, match="positive diagonal"):
        cg.GeometricSA.from_stencil(dataclasses.replace(op.stencil, cache=None), bad)  # built afresh
    cg.GeometricSA.from_stencil(op.stencil, _blob(op, rng, (60, 50), 12))
    with pytest.raises(ValueError, match="positive diagonal"):
        cg.GeometricSA.from_stencil(op.stencil, bad)  # moved


@pytest.mark.parametrize("gap", [0, 1, 4])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_runs_hold_every_row_and_skip_every_hole_wider_than_the_gap(seed, gap):
    rng = np.random.default_rng(seed)
    H, W = 40, 50
    rows = np.zeros((H, W), bool)
    rows[1:-1, 1:-1] = rng.uniform(size=(H - 2, W - 2)) < (0.3, 0.7, 0.95)[seed]
    if seed == 2:
        rows[5:9] = False  # whole frame rows empty
    ptr, lo, hi = mg.runs(rows.ravel().astype(float), H, W, gap)
    assert ptr[0] == ptr[1] == 0 and ptr[-1] == ptr[-2] == lo.size and np.all(np.diff(ptr) >= 0)
    for y in range(H):
        swept = np.zeros(W, bool)
        for u in range(ptr[y], ptr[y + 1]):
            assert rows[y, lo[u]] and rows[y, hi[u]] and lo[u] <= hi[u]  # a run starts and ends on a row
            assert not swept[lo[u]:hi[u] + 1].any()  # runs do not overlap
            swept[lo[u]:hi[u] + 1] = True
            inside = rows[y, lo[u]:hi[u] + 1]
            holes = np.diff(np.flatnonzero(inside)) - 1
            assert holes.max(initial=0) <= gap  # a hole inside a run is at most gap wide
            if u > ptr[y]:
                assert lo[u] - hi[u - 1] - 1 > gap  # and between two runs it is wider
        assert np.array_equal(rows[y] & swept, rows[y])  # every row is in a run


def test_two_queues_on_the_same_frame_rows_solve_as_with_one_span_per_row(monkeypatch):
    """Skipping the empty floor between two packed zones changes nothing but the work: the runs
    of RUN_GAP against one run per frame row (the rows' spans, as before runs) give the same
    solution to round-off, in the same iterations."""
    op, rng = _floor(6, 60, 120)
    rows = np.union1d(_blob(op, rng, (30, 15), 14, holes=0.02), _blob(op, rng, (30, 100), 14, holes=0.02))
    M = op.L[rows][:, rows].tocsr()
    b = rng.uniform(0.5, 1.0, rows.size)
    grid = dataclasses.replace(op.stencil, cache=None)
    solved = {}
    for gap in (multigrid.RUN_GAP, 10**6):
        monkeypatch.setattr(multigrid, "RUN_GAP", gap)
        vc = cg.GeometricSA.from_stencil(grid, rows)
        runs = vc._geometry.XLO.size
        x, its = vc.solve(b, None, atol=1e-11)
        assert np.abs(M @ x - b).max() <= 1e-11
        solved[gap] = (x, its, runs)
    (x1, its1, runs1), (x2, its2, runs2) = solved.values()
    assert runs1 > runs2  # (the narrow gap splits the frame rows that hold both queues)
    assert its1 == its2 and np.allclose(x1, x2, rtol=1e-12, atol=1e-12 * np.abs(x2).max())


def test_a_spent_hierarchy_refuses_to_solve():
    op, rng = _floor(5, 60, 60)
    grid = op.stencil
    grid.cache.clear()
    a = cg.GeometricSA.from_stencil(grid, _blob(op, rng, (30, 30), 25))
    b = cg.GeometricSA.from_stencil(grid, _blob(op, rng, (30, 31), 25))
    assert b._updates == 1
    with pytest.raises(RuntimeError, match="moved"):
        a.solve(np.ones(a.sizes[0]), None, atol=1e-8)
    assert b.solve(np.ones(b.sizes[0]), None, atol=1e-8)[1] > 0


def test_a_hierarchy_is_rebuilt_outside_its_frame_and_after_many_moves(monkeypatch):
    op, rng = _floor(6, 120, 120)
    grid = op.stencil
    grid.cache.clear()
    monkeypatch.setattr(multigrid, "MAX_UPDATES", 2)
    counts = [cg.GeometricSA.from_stencil(grid, _blob(op, rng, (45, 45), 40 + k % 2))._updates for k in range(4)]
    assert counts == [0, 1, 2, 0]
    far = cg.GeometricSA.from_stencil(grid, _blob(op, rng, (100, 100), 15))  # outside the frame and its margin
    assert far._updates == 0
