"""Checks of user-given parameters, shared by every layer.

Every check raises :class:`ValueError` with one message shape that names the
parameter, the allowed values and the value received::

    length_m must be a finite number > 0 m, got -0.1
    modal_damping_ratio must lie in [0, 1), got 1.5
    n_modes must be an integer in [1, 72], got 0
    direction must be one of ('x', 'y'), got 'z'

A value of the wrong type (a string, a bool, None) fails with the same message as
one out of range, since the message already says what is allowed. Checks return
the value (numbers as ``float``, or ``int`` for integer checks) so that callers can
check and convert in one step.

Dataclasses declare the range of a field next to the field (:func:`checked_field`,
:func:`positive_field`, :func:`nonnegative_field`) and check them all with one call of
:func:`check_fields` in ``__post_init__``.

This module imports nothing from the rest of the package (it is the bottom layer).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Collection
from typing import Any

import numpy as np

__all__ = ["check_finite", "check_range", "check_positive", "check_nonnegative",
           "check_int", "check_bool", "check_choice", "format_bound", "checked_field",
           "positive_field", "nonnegative_field", "check_fields"]


def format_bound(x: float) -> str:
    """Short text of a bound: integral floats without ``.0``, else the shortest repr."""
    if isinstance(x, float) and x.is_integer():
        return str(int(x))
    return repr(x) if isinstance(x, float) else str(x)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _allowed(lo, hi, lo_open: bool, hi_open: bool, integer: bool, unit: str,
             lo_name: str | None, hi_name: str | None) -> str:
    """``"be a finite number > 0 m"``, ``"lie in [0, 1)"``, ``"be an integer in [1, 8]"``..."""
    kind = "an integer" if integer else "a finite number"
    suffix = f" {unit}" if unit else ""
    lo_text = None if lo is None else (f"{lo_name}={format_bound(lo)}" if lo_name
                                       else format_bound(lo))
    hi_text = None if hi is None else (f"{hi_name}={format_bound(hi)}" if hi_name
                                       else format_bound(hi))
    if lo is None and hi is None:
        return f"be {kind}{suffix}"
    if hi is None:
        return f"be {kind} {'>' if lo_open else '>='} {lo_text}{suffix}"
    if lo is None:
        return f"be {kind} {'<' if hi_open else '<='} {hi_text}{suffix}"
    interval = f"{'(' if lo_open else '['}{lo_text}, {hi_text}{')' if hi_open else ']'}"
    return f"be an integer in {interval}{suffix}" if integer else f"lie in {interval}{suffix}"


def check_range(name: str, value: Any, lo: float | None = None, hi: float | None = None, *,
                lo_open: bool = False, hi_open: bool = False, unit: str = "",
                integer: bool = False, lo_name: str | None = None,
                hi_name: str | None = None) -> float | int:
    """``value`` as float (int if ``integer``) if it is a finite real number within the bounds.

    Parameters
    ----------
    name : str
        Parameter name used in the message.
    value : object
        The value to check.
    lo, hi : float, optional
        Bounds (None: unbounded on that side).
    lo_open, hi_open : bool
        Exclude the bound itself (``(lo, ...`` / ``..., hi)``).
    unit : str
        Unit shown after the allowed range, e.g. ``"m"`` or ``"rad/s"``.
    integer : bool
        Require an integral value (``3.0`` passes and is returned as ``3``).
    lo_name, hi_name : str, optional
        Name of the parameter a bound comes from, shown with it
        (``[0, outer_diameter_m=0.01)``).
    """
    # plain float and int first (the common case; the ABC check of _is_real costs more)
    kind = type(value)
    ok = math.isfinite(value) if kind is float or kind is int else (
        _is_real(value) and math.isfinite(value))
    if ok and integer:
        ok = float(value).is_integer()
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        raise ValueError(
            f"{name} must {_allowed(lo, hi, lo_open, hi_open, integer, unit, lo_name, hi_name)}, "
            f"got {value!r}"
        )
    return int(value) if integer else float(value)


def check_finite(name: str, value: Any, unit: str = "") -> float:
    """``float(value)`` if ``value`` is a finite real number."""
    return check_range(name, value, unit=unit)


def check_positive(name: str, value: Any, unit: str = "") -> float:
    """``float(value)`` if ``value`` is a finite number > 0."""
    return check_range(name, value, 0.0, lo_open=True, unit=unit)


def check_nonnegative(name: str, value: Any, unit: str = "") -> float:
    """``float(value)`` if ``value`` is a finite number >= 0."""
    return check_range(name, value, 0.0, unit=unit)


def check_int(name: str, value: Any, lo: int | None = None, hi: int | None = None) -> int:
    """``int(value)`` if ``value`` is an integral number in ``[lo, hi]`` (None: unbounded)."""
    return check_range(name, value, lo, hi, integer=True)


def check_bool(name: str, value: Any) -> bool:
    """``bool(value)`` if ``value`` is True or False (a Python or numpy bool; not 0/1)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_choice(name: str, value: Any, choices: Collection) -> Any:
    """``value`` if it is one of ``choices`` (shown as given, e.g. a tuple or a sorted list)."""
    try:
        ok = value in choices
    except TypeError:  # unhashable value against a set or dict
        ok = False
    if not ok:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
    return value


