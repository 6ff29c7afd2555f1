"""Fields and fronts streamed to netCDF-4 files, one record per output time.

``fields.nc`` (:class:`FieldsNetCDF`) follows the CF conventions: dimensions ``time`` (unlimited),
``y``, ``x``; coordinates ``time`` (s), ``y``, ``x`` (cell centres, m); static ``floor``, ``wall``,
``exit`` (0/1 masks) and ``D`` (the geodesic distance to the targets, m); at every output ``rho``
(persons/m^2) and ``p`` (the pressure in density units, ``persons/m^2``; see the numerics docs), as
``float64`` or, with ``output.fields_dtype = "float32"``, half the size. Variables are chunked one
record by a tile of cells, optionally compressed (zlib level 1 with shuffle, readable everywhere). The resolved parameters
(``parameters_json``), the package version and the scene are global attributes.

``fronts.nc`` (:class:`FrontsNetCDF`) holds the contours of the packed zone's boundary and of the
crowd's edge as CF contiguous ragged arrays: for ``kind`` in ``packed``, ``edge``, the points
``{kind}_x``, ``{kind}_y`` (dimension ``{kind}_point``), and per contour ``{kind}_start`` (offset of
its first point), ``{kind}_count`` (its points), ``{kind}_frame`` (the output it belongs to),
``{kind}_length`` and ``{kind}_area``; per output ``{kind}_total_length`` and ``{kind}_total_area``.

Both are appended at every output and synchronised to disk (``Dataset.sync``), so memory does not
grow with the number of outputs and a run killed between two outputs leaves files that hold every
output written so far. A checkpoint records how many records were written; a resumed run writes
from there on (a killed run may have written more: they are written again, with the same values).
:func:`read_fields` and :func:`read_fronts` return their contents as the dictionaries that the old
``fields.npz`` / ``fronts.npz`` had, for the package's own readers (plot, compare, recording).

Reading them elsewhere::

    import xarray as xr
    ds = xr.open_dataset("results/room/fields.nc")
    ds.rho.sel(time=5.0, method="nearest").plot()
"""

from __future__ import annotations

import json
from pathlib import Path

import netCDF4
import numpy as np

from .. import __version__
from ..fronts import contour_area, contour_length
from ..scene import SceneError

__all__ = ["FieldsNetCDF", "FrontsNetCDF", "read_fields", "read_fronts", "FIELD_DTYPES", "TILE"]

#: ``output.fields_dtype`` names and the numpy types they store
FIELD_DTYPES = {"float64": np.float64, "float32": np.float32}
#: cells per side of a chunk's tile (a chunk is one record of at most TILE x TILE cells)
TILE = 512


def _attributes(sim):
    return {"Conventions": "CF-1.10", "source": f"crowdfv {__version__}", "crowdfv_version": __version__,
            "scene": str(sim.scene.source), "parameters_json": json.dumps(sim.scene.to_dict())}


class _Stream:
    """One netCDF-4 file with an unlimited ``time`` dimension, appended and synced at each output."""

    def __init__(self, path):
        self.path = Path(path)
        self._ds = None
        self._n = 0

    def start(self, sim):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._ds = netCDF4.Dataset(self.path, "w", format="NETCDF4")
        self._ds.setncatts(_attributes(sim))
        self._define(self._ds, sim)
        self._ds.setncattr("records", np.int64(0))
        self._ds.sync()
        self._n = 0

    def output(self, sim, row):
        self._ds["time"][self._n] = sim.t
        self._write(self._ds, sim, self._n)
        self._n += 1
        self._ds.setncattr("records", np.int64(self._n))  # the records a reader may trust
        self._ds.sync()

    def state(self):
        return {"records": self._n}

    def restore(self, sim, state):
        """Continue the file after its first ``state['records']`` records."""
        if not self.path.is_file():
            raise SceneError(str(self.path), "", "missing: the run cannot resume its records (run again without "
                             "--resume)")
        try:
            self._ds = netCDF4.Dataset(self.path, "a")
        except (OSError, RuntimeError) as err:
            raise SceneError(str(self.path), "", f"cannot reopen the file to resume ({err})") from None
        if getattr(self._ds, "parameters_json", None) != json.dumps(sim.scene.to_dict()):
            self._ds.close()
            raise SceneError(str(self.path), "", "written by another scene; resume with the same scene and --set")
        self._n = int(state["records"])
        self._rewind(self._ds, self._n)

    def finish(self, sim, summary):
        if self._ds is not None:
            self._ds.close()
            self._ds = None

    # what a subclass writes
    def _define(self, ds, sim):
        ds.createDimension("time", None)
        t = ds.createVariable("time", "f8", ("time",), chunksizes=(512,))
        t.setncatts({"units": "s", "long_name": "simulated time", "standard_name": "time", "axis": "T"})

    def _write(self, ds, sim, n):
        raise NotImplementedError

    def _rewind(self, ds, n):
        pass


