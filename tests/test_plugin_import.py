"""``module:Class`` detectors import from the working directory, as ``python -m`` would."""

from __future__ import annotations

import sys

import pytest

from rotorfdi_bench.detectors import get_detector

PLUGIN = '''
from rotorfdi_bench.detectors.baselines import ObserverDetector


class MyObserver(ObserverDetector):
    name = "my-observer"
'''


def test_plugin_next_to_the_user_is_found(tmp_path, monkeypatch):
    (tmp_path / "my_plugin_mod.py").write_text(PLUGIN)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    monkeypatch.delitem(sys.modules, "my_plugin_mod", raising=False)
    det = get_detector("my_plugin_mod:MyObserver")
    assert type(det).__name__ == "MyObserver"


def test_missing_plugin_error_says_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=r"cannot import detector module 'no_such_plugin_xyz'.*PYTHONPATH"):
        get_detector("no_such_plugin_xyz:Detector")
