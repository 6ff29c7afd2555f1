"""BLAS threads of a run: one thread for the small sparse work of the projection (threadpoolctl).

OpenBLAS's threads make small sparse and vector work much slower on a few
cores; the run loop (:mod:`crowdfv.run`) and the projection pin BLAS to one
thread while they work and restore the setting afterwards.
"""

from __future__ import annotations

import contextlib
import functools

from threadpoolctl import ThreadpoolController, threadpool_limits

__all__ = ["single_threaded_blas"]


@functools.lru_cache(maxsize=1)
def _blas_controller():
    """threadpoolctl's view of the loaded BLAS libraries, made on first use (cheap limits afterwards)."""
    return ThreadpoolController()


@contextlib.contextmanager
def single_threaded_blas():
    """Pin BLAS to one thread for the small sparse work of a run (threadpoolctl), then restore."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield
