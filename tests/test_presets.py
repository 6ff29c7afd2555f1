"""A preset named on the command line wins over the file's scheme, limiter, cfl and refine; an explicit --set
wins over it."""

import json
from pathlib import Path

import pytest

from crowdfv.cli import main
from crowdfv.scene import PRESETS, SceneError, load_scene

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SCENES = [EXAMPLES / "room.toml", EXAMPLES / "hall.toml", EXAMPLES / "validation" / "bottleneck.toml"]
#: coarse and short: only the parameters the run records are checked
SMALL = ["--set", "domain.cell=0.2", "--set", "run.t_end=0.2", "--set", "output.fields=false",
         "--set", "output.fronts=false", "--quiet"]


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.name)
def test_preset_balanced_on_the_command_line_takes_effect(tmp_path, path):
    assert load_scene(path).run.scheme == "upwind"  # the file's [run] says otherwise
    out = tmp_path / "o"
    assert main(["run", str(path), "--out", str(out), "--set", "run.preset=balanced", *SMALL]) == 0
    run = json.loads((out / "summary.json").read_text())["parameters"]["run"]
    assert (run["preset"], run["scheme"], run["limiter"], run["cfl"], run["refine"]) == ("balanced", "muscl", "mc",
                                                                                          1.0, 1)


def test_an_explicit_key_on_the_command_line_wins_over_the_preset_whatever_the_order():
    for overrides in (["run.preset=accurate", "run.cfl=0.4"], ["run.cfl=0.4", "run.preset=accurate"]):
        run = load_scene(EXAMPLES / "hall.toml", overrides=overrides).run
        assert (run.scheme, run.limiter, run.cfl, run.refine) == ("muscl", "mc", 0.4, PRESETS["accurate"]["refine"])


def test_a_preset_in_the_file_still_yields_to_the_file_keys(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[domain]\nbounds = [0, 0, 2, 1]\ncell = 0.25\n[[domain.exit]]\nrect = [1.75, 0, 2, 1]\n'
                 '[run]\nt_end = 1\npreset = "balanced"\ncfl = 0.5\n')
    run = load_scene(p).run
    assert (run.scheme, run.cfl) == ("muscl", 0.5)
    # the same preset given again on the command line wins over the file's cfl
    assert load_scene(p, overrides=["run.preset=balanced"]).run.cfl == PRESETS["balanced"]["cfl"]


def test_a_bad_preset_on_the_command_line_is_a_one_line_error():
    with pytest.raises(SceneError, match=r"run\.preset: must be one of .*did you mean 'balanced'"):
        load_scene(EXAMPLES / "room.toml", overrides=["run.preset=balance"])
