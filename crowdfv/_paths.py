"""Where the shipped scenes are: the checkout's ``examples/``.

An editable install (``pip install -e .``) finds them next to the package; a plain
``pip install .`` does not install them, and then the ``examples/`` of the folder the command
runs in (a crowdfv checkout) is used. The benchmarks, ``verify`` and ``validate`` read them.
"""

from __future__ import annotations

from pathlib import Path


def repo_root() -> Path:
    """The folder holding ``examples/``: the package's parent, else the current folder if it
    has one (else the package's parent, so that errors name the expected place)."""
    here = Path(__file__).resolve().parent.parent
    if (here / "examples").is_dir():
        return here
    cwd = Path.cwd()
    return cwd if (cwd / "examples").is_dir() else here
