"""Geometric smoothed-aggregation multigrid (:class:`GeometricSA`), the preconditioner of the large inner solves.

The hierarchy's arrays live in flat per-level frames (see :mod:`crowdfv.congestion._multigrid_kernels`,
whose compiled kernels build, move and apply it); the named tuples below are the groups of those
arrays that the kernels take in one go.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import LinAlgError, cho_factor, cho_solve

from . import _multigrid_kernels as mg
from .problem import GridStencil

__all__ = ["GeometricSA", "AGGREGATE", "SA_OMEGA", "FRAME_MARGIN", "MAX_UPDATES", "MAX_COARSE", "RUN_GAP"]


class Frame(NamedTuple):
    """Level 0's padded frame: ``H x W`` positions whose first interior one is grid cell ``(oy, ox)``."""

    H: int
    W: int
    oy: int
    ox: int


class Stencils(NamedTuple):
    """Every level's stencil, flattened level after level (level ``k`` from ``GeometricSA._off[k]``)."""

    D: np.ndarray
    DINV: np.ndarray
    E: np.ndarray
    N: np.ndarray
    NE: np.ndarray
    NW: np.ndarray


class FirstLevel(NamedTuple):
    """Level 1 as built from level 0: the Galerkin product ``full`` (D, E, N, NE, NW), the prolongation's
    rows ``pn, ps, pw``, level 0's block tables ``by, bx`` and level 1's frame ``cH x cW``."""

    full: tuple
    pn: np.ndarray
    ps: np.ndarray
    pw: np.ndarray
    by: np.ndarray
    bx: np.ndarray
    cH: int
    cW: int


class SecondLevel(NamedTuple):
    """Level 2 as built from level 1: its Galerkin product ``full`` and the prolongation's rows."""

    full: tuple
    pn: np.ndarray
    ps: np.ndarray
    pw: np.ndarray


class Geometry(NamedTuple):
    """The first arguments of the V-cycle kernels: ``L`` levels, their offsets ``OFF`` in the flat
    arrays, frames ``H x W``, block-table offsets and tables, the rows' runs (frame row ``y`` of level ``k``:
    ``XLO[u] .. XHI[u]`` for ``u`` in ``RPTR[OFFY[k] + y] .. RPTR[OFFY[k] + y + 1] - 1``, see
    :func:`~crowdfv.congestion._multigrid_kernels.runs`), and the damping ``omega``."""

    L: int
    OFF: np.ndarray
    H: np.ndarray
    W: np.ndarray
    OFFY: np.ndarray
    OFFX: np.ndarray
    BY: np.ndarray
    BX: np.ndarray
    RPTR: np.ndarray
    XLO: np.ndarray
    XHI: np.ndarray
    omega: float


class Operators(NamedTuple):
    """The V-cycle kernels' operator arguments: the flat stencils, and the coarsest level's positions
    ``cpos`` and dense inverse ``cinv``."""

    D: np.ndarray
    DINV: np.ndarray
    E: np.ndarray
    N: np.ndarray
    NE: np.ndarray
    NW: np.ndarray
    cpos: np.ndarray
    cinv: np.ndarray


class Level(NamedTuple):
    """One level of a hierarchy: its frame ``H x W`` and its stencil (views into :class:`Stencils`)."""

    H: int
    W: int
    D: np.ndarray
    E: np.ndarray
    N: np.ndarray
    NE: np.ndarray
    NW: np.ndarray


_NO_EQUATION = ("GeometricSA: every row needs a positive diagonal (a cell walled in on four sides has no "
                "equation)")
#: aggregates of the geometric smoothed aggregation: blocks of AGGREGATE x AGGREGATE cells
AGGREGATE = 3
#: damping of the Jacobi smoothing of the tentative prolongation (``crowdfv bench perf``'s
#: packed zone at 10^6 cells: 12 CG iterations at 1.0, 13 at 0.9, 14 at 0.8, 16 at the textbook
#: 2/3). Not 1: at 1 a one-cell aggregate with one neighbour j prolongs to e_j alone, two of them
#: next to the same j make the coarse operator singular (a wedge's staircase wall does that).
SA_OMEGA = 0.9
#: a reused hierarchy's frame: the rows' bounding box plus this many cells on every side
FRAME_MARGIN = 24
#: incremental updates of a hierarchy before it is built afresh (round-off of the updates)
MAX_UPDATES = 64
#: holes of at most this many positions inside a frame row are swept through, not skipped
#: (:func:`~crowdfv.congestion._multigrid_kernels.runs`)
RUN_GAP = 4
#: rows of the coarsest level, solved densely (a 300-row Cholesky cost 2 ms per setup at 10^6 cells)
MAX_COARSE = 60


