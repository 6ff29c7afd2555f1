"""RiMEA test 1: walking time over 40 m (``examples/standard/rimea01.toml``)."""

from __future__ import annotations

import numpy as np

from ..models import run_automaton, run_continuum
from ._common import case_scene, row

__all__ = ["run"]


def run(quick, runs, say):
    """RiMEA 1: walking time over 40 m at 1.33 m/s within 26-34 s.

    Continuum: ``40 m / v``, ``v`` the least-squares speed of the small
    group's centroid while nobody has left yet. Automaton: one person in the
    first cell; the time at which it steps into the exit cell, 40 m ahead
    (mean over ``runs`` seeds).
    """
    cell = 0.2 if quick else 0.1
    sc = case_scene("rimea01.toml", cell)
    crit, lo, hi = "walking time over 40 m within 26-34 s", 26.0, 34.0

    def centroid(sim):
        m = sim.rho.sum()
        return {"x": float((sim.rho * sim.grid.xc).sum() / m) if m > 0 else float("nan")}

    cv = run_continuum(sc, probe=centroid)
    free = cv.evacuated <= 1e-9 * cv.total
    v = float(np.polyfit(cv.t[free], cv.probes["x"][free], 1)[0])
    t_fv = 40.0 / v
    say(f"RiMEA 1 continuum: {t_fv:.2f} s ({cv.seconds:.1f} s)")
    out = [row("RiMEA 1", "continuum", "rimea01.toml", cell, crit, t_fv, "s", lo <= t_fv <= hi,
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
    out.append(row("RiMEA 1", "automaton", "rimea01.toml", sc.ca.cell, crit, t_ca, "s", ok and lo <= t_ca <= hi,
                    f"one person from x = {g.h / 2:g} m into the exit cell at x = 40.2 m, {runs} run(s), "
                    f"range {min(times):.2f}-{max(times):.2f} s" if ok else "the person did not arrive"))
    return out
