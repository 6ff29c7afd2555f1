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

A hierarchy is moved to another set of rows in place (:func:`update_level`,
:func:`update_coarse`): a row's share of the Galerkin product ``P^T A P``
depends only on the stencils and prolongation rows around it, so only the
shares next to rows whose stencil changed are taken out (with the old
operator) and put back (with the new one).

One compiled call runs a V-cycle, one a whole preconditioned CG solve, with
no Python call per level or per iteration. The level kernels are inlined
into their callers (numba IR), which pass the flags ``nine`` as literals: a
run-time flag inside these loops made them 5-7 times slower. These are plain
kernels on arrays; the class that builds and owns a hierarchy is
:class:`crowdfv.congestion.multigrid.GeometricSA`.
"""

from __future__ import annotations

import numpy as np
from .._jit import U1 as _1
from .._jit import njit
from .._jit import unsigned as _u  # (positions of the loops that should be vectorised)


@njit(cache=True)
def fine_level(indptr, indices, data, jj, ii):
    """Level 0 from a CSR matrix whose rows sit at grid positions ``(jj, ii)``.

    Returns ``(H, W, oy, ox, pos, D, E, N, ok)``: ``pos[r]`` the padded
    position of row ``r``; ``ok`` False unless the matrix is a symmetric
    5-point stencil.
    """
    n = jj.size
    oy, ox, H, W = 0, 0, 2, 2
    if n:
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
        if E[p] != Wv[p + 1] or N[p] != S[p + W]:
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
def _tables():
    """Index tables of :func:`coarsen` on the 3 x 3 block slots ``(du + 1) * 3 + dv + 1``.

    ``comb[jb, s]``: the slot, relative to a row's block, of prolongation slot ``s`` of a
    neighbour whose block sits at ``jb`` (-1: out of reach, never for 3 x 3 blocks);
    ``pairs_t[s, :pairs_n[s]]`` / ``pairs_u[...]``: for a prolongation slot ``s`` of the row,
    the slots ``t`` of ``A P`` that fall on the upper half of the coarse stencil row of
    block ``s``, and that half's index (0 centre, 1 east, 2 north, 3 north-east, 4 north-west).
    """
    comb = np.full((9, 9), -1, np.int64)
    for jb in range(9):
        for s in range(9):
            du = jb // 3 - 1 + s // 3 - 1
            dv = jb % 3 - 1 + s % 3 - 1
            if -1 <= du <= 1 and -1 <= dv <= 1:
                comb[jb, s] = (du + 1) * 3 + dv + 1
    pairs_n = np.zeros(9, np.int64)
    pairs_t = np.zeros((9, 9), np.int64)
    pairs_u = np.zeros((9, 9), np.int64)
    for a in range(9):
        for b in range(9):
            du = b // 3 - a // 3
            dv = b % 3 - a % 3
            u = -1
            if du == 0 and dv == 0:
                u = 0
            elif du == 0 and dv == 1:
                u = 1
            elif du == 1 and dv == 0:
                u = 2
            elif du == 1 and dv == 1:
                u = 3
            elif du == 1 and dv == -1:
                u = 4
            if u >= 0:
                pairs_t[a, pairs_n[a]] = b
                pairs_u[a, pairs_n[a]] = u
                pairs_n[a] += 1
    return comb, pairs_n, pairs_t, pairs_u


@njit(cache=True, inline="always")
def _stencil_row(D, E, N, NE, NW, p, W, a):
    """The 3 x 3 stencil of position ``p`` into ``a`` (slot ``3 (dy + 1) + dx + 1``)."""
    a[4] = D[p]
    a[5] = E[p]
    a[3] = E[p - 1]
    a[7] = N[p]
    a[1] = N[p - W]
    a[8] = NE[p]
    a[0] = NE[p - W - 1]
    a[6] = NW[p]
    a[2] = NW[p - W + 1]


@njit(cache=True, inline="always")
def _prolongation_row(D, DINV, E, N, NE, NW, p, y, x, W, by, bx, omega, a, w, pn, ps, pw):
    """Row ``p`` of ``P = (I - omega D^-1 A) P0``: its nonzeros (at most 4: the blocks around a
    corner) as slots of the 3 x 3 blocks around its own block."""
    if DINV[p] == 0.0:
        pn[p] = 0
        return
    _stencil_row(D, E, N, NE, NW, p, W, a)
    w[:] = 0.0
    w[4] = 1.0
    sc = omega * DINV[p]
    for q in range(9):
        if a[q] != 0.0:
            w[(by[y + q // 3 - 1] - by[y] + 1) * 3 + bx[x + q % 3 - 1] - bx[x] + 1] -= sc * a[q]
    k = 0
    for q in range(9):
        if w[q] != 0.0:
            ps[p, k] = q
            pw[p, k] = w[q]
            k += 1
    pn[p] = k


@njit(cache=True, inline="always")
def _galerkin_row(D, E, N, NE, NW, p, y, x, W, by, bx, cW, pn, ps, pw, comb, pairs_n, pairs_t, pairs_u, a, ap,
                  sign, full):
    """Add ``sign`` times row ``p``'s share ``P[p]^T (A P)[p]`` to the upper half of the coarse stencil."""
    _stencil_row(D, E, N, NE, NW, p, W, a)
    _galerkin_share(a, p, y, x, W, by, bx, cW, pn, ps, pw, comb, pairs_n, pairs_t, pairs_u, ap, sign, full)


