"""Scene files: parsing, defaults, overrides, floor plans, and one-line errors."""

import dataclasses

import numpy as np
import pytest

from crowdfv.grid import MAP_LEGEND, build_grid, initial_density
from crowdfv.scene import SceneError, apply_overrides, load_scene, parse_scene

BASE = """
[domain]
bounds = [0.0, 0.0, 4.0, 2.0]
cell = 0.25
[[domain.exit]]
rect = [3.75, 0.5, 4.0, 1.5]
[crowd]
[[crowd.group]]
rect = [0.0, 0.0, 2.0, 2.0]
density = 0.5
[run]
t_end = 1.0
"""


def write(tmp_path, text, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_defaults_and_resolved_parameters(tmp_path):
    s = load_scene(write(tmp_path, BASE))
    assert s.crowd.max_density == 1.0 and s.crowd.speed == 1.0
    # the defaults: the fast preset (crowdfv bench accuracy: cfl 1 is on the Pareto front), MC for muscl
    from crowdfv.scene import PRESETS

    assert (s.run.scheme, s.run.cfl, s.run.refine) == tuple(PRESETS["fast"][k] for k in ("scheme", "cfl", "refine"))
    assert s.run.limiter == PRESETS["balanced"]["limiter"] == "mc"
    assert s.run.output_every == 1.0 and s.run.stop_when_evacuated is True
    d = s.to_dict()
    assert d["domain"]["exit"] == [{"rect": [3.75, 0.5, 4.0, 1.5]}]
    assert d["crowd"]["group"] == [{"rect": [0.0, 0.0, 2.0, 2.0], "density": 0.5}]


def test_overrides_replace_values_and_lists(tmp_path):
    s = load_scene(write(tmp_path, BASE), overrides=[
        "domain.cell=0.125", "run.scheme=muscl", 'run.limiter="vanleer"',
        "domain.exit=[{rect=[3.875,0,4,2]}]"])
    assert s.domain.cell == 0.125 and s.run.scheme == "muscl" and s.run.limiter == "vanleer"
    assert len(s.domain.exit) == 1 and s.domain.exit[0].shape.y1 == 2.0


def test_cells_belong_to_shapes_by_their_centre_and_doors_cut_walls():
    s = parse_scene({"domain": {"bounds": [0, 0, 2, 1], "cell": 0.5,
                                "wall": [{"rect": [1.5, 0, 2, 1]}], "exit": [{"rect": [1.5, 0.5, 2, 1]}]},
                     "run": {"t_end": 1}})
    g = build_grid(s)
    assert g.exit.tolist() == [[False, False, False, False], [False, False, False, True]]
    assert g.floor.tolist() == [[True, True, True, False], [True, True, True, False]]


def test_groups_add_up_and_crowd_stays_on_the_floor():
    s = parse_scene({"domain": {"bounds": [0, 0, 2, 1], "cell": 0.5, "wall": [{"rect": [0, 0, 0.5, 0.5]}],
                                "exit": [{"rect": [1.5, 0, 2, 1]}]},
                     "crowd": {"group": [{"rect": [0, 0, 1, 1], "density": 0.3},
                                         {"disk": [0.75, 0.75, 0.3], "density": 0.4}]},
                     "run": {"t_end": 1}})
    g = build_grid(s)
    rho = initial_density(s, g)
    assert rho[0, 0] == 0.0  # wall
    assert rho[1, 1] == pytest.approx(0.7)  # both groups
    assert rho[0, 1] == pytest.approx(0.3)


def test_png_floor_plan(tmp_path):
    from PIL import Image

    img = np.zeros((4, 8, 3), np.uint8)
    img[...] = MAP_LEGEND["floor"]
    img[:, 0] = MAP_LEGEND["wall"]  # left wall
    img[1:3, 7] = MAP_LEGEND["exit"]  # door on the right
    img[0, 3] = MAP_LEGEND["wall"]  # top row (= highest y) has a wall pixel
    Image.fromarray(img).save(tmp_path / "plan.png")
    text = BASE.replace("cell = 0.25", 'cell = 0.5\nmap = "plan.png"').replace(
        "[[domain.exit]]\nrect = [3.75, 0.5, 4.0, 1.5]\n", "")
    s = load_scene(write(tmp_path, text))
    g = build_grid(s)
    assert g.shape == (4, 8)
    assert not g.floor[:, 0].any()
    assert g.exit[1:3, 7].all() and g.exit.sum() == 2
    assert not g.floor[3, 3] and g.floor[0, 3]  # image row 0 is the top of the plan


# ---------------------------------------------------------------------------
# bad input: one line naming the file and the key
# ---------------------------------------------------------------------------
BAD = [
    ("bounds = [0.0, 0.0, 4.0, 2.0]\ncell =", "", "TOML syntax error"),
    ("[domain]\nbounds = [0, 0, 4]\ncell = 0.25\n[run]\nt_end = 1", "domain.bounds", "4 numbers"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = -1\n[run]\nt_end = 1", "domain.cell", "> 0"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncel = 0.1\n[run]\nt_end = 1", "domain.cel", "did you mean 'cell'"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[runn]\nt_end = 1", "runn", "did you mean 'run'"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1", "run", "missing required section"),
    ("[domain]\nbounds = [0, 0, 4, 2]\n[run]\nt_end = 1", "domain.cell", "missing required key"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 'a'\n[run]\nt_end = 1", "domain.cell", "expected a number"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = nan\n[run]\nt_end = 1", "domain.cell", "finite"),
    ("[domain]\nbounds = [0, 0, 4, inf]\ncell = 0.1\n[run]\nt_end = 1", "domain.bounds[3]", "finite"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[[domain.wall]]\nsquare = [0, 0, 1, 1]\n[run]\nt_end = 1",
     "domain.wall[0].square", "unknown key (a shape is one of rect, disk, polygon)"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[[domain.wall]]\npolygon = [[0, 0], [1, 1]]\n[run]\nt_end = 1",
     "domain.wall[0].polygon", "at least 3 points"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[[domain.wall]]\npolygon = [[0, 0], [1, 1], [1, 0], [0, 1]]\n"
     "[run]\nt_end = 1", "domain.wall[0].polygon", "intersects itself"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[[domain.wall]]\nrect = [10, 10, 11, 11]\n[run]\nt_end = 1",
     "domain.wall[0]", "entirely outside"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[[crowd.group]]\nrect = [0, 0, 1, 1]\ndensity = -1\n"
     "[run]\nt_end = 1", "crowd.group[0].density", ">= 0"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[[crowd.group]]\nrect = [0, 0, 1, 1]\ndensity = 2\n"
     "[run]\nt_end = 1", "crowd.group[0].density", "exceeds crowd.max_density"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[run]\nt_end = 1\ncfl = 1.5", "run.cfl", "(0, 1]"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[run]\nt_end = 1\ncfl = 0", "run.cfl", "(0, 1]"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[run]\nt_end = 1\nscheme = 'weno'", "run.scheme", "one of"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[run]\nt_end = 1\n[output]\nfields = 1", "output.fields",
     "true or false"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[[domain.wall]]\npoint = [1, 1]\n[run]\nt_end = 1",
     "domain.wall[0].point", "only as desired.targets"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[[domain.wall]]\ndisk = [1, 1, 0]\n[run]\nt_end = 1",
     "domain.wall[0].disk", "radius must be > 0"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[run]\nt_end = = 1", "",
     "TOML syntax error: Invalid value (at line 5"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[[crowd.group]]\nrect = [0, 0, 1, 1]\n[run]\nt_end = 1",
     "crowd.group[0].density", "missing required key"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[[domain.exit]]\nrect = [0, 0, 'a', 1]\n[run]\nt_end = 1",
     "domain.exit[0].rect[2]", "expected a number"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[[domain.exit]]\nrect = [1, 1, 0, 2]\n[run]\nt_end = 1",
     "domain.exit[0].rect", "x0 < x1"),
    ("[domain]\nbounds = [4, 0, 0, 2]\ncell = 0.1\n[run]\nt_end = 1", "domain.bounds", "x0 < x1"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[run]\nt_end = -1", "run.t_end", ">= 0"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[run]\nt_end = 1\nlimiter = 'vanlear'", "run.limiter",
     "did you mean 'vanleer'"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[crowd]\nspeed = 0\n[run]\nt_end = 1", "crowd.speed", "> 0"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[crowd]\nmax_density = true\n[run]\nt_end = 1",
     "crowd.max_density", "expected a number, got boolean true"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[desired]\ntargets = [{point = [1]}]\n[run]\nt_end = 1",
     "desired.targets[0].point", "expected a point"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\nmap = 3\n[run]\nt_end = 1", "domain.map",
     "expected a file name"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[ca]\nneighbourhood = 'hex'\n[run]\nt_end = 1",
     "ca.neighbourhood", "one of"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[ca]\nseed = 1.5\n[run]\nt_end = 1", "ca.seed",
     "expected an integer"),
    ("[domain]\nbounds = [0, 0, 4, 2]\ncell = 0.1\n[[domain.wall]]\nrect = [0, 0, 1, 1]\ndisk = [1, 1, 1]\n"
     "[run]\nt_end = 1", "domain.wall[0]", "several shape keys"),
]


@pytest.mark.parametrize("text,key,what", BAD)
def test_bad_scene_files_give_one_line_errors(tmp_path, text, key, what):
    path = write(tmp_path, text)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: {key}") and what in msg, msg


GRID_BAD = [
    ({"exit": [{"rect": [3.9, 0.5, 4.0, 0.6]}]}, "domain.exit[0]", "covers no cell centre"),
    ({"exit": [{"rect": [0.0, 0.0, 0.25, 0.25]}], "wall": [{"rect": [0.25, 0, 0.5, 2]}, {"rect": [0, 0.25, 0.25, 2]}]},
     "domain.exit[0]", "touches no floor cell"),
]


@pytest.mark.parametrize("domain,key,what", GRID_BAD)
def test_bad_grids_give_one_line_errors(domain, key, what):
    s = parse_scene({"domain": {"bounds": [0, 0, 4, 2], "cell": 0.25, **domain}, "run": {"t_end": 1}})
    with pytest.raises(SceneError, match=what) as info:
        build_grid(s)
    assert info.value.key == key


def test_overlapping_groups_above_max_density_name_a_place():
    s = parse_scene({"domain": {"bounds": [0, 0, 4, 2], "cell": 0.25},
                     "crowd": {"group": [{"rect": [0, 0, 2, 2], "density": 0.6},
                                         {"rect": [1, 0, 3, 2], "density": 0.6}]},
                     "run": {"t_end": 1}})
    with pytest.raises(SceneError, match=r"add up to 1\.2 persons/m\^2 at \(1\.12 m, 0\.125 m\)"):
        initial_density(s, build_grid(s))


def test_empty_crowd_warns():
    s = parse_scene({"domain": {"bounds": [0, 0, 4, 2], "cell": 0.25}, "run": {"t_end": 1}})
    with pytest.warns(UserWarning, match="crowd is empty"):
        initial_density(s, build_grid(s))


@pytest.mark.parametrize("item,what", [
    ("run.cfll=0.5", "did you mean 'cfl'"),
    ("domian.cell=0.1", "did you mean 'domain'"),
    ("domain.cell", "KEY=VALUE"),
    ("domain.bounds=[0, 0,", "not a TOML value"),
])
def test_bad_overrides(item, what):
    with pytest.raises(SceneError, match=what):
        apply_overrides({}, [item], source="scene.toml")


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(SceneError, match="no such file"):
        load_scene(tmp_path / "nope.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "bin.toml")


def test_png_plan_with_colours_outside_the_legend(tmp_path):
    from PIL import Image

    img = np.full((2, 2, 3), 255, np.uint8)
    img[0, 1] = (0, 128, 0)
    Image.fromarray(img).save(tmp_path / "plan.png")
    s = load_scene(write(tmp_path, BASE.replace("cell = 0.25", 'cell = 0.25\nmap = "plan.png"')))
    with pytest.raises(SceneError, match=r"domain\.map: .*colour \(0, 128, 0\), outside the legend"):
        build_grid(s)
    s = load_scene(write(tmp_path, BASE.replace("cell = 0.25", 'cell = 0.25\nmap = "missing.png"')))
    with pytest.raises(SceneError, match="domain.map: no such file"):
        build_grid(s)
    (tmp_path / "notapng.png").write_text("hello")
    s = load_scene(write(tmp_path, BASE.replace("cell = 0.25", 'cell = 0.25\nmap = "notapng.png"')))
    with pytest.raises(SceneError, match="domain.map: cannot read the image"):
        build_grid(s)


def test_presets_set_scheme_limiter_and_cfl_unless_given():
    from crowdfv.scene import PRESETS

    base = {"domain": {"bounds": [0, 0, 1, 1], "cell": 0.5}}
    for name, p in PRESETS.items():
        s = parse_scene({**base, "run": {"t_end": 1, "preset": name}})
        assert (s.run.scheme, s.run.limiter, s.run.cfl, s.run.preset) == (p["scheme"], p["limiter"], p["cfl"], name)
    s = parse_scene({**base, "run": {"t_end": 1, "preset": "accurate", "cfl": 0.3}})
    assert s.run.cfl == 0.3 and s.run.scheme == PRESETS["accurate"]["scheme"]
    with pytest.raises(SceneError, match=r"run\.preset: must be one of .*did you mean 'fast'"):
        parse_scene({**base, "run": {"t_end": 1, "preset": "fats"}})


def test_refine_divides_the_cell_and_the_accurate_preset_halves_it():
    base = {"domain": {"bounds": [0, 0, 2, 1], "cell": 0.5, "exit": [{"rect": [1.5, 0, 2, 1]}]}}
    g = build_grid(parse_scene({**base, "run": {"t_end": 1, "preset": "accurate"}}))
    assert g.h == 0.25 and g.shape == (4, 8)
    g = build_grid(parse_scene({**base, "run": {"t_end": 1, "refine": 5}}))
    assert g.h == pytest.approx(0.1)
    with pytest.raises(SceneError, match=r"run\.refine: must be >= 1"):
        parse_scene({**base, "run": {"t_end": 1, "refine": 0}})


def test_every_schema_key_is_a_field_of_its_dataclass_and_takes_its_default():
    from crowdfv import scene as sc

    for name, cls in sc._CLASSES.items():
        fields = {f.name: f for f in dataclasses.fields(cls)}
        assert list(sc._SECTIONS[name]) == list(fields), name
        for key, f in fields.items():
            default = sc._spec(name, key)[2]
            assert default is sc._REQUIRED if f.default is dataclasses.MISSING else default == f.default
    minimal = parse_scene({"domain": {"bounds": [0, 0, 1, 1], "cell": 0.5}, "run": {"t_end": 1}})
    assert minimal.crowd == sc.Crowd() and minimal.ca == sc.CAParams() and minimal.output == sc.OutputParams()
    assert minimal.run == sc.RunParams(t_end=1.0)


def test_the_scene_names_exactly_the_limiters_of_the_transport():
    from crowdfv import transport as tr
    from crowdfv.scene import LIMITERS

    assert LIMITERS == tuple(tr.LIMITERS)
    assert all(tr.LIMITERS[name].__name__ == name for name in LIMITERS)
