"""Output files (crowdfv.output): one value formatter, atomic writes, the continuum's handlers."""

import dataclasses
import json
import math

import numpy as np
import pytest

import crowdfv
from crowdfv.output import (EXACT, REPORT, TABLE, TIMESERIES_COLUMNS, CSVStyle, FieldsNetCDF, FrontsChunks, SummaryJSON,
                            TimeseriesCSV, atomic_path, format_value, read_timeseries, standard_handlers, write_json,
                            read_fields, read_fronts, write_npz, write_table)
from crowdfv.scene import parse_scene


def _scene(**output):
    return parse_scene({
        "domain": {"bounds": [0, 0, 3, 1], "cell": 0.25, "exit": [{"rect": [2.75, 0, 3, 1]}]},
        "crowd": {"group": [{"rect": [0, 0, 1.5, 1], "density": 0.9}]},
        "run": {"t_end": 1.0, "output_every": 0.5}, "output": output})


def test_exact_cells_read_back_as_the_same_floats():
    rng = np.random.default_rng(0)
    values = np.concatenate([rng.normal(size=500) * 10.0 ** rng.integers(-300, 300, 500),
                             [0.0, -0.0, 1 / 3, 5e-324, np.finfo(float).max]])
    for v in values:
        assert float(format_value(v, EXACT)) == v
        assert float(format_value(np.float64(v), EXACT)) == v
    assert [format_value(v) for v in (7, np.int32(-2), True, math.inf, -math.inf)] == ["7", "-2", "1", "inf", "-inf"]
    assert format_value(math.nan) == "nan"


def test_styles_differ_only_where_they_say():
    assert format_value(1 / 3, TABLE) == "0.3333333333" and format_value(1 / 3, REPORT) == "0.3333333333"
    assert [format_value(None, s) for s in (EXACT, TABLE, REPORT)] == ["nan", "nan", ""]
    assert [format_value(True, s) for s in (TABLE, REPORT)] == ["1", "PASS"]
    assert format_value(np.bool_(False), REPORT) == "FAIL"
    assert [format_value(v, REPORT) for v in (math.inf, -math.inf, math.nan)] == ["nan"] * 3
    assert [format_value(v, TABLE) for v in (math.inf, -math.inf, math.nan)] == ["inf", "-inf", "nan"]
    assert format_value(12, REPORT) == "12" and format_value(2.0, TABLE) == "2"
    assert format_value("a, b", REPORT) == '"a, b"' and format_value("plain", TABLE) == "plain"
    custom = CSVStyle(digits=3, none="-", true="yes", false="no", nonfinite="?")
    assert [format_value(v, custom) for v in (math.pi, None, True, math.inf)] == ["3.14", "-", "yes", "?"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        custom.digits = 4


def test_write_table_with_comments_round_trips(tmp_path):
    p = tmp_path / "sub" / "t.csv"
    rows = [[0.0, 1, 0.1], [0.5, 2, 1e-17]]
    write_table(p, ("t", "n", "x"), rows, style=EXACT, comments=["one", "two"])
    lines = p.read_text(encoding="utf-8").split("\n")
    assert lines[:3] == ["# one", "# two", "t,n,x"] and lines[-1] == ""
    write_table(p, ("t", "n", "x"), rows, style=EXACT)
    data = read_timeseries(p)
    np.testing.assert_array_equal(data["x"], [0.1, 1e-17])
    assert list(data) == ["t", "n", "x"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "a.json"
    write_json(p, {"k": 1})
    with pytest.raises(ValueError):
        write_json(p, {"k": math.nan})  # NaN is refused unless asked for
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            with open(tmp, "w") as fh:
                fh.write("half")
            raise RuntimeError("killed")
    assert json.loads(p.read_text()) == {"k": 1}
    assert sorted(f.name for f in tmp_path.iterdir()) == ["a.json"]
    write_json(p, {"k": math.nan}, allow_nan=True)
    assert p.read_text() == '{\n  "k": NaN\n}\n'


def test_write_npz(tmp_path):
    write_npz(tmp_path / "a.npz", x=np.arange(4.0), s=np.array("text"))
    with np.load(tmp_path / "a.npz") as z:
        np.testing.assert_array_equal(z["x"], np.arange(4.0))
        assert str(z["s"]) == "text"


def test_standard_handlers_follow_the_output_table(tmp_path):
    kinds = lambda hs: [type(h) for h in hs]  # noqa: E731
    assert kinds(standard_handlers(tmp_path, _scene())) == [TimeseriesCSV, FieldsNetCDF, FrontsChunks, SummaryJSON]
    assert kinds(standard_handlers(tmp_path, _scene(fields=False, fronts=False))) == [TimeseriesCSV, SummaryJSON]


def test_the_handlers_write_what_the_run_returns(tmp_path):
    from crowdfv.simulation import Simulation

    scene = _scene()
    res = Simulation(scene).run(standard_handlers(tmp_path, scene))
    ts = read_timeseries(tmp_path / "timeseries.csv")
    assert tuple(ts) == TIMESERIES_COLUMNS
    for col in TIMESERIES_COLUMNS:
        np.testing.assert_array_equal(ts[col], res.timeseries[col])  # bit for bit
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["version"] == crowdfv.__version__ and summary["parameters"] == scene.to_dict()
    fields, fronts = read_fields(tmp_path / "fields.nc"), read_fronts(tmp_path / "fronts")
    for z in (fields, fronts):
        assert str(z["version"]) == crowdfv.__version__
        assert json.loads(str(z["params_json"])) == scene.to_dict()
        np.testing.assert_array_equal(z["t"], res.timeseries["t"])
    assert fields["rho"].shape == (len(res.timeseries["t"]), *res.simulation.grid.shape)
    np.testing.assert_array_equal(fields["rho"][-1], res.simulation.rho)
    for kind in ("packed", "edge"):
        start = fronts[f"{kind}_start"]
        assert start[0] == 0 and start[-1] == len(fronts[f"{kind}_xy"]) and np.all(np.diff(start) > 0)
        assert len(fronts[f"{kind}_total_length"]) == len(fronts["t"])


def test_timeseries_restore_keeps_the_rows_of_the_state(tmp_path):
    h = TimeseriesCSV(tmp_path / "ts.csv", columns=("t", "n"))
    h.start(None)
    for k in range(4):
        h.output(None, {"t": 0.5 * k, "n": k})
    state = {"rows": 2}
    h.finish(None, {})
    h2 = TimeseriesCSV(tmp_path / "ts.csv", columns=("t", "n"))
    h2.restore(None, state)
    h2.output(None, {"t": 9.0, "n": 9})
    h2.finish(None, {})
    assert (tmp_path / "ts.csv").read_bytes() == b"t,n\r\n0.0,0\r\n0.5,1\r\n9.0,9\r\n"
    other = TimeseriesCSV(tmp_path / "ts.csv", columns=("t", "m"))
    with pytest.raises(ValueError, match="not the time series"):
        other.restore(None, state)
