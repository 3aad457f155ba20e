"""Command line interface ``rotorfdi-bench``.

Each group of subcommands lives in its own module with a ``register(subparsers)``
function that adds its parsers and sets ``func`` (called with the parsed args,
returns an exit code). This keeps the CLI one entry point without one big file.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["main", "build_parser", "USER_ERRORS"]

#: Modules contributing subcommands, in help order.
COMMAND_MODULES = (
    "rotorfdi_bench.cli.model",  # model
    "rotorfdi_bench.cli.data",  # generate
    "rotorfdi_bench.cli.detectors",  # design, reproduce
    "rotorfdi_bench.cli.bench",  # run, leaderboard, report
    "rotorfdi_bench.cli.cache",  # cache
    "rotorfdi_bench.cli.compare",  # compare
)


#: Errors that mean bad input or a bad place, not a bug: one line and exit code 2.
#: ValueError covers the package's validation errors (each names the parameter, the
#: value and the allowed range; TOML and JSON decode errors are ValueErrors too); the
#: OSError subclasses are paths that do not exist, are of the wrong kind or may not be
#: written (their message names the path). Anything else (TypeError, KeyError, ...) is
#: a bug and keeps its traceback.
USER_ERRORS = (ValueError, FileNotFoundError, FileExistsError, NotADirectoryError,
               IsADirectoryError, PermissionError)


def build_parser() -> argparse.ArgumentParser:
    from ..utils.version import __version__

    parser = argparse.ArgumentParser(
        prog="rotorfdi-bench",
        description="Fault detection benchmark for gyroscopic rotor systems.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        # a group that fails to import is an error: never a CLI silently missing commands
        module = importlib.import_module(name)
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:  # bad user input: one clear line, no traceback
        print(f"rotorfdi-bench {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
