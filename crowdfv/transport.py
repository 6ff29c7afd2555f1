"""Free transport: conservative finite-volume fluxes on the grid's faces.

Kernels are plain functions. A *transport scheme* has the signature::

    scheme(rho, ux, uy, dt, h, *, open_x, open_y) -> rho_star

with ``rho`` the cell densities ``(ny, nx)``, ``ux`` / ``uy`` the normal
velocities on x-faces ``(ny, nx + 1)`` and y-faces ``(ny + 1, nx)``, and
``open_x`` / ``open_y`` boolean masks of the faces between two floor cells
(where a second-order reconstruction may look across). Every scheme is
conservative: the density change of a cell is the sum of its face fluxes,
so mass moves, never appears. Faces with zero velocity (walls) carry
nothing.

Two schemes: :func:`upwind` (first order, forward Euler) and ``muscl``
(:func:`make_muscl`: limited linear reconstruction, second order in space
and time in one stage, the MUSCL-Hancock predictor). Both run as compiled
kernels (numba, :mod:`crowdfv._transport_kernels`; ``muscl`` with the
limiters :func:`minmod`, :func:`mc` and :func:`vanleer`), which take any real
arrays of the right shapes and return a new float64 array.

A *slope limiter* has the signature ``limiter(a, b) -> slope`` with ``a``
the backward and ``b`` the forward difference.

Examples
--------
>>> import numpy as np
>>> rho = np.array([[1.0, 0.0, 0.0]])
>>> ux = np.array([[0.0, 1.0, 1.0, 0.0]]); uy = np.zeros((2, 3))
>>> op = np.zeros((1, 4), bool); op[0, 1:3] = True
>>> upwind(rho, ux, uy, 0.5, 1.0, open_x=op, open_y=np.zeros((2, 3), bool))
array([[0.5, 0.5, 0. ]])
"""

from __future__ import annotations

import enum
import threading
import weakref
from collections import OrderedDict

import numpy as np

from . import _transport_kernels as _tk

__all__ = [
    "divergence",
    "upwind_fluxes",
    "upwind",
    "muscl",
    "make_muscl",
    "Integrator",
    "minmod",
    "vanleer",
    "mc",
    "superbee",
    "LIMITERS",
    "stable_dt",
]


# ---------------------------------------------------------------------------
# limiters: slope(a, b), a = backward difference, b = forward difference
# ---------------------------------------------------------------------------
def minmod(a, b):
    """Minmod slope: the smaller difference when both have the same sign, else 0.

    >>> minmod(np.array([1.0, -1.0, 2.0]), np.array([2.0, 1.0, 0.5]))
    array([1. , 0. , 0.5])
    """
    return np.where(a * b > 0, np.sign(a) * np.minimum(np.abs(a), np.abs(b)), 0.0)


def vanleer(a, b):
    """Van Leer's harmonic-mean slope ``2ab / (a + b)`` when ``ab > 0``, else 0.

    >>> vanleer(np.array([1.0, 1.0]), np.array([1.0, -1.0]))
    array([1., 0.])
    """
    ab = a * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(ab > 0, 2.0 * ab / (a + b), 0.0)
    return s


def mc(a, b):
    """Monotonised-central slope ``minmod((a + b) / 2, 2a, 2b)``.

    >>> mc(np.array([1.0]), np.array([3.0]))
    array([2.])
    """
    return minmod(0.5 * (a + b), 2.0 * minmod(a, b))


def superbee(a, b):
    """Roe's superbee slope ``maxmod(minmod(2a, b), minmod(a, 2b))``.

    >>> superbee(np.array([1.0]), np.array([3.0]))
    array([2.])
    """
    s1 = minmod(2.0 * a, b)
    s2 = minmod(a, 2.0 * b)
    return np.where(np.abs(s1) > np.abs(s2), s1, s2)


#: limiter functions by the name a scene gives them (``[run] limiter``)
LIMITERS = {"minmod": minmod, "vanleer": vanleer, "mc": mc, "superbee": superbee}


# ---------------------------------------------------------------------------
# fluxes
# ---------------------------------------------------------------------------
def divergence(fx, fy, h):
    """Cell divergence of face fluxes: (sum out - sum in) / h.

    >>> divergence(np.array([[0.0, 1.0]]), np.zeros((2, 1)), 0.5)
    array([[2.]])
    """
    return (fx[:, 1:] - fx[:, :-1] + fy[1:, :] - fy[:-1, :]) / h


