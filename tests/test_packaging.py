"""What a fresh installation holds: every package, the shipped scenes and data, and no compiled code.

The defect these guard against: numba's ``cache=True`` used to write ``*.nbi``/``*.nbc`` files
into the installed package's ``__pycache__``; ``pip uninstall`` (and the uninstall that
``pip install -e`` does) left them behind in a ``crowdfv/`` folder without ``__init__.py``, which
Python then imported as an empty namespace package from any folder but the checkout's root.
"""

import fnmatch
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

import crowdfv
from crowdfv._paths import examples_dir

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PACKAGE_DIR = Path(crowdfv.__file__).resolve().parent


def test_pyproject_lists_every_package_of_the_tree():
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    mapped = PYPROJECT["tool"]["setuptools"].get("package-dir", {})
    found = set()
    for top in ("crowdfv", "baselines"):
        for init in (ROOT / top).rglob("__init__.py"):
            found.add(".".join(init.parent.relative_to(ROOT).parts))
    for name, folder in mapped.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            found.add(".".join([name, *init.parent.relative_to(ROOT / folder).parts]))
    assert found == listed


def test_every_shipped_scene_and_data_file_is_package_data():
    globs = PYPROJECT["tool"]["setuptools"]["package-data"]["crowdfv.examples"]
    shipped = [p for p in (ROOT / "examples").rglob("*") if p.suffix in (".toml", ".tsv")]
    assert shipped
    for p in shipped:
        rel = p.relative_to(ROOT / "examples").as_posix()
        assert any(fnmatch.fnmatch(rel, g) and rel.count("/") == g.count("/") for g in globs), rel
    here = examples_dir()
    assert (here / "room.toml").is_file() and (here / "validation" / "kretz2006_bottleneck_flow.tsv").is_file()


def test_compiled_kernels_are_cached_outside_the_package(tmp_path):
    """A run compiles into ``$CROWDFV_CACHE_DIR`` and writes nothing into the package folder."""
    cache = tmp_path / "cache"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(CROWDFV_CACHE_DIR=str(cache), OPENBLAS_NUM_THREADS="1")
    code = ("import numpy as np\n"
            "from crowdfv.transport import _kernels as tk\n"
            "from crowdfv.congestion import _kernels as k\n"
            "rho = np.ones((3, 4)); out = np.empty_like(rho)\n"
            "tk.upwind_step(rho, np.zeros((3, 5)), np.zeros((4, 4)), 0.1, 1.0, out)\n"
            "k.gather_sorted(np.array([1, 3]), np.array([1.0, 2.0]), np.array([3]))\n")
    start = time.time() - 1.0
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    compiled = list(cache.rglob("*.nbi"))
    assert {p.name.split(".")[1].split("-")[0] for p in compiled} >= {"upwind_step", "gather_sorted"}
    assert all(cache / "numba" / crowdfv.__version__ in p.parents for p in compiled)
    inside = [p for p in PACKAGE_DIR.rglob("*") if p.suffix in (".nbi", ".nbc") and p.stat().st_mtime >= start]
    assert inside == []


def test_an_unwritable_cache_folder_compiles_in_memory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(CROWDFV_CACHE_DIR=str(blocker / "sub"), OPENBLAS_NUM_THREADS="1")
    code = ("import numpy as np\nfrom crowdfv.transport import _kernels as tk\n"
            "rho = np.ones((3, 4)); out = np.empty_like(rho)\n"
            "tk.upwind_step(rho, np.zeros((3, 5)), np.zeros((4, 4)), 0.1, 1.0, out); print(out.sum())\n")
    start = time.time() - 1.0
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path,
                       timeout=300)
    assert r.returncode == 0 and float(r.stdout) == 12.0, r.stderr
    assert [p for p in PACKAGE_DIR.rglob("*") if p.suffix in (".nbi", ".nbc") and p.stat().st_mtime >= start] == []


