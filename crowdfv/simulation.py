"""The continuum solver: a :class:`Simulation` you can step, and :func:`simulate`.

Data flow of one step (``Simulation.step``)::

    rho^n --transport (free, U)--> rho* --exits absorb--> --LCP projection--> rho^{n+1}

The transport scheme and the LCP solver are plain functions passed in
(defaults from the scene's ``[run]`` table). The run loop (output times,
handlers, progress, checkpoints, stop requests) is :mod:`crowdfv.run`;
:meth:`Simulation.run` and :func:`simulate` call it.

Examples
--------
>>> from crowdfv.scene import parse_scene
>>> scene = parse_scene({
...     "domain": {"bounds": [0, 0, 3, 1], "cell": 0.25, "exit": [{"rect": [2.75, 0, 3, 1]}]},
...     "crowd": {"group": [{"rect": [0, 0, 1.5, 1], "density": 0.9}]},
...     "run": {"t_end": 1.0, "output_every": 0.5}})
>>> result = Simulation(scene).run()
>>> result.timeseries["t"].tolist()
[0.0, 0.5, 1.0]

Owning the loop:

>>> sim = Simulation(scene)
>>> while sim.t < 1.0:
...     info = sim.step()
>>> bool(abs(sim.inside + sim.evacuated - sim.initial_mass) < 1e-12)
True
"""

from __future__ import annotations

import copy as _copy
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import __version__
from . import congestion as cg
from ._blas import single_threaded_blas
from .checkpoint import CHECKPOINT_NAME, Checkpointer
from .congestion.projection import BOUND_TOL
from .desired import MAX_OUTFLOW, face_velocity, scene_distance
from .fronts import PACKED_FRACTION, track_fronts
from .grid import build_grid, door_openings, exit_cells, fipy_face_vector, initial_density, open_faces
from .measure import Measurements
from .named import NamedAccounts
from .populations import Scenario
from .output import TIMESERIES_COLUMNS, standard_handlers
from .run import Interrupted, Result, output_times
from .run import run as run_loop
from .wasserstein_stepper import W2StepError, WassersteinStepper
from .scene import Scene, SceneError, scenario_keys
from .transport import scheme_for, stable_dt

# Result, Interrupted (crowdfv.run), Checkpointer, CHECKPOINT_NAME (crowdfv.checkpoint), TIMESERIES_COLUMNS
# (crowdfv.output) and single_threaded_blas (crowdfv._blas) stay importable from here, where runs meet them
__all__ = ["Simulation", "StepInfo", "Result", "SolverError", "simulate", "Checkpointer", "Interrupted",
           "TIMESERIES_COLUMNS", "EVACUATION_LEVELS", "CHECKPOINT_NAME", "single_threaded_blas", "log_step"]

log = logging.getLogger(__name__)

#: evacuated fractions whose times ``summary.json`` reports
EVACUATION_LEVELS = (0.5, 0.9, 0.99, 1.0)

class SolverError(RuntimeError):
    """The step could not keep 0 <= rho <= rho_max even with the smallest allowed dt."""




@dataclass(frozen=True)
class StepInfo:
    t: float
    dt: float
    pressure: bool
    lcp: cg.LCPResult | None
    halvings: int
    fallback: bool


def log_step(info):
    """Log (warnings of the ``crowdfv.simulation`` logger) what a step had to do to keep its bounds.

    A step that halved dt, and one whose LCP needed the fallback solver.
    """
    if info.halvings:
        log.warning("t = %.6g s: dt halved %d time(s), to %.3g s, to keep 0 <= rho <= rho_max",
                    info.t, info.halvings, info.dt)
    if info.fallback:
        log.warning("t = %.6g s: the LCP solver did not converge; the fallback solver projected the step", info.t)


