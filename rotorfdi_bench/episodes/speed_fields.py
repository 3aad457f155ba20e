"""The scenario field ``speed_profile``: its kinds, its stored form and its check.

``speed_profile`` of :class:`~rotorfdi_bench.episodes.scenario.Scenario` is one kind of
:data:`SPEED_PROFILES`, or a list of distinct kinds (e.g. ``["constant", "runup"]``), of
which each episode draws one with equal probability; a one-kind list is that kind (stored
as the string, so it is the same scenario). All kinds share ``speed_min_rad_s`` and
``speed_max_rad_s`` (the distributions are listed in the scenario module). The kind an
episode drew is its ``meta["speed_profile"]``, the provenance, which detectors never
receive (:meth:`~rotorfdi_bench.episodes.recording.Recording.without_truth`).

The speed generator of an episode makes :data:`SPEED_DRAWS` uniform draws whatever the
kind (:func:`rotorfdi_bench.episodes.sampling.draw_speed`); the choice of the kind takes
the last one, which no kind reads. So an episode of a list has exactly the profile of the
scenario with the drawn kind alone and the same seed, and a one-kind scenario draws what
it drew before lists were allowed. Hence ``speed_step_count`` is at most
``SPEED_DRAWS - 2`` (62), and 61 in a list with ``"steps"``.
"""

from __future__ import annotations

__all__ = ["SPEED_PROFILES", "SPEED_DRAWS", "speed_profile_value", "speed_profile_kinds",
           "validate_speed_profile"]

#: Kinds of speed profile (the scenario module documents each one).
SPEED_PROFILES = ("constant", "runup", "coastdown", "steps", "fluctuating")
#: Uniform draws the speed generator makes per episode whatever the kind (the last one
#: chooses the kind of a ``speed_profile`` list).
SPEED_DRAWS = 64


def speed_profile_value(value):
    """``speed_profile`` as stored: a string, or a tuple of two or more entries (a one-entry
    list is its entry). Not checked: :func:`validate_speed_profile`."""
    if isinstance(value, (list, tuple)):
        value = tuple(value)
        return value[0] if len(value) == 1 else value
    return value


def speed_profile_kinds(value) -> tuple:
    """The kinds of a stored ``speed_profile`` value (a string: one kind); anything else: ()."""
    if isinstance(value, str):
        return (value,)
    return value if isinstance(value, tuple) else ()


def validate_speed_profile(value, speed_step_count: int) -> None:
    """Raise ValueError naming ``speed_profile`` (and the allowed kinds) or
    ``speed_step_count`` if the stored ``value`` is not a kind or distinct kinds."""
    kinds = speed_profile_kinds(value)
    allowed = f"one of {SPEED_PROFILES} or a non-empty list of distinct ones"
    if not kinds or any(not isinstance(k, str) or k not in SPEED_PROFILES for k in kinds):
        raise ValueError(f"speed_profile must be {allowed}, got {value!r}")
    if len(set(kinds)) != len(kinds):
        raise ValueError(f"speed_profile must be {allowed} (each kind once: the kinds are "
                         f"drawn with equal probability), got {list(kinds)!r}")
    if len(kinds) > 1 and "steps" in kinds and speed_step_count > SPEED_DRAWS - 3:
        # the kind choice takes the speed generator's last draw, which the last level of a
        # 62-step profile reads too
        raise ValueError(f"speed_step_count must be in [1, {SPEED_DRAWS - 3}] when "
                         f"speed_profile lists several kinds with 'steps', got "
                         f"{speed_step_count!r}")
