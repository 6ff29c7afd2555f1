"""The projection of a simulation's steps: one :class:`Projector` per floor, with its policy and its state.

After the free transport step, :meth:`Projector.bounds` says whether the density
breaks a bound (an over-full floor cell, or a capped door fed beyond its budget),
and :meth:`Projector.project` solves the step's LCP on a working set of rows
around the over-full cells and the last packed zone:

- growth: when a packed row ends on the set's boundary, the set grows
  (``width *= 4``) and the LCP is solved again, starting from the last solution;
  at the whole floor it is the floor's LCP;
- warm start: the last pressure, extrapolated linearly in time when the two
  last ones are known (the pressure, not the LCP's unknown ``z = dt rho_max p / h^2``,
  which scales with the step that produced it: a shortened step's solution must not be
  extrapolated as if it were a full one), converted to the new step;
- fallback: a breakdown or a non-converged result of the LCP solver hands the
  problem to the fallback solver (from no guess).

The projector keeps the last solutions (:attr:`Projector.z`, the one before it,
and the step it was solved with) once the caller :meth:`~Projector.accept`\\ s a
projection, and forgets them after a step without one (:meth:`~Projector.reset`).

Examples
--------
>>> import numpy as np
>>> from crowdfv.grid import Grid
>>> floor = np.ones((1, 3), bool)
>>> pr = Projector(Grid.from_masks(floor, np.zeros((1, 3), bool)), rho_max=1.0)
>>> rho = np.array([[1.0, 1.5, 0.2]])               # a closed corridor of 3 cells
>>> proj = pr.project(rho, pr.bounds(rho, hi=1.5, dt=0.1))
>>> rho.ravel()[pr.operator.cells[proj.z.rows]] += proj.delta
>>> np.round(rho, 12).tolist(), proj.fallback, proj.failure
([[1.0, 1.0, 0.7]], False, None)
>>> pr.bounds(rho, hi=float(rho.max()), dt=0.1) is None   # nothing over-full any more
True
"""

from __future__ import annotations

import copy as _copy
from typing import NamedTuple

import numpy as np

from .._blas import _blas_controller
from .lcp import active_set, fallback as default_fallback
from .linear import auto_inner
from .operator import CongestionOperator
from .problem import LCPResult, RowValues

__all__ = ["Projector", "Projection", "Bounds", "BOUND_TOL", "OVERFULL_TOL", "WORKING_WIDTH"]

#: density bounds are checked to this relative round-off (after a step:
#: ``-BOUND_TOL rho_max <= rho <= (1 + BOUND_TOL) rho_max``)
BOUND_TOL = 1e-9
#: a cell is over-full (the step needs a projection) above ``rho_max (1 + OVERFULL_TOL)``, a capped
#: door above ``(1 + OVERFULL_TOL)`` times its budget
OVERFULL_TOL = 1e-12
#: cells around the over-full cells and the last packed zone in the projection's working set
WORKING_WIDTH = 3
#: the factor by which the working set's width grows when its packed zone reaches its edge
GROWTH = 4
#: after a warm-started step whose working set grew, the next ones start at the width that sufficed,
#: one cell less a step until :data:`WORKING_WIDTH` (hall10k's first 10 s, while the jams form: 29
#: growths in 85 projections at a fixed width of 3 cells). A cold start's growths are not kept: its
#: set lacked the packed zone, which the next step's set holds.
WIDTH_DECAY = 1


class Bounds(NamedTuple):
    """The bounds of a step's LCP: the capped exit rows over their budget, and every row's bound.

    Both are ``None`` when the doors have no capacity (every floor row's bound is ``rho_max``).
    """

    capped_over: np.ndarray | None
    upper: np.ndarray | None


class Projection(NamedTuple):
    """What :meth:`Projector.project` returns.

    ``z``: the LCP solution on the working set's rows; ``delta``: the density change
    of those rows; ``lcp``: the solver's result; ``fallback``: the fallback solver was
    used; ``growths``: how often the working set grew; ``failure``: why the projection
    failed (then ``z`` and ``delta`` are ``None``), else ``None``; ``width``: the working
    set's width (cells) in the end.
    """

    z: RowValues | None
    lcp: LCPResult | None
    fallback: bool
    delta: np.ndarray | None
    growths: int
    failure: str | None
    width: int = 0