class FieldsNetCDF(_Stream):
    """``fields.nc``: masks, ``D``, and ``rho`` and ``p`` at every output time, streamed.

    Parameters
    ----------
    path : str or Path
    dtype : {"float64", "float32"}
        Storage of ``rho``, ``p`` and ``D``.
    compress : bool
        zlib (level 1) with the shuffle filter: smaller files that every netCDF reader opens, but an
        output costs several steps at 10^6 cells (``crowdfv bench output``); off by default.
    """

    def __init__(self, path, *, dtype="float64", compress=False):
        super().__init__(path)
        if dtype not in FIELD_DTYPES:
            raise ValueError(f"dtype must be one of {', '.join(FIELD_DTYPES)}, not {dtype!r}")
        self.dtype = np.dtype(FIELD_DTYPES[dtype])
        self.compress = bool(compress)

    def _define(self, ds, sim):
        super()._define(ds, sim)
        g = sim.grid
        ds.createDimension("y", g.ny)
        ds.createDimension("x", g.nx)
        for name, values in (("x", g.xc[0]), ("y", g.yc[:, 0])):
            v = ds.createVariable(name, "f8", (name,))
            v.setncatts({"units": "m", "long_name": f"{name} of the cell centres", "axis": name.upper()})
            v[:] = np.asarray(values)
        ds.setncatts({"cell_size_m": float(g.h), "rho_max": float(sim.rho_max)})
        for name, mask, meaning in (("floor", g.floor, "walkable floor cell"), ("wall", g.solid, "solid cell"),
                                    ("exit", g.exit, "exit cell (absorbs people)")):
            v = ds.createVariable(name, "u1", ("y", "x"), zlib=self.compress)
            v.setncatts({"long_name": meaning, "flag_values": np.array([0, 1], dtype="u1"),
                         "flag_meanings": "no yes"})
            v[:] = np.asarray(mask, dtype="u1")
        kw = self._chunking(g)
        d = ds.createVariable("D", self.dtype, ("y", "x"), zlib=self.compress, shuffle=self.compress)
        d.setncatts({"units": "m", "long_name": "geodesic distance to the targets (inf off the floor)"})
        d[:] = np.asarray(sim.D, dtype=self.dtype)
        for name, long_name in (("rho", "crowd density"), ("p", "congestion pressure (density units)")):
            v = ds.createVariable(name, self.dtype, ("time", "y", "x"), **kw)
            v.setncatts({"units": "m-2", "long_name": long_name, "coordinates": "time y x"})

    def _chunking(self, g):
        return {"zlib": self.compress, "complevel": 1, "shuffle": self.compress,
                "chunksizes": (1, min(g.ny, TILE), min(g.nx, TILE))}

    def _write(self, ds, sim, n):
        ds["rho"][n] = sim.rho.astype(self.dtype, copy=False)
        ds["p"][n] = sim.p.astype(self.dtype, copy=False)


class FrontsNetCDF(_Stream):
    """``fronts.nc``: the packed zone's boundary and the crowd's edge at every output, as ragged arrays."""

    KINDS = ("packed", "edge")

    def _define(self, ds, sim):
        super()._define(ds, sim)
        for kind in self.KINDS:
            ds.createDimension(f"{kind}_point", None)
            ds.createDimension(f"{kind}_contour", None)
            for axis in ("x", "y"):
                v = ds.createVariable(f"{kind}_{axis}", "f8", (f"{kind}_point",), zlib=True, complevel=1,
                                      chunksizes=(1024,))
                v.setncatts({"units": "m", "long_name": f"{axis} of the {kind} contours' points"})
            for name, typ, what in (("start", "i8", "index of the contour's first point"),
                                    ("count", "i8", "points of the contour"),
                                    ("frame", "i8", "output (time index) of the contour"),
                                    ("length", "f8", "length of the contour (m)"),
                                    ("area", "f8", "signed area enclosed by the contour (m2)")):
                v = ds.createVariable(f"{kind}_{name}", typ, (f"{kind}_contour",), zlib=True, complevel=1,
                                      chunksizes=(512,))
                v.long_name = what
            for name, what in (("total_length", "total length of the contours (m)"),
                               ("total_area", "total area enclosed (m2)")):
                v = ds.createVariable(f"{kind}_{name}", "f8", ("time",), chunksizes=(512,))
                v.long_name = what
            ds[f"{kind}_count"].sample_dimension = f"{kind}_point"

    def start(self, sim):
        self._ends = {kind: (0, 0) for kind in self.KINDS}  # (points, contours) written so far
        super().start(sim)

    def _write(self, ds, sim, n):

        f = sim.fronts()
        for kind in self.KINDS:
            contours = getattr(f, kind)
            p0, c0 = self._ends[kind]
            counts = np.array([len(c) for c in contours], dtype=np.int64)
            if contours:
                xy = np.concatenate(contours)
                ds[f"{kind}_x"][p0:p0 + len(xy)] = xy[:, 0]
                ds[f"{kind}_y"][p0:p0 + len(xy)] = xy[:, 1]
                k = slice(c0, c0 + len(contours))
                ds[f"{kind}_start"][k] = p0 + np.concatenate([[0], np.cumsum(counts)[:-1]])
                ds[f"{kind}_count"][k] = counts
                ds[f"{kind}_frame"][k] = np.full(len(contours), n, dtype=np.int64)
                ds[f"{kind}_length"][k] = np.array([contour_length(c) for c in contours])
                ds[f"{kind}_area"][k] = np.array([contour_area(c) for c in contours])
            length, area = f.summary(kind)
            ds[f"{kind}_total_length"][n] = length
            ds[f"{kind}_total_area"][n] = area
            self._ends[kind] = (p0 + int(counts.sum()), c0 + len(contours))

    def _rewind(self, ds, n):
        """Where the first ``n`` records end (the contours of later records are written again)."""
        self._ends = {}
        for kind in self.KINDS:
            keep = np.asarray(ds[f"{kind}_frame"][:], dtype=np.int64) < n
            count = np.asarray(ds[f"{kind}_count"][:], dtype=np.int64)[keep]
            start = np.asarray(ds[f"{kind}_start"][:], dtype=np.int64)[keep]
            self._ends[kind] = (int(start[-1] + count[-1]) if count.size else 0, int(count.size))


