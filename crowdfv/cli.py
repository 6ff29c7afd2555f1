"""Command line: ``crowdfv run SCENE --out DIR [--set KEY=VALUE ...]`` and friends.

Each subcommand lives in :mod:`crowdfv.commands` as a module with
``add_parser(subparsers)`` and ``main(args) -> int``. Bad input (scene files,
flags) prints one line ``error: ...`` naming the file or the key and exits
with status 2; nothing else raises out of here.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ._jit import announce_compilation

__all__ = ["main", "build_parser", "UsageError", "COMMANDS"]

#: subcommand modules, in the order ``crowdfv --help`` lists them
COMMANDS = ("run", "verify", "compare", "plot", "bench", "validate", "cache", "sweep")


class UsageError(Exception):
    """A bad command line (printed as one line, exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(f"{self.prog}: {message}")


def positive_int(text):
    """argparse type: an integer >= 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def positive_float(text):
    """argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (v > 0 and v != float("inf")):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return v


def _module(name):
    return importlib.import_module(f"crowdfv.commands.{name}")


def build_parser():
    p = _Parser(prog="crowdfv", description="Macroscopic crowd evacuation with hard congestion.")
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    for name in COMMANDS:
        _module(name).add_parser(sub)
    return p


def _say_on_a_terminal(message):
    if sys.stderr.isatty():
        print(message, file=sys.stderr, flush=True)


def main(argv=None) -> int:
    """Entry point of the ``crowdfv`` command; returns the exit status."""
    from .scene import SceneError
    from .simulation import SolverError

    try:
        args = build_parser().parse_args(argv)
        if args.version:
            from . import __version__

            print(__version__)
            return 0
        if args.command is None:
            raise UsageError(f"crowdfv: a command is required ({', '.join(COMMANDS)}); see crowdfv --help")
        with announce_compilation(_say_on_a_terminal):
            return _module(args.command).main(args)
    except (UsageError, SceneError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except SolverError as err:
        print(f"error: solver: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("error: interrupted; the outputs written so far are kept", file=sys.stderr)
        return 130
