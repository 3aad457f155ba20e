"""Shared pieces of the subcommand parsers: one way to add a command and common options.

Every subcommand is added with :func:`add_command` (a one-line ``help`` for the command
list, a ``description`` for ``COMMAND --help`` with reST markup turned into plain text),
and the options several commands share come from one place, so they read the same
everywhere: :func:`add_sensors_option`, :func:`add_json_option`, :func:`add_format_option`.
"""

from __future__ import annotations

import argparse
import re

__all__ = ["DEFAULT_SENSORS", "TABLE_FORMATS", "plain_text", "add_command",
           "add_sensors_option", "add_json_option", "add_format_option"]

#: Default sensor layout of ``model`` and ``design``: the paper's 8-sensor rig (also the
#: default of a scenario); ``--sensors 4`` is the 4-sensor test rig.
DEFAULT_SENSORS = 8

#: ``--format`` choices of the table-printing commands (``text``: for people).
TABLE_FORMATS = ("text", "markdown", "csv", "json")

_ROLE = re.compile(r":(?:meth|func|class|mod|data|attr|obj|exc|ref):`~?([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")


def plain_text(text: str) -> str:
    """``text`` without reST markup: ``x`` -> x, :meth:`~a.B.c` -> B.c, ``::`` -> ``:``."""
    def role(m: re.Match) -> str:
        target = m.group(1)
        parts = target.split(".")
        return ".".join(parts[-2:]) if len(parts) > 1 else target

    text = _ROLE.sub(role, text)
    text = _LITERAL.sub(r"\1", text)
    return re.sub(r"::\s*$", ":", text, flags=re.MULTILINE)


def add_command(subparsers, name: str, help: str, description: str, func,
                raw: bool = False) -> argparse.ArgumentParser:
    """Add subcommand ``name`` calling ``func(args)``; ``raw`` keeps the description's
    line breaks (for lists and examples)."""
    kwargs = {"formatter_class": argparse.RawDescriptionHelpFormatter} if raw else {}
    p = subparsers.add_parser(name, help=help, description=plain_text(description), **kwargs)
    p.set_defaults(func=func)
    return p


def add_sensors_option(p: argparse.ArgumentParser, what: str) -> None:
    """``--sensors 4|8`` (default :data:`DEFAULT_SENSORS`)."""
    p.add_argument("--sensors", type=int, choices=(4, 8), default=DEFAULT_SENSORS,
                   help=f"sensor layout {what}: 8 = the paper's rig, 4 = the test rig "
                        f"(default {DEFAULT_SENSORS})")


def add_json_option(p: argparse.ArgumentParser, what: str) -> None:
    """``--json``: print ``what`` as one JSON object."""
    p.add_argument("--json", action="store_true", help=f"print {what} as one JSON object")


def add_format_option(p: argparse.ArgumentParser, html: bool = False) -> None:
    """``--format text|markdown|csv|json`` (``html``: also ``html``) of a printed table."""
    p.add_argument("--format", choices=TABLE_FORMATS + (("html",) if html else ()),
                   default="text",
                   help="text: aligned table with readable headers, units and a legend "
                        "(default); markdown: the same as a GitHub table; csv / json: the "
                        "raw CSV columns in SI units, for machines"
                        + ("; html: one self-contained page of every directory given "
                           "(tables, breakdowns and the PNGs of DIR/report)" if html else ""))