def test_the_cache_command_shows_and_clears_the_folder(tmp_path, monkeypatch, capsys):
    from crowdfv.cli import main

    monkeypatch.setenv("CROWDFV_CACHE_DIR", str(tmp_path))
    where = tmp_path / "numba" / crowdfv.__version__
    (where / "x").mkdir(parents=True)
    (where / "x" / "k.nbi").write_bytes(b"1234")
    assert main(["cache"]) == 0 and f"{where}: 1 files" in capsys.readouterr().out
    assert main(["cache", "--clear"]) == 0 and not where.exists()


@pytest.mark.slow
def test_the_readme_commands_in_order_in_one_fresh_venv(tmp_path):
    """The newcomer's sequence: install and run, then the editable install, then commands elsewhere."""
    venv = tmp_path / ".venv"
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "VIRTUAL_ENV", "PYTHONPATH")}
    env.update(CROWDFV_CACHE_DIR=str(tmp_path / "cache"), OPENBLAS_NUM_THREADS="1")
    py = venv / "bin" / "python"

    def sh(*cmd, cwd=ROOT):
        r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=env, cwd=cwd, timeout=900)
        assert r.returncode == 0, (cmd, r.stdout[-2000:], r.stderr[-2000:])
        return r

    sh(sys.executable, "-m", "venv", venv)
    sh(py, "-m", "pip", "install", "-q", ".")
    scene = ["run", ROOT / "examples" / "room.toml", "--set", "domain.cell=0.25", "--set", "run.t_end=3", "--quiet"]
    sh(venv / "bin" / "crowdfv", *scene, "--out", tmp_path / "a")
    sh(py, "-m", "pip", "install", "-q", "-e", ".")
    site = Path(sh(py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])").stdout.strip())
    assert not (site / "crowdfv").exists()  # nothing left behind by the uninstall
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    sh(venv / "bin" / "crowdfv", *scene, "--out", tmp_path / "b", cwd=elsewhere)
    sh(venv / "bin" / "crowdfv", "validate", "kretz", "--quick", "--out", tmp_path / "k", cwd=elsewhere)
    sh(py, ROOT / "examples" / "own_the_loop.py", "--cell", "0.25", "--t-end", "2", cwd=elsewhere)


def test_the_first_compilation_of_a_kernel_is_announced_once():
    import numba

    from crowdfv._jit import announce_compilation

    def ours(x):
        return x + 1

    def theirs(x):
        return x + 2

    ours.__module__ = "crowdfv.somewhere"
    said = []
    with announce_compilation(said.append):
        numba.njit(theirs)(1)           # not one of ours: nothing said
        assert said == []
        a, b = numba.njit(ours), numba.njit(lambda x: x)
        a(1)
        a(1.5)                          # a second specialisation compiles too: still one message
        b(1)
    assert len(said) == 1 and "compiling crowdfv's kernels" in said[0] and "cached in" in said[0]
    numba.njit(ours)(2)                 # outside the block: nothing
    assert len(said) == 1


@pytest.mark.slow
def test_warm_fills_the_cache_and_a_warm_run_compiles_nothing(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(CROWDFV_CACHE_DIR=str(tmp_path), OPENBLAS_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-m", "crowdfv", "cache", "--warm"], capture_output=True, text=True, env=env,
                       timeout=900)
    assert r.returncode == 0 and "compiled and cached" in r.stdout, r.stderr
    names = {p.name.split("-")[0] for p in tmp_path.rglob("*.nbi")}
    assert {"_multigrid_kernels.pcg", "_kernels.principal_csr", "_kernels.hancock_mc"} <= names
    code = ("import crowdfv.commands.cache as c, numba.core.event as e\n"
            "rec = e.RecordingListener()\n"
            "with e.install_listener('numba:compile', rec):\n    c.warm()\n"
            "print(len(rec.buffer))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 0 and r.stdout.strip() == "0", r.stderr
