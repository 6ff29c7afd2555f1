"""``crowdfv run SCENE --out DIR``: run a scene with the continuum model or the automaton."""

from __future__ import annotations

import contextlib
import sys
import time
from pathlib import Path

import numpy as np

from ..cli import UsageError, positive_float, positive_int
from .sweep import add_workers_argument, local_map


def add_parser(sub):
    r = sub.add_parser("run", help="run a scene and write its outputs")
    r.add_argument("scene", type=Path, help="scene file (TOML)")
    r.add_argument("--out", type=Path, required=True, help="output folder")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key with a TOML value, e.g. --set domain.cell=0.05 (repeatable)")
    r.add_argument("--model", choices=("fv", "ca"), default="fv",
                   help="fv: the continuum model (default); ca: the floor-field cellular automaton")
    r.add_argument("--runs", type=positive_int, default=1, help="independent CA runs (ensemble); --model ca only")
    add_workers_argument(r, "the runs of --runs N")
    r.add_argument("--quiet", action="store_true", help="no progress bar, no final message")
    r.add_argument("--resume", action="store_true",
                   help="continue a killed or interrupted run from OUT/checkpoint.npz (same scene and --set)")
    r.add_argument("--checkpoint-every", type=positive_float, default=60.0, metavar="SECONDS",
                   help="write OUT/checkpoint.npz every SECONDS of wall time (default 60)")
    add_record_arguments(r)
    return r


def add_record_arguments(parser):
    """``--record FILE.rrd`` and ``--record-every SECONDS`` (shared by ``run`` and ``compare``)."""
    parser.add_argument("--record", type=Path, default=None, metavar="FILE.rrd",
                        help="also write a Rerun recording (view it with: rerun FILE.rrd)")
    parser.add_argument("--record-every", type=positive_float, default=None, metavar="SECONDS",
                        help="simulated seconds between recorded frames (default: every output, run.output_every); "
                             "the time series are recorded at every output")


def check_record_arguments(args, prog, scene=None):
    """One-line errors for bad recording flags (``scene``: also check ``--record-every`` against it)."""
    if args.record is None:
        if args.record_every is not None:
            raise UsageError(f"{prog}: --record-every needs --record FILE.rrd")
        return
    if args.record.suffix != ".rrd":
        raise UsageError(f"{prog}: --record: expected a file name ending in .rrd, got {str(args.record)!r}")
    if args.record.is_dir():
        raise UsageError(f"{prog}: --record: {str(args.record)!r} is a folder, expected a .rrd file")
    every = args.record_every
    if scene is not None and every is not None and every < scene.run.output_every * (1 - 1e-9):
        raise UsageError(f"{prog}: --record-every {every:g} s is finer than run.output_every = "
                         f"{scene.run.output_every:g} s (frames are taken at outputs); "
                         f"add --set run.output_every={every:g}")


def open_recording(args, scene, *, fv, ca, name, prog):
    """The :class:`crowdfv.recording.Recording` of ``--record`` (a context), or ``nullcontext(None)``.

    Rerun is imported here, and only when recording.
    """
    if args.record is None:
        return contextlib.nullcontext(None)
    from ..recording import Recording, blueprint

    try:  # fail before the run (and before rerun buffers anything) when the file cannot be written
        args.record.parent.mkdir(parents=True, exist_ok=True)
        with open(args.record, "wb"):
            pass
    except OSError as err:
        raise UsageError(f"{prog}: --record: cannot write {str(args.record)!r} ({err.strerror or err})") from None
    return Recording(args.record, blueprint=blueprint(fv=fv, ca=ca, scene=scene), name=name)


def report_recording(args, recorders):
    """One line on stderr: the recording's file, size and frames."""
    if args.record is None or args.quiet:
        return
    size = args.record.stat().st_size
    frames = ", ".join(f"{len(r.frame_times)} {r.prefix.strip('/')} frames" for r in recorders)
    print(f"{args.record}: Rerun recording, {size / 2**20:.2f} MiB ({frames}); view it with: rerun {args.record}",
          file=sys.stderr)


class _StopOnSigint:
    """First Ctrl-C: ask the run to stop at the next step boundary; a second one stops at once."""

    def __init__(self):
        self.requested = False

    def __enter__(self):
        import signal

        self._old = signal.getsignal(signal.SIGINT)

        def handler(signum, frame):
            self.requested = True
            signal.signal(signal.SIGINT, signal.default_int_handler)

        signal.signal(signal.SIGINT, handler)
        return self

    def __exit__(self, *exc):
        import signal

        signal.signal(signal.SIGINT, self._old)
        return False

    def __call__(self):
        return self.requested


