"""The writer layer of every output file: atomic writes, one CSV value formatter, JSON, ``.npz``.

A file is written to a temporary file next to it, which then replaces it
(:func:`atomic_path`): a reader never sees a half-written file, a failed or
killed write leaves the old one. Every CSV cell goes through
:func:`format_value` in one of the styles :data:`EXACT` (the continuum's
time series, floats that read back bit for bit), :data:`TABLE` (10
significant digits) or :data:`REPORT` (validation reports).

Examples
--------
>>> import tempfile, pathlib
>>> with tempfile.TemporaryDirectory() as d:
...     p = pathlib.Path(d) / "s.json"
...     write_json(p, {"t": np.float64(0.5), "n": np.arange(2)})
...     json.loads(p.read_text())
{'t': 0.5, 'n': [0, 1]}
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["atomic_path", "atomic_open", "atomic_write", "CSVStyle", "EXACT", "TABLE", "REPORT", "format_value",
           "write_table", "write_json", "write_npz", "json_default", "read_timeseries"]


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


@dataclass(frozen=True)
class CSVStyle:
    """How :func:`format_value` writes a value into a CSV cell.

    Parameters
    ----------
    digits : int, optional
        Significant digits of a float (``format(v, f".{digits}g")``); None: the
        shortest text that reads back as the same float (``repr``).
    none : str
        The cell of a missing value (``None``).
    true, false : str
        The cells of a boolean.
    nonfinite : str, optional
        One text for every NaN and infinity; None: ``nan``, ``inf``, ``-inf``.
    """

    digits: int | None = None
    none: str = "nan"
    true: str = "1"
    false: str = "0"
    nonfinite: str | None = None


#: time series read back as the same floats (``timeseries.csv`` of the continuum)
EXACT = CSVStyle()
#: tables of 10 significant digits (the automaton, ``crowdfv compare``)
TABLE = CSVStyle(digits=10)
#: reports: blanks for missing values, PASS / FAIL, every non-finite float as ``nan``
REPORT = CSVStyle(digits=10, none="", true="PASS", false="FAIL", nonfinite="nan")


def format_value(v, style=EXACT):
    """The CSV cell of ``v``: the one value formatter of every table the package writes.

    Integers as integers, floats as ``style`` says, text as it is (in double
    quotes when it holds a comma or a double quote).

    >>> [format_value(v) for v in (3, np.int64(4), 0.1, float("inf"), True)]
    ['3', '4', '0.1', 'inf', '1']
    >>> [format_value(v, TABLE) for v in (None, 1 / 3, float("-inf"))]
    ['nan', '0.3333333333', '-inf']
    >>> [format_value(v, REPORT) for v in (None, False, float("inf"), "a, b", "room")]
    ['', 'FAIL', 'nan', '"a, b"', 'room']
    """
    if v is None:
        return style.none
    if isinstance(v, (bool, np.bool_)):
        return style.true if v else style.false
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, str):
        return f'"{v}"' if ("," in v or '"' in v) else v
    v = float(v)
    if not math.isfinite(v):
        if style.nonfinite is not None:
            return style.nonfinite
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return repr(v) if style.digits is None else format(v, f".{style.digits}g")


def write_table(path, columns, rows, *, style=TABLE, comments=()):
    """Write a CSV table atomically: ``# `` comment lines, the header, then one line per row.

    Every cell goes through :func:`format_value` with ``style``.

    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = pathlib.Path(d) / "t.csv"
    ...     write_table(p, ["t", "n"], [[0.0, 3], [0.5, None]], comments=["made by a doctest"])
    ...     p.read_text().splitlines()
    ['# made by a doctest', 't,n', '0,3', '0.5,nan']
    """
    with atomic_open(path) as fh:
        for line in comments:
            fh.write(f"# {line}\n")
        fh.write(",".join(columns) + "\n")
        for row in rows:
            fh.write(",".join(format_value(v, style) for v in row) + "\n")


def json_default(o):
    """``json.dumps(..., default=json_default)``: numpy scalars and arrays, paths."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_timeseries(path):
    """Read a ``timeseries.csv`` into a dict of float arrays."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    data = np.array(body, dtype=float).reshape(len(body), len(header))
    return {name: data[:, k] for k, name in enumerate(header)}


def write_json(path, data, *, allow_nan=False):
    """Write ``data`` as indented JSON atomically (numpy values and paths: :func:`json_default`).

    NaN and infinities are refused unless ``allow_nan`` (then written as ``NaN``, ``Infinity``).
    """
    text = json.dumps(data, indent=2, default=json_default, allow_nan=allow_nan) + "\n"
    with atomic_open(path) as fh:
        fh.write(text)


def write_npz(path, **arrays):
    """Write a compressed ``.npz`` archive atomically.

    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_npz(pathlib.Path(d) / "a.npz", x=np.arange(3))
    ...     np.load(pathlib.Path(d) / "a.npz")["x"].tolist()
    [0, 1, 2]
    """
    with atomic_open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)
