"""Fields and fronts streamed to netCDF: what is written, float32, a kill at any time, resume."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from crowdfv import load_scene
from crowdfv.output.netcdf import FieldsNetCDF, FrontsChunks, read_fields, read_fronts
from crowdfv.simulation import Simulation, simulate

ROOT = Path(__file__).resolve().parent.parent
ROOM = ROOT / "examples" / "room.toml"


class Keep:
    """A handler that keeps copies of what the streams must have written."""

    def start(self, sim):
        self.t, self.rho, self.p, self.fronts = [], [], [], []

    def output(self, sim, row):
        self.t.append(sim.t)
        self.rho.append(sim.rho.copy())
        self.p.append(sim.p.copy())
        self.fronts.append(sim.fronts())

    def finish(self, sim, summary):
        pass


@pytest.fixture(scope="module")
def streamed(tmp_path_factory):
    out = tmp_path_factory.mktemp("nc")
    scene = load_scene(ROOM, overrides=["domain.cell=0.25", "run.t_end=8"])
    keep = Keep()
    res = simulate(scene, handlers=[FieldsNetCDF(out / "fields.nc"), FieldsNetCDF(out / "f32.nc", dtype="float32"),
                                    FrontsChunks(out / "fronts"), keep])
    return out, scene, keep, res


def test_fields_hold_every_output_bit_for_bit_with_cf_metadata(streamed):
    import netCDF4

    out, scene, keep, res = streamed
    f = read_fields(out / "fields.nc")
    np.testing.assert_array_equal(f["t"], keep.t)
    np.testing.assert_array_equal(f["rho"], np.array(keep.rho))
    np.testing.assert_array_equal(f["p"], np.array(keep.p))
    g = res.simulation.grid
    np.testing.assert_array_equal(f["floor"], g.floor)
    np.testing.assert_array_equal(f["exit"], g.exit)
    np.testing.assert_array_equal(f["D"], res.simulation.D)
    assert json.loads(f["params_json"]) == scene.to_dict() and f["version"]
    with netCDF4.Dataset(out / "fields.nc") as ds:
        assert ds.Conventions.startswith("CF-") and ds["time"].units == "s" and ds["x"].units == "m"
        assert ds["rho"].dimensions == ("time", "y", "x") and ds["rho"].units == "m-2"
        assert ds.data_model == "NETCDF3_64BIT_DATA" and int(ds.records) == len(keep.t)


def test_compressed_fields_are_netcdf4_with_zlib(tmp_path):
    import netCDF4

    scene = load_scene(ROOM, overrides=["domain.cell=0.25", "run.t_end=3"])
    keep = Keep()
    simulate(scene, handlers=[FieldsNetCDF(tmp_path / "z.nc", compress=True), keep])
    f = read_fields(tmp_path / "z.nc")
    np.testing.assert_array_equal(f["rho"], np.array(keep.rho))
    with netCDF4.Dataset(tmp_path / "z.nc") as ds:
        assert ds.data_model == "NETCDF4" and ds["rho"].filters()["zlib"]
        assert ds["rho"].chunking() == [1, *keep.rho[0].shape]


def test_float32_halves_the_fields(streamed):
    out, _, keep, _ = streamed
    f = read_fields(out / "f32.nc")
    assert f["rho"].dtype == np.float32
    np.testing.assert_array_equal(f["rho"], np.array(keep.rho, dtype=np.float32))
    assert (out / "f32.nc").stat().st_size < 0.65 * (out / "fields.nc").stat().st_size


def test_fronts_hold_every_contour(streamed):
    from crowdfv.fronts import contour_length

    out, _, keep, _ = streamed
    fr = read_fronts(out / "fronts")
    np.testing.assert_array_equal(fr["t"], keep.t)
    for kind in ("packed", "edge"):
        contours = [(k, c) for k, f in enumerate(keep.fronts) for c in getattr(f, kind)]
        assert len(fr[f"{kind}_frame"]) == len(contours) and len(contours) > 0
        start = fr[f"{kind}_start"]
        for m, (k, c) in enumerate(contours):
            assert fr[f"{kind}_frame"][m] == k
            np.testing.assert_array_equal(fr[f"{kind}_xy"][start[m]:start[m + 1]], c)
            assert fr[f"{kind}_length"][m] == contour_length(c)
        np.testing.assert_array_equal(fr[f"{kind}_total_length"], [f.summary(kind)[0] for f in keep.fronts])


def test_xarray_opens_the_fields(streamed):
    xr = pytest.importorskip("xarray")
    out, _, keep, _ = streamed
    with xr.open_dataset(out / "fields.nc") as ds:
        np.testing.assert_array_equal(ds.rho.isel(time=-1).values, keep.rho[-1])
        assert float(ds.time[-1]) == keep.t[-1]


KILLED = """
import sys, time
from crowdfv import load_scene
from crowdfv.output.netcdf import FieldsNetCDF, FrontsChunks
from crowdfv.simulation import simulate
out = sys.argv[1]
scene = load_scene(sys.argv[2], overrides=["domain.cell=0.1", "run.t_end=200", "run.output_every=0.05",
                                           "run.stop_when_evacuated=false"])