class Simulation:
    """The continuum model on a scene; own the loop with :meth:`step`, or call :meth:`run`.

    Parameters
    ----------
    scene : Scene
    transport : callable, optional
        A transport kernel (see :mod:`crowdfv.transport`); default from ``run.scheme``.
    lcp_solver : callable, optional
        An LCP solver (see :mod:`crowdfv.congestion`); default :func:`~crowdfv.congestion.active_set`.
    fallback_solver : callable, optional
        Used when ``lcp_solver`` does not converge; default :func:`crowdfv.congestion.fallback`.
    inner : callable, optional
        Inner linear solver of the active-set method.
    """

    def __init__(self, scene: Scene, *, transport=None, lcp_solver=None, fallback_solver=None, inner=None):
        t0 = time.perf_counter()
        self.scene = scene
        self.grid = grid = build_grid(scene)
        #: populations, zones, events (crowdfv.populations); None: today's step, unchanged
        self.scenario = Scenario(scene, grid) if scenario_keys(scene) else None
        if self.scenario is not None:
            if scene.run.step != "splitting":
                raise SceneError(scene.source, "run.step", f"{scene.run.step!r} does not run "
                                 f"{', '.join(scenario_keys(scene))}; use run.step = \"splitting\"")
            self.grid = grid = self.scenario.grid  # the closed exits are floor
        self.rho_max = scene.crowd.max_density
        self.rho = initial_density(scene, grid)
        if self.scenario is None:
            self.D = scene_distance(scene, grid)
            self.ux, self.uy = face_velocity(grid, self.D, speed=scene.crowd.speed,
                                             max_outflow=MAX_OUTFLOW if scene.run.ridge_limit else None)
        self.open_x, self.open_y = open_faces(grid.floor)
        self.transport = transport or scheme_for(scene.run)
        self._solvers = {"lcp_solver": lcp_solver or cg.active_set,
                         "fallback_solver": fallback_solver or cg.fallback, "inner": inner or cg.auto_inner}
        if self.scenario is None:
            self.dt_stable = stable_dt(self.ux, self.uy, grid.h, cfl=scene.run.cfl,
                                       cfl_factor=getattr(self.transport, "cfl_factor", 0.5))
        else:  # the components, the desired velocities and dt of every population; rho their sum
            self.scenario.start(self, levels=EVACUATION_LEVELS)
        self.has_exits = bool(grid.exit.any())
        self._absorb, self._capped = exit_cells(grid)  # flat indices: exits are few cells, fancy-index them
        self.projector = cg.Projector(grid, rho_max=self.rho_max, lcp_solver=self.lcp_solver,
                                      fallback_solver=self.fallback_solver, inner=self.inner)
        self.t = 0.0
        self.steps = 0
        self.evacuated = 0.0
        self.initial_mass = self.inside
        self.counters = dict(pressure_steps=0, lcp_iterations=0, inner_iterations=0, fallbacks=0,
                             dt_halvings=0, lcp_seconds=0.0, transport_seconds=0.0,
                             projection_seconds=0.0, working_set_growths=0)
        self.max_kkt_residual = 0.0
        self.max_density_seen = float(self.rho.max(initial=0.0))
        self.min_density_seen = float(self.rho.min(initial=0.0))
        self.setup_seconds = time.perf_counter() - t0
        self.evacuation_times = {lvl: None for lvl in EVACUATION_LEVELS}
        self._prev_frac = 0.0
        self._stepper = None  # run.step = "jko" | "w2-projection": the W2 step replaces transport + LCP
        if scene.run.step != "splitting":
            self._stepper = WassersteinStepper(self)
            self.setup_seconds = time.perf_counter() - t0
        self.named = NamedAccounts.build(scene, grid)  # named exits and rooms (None: nothing named)
        self.exit_evacuated = np.zeros(len(self.named.exit_names) if self.named else 0)
        self.room_initial = self.named.inside(self.rho, grid.cell_area) if self.named else np.zeros(0)
        self.room_clearance = [0.0 if m <= self._empty_room else None for m in self.room_initial]
        if scene.measure.line and self._stepper is not None:
            raise SceneError(scene.source, "measure.line", f"run.step = {scene.run.step!r} has no face fluxes to "
                             "count a line with: lines need run.step = 'splitting'")
        # measurement lines and areas (None: none); the lines are counted every step
        self.measure = Measurements.build(scene, grid, transport=self.transport)
        self.line_crossed = np.zeros(len(self.measure.lines) if self.measure else 0)

    @property
    def extra_columns(self):
        """``timeseries.csv`` columns of the named exits and rooms, then of the populations, then of the
        measurement lines and areas (after :data:`TIMESERIES_COLUMNS`)."""
        return ((self.named.columns if self.named else ()) + (self.scenario.columns if self.scenario else ())
                + (self.measure.columns if self.measure else ()))

    @property
    def _empty_room(self):
        """A room holding at most this many persons is clear (``run.evacuated_tolerance`` of the crowd)."""
        return self.scene.run.evacuated_tolerance * self.initial_mass

    # ------------------------------------------------------------------
    # state, as numbers and as FiPy variables
    # ------------------------------------------------------------------
    @property
    def inside(self):
        """Persons on the floor."""
        return float(self.rho.sum() * self.grid.cell_area)

    @property
    def p(self):
        """Pressure of the last step (m^2/s) on the grid, from its LCP solution (0 when nothing is packed)."""
        return self.projector.pressure()

    @property
    def congested_area(self):
        """m^2 of floor with rho >= rho_max (1 - 1e-6)."""
        return float(np.count_nonzero(self.rho >= self.rho_max * PACKED_FRACTION) * self.grid.cell_area)

    @property
    def mesh(self):
        """The FiPy ``Grid2D``."""
        return self.grid.mesh

    def cell_variable(self, values, name):
        """A FiPy ``CellVariable`` on :attr:`mesh` holding a ``(ny, nx)`` field."""
        from fipy import CellVariable  # deferred: FiPy is slow to import and only its variables need it

        return CellVariable(mesh=self.mesh, value=np.ravel(values).copy(), name=name)

    @property
    def density_variable(self):
        return self.cell_variable(self.rho, "rho")

    @property
    def pressure_variable(self):
        return self.cell_variable(self.p, "p")

    @property
    def velocity_variable(self):
        """Desired velocity U as a rank-1 FiPy ``FaceVariable`` (normal components on faces)."""
        from fipy import FaceVariable  # deferred: FiPy is slow to import and only its variables need it

        ny, nx = self.grid.shape
        vx = fipy_face_vector(self.ux, np.zeros((ny + 1, nx)))
        vy = fipy_face_vector(np.zeros((ny, nx + 1)), self.uy)
        return FaceVariable(mesh=self.mesh, rank=1, value=np.vstack([vx, vy]))

    @property
    def operator(self):
        """The floor's congestion operator (:attr:`crowdfv.congestion.Projector.operator`)."""
        return self.projector.operator

    def components(self):
        """Which model components this run needed so far."""
        return {
            "step": self.scene.run.step,
            "eikonal": True,
            "transport": self.transport.__name__,
            "lcp": self.counters["pressure_steps"] > 0,
            "pressure_steps": self.counters["pressure_steps"],
            "exit_accounting": self.has_exits,
            "door_capacity": bool(self._capped.size),
            "fronts": bool(self.scene.output.fronts),
            "lcp_fallbacks": self.counters["fallbacks"],
            "dt_halvings": self.counters["dt_halvings"],
            **(self._stepper.components() if self._stepper is not None else {}),
            **(self.scenario.components_used() if self.scenario is not None
               else {"populations": False, "zones": False, "events": False}),
        }

    # ------------------------------------------------------------------
    # one step
    # ------------------------------------------------------------------
    class _Attempt(NamedTuple):
        """A step that kept the bounds: the new density, the persons who left through an exit,
        the projection (``None`` when nothing was over-full) and the density's range."""

        rho: np.ndarray
        out: float
        projection: cg.Projection | None
        lo: float
        hi: float
        #: per named exit, the persons who left through it (None when no exit is named)
        by_exit: np.ndarray | None = None
        #: per measurement line, the persons across it (None without lines)
        by_line: np.ndarray | None = None

    def _attempt(self, dt):
        """One transport + projection step of size dt: ``(attempt, None)`` or ``(None, what failed)``."""
        if self.scenario is not None:  # every population's components (crowdfv.populations)
            return self.scenario.attempt(self, dt)
        g = self.grid
        t0 = time.perf_counter()
        rho = self.transport(self.rho, self.ux, self.uy, dt, g.h, open_x=self.open_x, open_y=self.open_y)
        absorbed = through_faces = through_doors = 0.0  # the exits' outflow of the step, in persons
        named = self.named if self.named is not None and self.named.exit_names else None
        by_exit = None  # the same, per named exit (density units until the end)
        lines = self.measure if self.measure is not None and self.measure.lines else None
        by_line = None  # persons across each measurement line this step
        if lines is not None:
            by_line = lines.transported(self.rho, self.ux, self.uy, dt, g.h, self.open_x, self.open_y)
        if self.has_exits:  # uncapped exits absorb at once; capped ones wait for the projection
            flat = rho.ravel()
            absorbed = float(flat[self._absorb].sum() * g.cell_area)
            if named is not None:
                by_exit = named.out_of_cells(self._absorb, flat[self._absorb])
            flat[self._absorb] = 0.0
        self.counters["transport_seconds"] += time.perf_counter() - t0
        projection = None
        hi = float(rho.max(initial=0.0))
        bounds = self.projector.bounds(rho, hi=hi, dt=dt)
        if bounds is not None:
            t0 = time.perf_counter()
            projection = self.projector.project(rho, bounds, dt=dt)
            self.counters["working_set_growths"] += projection.growths
            if projection.failure is not None:
                return None, projection.failure
            z = projection.z
            rho.ravel()[self.operator.cells[z.rows]] += projection.delta
            if self.has_exits:  # through the Dirichlet exit faces
                through_faces = float(np.dot(self.operator.exit_faces[z.rows], z.values) * g.cell_area)
                if named is not None:
                    by_exit = by_exit + named.out_of_pressure(self.operator.cells[z.rows], z.values)
            if lines is not None:
                by_line = by_line + lines.pressed(self.operator.rows.ravel(), z.rows, z.values, g.cell_area)
            self.counters["projection_seconds"] += time.perf_counter() - t0
        if self._capped.size:  # what the doors let through this step
            flat = rho.ravel()
            through_doors = float(flat[self._capped].sum() * g.cell_area)
            if named is not None:
                by_exit = by_exit + named.out_of_cells(self._capped, flat[self._capped])
            flat[self._capped] = 0.0
        out = absorbed + through_faces + through_doors
        lo = float(rho.min(initial=0.0))
        if bounds is not None or self._capped.size:  # the projection or the doors changed rho since hi was taken
            hi = float(rho.max(initial=0.0))
        if not (lo >= -BOUND_TOL * self.rho_max and hi <= self.rho_max * (1 + BOUND_TOL)):  # NaN fails too
            excess = np.where(np.isfinite(rho), np.maximum(rho - self.rho_max, -rho), np.inf)
            worst = int(np.argmax(excess))
            j, i = np.unravel_index(worst, rho.shape)
            return None, f"rho = {rho.flat[worst]:.6g} at {self.grid.cell_at(j, i)}"
        return self._Attempt(rho, out, projection, lo, hi, None if by_exit is None else by_exit * g.cell_area,
                             by_line), None

    def _solver(name):  # (a class-body helper: the solvers are the projector's, kept in step)
        def get(self):
            return self._solvers[name]

        def put(self, f):
            self._solvers[name] = f
            if getattr(self, "projector", None) is not None:
                setattr(self.projector, name, f)

        return property(get, put, doc=f"The projection's ``{name}`` (setting it reaches the live projector).")

    lcp_solver = _solver("lcp_solver")
    fallback_solver = _solver("fallback_solver")
    inner = _solver("inner")
    del _solver

    def step(self, dt=None) -> StepInfo:
        """Advance by ``min(dt, stable dt)``; halve dt (up to ``run.max_dt_halvings``) if bounds fail."""
        if self._stepper is not None:
            try:
                dt = self._stepper.step(self, dt)
            except W2StepError as err:
                raise SolverError(str(err)) from None
            return StepInfo(t=self.t, dt=dt, pressure=False, lcp=None, halvings=0, fallback=False)
        if self.scenario is not None:  # dt lands on the next event or premovement time
            dt = self.scenario.before_step(self, dt)
        dt = self.dt_stable if dt is None else min(float(dt), self.dt_stable)
        if not math.isfinite(dt):
            dt = self.scene.run.output_every  # nothing moves: any step is exact
        halvings = 0
        while True:
            res, why = self._attempt(dt)
            if res is not None:
                break
            if halvings >= self.scene.run.max_dt_halvings:
                raise SolverError(f"t = {self.t:.6g} s: the step cannot keep 0 <= rho <= rho_max even at "
                                  f"dt = {dt:.3g} s (after {halvings} halvings): {why}")
            dt *= 0.5
            halvings += 1
        self.rho = res.rho
        self.evacuated += res.out
        if res.by_exit is not None:
            self.exit_evacuated = self.exit_evacuated + res.by_exit
        by_line = res.by_line
        if by_line is not None:
            self.line_crossed = self.line_crossed + by_line
        self.t += dt
        self.steps += 1
        self.counters["dt_halvings"] += halvings
        projection = res.projection
        lcp = None if projection is None else projection.lcp
        fallback = projection is not None and projection.fallback
        if projection is not None:
            self.counters["pressure_steps"] += 1
            self.counters["lcp_iterations"] += lcp.iterations
            self.counters["inner_iterations"] += lcp.inner_iterations
            self.counters["lcp_seconds"] += lcp.seconds
            self.counters["fallbacks"] += int(fallback)
            self.max_kkt_residual = max(self.max_kkt_residual, lcp.residual)
            self.projector.accept(projection, dt)
        else:
            self.projector.reset()
        self.max_density_seen = max(self.max_density_seen, res.hi)
        self.min_density_seen = min(self.min_density_seen, res.lo)
        self._track_evacuation(dt)
        if self.named is not None and self.named.room_names:
            self._track_rooms()
        if self.scenario is not None:  # the components; then the events and releases due at the new t
            self.scenario.after_step(self, res, dt)
        return StepInfo(t=self.t, dt=dt, pressure=lcp is not None, lcp=lcp, halvings=halvings, fallback=fallback)

    def _track_rooms(self):
        """A room's clearance time: when it last became (and stays) clear; None while occupied."""
        for k, m in enumerate(self.named.inside(self.rho, self.grid.cell_area)):
            if m > self._empty_room:
                self.room_clearance[k] = None
            elif self.room_clearance[k] is None:
                self.room_clearance[k] = self.t

    def _track_evacuation(self, dt):
        if self.initial_mass <= 0 or not self.has_exits:
            return
        frac = self.evacuated / self.initial_mass
        tol = self.scene.run.evacuated_tolerance
        for lvl, when in self.evacuation_times.items():
            target = lvl if lvl < 1.0 else 1.0 - tol
            if when is None and frac >= target:
                f0 = self._prev_frac
                s = 1.0 if frac <= f0 else (target - f0) / (frac - f0)
                self.evacuation_times[lvl] = self.t - dt + s * dt
        self._prev_frac = frac

    def advance_to(self, t_target, *, on_step=None, until=None):
        """Step until ``t == t_target`` (the last step is shortened to land on it).

        ``until``: a predicate of the simulation, asked after every step; when it is true the
        simulation stops there, before ``t_target``.
        """
        while self.t < t_target - 1e-12 * max(1.0, t_target):
            log_step(self.step(dt=t_target - self.t))
            if on_step is not None:
                on_step(self)
            if until is not None and until(self):
                return
        if self.t > t_target - 1e-9 * max(1.0, t_target):
            self.t = max(self.t, float(t_target))  # snap the round-off of the last step

    @property
    def evacuated_all(self):
        """True once everyone is out (within ``run.evacuated_tolerance``) through an exit."""
        return self.has_exits and self.initial_mass > 0 and self.evacuation_times[1.0] is not None

    # ------------------------------------------------------------------
    # the loop
    # ------------------------------------------------------------------
    def row(self, prev=None):
        """A time-series row of the current state (``prev``: the previous row, for rates)."""
        inside = self.inside
        m0 = self.initial_mass
        flow = 0.0
        if prev is not None and self.t > prev["t"]:
            flow = (self.evacuated - prev["evacuated"]) / (self.t - prev["t"])
        row = {
            "t": self.t,
            "inside": inside,
            "evacuated": self.evacuated,
            "congested_area": self.congested_area,
            "max_density": float(self.rho.max(initial=0.0)),
            "exit_flow": flow,
            "mass_error": (inside + self.evacuated - m0) / m0 if m0 > 0 else inside + self.evacuated,
            "steps": self.steps,
            "dt": self.dt_stable,
            "pressure_steps": self.counters["pressure_steps"],
            "lcp_iterations": self.counters["lcp_iterations"],
            "kkt_residual": self.max_kkt_residual,
        }
        if self.named is not None:
            for name, v in zip(self.named.exit_names, self.exit_evacuated):
                row[f"evacuated_{name}"] = float(v)
            for name, v in zip(self.named.room_names, self.named.inside(self.rho, self.grid.cell_area)):
                row[f"inside_{name}"] = float(v)
        if self.scenario is not None:
            row.update(self.scenario.row(self))
        if self.measure is not None:
            m = self.measure
            prev_crossed = self.line_crossed if prev is None else [prev[f"crossed_{c.name}"] for c in m.lines]
            span = 0.0 if prev is None else self.t - prev["t"]
            persons = m.area_persons(self.rho.ravel(), self.grid.cell_area)
            row.update(m.row(self.line_crossed, prev_crossed, span, persons))
        return row

    def fronts(self):
        """Fronts of the current state (packed zone boundary and crowd edge)."""
        f = self.scene.fronts
        ref = min((g.density for g in self.scene.crowd.group if g.density > 0), default=0.0)
        return track_fronts(self.t, self.rho, grid=self.grid, rho_max=self.rho_max, rho_ref=ref,
                            smoothing=f.smoothing, edge_fraction=f.edge_fraction)

    def output_times(self):
        """The scene's output times (:func:`crowdfv.run.output_times`)."""
        return output_times(self.scene.run)

    def summary(self, wall_seconds):
        m0 = self.initial_mass
        return {
            "model": "continuum",
            "version": __version__,
            "scene": self.scene.source,
            "parameters": self.scene.to_dict(),
            "grid": {"nx": self.grid.nx, "ny": self.grid.ny, "h": self.grid.h,
                     "floor_cells": int(self.grid.floor.sum()), "exit_cells": int(self.grid.exit.sum())},
            "transport": self.transport.__name__,
            "lcp_solver": getattr(self.lcp_solver, "__name__", str(self.lcp_solver)),
            "t": self.t,
            "steps": self.steps,
            "dt": self.dt_stable,
            "wall_seconds": wall_seconds,
            "setup_seconds": self.setup_seconds,
            "initial_mass": m0,
            "inside": self.inside,
            "evacuated": self.evacuated,
            "mass_error": (self.inside + self.evacuated - m0) / m0 if m0 > 0 else self.inside + self.evacuated,
            "max_density": self.max_density_seen,
            "min_density": self.min_density_seen,
            "max_kkt_residual": self.max_kkt_residual,
            "evacuation_times": {f"{int(round(lvl * 100))}%": v for lvl, v in self.evacuation_times.items()},
            "components": self.components(),
            "counters": dict(self.counters),
            "doors": self.doors(),
            **self._named_summary(),
            **(self.scenario.summary(self) if self.scenario is not None else {}),
        }

    def _named_summary(self):
        """``exits``: persons out through each named exit and its share; ``rooms``: each clearance time."""
        if self.named is None:
            return {}
        out = {}
        if self.named.exit_names:
            out["exits"] = {n: {"evacuated": float(v),
                                "share": float(v / self.evacuated) if self.evacuated > 0 else None}
                            for n, v in zip(self.named.exit_names, self.exit_evacuated)}
        if self.named.room_names:
            now = self.named.inside(self.rho, self.grid.cell_area)
            out["rooms"] = {n: {"initial": float(m0), "inside": float(m), "clearance_time": c}
                            for n, m0, m, c in zip(self.named.room_names, self.room_initial, now, self.room_clearance)}
        return out

    def doors(self):
        """The capped exits as the grid has them: per door its width (m), how it was measured, its flow bound.

        One record per connected component of capped exit cells
        (:func:`crowdfv.grid.door_openings`), with ``capacity`` (persons/(m s),
        the tightest of its cells) and ``max_flow`` (persons/s, what the door
        passes when it works at its capacity).
        """
        out = []
        cap = self.grid.capacity
        for d in door_openings(self.grid):
            c = cap.ravel()[d.cells]
            out.append({**d.to_dict(), "capacity": float(c.min()), "max_flow": float(np.sum(c * d.share()))})
        return out

    # ------------------------------------------------------------------
    # state, for checkpoints
    # ------------------------------------------------------------------
    _STATE = ("rho", "t", "steps", "evacuated", "initial_mass", "counters", "max_kkt_residual",
              "max_density_seen", "min_density_seen", "evacuation_times", "_prev_frac", "exit_evacuated",
              "room_clearance", "line_crossed")

    def state(self, *, copy=True) -> dict:
        """Everything that evolves: :meth:`restore` of it continues the run bit for bit.

        That includes the projector's state (:meth:`crowdfv.congestion.Projector.state`:
        the last LCP solutions and the multigrid hierarchy the next projection would move).
        ``copy=False`` gives the live objects instead of copies (for a caller that writes
        them out before the next step, as :class:`~crowdfv.checkpoint.Checkpointer` does).
        """
        state = {k: _copy.deepcopy(getattr(self, k)) if copy else getattr(self, k) for k in self._STATE}
        state.update(self.projector.state(copy=copy))
        if self._stepper is not None:  # the W2 step's warm start
            state["w2_warm"] = _copy.deepcopy(self._stepper.warm) if copy else self._stepper.warm
        if self.scenario is not None:
            state.update(self.scenario.state())
        return state

    def restore(self, state: dict):
        """Continue from a :meth:`state` of a simulation of the same scene."""
        if np.shape(state["rho"]) != self.grid.shape:
            raise ValueError(f"the saved state is on a {np.shape(state['rho'])} grid, this one is {self.grid.shape}")
        for k in self._STATE:
            setattr(self, k, _copy.deepcopy(state[k]))
        if self.scenario is not None:  # the events applied so far (grid, projector, fields), the components
            self.scenario.restore(self, state)
        self.projector.restore(state)
        if self._stepper is not None:
            self._stepper.warm = _copy.deepcopy(state.get("w2_warm"))

    # ------------------------------------------------------------------
    # the loop
    # ------------------------------------------------------------------
    def run(self, handlers=(), *, progress=False, checkpoint=None, resume=None, stop=None) -> Result:
        """Run to ``run.t_end``, calling every handler at each output time (:func:`crowdfv.run.run`)."""
        return run_loop(self, handlers, progress=progress, checkpoint=checkpoint, resume=resume, stop=stop)


def simulate(scene: Scene, *, out_dir=None, handlers=(), progress=False, checkpoint_every=None, resume=False,
             stop=None, **solver_options) -> Result:
    """Run a scene to its end; with ``out_dir``, write the standard outputs there.

    ``checkpoint_every`` (seconds of wall time) writes ``out_dir/checkpoint.npz`` as the
    run goes; ``resume=True`` continues from it. ``solver_options`` go to
    :class:`Simulation` (``transport=``, ``lcp_solver=``, ...).
    """
    sim = Simulation(scene, **solver_options)
    hs = list(handlers)
    checkpoint = state = None
    if out_dir is not None:
        hs = standard_handlers(out_dir, scene) + hs
        path = Path(out_dir) / CHECKPOINT_NAME
        if resume:
            state = Checkpointer.load(path, scene)
        if checkpoint_every is not None:
            checkpoint = Checkpointer(path, every=checkpoint_every)
    elif resume or checkpoint_every is not None:
        raise ValueError("checkpoints need an out_dir")
    return run_loop(sim, hs, progress=progress, checkpoint=checkpoint, resume=state, stop=stop)