def upwind_fluxes(rho, ux, uy):
    """First-order upwind fluxes ``u * rho_upwind`` on x-faces and y-faces.

    Boundary faces (first and last column of ``ux``, row of ``uy``) must carry
    zero velocity; they then carry zero flux.
    """
    ny, nx = rho.shape
    fx = np.zeros((ny, nx + 1))
    u = ux[:, 1:-1]
    fx[:, 1:-1] = np.maximum(u, 0.0) * rho[:, :-1] + np.minimum(u, 0.0) * rho[:, 1:]
    fy = np.zeros((ny + 1, nx))
    v = uy[1:-1, :]
    fy[1:-1, :] = np.maximum(v, 0.0) * rho[:-1, :] + np.minimum(v, 0.0) * rho[1:, :]
    return fx, fy


def _real(a, name):
    """``a`` as a C-contiguous float64 array (a copy unless it is one); TypeError unless real numbers."""
    a = np.asarray(a)
    if a.dtype.kind not in "biuf":
        raise TypeError(f"{name} must hold real numbers, not {a.dtype}")
    return np.ascontiguousarray(a, dtype=np.float64)


def _grid_arrays(rho, ux, uy, open_x=None, open_y=None):
    """The arguments of a compiled kernel: float64 (bool masks) C-contiguous arrays of one grid's shapes.

    ValueError if the shapes do not fit ``rho (ny, nx)``, ``ux`` and ``open_x (ny, nx + 1)``,
    ``uy`` and ``open_y (ny + 1, nx)`` (the kernels do not check bounds).
    """
    rho, ux, uy = _real(rho, "rho"), _real(ux, "ux"), _real(uy, "uy")
    if rho.ndim != 2:
        raise ValueError(f"rho must be a 2-D array (ny, nx), not of shape {rho.shape}")
    ny, nx = rho.shape
    if ux.shape != (ny, nx + 1) or uy.shape != (ny + 1, nx):
        raise ValueError(f"face velocities of shapes {ux.shape} and {uy.shape} do not fit a grid of {rho.shape} cells")
    masks = []
    for name, m, shape in (("open_x", open_x, ux.shape), ("open_y", open_y, uy.shape)):
        if m is not None:
            m = np.ascontiguousarray(m, dtype=bool)
            if m.shape != shape:
                raise ValueError(f"{name} of shape {m.shape} on faces of shape {shape}")
        masks.append(m)
    return rho, ux, uy, *masks


def upwind(rho, ux, uy, dt, h, *, open_x=None, open_y=None):
    """One forward-Euler step of first-order upwind transport (positive for ``stable_dt``).

    Compiled (:func:`crowdfv._transport_kernels.upwind_step`): bit for bit
    ``rho - dt * divergence(*upwind_fluxes(rho, ux, uy), h)``. The masks are not used.
    """
    rho, ux, uy, _, _ = _grid_arrays(rho, ux, uy)
    return _tk.upwind_step(rho, ux, uy, float(dt), float(h), np.empty(rho.shape))


def _limited_slopes(rho, open_faces, limiter, axis):
    """Limited slope of every cell along ``axis``; 0 where a neighbour face is closed.

    ``open_faces`` is the face mask along ``axis`` (shape of the face array). Only
    interior cells can have both neighbours; the differences are views, not copies.
    """
    d = np.diff(rho, axis=axis)  # differences across interior faces
    s = np.zeros_like(rho)
    if axis == 1:
        inner = limiter(d[:, :-1], d[:, 1:])
        both = open_faces[:, 1:-2] & open_faces[:, 2:-1]
        s[:, 1:-1] = np.where(both, inner, 0.0)
    else:
        inner = limiter(d[:-1, :], d[1:, :])
        both = open_faces[1:-2, :] & open_faces[2:-1, :]
        s[1:-1, :] = np.where(both, inner, 0.0)
    return s


