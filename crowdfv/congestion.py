"""Congestion: the pressure projection of each step, a linear complementarity problem.

After the free transport step gives ``rho*``, the pressure ``p >= 0`` moves
people out of over-full cells along ``-grad p``::

    rho_new = rho* + dt rho_max lap(p)         (walls: no flux; exits: p = 0)
    p >= 0,   w = rho_max - rho_new >= 0,   p w = 0.

With ``z = dt rho_max p / h^2`` (a density) and ``L`` the integer graph
Laplacian of the floor cells (diagonal: number of open faces, exit faces
included as Dirichlet faces; off-diagonal -1 between floor neighbours)
this is the LCP ``z >= 0, w = c + L z >= 0, z.w = 0`` with
``c = rho_max - rho*``. ``L`` is an M-matrix on every floor component that
touches an exit (and positive semi-definite on closed ones), and the
LCP is a discrete H^-1 projection of ``rho*`` onto ``{rho <= rho_max}``.
Because ``z`` is positive only where ``rho_new = rho_max`` and the flux goes
from high to low pressure, ``rho_new >= 0`` whenever ``rho* >= 0``, and
mass is conserved exactly: what leaves the floor is ``sum_i e_i z_i h^2``
over the cells' exit faces ``e_i``.

An *LCP solver* is a plain function::

    solver(problem: LCPProblem, *, z0=None, inner=...) -> LCPResult

and an *inner solver* (the linear solves of the active-set method)::

    inner(M, b, x0, *, rows, atol, context) -> (x, iterations)

with ``M`` the operator restricted to the active floor rows ``rows``,
``atol`` the residual (max norm, density units) it must reach and
``context`` a dict shared by the inner solves of one LCP.

Examples
--------
>>> import numpy as np
>>> from crowdfv.grid import Grid
>>> floor = np.ones((1, 3), bool); ex = np.zeros((1, 3), bool)
>>> op = CongestionOperator.from_grid(Grid.from_masks(floor, ex))
>>> rho_star = np.array([1.0, 1.5, 0.2])          # a closed corridor of 3 cells
>>> res = active_set(op.problem(rho_star, rho_max=1.0))
>>> res.converged, np.round(rho_star + op.apply(res.z), 12).tolist()
(True, [1.0, 1.0, 0.7])
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.sparse.csgraph import connected_components

from .grid import Grid, face_neighbours

__all__ = [
    "CongestionOperator",
    "WorkingSet",
    "LCPProblem",
    "LCPResult",
    "active_set",
    "predict",
    "policy_iteration",
    "direct_inner",
    "amg_inner",
    "auto_inner",
    "pcg",
    "GeometricSA",
    "GridStencil",
    "PrincipalSubmatrix",
    "kkt_residual",
]


@dataclass(frozen=True, eq=False)
class LCPProblem:
    """``z >= 0, w = c + M z >= 0, z.w = 0`` with ``M`` sparse (CSR)."""

    M: sp.csr_matrix
    c: np.ndarray
    #: rows of floor components with no exit (M is singular there)
    closed: tuple = ()
    #: absolute tolerance on w (density units): the active-set threshold; the KKT
    #: residual of a converged solution is at most 10 tol
    tol: float = 1e-11
    #: red-black colouring of the rows (grid parity), for the projected Gauss-Seidel predictor
    red: np.ndarray | None = None
    #: the pattern of M with unit entries (neighbours), for the predictor's band
    adjacency: sp.csr_matrix | None = None
    #: grid position ``(j, i)`` of each row, for inner solvers that coarsen geometrically
    coords: tuple | None = None
    #: ``M`` as a 5-point stencil on the grid (:class:`GridStencil`), for inner solvers that
    #: read the operator of a set of rows off the stencil instead of a sparse matrix
    grid: "GridStencil | None" = None


@dataclass(frozen=True, eq=False)
class GridStencil:
    """A symmetric 5-point operator on a padded grid frame of width ``width``, and the rows of a problem on it.

    ``D[p]`` is the diagonal at padded position ``p``, ``E[p]`` the coupling to
    ``p + 1`` (east), ``N[p]`` to ``p + width`` (north); ``pos``, ``jj``, ``ii``:
    the padded position and grid position of each row. The operator of a set of
    rows is the principal submatrix (couplings to rows outside dropped).
    """

    D: np.ndarray
    E: np.ndarray
    N: np.ndarray
    width: int
    pos: np.ndarray
    jj: np.ndarray
    ii: np.ndarray
    #: the frame's rows, and the grid position of its first interior position
    height: int = 0
    goy: int = 0
    gox: int = 0
    #: shared by every problem of one floor: the last hierarchy built on it (see
    #: :meth:`GeometricSA.from_stencil`), ``None`` for no reuse
    cache: dict | None = None
    #: every row of the floor has a positive diagonal (then no set of its rows needs the check)
    equations: bool = False

    def rows(self, rows) -> "GridStencil":
        """The same stencil for the problem on ``rows`` (of this one)."""
        return dataclasses.replace(self, pos=self.pos[rows], jj=self.jj[rows], ii=self.ii[rows])


@dataclass(frozen=True)
class LCPResult:
    z: np.ndarray
    w: np.ndarray
    converged: bool
    iterations: int
    inner_iterations: int
    residual: float
    active: int
    method: str
    seconds: float = 0.0
    history: tuple = field(default=(), repr=False)


def kkt_residual(z, w):
    """Largest violation of ``z >= 0, w >= 0, min(z, w) = 0``.

    >>> kkt_residual(np.array([0.0, 1.0]), np.array([2.0, 0.0]))
    0.0
    """
    if z.size == 0:
        return 0.0
    return float(np.max(np.abs(np.minimum(z, w))))


# ---------------------------------------------------------------------------
# the operator
# ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CongestionOperator:
    """The floor's Laplacian ``L`` with Dirichlet exit faces, and the maps to the grid.

    Rows: the floor cells, then the capped exit cells that touch the floor (door
    capacity, :class:`~crowdfv.scene.ExitSpec`). An uncapped exit is a Dirichlet
    face (p = 0). A capped exit cell is an unknown of the same LCP: its "room" is
    what the door may still pass this step, ``capacity * width * dt``, and its
    pressure pushes the excess back onto the floor. ``rows`` maps each grid cell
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
    #: per row: door width (m) of a capped exit row (its floor faces times h), 0 for floor rows
    door_width: np.ndarray
    #: per row: door capacity, persons/(m s) (0 for floor rows)
    capacity: np.ndarray

    @classmethod
    def from_grid(cls, grid: Grid) -> "CongestionOperator":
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
        width = np.where(capped, diag.ravel()[cells] * grid.h, 0.0)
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
    def whole(self) -> "WorkingSet":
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
        from . import _multigrid as mg

        jj, ii = (np.asarray(a, dtype=np.int64) for a in self.coords)
        H, W, oy, ox, pos, D, E, N, ok = mg.fine_level(self.L.indptr, self.L.indices, self.L.data, jj, ii)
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

    def working_set(self, seed, *, width=3) -> "WorkingSet":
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
        if (j1 - j0) * (i1 - i0) > AMG_ROWS:  # the same dilation, compiled
            from . import _kernels

            return self.restrict(_kernels.dilated_rows(np.ascontiguousarray(seed, dtype=bool), self.rows, j0, j1, i0,
                                                       i1, width, self.floor_rows))
        box = seed[j0:j1, i0:i1]
        if width > 0:
            box = ndimage.binary_dilation(box, _CROSS, iterations=width)
        rows = self.rows[j0:j1, i0:i1][box]
        return self.restrict(np.sort(rows[rows >= 0]))

    def restrict(self, rows) -> "WorkingSet":
        """``L`` on the rows ``rows`` (sorted): Dirichlet (z = 0) on every row outside."""
        rows = np.asarray(rows, dtype=np.int64)
        M = None
        if AMG_ROWS < rows.size < self.n:
            from . import _kernels

            st = self.stencil
            ordered, indptr, indices, data, boundary = _kernels.principal_csr(st.D, st.E, st.N, st.width, st.pos,
                                                                            st.jj, st.ii, rows)
            if ordered:  # rows in grid order: read off the stencil
                M = sp.csr_matrix((data, indices, indptr), shape=(rows.size, rows.size))
        if M is None:
            M = self.L if rows.size == self.n else self.L[rows][:, rows].tocsr()
            boundary = (np.diff(M.indptr) - 1) < self.degree[rows]
        closed = ()
        if self.closed:  # local indices of the closed components entirely inside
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
    operator: "CongestionOperator" = None

    @cached_property
    def coords(self):
        """Grid position ``(j, i)`` of each row."""
        jj, ii = self.operator.coords
        return jj[self.rows], ii[self.rows]

    @property
    def n(self):
        return self.rows.size

    @property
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


