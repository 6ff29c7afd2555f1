"""The automaton's measurement lines and areas, and its trajectories as PedPy reads and measures them."""

from pathlib import Path

import numpy as np
import pedpy
import pytest
from pedpy.methods.method_utils import compute_crossing_frames

from baselines.ca import TIMESERIES_COLUMNS, TRAJECTORY_NAME, CASimulation, run_ca
from crowdfv.output import read_timeseries
from crowdfv.scene import SceneError, parse_scene


def corridor(line, *, neighbourhood="von_neumann", seed=3):
    """An 8 m corridor, 30 persons in its west end, the exit at its east end, a line across it."""
    return parse_scene({
        "domain": {"bounds": [0, 0, 8, 2], "cell": 0.2, "exit": [{"rect": [7.6, 0, 8, 2]}]},
        "crowd": {"max_density": 6.25, "speed": 1.3, "group": [{"rect": [0, 0, 3, 2], "density": 5.0}]},
        "measure": {"line": [{"name": "mid", "line": line}],
                    "area": [{"name": "west", "polygon": [[0, 0], line[0], line[1], [0, 2]]}]},
        "run": {"t_end": 12, "output_every": 0.5},
        "ca": {"seed": seed, "neighbourhood": neighbourhood}})


# lattice centres lie at 0.2 + 0.4 k: neither line passes through one
# with these seeds nobody crosses back (von Neumann) and somebody does (Moore, the slanted line)
@pytest.mark.parametrize("line,neighbourhood,back", [([[4.1, 0], [4.1, 2]], "von_neumann", False),
                                                     ([[4.1, 0], [4.5, 2]], "moore", True)])
def test_pedpy_reads_the_trajectories_and_counts_what_the_automaton_counts(tmp_path, line, neighbourhood, back):
    res = run_ca(corridor(line, neighbourhood=neighbourhood), out_dir=tmp_path)
    ts = read_timeseries(tmp_path / "timeseries.csv")
    assert list(ts)[:5] == list(TIMESERIES_COLUMNS) and list(ts)[5:] == ["flow_mid", "crossed_mid", "density_west",
                                                                         "persons_west"]
    assert res.n0 == 30 and ts["evacuated"][-1] == 30
    traj = pedpy.load_trajectory_from_txt(trajectory_file=Path(tmp_path / TRAJECTORY_NAME))
    assert traj.frame_rate == pytest.approx(1.0 / res.dt, rel=1e-15)
    mline = pedpy.MeasurementLine([tuple(line[0]), tuple(line[1])])
    nt, first = pedpy.compute_n_t(traj_data=traj, measurement_line=mline)
    events = compute_crossing_frames(traj_data=traj, measurement_line=mline)
    # the row at time t holds the state after the automaton's last step at or before t: that step's frame
    frames = np.minimum(np.floor(ts["t"] / res.dt + 1e-9).astype(int), nt["frame"].max())
    n_first = nt.set_index("frame")["cumulative_pedestrians"].loc[frames].to_numpy()
    # everybody starts west of the line and crosses it an odd number of times to get out: net crossings
    # up to a frame are the persons with an odd number of PedPy's crossing events so far
    net = np.array([int((events[events["frame"] <= f].groupby("id").size() % 2).sum()) for f in frames])
    np.testing.assert_array_equal(ts["crossed_mid"], net)
    assert n_first[-1] == ts["crossed_mid"][-1] == 30 and first["id"].nunique() == 30
    assert (len(events) > events["id"].nunique()) == back
    if not back:  # nobody crossed back: PedPy's N(t) (first passings) is the count at every row
        np.testing.assert_array_equal(ts["crossed_mid"], n_first)
    else:  # the signed count nets the crossings back: PedPy's first passings never fall behind it
        assert np.all(n_first >= ts["crossed_mid"])
    # the flow column is the count's rate between rows, the flow of PedPy's N(t)
    np.testing.assert_allclose(ts["flow_mid"][1:], np.diff(net) / np.diff(ts["t"]), rtol=1e-12)
    # the area west of the line holds who has not crossed it yet
    np.testing.assert_array_equal(ts["persons_west"], 30 - ts["crossed_mid"])
    h = res.summary["grid"]["h"]
    xc, yc = np.meshgrid(np.arange(0.5 * h, 7.6, h), np.arange(0.5 * h, 2, h))  # the floor's cell centres
    (x0, y0), (x1, y1) = line
    west = int(np.count_nonzero(xc < x0 + (x1 - x0) * (yc - y0) / (y1 - y0)))
    m = res.measures  # the columns at full precision (the CSV has 10 digits)
    np.testing.assert_allclose(m["density_west"], m["persons_west"] / (west * h * h), rtol=1e-14)