simulate(scene, handlers=[FieldsNetCDF(out + "/fields.nc"), FrontsChunks(out + "/fronts")])
"""


@pytest.mark.parametrize("after", [1.5, 2.3, 3.1])
def test_a_run_killed_at_any_time_leaves_readable_files(tmp_path, after):
    """SIGKILL at some moment of the run: both files open and hold every record they say they hold."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    log = tmp_path / "stderr.txt"
    with open(log, "wb") as err:
        p = subprocess.Popen([sys.executable, "-c", KILLED, str(tmp_path), str(ROOM)], env=env,
                             stdout=subprocess.DEVNULL, stderr=err)
        try:
            deadline = time.monotonic() + 120
            while not (tmp_path / "fronts").exists() and time.monotonic() < deadline and p.poll() is None:
                time.sleep(0.05)
            time.sleep(after)
            assert p.poll() is None, log.read_text()
            p.send_signal(signal.SIGKILL)
        finally:
            p.kill()
            p.wait(timeout=30)
    f = read_fields(tmp_path / "fields.nc")
    fr = read_fronts(tmp_path / "fronts")
    n = len(f["t"])
    assert n >= 1 and f["rho"].shape[0] == n and np.all(np.isfinite(f["rho"]))
    np.testing.assert_allclose(f["t"], 0.05 * np.arange(n), rtol=0, atol=1e-9)
    assert abs(len(fr["t"]) - n) <= 1  # the two files are synced one after the other
    assert np.all(fr["packed_frame"] < len(fr["t"]))


def test_resume_continues_the_file_as_the_uninterrupted_run_wrote_it(tmp_path):
    scene = load_scene(ROOM, overrides=["domain.cell=0.25", "run.t_end=6", "run.output_every=0.5"])
    whole = FieldsNetCDF(tmp_path / "whole.nc"), FrontsChunks(tmp_path / "whole_fronts")
    simulate(scene, handlers=whole)
    # a run stopped after its 5th output, its handlers' states kept, then resumed with new handler objects
    first = FieldsNetCDF(tmp_path / "part.nc"), FrontsChunks(tmp_path / "part_fronts")
    sim = Simulation(scene)
    for h in first:
        h.start(sim)
    for t_out in np.arange(0.0, 2.51, 0.5):
        sim.advance_to(t_out)
        for h in first:
            h.output(sim, {})
    states = [h.state() for h in first]
    saved = sim.state()
    sim.advance_to(3.0)  # a killed run may write outputs beyond the checkpoint
    for h in first:
        h.output(sim, {})
        h.finish(sim, {})
    again = Simulation(scene)
    again.restore(saved)
    second = FieldsNetCDF(tmp_path / "part.nc"), FrontsChunks(tmp_path / "part_fronts")
    for h, st in zip(second, states):
        h.restore(again, st)
    for t_out in np.arange(3.0, 6.01, 0.5):
        again.advance_to(t_out)
        for h in second:
            h.output(again, {})
    for h in second:
        h.finish(again, {})
    a, b = read_fields(tmp_path / "whole.nc"), read_fields(tmp_path / "part.nc")
    for k in ("t", "rho", "p"):
        np.testing.assert_array_equal(a[k], b[k])
    fa, fb = read_fronts(tmp_path / "whole_fronts"), read_fronts(tmp_path / "part_fronts")
    for k in fa:
        if k not in ("params_json", "version"):
            np.testing.assert_array_equal(fa[k], fb[k], err_msg=k)


def test_resume_refuses_a_file_of_another_scene(tmp_path):
    from crowdfv.scene import SceneError

    scene = load_scene(ROOM, overrides=["domain.cell=0.25", "run.t_end=1"])
    h = FieldsNetCDF(tmp_path / "f.nc")
    simulate(scene, handlers=[h])
    other = Simulation(scene.replace(run__t_end=2.0))
    with pytest.raises(SceneError, match=r"f\.nc: .*another scene"):
        FieldsNetCDF(tmp_path / "f.nc").restore(other, {"records": 1})
    (tmp_path / "bad.nc").write_bytes(b"not netcdf")
    with pytest.raises(SceneError, match=r"bad\.nc: cannot reopen"):
        FieldsNetCDF(tmp_path / "bad.nc").restore(other, {"records": 1})
    with pytest.raises(SceneError, match=r"gone\.nc: missing"):
        FieldsNetCDF(tmp_path / "gone.nc").restore(other, {"records": 1})
