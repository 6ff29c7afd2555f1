"""The linear complementarity problem of a projection: its types, its solution on some rows, its residual.

``z >= 0, w = c + M z >= 0, z.w = 0`` (:class:`LCPProblem`), solved by an LCP
solver into an :class:`LCPResult`; :class:`RowValues` holds a solution on the rows
of the congestion operator it was solved on (the warm start of the next step);
:func:`kkt_residual` measures how far a pair ``(z, w)`` is from complementarity.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from . import _kernels

__all__ = ["LCPProblem", "GridStencil", "LCPResult", "RowValues", "kkt_residual", "MERGE_ROWS"]

#: rows above which :meth:`RowValues.at` merges the two sorted row lists in a compiled pass
#: (a tenth of the binary search there); at or below, numpy's binary search
MERGE_ROWS = 3000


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
    grid: GridStencil | None = None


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

    def rows(self, rows) -> GridStencil:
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




@dataclass(frozen=True, eq=False)
class RowValues:
    """Values on some rows of the congestion operator (0 on the others): an LCP solution.

    >>> z = RowValues(np.array([2, 5]), np.array([1.0, 3.0]))
    >>> z.at(np.array([1, 2, 5])).tolist()
    [0.0, 1.0, 3.0]
    """

    rows: np.ndarray
    values: np.ndarray

    def at(self, rows):
        """The values on ``rows`` (sorted), 0 where unknown."""
        if self.rows.size == 0:
            return np.zeros(len(rows))
        if len(rows) > MERGE_ROWS:  # a merge of the two sorted lists (compiled)
            return _kernels.gather_sorted(self.rows, self.values, np.asarray(rows, dtype=np.int64))
        pos = np.minimum(np.searchsorted(self.rows, rows), self.rows.size - 1)
        return np.where(self.rows[pos] == rows, self.values[pos], 0.0)
