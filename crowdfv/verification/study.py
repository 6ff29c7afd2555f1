"""Convergence study against the exact references (``crowdfv verify``).

Every exact case of :mod:`crowdfv.verification` with a scene file in
``examples/verification/`` is run under refinement of the grid (h halves)
for both transport schemes, then at the middle grid under refinement of the
time step (``cfl``). Errors:

- ``L1``: ``sum |rho - rho_exact| h^2 / initial mass`` at ``t_end``
  (exact density sampled at cell centres);
- ``front``: distance of the packed front (contour of rho at the middle of
  its jump) to the exact one at ``t_end``;
- ``evac``: max over output times of the error of the evacuated fraction;
- ``W1``: Wasserstein-1 distance (m) between the radial mass distributions,
  from their radial CDFs, at ``t_end``.

Observed orders come from successive refinements: ``log2(e_h / e_{h/2})``.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Callable

from . import annulus, corridor, disk, funnel, wall
from .metrics import METRICS
from ..scene import load_scene
from ..simulation import Simulation, single_threaded_blas
from .._paths import examples_dir

__all__ = ["CASES", "Case", "run_case", "convergence_study", "format_table", "observed_orders", "METRICS"]

VERIFICATION_DIR = examples_dir() / "verification"
#: errors below this are round-off (upwind at cfl 1 in 1D is exact): no order is computed from them
ROUND_OFF = 1e-10


@dataclass(frozen=True)
class Case:
    """A verification case: a scene file, its exact solution and which errors apply."""

    name: str
    scene: str
    size: float  # metres across, to turn "cells across" into a cell size
    errors: Callable  # errors(sim, samples) -> dict of metric -> value
    levels: tuple = (50, 100, 200, 400)
    quick_levels: tuple = (50, 100)
    #: time of the field errors (L1, front, W1); default t_end
    t_eval: float | None = None
    description: str = ""
    extra: dict = field(default_factory=dict)


CASES = {
    "wall": Case("wall", "wall.toml", 10.0, wall.errors, levels=(100, 200, 400, 800), quick_levels=(100, 200),
                 description="1D crowd into a wall: b(t) = rho0 t/(1 - rho0)"),
    "disk": Case("disk", "disk.toml", 2.0, disk.errors,
                 description="disk, everyone to the centre: b(t) = sqrt(rho0) t/(1 - sqrt(rho0))"),
    "annulus": Case("annulus", "annulus.toml", 2.0, annulus.errors,
                    t_eval=0.5, description="annulus with exit at r = a: the paper's ODE for b(t), E(t)"),
    "funnel": Case("funnel", "funnel.toml", 1.5, funnel.errors,
                   levels=(38, 75, 150, 300), quick_levels=(38, 75), t_eval=0.5,
                   description="wedge of half-angle pi/4, exit arc at r = a (outflow above the door bound)"),
    "corridor": Case("corridor", "corridor.toml", 10.0, corridor.errors, levels=(100, 200, 400, 800),
                     quick_levels=(100, 200), description="packed block walks rigidly into an exit"),
}


# ---------------------------------------------------------------------------
# runs
# ---------------------------------------------------------------------------
def run_case(case: Case, *, cells: int, scheme: str = "upwind", cfl: float = 0.5, limiter: str = "mc",
             directory=VERIFICATION_DIR, overrides=()) -> dict:
    """Run one case at ``cells`` across; return its errors and wall time (``overrides``: more ``--set`` items)."""
    scene = load_scene(Path(directory) / case.scene, overrides=[
        f"domain.cell={case.size / cells!r}", f"run.scheme={scheme}", f"run.cfl={cfl!r}",
        f"run.limiter={limiter}", *overrides])
    t0 = time.perf_counter()
    t_eval = scene.run.t_end if case.t_eval is None else case.t_eval
    snap = None
    with single_threaded_blas():
        sim = Simulation(scene)
        samples = [(0.0, 0.0)]
        for t_out in sorted(set(sim.output_times()[1:]) | {t_eval}):
            sim.advance_to(t_out)
            samples.append((sim.t, sim.evacuated / sim.initial_mass))
            if snap is None and sim.t >= t_eval - 1e-12:
                snap = SimpleNamespace(rho=sim.rho.copy(), t=sim.t, grid=sim.grid, scene=sim.scene,
                                       rho_max=sim.rho_max, initial_mass=sim.initial_mass)
    wall = time.perf_counter() - t0
    errs = case.errors(snap, samples)
    return {"case": case.name, "scheme": scheme, "cells": cells, "h": scene.domain.cell, "cfl": cfl,
            "steps": sim.steps, "seconds": wall, **{m: errs.get(m, math.nan) for m in METRICS}}


def observed_orders(rows, key="h"):
    """Add ``order_<metric>`` to each row from the previous row of the same case and scheme."""
    out = []
    prev = {}
    for r in rows:
        r = dict(r)
        k = (r["case"], r["scheme"], r.get("study", "h"))
        p = prev.get(k)
        for m in METRICS:
            o = math.nan
            if p is not None and p[m] > ROUND_OFF and r[m] > ROUND_OFF and p[key] != r[key]:
                o = math.log(p[m] / r[m]) / math.log(p[key] / r[key])
            r[f"order_{m}"] = o
        prev[k] = r
        out.append(r)
    return out


def convergence_study(*, quick=False, cases=None, schemes=("upwind", "muscl"), progress=None):
    """All cases x schemes under h refinement, then under cfl refinement at one grid."""
    rows = []
    for name in cases or CASES:
        case = CASES[name]
        levels = case.quick_levels if quick else case.levels
        for scheme in schemes:
            for n in levels:
                r = run_case(case, cells=n, scheme=scheme)
                r["study"] = "h"
                rows.append(r)
                if progress:
                    progress(r)
            for cfl in ((1.0, 0.5) if quick else (1.0, 0.5, 0.25)):
                r = run_case(case, cells=levels[-1] if quick else levels[1], scheme=scheme, cfl=cfl)
                r["study"] = "cfl"
                rows.append(r)
                if progress:
                    progress(r)
    hs = observed_orders([r for r in rows if r["study"] == "h"], key="h")
    cf = observed_orders([r for r in rows if r["study"] == "cfl"], key="cfl")
    return hs + cf


def _f(v, fmt="{:.3e}"):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)


def format_table(rows):
    """The study as a plain-text table (one line per run)."""
    head = (f"{'case':9s} {'scheme':7s} {'study':5s} {'cells':>5s} {'cfl':>5s} {'steps':>6s} {'sec':>7s}  "
            + "  ".join(f"{m:>9s} {'ord':>5s}" for m in METRICS))
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['case']:9s} {r['scheme']:7s} {r['study']:5s} {r['cells']:5d} {r['cfl']:5.2f} {r['steps']:6d} "
            f"{r['seconds']:7.2f}  "
            + "  ".join(f"{_f(r[m]):>9s} {_f(r['order_' + m], '{:.2f}'):>5s}" for m in METRICS))
    return "\n".join(lines)
