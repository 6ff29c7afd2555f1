"""Compiled kernels of the projection's bookkeeping (numba): the working set's operator read off
the floor's stencil, a merge of sorted row lists, the predictor's projected Gauss-Seidel sweeps.

Plain functions on arrays, each the compiled twin of a few numpy/scipy lines that cost 3-10 ms
per step at 10^6 cells (``crowdfv bench perf``); the callers use them above a size only
(:data:`~crowdfv.congestion.operator.STENCIL_ROWS`, :data:`~crowdfv.congestion.operator.COMPILED_DILATION_CELLS`,
:data:`~crowdfv.congestion.problem.MERGE_ROWS`, :data:`~crowdfv.congestion.lcp.COMPILED_PREDICTOR_ROWS`),
so small problems never compile them.
"""

from __future__ import annotations

import numpy as np
from .._jit import U1 as _1
from .._jit import njit
from .._jit import unsigned as _u  # (positions of the loops that should be vectorised)


@njit(cache=True)
def principal_csr(DG, EG, NG, WG, gpos, gjj, gii, rows):
    """The floor operator (stencil ``DG, EG, NG`` on a frame of width ``WG``; row ``r`` at frame
    position ``gpos[r]``, grid position ``gjj[r], gii[r]``) restricted to ``rows``, as CSR.

    Returns ``(indptr, indices, data, boundary)``: ``indptr`` and ``indices`` int32 (scipy's
    own index type at these sizes: no copy), every row's columns sorted (canonical CSR, as
    ``L[rows][:, rows]`` after ``sort_indices``), ``boundary`` True for the rows with a
    neighbour outside ``rows``. The rows may come in any order (the capped exit rows, numbered
    after the floor's, come after it).
    """
    n = rows.size
    oy, ox, top, right = 0, 0, 0, 0
    if n:
        oy, ox, top, right = gjj[rows[0]], gii[rows[0]], gjj[rows[0]], gii[rows[0]]
    for r in range(n):
        oy = min(oy, gjj[rows[r]])
        top = max(top, gjj[rows[r]])
        ox = min(ox, gii[rows[r]])
        right = max(right, gii[rows[r]])
    H = top - oy + 3
    W = right - ox + 3
    index = np.full(H * W, -1, np.int32)
    loc = np.empty(n, np.uint64)
    for r in range(n):
        rr = _u(rows[r])
        loc[r] = _u((gjj[rr] - oy + 1) * W + gii[rr] - ox + 1)
        index[loc[r]] = r
    indptr = np.zeros(n + 1, np.int32)
    boundary = np.zeros(n, np.bool_)
    indices = np.empty(5 * n, np.int32)
    data = np.empty(5 * n)
    uW, uWG = _u(W), _u(WG)
    q = 0
    for r in range(n):
        p, g = loc[r], _u(gpos[_u(rows[r])])
        for nb, c in ((p - uW, NG[g - uWG]), (p - _1, EG[g - _1]), (p, DG[g]), (p + _1, EG[g]), (p + uW, NG[g])):
            if nb == p or c != 0.0:
                j = index[nb]
                if j >= 0:
                    k = q  # (insertion into the row's sorted columns: at most 5)
                    while k > indptr[r] and indices[k - 1] > j:
                        indices[k] = indices[k - 1]
                        data[k] = data[k - 1]
                        k -= 1
                    indices[k] = j
                    data[k] = c
                    q += 1
                else:
                    boundary[r] = True
        indptr[r + 1] = q
    indices, data = indices[:q], data[:q]  # (views: scipy keeps them)
    return indptr, indices, data, boundary


