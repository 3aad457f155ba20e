"""The package root: its ``__all__`` names resolve, lazily, to the layers' own objects."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest
from optional_extras import importorskip_extra

import rotorfdi_bench
from rotorfdi_bench.detectors.registry import BUILTIN_DETECTORS

MAIN_ENTRY_POINTS = ("make_episode", "DesignKit", "load_suite", "run_suite", "load_leaderboard")
DETECTOR_CLASSES = ("UIODetector", "MMPDetector", "ObserverDetector", "SignalDetector",
                    "OracleDetector", "RiccatiDetector")


def test_all_lists_the_main_entry_points_and_every_builtin_detector_class():
    assert set(MAIN_ENTRY_POINTS) | set(DETECTOR_CLASSES) <= set(rotorfdi_bench.__all__)
    assert len(rotorfdi_bench.__all__) == len(set(rotorfdi_bench.__all__))
    builtin = {path.rsplit(":", 1)[1] for path in BUILTIN_DETECTORS.values()}
    assert builtin == set(DETECTOR_CLASSES)


@pytest.mark.parametrize("name", rotorfdi_bench.__all__)
def test_every_public_name_is_the_object_of_its_home_module(name):
    obj = getattr(rotorfdi_bench, name)
    if name == "__version__":
        assert isinstance(obj, str) and obj
        return
    home = importlib.import_module(obj.__module__)
    assert getattr(home, obj.__qualname__) is obj
    assert name in dir(rotorfdi_bench)


def test_detector_classes_are_the_registry_classes():
    for name, path in BUILTIN_DETECTORS.items():
        module, cls = path.split(":")
        assert getattr(rotorfdi_bench, cls) is getattr(importlib.import_module(module), cls), name


def test_unknown_name_raises_attribute_error():
    with pytest.raises(AttributeError, match="has no attribute 'no_such_thing'"):
        rotorfdi_bench.no_such_thing  # noqa: B018


def test_import_is_cheap():
    """``import rotorfdi_bench`` loads no layer beyond utils, and no numerics stack."""
    code = ("import sys, rotorfdi_bench; "
            "print(' '.join(sorted(m for m in sys.modules if m.startswith("
            "('rotorfdi_bench.', 'scipy', 'cvxpy', 'pandas', 'matplotlib')))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert set(out) <= {"rotorfdi_bench.utils", "rotorfdi_bench.utils.version"}, out


def test_public_functions_document_every_parameter_and_the_return():
    """numpydoc validation of the main entry points (PR01/PR02/PR07: parameters, RT01)."""
    validate = importorskip_extra("numpydoc.validate", "docs").validate
    problems = {}
    for name in rotorfdi_bench.__all__:
        obj = getattr(rotorfdi_bench, name)
        if not callable(obj) or isinstance(obj, type):  # classes: dataclass attributes
            continue
        codes = {"PR01", "PR02", "PR07", "RT01"}
        errors = [e for e in validate(f"{obj.__module__}.{obj.__qualname__}")["errors"]
                  if e[0] in codes]
        if errors:
            problems[name] = errors
    assert problems == {}