# ---------------------------------------------------------------------------
# inner linear solvers: inner(M, b, x0, *, rows, atol, context) -> (x, iterations)
# M is the operator restricted to the active rows ``rows`` (sorted rows of the problem),
# atol the largest residual |b - M x| allowed (max norm, density units), and
# ``context`` a dict the LCP solver creates for one problem and passes to every
# inner solve of it (an inner solver may keep a factorisation or a hierarchy there).
# ---------------------------------------------------------------------------
def direct_inner(M, b, x0=None, *, rows=None, atol=None, context=None):
    """Sparse LU (SuperLU): exact to round-off, cost grows fast with the size."""
    from scipy.sparse.linalg import splu

    if M.shape[0] == 0:
        return np.zeros(0), 0
    return splu(M.tocsc(), permc_spec="MMD_AT_PLUS_A").solve(b), 1


def pcg(M, b, x0, precondition, *, atol, maxiter=200):
    """Preconditioned conjugate gradients to ``max|b - M x| <= atol``; returns ``(x, iterations)``.

    >>> M = sp.csr_matrix(np.array([[2.0, -1.0], [-1.0, 2.0]]))
    >>> x, its = pcg(M, np.array([1.0, 1.0]), None, lambda r: r / 2, atol=1e-12)
    >>> np.round(x, 12).tolist(), its
    ([1.0, 1.0], 1)
    """
    x = np.zeros(b.size) if x0 is None else np.array(x0, dtype=float)
    r = b - M @ x
    if not np.abs(r).max(initial=0.0) > atol:
        return x, 0
    s = precondition(r)
    p = s.copy()
    rs = float(r @ s)
    for it in range(1, maxiter + 1):
        q = M @ p
        alpha = rs / float(p @ q)
        x += alpha * p
        r -= alpha * q
        if not np.abs(r).max() > atol:
            return x, it
        s = precondition(r)
        rs, rs_old = float(r @ s), rs
        p *= rs / rs_old
        p += s
    return x, maxiter


