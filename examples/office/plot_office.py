"""The office run in one picture: the plan as rasterised, density snapshots, and the per-exit and per-room curves.

    python examples/office/plot_office.py RESULTS_DIR [--out FIGURE.png] [--times 5 12 20]

RESULTS_DIR is the ``--out`` folder of ``crowdfv run examples/office/office.toml`` (it reads
fields.nc, timeseries.csv and summary.json).
"""

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from crowdfv.output import read_fields, read_timeseries  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("results", type=Path)
parser.add_argument("--out", type=Path, default=None, help="figure file (default RESULTS/office.png)")
parser.add_argument("--times", type=float, nargs="+", default=[5.0, 12.0, 20.0])
args = parser.parse_args()

f = read_fields(args.results / "fields.nc")
ts = read_timeseries(args.results / "timeseries.csv")
summary = json.loads((args.results / "summary.json").read_text())
h = float(f["h"])
x, y = f["x"], f["y"]
extent = [x.min() - h / 2, x.max() + h / 2, y.min() - h / 2, y.max() + h / 2]
rho_max = float(f["rho_max"])

panels = 1 + len(args.times)
fig = plt.figure(figsize=(12, 2.9 * (panels + 1) / 2 + 1), constrained_layout=True)
grid = fig.add_gridspec((panels + 1) // 2 + 1, 2)
axes = [fig.add_subplot(grid[k // 2, k % 2]) for k in range(panels)]


def draw_plan(ax):
    ax.contourf(x, y, f["wall"].astype(float), levels=[0.5, 1.5], colors="0.3")
    ax.contourf(x, y, f["exit"].astype(float), levels=[0.5, 1.5], colors="tab:red")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_aspect("equal")


ax = axes[0]
ax.imshow(np.where(f["floor"], 1.0, np.nan), origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=4)
draw_plan(ax)
ax.set_title(f"the plan as rasterised (cell {h:g} m): floor, walls, exits")
im = None
for ax, t in zip(axes[1:], args.times):
    k = int(np.argmin(np.abs(f["t"] - t)))
    shown = np.ma.masked_where(~f["floor"], f["rho"][k])
    im = ax.imshow(shown, origin="lower", extent=extent, vmin=0, vmax=rho_max, cmap="viridis")
    draw_plan(ax)
    ax.set_title(f"density at t = {f['t'][k]:.0f} s")
if im is not None:
    fig.colorbar(im, ax=axes[1:], shrink=0.8, label="persons/m²")

ax = fig.add_subplot(grid[-1, 0])
for name in summary.get("exits", {}):
    ax.plot(ts["t"], ts[f"evacuated_{name}"], label=f"through {name} ({summary['exits'][name]['share']:.0%})")
ax.plot(ts["t"], ts["evacuated"], "k--", lw=1, label="all exits")
ax.set_xlabel("t (s)")
ax.set_ylabel("persons out")
ax.legend(fontsize=8)
ax = fig.add_subplot(grid[-1, 1])
for name in summary.get("rooms", {}):
    ax.plot(ts["t"], ts[f"inside_{name}"], label=name)
ax.set_xlabel("t (s)")
ax.set_ylabel("persons inside")
ax.legend(fontsize=7, ncol=2)
out = args.out or args.results / "office.png"
fig.savefig(out, dpi=80)
print(out)
