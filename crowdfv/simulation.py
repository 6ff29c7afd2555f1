"""The continuum solver: a :class:`Simulation` you can step, and :func:`simulate`.

Data flow of one step (``Simulation.step``)::

    rho^n --transport (free, U)--> rho* --exits absorb--> --LCP projection--> rho^{n+1}

The transport scheme and the LCP solver are plain functions passed in
(defaults from the scene's ``[run]`` table); output handlers are passed to
:meth:`Simulation.run` and called at every output time.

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

import contextlib
import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import congestion as cg
from . import transport as tr
from .desired import face_velocity, scene_distance
from .fronts import PACKED_FRACTION, track_fronts
from .grid import build_grid, initial_density
from .named import NamedAccounts
from .scene import Scene

__all__ = ["Simulation", "StepInfo", "Result", "SolverError", "simulate", "Checkpointer", "Interrupted", "scheme_for", "TIMESERIES_COLUMNS",
           "EVACUATION_LEVELS"]

#: columns of ``timeseries.csv`` (the first five are the contract)
TIMESERIES_COLUMNS = (
    "t", "inside", "evacuated", "congested_area", "max_density",
    "exit_flow", "mass_error", "steps", "dt", "pressure_steps", "lcp_iterations", "kkt_residual",
)
#: evacuated fractions whose times ``summary.json`` reports
EVACUATION_LEVELS = (0.5, 0.9, 0.99, 1.0)

#: density bounds are checked to this relative round-off
BOUND_TOL = 1e-9
#: cells around the over-full cells and the last packed zone in the projection's working set
WORKING_WIDTH = 3


@dataclass(frozen=True, eq=False)
class RowValues:
    """Values on some rows of the congestion operator (0 on the others): an LCP solution."""

    rows: np.ndarray
    values: np.ndarray

    def at(self, rows):
        """The values on ``rows`` (sorted), 0 where unknown."""
        if self.rows.size == 0:
            return np.zeros(len(rows))
        if len(rows) > cg.AMG_ROWS:  # a merge of the two sorted lists (compiled): a tenth of the binary search
            from . import _kernels

            return _kernels.gather_sorted(self.rows, self.values, np.asarray(rows, dtype=np.int64))
        pos = np.minimum(np.searchsorted(self.rows, rows), self.rows.size - 1)
        return np.where(self.rows[pos] == rows, self.values[pos], 0.0)


class SolverError(RuntimeError):
    """The step could not keep 0 <= rho <= rho_max even with the smallest allowed dt."""


def scheme_for(run):
    """The transport kernel a ``[run]`` table names (``scheme``, ``limiter``).

    >>> from crowdfv.scene import RunParams
    >>> scheme_for(RunParams(t_end=1.0, scheme="muscl", limiter="vanleer")).__name__
    'muscl_vanleer'
    """
    if run.scheme == "upwind":
        return tr.upwind
    return tr.make_muscl(tr.LIMITERS[run.limiter])


@functools.lru_cache(maxsize=1)
def _blas_controller():
    """threadpoolctl's view of the loaded BLAS libraries, made on first use (a limit then costs ~10 us)."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@contextlib.contextmanager
