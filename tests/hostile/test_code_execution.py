"""No code execution from data: suites, import paths, stored designs.

Part of the hostile-input probes of issue 12 (docs/RELIABILITY.md tabulates them).
"""

from __future__ import annotations

import pickle
import shutil
import stat
from pathlib import Path

import pytest
from hostile_helpers import (
    PWNED,
    ShellOnUnpickle,
    fake_run,
    suite_toml,
)
from test_runner import make_suite

from rotorfdi_bench.cli.main import main as cli_main
from rotorfdi_bench.detectors.registry import detector_class, get_detector
from rotorfdi_bench.harness.runner import parse_detector_list
from rotorfdi_bench.harness.suites import Suite, load_suite


def test_suite_file_naming_os_system_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    evil = tmp_path / "evil.toml"
    evil.write_text(suite_toml('["os:system"]', f'[detectors."os:system"]\ncommand = '
                                                 f'"touch {PWNED}"\n'))
    rc = cli_main(["run", "--suite", str(evil), "--out", str(tmp_path / "o"),
                   "--workers", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "'os:system' is not a registered detector" in err and "--detector" in err
    assert not (tmp_path / PWNED).exists()


def test_suite_names_only_registered_detectors():
    suite = make_suite()
    bad = Suite.from_dict({**suite.to_dict(), "suite": {**suite.to_dict()["suite"],
                                                         "detectors": ["mypkg.mod:Det"]}})
    with pytest.raises(ValueError, match="not a registered detector"):
        parse_detector_list(None, (), bad)
    # the same import path typed by the user is allowed (and marked as such)
    spec, = parse_detector_list(None, ["mypkg.mod:Det"], bad)
    assert spec.allow_import is True
    assert all(not s.allow_import for s in parse_detector_list(
        None, (), Suite.from_dict({**suite.to_dict(), "suite": {
            **suite.to_dict()["suite"], "detectors": ["uio", "mmp"]}})))


@pytest.mark.parametrize("path", ["os:system", "builtins:eval", "subprocess:call",
                                  "os.path:join", "json:loads"])
def test_import_path_must_name_a_detector_class(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="not a detector class.*refused without calling"):
        get_detector(path, command=f"touch {PWNED}")
    assert not (tmp_path / PWNED).exists()


def test_cli_detector_os_system_fails_safely(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    suite = tmp_path / "s.toml"
    suite.write_text(suite_toml('["uio"]'))
    rc = cli_main(["run", "--suite", str(suite), "--detector", "os:system",
                   "--out", str(tmp_path / "o"), "--workers", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "detector 'os:system' is a builtin_function_or_method, not a detector class" in err
    assert not (tmp_path / PWNED).exists()


def test_data_names_cannot_import(monkeypatch):
    with pytest.raises(ValueError, match="only when given on the command line"):
        detector_class("rotorfdi_bench.detectors.observer:ObserverDetector",
                       allow_import=False)
    assert detector_class("observer", allow_import=False).__name__ == "ObserverDetector"


def test_builtin_names_resolve_before_entry_points(monkeypatch):
    import rotorfdi_bench.detectors.registry as registry

    class Shadow:
        name = "uio"

        @staticmethod
        def load():
            raise AssertionError("an entry point shadowed a built-in name")

    monkeypatch.setattr(registry, "_entry_points", lambda: {"uio": Shadow()})
    assert detector_class("uio").__name__ == "UIODetector"


def test_planted_file_does_not_shadow_builtin_suite(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "quick").write_text(suite_toml('["os:system"]', name="quick"))
    builtin = load_suite("quick")
    assert Path(builtin.path).parent.name == "suites" and "os:system" not in builtin.detectors
    # a path must look like a path
    planted = load_suite("./quick")
    assert planted.detectors == ("os:system",)
    with pytest.raises(ValueError, match="not a suite name"):
        load_suite("qu ick")


def test_crafted_design_pickle_is_never_unpickled(tmp_path):
    first, _ = fake_run(tmp_path)
    assert first.n_fits == 1
    pkl, = (tmp_path / "run" / "designs").glob("*.pkl")
    pkl.write_bytes(pickle.dumps(ShellOnUnpickle(tmp_path / PWNED)))
    # remove the results so that the design is needed again
    shutil.rmtree(tmp_path / "run" / "results")
    again, msgs = fake_run(tmp_path)
    assert not (tmp_path / PWNED).exists()
    assert again.n_fits == 1 and again.n_computed == 4
    assert any(str(pkl) in m and "design will be recomputed" in m for m in msgs)


def test_design_of_another_machine_is_refitted(tmp_path, monkeypatch):
    fake_run(tmp_path)
    shutil.rmtree(tmp_path / "run" / "results")
    monkeypatch.setenv("ROTORFDI_BENCH_CACHE", str(tmp_path / "other-machine"))
    again, msgs = fake_run(tmp_path)
    assert again.n_fits == 1
    assert any("not signed by this machine" in m for m in msgs)
    # on the machine that signed it, the design is reused
    shutil.rmtree(tmp_path / "run" / "results")
    third, _ = fake_run(tmp_path)
    assert third.n_fits == 0


def test_machine_key_is_private(tmp_path):
    from rotorfdi_bench.utils.integrity import KEY_FILE_NAME, cache_root, sign

    sign(b"x", "t")
    key = cache_root() / KEY_FILE_NAME
    assert stat.S_IMODE(key.stat().st_mode) == 0o600