def main(args) -> int:
    from ..scene import load_scene

    if args.runs > 1 and args.model != "ca":
        raise UsageError("crowdfv run: --runs needs --model ca (the continuum model is deterministic)")
    if args.resume and args.model == "ca":
        raise UsageError("crowdfv run: --resume is for the continuum model (a CA run is cheap to redo)")
    check_record_arguments(args, "crowdfv run")
    map_runs = None
    if args.workers > 1:
        if args.runs == 1:
            raise UsageError("crowdfv run: --workers runs the runs of --runs N in parallel; one run is one process")
        if args.record is not None:
            raise UsageError("crowdfv run: --record follows the first run in this process; it cannot be combined "
                             "with --workers")
        map_runs = local_map(args.workers, progress=not args.quiet, prog="crowdfv run", desc="ca ensemble")
    if args.record is not None and args.resume:
        raise UsageError("crowdfv run: --record cannot be combined with --resume (a recording starts at t = 0)")
    scene = load_scene(args.scene, overrides=args.overrides)
    check_record_arguments(args, "crowdfv run", scene)
    name = f"crowdfv run {args.scene} --model {args.model}"
    progress = not args.quiet
    t0 = time.perf_counter()
    if args.model == "ca":
        from baselines import ca

        with open_recording(args, scene, fv=False, ca=True, name=name, prog="crowdfv run") as recording:
            recorders = []
            if recording is not None:
                from ..recording import CARecorder

                recorders = [CARecorder(recording.stream, every=args.record_every)]
            if args.runs > 1:
                ens = ca.run_ensemble(scene, runs=args.runs, out_dir=args.out, progress=progress, handlers=recorders,
                                      map_runs=map_runs)
                for r in recorders:
                    r.ensemble(ens.t, ens.mean_evacuated, ens.std_evacuated)
            else:
                res = ca.run_ca(scene, out_dir=args.out, progress=progress, handlers=recorders)
        if args.runs > 1:
            if not args.quiet:
                t100 = [t for t in ens.times.get("100%", []) if t is not None]
                print(f"{args.out}: {args.runs} CA runs (seeds {ens.seeds[0]}..{ens.seeds[-1]})"
                      + (f", all out at {np.mean(t100):.2f} +- {np.std(t100):.2f} s in {len(t100)} runs"
                         if t100 else "")
                      + f", {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        else:
            if not args.quiet:
                t100 = res.evacuation_times["100%"]
                print(f"{args.out}: CA seed {res.seed}, {res.steps} steps of {res.dt:.3g} s, evacuated "
                      f"{int(res.evacuated[-1])} of {res.n0} persons"
                      + (f" (all out at {t100:.2f} s)" if t100 is not None else "")
                      + f", {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        report_recording(args, recorders)
        return 0

    from ..run import Interrupted
    from ..simulation import simulate

    try:
        with open_recording(args, scene, fv=True, ca=False, name=name, prog="crowdfv run") as recording, \
                _StopOnSigint() as stop:
            recorders = []
            if recording is not None:
                from ..recording import FVRecorder

                recorders = [FVRecorder(recording.stream, every=args.record_every)]
            res = simulate(scene, out_dir=args.out, progress=progress, checkpoint_every=args.checkpoint_every,
                           resume=args.resume, stop=stop, handlers=recorders)
    except Interrupted as err:
        cmd = " ".join(["crowdfv", "run", str(args.scene), "--out", str(args.out),
                        *(f"--set {o!r}" if " " in o else f"--set {o}" for o in args.overrides), "--resume"])
        print(f"error: interrupted at t = {err.result.simulation.t:.6g} s; the outputs so far are in {args.out}; "
              f"resume with: {cmd}", file=sys.stderr)
        return 130
    if not args.quiet:
        s = res.summary
        t100 = s["evacuation_times"]["100%"]
        print(f"{args.out}: {s['steps']} steps, t = {s['t']:g} s, evacuated {s['evacuated']:.4g} of "
              f"{s['initial_mass']:.4g} persons" + (f" (all out at {t100:.2f} s)" if t100 is not None else "")
              + f", mass error {s['mass_error']:.1e}, {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    report_recording(args, recorders)
    return 0
