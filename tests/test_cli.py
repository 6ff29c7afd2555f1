"""The command line and the shipped examples, as a user runs them."""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from crowdfv.cli import main
from crowdfv.output import read_timeseries
from crowdfv.output import read_fields, read_fronts

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
CONTRACT = ["t", "inside", "evacuated", "congested_area", "max_density"]
#: commands and examples run from a folder outside the checkout, as a user runs them (from the
#: checkout's root, Python would find the source tree first and hide a broken installation)
ELSEWHERE = Path(tempfile.gettempdir())


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "crowdfv", *map(str, args)], capture_output=True, text=True,
                          cwd=ELSEWHERE, timeout=300)


def test_run_writes_the_documented_outputs(tmp_path):
    out = tmp_path / "room"
    r = run_cli("run", EXAMPLES / "room.toml", "--out", out, "--set", "domain.cell=0.2", "--set", "run.t_end=12",
                "--set", "run.scheme=muscl", "--quiet")
    assert r.returncode == 0, r.stderr
    ts = read_timeseries(out / "timeseries.csv")
    assert list(ts)[:5] == CONTRACT
    np.testing.assert_allclose(ts["t"], np.arange(13.0))
    assert np.all(np.abs(ts["inside"] + ts["evacuated"] - ts["inside"][0]) < 1e-10 * ts["inside"][0])
    assert ts["max_density"].max() <= 5.0 * (1 + 1e-9)
    assert ts["congested_area"].max() > 0

    s = json.loads((out / "summary.json").read_text())
    for key in ("parameters", "version", "steps", "wall_seconds", "mass_error", "max_density", "evacuation_times",
                "components"):
        assert key in s
    assert s["parameters"]["domain"]["cell"] == 0.2 and s["parameters"]["run"]["scheme"] == "muscl"
    assert set(s["evacuation_times"]) == {"50%", "90%", "99%", "100%"}
    assert s["components"]["lcp"] is True and s["components"]["exit_accounting"] is True

    f = read_fields(out / "fields.nc")
    for key in ("x", "y", "floor", "wall", "exit", "D", "t", "rho", "p"):
        assert key in f
    assert f["rho"].shape == (13, *f["x"].shape)
    assert str(f["version"]) == s["version"]
    np.testing.assert_allclose(f["rho"].sum(axis=(1, 2)) * 0.04, ts["inside"], rtol=1e-12)
    assert (f["p"] >= 0).all() and f["p"].max() > 0

    fr = read_fronts(out / "fronts")
    assert fr["packed_total_length"].max() > 0
    assert len(fr["packed_start"]) == len(fr["packed_length"]) + 1


