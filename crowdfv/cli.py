"""Command line: ``crowdfv run SCENE --out DIR [--set KEY=VALUE ...]`` and friends.

Bad input (scene files, flags) prints one line ``error: ...`` naming the
file or the key and exits with status 2; nothing else raises out of here.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import time
from pathlib import Path

__all__ = ["main", "build_parser"]


class UsageError(Exception):
    """A bad command line (printed as one line, exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(f"{self.prog}: {message}")


def _positive_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def build_parser():
    p = _Parser(prog="crowdfv", description="Macroscopic crowd evacuation with hard congestion.")
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    r = sub.add_parser("run", help="run a scene and write its outputs")
    r.add_argument("scene", type=Path, help="scene file (TOML)")
    r.add_argument("--out", type=Path, required=True, help="output folder")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key with a TOML value, e.g. --set domain.cell=0.05 (repeatable)")
    r.add_argument("--model", choices=("fv", "ca"), default="fv",
                   help="fv: the continuum model (default); ca: the floor-field cellular automaton")
    r.add_argument("--runs", type=_positive_int, default=1, help="independent CA runs (ensemble); --model ca only")
    r.add_argument("--quiet", action="store_true", help="no progress bar, no final message")

    b = sub.add_parser("bench", help="benchmarks that print a table")
    b.add_argument("which", choices=("step",), help="step: one congested step, optimised vs naive")
    b.add_argument("--n", type=_positive_int, default=300, help="cells across the hall (default 300)")
    b.add_argument("--steps", type=_positive_int, default=10, help="timed steps (default 10)")
    return p


def main(argv=None) -> int:
    """Entry point of the ``crowdfv`` command; returns the exit status."""
    from .scene import SceneError
    from .simulation import SolverError

    try:
        args = build_parser().parse_args(argv)
        if args.version:
            from . import __version__

            print(__version__)
            return 0
        if args.command is None:
            raise UsageError("crowdfv: a command is required (run, bench); see crowdfv --help")
        if args.command == "run":
            return _run(args)
        if args.command == "bench":
            from .bench import bench_step

            bench_step(n=args.n, steps=args.steps)
            return 0
    except (UsageError, SceneError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except SolverError as err:
        print(f"error: solver: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("error: interrupted; the outputs written so far are kept", file=sys.stderr)
        return 130
    return 0  # pragma: no cover


def _run(args):
    from .scene import load_scene

    if args.runs > 1 and args.model != "ca":
        raise UsageError("crowdfv run: --runs needs --model ca (the continuum model is deterministic)")
    scene = load_scene(args.scene, overrides=args.overrides)
    progress = not args.quiet
    t0 = time.perf_counter()
    if args.model == "ca":
        from baselines import ca

        if args.runs > 1:
            ens = ca.run_ensemble(scene, runs=args.runs, out_dir=args.out, progress=progress)
            if not args.quiet:
                t100 = [t for t in ens.times.get("100%", []) if t is not None]
                print(f"{args.out}: {args.runs} CA runs (seeds {ens.seeds[0]}..{ens.seeds[-1]})"
                      + (f", all out at {np.mean(t100):.2f} +- {np.std(t100):.2f} s in {len(t100)} runs" if t100 else "")
                      + f", {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        else:
            res = ca.run_ca(scene, out_dir=args.out, progress=progress)
            if not args.quiet:
                t100 = res.evacuation_times["100%"]
                print(f"{args.out}: CA seed {res.seed}, {res.steps} steps of {res.dt:.3g} s, evacuated "
                      f"{int(res.evacuated[-1])} of {res.n0} persons"
                      + (f" (all out at {t100:.2f} s)" if t100 is not None else "")
                      + f", {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    else:
        from .simulation import simulate

        res = simulate(scene, out_dir=args.out, progress=progress)
        if not args.quiet:
            s = res.summary
            t100 = s["evacuation_times"]["100%"]
            print(f"{args.out}: {s['steps']} steps, t = {s['t']:g} s, evacuated {s['evacuated']:.4g} of "
                  f"{s['initial_mass']:.4g} persons" + (f" (all out at {t100:.2f} s)" if t100 is not None else "")
                  + f", mass error {s['mass_error']:.1e}, {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0
