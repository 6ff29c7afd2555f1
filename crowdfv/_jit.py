"""Where compiled kernels are cached: a per-user folder, never inside the installed package.

numba's ``cache=True`` writes its index and object files (``*.nbi``, ``*.nbc``) next to the
source by default, i.e. into ``site-packages/crowdfv/__pycache__`` of an installation. Those
files are not in pip's record of the package, so ``pip uninstall`` (and the uninstall that
``pip install -e`` does first) leaves a ``crowdfv/`` folder without ``__init__.py`` behind, which
Python then imports as an empty namespace package ahead of the real one. The kernels of this
package are therefore decorated with :func:`njit` below, which points numba's cache at
:func:`cache_dir` while each kernel is decorated (numba's ``config.CACHE_DIR``, the setting behind
``NUMBA_CACHE_DIR``, restored right after), so nothing but pip's own files is ever written into the
package.

The folder is keyed by the package version; inside it numba keys each source file by its absolute
path and checks its content, so two versions or two checkouts never share stale files. Delete it at
will (``crowdfv cache --clear``): the next run compiles again.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import tempfile
from pathlib import Path

import numba
import numpy as np
from numba.core import event

from . import __version__

__all__ = ["cache_dir", "njit", "announce_compilation", "CACHE_ENV", "unsigned", "U1"]

#: positions for the compiled loops that should be vectorised: numba gives an array index that may be
#: negative a wrap-around fix, which keeps LLVM from vectorising the loop (the multigrid's residual
#: sweep on hall10k's packed zone: 4.8 ns a position with signed indices, 0.84 with unsigned ones)
unsigned = np.uint64
#: one, unsigned (``p + 1`` with an unsigned ``p`` is signed again in numba; ``p + U1`` is not)
U1 = np.uint64(1)

_log = logging.getLogger(__name__)

#: environment variable that chooses the cache folder (its ``numba/<version>`` subfolder is used)
CACHE_ENV = "CROWDFV_CACHE_DIR"


def _user_cache_root() -> Path:
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV]).expanduser()
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "crowdfv"


def cache_dir() -> Path:
    """The folder that holds this version's compiled kernels.

    ``$CROWDFV_CACHE_DIR`` if set, else the platform's per-user cache folder
    (``$XDG_CACHE_HOME/crowdfv`` or ``~/.cache/crowdfv`` on Linux), then ``numba/<version>``.

    >>> cache_dir().parts[-2]
    'numba'
    """
    return _user_cache_root() / "numba" / __version__


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return False
    return True


@contextlib.contextmanager
def _numba_cache_at(path: str):
    before = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = path
    try:
        yield
    finally:
        numba.config.CACHE_DIR = before


def njit(*args, **options):
    """``numba.njit`` with the cache in :func:`cache_dir` (``cache=True`` is the default).

    Used exactly like ``numba.njit``: ``@njit``, ``@njit(inline="always")``. If the folder cannot
    be written, the kernel is compiled in every process instead (never cached in the package).
    A ``NUMBA_CACHE_DIR`` set by the user is respected.
    """
    if args and callable(args[0]) and not options:
        return njit()(args[0])
    options.setdefault("cache", True)
    if not options["cache"] or numba.config.CACHE_DIR:
        return numba.njit(*args, **options)

    def decorate(func):
        where = cache_dir()
        if not _writable(where):
            _log.debug("crowdfv: cannot write the kernel cache %s; compiling %s in this process only",
                       where, func.__name__)
            return numba.njit(*args, **{**options, "cache": False})(func)
        with _numba_cache_at(str(where)):
            return numba.njit(*args, **options)(func)

    return decorate


@contextlib.contextmanager
def announce_compilation(say):
    """Within the block, call ``say(message)`` once, when the first of this package's kernels compiles.

    A kernel compiles when its cache (:func:`cache_dir`) has no entry for it yet: on the first run of
    an installation, or after ``crowdfv cache --clear``. Loading from the cache says nothing.
    """
    class Once(event.Listener):
        said = False

        def on_start(self, ev):
            func = getattr(ev.data.get("dispatcher"), "py_func", None)
            if not self.said and getattr(func, "__module__", "").startswith("crowdfv."):
                self.said = True
                say(f"compiling crowdfv's kernels (once per installation; cached in {cache_dir()}) ...")

        def on_end(self, ev):
            pass

    with event.install_listener("numba:compile", Once()):
        yield