def test_in_process_main_and_bad_input(tmp_path, capsys):
    assert main(["run", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and err.startswith("error: ") and "missing.toml" in err

    assert main(["run", str(EXAMPLES / "room.toml"), "--out", str(tmp_path / "o"), "--set", "run.cfl=2"]) == 2
    err = capsys.readouterr().err
    assert "run.cfl" in err and "(0, 1]" in err and err.count("\n") == 1

    assert main(["run", str(EXAMPLES / "room.toml"), "--out", str(tmp_path / "o"), "--set", "run.sheme=muscl"]) == 2
    assert "did you mean 'scheme'" in capsys.readouterr().err

    assert main(["run", str(EXAMPLES / "room.toml")]) == 2  # --out missing
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err

    assert main(["frobnicate"]) == 2
    assert main([]) == 2
    capsys.readouterr()


def test_bad_input_from_the_shell_is_one_line_and_status_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[domain]\nbounds = [0, 0, 4]\ncell = 0.1\n[run]\nt_end = 1\n")
    r = run_cli("run", bad, "--out", tmp_path / "o")
    assert r.returncode == 2
    assert r.stderr == f"error: {bad}: domain.bounds: expected [x0, y0, x1, y1] (4 numbers), got a list of 3\n"
    assert r.stdout == ""


@pytest.mark.parametrize("scene", sorted(p.name for p in EXAMPLES.glob("*.toml")))
def test_shipped_scenes_run_on_a_coarse_grid(scene, tmp_path):
    r = run_cli("run", EXAMPLES / scene, "--out", tmp_path / "o", "--set", "domain.cell=0.25",
                "--set", "run.t_end=5", "--quiet")
    assert r.returncode == 0, r.stderr
    ts = read_timeseries(tmp_path / "o" / "timeseries.csv")
    assert ts["t"][-1] == 5.0


def test_the_own_the_loop_example_runs():
    r = subprocess.run([sys.executable, str(EXAMPLES / "own_the_loop.py"), "--cell", "0.25", "--t-end", "6"],
                       capture_output=True, text=True, timeout=300, cwd=ELSEWHERE)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[0].split()[0] == "t" and len(lines) == 1 + 6 + 1
    assert float(lines[-1].split()[-1]) < 1e-12


def test_the_plot_example_writes_a_png(tmp_path):
    out = tmp_path / "room"
    r = run_cli("run", EXAMPLES / "room.toml", "--out", out, "--set", "domain.cell=0.25", "--set", "run.t_end=4",
                "--quiet")
    assert r.returncode == 0, r.stderr
    fig = tmp_path / "snap.png"
    r = subprocess.run([sys.executable, str(EXAMPLES / "plot_room.py"), str(out), "--out", str(fig),
                        "--times", "1", "3"], capture_output=True, text=True, timeout=300, cwd=ELSEWHERE)
    assert r.returncode == 0, r.stderr
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and fig.stat().st_size > 5000


def test_progress_bar_on_a_terminal_and_silence_off_it(tmp_path):
    import fcntl
    import os
    import pty
    import struct
    import termios

    args = ["-m", "crowdfv", "run", str(EXAMPLES / "room.toml"), "--out", str(tmp_path / "o"),
            "--set", "domain.cell=0.05", "--set", "run.t_end=12"]  # > 2 s of wall time
    # off a terminal: no bar, one final line
    r = subprocess.run([sys.executable, *args[:-3], "domain.cell=0.25"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stderr.count("\n") == 1 and "simulated" not in r.stderr
    # on a terminal (a pty with a size): the bar shows once the run has taken two seconds
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    p = subprocess.Popen([sys.executable, *args], stdin=slave, stdout=slave, stderr=slave, close_fds=True)
    os.close(slave)
    out = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:
            break
        if not chunk:
            break
        out += chunk
    assert p.wait(timeout=300) == 0
    assert b"s simulated" in out


def test_the_ca_model_from_the_command_line(tmp_path):
    r = run_cli("run", EXAMPLES / "room.toml", "--model", "ca", "--out", tmp_path / "ca", "--set", "ca.seed=3")
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("\n") == 1 and "CA seed 3" in r.stderr
    ts = read_timeseries(tmp_path / "ca" / "timeseries.csv")
    assert list(ts)[:5] == CONTRACT
    s = json.loads((tmp_path / "ca" / "summary.json").read_text())
    assert s["model"] == "ca" and s["seed"] == 3
    r = run_cli("run", EXAMPLES / "room.toml", "--model", "ca", "--runs", "4", "--out", tmp_path / "ens")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "ens" / "ensemble.csv").exists() and (tmp_path / "ens" / "ensemble_times.csv").exists()
    r = run_cli("run", EXAMPLES / "room.toml", "--runs", "4", "--out", tmp_path / "x")
    assert r.returncode == 2 and "--runs needs --model ca" in r.stderr


def test_bench_step_command_runs_on_a_small_hall(capsys):
    assert main(["bench", "step", "--n", "40", "--steps", "2"]) == 0
    out = capsys.readouterr().out
    assert "ratio crowdfv / naive" in out and "naive (cold active set, SuperLU)" in out


def test_bench_step_times_the_naive_solver_it_names():
    """The naive row really is the cold active set (it once ran the package's solver twice: the
    solvers were set on the simulation, not on the projector that solves the LCP)."""
    from crowdfv.bench.step import bench_step

    rows = bench_step(n=60, steps=3, out=lambda *a: None)
    (_, _, _, _, warm_its), (_, _, _, _, cold_its) = rows
    assert cold_its > warm_its  # a cold start needs more active-set iterations than a warm one


def test_bench_perf_command_at_a_small_size(capsys):
    from crowdfv.bench.perf import bench_perf

    rows = bench_perf(sizes=(64,), steps=2, out=print)
    out = capsys.readouterr().out
    assert "yard ms" in out and "muscl transport / upwind transport" in out and "kernel against kernel" in out
    for r in rows:
        assert r["packed_percent"] > 5 and r["active_set_its"] >= 1 and r["peak_rss_mb"] > 0
        assert r["kernel_ms"] > 0 and r["upwind_kernel_ms"] > 0
