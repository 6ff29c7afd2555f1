"""The run loop (crowdfv.run): output times, trackers and their cadence, stop requests, logged step repairs."""

import logging

import numpy as np
import pytest

from crowdfv import transport as tr
from crowdfv.run import Controller, EveryStep, Interrupted, Result, output_times, run
from crowdfv.scene import RunParams, parse_scene
from crowdfv.simulation import Simulation


def _scene(exit=(2.75, 0, 3, 1), **run_kw):
    return parse_scene({
        "domain": {"bounds": [0, 0, 3, 1], "cell": 0.25, "exit": [{"rect": list(exit)}]},
        "crowd": {"group": [{"rect": [0, 0, 1.5, 1], "density": 0.9}]},
        "run": {"t_end": 1.0, "output_every": 0.5, **run_kw}})


def test_output_times():
    assert output_times(RunParams(t_end=1.0, output_every=0.5)) == [0.0, 0.5, 1.0]
    assert output_times(RunParams(t_end=1.1, output_every=0.5)) == [0.0, 0.5, 1.0, 1.1]
    assert output_times(RunParams(t_end=0.0, output_every=0.5)) == [0.0]
    times = output_times(RunParams(t_end=3.0, output_every=0.1))
    assert len(times) == 31 and times[-1] == pytest.approx(3.0) and np.all(np.diff(times) > 0)


class _Log:
    """A checkpoint and a stop request that write down when they are asked."""

    def __init__(self, every, stop_at=None):
        self.events, self.every, self.stop_at, self.steps = [], every, stop_at, 0

    def stop(self):
        self.steps += 1
        self.events.append("stop?")
        return self.stop_at is not None and self.steps >= self.stop_at

    def due(self):
        self.events.append("due?")
        return self.steps % self.every == 0

    def save(self, sim, rows, handlers, *, wall_seconds):
        self.events.append(("save", sim.steps, len(rows)))
        assert wall_seconds >= 0

    def done(self):
        self.events.append("done")


def test_trackers_run_after_every_step_in_order_and_checkpoints_keep_their_cadence():
    log = _Log(every=3)
    res = run(Simulation(_scene(t_end=3.0)), checkpoint=log, stop=log.stop)
    steps = res.summary["steps"]
    asks = [e for e in log.events if e in ("stop?", "due?")]
    assert asks == ["stop?", "due?"] * steps  # the stop request first, then the checkpoint, after each step
    saves = [e for e in log.events if isinstance(e, tuple)]
    assert [s[1] for s in saves] == list(range(3, steps + 1, 3))
    assert log.events[-1] == "done" and res.summary["stopped"] in ("t_end", "evacuated")


def test_a_stop_request_saves_writes_and_raises_interrupted():
    log = _Log(every=10 ** 9, stop_at=2)
    finished = []

    class Handler:
        def start(self, sim):
            pass

        def output(self, sim, row):
            pass

        def finish(self, sim, summary):
            finished.append(summary)

    with pytest.raises(Interrupted) as err:
        run(Simulation(_scene()), [Handler()], checkpoint=log, stop=log.stop)
    result = err.value.result
    assert isinstance(result, Result) and result.simulation.steps == 2
    assert result.summary["interrupted"] and result.summary["stopped"] == "interrupted"
    assert finished == [result.summary]
    assert ("save", 2, 1) in log.events and "done" not in log.events  # the checkpoint stays for a resume


def test_the_controller_calls_a_tracker_only_when_its_cadence_is_due():
    class Every:
        def __init__(self, n):
            self.n, self.k = n, 0

        def due(self):
            self.k += 1
            return self.k % self.n == 0

    class Count:
        def __init__(self, cadence):
            self.cadence, self.calls, self.closed, self.completed = cadence, [], False, False

        def due(self):
            return self.cadence.due()

        def handle(self, sim, controller):
            self.calls.append(sim.steps)

        def close(self):
            self.closed = True

        def done(self):
            self.completed = True

    every, second = Count(EveryStep()), Count(Every(2))
    res = Controller(Simulation(_scene(t_end=3.0)), trackers=[every, second]).run()
    n = res.summary["steps"]
    assert n > 4
    assert every.calls == list(range(1, n + 1)) and second.calls == list(range(2, n + 1, 2))
    assert every.closed and every.completed and second.closed and second.completed


def test_simulation_run_is_the_loop():
    scene = _scene()
    a, b = Simulation(scene).run(), run(Simulation(scene))
    for col in a.timeseries:
        np.testing.assert_array_equal(a.timeseries[col], b.timeseries[col])


def test_lcp_fallbacks_and_dt_halvings_are_logged(caplog):
    scene = _scene(exit=(2.75, 0, 3, 0.25), t_end=0.5)  # a narrow exit: the crowd packs in front of it

    def never_converges(problem, *, z0=None, inner=None):
        return None  # the fallback's job

    with caplog.at_level(logging.WARNING, logger="crowdfv.simulation"):
        res = Simulation(scene, lcp_solver=never_converges).run()
    fallbacks = [r for r in caplog.records if "fallback" in r.getMessage()]
    assert res.summary["counters"]["fallbacks"] > 0
    assert len(fallbacks) == res.summary["counters"]["fallbacks"]
    assert all(r.name == "crowdfv.simulation" and r.levelno == logging.WARNING for r in fallbacks)

    calls = []

    def overshoots_once(rho, ux, uy, dt, h, *, open_x, open_y):
        out = tr.upwind(rho, ux, uy, dt, h, open_x=open_x, open_y=open_y)
        calls.append(dt)
        if len(calls) == 1:
            out[0, 0] = -1.0  # the bounds fail: the step halves dt
        return out

    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="crowdfv.simulation"):
        res = Simulation(scene, transport=overshoots_once).run()
    halved = [r for r in caplog.records if "dt halved" in r.getMessage()]
    assert res.summary["counters"]["dt_halvings"] == 1 and len(halved) == 1
    assert calls[1] == 0.5 * calls[0]
