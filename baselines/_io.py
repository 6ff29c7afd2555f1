"""Atomic output files of the baselines: CSV tables, JSON, ``.npz``.

Every writer goes through :func:`crowdfv.output.atomic_open` (here ``atomic_write``): the
data goes to a temporary file in the destination folder, which then replaces the target
with :func:`os.replace`, so a reader never sees a half-written file.

Examples
--------
>>> import tempfile, pathlib
>>> with tempfile.TemporaryDirectory() as d:
...     p = pathlib.Path(d) / "t.csv"
...     write_csv(p, ["t", "n"], [[0.0, 3], [0.5, None]])
...     p.read_text().splitlines()
['t,n', '0,3', '0.5,nan']
"""

from __future__ import annotations

import json
import numpy as np

from crowdfv.output import atomic_open as atomic_write
from crowdfv.output import TABLE, json_default, write_table

__all__ = ["atomic_write", "write_csv", "write_json", "write_npz", "package_version"]


def write_csv(path, header, rows):
    """Write a CSV table; ``None`` and NaN are written as ``nan``, floats with 10 significant digits."""
    write_table(path, header, rows, style=TABLE)


def write_json(path, data):
    """Write ``data`` as indented JSON (NaN is refused: use ``None``)."""
    text = json.dumps(data, indent=2, default=json_default, allow_nan=False)
    with atomic_write(path) as fh:
        fh.write(text + "\n")


def write_npz(path, **arrays):
    """Write a compressed ``.npz`` archive."""
    with atomic_write(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def package_version():
    """``crowdfv.__version__`` (the package metadata version, or ``0+unknown`` in an uninstalled tree)."""
    from crowdfv import __version__

    return __version__
