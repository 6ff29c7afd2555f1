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

    inner(M, b, x0, *, rows, atol) -> (x, iterations)

with ``M`` the operator restricted to the active floor rows ``rows`` and
``atol`` the residual (2-norm, density units) it must reach.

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
from scipy.sparse.csgraph import connected_components

from .grid import Grid, face_neighbours

__all__ = [
    "CongestionOperator",
    "LCPProblem",
    "LCPResult",
    "active_set",
    "predict",
    "policy_iteration",
    "direct_inner",
    "amg_inner",
    "auto_inner",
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
    def adjacency(self):
        """The pattern of ``L`` with unit entries (computed once: the floor does not change)."""
        adj = self.L.copy()
        adj.data = np.ones_like(adj.data)
        return adj

    def upper(self, *, rho_max, dt, h):
        """The bound of each row in density units: rho_max on the floor, the door's budget on capped exits."""
        if not self.has_capacity:
            return rho_max
        return np.where(self.capped, self.capacity * self.door_width * dt / (h * h), rho_max)

    def problem(self, rho_star_rows, *, rho_max, tol=1e-11, upper=None) -> LCPProblem:
        """The LCP of a step: ``c = upper - rho*`` (``upper`` defaults to ``rho_max``)."""
        bound = rho_max if upper is None else upper
        return LCPProblem(M=self.L, c=bound - rho_star_rows, closed=self.closed, tol=tol * rho_max,
                          red=self.red, adjacency=self.adjacency)


# ---------------------------------------------------------------------------
# inner linear solvers: inner(M, b, x0, *, rows, atol) -> (x, iterations)
# M is the operator restricted to the active rows ``rows`` (sorted floor rows).
# ---------------------------------------------------------------------------
def direct_inner(M, b, x0=None, *, rows=None, atol=None):
    """Sparse LU (SuperLU): exact to round-off, cost grows fast with the size."""
    from scipy.sparse.linalg import splu

    if M.shape[0] == 0:
        return np.zeros(0), 0
    return splu(M.tocsc(), permc_spec="MMD_AT_PLUS_A").solve(b), 1


def amg_inner(M, b, x0=None, *, rows=None, atol=1e-13):
    """A fresh Ruge-Stuben AMG hierarchy (pyamg) and CG, warm-started from ``x0``, to ``|r|_2 <= atol``."""
    import pyamg

    if M.shape[0] == 0:
        return np.zeros(0), 0
    ml = pyamg.ruge_stuben_solver(M.tocsr(), max_coarse=20)
    res = []
    rtol = max(atol / max(float(np.linalg.norm(b)), 1e-300), 1e-15)
    x = ml.solve(b, x0=x0, tol=rtol, accel="cg", maxiter=200, residuals=res)
    return x, len(res)


#: rows at or below which the inner solves are direct (``crowdfv bench step``: at 9,000 rows
#: SuperLU factors in 35 ms, an AMG hierarchy sets up in 14 ms and CG solves in 12 ms)
AMG_ROWS = 3000


def auto_inner(M, b, x0=None, *, rows=None, atol=1e-13):
    """Direct solves for small systems, a fresh AMG hierarchy and CG above :data:`AMG_ROWS` rows."""
    if M.shape[0] <= AMG_ROWS:
        return direct_inner(M, b, x0)
    return amg_inner(M, b, x0, atol=atol)


# ---------------------------------------------------------------------------
# LCP solvers: solver(problem, *, z0=None, inner=...) -> LCPResult
# ---------------------------------------------------------------------------
def _pin_closed(active, c, closed):
    """A closed floor component entirely active would make M singular: free its roomiest cell."""
    for comp in closed:
        if active[comp].all():
            active[comp[np.argmax(c[comp])]] = False
    return active


def _solve_on(M, c, active, inner, z_guess, atol):
    z = np.zeros(c.size)
    idx = np.flatnonzero(active)
    its = 0
    if idx.size:
        sub = M[idx][:, idx]
        x0 = None if z_guess is None else z_guess[idx]
        z[idx], its = inner(sub, -c[idx], x0, rows=idx, atol=atol)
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
    band = ((near_in > 0) & (near_out > 0)) | (c < -problem.tol)
    d = M.diagonal()
    parts = []
    for colour in (problem.red, ~problem.red):
        rows = np.flatnonzero(band & colour)
        parts.append((rows, M[rows], d[rows]))
    for _ in range(sweeps):
        for rows, Mr, dr in parts:
            if rows.size:
                w = c[rows] + Mr @ z
                z[rows] = np.maximum(0.0, z[rows] - w / dr)
    return z


def active_set(problem: LCPProblem, *, z0=None, inner=auto_inner, max_iter=50, sweeps=2) -> LCPResult:
    """Primal-dual active set (semismooth Newton on ``min(z, w) = 0``), warm-started.

    The active set of the next iteration is ``{diag(M) z - w > tol}``; on an M-matrix
    this is Howard's policy iteration and converges in finitely many steps,
    monotonically from any start; in practice 1-3 iterations, independent of
    the grid. ``z0`` (the previous step's solution) gives the initial set,
    after ``sweeps`` projected Gauss-Seidel sweeps near its free boundary
    (:func:`predict`).
    """
    t0 = time.perf_counter()
    M, c, tol = problem.M, problem.c, problem.tol
    d = M.diagonal()  # z scaled by the diagonal is a density, like w: one tolerance for both
    if z0 is None or z0.shape != c.shape:
        active = c < -tol
        z_guess = None
    else:
        z0 = predict(problem, z0, sweeps=sweeps)
        active = (d * z0 - (c + M @ z0)) > tol
        z_guess = z0
    z = np.zeros(c.size)
    w = c.copy()
    inner_its = 0
    history = []
    seen = set()
    converged = False
    it = 0
    if not active.any() and np.all(c >= -tol):
        converged = True
    else:
        for it in range(1, max_iter + 1):
            active = _pin_closed(active, c, problem.closed)
            z, its = _solve_on(M, c, active, inner, z_guess, 0.5 * tol)
            inner_its += its
            w = c + M @ z  # ~0 on the active rows, to the inner solver's accuracy
            new = (d * z - w) > tol
            history.append(int(active.sum()))
            # a closed component whose pinned cell wants back in: keep the pin
            new = _pin_closed(new, c, problem.closed)
            if np.array_equal(new, active):
                converged = True
                break
            key = hash(new.tobytes())
            if key in seen:  # a cycle of sets (ties at the tolerance): stop, the residual decides
                converged = True
                break
            seen.add(key)
            active = new
            z_guess = z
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
    res = active_set(problem, z0=None, inner=inner, max_iter=max_iter or max(n, 1) + 1, sweeps=0)
    return dataclasses.replace(res, method="policy_iteration")