def muscl_fluxes(rho, ux, uy, *, open_x, open_y, limiter=minmod):
    """Second-order fluxes from limited linear reconstruction (upwind face values).

    Cells next to a wall or an exit use a zero slope in that direction (first
    order at boundaries), which keeps the face values between the cells'
    neighbours and so the scheme positive under :func:`stable_dt`.
    """
    ny, nx = rho.shape
    sx = _limited_slopes(rho, open_x, limiter, axis=1)
    sy = _limited_slopes(rho, open_y, limiter, axis=0)
    fx = np.zeros((ny, nx + 1))
    u = ux[:, 1:-1]
    up, um = np.maximum(u, 0.0), np.minimum(u, 0.0)
    fx[:, 1:-1] = up * (rho[:, :-1] + 0.5 * sx[:, :-1]) + um * (rho[:, 1:] - 0.5 * sx[:, 1:])
    fy = np.zeros((ny + 1, nx))
    v = uy[1:-1, :]
    vp, vm = np.maximum(v, 0.0), np.minimum(v, 0.0)
    fy[1:-1, :] = vp * (rho[:-1, :] + 0.5 * sy[:-1, :]) + vm * (rho[1:, :] - 0.5 * sy[1:, :])
    return fx, fy


# ---------------------------------------------------------------------------
# MUSCL-Hancock: one-stage second-order transport
# ---------------------------------------------------------------------------
class Integrator(enum.Enum):
    """Time discretisation of :func:`make_muscl`.

    ``HANCOCK``
        One stage (the default): each cell's reconstruction is advanced half a
        step (the MUSCL-Hancock predictor), and the face values at the half
        step give the fluxes of a single conservative update. Second order in
        space and time, dimensionally unsplit, about the cost of two upwind
        steps.
    ``SSP_RK2``
        Two stages: the fluxes of the plain reconstruction with the SSP-RK2
        (Heun) integrator, the scheme before MUSCL-Hancock. About twice the
        cost of ``HANCOCK``.
    """

    HANCOCK = "hancock"
    SSP_RK2 = "ssp_rk2"


# Limiters written into preallocated buffers (same values as the functions above):
# ``kernel(a, b, out, t1, t2)`` with scratch buffers t1, t2 of the shape of out.
def _minmod_into(a, b, out, t1, t2):
    # minmod(a, b) = median(0, a, b) = a clipped to the interval between 0 and b
    np.minimum(b, 0.0, out=t1)
    np.maximum(a, t1, out=out)
    np.maximum(b, 0.0, out=t1)
    np.minimum(out, t1, out=out)


def _mc_into(a, b, out, t1, t2):
    # mc(a, b) = minmod((a + b) / 2, 2 minmod(a, b)): 2 minmod(a, b) clipped between 0 and (a + b) / 2
    _minmod_into(a, b, out, t1, t2)
    np.multiply(out, 2.0, out=out)
    np.add(a, b, out=t2)
    np.multiply(t2, 0.5, out=t2)
    np.minimum(t2, 0.0, out=t1)
    np.maximum(out, t1, out=out)
    np.maximum(t2, 0.0, out=t1)
    np.minimum(out, t1, out=out)


def _vanleer_into(a, b, out, t1, t2):
    np.multiply(a, b, out=t1)
    np.add(a, b, out=t2)
    out[...] = 0.0
    np.divide(t1, t2, out=out, where=t1 > 0)
    np.multiply(out, 2.0, out=out)


_FAST_LIMITERS = {minmod: _minmod_into, mc: _mc_into, vanleer: _vanleer_into}


def _limiter_kernel(limiter):
    fast = _FAST_LIMITERS.get(limiter)
    if fast is not None:
        return fast

    def generic(a, b, out, t1, t2):
        out[...] = limiter(a, b)

    return generic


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
_COMPILED_HANCOCK = {minmod: _tk.hancock_minmod, mc: _tk.hancock_mc, vanleer: _tk.hancock_vanleer}


def _compiled_hancock(kernel):
    """The MUSCL-Hancock scheme of a compiled ``kernel`` (of :data:`_COMPILED_HANCOCK`)."""

    def scheme(rho, ux, uy, dt, h, *, open_x, open_y):
        rho, ux, uy, open_x, open_y = _grid_arrays(rho, ux, uy, open_x, open_y)
        if open_x is None or open_y is None:
            raise TypeError("muscl needs the open-face masks open_x and open_y")
        if ux[:, 0].any() or ux[:, -1].any():  # boundary faces carry nothing (the kernel reads them)
            ux = ux.copy()
            ux[:, [0, -1]] = 0.0
        if uy[0].any() or uy[-1].any():
            uy = uy.copy()
            uy[[0, -1]] = 0.0
        return kernel(rho, ux, uy, open_x, open_y, float(dt) / float(h), np.empty(rho.shape))

    return scheme


