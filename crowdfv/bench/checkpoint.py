"""What a checkpoint costs on the congested hall: its size, write and read times, and the hierarchy's share.

``python -m crowdfv.bench.checkpoint [N ...]`` prints one row per size ``N x N``
(default 1000: 10^6 cells): the state of ``crowdfv bench perf`` (the hall
congested on a 250 x 250 grid, copied onto this one) a few packed steps in, so
that the floor's multigrid hierarchy has moved; then

- ``MiB``, ``write s``, ``read s``: the checkpoint file (:class:`~crowdfv.checkpoint.Checkpointer`),
  median of the writes and reads;
- ``hier MiB``: the moved hierarchy's share of the file (what a bit-for-bit resume must carry);
- ``fresh s``, ``move s``, ``moves``: a fresh build of the hierarchy on the same rows, one move
  of it (:meth:`~crowdfv.congestion.GeometricSA.from_stencil`), and how many moves the saved one
  has had since its last fresh build: rebuilding it to the same bits instead of carrying it would
  replay that build and those moves (``replay s`` = fresh + moves x move), and it would still
  need the row sets of every move.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..checkpoint import CHECKPOINT_NAME, Checkpointer, flatten
from ..congestion import GeometricSA
from ..simulation import Simulation, single_threaded_blas
from .states import congested_state, hall_scene

__all__ = ["checkpoint_cost", "main"]


def _median(f, repeat):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def checkpoint_cost(n, *, coarse=None, packed_fraction=0.12, steps=6, repeat=3):
    """One row of the table (see the module): a dict of the measured figures."""
    coarse = coarse or min(n, 250)
    k = n // coarse
    if k * coarse != n:
        raise ValueError(f"n = {n} must be a multiple of {coarse}")
    with single_threaded_blas():
        src = congested_state(Simulation(hall_scene(coarse)), packed_fraction=packed_fraction)
        sim = Simulation(hall_scene(n))
        sim.rho = np.where(sim.grid.floor, np.kron(src.rho, np.ones((k, k))), 0.0)
        sim.t = src.t
        sim.projector.reset()
        sim.initial_mass = sim.inside
        for _ in range(steps):
            sim.step()
        live = sim.state(copy=False)
        hierarchy = live["lcp_cache"].get("geometric")
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / CHECKPOINT_NAME
            writer = Checkpointer(path)
            write = _median(lambda: writer.save(sim, [sim.row()], [], wall_seconds=0.0), repeat)
            size = path.stat().st_size
            read = _median(lambda: Checkpointer.load(path, sim.scene), repeat)
        row = {"n": n, "cells": n * n, "packed_percent": 100 * sim.congested_area
               / (sim.grid.floor.sum() * sim.grid.cell_area), "mib": size / 2**20, "write_s": write, "read_s": read,
               "hierarchy_mib": float("nan"), "fresh_s": float("nan"), "move_s": float("nan"), "moves": 0}
        if hierarchy is not None:
            _, arrays = flatten(live["lcp_cache"])
            row["hierarchy_mib"] = sum(a.nbytes for a in arrays.values()) / 2**20
            row["moves"] = hierarchy._updates
            stencil = sim.projector.operator.stencil
            rows, older = sim.projector.z.rows, sim.projector._z_older

            def fresh():  # a hierarchy built afresh on the last rows (a frame with its margin, as on a floor)
                GeometricSA.from_stencil(dataclasses.replace(stencil, cache={}), rows)

            def move():  # one move: a fresh hierarchy on the rows of the step before, moved to the last rows
                floor = dataclasses.replace(stencil, cache={})
                GeometricSA.from_stencil(floor, older.rows)
                t0 = time.perf_counter()
                GeometricSA.from_stencil(floor, rows)
                return time.perf_counter() - t0

            row["fresh_s"] = _median(fresh, repeat)
            if older is not None:
                row["move_s"] = float(np.median([move() for _ in range(repeat)]))
    return row


def main(argv=None):
    """Print the table for the sizes in ``argv`` (default 1000)."""
    sizes = [int(a) for a in (sys.argv[1:] if argv is None else argv)] or [1000]
    print(f"{'cells':>10s} {'packed%':>7s} {'MiB':>7s} {'write s':>7s} {'read s':>7s} {'hier MiB':>8s} "
          f"{'fresh s':>7s} {'move s':>7s} {'moves':>5s} {'replay s':>8s}")
    rows = []
    for n in sizes:
        r = checkpoint_cost(n)
        rows.append(r)
        replay = r["fresh_s"] + r["moves"] * r["move_s"]
        print(f"{r['cells']:10,d} {r['packed_percent']:7.1f} {r['mib']:7.1f} {r['write_s']:7.3f} {r['read_s']:7.3f} "
              f"{r['hierarchy_mib']:8.1f} {r['fresh_s']:7.3f} {r['move_s']:7.3f} {r['moves']:5d} {replay:8.3f}")
    print(json.dumps(rows))
    return rows


if __name__ == "__main__":
    main()