def single_threaded_blas():
    """Pin BLAS to one thread for the small sparse work of a run (threadpoolctl), then restore."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


@dataclass(frozen=True)
class StepInfo:
    t: float
    dt: float
    pressure: bool
    lcp: cg.LCPResult | None
    halvings: int
    fallback: bool


@dataclass
class Result:
    """What :meth:`Simulation.run` returns: the time series, the summary and the final state."""

    timeseries: dict
    summary: dict
    simulation: "Simulation" = field(repr=False)


def _version():
    from . import __version__

    return __version__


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
        Used when ``lcp_solver`` does not converge; default policy iteration with direct solves.
    inner : callable, optional
        Inner linear solver of the active-set method.
    """

    def __init__(self, scene: Scene, *, transport=None, lcp_solver=None, fallback_solver=None, inner=None):
        t0 = time.perf_counter()
        self.scene = scene
        self.grid = grid = build_grid(scene)
        self.rho_max = scene.crowd.max_density
        self.rho = initial_density(scene, grid)
        self.D = scene_distance(scene, grid)
        self.ux, self.uy = face_velocity(grid, self.D, speed=scene.crowd.speed)
        fl = grid.floor
        self.open_x = np.zeros((grid.ny, grid.nx + 1), dtype=bool)
        self.open_x[:, 1:-1] = fl[:, :-1] & fl[:, 1:]
        self.open_y = np.zeros((grid.ny + 1, grid.nx), dtype=bool)
        self.open_y[1:-1, :] = fl[:-1, :] & fl[1:, :]
        self.transport = transport or scheme_for(scene.run)
        self.lcp_solver = lcp_solver or cg.active_set
        self.fallback_solver = fallback_solver or cg.policy_iteration
        self.inner = inner or cg.auto_inner
        self.dt_stable = tr.stable_dt(self.ux, self.uy, grid.h, cfl=scene.run.cfl,
                                      cfl_factor=getattr(self.transport, "cfl_factor", 0.5))
        self.has_exits = bool(grid.exit.any())
        capped = grid.capped
        self._capped = np.flatnonzero(capped.ravel())  # flat indices: exits are few cells, fancy-index them
        self._absorb = np.flatnonzero((grid.exit & ~capped).ravel())
        self._op = None  # the congestion operator, built on the first packed step
        self.z = None  # last LCP solution (density units), the warm start
        self._z_older = None  # the one before, for a linear extrapolation in time
        self._z_dt = None  # the step of the last LCP solution: p = z h^2 / (dt rho_max)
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
        self.named = NamedAccounts.build(scene, grid)  # named exits and rooms (None: nothing named)
        self.exit_evacuated = np.zeros(len(self.named.exit_names) if self.named else 0)
        self.room_initial = self.named.inside(self.rho, grid.cell_area) if self.named else np.zeros(0)
        self.room_clearance = [0.0 if m <= self._empty_room else None for m in self.room_initial]

    @property
    def extra_columns(self):
        """``timeseries.csv`` columns of the named exits and rooms (after :data:`TIMESERIES_COLUMNS`)."""
        return self.named.columns if self.named else ()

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
        if self.z is None:
            return np.zeros(self.grid.shape)
        p = np.zeros(self.grid.shape)
        p.ravel()[self.operator.cells[self.z.rows]] = self.z.values * (self.grid.cell_area / (self._z_dt * self.rho_max))
        return p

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
        from fipy import CellVariable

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
        from fipy import FaceVariable

        from .grid import fipy_face_vector

        ny, nx = self.grid.shape
        vx = fipy_face_vector(self.ux, np.zeros((ny + 1, nx)))
        vy = fipy_face_vector(np.zeros((ny, nx + 1)), self.uy)
        return FaceVariable(mesh=self.mesh, rank=1, value=np.vstack([vx, vy]))

    @property
    def operator(self):
        if self._op is None:
            self._op = cg.CongestionOperator.from_grid(self.grid)
        return self._op

    def components(self):
        """Which model components this run needed so far."""
        return {
            "eikonal": True,
            "transport": self.transport.__name__,
            "lcp": self.counters["pressure_steps"] > 0,
            "pressure_steps": self.counters["pressure_steps"],
            "exit_accounting": self.has_exits,
            "door_capacity": bool(self._capped.size),
            "fronts": bool(self.scene.output.fronts),
            "lcp_fallbacks": self.counters["fallbacks"],
            "dt_halvings": self.counters["dt_halvings"],
        }

    # ------------------------------------------------------------------
    # one step
    # ------------------------------------------------------------------
    def _attempt(self, dt):
        """One transport + projection step of size dt: ``(state, None)`` or ``(None, what failed)``."""
        g = self.grid
        t0 = time.perf_counter()
        rho = self.transport(self.rho, self.ux, self.uy, dt, g.h, open_x=self.open_x, open_y=self.open_y)
        out = 0.0
        named = self.named if self.named is not None and self.named.exit_names else None
        by_exit = None
        if self.has_exits:  # uncapped exits absorb at once; capped ones wait for the projection
            flat = rho.ravel()
            out = float(flat[self._absorb].sum() * g.cell_area)
            if named is not None:
                by_exit = named.out_of_cells(self._absorb, flat[self._absorb])
            flat[self._absorb] = 0.0
        self.counters["transport_seconds"] += time.perf_counter() - t0
        lcp = None
        fallback = False
        z = None
        hi = float(rho.max(initial=0.0))
        over = hi > self.rho_max * (1 + 1e-12)
        capped_over = upper = None
        if self._capped.size and self.operator.has_capacity:  # a door fed beyond its capacity: projection too
            op = self.operator
            upper = op.upper(rho_max=self.rho_max, dt=dt, h=g.h)  # per row: rho_max, or the door's budget
            capped_over = rho.ravel()[op.cells[op.capped]] > upper[op.capped] * (1 + 1e-12)
            over = over or bool(capped_over.any())
        if over:
            t0 = time.perf_counter()
            z, lcp, fallback, delta, why = self._project(rho, capped_over, upper)
            if why is not None:
                return None, why
            rho.ravel()[self.operator.cells[z.rows]] += delta
            if self.has_exits:
                out += float(np.dot(self.operator.exit_faces[z.rows], z.values) * g.cell_area)
                if named is not None:
                    by_exit = by_exit + named.out_of_pressure(self.operator.cells[z.rows], z.values)
            self.counters["projection_seconds"] += time.perf_counter() - t0
        if self._capped.size:  # what the doors let through this step
            flat = rho.ravel()
            out += float(flat[self._capped].sum() * g.cell_area)
            if named is not None:
                by_exit = by_exit + named.out_of_cells(self._capped, flat[self._capped])
            flat[self._capped] = 0.0
        lo = float(rho.min(initial=0.0))
        if over or self._capped.size:  # the projection or the doors changed rho since hi was taken
            hi = float(rho.max(initial=0.0))
        if not (lo >= -BOUND_TOL * self.rho_max and hi <= self.rho_max * (1 + BOUND_TOL)):  # NaN fails too
            excess = np.where(np.isfinite(rho), np.maximum(rho - self.rho_max, -rho), np.inf)
            worst = int(np.argmax(excess))
            j, i = np.unravel_index(worst, rho.shape)
            return None, f"rho = {rho.flat[worst]:.6g} at {self.grid.cell_at(j, i)}"
        return (rho, out, z, lcp, fallback, lo, hi, by_exit), None

    def _project(self, rho, capped_over, upper):
        """The LCP of the step on a working set around the over-full cells and the last packed zone.

        Returns ``(z, lcp, fallback, delta, why)``: the solution on the set's rows,
        the density change of those rows, or ``why`` it failed. ``upper`` is the
        bound of every operator row when doors have a capacity (None otherwise).
        The set grows (and the LCP is solved again from its solution) when a
        packed row ends on its boundary; at the whole floor it is the floor's LCP.
        """
        with _blas_controller().limit(limits=1, user_api="blas"):  # also when the user owns the loop
            return self._project_pinned(rho, capped_over, upper)

    def _project_pinned(self, rho, capped_over, upper):
        op = self.operator
        seed = rho > self.rho_max * (1 + 1e-12)
        if capped_over is not None and capped_over.any():
            seed.ravel()[op.cells[op.capped][capped_over]] = True
        if self.z is not None:
            seed.ravel()[op.cells[self.z.rows[self.z.values > 0]]] = True
        width = max(WORKING_WIDTH, 1)
        guess = None
        fallback = False
        while True:
            ws = op.working_set(seed, width=width)
            rs = rho.ravel()[op.cells[ws.rows]]
            problem = ws.problem(rs, rho_max=self.rho_max, upper=None if upper is None else upper[ws.rows])
            z0 = self._warm_start(ws.rows) if guess is None else guess(ws.rows)
            try:
                lcp = self.lcp_solver(problem, z0=z0, inner=self.inner)
            except (ArithmeticError, RuntimeError, ValueError, np.linalg.LinAlgError):
                lcp = None  # a breakdown inside an inner solver (a singular factor, say): the fallback's job
            if lcp is None or not lcp.converged:
                fallback = True
                lcp = self.fallback_solver(problem, z0=None)
                if not lcp.converged:
                    return None, lcp, fallback, None, (f"the fallback LCP solver did not converge "
                                                       f"(residual {lcp.residual:.3g})")
            z = RowValues(ws.rows, lcp.z)
            if ws.n == op.n or not np.any(lcp.z[ws.boundary] > 0):
                return z, lcp, fallback, ws.apply(lcp.z), None
            width *= 4  # the packed zone reaches the set's edge: grow the set, start from this solution
            self.counters["working_set_growths"] += 1
            guess = z.at

    def _warm_start(self, rows):
        """Initial guess of the LCP on ``rows``: the last pressure, linearly extrapolated when two are known."""
        if self.z is None:
            return None
        if self._z_older is None:
            return self.z.at(rows)
        return 2.0 * self.z.at(rows) - self._z_older.at(rows)

    def step(self, dt=None) -> StepInfo:
        """Advance by ``min(dt, stable dt)``; halve dt (up to ``run.max_dt_halvings``) if bounds fail."""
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
        rho, out, z, lcp, fallback, lo, hi, by_exit = res
        self.rho = rho
        self.evacuated += out
        if by_exit is not None:
            self.exit_evacuated = self.exit_evacuated + by_exit * self.grid.cell_area
        self.t += dt
        self.steps += 1
        self.counters["dt_halvings"] += halvings
        if lcp is not None:
            self.counters["pressure_steps"] += 1
            self.counters["lcp_iterations"] += lcp.iterations
            self.counters["inner_iterations"] += lcp.inner_iterations
            self.counters["lcp_seconds"] += lcp.seconds
            self.counters["fallbacks"] += int(fallback)
            self.max_kkt_residual = max(self.max_kkt_residual, lcp.residual)
            self._z_older = self.z
            self.z = z
            self._z_dt = dt
        elif self.z is not None:
            self.z = self._z_older = self._z_dt = None
        self.max_density_seen = max(self.max_density_seen, hi)
        self.min_density_seen = min(self.min_density_seen, lo)
        self._track_evacuation(dt)
        if self.named is not None and self.named.room_names:
            self._track_rooms()
        return StepInfo(t=self.t, dt=dt, pressure=lcp is not None, lcp=lcp, halvings=halvings, fallback=fallback)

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

    def _track_rooms(self):
        """A room's clearance time: when it last became (and stays) clear; None while occupied."""
        for k, m in enumerate(self.named.inside(self.rho, self.grid.cell_area)):
            if m > self._empty_room:
                self.room_clearance[k] = None
            elif self.room_clearance[k] is None:
                self.room_clearance[k] = self.t

    def advance_to(self, t_target, *, on_step=None, until=None):
        """Step until ``t == t_target`` (the last step is shortened to land on it).

        ``until``: a predicate of the simulation, asked after every step; when it is true the
        simulation stops there, before ``t_target``.
        """
        while self.t < t_target - 1e-12 * max(1.0, t_target):
            self.step(dt=t_target - self.t)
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
        return row

    def fronts(self):
        """Fronts of the current state (packed zone boundary and crowd edge)."""
        f = self.scene.fronts
        ref = min((g.density for g in self.scene.crowd.group if g.density > 0), default=0.0)
        return track_fronts(self.t, self.rho, grid=self.grid, rho_max=self.rho_max, rho_ref=ref,
                            smoothing=f.smoothing, edge_fraction=f.edge_fraction)

    def output_times(self):
        run = self.scene.run
        n = int(math.floor(run.t_end / run.output_every + 1e-9))
        times = [k * run.output_every for k in range(n + 1)]
        if run.t_end - times[-1] > 1e-9 * max(1.0, run.t_end):
            times.append(run.t_end)
        return times

    def summary(self, wall_seconds):
        m0 = self.initial_mass
        return {
            "model": "continuum",
            "version": _version(),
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
            **self._named_summary(),
        }

    def _named_summary(self):
        """``exits``: persons out through each named exit and its share; ``rooms``: each clearance time."""
        if self.named is None:
            return {}
        out = {}
        if self.named.exit_names:
            out["exits"] = {n: {"evacuated": float(v), "share": float(v / self.evacuated) if self.evacuated > 0 else None}
                            for n, v in zip(self.named.exit_names, self.exit_evacuated)}
        if self.named.room_names:
            now = self.named.inside(self.rho, self.grid.cell_area)
            out["rooms"] = {n: {"initial": float(m0), "inside": float(m), "clearance_time": c}
                            for n, m0, m, c in zip(self.named.room_names, self.room_initial, now, self.room_clearance)}
        return out

    # ------------------------------------------------------------------
    # state, for checkpoints
    # ------------------------------------------------------------------
    _STATE = ("rho", "z", "_z_older", "_z_dt", "t", "steps", "evacuated", "initial_mass", "counters",
              "max_kkt_residual", "max_density_seen", "min_density_seen", "evacuation_times", "_prev_frac",
              "exit_evacuated", "room_clearance")

    def state(self) -> dict:
        """Everything that evolves, copied: :meth:`restore` of it continues the run bit for bit.

        That includes the multigrid hierarchy the next projection would move
        (:meth:`crowdfv.congestion.GeometricSA.from_stencil`): a fresh one gives the same
        projection only to round-off.
        """
        import copy

        state = {k: copy.deepcopy(getattr(self, k)) for k in self._STATE}
        state["lcp_cache"] = copy.deepcopy(self._lcp_cache(build=False))
        return state

    def _lcp_cache(self, *, build):
        """The floor stencil's cache of the congestion operator (``{}`` when none was needed yet)."""
        op = self.operator if build else self._op
        if op is None or (not build and "stencil" not in op.__dict__):
            return {}
        return op.stencil.cache

    def restore(self, state: dict):
        """Continue from a :meth:`state` of a simulation of the same scene."""
        import copy

        if np.shape(state["rho"]) != self.grid.shape:
            raise ValueError(f"the saved state is on a {np.shape(state['rho'])} grid, this one is {self.grid.shape}")
        for k in self._STATE:
            setattr(self, k, copy.deepcopy(state[k]))
        saved = state.get("lcp_cache") or {}
        if saved or self._lcp_cache(build=False):
            cache = self._lcp_cache(build=True)
            cache.clear()
            cache.update(copy.deepcopy(saved))

    # ------------------------------------------------------------------
    # the loop
    # ------------------------------------------------------------------
    def run(self, handlers=(), *, progress=False, checkpoint=None, resume=None, stop=None) -> Result:
        """Run to ``run.t_end``, calling every handler at each output time.

        With ``run.stop_when_evacuated`` (the default) the run ends as soon as everyone is out
        (within ``run.evacuated_tolerance``), with a last output row at that time;
        ``summary["stopped"]`` says why it ended (``"evacuated"``, ``"t_end"`` or ``"interrupted"``).

        A handler has ``start(sim)``, ``output(sim, row)`` and ``finish(sim, summary)``,
        and optionally ``state()`` / ``restore(sim, state)`` for checkpoints.

        Parameters
        ----------
        checkpoint : Checkpointer, optional
            Asked after every step whether a checkpoint is due (``checkpoint.due()``)
            and then told to ``save`` the run.
        resume : dict, optional
            A checkpoint (:meth:`Checkpointer.load`) to continue from.
        stop : callable, optional
            Polled between steps; when it returns true the run saves a checkpoint,
            writes the outputs it has and raises :class:`Interrupted`.
        """
        t_wall = time.perf_counter()
        wall_before = 0.0
        rows = []
        bar = None
        if resume is not None:
            self.restore(resume["sim"])
            rows = [dict(r) for r in resume["rows"]]
            wall_before = resume.get("wall_seconds", 0.0)
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=self.scene.run.t_end, initial=min(self.t, self.scene.run.t_end), unit="s", delay=2.0,
                       disable=None, leave=False,
                       bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s simulated [{elapsed}<{remaining}]")

        def elapsed():
            return wall_before + time.perf_counter() - t_wall

        def save():
            checkpoint.save(self, rows, handlers, wall_seconds=elapsed())

        def tick(sim):
            if bar is not None:
                bar.update(min(sim.t, bar.total) - bar.n)
            if stop is not None and stop():
                if checkpoint is not None:
                    save()
                raise _Stop
            if checkpoint is not None and checkpoint.due():
                save()

        interrupted = False
        with single_threaded_blas():
            for i, h in enumerate(handlers):
                saved = resume["handlers"][i] if resume is not None and i < len(resume["handlers"]) else None
                if saved is not None and hasattr(h, "restore"):
                    h.restore(self, saved)
                else:
                    h.start(self)
            if rows:  # resuming: the outputs after the last one written (the state may sit on one)
                todo = [t for t in self.output_times() if t > rows[-1]["t"] + 1e-12]
            else:
                todo = [self.t] + [t for t in self.output_times() if t > self.t + 1e-12]
            # nothing left to do once everyone is out: the scene has no later events
            done = (lambda sim: sim.evacuated_all) if self.scene.run.stop_when_evacuated else None
            try:
                for t_out in todo:
                    if done is not None and rows and done(self):
                        break
                    self.advance_to(t_out, on_step=tick, until=done)
                    row = self.row(rows[-1] if rows else None)
                    rows.append(row)
                    for h in handlers:
                        h.output(self, row)
            except _Stop:
                interrupted = True
        if bar is not None:
            bar.close()
        summary = self.summary(elapsed())
        summary["interrupted"] = interrupted
        summary["stopped"] = ("interrupted" if interrupted else
                              "evacuated" if done is not None and self.evacuated_all and self.t < self.scene.run.t_end
                              else "t_end")
        for h in handlers:
            h.finish(self, summary)
        ts = {k: np.array([r[k] for r in rows]) for k in TIMESERIES_COLUMNS + self.extra_columns}
        result = Result(timeseries=ts, summary=summary, simulation=self)
        if interrupted:
            raise Interrupted(result)
        if checkpoint is not None:
            checkpoint.done()
        return result