# ----------------------------------------------------------------------------------------
# dataclass fields that carry their range
# ----------------------------------------------------------------------------------------
#: Key of the field metadata that holds the rule of :func:`checked_field`.
_RULE = "rotorfdi_bench.check"


def checked_field(default: Any = dataclasses.MISSING, *, choices: Collection | None = None,
                  lo_field: str | None = None, hi_field: str | None = None,
                  **range_kw: Any) -> Any:
    """A dataclass field whose value :func:`check_fields` checks.

    ``choices`` makes it a :func:`check_choice`; otherwise ``range_kw`` are the arguments of
    :func:`check_range` (``lo``, ``hi``, ``lo_open``, ``hi_open``, ``unit``, ``integer``;
    no bounds: any finite number). ``lo_field`` / ``hi_field`` take a bound from another
    field of the same object (and name it in the message). No ``default``: a required field.
    """
    rule = {"choices": choices, "lo_field": lo_field, "hi_field": hi_field, "range": range_kw}
    return dataclasses.field(default=default, metadata={_RULE: rule})


def positive_field(unit: str, default: Any = dataclasses.MISSING) -> Any:
    """A :func:`checked_field` that must be a finite number > 0 (in ``unit``)."""
    return checked_field(default, lo=0.0, lo_open=True, unit=unit)


def nonnegative_field(unit: str, default: Any = dataclasses.MISSING) -> Any:
    """A :func:`checked_field` that must be a finite number >= 0 (in ``unit``)."""
    return checked_field(default, lo=0.0, unit=unit)


def check_fields(obj: Any, prefix: str | None = None) -> None:
    """Check every :func:`checked_field` of the dataclass instance ``obj``, in field order.

    The message names the parameter as ``<prefix>.<field>``; ``prefix`` defaults to the
    class name, ``""`` gives the bare field name.
    """
    cls = type(obj)
    prefix = cls.__name__ if prefix is None else prefix
    rules = _RULES.get(cls)
    if rules is None:
        rules = _RULES[cls] = _field_rules(obj)
    for field_name, rule in rules:
        name = f"{prefix}.{field_name}" if prefix else field_name
        value = getattr(obj, field_name)
        if rule["choices"] is not None:
            check_choice(name, value, rule["choices"])
            continue
        kw = rule["range"]
        if rule["lo_field"] or rule["hi_field"]:
            kw = dict(kw)
            if rule["lo_field"]:
                kw.update(lo=getattr(obj, rule["lo_field"]), lo_name=rule["lo_field"])
            if rule["hi_field"]:
                kw.update(hi=getattr(obj, rule["hi_field"]), hi_name=rule["hi_field"])
        check_range(name, value, **kw)


#: The checked fields of each dataclass, in field order (:func:`check_fields`; a class's
#: fields are fixed once it is defined).
_RULES: dict[type, tuple] = {}


def _field_rules(obj: Any) -> tuple:
    return tuple((f.name, f.metadata[_RULE]) for f in dataclasses.fields(obj)
                 if f.metadata.get(_RULE) is not None)