def _records(ds):
    """Records written completely (``records``): a killed run's time axis may be longer."""
    return int(ds.getncattr("records"))


def read_fields(path):
    """The contents of ``fields.nc`` as a dict: ``x, y, h, floor, wall, exit, D, t, rho, p, rho_max, params_json, version``.

    ``x``, ``y`` are the cell centres broadcast to ``(ny, nx)``; ``rho`` and ``p`` are
    ``(outputs, ny, nx)`` arrays (row = y), as ``fields.npz`` had them.
    """
    with netCDF4.Dataset(path, "r") as ds:
        ds.set_auto_mask(False)
        n = _records(ds)
        x, y = np.asarray(ds["x"][:]), np.asarray(ds["y"][:])
        out = {"x": np.broadcast_to(x, (y.size, x.size)), "y": np.broadcast_to(y[:, None], (y.size, x.size)),
               "D": np.asarray(ds["D"][:])}
        out.update({k: np.asarray(ds[k][:], dtype=bool) for k in ("floor", "wall", "exit")})
        out.update(t=np.asarray(ds["time"][:n]), rho=np.asarray(ds["rho"][:n]), p=np.asarray(ds["p"][:n]),
                   h=np.float64(ds.getncattr("cell_size_m")), rho_max=np.float64(ds.getncattr("rho_max")),
                   params_json=ds.getncattr("parameters_json"), version=ds.getncattr("crowdfv_version"))
    return out


def read_fronts(path):
    """The contents of ``fronts.nc`` as ``fronts.npz`` had them: ``{kind}_xy``, ``{kind}_start`` (offsets,
    ``n + 1``), ``{kind}_frame``, ``{kind}_length``, ``{kind}_area``, ``{kind}_total_length``,
    ``{kind}_total_area``, ``t``, ``params_json``, ``version``."""
    out = {}
    with netCDF4.Dataset(path, "r") as ds:
        ds.set_auto_mask(False)
        n = _records(ds)
        out["t"] = np.asarray(ds["time"][:n])
        for kind in FrontsNetCDF.KINDS:
            frame = np.asarray(ds[f"{kind}_frame"][:], dtype=np.int64)
            keep = frame < n
            start = np.asarray(ds[f"{kind}_start"][:], dtype=np.int64)[keep]
            count = np.asarray(ds[f"{kind}_count"][:], dtype=np.int64)[keep]
            x, y = np.asarray(ds[f"{kind}_x"][:]), np.asarray(ds[f"{kind}_y"][:])
            pts = [np.column_stack([x[s:s + c], y[s:s + c]]) for s, c in zip(start, count)]
            out[f"{kind}_xy"] = np.concatenate(pts) if pts else np.zeros((0, 2))
            out[f"{kind}_start"] = np.concatenate([[0], np.cumsum(count)]).astype(np.int64)
            out[f"{kind}_frame"] = frame[keep]
            out[f"{kind}_length"] = np.asarray(ds[f"{kind}_length"][:])[keep]
            out[f"{kind}_area"] = np.asarray(ds[f"{kind}_area"][:])[keep]
            out[f"{kind}_total_length"] = np.asarray(ds[f"{kind}_total_length"][:n])
            out[f"{kind}_total_area"] = np.asarray(ds[f"{kind}_total_area"][:n])
        out["params_json"] = ds.getncattr("parameters_json")
        out["version"] = ds.getncattr("crowdfv_version")
    return out
