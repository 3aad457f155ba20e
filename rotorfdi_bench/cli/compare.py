"""Subcommand ``compare``: are two runs the same leaderboard?

::

    rotorfdi-bench compare benchmarks/leaderboard/quick runs/quick

Exit code 0 when every non-timing cell of the result CSVs is identical as text, 1 when
something differs (each difference printed, at most ``--max-lines``), 2 for bad input.
"""

from __future__ import annotations

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "compare", help="compare the result CSVs of two runs cell by cell (timing columns skipped)",
        description="Compare leaderboard.csv, leaderboard_by_*.csv and episodes.csv of two run "
                    "directories (or published leaderboard folders) as exact text, skipping "
                    "the wall-clock timing columns. Exit 0 when identical, 1 when they differ.")
    p.add_argument("left", help="first run directory")
    p.add_argument("right", help="second run directory")
    p.add_argument("--files", default=None, metavar="GLOBS",
                   help="comma-separated file patterns to compare "
                        "(default: leaderboard.csv,leaderboard_by_*.csv,episodes.csv)")
    p.add_argument("--max-lines", type=int, default=20, metavar="N",
                   help="print at most N differences (default 20)")
    p.set_defaults(func=_cmd_compare)


def _cmd_compare(args) -> int:
    from ..harness.compare import COMPARED_FILES, compare_runs

    if args.max_lines < 0:
        raise ValueError(f"--max-lines must be >= 0, got {args.max_lines}")
    files = tuple(f.strip() for f in args.files.split(",") if f.strip()) if args.files \
        else COMPARED_FILES
    if not files:
        raise ValueError("--files must name at least one file pattern")
    diffs = compare_runs(args.left, args.right, files)
    if not diffs:
        print(f"identical: {args.left} and {args.right} ({', '.join(files)}; "
              "timing columns skipped)")
        return 0
    for d in diffs[:args.max_lines]:
        print(d)
    more = len(diffs) - args.max_lines
    print(f"{len(diffs)} differences" + (f" ({more} not shown)" if more > 0 else ""))
    return 1
