"""Validation: measured bottleneck flows and the standard evacuation test cases (``crowdfv validate``).

Two studies, each a pure function that runs the models and returns rows;
printing and files are separate (:func:`format_kretz`, :func:`write_kretz`,
:func:`format_standard`, :func:`write_standard`).

``kretz`` (:func:`kretz_validation`)
    The flows measured by Kretz, Grünebohm & Schreckenberg (J. Stat. Mech.
    2006, P10014) through bottlenecks of width b = 0.4-1.2 m, against the
    scene ``examples/validation/bottleneck.toml`` (a waiting crowd in a room
    in front of a 0.4 m long corridor of width b, the exit right behind it;
    :func:`bottleneck_scene` varies b) for three models: the continuum seed
    model (exits without capacity), the continuum model with one door
    capacity fitted to the data (:func:`fit_capacity`) and the floor-field
    automaton (several seeds).
``standard`` (:func:`standard_validation`)
    RiMEA tests 1, 6, 9 and 12 and NIST TN 1822 test 5.2 on the scenes of
    ``examples/standard/``, each with its pass criterion (:data:`CASES`).

How flows are measured
----------------------
The *steady flow* of a run (:func:`steady_flow`) is the slope of the
evacuated count between the times at which 10 % and 60 % of the initial
crowd have left: ``0.5 N / (t60 - t10)``, the crossing times interpolated
linearly between samples (every step of either model). It leaves out the
start (the first persons reach the door) and the tail (the room empties and
the jam dissolves). The *peak flow* (:func:`peak_flow`, NIST 5.2) is the
largest mean flow over any 1 s window.

Door widths on the grids
------------------------
The continuum grid (0.1 m; 0.2 m with ``--quick``) represents every
bottleneck of the data exactly (:func:`door_width`, the faces between exit
and floor cells, is checked to equal b). The automaton keeps its 0.4 m
lattice (one person per cell, 6.25 persons/m^2: a smaller cell would change
the model, not only its resolution); a lattice cell that a wall touches is
solid, so its bottleneck is b rounded *down* to whole cells (0.4-0.7 m ->
0.4 m, 0.8-1.0 m -> 0.8 m, 1.2 m -> 1.2 m), reported as ``ca_width_m``.
Every edge of the bottleneck scene lies on multiples of 0.4 m so that
nothing else is rounded.

Examples
--------
>>> round(steady_flow([0, 1, 2, 3], [0, 2, 4, 6], total=6.0), 12)
2.0
>>> fit_capacity([0.5, 1.0], [1.0, 2.0])
2.0
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .scene import SceneError, load_scene
from ._paths import examples_dir

__all__ = [
    "DATA_FILE", "default_data_path", "read_kretz", "fit_capacity", "crossing_time", "steady_flow", "peak_flow",
    "door_width", "bottleneck_scene", "Curve", "run_continuum", "run_automaton", "kretz_validation",
    "format_kretz", "write_kretz", "plot_kretz", "CASES", "standard_validation", "format_standard",
    "write_standard", "KRETZ_COLUMNS", "STANDARD_COLUMNS", "FLOW_WINDOW",
]

EXAMPLES = examples_dir()
#: the bottleneck scene template of ``crowdfv validate kretz``
BOTTLENECK_TOML = EXAMPLES / "validation" / "bottleneck.toml"
#: the scenes of ``crowdfv validate standard``
STANDARD_DIR = EXAMPLES / "standard"
#: the measured flows (Kretz, Grünebohm & Schreckenberg, J. Stat. Mech. 2006 P10014), shipped in
#: ``examples/validation/`` (package data)
DATA_FILE = "kretz2006_bottleneck_flow.tsv"
#: evacuated fractions between which :func:`steady_flow` takes the slope
FLOW_WINDOW = (0.1, 0.6)

# Geometry of the bottleneck (examples/validation/bottleneck.toml, which must agree: tested).
_WALL_X = (5.2, 6.0)     # the wall holding the bottleneck: the corridor is x in [5.2, 5.6]
_EXIT_X = (5.6, 6.0)     # the exit right behind the corridor
_ROOM_Y = (0.0, 6.0)     # the room's width
_ALIGN = 0.4             # corridor edges lie on multiples of this (the automaton's lattice)


def default_data_path() -> Path:
    """The shipped measured flows, ``examples/validation/kretz2006_bottleneck_flow.tsv``."""
    return EXAMPLES / "validation" / DATA_FILE


def _version():
    from . import __version__

    return __version__


# ----------------------------------------------------------------------------
# data, fit and measurements (pure)
# ----------------------------------------------------------------------------
def read_kretz(path):
    """Read the measured bottleneck flows: ``(width_m, flow_persons_per_s)`` arrays, one entry per run.

    The file is tab- (or white-space-) separated with ``#`` comments and one
    header line. Problems raise :class:`~crowdfv.scene.SceneError` naming
    the file (and the line).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    widths, flows : ndarray
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError(str(path), "", "no such file (the measured flows; give another with --data PATH)") \
            from None
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(str(path), "", f"cannot read the file ({err.__class__.__name__}: {err})") from None
    rows, header = [], False
    for n, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if not header:
            header = True
            try:
                [float(p) for p in parts]
            except ValueError:
                continue  # the header line
        if len(parts) != 2:
            raise SceneError(str(path), f"line {n}", f"expected 2 columns (width_m, flow_persons_per_s), "
                             f"got {len(parts)}")
        try:
            b, j = float(parts[0]), float(parts[1])
        except ValueError:
            raise SceneError(str(path), f"line {n}", f"expected two numbers, got {line!r}") from None
        if not (math.isfinite(b) and math.isfinite(j) and b > 0 and j > 0):
            raise SceneError(str(path), f"line {n}", f"width and flow must be finite and > 0, got {line!r}")
        rows.append((b, j))
    if not rows:
        raise SceneError(str(path), "", "no data rows")
    a = np.array(rows)
    return a[:, 0], a[:, 1]


def fit_capacity(widths, flows):
    """The specific capacity ``c`` (persons/(m s)) of ``flow = c * width`` by least squares.

    ``c = sum(b J) / sum(b^2)``, minimising ``sum (J - c b)^2`` over all rows.

    >>> fit_capacity([0.4, 0.8], [0.8, 1.6])
    2.0
    """
    b = np.asarray(widths, dtype=float)
    j = np.asarray(flows, dtype=float)
    return float(np.dot(b, j) / np.dot(b, b))