class Projector:
    """The LCP projection of a floor's steps: working-set growth, warm start, fallback, and its state.

    Parameters
    ----------
    grid : crowdfv.grid.Grid
    rho_max : float
        The packed density.
    lcp_solver, fallback_solver : callable, optional
        LCP solvers (see :mod:`crowdfv.congestion`); the fallback is used when
        ``lcp_solver`` does not converge or breaks down (default :func:`~crowdfv.congestion.lcp.fallback`:
        a cold active set with the multigrid, policy iteration with direct solves on small sets).
    inner : callable, optional
        Inner linear solver passed to ``lcp_solver``.
    """

    #: the attributes that evolve from step to step (:meth:`state`; the keys are those of a checkpoint)
    _STATE = ("z", "_z_older", "_z_dt", "_z_older_dt", "_width")

    def __init__(self, grid, *, rho_max, lcp_solver=active_set, fallback_solver=default_fallback, inner=auto_inner):
        self.grid = grid
        self.rho_max = rho_max
        self.lcp_solver = lcp_solver
        self.fallback_solver = fallback_solver
        self.inner = inner
        self._doors = bool(grid.capped.any())
        self._op = None  # the congestion operator, built on the first packed step
        self.z = None  # last LCP solution (density units), the warm start
        self._z_older = None  # the one before, for a linear extrapolation in time
        self._z_dt = None  # the step of the last LCP solution: p = z h^2 / (dt rho_max)
        self._z_older_dt = None  # the step of the one before
        self._width = None  # the working set's starting width after a growth (None: WORKING_WIDTH)

    @property
    def operator(self) -> CongestionOperator:
        """The floor's congestion operator (built on first use)."""
        if self._op is None:
            self._op = CongestionOperator.from_grid(self.grid)
        return self._op

    def bounds(self, rho, *, hi, dt) -> Bounds | None:
        """The bounds of the step's LCP if ``rho`` (``hi``: its maximum) breaks one, else ``None``.

        A step needs a projection when a cell is over-full, or when a door with a
        capacity is fed beyond what it may pass in ``dt``.
        """
        over = hi > self.rho_max * (1 + OVERFULL_TOL)
        capped_over = upper = None
        if self._doors and self.operator.has_capacity:  # a door fed beyond its capacity: projection too
            op = self.operator
            upper = op.upper(rho_max=self.rho_max, dt=dt, h=self.grid.h)  # per row: rho_max, or the door's budget
            capped_over = rho.ravel()[op.cells[op.capped]] > upper[op.capped] * (1 + OVERFULL_TOL)
            over = over or bool(capped_over.any())
        return Bounds(capped_over, upper) if over else None

    def project(self, rho, bounds: Bounds, *, dt=None) -> Projection:
        """The LCP of the step on a working set around the over-full cells and the last packed zone.

        ``bounds`` from :meth:`bounds`. The set grows (and the LCP is solved again
        from its solution) when a packed row ends on its boundary; at the whole
        floor it is the floor's LCP. ``rho`` is not changed: add
        :attr:`Projection.delta` to the rows ``Projection.z.rows``. BLAS runs on
        one thread meanwhile (also when the caller owns the loop). ``dt``: the step
        being projected (for the warm start; ``None``: the step of the last solution).
        """
        with _blas_controller().limit(limits=1, user_api="blas"):
            return self._project_pinned(rho, bounds.capped_over, bounds.upper, dt)

    def _project_pinned(self, rho, capped_over, upper, dt):
        op = self.operator
        seed = rho > self.rho_max * (1 + OVERFULL_TOL)
        if capped_over is not None and capped_over.any():
            seed.ravel()[op.cells[op.capped][capped_over]] = True
        if self.z is not None:
            seed.ravel()[op.cells[self.z.rows[self.z.values > 0]]] = True
        width = max(WORKING_WIDTH, 1, self._width or 0)
        guess = None
        fallback = False
        growths = 0
        while True:
            ws = op.working_set(seed, width=width)
            rs = rho.ravel()[op.cells[ws.rows]]
            problem = ws.problem(rs, rho_max=self.rho_max, upper=None if upper is None else upper[ws.rows])
            z0 = self._warm_start(ws.rows, dt) if guess is None else guess(ws.rows)
            try:
                lcp = self.lcp_solver(problem, z0=z0, inner=self.inner)
            except (ArithmeticError, RuntimeError, ValueError, np.linalg.LinAlgError):
                lcp = None  # a breakdown inside an inner solver (a singular factor, say): the fallback's job
            if lcp is None or not lcp.converged:
                fallback = True
                lcp = self.fallback_solver(problem, z0=None)
                if not lcp.converged:
                    return Projection(None, lcp, fallback, None, growths,
                                      f"the fallback LCP solver did not converge (residual {lcp.residual:.3g})", width)
            z = RowValues(ws.rows, lcp.z)
            if ws.n == op.n or not np.any(lcp.z[ws.boundary] > 0):
                return Projection(z, lcp, fallback, ws.apply(lcp.z), growths, None, width)
            width *= GROWTH  # the packed zone reaches the set's edge: grow the set, start from this solution
            growths += 1
            guess = z.at

    def _warm_start(self, rows, dt=None):
        """Initial guess of the LCP of a step ``dt`` on ``rows``: the last pressure, extrapolated in time.

        With ``c = h^2 / rho_max`` the pressure of a solution of step ``dt_k`` is
        ``p_k = c z_k / dt_k``. The last one (``p1``, step ``dt1``) and the one before (``p0``,
        ``dt0``) extrapolate linearly to ``p = p1 + (p1 - p0) dt / dt1``, i.e.
        ``z = r z1 + r^2 (z1 - s z0)`` with ``r = dt / dt1``, ``s = dt1 / dt0`` (equal steps:
        ``2 z1 - z0``). When one of the steps is less than half the next (a step shortened to
        land on an output time: the pressure of a very short step carries the LCP's tolerance
        divided by that step), the slope is not extrapolated: the pressure is held, ``z = r z1``.
        """
        if self.z is None:
            return None
        r = 1.0 if dt is None else dt / self._z_dt
        s = None if self._z_older is None else self._z_dt / self._z_older_dt
        if s is None or r > 2.0 or s > 2.0:
            return self.z.at(rows) if r == 1.0 else r * self.z.at(rows)
        if r == 1.0 and s == 1.0:
            return 2.0 * self.z.at(rows) - self._z_older.at(rows)
        z1 = self.z.at(rows)
        return r * z1 + (r * r) * (z1 - s * self._z_older.at(rows))

    def accept(self, projection: Projection, dt):
        """The step of size ``dt`` was taken with ``projection``: it is the next warm start."""
        warm = self.z is not None  # (then the step's set held the last packed zone, and still it grew)
        self._z_older, self._z_older_dt = self.z, self._z_dt
        self.z = projection.z
        self._z_dt = dt
        if projection.growths and warm:  # the packed zone spreads fast: start the next sets this wide
            self._width = projection.width
        elif self._width is not None:
            self._width = self._width - WIDTH_DECAY if self._width - WIDTH_DECAY > WORKING_WIDTH else None

    def reset(self):
        """A step without a projection: nothing is packed, the next projection starts cold."""
        if self.z is not None:
            self.z = self._z_older = self._z_dt = self._z_older_dt = None
        self._width = None

    def pressure(self):
        """Pressure of the last projection (m^2/s) on the grid (0 when nothing is packed)."""
        if self.z is None:
            return np.zeros(self.grid.shape)
        p = np.zeros(self.grid.shape)
        p.ravel()[self.operator.cells[self.z.rows]] = self.z.values * (self.grid.cell_area
                                                                         / (self._z_dt * self.rho_max))
        return p

    def state(self, *, copy=True) -> dict:
        """The last solutions and the multigrid hierarchy the next projection would move, copied.

        The hierarchy (:meth:`crowdfv.congestion.GeometricSA.from_stencil`) is part of it:
        a fresh one gives the same projection only to round-off. ``copy=False``: the live
        objects, not copies (to be written out before the next projection).
        """
        keep = _copy.deepcopy if copy else (lambda x: x)
        state = {k: keep(getattr(self, k)) for k in self._STATE}
        state["lcp_cache"] = keep(self._lcp_cache(build=False))
        return state

    def restore(self, state: dict):
        """Continue from a :meth:`state` of a projector of the same floor."""
        for k in self._STATE:
            setattr(self, k, _copy.deepcopy(state.get(k)))
        saved = state.get("lcp_cache") or {}
        if saved or self._lcp_cache(build=False):
            cache = self._lcp_cache(build=True)
            cache.clear()
            cache.update(_copy.deepcopy(saved))

    def _lcp_cache(self, *, build):
        """The floor stencil's cache of the congestion operator (``{}`` when none was needed yet)."""
        op = self.operator if build else self._op
        if op is None or (not build and "stencil" not in op.__dict__):
            return {}
        return op.stencil.cache
