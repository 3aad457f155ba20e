"""``module:Class`` detectors import from the working directory, as ``python -m`` would."""

from __future__ import annotations

import sys

import pytest

from rotorfdi_bench.detectors import get_detector

PLUGIN = """
from rotorfdi_bench.detectors.observer import ObserverDetector


class MyObserver(ObserverDetector):
    name = "my-observer"
"""


def test_plugin_next_to_the_user_is_found(tmp_path, monkeypatch):
    (tmp_path / "my_plugin_mod.py").write_text(PLUGIN)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    monkeypatch.delitem(sys.modules, "my_plugin_mod", raising=False)
    det = get_detector("my_plugin_mod:MyObserver")
    assert type(det).__name__ == "MyObserver"


def test_missing_plugin_error_says_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(
        ValueError, match=r"cannot import detector module 'no_such_plugin_xyz'.*PYTHONPATH"
    ):
        get_detector("no_such_plugin_xyz:Detector")


def test_edited_plugin_is_recomputed_not_reused(tmp_path, monkeypatch):
    """Resume reuses results only for the same code: editing a plugin invalidates them."""
    import dataclasses

    from rotorfdi_bench.harness.runner import parse_detector_list, run_suite
    from rotorfdi_bench.harness.suites import load_suite

    plugin_dir = tmp_path / "plug"
    plugin_dir.mkdir()
    module = plugin_dir / "edited_plugin_mod.py"
    module.write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(plugin_dir))
    monkeypatch.delitem(sys.modules, "edited_plugin_mod", raising=False)
    suite = dataclasses.replace(
        load_suite("quick"), n_test_episodes=2, n_calibration_episodes=2, n_examples=0
    )
    specs = parse_detector_list(None, ["edited_plugin_mod:MyObserver"], suite)
    first = run_suite(suite, specs, tmp_path / "run", workers=1, progress=False)
    assert first.n_computed == 2
    again = run_suite(suite, specs, tmp_path / "run", workers=1, progress=False)
    assert (again.n_computed, again.n_reused) == (0, 2)
    module.write_text(PLUGIN + "\n# a change of the detector's code\n")
    edited = run_suite(suite, specs, tmp_path / "run", workers=1, progress=False)
    assert edited.n_computed == 2 and edited.n_reused == 0
    assert len(edited.leaderboard) == 1 and len(edited.episodes) == 2


@pytest.mark.parametrize("missing", ["rotorfdi_bench.cli.no_such_group",
                                     "rotorfdi_bench_no_such_package.cli"])
def test_cli_subcommand_group_that_fails_to_import_raises(monkeypatch, missing):
    """A command group that cannot be imported is an error, never silently left out."""
    import importlib

    cli_main = importlib.import_module("rotorfdi_bench.cli.main")  # the module, not main()
    monkeypatch.setattr(cli_main, "COMMAND_MODULES", (*cli_main.COMMAND_MODULES, missing))
    with pytest.raises(ModuleNotFoundError, match=missing.split(".")[0]):
        cli_main.build_parser()


def test_cli_has_every_subcommand_group():
    from rotorfdi_bench.cli.main import build_parser

    parser = build_parser()
    commands = set(parser._subparsers._group_actions[0].choices)
    assert {"model", "generate", "design", "reproduce", "run", "leaderboard",
            "report"} <= commands
