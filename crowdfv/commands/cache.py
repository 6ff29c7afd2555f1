"""``crowdfv cache [--clear]``: where the compiled kernels are cached, and removing them."""

from __future__ import annotations

import shutil


def add_parser(sub):
    c = sub.add_parser("cache", help="show (or --clear) the folder of the compiled kernels",
                       description="Compiled kernels (numba) are cached per user and per version, never inside "
                                   "the installed package; the first run after an installation compiles them. "
                                   "Set CROWDFV_CACHE_DIR to choose the folder.")
    c.add_argument("--clear", action="store_true", help="delete this version's cached kernels")
    return c


def main(args) -> int:
    from .._jit import cache_dir

    where = cache_dir()
    if args.clear:
        shutil.rmtree(where, ignore_errors=True)
        print(f"removed {where}")
        return 0
    files = [p for p in where.rglob("*") if p.is_file()] if where.is_dir() else []
    size = sum(p.stat().st_size for p in files)
    print(f"{where}: {len(files)} files, {size / 2**20:.1f} MiB")
    return 0
