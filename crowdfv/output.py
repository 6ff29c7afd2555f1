"""Output handlers: objects passed into :meth:`Simulation.run`, called at every output time.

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

import contextlib
import csv
import json
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["TimeseriesCSV", "FieldsNPZ", "FrontsNPZ", "SummaryJSON", "standard_handlers", "atomic_write",
           "atomic_path", "atomic_open", "json_default",
           "read_timeseries"]


def _file_mode():
    """Permissions of a new file under the current umask (``mkstemp`` alone would give 0o600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_path(path):
    """A temporary path next to ``path``; when the block succeeds it replaces ``path`` (fsync, rename).

    A reader never sees a half-written file; a failed or killed write leaves the old file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield tmp
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path, mode="w"):
    """:func:`atomic_path` as an open file: text (UTF-8, ``\\n`` line ends) or binary (``"wb"``)."""
    kw = {"encoding": "utf-8", "newline": "\n"} if "b" not in mode else {}
    with atomic_path(path) as tmp, open(tmp, mode, **kw) as fh:
        yield fh


def atomic_write(path, write):
    """Call ``write(tmp_path)`` then rename the temporary file onto ``path`` (see :func:`atomic_path`).

    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = pathlib.Path(d) / "a.txt"
    ...     atomic_write(p, lambda tmp: pathlib.Path(tmp).write_text("done"))
    ...     p.read_text(), (p.stat().st_mode & 0o777) == _file_mode()
    ('done', True)
    """
    with atomic_path(path) as tmp:
        write(tmp)


def _meta(sim):
    from .simulation import _version

    return {"version": np.array(_version()), "params_json": np.array(json.dumps(sim.scene.to_dict()))}


class TimeseriesCSV:
    """``timeseries.csv``: one row per output time, appended and flushed as the run goes."""

    def __init__(self, path, columns=None):
        from .simulation import TIMESERIES_COLUMNS

        self.path = Path(path)
        self._given = columns
        self.columns = tuple(columns or TIMESERIES_COLUMNS)
        self._fh = None
        self._writer = None
        self._rows = 0

    def _columns(self, sim):
        """The given columns, or the standard ones and those of the named exits and rooms."""
        if self._given is None:
            self.columns = self.columns + tuple(c for c in getattr(sim, "extra_columns", ()) if c not in self.columns)

    def start(self, sim):
        self._columns(sim)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "w", newline="", encoding="utf-8")
        self._writer = csv.writer(self._fh)
        self._writer.writerow(self.columns)
        self._fh.flush()
        self._rows = 0

    def output(self, sim, row):
        self._writer.writerow([_fmt(row[c]) for c in self.columns])
        self._fh.flush()
        self._rows += 1

    def state(self):
        return {"rows": self._rows}

    def restore(self, sim, state):
        """Keep the header and the first ``state['rows']`` rows (a killed run may have written more)."""
        self._columns(sim)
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


def _fmt(v):
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return repr(float(v))


def read_timeseries(path):
    """Read a ``timeseries.csv`` into a dict of float arrays."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    data = np.array(body, dtype=float).reshape(len(body), len(header))
    return {name: data[:, k] for k, name in enumerate(header)}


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
        atomic_write(self.path, lambda tmp: _savez(tmp, arrays))


def _savez(tmp, arrays):
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)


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
                from .fronts import contour_area, contour_length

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
        atomic_write(self.path, lambda tmp: _savez(tmp, arrays))


class SummaryJSON:
    """``summary.json``: resolved parameters, version, counts, errors, evacuation times."""

    def __init__(self, path):
        self.path = Path(path)

    def start(self, sim):
        pass

    def output(self, sim, row):
        pass

    def finish(self, sim, summary):
        text = json.dumps(summary, indent=2, default=json_default) + "\n"
        atomic_write(self.path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def json_default(o):
    """``json.dumps(..., default=json_default)``: numpy scalars and arrays, paths."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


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
