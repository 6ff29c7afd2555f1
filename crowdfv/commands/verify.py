"""``crowdfv verify [--quick]``: the convergence study against the exact references."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from ..cli import UsageError


def add_parser(sub):
    v = sub.add_parser("verify", help="convergence study against the paper's closed forms (prints a table)")
    v.add_argument("--quick", action="store_true", help="two grids per case (about 20 s) instead of four")
    v.add_argument("--case", action="append", default=None, metavar="NAME",
                   help="only this case (repeatable): wall, disk, annulus, funnel, corridor")
    v.add_argument("--scheme", action="append", default=None, choices=("upwind", "muscl"),
                   help="only this scheme (repeatable)")
    v.add_argument("--csv", type=Path, default=None, help="also write the rows to this CSV file")
    v.add_argument("--step", action="append", default=None, choices=("splitting", "jko", "w2-projection"),
                   help="compare these time steps (repeatable) on coarse grids (crowdfv.wasserstein_study) "
                        "instead of the schemes' study")
    return v


def main(args) -> int:
    from ..verification.study import CASES, METRICS, convergence_study, format_table

    cases = args.case or list(CASES)
    for c in cases:
        if c not in CASES:
            raise UsageError(f"crowdfv verify: --case {c!r}: unknown case; choose from {', '.join(CASES)}")

    def progress(r):
        print(f"  {r['case']} {r['scheme']} {r['study']} cells={r['cells']} cfl={r['cfl']}: {r['seconds']:.1f} s",
              file=sys.stderr, flush=True)

    if args.step:
        from ..wasserstein_study import STEP_LEVELS, format_rows, order_study

        if args.case is None:
            cases = list(STEP_LEVELS)
        for c in cases:
            if c not in STEP_LEVELS:
                raise UsageError(f"crowdfv verify: --case {c!r}: no W2-step study; "
                                 f"choose from {', '.join(STEP_LEVELS)}")

        def progress(r):  # noqa: F811 - the step study's rows
            print(f"  {r['case']} {r['step']} {r['study']} cells={r['cells']} tau={r['tau']:.4g}: {r['seconds']:.1f} s",
                  file=sys.stderr, flush=True)

        rows = order_study(quick=args.quick, cases=tuple(cases), steps=tuple(args.step), progress=progress)
        print(format_rows(rows))
        if args.csv is not None:
            _write_csv(args.csv, rows, ["case", "step", "study", "cells", "h", "tau", "epsilon", "steps", "seconds",
                                        *METRICS, *(f"order_{m}" for m in METRICS)])
        return 0
    rows = convergence_study(quick=args.quick, cases=cases, schemes=tuple(args.scheme or ("upwind", "muscl")),
                             progress=progress)
    print(format_table(rows))
    if args.csv is not None:
        from ..output import atomic_write

        cols = ["case", "scheme", "study", "cells", "h", "cfl", "steps", "seconds", *METRICS,
                *(f"order_{m}" for m in METRICS)]

        def write(tmp):
            with open(tmp, "w", newline="", encoding="utf-8") as fh:
                w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
                w.writeheader()
                w.writerows(rows)

        atomic_write(args.csv, write)
    return 0


def _write_csv(path, rows, cols):
    from ..output import atomic_write

    def write(tmp):
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)

    atomic_write(path, write)
