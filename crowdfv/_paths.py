"""Where the shipped scenes and data are: the package data ``crowdfv.examples``.

The repository's ``examples/`` folder is installed as the package ``crowdfv.examples`` (scenes and
measured data as package data; see ``pyproject.toml``), so the benchmarks, ``verify`` and
``validate`` find their scenes from any folder, after ``pip install .`` as after ``pip install -e .``.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def examples_dir() -> Path:
    """The folder of the shipped scenes (``room.toml``, ``verification/``, ``validation/``, ...).

    >>> (examples_dir() / "room.toml").is_file()
    True
    """
    return Path(str(files("crowdfv.examples")))