def crossing_time(t, count, level):
    """First time at which ``count`` reaches ``level``, interpolated linearly between samples; nan if never.

    >>> crossing_time([0, 1, 2], [0, 2, 4], 3)
    1.5
    >>> crossing_time([0, 1], [0, 1], 5)
    nan
    """
    t = np.asarray(t, dtype=float)
    c = np.asarray(count, dtype=float)
    idx = np.flatnonzero(c >= level)
    if idx.size == 0:
        return float("nan")
    k = int(idx[0])
    if k == 0 or c[k] == c[k - 1]:
        return float(t[k])
    return float(t[k - 1] + (level - c[k - 1]) / (c[k] - c[k - 1]) * (t[k] - t[k - 1]))


def steady_flow(t, evacuated, total, window=FLOW_WINDOW):
    """Slope of the evacuated count between the fractions ``window`` of ``total`` (persons/s).

    ``(hi - lo) total / (t_hi - t_lo)`` with the crossing times of
    :func:`crossing_time`; nan when ``hi`` is never reached.

    >>> steady_flow([0, 10, 20], [0, 5, 10], total=10.0)
    0.5
    """
    lo, hi = window
    t_lo = crossing_time(t, evacuated, lo * total)
    t_hi = crossing_time(t, evacuated, hi * total)
    if not (math.isfinite(t_lo) and math.isfinite(t_hi)) or t_hi <= t_lo:
        return float("nan")
    return (hi - lo) * total / (t_hi - t_lo)


