"""``crowdfv bench step``: one congested step on the hall of ``examples/hall.toml``
at ``n x n`` cells, the package's solver (warm-started active set, AMG/direct
inner solves by size) against a naive one (cold-started active set, a direct
sparse solve every iteration), side by side from the same state.
"""

from __future__ import annotations

import copy
import time

import numpy as np

from .. import congestion as cg
from ..simulation import Simulation, single_threaded_blas
from .states import congested_state, hall_scene

__all__ = ["bench_step"]


def _time_steps(sim, steps):
    t_tr, t_lcp, its = [], [], []
    for _ in range(steps):
        c0 = dict(sim.counters)
        t0 = time.perf_counter()
        info = sim.step()
        dt = time.perf_counter() - t0
        t_lcp.append(sim.counters["projection_seconds"] - c0["projection_seconds"])
        t_tr.append(dt - t_lcp[-1])
        its.append(info.lcp.iterations if info.lcp else 0)
    return np.array(t_tr), np.array(t_lcp), np.array(its)


def bench_step(*, n=300, steps=10, packed_fraction=0.1, out=print):
    """Print per-step cost of the optimised and the naive congested step; return the rows."""
    with single_threaded_blas():
        base = Simulation(hall_scene(n))
        congested_state(base, packed_fraction=packed_fraction)
        frac = base.congested_area / (base.grid.floor.sum() * base.grid.cell_area)
        configs = {
            "crowdfv (warm active set, AMG-CG)": dict(lcp_solver=cg.active_set, inner=cg.auto_inner),
            "naive (cold active set, SuperLU)": dict(lcp_solver=_cold_active_set, inner=cg.direct_inner),
        }
        rows = []
        for name, cfg in configs.items():
            sim = copy.deepcopy(base)
            sim.lcp_solver = cfg["lcp_solver"]  # (reaches the projector, which solves the LCP)
            sim.inner = cfg["inner"]
            sim.step()  # warm-up (caches, first warm start)
            t_tr, t_lcp, its = _time_steps(sim, steps)
            rows.append((name, 1e3 * np.median(t_tr + t_lcp), 1e3 * np.median(t_tr), 1e3 * np.median(t_lcp),
                         float(np.mean(its))))
    out(f"hall {n} x {n} cells, t = {base.t:.2f} s, packed {100 * frac:.1f} % of the floor, {steps} steps each")
    out(f"{'solver':40s} {'step ms':>9s} {'transport':>10s} {'projection':>11s} {'AS its':>7s}")
    for name, tot, tr_, lcp, it in rows:
        out(f"{name:40s} {tot:9.1f} {tr_:10.1f} {lcp:11.1f} {it:7.2f}")
    out(f"ratio crowdfv / naive: {rows[0][1] / rows[1][1]:.2f}")
    return rows


def _cold_active_set(problem, *, z0=None, inner=cg.direct_inner):
    """The naive solver: active set from scratch every step (no warm start, no predictor)."""
    return cg.active_set(problem, z0=None, inner=inner, sweeps=0)
