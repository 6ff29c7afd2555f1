"""Inner linear solvers of the active-set method: ``inner(M, b, x0, *, rows, atol, context) -> (x, iterations)``.

``M`` is the operator restricted to the active rows ``rows`` (sorted rows of the
problem), ``atol`` the largest residual ``|b - M x|`` allowed (max norm, density
units), and ``context`` a dict the LCP solver creates for one problem and passes
to every inner solve of it (an inner solver may keep a factorisation or a
hierarchy there).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.linalg import splu

from .multigrid import GeometricSA

__all__ = ["direct_inner", "pcg", "amg_inner", "auto_inner", "AMG_ROWS"]


def direct_inner(M, b, x0=None, *, rows=None, atol=None, context=None):
    """Sparse LU (SuperLU): exact to round-off, cost grows fast with the size."""
    if M.shape[0] == 0:
        return np.zeros(0), 0
    return splu(M.tocsc(), permc_spec="MMD_AT_PLUS_A").solve(b), 1


def pcg(M, b, x0, precondition, *, atol, maxiter=200):
    """Preconditioned conjugate gradients to ``max|b - M x| <= atol``; returns ``(x, iterations)``.

    >>> import scipy.sparse as sp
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
    import pyamg  # (deferred on purpose: only a problem without grid positions needs it)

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


#: rows at or below which the inner solves are direct (a square room to a door, one solve to 1e-11:
#: at 3,000 rows SuperLU and geometric AMG + CG both take 4-7 ms, at 9,000 rows 21-27 ms vs 13-14 ms)
AMG_ROWS = 3000


def auto_inner(M, b, x0=None, *, rows=None, atol=1e-13, context=None):
    """Direct solves for small systems, AMG-preconditioned CG above :data:`AMG_ROWS` rows."""
    if M.shape[0] <= AMG_ROWS:
        return direct_inner(M, b, x0)
    return amg_inner(M, b, x0, rows=rows, atol=atol, context=context)

