"""Running the two models on a scene, sampled at every step: :func:`run_continuum`, :func:`run_automaton`."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .flows import FLOW_WINDOW, steady_flow

__all__ = ["Curve", "run_automaton", "run_continuum"]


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
    from ..simulation import Simulation, single_threaded_blas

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
