"""The office example: its DXF and GeoJSON give the same grid, and it runs (both models) on a coarse grid."""

import importlib.util
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ezdxf")

from crowdfv.grid import build_grid  # noqa: E402
from crowdfv.scene import load_scene  # noqa: E402
from crowdfv.simulation import simulate  # noqa: E402

OFFICE = Path(__file__).resolve().parents[1] / "examples" / "office"
ROOMS = ["office 1", "office 2", "office 3", "office 4", "office 5", "office 6", "corridor", "meeting 1",
         "meeting 2", "open plan"]


def load(path):
    return load_scene(path)  # the annotation layer is mapped to "ignore": no warning


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory):
    """make_office.py run afresh into a temporary folder, with the example's scene files beside."""
    out = tmp_path_factory.mktemp("office")
    spec = importlib.util.spec_from_file_location("make_office", OFFICE / "make_office.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(out)
    for name in ("office.toml", "office_geojson.toml"):
        shutil.copy(OFFICE / name, out / name)
    return out


@pytest.mark.parametrize("cell", [0.2, 0.35])
def test_the_dxf_and_the_geojson_give_the_same_grid(regenerated, cell):
    grids = []
    for folder in (regenerated, OFFICE):  # regenerated, and the files in the repository
        for name in ("office.toml", "office_geojson.toml"):
            s = load(folder / name)
            assert [n for n, _ in s.domain.rooms] == ROOMS
            assert [e.name for e in s.domain.all_exit] == ["stair A", "stair B"]
            grids.append(build_grid(s, cell=cell))
    for g in grids[1:]:
        np.testing.assert_array_equal(g.floor, grids[0].floor)
        np.testing.assert_array_equal(g.exit, grids[0].exit)
    g = grids[0]
    assert 0.75 * 40 * 20 < (g.floor.sum() + g.exit.sum()) * g.cell_area < 40 * 20  # less walls, desks, columns


def test_without_the_ignore_role_the_annotation_is_counted(regenerated):
    text = (regenerated / "office.toml").read_text().replace('ignore = ["A-ANNO"]', "")
    (regenerated / "unmapped.toml").write_text(text)
    with pytest.warns(UserWarning, match=r"office.dxf: layer 'A-ANNO': 2 entities ignored \(1 DIMENSION, 1 TEXT\)"):
        load_scene(regenerated / "unmapped.toml")


def test_the_office_runs_on_a_coarse_grid(tmp_path):
    s = load(OFFICE / "office.toml").replace(domain__cell=0.4, run__t_end=8.0, run__output_every=4.0)
    res = simulate(s, out_dir=tmp_path)
    ts = res.timeseries
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[-12:] == ["evacuated_stair A", "evacuated_stair B"] + [f"inside_{r}" for r in ROOMS]
    np.testing.assert_allclose(ts["evacuated_stair A"] + ts["evacuated_stair B"], ts["evacuated"], rtol=1e-12,
                               atol=1e-12)
    np.testing.assert_allclose(sum(ts[f"inside_{r}"] for r in ROOMS), ts["inside"], rtol=1e-12, atol=1e-9)
    assert ts["evacuated"][-1] > 0 and abs(res.summary["mass_error"]) < 1e-12
    assert res.summary["rooms"]["corridor"]["initial"] == 0.0


def test_the_automaton_runs_on_the_office(tmp_path):
    from baselines.ca import run_ca

    s = load(OFFICE / "office.toml").replace(run__t_end=6.0)
    r = run_ca(s, seed=0)
    assert r.summary["initial_persons"] > 150 and r.summary["evacuated"] > 0
