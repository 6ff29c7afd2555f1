"""The congestion operator of a floor and its restriction to a working set of rows.

:class:`CongestionOperator` is the floor's graph Laplacian ``L`` with Dirichlet
exit faces (and the capped exit cells as extra rows), with the maps between its
rows and the grid; :class:`WorkingSet` is ``L`` on a subset of the rows (Dirichlet
``z = 0`` outside), the rows one projection actually needs.

>>> from crowdfv.grid import Grid
>>> op = CongestionOperator.from_grid(Grid.from_masks(np.ones((1, 3), bool), np.zeros((1, 3), bool)))
>>> op.L.toarray().tolist()
[[1.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.0]]
>>> op.working_set(np.array([[True, False, False]]), width=1).rows.tolist()
[0, 1]
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.sparse.csgraph import connected_components

from ..grid import Grid, door_openings, face_neighbours
from . import _kernels, _multigrid_kernels
from .problem import GridStencil, LCPProblem

__all__ = ["CongestionOperator", "WorkingSet", "COMPILED_DILATION_CELLS", "STENCIL_ROWS"]

#: cells of the seed's dilated bounding box above which :meth:`CongestionOperator.working_set`
#: dilates and gathers in one compiled pass (at or below: scipy.ndimage on the box)
COMPILED_DILATION_CELLS = 3000
#: rows of a working set above which :meth:`CongestionOperator.restrict` reads its operator off
#: the floor's stencil (compiled) instead of slicing the sparse matrix
STENCIL_ROWS = 3000


@dataclass(frozen=True, eq=False)
class CongestionOperator:
    """The floor's Laplacian ``L`` with Dirichlet exit faces, and the maps to the grid.

    Rows: the floor cells, then the capped exit cells that touch the floor (door
    capacity, :class:`~crowdfv.scene.ExitSpec`). An uncapped exit is a Dirichlet
    face (p = 0). A capped exit cell is an unknown of the same LCP: its "room" is
    what the door may still pass this step, ``capacity * width * dt``, and its
    pressure pushes the excess back onto the floor. ``width`` is the cell's share
    of its door's opening (:func:`~crowdfv.grid.door_openings`: the projection of
    the exit's floor faces, shared in proportion to each cell's floor faces), so a
    door passes ``capacity * opening`` however deep its exit strip is drawn. ``rows`` maps each grid cell
    to its row (``-1`` elsewhere).
    """

    L: sp.csr_matrix
    rows: np.ndarray
    cells: np.ndarray
    exit_faces: np.ndarray
    closed: tuple
    shape: tuple
    red: np.ndarray
    #: per row: True for capped exit rows
    capped: np.ndarray
    #: per row: door width (m) of a capped exit row (its share of the door's opening), 0 for floor rows
    door_width: np.ndarray
    #: per row: door capacity, persons/(m s) (0 for floor rows)
    capacity: np.ndarray

    @classmethod
    def from_grid(cls, grid: Grid) -> CongestionOperator:
        floor = grid.floor
        ny, nx = floor.shape
        capped_cells = grid.capped & face_neighbours(floor)
        unknown = floor | capped_cells
        rows = np.full(floor.shape, -1, dtype=np.int64)
        cells = np.concatenate([np.flatnonzero(floor.ravel()), np.flatnonzero(capped_cells.ravel())])
        n = cells.size
        rows.ravel()[cells] = np.arange(n)
        diag = np.zeros(floor.shape)
        exit_faces = np.zeros(floor.shape)
        ii, jj = [], []
        # open faces between unknowns: floor-floor and floor-(capped exit); exit-exit faces carry nothing
        for a, b in ((np.s_[:, :-1], np.s_[:, 1:]), (np.s_[:-1, :], np.s_[1:, :])):
            open_ = unknown[a] & unknown[b] & (floor[a] | floor[b])
            ii.append(rows[a][open_])
            jj.append(rows[b][open_])
            diag[a] += open_
            diag[b] += open_
        # floor-(uncapped exit) faces: Dirichlet p = 0 on the exit side
        ex = grid.exit & ~grid.capped
        exit_faces[:, :-1] += floor[:, :-1] & ex[:, 1:]
        exit_faces[:, 1:] += floor[:, 1:] & ex[:, :-1]
        exit_faces[:-1, :] += floor[:-1, :] & ex[1:, :]
        exit_faces[1:, :] += floor[1:, :] & ex[:-1, :]
        i = np.concatenate(ii)
        j = np.concatenate(jj)
        d = (diag + exit_faces).ravel()[cells]
        L = sp.coo_matrix(
            (np.concatenate([d, -np.ones(2 * i.size)]),
             (np.concatenate([np.arange(n), i, j]), np.concatenate([np.arange(n), j, i]))),
            shape=(n, n),
        ).tocsr()
        ef = exit_faces.ravel()[cells]
        capped = capped_cells.ravel()[cells]
        width = np.zeros(n)
        for door in door_openings(grid):
            width[rows.ravel()[door.cells]] = door.share()
        cap = np.zeros(n) if grid.capacity is None else np.where(capped, grid.capacity.ravel()[cells], 0.0)
        ncomp, labels = connected_components(L, directed=False)
        has_exit = np.bincount(labels, weights=ef, minlength=ncomp) > 0
        closed = tuple(np.flatnonzero(labels == k) for k in np.flatnonzero(~has_exit))
        jj, ii = np.divmod(cells, nx)
        return cls(L=L, rows=rows, cells=cells, exit_faces=ef, closed=closed, shape=floor.shape,
                   red=((ii + jj) % 2 == 0), capped=capped, door_width=width, capacity=cap)

    @property
    def n(self):
        return self.cells.size

    @property
    def has_capacity(self):
        return bool(self.capped.any())

    def gather(self, field2d):
        """Values of a grid field on the rows (floor cells, then capped exit cells)."""
        return field2d.ravel()[self.cells]

    def scatter(self, values, *, fill=0.0):
        """A grid field from row values."""
        out = np.full(self.shape, fill, dtype=float)
        out.ravel()[self.cells] = values
        return out

    def apply(self, z):
        """Density change of the rows, ``-L z``."""
        return -(self.L @ z)

    @cached_property
    def whole(self) -> WorkingSet:
        """The operator on all its rows, as a :class:`WorkingSet` (computed once: the floor does not change)."""
        return self.restrict(np.arange(self.n))

    @property
    def adjacency(self):
        """The pattern of ``L`` with unit entries."""
        return self.whole.adjacency

    @cached_property
    def coords(self):
        """Grid position ``(j, i)`` of each row."""
        return np.divmod(self.cells, self.shape[1])

    @cached_property
    def stencil(self) -> GridStencil:
        """``L`` as a 5-point stencil on the padded grid (computed once)."""
        jj, ii = (np.asarray(a, dtype=np.int64) for a in self.coords)
        L = self.L
        H, W, oy, ox, pos, D, E, N, ok = _multigrid_kernels.fine_level(L.indptr, L.indices, L.data, jj, ii)
        if not ok:  # (cannot happen: L couples face neighbours only, symmetrically)
            raise RuntimeError("the congestion operator is not a symmetric 5-point stencil")
        return GridStencil(D=D, E=E, N=N, width=int(W), pos=pos, jj=jj, ii=ii, goy=int(oy), gox=int(ox),
                           height=int(H), cache={}, equations=bool(np.all(D[pos] > 0)))

    @cached_property
    def floor_rows(self):
        """Rows of floor cells (they come first; the capped exit rows after them)."""
        return int(np.count_nonzero(~self.capped))

    @cached_property
    def degree(self):
        """Number of neighbour rows of each row (off-diagonal entries of ``L``)."""
        return np.diff(self.L.indptr) - 1

    def working_set(self, seed, *, width=3) -> WorkingSet:
        """The rows within ``width`` cells of the grid mask ``seed``, with ``L`` restricted to them.

        The projection of a step only involves the packed zone and its neighbours:
        a working set around the over-full cells and the last packed zone is
        enough, and every sparse product, the predictor and the inner solves then
        cost what the packed zone costs, not what the floor costs. The dilation
        runs on the seed's bounding box.
        """
        ny, nx = self.shape
        on_rows = np.any(seed, axis=1)
        on_cols = np.any(seed, axis=0)
        if not on_rows.any():
            return self.restrict(np.zeros(0, dtype=np.int64))
        j0, j1 = np.flatnonzero(on_rows)[[0, -1]]
        i0, i1 = np.flatnonzero(on_cols)[[0, -1]]
        j0, i0 = max(j0 - width, 0), max(i0 - width, 0)
        j1, i1 = min(j1 + width + 1, ny), min(i1 + width + 1, nx)
        if (j1 - j0) * (i1 - i0) > COMPILED_DILATION_CELLS:  # the same dilation, compiled
            return self.restrict(_kernels.dilated_rows(np.ascontiguousarray(seed, dtype=bool), self.rows, j0, j1, i0,
                                                       i1, width, self.floor_rows))
        box = seed[j0:j1, i0:i1]
        if width > 0:
            box = ndimage.binary_dilation(box, _CROSS, iterations=width)
        rows = self.rows[j0:j1, i0:i1][box]
        return self.restrict(np.sort(rows[rows >= 0]))

    def restrict(self, rows) -> WorkingSet:
        """``L`` on the rows ``rows`` (sorted): Dirichlet (z = 0) on every row outside."""
        rows = np.asarray(rows, dtype=np.int64)
        if STENCIL_ROWS < rows.size < self.n:  # read off the stencil
            st = self.stencil
            indptr, indices, data, boundary = _kernels.principal_csr(st.D, st.E, st.N, st.width, st.pos, st.jj,
                                                                     st.ii, rows)
            M = sp.csr_matrix((data, indices, indptr), shape=(rows.size, rows.size))
        else:
            M = self.L if rows.size == self.n else self.L[rows][:, rows].tocsr()
            boundary = (np.diff(M.indptr) - 1) < self.degree[rows]
        closed = ()
        if any(comp.size <= rows.size for comp in self.closed):  # local indices of the closed components inside
            local = np.full(self.n, -1, dtype=np.int64)
            local[rows] = np.arange(rows.size)
            closed = tuple(local[comp] for comp in self.closed if np.all(local[comp] >= 0))
        return WorkingSet(rows=rows, M=M, boundary=boundary, closed=closed, red=self.red[rows],
                          exit_faces=self.exit_faces[rows], operator=self)

    def upper(self, *, rho_max, dt, h):
        """The bound of each row in density units: rho_max on the floor, the door's budget on capped exits."""
        if not self.has_capacity:
            return rho_max
        return np.where(self.capped, self.capacity * self.door_width * dt / (h * h), rho_max)

    def problem(self, rho_star_rows, *, rho_max, tol=1e-11, upper=None) -> LCPProblem:
        """The LCP of a step on the whole floor: ``c = upper - rho*`` (``upper`` defaults to ``rho_max``)."""
        return self.whole.problem(rho_star_rows, rho_max=rho_max, tol=tol, upper=upper)


