"""``crowdfv bench run``: whole ``crowdfv run`` processes, timed from outside, outputs on.

A step measured alone hides what a run pays around it: outputs, the landing steps at output
times, the fronts, fallbacks after a short step. This benchmark starts ``crowdfv run`` as a child
process for each scene x cell x output cadence (fields and fronts on), times the process
(wall clock, start-up and imports included), reads the run's own ``summary.json`` and the
child's peak RSS (``os.wait4``), and prints one table row per run; with ``repeat > 1`` the
wall-time figures are medians over the repeats. Before the timed runs of a scene, one untimed
run of ``warmup`` simulated seconds (same cell and cadence) fills numba's kernel cache, so that
a timed run does not pay for compiling the kernels of a fresh installation.

Examples
--------
>>> spec = RunSpec(scene="room.toml", cell=0.5, output_every=1.0, t_end=2.0)
>>> run_command(spec, out_dir="o", python="python")[:4]
['python', '-m', 'crowdfv', 'run']
>>> run_overrides(spec)
['domain.cell=0.5', 'run.output_every=1.0', 'output.fields=true', 'output.fronts=true', 'run.t_end=2.0']
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from .._paths import examples_dir

__all__ = ["RunSpec", "RunRow", "scene_path", "DEFAULT_SCENES", "run_overrides", "run_command", "time_run",
           "bench_runs", "format_table", "machine_line", "yardstick_line", "COLUMNS"]

#: the scenes ``crowdfv bench run`` times by default: name in ``examples/`` and cell size (m)
DEFAULT_SCENES = (("room.toml", 0.1), ("hall.toml", 0.2), ("hall10k.toml", 0.2))
#: the output cadences (s) timed by default
DEFAULT_OUTPUT_EVERY = (0.5, 5.0)

#: column headers of the table, in order
COLUMNS = ("scene", "cells", "output_every", "wall s", "CPU s", "steps", "pressure steps", "ms/step", "sim s/wall s",
           "lcp_fallbacks", "dt halvings", "everyone out s", "peak RSS MB")
_KB_PER_MB = 1024  # ru_maxrss is in kB on Linux


@dataclass(frozen=True)
class RunSpec:
    """One timed run: a scene file (a name in ``examples/`` or a path), its cell and output cadence.

    ``t_end`` (s), when given, replaces the scene's ``run.t_end`` (an upper limit: runs still end
    once everyone is out). ``overrides`` are further ``--set KEY=VALUE`` items.
    """

    scene: str
    cell: float
    output_every: float
    t_end: float | None = None
    overrides: tuple[str, ...] = ()

    @property
    def path(self) -> Path:
        return scene_path(self.scene)


def scene_path(name) -> Path:
    """A scene file: ``name`` itself if it is a file, else the file of that name in ``examples/``.

    >>> scene_path("hall10k.toml").name
    'hall10k.toml'
    """
    p = Path(name)
    return p if p.is_file() else examples_dir() / name


@dataclass(frozen=True)
class RunRow:
    """The measured figures of one run (medians over the repeats for the wall-clock ones)."""

    scene: str
    cells: int
    output_every: float
    wall_seconds: float
    cpu_seconds: float  # user + system time of the child process
    steps: int
    pressure_steps: int
    simulated_seconds: float
    lcp_fallbacks: int
    dt_halvings: int
    everyone_out: float | None
    peak_rss_mb: float
    repeats: int = 1
    ny: int = 0  # the grid's shape
    nx: int = 0

    @property
    def ms_per_step(self) -> float:
        return 1e3 * self.wall_seconds / self.steps if self.steps else float("nan")

    @property
    def simulated_per_wall(self) -> float:
        return self.simulated_seconds / self.wall_seconds if self.wall_seconds > 0 else float("nan")

    def cells_of_table(self):
        return (self.scene, f"{self.cells:,}", f"{self.output_every:g}", f"{self.wall_seconds:.1f}",
                f"{self.cpu_seconds:.1f}", str(self.steps),
                str(self.pressure_steps), f"{self.ms_per_step:.2f}", f"{self.simulated_per_wall:.2f}",
                str(self.lcp_fallbacks), str(self.dt_halvings),
                "-" if self.everyone_out is None else f"{self.everyone_out:.1f}", f"{self.peak_rss_mb:.0f}")


def run_overrides(spec: RunSpec) -> list[str]:
    """The ``--set`` items of a run: cell, output cadence, fields and fronts on, then ``t_end`` and the rest."""
    items = [f"domain.cell={spec.cell!r}", f"run.output_every={spec.output_every!r}",
             "output.fields=true", "output.fronts=true"]
    if spec.t_end is not None:
        items.append(f"run.t_end={spec.t_end!r}")
    return items + list(spec.overrides)


def run_command(spec: RunSpec, *, out_dir, python=None) -> list[str]:
    """The ``crowdfv run`` command line of ``spec`` (as a list), writing to ``out_dir``."""
    cmd = [python or sys.executable, "-m", "crowdfv", "run", str(spec.path), "--out", str(out_dir), "--quiet"]
    for item in run_overrides(spec):
        cmd += ["--set", item]
    return cmd


def time_run(spec: RunSpec, *, out_dir, env=None):
    """Run ``spec`` as a child process; ``(wall seconds, summary dict, peak RSS in MB, CPU seconds)``.

    CPU seconds are the child's user + system time: on a machine shared with other work they
    move less than the wall time.

    Raises ``RuntimeError`` with the child's last stderr line if the run fails.
    """
    cmd = run_command(spec, out_dir=out_dir)
    environment = dict(os.environ if env is None else env)
    environment.setdefault("OPENBLAS_NUM_THREADS", "1")
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, env=environment)
        _, status, usage = os.wait4(proc.pid, 0)  # this child's own rusage (peak RSS)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            err.seek(0)
            lines = err.read().decode(errors="replace").strip().splitlines()
            raise RuntimeError(f"{' '.join(cmd)}: exit status {proc.returncode}: {lines[-1] if lines else ''}")
    summary = json.loads((Path(out_dir) / "summary.json").read_text())
    return wall, summary, usage.ru_maxrss / _KB_PER_MB, usage.ru_utime + usage.ru_stime


def _row(spec, walls, cpus, summary, rss):
    comp = summary["components"]
    g = summary["grid"]
    return RunRow(scene=Path(spec.scene).name, cells=int(g["nx"] * g["ny"]), output_every=spec.output_every,
                  wall_seconds=statistics.median(walls), cpu_seconds=statistics.median(cpus),
                  steps=int(summary["steps"]),
                  pressure_steps=int(comp["pressure_steps"]), simulated_seconds=float(summary["t"]),
                  lcp_fallbacks=int(comp["lcp_fallbacks"]), dt_halvings=int(comp["dt_halvings"]),
                  everyone_out=summary["evacuation_times"]["100%"], peak_rss_mb=max(rss), repeats=len(walls),
                  ny=int(g["ny"]), nx=int(g["nx"]))


#: simulated seconds of the untimed warm-up run of each scene
WARMUP_SECONDS = 20.0


def bench_runs(specs, *, repeat=1, warmup=WARMUP_SECONDS, out=print, progress=None, keep=None):
    """Time each :class:`RunSpec` ``repeat`` times as a whole ``crowdfv run``; print the table, return the rows.

    ``warmup``: simulated seconds of an untimed run of each distinct scene, cell and overrides
    before its timed runs (0: none). ``keep``: a folder to keep the runs' outputs in (one subfolder
    per run); default a temporary folder. ``progress(spec, k, wall)`` is called after each
    process (``k = -1`` for the warm-up).
    """
    import dataclasses

    specs = list(specs)
    rows = []
    warmed = set()
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="crowdfv-bench-run-") as tmp:
        base = Path(keep) if keep is not None else Path(tmp)
        for n, spec in enumerate(specs):
            key = (spec.scene, spec.cell, spec.overrides)
            if warmup > 0 and key not in warmed:
                warm = dataclasses.replace(spec, t_end=min(warmup, spec.t_end or warmup))
                wall, *_ = time_run(warm, out_dir=Path(tmp) / f"warmup-{n:02d}")
                warmed.add(key)
                if progress is not None:
                    progress(warm, -1, wall)
            walls, cpus, rss = [], [], []
            for k in range(repeat):
                folder = base / f"{n:02d}-{Path(spec.scene).stem}-{spec.cell:g}-{spec.output_every:g}-{k}"
                wall, summary, peak, cpu = time_run(spec, out_dir=folder)
                walls.append(wall)
                cpus.append(cpu)
                rss.append(peak)
                if progress is not None:
                    progress(spec, k, wall)
            rows.append(_row(spec, walls, cpus, summary, rss))
    format_table(rows, out=out)
    out(yardstick_line(rows, specs))
    out(machine_line(load0))
    return rows


def yardstick_line(rows, specs):
    """The yardstick of ``crowdfv bench perf`` (a numpy upwind step on the scene's own arrays, CPU
    time, :func:`~crowdfv.bench.perf.yardstick_of_simulation_ms`) on each row's scene and grid,
    and each row's CPU time per step over it (outputs, fronts, start-up and landing steps included)."""
    from ..scene import load_scene
    from ..simulation import Simulation, single_threaded_blas
    from .perf import yardstick_of_simulation_ms

    parts = []
    measured = {}
    for r, spec in zip(rows, specs):
        key = (str(spec.path), spec.cell, spec.overrides)
        if key not in measured:
            with single_threaded_blas():
                sim = Simulation(load_scene(spec.path, overrides=run_overrides(spec)))
                measured[key] = yardstick_of_simulation_ms(sim)
            del sim
        y = measured[key]
        per_step = 1e3 * r.cpu_seconds / r.steps if r.steps else float("nan")
        parts.append(f"{r.scene} {r.cells:,} cells: {y:.2f} ms, CPU per step {per_step:.2f} ms = "
                     f"{per_step / y:.1f}x" if y > 0 else f"{r.scene}: -")
    return "yardstick (numpy upwind step on the scene's arrays, CPU ms): " + "; ".join(parts)


def machine_line(load_before):
    """One line on the machine: CPUs and the 1-minute load average before and after (other work on it)."""
    return (f"{os.cpu_count()} CPUs; load average (1 min) {load_before:.1f} before, {os.getloadavg()[0]:.1f} after; "
            f"Python {sys.version.split()[0]}")


def format_table(rows, *, out=print):
    """Print ``rows`` as a Markdown table (the README's format)."""
    out("| " + " | ".join(COLUMNS) + " |")
    out("|" + "---|" * len(COLUMNS))
    for r in rows:
        out("| " + " | ".join(r.cells_of_table()) + " |")
