"""``crowdfv cache [--clear | --warm]``: where the compiled kernels are cached; clearing or filling it."""

from __future__ import annotations

import shutil


def add_parser(sub):
    c = sub.add_parser("cache", help="show (or --clear) the folder of the compiled kernels",
                       description="Compiled kernels (numba) are cached per user and per version, never inside "
                                   "the installed package; the first run after an installation compiles them. "
                                   "Set CROWDFV_CACHE_DIR to choose the folder.")
    what = c.add_mutually_exclusive_group()
    what.add_argument("--clear", action="store_true", help="delete this version's cached kernels")
    what.add_argument("--warm", action="store_true",
                      help="compile every kernel now (a few tiny runs), so that no later run pays for it")
    return c


#: a packed block large enough for the compiled projection paths (multigrid, compiled working set)
_WARM_SCENE = {"domain": {"bounds": [0, 0, 8, 7], "cell": 0.1, "exit": [{"rect": [7.9, 3, 8, 4]}]},
               "crowd": {"max_density": 1.0, "group": [{"rect": [0, 0, 6, 7], "density": 1.0}]},
               "run": {"t_end": 1.0}}


def warm():
    """Run a few steps of every compiled scheme on a packed scene: every kernel is compiled and cached."""
    from ..scene import LIMITERS, parse_scene
    from ..simulation import Simulation

    variants = [("upwind", "mc")] + [("muscl", lim) for lim in LIMITERS if lim != "superbee"]
    for scheme, limiter in variants:
        sim = Simulation(parse_scene({**_WARM_SCENE, "run": {**_WARM_SCENE["run"], "scheme": scheme,
                                                             "limiter": limiter}}))
        for _ in range(3):
            sim.step()


def main(args) -> int:
    from .._jit import cache_dir

    where = cache_dir()
    if args.warm:
        import time

        t0 = time.perf_counter()
        warm()
        print(f"compiled and cached the kernels in {where} ({time.perf_counter() - t0:.1f} s)")
        return 0
    if args.clear:
        shutil.rmtree(where, ignore_errors=True)
        print(f"removed {where}")
        return 0
    files = [p for p in where.rglob("*") if p.is_file()] if where.is_dir() else []
    size = sum(p.stat().st_size for p in files)
    print(f"{where}: {len(files)} files, {size / 2**20:.1f} MiB")
    return 0
