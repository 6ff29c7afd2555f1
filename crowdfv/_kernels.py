"""Compiled kernels of the projection's bookkeeping (numba): the working set's operator read off
the floor's stencil, a merge of sorted row lists, the predictor's projected Gauss-Seidel sweeps.

Plain functions on arrays, each the compiled twin of a few numpy/scipy lines that cost 3-10 ms
per step at 10^6 cells (``crowdfv bench perf``); the callers use them above
:data:`crowdfv.congestion.AMG_ROWS` rows only, so small problems never compile them.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def principal_csr(DG, EG, NG, WG, gpos, jj, ii):
    """The CSR arrays ``(indptr, indices, data)`` of the floor operator (stencil ``DG, EG, NG``
    on a frame of width ``WG``) restricted to the rows at frame positions ``gpos`` (grid
    positions ``jj, ii``, in grid order: then every row's columns come sorted, south, west,
    itself, east, north)."""
    n = jj.size
    oy, ox = jj.min(), ii.min()
    H = jj.max() - oy + 3
    W = ii.max() - ox + 3
    index = np.full(H * W, -1, np.int64)
    loc = np.empty(n, np.int64)
    for r in range(n):
        loc[r] = (jj[r] - oy + 1) * W + ii[r] - ox + 1
        index[loc[r]] = r
    indptr = np.zeros(n + 1, np.int64)
    for r in range(n):
        p, g = loc[r], gpos[r]
        k = 1
        if index[p - W] >= 0 and NG[g - WG] != 0.0:
            k += 1
        if index[p - 1] >= 0 and EG[g - 1] != 0.0:
            k += 1
        if index[p + 1] >= 0 and EG[g] != 0.0:
            k += 1
        if index[p + W] >= 0 and NG[g] != 0.0:
            k += 1
        indptr[r + 1] = indptr[r] + k
    indices = np.empty(indptr[n], np.int64)
    data = np.empty(indptr[n])
    for r in range(n):
        p, g = loc[r], gpos[r]
        q = indptr[r]
        for nb, c in ((p - W, NG[g - WG]), (p - 1, EG[g - 1]), (p, DG[g]), (p + 1, EG[g]), (p + W, NG[g])):
            j = index[nb]
            if j >= 0 and (c != 0.0 or nb == p):
                indices[q] = j
                data[q] = c
                q += 1
    return indptr, indices, data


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
    """The predictor of :func:`crowdfv.congestion.predict`, in place on ``z`` (``max(z0, 0)``).

    The band: rows within ``width`` neighbours of both a row with ``z > 0`` and one with
    ``z = 0``, and the over-full rows (``c < -tol``) with ``z = 0``; then ``sweeps`` projected
    Gauss-Seidel sweeps over the band, red rows first (rows of one colour do not couple).
    """
    n = c.size
    near_in = np.zeros(n, np.bool_)
    near_out = np.zeros(n, np.bool_)
    for i in range(n):
        near_in[i] = z[i] > 0.0
        near_out[i] = not near_in[i]
    nxt_in = np.empty(n, np.bool_)
    nxt_out = np.empty(n, np.bool_)
    for _ in range(width):
        for i in range(n):
            a = False
            b = False
            for q in range(indptr[i], indptr[i + 1]):
                j = indices[q]
                a |= near_in[j]
                b |= near_out[j]
            nxt_in[i] = a
            nxt_out[i] = b
        near_in[:] = nxt_in
        near_out[:] = nxt_out
    band = np.empty(n, np.int64)
    nb = 0
    for i in range(n):
        if (near_in[i] and near_out[i]) or (c[i] < -tol and z[i] <= 0.0):
            band[nb] = i
            nb += 1
    diag = np.zeros(n)
    for k in range(nb):
        i = band[k]
        for q in range(indptr[i], indptr[i + 1]):
            if indices[q] == i:
                diag[i] += data[q]
    for _ in range(sweeps):
        for colour in (True, False):
            for k in range(nb):
                i = band[k]
                if red[i] == colour and diag[i] > 0.0:
                    w = c[i]
                    for q in range(indptr[i], indptr[i + 1]):
                        w += data[q] * z[indices[q]]
                    z[i] = max(0.0, z[i] - w / diag[i])
    return z
