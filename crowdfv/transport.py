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

import numpy as np

__all__ = [
    "divergence",
    "upwind_fluxes",
    "upwind",
    "muscl",
    "make_muscl",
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


def upwind(rho, ux, uy, dt, h, *, open_x=None, open_y=None):
    """One forward-Euler step of first-order upwind transport (positive for ``stable_dt``)."""
    fx, fy = upwind_fluxes(rho, ux, uy)
    return rho - dt * divergence(fx, fy, h)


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


def make_muscl(limiter):
    """A MUSCL scheme with the given limiter and the SSP-RK2 (Heun) integrator.

    >>> scheme = make_muscl(vanleer)
    >>> scheme.__name__
    'muscl_vanleer'
    """

    def scheme(rho, ux, uy, dt, h, *, open_x, open_y):
        def rate(r):
            fx, fy = muscl_fluxes(r, ux, uy, open_x=open_x, open_y=open_y, limiter=limiter)
            return divergence(fx, fy, h)

        r1 = rho - dt * rate(rho)
        return 0.5 * rho + 0.5 * (r1 - dt * rate(r1))

    scheme.__name__ = f"muscl_{limiter.__name__}"
    scheme.__qualname__ = scheme.__name__
    scheme.cfl_factor = 0.5
    return scheme


#: the default second-order scheme (minmod limiter)
muscl = make_muscl(minmod)
upwind.cfl_factor = 1.0


def stable_dt(ux, uy, h, *, cfl, cfl_factor=1.0):
    """Largest step keeping the scheme positive: ``cfl * factor * h / max_cell(sum of outflow speeds)``.

    ``cfl_factor`` is 1 for upwind and 1/2 for MUSCL (limited face values
    are at most twice the cell value). Returns ``inf`` when nothing moves.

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
