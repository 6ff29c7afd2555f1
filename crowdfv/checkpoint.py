"""Checkpoints of a continuum run: data only (arrays and plain values in one ``.npz``), never code.

A :class:`Checkpointer` is both the run's checkpoint writer and its cadence
(:meth:`Checkpointer.due`: every ``every`` seconds of wall time); the run
loop (:mod:`crowdfv.run`) asks it after every step. :meth:`Checkpointer.load`
reads a checkpoint back and refuses, with the one-line
:class:`~crowdfv.scene.SceneError`, a file of another scene, another package
version or another format, a truncated or corrupted file, and anything that is
not a checkpoint of this package (a pickle included: it is never unpickled).

The file (:data:`CHECKPOINT_NAME`) is an ``.npz`` archive (``numpy.savez``,
read with ``allow_pickle=False``): a JSON header (member ``header``: the
format, the package version, the scene's parameters and their SHA-256, and the
*skeleton* of the saved state) and the state's arrays. :func:`flatten` turns
the nested state (dicts, lists, tuples, ``None``, numbers, strings, numpy
arrays and scalars, and instances of the classes in :data:`ALLOWED`, such as
the warm-start :class:`~crowdfv.congestion.RowValues` and the moved multigrid
hierarchy :class:`~crowdfv.congestion.GeometricSA` with its named tuples) into
named arrays and that skeleton; :func:`unflatten` rebuilds it field by field
without calling any code of the file's choosing. An array that is a view of
another saved array is saved as the view (offset, shape, strides), so the
rebuilt state shares memory exactly as the saved one did.

Examples
--------
>>> ticks = iter([0.0, 5.0, 12.0, 12.0])
>>> c = Checkpointer("unused.npz", every=10.0, clock=lambda: next(ticks))
>>> c.due(), c.due()
(False, True)
>>> import numpy as np
>>> a = np.arange(6.0)
>>> skeleton, arrays = flatten({"a": a, "head": a[:2], 0.5: (None, "x", np.int64(3))})
>>> back = unflatten(skeleton, arrays)
>>> back["head"].base is back["a"], back[0.5]
(True, (None, 'x', np.int64(3)))
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
import zipfile
from pathlib import Path

import numpy as np

from . import __version__
from .congestion import multigrid as _mg
from .congestion.problem import RowValues
from .output import atomic_open
from .scene import SceneError

__all__ = ["Checkpointer", "CHECKPOINT_NAME", "CHECKPOINT_FORMAT", "LEGACY_CHECKPOINT_NAME", "ALLOWED", "flatten",
           "unflatten", "scene_hash", "StateError"]

#: file name of the checkpoint in an output folder
CHECKPOINT_NAME = "checkpoint.npz"
#: the pickle checkpoints of earlier versions: refused, never opened
LEGACY_CHECKPOINT_NAME = "checkpoint.pkl"
#: ``header["format"]`` of the checkpoints this package writes and reads
CHECKPOINT_FORMAT = 2
#: the archive member holding the JSON header
HEADER = "header"
#: the first bytes of a zip archive (an ``.npz``)
_ZIP_MAGIC = b"PK\x03\x04"


def _allowed(*classes):
    return {f"{c.__module__}.{c.__qualname__}": c for c in classes}


#: the classes a checkpoint may hold, by their dotted names: rebuilt field by field
#: (named tuples from their values, the others from their attributes), no constructor called
ALLOWED = _allowed(RowValues, _mg.GeometricSA, _mg.Frame, _mg.Stencils, _mg.FirstLevel, _mg.SecondLevel,
                   _mg.Geometry, _mg.Operators, _mg.Level)
_NAMES = {cls: name for name, cls in ALLOWED.items()}


class StateError(ValueError):
    """A state that :func:`flatten` cannot save, or a skeleton that :func:`unflatten` cannot rebuild."""


# ----------------------------------------------------------------------
# the serialiser: nested state <-> (JSON skeleton, named arrays)
# ----------------------------------------------------------------------
def _is_namedtuple(x):
    return isinstance(x, tuple) and hasattr(type(x), "_fields")


def _ultimate_base(a):
    b = a
    while isinstance(b.base, np.ndarray):
        b = b.base
    return b


def _fields(obj):
    """The attributes that describe ``obj`` (its ``__getstate__``: GeometricSA leaves its work arrays out)."""
    state = obj.__getstate__()
    if not isinstance(state, dict):
        raise StateError(f"{type(obj).__qualname__}: no attribute dictionary to save")
    return state


def flatten(state):
    """The JSON skeleton and the named arrays of a nested state (see :func:`unflatten`).

    Parameters
    ----------
    state : object
        Dicts (keys: strings, numbers, booleans or ``None``), lists, tuples,
        ``None``, booleans, numbers, strings, numpy arrays (not of dtype
        ``object``) and scalars, instances of :data:`ALLOWED`.

    Returns
    -------
    skeleton : JSON-serialisable
    arrays : dict of str to ndarray
        Each array once: an array reached twice is saved once and rebuilt as one;
        a view of another saved array is saved as a view of it.

    Raises
    ------
    StateError
        For anything else (a function, an object of another class, an object array).

    >>> flatten([1, 2.5, "a", None, float("inf")])[0]
    {'list': [1, 2.5, 'a', None, {'float': 'inf'}]}
    """
    reached = {}

    def collect(x):  # every array object reached, so that views of them can be saved as views
        if isinstance(x, np.ndarray):
            reached[id(x)] = x
        elif isinstance(x, dict):
            for _k, v in x.items():
                collect(v)
        elif isinstance(x, (list, tuple)):
            for v in x:
                collect(v)
        elif type(x) in _NAMES and not _is_namedtuple(x):
            for v in _fields(x).values():
                collect(v)

    collect(state)
    arrays, names, views = {}, {}, {}

    def array(a):
        if a.dtype.hasobject:
            raise StateError("an array of Python objects cannot be saved as data")
        if id(a) in names:
            return {"array": names[id(a)]}
        base = _ultimate_base(a)
        if base is not a and id(base) in reached and base.flags.c_contiguous and base.dtype == a.dtype:
            node = {"view": array(base)["array"], "offset": int(a.__array_interface__["data"][0]
                                                                 - base.__array_interface__["data"][0]),
                    "shape": list(a.shape), "strides": list(a.strides)}
            name = f"v{len(names)}"
            names[id(a)] = name
            views[name] = node
            return {"array": name}
        name = f"a{len(names)}"
        names[id(a)] = name
        arrays[name] = np.ascontiguousarray(a)
        return {"array": name}

    def enc(x):
        if x is None or type(x) in (bool, int, str):
            return x
        if type(x) is float:
            return x if math.isfinite(x) else {"float": repr(x)}
        if isinstance(x, np.ndarray):
            return array(x)
        if isinstance(x, np.generic):
            a = np.asarray(x)
            if a.dtype.hasobject:
                raise StateError("a numpy object scalar cannot be saved as data")
            name = f"s{len(arrays)}"
            arrays[name] = a
            return {"scalar": name}
        if isinstance(x, dict):
            for k in x:
                if not (k is None or type(k) in (bool, int, float, str)):
                    raise StateError(f"a dictionary key of type {type(k).__qualname__} cannot be saved")
            return {"dict": [[enc(k), enc(v)] for k, v in x.items()]}
        cls = type(x)
        if cls in _NAMES:
            if _is_namedtuple(x):
                return {"namedtuple": _NAMES[cls], "values": [enc(v) for v in x]}
            return {"object": _NAMES[cls], "fields": [[k, enc(v)] for k, v in _fields(x).items()]}
        if cls is list:
            return {"list": [enc(v) for v in x]}
        if cls is tuple:
            return {"tuple": [enc(v) for v in x]}
        raise StateError(f"a {cls.__module__}.{cls.__qualname__} cannot be saved as data (not in ALLOWED)")

    skeleton = enc(state)
    return ({"views": views, "root": skeleton} if views else skeleton), arrays


_FLOATS = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


def unflatten(skeleton, arrays):
    """Rebuild what :func:`flatten` saved; ``arrays``: a mapping of names to arrays.

    Only the node types :func:`flatten` writes are read, only the classes of
    :data:`ALLOWED` are instantiated (``cls.__new__`` and their attributes set,
    or a named tuple made of its values): nothing in the skeleton chooses code
    to run. Raises :class:`StateError` on any other skeleton.

    >>> unflatten(*flatten({"z": (1, [2.0, None])}))
    {'z': (1, [2.0, None])}
    """
    views, built = {}, {}
    if isinstance(skeleton, dict) and set(skeleton) == {"views", "root"}:
        views, skeleton = skeleton["views"], skeleton["root"]
        if not isinstance(views, dict):
            raise StateError("the views are not a table")

    def named(name):
        if not isinstance(name, str):
            raise StateError("an array name is not a string")
        if name in built:
            return built[name]
        if name in views:
            v = views[name]
            try:
                base = named(v["view"])
                a = np.ndarray(tuple(v["shape"]), dtype=base.dtype, buffer=base, offset=int(v["offset"]),
                               strides=tuple(v["strides"]))
            except (KeyError, TypeError, ValueError) as err:
                raise StateError(f"view {name}: {err}") from None
        elif name in arrays:
            a = arrays[name]
        else:
            raise StateError(f"array {name!r} is missing")
        built[name] = a
        return a

    def dec(n):
        if n is None or isinstance(n, (bool, int, float, str)):
            return n
        if isinstance(n, dict) and len(n) == 1:
            (tag, v), = n.items()
            if tag == "float" and v in _FLOATS:
                return _FLOATS[v]
            if tag == "array":
                return named(v)
            if tag == "scalar":
                a = named(v)
                if a.ndim != 0:
                    raise StateError(f"scalar {v!r} is not 0-dimensional")
                return a[()]
            if tag in ("list", "tuple") and isinstance(v, list):
                items = [dec(x) for x in v]
                return items if tag == "list" else tuple(items)
            if tag == "dict" and isinstance(v, list):
                out = {}
                for pair in v:
                    if not (isinstance(pair, list) and len(pair) == 2):
                        raise StateError("a dictionary entry is not a pair")
                    k = dec(pair[0])
                    if not (k is None or isinstance(k, (bool, int, float, str))):
                        raise StateError("a dictionary key is not a plain value")
                    out[k] = dec(pair[1])
                return out
        if isinstance(n, dict) and set(n) == {"namedtuple", "values"}:
            cls = _allowed_class(n["namedtuple"])
            if not _is_namedtuple_class(cls) or not isinstance(n["values"], list) \
                    or len(n["values"]) != len(cls._fields):
                raise StateError(f"{n['namedtuple']}: not its fields")
            return cls._make(dec(x) for x in n["values"])
        if isinstance(n, dict) and set(n) == {"object", "fields"}:
            cls = _allowed_class(n["object"])
            if _is_namedtuple_class(cls) or not isinstance(n["fields"], list):
                raise StateError(f"{n['object']}: not an object")
            fields = {}
            for pair in n["fields"]:
                if not (isinstance(pair, list) and len(pair) == 2 and isinstance(pair[0], str)
                        and pair[0].isidentifier() and not pair[0].startswith("__")):
                    raise StateError(f"{n['object']}: a field name is not an attribute name")
                fields[pair[0]] = dec(pair[1])
            if dataclasses.is_dataclass(cls) and set(fields) != {f.name for f in dataclasses.fields(cls)}:
                raise StateError(f"{n['object']}: not its fields")
            obj = object.__new__(cls)
            obj.__dict__.update(fields)
            return obj
        raise StateError("an unknown node in the skeleton")

    return dec(skeleton)


def _allowed_class(name):
    cls = ALLOWED.get(name) if isinstance(name, str) else None
    if cls is None:
        raise StateError(f"class {name!r} is not one a checkpoint may hold")
    return cls


def _is_namedtuple_class(cls):
    return issubclass(cls, tuple) and hasattr(cls, "_fields")


# ----------------------------------------------------------------------
# the checkpoint file
# ----------------------------------------------------------------------
def _canonical(parameters):
    return json.dumps(parameters, sort_keys=True, separators=(",", ":"))


def scene_hash(scene):
    """SHA-256 of the canonical JSON (sorted keys) of ``scene.to_dict()``.

    >>> from crowdfv.scene import parse_scene
    >>> s = parse_scene({"domain": {"bounds": [0, 0, 1, 1], "cell": 0.5}, "run": {"t_end": 1}})
    >>> scene_hash(s) == scene_hash(s.replace(run__t_end=1.0)), scene_hash(s) == scene_hash(s.replace(run__cfl=0.3))
    (True, False)
    """
    return hashlib.sha256(_canonical(scene.to_dict()).encode()).hexdigest()


class Checkpointer:
    """Saves the whole run (state, rows, handler states) to ``path`` every ``every`` seconds of wall time.

    Written atomically (temporary file, then rename) as data only (see the module),
    with the scene's parameters and their hash, the package version and the format;
    :meth:`load` refuses a checkpoint of another scene, version or format.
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
            "sim": sim.state(copy=False),  # (written out at once: no copy needed)
            "rows": list(rows),
            "handlers": [h.state() if hasattr(h, "state") else None for h in handlers],
            "wall_seconds": float(wall_seconds),
        }
        write_checkpoint(self.path, payload, sim.scene)
        self.last = self.clock()
        self.saves += 1

    def done(self):
        """The run finished: the checkpoint has served."""
        self.path.unlink(missing_ok=True)

    @staticmethod
    def load(path, scene):
        """Read a checkpoint of ``scene`` (:func:`read_checkpoint`)."""
        return read_checkpoint(path, scene)


