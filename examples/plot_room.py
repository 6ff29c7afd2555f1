"""Snapshots of a run: density, packed front and crowd edge (the README's picture).

    python examples/plot_room.py RESULTS_DIR [--out FIGURE.png] [--times 2 4 6 8]

RESULTS_DIR is the ``--out`` folder of ``crowdfv run`` (it reads fields.nc and fronts/).
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from crowdfv.output import read_fields, read_fronts  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("results", type=Path)
parser.add_argument("--out", type=Path, default=None, help="figure file (default RESULTS/snapshots.png)")
parser.add_argument("--times", type=float, nargs="+", default=[2.0, 4.0, 6.0, 8.0])
args = parser.parse_args()

f = read_fields(args.results / "fields.nc")
fr = read_fronts(args.results / "fronts")
h = float(f["h"])
x, y = f["x"], f["y"]
extent = [x.min() - h / 2, x.max() + h / 2, y.min() - h / 2, y.max() + h / 2]
rho_max = float(f["rho_max"])

fig, axes = plt.subplots(1, len(args.times), figsize=(3.2 * len(args.times), 3.4), constrained_layout=True)
for ax, t in zip(np.atleast_1d(axes), args.times):
    k = int(np.argmin(np.abs(f["t"] - t)))
    shown = np.ma.masked_where(f["wall"], f["rho"][k])
    im = ax.imshow(shown, origin="lower", extent=extent, vmin=0, vmax=rho_max, cmap="viridis")
    ax.contourf(x, y, f["wall"].astype(float), levels=[0.5, 1.5], colors="0.35")
    ax.contourf(x, y, f["exit"].astype(float), levels=[0.5, 1.5], colors="tab:red")
    for kind, colour in (("packed", "tab:orange"), ("edge", "white")):
        start, frames, xy = fr[f"{kind}_start"], fr[f"{kind}_frame"], fr[f"{kind}_xy"]
        for c in np.flatnonzero(frames == k):
            seg = xy[start[c]:start[c + 1]]
            ax.plot(seg[:, 0], seg[:, 1], color=colour, lw=1.0)
    ax.set_title(f"t = {f['t'][k]:.0f} s")
    ax.set_xticks([])
    ax.set_yticks([])
fig.colorbar(im, ax=axes, shrink=0.8, label="density (persons/m²)")
out = args.out or args.results / "snapshots.png"
fig.savefig(out, dpi=90)
print(out)
