"""The convergence study (quick variant): observed orders and muscl against upwind."""

import math

import pytest

from crowdfv.verification.study import CASES, convergence_study


@pytest.fixture(scope="module")
def study():
    rows = convergence_study(quick=True)
    return {(r["case"], r["scheme"], r["study"], r["cells"], r["cfl"]): r for r in rows}


def _fine(study, case, scheme):
    n = CASES[case].quick_levels[-1]
    return study[(case, scheme, "h", n, 0.5)]


def test_orders_of_the_first_order_scheme(study):
    # evacuated mass about first order (NOTES: 8.9, 4.8, 2.4 % at 50, 100, 200 cells across)
    for case in ("annulus", "funnel"):
        o = _fine(study, case, "upwind")["order_evac"]
        assert 0.7 <= o <= 1.3, (case, o)
    # L1 of rho about 1/2 for step data (the smeared rear edge)
    for case in ("wall", "disk"):
        o = _fine(study, case, "upwind")["order_L1"]
        assert 0.35 <= o <= 0.75, (case, o)
    # the packed front about first order
    o = _fine(study, "disk", "upwind")["order_front"]
    assert 0.7 <= o <= 1.8, o
    o = _fine(study, "disk", "upwind")["order_W1"]
    assert 0.8 <= o <= 1.4, o


def test_errors_at_the_fine_grid_match_the_notes(study):
    ev = _fine(study, "annulus", "upwind")["evac"]
    assert 0.03 < ev < 0.055, ev  # NOTES: 4.8 % at 100 cells across


@pytest.mark.parametrize("case", list(CASES))
def test_muscl_beats_upwind_at_equal_h(study, case):
    up, mu = _fine(study, case, "upwind"), _fine(study, case, "muscl")
    compared = 0
    for m in ("L1", "evac", "W1"):
        if not math.isnan(up[m]):
            assert mu[m] < 0.8 * up[m], (case, m, mu[m], up[m])
            compared += 1
    assert compared >= 1


def test_time_refinement_changes_little_next_to_space_refinement(study):
    # at a fixed grid, halving dt changes the evacuated-mass error by far less than halving h
    case = CASES["annulus"]
    n = case.quick_levels[-1]
    e1 = study[("annulus", "muscl", "cfl", n, 1.0)]["evac"]
    e05 = study[("annulus", "muscl", "cfl", n, 0.5)]["evac"]
    coarse = study[("annulus", "muscl", "h", case.quick_levels[0], 0.5)]["evac"]
    assert abs(e1 - e05) < 0.2 * abs(coarse - e05)


def test_verify_command(tmp_path, capsys):
    from crowdfv.cli import main

    out = tmp_path / "rows.csv"
    assert main(["verify", "--quick", "--case", "corridor", "--scheme", "upwind", "--csv", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].split()[:3] == ["case", "scheme", "study"]
    assert (tmp_path / "rows.csv").read_text().startswith("case,scheme,study,cells")
    assert main(["verify", "--case", "nope"]) == 2
    assert "unknown case" in capsys.readouterr().err
