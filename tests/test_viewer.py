"""What a user sees: a compare recording opened in the real Rerun viewer (headless), checked pixel by pixel.

Slow (a viewer process on a software renderer): run with ``python -m pytest -m slow tests/test_viewer.py``.
Skipped where the Vulkan software driver (Mesa's lavapipe) or the ``rerun`` viewer is missing.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from crowdfv.cli import main

ROOT = Path(__file__).resolve().parent.parent
ROOM = ROOT / "examples" / "room.toml"
T_SHOT = 4.0        # s: the crowd is congested in front of the door and the pillar

pytestmark = pytest.mark.slow


def _rgb(png):
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def count(img, rgb, tol=2):
    """Pixels within ``tol`` (per channel) of the colour ``rgb``."""
    return int((np.abs(img - np.array(rgb[:3])).max(axis=-1) <= tol).sum())


def viridis_pixels(img, *, lo=0.25, tol=6):
    """Pixels of the viridis colour map between ``lo`` and 1 (density above ``lo rho_max``)."""
    from matplotlib import colormaps

    lut = (colormaps["viridis"](np.linspace(lo, 1.0, 192))[:, :3] * 255).round().astype(int)
    flat = img.reshape(-1, 3)
    d = np.abs(flat[:, None, :] - lut[None, :, :]).max(axis=-1).min(axis=1)
    return int((d <= tol).sum())


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    from crowdfv.screenshot import headless_viewer, viewer_unavailable

    reason = viewer_unavailable()
    if reason is not None:
        pytest.skip(reason)
    d = tmp_path_factory.mktemp("viewer")
    rrd = d / "cmp.rrd"
    assert main(["compare", str(ROOM), "--out", str(d / "out"), "--record", str(rrd), "--quiet"]) == 0
    names = ("Continuum: density (persons/m²)", "Automaton: persons, density (persons/m²)", "Evacuated (persons)")
    with headless_viewer(width=1600, height=1000, log=d / "viewer.log") as v:
        v.open(rrd)
        views = v.views()
        full = _rgb(v.screenshot(t=T_SHOT))
        per_view = {name: _rgb(v.screenshot(view=views[name])) for name in names}
    return full, per_view


def _expected_pixels(img, area_m2, bounds=(10.2, 10.0)):
    """Pixels of ``area_m2`` square metres of the scene in a 2D view of ``img`` (scene fitted to ``bounds``)."""
    ppm = min(img.shape[1] / bounds[0], img.shape[0] / bounds[1])
    return area_m2 * ppm ** 2


@pytest.mark.parametrize("view, grid_of", [("Continuum: density (persons/m²)", "fv"),
                                           ("Automaton: persons, density (persons/m²)", "ca")])
def test_walls_grey_and_exits_red_at_full_strength_over_the_density(shots, view, grid_of):
    from baselines.ca import ca_lattice
    from crowdfv.compare import compare_scene
    from crowdfv.grid import build_grid
    from crowdfv.recording import EXIT_COLOUR, WALL_COLOUR

    _, per_view = shots
    img = per_view[view]
    scene, _ = compare_scene(ROOM)
    grid = build_grid(scene) if grid_of == "fv" else ca_lattice(scene)[0]
    walls = (grid.solid & ~grid.exit).sum() * grid.cell_area             # the view shows the whole lattice
    exits = grid.exit.sum() * grid.cell_area
    n_wall, n_exit = count(img, WALL_COLOUR), count(img, EXIT_COLOUR)
    # the exact colours, over most of their area: a blend with the density (the old 50 %) matches neither
    assert n_wall >= 0.5 * _expected_pixels(img, walls), (n_wall, _expected_pixels(img, walls))
    assert n_exit >= 0.5 * _expected_pixels(img, exits), (n_exit, _expected_pixels(img, exits))
    assert n_wall <= 1.5 * _expected_pixels(img, walls) and n_exit <= 1.5 * _expected_pixels(img, exits)
    # the density shows: viridis colours of the crowd, and the transparent floor did not turn black
    assert viridis_pixels(img) >= 0.02 * img.shape[0] * img.shape[1]
    assert count(img, (0, 0, 0), tol=3) < 0.01 * img.shape[0] * img.shape[1]


def test_continuum_packed_zone_and_both_curves_are_drawn(shots):
    from crowdfv.recording import CA_COLOUR, FV_COLOUR

    full, per_view = shots
    cont = per_view["Continuum: density (persons/m²)"]
    assert count(cont, (253, 231, 37), tol=6) > 500                      # viridis(1): packed at t = 4 s
    curves = per_view["Evacuated (persons)"]
    for colour in (FV_COLOUR, CA_COLOUR):
        assert count(curves, colour, tol=10) > 500, colour                # a curve, not only its legend dot
    # the whole window: both 2D panels above the curves, nothing black where the density should be
    assert full.shape[:2] == (1000, 1600)
    assert count(full, FV_COLOUR, tol=10) > 500 and count(full, CA_COLOUR, tol=10) > 500
