"""Make the pictures of docs/recordings.md and the README's viewer screenshot.

    python docs/make_images.py [--out docs/img]

Runs ``crowdfv compare examples/room.toml --record ...`` into a temporary
folder, opens the recording in the headless Rerun viewer
(:mod:`crowdfv.screenshot`; needs Mesa's lavapipe) and writes

- ``compare-room.png``: the whole viewer at t = 4 s, downscaled (README);
- ``streaks-viewer.png``: the continuum's density around the pillar at
  t = 3.5 s, cropped from the viewer;
- ``streaks-profile.png``: the density and the distance D near the pillar,
  and the density across the streak at three cell sizes (matplotlib);

and prints the table of the streak's excess mass quoted in recordings.md.
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
ROOM = ROOT / "examples" / "room.toml"
T_README = 4.0
T_STREAK = 3.5
CELLS = (0.1, 0.05, 0.025)
#: where the streak is measured: columns x in (4.5, 4.9) m, the band y in (5.4, 5.7) m around the line y = 5.5 m
STRIP = (4.5, 4.9)
BAND = (5.4, 5.7)


def _png(img):
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def viewer_pictures(out):
    from PIL import Image

    from crowdfv.cli import main
    from crowdfv.screenshot import headless_viewer

    with tempfile.TemporaryDirectory() as d:
        rrd = Path(d) / "room.rrd"
        assert main(["compare", str(ROOM), "--out", str(Path(d) / "cmp"), "--record", str(rrd), "--quiet"]) == 0
        with headless_viewer(width=1600, height=1000) as v:
            v.open(rrd)
            time.sleep(6.0)                     # the viewer's start-up notices fade
            full = Image.open(io.BytesIO(v.screenshot(t=T_README))).convert("RGB")
        with headless_viewer(width=2400, height=1500) as v:
            v.open(rrd)
            views = v.views()
            time.sleep(6.0)
            cont = Image.open(io.BytesIO(v.screenshot(t=T_STREAK, view=views["Continuum: density (persons/m²)"])))
    small = full.resize((round(full.width * 0.75), round(full.height * 0.75)), Image.LANCZOS)
    (out / "compare-room.png").write_bytes(_png(small))
    # the scene's box is the dark purple of viridis(0): find it, crop x in [2.5, 8.7] m, y in [3.2, 6.8] m
    a = np.asarray(cont.convert("RGB")).astype(int)
    box = np.abs(a - np.array([68, 1, 84])).max(axis=-1) <= 3
    rows, cols = np.flatnonzero(box.any(axis=1)), np.flatnonzero(box.any(axis=0))
    top, bottom, left, right = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    ppm_x, ppm_y = (right - left) / 10.2, (bottom - top) / 10.0

    def px(x, y):
        return left + x * ppm_x, top + (10.0 - y) * ppm_y

    x0, y1 = px(2.5, 6.8)
    x1, y0 = px(8.7, 3.2)
    crop = cont.convert("RGB").crop((round(x0), round(y1), round(x1), round(y0)))
    (out / "streaks-viewer.png").write_bytes(_png(crop))


def streak_runs():
    from crowdfv.compare import compare_scene
    from crowdfv.simulation import Simulation

    runs = {}
    for cell in CELLS:
        scene, _ = compare_scene(ROOM, [f"domain.cell={cell}"])
        sim = Simulation(scene)
        sim.advance_to(T_STREAK)
        g = sim.grid
        runs[cell] = dict(rho=sim.rho.copy(), D=sim.D.copy(), x=g.x0 + (np.arange(g.nx) + 0.5) * g.h,
                          y=g.y0 + (np.arange(g.ny) + 0.5) * g.h, h=g.h, floor=g.floor)
    return runs


def streak_table(runs):
    """Per cell size: the peak over the band, the neighbours' level, and the excess mass per metre of streak."""
    out = []
    for cell, r in runs.items():
        cols = (r["x"] > STRIP[0]) & (r["x"] < STRIP[1])
        rows = (r["y"] > 5.0) & (r["y"] < 6.5)
        prof = r["rho"][np.ix_(rows, cols)].mean(axis=1)
        y = r["y"][rows]
        band = (y > BAND[0]) & (y < BAND[1])
        level = float(np.median(prof[(y > BAND[1]) & (y < BAND[1] + 0.3)]))
        excess = float(((prof[band] - level) * r["h"]).sum())
        out.append((cell, float(prof.max()), float(y[prof.argmax()]), level, excess))
    return out


def profile_figure(runs, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4.2), gridspec_kw={"width_ratios": [1.25, 1]})
    r = runs[CELLS[0]]
    rho = np.where(r["floor"], r["rho"], np.nan)
    ext = [r["x"][0] - r["h"] / 2, r["x"][-1] + r["h"] / 2, r["y"][0] - r["h"] / 2, r["y"][-1] + r["h"] / 2]
    im = ax.imshow(rho, origin="lower", extent=ext, cmap="viridis", vmin=0, vmax=6.25)
    D = np.where(r["floor"], r["D"], np.nan)
    ax.contour(r["x"], r["y"], D, levels=np.arange(0.5, 12, 0.5), colors="w", linewidths=0.4, alpha=0.6)
    ax.add_patch(plt.Rectangle((7.0, 4.5), 1.0, 1.0, color="0.35"))
    for yl in (4.5, 5.5):
        ax.plot([2.5, 10.0], [yl, yl], ls="--", lw=0.8, color="tab:red")
    ax.axvspan(*STRIP, color="w", alpha=0.12)
    ax.set_xlim(2.5, 10.2)
    ax.set_ylim(3.0, 7.0)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"density at t = {T_STREAK:g} s (h = {CELLS[0]:g} m), D every 0.5 m", fontsize=10)
    fig.colorbar(im, ax=ax, shrink=0.8, label="persons/m²")
    for cell, rr in runs.items():
        cols = (rr["x"] > STRIP[0]) & (rr["x"] < STRIP[1])
        rows = (rr["y"] > 5.0) & (rr["y"] < 6.5)
        bx.plot(rr["y"][rows], rr["rho"][np.ix_(rows, cols)].mean(axis=1), marker=".", ms=3, label=f"h = {cell:g} m")
    bx.axvline(5.5, ls="--", lw=0.8, color="tab:red")
    bx.set_xlabel("y (m)")
    bx.set_ylabel(f"density, mean over x in {STRIP} m")
    bx.set_title("across the streak: one cell wide, its mass O(h)", fontsize=10)
    bx.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "img")
    ap.add_argument("--no-viewer", action="store_true", help="only the matplotlib figure and the table")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    runs = streak_runs()
    profile_figure(runs, args.out / "streaks-profile.png")
    print(f"streak at x in {STRIP} m, t = {T_STREAK:g} s: cell (m), peak (persons/m^2) at y (m), "
          "neighbours' level, excess mass (persons per m of streak)")
    for cell, peak, y, level, excess in streak_table(runs):
        print(f"  {cell:6.3f}  {peak:5.2f} at {y:.3f}  {level:5.2f}  {excess:.3f}")
    if not args.no_viewer:
        viewer_pictures(args.out)
    for f in sorted(args.out.glob("*.png")):
        print(f"{f}: {f.stat().st_size / 1024:.0f} KiB", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
