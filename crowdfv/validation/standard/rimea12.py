"""RiMEA test 12: a jam in front of a corridor, none behind it (``examples/standard/rimea12.toml``)."""

from __future__ import annotations

import math

import numpy as np

from ..flows import FLOW_WINDOW, crossing_time
from ..models import run_automaton, run_continuum
from ._common import ca_cells, case_scene, packed_cells, row

__all__ = ["run"]


# RiMEA 12 geometry (examples/standard/rimea12.toml)
_R12_CORRIDOR_X = (10.0, 15.0)


def _rimea12_flows(cv):
    """Flows into and out of the corridor (persons/s), both over the same window.

    ``entered`` / ``left``: persons that have entered / left the corridor.
    The window runs from the time 10 % of the crowd has left the corridor
    (it is filled: the first persons are through) to the time 60 % has
    entered it; a jam behind the corridor would back up into it and show as
    ``out < in`` there. Returns ``(flow_in, flow_out, t_a, t_b)``.
    """
    entered = cv.total - cv.probes["room1"]
    left = entered - cv.probes["corridor"]
    t_a = crossing_time(cv.t, left, FLOW_WINDOW[0] * cv.total)
    t_b = crossing_time(cv.t, entered, FLOW_WINDOW[1] * cv.total)
    if not (math.isfinite(t_a) and math.isfinite(t_b)) or t_b <= t_a:
        return float("nan"), float("nan"), t_a, t_b
    span = t_b - t_a
    f_in = (np.interp(t_b, cv.t, entered) - np.interp(t_a, cv.t, entered)) / span
    f_out = (np.interp(t_b, cv.t, left) - np.interp(t_a, cv.t, left)) / span
    return float(f_in), float(f_out), t_a, t_b


def run(quick, runs, say):
    """RiMEA 12: a jam in front of the corridor, none behind it; flow out of it >= flow into it - 0.05 persons/s.

    Flows: the persons that entered (left) the corridor, counted every step,
    over a common window (:func:`_rimea12_flows`).
    Jams: packed cells (continuum: ``rho >= rho_max (1 - 1e-6)``; automaton:
    occupied cells whose floor neighbours are all occupied) in each room.
    """
    cell = 0.25 if quick else 0.1
    sc = case_scene("rimea12.toml", cell)
    c0, c1 = _R12_CORRIDOR_X
    crit_jam = "a jam (packed cells) before the corridor, none after it"
    crit_flow = "flow out of the corridor >= flow into it - 0.05 persons/s"

    def regions(sim):
        g = sim.grid
        a = g.cell_area
        packed = sim.rho >= sim.rho_max * (1 - 1e-6)
        r1, rc, r2 = g.floor & (g.xc < c0), g.floor & (g.xc >= c0) & (g.xc < c1), g.floor & (g.xc >= c1)
        return {"room1": float(sim.rho[r1].sum() * a), "corridor": float(sim.rho[rc].sum() * a),
                "packed1": float(np.count_nonzero(packed & r1) * a),
                "packed2": float(np.count_nonzero(packed & r2) * a)}

    cv = run_continuum(sc, probe=regions)
    f_in, f_out, t_a, t_b = _rimea12_flows(cv)
    p1, p2 = float(cv.probes["packed1"].max()), float(cv.probes["packed2"].max())
    say(f"RiMEA 12 continuum: in {f_in:.3f}, out {f_out:.3f} persons/s ({cv.seconds:.1f} s)")
    out = [row("RiMEA 12", "continuum", "rimea12.toml", cell, crit_jam, p2, "m^2 packed after", p1 > 0 and p2 == 0,
                f"largest packed area before the corridor {p1:.2f} m^2, after it {p2:.2f} m^2"),
           row("RiMEA 12", "continuum", "rimea12.toml", cell, crit_flow, f_out - f_in, "persons/s (out - in)",
                f_out >= f_in - 0.05, f"flow in {f_in:.3f}, out {f_out:.3f} persons/s over {t_a:.1f}-{t_b:.1f} s")]

    def ca_regions(sim):
        g = sim.grid
        j, i = ca_cells(sim)
        x = g.xc[j, i]
        occ = np.zeros(g.shape, dtype=bool)
        occ[j, i] = True
        packed = packed_cells(occ, g.floor)
        return {"room1": float(np.count_nonzero(x < c0)), "corridor": float(np.count_nonzero((x >= c0) & (x < c1))),
                "packed1": float(np.count_nonzero(packed & (g.xc < c0)) * g.cell_area),
                "packed2": float(np.count_nonzero(packed & (g.xc >= c1)) * g.cell_area)}

    res = []
    for s in range(runs):
        ca = run_automaton(sc, seed=s, probe=ca_regions)
        f_in, f_out, _, _ = _rimea12_flows(ca)
        res.append((f_in, f_out, float(ca.probes["packed1"].max()), float(ca.probes["packed2"].max())))
    f_in, f_out = (float(np.mean([r[k] for r in res])) for k in range(2))
    p1, p2 = min(r[2] for r in res), max(r[3] for r in res)
    say(f"RiMEA 12 automaton: in {f_in:.3f}, out {f_out:.3f} persons/s")
    from baselines.ca import ca_lattice

    g_ca = ca_lattice(sc)[0]
    width = np.count_nonzero(g_ca.floor[:, int((12.5 - g_ca.x0) / g_ca.h)]) * g_ca.h
    out += [row("RiMEA 12", "automaton", "rimea12.toml", sc.ca.cell, crit_jam, p2, "m^2 packed after",
                 p1 > 0 and p2 == 0, f"{runs} run(s): largest packed area before the corridor at least {p1:.2f} m^2 in "
                 f"every run, after it at most {p2:.2f} m^2 (packed: occupied, all floor neighbours occupied)"),
            row("RiMEA 12", "automaton", "rimea12.toml", sc.ca.cell, crit_flow, f_out - f_in, "persons/s (out - in)",
                 all(r[1] >= r[0] - 0.05 for r in res), f"{runs} run(s): mean flow in {f_in:.3f}, out {f_out:.3f} "
                 f"persons/s (the corridor is {width:.1f} m wide on the lattice)")]
    return out
