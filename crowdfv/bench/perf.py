"""``crowdfv bench perf``: per-step costs of the congested hall against a plain numpy yardstick."""

from __future__ import annotations

import time

from pathlib import Path

import numpy as np

from ..simulation import Simulation, single_threaded_blas
from ..transport import upwind
from .states import congested_state, hall_scene

__all__ = ["bench_perf", "perf_one", "yardstick_upwind", "yardstick_cpu_ms", "yardstick_of_simulation_ms"]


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


def _median_cpu_ms(f, repeat):
    return _median_ms(f, repeat, clock=time.process_time)


def yardstick_cpu_ms(ny, nx, *, repeat=10, seed=0):
    """Median CPU time (ms) of :func:`yardstick_upwind` on an ``ny x nx`` grid of random data.

    CPU time, not wall time: on a machine shared with other work it moves less. Random data in
    the calling process: an upper bound of the yardstick (random signs and, in a fresh process,
    new pages for every temporary cost more); :func:`yardstick_of_simulation_ms` is the one the
    benchmarks quote.

    >>> yardstick_cpu_ms(20, 30, repeat=2) >= 0
    True
    """
    rng = np.random.default_rng(seed)
    rho = rng.uniform(0.0, 1.0, (ny, nx))
    ux, uy = rng.uniform(-1.0, 1.0, (ny, nx + 1)), rng.uniform(-1.0, 1.0, (ny + 1, nx))
    return _median_cpu_ms(lambda: yardstick_upwind(rho, ux, uy, 0.1, 1.0), repeat)


def yardstick_of_simulation_ms(sim, *, repeat=10):
    """Median CPU time (ms) of :func:`yardstick_upwind` on ``sim``'s own density and desired
    velocity, in this process: the yardstick of ``crowdfv bench run`` (``bench perf`` times the
    same step on the same arrays in wall time).

    On the simulation's arrays and in a process that holds the simulation, not on random data in
    a fresh one: measured on 2026-12-17 at 10^6 cells, :func:`yardstick_cpu_ms` took 58-64 ms in a
    fresh process, 30 ms once a simulation had been built in it (the allocator then reuses freed
    memory instead of faulting new pages in), and 23 ms on the simulation's arrays (whose signs
    are not random). Against the inflated figure every step looks cheap.
    """
    def once():
        yardstick_upwind(sim.rho, sim.ux, sim.uy, sim.dt_stable, sim.grid.h)

    once()
    return _median_cpu_ms(once, repeat)


def _median_ms(f, repeat, *, clock=time.perf_counter):
    ts = []
    for _ in range(repeat):
        t0 = clock()
        f()
        ts.append(clock() - t0)
    return 1e3 * float(np.median(ts))


def perf_one(n, *, coarse=None, packed_fraction=0.12, steps=5, scheme="upwind"):
    """One row of ``crowdfv bench perf``: the hall at ``n x n`` cells (see :func:`bench_perf`)."""
    import resource

    import tempfile

    from ..output import FieldsNetCDF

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
        sim.t = src.t
        sim.projector.reset()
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
        with tempfile.TemporaryDirectory() as tmp:  # one output of the streamed fields (float64, fields.nc)
            fields = FieldsNetCDF(Path(tmp) / "fields.nc")
            fields.start(sim)
            output = _median_ms(lambda: (fields.output(sim, sim.row()), None), 3)
            fields.finish(sim, {})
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
            code = (f"import json; from crowdfv.bench.perf import perf_one; "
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
