"""The MUSCL-Hancock step in numpy, for any limiter.

The step of :func:`crowdfv.transport.make_muscl` for the limiters without a compiled kernel
(``superbee``, a limiter of the user's own), and the reference that the compiled kernels of
:mod:`crowdfv.transport._kernels` reproduce bit for bit (tested). It runs by blocks of rows whose
temporaries stay in cache; the coefficients that depend on the velocities and masks only are cached
per velocity array (see :func:`crowdfv.transport.make_muscl`).
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict

import numpy as np

from .limiters import limiter_kernel

__all__ = ["numpy_hancock"]


#: cells per block of rows: the temporaries of a block stay in the L2 cache
_BLOCK_CELLS = 1 << 15
_CACHE_SIZE = 2


class _Geometry:
    """What a MUSCL-Hancock step needs of ``(ux, uy, open_x, open_y)``, and of ``dt, h`` (:meth:`step`).

    All arrays are laid out with ``W = nx + 2`` columns: a ghost column either
    side of the grid's, so that every x-neighbour is a neighbour in the flat
    (row-major) array and the x-direction operations work on contiguous 1-D
    views. Cell arrays have ``ny + 2`` rows (row ``j`` of the grid at ``j +
    1``); x-face arrays hold at flat index ``k`` the face between flat cells
    ``k`` and ``k + 1`` (zero at the ghost faces); the y-face mask has ``ny +
    3`` rows (face ``k`` at ``k + 1``). Padding is what a cell outside the
    grid would have: no velocity, no open face.
    """

    def __init__(self, ux, uy, open_x, open_y):
        ux, uy = np.asarray(ux, dtype=float), np.asarray(uy, dtype=float)
        ny, nx = ux.shape[0], uy.shape[1]
        if ux.shape != (ny, nx + 1) or uy.shape != (ny + 1, nx):
            raise ValueError(f"face velocities of shapes {ux.shape} and {uy.shape} do not fit one grid")
        W = nx + 2
        self.shape = (ny, nx)
        self.width = W
        self.block = max(4, min(ny, _BLOCK_CELLS // W))
        u, v = ux[:, 1:-1], uy[1:-1, :]  # boundary faces carry nothing
        self.up, self.um = np.zeros((ny, W)), np.zeros((ny, W))
        self.up[:, 1:nx] = np.maximum(u, 0.0)
        self.um[:, 1:nx] = np.minimum(u, 0.0)
        self.vp, self.vm = np.zeros((ny + 1, W)), np.zeros((ny + 1, W))
        self.vp[1:-1, 1:-1] = np.maximum(v, 0.0)
        self.vm[1:-1, 1:-1] = np.minimum(v, 0.0)
        # half the open masks: the masked half differences give zero slopes at closed faces
        self.mxh = np.zeros((ny + 2, W))
        self.mxh[1:-1, 1:nx] = 0.5 * np.asarray(open_x, dtype=bool)[:, 1:-1]
        self.myh = np.zeros((ny + 3, W))
        self.myh[2:-2, 1:-1] = 0.5 * np.asarray(open_y, dtype=bool)[1:-1, :]
        self._last = None

    def step(self, dt, h):
        """The coefficients of a step ``dt`` on cells of side ``h`` (the last one is kept)."""
        key = (float(dt), float(h))
        last = self._last
        if last is not None and last[0] == key:
            return last[1]
        st = _Step(self, dt / h)
        self._last = (key, st)
        return st


class _Step:
    """The cell coefficients of :class:`_Geometry` that depend on ``dt / h`` too."""

    def __init__(self, g, lam):
        ny, nx = g.shape
        u = np.zeros((ny, nx + 1))
        u[:, 1:-1] = (g.up + g.um)[:, 1:nx]
        v = np.zeros((ny + 1, nx))
        v[1:-1, :] = (g.vp + g.vm)[1:-1, 1:-1]
        self.lam = lam

        def padded(a, fill):
            out = np.full((ny + 2, g.width), fill)
            out[1:-1, 1:-1] = a
            return out

        # predictor q = rho - dt/2 div(u rho_reconstructed) = c0 rho - bx sx - by sy (s: half slopes)
        c0 = 1.0 - 0.5 * lam * (u[:, 1:] - u[:, :-1] + v[1:, :] - v[:-1, :])
        self.c0 = padded(c0, 1.0)
        self.bx = padded(0.5 * lam * (u[:, 1:] + u[:, :-1]), 0.0)
        self.by = padded(0.5 * lam * (v[1:, :] + v[:-1, :]), 0.0)
        # the half step of a uniform density multiplies it by c0: the bounds of the face values follow
        self.grow = padded(np.maximum(c0, 1.0), 1.0)
        self.shrink = padded(np.clip(c0, 0.0, 1.0), 1.0)
        # positivity cap of the face values: kappa rho with kappa = 1 / (dt/h * outflow speeds)
        # (at most 1e12: a cell without outflow is nobody's upwind cell)
        sigma = lam * (np.maximum(u[:, 1:], 0.0) - np.minimum(u[:, :-1], 0.0)
                       + np.maximum(v[1:, :], 0.0) - np.minimum(v[:-1, :], 0.0))
        self.kap = padded(1.0 / np.maximum(sigma, 1e-12), 2.0)


_cache = OrderedDict()  # key -> (weak references to the arrays, _Geometry)
_cache_lock = threading.Lock()
_dead = []  # keys whose arrays were freed (appended by weak-reference callbacks, purged under the lock)


def _geometry(ux, uy, open_x, open_y):
    """The cached :class:`_Geometry`: keyed on the identity of the arrays (checked by weak references)."""
    arrays = (ux, uy, open_x, open_y)
    key = tuple(id(a) for a in arrays)
    with _cache_lock:
        while _dead:
            _cache.pop(_dead.pop(), None)
        hit = _cache.get(key)
        if hit is not None and all(r() is a for r, a in zip(hit[0], arrays)):
            _cache.move_to_end(key)
            return hit[1]
    geo = _Geometry(ux, uy, open_x, open_y)
    try:
        refs = tuple(weakref.ref(a, lambda _r, key=key: _dead.append(key)) for a in arrays)
    except TypeError:  # not weak-referenceable (not an ndarray): no caching
        return geo
    with _cache_lock:
        _cache[key] = (refs, geo)
        _cache.move_to_end(key)
        while len(_cache) > _CACHE_SIZE:
            _cache.popitem(last=False)
    return geo


class _Workspace:
    """Per-thread flat buffers of one block of ``rows`` grid rows, ``W`` columns with the ghosts."""

    def __init__(self, rows, W):
        ext = (rows + 2) * W  # the block and one row either side
        self.rw = np.zeros((rows + 4) * W)
        self.dx = np.zeros(ext + 1)
        self.dy = np.zeros((rows + 3) * W)
        for name in ("sx", "sy", "q", "lo", "hi", "t1", "t2"):
            setattr(self, name, np.zeros(ext))
        self.fx = np.zeros(rows * W + 1)
        self.fy = np.zeros((rows + 1) * W)
        self.o = np.zeros(rows * W)


_local = threading.local()


def _workspace(rows, W):
    spaces = getattr(_local, "spaces", None)
    if spaces is None:
        spaces = _local.spaces = OrderedDict()
    ws = spaces.get((rows, W))
    if ws is None:
        ws = spaces[(rows, W)] = _Workspace(rows, W)
        while len(spaces) > 2:
            spaces.popitem(last=False)
    return ws


def _hancock_step(rho, g, c, kernel):
    """One MUSCL-Hancock step of ``rho`` (geometry ``g``, step coefficients ``c``), block of rows by block.

    Flat views: ``W`` apart is the next row, 1 apart the next column (see :class:`_Geometry`).
    """
    ny, nx = rho.shape
    if (ny, nx) != g.shape:
        raise ValueError(f"rho of shape {rho.shape} on faces of a {g.shape} grid")
    rho = np.asarray(rho, dtype=float)
    out = np.empty((ny, nx))
    B, W = g.block, g.width
    ws = _workspace(B, W)
    mxh, myh, up, um, vp, vm = (a.ravel() for a in (g.mxh, g.myh, g.up, g.um, g.vp, g.vm))
    c0, bx, by, grow, shrink, kap = (a.ravel() for a in (c.c0, c.bx, c.by, c.grow, c.shrink, c.kap))
    mn, mx, add, sub, mul = np.minimum, np.maximum, np.add, np.subtract, np.multiply
    for j0 in range(0, ny, B):
        j1 = min(j0 + B, ny)
        R = j1 - j0
        RW, EW = R * W, (R + 2) * W  # the block rows, and the extended rows j0 - 1 .. j1
        # rows j0 - 2 .. j1 + 1 of rho, the edge rows and columns repeated outside the grid
        rw = ws.rw[:(R + 4) * W]
        rw2 = rw.reshape(R + 4, W)
        a, b = max(j0 - 2, 0), min(j1 + 2, ny)
        rw2[a - j0 + 2:b - j0 + 2, 1:-1] = rho[a:b]
        if j0 < 2:
            rw2[:2 - j0, 1:-1] = rho[0]
        if j1 + 2 > ny:
            rw2[b - j0 + 2:, 1:-1] = rho[ny - 1]
        rw2[:, 0] = rw2[:, 1]
        rw2[:, -1] = rw2[:, -2]
        r = rw[W:W + EW]  # the extended rows
        cells = slice(j0 * W, j0 * W + EW)  # the extended rows in the padded cell arrays
        # half differences across faces, 0 across closed faces, then the limited half slopes
        dx = ws.dx[:EW + 1]
        dx[EW] = 0.0
        d = dx[1:EW]
        sub(r[1:], r[:-1], out=d)
        mul(d, mxh[j0 * W:j0 * W + EW - 1], out=d)
        sx, sy, t1, t2 = ws.sx[:EW], ws.sy[:EW], ws.t1[:EW], ws.t2[:EW]
        kernel(dx[:-1], dx[1:], sx, t1, t2)
        dy = ws.dy[:EW + W]
        sub(rw[W:], rw[:-W], out=dy)
        mul(dy, myh[j0 * W:j0 * W + EW + W], out=dy)
        kernel(dy[:-W], dy[W:], sy, t1, t2)
        # the predictor: the reconstruction advanced half a step, q +- s are the face values
        q = ws.q[:EW]
        mul(c0[cells], r, out=q)
        mul(bx[cells], sx, out=t1)
        sub(q, t1, out=q)
        mul(by[cells], sy, out=t1)
        sub(q, t1, out=q)
        # bounds of the face values: the cell and its four neighbours (times the compression), kappa rho
        lo, hi = ws.lo[:EW], ws.hi[:EW]
        for ext, op in ((lo, mn), (hi, mx)):
            op(r[:-1], r[1:], out=ext[:-1])
            ext[-1] = r[-1]
            op(ext[1:], r[:-1], out=ext[1:])
            op(ext, rw[:EW], out=ext)
            op(ext, rw[2 * W:2 * W + EW], out=ext)
        mul(lo, shrink[cells], out=lo)
        mul(hi, grow[cells], out=hi)
        mul(kap[cells], r, out=t1)
        mn(hi, t1, out=hi)
        # x-faces of the block rows: upwind face value of the left (u > 0) or right cell
        i = slice(W, W + RW)
        eR, eL = t1[i], t2[i]
        add(q[i], sx[i], out=eR)
        mx(eR, lo[i], out=eR)
        mn(eR, hi[i], out=eR)
        sub(q[i], sx[i], out=eL)
        mx(eL, lo[i], out=eL)
        mn(eL, hi[i], out=eL)
        fx = ws.fx[:RW + 1]
        fx[RW] = 0.0
        f = fx[1:RW]
        faces = slice(j0 * W, j0 * W + RW - 1)
        mul(up[faces], eR[:-1], out=f)
        eL = eL[1:]
        mul(um[faces], eL, out=eL)
        add(f, eL, out=f)
        # y-faces j0 .. j1: top face value of the cell below, bottom face value of the cell above
        eT, eB = t1[:RW + W], t2[W:]
        add(q[:RW + W], sy[:RW + W], out=eT)
        mx(eT, lo[:RW + W], out=eT)
        mn(eT, hi[:RW + W], out=eT)
        sub(q[W:], sy[W:], out=eB)
        mx(eB, lo[W:], out=eB)
        mn(eB, hi[W:], out=eB)
        fy = ws.fy[:RW + W]
        faces = slice(j0 * W, j0 * W + RW + W)
        mul(vp[faces], eT, out=fy)
        mul(vm[faces], eB, out=eB)
        add(fy, eB, out=fy)
        # the conservative update
        o = ws.o[:RW]
        sub(fx[1:], fx[:-1], out=o)
        add(o, fy[W:], out=o)
        sub(o, fy[:-W], out=o)
        mul(o, -c.lam, out=o)
        add(o.reshape(R, W)[:, 1:-1], rho[j0:j1], out=out[j0:j1])
    return out


#: limiters with a compiled MUSCL-Hancock kernel (the same values as the numpy step, bit for bit)


def numpy_hancock(limiter):
    """The numpy MUSCL-Hancock scheme of any ``limiter``: blocks of rows, coefficients cached.

    The scheme of the limiters without a compiled kernel, and the reference of the compiled ones.
    """
    kernel = limiter_kernel(limiter)

    def scheme(rho, ux, uy, dt, h, *, open_x, open_y):
        g = _geometry(ux, uy, open_x, open_y)
        return _hancock_step(rho, g, g.step(dt, h), kernel)

    return scheme
