"""RiMEA test 9: four exits, then two (``examples/standard/rimea09_4exits.toml``, ``rimea09_2exits.toml``)."""

from __future__ import annotations

import numpy as np

from ..models import run_automaton, run_continuum
from ._common import case_scene, fmt_seconds, row, with_capacity

__all__ = ["run"]


def run(quick, runs, say):
    """RiMEA 9: evacuation time with two of the four exits closed over the time with four, within 1.6-2.4.

    The evacuation time is the time at which less than half a person is
    left (``run.evacuated_tolerance``; the automaton: the last person out).
    Models: the seed model, the continuum model with a door capacity of
    1.33 persons/(m s) on every exit, the automaton (mean times over the runs).
    """
    cell = 0.5 if quick else 0.2
    crit, lo, hi = "T(2 exits) / T(4 exits) within 1.6-2.4", 1.6, 2.4
    s4, s2 = case_scene("rimea09_4exits.toml", cell), case_scene("rimea09_2exits.toml", cell)
    out = []
    for model, f in (("continuum", lambda s: s), ("continuum, capacity 1.33", lambda s: with_capacity(s, 1.33))):
        a, b = run_continuum(f(s4)), run_continuum(f(s2))
        t4, t2 = a.evacuation_times["100%"], b.evacuation_times["100%"]
        r = t2 / t4 if (t4 and t2) else float("nan")
        say(f"RiMEA 9 {model}: T4 {fmt_seconds(t4)}, T2 {fmt_seconds(t2)} ({a.seconds + b.seconds:.1f} s)")
        out.append(row("RiMEA 9", model, "rimea09_*.toml", cell, crit, r, "ratio", lo <= r <= hi,
                        f"T4 = {t4:.1f} s, T2 = {t2:.1f} s, {a.total:.0f} persons" if (t4 and t2)
                        else "not everybody out by t_end"))
    t4s, t2s = [], []
    for s in range(runs):
        t4s.append(run_automaton(s4, seed=s).evacuation_times["100%"])
        t2s.append(run_automaton(s2, seed=s).evacuation_times["100%"])
    ok = all(t is not None for t in t4s + t2s)
    r = float(np.mean(t2s) / np.mean(t4s)) if ok else float("nan")
    say(f"RiMEA 9 automaton: ratio {r:.3f}")
    out.append(row("RiMEA 9", "automaton", "rimea09_*.toml", s4.ca.cell, crit, r, "ratio", ok and lo <= r <= hi,
                    f"{runs} run(s): T4 = {np.mean(t4s):.1f} +- {np.std(t4s):.1f} s, "
                    f"T2 = {np.mean(t2s):.1f} +- {np.std(t2s):.1f} s (1 m doors on the 0.4 m lattice: 3 cells)"
                    if ok else "not everybody out by t_end"))
    return out
