"""``crowdfv bench longrun``: the invariants of the room over many steps, with its door and closed."""

from __future__ import annotations

import time

from ..scene import load_scene
from ..simulation import Simulation, single_threaded_blas
from .._paths import examples_dir

__all__ = ["bench_longrun"]

ROOM = examples_dir() / "room.toml"


def bench_longrun(*, steps=10_000, cell=0.2, out=print):
    """Invariants over ``steps`` steps of the room with its pillar: with its door, and closed.

    The closed variant removes the door and sends everyone to a point: the crowd packs and the
    pressure is solved at every step for the rest of the run. Prints, per variant, the largest
    relative mass drift and the largest excess of rho over rho_max seen at any step.
    """
    variants = {
        "room with door": [f"domain.cell={cell}"],
        "closed room": [f"domain.cell={cell}", "domain.exit=[]", "desired.targets=[{point=[8.5, 5.0]}]"],
    }
    rows = []
    with single_threaded_blas():
        for name, over in variants.items():
            scene = load_scene(ROOM, overrides=over + ["run.t_end=1e6"])
            sim = Simulation(scene)
            m0 = sim.initial_mass
            drift = excess = 0.0
            low = 0.0
            t0 = time.perf_counter()
            for _ in range(steps):
                sim.step()
                drift = max(drift, abs(sim.inside + sim.evacuated - m0) / m0)
                excess = max(excess, float(sim.rho.max()) / sim.rho_max - 1.0)
                low = min(low, float(sim.rho.min()))
            rows.append({"variant": name, "steps": steps, "t": sim.t, "mass_drift": drift, "rho_excess": excess,
                         "rho_min": low, "pressure_steps": sim.counters["pressure_steps"],
                         "seconds": time.perf_counter() - t0})
    out(f"{'variant':15s} {'steps':>6s} {'t (s)':>8s} {'pressure steps':>14s} {'max |mass drift|':>17s} "
        f"{'max rho/rho_max - 1':>20s} {'min rho':>9s} {'seconds':>8s}")
    for r in rows:
        out(f"{r['variant']:15s} {r['steps']:6d} {r['t']:8.1f} {r['pressure_steps']:14d} {r['mass_drift']:17.2e} "
            f"{r['rho_excess']:20.2e} {r['rho_min']:9.1e} {r['seconds']:8.1f}")
    return rows
