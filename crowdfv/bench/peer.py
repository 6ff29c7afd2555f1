"""``crowdfv bench peer SCENE``: the same scene in JuPedSim next to crowdfv.

The scene file is read by crowdfv and converted for JuPedSim (the optional ``bench`` extra):

- the walkable area: the grid's floor and exit cells, merged into rectangles, plus a corridor
  ``behind + stage_depth`` metres deep behind each door (on the side away from the floor);
- one exit stage per door: the last ``stage_depth`` metres of its corridor, ``behind`` metres
  behind the door (an exit polygon equal to the door makes agents jam in it);
- agents: per crowd group, the continuum's person count rounded, placed by
  ``jupedsim.distribute_by_number`` on the group's floor cells (seeded); each agent walks to the
  door nearest to it along the floor (geodesic distance, per door);
- JuPedSim's collision-free speed model (v1), desired speed = ``crowd.speed``.

The conversion (:func:`peer_geometry`) is plain numpy and needs neither JuPedSim nor shapely;
:func:`to_polygon` and :func:`run_jupedsim` import them when called.

Examples
--------
>>> import numpy as np
>>> m = np.array([[1, 1, 0], [1, 1, 0], [1, 1, 1]], dtype=bool)
>>> mask_rectangles(m).tolist()  # [i0, j0, i1, j1) in cells; rows are y
[[0, 0, 2, 2], [0, 2, 3, 3]]
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from dataclasses import dataclass, field

import numpy as np

from ..grid import Grid, build_grid
from ..scene import Scene, SceneError

__all__ = ["PeerParams", "Door", "PeerGeometry", "mask_rectangles", "peer_geometry", "to_polygon",
           "place_agents", "run_jupedsim", "run_crowdfv", "bench_peer", "PeerRun"]

#: least gap (m) between two agents' discs at placement, unless ``PeerParams.spacing`` is given
PLACEMENT_GAP = 0.05
#: the four directions a door may face, (di, dj) in cells
_DIRECTIONS = ((1, 0), (-1, 0), (0, 1), (0, -1))


@dataclass(frozen=True)
class PeerParams:
    """JuPedSim's side of the comparison.

    ``radius`` (m) of the agents, ``spacing`` (m): least distance between agent centres at
    placement (default ``2 radius + PLACEMENT_GAP``); ``dt`` (s) JuPedSim's step; ``time_gap`` (s)
    of the collision-free speed model;
    ``behind`` (m): distance of the exit stage behind the door, ``stage_depth`` (m) its depth;
    ``seed`` of the placement; ``horizon`` (s): JuPedSim stops there unless everyone is out before.
    """

    radius: float = 0.15
    spacing: float | None = None
    dt: float = 0.01
    time_gap: float = 1.0
    behind: float = 1.0
    stage_depth: float = 0.5
    seed: int = 0
    horizon: float | None = None


@dataclass(frozen=True)
class Door:
    """One exit of the scene as JuPedSim sees it (rectangles ``(x0, y0, x1, y1)`` in metres)."""

    cells: tuple[float, float, float, float]  # the exit's cells
    outward: tuple[int, int]  # the direction (di, dj) away from the floor
    corridor: tuple[float, float, float, float]  # walkable, behind the door
    stage: tuple[float, float, float, float]  # the exit stage, the far end of the corridor


@dataclass(frozen=True)
class PeerGeometry:
    """The scene converted: walkable rectangles, doors, and per group its rectangles and persons."""

    walkable: tuple[tuple[float, float, float, float], ...]
    doors: tuple[Door, ...]
    groups: tuple[tuple[tuple[tuple[float, float, float, float], ...], int], ...]
    persons_continuum: float
    grid: Grid = field(repr=False)
    #: per door, the geodesic distance (m) to it on the grid (inf where it cannot be reached)
    distances: tuple[np.ndarray, ...] = field(repr=False, default=())

    @property
    def persons(self) -> int:
        return sum(n for _, n in self.groups)


def mask_rectangles(mask) -> np.ndarray:
    """Cover a boolean ``(ny, nx)`` mask exactly by disjoint rectangles of cells.

    Runs of each row are merged with the identical run of the row below, so a rectangle
    ``[i0, j0, i1, j1)`` (columns ``i0 <= i < i1``, rows ``j0 <= j < j1``) is one row per line
    of the array. Returns an ``(k, 4)`` int array.

    >>> mask_rectangles(np.ones((3, 2), bool)).tolist()
    [[0, 0, 2, 3]]
    >>> mask_rectangles(np.zeros((2, 2), bool)).shape
    (0, 4)
    """
    mask = np.asarray(mask, dtype=bool)
    open_runs: dict[tuple[int, int], int] = {}  # (i0, i1) -> first row
    out = []
    ny = mask.shape[0]
    for j in range(ny + 1):
        runs = set()
        if j < ny:
            row = np.concatenate([[False], mask[j], [False]])
            edges = np.flatnonzero(row[1:] != row[:-1])
            runs = {(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])}
        for run in list(open_runs):
            if run not in runs:
                out.append((run[0], open_runs.pop(run), run[1], j))
        for run in runs:
            open_runs.setdefault(run, j)
    out.sort(key=lambda r: (r[1], r[0]))
    return np.array(out, dtype=int).reshape(-1, 4)


def _metres(grid, rects):
    x0, y0, h = grid.x0, grid.y0, grid.h
    return tuple((float(x0 + i0 * h), float(y0 + j0 * h), float(x0 + i1 * h), float(y0 + j1 * h))
                 for i0, j0, i1, j1 in rects)


def _door(grid, cells, *, behind, depth, source, key):
    """The :class:`Door` of an exit's cells: the side with the most floor cells facing it is the inside."""
    fl = np.pad(grid.floor, 1)
    js, is_ = np.nonzero(cells)
    counts = [int(fl[js + 1 - dj, is_ + 1 - di].sum()) for di, dj in _DIRECTIONS]  # floor behind (-d)
    if max(counts) == 0:
        raise SceneError(source, key, "touches no floor cell; JuPedSim needs a door next to the floor")
    di, dj = _DIRECTIONS[int(np.argmax(counts))]
    h = grid.h
    x0, x1 = float(grid.x0 + is_.min() * h), float(grid.x0 + (is_.max() + 1) * h)
    y0, y1 = float(grid.y0 + js.min() * h), float(grid.y0 + (js.max() + 1) * h)
    reach = behind + depth
    if di:  # the door faces +x or -x
        edge = x1 if di > 0 else x0
        corridor = (min(edge, edge + di * reach), y0, max(edge, edge + di * reach), y1)
        s = edge + di * behind
        stage = (min(s, s + di * depth), y0, max(s, s + di * depth), y1)
    else:
        edge = y1 if dj > 0 else y0
        corridor = (x0, min(edge, edge + dj * reach), x1, max(edge, edge + dj * reach))
        s = edge + dj * behind
        stage = (x0, min(s, s + dj * depth), x1, max(s, s + dj * depth))
    return Door(cells=(x0, y0, x1, y1), outward=(di, dj), corridor=corridor, stage=stage)


