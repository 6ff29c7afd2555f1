"""Benchmarks that print a table (never run as timed tests).

``crowdfv bench step``: one congested step on the hall of ``examples/hall.toml``
at ``n x n`` cells, the package's solver (warm-started active set, AMG/direct
inner solves by size) against a naive one (cold-started active set, a direct
sparse solve every iteration), side by side from the same state.
"""

from __future__ import annotations

import copy
import time

import numpy as np

from . import congestion as cg
from .scene import load_scene
from .simulation import Simulation, single_threaded_blas
from .transport import upwind
from ._paths import examples_dir

__all__ = ["bench_step", "hall_scene", "congested_state"]

HALL = examples_dir() / "hall.toml"


def hall_scene(n, path=HALL):
    """The hall scene at ``n`` cells across."""
    scene = load_scene(path)
    x0, _, x1, _ = scene.domain.bounds
    return scene.replace(domain__cell=(x1 - x0) / n)


def congested_state(sim, *, packed_fraction=0.1, t_max=120.0):
    """Run ``sim`` until the packed zone covers ``packed_fraction`` of the floor."""
    floor_area = sim.grid.floor.sum() * sim.grid.cell_area
    while sim.congested_area < packed_fraction * floor_area and sim.t < t_max:
        sim.step()
    return sim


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
            sim.lcp_solver = cfg["lcp_solver"]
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


ROOM = examples_dir() / "room.toml"


def bench_longrun(*, steps=10_000, cell=0.2, out=print):
    """Invariants over ``steps`` steps of the room with its pillar: with its door, and closed.

    The closed variant removes the door and sends everyone to a point: the crowd packs and the
    pressure is solved at every step for the rest of the run. Prints, per variant, the largest
    relative mass drift and the largest excess of rho over rho_max seen at any step.
    """
    variants = {
        "room with door": [f"domain.cell={cell}"],
        "closed room": [f"domain.cell={cell}", "domain.exit=[]", "desired.targets=[{point=[8.5, 5.0]}]"],
    }
    rows = []
    with single_threaded_blas():
        for name, over in variants.items():
            scene = load_scene(ROOM, overrides=over + ["run.t_end=1e6"])
            sim = Simulation(scene)
            m0 = sim.initial_mass
            drift = excess = 0.0
            low = 0.0
            t0 = time.perf_counter()
            for _ in range(steps):
                sim.step()
                drift = max(drift, abs(sim.inside + sim.evacuated - m0) / m0)
                excess = max(excess, float(sim.rho.max()) / sim.rho_max - 1.0)
                low = min(low, float(sim.rho.min()))
            rows.append({"variant": name, "steps": steps, "t": sim.t, "mass_drift": drift, "rho_excess": excess,
                         "rho_min": low, "pressure_steps": sim.counters["pressure_steps"],
                         "seconds": time.perf_counter() - t0})
    out(f"{'variant':15s} {'steps':>6s} {'t (s)':>8s} {'pressure steps':>14s} {'max |mass drift|':>17s} "
        f"{'max rho/rho_max - 1':>20s} {'min rho':>9s} {'seconds':>8s}")
    for r in rows:
        out(f"{r['variant']:15s} {r['steps']:6d} {r['t']:8.1f} {r['pressure_steps']:14d} {r['mass_drift']:17.2e} "
            f"{r['rho_excess']:20.2e} {r['rho_min']:9.1e} {r['seconds']:8.1f}")
    return rows


def yardstick_upwind(rho, ux, uy, dt, h):
    """The yardstick of ``crowdfv bench perf``: a plain numpy first-order upwind step, no pressure."""
    ny, nx = rho.shape
    fx = np.zeros((ny, nx + 1))
    u = ux[:, 1:-1]
    fx[:, 1:-1] = np.where(u > 0, u * rho[:, :-1], u * rho[:, 1:])
    fy = np.zeros((ny + 1, nx))
    v = uy[1:-1, :]
    fy[1:-1, :] = np.where(v > 0, v * rho[:-1, :], v * rho[1:, :])
    return rho - dt / h * (fx[:, 1:] - fx[:, :-1] + fy[1:, :] - fy[:-1, :])


def _median_ms(f, repeat):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(ts))


