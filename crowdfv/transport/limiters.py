"""Slope limiters of the MUSCL schemes: plain functions ``limiter(a, b) -> slope``.

``a`` is the backward and ``b`` the forward difference. :data:`LIMITERS` names them as a scene
does (``[run] limiter``). :func:`limiter_kernel` gives the same values written into preallocated
buffers (the numpy MUSCL-Hancock step uses it on blocks of rows).
"""

from __future__ import annotations

import numpy as np

__all__ = ["minmod", "vanleer", "mc", "superbee", "LIMITERS", "limiter_kernel"]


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


def limiter_kernel(limiter):
    """``kernel(a, b, out, t1, t2)``: ``limiter(a, b)`` into ``out`` (``t1``, ``t2``: scratch of its shape)."""
    fast = _FAST_LIMITERS.get(limiter)
    if fast is not None:
        return fast

    def generic(a, b, out, t1, t2):
        out[...] = limiter(a, b)

    return generic


