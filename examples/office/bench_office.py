"""Measure the office floor: import and rasterisation time, evacuation times by cell and scheme, and the automaton.

Usage::

    python examples/office/make_office.py
    python examples/office/bench_office.py [--cells 0.05 0.1 0.2] [--ca-runs 5]

Prints markdown tables (the README's figures come from this command).
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

HERE = Path(__file__).parent


def timed(f, *a, **k):
    t = time.perf_counter()
    out = f(*a, **k)
    return out, time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=float, nargs="+", default=[0.05, 0.1, 0.2])
    ap.add_argument("--schemes", nargs="*", default=["upwind", "muscl"], help="none: no continuum runs")
    ap.add_argument("--ca-runs", type=int, default=5)
    args = ap.parse_args(argv)

    from crowdfv.grid import build_grid
    from crowdfv.scene import load_scene
    from crowdfv.simulation import Simulation

    warnings.simplefilter("ignore", UserWarning)  # the annotation layer's "ignored" line
    print("| plan | import (s) | " + " | ".join(f"rasterise {h:g} m (s)" for h in args.cells) + " | cells at "
          f"{min(args.cells):g} m |")
    print("|---" * (3 + len(args.cells)) + "|")
    scenes = {}
    for name in ("office.toml", "office_geojson.toml"):
        scene, t_import = timed(load_scene, HERE / name)
        scenes[name] = scene
        times, shape = [], None
        for h in args.cells:
            g, t = timed(build_grid, scene, cell=h)
            times.append(t)
            if h == min(args.cells):
                shape = f"{g.nx} x {g.ny}"
        print(f"| {scene.domain.plan.name} | {t_import:.2f} | " + " | ".join(f"{t:.2f}" for t in times)
              + f" | {shape} |")

    if args.schemes:
        print()
        print("| scheme | cell (m) | persons | 50 % (s) | 90 % (s) | 100 % (s) | stair A share | wall (s) |")
        print("|---|---|---|---|---|---|---|---|")
    base = scenes["office.toml"]
    for scheme in args.schemes:
        for h in args.cells:
            run = dict(run__scheme=scheme, run__limiter="mc") if scheme == "muscl" else dict(run__scheme=scheme)
            s = base.replace(domain__cell=h, output__fields=False, output__fronts=False, **run)
            sim = Simulation(s)
            res, wall = timed(sim.run)
            ev = sim.evacuation_times
            share = res.summary["exits"]["stair A"]["share"]
            print(f"| {scheme}{' (mc)' if scheme == 'muscl' else ''} | {h:g} | {sim.initial_mass:.1f} | "
                  f"{ev[0.5]:.2f} | {ev[0.9]:.2f} | {ev[1.0] if ev[1.0] is None else round(ev[1.0], 2)} | "
                  f"{share:.3f} | {wall:.1f} |", flush=True)

    if args.ca_runs:
        import numpy as np

        from baselines.ca import run_ca

        s = base.replace(run__t_end=150.0)
        rows = []
        for seed in range(args.ca_runs):
            r, wall = timed(run_ca, s, seed=seed)
            ev = r.summary["evacuation_times"]
            rows.append((r.summary["initial_persons"], ev["50%"], ev["90%"], ev["100%"], wall))
        a = np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)
        m, sd = np.nanmean(a, axis=0), np.nanstd(a, axis=0)
        print()
        print(f"| automaton (ca.cell {s.ca.cell:g} m, {args.ca_runs} seeds) | persons | 50 % (s) | 90 % (s) "
              "| 100 % (s) | wall per run (s) |")
        print("|---|---|---|---|---|---|")
        print(f"| mean +- sd | {m[0]:.0f} | {m[1]:.1f} +- {sd[1]:.1f} | {m[2]:.1f} +- {sd[2]:.1f} | "
              f"{m[3]:.1f} +- {sd[3]:.1f} | {m[4]:.1f} |")


if __name__ == "__main__":
    main()
