"""Output handlers of the continuum: objects passed into the run (:func:`crowdfv.run.run`), called at every output time.

A handler has three methods::

    start(sim)              before the first output
    output(sim, row)        at every output time (row: the time-series values)
    finish(sim, summary)    after the last one

The standard set (:func:`standard_handlers`) writes ``timeseries.csv``
(appended row by row and flushed, so a killed run keeps every completed
row), ``fields.npz``, ``fronts.npz`` and ``summary.json`` (written
atomically: a temporary file, then a rename). Each ``.npz`` carries the
resolved parameters and the package version (``params_json``,
``version``); the CSV's parameters are in the ``summary.json`` beside it.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from .. import __version__
from ..fronts import contour_area, contour_length
from .files import EXACT, format_value, write_json, write_npz

__all__ = ["TIMESERIES_COLUMNS", "TimeseriesCSV", "FieldsNPZ", "FrontsNPZ", "SummaryJSON", "standard_handlers"]

#: columns of ``timeseries.csv`` (the first five are the contract)
TIMESERIES_COLUMNS = (
    "t", "inside", "evacuated", "congested_area", "max_density",
    "exit_flow", "mass_error", "steps", "dt", "pressure_steps", "lcp_iterations", "kkt_residual",
)


def _meta(sim):
    return {"version": np.array(__version__), "params_json": np.array(json.dumps(sim.scene.to_dict()))}


class TimeseriesCSV:
    """``timeseries.csv``: one row per output time, appended and flushed as the run goes."""

    def __init__(self, path, columns=None):
        self.path = Path(path)
        self.columns = tuple(columns or TIMESERIES_COLUMNS)
        self._fh = None
        self._writer = None
        self._rows = 0

    def start(self, sim):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "w", newline="", encoding="utf-8")
        self._writer = csv.writer(self._fh)
        self._writer.writerow(self.columns)
        self._fh.flush()
        self._rows = 0

    def output(self, sim, row):
        self._writer.writerow([format_value(row[c], EXACT) for c in self.columns])
        self._fh.flush()
        self._rows += 1

    def state(self):
        return {"rows": self._rows}

    def restore(self, sim, state):
        """Keep the header and the first ``state['rows']`` rows (a killed run may have written more)."""
        with open(self.path, encoding="utf-8", newline="") as fh:
            lines = fh.readlines()
        keep = lines[: 1 + state["rows"]]
        if not keep or keep[0].rstrip("\r\n").split(",") != list(self.columns):
            raise ValueError(f"{self.path}: not the time series this run started")
        with open(self.path, "w", encoding="utf-8", newline="") as fh:
            fh.writelines(keep)
        self._fh = open(self.path, "a", newline="", encoding="utf-8")
        self._writer = csv.writer(self._fh)
        self._rows = state["rows"]

    def finish(self, sim, summary):
        if self._fh is not None:
            self._fh.close()
            self._fh = None


class FieldsNPZ:
    """``fields.npz``: cell centres, masks, D, and rho and p at every output time."""

    def __init__(self, path, *, dtype=np.float64):
        self.path = Path(path)
        self.dtype = dtype
        self.t, self.rho, self.p = [], [], []

    def start(self, sim):
        self.t, self.rho, self.p = [], [], []

    def output(self, sim, row):
        self.t.append(sim.t)
        self.rho.append(sim.rho.astype(self.dtype, copy=True))
        self.p.append(sim.p.astype(self.dtype, copy=True))

    def state(self):
        return {"t": list(self.t), "rho": list(self.rho), "p": list(self.p)}

    def restore(self, sim, state):
        self.t, self.rho, self.p = list(state["t"]), list(state["rho"]), list(state["p"])

    def finish(self, sim, summary):
        g = sim.grid
        shape = (0, *g.shape)
        arrays = dict(
            x=np.asarray(g.xc), y=np.asarray(g.yc), h=np.array(g.h),
            floor=g.floor, wall=g.solid, exit=g.exit, D=sim.D,
            t=np.array(self.t), rho=np.array(self.rho) if self.rho else np.zeros(shape),
            p=np.array(self.p) if self.p else np.zeros(shape), rho_max=np.array(sim.rho_max), **_meta(sim),
        )
        write_npz(self.path, **arrays)


class FrontsNPZ:
    """``fronts.npz``: packed-zone boundary and crowd edge at every output time.

    For ``kind`` in ``packed``, ``edge``: ``{kind}_xy`` (all contour points,
    metres), ``{kind}_start`` (offsets: contour ``c`` is
    ``xy[start[c]:start[c+1]]``), ``{kind}_frame`` (output index of each
    contour), ``{kind}_length`` and ``{kind}_area`` per contour, and per output
    ``{kind}_total_length`` / ``{kind}_total_area``; ``t`` the output times.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.frames = []

    def start(self, sim):
        self.frames = []

    def output(self, sim, row):
        self.frames.append(sim.fronts())

    def state(self):
        return {"frames": list(self.frames)}

    def restore(self, sim, state):
        self.frames = list(state["frames"])

    def finish(self, sim, summary):
        arrays = {"t": np.array([f.t for f in self.frames]), **_meta(sim)}
        for kind in ("packed", "edge"):
            xy, start, frame, length, area = [], [0], [], [], []
            tot_len, tot_area = [], []
            for k, f in enumerate(self.frames):
                for c in getattr(f, kind):
                    xy.append(c)
                    start.append(start[-1] + len(c))
                    frame.append(k)
                    length.append(contour_length(c))
                    area.append(contour_area(c))
                L, A = f.summary(kind)
                tot_len.append(L)
                tot_area.append(A)
            arrays[f"{kind}_xy"] = np.concatenate(xy) if xy else np.zeros((0, 2))
            arrays[f"{kind}_start"] = np.array(start, dtype=np.int64)
            arrays[f"{kind}_frame"] = np.array(frame, dtype=np.int64)
            arrays[f"{kind}_length"] = np.array(length, dtype=float)
            arrays[f"{kind}_area"] = np.array(area, dtype=float)
            arrays[f"{kind}_total_length"] = np.array(tot_len)
            arrays[f"{kind}_total_area"] = np.array(tot_area)
        write_npz(self.path, **arrays)


class SummaryJSON:
    """``summary.json``: resolved parameters, version, counts, errors, evacuation times."""

    def __init__(self, path):
        self.path = Path(path)

    def start(self, sim):
        pass

    def output(self, sim, row):
        pass

    def finish(self, sim, summary):
        write_json(self.path, summary, allow_nan=True)


def standard_handlers(out_dir, scene):
    """The outputs of ``crowdfv run`` into ``out_dir``, as the scene's ``[output]`` table asks."""
    out = Path(out_dir)
    hs = [TimeseriesCSV(out / "timeseries.csv")]
    if scene.output.fields:
        hs.append(FieldsNPZ(out / "fields.npz"))
    if scene.output.fronts:
        hs.append(FrontsNPZ(out / "fronts.npz"))
    hs.append(SummaryJSON(out / "summary.json"))
    return hs
