"""Checkpoints of a continuum run: the whole run (state, rows, handler states) in one pickle.

A :class:`Checkpointer` is both the run's checkpoint writer and its cadence
(:meth:`Checkpointer.due`: every ``every`` seconds of wall time); the run
loop (:mod:`crowdfv.run`) asks it after every step. :meth:`Checkpointer.load`
reads a checkpoint back and refuses one of another scene.

Examples
--------
>>> ticks = iter([0.0, 5.0, 12.0, 12.0])
>>> c = Checkpointer("unused.pkl", every=10.0, clock=lambda: next(ticks))
>>> c.due(), c.due()
(False, True)
"""

from __future__ import annotations

import pickle
import time
from pathlib import Path

from . import __version__
from .output import atomic_write
from .scene import SceneError

__all__ = ["Checkpointer", "CHECKPOINT_NAME", "CHECKPOINT_FORMAT"]

#: file name of the checkpoint in an output folder
CHECKPOINT_NAME = "checkpoint.pkl"
#: ``payload["format"]`` of the checkpoints this package writes and reads
CHECKPOINT_FORMAT = 1


class Checkpointer:
    """Saves the whole run (state, rows, handler states) to ``path`` every ``every`` seconds of wall time.

    Written atomically (temporary file, then rename), with the scene's parameters and the
    package version; :meth:`load` refuses a checkpoint of another scene.
    """

    def __init__(self, path, *, every=60.0, clock=time.monotonic):
        self.path = Path(path)
        self.every = float(every)
        self.clock = clock
        self.last = clock()
        self.saves = 0

    def due(self):
        return self.clock() - self.last >= self.every

    def save(self, sim, rows, handlers, *, wall_seconds):
        payload = {
            "format": CHECKPOINT_FORMAT,
            "version": __version__,
            "parameters": sim.scene.to_dict(),
            "sim": sim.state(),
            "rows": [dict(r) for r in rows],
            "handlers": [h.state() if hasattr(h, "state") else None for h in handlers],
            "wall_seconds": wall_seconds,
        }

        def write(tmp):
            with open(tmp, "wb") as fh:
                pickle.dump(payload, fh, protocol=pickle.HIGHEST_PROTOCOL)

        atomic_write(self.path, write)
        self.last = self.clock()
        self.saves += 1

    def done(self):
        """The run finished: the checkpoint has served."""
        self.path.unlink(missing_ok=True)

    @staticmethod
    def load(path, scene):
        """Read a checkpoint (a pickle this package wrote: load only your own files)."""
        try:
            with open(path, "rb") as fh:
                payload = pickle.load(fh)
        except FileNotFoundError:
            raise SceneError(str(path), "", "no checkpoint to resume from (was the run started with this --out?)") \
                from None
        except Exception as err:  # a truncated or foreign file
            raise SceneError(str(path), "", f"cannot read the checkpoint ({err.__class__.__name__}: {err})") from None
        if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
            raise SceneError(str(path), "", "not a crowdfv checkpoint")
        now = scene.to_dict()
        if payload["parameters"] != now:
            key = _first_difference(payload["parameters"], now)
            raise SceneError(scene.source, key, "differs from the checkpoint's scene; resume with the same scene "
                             "and --set options")
        return payload


def _first_difference(a, b, prefix=""):
    """The dotted key where two nested dicts first differ.

    >>> _first_difference({"run": {"cfl": 1.0, "t_end": 5}}, {"run": {"cfl": 0.5, "t_end": 5}})
    'run.cfl'
    """
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if a.get(k) != b.get(k):
                return _first_difference(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else k)
    return prefix or "scene"
