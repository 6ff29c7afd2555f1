"""``crowdfv bench WHICH``: benchmarks that print a table (never timed tests)."""

from __future__ import annotations

from ..cli import positive_int


def add_parser(sub):
    b = sub.add_parser("bench", help="benchmarks that print a table")
    b.add_argument("which", choices=("step",), help="step: one congested step, crowdfv's solver vs a naive one")
    b.add_argument("--n", type=positive_int, default=300, help="cells across the hall (default 300)")
    b.add_argument("--steps", type=positive_int, default=10, help="timed steps (default 10)")
    return b


def main(args) -> int:
    from ..bench import bench_step

    bench_step(n=args.n, steps=args.steps)
    return 0