def _distance_to(grid, target):
    """Geodesic distance (m) to ``target`` cells over floor and exits; inf where unreachable."""
    import skfmm

    walk = grid.floor | grid.exit
    phi = np.where(target, -0.5 * grid.h, 0.5 * grid.h)
    d = skfmm.distance(np.ma.MaskedArray(phi, mask=~walk), dx=grid.h, order=2)
    return np.ma.filled(d.astype(float), np.inf)


def peer_geometry(scene: Scene, *, params: PeerParams = PeerParams(), cell=None) -> PeerGeometry:
    """Convert ``scene`` (its grid at ``cell``, default the scene's) for an agent model; no JuPedSim needed.

    Raises :class:`SceneError` for a scene without ``domain.exit`` entries (JuPedSim's agents need
    exit stages), with ``desired.targets`` (the agents walk to the exits), or with exits painted in
    ``domain.map`` (only the exits of ``domain.exit`` are converted).

    >>> from crowdfv.scene import parse_scene
    >>> s = parse_scene({"domain": {"bounds": [0, 0, 4, 2], "cell": 0.5,
    ...     "exit": [{"rect": [3.5, 0.5, 4.0, 1.5]}]},
    ...     "crowd": {"max_density": 5, "group": [{"rect": [0, 0, 2, 2], "density": 2.0}]},
    ...     "run": {"t_end": 1}})
    >>> g = peer_geometry(s)
    >>> g.persons, g.doors[0].outward, g.doors[0].stage
    (8, (1, 0), (5.0, 0.5, 5.5, 1.5))
    """
    if not scene.domain.exit:
        raise SceneError(scene.source, "domain.exit", "the peer comparison needs exits (JuPedSim's exit stages)")
    if scene.desired.targets:
        raise SceneError(scene.source, "desired.targets", "the peer comparison sends everyone to the exits; "
                         "a scene with other targets is not supported")
    grid = build_grid(scene, cell=cell)
    converted = np.zeros(grid.shape, dtype=bool)
    for e in scene.domain.exit:
        converted |= e.shape.contains(grid.xc, grid.yc) & grid.exit
    if (grid.exit & ~converted).any():
        raise SceneError(scene.source, "domain.map", "exits painted in the map are not converted for the peer; "
                         "give them as [[domain.exit]] shapes")
    doors, distances = [], []
    for k, e in enumerate(scene.domain.exit):
        cells = e.shape.contains(grid.xc, grid.yc) & grid.exit
        doors.append(_door(grid, cells, behind=params.behind, depth=params.stage_depth, source=scene.source,
                           key=f"domain.exit[{k}]"))
        distances.append(_distance_to(grid, cells))
    walkable = _metres(grid, mask_rectangles(grid.floor | grid.exit)) + tuple(d.corridor for d in doors)
    groups = []
    persons = 0.0
    for g in scene.crowd.group:
        cells = g.shape.contains(grid.xc, grid.yc) & grid.floor
        mass = g.density * int(cells.sum()) * grid.cell_area
        persons += mass
        groups.append((_metres(grid, mask_rectangles(cells)), int(round(mass))))
    return PeerGeometry(walkable=walkable, doors=tuple(doors), groups=tuple(groups), persons_continuum=persons,
                        grid=grid, distances=tuple(distances))