class _Stop(Exception):
    pass


class Interrupted(KeyboardInterrupt):
    """The run was stopped between two steps (``stop()`` said so); ``.result`` holds what it had."""

    def __init__(self, result):
        super().__init__(f"interrupted at t = {result.simulation.t:.6g} s")
        self.result = result


class Checkpointer:
    """Saves the whole run (state, rows, handler states) to ``path`` every ``every`` seconds of wall time.

    Written atomically (temporary file, then rename), with the scene's parameters and the
    package version; :meth:`load` refuses a checkpoint of another scene.
    """

    def __init__(self, path, *, every=60.0, clock=time.monotonic):
        from pathlib import Path

        self.path = Path(path)
        self.every = float(every)
        self.clock = clock
        self.last = clock()
        self.saves = 0

    def due(self):
        return self.clock() - self.last >= self.every

    def save(self, sim, rows, handlers, *, wall_seconds):
        import pickle

        from .output import atomic_write

        payload = {
            "format": 1,
            "version": _version(),
            "parameters": sim.scene.to_dict(),
            "sim": sim.state(),
            "rows": [dict(r) for r in rows],
            "handlers": [h.state() if hasattr(h, "state") else None for h in handlers],
            "wall_seconds": wall_seconds,
        }

        def write(tmp):
            with open(tmp, "wb") as fh:
                pickle.dump(payload, fh, protocol=pickle.HIGHEST_PROTOCOL)

        atomic_write(self.path, write)
        self.last = self.clock()
        self.saves += 1

    def done(self):
        """The run finished: the checkpoint has served."""
        self.path.unlink(missing_ok=True)

    @staticmethod
    def load(path, scene):
        """Read a checkpoint (a pickle this package wrote: load only your own files)."""
        import pickle

        from .scene import SceneError

        try:
            with open(path, "rb") as fh:
                payload = pickle.load(fh)
        except FileNotFoundError:
            raise SceneError(str(path), "", "no checkpoint to resume from (was the run started with this --out?)") \
                from None
        except Exception as err:  # a truncated or foreign file
            raise SceneError(str(path), "", f"cannot read the checkpoint ({err.__class__.__name__}: {err})") from None
        if not isinstance(payload, dict) or payload.get("format") != 1:
            raise SceneError(str(path), "", "not a crowdfv checkpoint")
        now = scene.to_dict()
        if payload["parameters"] != now:
            key = _first_difference(payload["parameters"], now)
            raise SceneError(scene.source, key, "differs from the checkpoint's scene; resume with the same scene "
                             "and --set options")
        return payload


def _first_difference(a, b, prefix=""):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if a.get(k) != b.get(k):
                return _first_difference(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else k)
    return prefix or "scene"


def simulate(scene: Scene, *, out_dir=None, handlers=(), progress=False, checkpoint_every=None, resume=False,
             stop=None, **solver_options) -> Result:
    """Run a scene to its end; with ``out_dir``, write the standard outputs there.

    ``checkpoint_every`` (seconds of wall time) writes ``out_dir/checkpoint.pkl`` as the
    run goes; ``resume=True`` continues from it. ``solver_options`` go to
    :class:`Simulation` (``transport=``, ``lcp_solver=``, ...).
    """
    from pathlib import Path

    from .output import standard_handlers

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
    return sim.run(hs, progress=progress, checkpoint=checkpoint, resume=state, stop=stop)


#: file name of the checkpoint in an output folder
CHECKPOINT_NAME = "checkpoint.pkl"
