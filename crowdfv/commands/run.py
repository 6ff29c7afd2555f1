"""``crowdfv run SCENE --out DIR``: run a scene with the continuum model or the automaton."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from ..cli import UsageError, positive_int


def add_parser(sub):
    r = sub.add_parser("run", help="run a scene and write its outputs")
    r.add_argument("scene", type=Path, help="scene file (TOML)")
    r.add_argument("--out", type=Path, required=True, help="output folder")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key with a TOML value, e.g. --set domain.cell=0.05 (repeatable)")
    r.add_argument("--model", choices=("fv", "ca"), default="fv",
                   help="fv: the continuum model (default); ca: the floor-field cellular automaton")
    r.add_argument("--runs", type=positive_int, default=1, help="independent CA runs (ensemble); --model ca only")
    r.add_argument("--quiet", action="store_true", help="no progress bar, no final message")
    return r


def main(args) -> int:
    from ..scene import load_scene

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
        return 0

    from ..simulation import simulate

    res = simulate(scene, out_dir=args.out, progress=progress)
    if not args.quiet:
        s = res.summary
        t100 = s["evacuation_times"]["100%"]
        print(f"{args.out}: {s['steps']} steps, t = {s['t']:g} s, evacuated {s['evacuated']:.4g} of "
              f"{s['initial_mass']:.4g} persons" + (f" (all out at {t100:.2f} s)" if t100 is not None else "")
              + f", mass error {s['mass_error']:.1e}, {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0
