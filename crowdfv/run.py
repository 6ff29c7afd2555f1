"""The run loop of the continuum model: output times, handlers, trackers with a cadence, :class:`Result`.

:func:`run` drives a :class:`~crowdfv.simulation.Simulation` from its
current time to ``run.t_end`` (or until everyone is out), through the
scene's output times (:func:`output_times`), and calls

- every *handler* (``start(sim)``, ``output(sim, row)`` at each output
  time, ``finish(sim, summary)``; optionally ``state()`` /
  ``restore(sim, state)`` for checkpoints; see :mod:`crowdfv.output`);
- every *tracker* after every step whose cadence is due: the progress bar
  (:class:`ProgressBar`), stop requests (:class:`StopRequest`) and
  checkpoints (:class:`CheckpointSaver`), in that order.

A tracker has ``due()`` (its cadence: :class:`EveryStep`, or a
:class:`~crowdfv.checkpoint.Checkpointer`'s wall clock), ``handle(sim,
controller)``, ``close()`` after the loop and ``done()`` once the run has
completed.

Examples
--------
>>> from crowdfv.scene import RunParams
>>> output_times(RunParams(t_end=1.25, output_every=0.5))
[0.0, 0.5, 1.0, 1.25]
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ._blas import single_threaded_blas
from .output import TIMESERIES_COLUMNS

__all__ = ["run", "Controller", "Result", "Interrupted", "output_times", "EveryStep", "ProgressBar",
           "StopRequest", "CheckpointSaver"]


def output_times(run):
    """The output times of a ``[run]`` table: every ``output_every`` from 0, and ``t_end``."""
    n = int(math.floor(run.t_end / run.output_every + 1e-9))
    times = [k * run.output_every for k in range(n + 1)]
    if run.t_end - times[-1] > 1e-9 * max(1.0, run.t_end):
        times.append(run.t_end)
    return times


@dataclass
class Result:
    """What :func:`run` returns: the time series, the summary and the final state."""

    timeseries: dict
    summary: dict
    simulation: Simulation = field(repr=False)  # noqa: F821 - crowdfv.simulation.Simulation


class _Stop(Exception):
    pass


class Interrupted(KeyboardInterrupt):
    """The run was stopped between two steps (``stop()`` said so); ``.result`` holds what it had."""

    def __init__(self, result):
        super().__init__(f"interrupted at t = {result.simulation.t:.6g} s")
        self.result = result


# ----------------------------------------------------------------------
# cadences and trackers
# ----------------------------------------------------------------------
class EveryStep:
    """A cadence: due after every step."""

    def due(self):
        return True


class _Tracker:
    cadence = EveryStep()

    def due(self):
        return self.cadence.due()

    def handle(self, sim, controller):
        raise NotImplementedError

    def close(self):
        pass

    def done(self):
        pass


class ProgressBar(_Tracker):
    """A tqdm bar over the simulated seconds, updated after every step."""

    def __init__(self, total, initial=0.0):
        from tqdm import tqdm  # deferred: only runs with a progress bar need tqdm

        self.bar = tqdm(total=total, initial=min(initial, total), unit="s", delay=2.0, disable=None, leave=False,
                        bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s simulated [{elapsed}<{remaining}]")

    def handle(self, sim, controller):
        self.bar.update(min(sim.t, self.bar.total) - self.bar.n)

    def close(self):
        self.bar.close()


class StopRequest(_Tracker):
    """Polls ``stop()`` after every step; when it is true: a checkpoint (if the run keeps them), then the run ends."""

    def __init__(self, stop):
        self.stop = stop

    def handle(self, sim, controller):
        if self.stop():
            if controller.checkpoint is not None:
                controller.save()
            raise _Stop


class CheckpointSaver(_Tracker):
    """Saves the run when ``checkpoint.due()`` (its cadence); ``checkpoint.done()`` once the run completed."""

    def __init__(self, checkpoint):
        self.cadence = checkpoint

    def handle(self, sim, controller):
        controller.save()

    def done(self):
        self.cadence.done()


# ----------------------------------------------------------------------
# the loop
# ----------------------------------------------------------------------
class Controller:
    """Runs a simulation through its output times, calling handlers and trackers.

    Parameters
    ----------
    sim : Simulation
    handlers : sequence
        Output handlers, called at every output time.
    trackers : sequence
        Called after every step whose cadence is due, in this order.
    checkpoint : Checkpointer, optional
        What :meth:`save` saves to (``checkpoint.save(sim, rows, handlers, wall_seconds=...)``).
    resume : dict, optional
        A checkpoint (:meth:`~crowdfv.checkpoint.Checkpointer.load`) to continue from.
    """

    def __init__(self, sim, handlers=(), trackers=(), *, checkpoint=None, resume=None):
        self.sim = sim
        self.handlers = handlers
        self.trackers = list(trackers)
        self.checkpoint = checkpoint
        self.resume = resume
        self.rows = []
        self._t_wall = time.perf_counter()
        self._wall_before = 0.0
        if resume is not None:
            sim.restore(resume["sim"])
            self.rows = [dict(r) for r in resume["rows"]]
            self._wall_before = resume.get("wall_seconds", 0.0)

    def elapsed(self):
        """Seconds of wall time of the run, those before a resume included."""
        return self._wall_before + time.perf_counter() - self._t_wall

    def save(self):
        """Save a checkpoint of the run now."""
        self.checkpoint.save(self.sim, self.rows, self.handlers, wall_seconds=self.elapsed())

    def on_step(self, sim):
        for tracker in self.trackers:
            if tracker.due():
                tracker.handle(sim, self)

    def _start_handlers(self):
        sim, resume = self.sim, self.resume
        for i, h in enumerate(self.handlers):
            saved = resume["handlers"][i] if resume is not None and i < len(resume["handlers"]) else None
            if saved is not None and hasattr(h, "restore"):
                h.restore(sim, saved)
            else:
                h.start(sim)

    def _todo(self):
        sim, rows = self.sim, self.rows
        if rows:  # resuming: the outputs after the last one written (the state may sit on one)
            return [t for t in sim.output_times() if t > rows[-1]["t"] + 1e-12]
        return [sim.t] + [t for t in sim.output_times() if t > sim.t + 1e-12]

    def run(self) -> Result:
        """Run to ``run.t_end`` (or until everyone is out); raises :class:`Interrupted` on a stop request."""
        sim, rows, handlers = self.sim, self.rows, self.handlers
        interrupted = False
        with single_threaded_blas():
            self._start_handlers()
            todo = self._todo()
            # nothing left to do once everyone is out: the scene has no later events
            done = (lambda s: s.evacuated_all) if sim.scene.run.stop_when_evacuated else None
            try:
                for t_out in todo:
                    if done is not None and rows and done(sim):
                        break
                    sim.advance_to(t_out, on_step=self.on_step, until=done)
                    row = sim.row(rows[-1] if rows else None)
                    rows.append(row)
                    for h in handlers:
                        h.output(sim, row)
            except _Stop:
                interrupted = True
        for tracker in self.trackers:
            tracker.close()
        summary = sim.summary(self.elapsed())
        summary["interrupted"] = interrupted
        summary["stopped"] = ("interrupted" if interrupted else
                              "evacuated" if done is not None and sim.evacuated_all and sim.t < sim.scene.run.t_end
                              else "t_end")
        for h in handlers:
            h.finish(sim, summary)
        ts = {k: np.array([r[k] for r in rows]) for k in TIMESERIES_COLUMNS}
        result = Result(timeseries=ts, summary=summary, simulation=sim)
        if interrupted:
            raise Interrupted(result)
        for tracker in self.trackers:
            tracker.done()
        return result


def run(sim, handlers=(), *, progress=False, checkpoint=None, resume=None, stop=None) -> Result:
    """Run ``sim`` to ``run.t_end``, calling every handler at each output time.

    With ``run.stop_when_evacuated`` (the default) the run ends as soon as everyone is out
    (within ``run.evacuated_tolerance``), with a last output row at that time;
    ``summary["stopped"]`` says why it ended (``"evacuated"``, ``"t_end"`` or ``"interrupted"``).

    A handler has ``start(sim)``, ``output(sim, row)`` and ``finish(sim, summary)``,
    and optionally ``state()`` / ``restore(sim, state)`` for checkpoints.

    Parameters
    ----------
    sim : Simulation
    handlers : sequence
    progress : bool
        Show a progress bar (tqdm) over the simulated seconds.
    checkpoint : Checkpointer, optional
        Asked after every step whether a checkpoint is due (``checkpoint.due()``)
        and then told to ``save`` the run; ``checkpoint.done()`` when the run completed.
    resume : dict, optional
        A checkpoint (:meth:`Checkpointer.load`) to continue from.
    stop : callable, optional
        Polled between steps; when it returns true the run saves a checkpoint,
        writes the outputs it has and raises :class:`Interrupted`.

    Examples
    --------
    >>> from crowdfv.scene import parse_scene
    >>> from crowdfv.simulation import Simulation
    >>> scene = parse_scene({
    ...     "domain": {"bounds": [0, 0, 3, 1], "cell": 0.25, "exit": [{"rect": [2.75, 0, 3, 1]}]},
    ...     "crowd": {"group": [{"rect": [0, 0, 1.5, 1], "density": 0.9}]},
    ...     "run": {"t_end": 1.0, "output_every": 0.5}})
    >>> run(Simulation(scene)).timeseries["t"].tolist()
    [0.0, 0.5, 1.0]
    """
    controller = Controller(sim, handlers, checkpoint=checkpoint, resume=resume)
    trackers = []
    if progress:
        trackers.append(ProgressBar(total=sim.scene.run.t_end, initial=sim.t))
    if stop is not None:
        trackers.append(StopRequest(stop))
    if checkpoint is not None:
        trackers.append(CheckpointSaver(checkpoint))
    controller.trackers = trackers
    return controller.run()
