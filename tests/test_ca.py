"""Tests of the floor-field cellular automaton baseline (baselines/ca.py)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from baselines.bench import ks_room_scene
from baselines.ca import (
    TIMESERIES_COLUMNS,
    CASimulation,
    _diffusion_operator,
    _links,
    ca_lattice,
    continuum_persons,
    crowd_size,
    inclusion_probabilities,
    initial_probability,
    neighbour_offsets,
    place_crowd,
    run_ca,
    run_ensemble,
)
from crowdfv.grid import build_grid
from crowdfv.scene import SceneError, parse_scene

H = 0.4


def room(*, door=1.2, density=1.4, t_end=60.0, output_every=1.0, speed=1.3, max_density=6.25, **ca):
    """10 m x 10 m room, a door of width ``door`` in the middle of the right wall."""
    groups = [{"rect": [0.0, 0.0, 9.6, 10.0], "density": density}] if density > 0 else []
    return parse_scene({
        "domain": {"bounds": [0, 0, 10, 10], "cell": H,
                   "wall": [{"rect": [9.6, 0.0, 10.0, 10.0]}],
                   "exit": [{"rect": [9.6, 5.0 - door / 2, 10.0, 5.0 + door / 2]}]},
        "crowd": {"max_density": max_density, "speed": speed, "group": groups},
        "run": {"t_end": t_end, "output_every": output_every},
        "ca": ca,
    })


def corridor(n_cells, *, rows=1, **ca):
    """A corridor of ``n_cells`` floor cells and one exit column at its right end."""
    L = (n_cells + 1) * H
    return parse_scene({
        "domain": {"bounds": [0, 0, L, rows * H], "cell": H, "exit": [{"rect": [L - H, 0.0, L, rows * H]}]},
        "crowd": {"max_density": 6.25, "speed": 1.25},
        "run": {"t_end": 100.0},
        "ca": ca,
    })


def one_person(scene, j=0, i=0):
    g = build_grid(scene, cell=scene.ca.cell)
    occ = np.zeros(g.shape, bool)
    occ[j, i] = True
    return occ


def read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


# ----------------------------------------------------------------------------
# Invariants
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("ca", [
    {"neighbourhood": "von_neumann"},
    {"neighbourhood": "moore", "friction": 0.5, "k_d": 2.0},
    # delta = 0: the dynamic field grows without bound and the log-weight path takes over
    {"neighbourhood": "moore", "k_d": 2.0, "delta": 0.0, "alpha": 0.1},
    # very large k_s: log-weights (linear weights would underflow)
    {"neighbourhood": "von_neumann", "k_s": 1000.0},
])
def test_exclusion_and_conservation(ca):
    scene = room(density=5.5, **ca)  # 88 % of the cells occupied
    sim = CASimulation(scene, seed=7)
    floor = sim.grid.floor
    n0 = sim.n0
    assert n0 > 400
    for _ in range(120):
        sim.step()
        occ = sim.occupancy
        cells = sim.cells()
        flat = cells[:, 0] * sim.grid.nx + cells[:, 1]
        assert np.unique(flat).size == flat.size == sim.inside      # never two persons in a cell
        assert occ.sum() == sim.inside
        assert occ[cells[:, 0], cells[:, 1]].all()
        assert not (occ & ~floor).any()                              # nobody on walls or exits
        assert sim.inside + sim.evacuated == n0                      # conservation
    assert sim.evacuated > 0


def test_same_seed_same_run_different_seed_different_run():
    scene = room(density=2.0, t_end=10.0, k_d=1.0, friction=0.2, neighbourhood="moore")
    a = run_ca(scene, seed=3)
    b = run_ca(scene, seed=3)
    c = run_ca(scene, seed=4)
    assert a.n0 == b.n0
    np.testing.assert_array_equal(a.evacuated, b.evacuated)
    for (xa, ia), (xb, ib) in zip(a.frames, b.frames):
        np.testing.assert_array_equal(xa, xb)
        np.testing.assert_array_equal(ia, ib)
    assert a.n0 != c.n0 or not np.array_equal(a.frames[0][0], c.frames[0][0])
    xa = np.concatenate([x for x, _ in a.frames[:5]])
    xc = np.concatenate([x for x, _ in c.frames[:5]])
    assert xa.shape != xc.shape or not np.array_equal(xa, xc)
    # the scene's seed is the default
    d = run_ca(scene.replace(ca__seed=3))
    np.testing.assert_array_equal(a.evacuated, d.evacuated)


def test_initial_persons_are_the_continuums_count_rounded_for_every_seed():
    scene = parse_scene({
        "domain": {"bounds": [0, 0, 10, 10], "cell": 0.1, "exit": [{"rect": [9.6, 4.4, 10.0, 5.6]}],
                   "wall": [{"rect": [3.0, 3.0, 3.5, 7.0]}]},
        "crowd": {"max_density": 6.25, "speed": 1.3, "group": [{"rect": [0, 0, 5.1, 10], "density": 1.03}]},
        "run": {"t_end": 60.0, "output_every": 1.0},
    })
    from crowdfv.simulation import Simulation

    m = Simulation(scene).initial_mass
    assert continuum_persons(scene) == pytest.approx(m, rel=1e-12)
    assert m == pytest.approx(1.03 * (5.1 * 10 - 0.5 * 4), rel=1e-9)   # density x floor area
    n = crowd_size(m)
    assert n == round(m) == 50
    grid, fine = ca_lattice(scene)
    p = initial_probability(scene, grid, fine)
    assert p.max() <= 1.0 and not p[~grid.floor].any()
    occ, placements = [], set()
    for seed in range(80):
        sim = CASimulation(scene, seed=seed)
        assert sim.n0 == n and sim.continuum_persons == pytest.approx(m, rel=1e-12)
        assert not (sim.occupancy & (p == 0)).any()
        occ.append(sim.occupancy)
        placements.add(sim.occupancy.tobytes())
    assert len(placements) == 80                                        # randomness is in where they stand
    # each cell is occupied with probability n p / sum(p): check it on the crowd's left and right halves
    pi = n * p / p.sum()
    mean = np.mean(occ, axis=0)
    for cols in (slice(0, 6), slice(6, 13)):
        want = pi[:, cols].sum()
        assert abs(mean[:, cols].sum() - want) < 4 * math.sqrt(want * (1 - want / n) / len(occ)) + 1e-9
    np.testing.assert_array_equal(CASimulation(scene, seed=5).occupancy, CASimulation(scene, seed=5).occupancy)


def test_place_crowd_takes_exactly_n_cells_with_the_given_probabilities():
    rng = np.random.default_rng(1)
    p = np.array([0.1, 0.9, 0.0, 0.5, 0.5, 1.0, 0.3, 0.7])
    n = 3
    pi = inclusion_probabilities(p, n)
    assert pi.sum() == pytest.approx(n) and pi.max() <= 1.0
    np.testing.assert_allclose(pi[[0, 1, 3, 4, 6, 7]] / p[[0, 1, 3, 4, 6, 7]], n / p.sum())
    draws = np.array([place_crowd(p, n, rng) for _ in range(4000)])
    assert (draws.sum(axis=1) == n).all() and not draws[:, 2].any()
    np.testing.assert_allclose(draws.mean(axis=0), pi, atol=4 * math.sqrt(0.25 / 4000))
    # probabilities above 1 are capped and the rest shared in proportion
    pi = inclusion_probabilities(np.array([0.1, 0.1, 1.0, 0.8]), 3)
    np.testing.assert_allclose(pi, [0.5, 0.5, 1.0, 1.0])
    with pytest.warns(UserWarning, match="do not fit"):
        assert place_crowd(np.array([0.5, 0.5, 0.0]), 3, rng).sum() == 2


def test_density_above_one_per_cell_is_clipped_with_a_warning():
    scene = room(density=8.0, max_density=8.0)
    with pytest.warns(UserWarning, match="one person per cell"):
        sim = CASimulation(scene, seed=0)
    assert sim.n0 == sim.grid.floor.sum()


def test_empty_crowd_warns_and_runs():
    with pytest.warns(UserWarning, match="empty"):
        res = run_ca(room(density=0.0, t_end=2.0))
    assert res.n0 == 0 and res.steps == 0
    assert res.evacuation_times == {"50%": 0.0, "90%": 0.0, "99%": 0.0, "100%": 0.0}


# ----------------------------------------------------------------------------
# Rules
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("neighbourhood", ["von_neumann", "moore"])
def test_free_flow_one_cell_per_step(neighbourhood):
    n = 20
    scene = corridor(n, rows=3, k_s=50.0, neighbourhood=neighbourhood)
    sim = CASimulation(scene, seed=0, initial=one_person(scene, j=1, i=0))
    assert sim.dt == pytest.approx(H / 1.25)                       # dt = cell / speed
    distance = (n - 0) * H                                           # cell centre to exit cell centre
    steps = 0
    while sim.inside:
        sim.step()
        steps += 1
        assert steps <= 2 * n
    assert steps == round(distance / H)
    assert sim.evacuated == 1
    res = run_ca(scene, initial=one_person(scene, j=1, i=0))
    assert res.evacuation_times["100%"] == pytest.approx(n * sim.dt)


def test_dt_from_speed_or_given():
    assert CASimulation(room(speed=1.3), seed=0).dt == pytest.approx(0.4 / 1.3)
    assert CASimulation(room(dt=0.25), seed=0).dt == 0.25
    assert CASimulation(room(speed=2.0, cell=0.5), seed=0).dt == pytest.approx(0.25)


def test_static_field_is_minus_distance_in_cells():
    scene = corridor(5)
    sim = CASimulation(scene, seed=0, initial=one_person(scene))
    np.testing.assert_allclose(sim.static_field[0, :5], -np.array([4.5, 3.5, 2.5, 1.5, 0.5]), atol=1e-9)


def test_wider_door_evacuates_faster():
    t_narrow = [run_ca(room(door=0.4, t_end=300.0), seed=s).evacuation_times["90%"] for s in range(3)]
    t_wide = [run_ca(room(door=2.0, t_end=300.0), seed=s).evacuation_times["90%"] for s in range(3)]
    assert None not in t_narrow + t_wide
    assert np.mean(t_wide) < 0.5 * np.mean(t_narrow)


@pytest.mark.parametrize("neighbourhood", ["von_neumann", "moore"])
def test_friction_lowers_outflow(neighbourhood):
    def outflow(mu):
        runs = [run_ca(room(door=1.2, t_end=15.0, friction=mu, neighbourhood=neighbourhood), seed=s) for s in range(3)]
        return np.mean([r.evacuated[-1] / r.t[-1] for r in runs])

    q = [outflow(mu) for mu in (0.0, 0.5, 0.9, 0.99)]     # persons / s over the first 15 s
    assert np.all(np.diff(q) < 0)
    assert q[2] < 0.8 * q[0]


def test_friction_one_blocks_every_conflict():
    # mu = 1: a conflict blocks everybody. Two persons at the diagonal neighbours of a one-cell door
    # (Moore) both choose the exit cell and never get out; a lone person does.
    scene = parse_scene({
        "domain": {"bounds": [0, 0, 2.4, 2.0], "cell": H, "wall": [{"rect": [2.0, 0.0, 2.4, 2.0]}],
                   "exit": [{"rect": [2.0, 0.8, 2.4, 1.2]}]},
        "crowd": {"max_density": 6.25}, "run": {"t_end": 10.0},
        "ca": {"k_s": 50.0, "friction": 1.0, "neighbourhood": "moore"},
    })
    g = build_grid(scene, cell=H)
    assert g.exit.sum() == 1 and g.exit[2, 5]
    occ = np.zeros(g.shape, bool)
    occ[1, 4] = occ[3, 4] = True
    sim = CASimulation(scene, seed=0, initial=occ)
    for _ in range(5):
        sim.step()
    assert sim.evacuated == 0 and sim.occupancy[1, 4] and sim.occupancy[3, 4]
    occ[3, 4] = False
    sim = CASimulation(scene, seed=0, initial=occ)
    sim.step()
    assert sim.evacuated == 1
    # mu = 0: one of the two leaves at once
    sim = CASimulation(scene.replace(ca__friction=0.0), seed=0, initial=occ | np.roll(occ, 2, axis=0))
    sim.step()
    assert sim.evacuated == 1


@pytest.mark.parametrize("k_s", [0.0, 1.0])
def test_transition_probabilities_follow_exp_k_s_S(k_s):
    # one walker in open space, the exit is the whole right side: S = -x / cell + const, so the
    # options stay : +x : -x : +y : -y have weights 1 : e^k_s : e^-k_s : 1 : 1
    scene = parse_scene({
        "domain": {"bounds": [0, 0, 24.4, 12.0], "cell": H, "exit": [{"rect": [24.0, 0.0, 24.4, 12.0]}]},
        "crowd": {"max_density": 6.25}, "run": {"t_end": 10.0}, "ca": {"k_s": k_s, "k_d": 0.0},
    })
    counts = {(0, 0): 0, (0, 1): 0, (0, -1): 0, (1, 0): 0, (-1, 0): 0}
    for seed in range(8):
        sim = CASimulation(scene, seed=seed, initial=one_person(scene, j=15, i=10))
        for _ in range(50):
            before = sim.cells()[0]
            sim.step()
            counts[tuple(int(v) for v in sim.cells()[0] - before)] += 1
    w = {(0, 0): 1.0, (0, 1): math.exp(k_s), (0, -1): math.exp(-k_s), (1, 0): 1.0, (-1, 0): 1.0}
    total, wsum = sum(counts.values()), sum(w.values())
    for move, c in counts.items():
        p = w[move] / wsum
        assert abs(c / total - p) < 4 * math.sqrt(p * (1 - p) / total), (move, counts)


def test_conflicts_blocked_with_probability_mu_else_uniform_winner():
    scene = parse_scene({
        "domain": {"bounds": [0, 0, 2.4, 2.0], "cell": H, "wall": [{"rect": [2.0, 0.0, 2.4, 2.0]}],
                   "exit": [{"rect": [2.0, 0.8, 2.4, 1.2]}]},
        "crowd": {"max_density": 6.25}, "run": {"t_end": 10.0},
        "ca": {"k_s": 50.0, "friction": 0.5, "neighbourhood": "moore", "k_d": 0.0},
    })
    g = build_grid(scene, cell=H)
    occ = np.zeros(g.shape, bool)
    occ[1, 4] = occ[3, 4] = True
    outcome = {"blocked": 0, "low": 0, "high": 0}
    n = 240
    for seed in range(n):
        sim = CASimulation(scene, seed=seed, initial=occ)
        sim.step()
        if sim.evacuated == 0:
            outcome["blocked"] += 1
        else:
            outcome["low" if sim.occupancy[3, 4] else "high"] += 1
    for key, p in (("blocked", 0.5), ("low", 0.25), ("high", 0.25)):
        assert abs(outcome[key] / n - p) < 4 * math.sqrt(p * (1 - p) / n), outcome


def test_moore_diagonal_needs_an_open_side():
    walk = np.array([[True, False], [False, True]])
    links = _links(walk, neighbour_offsets("moore"))
    k = neighbour_offsets("moore").index((1, 1))
    assert not links[k][0, 0]
    walk[0, 1] = True
    assert _links(walk, neighbour_offsets("moore"))[k][0, 0]


def test_dynamic_field_boson_diffusion_and_decay():
    # without decay the mean-field diffusion conserves the bosons: one per move
    scene = corridor(10, rows=3, k_s=50.0, alpha=0.3, delta=0.0)
    sim = CASimulation(scene, seed=0, initial=one_person(scene, j=1))
    for _ in range(3):
        sim.step()
    assert sim.dynamic_field.sum() == pytest.approx(3.0)
    assert sim.dynamic_field[1, 0] > 0                               # the trail starts at the first cell
    # with decay delta: deposit, then diffuse and decay each step
    scene = corridor(10, rows=3, k_s=50.0, alpha=0.3, delta=0.3)
    sim = CASimulation(scene, seed=0, initial=one_person(scene, j=1))
    total = 0.0
    for _ in range(3):
        sim.step()
        total = (total + 1.0) * 0.7
        assert sim.dynamic_field.sum() == pytest.approx(total)
    assert not sim.dynamic_field[~sim.grid.floor].any()


def test_diffusion_operator_is_symmetric_and_conservative():
    floor = np.ones((4, 5), bool)
    floor[1, 2] = False
    for nbh in ("von_neumann", "moore"):
        offs = neighbour_offsets(nbh)
        M = _diffusion_operator(floor, _links(floor, offs), offs, alpha=0.3, delta=0.0).toarray()
        np.testing.assert_allclose(M, M.T)
        np.testing.assert_allclose(M.sum(axis=0)[floor.ravel()], 1.0)
        assert not M[~floor.ravel()].any()


def test_congested_cells_are_packed_neighbourhoods():
    scene = corridor(6)
    occ = np.zeros((1, 7), bool)
    occ[0, :3] = True                  # packed: [0] (a wall behind it) and [1]; not [2]
    occ[0, 4:6] = True                 # packed: [5], in front of the exit (exits are not neighbours); not [4]
    sim = CASimulation(scene, seed=0, initial=occ)
    assert sim.congested_cells() == 3
    assert sim.congested_area() == pytest.approx(3 * H * H)
    assert sim.max_density() == pytest.approx(1 / (H * H))


def test_lattice_keeps_thin_walls_and_doors():
    # the geometry of examples/room.toml: a 0.2 m wall with a 1 m door, a box 10.2 m wide, a pillar
    scene = parse_scene({
        "domain": {"bounds": [0, 0, 10.2, 10], "cell": 0.1,
                   "wall": [{"rect": [10.0, 0, 10.2, 10]}, {"rect": [7.0, 4.5, 8.0, 5.5]}],
                   "exit": [{"rect": [10.0, 4.5, 10.2, 5.5]}]},
        "crowd": {"max_density": 5.0, "group": [{"rect": [0.5, 0.5, 5, 9.5], "density": 2.5}]},
        "run": {"t_end": 1.0},
    })
    grid, fine = ca_lattice(scene)
    assert (grid.nx, grid.ny) == (26, 25) and fine.h == pytest.approx(0.1)
    col = grid.nx - 1                                   # [10.0, 10.4]: the wall, cut by the door
    assert grid.exit[:, col].sum() == 3 and not grid.floor[:, col].any()
    assert grid.exit[11:14, col].all()                  # y in [4.4, 5.6]: 1 m rounded to 3 cells
    assert not grid.floor[11:14, 17:20].any()           # the pillar [7, 8] x [4.5, 5.5]
    assert grid.floor[:, : col].sum() == 25 * 25 - 9
    p = initial_probability(scene, grid, fine)
    assert p.sum() == pytest.approx(2.5 * 4.5 * 9.0)
    # a wall thinner than a CA cell that straddles two cells still blocks
    wall = parse_scene({
        "domain": {"bounds": [0, 0, 8, 4], "cell": 0.1, "wall": [{"rect": [3.9, 0.0, 4.1, 3.0]}],
                   "exit": [{"rect": [7.6, 0, 8, 4]}]},
        "run": {"t_end": 1.0},
    })
    g, _ = ca_lattice(wall)
    assert not g.floor[:7, 9:11].any() and g.floor[8:, 9:11].all()


def test_ca_lattice_errors_name_the_ca_cell():
    # the door is reached through a 0.1 m gap on the fine grid, which the 0.4 m lattice closes
    scene = parse_scene({
        "domain": {"bounds": [0, 0, 10, 10], "cell": 0.1, "wall": [{"rect": [9.2, 0, 9.5, 10]}],
                   "exit": [{"rect": [9.6, 0, 10, 10]}]},
        "run": {"t_end": 1.0},
    })
    msg = r"domain\.exit\[0\]: touches no floor cell on the CA lattice \(ca\.cell = 0\.4"
    with pytest.raises(SceneError, match=msg):
        CASimulation(scene)
    # the same with a door: the lattice is built, but the room cannot reach it
    door = parse_scene({
        "domain": {"bounds": [0, 0, 10, 10], "cell": 0.1, "wall": [{"rect": [9.2, 0, 9.5, 10]}],
                   "exit": [{"rect": [9.6, 4, 10, 6]}]},
        "run": {"t_end": 1.0},
    })
    with pytest.raises(SceneError, match=r"cannot reach any target.*\[on the CA lattice"):
        CASimulation(door)
    # errors of the sub-cell raster name the CA lattice too
    bad = parse_scene({"domain": {"bounds": [0, 0, 10, 10], "cell": 0.1, "wall": [{"rect": [0, 0, 10, 10]}],
                                  "exit": [{"rect": [9.6, 4, 10, 6]}]}, "run": {"t_end": 1.0}})
    with pytest.raises(SceneError, match="CA lattice"):
        CASimulation(bad)


def test_initial_must_be_on_floor():
    scene = corridor(3)
    with pytest.raises(ValueError, match="not floor"):
        CASimulation(scene, initial=np.ones((1, 4), bool))


# ----------------------------------------------------------------------------
# Outputs
# ----------------------------------------------------------------------------
def test_run_ca_outputs(tmp_path):
    scene = room(density=1.4, t_end=7.0, output_every=1.0, k_s=10.0)
    res = run_ca(scene, out_dir=tmp_path, seed=11)
    dt = res.dt
    header, ts = read_csv(tmp_path / "timeseries.csv")
    assert tuple(header) == TIMESERIES_COLUMNS
    t = ts[:, 0]
    want = np.arange(0, 8) * 1.0
    np.testing.assert_array_equal(t, want)                          # the continuum's output times
    assert np.all(ts[:, 1] + ts[:, 2] == res.n0)
    assert np.all(np.diff(ts[:, 2]) >= 0)
    assert np.all(ts[:, 3] >= 0) and np.all(ts[:, 3] <= ts[:, 1] * H * H + 1e-9)
    assert np.all(ts[:, 4][ts[:, 1] > 0] == pytest.approx(6.25))

    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["model"] == "ca"
    assert isinstance(summary["version"], str) and summary["version"]
    assert summary["seed"] == 11 and summary["parameters"]["ca"]["seed"] == 11
    assert summary["parameters"]["run"]["t_end"] == 7.0
    assert summary["initial_persons"] == res.n0 == crowd_size(summary["continuum_persons"])
    assert summary["continuum_persons"] == pytest.approx(1.4 * 9.6 * 10.0, rel=1e-9)   # density x floor area
    assert summary["steps"] == res.steps == math.floor(7.0 / dt + 1e-9)   # the last step at or before t_end
    assert summary["t"] == 7.0
    assert summary["wall_seconds"] > 0
    assert set(summary["evacuation_times"]) == {"50%", "90%", "99%", "100%"}
    assert summary["evacuation_times"]["100%"] is None              # 7 s is too short for 140 persons

    agents = np.load(tmp_path / "agents.npz")
    np.testing.assert_allclose(agents["t"], t)
    counts = np.diff(agents["offsets"])
    np.testing.assert_array_equal(counts, ts[:, 1])
    xy = agents["xy"]
    assert xy.shape == (counts.sum(), 2)
    assert np.all((xy > 0) & (xy < 10))
    first = agents["id"][: counts[0]]
    assert np.unique(first).size == counts[0]
    assert not list(tmp_path.glob(".*.tmp"))                       # atomic writes leave no temporaries


def test_run_ca_until_everybody_left_then_rows_continue(tmp_path):
    res = run_ca(room(density=0.5, t_end=60.0, output_every=5.0), out_dir=tmp_path, seed=0)
    assert res.evacuation_times["100%"] is not None
    assert res.steps * res.dt == pytest.approx(res.evacuation_times["100%"])
    assert res.t[-1] == 60.0 and res.inside[-1] == 0
    times = [res.evacuation_times[k] for k in ("50%", "90%", "99%", "100%")]
    assert times == sorted(times)


def test_run_ensemble(tmp_path):
    scene = room(density=1.0, t_end=6.0, output_every=2.0)
    ens = run_ensemble(scene, runs=3, out_dir=tmp_path, seed=20)
    assert ens.seeds == [20, 21, 22]
    header, table = read_csv(tmp_path / "ensemble.csv")
    assert header == ["t", "mean_evacuated", "std_evacuated"]
    evs = []
    for r in range(3):
        h, ts = read_csv(tmp_path / f"run-{r:03d}" / "timeseries.csv")
        evs.append(ts[:, 2])
        assert json.loads((tmp_path / f"run-{r:03d}" / "summary.json").read_text())["seed"] == 20 + r
    evs = np.array(evs)
    np.testing.assert_allclose(table[:, 1], evs.mean(axis=0))
    np.testing.assert_allclose(table[:, 2], evs.std(axis=0, ddof=1), atol=1e-8)
    assert table[:, 2].max() > 0                                     # independent runs differ
    header, times = read_csv(tmp_path / "ensemble_times.csv")
    assert header == ["run", "seed", "initial_persons", "t50", "t90", "t99", "t100"]
    np.testing.assert_array_equal(times[:, 1], [20, 21, 22])
    assert np.isnan(times[:, 6]).all()                              # nobody has t100 within 6 s
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["runs"] == 3 and summary["evacuation_times"]["100%"]["reached"] == 0
    assert summary["parameters"]["ca"]["seed"] == 20 and not summary["interrupted"]
    # run k of the ensemble is the single run with seed base + k
    single = run_ca(scene, seed=21)
    np.testing.assert_array_equal(single.evacuated, evs[1])


# ----------------------------------------------------------------------------
# Kirchner & Schadschneider (2002), Fig. 5a
# ----------------------------------------------------------------------------
@pytest.mark.slow
def test_kirchner_schadschneider_fig5a_evacuation_time_falls_then_levels_off():
    k_s_values = (0.5, 1.0, 2.0, 4.0, 10.0, 20.0)
    T = []
    for k_s in k_s_values:
        steps = []
        for seed in range(2):
            sim = CASimulation(ks_room_scene(k_s, k_d=0.0), seed=seed)
            n0 = sim.n0
            assert abs(n0 - 0.3 * 63 * 63) < 5 * math.sqrt(63 * 63 * 0.21)
            while sim.inside:
                sim.step()
            steps.append(sim.steps)
        T.append(np.mean(steps))
    T = np.array(T)
    assert np.all(np.diff(T[:4]) < 0)                                # falls as k_s grows ...
    assert T[0] > 1.5 * T[-1]
    assert abs(T[-2] - T[-1]) < 0.03 * T[-1]                         # ... then levels off
    assert 1.8 * n0 < T[-1] < 2.3 * n0                               # at the door's capacity, 1 person / 2 steps
