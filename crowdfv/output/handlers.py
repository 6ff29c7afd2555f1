"""Output handlers of the continuum: objects passed into the run (:func:`crowdfv.run.run`), called at every output time.

A handler has three methods::

    start(sim)              before the first output
    output(sim, row)        at every output time (row: the time-series values)
    finish(sim, summary)    after the last one

The standard set (:func:`standard_handlers`) writes ``timeseries.csv``
(appended row by row and flushed, so a killed run keeps every completed
row), ``fields.nc`` and ``fronts/`` (appended and synced at every
output: :mod:`crowdfv.output.netcdf`) and ``summary.json`` (written
atomically: a temporary file, then a rename). The netCDF files carry the
resolved parameters and the package version as attributes; the CSV's
parameters are in the ``summary.json`` beside it.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from .. import __version__
from .files import EXACT, format_value, write_json
from .netcdf import FieldsNetCDF, FrontsChunks

__all__ = ["TIMESERIES_COLUMNS", "TimeseriesCSV", "SummaryJSON", "standard_handlers"]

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
    o = scene.output
    hs = [TimeseriesCSV(out / "timeseries.csv")]
    if o.fields:
        hs.append(FieldsNetCDF(out / "fields.nc", dtype=o.fields_dtype, compress=o.fields_compression))
    if o.fronts:
        hs.append(FrontsChunks(out / "fronts"))
    hs.append(SummaryJSON(out / "summary.json"))
    return hs
