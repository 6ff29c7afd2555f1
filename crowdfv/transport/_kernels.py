"""Compiled transport kernels (numba): a first-order upwind step and a one-stage MUSCL-Hancock step.

Plain functions on C-contiguous arrays (``rho`` ``(ny, nx)`` float64, ``ux`` ``(ny, nx + 1)``,
``uy`` ``(ny + 1, nx)``, the open-face masks of the face shapes as bool), the compiled twins of
:func:`crowdfv.transport.upwind` and of the numpy MUSCL-Hancock step of
:func:`crowdfv.transport.make_muscl` (:mod:`crowdfv.transport.hancock`): the same operations in the same order,
so the same result bit for bit (up to the sign of a zero). The callers in
:mod:`crowdfv.transport` check and convert the arguments; these kernels do not (numba does not
check bounds). Boundary faces (first and last column of ``ux``, row of ``uy``) carry nothing:
:func:`upwind_step` never reads them, the MUSCL-Hancock kernels need them at zero (the caller
zeroes them in a copy if they are not).

The MUSCL-Hancock kernels make one pass over the grid, row by row, and compute every coefficient
of the step (the predictor's ``c0, bx, by``, the bounds of the face values, the outflow cap
``kappa``) on the fly from the face velocities and masks: they read about the memory an upwind
step reads (``rho, ux, uy``, two byte masks) and keep a few rows of scratch, their own, so they
share no state between calls or threads. One kernel per compiled limiter (:func:`hancock_minmod`,
:func:`hancock_mc`, :func:`hancock_vanleer`), each the generic row sweep with its slope function
inlined (numba IR), so the loop vectorises and every kernel caches to disk.

Division by zero follows numpy (``error_model="numpy"``: inf or nan, no exception): the vectorised
loops evaluate both sides of a select.
"""

from __future__ import annotations

import numpy as np
from .._jit import njit


@njit(cache=True, error_model="numpy")
def upwind_step(rho, ux, uy, dt, h, out):
    """One forward-Euler upwind step of ``rho`` into ``out`` (returned): bit for bit the numpy formula.

    Fluxes ``max(u, 0) rho_left + min(u, 0) rho_right`` on the interior faces, 0 on the
    boundary faces, then ``rho - dt * (((fx_right - fx_left) + fy_top) - fy_bottom) / h``; a
    row's top fluxes are made in the loop that updates it.
    """
    ny, nx = rho.shape
    fx = np.zeros(nx + 1)
    fyb = np.zeros(nx)  # the fluxes of the y-faces below the row
    for j in range(ny):
        for i in range(1, nx):
            w = ux[j, i]
            fx[i] = max(w, 0.0) * rho[j, i - 1] + min(w, 0.0) * rho[j, i]
        if j + 1 < ny:
            for i in range(nx):
                w = uy[j + 1, i]
                f = max(w, 0.0) * rho[j, i] + min(w, 0.0) * rho[j + 1, i]
                out[j, i] = rho[j, i] - dt * ((((fx[i + 1] - fx[i]) + f) - fyb[i]) / h)
                fyb[i] = f
        else:
            for i in range(nx):
                out[j, i] = rho[j, i] - dt * ((((fx[i + 1] - fx[i]) + 0.0) - fyb[i]) / h)
    return out


# slope(a, b) of the half differences a (backward), b (forward): the numpy ``*_into`` limiters of
# crowdfv.transport, operation for operation
@njit(cache=True, inline="always")
def minmod_slope(a, b):
    """Minmod: ``a`` clipped to the interval between 0 and ``b``."""
    return min(max(a, min(b, 0.0)), max(b, 0.0))


@njit(cache=True, inline="always")
def mc_slope(a, b):
    """Monotonised central: ``2 minmod(a, b)`` clipped to the interval between 0 and ``(a + b) / 2``."""
    m = minmod_slope(a, b) * 2.0
    c = (a + b) * 0.5
    return min(max(m, min(c, 0.0)), max(c, 0.0))


@njit(cache=True, inline="always")
def vanleer_slope(a, b):
    """Van Leer: ``2 ab / (a + b)`` where ``ab > 0``, else 0."""
    ab = a * b
    return (ab / (a + b) if ab > 0.0 else 0.0) * 2.0


