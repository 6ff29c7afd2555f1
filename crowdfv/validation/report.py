"""What the validation reports share: the package version they record and their CSV table writer."""

from __future__ import annotations

import json

__all__ = ["package_version", "write_report_csv"]


def package_version():
    """``crowdfv.__version__``, recorded in every report."""
    from .. import __version__

    return __version__


def write_report_csv(path, meta, command, columns, rows):
    """A report table: ``#`` lines with the version and the parameters, then ``columns`` of ``rows`` (dicts)."""
    from ..output import REPORT, write_table

    comments = [f"crowdfv {meta['version']}: {command}", f"parameters: {json.dumps(meta['parameters'], default=str)}"]
    write_table(path, columns, ([r[k] for k in columns] for r in rows), style=REPORT, comments=comments)
