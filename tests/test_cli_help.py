"""``--help`` of every subcommand: a description, help for every option, no reST markup."""

from __future__ import annotations

import argparse
import re

import pytest

from rotorfdi_bench.cli.main import build_parser
from rotorfdi_bench.cli.options import DEFAULT_SENSORS, plain_text

_MARKUP = re.compile(r"``|:(meth|func|class|mod|data|attr|obj|exc|ref):`")


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


@pytest.mark.parametrize("name", sorted(_subparsers()))
def test_help_has_description_option_help_and_no_markup(name):
    p = _subparsers()[name]
    assert p.description and len(p.description) > 20, name
    for action in p._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"{name} {action.option_strings or action.dest}: no help"
    text = p.format_help()
    assert not _MARKUP.search(text), f"{name} --help shows reST markup"


def test_command_list_has_one_line_help_for_every_command():
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {ca.dest: ca.help for ca in action._choices_actions}
    assert set(helps) == set(_subparsers()) and all(helps.values())


def test_plain_text_strips_roles_and_literals():
    assert plain_text("see :meth:`Recording.save_npz` and ``x = 1``::") == (
        "see Recording.save_npz and x = 1:")
    assert plain_text(":func:`~rotorfdi_bench.harness.scoring.aggregate`") == "scoring.aggregate"


def test_model_and_design_share_one_default_sensor_count():
    subs = _subparsers()
    defaults = {n: subs[n].get_default("sensors") for n in ("model", "design")}
    assert defaults == {"model": DEFAULT_SENSORS, "design": DEFAULT_SENSORS}