@njit(cache=True, inline="always")
def _hancock(rho, ux, uy, open_x, open_y, lam, out, slope):
    """One MUSCL-Hancock step (``lam = dt / h``) of ``rho`` into ``out``, row by row.

    The boundary faces of ``ux`` and ``uy`` must hold zero velocity (the caller makes them).
    Row ``j`` first copies row ``j + 1`` into a padded row (``P[i + 1]`` the cell ``i``, the
    edge cells repeated: every cell has its four neighbours, as in the numpy step) and makes
    the masked half differences across its x-faces (``DX``, used by the next row) and across
    the faces between the two rows (``DYT``). One loop then computes the face values of row
    ``j`` (the predictor ``q`` plus or minus the half slopes, clipped), the x-flux of each
    cell's left face (the right face value of the cell to the left is carried along), the
    y-flux of each cell's bottom face, and completes row ``j - 1``, whose top faces are now
    known.
    """
    ny, nx = rho.shape
    if ny == 0 or nx == 0:
        return out
    hl = 0.5 * lam
    nl = -lam
    P0 = np.empty(nx + 2)  # padded rows j - 1, j, j + 1 (the edge rows repeated)
    P1 = np.empty(nx + 2)
    P2 = np.empty(nx + 2)
    DX = np.zeros(nx + 1)  # masked half differences across the x-faces of row j, of row j + 1
    DXn = np.zeros(nx + 1)
    DYB = np.zeros(nx)  # ... across the y-faces below and above row j
    DYT = np.zeros(nx)
    ETp = np.zeros(nx)  # top face values of row j - 1, of row j
    ET = np.zeros(nx)
    FXp = np.zeros(nx + 1)  # x-fluxes of row j - 1, of row j
    FXc = np.zeros(nx + 1)
    FYp = np.zeros(nx)  # y-fluxes of the faces below row j - 1, then below row j
    for i in range(nx):
        P1[i + 1] = rho[0, i]
    P1[0] = P1[1]
    P1[nx + 1] = P1[nx]
    for i in range(nx + 2):
        P0[i] = P1[i]
    for i in range(1, nx):
        DX[i] = (rho[0, i] - rho[0, i - 1]) * (0.5 if open_x[0, i] else 0.0)
    for j in range(ny):
        if j + 1 < ny:
            ap = rho[j + 1, 0]
            for i in range(nx):
                a = rho[j + 1, i]
                P2[i + 1] = a
                DYT[i] = (a - P1[i + 1]) * (0.5 if open_y[j + 1, i] else 0.0)
                DXn[i] = (a - ap) * (0.5 if open_x[j + 1, i] else 0.0)
                ap = a
            P2[0] = P2[1]
            P2[nx + 1] = P2[nx]
        else:
            for i in range(nx + 2):
                P2[i] = P1[i]
            for i in range(nx):
                DYT[i] = 0.0
        jo = max(j - 1, 0)  # row j - 1 is complete (at j = 0: row 0, overwritten at j = 1)
        erp = 0.0  # the right face value of the cell to the left
        for i in range(nx):
            rc = P1[i + 1]
            rl = P1[i]
            rr = P1[i + 2]
            rb = P0[i + 1]
            rt = P2[i + 1]
            sx = slope(DX[i], DX[i + 1])
            sy = slope(DYB[i], DYT[i])
            ul = ux[j, i]
            ur = ux[j, i + 1]
            vb = uy[j, i]
            vt = uy[j + 1, i]
            # the predictor q = c0 rho - bx sx - by sy, the bounds [lo, hi] of the face values
            c0 = 1.0 - hl * (((ur - ul) + vt) - vb)
            bx = hl * (ur + ul)
            by = hl * (vt + vb)
            grow = max(c0, 1.0)
            shrink = min(max(c0, 0.0), 1.0)
            sigma = lam * (((max(ur, 0.0) - min(ul, 0.0)) + max(vt, 0.0)) - min(vb, 0.0))
            kap = 1.0 / max(sigma, 1e-12)
            q = c0 * rc - bx * sx
            q = q - by * sy
            lo = min(min(min(min(rc, rr), rl), rb), rt) * shrink
            hi = max(max(max(max(rc, rr), rl), rb), rt) * grow
            hi = min(hi, kap * rc)
            er = min(max(q + sx, lo), hi)
            el = min(max(q - sx, lo), hi)
            ET[i] = min(max(q + sy, lo), hi)
            eb = min(max(q - sy, lo), hi)
            # the fluxes: the left face of the cell, the face below it; then the cell below is complete
            FXc[i] = max(ul, 0.0) * erp + min(ul, 0.0) * el
            erp = er
            fy = max(vb, 0.0) * ETp[i] + min(vb, 0.0) * eb
            out[jo, i] = rb + nl * (((FXp[i + 1] - FXp[i]) + fy) - FYp[i])
            FYp[i] = fy
        FXc[0] = 0.0
        FXp, FXc = FXc, FXp
        ETp, ET = ET, ETp
        P0, P1, P2 = P1, P2, P0
        DX, DXn = DXn, DX
        DYB, DYT = DYT, DYB
    for i in range(nx):
        out[ny - 1, i] = rho[ny - 1, i] + nl * (((FXp[i + 1] - FXp[i]) + 0.0) - FYp[i])
    return out


@njit(cache=True, error_model="numpy")
def hancock_minmod(rho, ux, uy, open_x, open_y, lam, out):
    """One MUSCL-Hancock step with the minmod limiter into ``out`` (returned), ``lam = dt / h``."""
    return _hancock(rho, ux, uy, open_x, open_y, lam, out, minmod_slope)


@njit(cache=True, error_model="numpy")
def hancock_mc(rho, ux, uy, open_x, open_y, lam, out):
    """One MUSCL-Hancock step with the MC limiter into ``out`` (returned), ``lam = dt / h``."""
    return _hancock(rho, ux, uy, open_x, open_y, lam, out, mc_slope)


@njit(cache=True, error_model="numpy")
def hancock_vanleer(rho, ux, uy, open_x, open_y, lam, out):
    """One MUSCL-Hancock step with the van Leer limiter into ``out`` (returned), ``lam = dt / h``."""
    return _hancock(rho, ux, uy, open_x, open_y, lam, out, vanleer_slope)