def peak_flow(t, evacuated, window=1.0):
    """Largest mean flow over any ``window`` seconds (persons/s), windows starting at the samples.

    >>> peak_flow([0, 1, 2, 3], [0, 1, 4, 5], window=1.0)
    3.0
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(evacuated, dtype=float)
    start = t[t + window <= t[-1] + 1e-12]
    if start.size == 0:
        return float("nan")
    return float(np.max((np.interp(start + window, t, e) - np.interp(start, t, e)) / window))


def door_width(grid):
    """The doors' width as the grid has them: faces between exit and floor cells, times ``h`` (m).

    >>> from crowdfv.grid import Grid
    >>> floor = np.zeros((3, 3), bool); floor[:, :2] = True
    >>> exit = np.zeros((3, 3), bool); exit[1:, 2] = True
    >>> door_width(Grid.from_masks(floor, exit, h=0.5))
    1.0
    """
    f, e = grid.floor, grid.exit
    faces = (np.count_nonzero(e[:, 1:] & f[:, :-1]) + np.count_nonzero(e[:, :-1] & f[:, 1:])
             + np.count_nonzero(e[1:, :] & f[:-1, :]) + np.count_nonzero(e[:-1, :] & f[1:, :]))
    return float(faces * grid.h)


def _bottleneck_edges(width):
    """``(y_lo, y_hi)`` of a bottleneck of ``width``: centred in the room, edges on multiples of 0.4 m."""
    y0, y1 = _ROOM_Y
    lo = y0 + _ALIGN * math.floor((y1 - y0 - width) / (2 * _ALIGN) + 0.5)
    return round(lo, 9), round(lo + width, 9)


def bottleneck_scene(width, *, cell=None, capacity=None, template=BOTTLENECK_TOML, overrides=()):
    """The bottleneck scene with a corridor of ``width`` (m), by overriding the template's walls and exit.

    The corridor (0.4 m long, x in [5.2, 5.6]) is centred in the 6 m wide
    room with its lower edge on a multiple of 0.4 m, so that a grid of
    ``cell`` dividing 0.1 m represents every width of the data exactly
    (checked: :func:`door_width` of the continuum grid equals ``width``).

    Parameters
    ----------
    width : float
        Bottleneck width b (m).
    cell : float, optional
        Overrides ``domain.cell``.
    capacity : float, optional
        Door capacity of the exit (persons/(m s)); None: the seed model.
    overrides : sequence of str
        Further ``KEY=VALUE`` overrides.

    >>> s = bottleneck_scene(0.5, capacity=1.8)
    >>> [w.bbox for w in s.domain.wall], s.domain.exit[0].capacity
    ([(5.2, 0.0, 6.0, 2.8), (5.2, 3.3, 6.0, 6.0)], 1.8)
    """
    lo, hi = _bottleneck_edges(width)
    x0, x1 = _WALL_X
    e0, e1 = _EXIT_X
    y0, y1 = _ROOM_Y
    walls = [f"{{rect = [{x0!r}, {y0!r}, {x1!r}, {lo!r}]}}", f"{{rect = [{x0!r}, {hi!r}, {x1!r}, {y1!r}]}}"]
    cap = "" if capacity is None else f", capacity = {float(capacity)!r}"
    ov = [f"domain.wall=[{', '.join(walls)}]", f"domain.exit=[{{rect = [{e0!r}, {lo!r}, {e1!r}, {hi!r}]{cap}}}]"]
    if cell is not None:
        ov.append(f"domain.cell={float(cell)!r}")
    return load_scene(template, overrides=ov + list(overrides))


# ----------------------------------------------------------------------------
# running the models
# ----------------------------------------------------------------------------
@dataclass
class Curve:
    """A run sampled at every step: times, evacuated persons, and what the probe recorded."""

    t: np.ndarray
    evacuated: np.ndarray
    total: float
    steps: int
    seconds: float
    probes: dict = field(default_factory=dict)
    evacuation_times: dict = field(default_factory=dict)
    final: object = field(default=None, repr=False)

    def flow(self, window=FLOW_WINDOW):
        """:func:`steady_flow` of this run."""
        return steady_flow(self.t, self.evacuated, self.total, window)


def _collect(probes, values):
    for k, v in values.items():
        probes.setdefault(k, []).append(v)


def run_continuum(scene, *, stop_fraction=None, probe=None) -> Curve:
    """Run the continuum model to ``run.t_end``, sampling every step.

    Parameters
    ----------
    stop_fraction : float, optional
        Stop once this fraction of the crowd has left (else at ``t_end`` or
        once everybody is out, ``run.evacuated_tolerance``).
    probe : callable, optional
        ``probe(sim) -> dict`` of numbers recorded at ``t = 0`` and after
        every step (``Curve.probes[name]`` arrays).
    """
    from .simulation import Simulation, single_threaded_blas

    t0 = time.perf_counter()
    sim = Simulation(scene)
    total = sim.initial_mass
    ts, ev, probes = [0.0], [0.0], {}
    if probe is not None:
        _collect(probes, probe(sim))
    t_end = scene.run.t_end
    with single_threaded_blas():
        while sim.t < t_end - 1e-9:
            sim.step(dt=t_end - sim.t)
            ts.append(sim.t)
            ev.append(sim.evacuated)
            if probe is not None:
                _collect(probes, probe(sim))
            if stop_fraction is not None and sim.evacuated >= stop_fraction * total:
                break
            if sim.evacuation_times[1.0] is not None:
                break
    times = {f"{int(round(k * 100))}%": v for k, v in sim.evacuation_times.items()}
    return Curve(t=np.array(ts), evacuated=np.array(ev), total=total, steps=sim.steps,
                 seconds=time.perf_counter() - t0, probes={k: np.array(v) for k, v in probes.items()},
                 evacuation_times=times, final=sim)


def run_automaton(scene, *, seed=0, stop_fraction=None, probe=None, initial=None) -> Curve:
    """Run the floor-field automaton (:class:`baselines.ca.CASimulation`) to ``run.t_end``, every step sampled.

    Stops early once everybody has left or ``stop_fraction`` of the initial
    persons have; ``probe(sim) -> dict`` as for :func:`run_continuum`.
    ``evacuation_times["100%"]`` is the step time at which the last person left.
    """
    from baselines.ca import CASimulation

    t0 = time.perf_counter()
    sim = CASimulation(scene, seed=seed, initial=initial)
    total = float(sim.n0)
    ts, ev, probes = [0.0], [0.0], {}
    if probe is not None:
        _collect(probes, probe(sim))
    n_end = sim.step_index(scene.run.t_end)
    while sim.steps < n_end and sim.inside > 0:
        sim.step()
        ts.append(sim.steps * sim.dt)
        ev.append(sim.evacuated)
        if probe is not None:
            _collect(probes, probe(sim))
        if stop_fraction is not None and sim.evacuated >= stop_fraction * total:
            break
    done = sim.inside == 0
    return Curve(t=np.array(ts), evacuated=np.array(ev, dtype=float), total=total, steps=sim.steps,
                 seconds=time.perf_counter() - t0, probes={k: np.array(v) for k, v in probes.items()},
                 evacuation_times={"100%": ts[-1] if done else None}, final=sim)


def _stop_after(window=FLOW_WINDOW):
    return window[1] + 0.01


# ----------------------------------------------------------------------------
# crowdfv validate kretz
# ----------------------------------------------------------------------------
#: columns of ``kretz.csv`` (one row per bottleneck width)
KRETZ_COLUMNS = (
    "width_m", "runs_measured", "measured_mean", "measured_min", "measured_max",
    "fv_width_m", "seed_flow", "seed_rel_error",
    "capacity", "capped_flow", "capped_rel_error", "capped_over_capacity_width",
    "ca_width_m", "ca_runs", "ca_flow_mean", "ca_flow_std", "ca_rel_error",
)
#: the quick variant: fewer widths, a coarser grid, fewer automaton runs
KRETZ_QUICK = {"widths": (0.4, 0.8, 1.2), "cell": 0.2, "runs": 2}
KRETZ_FULL = {"widths": None, "cell": 0.1, "runs": 5}


def kretz_validation(data=None, *, quick=False, runs=None, widths=None, progress=None):
    """Run the bottleneck for every measured width with the three models; returns a result dict.

    Parameters
    ----------
    data : str or Path, optional
        The measured flows (default :func:`default_data_path`).
    quick : bool
        :data:`KRETZ_QUICK`: widths 0.4, 0.8, 1.2 m on a 0.2 m grid, 2
        automaton runs (else every width of the data, 0.1 m, 5 runs).
    runs : int, optional
        Automaton runs (seeds 0, 1, ...) per width.
    widths : sequence of float, optional
        Only these widths (from the data).
    progress : callable, optional
        Called with a one-line message after every run.

    Returns
    -------
    dict
        ``rows`` (one per width, :data:`KRETZ_COLUMNS`), ``fit`` (the fitted
        capacity and its errors), ``data`` (the measured rows used),
        ``parameters`` and ``version``.

    Notes
    -----
    The capacity is fitted to the capped model's own flows: a first value
    ``c0 = sum(b J) / sum(b^2)`` (:func:`fit_capacity` with the rasterised
    widths), a run of the capped model at ``c0`` for every width, the
    model's effective width ``k(b) = J_model(b) / c0``, and the least
    squares refit ``c = sum(k J) / sum(k^2)`` over the measured rows; the
    capped runs are repeated until ``c`` moves by less than 0.1 %. The
    capped model's flow is the capacity times the door as rasterised
    (``capped_over_capacity_width`` = 1 when the door works at capacity),
    so the refit returns ``c0``.
    """
    from baselines.ca import ca_lattice

    from .grid import build_grid

    say = progress or (lambda msg: None)
    cfg = dict(KRETZ_QUICK if quick else KRETZ_FULL)
    runs = int(runs if runs is not None else cfg["runs"])
    path = Path(data) if data is not None else default_data_path()
    b_all, j_all = read_kretz(path)
    measured = sorted(set(b_all.tolist()))
    chosen = widths if widths is not None else cfg["widths"]
    if chosen is None:
        ws = measured
    else:
        ws = [w for w in measured if any(abs(w - c) < 1e-9 for c in chosen)]
        if not ws:
            raise SceneError(str(path), "", f"none of the widths {list(chosen)} m is in the data")
    use = np.array([any(abs(b - w) < 1e-9 for w in ws) for b in b_all])
    b_fit, j_fit = b_all[use], j_all[use]
    cell = cfg["cell"]
    stop = _stop_after()

    # the widths as each model's grid has them
    fv_width, ca_width, scenes = {}, {}, {}
    for w in ws:
        sc = bottleneck_scene(w, cell=cell)
        fv_width[w] = door_width(build_grid(sc))
        if abs(fv_width[w] - w) > 1e-9:
            raise SceneError(sc.source, "domain.cell", f"{cell:g} m does not represent the width {w:g} m exactly")
        ca_width[w] = door_width(ca_lattice(sc)[0])
        scenes[w] = sc

    seed_flow, ca_flows = {}, {}
    for w in ws:
        cv = run_continuum(scenes[w], stop_fraction=stop)
        seed_flow[w] = cv.flow()
        say(f"kretz b = {w:.2f} m, seed model: {seed_flow[w]:.3f} persons/s ({cv.steps} steps, {cv.seconds:.1f} s)")
        fl = []
        for s in range(runs):
            ca = run_automaton(scenes[w], seed=s, stop_fraction=stop)
            fl.append(ca.flow())
        ca_flows[w] = np.array(fl)
        say(f"kretz b = {w:.2f} m, automaton ({runs} runs, lattice width {ca_width[w]:.1f} m): "
            f"{np.mean(fl):.3f} persons/s")

    # the capacity, fitted to the capped model's flows
    c = fit_capacity([fv_width[b] for b in b_fit], j_fit)
    history = []
    for _ in range(4):
        capped = {}
        for w in ws:
            cv = run_continuum(bottleneck_scene(w, cell=cell, capacity=c), stop_fraction=stop)
            if not cv.final.components()["door_capacity"]:  # pragma: no cover - the lead's capacity must run
                raise RuntimeError("the door capacity did not run")
            capped[w] = cv.flow()
            say(f"kretz b = {w:.2f} m, capacity {c:.4f}: {capped[w]:.3f} persons/s ({cv.steps} steps, "
                f"{cv.seconds:.1f} s)")
        k = np.array([capped[_match(b, ws)] / c for b in b_fit])
        c_new = float(np.dot(k, j_fit) / np.dot(k, k))
        history.append({"capacity_run": c, "refit": c_new})
        if abs(c_new - c) <= 1e-3 * c:
            break
        c = c_new
    c_fit = history[-1]["refit"]
    model_rows = np.array([capped[_match(b, ws)] for b in b_fit]) * (c_fit / c)
    rel_rows = (model_rows - j_fit) / j_fit

    rows = []
    for w in ws:
        jm = j_all[np.abs(b_all - w) < 1e-9]
        mean = float(jm.mean())
        cf = ca_flows[w]
        rows.append({
            "width_m": w, "runs_measured": int(jm.size), "measured_mean": mean,
            "measured_min": float(jm.min()), "measured_max": float(jm.max()),
            "fv_width_m": fv_width[w],
            "seed_flow": seed_flow[w], "seed_rel_error": seed_flow[w] / mean - 1.0,
            "capacity": c, "capped_flow": capped[w], "capped_rel_error": capped[w] / mean - 1.0,
            "capped_over_capacity_width": capped[w] / (c * fv_width[w]),
            "ca_width_m": ca_width[w], "ca_runs": int(cf.size), "ca_flow_mean": float(cf.mean()),
            "ca_flow_std": float(cf.std(ddof=1)) if cf.size > 1 else 0.0,
            "ca_rel_error": float(cf.mean()) / mean - 1.0,
        })
    ratio = np.array([r["capped_over_capacity_width"] for r in rows])
    fit = {
        "capacity": c_fit,
        "capacity_closed_form": fit_capacity(b_fit, j_fit),
        "capacity_of_the_capped_runs": c,
        "iterations": history,
        "rows_fitted": int(use.sum()),
        "rms_rel_error": float(np.sqrt(np.mean(rel_rows ** 2))),
        "max_abs_rel_error": float(np.max(np.abs(rel_rows))),
        "mean_abs_rel_error_per_width": float(np.mean([abs(r["capped_rel_error"]) for r in rows])),
        "max_deviation_flow_vs_capacity_times_width": float(np.max(np.abs(ratio - 1.0))),
        "seed_over_measured": [float(min(r["seed_flow"] / r["measured_mean"] for r in rows)),
                               float(max(r["seed_flow"] / r["measured_mean"] for r in rows))],
        "ca_over_measured": [float(min(r["ca_flow_mean"] / r["measured_mean"] for r in rows)),
                             float(max(r["ca_flow_mean"] / r["measured_mean"] for r in rows))],
    }
    template = bottleneck_scene(ws[0], cell=cell)
    parameters = {
        "command": "crowdfv validate kretz" + (" --quick" if quick else ""),
        "data": str(path), "widths": ws, "cell": cell, "ca_cell": template.ca.cell, "ca_runs": runs,
        "ca_seeds": list(range(runs)), "flow_window": list(FLOW_WINDOW),
        "flow": "slope of the evacuated count between 10 % and 60 % of the initial crowd evacuated",
        "fit": "least squares J = c * k(b) over the measured rows, k(b) = the capped model's flow / capacity",
        "template": str(BOTTLENECK_TOML), "scene_of_the_first_width": template.to_dict(),
        "geometry": "room 5.2 m x 6 m, corridor 0.4 m long (x 5.2-5.6 m), edges on multiples of 0.4 m; "
                    "scene of each width: crowdfv.validate.bottleneck_scene(b)",
    }
    return {"version": _version(), "parameters": parameters, "fit": fit, "rows": rows,
            "data": {"width_m": b_all.tolist(), "flow": j_all.tolist(), "used_in_fit": use.tolist()}}


def _match(b, ws):
    return next(w for w in ws if abs(w - b) < 1e-9)


def format_kretz(result) -> str:
    """The table of :func:`kretz_validation`: measured vs simulated flow per width, relative errors."""
    fit = result["fit"]
    c = fit["capacity"]
    lines = [
        "Bottleneck flow (persons/s): Kretz et al. 2006 vs crowdfv; flow = slope of the evacuated count "
        "between 10 % and 60 % out",
        f"{'b (m)':>6} {'runs':>4} {'measured':>9} | {'seed':>7} {'err':>7} | {'capped':>7} {'err':>7} | "
        f"{'CA b (m)':>8} {'CA':>6} {'std':>5} {'err':>7}",
    ]
    for r in result["rows"]:
        lines.append(
            f"{r['width_m']:6.2f} {r['runs_measured']:4d} {r['measured_mean']:9.3f} | {r['seed_flow']:7.2f} "
            f"{r['seed_rel_error']:+7.0%} | {r['capped_flow']:7.3f} {r['capped_rel_error']:+7.1%} | "
            f"{r['ca_width_m']:8.1f} {r['ca_flow_mean']:6.3f} {r['ca_flow_std']:5.3f} {r['ca_rel_error']:+7.0%}")
    so, co = fit["seed_over_measured"], fit["ca_over_measured"]
    lines += [
        f"fitted capacity c = {c:.3f} persons/(m s) (least squares over {fit['rows_fitted']} measured runs; "
        f"closed form sum(bJ)/sum(b^2) = {fit['capacity_closed_form']:.3f})",
        f"capped model: flow = c x rasterised width to {fit['max_deviation_flow_vs_capacity_times_width']:.1e}; "
        f"relative error over the runs: rms {fit['rms_rel_error']:.1%}, max {fit['max_abs_rel_error']:.1%}",
        f"seed model (no capacity): {so[0]:.1f}-{so[1]:.1f} x the measured flow; automaton (ca.cell "
        f"{result['parameters']['ca_cell']:g} m, doors rounded down to whole cells): {co[0]:.1f}-{co[1]:.1f} x",
    ]
    return "\n".join(lines)


def _comment_header(fh, result_or_meta, command):
    fh.write(f"# crowdfv {result_or_meta['version']}: {command}\n")
    fh.write(f"# parameters: {json.dumps(result_or_meta['parameters'], default=str)}\n")


def _fmt(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "PASS" if v else "FAIL"
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.10g}"
    text = str(v)
    return f'"{text}"' if ("," in text or '"' in text) else text


def _write_csv(path, meta, command, columns, rows):
    from .output import atomic_write

    def write(tmp):
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            _comment_header(fh, meta, command)
            fh.write(",".join(columns) + "\n")
            for r in rows:
                fh.write(",".join(_fmt(r[k]) for k in columns) + "\n")

    atomic_write(path, write)


def write_kretz(result, out_dir):
    """Write ``kretz.csv`` (per width; ``#`` lines: version and parameters), ``kretz.json`` and ``kretz.png``.

    Returns the paths written.
    """
    from .output import atomic_write

    out_dir = Path(out_dir)
    paths = [out_dir / "kretz.csv", out_dir / "kretz.json", out_dir / "kretz.png"]
    _write_csv(paths[0], result, result["parameters"]["command"], KRETZ_COLUMNS, result["rows"])
    text = json.dumps(result, indent=2, default=str) + "\n"
    atomic_write(paths[1], lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    atomic_write(paths[2], lambda tmp: plot_kretz(result, tmp))
    return paths


def plot_kretz(result, path):
    """Flow vs bottleneck width: the measured runs and the three models (log scale), and model / measured."""
    from .plot import new_figure  # a bare Figure: no pyplot, no global backend change

    rows = result["rows"]
    c = result["fit"]["capacity"]
    b = np.array([r["width_m"] for r in rows])
    fig = new_figure(figsize=(11, 4.4), layout="constrained")
    ax, ax2 = fig.subplots(1, 2)
    d = result["data"]
    ax.plot(d["width_m"], d["flow"], "o", color="k", mfc="none", label="measured (Kretz et al. 2006)")
    ax.plot(b, [r["seed_flow"] for r in rows], "s-", color="tab:red", label="continuum, seed model (no capacity)")
    ax.plot(b, [r["capped_flow"] for r in rows], "^-", color="tab:blue",
            label=f"continuum, fitted capacity {c:.2f} persons/(m s)")
    ax.errorbar(b, [r["ca_flow_mean"] for r in rows], yerr=[r["ca_flow_std"] for r in rows], fmt="D--",
                color="tab:green", capsize=3,
                label=f"automaton ({rows[0]['ca_runs']} runs, doors on its 0.4 m lattice)")
    ax.set_yscale("log")
    ax.set_xlabel("bottleneck width b (m)")
    ax.set_ylabel("flow (persons/s)")
    ax.set_title("flow through the bottleneck")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    mean = np.array([r["measured_mean"] for r in rows])
    for key, fmt, colour, label in (("seed_flow", "s-", "tab:red", "seed model"),
                                    ("capped_flow", "^-", "tab:blue", "fitted capacity"),
                                    ("ca_flow_mean", "D--", "tab:green", "automaton")):
        ax2.plot(b, np.array([r[key] for r in rows]) / mean, fmt, color=colour, label=label)
    ax2.axhline(1.0, color="k", lw=1)
    ax2.set_yscale("log")
    ax2.set_xlabel("bottleneck width b (m)")
    ax2.set_ylabel("simulated / measured (mean of the runs)")
    ax2.set_title("ratio to the measured flow")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=8)
    fig.suptitle(f"crowdfv {result['version']}: validation against Kretz et al. (2006)")
    fig.savefig(path, dpi=90, format="png")


# ----------------------------------------------------------------------------
# crowdfv validate standard
# ----------------------------------------------------------------------------
#: columns of ``standard.csv``
STANDARD_COLUMNS = ("case", "model", "scene", "cell", "criterion", "figure", "unit", "result", "detail")


def _row(case, model, scene, cell, criterion, figure, unit, passed, detail):
    return {"case": case, "model": model, "scene": scene, "cell": cell, "criterion": criterion,
            "figure": float(figure), "unit": unit, "passed": bool(passed), "detail": detail}


def _scene(name, cell, overrides=()):
    return load_scene(STANDARD_DIR / name, overrides=[f"domain.cell={float(cell)!r}", *overrides])


def _ca_cells(sim):
    """Lattice indices ``(j, i)`` of the automaton's persons."""
    g = sim.grid
    xy = sim.positions()
    i = np.floor((xy[:, 0] - g.x0) / g.h).astype(int)
    j = np.floor((xy[:, 1] - g.y0) / g.h).astype(int)
    return j, i


def _packed(occ, floor):
    """Occupied cells whose floor neighbours are all occupied (as :meth:`CASimulation.congested_cells`)."""
    ok = occ.copy()
    for axis, shift in ((0, 1), (0, -1), (1, 1), (1, -1)):
        nb_floor = np.roll(floor, shift, axis=axis)
        nb_occ = np.roll(occ, shift, axis=axis)
        edge = np.zeros_like(floor)
        if axis == 0:
            edge[0 if shift == 1 else -1, :] = True
        else:
            edge[:, 0 if shift == 1 else -1] = True
        nb_floor &= ~edge
        ok &= ~nb_floor | nb_occ
    return ok


def rimea1(quick, runs, say):
    """RiMEA 1: walking time over 40 m at 1.33 m/s within 26-34 s.

    Continuum: ``40 m / v``, ``v`` the least-squares speed of the small
    group's centroid while nobody has left yet. Automaton: one person in the
    first cell; the time at which it steps into the exit cell, 40 m ahead
    (mean over ``runs`` seeds).
    """
    cell = 0.2 if quick else 0.1
    sc = _scene("rimea01.toml", cell)
    crit, lo, hi = "walking time over 40 m within 26-34 s", 26.0, 34.0

    def centroid(sim):
        m = sim.rho.sum()
        return {"x": float((sim.rho * sim.grid.xc).sum() / m) if m > 0 else float("nan")}

    cv = run_continuum(sc, probe=centroid)
    free = cv.evacuated <= 1e-9 * cv.total
    v = float(np.polyfit(cv.t[free], cv.probes["x"][free], 1)[0])
    t_fv = 40.0 / v
    say(f"RiMEA 1 continuum: {t_fv:.2f} s ({cv.seconds:.1f} s)")
    out = [_row("RiMEA 1", "continuum", "rimea01.toml", cell, crit, t_fv, "s", lo <= t_fv <= hi,
                f"centroid speed {v:.4f} m/s fitted over {free.sum()} steps to t = {cv.t[free][-1]:.1f} s")]
    from baselines.ca import ca_lattice

    g, _ = ca_lattice(sc)
    initial = np.zeros(g.shape, dtype=bool)
    initial[g.ny // 2, 0] = True
    times = []
    for s in range(runs):
        ca = run_automaton(sc, seed=s, initial=initial)
        times.append(ca.evacuation_times["100%"])
    ok = all(t is not None for t in times)
    t_ca = float(np.mean(times)) if ok else float("nan")
    say(f"RiMEA 1 automaton: {t_ca:.2f} s")
    out.append(_row("RiMEA 1", "automaton", "rimea01.toml", sc.ca.cell, crit, t_ca, "s", ok and lo <= t_ca <= hi,
                    f"one person from x = {g.h / 2:g} m into the exit cell at x = 40.2 m, {runs} run(s), "
                    f"range {min(times):.2f}-{max(times):.2f} s" if ok else "the person did not arrive"))
    return out


def rimea6(quick, runs, say):
    """RiMEA 6: the crowd goes round the corner (all out at the end of the second arm) and never into a wall."""
    cell = 0.2 if quick else 0.1
    sc = _scene("rimea06.toml", cell)
    crit = "no density in wall cells; all evacuated at the end of the 2nd arm"

    def leak(sim):
        g = sim.grid
        return {"wall_mass": float(np.abs(sim.rho[g.solid]).sum() * g.cell_area),
                "arm2": float(sim.rho[g.floor & (g.yc > 2.0)].sum() * g.cell_area)}

    cv = run_continuum(sc, probe=leak)
    frac = cv.evacuated[-1] / cv.total  # the run stops once all are out (run.evacuated_tolerance)
    wall = float(cv.probes["wall_mass"].max())
    tol = sc.run.evacuated_tolerance
    ok = wall == 0.0 and frac >= 1.0 - tol and cv.probes["arm2"].max() > 0.5 * cv.total
    say(f"RiMEA 6 continuum: evacuated {frac:.4f} ({cv.seconds:.1f} s)")
    t_out = cv.evacuation_times["100%"]
    out = [_row("RiMEA 6", "continuum", "rimea06.toml", cell, crit, frac, "evacuated fraction", ok,
                f"{cv.total:.1f} persons, all out at {t_out:.1f} s; persons ever in wall cells: {wall:g}; "
                f"most persons in the 2nd arm at once: {cv.probes['arm2'].max():.1f}"
                if t_out is not None else f"persons ever in wall cells: {wall:g}; not all out by t_end")]

    def on_floor(sim):
        j, i = _ca_cells(sim)
        arm2 = np.count_nonzero(sim.grid.yc[j, i] > 2.0) if j.size else 0
        return {"off_floor": int(np.count_nonzero(~sim.grid.floor[j, i])), "arm2": arm2}

    fracs, off, t100 = [], 0, []
    for s in range(runs):
        ca = run_automaton(sc, seed=s, probe=on_floor)
        fracs.append(ca.evacuated[-1] / ca.total)
        off += int(ca.probes["off_floor"].sum())
        t100.append(ca.evacuation_times["100%"])
    ok = off == 0 and min(fracs) >= 1.0
    say(f"RiMEA 6 automaton: evacuated {np.mean(fracs):.4f}")
    out.append(_row("RiMEA 6", "automaton", "rimea06.toml", sc.ca.cell, crit, float(np.mean(fracs)),
                    "evacuated fraction", ok,
                    f"{runs} run(s); persons ever off the floor: {off}; all out at "
                    + ", ".join("-" if t is None else f"{t:.1f} s" for t in t100)))
    return out


def _with_capacity(scene, capacity):
    import dataclasses

    return scene.replace(domain__exit=tuple(dataclasses.replace(e, capacity=capacity) for e in scene.domain.exit))


def _s(t):
    return "-" if t is None else f"{t:.1f} s"


def rimea9(quick, runs, say):
    """RiMEA 9: evacuation time with two of the four exits closed over the time with four, within 1.6-2.4.

    The evacuation time is the time at which less than half a person is
    left (``run.evacuated_tolerance``; the automaton: the last person out).
    Models: the seed model, the continuum model with a door capacity of
    1.33 persons/(m s) on every exit, the automaton (mean times over the runs).
    """
    cell = 0.5 if quick else 0.2
    crit, lo, hi = "T(2 exits) / T(4 exits) within 1.6-2.4", 1.6, 2.4
    s4, s2 = _scene("rimea09_4exits.toml", cell), _scene("rimea09_2exits.toml", cell)
    out = []
    for model, f in (("continuum", lambda s: s), ("continuum, capacity 1.33", lambda s: _with_capacity(s, 1.33))):
        a, b = run_continuum(f(s4)), run_continuum(f(s2))
        t4, t2 = a.evacuation_times["100%"], b.evacuation_times["100%"]
        r = t2 / t4 if (t4 and t2) else float("nan")
        say(f"RiMEA 9 {model}: T4 {_s(t4)}, T2 {_s(t2)} ({a.seconds + b.seconds:.1f} s)")
        out.append(_row("RiMEA 9", model, "rimea09_*.toml", cell, crit, r, "ratio", lo <= r <= hi,
                        f"T4 = {t4:.1f} s, T2 = {t2:.1f} s, {a.total:.0f} persons" if (t4 and t2)
                        else "not everybody out by t_end"))
    t4s, t2s = [], []
    for s in range(runs):
        t4s.append(run_automaton(s4, seed=s).evacuation_times["100%"])
        t2s.append(run_automaton(s2, seed=s).evacuation_times["100%"])
    ok = all(t is not None for t in t4s + t2s)
    r = float(np.mean(t2s) / np.mean(t4s)) if ok else float("nan")
    say(f"RiMEA 9 automaton: ratio {r:.3f}")
    out.append(_row("RiMEA 9", "automaton", "rimea09_*.toml", s4.ca.cell, crit, r, "ratio", ok and lo <= r <= hi,
                    f"{runs} run(s): T4 = {np.mean(t4s):.1f} +- {np.std(t4s):.1f} s, "
                    f"T2 = {np.mean(t2s):.1f} +- {np.std(t2s):.1f} s (1 m doors on the 0.4 m lattice: 3 cells)"
                    if ok else "not everybody out by t_end"))
    return out


# RiMEA 12 geometry (examples/standard/rimea12.toml)
_R12_CORRIDOR_X = (10.0, 15.0)


def _rimea12_flows(cv):
    """Flows into and out of the corridor (persons/s), both over the same window.

    ``entered`` / ``left``: persons that have entered / left the corridor.
    The window runs from the time 10 % of the crowd has left the corridor
    (it is filled: the first persons are through) to the time 60 % has
    entered it; a jam behind the corridor would back up into it and show as
    ``out < in`` there. Returns ``(flow_in, flow_out, t_a, t_b)``.
    """
    entered = cv.total - cv.probes["room1"]
    left = entered - cv.probes["corridor"]
    t_a = crossing_time(cv.t, left, FLOW_WINDOW[0] * cv.total)
    t_b = crossing_time(cv.t, entered, FLOW_WINDOW[1] * cv.total)
    if not (math.isfinite(t_a) and math.isfinite(t_b)) or t_b <= t_a:
        return float("nan"), float("nan"), t_a, t_b
    span = t_b - t_a
    f_in = (np.interp(t_b, cv.t, entered) - np.interp(t_a, cv.t, entered)) / span
    f_out = (np.interp(t_b, cv.t, left) - np.interp(t_a, cv.t, left)) / span
    return float(f_in), float(f_out), t_a, t_b


def rimea12(quick, runs, say):
    """RiMEA 12: a jam in front of the corridor, none behind it; flow out of it >= flow into it - 0.05 persons/s.

    Flows: the persons that entered (left) the corridor, counted every step,
    over a common window (:func:`_rimea12_flows`).
    Jams: packed cells (continuum: ``rho >= rho_max (1 - 1e-6)``; automaton:
    occupied cells whose floor neighbours are all occupied) in each room.
    """
    cell = 0.25 if quick else 0.1
    sc = _scene("rimea12.toml", cell)
    c0, c1 = _R12_CORRIDOR_X
    crit_jam = "a jam (packed cells) before the corridor, none after it"
    crit_flow = "flow out of the corridor >= flow into it - 0.05 persons/s"

    def regions(sim):
        g = sim.grid
        a = g.cell_area
        packed = sim.rho >= sim.rho_max * (1 - 1e-6)
        r1, rc, r2 = g.floor & (g.xc < c0), g.floor & (g.xc >= c0) & (g.xc < c1), g.floor & (g.xc >= c1)
        return {"room1": float(sim.rho[r1].sum() * a), "corridor": float(sim.rho[rc].sum() * a),
                "packed1": float(np.count_nonzero(packed & r1) * a),
                "packed2": float(np.count_nonzero(packed & r2) * a)}

    cv = run_continuum(sc, probe=regions)
    f_in, f_out, t_a, t_b = _rimea12_flows(cv)
    p1, p2 = float(cv.probes["packed1"].max()), float(cv.probes["packed2"].max())
    say(f"RiMEA 12 continuum: in {f_in:.3f}, out {f_out:.3f} persons/s ({cv.seconds:.1f} s)")
    out = [_row("RiMEA 12", "continuum", "rimea12.toml", cell, crit_jam, p2, "m^2 packed after", p1 > 0 and p2 == 0,
                f"largest packed area before the corridor {p1:.2f} m^2, after it {p2:.2f} m^2"),
           _row("RiMEA 12", "continuum", "rimea12.toml", cell, crit_flow, f_out - f_in, "persons/s (out - in)",
                f_out >= f_in - 0.05, f"flow in {f_in:.3f}, out {f_out:.3f} persons/s over {t_a:.1f}-{t_b:.1f} s")]

    def ca_regions(sim):
        g = sim.grid
        j, i = _ca_cells(sim)
        x = g.xc[j, i]
        occ = np.zeros(g.shape, dtype=bool)
        occ[j, i] = True
        packed = _packed(occ, g.floor)
        return {"room1": float(np.count_nonzero(x < c0)), "corridor": float(np.count_nonzero((x >= c0) & (x < c1))),
                "packed1": float(np.count_nonzero(packed & (g.xc < c0)) * g.cell_area),
                "packed2": float(np.count_nonzero(packed & (g.xc >= c1)) * g.cell_area)}

    res = []
    for s in range(runs):
        ca = run_automaton(sc, seed=s, probe=ca_regions)
        f_in, f_out, _, _ = _rimea12_flows(ca)
        res.append((f_in, f_out, float(ca.probes["packed1"].max()), float(ca.probes["packed2"].max())))
    f_in, f_out = (float(np.mean([r[k] for r in res])) for k in range(2))
    p1, p2 = min(r[2] for r in res), max(r[3] for r in res)
    say(f"RiMEA 12 automaton: in {f_in:.3f}, out {f_out:.3f} persons/s")
    from baselines.ca import ca_lattice

    g_ca = ca_lattice(sc)[0]
    width = np.count_nonzero(g_ca.floor[:, int((12.5 - g_ca.x0) / g_ca.h)]) * g_ca.h
    out += [_row("RiMEA 12", "automaton", "rimea12.toml", sc.ca.cell, crit_jam, p2, "m^2 packed after",
                 p1 > 0 and p2 == 0, f"{runs} run(s): largest packed area before the corridor at least {p1:.2f} m^2 in "
                 f"every run, after it at most {p2:.2f} m^2 (packed: occupied, all floor neighbours occupied)"),
            _row("RiMEA 12", "automaton", "rimea12.toml", sc.ca.cell, crit_flow, f_out - f_in, "persons/s (out - in)",
                 all(r[1] >= r[0] - 0.05 for r in res), f"{runs} run(s): mean flow in {f_in:.3f}, out {f_out:.3f} "
                 f"persons/s (the corridor is {width:.1f} m wide on the lattice)")]
    return out


def nist52(quick, runs, say):
    """NIST TN 1822 test 5.2: specific outflow <= 1.33 persons/(m s) when the door capacity is 1.33.

    The figure is the peak flow over 1 s windows (:func:`peak_flow`) per
    metre of the nominal 1 m door; the steady flow (10-60 %) is in the
    detail. The seed model (no capacity) and the automaton are reported
    against the same bound.
    """
    from .grid import build_grid

    cell = 0.25 if quick else 0.1
    crit, bound = "specific outflow <= 1.33 persons/(m s)", 1.33
    sc = _scene("nist_5_2.toml", cell)
    seed_scene = _with_capacity(sc, None)
    out = []
    width = 1.0
    for model, scene in (("continuum, capacity 1.33", sc), ("continuum", seed_scene)):
        cv = run_continuum(scene)
        w_grid = door_width(build_grid(scene))
        peak = peak_flow(cv.t, cv.evacuated) / width
        steady = cv.flow() / width
        say(f"NIST 5.2 {model}: peak {peak:.3f}, steady {steady:.3f} persons/(m s) ({cv.seconds:.1f} s)")
        t100 = cv.evacuation_times["100%"]
        out.append(_row("NIST 5.2", model, "nist_5_2.toml", cell, crit, peak, "persons/(m s)",
                        peak <= bound * (1 + 1e-6),
                        f"peak over 1 s windows; steady (10-60 %) {steady:.3f}; door {w_grid:g} m on the grid; "
                        f"{cv.total:.0f} persons out at " + ("-" if t100 is None else f"{t100:.1f} s")))
    peaks, steadies = [], []
    for s in range(runs):
        ca = run_automaton(sc, seed=s)
        peaks.append(peak_flow(ca.t, ca.evacuated) / width)
        steadies.append(ca.flow() / width)
    w_ca = door_width(ca.final.grid)
    peak = float(np.mean(peaks))
    say(f"NIST 5.2 automaton: peak {peak:.3f} persons/(m s)")
    out.append(_row("NIST 5.2", "automaton", "nist_5_2.toml", sc.ca.cell, crit, peak, "persons/(m s)",
                    peak <= bound * (1 + 1e-6),
                    f"{runs} run(s), mean peak over 1 s windows; steady (10-60 %) {np.mean(steadies):.3f}; "
                    f"no capacity in the automaton; the 1 m door is {w_ca:g} m on its lattice"))
    return out


#: the standard test cases: name -> function ``(quick, runs, say) -> rows``
CASES = {"rimea1": rimea1, "rimea6": rimea6, "rimea9": rimea9, "rimea12": rimea12, "nist5.2": nist52}
#: automaton runs per case (full, quick)
STANDARD_RUNS = {False: 3, True: 1}


def standard_validation(*, quick=False, runs=None, cases=None, progress=None):
    """Run the standard test cases; returns ``{"version", "parameters", "rows"}`` (rows: :data:`STANDARD_COLUMNS`).

    Parameters
    ----------
    quick : bool
        Coarser grids (RiMEA 1 and 6: 0.2 m, 9: 0.5 m, 12 and NIST 5.2:
        0.25 m instead of 0.1, 0.1, 0.2, 0.1, 0.1 m) and one automaton run.
    runs : int, optional
        Automaton runs (seeds 0, 1, ...) per scene.
    cases : sequence of str, optional
        Names from :data:`CASES` (default all).
    progress : callable, optional
        Called with a one-line message after every model run.
    """
    say = progress or (lambda msg: None)
    names = list(cases) if cases else list(CASES)
    for n in names:
        if n not in CASES:
            raise ValueError(f"unknown case {n!r}; choose from {', '.join(CASES)}")
    runs = int(runs if runs is not None else STANDARD_RUNS[bool(quick)])
    rows = []
    for n in names:
        rows += CASES[n](quick, runs, say)
    scenes = sorted({r["scene"] for r in rows})
    params = {
        "command": "crowdfv validate standard" + (" --quick" if quick else ""),
        "quick": bool(quick), "ca_runs": runs, "ca_seeds": list(range(runs)), "cases": names,
        "cells": {f"{r['case']} / {r['model']}": r["cell"] for r in rows},
        "scenes": {s: _scene_params(s) for s in scenes},
    }
    return {"version": _version(), "parameters": params, "rows": rows}


def _scene_params(name):
    paths = sorted(STANDARD_DIR.glob(name))
    return {p.name: load_scene(p).to_dict() for p in paths}


def format_standard(result) -> str:
    """The PASS/FAIL table of :func:`standard_validation`."""
    rows = result["rows"]
    lines = [f"{'case':9} {'model':25} {'cell':>5} {'figure':>9} {'unit':22} {'result':6} criterion / detail"]
    for r in rows:
        fig = f"{r['figure']:9.3f}".replace("-0.000", " 0.000")
        lines.append(f"{r['case']:9} {r['model']:25} {r['cell']:5.2f} {fig} {r['unit']:22} "
                     f"{'PASS' if r['passed'] else 'FAIL':6} {r['criterion']}; {r['detail']}")
    n = sum(r["passed"] for r in rows)
    lines.append(f"{n} of {len(rows)} PASS")
    return "\n".join(lines)


def write_standard(result, out_dir):
    """Write ``standard.csv`` (``#`` lines: version and parameters) and ``standard.json``; returns the paths."""
    from .output import atomic_write

    out_dir = Path(out_dir)
    rows = [{**r, "result": r["passed"]} for r in result["rows"]]
    paths = [out_dir / "standard.csv", out_dir / "standard.json"]
    _write_csv(paths[0], result, result["parameters"]["command"], STANDARD_COLUMNS, rows)
    text = json.dumps(result, indent=2, default=str) + "\n"
    atomic_write(paths[1], lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    return paths