def perf_one(n, *, coarse=None, packed_fraction=0.12, steps=5, scheme="upwind"):
    """One row of ``crowdfv bench perf``: the hall at ``n x n`` cells (see :func:`bench_perf`)."""
    import resource

    from .output import FieldsNPZ

    coarse = coarse or min(n, 250)
    with single_threaded_blas():
        # 1. a congested state, computed on a coarse grid and copied onto this one (piecewise constant:
        #    mass and rho <= rho_max exactly); the fine run then starts its own warm starts
        base = hall_scene(coarse)
        src = congested_state(Simulation(base), packed_fraction=packed_fraction)
        sim = Simulation(hall_scene(n).replace(run__scheme=scheme))
        free = _median_ms(lambda: yardstick_upwind(sim.rho, sim.ux, sim.uy, sim.dt_stable, sim.grid.h),
                          max(steps, 10))
        empty_step = _median_ms(sim.step, steps)  # nothing packed yet: the crowd starts below rho_max
        k = n // coarse
        if k * coarse != n:
            raise ValueError(f"n = {n} must be a multiple of {coarse}")
        sim.rho = np.where(sim.grid.floor, np.kron(src.rho, np.ones((k, k))), 0.0)
        sim.t, sim.z, sim._z_older = src.t, None, None
        sim.initial_mass = sim.inside
        for _ in range(2):
            sim.step()  # the first projections have no warm start
        rows = {"transport": [], "projection": [], "its": [], "inner": [], "step": []}
        for _ in range(steps):
            c0 = dict(sim.counters)
            t0 = time.perf_counter()
            info = sim.step()
            total = time.perf_counter() - t0
            rows["projection"].append(sim.counters["projection_seconds"] - c0["projection_seconds"])
            rows["transport"].append(sim.counters["transport_seconds"] - c0["transport_seconds"])
            rows["step"].append(total)
            rows["its"].append(info.lcp.iterations if info.lcp else 0)
            rows["inner"].append(info.lcp.inner_iterations if info.lcp else 0)
        # the transport kernel alone against upwind on the same arrays, interleaved (the
        # in-step transport times above are a few ms at 250^2: too noisy for their ratio)
        kernel, plain = [], []
        for _ in range(max(steps, 10)):
            for ts, f in ((kernel, sim.transport), (plain, upwind)):
                t0 = time.perf_counter()
                f(sim.rho, sim.ux, sim.uy, sim.dt_stable, sim.grid.h, open_x=sim.open_x, open_y=sim.open_y)
                ts.append(time.perf_counter() - t0)
        fronts = _median_ms(sim.fronts, 2)
        fields = FieldsNPZ("unused.npz")
        output = _median_ms(lambda: (fields.output(sim, sim.row()), None), 2)
    med = {k: 1e3 * float(np.median(v)) for k, v in rows.items() if k in ("transport", "projection", "step")}
    return {
        "n": n, "cells": n * n, "scheme": scheme,
        "packed_percent": 100 * sim.congested_area / (sim.grid.floor.sum() * sim.grid.cell_area),
        "yardstick_ms": free, "empty_step_ms": empty_step, "step_ms": med["step"],
        "transport_ms": med["transport"], "projection_ms": med["projection"],
        "active_set_its": float(np.mean(rows["its"])), "inner_its": float(np.mean(rows["inner"])),
        "fronts_ms": fronts, "output_ms": output,
        "kernel_ms": 1e3 * float(np.median(kernel)), "upwind_kernel_ms": 1e3 * float(np.median(plain)),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def bench_perf(*, sizes=(250, 500, 1000, 2000), steps=5, out=print):
    """``crowdfv bench perf``: per-step costs on the hall against the yardstick, one process per size."""
    import json
    import subprocess
    import sys

    rows = []
    for n in sizes:
        for scheme in ("upwind", "muscl"):
            code = (f"import json; from crowdfv.bench import perf_one; "
                    f"print(json.dumps(perf_one({n}, steps={steps}, scheme={scheme!r})))")
            r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(f"bench perf at n = {n}: {r.stderr.strip().splitlines()[-1]}")
            rows.append(json.loads(r.stdout.strip().splitlines()[-1]))
    out(f"{'cells':>10s} {'scheme':7s} {'packed%':>7s} {'yard ms':>8s} {'empty':>7s} {'x':>5s} {'step ms':>8s} "
        f"{'x':>6s} {'transp':>7s} {'proj':>8s} {'AS its':>6s} {'CG its':>6s} {'fronts':>7s} {'output':>7s} "
        f"{'RSS MB':>7s}")
    for r in rows:
        y = r["yardstick_ms"]
        out(f"{r['cells']:10,d} {r['scheme']:7s} {r['packed_percent']:7.1f} {y:8.1f} {r['empty_step_ms']:7.1f} "
            f"{r['empty_step_ms'] / y:5.2f} {r['step_ms']:8.1f} {r['step_ms'] / y:6.1f} {r['transport_ms']:7.1f} "
            f"{r['projection_ms']:8.1f} {r['active_set_its']:6.1f} {r['inner_its']:6.1f} {r['fronts_ms']:7.1f} "
            f"{r['output_ms']:7.1f} {r['peak_rss_mb']:7.0f}")
    up = [r for r in rows if r["scheme"] == "upwind"]
    if len(up) > 1:
        slope = np.polyfit(np.log([r["cells"] for r in up]), np.log([r["step_ms"] for r in up]), 1)[0]
        out(f"fitted exponent of the congested upwind step cost vs cells: {slope:.2f}")
    for n in sorted({r["n"] for r in rows}):
        pair = {r["scheme"]: r for r in rows if r["n"] == n}
        if len(pair) == 2:
            m = pair["muscl"]
            out(f"n = {n}: muscl transport / upwind transport = "
                f"{m['transport_ms'] / pair['upwind']['transport_ms']:.2f} in the steps, "
                f"{m['kernel_ms'] / m['upwind_kernel_ms']:.2f} kernel against kernel on the same arrays")
    return rows
