"""Free transport: conservative finite-volume fluxes on the grid's faces.

The package: :mod:`.schemes` (upwind, MUSCL, the stable step), :mod:`.limiters` (slope limiters),
:mod:`.hancock` (the numpy MUSCL-Hancock step of any limiter, the reference of the compiled ones)
and :mod:`._kernels` (the compiled kernels, numba).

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
kernels (numba, :mod:`crowdfv.transport._kernels`; ``muscl`` with the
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

from .limiters import LIMITERS, mc, minmod, superbee, vanleer
from .schemes import (Integrator, divergence, make_muscl, muscl, muscl_fluxes, scheme_for, stable_dt, upwind,
                      upwind_fluxes)

__all__ = [
    "divergence",
    "upwind_fluxes",
    "upwind",
    "muscl",
    "muscl_fluxes",
    "make_muscl",
    "Integrator",
    "minmod",
    "vanleer",
    "mc",
    "superbee",
    "LIMITERS",
    "stable_dt",
    "scheme_for",
]
