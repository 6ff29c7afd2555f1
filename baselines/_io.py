"""Atomic output files of the baselines: CSV tables, JSON, ``.npz``.

Every writer goes through :func:`atomic_write`: the data goes to a
temporary file in the destination folder, which then replaces the target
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

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["atomic_write", "write_csv", "write_json", "write_npz", "package_version"]


def _file_mode():
    """Permissions of a new file under the current umask (mkstemp would give 0o600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_write(path, mode="w"):
    """Open a temporary file next to ``path``; on success it replaces ``path``.

    Parameters
    ----------
    path : str or Path
        The final file.
    mode : {"w", "wb"}
        Text (UTF-8, ``\\n`` line ends) or binary.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        kw = {"encoding": "utf-8", "newline": "\n"} if "b" not in mode else {}
        with os.fdopen(fd, mode, **kw) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _fmt(v):
    if v is None:
        return "nan"
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return f"{v:.10g}"


def write_csv(path, header, rows):
    """Write a CSV table; ``None`` and NaN are written as ``nan``, floats with 10 significant digits."""
    with atomic_write(path) as fh:
        fh.write(",".join(header) + "\n")
        for row in rows:
            fh.write(",".join(_fmt(v) for v in row) + "\n")


def _json_default(obj):
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def write_json(path, data):
    """Write ``data`` as indented JSON (NaN is refused: use ``None``)."""
    text = json.dumps(data, indent=2, default=_json_default, allow_nan=False)
    with atomic_write(path) as fh:
        fh.write(text + "\n")


def write_npz(path, **arrays):
    """Write a compressed ``.npz`` archive."""
    with atomic_write(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def package_version():
    """``crowdfv.__version__``, else the installed metadata version, else ``"unknown"``."""
    try:
        import crowdfv

        v = getattr(crowdfv, "__version__", None)
        if v:
            return str(v)
    except ImportError:  # pragma: no cover - crowdfv is this project
        pass
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("crowdfv")
    except (ImportError, PackageNotFoundError):
        return "unknown"
