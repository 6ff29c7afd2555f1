"""Compiled log-domain Gibbs-kernel products for :mod:`crowdfv.wasserstein` (numba).

Every function returns ``log(K exp(v))`` for a truncated Gaussian kernel
``K_ij = exp(-|x_i - x_j|^2 / gamma)`` (``|dx|, |dy| <= w`` cells), with ``v = -inf`` on
cells outside the support, evaluated by max-shifted log-sum-exp so that potentials of
any size neither overflow nor underflow.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def lse_rows(v, logk, out):
    """``out[j, i] = log sum_d exp(v[j, i + d] + logk[d + w])`` along x (``logk`` of length 2w+1)."""
    ny, nx = v.shape
    w = (logk.size - 1) // 2
    for j in range(ny):
        for i in range(nx):
            lo = max(0, i - w)
            hi = min(nx - 1, i + w)
            m = -np.inf
            for k in range(lo, hi + 1):
                x = v[j, k] + logk[k - i + w]
                if x > m:
                    m = x
            if m == -np.inf:
                out[j, i] = -np.inf
                continue
            s = 0.0
            for k in range(lo, hi + 1):
                s += math.exp(v[j, k] + logk[k - i + w] - m)
            out[j, i] = m + math.log(s)
    return out


@njit(cache=True)
def lse_cols(v, logk, out):
    """As :func:`lse_rows` along y."""
    ny, nx = v.shape
    w = (logk.size - 1) // 2
    for j in range(ny):
        lo = max(0, j - w)
        hi = min(ny - 1, j + w)
        for i in range(nx):
            m = -np.inf
            for k in range(lo, hi + 1):
                x = v[k, i] + logk[k - j + w]
                if x > m:
                    m = x
            if m == -np.inf:
                out[j, i] = -np.inf
                continue
            s = 0.0
            for k in range(lo, hi + 1):
                s += math.exp(v[k, i] + logk[k - j + w] - m)
            out[j, i] = m + math.log(s)
    return out


@njit(cache=True)
def lse_stencil(v, dys, dxs, logk, visible, support, out):
    """``out[j, i] = log sum_o exp(v[j + dys[o], i + dxs[o]] + logk[o])`` over the offsets ``o`` with
    ``visible[o, j, i]`` (the segment between the two cells stays on the floor); ``-inf`` off ``support``."""
    ny, nx = v.shape
    n = dys.size
    for j in range(ny):
        for i in range(nx):
            if not support[j, i]:
                out[j, i] = -np.inf
                continue
            m = -np.inf
            for o in range(n):
                if visible[o, j, i]:
                    x = v[j + dys[o], i + dxs[o]] + logk[o]
                    if x > m:
                        m = x
            if m == -np.inf:
                out[j, i] = -np.inf
                continue
            s = 0.0
            for o in range(n):
                if visible[o, j, i]:
                    s += math.exp(v[j + dys[o], i + dxs[o]] + logk[o] - m)
            out[j, i] = m + math.log(s)
    return out


@njit(cache=True)
def edge_mass_stencil(f, g, dys, dxs, logk, visible, edge):
    """Mass of the plan ``exp(f_i + logk + g_j)`` on the offsets flagged ``edge`` (the truncation's rim)."""
    ny, nx = f.shape
    s = 0.0
    for o in range(dys.size):
        if not edge[o]:
            continue
        for j in range(ny):
            for i in range(nx):
                if visible[o, j, i] and f[j, i] > -np.inf:
                    x = f[j, i] + logk[o] + g[j + dys[o], i + dxs[o]]
                    if x > -745.0:
                        s += math.exp(x)
    return s