class GeometricSA:
    """Smoothed-aggregation V-cycle whose aggregates are fixed by the grid: blocks of 3 x 3 cells.

    Level ``k + 1`` aggregates the cells of level ``k`` by blocks of
    :data:`AGGREGATE` x :data:`AGGREGATE` grid positions; the tentative
    prolongation (piecewise constant on the blocks) is smoothed by one damped
    Jacobi step, the coarse operators are Galerkin products, the coarsest
    level (at most ``max_coarse`` rows) is solved densely (Cholesky; a
    pseudo-inverse if it is singular). Smoothing: one forward Gauss-Seidel
    sweep before the coarse correction, one backward after, so the V-cycle
    is symmetric positive definite and a CG preconditioner.

    Every level is a 9-point stencil on grid positions, so setup, V-cycle and
    the whole CG loop (:meth:`solve`) are compiled kernels
    (:mod:`crowdfv.congestion._multigrid_kernels`, numba): no strength graph, no aggregation
    search, no sparse matrix products, no Python call per level. ``M`` must
    couple each row only to rows at most one cell away (``jj``, ``ii``: the
    rows' grid positions); the floor operator does.

    >>> n = 60; jj, ii = np.divmod(np.arange(n * n), n)
    >>> import scipy.sparse as sp
    >>> t = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n))
    >>> lap = (sp.kron(sp.eye(n), t) + sp.kron(t, sp.eye(n))).tocsr()   # Dirichlet square
    >>> vc = GeometricSA(lap, jj, ii)
    >>> x, its = vc.solve(np.ones(n * n), None, atol=1e-10)           # 10 decades
    >>> vc.sizes, its <= 15, bool(np.abs(lap @ x - 1.0).max() <= 1e-10)
    ((3600, 400, 49), True, True)
    """

    def __init__(self, M, jj, ii, *, max_coarse=MAX_COARSE):
        A = M.tocsr()
        A.sum_duplicates()
        jj, ii = np.asarray(jj, dtype=np.int64), np.asarray(ii, dtype=np.int64)
        H, W, oy, ox, pos, D, E, N, ok = mg.fine_level(A.indptr, A.indices, A.data, jj, ii)
        if not ok or not np.all(D[pos] > 0):
            raise ValueError("GeometricSA: the operator must be a symmetric 5-point stencil on the grid "
                             "positions (jj, ii) of its rows, with a positive diagonal")
        own = GridStencil(D=D, E=E, N=N, width=int(W), pos=pos, jj=jj, ii=ii, height=int(H), goy=int(oy),
                          gox=int(ox))  # M's own stencil, on its rows' box
        self._fresh(own, np.arange(jj.size), max_coarse, margin=0)

    @classmethod
    def from_stencil(cls, grid: GridStencil, rows, *, max_coarse=MAX_COARSE) -> GeometricSA:
        """The hierarchy of ``grid``'s operator restricted to ``rows`` (Dirichlet around them),
        read off the stencil: no sparse matrix is built.

        With ``grid.cache``, the last hierarchy built on the floor is the starting point: if
        its frame holds the rows, it moves to them in place (the old one is then spent): only
        the level-1 and level-2 couplings next to rows whose stencil changed are recomputed
        (:func:`~crowdfv.congestion._multigrid_kernels.update_level`,
        :func:`~crowdfv.congestion._multigrid_kernels.update_coarse`),
        the levels above are rebuilt (they are small). The result equals a fresh build up to
        round-off. The frame is the rows'
        bounding box plus :data:`FRAME_MARGIN` cells; after :data:`MAX_UPDATES` moves, or
        when the stencil of more than a quarter of the rows changed, it is built afresh.
        """
        rows = np.asarray(rows, dtype=np.int64)
        prev = None if grid.cache is None else grid.cache.get("geometric")
        if prev is not None and prev._first is not None and not prev._spent and prev._updates < MAX_UPDATES:
            H, W, oy, ox = prev._frame
            diagonal, inside, mask, pos = mg.frame_rows(grid.D, grid.pos, grid.jj, grid.ii, rows, H, W, oy, ox,
                                                        not grid.equations)
            if not diagonal:
                raise ValueError(_NO_EQUATION)
            if inside:
                full, pn, ps, pw, by, bx, cH, cW = prev._first
                D, DINV, E, N = (a[:H * W] for a in prev._flat[:4])
                diff = mg.mask_changes(prev._mask, mask)
                coarse_rows = mg.update_level(prev._mask, mask, diff, grid.D, grid.E, grid.N, grid.width, grid.goy,
                                              grid.gox, H, W, oy, ox, D, DINV, E, N, by, bx, cH, cW, SA_OMEGA, full,
                                              pn, ps, pw, 0.25 * rows.size)
                if coarse_rows >= 0:  # (else nothing was changed: build afresh)
                    self = cls.__new__(cls)
                    self.__dict__.update(prev.__dict__)
                    prev._spent = True
                    self._mask, self._pos, self._updates = mask, pos, prev._updates + 1
                    self._finish(rows.size, coarse_rows, max_coarse, moved=diff)
                    grid.cache["geometric"] = self
                    return self
        if not grid.equations and not np.all(grid.D[grid.pos[rows]] > 0):
            raise ValueError(_NO_EQUATION)
        self = cls.__new__(cls)
        self._fresh(grid, rows, max_coarse, margin=FRAME_MARGIN if grid.cache is not None else 0)
        if grid.cache is not None:
            grid.cache["geometric"] = self
        return self

    def _fresh(self, grid, rows, max_coarse, *, margin):
        jj, ii = grid.jj[rows], grid.ii[rows]
        # the frame: the rows' box plus the margin, inside the floor's box
        oy, ox = max(int(jj.min()) - margin, grid.goy), max(int(ii.min()) - margin, grid.gox)
        top, right = min(int(jj.max()) + margin, grid.goy + grid.height - 3), min(int(ii.max()) + margin,
                                                                                  grid.gox + grid.width - 3)
        H, W = top - oy + 3, right - ox + 3
        frames, tables = [(H, W)], []
        fy, fx = oy, ox
        while H > 3 or W > 3:  # every level's frame, down to one block
            H, W, fy, fx, by, bx = mg.block_tables(H, W, fy, fx, AGGREGATE)
            tables.append((by, bx))
            frames.append((H, W))
        H, W = frames[0]
        sizes = np.array([h * w for h, w in frames], dtype=np.int64)
        self._frames, self._tables = frames, tables
        self._flat = Stencils(*(np.zeros(int(sizes.sum())) for _ in range(6)))
        self._off = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self._frame = Frame(frames[0][0], frames[0][1], oy, ox)
        _, _, self._mask, self._pos = mg.frame_rows(grid.D, grid.pos, grid.jj, grid.ii, rows, H, W, oy, ox, False)
        self._updates, self._spent, self._second = 0, False, None
        D, DINV, E, N, NE, NW = (a[:H * W] for a in self._flat)
        mg.masked_level(self._mask, grid.D, grid.E, grid.N, grid.width, grid.goy, grid.gox, H, W, oy, ox,
                        D, DINV, E, N)
        if len(tables) and jj.size > max_coarse:
            by, bx = tables[0][:2]
            cH, cW = frames[1]
            full, coarse_rows, pn, ps, pw = mg.coarsen(D, DINV, E, N, NE, NW, H, W, by, bx, cH, cW, SA_OMEGA)
            self._first = FirstLevel(full, pn, ps, pw, by, bx, cH, cW)
        else:
            self._first, coarse_rows = None, 0
        self._finish(jj.size, coarse_rows, max_coarse)

    def _finish(self, n, coarse_rows, max_coarse, *, moved=None):
        """Levels 1 and up from the level-1 Galerkin product (level 2's moved like level 1's, from
        :attr:`_second`, when the hierarchy ``moved``: the frame positions whose rows came or
        went), every level's runs (a scan of its frame), the coarsest inverse."""
        frames, tables, off = self._frames, self._tables, self._off
        D, DINV, E, N, NE, NW = self._flat
        sizes = [n]
        second = None
        if self._first is not None and n > max_coarse and coarse_rows < n:
            full = self._first.full
            k = 1
            while True:
                s, e = off[k], off[k + 1]
                old = None
                if k == 1 and moved is not None and self._second is not None:
                    old = tuple(a[s:e].copy() for a in (D, E, N, NE, NW))
                for dst, src in zip((D, E, N, NE, NW), full):
                    dst[s:e] = src
                np.divide(1.0, D[s:e], out=DINV[s:e], where=D[s:e] > 0)
                DINV[s:e][D[s:e] <= 0] = 0.0
                sizes.append(int(coarse_rows))
                if coarse_rows <= max_coarse or k >= len(tables):
                    break
                (h, w), (ch, cw) = frames[k], frames[k + 1]
                by, bx = tables[k][:2]
                if old is not None:
                    full, pn, ps, pw = self._second
                    rows_next = mg.update_coarse(*old, D[s:e], DINV[s:e], E[s:e], N[s:e], NE[s:e], NW[s:e], h, w,
                                                 by, bx, ch, cw, SA_OMEGA, full, pn, ps, pw)
                    second = self._second
                else:
                    full, rows_next, pn, ps, pw = mg.coarsen(D[s:e], DINV[s:e], E[s:e], N[s:e], NE[s:e], NW[s:e],
                                                             h, w, by, bx, ch, cw, SA_OMEGA)
                    if k == 1:
                        second = SecondLevel(full, pn, ps, pw)
                if rows_next >= coarse_rows:
                    break
                coarse_rows = rows_next
                k += 1
        self._second = second  # (None when level 2 was not built from this level 1)
        L = len(sizes)
        self.sizes = tuple(sizes)
        Hs = np.array([f[0] for f in frames[:L]], dtype=np.int64)
        Ws = np.array([f[1] for f in frames[:L]], dtype=np.int64)
        offy = np.concatenate([[0], np.cumsum(Hs)]).astype(np.int64)
        offx = np.concatenate([[0], np.cumsum(Ws)]).astype(np.int64)
        BY = np.concatenate([t[0] for t in tables[:L - 1]] + [np.zeros(1, np.int64)])
        BX = np.concatenate([t[1] for t in tables[:L - 1]] + [np.zeros(1, np.int64)])
        parts = [mg.runs(D[off[k]:off[k + 1]], Hs[k], Ws[k], RUN_GAP) for k in range(L)]
        firsts = np.cumsum([0] + [lo.size for _, lo, _ in parts])
        RPTR = np.concatenate([ptr[:-1] + first for (ptr, _, _), first in zip(parts, firsts)] + [firsts[-1:]])
        XLO, XHI = (np.concatenate([part[i] for part in parts]) for i in (1, 2))
        self._geometry = Geometry(L, off[:L + 1].copy(), Hs, Ws, offy, offx, BY, BX, RPTR.astype(np.int64), XLO,
                                  XHI, SA_OMEGA)
        s, e = off[L - 1], off[L]
        cpos, dense = mg.coarsest(D[s:e], E[s:e], N[s:e], NE[s:e], NW[s:e], Hs[-1], Ws[-1])
        self._arrays = Operators(D, DINV, E, N, NE, NW, cpos, np.ascontiguousarray(_dense_inverse(dense)))
        self._levels = [Level(Hs[k], Ws[k], D[off[k]:off[k + 1]], E[off[k]:off[k + 1]], N[off[k]:off[k + 1]],
                         NE[off[k]:off[k + 1]], NW[off[k]:off[k + 1]]) for k in range(L)]

    def _check(self):
        if self._spent:
            raise RuntimeError("this GeometricSA has moved to another set of rows (from_stencil reuses it)")

    def __call__(self, r):
        """One V-cycle applied to the residual ``r``."""
        self._check()
        return mg.vcycle(*self._geometry, *self._arrays, self._pos, np.ascontiguousarray(r, dtype=float))

    def solve(self, b, x0=None, *, atol, maxiter=200):
        """CG on the finest operator preconditioned by this V-cycle, to ``max|b - M x| <= atol``.

        Returns ``(x, iterations)`` like :func:`crowdfv.congestion.linear.pcg`; a residual that stops
        being finite raises ``FloatingPointError``.
        """
        self._check()
        x = np.zeros(self.sizes[0]) if x0 is None else np.array(x0, dtype=float)
        work = self.__dict__.get("_work")
        if work is None or work.shape[1] < self._off[-1]:  # (kept from solve to solve, and moved along)
            work = np.zeros((7, int(self._off[-1])))
        self._work = None  # (until this solve has returned: finite)
        its = mg.pcg(*self._geometry, *self._arrays, self._pos,
                     np.ascontiguousarray(b, dtype=float), x, float(atol), int(maxiter), work)
        if its < 0:
            raise FloatingPointError("GeometricSA.solve: the CG residual is not finite")
        self._work = work
        return x, its

    def __getstate__(self):  # (copies and pickles leave the work arrays behind)
        state = self.__dict__.copy()
        state.pop("_work", None)
        return state

    @property
    def operator_complexity(self):
        """Stored couplings of all levels over those of the finest."""
        nnz = [np.count_nonzero(lev.D) + 2 * sum(np.count_nonzero(a) for a in (lev.E, lev.N, lev.NE, lev.NW))
               for lev in self._levels]
        return float(sum(nnz) / max(nnz[0], 1))


def _dense_inverse(A):
    """Inverse of the (small, symmetric) coarsest operator; its pseudo-inverse if it is singular."""
    if A.shape[0] == 0:
        return A.copy()
    try:
        factor = cho_factor(A)
        pivots = np.abs(np.diag(factor[0]))
        if pivots.min() > 1e-7 * pivots.max():  # (a tiny pivot: numerically singular)
            return cho_solve(factor, np.eye(A.shape[0]))
    except LinAlgError:
        pass
    return np.linalg.pinv(A)

