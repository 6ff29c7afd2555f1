"""``crowdfv bench WHICH``: benchmarks that print a table (never timed tests)."""

from __future__ import annotations

import sys
from pathlib import Path

from ..cli import positive_int


def add_parser(sub):
    b = sub.add_parser("bench", help="benchmarks that print a table")
    b.add_argument("which", choices=("step", "accuracy", "memory", "longrun", "perf", "sweep"),
                   help="step: one congested step, crowdfv's solver vs a naive one; "
                        "accuracy: error vs wall time for scheme x resolution x cfl (CSV + PNG); "
                        "memory: setup, step cost and peak RSS of the hall at --n x --n cells; "
                        "longrun: mass drift and rho_max excess over --steps steps (default 10 for step, "
                        "use --steps 10000); perf: per-step costs on the hall against a plain upwind step "
                        "at --sizes; sweep: the sweep engine's wall time with 1 and 2 workers on 16 runs of a few "
                        "seconds, and its overhead per run (--quick: 4 short runs)")
    b.add_argument("--n", type=positive_int, default=300, help="step: cells across the hall (default 300)")
    b.add_argument("--steps", type=positive_int, default=10, help="step: timed steps (default 10)")
    b.add_argument("--out", type=Path, default=Path("results/accuracy"),
                   help="accuracy: folder for accuracy.csv and accuracy.png (default results/accuracy)")
    b.add_argument("--sizes", type=positive_int, nargs="+", default=[250, 500, 1000, 2000],
                   help="perf: cells across the hall, below 250 or multiples of 250 (default 250 500 1000 2000)")
    b.add_argument("--quick", action="store_true", help="accuracy: coarse grids only (keeps the command working)")
    b.add_argument("--scene", action="append", choices=("annulus", "room"), default=None,
                   help="accuracy: only this scene (repeatable)")
    return b


def main(args) -> int:
    if args.which == "step":
        from ..bench.step import bench_step

        bench_step(n=args.n, steps=args.steps)
        return 0
    if args.which == "perf":
        from ..bench.perf import bench_perf

        bench_perf(sizes=tuple(args.sizes), steps=args.steps if args.steps != 10 else 5)
        return 0
    if args.which == "longrun":
        from ..bench.longrun import bench_longrun

        bench_longrun(steps=args.steps)
        return 0
    if args.which == "sweep":
        from ..cli import UsageError

        try:
            import distributed  # noqa: F401
        except ImportError:
            raise UsageError("crowdfv bench sweep: needs dask[distributed]: pip install 'crowdfv[sweep]'") from None
        from ..sweep_bench import bench_sweep

        if args.quick:
            bench_sweep(runs=4, cell=0.25, t_end=5.0, noop=4)
        else:
            bench_sweep()
        return 0
    if args.which == "memory":
        from ..bench.memory import bench_memory

        bench_memory(n=args.n, steps=args.steps)
        return 0
    from ..bench.accuracy import bench_accuracy

    def progress(r):
        print(f"  {r['scene']} {r['scheme']} cells={r['cells_across']} cfl={r['cfl']}: {r['seconds']:.1f} s",
              file=sys.stderr, flush=True)

    bench_accuracy(out_dir=args.out, quick=args.quick, progress=progress,
                   scenes=tuple(args.scene or ("annulus", "room")))
    return 0