@njit(cache=True)
def dilated_rows(seed, rows, j0, j1, i0, i1, width, n_floor):
    """The rows (of the grid map ``rows``, -1 off the operator) of the cells within ``width``
    face steps of ``seed`` (a boolean grid mask true only inside the box ``j0:j1, i0:i1``),
    sorted: :meth:`crowdfv.congestion.operator.CongestionOperator.working_set`'s dilation by the
    4-neighbour cross, on the box. Rows below ``n_floor`` (the floor's) come in grid order, hence
    sorted; the capped exit rows (all above them) after them, sorted among themselves.
    """
    H, W = j1 - j0, i1 - i0
    P = W + 2  # the box with a ring of zeros, flat, unsigned positions: the dilation is vectorised
    uP = _u(P)
    a = np.zeros((H + 2) * P, np.uint8)
    b = np.zeros((H + 2) * P, np.uint8)
    for y in range(H):
        for x in range(W):
            a[(y + 1) * P + x + 1] = seed[j0 + y, i0 + x]
    for _ in range(width):
        for y in range(1, H + 1):
            for p in range(_u(y * P + 1), _u(y * P + W + 1)):
                b[p] = a[p] | a[p - _1] | a[p + _1] | a[p - uP] | a[p + uP]
        a, b = b, a
    n = 0
    n_capped = 0
    for y in range(H):
        for x in range(W):
            r = rows[j0 + y, i0 + x]
            if a[(y + 1) * P + x + 1] and r >= 0:
                n += 1
                n_capped += r >= n_floor
    out = np.empty(n, np.int64)
    k = 0
    q = n - n_capped
    for y in range(H):
        for x in range(W):
            r = rows[j0 + y, i0 + x]
            if a[(y + 1) * P + x + 1] and r >= 0:
                if r < n_floor:
                    out[k] = r
                    k += 1
                else:
                    out[q] = r
                    q += 1
    if n_capped:  # the floor rows are in grid order, hence sorted; the few capped ones after them
        out[n - n_capped:] = np.sort(out[n - n_capped:])
    return out


@njit(cache=True)
def gather_sorted(src, values, rows):
    """``values`` at ``rows`` (both index arrays sorted), 0 where ``rows`` is not in ``src``."""
    out = np.zeros(rows.size)
    i = 0
    for k in range(rows.size):
        r = rows[k]
        while i < src.size and src[i] < r:
            i += 1
        if i < src.size and src[i] == r:
            out[k] = values[i]
    return out


@njit(cache=True)
def predict_sweeps(indptr, indices, data, c, z, red, tol, width, sweeps):
    """The predictor of :func:`crowdfv.congestion.lcp.predict`, in place on ``z`` (``max(z0, 0)``).

    The band: rows within ``width`` (>= 1) neighbours of both a row with ``z > 0`` and one
    with ``z = 0``, and the over-full rows (``c < -tol``) with ``z = 0``; then ``sweeps`` projected
    Gauss-Seidel sweeps over the band, red rows first (rows of one colour do not couple).
    """
    # the band is the rows within width - 1 neighbours of the interface (the rows with a neighbour
    # on the other side of z > 0): a row is within width of a row on each side if and only if
    # the shortest path between them crosses the interface that close to it
    n = c.size
    mark = np.zeros(n, np.bool_)
    band = np.empty(n, np.uint64)
    nb = 0
    for i in range(_u(n) if width >= 1 else _u(0)):
        inside = z[i] > 0.0
        for q in range(_u(indptr[i]), _u(indptr[i + _1])):
            if (z[_u(indices[q])] > 0.0) != inside:
                mark[i] = True
                band[nb] = i
                nb += 1
                break
    start = 0
    for _ in range(width - 1):  # breadth first, one ring per pass
        stop = nb
        for k in range(start, stop):
            i = band[k]
            for q in range(_u(indptr[i]), _u(indptr[i + _1])):
                j = _u(indices[q])
                if not mark[j]:
                    mark[j] = True
                    band[nb] = j
                    nb += 1
        start = stop
    for i in range(_u(n)):  # the over-full rows outside the set
        if not mark[i] and c[i] < -tol and z[i] <= 0.0:
            band[nb] = i
            nb += 1
    band = np.sort(band[:nb])
    diag = np.zeros(n)
    for k in range(nb):
        i = band[k]
        for q in range(_u(indptr[i]), _u(indptr[i + _1])):
            if _u(indices[q]) == i:
                diag[i] += data[q]
    for _ in range(sweeps):
        for colour in (True, False):
            for k in range(nb):
                i = band[k]
                if red[i] == colour and diag[i] > 0.0:
                    w = c[i]
                    for q in range(_u(indptr[i]), _u(indptr[i + _1])):
                        w += data[q] * z[_u(indices[q])]
                    z[i] = max(0.0, z[i] - w / diag[i])
    return z
