"""``evaluator`` is declared once, on :class:`BaseDetector`, and every detector has it last."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

from rotorfdi_bench.detectors import BaseDetector, ResidualEvaluator
from rotorfdi_bench.detectors.registry import available_detectors, detector_class


@pytest.mark.parametrize("name", available_detectors())
def test_evaluator_is_the_last_parameter(name):
    cls = detector_class(name)
    params = list(cls().get_params(deep=False))
    assert params[-1] == "evaluator"
    assert params.count("evaluator") == 1
    assert "evaluator_defaults" not in params  # a class attribute, not a parameter
    sig = inspect.signature(cls.__init__).parameters
    if "__dataclass_fields__" in vars(cls):  # a generated __init__ (not a hand-written one)
        assert sig["evaluator"].kind is inspect.Parameter.KEYWORD_ONLY


def test_dataclass_subclass_inherits_evaluator():
    @dataclasses.dataclass(eq=False, repr=False)
    class Tiny(BaseDetector):
        name = "tiny"
        gain: float = 2.0

    ev = ResidualEvaluator(window_s=0.02)
    det = Tiny(3.0, evaluator=ev)
    assert det.get_params(deep=False) == {"gain": 3.0, "evaluator": ev}
    assert det.get_params()["evaluator__window_s"] == 0.02
    with pytest.raises(TypeError):
        Tiny(3.0, ev)  # keyword-only: a positional evaluator is an error, not a silent swap
