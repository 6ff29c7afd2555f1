"""NIST TN 1822 test 5.2: the specific outflow of a door with a capacity (``examples/standard/nist_5_2.toml``)."""

from __future__ import annotations

import numpy as np

from ..flows import door_width, peak_flow
from ..models import run_automaton, run_continuum
from ._common import case_scene, row, with_capacity

__all__ = ["run"]


def run(quick, runs, say):
    """NIST TN 1822 test 5.2: specific outflow <= 1.33 persons/(m s) when the door capacity is 1.33.

    The figure is the peak flow over 1 s windows (:func:`peak_flow`) per
    metre of the nominal 1 m door; the steady flow (10-60 %) is in the
    detail. The seed model (no capacity) and the automaton are reported
    against the same bound.
    """
    from ...grid import build_grid

    cell = 0.25 if quick else 0.1
    crit, bound = "specific outflow <= 1.33 persons/(m s)", 1.33
    sc = case_scene("nist_5_2.toml", cell)
    seed_scene = with_capacity(sc, None)
    out = []
    width = 1.0
    for model, scene in (("continuum, capacity 1.33", sc), ("continuum", seed_scene)):
        cv = run_continuum(scene)
        w_grid = door_width(build_grid(scene))
        peak = peak_flow(cv.t, cv.evacuated) / width
        steady = cv.flow() / width
        say(f"NIST 5.2 {model}: peak {peak:.3f}, steady {steady:.3f} persons/(m s) ({cv.seconds:.1f} s)")
        t100 = cv.evacuation_times["100%"]
        out.append(row("NIST 5.2", model, "nist_5_2.toml", cell, crit, peak, "persons/(m s)",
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
    out.append(row("NIST 5.2", "automaton", "nist_5_2.toml", sc.ca.cell, crit, peak, "persons/(m s)",
                    peak <= bound * (1 + 1e-6),
                    f"{runs} run(s), mean peak over 1 s windows; steady (10-60 %) {np.mean(steadies):.3f}; "
                    f"no capacity in the automaton; the 1 m door is {w_ca:g} m on its lattice"))
    return out
