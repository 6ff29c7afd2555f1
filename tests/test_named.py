"""Named exits and rooms: per-exit evacuated and per-room inside columns, shares and clearance times."""

import json

import numpy as np
import pytest

from crowdfv.output import read_timeseries
from crowdfv.scene import SceneError, parse_scene
from crowdfv.simulation import TIMESERIES_COLUMNS, simulate


def two_rooms(*, capacity=None, density=4.0):
    """Room 'west' (crowd) | a wall with a 1 m door | room 'east' with two exits, 'north' and 'south'."""
    cap = {} if capacity is None else {"capacity": capacity}
    return parse_scene({
        "domain": {"bounds": [0, 0, 6.2, 3], "cell": 0.1,
                   "floor": [{"rect": [0, 0, 3, 3], "name": "west"}, {"rect": [3, 0, 6.2, 3], "name": "east"}],
                   "wall": [{"rect": [2.9, 0, 3.1, 1]}, {"rect": [2.9, 2, 3.1, 3]}, {"rect": [6.0, 0, 6.2, 3]}],
                   "exit": [{"rect": [6.0, 2.2, 6.2, 2.8], "name": "north", **cap},
                            {"rect": [6.0, 0.2, 6.2, 0.8], "name": "south"},
                            {"rect": [6.0, 1.4, 6.2, 1.6]}]},  # an unnamed exit too
        "crowd": {"max_density": 5.0, "speed": 1.3, "group": [{"rect": [0.2, 0.2, 2.6, 2.8], "density": density}]},
        "run": {"t_end": 12.0, "cfl": 1.0, "output_every": 0.5},
        "output": {"fields": False, "fronts": False}})


@pytest.mark.parametrize("capacity", [None, 1.3])
def test_named_columns_add_up_and_summary_gives_shares_and_clearance(tmp_path, capacity):
    s = two_rooms(capacity=capacity)
    res = simulate(s, out_dir=tmp_path)
    ts = read_timeseries(tmp_path / "timeseries.csv")
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header == list(TIMESERIES_COLUMNS) + ["evacuated_north", "evacuated_south", "inside_west", "inside_east"]
    assert res.simulation.counters["pressure_steps"] > 0  # the pressure pushes people out too
    named_out = ts["evacuated_north"] + ts["evacuated_south"]
    assert np.all(np.diff(ts["evacuated_north"]) >= 0) and np.all(np.diff(ts["evacuated_south"]) >= 0)
    assert np.all(named_out <= ts["evacuated"] + 1e-12) and named_out[-1] > 0.25 * ts["evacuated"][-1]
    np.testing.assert_allclose(ts["inside_west"] + ts["inside_east"], ts["inside"], rtol=1e-12, atol=1e-12)
    summ = json.loads((tmp_path / "summary.json").read_text())
    shares = {k: v["share"] for k, v in summ["exits"].items()}
    assert set(shares) == {"north", "south"} and 0.25 < sum(shares.values()) < 1.0  # the unnamed door takes the rest
    if capacity is None:  # the two named doors lie symmetrically
        assert abs(shares["north"] - shares["south"]) < 0.02
    else:  # the capped door lets fewer through
        assert shares["north"] < shares["south"]
    rooms = summ["rooms"]
    assert rooms["west"]["initial"] == pytest.approx(4.0 * 2.4 * 2.6, rel=1e-9) and rooms["east"]["initial"] == 0.0
    if summ["evacuation_times"]["100%"] is not None:
        dt = res.simulation.dt_stable  # clearance is taken at the end of a step, the evacuation time interpolated
        last = summ["evacuation_times"]["100%"] + dt
        assert rooms["west"]["clearance_time"] < rooms["east"]["clearance_time"] <= last
        t = ts["t"]
        west_clear = t[ts["inside_west"] <= 1e-4 * ts["inside"][0]]
        assert west_clear[0] >= rooms["west"]["clearance_time"] - 1e-9


@pytest.mark.parametrize("capacity", [None, 1.3])
def test_the_split_of_the_outflow_adds_up_to_the_total(capacity):
    """Every exit named: the split of each step's outflow adds up to the total, to round-off."""
    s = two_rooms(capacity=capacity)
    unnamed = s.domain.exit[2].shape
    s2 = s.replace(domain__exit=s.domain.exit[:2] + (type(s.domain.exit[0])(unnamed, None, "middle"),))
    res = simulate(s2)
    ts = res.timeseries
    total = ts["evacuated_north"] + ts["evacuated_south"] + ts["evacuated_middle"]
    np.testing.assert_allclose(total, ts["evacuated"], rtol=1e-12, atol=1e-12)
    assert sum(v["share"] for v in res.summary["exits"].values()) == pytest.approx(1.0, rel=1e-12)


def test_scenes_without_names_keep_their_columns_and_summary(tmp_path):
    s = two_rooms()
    plain = s.replace(domain__exit=tuple(type(e)(e.shape, e.capacity) for e in s.domain.exit),
                      domain__floor=tuple(f.shape for f in s.domain.floor))
    res = simulate(plain, out_dir=tmp_path)
    assert (tmp_path / "timeseries.csv").read_text().splitlines()[0] == ",".join(TIMESERIES_COLUMNS)
    assert "exits" not in res.summary and "rooms" not in res.summary


def test_a_name_with_a_comma_is_refused():
    with pytest.raises(SceneError, match=r"domain.exit\[0\].name: 'a, b': a name is a column of timeseries.csv"):
        parse_scene({"domain": {"bounds": [0, 0, 1, 1], "cell": 0.1,
                                "exit": [{"rect": [0, 0, 1, 0.2], "name": "a, b"}]},
                     "run": {"t_end": 1}})


def test_a_resumed_run_continues_the_named_columns_exactly(tmp_path):
    """Resumed from a mid-run state passed through the data checkpoint's serialiser: the same named columns."""
    from crowdfv.checkpoint import flatten, unflatten
    from crowdfv.output import standard_handlers
    from crowdfv.simulation import Simulation

    s = two_rooms().replace(run__t_end=4.0)

    class Keep:
        def __init__(self):
            self.payloads = []

        def due(self):
            return True

        def save(self, sim, rows, handlers, *, wall_seconds):
            state = unflatten(*flatten(sim.state()))  # as a checkpoint file holds it
            self.payloads.append({"sim": state, "rows": [dict(r) for r in rows],
                                  "handlers": [h.state() if hasattr(h, "state") else None for h in handlers],
                                  "wall_seconds": wall_seconds})

        def done(self):
            pass

    keep = Keep()
    ref = Simulation(s).run(standard_handlers(tmp_path / "ref", s), checkpoint=keep)
    k = len(keep.payloads) // 2
    out = tmp_path / "resumed"
    out.mkdir()
    (out / "timeseries.csv").write_bytes((tmp_path / "ref" / "timeseries.csv").read_bytes())
    res = Simulation(s).run(standard_handlers(out, s), resume=keep.payloads[k])
    for col in ("evacuated_north", "evacuated_south", "inside_west", "inside_east"):
        np.testing.assert_array_equal(res.timeseries[col], ref.timeseries[col], err_msg=col)
    assert (out / "timeseries.csv").read_bytes() == (tmp_path / "ref" / "timeseries.csv").read_bytes()
    assert res.summary["rooms"] == ref.summary["rooms"] and res.summary["exits"] == ref.summary["exits"]