def test_the_state_carries_the_count_and_a_line_off_the_lattice_names_the_key():
    s = corridor([[4.1, 0], [4.1, 2]])
    a = CASimulation(s)
    for _ in range(10):
        a.step()
    b = CASimulation(s, seed=99)
    b.restore(a.state())
    for _ in range(10):
        a.step()
        b.step()
    assert b.line_crossed.tolist() == a.line_crossed.tolist() and a.line_crossed[0] > 0
    short = corridor([[4.1, 0.1], [4.2, 0.1]])
    with pytest.raises(SceneError, match=r"measure\.line\[0\]: 'mid' crosses no segment .* CA lattice"):
        CASimulation(short)


SCENE = """
[domain]
bounds = [0, 0, 8, 2]
cell = 0.2
exit = [{rect = [7.6, 0, 8, 2]}]
[crowd]
max_density = 6.25
speed = 1.3
group = [{rect = [0, 0, 3, 2], density = 5.0}]
[run]
t_end = 12
output_every = 0.5
[output]
fields = false
fronts = false
[[measure.line]]
name = "mid"
line = [[4.1, 0], [4.1, 2]]
[[measure.area]]
name = "west"
rect = [0, 0, 4.1, 2]
"""


def test_compare_and_plot_show_both_models_at_the_same_lines(tmp_path):
    from crowdfv.cli import main

    path = tmp_path / "corridor.toml"
    path.write_text(SCENE)
    out = tmp_path / "cmp"
    assert main(["compare", str(path), "--out", str(out), "--runs", "2", "--quiet"]) == 0
    header = (out / "comparison.csv").read_text().splitlines()[0].split(",")
    assert header[5:] == [f"{c}_{m}" for c in ("crossed_mid", "persons_west") for m in ("fv", "ca_mean", "ca_std")]
    tab = read_timeseries(out / "comparison.csv")
    fv = read_timeseries(out / "fv" / "timeseries.csv")
    runs = [read_timeseries(out / "ca" / f"run-{k:03d}" / "timeseries.csv") for k in range(2)]
    np.testing.assert_allclose(np.interp(fv["t"], tab["t"], tab["crossed_mid_fv"]), fv["crossed_mid"], rtol=1e-9)
    mean = 0.5 * (runs[0]["crossed_mid"] + runs[1]["crossed_mid"])
    np.testing.assert_allclose(tab["crossed_mid_ca_mean"], np.interp(tab["t"], runs[0]["t"], mean), rtol=1e-9)
    # both models: who crossed the line is no longer west of it
    np.testing.assert_allclose(tab["crossed_mid_fv"] + tab["persons_west_fv"], tab["persons_west_fv"][0], rtol=1e-8)
    np.testing.assert_allclose(tab["crossed_mid_ca_mean"] + tab["persons_west_ca_mean"], 30, rtol=1e-9)
    assert tab["crossed_mid_fv"][-1] > 25 and tab["crossed_mid_ca_mean"][-1] == 30
    assert (out / "ca" / "run-001" / TRAJECTORY_NAME).is_file()
    assert main(["plot", str(out)]) == 0
    assert (out / "lines.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_automaton_counts_lines_in_a_scene_with_populations(tmp_path):
    import csv

    from baselines.ca import run_ca
    from crowdfv.scene import parse_scene

    s = parse_scene({"domain": {"bounds": [0, 0, 6, 2], "cell": 0.2, "exit": [{"rect": [5.8, 0, 6, 2], "name": "E"}]},
                     "crowd": {"max_density": 5, "population": [{"name": "late", "start": [0, 2]}],
                               "group": [{"rect": [0, 0, 2, 2], "density": 2.0, "population": "late"}]},
                     "measure": {"line": [{"name": "mid", "line": [[4, 0], [4, 2]]}]},
                     "run": {"t_end": 30}})
    r = run_ca(s, out_dir=tmp_path)
    with open(tmp_path / "timeseries.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[-3:] == ["evacuated_late", "flow_mid", "crossed_mid"]
    assert r.n0 > 0 and float(rows[-1]["crossed_mid"]) == float(rows[-1]["evacuated_late"]) == r.n0
    assert r.measures["crossed_mid"][-1] == r.n0


def _old_file(frames, sim):
    """``trajectories.txt`` as the automaton wrote it at the end of a run, before it streamed (the reference)."""
    import io

    from crowdfv import __version__

    g = sim.grid
    steps = np.concatenate([np.full(len(ids), k, dtype=np.int64) for k, ids, _ in frames])
    ids = np.concatenate([ids for _, ids, _ in frames]).astype(np.int64)
    cells = np.concatenate([c for _, _, c in frames])
    j, i = np.divmod(cells, g.nx)
    x, y = g.x0 + (i + 0.5) * g.h, g.y0 + (j + 0.5) * g.h
    order = np.lexsort((steps, ids))
    fh = io.StringIO()
    fh.write(f"# crowdfv {__version__}: the floor-field automaton, one frame per step (cell centres)\n"
             f"# framerate: {1.0 / sim.dt!r}\n"
             "# id frame x/m y/m\n")
    np.savetxt(fh, np.column_stack([ids[order], steps[order], x[order], y[order]]), fmt=("%d", "%d", "%.6f", "%.6f"))
    return fh.getvalue()


def _frames_of_a_run(scene):
    """Every step's ``(step, ids, cells)`` of the automaton on ``scene``, stepped as :func:`run_ca` steps it."""
    sim = CASimulation(scene)
    frames = [(0, *sim.trajectory_frame())]
    n_end = sim.last_step_at(scene.run.t_end)
    while sim.steps < n_end and sim.inside > 0:
        sim.step()
        frames.append((sim.steps, *sim.trajectory_frame()))
    return sim, frames


def test_the_streamed_trajectories_are_the_whole_runs_file(tmp_path):
    scene = corridor([[4.1, 0], [4.1, 2]])
    sim, frames = _frames_of_a_run(scene)
    want = _old_file(frames, sim)
    run_ca(scene, out_dir=tmp_path)
    assert (tmp_path / TRAJECTORY_NAME).read_text() == want  # one chunk: the file the whole run wrote at its end
    # in chunks of a few frames: the same header, the same lines; within a chunk by person, then frame
    from baselines.ca import TrajectoryStream

    path = tmp_path / "chunked.txt"
    with TrajectoryStream(path, grid=sim.grid, dt=sim.dt, chunk_lines=100) as s:
        for f in frames:
            s.add(*f)
    got, ref = path.read_text().splitlines(), want.splitlines()
    assert got[:3] == ref[:3] and got != ref and sorted(got[3:]) == sorted(ref[3:])
    traj = pedpy.load_trajectory_from_txt(trajectory_file=path)
    whole = pedpy.load_trajectory_from_txt(trajectory_file=tmp_path / TRAJECTORY_NAME)
    a = traj.data.sort_values(["id", "frame"]).reset_index(drop=True)
    b = whole.data.sort_values(["id", "frame"]).reset_index(drop=True)
    assert a[["id", "frame", "x", "y"]].equals(b[["id", "frame", "x", "y"]])
    # each person's lines come in frame order, so PedPy counts the line as on the whole run's file
    mline = pedpy.MeasurementLine([(4.1, 0), (4.1, 2)])
    assert pedpy.compute_n_t(traj_data=traj, measurement_line=mline)[0].equals(
        pedpy.compute_n_t(traj_data=whole, measurement_line=mline)[0])


class _Fail:
    """A handler that fails at its ``at``-th output row (a run that dies half-way)."""

    def __init__(self, at):
        self.at, self.rows = at, 0

    def start(self, sim):
        pass

    def output(self, sim, row):
        self.rows += 1
        if self.rows == self.at:
            raise RuntimeError("killed")

    def finish(self, sim, summary):
        pass


def test_a_run_that_dies_leaves_the_trajectories_of_its_steps(tmp_path):
    scene = corridor([[4.1, 0], [4.1, 2]])
    sim, frames = _frames_of_a_run(scene)
    seen = []

    class Watch(_Fail):
        def output(self, sim, row):
            # what a kill at this moment would leave: the header, then whole chunks of frames
            text = (tmp_path / TRAJECTORY_NAME).read_text()
            seen.append((sim.steps, text))
            super().output(sim, row)

    with pytest.raises(RuntimeError, match="killed"):
        run_ca(scene, out_dir=tmp_path, handlers=[Watch(at=12)], trajectory_lines=50)
    # while the run went, the file on disk held every frame up to its last chunk, and PedPy read it
    later = [(k, t) for k, t in seen if len(t.splitlines()) > 3]
    assert len(later) >= 3 and len({t for _, t in later}) >= 3  # the file grew, chunk by chunk
    for k, text in later:
        lines = text.splitlines()
        fr = np.array([int(line.split()[1]) for line in lines[3:]])
        last = fr.max()
        assert last <= k and len(lines) - 3 == sum(len(ids) for s, ids, _ in frames if s <= last)
        assert sorted(lines[3:]) == sorted(_old_file(frames[:last + 1], sim).splitlines()[3:])
    path = tmp_path / "partial.txt"
    path.write_text(later[-1][1])
    assert pedpy.load_trajectory_from_txt(trajectory_file=path).data["frame"].max() == last
    # after the failure, the file holds every step taken, and is closed
    text = (tmp_path / TRAJECTORY_NAME).read_text()
    steps = seen[-1][0]
    assert sorted(text.splitlines()[3:]) == sorted(_old_file(frames[:steps + 1], sim).splitlines()[3:])