def to_polygon(rects):
    """The union of rectangles as one shapely ``Polygon`` or ``MultiPolygon`` (imports shapely)."""
    import shapely

    return shapely.union_all([shapely.box(*r) for r in rects]).normalize()


def _parts(poly):
    return list(poly.geoms) if hasattr(poly, "geoms") else [poly]


def _split(n, weights):
    """``n`` items split by ``weights``, largest remainders first (sums to ``n``)."""
    w = np.asarray(weights, dtype=float)
    exact = n * w / w.sum()
    out = np.floor(exact).astype(int)
    for k in np.argsort(-(exact - out), kind="stable")[: n - int(out.sum())]:
        out[k] += 1
    return out.tolist()


def place_agents(geometry: PeerGeometry, *, params: PeerParams = PeerParams()):
    """Agent positions ``(n, 2)`` and the door index of each (nearest along the floor); imports jupedsim."""
    import jupedsim as jps

    spacing = 2 * params.radius + PLACEMENT_GAP if params.spacing is None else params.spacing
    positions = []
    for k, (rects, n) in enumerate(geometry.groups):
        if n == 0:
            continue
        parts = _parts(to_polygon(rects))
        for m, (part, count) in enumerate(zip(parts, _split(n, [p.area for p in parts]))):
            if count:
                positions += jps.distribute_by_number(
                    polygon=part, number_of_agents=count, distance_to_agents=spacing,
                    distance_to_polygon=params.radius, seed=params.seed + 1000 * k + m)
    xy = np.array(positions, dtype=float).reshape(-1, 2)
    g = geometry.grid
    i = np.clip(((xy[:, 0] - g.x0) / g.h).astype(int), 0, g.nx - 1)
    j = np.clip(((xy[:, 1] - g.y0) / g.h).astype(int), 0, g.ny - 1)
    door = np.argmin(np.stack([d[j, i] for d in geometry.distances]), axis=0)
    return xy, door


@dataclass(frozen=True)
class PeerRun:
    """The figures of one side of the comparison."""

    model: str
    persons: float
    simulated_seconds: float
    everyone_out: float | None
    evacuated: float
    wall_seconds: float
    cpu_seconds: float  # this process's CPU time over the same span
    updates: float  # agent-updates (JuPedSim) or cell-updates (crowdfv)
    update_unit: str
    half_out: float | None = None

    @property
    def wall_per_simulated(self):
        return self.wall_seconds / self.simulated_seconds if self.simulated_seconds > 0 else float("nan")

    @property
    def cpu_per_simulated(self):
        return self.cpu_seconds / self.simulated_seconds if self.simulated_seconds > 0 else float("nan")


def run_jupedsim(scene: Scene, geometry: PeerGeometry, *, params: PeerParams = PeerParams()) -> PeerRun:
    """Run JuPedSim's collision-free speed model (v1) on ``geometry`` to ``params.horizon`` or until everyone is out.

    The wall time counts building the simulation, adding the agents and iterating (not the placement).
    """
    import jupedsim as jps

    horizon = scene.run.t_end if params.horizon is None else params.horizon
    xy, door = place_agents(geometry, params=params)
    n = len(xy)
    t0, c0 = time.perf_counter(), time.process_time()
    sim = jps.Simulation(model=jps.CollisionFreeSpeedModel(), geometry=to_polygon(geometry.walkable), dt=params.dt)
    stages = [sim.add_exit_stage(to_polygon([d.stage])) for d in geometry.doors]
    journeys = [sim.add_journey(jps.JourneyDescription([s])) for s in stages]
    for (x, y), k in zip(xy, door):
        sim.add_agent(jps.CollisionFreeSpeedModelAgentParameters(
            position=(float(x), float(y)), time_gap=params.time_gap, desired_speed=scene.crowd.speed,
            radius=params.radius, journey_id=journeys[k], stage_id=stages[k]))
    updates = 0
    half = None
    steps = int(math.ceil(horizon / params.dt - 1e-9))
    for _ in range(steps):
        count = sim.agent_count()
        if count == 0:
            break
        if half is None and count <= n / 2:
            half = sim.elapsed_time()
        updates += count
        sim.iterate()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    left = sim.agent_count()
    model = f"JuPedSim {jps.__version__} CollisionFreeSpeedModel, dt {params.dt:g} s, r {params.radius:g} m"
    return PeerRun(model=model, persons=n, simulated_seconds=sim.elapsed_time(),
                   everyone_out=sim.elapsed_time() if left == 0 else None, evacuated=n - left, wall_seconds=wall,
                   cpu_seconds=cpu,
                   updates=updates, update_unit="agent-updates/s", half_out=half)


