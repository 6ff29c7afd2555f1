"""RiMEA test 6: round the corner, never into a wall (``examples/standard/rimea06.toml``)."""

from __future__ import annotations

import numpy as np

from ..models import run_automaton, run_continuum
from ._common import ca_cells, case_scene, row

__all__ = ["run"]


def run(quick, runs, say):
    """RiMEA 6: the crowd goes round the corner (all out at the end of the second arm) and never into a wall."""
    cell = 0.2 if quick else 0.1
    sc = case_scene("rimea06.toml", cell)
    crit = "no density in wall cells; all evacuated at the end of the 2nd arm"

    def leak(sim):
        g = sim.grid
        return {"wall_mass": float(np.abs(sim.rho[g.solid]).sum() * g.cell_area),
                "arm2": float(sim.rho[g.floor & (g.yc > 2.0)].sum() * g.cell_area)}

    cv = run_continuum(sc, probe=leak)
    frac = cv.evacuated[-1] / cv.total  # the run stops once all are out (run.evacuated_tolerance)
    wall = float(cv.probes["wall_mass"].max())
    tol = sc.run.evacuated_tolerance
    ok = wall == 0.0 and frac >= 1.0 - tol and cv.probes["arm2"].max() > 0.5 * cv.total
    say(f"RiMEA 6 continuum: evacuated {frac:.4f} ({cv.seconds:.1f} s)")
    t_out = cv.evacuation_times["100%"]
    out = [row("RiMEA 6", "continuum", "rimea06.toml", cell, crit, frac, "evacuated fraction", ok,
                f"{cv.total:.1f} persons, all out at {t_out:.1f} s; persons ever in wall cells: {wall:g}; "
                f"most persons in the 2nd arm at once: {cv.probes['arm2'].max():.1f}"
                if t_out is not None else f"persons ever in wall cells: {wall:g}; not all out by t_end")]

    def on_floor(sim):
        j, i = ca_cells(sim)
        arm2 = np.count_nonzero(sim.grid.yc[j, i] > 2.0) if j.size else 0
        return {"off_floor": int(np.count_nonzero(~sim.grid.floor[j, i])), "arm2": arm2}

    fracs, off, t100 = [], 0, []
    for s in range(runs):
        ca = run_automaton(sc, seed=s, probe=on_floor)
        fracs.append(ca.evacuated[-1] / ca.total)
        off += int(ca.probes["off_floor"].sum())
        t100.append(ca.evacuation_times["100%"])
    ok = off == 0 and min(fracs) >= 1.0
    say(f"RiMEA 6 automaton: evacuated {np.mean(fracs):.4f}")
    out.append(row("RiMEA 6", "automaton", "rimea06.toml", sc.ca.cell, crit, float(np.mean(fracs)),
                    "evacuated fraction", ok,
                    f"{runs} run(s); persons ever off the floor: {off}; all out at "
                    + ", ".join("-" if t is None else f"{t:.1f} s" for t in t100)))
    return out
