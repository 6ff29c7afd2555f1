"""``crowdfv bench memory``: setup time, step time and peak memory of the hall at ``n x n`` cells."""

from __future__ import annotations

import time

from ..simulation import Simulation, single_threaded_blas
from .states import hall_scene

__all__ = ["bench_memory"]


def bench_memory(*, n=2000, steps=5, out=print):
    """Setup time, step time and peak memory (RSS) of the hall at ``n x n`` cells, in this process."""
    import resource

    t0 = time.perf_counter()
    with single_threaded_blas():
        sim = Simulation(hall_scene(n))
        t1 = time.perf_counter()
        for _ in range(steps):
            sim.step()
        t2 = time.perf_counter()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux
    row = {"cells": n * n, "setup_s": t1 - t0, "step_ms": 1e3 * (t2 - t1) / steps, "peak_rss_mb": rss,
           "mass_error": abs(sim.inside + sim.evacuated - sim.initial_mass) / sim.initial_mass,
           "max_density": float(sim.rho.max())}
    out(f"hall {n} x {n} = {n * n:,} cells: setup {row['setup_s']:.1f} s, {row['step_ms']:.0f} ms/step "
        f"({steps} steps), peak RSS {rss:.0f} MB, mass error {row['mass_error']:.1e}")
    return row
