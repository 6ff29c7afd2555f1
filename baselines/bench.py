"""Benchmarks of the cellular automaton: speed, and Kirchner & Schadschneider's Fig. 5a.

Run from the repository root::

    python -m baselines.bench ca        # person-updates per second
    python -m baselines.bench fig5a     # evacuation time versus k_s
    python -m baselines.bench all --quick

Speed is given two ways: *person-updates* are the persons inside summed
over the steps (the real work), and ``n0 x steps`` is the initial count
times the number of steps, the way cromosim's figure (140 persons, 188
steps in 3.2 s: about 8,000 per second) is obtained. Times cover the steps
only; building the lattice and the distance field is reported apart.

Examples
--------
>>> scene = room_scene(persons_density=0.0)
>>> scene.domain.bounds, len(scene.domain.exit)
((0.0, 0.0, 10.0, 10.0), 1)
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from crowdfv.grid import build_grid
from crowdfv.scene import parse_scene

from .ca import CASimulation

__all__ = ["room_scene", "hall_scene", "ks_room_scene", "bench_ca", "bench_fig5a", "CROMOSIM_UPDATES_PER_SECOND",
           "main"]

#: cromosim's CA on a comparable room: 140 persons x 188 steps in 3.2 s.
CROMOSIM_UPDATES_PER_SECOND = 140 * 188 / 3.2


def room_scene(*, persons_density=1.4, door=1.2, neighbourhood="von_neumann", **ca):
    """10 m x 10 m room, a door of width ``door`` (m) in the middle of the right wall.

    >>> room_scene(door=0.4).domain.exit[0].shape.to_toml()
    {'rect': [9.6, 4.8, 10.0, 5.2]}
    """
    groups = [{"rect": [0.0, 0.0, 9.6, 10.0], "density": persons_density}] if persons_density > 0 else []
    return parse_scene({
        "domain": {"bounds": [0.0, 0.0, 10.0, 10.0], "cell": 0.4,
                   "wall": [{"rect": [9.6, 0.0, 10.0, 10.0]}],
                   "exit": [{"rect": [9.6, 5.0 - door / 2, 10.0, 5.0 + door / 2]}]},
        "crowd": {"max_density": 6.25, "speed": 1.3, "group": groups},
        "run": {"t_end": 600.0, "output_every": 1.0},
        "ca": {"neighbourhood": neighbourhood, **ca},
    })


def hall_scene(*, neighbourhood="von_neumann", **ca):
    """60 m x 40 m hall (150 x 100 cells) walled on all sides, four 2.4 m doors (two per long wall)."""
    doors = []
    for y0, y1 in ((0.0, 0.4), (39.6, 40.0)):
        for xc in (15.0, 45.0):
            doors.append({"rect": [xc - 1.2, y0, xc + 1.2, y1]})
    return parse_scene({
        "domain": {"bounds": [0.0, 0.0, 60.0, 40.0], "cell": 0.4,
                   "wall": [{"rect": [0.0, 0.0, 60.0, 0.4]}, {"rect": [0.0, 39.6, 60.0, 40.0]},
                            {"rect": [0.0, 0.0, 0.4, 40.0]}, {"rect": [59.6, 0.0, 60.0, 40.0]}],
                   "exit": doors},
        "crowd": {"max_density": 6.25, "speed": 1.3},
        "run": {"t_end": 3600.0, "output_every": 10.0},
        "ca": {"neighbourhood": neighbourhood, **ca},
    })


def ks_room_scene(k_s, *, k_d=0.0, density=0.3, **ca):
    """Kirchner & Schadschneider (2002): 63 x 63 cells, one door of one cell in the middle of a wall.

    ``density`` is the initial occupation per cell (0.3 in their Fig. 5a).
    """
    h = 0.4
    L = 63 * h
    mid = 31 * h
    return parse_scene({
        "domain": {"bounds": [0.0, 0.0, L + h, L], "cell": h,
                   "wall": [{"rect": [L, 0.0, L + h, L]}],
                   "exit": [{"rect": [L, mid, L + h, mid + h]}]},
        "crowd": {"max_density": 1 / h**2, "speed": 1.0,
                  "group": [{"rect": [0.0, 0.0, L, L], "density": density / h**2}]},
        "run": {"t_end": 1e5, "output_every": 100.0},
        "ca": {"k_s": float(k_s), "k_d": float(k_d), **ca},
    })


def _exactly(sim_scene, n, seed):
    """An initial occupation with exactly ``n`` persons on random floor cells."""
    grid = build_grid(sim_scene, cell=sim_scene.ca.cell)
    floor = np.flatnonzero(grid.floor.ravel())
    rng = np.random.default_rng(seed)
    occ = np.zeros(grid.nx * grid.ny, dtype=bool)
    occ[rng.choice(floor, size=n, replace=False)] = True
    return occ.reshape(grid.shape)


def _time_evacuation(scene, n, seed, max_steps):
    t0 = time.perf_counter()
    initial = _exactly(scene, n, seed)
    sim = CASimulation(scene, seed=seed, initial=initial)
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    while sim.inside and sim.steps < max_steps:
        sim.step()
    wall = time.perf_counter() - t0
    return sim, wall, setup


def bench_ca(*, repeats=3, quick=False, print_table=True):
    """Person-updates per second on the 140-person room and the 10,000-person hall.

    Each case runs until everybody has left (the hall: at most 400 steps
    with ``quick``), ``repeats`` times with seeds 0, 1, ... (the small room
    ``5 x repeats`` times); the fastest repeat is reported.

    Returns
    -------
    list of dict
        One row per case: persons, cells, steps, seconds, setup_seconds,
        updates_per_s, n0_steps_per_s, and their ratios to cromosim's
        figure (``x_cromosim``, ``x_cromosim_n0_steps``).
    """
    cases = [
        ("room 10x10 m, 140 p, von Neumann", room_scene(persons_density=0.0), 140, 10_000),
        ("room 10x10 m, 140 p, Moore", room_scene(persons_density=0.0, neighbourhood="moore"), 140, 10_000),
        ("hall 60x40 m, 10000 p, von Neumann", hall_scene(), 10_000, 400 if quick else 100_000),
        ("hall 60x40 m, 10000 p, Moore", hall_scene(neighbourhood="moore"), 10_000, 400 if quick else 100_000),
    ]
    rows = []
    for name, scene, n, max_steps in cases:
        best = None
        reps = 1 if quick and n > 1000 else (5 * repeats if n < 1000 else repeats)   # small cases are noisy
        for rep in range(reps):
            sim, wall, setup = _time_evacuation(scene, n, rep, max_steps)
            row = {"case": name, "persons": n, "cells": sim.grid.nx * sim.grid.ny, "steps": sim.steps,
                   "seconds": wall, "setup_seconds": setup,
                   "updates_per_s": sim.person_updates / wall, "n0_steps_per_s": n * sim.steps / wall}
            if best is None or row["updates_per_s"] > best["updates_per_s"]:
                best = row
        best["x_cromosim"] = best["updates_per_s"] / CROMOSIM_UPDATES_PER_SECOND
        best["x_cromosim_n0_steps"] = best["n0_steps_per_s"] / CROMOSIM_UPDATES_PER_SECOND
        rows.append(best)
    if print_table:
        print(f"cromosim reference: {CROMOSIM_UPDATES_PER_SECOND:,.0f} person-updates/s "
              "(140 persons x 188 steps / 3.2 s)")
        print(f"{'case':36s} {'cells':>7s} {'steps':>6s} {'step s':>7s} {'setup s':>7s} "
              f"{'updates/s':>11s} {'n0*steps/s':>11s} {'x cromosim':>10s} {'(n0*steps)':>10s}")
        for r in rows:
            print(f"{r['case']:36s} {r['cells']:7d} {r['steps']:6d} {r['seconds']:7.3f} {r['setup_seconds']:7.3f} "
                  f"{r['updates_per_s']:11,.0f} {r['n0_steps_per_s']:11,.0f} {r['x_cromosim']:10.0f} "
                  f"{r['x_cromosim_n0_steps']:10.0f}")
        print("x cromosim: updates/s over cromosim's 8,225/s; (n0*steps): the same count as cromosim's figure")
    return rows


def bench_fig5a(*, k_s_values=(0.2, 0.5, 1.0, 2.0, 4.0, 10.0, 20.0), k_d_values=(0.0, 1.0), seeds=3,
                print_table=True):
    """Evacuation time (steps) versus ``k_s``: Kirchner & Schadschneider (2002), Fig. 5a.

    The 63 x 63 room of :func:`ks_room_scene`, initial occupation 0.3,
    ``alpha = delta = 0.3``, von Neumann neighbourhood, no friction.
    Returns ``{(k_d, k_s): (mean, std, initial persons mean)}``.
    """
    out = {}
    for k_d in k_d_values:
        for k_s in k_s_values:
            scene = ks_room_scene(k_s, k_d=k_d)
            T, N = [], []
            for seed in range(seeds):
                sim = CASimulation(scene, seed=seed)
                while sim.inside:
                    sim.step()
                T.append(sim.steps)
                N.append(sim.n0)
            out[(k_d, k_s)] = (float(np.mean(T)), float(np.std(T, ddof=1)) if seeds > 1 else 0.0, float(np.mean(N)))
    if print_table:
        print(f"Kirchner & Schadschneider (2002) Fig. 5a: 63 x 63 cells, one-cell door, occupation 0.3, "
              f"{seeds} seeds; evacuation time in steps (mean +- std)")
        print(f"{'k_s':>6s} " + " ".join(f"{'k_d = ' + format(k, 'g'):>17s}" for k in k_d_values))
        for k_s in k_s_values:
            cells = " ".join(f"{out[(k_d, k_s)][0]:9.0f} +- {out[(k_d, k_s)][1]:4.0f}" for k_d in k_d_values)
            print(f"{k_s:6g} {cells}")
        n = np.mean([v[2] for v in out.values()])
        print(f"(mean initial persons {n:.0f}; a one-cell door passes at most one person every 2 steps "
              f"in the von Neumann neighbourhood: {2 * n:.0f} steps)")
    return out


def main(argv=None):
    """Command line: ``python -m baselines.bench {ca,fig5a,all} [--quick]``."""
    p = argparse.ArgumentParser(prog="python -m baselines.bench", description=__doc__.split("\n")[0])
    p.add_argument("what", choices=("ca", "fig5a", "all"), nargs="?", default="all")
    p.add_argument("--quick", action="store_true", help="fewer repeats and seeds")
    a = p.parse_args(argv)
    if a.what in ("ca", "all"):
        bench_ca(repeats=1 if a.quick else 3, quick=a.quick)
    if a.what in ("fig5a", "all"):
        if a.what == "all":
            print()
        bench_fig5a(seeds=1 if a.quick else 3)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
