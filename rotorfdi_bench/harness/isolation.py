"""What a detector receives and what the runner accepts back from it.

Input (:func:`frozen_input`, :func:`detector_view`)
    Every detector gets its **own read-only copy** of the truth-less recording, so a
    detector that writes into its input (by mistake or not) fails on its own
    (``ValueError: assignment destination is read-only``, an error row) and can never
    change what another detector sees. The runner makes the finite arrays of an episode
    once (:func:`frozen_input`) and gives each detector its own recording object over
    them (:func:`detector_view`, with its own copy of ``meta``): those arrays live in
    immutable ``bytes``, so no detector can make them writeable again (numpy refuses
    ``flags.writeable = True`` on a read-only buffer), and sharing them is as safe as a
    copy each.

    **Non-finite sample policy** (NaN or +-inf, e.g. a sensor dropout): each channel of
    ``y``, ``speed_rad_s``, ``angle_rad`` and ``u`` holds its last finite value (a
    leading non-finite run takes the channel's first finite value; a channel without
    any finite value is 0). The samples where any channel was replaced are flagged:
    ``meta["nonfinite_sample_mask"]`` (bool per sample) and
    ``meta["n_nonfinite_samples"]`` for the detector, and the column
    ``n_nonfinite_samples`` in the result file. A single NaN therefore cannot silence a
    recursive filter for the rest of the episode.

Output (:func:`checked_output`)
    ``alarms`` must be boolean and ``scores`` finite floats, both of shape
    ``(n_samples,)``; anything else raises, and the runner records an error row naming
    the detector and the episode (never a silently cast or NaN-scored ``ok`` row).
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np

__all__ = ["frozen_input", "detector_view", "hold_last_finite", "checked_output"]


def hold_last_finite(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Copy of ``a`` (samples along axis 0) with non-finite entries held, and the mask.

    Returns
    -------
    held : ndarray
        Same shape; each non-finite entry replaced by the last finite value of its
        column (the first finite value for a leading run, 0 without any).
    bad_rows : (n,) bool ndarray
        Samples where at least one entry was replaced.
    """
    a = np.array(a, dtype=float)  # a copy
    flat = a.reshape(a.shape[0], -1) if a.ndim > 1 else a[:, None]
    bad = ~np.isfinite(flat)
    bad_rows = bad.any(axis=1)
    if not bad_rows.any():
        return a, bad_rows
    n = flat.shape[0]
    for j in np.flatnonzero(bad.any(axis=0)):
        good = np.flatnonzero(~bad[:, j])
        if good.size == 0:
            flat[:, j] = 0.0
            continue
        # index of the last finite sample at or before i (the first finite one before it)
        last = np.maximum.accumulate(np.where(~bad[:, j], np.arange(n), -1))
        last[last < 0] = good[0]
        flat[:, j] = flat[last, j]
    return a, bad_rows


def _immutable(a: np.ndarray) -> np.ndarray:
    """A copy of ``a`` (same dtype, shape and memory order) over an immutable ``bytes``
    buffer: read-only for good."""
    order = "F" if a.flags.f_contiguous and not a.flags.c_contiguous else "C"
    return np.frombuffer(a.tobytes(order=order), dtype=a.dtype).reshape(a.shape, order=order)


def frozen_input(rec) -> tuple[object, int]:
    """The truth-less ``rec`` with finite arrays that nobody can write (see the module
    docstring), and the count of flagged (non-finite) samples; give each detector its
    own :func:`detector_view` of it."""
    arrays, mask = {}, np.zeros(rec.n_samples, dtype=bool)
    for name in ("y", "speed_rad_s", "angle_rad", "u"):
        held, bad = hold_last_finite(getattr(rec, name))
        arrays[name] = _immutable(held)
        mask |= bad
    meta = copy.deepcopy(rec.meta)
    n_bad = int(mask.sum())
    if n_bad:
        meta["nonfinite_sample_mask"] = _immutable(mask)
        meta["n_nonfinite_samples"] = n_bad
    return dataclasses.replace(rec, truth=None, meta=meta, **arrays), n_bad


def detector_view(frozen):
    """A detector's own recording object over the arrays of :func:`frozen_input`'s
    recording, with its own copy of ``meta``."""
    mask = frozen.meta.get("nonfinite_sample_mask")  # immutable: shared like the arrays
    meta = copy.deepcopy({k: v for k, v in frozen.meta.items() if k != "nonfinite_sample_mask"})
    if mask is not None:
        meta["nonfinite_sample_mask"] = mask
    return dataclasses.replace(frozen, meta=meta)


def checked_output(res, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(alarms, scores)`` of a detection result, or ValueError saying what is wrong."""
    alarms = np.asarray(res.alarms)
    scores = np.asarray(res.scores)
    if alarms.shape != (n,) or scores.shape != (n,):
        raise ValueError(f"DetectionResult alarms/scores must have shape ({n},), got "
                         f"{alarms.shape} / {scores.shape}")
    if alarms.dtype != np.bool_:
        raise ValueError(f"DetectionResult alarms must be boolean, got dtype {alarms.dtype} "
                         "(not cast: 0.5 would silently become True)")
    if not np.issubdtype(scores.dtype, np.number) or np.iscomplexobj(scores):
        raise ValueError(f"DetectionResult scores must be real numbers, got dtype "
                         f"{scores.dtype}")
    scores = scores.astype(float)
    finite = np.isfinite(scores)
    if not finite.all():
        first = int(np.flatnonzero(~finite)[0])
        raise ValueError(f"DetectionResult scores: {int((~finite).sum())} of {n} non-finite "
                         f"(first at sample {first}: {scores[first]!r})")
    return alarms, scores
