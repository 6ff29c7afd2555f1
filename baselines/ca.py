"""Floor-field cellular automaton: the discrete, stochastic evacuation baseline.

The model of Burstedde, Klauck, Schadschneider & Zittartz (Physica A 295,
2001) as used for evacuations by Kirchner & Schadschneider (Physica A 312,
2002), with the friction of Kirchner, Nishinari & Schadschneider (PRE 67,
2003). It runs on the same scene files as the continuum model; the
optional ``[ca]`` table (:class:`crowdfv.scene.CAParams`) holds its
parameters.

Rules as implemented
--------------------
Lattice
    Square cells of side ``ca.cell`` (default 0.4 m, so a cell holds at most
    one person: 1 / 0.16 m^2 = 6.25 persons/m^2) from the same box origin,
    walls and exits as the continuum model. :func:`ca_lattice` classifies
    each cell from ``s x s`` sub-cells rasterised by
    :func:`crowdfv.grid.build_grid` (``s = ca.cell / domain.cell`` when that
    is an integer from 2 to 8, i.e. blocks of the continuum's cells, else 4):
    exit if half of it is exit, solid if any part is wall (thin walls never
    leak) or half of it lies outside the floor, floor otherwise. Doors are
    thus rounded to whole cells.
Time step
    ``dt = ca.cell / crowd.speed`` unless ``ca.dt`` is given: a free walker
    advances one cell per step (0.4 m / 1.3 m/s = 0.31 s).
Static field
    ``S = -D / cell``: minus the geodesic distance to the targets, in
    cells, from :func:`crowdfv.desired.scene_distance` on the CA lattice.
    It differs from Kirchner's normalisation ``S = max(D) - D`` only by a
    constant, which cancels in the normalised transition probabilities.
Initial crowd
    Exactly ``n = floor(m + 1/2)`` persons, the continuum's initial crowd
    ``m`` (the groups' density x area on the continuum grid of
    ``domain.cell``, its ``initial_mass``; :func:`continuum_persons`)
    rounded to a whole person, for every seed. Each floor cell's expected
    persons ``p`` is the groups' density integrated over its sub-cells
    (:func:`initial_probability`); the ``n`` occupied cells are drawn
    without replacement with inclusion probabilities ``n p / sum(p)``
    (systematic sampling in a random order of the cells,
    :func:`place_crowd`), so a cell is occupied with probability
    proportional to the density over it and only where the persons stand
    is random. Densities above ``1 / cell^2`` are clipped (with a warning).
Parallel update
    Every person draws a target among its own cell and its walkable
    neighbours (von Neumann: 4, Moore: 8; a diagonal move needs at least one
    of the two cells it passes between to be walkable) with probability
    ``p ~ exp(k_s S) exp(k_d D) (1 - n) xi`` (``n``: occupation at the start
    of the step; ``xi = 0`` for walls). Conflicts (several persons choosing
    the same cell) are resolved as in Kirchner, Nishinari & Schadschneider
    (2003): with probability ``mu = ca.friction`` nobody moves, otherwise one
    of them, chosen uniformly, moves. A person who steps into an exit cell
    leaves and is counted as evacuated (one person per exit cell and step).
Dynamic field
    Each move leaves one boson at the cell of origin; the field then
    diffuses and decays. This module uses the deterministic *mean-field*
    version: each floor cell sends the fraction ``alpha / z`` of its field to
    each walkable floor neighbour (``z`` = 4 or 8, the shares towards walls
    and exits stay), then the field is multiplied by ``1 - delta``. Bosons
    therefore only live on floor cells and their total is conserved by
    diffusion. With ``k_d = 0`` the field has no effect and is not computed.
Outputs
    Rows at ``t = 0``, every ``run.output_every`` seconds and at
    ``run.t_end``: the continuum's output times. Since ``dt`` need not
    divide ``output_every``, each row holds the state after the *last step
    at or before* its output time (the state is held between steps) and
    records the output time itself, so a row of each model shows the same
    instant. The last step taken is the last one at or before
    ``run.t_end``. Once everybody has left, no more steps are taken and the
    remaining rows repeat the (empty) final state. The evacuation times are
    step times (``step * dt``).

Populations, start times, zones, closed exits and events (``[[crowd.population]]``,
``[[domain.zone]]``, ``[[event]]``) are :mod:`baselines.ca_scenario`'s: per-person speeds as
evenly spaced turns, each population's own static field to its own targets. A scene without them
runs the rules above unchanged.

Everything random goes through one :func:`numpy.random.default_rng`
generator seeded from ``seed`` (default ``ca.seed``): the same seed gives
the same run. A step has no Python loop over persons or cells.

Examples
--------
A person 5 cells from a door walks straight out in 5 steps:

>>> import numpy as np
>>> from crowdfv.scene import parse_scene
>>> scene = parse_scene({
...     "domain": {"bounds": [0, 0, 2.4, 0.4], "cell": 0.4,
...                "exit": [{"rect": [2.0, 0.0, 2.4, 0.4]}]},
...     "crowd": {"speed": 1.25}, "run": {"t_end": 5.0},
...     "ca": {"k_s": 50.0}})
>>> initial = np.zeros((1, 6), bool); initial[0, 0] = True
>>> sim = CASimulation(scene, seed=1, initial=initial)
>>> sim.dt, sim.inside
(0.32, 1)
>>> for _ in range(5):
...     sim.step()
>>> sim.inside, sim.evacuated, round(sim.t, 2)
(0, 1, 1.6)
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from crowdfv.desired import scene_distance
from crowdfv.grid import build_grid, initial_density
from crowdfv.measure import Measurements, crossing
from crowdfv.scene import Scene, SceneError

from crowdfv import __version__
from crowdfv.output import TABLE, write_json, write_npz, write_table

from .ca_scenario import CAScenario, opened_exits, uses_scenario

__all__ = [
    "CASimulation",
    "CAResult",
    "EnsembleResult",
    "run_ca",
    "run_ensemble",
    "neighbour_offsets",
    "ca_lattice",
    "subsampling",
    "initial_probability",
    "continuum_persons",
    "crowd_size",
    "inclusion_probabilities",
    "place_crowd",
    "output_times",
    "TIMESERIES_COLUMNS",
    "EVACUATION_FRACTIONS",
    "TRAJECTORY_NAME",
    "TrajectoryStream",
    "write_trajectories",
]

#: Columns of ``timeseries.csv`` (the same contract as the continuum run).
TIMESERIES_COLUMNS = ("t", "inside", "evacuated", "congested_area", "max_density")
#: The trajectories of every step, in the text format of PedPy's ``load_trajectory_from_txt``
TRAJECTORY_NAME = "trajectories.txt"
#: lines of ``trajectories.txt`` buffered before a chunk is written (:class:`TrajectoryStream`; about 4 MB of text)
TRAJECTORY_CHUNK_LINES = 100_000
#: Evacuated fractions whose first times are reported, keyed as in the continuum's ``summary.json``.
EVACUATION_FRACTIONS = {"50%": 0.5, "90%": 0.9, "99%": 0.99, "100%": 1.0}
#: Column names of the same times in ``ensemble_times.csv``.
_TIME_COLUMNS = {"50%": "t50", "90%": "t90", "99%": "t99", "100%": "t100"}

_VON_NEUMANN = ((0, 1), (0, -1), (1, 0), (-1, 0))
_DIAGONALS = ((1, 1), (1, -1), (-1, 1), (-1, -1))


def neighbour_offsets(neighbourhood):
    """Offsets ``(dj, di)`` of the neighbours (row = y, column = x), without the cell itself.

    >>> neighbour_offsets("von_neumann")
    ((0, 1), (0, -1), (1, 0), (-1, 0))
    >>> len(neighbour_offsets("moore"))
    8
    """
    if neighbourhood == "von_neumann":
        return _VON_NEUMANN
    if neighbourhood == "moore":
        return _VON_NEUMANN + _DIAGONALS
    raise ValueError(f"unknown neighbourhood {neighbourhood!r} (von_neumann or moore)")


def _shifted(mask, dj, di, fill=False):
    """``out[j, i] = mask[j + dj, i + di]`` (``fill`` outside the array)."""
    ny, nx = mask.shape
    out = np.full(mask.shape, fill, dtype=mask.dtype)
    js, jd = (slice(dj, None), slice(0, ny - dj)) if dj >= 0 else (slice(0, ny + dj), slice(-dj, None))
    is_, id_ = (slice(di, None), slice(0, nx - di)) if di >= 0 else (slice(0, nx + di), slice(-di, None))
    out[jd, id_] = mask[js, is_]
    return out


def _links(walk, offsets):
    """``ok[k]``: from cell ``[j, i]`` the neighbour in direction ``k`` is walkable and reachable.

    A diagonal step needs at least one of the two cells it passes between
    to be walkable (no slipping between two walls touching at a corner).
    """
    ok = []
    for dj, di in offsets:
        link = _shifted(walk, dj, di)
        if dj and di:
            link &= _shifted(walk, dj, 0) | _shifted(walk, 0, di)
        ok.append(link)
    return np.array(ok)


def _diffusion_operator(floor, links, offsets, alpha, delta):
    """Sparse ``(N, N)`` map of one diffusion + decay step of the mean-field dynamic field.

    A floor cell keeps ``1 - alpha * n / z`` of its bosons (``n`` reachable
    floor neighbours out of ``z``) and sends ``alpha / z`` to each of them;
    then everything decays by ``1 - delta``. Without decay the map conserves
    the bosons; cells that are not floor hold none.

    >>> import numpy as np
    >>> floor = np.ones((1, 3), bool)
    >>> links = _links(floor, _VON_NEUMANN)
    >>> M = _diffusion_operator(floor, links, _VON_NEUMANN, alpha=0.4, delta=0.0)
    >>> (M @ np.array([0.0, 1.0, 0.0])).round(3).tolist()
    [0.1, 0.8, 0.1]
    """
    import scipy.sparse as sp

    ny, nx = floor.shape
    N = ny * nx
    z = len(offsets)
    flat = np.arange(N).reshape(ny, nx)
    src, dst = [], []
    nvalid = np.zeros((ny, nx), dtype=int)
    for k, (dj, di) in enumerate(offsets):
        ok = links[k] & _shifted(floor, dj, di) & floor
        nvalid += ok
        src.append(flat[ok])
        dst.append(flat[ok] + dj * nx + di)
    diag = flat[floor]
    keep = (1.0 - delta) * (1.0 - alpha * nvalid[floor] / z)
    share = (1.0 - delta) * alpha / z
    src = np.concatenate(src)
    dst = np.concatenate(dst)
    rows = np.concatenate([diag, dst])
    cols = np.concatenate([diag, src])
    vals = np.concatenate([keep, np.full(src.size, share)])
    return sp.csr_array((vals, (rows, cols)), shape=(N, N))


def _on_lattice(err, cell):
    """The same :class:`SceneError`, its message marked as coming from the CA lattice."""
    return SceneError(err.source, err.key, f"{err.message} [on the CA lattice, ca.cell = {cell:g} m]")


def _block(a, s, how):
    """Reduce ``(ny * s, nx * s)`` to ``(ny, nx)`` blocks of ``s x s`` (``any`` or ``sum``)."""
    ny, nx = a.shape[0] // s, a.shape[1] // s
    b = a.reshape(ny, s, nx, s)
    return b.any(axis=(1, 3)) if how == "any" else b.sum(axis=(1, 3))


def _padded(a, shape, fill):
    out = np.full(shape, fill, dtype=a.dtype)
    out[: a.shape[0], : a.shape[1]] = a
    return out


def subsampling(scene: Scene) -> int:
    """Sub-cells per CA cell and axis used to rasterise the scene (see :func:`ca_lattice`).

    ``ca.cell / domain.cell`` when that is an integer from 2 to 8 (the CA
    cells are then blocks of the continuum's cells), else 4.

    >>> from crowdfv.scene import parse_scene
    >>> subsampling(parse_scene({"domain": {"bounds": [0, 0, 4, 4], "cell": 0.1}, "run": {"t_end": 1}}))
    4
    >>> subsampling(parse_scene({"domain": {"bounds": [0, 0, 4, 4], "cell": 0.2}, "run": {"t_end": 1}}))
    2
    """
    ratio = scene.ca.cell / scene.domain.cell
    r = round(ratio)
    return int(r) if 2 <= r <= 8 and abs(ratio - r) < 1e-6 else 4


def ca_lattice(scene: Scene):
    """Rasterise the scene on the CA lattice (cells of side ``ca.cell``) from ``s x s`` sub-cells.

    The scene is first rasterised with :func:`crowdfv.grid.build_grid` on
    sub-cells of side ``ca.cell / s`` (``s`` from :func:`subsampling`), so
    that walls and doors thinner than a CA cell survive. A CA cell is

    - an **exit** if at least half of its sub-cells inside the box are exit
      (an exit shape too small for that gets the cells it covers most);
    - else **solid** if any sub-cell lies in a wall (walls never leak) or
      at least half of it lies outside the box or the floor shapes;
    - else **floor**.

    Doors are thus rounded to whole cells (a 1 m door becomes 2 or 3 cells
    of 0.4 m). Each exit must share a face with a floor cell.

    Returns
    -------
    grid : crowdfv.grid.Grid
        The CA lattice (same origin as the scene's box).
    fine : crowdfv.grid.Grid
        The sub-cell grid, padded to ``s * ny`` by ``s * nx`` sub-cells.
    """
    from crowdfv.grid import Grid

    src = scene.source
    d = scene.domain
    h = float(scene.ca.cell)
    x0, y0, x1, y1 = d.bounds
    nx = max(1, math.ceil((x1 - x0) / h - 1e-9))
    ny = max(1, math.ceil((y1 - y0) / h - 1e-9))
    s = subsampling(scene)
    while s > 1 and nx * ny * s * s > 2e7:
        s -= 1
    hf = h / s
    fine = build_grid(scene, cell=hf)
    shape_f = (ny * s, nx * s)
    ffloor = _padded(fine.floor, shape_f, False)
    fexit = _padded(fine.exit, shape_f, False)
    xc = x0 + (np.arange(shape_f[1]) + 0.5) * hf
    yc = y0 + (np.arange(shape_f[0]) + 0.5) * hf
    XC, YC = np.meshgrid(xc, yc)
    in_box = (XC <= x1) & (YC <= y1)
    outside_floor = ~in_box
    if d.floor:
        inside = np.zeros(shape_f, dtype=bool)
        for shp in d.floor:
            inside |= shp.contains(XC, YC)
        outside_floor |= ~inside
    solid_f = ~(ffloor | fexit)
    hard = solid_f & ~outside_floor                          # walls, obstacles, map walls
    n_in = _block(in_box, s, "sum")
    frac_exit = np.where(n_in > 0, _block(fexit, s, "sum") / np.maximum(n_in, 1), 0.0)
    exit = frac_exit >= 0.5
    shape_cells = []
    for e in d.exit:
        mine = e.shape.contains(XC, YC) & fexit
        frac = _block(mine, s, "sum")
        if not (exit & (frac > 0)).any() and frac.max() > 0:
            exit |= frac == frac.max()
        shape_cells.append(exit & (frac > 0))
    soft = _block(outside_floor, s, "sum") >= 0.5 * s * s
    solid = ~exit & (_block(hard, s, "any") | soft)
    floor = ~exit & ~solid
    grid = Grid(x0=float(x0), y0=float(y0), h=h, nx=nx, ny=ny, floor=floor, exit=exit, source=src)
    if not floor.any():
        raise SceneError(src, "domain", f"no floor cell is left on the CA lattice (ca.cell = {h:g} m)")
    touch = np.zeros_like(floor)
    touch[1:, :] |= floor[:-1, :]
    touch[:-1, :] |= floor[1:, :]
    touch[:, 1:] |= floor[:, :-1]
    touch[:, :-1] |= floor[:, 1:]
    for k, cells in enumerate(shape_cells):
        if not (cells & touch).any():
            raise SceneError(src, f"domain.exit[{k}]", f"touches no floor cell on the CA lattice (ca.cell = {h:g} m); "
                             "widen the door or the room in front of it, or use a smaller ca.cell")
    fine_padded = Grid(x0=float(x0), y0=float(y0), h=hf, nx=shape_f[1], ny=shape_f[0], floor=ffloor, exit=fexit,
                       source=src)
    return grid, fine_padded


def initial_probability(scene: Scene, grid, fine):
    """Probability that a CA floor cell starts occupied: the crowd's expected persons per cell.

    The groups' density is integrated on the sub-cells of :func:`ca_lattice`
    (:func:`crowdfv.grid.initial_density`, so density x area up to the
    sub-cell raster) and summed per CA cell; persons on sub-cells that end
    up in CA walls or exits are spread over the floor cells by one common
    factor, so the expected total is kept. Values above 1 are clipped, with
    a ``UserWarning``.
    """
    s = fine.nx // grid.nx
    rho = initial_density(scene, fine)
    mass = _block(rho * fine.cell_area, s, "sum")
    total = mass.sum()
    on_floor = mass[grid.floor].sum()
    p = np.where(grid.floor, mass, 0.0)
    if on_floor > 0 and total > on_floor:
        p *= total / on_floor
    if p.max(initial=0.0) > 1.0 + 1e-9:
        warnings.warn(f"{scene.source}: crowd.group: up to {p.max():.3g} expected persons in a cell exceeds the CA's "
                      f"one person per cell ({1 / grid.cell_area:g} persons/m^2 at ca.cell = {grid.h:g} m); clipped",
                      UserWarning, stacklevel=3)
    return np.minimum(p, 1.0)


def continuum_persons(scene: Scene) -> float:
    """The continuum model's initial crowd (persons): the groups' density x area on its grid.

    The same number as the continuum run's ``initial_mass``: the density of
    :func:`crowdfv.grid.initial_density` on the grid of ``domain.cell``
    times the cell area, summed.

    >>> from crowdfv.scene import parse_scene
    >>> scene = parse_scene({"domain": {"bounds": [0, 0, 4, 4], "cell": 0.1},
    ...                      "crowd": {"max_density": 5.0, "group": [{"rect": [0, 0, 1.5, 3], "density": 2.25}]},
    ...                      "run": {"t_end": 1}})
    >>> round(continuum_persons(scene), 6), crowd_size(continuum_persons(scene))
    (10.125, 10)
    """
    grid = build_grid(scene)
    with warnings.catch_warnings():
        # an empty crowd is reported once, by initial_probability on the CA's own raster
        warnings.filterwarnings("ignore", message=".*the crowd is empty", category=UserWarning)
        rho = initial_density(scene, grid)
    return float(rho.sum() * grid.cell_area)


def crowd_size(mass: float) -> int:
    """Whole persons of a crowd of ``mass`` persons: rounded half up, ``floor(mass + 1/2)``.

    >>> crowd_size(101.25), crowd_size(93.6), crowd_size(2.5), crowd_size(0.0)
    (101, 94, 3, 0)
    """
    return int(math.floor(float(mass) + 0.5))


def inclusion_probabilities(p, n: int):
    """Per-cell probabilities ``pi`` proportional to ``p``, at most 1, summing to ``n``.

    ``pi = n p / sum(p)``; cells where that exceeds 1 get 1 and the others
    share the rest in proportion to ``p`` (repeated until none exceeds 1).
    Needs ``n <= count(p > 0)``.

    >>> inclusion_probabilities(np.array([0.5, 0.5, 0.0, 1.0]), 2).tolist()
    [0.5, 0.5, 0.0, 1.0]
    >>> inclusion_probabilities(np.array([0.2, 0.2, 0.9]), 2).round(3).tolist()
    [0.5, 0.5, 1.0]
    """
    p = np.asarray(p, dtype=float)
    pi = np.zeros_like(p)
    free = p > 0
    if n > int(free.sum()):
        raise ValueError(f"{n} persons need as many cells with p > 0, there are {int(free.sum())}")
    capped = np.zeros_like(free)
    while n > 0:
        left = n - int(capped.sum())
        pi[free] = left * p[free] / p[free].sum() if left > 0 else 0.0
        over = free & (pi >= 1.0)
        if not over.any():
            break
        pi[over] = 1.0
        capped |= over
        free &= ~over
    return pi


def place_crowd(p, n: int, rng):
    """``n`` occupied cells drawn without replacement, cell ``k`` with probability ``pi_k`` ∝ ``p_k``.

    Systematic sampling in a random order of the cells: the cells are
    shuffled, their inclusion probabilities ``pi``
    (:func:`inclusion_probabilities`) laid end to end on ``[0, n)``, and the
    cells under the points ``u, u + 1, ..., u + n - 1`` (``u`` uniform on
    ``[0, 1)``) are taken. Each cell is taken with probability exactly
    ``pi_k`` and exactly ``n`` cells are taken. When fewer than ``n`` cells
    have ``p > 0``, all of them are taken, with a ``UserWarning``.

    Returns a bool array of the shape of ``p``.

    >>> rng = np.random.default_rng(0)
    >>> occ = place_crowd(np.full((4, 5), 0.35), 7, rng)
    >>> int(occ.sum()), occ.shape
    (7, (4, 5))
    """
    p = np.asarray(p, dtype=float)
    flat = p.ravel()
    cells = int(np.count_nonzero(flat > 0))
    n = int(n)
    if n > cells:
        warnings.warn(f"{n} persons do not fit in the {cells} cells that the crowd covers on the CA lattice (one "
                      f"person per cell); placing {cells}", UserWarning, stacklevel=2)
        n = cells
    occ = np.zeros(flat.size, dtype=bool)
    if n <= 0:
        return occ.reshape(p.shape)
    pi = inclusion_probabilities(flat, n)
    order = rng.permutation(flat.size)
    edges = np.cumsum(pi[order])
    edges *= n / edges[-1]
    u = rng.random()
    # cell k of the order holds the points in (edges[k-1], edges[k]]; a cell of pi = 0 holds none
    k = np.searchsorted(edges, u + np.arange(n), side="left")
    chosen = np.unique(order[np.minimum(k, flat.size - 1)])
    if chosen.size < n:  # round-off put two points in one cell of pi ~ 1: add the likeliest untaken cells
        rest = np.setdiff1d(np.flatnonzero(pi > 0), chosen)
        chosen = np.concatenate([chosen, rest[np.argsort(-pi[rest], kind="stable")[: n - chosen.size]]])
    occ[chosen] = True
    return occ.reshape(p.shape)


@dataclass
class CAResult:
    """The outcome of :func:`run_ca`; the arrays hold one entry per output row.

    Attributes
    ----------
    t, inside, evacuated, congested_area, max_density : ndarray
        The columns of ``timeseries.csv``.
    steps : int
        Steps actually taken (the run stops once everybody has left).
    frames : list of (xy, id)
        Positions (m) and person ids at each output row (``agents.npz``).
    measures : dict
        The columns of the scene's measurement lines and areas (:mod:`crowdfv.measure`), by name.
    evacuation_times : dict
        ``"50%"``, ``"90%"``, ``"99%"``, ``"100%"``: first step time (s) at
        which that fraction of the initial crowd has left, ``None`` when not
        reached (100 % allows ``run.evacuated_tolerance`` of the crowd to remain).
    interrupted : bool
        The run was stopped by ``KeyboardInterrupt`` (outputs hold the rows so far).
    """

    t: np.ndarray
    inside: np.ndarray
    evacuated: np.ndarray
    congested_area: np.ndarray
    max_density: np.ndarray
    n0: int
    steps: int
    dt: float
    seed: int
    evacuation_times: dict
    wall_seconds: float
    person_updates: int
    summary: dict
    frames: list | None = None
    out_dir: Path | None = None
    interrupted: bool = False
    #: the measurement columns (``flow_<name>``, ``crossed_<name>``, ``density_<name>``, ``persons_<name>``)
    measures: dict = field(default_factory=dict)

    @property
    def updates_per_second(self):
        """Person-updates (persons inside, summed over the steps) per second of wall time."""
        return self.person_updates / self.wall_seconds if self.wall_seconds > 0 else float("inf")


@dataclass
class EnsembleResult:
    """The outcome of :func:`run_ensemble`."""

    t: np.ndarray
    mean_evacuated: np.ndarray
    std_evacuated: np.ndarray
    seeds: list
    times: dict
    runs: list = field(repr=False)
    out_dir: Path | None = None


class CASimulation:
    """The floor-field automaton on one scene (see the module docstring for the rules).

    Parameters
    ----------
    scene : Scene
        The scene; its ``[ca]`` table holds the automaton's parameters.
    seed : int, optional
        Seed of the random generator (default ``scene.ca.seed``).
    initial : (ny, nx) bool array, optional
        Start from these occupied cells (floor cells only) instead of
        drawing the crowd from the scene's groups.

    Attributes
    ----------
    grid : crowdfv.grid.Grid
        The CA lattice.
    dt : float
        Time step (s).
    steps : int
        Steps taken so far.
    evacuated, n0 : int
        Persons who have left; persons at the start.
    continuum_persons : float
        The continuum model's initial crowd on this scene
        (:func:`continuum_persons`); without ``initial``, ``n0`` is it
        rounded to a whole person (:func:`crowd_size`).
    static_field : (ny, nx) ndarray
        ``S = -D / cell`` (nan on solid cells). In a scene with populations, zones, events or
        closed exits (:mod:`baselines.ca_scenario`): one field per population at the start,
        ``(n_populations, ny, nx)``, nan also where the population cannot go.
    """

    def __init__(self, scene: Scene, *, seed: int | None = None, initial=None):
        ca = scene.ca
        self.scene = scene
        self.seed = int(ca.seed if seed is None else seed)
        self.rng = np.random.default_rng(self.seed)
        self.params = ca
        # populations, zones, events, closed exits: baselines.ca_scenario (None: the plain automaton)
        scn = uses_scenario(scene)
        try:
            grid, fine = ca_lattice(opened_exits(scene) if scn else scene)
        except SceneError as err:
            if "CA lattice" in err.message:
                raise
            raise _on_lattice(err, ca.cell) from None
        self._scn = CAScenario(scene, grid, fine) if scn else None
        if scn:
            self.dt = self._scn.time_step(ca, scene.source)
        else:
            self.dt = float(ca.dt) if ca.dt is not None else ca.cell / scene.crowd.speed
        self.grid = grid
        self.h = grid.h
        ny, nx = grid.shape
        N = ny * nx
        self._N = N
        floor, exit = grid.floor, grid.exit
        walk = floor | exit

        if not scn:
            try:
                D = scene_distance(scene, grid)
            except SceneError as err:
                raise _on_lattice(err, ca.cell) from None
            S = np.where(walk, -D / grid.h, np.nan)
            self.static_field = S

        offsets = neighbour_offsets(ca.neighbourhood)
        self.offsets = offsets
        z = len(offsets)
        K = z + 1
        links = _links(walk, offsets)                       # (z, ny, nx)
        self._links = links
        flat = np.arange(N).reshape(ny, nx)
        nbr = np.full((N, K), N, dtype=np.intp)             # N = sentinel: a wall, always "occupied"
        nbr[:, 0] = flat.ravel()
        for k, (dj, di) in enumerate(offsets):
            target = (flat + dj * nx + di).ravel()
            ok = links[k].ravel()
            nbr[ok, k + 1] = target[ok]
        self._nbr = nbr
        # dynamic field (mean-field bosons) on floor cells, as one sparse linear map per step
        self._k_d = float(ca.k_d)
        self._dyn = np.zeros(N + 1)
        self._dyn_on = self._k_d != 0.0
        self._dyn_bound = 0.0          # bound on max(D): grows by at most 1 per step, then shrinks by 1 - delta
        self._decay = float(ca.delta)
        self._friction = float(ca.friction)
        if scn:
            try:
                self._scn.refresh(self)                      # static fields, exits, diffusion map
            except SceneError as err:
                raise _on_lattice(err, ca.cell) from None
            floor = self._scn.floor
        else:
            # static log-weights k_s * S of the options, shifted so that each row's best is 0
            S_ext = np.append(np.nan_to_num(S.ravel(), nan=0.0), 0.0)
            logS = np.where(nbr < N, ca.k_s * S_ext[nbr], -np.inf)
            logS -= logS.max(axis=1, keepdims=True)
            logS[~floor.ravel()] = np.where(np.arange(K) == 0, 0.0, -np.inf)
            self._logS = logS
            self._expS = np.exp(logS)
            self._expS0 = np.ascontiguousarray(self._expS[:, 0])
            finite = logS[np.isfinite(logS)]
            # exp of the static part stays far from underflow: weights may be used linearly (fast path)
            self._static_linear = bool(finite.min(initial=0.0) > -600.0)
            self._set_exits(exit, floor)

        # the crowd
        self.continuum_persons = continuum_persons(scene)
        pop_of_cell = None
        if initial is None and scn:
            occ0, pop_of_cell = self._place_populations(fine, floor)
        elif initial is None:
            p = initial_probability(scene, grid, fine)
            occ0 = place_crowd(np.where(floor, p, 0.0), crowd_size(self.continuum_persons), self.rng)
        else:
            occ0 = np.asarray(initial, dtype=bool)
            if occ0.shape != grid.shape:
                raise ValueError(f"initial has shape {occ0.shape}, the CA lattice is {grid.shape}")
            if (occ0 & ~floor).any():
                raise ValueError("initial occupies cells that are not floor")
            if scn:  # each given person belongs to the population whose groups put most persons on its cell
                probs = np.stack([initial_probability(self._scn.population_groups(k), grid, fine)
                                  for k in range(len(self._scn.populations))])
                pop_of_cell = np.argmax(probs, axis=0)
        self._occ = np.append(occ0.ravel(), True)             # sentinel cell N is always occupied
        self._pos = np.flatnonzero(occ0.ravel())
        self._ids = np.arange(self._pos.size)
        self.n0 = int(self._pos.size)
        self.evacuated = 0
        self.steps = 0
        self.person_updates = 0
        # measurement lines (persons whose move crosses them, every step) and areas, on the lattice
        try:
            self.measure = Measurements.build(scene, grid, what="CA lattice")
        except SceneError as err:
            raise _on_lattice(err, ca.cell) from None
        self.line_crossed = np.zeros(len(self.measure.lines) if self.measure else 0)
        self._centres = (grid.x0 + (np.arange(N) % nx + 0.5) * grid.h, grid.y0 + (np.arange(N) // nx + 0.5) * grid.h)
        #: ``(ids, flat cells)`` of the persons who stepped into an exit in the last step
        self.left = (np.zeros(0, dtype=self._ids.dtype), np.zeros(0, dtype=self._pos.dtype))
        if scn:
            self._scn.start(self, pop_of_cell, _thresholds)
            self._scn.check_reachable(self)
            self.static_field = self._scn.static_field

    def _place_populations(self, fine, floor):
        """The initial crowd of a scene with populations: each population placed on its own, in order.

        ``floor(m_k + 1/2)`` persons of population ``k`` (``m_k``: the continuum's initial mass of its
        groups) by :func:`place_crowd` on the cells its groups cover that no earlier population took.
        Returns the occupied cells and each cell's population (-1: nobody).
        """
        scn = self._scn
        occ = np.zeros(self.grid.shape, dtype=bool)
        pop_of_cell = np.full(self.grid.shape, -1)
        for k in range(len(scn.populations)):
            sc = scn.population_groups(k)
            p = initial_probability(sc, self.grid, fine)
            mine = place_crowd(np.where(floor & ~occ, p, 0.0), crowd_size(continuum_persons(sc)), self.rng)
            occ |= mine
            pop_of_cell[mine] = k
        return occ, pop_of_cell

    def _set_exits(self, exit, floor):
        """The absorbing cells are ``exit``, the floor is ``floor`` (exit state and what depends on it)."""
        N = self._N
        self._is_exit = np.append(exit.ravel(), False)
        self._not_exit = ~self._is_exit
        # neighbours on the floor only (exits excluded): the "packed" test of congested cells
        nbrF = self._nbr[:, 1:].copy()
        nbrF[~self._not_exit[nbrF] | (nbrF == N)] = N
        self._nbr_floor = nbrF
        p = self.params
        self._dyn_map = (_diffusion_operator(floor, self._links, self.offsets, p.alpha, p.delta)
                         if self._dyn_on else None)

    # --- state ----------------------------------------------------------------
    @property
    def t(self):
        """Time (s) = steps x dt."""
        return self.steps * self.dt

    @property
    def inside(self):
        """Persons still in the domain."""
        return int(self._pos.size)

    @property
    def occupancy(self):
        """Occupied cells, ``(ny, nx)`` bool (a copy)."""
        return self._occ[:-1].reshape(self.grid.shape).copy()

    @property
    def dynamic_field(self):
        """The dynamic floor field (bosons per cell), ``(ny, nx)`` (a copy)."""
        return self._dyn[:-1].reshape(self.grid.shape).copy()

    @property
    def population_of_id(self):
        """Each person's population index, by id (None in a scene without populations)."""
        return None if self._scn is None else self._scn.population_of_id

    @property
    def ids(self):
        """Ids (0 .. n0 - 1, in initial cell order) of the persons inside, aligned with :meth:`positions`."""
        return self._ids.copy()

    def cells(self):
        """Cell indices ``(j, i)`` of the persons inside, ``(n, 2)`` int."""
        j, i = np.divmod(self._pos, self.grid.nx)
        return np.column_stack([j, i])

    def positions(self):
        """Cell-centre coordinates (m) of the persons inside, ``(n, 2)`` float ``[x, y]``."""
        g = self.grid
        j, i = np.divmod(self._pos, g.nx)
        return np.column_stack([g.x0 + (i + 0.5) * g.h, g.y0 + (j + 0.5) * g.h])

    def congested_cells(self):
        """Occupied cells whose floor neighbours (exits excluded) are all occupied ("packed")."""
        pos = self._pos
        return int(self._occ[self._nbr_floor[pos]].all(axis=1).sum()) if pos.size else 0

    def congested_area(self):
        """Area (m^2) of the packed cells, see :meth:`congested_cells`."""
        return self.congested_cells() * self.grid.cell_area

    def max_density(self):
        """Largest density of a cell (persons/m^2): ``1 / cell^2`` if anybody is inside, else 0."""
        return 1.0 / self.grid.cell_area if self._pos.size else 0.0

    def step_index(self, t):
        """Index of the first step at or after time ``t`` (s)."""
        return max(0, math.ceil(t / self.dt - 1e-9))

    def last_step_at(self, t):
        """Index of the last step at or before time ``t`` (s)."""
        return max(0, math.floor(t / self.dt + 1e-9))

    # --- dynamics ---------------------------------------------------------------
    def step(self):
        """Advance one parallel update: choose, resolve conflicts, move, exit, update the dynamic field."""
        if self._scn is not None:
            self._scn.before_step(self)                      # events due, releases, turns
        pos = self._pos
        n = pos.size
        self.steps += 1
        self.left = (self._ids[:0], pos[:0])
        if n == 0:
            if self._dyn_on:
                self._diffuse()
            return
        self.person_updates += n
        rng = self.rng
        occ = self._occ
        nb = self._nbr[pos]                                  # (n, K): own cell first, sentinel = wall
        cum = self._weights(pos, nb)
        np.cumsum(cum, axis=1, out=cum)
        u = rng.random(n)
        u *= cum[:, -1]
        # first option whose cumulative weight exceeds u: never a zero-weight one; all False -> 0 = stay
        choice = np.argmax(cum > u[:, None], axis=1)
        movers = np.flatnonzero(choice)
        if movers.size:
            tgt = nb[movers, choice[movers]]
            m = movers.size
            # conflicts: sort movers by target with uniform random keys in [0, 1) as tie-breaks;
            # the first of each group is the uniformly chosen winner
            key = rng.random(m)
            key += tgt
            order = np.argsort(key)
            st = tgt[order]
            first = np.empty(m, dtype=bool)
            first[0] = True
            np.not_equal(st[1:], st[:-1], out=first[1:])
            win = order[first]
            if self._friction > 0.0 and win.size < m:
                starts = np.flatnonzero(first)
                conflict = np.diff(starts, append=m) > 1
                deny = conflict & (rng.random(starts.size) < self._friction)
                win = win[~deny]
            who = movers[win]
            orig = pos[who]
            dest = tgt[win]
            occ[orig] = False
            occ[dest] = self._not_exit[dest]
            if self.line_crossed.size:
                self.line_crossed = self.line_crossed + self._crossings(orig, dest)
            if self._dyn_on:
                self._dyn[orig] += 1.0                       # origins are distinct
            gone = self._is_exit[dest]
            pos[who] = dest
            if gone.any():
                keep = self._not_exit[pos]
                if self._scn is not None:
                    self._scn.leaving(self, pos, keep)
                self.left = (self._ids[~keep], pos[~keep])
                self._pos = pos[keep]
                self._ids = self._ids[keep]
                self.evacuated += int(np.count_nonzero(gone))
        if self._dyn_on:
            self._dyn_bound += 1.0
            self._diffuse()

    #: what evolves from step to step (:meth:`state`), besides the random generator's state
    _STATE = ("_occ", "_pos", "_ids", "_dyn", "_dyn_bound", "n0", "evacuated", "steps", "person_updates",
              "line_crossed")

    def _crossings(self, orig, dest):
        """Per measurement line: the moves ``orig -> dest`` (flat cells) across it, signed by its normal."""
        xc, yc = self._centres
        return np.array([crossing(c.line, xc[orig], yc[orig], xc[dest], yc[dest]).sum() for c in self.measure.lines])

    def measure_row(self, prev_crossed, span):
        """The measurement columns (:attr:`measure`) of the current state; ``span``: time since the last row."""
        occ = self._occ[:-1].astype(float)
        return self.measure.row(self.line_crossed, prev_crossed, span, self.measure.area_persons(occ, 1.0))

    def trajectory_frame(self):
        """``(ids, flat cells)`` of the persons inside and of those who left in the last step (at their exit cell)."""
        return np.concatenate([self._ids, self.left[0]]), np.concatenate([self._pos, self.left[1]])

    def state(self) -> dict:
        """Everything that evolves, copied, as arrays and plain values (the random state: its dict of ints).

        :meth:`restore` of it continues the run bit for bit; it is data only, so
        :func:`crowdfv.checkpoint.flatten` can write it to a checkpoint.

        >>> from crowdfv.scene import parse_scene
        >>> scene = parse_scene({"domain": {"bounds": [0, 0, 4, 2], "cell": 0.4,
        ...                      "exit": [{"rect": [3.6, 0, 4, 2]}]},
        ...                      "crowd": {"group": [{"rect": [0, 0, 2, 2], "density": 0.8}]},
        ...                      "run": {"t_end": 5}})
        >>> a = CASimulation(scene, seed=1)
        >>> a.step(); saved = a.state(); a.step()
        >>> b = CASimulation(scene, seed=2)
        >>> b.restore(saved); b.step()
        >>> bool(np.array_equal(a.cells(), b.cells())) and (a.steps, a.evacuated) == (b.steps, b.evacuated)
        True
        """
        state = {k[1:] if k.startswith("_") else k: np.copy(v) if isinstance(v, np.ndarray) else v
                 for k, v in ((k, getattr(self, k)) for k in self._STATE)}
        state["rng"] = self.rng.bit_generator.state
        if self._scn is not None:
            state.update(self._scn.state())
        return state

    def restore(self, state: dict):
        """Continue from a :meth:`state` of an automaton of the same scene."""
        if np.shape(state["occ"]) != self._occ.shape:
            raise ValueError(f"the saved state has {np.size(state['occ'])} cells, this lattice "
                             f"{self._occ.size}")
        for k in self._STATE:
            v = state[k[1:] if k.startswith("_") else k]
            setattr(self, k, np.array(v, dtype=getattr(self, k).dtype) if isinstance(v, np.ndarray) else v)
        self.rng.bit_generator.state = state["rng"]
        if self._scn is not None:
            self._scn.restore(self, state)

    def _weights(self, pos, nb):
        """Unnormalised transition weights ``exp(k_s S) exp(k_d D) (1 - n) xi``, ``(n, K)``.

        Column 0 is staying (the own cell is occupied by the person, so ``n``
        does not apply to it). Linear weights are used while no factor can
        under- or overflow; otherwise log-weights shifted by each row's maximum.
        """
        occ = self._occ
        dyn_on = self._dyn_on
        kd = self._k_d
        scn = self._scn
        rows = pos if scn is None else (scn.field_index(), pos)   # scenario: each person's own static field
        if self._static_linear and (not dyn_on or kd * self._dyn_bound < 100.0):
            W = self._expS[rows]
            if dyn_on:
                E = np.exp(kd * self._dyn)
                W *= np.where(occ, 0.0, E)[nb]
                W[:, 0] = self._expS0[rows] * E[pos]
            else:
                W *= ~occ[nb]
                W[:, 0] = self._expS0[rows]
            if scn is not None:
                scn.gate(W, linear=True)
            return W
        logw = self._logS[rows]
        if dyn_on:
            logw += kd * self._dyn[nb]
        sub = logw[:, 1:]
        sub[occ[nb[:, 1:]]] = -np.inf
        if scn is not None:
            scn.gate(logw, linear=False)
        logw -= logw.max(axis=1, keepdims=True)
        return np.exp(logw, out=logw)

    def _diffuse(self):
        """Mean-field diffusion (alpha) and decay (delta) of the bosons, on floor cells."""
        self._dyn[:-1] = self._dyn_map @ self._dyn[:-1]
        self._dyn_bound *= 1.0 - self._decay


# ----------------------------------------------------------------------------
# Runs and outputs
# ----------------------------------------------------------------------------
def output_times(run):
    """The output times: ``0, output_every, 2 output_every, ...`` up to ``t_end``, and ``t_end``.

    The continuum's output times (:meth:`crowdfv.Simulation.output_times`).

    >>> from crowdfv.scene import RunParams
    >>> output_times(RunParams(t_end=2.5, output_every=1.0))
    [0.0, 1.0, 2.0, 2.5]
    """
    n = int(math.floor(run.t_end / run.output_every + 1e-9))
    times = [k * run.output_every for k in range(n + 1)]
    if run.t_end - times[-1] > 1e-9 * max(1.0, run.t_end):
        times.append(run.t_end)
    return times


def _output_steps(sim, run):
    """Output times and, for each, the last step at or before it (the state that row holds)."""
    times = output_times(run)
    steps = [sim.last_step_at(t) for t in times]
    return times, steps, steps[-1]


def _thresholds(n0, tolerance):
    """Evacuated counts that mark the evacuation times (``"50%"`` ... ``"100%"``)."""
    out = {}
    for name, f in EVACUATION_FRACTIONS.items():
        if f >= 1.0:
            out[name] = n0 - int(math.floor(tolerance * n0 + 1e-12))
        else:
            out[name] = int(math.ceil(f * n0 - 1e-9))
    return out


def run_ca(scene: Scene, *, out_dir=None, seed: int | None = None, progress: bool = False,
           initial=None, keep_frames: bool = True, handlers=(),
           trajectory_lines: int = TRAJECTORY_CHUNK_LINES) -> CAResult:
    """Run the automaton from ``t = 0`` to ``run.t_end`` and write its outputs.

    Parameters
    ----------
    scene : Scene
    out_dir : str or Path, optional
        When given, ``timeseries.csv``, ``summary.json`` and ``agents.npz``
        are written there (atomically, at the end of the run; on
        ``KeyboardInterrupt`` the rows so far are written, with
        ``"interrupted": true`` in the summary, and the interrupt re-raised),
        and ``trajectories.txt`` as the run goes (:class:`TrajectoryStream`:
        a chunk of frames at a time, flushed; closed with the frames of
        every step taken when the run ends, is interrupted or fails).
    seed : int, optional
        Overrides ``ca.seed`` (the summary's parameters show the seed used).
    progress : bool
        Show a tqdm progress bar over the steps.
    initial : (ny, nx) bool array, optional
        Initial occupied cells instead of the scene's groups (see :class:`CASimulation`).
    keep_frames : bool
        Keep the positions of every output row in ``result.frames``.
    handlers : sequence, optional
        Output handlers as for the continuum's :meth:`crowdfv.Simulation.run`
        (e.g. a recorder): ``start(sim)`` before the first row,
        ``output(sim, row)`` at every output row (``row``: a dict of the
        ``timeseries.csv`` columns plus ``step``; ``row["t"]`` is the row's
        time, ``sim`` the :class:`CASimulation`), ``finish(sim, summary)``
        after the last one.
    trajectory_lines : int
        Lines of ``trajectories.txt`` buffered before they are written (a chunk of
        :class:`TrajectoryStream`).

    Returns
    -------
    CAResult

    Notes
    -----
    Output rows: see the module docstring (first step at or after each
    output time, its actual time recorded). ``summary.json`` follows the
    continuum's layout where the quantities exist (``model``, ``version``,
    ``scene``, ``parameters``, ``grid``, ``t``, ``steps``, ``dt``,
    ``wall_seconds``, ``setup_seconds``, ``initial_mass``, ``inside``,
    ``evacuated``, ``max_density``, ``evacuation_times`` keyed ``"50%"`` ...
    ``"100%"``) and adds ``seed``, ``initial_persons``, ``person_updates``
    and ``rules``. ``agents.npz`` holds ``t`` (rows), ``offsets`` (row
    ``k``'s persons are ``xy[offsets[k]:offsets[k+1]]``), ``xy`` (cell
    centres, m), ``id`` (person ids, stable over the run) and ``cell``.
    """
    if seed is not None:
        scene = scene.replace(ca__seed=int(seed))
    wall0 = time.perf_counter()
    sim = CASimulation(scene, initial=initial)
    setup = time.perf_counter() - wall0
    out_times, out_steps, n_end = _output_steps(sim, scene.run)
    thresholds = _thresholds(sim.n0, scene.run.evacuated_tolerance)
    pending = sorted(thresholds.items(), key=lambda kv: kv[1])
    times = {name: None for name in EVACUATION_FRACTIONS}
    rows, frames = [], []
    next_out = 0

    scn = sim._scn
    measure_cols = sim.measure.columns if sim.measure is not None else ()
    columns = TIMESERIES_COLUMNS + (scn.columns if scn is not None else ()) + measure_cols
    prev = {"t": 0.0, "crossed": sim.line_crossed}

    def record(k):
        row = (out_times[k], sim.inside, sim.evacuated, sim.congested_area(), sim.max_density())
        if scn is not None:
            row += tuple(scn.row())
        if measure_cols:
            span = out_times[k] - prev["t"] if rows else 0.0
            m = sim.measure_row(prev["crossed"], span)
            row += tuple(m[c] for c in measure_cols)
            prev.update(t=out_times[k], crossed=sim.line_crossed)
        rows.append(row)
        frames.append((sim.positions(), sim.ids))
        for h in handlers:
            h.output(sim, {**dict(zip(columns, rows[-1])), "step": sim.steps})

    def record_due():
        """The rows whose output time has been reached (the state is held until the next step)."""
        nonlocal next_out
        while next_out < len(out_times) and out_steps[next_out] <= sim.steps:
            record(next_out)
            next_out += 1

    def reached(step_no):
        while pending and sim.evacuated >= pending[0][1]:
            times[pending.pop(0)[0]] = step_no * sim.dt

    traj = None  # every step's frame, streamed to the file a chunk at a time
    if out_dir is not None:
        traj = TrajectoryStream(Path(out_dir) / TRAJECTORY_NAME, grid=sim.grid, dt=sim.dt,
                                chunk_lines=trajectory_lines)
    try:
        if traj is not None:
            traj.add(0, *sim.trajectory_frame())
        for h in handlers:
            h.start(sim)
        reached(0)
        record_due()
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n_end, unit="step", desc="ca", leave=False, delay=2.0, disable=None)
        interrupted = False
        try:
            while sim.steps < n_end and sim.inside > 0:
                sim.step()
                if traj is not None:
                    traj.add(sim.steps, *sim.trajectory_frame())
                if bar is not None:
                    bar.update(1)
                if pending:
                    reached(sim.steps)
                record_due()
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if bar is not None:
                bar.close()
    finally:
        if traj is not None:  # the frames of the steps taken, also when a step or a handler failed
            traj.close()
    if not interrupted:
        while next_out < len(out_times):  # everybody has left: the empty state at the remaining output times
            record(next_out)
            next_out += 1
    wall = time.perf_counter() - wall0

    every = [np.array(c) for c in zip(*rows)]
    cols = every[: len(TIMESERIES_COLUMNS)]
    grid = sim.grid
    summary = {
        "model": "ca",
        "version": __version__,
        "scene": scene.source,
        "parameters": scene.to_dict(),
        "seed": sim.seed,
        "grid": {"nx": grid.nx, "ny": grid.ny, "h": grid.h,
                 "floor_cells": int(grid.floor.sum()), "exit_cells": int(grid.exit.sum())},
        "t": rows[-1][0],
        "steps": sim.steps,
        "dt": sim.dt,
        "wall_seconds": wall,
        "setup_seconds": setup,
        "initial_persons": sim.n0,
        "initial_mass": float(sim.n0),
        "continuum_persons": sim.continuum_persons,
        "inside": sim.inside,
        "evacuated": sim.evacuated,
        "max_density": float(cols[4].max()),
        "evacuation_times": times,
        "person_updates": sim.person_updates,
        "interrupted": interrupted,
        "trajectories": TRAJECTORY_NAME if out_dir is not None else None,
        "rules": {
            "output_times": "t: the output times (the continuum's); each row holds the state after the last step "
                            "at or before its t",
            "initial_crowd": "continuum_persons rounded half up to a whole person, placed by systematic sampling "
                             "with inclusion probabilities proportional to the groups' density",
            "static_field": "S = -D / cell (geodesic distance in cells)",
            "dynamic_field": "mean-field: deterministic diffusion (alpha) and decay (delta) of the bosons",
            "conflicts": "with probability friction nobody moves, else one uniformly chosen winner",
            "dt": "ca.dt" if scene.ca.dt is not None else "ca.cell / crowd.speed",
            "measure": "crossed_<name>: moves between cell centres across the line, +1 along its normal (right "
                       "of start -> end), -1 against it; persons_<name>: persons on the area's floor cells",
        },
    }
    if scn is not None:
        summary.update(scn.summary(sim, t=rows[-1][0]))
        summary["rules"].update(scn.rules(scene.ca))
    for h in handlers:
        h.finish(sim, summary)
    result = CAResult(t=cols[0], inside=cols[1].astype(int), evacuated=cols[2].astype(int),
                      congested_area=cols[3], max_density=cols[4], n0=sim.n0, steps=sim.steps, dt=sim.dt,
                      seed=sim.seed, evacuation_times=times, wall_seconds=wall,
                      person_updates=sim.person_updates, summary=summary, interrupted=interrupted,
                      measures={c: every[columns.index(c)] for c in measure_cols})
    if out_dir is not None:
        extra = {} if scn is None else {"population": scn.population_of_id, "population_names": np.array(scn.names)}
        result.out_dir = write_ca_outputs(out_dir, rows, frames, summary, cell=sim.h, columns=columns, **extra)
    if keep_frames:
        result.frames = frames
    if interrupted:
        raise KeyboardInterrupt
    return result


def write_ca_outputs(out_dir, rows, frames, summary, *, cell, columns=TIMESERIES_COLUMNS, **arrays):
    """Write ``timeseries.csv``, ``agents.npz`` and ``summary.json`` of a run into ``out_dir`` (atomically).

    ``rows``: tuples of ``columns`` (:data:`TIMESERIES_COLUMNS`, then ``evacuated_<population>`` in a
    scene with populations, then the measurement columns); ``frames``: ``(xy, ids)`` of every row;
    ``cell``: the lattice spacing; ``arrays``: more arrays for ``agents.npz`` (``population``: each
    person's population index, by id; ``population_names``). Returns ``out_dir`` as a path.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_table(out_dir / "timeseries.csv", columns, rows, style=TABLE)
    counts = np.array([len(xy) for xy, _ in frames], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    write_npz(out_dir / "agents.npz", t=np.array([r[0] for r in rows]), offsets=offsets,
              xy=np.concatenate([xy for xy, _ in frames]).reshape(-1, 2),
              id=np.concatenate([ids for _, ids in frames]).astype(np.int64), cell=np.float64(cell), **arrays)
    write_json(out_dir / "summary.json", summary)
    return out_dir


class TrajectoryStream:
    """``trajectories.txt`` written as the run goes, in PedPy's text format, one chunk of frames at a time.

    The header (the frame rate ``1 / dt`` and the unit, as :func:`pedpy.load_trajectory_from_txt`
    reads them) is written and flushed when the stream opens; :meth:`add` buffers one frame
    (frame = step, from 0), and once ``chunk_lines`` lines are buffered they are written and
    flushed, so a killed run leaves a file that PedPy reads, holding every frame up to its last
    chunk, and memory holds at most one chunk. Within a chunk the lines are sorted by person and
    frame (``id frame x y``; positions are cell centres in metres): a run of at most
    ``chunk_lines`` lines writes one chunk, the file of a whole run sorted that way; a longer one
    repeats the persons once per chunk. A person who steps into an exit is written at the exit
    cell in that step's frame, and not after.

    Parameters
    ----------
    path : str or Path
        Opened for writing (an older file is replaced from the start).
    grid : crowdfv.grid.Grid
        The automaton's lattice (``x0``, ``y0``, ``h``, ``nx``).
    dt : float
        The automaton's step (s).
    chunk_lines : int
        Lines buffered before they are written.

    Examples
    --------
    >>> import tempfile, pathlib, types
    >>> g = types.SimpleNamespace(x0=0.0, y0=0.0, h=0.4, nx=5)
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = pathlib.Path(d) / "t.txt"
    ...     with TrajectoryStream(p, grid=g, dt=0.32, chunk_lines=2) as s:
    ...         s.add(0, np.array([1, 0]), np.array([6, 0]))
    ...         s.add(1, np.array([1, 0]), np.array([7, 1]))
    ...         s.add(2, np.array([1]), np.array([8]))
    ...     print(p.read_text().split("\\n", 1)[1], end="")
    # framerate: 3.125
    # id frame x/m y/m
    0 0 0.200000 0.200000
    1 0 0.600000 0.600000
    0 1 0.600000 0.200000
    1 1 1.000000 0.600000
    1 2 1.400000 0.600000
    """

    def __init__(self, path, *, grid, dt, chunk_lines=TRAJECTORY_CHUNK_LINES):
        self.path = Path(path)
        self._grid = grid
        self._chunk_lines = int(chunk_lines)
        self._frames = []
        self._lines = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "w", encoding="utf-8", newline="\n")
        self._fh.write(f"# crowdfv {__version__}: the floor-field automaton, one frame per step (cell centres)\n"
                       f"# framerate: {1.0 / dt!r}\n"
                       "# id frame x/m y/m\n")
        self._fh.flush()

    def add(self, step, ids, cells):
        """Buffer frame ``step``: the persons ``ids`` at the flat lattice cells ``cells`` (copied)."""
        self._frames.append((int(step), np.array(ids, dtype=np.int64), np.array(cells)))
        self._lines += len(ids)
        if self._lines >= self._chunk_lines:
            self.flush()

    def flush(self):
        """Write the buffered frames (sorted by person, then frame) and flush the file."""
        if not self._frames:
            return
        g = self._grid
        frames, self._frames, self._lines = self._frames, [], 0
        steps = np.concatenate([np.full(len(ids), k, dtype=np.int64) for k, ids, _ in frames])
        ids = np.concatenate([ids for _, ids, _ in frames])
        cells = np.concatenate([c for _, _, c in frames])
        j, i = np.divmod(cells, g.nx)
        x, y = g.x0 + (i + 0.5) * g.h, g.y0 + (j + 0.5) * g.h
        order = np.lexsort((steps, ids))
        np.savetxt(self._fh, np.column_stack([ids[order], steps[order], x[order], y[order]]),
                   fmt=("%d", "%d", "%.6f", "%.6f"))
        self._fh.flush()

    def close(self):
        """Write what is buffered and close the file (again: nothing)."""
        if self._fh is not None:
            try:
                self.flush()
            finally:
                self._fh.close()
                self._fh = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_trajectories(path, frames, sim):
    """Write the trajectories of a whole run as PedPy's text format (:class:`TrajectoryStream`).

    ``frames``: ``(step, ids, flat cells)`` per step (frame = step, from 0).
    """
    with TrajectoryStream(path, grid=sim.grid, dt=sim.dt) as stream:
        for frame in frames:
            stream.add(*frame)


def _ensemble_run(task):
    """One run of :func:`run_ensemble`: ``task = (scene, out_dir, seed)`` (a picklable task for ``map_runs``)."""
    scene, out_dir, seed = task
    return run_ca(scene, out_dir=out_dir, seed=seed, keep_frames=False)


def run_ensemble(scene: Scene, *, runs: int, out_dir, seed: int | None = None,
                 progress: bool = False, handlers=(), map_runs=None) -> EnsembleResult:
    """``runs`` independent runs with seeds ``seed, seed + 1, ...`` (default from ``ca.seed``).

    Writes each run into ``out_dir/run-XXX/`` (as :func:`run_ca`), and in
    ``out_dir``:

    - ``ensemble.csv``: ``t, mean_evacuated, std_evacuated`` over the runs
      (sample standard deviation, ``ddof = 1``; 0 for a single run);
    - ``ensemble_times.csv``: ``run, seed, initial_persons, t50, t90, t99, t100``
      (the times of ``evacuation_times["50%"]`` ...; ``nan`` when not
      reached), the distribution of evacuation times;
    - ``summary.json``: parameters, seeds, and mean / std / min / max and the
      number of runs that reached each evacuation time.

    ``handlers`` (see :func:`run_ca`) follow the first run only.

    ``map_runs(fn, tasks)``, when given, runs the runs instead of the serial
    loop and returns their results in the order of ``tasks`` (e.g.
    :func:`crowdfv.sweep.ordered_map` on a Dask cluster whose workers can write
    ``out_dir``); it shows its own progress, and takes no ``handlers``. The
    runs and files are the same as the serial loop's (an interrupt then
    writes no ensemble files).

    Run ``k`` is reproduced on its own by ``--set ca.seed=<seed + k>``. On
    ``KeyboardInterrupt`` the files are written for the runs completed so
    far (``"interrupted": true``) and the interrupt is re-raised.
    """
    runs = int(runs)
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs}")
    base = int(scene.ca.seed if seed is None else seed)
    scene = scene.replace(ca__seed=base)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()
    seeds = [base + r for r in range(runs)]
    results = []
    if map_runs is not None:
        if handlers:
            raise ValueError("handlers follow a run in this process; they cannot be combined with map_runs")
        results = list(map_runs(_ensemble_run, [(scene, out_dir / f"run-{r:03d}", seeds[r]) for r in range(runs)]))
    it = range(runs) if map_runs is None else ()
    if progress and map_runs is None:
        from tqdm import tqdm

        it = tqdm(it, unit="run", desc="ca ensemble", leave=False, delay=2.0, disable=None)
    interrupted = False
    try:
        for r in it:
            results.append(run_ca(scene, out_dir=out_dir / f"run-{r:03d}", seed=seeds[r], keep_frames=False,
                                  handlers=handlers if r == 0 else ()))
    except KeyboardInterrupt:
        interrupted = True
        if not results:
            raise
    finally:
        if hasattr(it, "close"):
            it.close()
    t = results[0].t
    ev = np.array([res.evacuated for res in results], dtype=float)
    mean = ev.mean(axis=0)
    std = ev.std(axis=0, ddof=1) if len(results) > 1 else np.zeros_like(mean)
    write_table(out_dir / "ensemble.csv", ("t", "mean_evacuated", "std_evacuated"), zip(t, mean, std), style=TABLE)
    names = list(EVACUATION_FRACTIONS)
    write_table(out_dir / "ensemble_times.csv",
                ("run", "seed", "initial_persons", *(_TIME_COLUMNS[k] for k in names)),
                [(r, res.seed, res.n0, *(res.evacuation_times[k] for k in names)) for r, res in enumerate(results)],
                style=TABLE)
    stats = {}
    for k in names:
        vals = np.array([res.evacuation_times[k] for res in results if res.evacuation_times[k] is not None])
        stats[k] = {"reached": int(vals.size),
                    "mean": float(vals.mean()) if vals.size else None,
                    "std": float(vals.std(ddof=1)) if vals.size > 1 else (0.0 if vals.size else None),
                    "min": float(vals.min()) if vals.size else None,
                    "max": float(vals.max()) if vals.size else None}
    summary = {
        "model": "ca",
        "version": __version__,
        "scene": scene.source,
        "runs": len(results),
        "runs_requested": runs,
        "seeds": seeds[: len(results)],
        "parameters": scene.to_dict(),
        "dt": results[0].dt,
        "initial_persons": [res.n0 for res in results],
        "continuum_persons": results[0].summary["continuum_persons"],
        "evacuation_times": stats,
        "wall_seconds": time.perf_counter() - wall0,
        "std": "sample standard deviation (ddof = 1)",
        "interrupted": interrupted,
    }
    write_json(out_dir / "summary.json", summary)
    if interrupted:
        raise KeyboardInterrupt
    times = {k: [res.evacuation_times[k] for res in results] for k in names}
    return EnsembleResult(t=t, mean_evacuated=mean, std_evacuated=std, seeds=seeds, times=times,
                          runs=results, out_dir=out_dir)