_CROSS = ndimage.generate_binary_structure(2, 1)


@dataclass(frozen=True, eq=False)
class WorkingSet:
    """The congestion operator on a subset of its rows (see :meth:`CongestionOperator.working_set`).

    ``z`` is 0 outside the set. The LCP on the set is the LCP of the floor as
    long as no row of ``boundary`` (rows with a neighbour outside) ends packed
    and no row outside is over-full; the caller checks the first and grows the
    set if needed.
    """

    rows: np.ndarray
    M: sp.csr_matrix
    boundary: np.ndarray
    closed: tuple
    red: np.ndarray
    exit_faces: np.ndarray
    #: the floor's operator these rows come from (its :attr:`~CongestionOperator.stencil`)
    operator: CongestionOperator = None

    @cached_property
    def coords(self):
        """Grid position ``(j, i)`` of each row."""
        return self.grid.jj, self.grid.ii

    @property
    def n(self):
        return self.rows.size

    @cached_property
    def grid(self) -> GridStencil | None:
        """``M`` as a stencil on the grid (``None`` without the floor's operator)."""
        return None if self.operator is None else self.operator.stencil.rows(self.rows)

    @cached_property
    def adjacency(self):
        adj = self.M.copy()
        adj.data = np.ones_like(adj.data)
        return adj

    def apply(self, z):
        """Density change of the rows, ``-M z``."""
        return -(self.M @ z)

    def problem(self, rho_star_rows, *, rho_max, tol=1e-11, upper=None) -> LCPProblem:
        """The LCP of a step on these rows (``upper``: a bound per row of the set, or a number)."""
        bound = rho_max if upper is None else upper
        return LCPProblem(M=self.M, c=bound - rho_star_rows, closed=self.closed, tol=tol * rho_max,
                          red=self.red, coords=self.coords, grid=self.grid)