def write_checkpoint(path, payload, scene):
    """Write ``payload`` (a nested state, see :func:`flatten`) of a run of ``scene`` to ``path``, atomically."""
    skeleton, arrays = flatten(payload)
    parameters = scene.to_dict()
    header = {"format": CHECKPOINT_FORMAT, "crowdfv": __version__, "scene_sha256": scene_hash(scene),
              "parameters": parameters, "state": skeleton}
    text = json.dumps(header, separators=(",", ":"))
    with atomic_open(path, "wb") as fh:
        np.savez(fh, **{HEADER: np.frombuffer(text.encode(), dtype=np.uint8)}, **arrays)


def read_checkpoint(path, scene):
    """The payload of the checkpoint at ``path`` (``{"sim", "rows", "handlers", "wall_seconds"}``).

    Raises
    ------
    crowdfv.scene.SceneError
        One line naming the file (or the scene key that differs) and what is
        wrong: no checkpoint, a pickle checkpoint of an earlier version (never
        opened), not a crowdfv checkpoint, truncated or corrupted, another
        format or package version, another scene.
    """
    path = Path(path)
    src = str(path)
    if not path.exists():
        legacy = path.with_name(LEGACY_CHECKPOINT_NAME)
        if legacy.exists():
            raise SceneError(str(legacy), "", "a pickle checkpoint of an earlier crowdfv: it is not loaded (a pickle "
                             "can run code); run the scene again without --resume")
        raise SceneError(src, "", "no checkpoint to resume from (was the run started with this --out?)")
    try:
        with open(path, "rb") as fh:
            magic = fh.read(len(_ZIP_MAGIC))
    except OSError as err:
        raise SceneError(src, "", f"cannot read the checkpoint ({err.strerror or err})") from None
    if magic != _ZIP_MAGIC:
        raise SceneError(src, "", "not a crowdfv checkpoint (not an .npz archive; it is not loaded)")
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            if HEADER not in z.files:
                raise SceneError(src, "", "not a crowdfv checkpoint (no header)")
            raw = z[HEADER]
            if raw.dtype != np.uint8 or raw.ndim != 1:
                raise SceneError(src, "", "not a crowdfv checkpoint (no header)")
            header = json.loads(raw.tobytes().decode("utf-8"))
            if not isinstance(header, dict) or "format" not in header:
                raise SceneError(src, "", "not a crowdfv checkpoint (no header)")
            _check_header(src, header, scene)
            arrays = {name: z[name] for name in z.files if name != HEADER}  # every member read: CRCs checked
    except SceneError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, EOFError, OSError, KeyError, RecursionError,
            MemoryError) as err:
        raise SceneError(src, "", f"truncated or corrupted checkpoint ({err.__class__.__name__}: "
                         f"{str(err)[:200]})") from None
    try:
        payload = unflatten(header.get("state"), arrays)
    except (StateError, RecursionError) as err:
        raise SceneError(src, "", f"corrupted checkpoint ({err})") from None
    if not (isinstance(payload, dict) and {"sim", "rows", "handlers", "wall_seconds"} <= set(payload)
            and isinstance(payload["sim"], dict) and isinstance(payload["rows"], list)
            and isinstance(payload["handlers"], list)):
        raise SceneError(src, "", "corrupted checkpoint (not the state of a run)")
    return payload


def _check_header(src, header, scene):
    if header.get("format") != CHECKPOINT_FORMAT:
        raise SceneError(src, "", f"checkpoint format {header.get('format')!r}, this crowdfv reads format "
                         f"{CHECKPOINT_FORMAT}: run the scene again without --resume")
    if header.get("crowdfv") != __version__:
        raise SceneError(src, "", f"written by crowdfv {header.get('crowdfv')}, this is crowdfv {__version__}: "
                         "resume with the version that wrote it, or run the scene again without --resume")
    if header.get("scene_sha256") != scene_hash(scene):
        now = json.loads(_canonical(scene.to_dict()))
        key = _first_difference(header.get("parameters"), now)
        raise SceneError(scene.source, key, "differs from the checkpoint's scene; resume with the same scene "
                         "and --set options")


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
