"""``crowdfv bench outputs``: what an output costs against a step, and the memory of many outputs.

The hall (``examples/hall.toml``) at ``n x n`` cells, in fresh child processes (so that each one's
peak RSS is its own): one step, then one output (the standard handlers of ``crowdfv run``:
``timeseries.csv``, ``fields.nc``, ``fronts/``), ``outputs`` times over. Two runs:

- ``fields + fronts``: the outputs of ``crowdfv run`` with ``output.fields`` and ``output.fronts`` on;
- ``no fields``: ``timeseries.csv`` only (fields and fronts off).

``only="fields"`` (``--only fields``) or ``"fronts"`` turns one of the two on in the first run,
to tell what each costs.

Per run the table gives the median wall time of a step and of an output (and of each handler),
the resident memory (RSS, ``/proc/self/statm``) once the outputs are open and after the last one,
its peak (``getrusage``), and the growth per output over the second half of the outputs, with what
that growth would add up to at 1,000 outputs (a linear extrapolation, labelled so).
The steps are the hall's first ``outputs`` steps; at 1000 x 1000 the jam at the door forms within the first
1,000 (the pressure solver's arrays appear between steps 500 and 600; after 900 steps 197,478 cells are packed).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

__all__ = ["bench_outputs", "outputs_run"]

#: outputs the extrapolated column refers to (the goal: within 50 MB of a run without fields)
EXTRAPOLATE_TO = 1000


def _rss_mb():
    """Resident memory of this process now (MB)."""
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


def outputs_run(*, n, outputs, fields, fronts, dtype="float64", compress=False, folder):
    """One benchmark run in this process: ``outputs`` times a step and an output of the hall at ``n x n``."""
    from ..output import standard_handlers
    from ..simulation import Simulation, single_threaded_blas
    from .states import hall_scene

    scene = hall_scene(n).replace(output__fields=fields, output__fronts=fronts, output__fields_dtype=dtype,
                                  output__fields_compression=compress)
    with single_threaded_blas():
        sim = Simulation(scene)
        hs = standard_handlers(folder, scene)
        for h in hs:
            h.start(sim)
        row = sim.row()
        for h in hs:
            h.output(sim, row)
        rss_open = _rss_mb()
        steps, outs, rss = [], [], []
        per = {type(h).__name__: [] for h in hs}
        for _ in range(outputs):
            t0 = time.perf_counter()
            sim.step()
            t1 = time.perf_counter()
            row = sim.row(row)
            for h in hs:
                th = time.perf_counter()
                h.output(sim, row)
                per[type(h).__name__].append(time.perf_counter() - th)
            outs.append(time.perf_counter() - t1)
            steps.append(t1 - t0)
            rss.append(_rss_mb())
        for h in hs:
            h.finish(sim, sim.summary(0.0))
    half = len(rss) // 2
    growth = (rss[-1] - rss[half]) / (len(rss) - 1 - half) if len(rss) - 1 > half else 0.0
    size = sum(f.stat().st_size for f in Path(folder).rglob("*") if f.is_file())
    label = " + ".join(name for name, on in (("fields", fields), ("fronts", fronts)) if on) or "no fields"
    return {"run": label, "cells": n * n, "outputs": outputs,
            "step_ms": 1e3 * statistics.median(steps), "output_ms": 1e3 * statistics.median(outs),
            "handlers_ms": {k: 1e3 * statistics.median(v) for k, v in per.items()},
            "rss_open_mb": rss_open, "rss_end_mb": rss[-1],
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "growth_mb_per_output": growth, "written_mb": size / 2 ** 20}


def _child(queue, kwargs):
    queue.put(outputs_run(**kwargs))


def bench_outputs(*, n=1000, outputs=200, dtype="float64", compress=False, only=None, out=print):
    """Both runs (each in a fresh process); prints the table and returns its rows.

    ``only``: ``"fields"`` or ``"fronts"`` to time that output alone against no fields (default both).
    """
    ctx = mp.get_context("spawn")
    rows = []
    for on in (True, False):
        with tempfile.TemporaryDirectory(prefix="crowdfv-bench-outputs-") as folder:
            q = ctx.Queue()
            fields, fronts = on and only != "fronts", on and only != "fields"
            p = ctx.Process(target=_child, args=(q, dict(n=n, outputs=outputs, fields=fields, fronts=fronts,
                                                        dtype=dtype, compress=compress, folder=folder)))
            p.start()
            row = q.get()
            p.join()
            if p.exitcode != 0:
                raise RuntimeError(f"the benchmark's child process failed (exit code {p.exitcode})")
            rows.append(row)
    with_f, without = rows
    out(f"hall {n} x {n} = {n * n:,} cells, {outputs} outputs (one step, then one output), fields {dtype}"
        f"{', compressed' if compress else ''}")
    out(f"{'run':16s} {'step ms':>8s} {'output ms':>10s} {'output/step':>11s} {'RSS open':>9s} {'RSS end':>8s} "
        f"{'peak RSS':>9s} {'MB/output':>10s} {f'+MB at {EXTRAPOLATE_TO}':>11s} {'written MB':>11s}")
    for r in rows:
        out(f"{r['run']:16s} {r['step_ms']:8.1f} {r['output_ms']:10.1f} {r['output_ms'] / r['step_ms']:11.2f} "
            f"{r['rss_open_mb']:9.0f} {r['rss_end_mb']:8.0f} {r['peak_rss_mb']:9.0f} "
            f"{r['growth_mb_per_output']:10.3f} {r['growth_mb_per_output'] * EXTRAPOLATE_TO:11.1f} "
            f"{r['written_mb']:11.0f}")
    out("per output, ms: " + ", ".join(f"{k} {v:.1f}" for k, v in with_f["handlers_ms"].items()))
    extra = with_f["growth_mb_per_output"] - without["growth_mb_per_output"]
    out(f"RSS after {outputs} outputs, {with_f['run']} minus no fields: "
        f"{with_f['rss_end_mb'] - without['rss_end_mb']:.0f} MB "
        f"(peak {with_f['peak_rss_mb'] - without['peak_rss_mb']:.0f} MB); growth per output over the second half: "
        f"{with_f['growth_mb_per_output']:.3f} MB with {with_f['run']}, "
        f"{without['growth_mb_per_output']:.3f} MB without"
        + (f" (linear extrapolation to {EXTRAPOLATE_TO} outputs: {extra * (EXTRAPOLATE_TO - outputs):+.0f} MB more)"
           if outputs < EXTRAPOLATE_TO else ""))
    return rows