def _numpy_hancock(limiter):
    """The numpy MUSCL-Hancock scheme of any ``limiter``: blocks of rows, coefficients cached.

    The scheme of the limiters without a compiled kernel, and the reference of the compiled ones.
    """
    kernel = _limiter_kernel(limiter)

    def scheme(rho, ux, uy, dt, h, *, open_x, open_y):
        g = _geometry(ux, uy, open_x, open_y)
        return _hancock_step(rho, g, g.step(dt, h), kernel)

    return scheme


def make_muscl(limiter, *, integrator=Integrator.HANCOCK):
    """A second-order MUSCL scheme with the slope limiter ``limiter``.

    Parameters
    ----------
    limiter : callable
        ``limiter(a, b) -> slope`` (see :data:`LIMITERS`). It must be a TVD
        slope limiter: zero when ``a`` or ``b`` is zero, of the sign of ``a``
        and ``b`` and at most ``2 min(|a|, |b|)`` in size, and homogeneous
        (``limiter(c a, c b) = c limiter(a, b)`` for ``c > 0``).
    integrator : Integrator, optional
        :attr:`Integrator.HANCOCK` (default, one stage) or
        :attr:`Integrator.SSP_RK2` (two stages, the former scheme).

    Returns
    -------
    callable
        ``scheme(rho, ux, uy, dt, h, *, open_x, open_y) -> rho_star``, with
        ``__name__`` ``muscl_<limiter>`` (``muscl_<limiter>_ssp_rk2``) and the
        ``cfl_factor`` 1/2 of its positive step (see :func:`stable_dt`).

    Notes
    -----
    **Reconstruction.** Each cell has limited slopes in x and y from the
    differences with its neighbours; the difference across a closed face
    (wall, exit) counts as zero, so a cell next to one has a zero slope in
    that direction (first order at boundaries). The masked differences are
    halved before the limiter (hence homogeneous), which gives half slopes.

    **MUSCL-Hancock step.** The reconstruction of each cell is advanced half a
    step with its own face values (``q = rho - dt/2 div(u rho_rec)``, the
    predictor), which adds to the face value ``rho + s/2`` the terms
    ``-dt/2 (u_c d/dx + v_c d/dy + div u) rho``, ``u_c, v_c`` the cell's mean
    velocities. For constant velocity in 1-D this is the flux-limited
    Lax-Wendroff face value ``rho_up + sign(u) (1 - |u| dt/h) s_up / 2``; the
    transverse term ``-dt/2 v_c ds/dy`` is what makes the unsplit scheme
    second order for flow oblique to the grid (without it the missing
    ``dt^2 uv rho_xy`` of the Taylor series leaves first-order errors), the
    ``div u`` term is what keeps it second order where the velocity varies.
    The upwind half-step face values give the fluxes of one conservative
    update. With a limiter that returns 0 this is :func:`upwind` wherever
    ``div u = 0``; elsewhere the face values keep the factor ``c0`` below.

    **Positivity and bounds.** Each face value is clipped to the range of
    the densities of its cell and the cell's four neighbours, widened by the
    factor ``c0 = 1 - dt/2 div u`` by which the half step compresses
    (``c0 > 1``) or expands (``c0 < 1``) a uniform density, and capped at
    ``kappa rho``, ``1 / kappa = dt/h * sum(outflow speeds)`` the cell's
    outflow Courant number. Then the inflow face values are ``>= 0`` and no
    cell sends out more than it holds: ``rho_star >= 0`` for any ``dt``.
    Face values exceed the largest density around them (so ``rho_max``)
    only where the flow compresses, by the factor ``c0``, the compression
    the update (of upwind too) applies anyway.
    The clipping is inactive on smooth data (the half-step face value of a
    linear field is a value inside the cell) except where ``kappa rho`` is
    small: with the step of ``cfl_factor = 1/2``, ``kappa >= 2``, about what
    the limited face values reach anyway (at most ``2 rho``). With
    ``cfl_factor = 1`` the cap would cut the second-order terms of oblique
    flow.

    **Cost.** With :func:`minmod`, :func:`mc` or :func:`vanleer` the one-stage
    step is a compiled kernel (numba, :mod:`crowdfv._transport_kernels`): one
    pass over the grid, row by row, that computes the coefficients above on
    the fly from the face velocities and masks, so it reads about what an
    upwind step reads (``crowdfv bench perf`` prints its cost against the
    compiled :func:`upwind`). Its first call in a fresh environment compiles
    it (a few seconds; cached on disk after). Any other limiter (a function
    on arrays) runs a numpy step with the same numbers: the coefficients
    that depend on ``(ux, uy, open_x, open_y, dt, h)`` only are computed
    once and cached, keyed on the identity of the arrays (a couple of
    entries, released with the arrays): pass new arrays rather than changing
    these in place. That step runs by blocks of rows whose temporaries stay
    in cache.

    Examples
    --------
    >>> scheme = make_muscl(vanleer)
    >>> scheme.__name__, scheme.cfl_factor
    ('muscl_vanleer', 0.5)
    >>> make_muscl(minmod, integrator=Integrator.SSP_RK2).__name__
    'muscl_minmod_ssp_rk2'

    A step of constant flow to the right in 1-D (``dt/h = 0.25``), the
    flux-limited Lax-Wendroff step: the face values are
    ``rho + (1 - 0.25) s / 2`` (the cells next to the closed ends have no
    slope), and the last cell fills up against the closed right end.

    >>> rho = np.array([[0.0, 1.0, 2.0, 3.0, 3.0, 3.0]])
    >>> ux = np.zeros((1, 7)); ux[0, 1:-1] = 1.0
    >>> op = ux != 0
    >>> muscl(rho, ux, np.zeros((2, 6)), 0.25, 1.0, open_x=op, open_y=np.zeros((2, 6), bool))
    array([[0.     , 0.65625, 1.75   , 2.84375, 3.     , 3.75   ]])
    """
    if not isinstance(integrator, Integrator):
        raise TypeError(f"integrator must be an Integrator, not {integrator!r}")
    if integrator is Integrator.SSP_RK2:

        def scheme(rho, ux, uy, dt, h, *, open_x, open_y):
            def rate(r):
                fx, fy = muscl_fluxes(r, ux, uy, open_x=open_x, open_y=open_y, limiter=limiter)
                return divergence(fx, fy, h)

            r1 = rho - dt * rate(rho)
            return 0.5 * rho + 0.5 * (r1 - dt * rate(r1))

        name = f"muscl_{limiter.__name__}_ssp_rk2"
    else:
        compiled = _COMPILED_HANCOCK.get(limiter)
        scheme = _numpy_hancock(limiter) if compiled is None else _compiled_hancock(compiled)
        name = f"muscl_{limiter.__name__}"
    scheme.__name__ = name
    scheme.__qualname__ = name
    scheme.__doc__ = f"MUSCL transport, {limiter.__name__} limiter, {integrator.value} (see make_muscl)."
    scheme.cfl_factor = 0.5
    scheme.limiter = limiter
    scheme.integrator = integrator
    return scheme


#: the default second-order scheme (minmod limiter)
muscl = make_muscl(minmod)
upwind.cfl_factor = 1.0


def stable_dt(ux, uy, h, *, cfl, cfl_factor=1.0):
    """Largest step keeping the scheme positive: ``cfl * factor * h / max_cell(sum of outflow speeds)``.

    ``cfl_factor`` is 1 for upwind and 1/2 for MUSCL (the face values limited
    without a cap are at most twice the cell value; see :func:`make_muscl`).
    Returns ``inf`` when nothing moves.

    >>> ux = np.array([[0.0, 1.0, 1.0, 0.0]]); uy = np.zeros((2, 3))
    >>> round(stable_dt(ux, uy, 0.1, cfl=0.5), 12)
    0.05
    """
    out = (np.maximum(ux[:, 1:], 0.0) - np.minimum(ux[:, :-1], 0.0)
           + np.maximum(uy[1:, :], 0.0) - np.minimum(uy[:-1, :], 0.0))
    vmax = float(out.max()) if out.size else 0.0
    if vmax <= 0.0:
        return float("inf")
    return cfl * cfl_factor * h / vmax