def _amg_hierarchy(M):
    import pyamg

    forward, backward = ("gauss_seidel", {"sweep": "forward"}), ("gauss_seidel", {"sweep": "backward"})
    return pyamg.ruge_stuben_solver(M.tocsr(), max_coarse=50, interpolation="direct", strength=None,
                                    presmoother=forward, postsmoother=backward)


def amg_inner(M, b, x0=None, *, rows=None, atol=1e-13, context=None):
    """CG preconditioned by an AMG V-cycle, warm-started from ``x0``, to ``max|b - M x| <= atol``.

    The hierarchy is :class:`GeometricSA`: read off the floor's stencil (and
    moved from the floor's last one) when the LCP carries it
    (``context["grid"]``, from :attr:`LCPProblem.grid`), built from ``M`` when
    only the rows' grid positions are known (``context["coords"]``), else
    pyamg's Ruge-Stuben (every connection strong: the operator is a graph
    Laplacian; direct interpolation; one forward Gauss-Seidel sweep before the
    coarse correction and one backward after, a symmetric V-cycle). It is kept
    in ``context`` for the next solve of the same LCP on the same rows (the
    tight solve after a loose one). A set that changed gets an exact hierarchy
    of its own: an old one with a Jacobi step on the new rows, or with stale
    coarse levels, cost 2-3 more CG iterations than a move (10^6 cells).
    """
    if M.shape[0] == 0:
        return np.zeros(0), 0
    cached = None if context is None or rows is None else context.get("amg")
    coords = None if context is None or rows is None else context.get("coords")
    grid = None if context is None or rows is None else context.get("grid")
    if cached is not None and np.array_equal(cached[0], rows):
        precondition = cached[1]
    else:
        if grid is not None:
            precondition = GeometricSA.from_stencil(grid, rows)
        elif coords is not None:
            precondition = GeometricSA(M, coords[0][rows], coords[1][rows])
        else:
            precondition = _amg_hierarchy(M).aspreconditioner(cycle="V")
        if context is not None and rows is not None:
            context["amg"] = (np.array(rows), precondition)
    if hasattr(precondition, "solve"):  # a compiled hierarchy runs the whole CG loop itself
        return precondition.solve(b, x0, atol=atol)
    return pcg(M, b, x0, precondition, atol=atol)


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
    (:mod:`crowdfv._multigrid`, numba): no strength graph, no aggregation
    search, no sparse matrix products, no Python call per level. ``M`` must
    couple each row only to rows at most one cell away (``jj``, ``ii``: the
    rows' grid positions); the floor operator does.

    >>> n = 60; jj, ii = np.divmod(np.arange(n * n), n)
    >>> t = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n))
    >>> lap = (sp.kron(sp.eye(n), t) + sp.kron(t, sp.eye(n))).tocsr()   # Dirichlet square
    >>> vc = GeometricSA(lap, jj, ii)
    >>> x, its = vc.solve(np.ones(n * n), None, atol=1e-10)           # 10 decades
    >>> vc.sizes, its <= 15, bool(np.abs(lap @ x - 1.0).max() <= 1e-10)
    ((3600, 400, 49), True, True)
    """

    def __init__(self, M, jj, ii, *, max_coarse=MAX_COARSE):
        from . import _multigrid as mg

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
    def from_stencil(cls, grid: "GridStencil", rows, *, max_coarse=MAX_COARSE) -> "GeometricSA":
        """The hierarchy of ``grid``'s operator restricted to ``rows`` (Dirichlet around them),
        read off the stencil: no sparse matrix is built.

        With ``grid.cache``, the last hierarchy built on the floor is the starting point: if
        its frame holds the rows, it moves to them in place (the old one is then spent): only
        the level-1 and level-2 couplings next to rows whose stencil changed are recomputed
        (:func:`crowdfv._multigrid.update_level`, :func:`crowdfv._multigrid.update_coarse`),
        the levels above are rebuilt (they are small). The result equals a fresh build up to
        round-off. The frame is the rows'
        bounding box plus :data:`FRAME_MARGIN` cells; after :data:`MAX_UPDATES` moves, or
        when the stencil of more than a quarter of the rows changed, it is built afresh.
        """
        from . import _multigrid as mg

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
        from . import _multigrid as mg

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
        self._flat = tuple(np.zeros(int(sizes.sum())) for _ in range(6))  # D, DINV, E, N, NE, NW
        self._off = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self._frame = (frames[0][0], frames[0][1], oy, ox)
        _, _, self._mask, self._pos = mg.frame_rows(grid.D, grid.pos, grid.jj, grid.ii, rows, H, W, oy, ox, False)
        self._updates, self._spent, self._second = 0, False, None
        D, DINV, E, N, NE, NW = (a[:H * W] for a in self._flat)
        mg.masked_level(self._mask, grid.D, grid.E, grid.N, grid.width, grid.goy, grid.gox, H, W, oy, ox,
                        D, DINV, E, N)
        if len(tables) and jj.size > max_coarse:
            by, bx = tables[0][:2]
            cH, cW = frames[1]
            full, coarse_rows, pn, ps, pw = mg.coarsen(D, DINV, E, N, NE, NW, H, W, by, bx, cH, cW, SA_OMEGA)
            self._first = (full, pn, ps, pw, by, bx, cH, cW)
        else:
            self._first, coarse_rows = None, 0
        self._finish(jj.size, coarse_rows, max_coarse)

    def _finish(self, n, coarse_rows, max_coarse, *, moved=None):
        """Levels 1 and up from the level-1 Galerkin product (level 2's moved like level 1's, from
        :attr:`_second`, and level 0's spans updated, when the hierarchy ``moved``: the frame
        positions whose rows came or went), the spans, the coarsest inverse."""
        from . import _multigrid as mg

        frames, tables, off = self._frames, self._tables, self._off
        D, DINV, E, N, NE, NW = self._flat
        sizes = [n]
        second = None
        if self._first is not None and n > max_coarse and coarse_rows < n:
            full = self._first[0]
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
                        second = (full, pn, ps, pw)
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
        spans = [None] + [mg.extents(D[off[k]:off[k + 1]], Hs[k], Ws[k]) for k in range(1, L)]
        if moved is not None:  # level 0's spans: only the frame rows of the rows that came or went
            spans[0] = tuple(a[:Hs[0]].copy() for a in self._geometry[8:10])
            mg.update_extents(D[:off[1]], Ws[0], *spans[0], moved)
        else:
            spans[0] = mg.extents(D[:off[1]], Hs[0], Ws[0])
        XLO, XHI = (np.concatenate([sp_[i] for sp_ in spans]) for i in range(2))
        self._geometry = (L, off[:L + 1].copy(), Hs, Ws, offy, offx, BY, BX, XLO, XHI, SA_OMEGA)
        s, e = off[L - 1], off[L]
        cpos, dense = mg.coarsest(D[s:e], E[s:e], N[s:e], NE[s:e], NW[s:e], Hs[-1], Ws[-1])
        self._arrays = (D, DINV, E, N, NE, NW, cpos, np.ascontiguousarray(_dense_inverse(dense)))
        self._levels = [(Hs[k], Ws[k], D[off[k]:off[k + 1]], E[off[k]:off[k + 1]], N[off[k]:off[k + 1]],
                         NE[off[k]:off[k + 1]], NW[off[k]:off[k + 1]]) for k in range(L)]

    def _check(self):
        if self._spent:
            raise RuntimeError("this GeometricSA has moved to another set of rows (from_stencil reuses it)")

    def __call__(self, r):
        """One V-cycle applied to the residual ``r``."""
        from . import _multigrid as mg

        self._check()
        return mg.vcycle(*self._geometry, *self._arrays, self._pos, np.ascontiguousarray(r, dtype=float))

    def solve(self, b, x0=None, *, atol, maxiter=200):
        """CG on the finest operator preconditioned by this V-cycle, to ``max|b - M x| <= atol``.

        Returns ``(x, iterations)`` like :func:`pcg`; a residual that stops
        being finite raises ``FloatingPointError``.
        """
        from . import _multigrid as mg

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
        nnz = [np.count_nonzero(lev[2]) + 2 * sum(np.count_nonzero(lev[i]) for i in range(3, 7))
               for lev in self._levels]
        return float(sum(nnz) / max(nnz[0], 1))


def _dense_inverse(A):
    """Inverse of the (small, symmetric) coarsest operator; its pseudo-inverse if it is singular."""
    from scipy.linalg import LinAlgError, cho_factor, cho_solve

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


#: rows at or below which the inner solves are direct (a square room to a door, one solve to 1e-11:
#: at 3,000 rows SuperLU and geometric AMG + CG both take 4-7 ms, at 9,000 rows 21-27 ms vs 13-14 ms)
AMG_ROWS = 3000


def auto_inner(M, b, x0=None, *, rows=None, atol=1e-13, context=None):
    """Direct solves for small systems, AMG-preconditioned CG above :data:`AMG_ROWS` rows."""
    if M.shape[0] <= AMG_ROWS:
        return direct_inner(M, b, x0)
    return amg_inner(M, b, x0, rows=rows, atol=atol, context=context)


# ---------------------------------------------------------------------------
# LCP solvers: solver(problem, *, z0=None, inner=...) -> LCPResult
# ---------------------------------------------------------------------------
def _pin_closed(active, c, closed):
    """A closed floor component entirely active would make M singular: free its roomiest cell."""
    for comp in closed:
        if active[comp].all():
            active[comp[np.argmax(c[comp])]] = False
    return active


class PrincipalSubmatrix:
    """``M[idx][:, idx]``, extracted on first use (an inner solver that reads the operator off
    :attr:`LCPProblem.grid` never pays for it); otherwise it behaves as the CSR matrix."""

    def __init__(self, M, idx):
        self._M, self._idx = M, idx
        self.shape = (idx.size, idx.size)

    @cached_property
    def csr(self) -> sp.csr_matrix:
        return self._M[self._idx][:, self._idx].tocsr()

    def tocsr(self):
        return self.csr

    def __matmul__(self, x):
        return self.csr @ x

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.csr, name)


def _solve_on(M, c, active, inner, z_guess, atol, context):
    z = np.zeros(c.size)
    idx = np.flatnonzero(active)
    its = 0
    if idx.size:
        cached = context.get("sub")
        if cached is not None and np.array_equal(cached[0], idx):
            sub = cached[1]  # the tight solve after a loose one on the same set
        else:
            sub = PrincipalSubmatrix(M, idx)
            context["sub"] = (idx, sub)
        x0 = None if z_guess is None else z_guess[idx]
        z[idx], its = inner(sub, -c[idx], x0, rows=idx, atol=atol, context=context)
    return z, its


def predict(problem: LCPProblem, z0, *, sweeps=2, width=2):
    """Improve a warm start by projected Gauss-Seidel sweeps near the free boundary.

    Only the rows within ``width`` cells of the boundary of ``{z0 > 0}`` (and
    the over-full rows, ``c < 0``) are swept, red then black: this moves the
    guess's free boundary to where the new step puts it, so that the active
    set method starts from (nearly) the final set. Cost: a few sparse
    products on a thin band.
    """
    M, c = problem.M, problem.c
    if problem.red is None or sweeps <= 0:
        return z0
    z = np.maximum(z0, 0.0)
    if c.size > AMG_ROWS:  # the same sweeps, compiled
        from . import _kernels

        return _kernels.predict_sweeps(M.indptr, M.indices, M.data, c, z, problem.red, problem.tol, width, sweeps)
    act = (z > 0).astype(float)
    adj = problem.adjacency
    if adj is None:
        adj = M.copy()
        adj.data = np.ones_like(adj.data)
    near_in = act.copy()
    near_out = 1.0 - act
    for _ in range(width):
        near_in = adj @ near_in
        near_out = adj @ near_out
    band = ((near_in > 0) & (near_out > 0)) | ((c < -problem.tol) & (act == 0))
    d = M.diagonal()
    parts = []
    for colour in (problem.red, ~problem.red):
        rows = np.flatnonzero(band & colour & (d > 0))  # (a row without an equation stays)
        parts.append((rows, M[rows], d[rows]))
    for _ in range(sweeps):
        for rows, Mr, dr in parts:
            if rows.size:
                w = c[rows] + Mr @ z
                z[rows] = np.maximum(0.0, z[rows] - w / dr)
    return z


def active_set(problem: LCPProblem, *, z0=None, inner=auto_inner, max_iter=50, sweeps=4,
               inner_rtol=1e-2) -> LCPResult:
    """Primal-dual active set (semismooth Newton on ``min(z, w) = 0``), warm-started.

    The active set of the next iteration is ``{diag(M) z - w > tol}``; on an M-matrix
    this is Howard's policy iteration and converges in finitely many steps,
    monotonically from any start; in practice 1-3 iterations, independent of
    the grid. ``z0`` (the previous step's solution) gives the initial set,
    after ``sweeps`` projected Gauss-Seidel sweeps near its free boundary
    (:func:`predict`).

    Inexact inner solves: while the set still moves, an inner solve only has to
    reduce its residual by ``inner_rtol`` (the set does not need more; at 10^6
    cells ``inner_rtol`` between 1e-3 and 3e-2 and ``sweeps`` 2 or 4 are within
    10 % of each other, 4 and 1e-2 the fastest); once a
    set reproduces itself it is solved to ``tol / 2`` and checked again, so the
    result satisfies the complementarity conditions to ``tol`` exactly as with
    exact solves. ``inner_rtol = 0`` makes every solve tight.
    """
    t0 = time.perf_counter()
    M, c, tol = problem.M, problem.c, problem.tol
    d = M.diagonal()  # z scaled by the diagonal is a density, like w: one tolerance for both
    tight = 0.5 * tol
    if z0 is None or z0.shape != c.shape:
        active = c < -tol
        z_guess = None
        w = c
    else:
        z0 = predict(problem, z0, sweeps=sweeps)
        w = c + M @ z0
        active = (d * z0 - w) > tol
        z_guess = z0
    z = np.zeros(c.size)
    inner_its = 0
    history = []
    seen = set()
    context = {} if problem.coords is None else {"coords": problem.coords}
    if problem.grid is not None:
        context["grid"] = problem.grid
    loose = inner_rtol > 0
    converged = False
    it = 0
    if not active.any() and np.all(c >= -tol):
        converged = True
        w = c.copy()
    else:
        for it in range(1, max_iter + 1):
            active = _pin_closed(active, c, problem.closed)
            atol = tight
            if loose:
                atol = max(tight, inner_rtol * float(np.abs(w[active]).max(initial=0.0)))
            z, its = _solve_on(M, c, active, inner, z_guess, atol, context)
            inner_its += its
            w = c + M @ z  # ~0 on the active rows, to the inner solver's accuracy
            new = (d * z - w) > tol
            history.append(int(active.sum()))
            # a closed component whose pinned cell wants back in: keep the pin
            new = _pin_closed(new, c, problem.closed)
            z_guess = z
            key = hash(new.tobytes())
            if np.array_equal(new, active) or key in seen:
                if loose and float(np.abs(w[active]).max(initial=0.0)) > tight:
                    loose = False  # the set has settled (or cycles): solve it tightly, then check again
                    seen.clear()
                    continue
                # a cycle of sets at the tight tolerance: ties at the threshold; the residual decides
                converged = True
                break
            seen.add(key)
            active = new
    res = kkt_residual(z, w)
    converged = converged and res <= 10 * tol
    return LCPResult(z=z, w=w, converged=converged, iterations=it, inner_iterations=inner_its,
                     residual=res, active=int(active.sum()), method="active_set",
                     seconds=time.perf_counter() - t0, history=tuple(history))


def policy_iteration(problem: LCPProblem, *, z0=None, inner=direct_inner, max_iter=None) -> LCPResult:
    """Howard's policy iteration from the empty set with exact (direct) solves.

    The slow, always-convergent fallback for an M-matrix LCP: at most ``n``
    iterations, each decreasing the iterate monotonically.
    """
    n = problem.c.size
    res = active_set(problem, z0=None, inner=inner, max_iter=max_iter or max(n, 1) + 1, sweeps=0, inner_rtol=0.0)
    return dataclasses.replace(res, method="policy_iteration")
