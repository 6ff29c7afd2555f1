"""Helpers of the standard test cases: their scenes, their result rows, the automaton's persons on its lattice."""

from __future__ import annotations

import dataclasses

import numpy as np

from ...scene import load_scene
from ..._paths import examples_dir

#: the scenes of ``crowdfv validate standard``
STANDARD_DIR = examples_dir() / "standard"


def row(case, model, scene, cell, criterion, figure, unit, passed, detail):
    return {"case": case, "model": model, "scene": scene, "cell": cell, "criterion": criterion,
            "figure": float(figure), "unit": unit, "passed": bool(passed), "detail": detail}


def case_scene(name, cell, overrides=()):
    return load_scene(STANDARD_DIR / name, overrides=[f"domain.cell={float(cell)!r}", *overrides])


def ca_cells(sim):
    """Lattice indices ``(j, i)`` of the automaton's persons."""
    g = sim.grid
    xy = sim.positions()
    i = np.floor((xy[:, 0] - g.x0) / g.h).astype(int)
    j = np.floor((xy[:, 1] - g.y0) / g.h).astype(int)
    return j, i


def packed_cells(occ, floor):
    """Occupied cells whose floor neighbours are all occupied (as :meth:`CASimulation.congested_cells`)."""
    ok = occ.copy()
    for axis, shift in ((0, 1), (0, -1), (1, 1), (1, -1)):
        nb_floor = np.roll(floor, shift, axis=axis)
        nb_occ = np.roll(occ, shift, axis=axis)
        edge = np.zeros_like(floor)
        if axis == 0:
            edge[0 if shift == 1 else -1, :] = True
        else:
            edge[:, 0 if shift == 1 else -1] = True
        nb_floor &= ~edge
        ok &= ~nb_floor | nb_occ
    return ok


def with_capacity(scene, capacity):
    return scene.replace(domain__exit=tuple(dataclasses.replace(e, capacity=capacity) for e in scene.domain.exit))


def fmt_seconds(t):
    return "-" if t is None else f"{t:.1f} s"
