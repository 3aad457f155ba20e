"""Command line interface ``rotorfdi-bench`` (entry point :func:`main`).

One module per group of subcommands (``model``, ``data``, ``detectors``, ``bench``), each
with a ``register(subparsers)`` function; :mod:`.main` assembles them.
"""

from .main import build_parser, main

__all__ = ["build_parser", "main"]
