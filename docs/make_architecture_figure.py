"""Draw docs/architecture.png: the data flow of one run and of one step, and the layers.

Run from the repository's root (or anywhere)::

    python docs/make_architecture_figure.py                # writes docs/architecture.png
    python docs/make_architecture_figure.py --out fig.png

The picture is drawn from the tables below (boxes, arrows, layers), not from the code: when the
layout in docs/architecture.md changes, change these tables with it and rerun the script.
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

DEFAULT_OUT = Path(__file__).resolve().parent / "architecture.png"

# The data flow: (key, column, row, title, module, colour). Columns and rows are in box units.
ONCE = "#dbe9f6"  # built once per run
STEP = "#fde2c8"  # every step
OUTPUT = "#d9f0d3"  # at output times
BOXES = [
    ("scene", 0, 3, "scene", "TOML -> frozen Scene\ncrowdfv.scene, shapes", ONCE),
    ("grid", 0, 2, "grid and masks", "floor, wall, exit, open faces\ncrowdfv.grid", ONCE),
    ("desired", 0, 1, "desired velocity", "geodesic D, face velocity U\ncrowdfv.desired", ONCE),
    ("transport", 1, 1, "transport step", "rho* = rho - dt div F(rho, U)\ncrowdfv.transport", STEP),
    ("project", 1, 2, "congestion projection", "the LCP on a working set: p\n"
     "crowdfv.congestion.projection", STEP),
    ("state", 1, 3, "Simulation state", "rho, p, t, bounds, exits' account\ncrowdfv.simulation", STEP),
    ("run", 2, 3, "controller", "loop, output cadence, Result\ncrowdfv.run, checkpoint", OUTPUT),
    ("fronts", 2, 2, "fronts", "packed front, crowd edge\ncrowdfv.fronts", OUTPUT),
    ("output", 2, 1, "outputs / recording", "csv, npz, json files; Rerun .rrd\n"
     "crowdfv.output, recording", OUTPUT),
]
# (from, to, label); boxes in one column are joined vertically, "next step" loops back on the right.
ARROWS = [
    ("scene", "grid", ""),
    ("grid", "desired", ""),
    ("desired", "transport", "U"),
    ("transport", "project", "rho*"),
    ("project", "state", "rho^{n+1}, p"),
    ("state", "transport", "next step"),
    ("state", "run", "step info"),
    ("run", "fronts", "rho"),
    ("fronts", "output", ""),
]

# The layers, bottom to top: (title, modules). A layer imports only from the layers below it.
LAYERS = [
    ("core", "scene shapes grid desired fronts transport/ congestion/ simulation run checkpoint output/"),
    ("baselines", "baselines.ca: the automaton (imports only the core)"),
    ("applications", "compare plot recording verification/ validation/ bench/ commands/ cli"),
]

BOX_W, BOX_H = 2.9, 0.8
COL_X = [0.0, 3.9, 7.8]


def _centre(col, row):
    return COL_X[col] + BOX_W / 2, row * 1.1 + BOX_H / 2


def draw(ax):
    """Draw the boxes, arrows and layers on ``ax`` (a matplotlib Axes); returns ``ax``."""
    where = {}
    for key, col, row, title, module, colour in BOXES:
        x, y = COL_X[col], row * 1.1
        ax.add_patch(FancyBboxPatch((x, y), BOX_W, BOX_H, boxstyle="round,pad=0.04", fc=colour, ec="0.3"))
        ax.text(x + BOX_W / 2, y + BOX_H - 0.17, title, ha="center", va="center", fontsize=9, weight="bold")
        ax.text(x + BOX_W / 2, y + 0.3, module, ha="center", va="center", fontsize=6.5, family="monospace")
        where[key] = (col, row)
    for a, b, label in ARROWS:
        (ca, ra), (cb, rb) = where[a], where[b]
        xa, ya = _centre(ca, ra)
        xb, yb = _centre(cb, rb)
        rad = 0.0
        if ca != cb:  # to the next column
            start, end = (xa + BOX_W / 2, ya), (xb - BOX_W / 2, yb)
            where_label = ((start[0] + end[0]) / 2 - 0.25, ya + 0.08)
        elif abs(ra - rb) == 1:  # to the neighbour in the column
            sign = 1 if rb > ra else -1
            start, end = (xa, ya + sign * BOX_H / 2), (xb, yb - sign * BOX_H / 2)
            where_label = (xa + 0.08, (start[1] + end[1]) / 2 - 0.04)
        else:  # back down the column, round its right side
            start, end, rad = (xa + BOX_W / 2, ya - 0.2), (xb + BOX_W / 2, yb), -0.45
            where_label = (xa + BOX_W / 2 + 0.2, (ya + yb) / 2)
        ax.add_patch(FancyArrowPatch(start, end, arrowstyle="-|>", mutation_scale=10, color="0.25",
                                     connectionstyle=f"arc3,rad={rad}", shrinkA=3, shrinkB=3))
        if label:
            ax.text(*where_label, label, fontsize=6.5, style="italic", color="0.2")
    for k, (name, modules) in enumerate(LAYERS):
        y = 0.25 - (len(LAYERS) - 1 - k) * 0.45
        ax.add_patch(FancyBboxPatch((0.0, y), COL_X[-1] + BOX_W, 0.34, boxstyle="round,pad=0.02",
                                    fc="0.93", ec="0.5"))
        ax.text(0.1, y + 0.17, name, va="center", fontsize=8, weight="bold")
        ax.text(1.6, y + 0.17, modules, va="center", fontsize=6.5, family="monospace")
    ax.text(0.0, 0.75, "layers (each imports only the layers below it; no import circles):", fontsize=7.5)
    for colour, what, x in ((ONCE, "once per run", 0.0), (STEP, "every step", 2.2), (OUTPUT, "at output times", 4.4)):
        ax.add_patch(FancyBboxPatch((x, 4.55), 0.3, 0.2, boxstyle="round,pad=0.02", fc=colour, ec="0.3"))
        ax.text(x + 0.42, 4.65, what, va="center", fontsize=7.5)
    ax.set_xlim(-0.2, COL_X[-1] + BOX_W + 0.4)
    ax.set_ylim(-0.8, 4.9)
    ax.set_axis_off()
    return ax


def main(argv=None):
    """Write the figure; ``argv`` as for the command line (``--out PATH``, ``--dpi N``)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"PNG file (default {DEFAULT_OUT})")
    p.add_argument("--dpi", type=int, default=130, help="resolution (default 130)")
    args = p.parse_args(argv)
    fig, ax = plt.subplots(figsize=(10.4, 4.6))
    draw(ax)
    fig.savefig(args.out, dpi=args.dpi, bbox_inches="tight")
    plt.close(fig)
    return args.out


if __name__ == "__main__":
    print(main())
