"""``crowdfv plot DIR``: PNG figures of a ``run`` or ``compare`` output folder."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..cli import UsageError, positive_int


def _time(text):
    import argparse

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a time in seconds, got {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"expected a time >= 0 s, got {text}")
    return v


def add_parser(sub):
    p = sub.add_parser("plot", help="PNG figures of an output folder: snapshots, evacuation curves, exit flow",
                       description="Writes snapshots.png (density with the packed front and the crowd's edge; the "
                                   "automaton's persons below in a compare folder), evacuation.png and exit_flow.png "
                                   "and prints their paths.")
    p.add_argument("folder", type=Path, help="the --out folder of crowdfv run or crowdfv compare")
    p.add_argument("--out", type=Path, default=None, help="folder for the figures (default: FOLDER)")
    p.add_argument("--times", type=_time, nargs="+", default=None, metavar="T",
                   help="snapshot times in s (default: 4 from 0 to the 90 %% evacuation time)")
    p.add_argument("--dpi", type=positive_int, default=110, help="resolution of the PNGs (default 110)")
    return p


def main(args) -> int:
    from ..plot import PlotError, plot_folder

    if not args.folder.is_dir():
        raise UsageError(f"crowdfv plot: {args.folder}: no such folder")
    try:
        paths = plot_folder(args.folder, args.out, times=args.times, dpi=args.dpi)
    except PlotError as err:
        raise UsageError(f"crowdfv plot: {err}") from None
    for path in paths:
        print(path)
    sys.stdout.flush()
    return 0
