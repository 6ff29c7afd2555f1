"""The states the benchmarks start from: the hall at ``n`` cells across, run until it is congested."""

from __future__ import annotations

from ..scene import load_scene
from .._paths import examples_dir

__all__ = ["HALL", "congested_state", "hall_scene"]

#: the scene of ``crowdfv bench step``, ``perf`` and ``memory``
HALL = examples_dir() / "hall.toml"


def hall_scene(n, path=HALL):
    """The hall scene at ``n`` cells across."""
    scene = load_scene(path)
    x0, _, x1, _ = scene.domain.bounds
    return scene.replace(domain__cell=(x1 - x0) / n)


def congested_state(sim, *, packed_fraction=0.1, t_max=120.0):
    """Run ``sim`` until the packed zone covers ``packed_fraction`` of the floor."""
    floor_area = sim.grid.floor.sum() * sim.grid.cell_area
    while sim.congested_area < packed_fraction * floor_area and sim.t < t_max:
        sim.step()
    return sim
