"""Compiled kernels of the geometric smoothed-aggregation multigrid (numba).

Every level of the hierarchy lives on a padded rectangle of grid positions
(the bounding box of its rows plus one ring of ghosts), flattened row-major:
level ``k`` holds ``H[k] x W[k]`` positions from ``OFF[k]``; position ``p``
has neighbours ``p +- 1`` (east/west) and ``p +- W[k]`` (north/south). The
operator is a symmetric stencil stored by its upper half: ``D`` the diagonal,
``E[p] = A(p, p+1)``, ``N[p] = A(p, p+W)``, ``NE[p] = A(p, p+W+1)``,
``NW[p] = A(p, p+W-1)``. A position that is not a row has ``D = DINV = 0``
and no couplings, so every kernel leaves it at 0 without a mask.

The floor operator is a 5-point stencil (``NE = NW = 0`` on level 0).
Aggregation by 3 x 3 blocks with one damped-Jacobi smoothing of the
prolongation keeps every coarse Galerkin operator a 9-point stencil: a fine
cell's prolongation reaches only the blocks next to its own, and two blocks
two apart share no coupled pair of fine cells. The prolongation is never
stored: ``P = (I - omega D^-1 A) P0`` and ``P^T = P0^T (I - omega A D^-1)``
are applied as one stencil product plus a block injection / block sum
(``BY[OFFY[k] + y]``, ``BX[OFFX[k] + x]``: the padded coarse row / column of
fine row ``y`` / column ``x``).

One compiled call runs a V-cycle, one a whole preconditioned CG solve, with
no Python call per level or per iteration. The level kernels are inlined
into their callers (numba IR), which pass the flags ``nine`` as literals: a
run-time flag inside these loops made them 5-7 times slower. These are plain
kernels on arrays; the class that builds and owns a hierarchy is
:class:`crowdfv.congestion.GeometricSA`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def fine_level(indptr, indices, data, jj, ii):
    """Level 0 from a CSR matrix whose rows sit at grid positions ``(jj, ii)``.

    Returns ``(H, W, oy, ox, pos, D, E, N, ok)``: ``pos[r]`` the padded
    position of row ``r``; ``ok`` False unless the matrix is a symmetric
    5-point stencil with a positive diagonal.
    """
    n = jj.size
    oy, ox = jj.min(), ii.min()
    H = jj.max() - oy + 3
    W = ii.max() - ox + 3
    pos = np.empty(n, np.int64)
    for r in range(n):
        pos[r] = (jj[r] - oy + 1) * W + ii[r] - ox + 1
    D = np.zeros(H * W)
    E = np.zeros(H * W)
    N = np.zeros(H * W)
    Wv = np.zeros(H * W)  # west and south couplings, to check symmetry
    S = np.zeros(H * W)
    ok = True
    for r in range(n):
        p = pos[r]
        for q in range(indptr[r], indptr[r + 1]):
            d = pos[indices[q]] - p
            if d == 0:
                D[p] += data[q]
            elif d == 1:
                E[p] += data[q]
            elif d == -1:
                Wv[p] += data[q]
            elif d == W:
                N[p] += data[q]
            elif d == -W:
                S[p] += data[q]
            else:
                ok = False
    for r in range(n):
        p = pos[r]
        if not D[p] > 0.0 or E[p] != Wv[p + 1] or N[p] != S[p + W]:
            ok = False
    return H, W, oy, ox, pos, D, E, N, ok


@njit(cache=True)
def block_tables(H, W, oy, ox, block):
    """Coarse geometry of a level: ``(cH, cW, coy, cox, by, bx)`` with ``by[y]``/``bx[x]``
    the padded coarse row/column of padded fine row ``y``/column ``x`` (ghosts: 0)."""
    coy, cox = oy // block, ox // block
    cH = (oy + H - 3) // block - coy + 3
    cW = (ox + W - 3) // block - cox + 3
    by = np.zeros(H, np.int64)
    bx = np.zeros(W, np.int64)
    for y in range(1, H - 1):
        by[y] = (oy + y - 1) // block - coy + 1
    for x in range(1, W - 1):
        bx[x] = (ox + x - 1) // block - cox + 1
    return cH, cW, coy, cox, by, bx


@njit(cache=True)
def coarsen(D, DINV, E, N, NE, NW, H, W, by, bx, cH, cW, omega):
    """The Galerkin coarse operator ``P^T A P`` of smoothed aggregation on the blocks of
    ``by``/``bx``: ``(cD, cE, cN, cNE, cNW, rows, ok)``, ``rows`` the coarse rows (blocks
    holding a row), ``ok`` False if a coarse coupling falls outside the 9-point stencil."""
    # the prolongation's nonzeros per fine position (at most 4 blocks): coarse position, weight
    pn = np.zeros(H * W, np.int64)
    pc = np.empty((H * W, 4), np.int64)
    pw = np.empty((H * W, 4))
    a = np.zeros((3, 3))
    w = np.zeros((3, 3))
    for y in range(1, H - 1):
        for x in range(1, W - 1):
            p = y * W + x
            if DINV[p] == 0.0:
                continue
            a[1, 1] = D[p]
            a[1, 2] = E[p]
            a[1, 0] = E[p - 1]
            a[2, 1] = N[p]
            a[0, 1] = N[p - W]
            a[2, 2] = NE[p]
            a[0, 0] = NE[p - W - 1]
            a[2, 0] = NW[p]
            a[0, 2] = NW[p - W + 1]
            w[:, :] = 0.0
            w[1, 1] = 1.0
            for dy in range(3):
                u = by[y + dy - 1] - by[y] + 1
                for dx in range(3):
                    if a[dy, dx] != 0.0:
                        w[u, bx[x + dx - 1] - bx[x] + 1] -= omega * DINV[p] * a[dy, dx]
            k = 0
            for u in range(3):
                for v in range(3):
                    if w[u, v] != 0.0:
                        pc[p, k] = (by[y] + u - 1) * cW + bx[x] + v - 1
                        pw[p, k] = w[u, v]
                        k += 1
            pn[p] = k
    full = np.zeros((5, cH * cW))  # centre, east, north, north-east, north-west
    ok = True
    offsets = np.array([-W - 1, -W, -W + 1, -1, 0, 1, W - 1, W, W + 1])
    for y in range(1, H - 1):
        for x in range(1, W - 1):
            p = y * W + x
            if DINV[p] == 0.0:
                continue
            a[1, 1] = D[p]
            a[1, 2] = E[p]
            a[1, 0] = E[p - 1]
            a[2, 1] = N[p]
            a[0, 1] = N[p - W]
            a[2, 2] = NE[p]
            a[0, 0] = NE[p - W - 1]
            a[2, 0] = NW[p]
            a[0, 2] = NW[p - W + 1]
            for q in range(9):
                aij = a[q // 3, q % 3]
                if aij == 0.0:
                    continue
                j = p + offsets[q]
                for s in range(pn[p]):
                    ci = pc[p, s]
                    f = pw[p, s] * aij
                    for t in range(pn[j]):
                        rel = pc[j, t] - ci
                        g = f * pw[j, t]
                        if rel == 0:
                            full[0, ci] += g
                        elif rel == 1:
                            full[1, ci] += g
                        elif rel == cW:
                            full[2, ci] += g
                        elif rel == cW + 1:
                            full[3, ci] += g
                        elif rel == cW - 1:
                            full[4, ci] += g
                        elif not (rel == -1 or rel == -cW or rel == -cW - 1 or rel == -cW + 1):
                            ok = False  # (the lower half is the other block's row)
    rows = 0
    for c in range(cH * cW):
        if full[0, c] > 0.0:
            rows += 1
    return full[0].copy(), full[1].copy(), full[2].copy(), full[3].copy(), full[4].copy(), rows, ok


@njit(cache=True, inline="always")
def _apply_at(D, E, N, NE, NW, x, p, W, nine):
    acc = D[p] * x[p] + E[p] * x[p + 1] + E[p - 1] * x[p - 1] + N[p] * x[p + W] + N[p - W] * x[p - W]
    if nine:
        acc += (NE[p] * x[p + W + 1] + NE[p - W - 1] * x[p - W - 1]
                + NW[p] * x[p + W - 1] + NW[p - W + 1] * x[p - W + 1])
    return acc


@njit(cache=True, inline="always")
def _sweep_forward(DINV, E, N, NE, NW, x, b, s, H, W, nine):
    """Lexicographic Gauss-Seidel over the level at ``s``, the west neighbour kept in a register."""
    for y in range(1, H - 1):
        base = s + y * W
        left = 0.0
        for i in range(1, W - 1):
            p = base + i
            acc = b[p] - E[p] * x[p + 1] - E[p - 1] * left - N[p] * x[p + W] - N[p - W] * x[p - W]
            if nine:
                acc -= (NE[p] * x[p + W + 1] + NE[p - W - 1] * x[p - W - 1]
                        + NW[p] * x[p + W - 1] + NW[p - W + 1] * x[p - W + 1])
            left = acc * DINV[p]
            x[p] = left


@njit(cache=True, inline="always")
def _sweep_backward(DINV, E, N, NE, NW, x, b, s, H, W, nine):
    """The same sweep in reverse order (the adjoint of the forward sweep)."""
    for y in range(H - 2, 0, -1):
        base = s + y * W
        right = 0.0
        for i in range(W - 2, 0, -1):
            p = base + i
            acc = b[p] - E[p] * right - E[p - 1] * x[p - 1] - N[p] * x[p + W] - N[p - W] * x[p - W]
            if nine:
                acc -= (NE[p] * x[p + W + 1] + NE[p - W - 1] * x[p - W - 1]
                        + NW[p] * x[p + W - 1] + NW[p - W + 1] * x[p - W + 1])
            right = acc * DINV[p]
            x[p] = right


@njit(cache=True, inline="always")
def _down(k, OFF, H, W, OFFY, OFFX, BY, BX, omega, D, DINV, E, N, NE, NW, X, B, R, T, nine):
    """Pre-smoothing on level ``k`` from 0 and the restriction of its residual to level ``k + 1``."""
    s, h, w = OFF[k], H[k], W[k]
    cs, cw = OFF[k + 1], W[k + 1]
    X[s:s + h * w] = 0.0
    _sweep_forward(DINV, E, N, NE, NW, X, B, s, h, w, nine)
    for p in range(s + w, s + (h - 1) * w):  # r = b - A x, T = D^-1 r
        R[p] = B[p] - _apply_at(D, E, N, NE, NW, X, p, w, nine)
        T[p] = R[p] * DINV[p]
    B[cs:cs + H[k + 1] * cw] = 0.0
    for y in range(1, h - 1):  # B_coarse = P^T r = P0^T (r - omega A T); 0 off the rows
        crow = cs + BY[OFFY[k] + y] * cw
        base = s + y * w
        for x in range(1, w - 1):
            p = base + x
            B[crow + BX[OFFX[k] + x]] += R[p] - omega * _apply_at(D, E, N, NE, NW, T, p, w, nine)


@njit(cache=True, inline="always")
def _up(k, OFF, H, W, OFFY, OFFX, BY, BX, omega, D, DINV, E, N, NE, NW, X, B, T, nine):
    """The coarse correction ``X += P X_coarse`` on level ``k`` and the post-smoothing."""
    s, h, w = OFF[k], H[k], W[k]
    cs, cw = OFF[k + 1], W[k + 1]
    for y in range(1, h - 1):  # T = P0 x_coarse on the rows
        crow = cs + BY[OFFY[k] + y] * cw
        base = s + y * w
        for x in range(1, w - 1):
            p = base + x
            T[p] = X[crow + BX[OFFX[k] + x]] if DINV[p] != 0.0 else 0.0
    for p in range(s + w, s + (h - 1) * w):  # x += (I - omega D^-1 A) T
        X[p] += T[p] - omega * DINV[p] * _apply_at(D, E, N, NE, NW, T, p, w, nine)
    _sweep_backward(DINV, E, N, NE, NW, X, B, s, h, w, nine)


@njit(cache=True)
def _vcycle(L, OFF, H, W, OFFY, OFFX, BY, BX, omega, D, DINV, E, N, NE, NW, cpos, cinv, X, B, R, T):
    """V-cycle on the right-hand side in ``B`` (level 0, 0 off the rows); the result in ``X``."""
    for k in range(L - 1):
        if k == 0:  # the floor operator: 5-point
            _down(k, OFF, H, W, OFFY, OFFX, BY, BX, omega, D, DINV, E, N, NE, NW, X, B, R, T, False)
        else:
            _down(k, OFF, H, W, OFFY, OFFX, BY, BX, omega, D, DINV, E, N, NE, NW, X, B, R, T, True)
    s = OFF[L - 1]
    m = cpos.size
    X[s:OFF[L]] = 0.0
    for i in range(m):  # the coarsest level: dense (cinv is symmetric; row i read contiguously)
        acc = 0.0
        for j in range(m):
            acc += cinv[i, j] * B[s + cpos[j]]
        X[s + cpos[i]] = acc
    for k in range(L - 2, -1, -1):
        if k == 0:
            _up(k, OFF, H, W, OFFY, OFFX, BY, BX, omega, D, DINV, E, N, NE, NW, X, B, T, False)
        else:
            _up(k, OFF, H, W, OFFY, OFFX, BY, BX, omega, D, DINV, E, N, NE, NW, X, B, T, True)


@njit(cache=True)
def vcycle(L, OFF, H, W, OFFY, OFFX, BY, BX, omega, D, DINV, E, N, NE, NW, cpos, cinv, pos, r):
    """One V-cycle applied to the row vector ``r`` (a new float64 array)."""
    X = np.zeros(OFF[L], D.dtype)
    B = np.zeros(OFF[L], D.dtype)
    R = np.zeros(OFF[L], D.dtype)
    T = np.zeros(OFF[L], D.dtype)
    for i in range(pos.size):
        B[pos[i]] = r[i]
    _vcycle(L, OFF, H, W, OFFY, OFFX, BY, BX, omega, D, DINV, E, N, NE, NW, cpos, cinv, X, B, R, T)
    out = np.empty(pos.size)
    for i in range(pos.size):
        out[i] = X[pos[i]]
    return out


@njit(cache=True)
def pcg(L, OFF, H, W, OFFY, OFFX, BY, BX, omega, D, DINV, E, N, NE, NW, cpos, cinv, pos, D0, E0, N0,
        b, x, atol, maxiter):
    """CG on the level-0 operator ``(D0, E0, N0)`` (float64) preconditioned by the V-cycle (in
    the precision of ``D``), in place on the row vector ``x``, to ``max|b - A x| <= atol``.
    Returns the iterations (``maxiter`` if not reached, -1 if the residual is not finite)."""
    n0 = OFF[1]
    w = W[0]
    X = np.zeros(OFF[L], D.dtype)
    B = np.zeros(OFF[L], D.dtype)
    R = np.zeros(OFF[L], D.dtype)
    T = np.zeros(OFF[L], D.dtype)
    xg = np.zeros(n0)
    rg = np.zeros(n0)
    pg = np.zeros(n0)
    qg = np.zeros(n0)
    for i in range(pos.size):
        xg[pos[i]] = x[i]
        rg[pos[i]] = b[i]
    rmax = 0.0
    finite = True
    for p in range(w, n0 - w):
        rg[p] -= _apply_at(D0, E0, N0, E0, N0, xg, p, w, False)
        rmax = max(rmax, abs(rg[p]))
        finite &= rg[p] == rg[p]
    its = -1
    if finite and rmax < np.inf:
        its = 0
        if rmax > atol:
            B[:n0] = rg
            _vcycle(L, OFF, H, W, OFFY, OFFX, BY, BX, omega, D, DINV, E, N, NE, NW, cpos, cinv, X, B, R, T)
            rs = 0.0
            for p in range(n0):
                pg[p] = X[p]
                rs += rg[p] * X[p]
            its = maxiter
            for it in range(1, maxiter + 1):
                pq = 0.0
                for p in range(w, n0 - w):
                    q = _apply_at(D0, E0, N0, E0, N0, pg, p, w, False)
                    qg[p] = q
                    pq += pg[p] * q
                alpha = rs / pq
                rmax = 0.0
                finite = alpha == alpha
                for p in range(w, n0 - w):
                    xg[p] += alpha * pg[p]
                    rg[p] -= alpha * qg[p]
                    rmax = max(rmax, abs(rg[p]))
                    finite &= rg[p] == rg[p]
                if not finite or rmax == np.inf:
                    its = -1
                    break
                if rmax <= atol:
                    its = it
                    break
                B[:n0] = rg
                _vcycle(L, OFF, H, W, OFFY, OFFX, BY, BX, omega, D, DINV, E, N, NE, NW, cpos, cinv, X, B, R, T)
                rs_new = 0.0
                for p in range(n0):
                    rs_new += rg[p] * X[p]
                beta = rs_new / rs
                rs = rs_new
                for p in range(n0):
                    pg[p] = X[p] + beta * pg[p]
    for i in range(pos.size):
        x[i] = xg[pos[i]]
    return its


@njit(cache=True)
def coarsest(D, E, N, NE, NW, H, W):
    """The coarsest level as a dense matrix over its rows, and the rows' padded positions."""
    m = 0
    for p in range(H * W):
        if D[p] > 0.0:
            m += 1
    cpos = np.empty(m, np.int64)
    index = np.full(H * W, -1, np.int64)
    m = 0
    for p in range(H * W):
        if D[p] > 0.0:
            cpos[m] = p
            index[p] = m
            m += 1
    A = np.zeros((m, m))
    for i in range(m):
        p = cpos[i]
        A[i, i] = D[p]
        for q, c in ((p + 1, E[p]), (p + W, N[p]), (p + W + 1, NE[p]), (p + W - 1, NW[p])):
            if c != 0.0:
                j = index[q]
                A[i, j] += c
                A[j, i] += c
    return cpos, A