@njit(cache=True, inline="always")
def _galerkin_share(a, p, y, x, W, by, bx, cW, pn, ps, pw, comb, pairs_n, pairs_t, pairs_u, ap, sign, full):
    """:func:`_galerkin_row` with row ``p``'s stencil given in ``a``."""
    ap[:] = 0.0
    for q in range(9):
        aq = a[q]
        if aq != 0.0:
            j = p + (q // 3 - 1) * W + q % 3 - 1
            jb = (by[y + q // 3 - 1] - by[y] + 1) * 3 + bx[x + q % 3 - 1] - bx[x] + 1
            for t in range(pn[j]):
                ap[comb[jb, ps[j, t]]] += aq * pw[j, t]
    base = by[y] * cW + bx[x]
    for s in range(pn[p]):
        os = ps[p, s]
        ci = base + (os // 3 - 1) * cW + os % 3 - 1
        f = sign * pw[p, s]
        for m in range(pairs_n[os]):
            full[pairs_u[os, m], ci] += f * ap[pairs_t[os, m]]


@njit(cache=True)
def coarsen(D, DINV, E, N, NE, NW, H, W, by, bx, cH, cW, omega):
    """The Galerkin coarse operator ``P^T A P`` of smoothed aggregation on the blocks of
    ``by``/``bx``.

    Returns ``(full, rows, pn, ps, pw)``: ``full[0:5]`` the coarse centre, east, north,
    north-east and north-west couplings, ``rows`` the coarse rows (blocks holding a row),
    and the prolongation (:func:`_prolongation_row`; :func:`update_coarse` starts from it).
    Two passes over the rows: the prolongation, then per row ``p`` the row of ``A P`` (9 block
    slots: a fine cell two cells away from ``p`` lies in a block next to ``p``'s, for 3 x 3
    blocks) times ``P``'s row, into the upper half (the lower half is the other block's row).
    """
    comb, pairs_n, pairs_t, pairs_u = _tables()
    pn = np.zeros(H * W, np.int8)
    ps = np.empty((H * W, 4), np.int8)
    pw = np.empty((H * W, 4))
    a = np.zeros(9)
    w = np.zeros(9)
    ap = np.zeros(9)
    for y in range(1, H - 1):
        for x in range(1, W - 1):
            _prolongation_row(D, DINV, E, N, NE, NW, y * W + x, y, x, W, by, bx, omega, a, w, pn, ps, pw)
    full = np.zeros((5, cH * cW))
    for y in range(1, H - 1):
        for x in range(1, W - 1):
            p = y * W + x
            if DINV[p] != 0.0:
                _galerkin_row(D, E, N, NE, NW, p, y, x, W, by, bx, cW, pn, ps, pw, comb, pairs_n, pairs_t, pairs_u,
                              a, ap, 1.0, full)
    return full, _coarse_rows(full, cH, cW), pn, ps, pw


@njit(cache=True, inline="always")
def _global(p, W, oy, ox, WG, goy, gox):
    """The position in the floor's frame (width ``WG``, origin ``goy, gox``) of frame position ``p``."""
    return (p // W + oy - goy) * WG + p % W + ox - gox


@njit(cache=True, inline="always")
def _masked_row(mask, DG, EG, NG, WG, g, p, W, a):
    """The stencil of frame position ``p`` of the floor operator restricted to ``mask``."""
    a[:] = 0.0
    if mask[p]:
        a[4] = DG[g]
        if mask[p + 1]:
            a[5] = EG[g]
        if mask[p - 1]:
            a[3] = EG[g - 1]
        if mask[p + W]:
            a[7] = NG[g]
        if mask[p - W]:
            a[1] = NG[g - WG]


@njit(cache=True)
def masked_level(mask, DG, EG, NG, WG, goy, gox, H, W, oy, ox, D, DINV, E, N):
    """Level 0 (``D, DINV, E, N``, written in place) of the floor operator restricted to the
    rows of ``mask`` (a frame ``H x W`` at ``oy, ox`` inside the floor's frame)."""
    a = np.zeros(9)
    for p in range(H * W):
        D[p] = E[p] = N[p] = DINV[p] = 0.0
    for y in range(1, H - 1):
        for x in range(1, W - 1):
            p = y * W + x
            if mask[p]:
                _masked_row(mask, DG, EG, NG, WG, _global(p, W, oy, ox, WG, goy, gox), p, W, a)
                D[p] = a[4]
                E[p] = a[5]
                N[p] = a[7]
                DINV[p] = 1.0 / a[4] if a[4] > 0.0 else 0.0


@njit(cache=True)
def mask_changes(old, new):
    """The positions where the masks ``old`` and ``new`` differ, in frame order."""
    n = 0
    for p in range(_u(old.size)):  # (vectorised)
        n += old[p] != new[p]
    out = np.empty(n, np.int64)
    k = 0
    for p in range(_u(old.size)):
        if old[p] != new[p]:
            out[k] = p
            k += 1
    return out


@njit(cache=True, inline="always")
def _interior(p, H, W):
    y = p // W
    x = p - y * W
    return 1 <= y <= H - 2 and 1 <= x <= W - 2


@njit(cache=True)
def _around(seeds, H, W, reach, mark):
    """The interior positions within the ``reach`` box (1: 3 x 3, 0: the 5-point cross) of the
    positions ``seeds``, each once, in frame order (``mark``: a False frame mask, left set)."""
    out = np.empty(9 * seeds.size, np.int64)
    m = 0
    for d in seeds:
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                if reach == 0 and dy != 0 and dx != 0:
                    continue
                q = d + dy * W + dx
                if 0 <= q < H * W and not mark[q] and _interior(q, H, W):
                    mark[q] = True
                    out[m] = q
                    m += 1
    return np.sort(out[:m])


@njit(cache=True)
def update_level(old, new, diff, DG, EG, NG, WG, goy, gox, H, W, oy, ox, D, DINV, E, N, by, bx, cH, cW, omega,
                 full, pn, ps, pw, limit):
    """Move level 0 (``D, DINV, E, N``) and the level-1 Galerkin product (``full``, with the
    prolongation ``pn, ps, pw``) from the rows of mask ``old`` to those of ``new``, in place;
    ``diff``: the positions where the masks differ (:func:`mask_changes`).

    Only rows whose stencil changed get a new prolongation row, only rows next to them a new
    share of ``full`` (the old share out, read off ``old``; the new one in), and a block left
    without rows is set to exactly 0 with every coupling to it. The work is proportional to
    the changed rows, not to the frame. Returns the coarse rows, or -1 (and changes nothing)
    if more than ``limit`` rows changed.
    """
    comb, pairs_n, pairs_t, pairs_u = _tables()
    HW = H * W
    clist = _around(diff, H, W, 0, np.zeros(HW, np.bool_))  # rows whose 5-point stencil changed
    count = clist.size
    if count > limit:
        return -1
    tlist = _around(clist, H, W, 1, np.zeros(HW, np.bool_))  # rows whose share of full changes
    nt = tlist.size
    a = np.zeros(9)
    w = np.zeros(9)
    ap = np.zeros(9)
    Z = np.zeros(HW)  # (the 5-point level's north-east and north-west couplings)
    for t in range(nt):
        p = tlist[t]
        if old[p]:
            _masked_row(old, DG, EG, NG, WG, _global(p, W, oy, ox, WG, goy, gox), p, W, a)
            _galerkin_share(a, p, p // W, p % W, W, by, bx, cW, pn, ps, pw, comb, pairs_n, pairs_t, pairs_u, ap,
                            -1.0, full)
    for t in range(count):
        p = clist[t]
        _masked_row(new, DG, EG, NG, WG, _global(p, W, oy, ox, WG, goy, gox), p, W, a)
        D[p] = a[4]
        E[p] = a[5]
        N[p] = a[7]
        DINV[p] = 1.0 / a[4] if a[4] > 0.0 else 0.0
    for t in range(count):
        p = clist[t]
        _prolongation_row(D, DINV, E, N, Z, Z, p, p // W, p % W, W, by, bx, omega, a, w, pn, ps, pw)
    for t in range(nt):
        p = tlist[t]
        if new[p]:
            _masked_row(new, DG, EG, NG, WG, _global(p, W, oy, ox, WG, goy, gox), p, W, a)
            _galerkin_share(a, p, p // W, p % W, W, by, bx, cW, pn, ps, pw, comb, pairs_n, pairs_t, pairs_u, ap,
                            1.0, full)
    # a block that lost its last row: exactly 0, with every coupling to it
    for t in range(count):
        p = clist[t]
        if old[p] and not new[p]:
            _clear_if_empty(new, p, H, W, by, bx, cW, full)
    return _coarse_rows(full, cH, cW)


@njit(cache=True, inline="always")
def _clear_if_empty(has, p, H, W, by, bx, cW, full):
    """Set the coarse row of ``p``'s block (and every coupling to it) to exactly 0 if no position
    of the block is in ``has`` (a mask, or an array whose positive entries are the rows)."""
    y0, x0 = p // W, p % W
    cy, cx = by[y0], bx[x0]
    for y in range(max(y0 - 2, 1), min(y0 + 3, H - 1)):
        for x in range(max(x0 - 2, 1), min(x0 + 3, W - 1)):
            if by[y] == cy and bx[x] == cx and has[y * W + x] > 0:
                return
    c = cy * cW + cx
    full[0, c] = full[1, c] = full[2, c] = full[3, c] = full[4, c] = 0.0
    full[1, c - 1] = 0.0
    full[2, c - cW] = 0.0
    full[3, c - cW - 1] = 0.0
    full[4, c - cW + 1] = 0.0


@njit(cache=True)
def _coarse_rows(full, cH, cW):
    rows = 0
    for c in range(cW, cH * cW - cW):
        if full[0, c] > 0.0:
            rows += 1
    return rows


@njit(cache=True)
def runs(D, H, W, gap):
    """Per padded row, its runs: the stretches of positions holding a row (``D > 0``) that every
    level kernel sweeps, and nothing else (a packed zone fills its runs, not its box or its rows'
    spans: two queues on one frame row are two runs, the empty floor between them is skipped).

    Returns ``(ptr, lo, hi)``: the runs of padded row ``y`` are ``lo[u] .. hi[u]`` (positions in
    the row, both included) for ``u`` in ``ptr[y] .. ptr[y + 1] - 1``. Holes of at most ``gap``
    positions do not end a run (sweeping through them costs less than a new run; a hole has
    ``D = 0`` and no couplings, so the kernels leave it at 0). The ghost ring holds no run.
    """
    ptr = np.zeros(H + 1, np.int64)
    lo = np.empty(H * (W // 2 + 1), np.int64)  # (at most one run per two positions of a frame row)
    hi = np.empty_like(lo)
    n = 0
    for y in range(1, H - 1):
        last = -gap - 2
        for x in range(1, W - 1):
            if D[y * W + x] > 0.0:
                if x - last - 1 > gap:
                    lo[n] = x
                    n += 1
                hi[n - 1] = x
                last = x
        ptr[y + 1] = n
    ptr[H] = n
    lo, hi = lo[:n].copy(), hi[:n].copy()
    return ptr, lo, hi


@njit(cache=True)
def frame_rows(DG, gpos, gjj, gii, rows, H, W, oy, ox, check):
    """The frame mask and frame positions of ``rows`` (of a stencil with diagonal ``DG``, padded
    positions ``gpos`` and grid positions ``gjj, gii``) in the frame ``H x W`` at ``oy, ox``.

    Returns ``(diagonal, inside, mask, pos)``: ``diagonal`` False if ``check`` and a row has no
    positive diagonal, ``inside`` False if a row lies outside the frame's interior (then ``mask`` and
    ``pos`` are incomplete).
    """
    mask = np.zeros(H * W, np.bool_)
    pos = np.empty(rows.size, np.int64)
    diagonal = True
    inside = True
    for k in range(_u(rows.size)):
        r = _u(rows[k])
        if check:
            diagonal &= DG[_u(gpos[r])] > 0.0
        y, x = gjj[r] - oy + 1, gii[r] - ox + 1
        if 1 <= y <= H - 2 and 1 <= x <= W - 2:
            q = y * W + x
            pos[k] = q
            mask[_u(q)] = True
        else:
            inside = False
    return diagonal, inside, mask, pos


@njit(cache=True, inline="always")
def _upper_at(E, N, NE, NW, x, p, W, nine):
    """The couplings of ``p`` to its east and northern neighbours, applied to ``x`` (``p``, ``W`` unsigned)."""
    acc = E[p] * x[p + _1] + N[p] * x[p + W]
    if nine:
        acc += NE[p] * x[p + W + _1] + NW[p] * x[p + W - _1]
    return acc


@njit(cache=True, inline="always")
def _lower_at(E, N, NE, NW, x, p, W, nine):
    """The couplings of ``p`` to its west and southern neighbours, applied to ``x`` (``p``, ``W`` unsigned)."""
    acc = E[p - _1] * x[p - _1] + N[p - W] * x[p - W]
    if nine:
        acc += NE[p - W - _1] * x[p - W - _1] + NW[p - W + _1] * x[p - W + _1]
    return acc


@njit(cache=True, inline="always")
def _down(k, OFF, H, W, OFFY, OFFX, BY, BX, RPTR, XLO, XHI, omega, D, DINV, E, N, NE, NW, X, B, R, T, nine):
    """Level ``k`` of the V-cycle on the way down, in one sweep over its rows.

    Row ``y``: a forward Gauss-Seidel sweep from 0; row ``y - 1``: its residual (after a
    sweep from 0 only the couplings to the east and north remain: ``r = -A_upper x``) and
    ``T = D^-1 r``; row ``y - 2``: its share of the coarse right-hand side
    ``P^T r = P0^T (r - omega A T)`` (into ``R``, then summed per block). Each row is swept on
    its runs (:func:`runs`) only.
    """
    s, h, w = OFF[k], H[k], W[k]
    cs, cw = OFF[k + 1], W[k + 1]
    oy = OFFY[k]
    uw = _u(w)
    B[cs:cs + H[k + 1] * cw] = 0.0
    for y in range(1, h + 1):
        if y <= h - 2:
            # from 0: the east and northern neighbours are still 0 when row p is swept, so only
            # the west and southern couplings enter (and stale values there are never read)
            base = _u(s + y * w)
            for u in range(RPTR[oy + y], RPTR[oy + y + 1]):
                left = 0.0
                lo, hi = base + _u(XLO[u]), base + _u(XHI[u])
                e_left = E[lo - _1]
                for p in range(lo, hi + _1):
                    # (B - S x - e x_west) / d as t - (e / d) x_west: one multiply-add on the
                    # sweep's chain of dependencies, the rest computed beside it
                    acc = B[p] - N[p - uw] * X[p - uw]
                    if nine:
                        acc -= NE[p - uw - _1] * X[p - uw - _1] + NW[p - uw + _1] * X[p - uw + _1]
                    left = acc * DINV[p] - (e_left * DINV[p]) * left
                    X[p] = left
                    e_left = E[p]
        r = y - 1
        if 1 <= r <= h - 2:
            base = _u(s + r * w)
            for u in range(RPTR[oy + r], RPTR[oy + r + 1]):
                for p in range(base + _u(XLO[u]), base + _u(XHI[u]) + _1):
                    res = -_upper_at(E, N, NE, NW, X, p, uw, nine)
                    R[p] = res
                    T[p] = res * DINV[p]
        c = y - 2
        if 1 <= c <= h - 2:
            base = _u(s + c * w)
            crow = cs + BY[oy + c] * cw
            for u in range(RPTR[oy + c], RPTR[oy + c + 1]):
                lo, hi = base + _u(XLO[u]), base + _u(XHI[u])
                for p in range(lo, hi + _1):  # R's last use: it takes the share
                    at = (D[p] * T[p] + _upper_at(E, N, NE, NW, T, p, uw, nine)
                          + _lower_at(E, N, NE, NW, T, p, uw, nine))
                    R[p] = R[p] - omega * at
                block = -1
                acc = 0.0
                for x in range(XLO[u], XHI[u] + 1):  # (summed per block in a register, added once)
                    share = R[base + _u(x)]
                    bk = BX[OFFX[k] + x]
                    if bk != block:
                        if block >= 0:
                            B[crow + block] += acc
                        block = bk
                        acc = share
                    else:
                        acc += share
                if block >= 0:
                    B[crow + block] += acc


@njit(cache=True, inline="always")
def _up(k, OFF, H, W, OFFY, OFFX, BY, BX, RPTR, XLO, XHI, omega, D, DINV, E, N, NE, NW, X, B, T, nine):
    """Level ``k`` of the V-cycle on the way up, in one sweep over its rows (top to bottom).

    Row ``y - 2``: the coarse correction injected, ``T = P0 x_coarse``; row ``y - 1``:
    ``x += (I - omega D^-1 A) T``; row ``y``: a backward Gauss-Seidel sweep. Returns
    ``sum(B x)`` over the level (CG's next ``r . s`` on level 0).
    """
    s, h, w = OFF[k], H[k], W[k]
    cs, cw = OFF[k + 1], W[k + 1]
    oy = OFFY[k]
    uw = _u(w)
    dot = 0.0
    for y in range(h, 0, -1):  # y = h, h-1: only the injection and the correction run
        i = y - 2
        if 1 <= i <= h - 2:
            base = _u(s + i * w)
            crow = cs + BY[oy + i] * cw
            for u in range(RPTR[oy + i], RPTR[oy + i + 1]):
                for x in range(XLO[u], XHI[u] + 1):
                    p = base + _u(x)
                    T[p] = X[crow + BX[OFFX[k] + x]] if DINV[p] != 0.0 else 0.0
        c = y - 1
        if 1 <= c <= h - 2:
            base = _u(s + c * w)
            for u in range(RPTR[oy + c], RPTR[oy + c + 1]):
                for p in range(base + _u(XLO[u]), base + _u(XHI[u]) + _1):
                    at = (D[p] * T[p] + _upper_at(E, N, NE, NW, T, p, uw, nine)
                          + _lower_at(E, N, NE, NW, T, p, uw, nine))
                    X[p] += T[p] - omega * DINV[p] * at
        if y <= h - 2:
            base = _u(s + y * w)
            for u in range(RPTR[oy + y + 1] - 1, RPTR[oy + y] - 1, -1):
                lo, hi = base + _u(XLO[u]), base + _u(XHI[u])
                right = X[hi + _1]
                p = hi
                while p >= lo:  # (unsigned: no range down to lo - 1)
                    acc = B[p] - E[p - _1] * X[p - _1] - N[p] * X[p + uw] - N[p - uw] * X[p - uw]
                    if nine:
                        acc -= (NE[p] * X[p + uw + _1] + NE[p - uw - _1] * X[p - uw - _1]
                                + NW[p] * X[p + uw - _1] + NW[p - uw + _1] * X[p - uw + _1])
                    right = acc * DINV[p] - (E[p] * DINV[p]) * right  # (as in the forward sweep)
                    X[p] = right
                    dot += B[p] * right
                    p -= _1
    return dot


@njit(cache=True)
def _vcycle(L, OFF, H, W, OFFY, OFFX, BY, BX, RPTR, XLO, XHI, omega, D, DINV, E, N, NE, NW, cpos, cinv, X, B, R,
            T):
    """V-cycle on the right-hand side in ``B`` (level 0, 0 off the rows); the result in ``X``.
    Returns ``sum(B x)`` on level 0.

    Positions outside the rows' runs are never written: a position that is not a row is only
    ever read through couplings that are exactly 0.
    """
    for k in range(L - 1):
        if k == 0:  # the floor operator: 5-point
            _down(k, OFF, H, W, OFFY, OFFX, BY, BX, RPTR, XLO, XHI, omega, D, DINV, E, N, NE, NW, X, B, R, T,
                  False)
        else:
            _down(k, OFF, H, W, OFFY, OFFX, BY, BX, RPTR, XLO, XHI, omega, D, DINV, E, N, NE, NW, X, B, R, T,
                  True)
    s = OFF[L - 1]
    m = cpos.size
    dot = 0.0
    for i in range(m):  # the coarsest level: dense (cinv is symmetric; row i read contiguously)
        acc = 0.0
        for j in range(m):
            acc += cinv[i, j] * B[s + cpos[j]]
        X[s + cpos[i]] = acc
        dot += B[s + cpos[i]] * acc
    for k in range(L - 2, -1, -1):
        if k == 0:
            dot = _up(k, OFF, H, W, OFFY, OFFX, BY, BX, RPTR, XLO, XHI, omega, D, DINV, E, N, NE, NW, X, B, T,
                      False)
        else:
            _up(k, OFF, H, W, OFFY, OFFX, BY, BX, RPTR, XLO, XHI, omega, D, DINV, E, N, NE, NW, X, B, T, True)
    return dot


@njit(cache=True)
def vcycle(L, OFF, H, W, OFFY, OFFX, BY, BX, RPTR, XLO, XHI, omega, D, DINV, E, N, NE, NW, cpos, cinv, pos, r):
    """One V-cycle applied to the row vector ``r`` (a new float64 array)."""
    X = np.zeros(OFF[L], D.dtype)
    B = np.zeros(OFF[L], D.dtype)
    R = np.zeros(OFF[L], D.dtype)
    T = np.zeros(OFF[L], D.dtype)
    for i in range(pos.size):
        B[pos[i]] = r[i]
    _vcycle(L, OFF, H, W, OFFY, OFFX, BY, BX, RPTR, XLO, XHI, omega, D, DINV, E, N, NE, NW, cpos, cinv, X, B, R, T)
    out = np.empty(pos.size)
    for i in range(pos.size):
        out[i] = X[pos[i]]
    return out


@njit(cache=True)
def pcg(L, OFF, H, W, OFFY, OFFX, BY, BX, RPTR, XLO, XHI, omega, D, DINV, E, N, NE, NW, cpos, cinv, pos,
        b, x, atol, maxiter, work):
    """CG on the level-0 operator preconditioned by the V-cycle, in place on the row vector
    ``x``, to ``max|b - A x| <= atol``.
    Returns the iterations (``maxiter`` if not reached, -1 if the residual is not finite).

    Two sweeps per iteration besides the V-cycle: ``p = s + beta p`` fused with ``q = A p``
    (one row behind) and ``p . q``; then ``x += alpha p``, ``r -= alpha q`` and ``max|r|``.
    ``r . s`` comes from the V-cycle's last sweep. Every sweep runs on the rows' runs only;
    on a run, the element-wise part and the reductions (summed in the same order) are separate
    loops, so that the first is vectorised.

    ``work``: 7 arrays of at least ``OFF[L]`` zeros, or the ones of the last solve on the same
    frame (kept to save their allocation): a position that is not a row is only ever read
    through couplings that are exactly 0, and every run position is written before it is
    read, so their old values (finite, from a solve that returned ``its >= 0``) change
    nothing, except level 0 of the right-hand side ``B``, cleared on the runs here.
    """
    w = W[0]
    h = H[0]
    uw = _u(w)
    X, B, R, T, xg, pg, qg = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    for y in range(1, h - 1):
        for u in range(RPTR[y], RPTR[y + 1]):
            for p in range(_u(y * w + XLO[u]), _u(y * w + XHI[u]) + _1):
                B[p] = 0.0
    for i in range(pos.size):
        xg[pos[i]] = x[i]
        B[pos[i]] = b[i]
    rmax = 0.0
    finite = True
    for y in range(1, h - 1):  # the residual, in B (level 0 of B is the V-cycle's input, never written by it)
        for u in range(RPTR[y], RPTR[y + 1]):
            lo, hi = _u(y * w + XLO[u]), _u(y * w + XHI[u])
            for p in range(lo, hi + _1):
                B[p] = B[p] - (D[p] * xg[p] + _upper_at(E, N, NE, NW, xg, p, uw, False)
                               + _lower_at(E, N, NE, NW, xg, p, uw, False))
            for p in range(lo, hi + _1):
                r = B[p]
                rmax = max(rmax, abs(r))
                finite &= r == r
    its = -1
    if finite and rmax < np.inf:
        its = 0
        if rmax > atol:
            rs = _vcycle(L, OFF, H, W, OFFY, OFFX, BY, BX, RPTR, XLO, XHI, omega, D, DINV, E, N, NE, NW, cpos, cinv,
                         X, B, R, T)
            beta = 0.0
            its = maxiter
            for it in range(1, maxiter + 1):
                pq = 0.0
                for y in range(1, h):  # p on row y, q = A p on row y - 1
                    if y <= h - 2:
                        for u in range(RPTR[y], RPTR[y + 1]):
                            for p in range(_u(y * w + XLO[u]), _u(y * w + XHI[u]) + _1):
                                pg[p] = X[p] + beta * pg[p]
                    c = y - 1
                    if c >= 1:
                        for u in range(RPTR[c], RPTR[c + 1]):
                            lo, hi = _u(c * w + XLO[u]), _u(c * w + XHI[u])
                            for p in range(lo, hi + _1):
                                qg[p] = (D[p] * pg[p] + _upper_at(E, N, NE, NW, pg, p, uw, False)
                                         + _lower_at(E, N, NE, NW, pg, p, uw, False))
                            for p in range(lo, hi + _1):
                                pq += pg[p] * qg[p]
                alpha = rs / pq
                rmax = 0.0
                finite = alpha == alpha
                for y in range(1, h - 1):
                    for u in range(RPTR[y], RPTR[y + 1]):
                        lo, hi = _u(y * w + XLO[u]), _u(y * w + XHI[u])
                        for p in range(lo, hi + _1):
                            xg[p] += alpha * pg[p]
                            B[p] = B[p] - alpha * qg[p]
                        for p in range(lo, hi + _1):
                            r = B[p]
                            rmax = max(rmax, abs(r))
                            finite &= r == r
                if not finite or rmax == np.inf:
                    its = -1
                    break
                if rmax <= atol:
                    its = it
                    break
                rs_new = _vcycle(L, OFF, H, W, OFFY, OFFX, BY, BX, RPTR, XLO, XHI, omega, D, DINV, E, N, NE, NW,
                                 cpos, cinv, X, B, R, T)
                beta = rs_new / rs
                rs = rs_new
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


@njit(cache=True)
def update_coarse(D0, E0, N0, NE0, NW0, D1, DINV1, E1, N1, NE1, NW1, H, W, by, bx, cH, cW, omega, full, pn, ps,
                  pw):
    """Move the Galerkin product of a level (``full``, with its prolongation ``pn, ps, pw``) from
    the operator ``(D0 ... NW0)`` to ``(D1 ... NW1)`` on the same frame, in place, like
    :func:`update_level`: new prolongation rows where a row's stencil changed, new shares next
    to them, exact zeros for blocks left without rows. Returns the coarse rows."""
    comb, pairs_n, pairs_t, pairs_u = _tables()
    HW = H * W
    # the rows whose stencil reads an entry that changed, then those whose stencil did change
    ne = 0
    for q in range(HW):
        ne += D0[q] != D1[q] or E0[q] != E1[q] or N0[q] != N1[q] or NE0[q] != NE1[q] or NW0[q] != NW1[q]
    entries = np.empty(ne, np.int64)
    k = 0
    for q in range(HW):
        if D0[q] != D1[q] or E0[q] != E1[q] or N0[q] != N1[q] or NE0[q] != NE1[q] or NW0[q] != NW1[q]:
            entries[k] = q
            k += 1
    near = _around(entries, H, W, 1, np.zeros(HW, np.bool_))
    a0 = np.zeros(9)
    a1 = np.zeros(9)
    clist = np.empty(near.size, np.int64)
    count = 0
    for p in near:
        _stencil_row(D0, E0, N0, NE0, NW0, p, W, a0)
        _stencil_row(D1, E1, N1, NE1, NW1, p, W, a1)
        for q in range(9):
            if a0[q] != a1[q]:
                clist[count] = p
                count += 1
                break
    clist = clist[:count]
    tlist = _around(clist, H, W, 1, np.zeros(HW, np.bool_))
    w = np.zeros(9)
    ap = np.zeros(9)
    for p in tlist:
        if D0[p] > 0.0:
            _stencil_row(D0, E0, N0, NE0, NW0, p, W, a0)
            _galerkin_share(a0, p, p // W, p % W, W, by, bx, cW, pn, ps, pw, comb, pairs_n, pairs_t, pairs_u, ap,
                            -1.0, full)
    for p in clist:
        _prolongation_row(D1, DINV1, E1, N1, NE1, NW1, p, p // W, p % W, W, by, bx, omega, a1, w, pn, ps, pw)
    for p in tlist:
        if D1[p] > 0.0:
            _stencil_row(D1, E1, N1, NE1, NW1, p, W, a1)
            _galerkin_share(a1, p, p // W, p % W, W, by, bx, cW, pn, ps, pw, comb, pairs_n, pairs_t, pairs_u, ap, 1.0,
                            full)
    for p in clist:
        if D0[p] > 0.0 and not D1[p] > 0.0:
            _clear_if_empty(D1, p, H, W, by, bx, cW, full)
    return _coarse_rows(full, cH, cW)
