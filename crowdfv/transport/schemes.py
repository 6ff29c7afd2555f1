"""The transport schemes: first-order upwind and the limited second-order MUSCL, and their stable step.

A scheme is a plain function ``scheme(rho, ux, uy, dt, h, *, open_x, open_y) -> rho_star``
(see :mod:`crowdfv.transport`). :func:`upwind` and the MUSCL-Hancock step of the limiters
:func:`~crowdfv.transport.limiters.minmod`, :func:`~crowdfv.transport.limiters.mc` and
:func:`~crowdfv.transport.limiters.vanleer` run compiled kernels (:mod:`crowdfv.transport._kernels`);
other limiters run the numpy step of :mod:`crowdfv.transport.hancock`.
"""

from __future__ import annotations

import enum

import numpy as np

from . import _kernels as _tk
from .hancock import numpy_hancock
from .limiters import LIMITERS, mc, minmod, vanleer

__all__ = ["divergence", "upwind_fluxes", "upwind", "muscl_fluxes", "Integrator", "make_muscl", "muscl",
           "stable_dt", "scheme_for"]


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

    Compiled (:func:`crowdfv.transport._kernels.upwind_step`): bit for bit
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
    step is a compiled kernel (numba, :mod:`crowdfv.transport._kernels`): one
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
        scheme = numpy_hancock(limiter) if compiled is None else _compiled_hancock(compiled)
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


def scheme_for(run):
    """The transport scheme a ``[run]`` table names (``scheme``, ``limiter``).

    >>> from crowdfv.scene import RunParams
    >>> scheme_for(RunParams(t_end=1.0, scheme="muscl", limiter="vanleer")).__name__
    'muscl_vanleer'
    """
    if run.scheme == "upwind":
        return upwind
    return make_muscl(LIMITERS[run.limiter])
