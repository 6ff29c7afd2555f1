"""``crowdfv compare`` (both models, one scene) and ``crowdfv plot`` (PNG figures)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import crowdfv
from crowdfv.cli import main
from crowdfv.output import read_timeseries

ROOT = Path(__file__).resolve().parent.parent
ROOM = ROOT / "examples" / "room.toml"
COARSE = ["--set", "domain.cell=0.25"]
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def ensemble(tmp_path_factory):
    """A comparison long enough for the 50 % and 90 % times, with a 3-run automaton ensemble."""
    out = tmp_path_factory.mktemp("cmp") / "out"
    assert main(["compare", str(ROOM), "--out", str(out), *COARSE, "--set", "run.t_end=30", "--runs", "3",
                 "--quiet"]) == 0
    return out


def test_compare_writes_both_models_and_the_comparison(ensemble):
    out = ensemble
    assert (out / "fv" / "fronts" / "000000.npz").is_file()
    for f in ("fv/timeseries.csv", "fv/fields.nc", "fv/summary.json", "ca/ensemble.csv",
              "ca/ensemble_times.csv", "ca/summary.json", "ca/run-000/agents.npz", "ca/run-002/timeseries.csv",
              "comparison.csv", "comparison.json"):
        assert (out / f).is_file(), f
    header = (out / "comparison.csv").read_text().splitlines()[0]
    assert header == "t,evacuated_fv,evacuated_ca_mean,evacuated_ca_std,difference"
    tab = read_timeseries(out / "comparison.csv")
    fv = read_timeseries(out / "fv" / "timeseries.csv")
    # the continuum stops once everyone is out; the table goes on at the output times to t_end
    # with the continuum's last count held, while the automaton still runs
    assert fv["t"][-1] < 30.0 and tab["t"][-1] == 30.0
    assert all(np.isclose(tab["t"], t, rtol=1e-9).any() for t in fv["t"])
    np.testing.assert_allclose(np.interp(fv["t"], tab["t"], tab["evacuated_fv"]), fv["evacuated"], rtol=1e-9)
    np.testing.assert_allclose(tab["evacuated_fv"][tab["t"] > fv["t"][-1] + 1e-6], fv["evacuated"][-1], rtol=1e-9)
    # 10 digits
    np.testing.assert_allclose(tab["difference"], tab["evacuated_fv"] - tab["evacuated_ca_mean"], atol=1e-6)
    ens = read_timeseries(out / "ca" / "ensemble.csv")
    np.testing.assert_allclose(tab["evacuated_ca_mean"], np.interp(tab["t"], ens["t"], ens["mean_evacuated"]),
                               rtol=1e-8)
    assert tab["evacuated_ca_std"].max() > 0                       # three seeds differ

    s = json.loads((out / "comparison.json").read_text())
    assert s["version"] == crowdfv.__version__
    fv_sum = json.loads((out / "fv" / "summary.json").read_text())
    assert fv_sum["parameters"]["crowd"]["max_density"] == pytest.approx(6.25)   # 1 / ca.cell^2
    assert s["parameters"]["rho_max"] == pytest.approx(6.25) and "ca.cell" in s["parameters"]["rho_max_source"]
    assert s["parameters"]["ca_speed"] == pytest.approx(s["parameters"]["speed"])
    for k in ("50%", "90%"):
        assert s["evacuation_times"]["fv"][k] == fv_sum["evacuation_times"][k] is not None
        st = s["ca_ensemble"]["evacuation_times"][k]
        assert st["reached"] == 3 and st["std"] > 0 and st["min"] <= st["mean"] <= st["max"]
        assert s["evacuation_times"]["ca"][k] == pytest.approx(st["mean"])
    times = read_timeseries(out / "ca" / "ensemble_times.csv")
    assert s["ca_ensemble"]["evacuation_times"]["50%"]["mean"] == pytest.approx(times["t50"].mean())
    assert s["ca_ensemble"]["seeds"] == [0, 1, 2]
    d = s["difference"]
    assert d["max_persons"] == pytest.approx(np.abs(tab["difference"]).max())
    assert d["l1_persons_seconds"] == pytest.approx(np.trapezoid(np.abs(tab["difference"]), tab["t"]))


def test_compare_keeps_an_explicit_max_density_and_records_nothing_by_default(tmp_path):
    out = tmp_path / "o"
    assert main(["compare", str(ROOM), "--out", str(out), *COARSE, "--set", "run.t_end=3",
                 "--set", "crowd.max_density=5", "--quiet"]) == 0
    s = json.loads((out / "comparison.json").read_text())
    assert s["parameters"]["rho_max"] == 5 and s["parameters"]["rho_max_source"] == "--set crowd.max_density"
    assert s["ca_ensemble"]["runs"] == 1 and s["ca_ensemble"]["evacuation_times"]["50%"]["std"] is None
    assert (out / "ca" / "agents.npz").is_file() and not list(tmp_path.rglob("*.rrd"))


@pytest.mark.parametrize("argv, words", [
    (["--runs", "0"], "positive integer"),
    (["--set", "crowd.max_densty=5"], "did you mean 'max_density'"),
    (["--record-every", "1"], "--record-every needs --record"),
    (["--set", "ca.cell=1.0"], "1 / ca.cell^2"),                  # rho_max 1 below the crowd's 2.5 persons/m^2
])
def test_compare_bad_input_is_one_line(tmp_path, capsys, argv, words):
    assert main(["compare", str(ROOM), "--out", str(tmp_path / "o"), *COARSE, *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and words in err, err


def _check_pngs(paths, names):
    assert [p.name for p in paths] == names
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG and len(data) > 5_000, p


def test_plot_a_compare_folder(ensemble, tmp_path, capsys):
    assert main(["plot", str(ensemble), "--out", str(tmp_path / "fig"), "--times", "0", "5", "10"]) == 0
    printed = [Path(line) for line in capsys.readouterr().out.split()]
    _check_pngs(printed, ["snapshots.png", "evacuation.png", "exit_flow.png"])
    assert all(p.parent == tmp_path / "fig" for p in printed)


def test_plot_a_run_folder_from_the_shell(tmp_path):
    out = tmp_path / "room"
    assert main(["run", str(ROOM), "--out", str(out), *COARSE, "--set", "run.t_end=6", "--quiet"]) == 0
    r = subprocess.run([sys.executable, "-m", "crowdfv", "plot", str(out)], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    _check_pngs([Path(p) for p in r.stdout.split()], ["snapshots.png", "evacuation.png", "exit_flow.png"])
    assert (out / "snapshots.png").is_file()                       # default: into the folder itself


def test_plot_an_automaton_folder(tmp_path, capsys):
    out = tmp_path / "ca"
    assert main(["run", str(ROOM), "--model", "ca", "--out", str(out), *COARSE, "--set", "run.t_end=6",
                 "--quiet"]) == 0
    assert main(["plot", str(out)]) == 0
    _check_pngs([Path(p) for p in capsys.readouterr().out.split()], ["snapshots.png", "evacuation.png",
                                                                     "exit_flow.png"])


def test_plot_bad_folder_is_one_line(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "no such folder" in err
    assert main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a crowdfv output folder" in err
    assert main(["plot", str(tmp_path), "--times", "-1"]) == 2
    assert "time >= 0" in capsys.readouterr().err
