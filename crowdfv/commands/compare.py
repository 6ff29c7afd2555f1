"""``crowdfv compare SCENE --out DIR``: the continuum model and the automaton on one scene, side by side."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..cli import positive_int
from ..cli import UsageError
from .run import add_record_arguments, check_record_arguments, open_recording, report_recording
from .sweep import add_workers_argument, local_map


def add_parser(sub):
    c = sub.add_parser("compare", help="run the continuum model and the automaton on one scene and compare them",
                       description="Runs both models with the same packing density (the continuum's "
                                   "crowd.max_density is set to the automaton's 1 / ca.cell^2 unless --set gives it) "
                                   "and the same speed; writes OUT/fv/, OUT/ca/, OUT/comparison.csv and "
                                   "OUT/comparison.json.")
    c.add_argument("scene", type=Path, help="scene file (TOML)")
    c.add_argument("--out", type=Path, required=True, help="output folder")
    c.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key with a TOML value, e.g. --set domain.cell=0.05 (repeatable)")
    c.add_argument("--runs", type=positive_int, default=1,
                   help="independent automaton runs (an ensemble: mean and spread; default 1)")
    add_workers_argument(c, "the automaton runs of --runs N")
    c.add_argument("--quiet", action="store_true", help="no progress bar, no final message")
    add_record_arguments(c)
    return c


def main(args) -> int:
    from ..compare import compare_scene, run_comparison

    prog = "crowdfv compare"
    check_record_arguments(args, prog)
    map_runs = None
    if args.workers > 1:
        if args.runs == 1:
            raise UsageError(f"{prog}: --workers runs the automaton runs of --runs N in parallel; add --runs N")
        if args.record is not None:
            raise UsageError(f"{prog}: --record follows the first automaton run in this process; it cannot be "
                             "combined with --workers")
        map_runs = local_map(args.workers, progress=not args.quiet, prog=prog, desc="ca ensemble")
    scene, notes = compare_scene(args.scene, args.overrides)
    check_record_arguments(args, prog, scene)
    progress = not args.quiet
    t0 = time.perf_counter()
    name = f"crowdfv compare {args.scene}"
    with open_recording(args, scene, fv=True, ca=True, name=name, prog=prog) as recording:
        fv_h, ca_h = [], []
        if recording is not None:
            from ..grid import build_grid
            from ..recording import CARecorder, FVRecorder

            fv_h = [FVRecorder(recording.stream, every=args.record_every)]
            ca_h = [CARecorder(recording.stream, every=args.record_every, grid=build_grid(scene))]
        res = run_comparison(scene, out_dir=args.out, runs=args.runs, notes=notes, fv_handlers=fv_h,
                             ca_handlers=ca_h, ensemble_handlers=ca_h if args.runs > 1 else (), progress=progress,
                             map_runs=map_runs)
    if not args.quiet:
        s = res.summary
        tf, tc = s["evacuation_times"]["fv"], s["ca_ensemble"]["evacuation_times"]

        def fmt(v):
            return "-" if v is None else f"{v:.2f} s"

        def fmt_ca(k):
            mean, std = s["evacuation_times"]["ca"][k], tc[k]["std"]
            if mean is None:
                return "-"
            return fmt(mean) + (f" +- {std:.2f}" if std is not None else "")

        ini = s["initial"]
        ca_n = ini["ca_persons"] if isinstance(ini["ca_persons"], int) else f"{ini['ca_persons_mean']:g} (mean)"
        print(f"{args.out}: rho_max = {scene.crowd.max_density:g} persons/m^2, speed {scene.crowd.speed:g} m/s; "
              f"persons: continuum {ini['fv_mass']:.6g}, automaton {ca_n}; "
              f"evacuated 50/90/100 %: continuum {', '.join(fmt(tf[k]) for k in ('50%', '90%', '100%'))}; "
              f"automaton ({s['ca_ensemble']['runs']} run{'s' if s['ca_ensemble']['runs'] > 1 else ''}) "
              f"{', '.join(fmt_ca(k) for k in ('50%', '90%', '100%'))}; largest difference "
              f"{s['difference']['max_persons']:.3g} persons at t = {s['difference']['max_at_t']:g} s; "
              f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
    report_recording(args, fv_h + ca_h)
    return 0
