"""Output files: the writer layer (:mod:`crowdfv.output.files`) and the continuum's handlers
(:mod:`crowdfv.output.handlers`).

:mod:`~crowdfv.output.files` writes every file of the package atomically
(temporary file, then rename) with one CSV value formatter
(:func:`format_value`); :mod:`~crowdfv.output.handlers` holds the objects a
run calls at every output time (``timeseries.csv``, ``summary.json``), and
:mod:`~crowdfv.output.netcdf` the streamed ``fields.nc`` and ``fronts/``.
"""

from .files import (EXACT, REPORT, TABLE, CSVStyle, atomic_open, atomic_path, atomic_write, format_value,
                    json_default, read_timeseries, write_json, write_npz, write_table)
from .handlers import TIMESERIES_COLUMNS, SummaryJSON, TimeseriesCSV, standard_handlers
from .netcdf import FieldsNetCDF, FrontsChunks, read_fields, read_fronts

__all__ = ["TimeseriesCSV", "FieldsNetCDF", "FrontsChunks", "read_fields", "read_fronts", "SummaryJSON",
           "standard_handlers", "TIMESERIES_COLUMNS",
           "atomic_write", "atomic_path", "atomic_open", "json_default", "read_timeseries", "CSVStyle", "EXACT",
           "TABLE", "REPORT", "format_value", "write_table", "write_json", "write_npz"]