def run_crowdfv(scene: Scene):
    """Run ``scene`` with crowdfv's :func:`~crowdfv.simulation.simulate` (no output files) to its end.

    Returns ``(PeerRun, timeseries)``; the wall time is that of the whole call (set-up included).
    """
    from ..simulation import simulate, single_threaded_blas

    t0, c0 = time.perf_counter(), time.process_time()
    with single_threaded_blas():
        res = simulate(scene)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    s = res.summary
    cells = s["grid"]["floor_cells"] + s["grid"]["exit_cells"]
    return PeerRun(model=f"crowdfv {s['version']} {s['transport']}, cell {s['grid']['h']:g} m, cfl {scene.run.cfl:g}",
                   persons=s["initial_mass"], simulated_seconds=s["t"], everyone_out=s["evacuation_times"]["100%"],
                   evacuated=s["evacuated"], wall_seconds=wall, cpu_seconds=cpu, updates=float(cells) * s["steps"],
                   update_unit="cell-updates/s", half_out=s["evacuation_times"]["50%"]), res.timeseries


def _out_by(timeseries, t):
    ts_t = np.asarray(timeseries["t"], dtype=float)
    ev = np.asarray(timeseries["evacuated"], dtype=float)
    if t >= ts_t[-1]:
        return float(ev[-1])
    return float(np.interp(t, ts_t, ev))


def bench_peer(scene: Scene, *, params: PeerParams = PeerParams(), out=print, repeat=1):
    """Run ``scene`` in JuPedSim (to ``params.horizon``) and in crowdfv (to its end); print the table.

    With ``repeat > 1`` each side runs that many times and the wall times are medians.
    Returns ``(jupedsim_run, crowdfv_run)``.
    """
    import os

    from .runs import machine_line

    load0 = os.getloadavg()[0]
    geometry = peer_geometry(scene, params=params)
    peers = [run_jupedsim(scene, geometry, params=params) for _ in range(repeat)]
    ours = [run_crowdfv(scene) for _ in range(repeat)]
    peer = _median_run(peers)
    mine = _median_run([r for r, _ in ours])
    timeseries = ours[-1][1]
    horizon = peer.simulated_seconds
    out(f"{scene.source}: {len(geometry.doors)} door(s), crowdfv {geometry.persons_continuum:,.1f} persons on "
        f"{geometry.grid.nx} x {geometry.grid.ny} cells, JuPedSim {geometry.persons:,} agents "
        f"(placement seed {params.seed}); medians of {repeat}")
    cols = ("model", "persons", "simulated s", "everyone out s", "half out s", f"out by t = {horizon:g} s", "wall s",
            "CPU s", "wall s per simulated s", "CPU s per simulated s", "updates/s (wall)")
    out("| " + " | ".join(cols) + " |")
    out("|" + "---|" * len(cols))
    for r, by in ((peer, peer.evacuated), (mine, _out_by(timeseries, horizon))):
        out("| " + " | ".join((
            r.model, f"{r.persons:,.0f}", f"{r.simulated_seconds:.1f}",
            "-" if r.everyone_out is None else f"{r.everyone_out:.1f}",
            "-" if r.half_out is None else f"{r.half_out:.1f}", f"{by:,.0f}", f"{r.wall_seconds:.1f}",
            f"{r.cpu_seconds:.1f}", f"{r.wall_per_simulated:.3f}", f"{r.cpu_per_simulated:.3f}",
            f"{r.updates / r.wall_seconds:.3g} {r.update_unit}")) + " |")
    out(f"ratio of wall time per simulated second, JuPedSim / crowdfv: "
        f"{peer.wall_per_simulated / mine.wall_per_simulated:.1f} "
        f"(of CPU time: {peer.cpu_per_simulated / mine.cpu_per_simulated:.1f})")
    out(machine_line(load0))
    return peer, mine


def _median_run(runs):
    walls = [r.wall_seconds for r in runs]
    mid = sorted(range(len(runs)), key=lambda k: walls[k])[len(runs) // 2]
    return dataclasses.replace(runs[mid], wall_seconds=statistics.median(walls),
                               cpu_seconds=statistics.median(r.cpu_seconds for r in runs))
