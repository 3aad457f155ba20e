"""Several rigs per suite: the per-rig views the runner fits on, and the spread over rigs.

A suite with ``n_rigs = R`` (:mod:`rotorfdi_bench.harness.suites`, "Rigs") is run as
``R`` one-rig suites that share the test-seed range: rig ``i`` has the scenario with
``rig_seed = s0 + i``, the calibration seed ``calibration + i`` and the test episodes
``k`` with ``k % R == i``. Every detector is fitted once per rig, on that rig's design
kit, and scores only that rig's test episodes.

The leaderboard pools the episodes of all rigs (each scored by the detector fitted on
its own rig) exactly as for one rig, and reports the spread of the per-rig statistics:
``<column>_rig_min`` / ``<column>_rig_max`` for :data:`SPREAD_COLUMNS`, the minimum and
maximum of ``<column>`` computed on each rig's episodes alone
(:func:`rig_spread`; rigs where the statistic is undefined, e.g. a detection rate
without faulty episodes, are left out; NaN if it is undefined on every rig).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

from .specs import DetectorSpec, with_suite_calibration
from .suites import Rig, Suite

__all__ = [
    "SPREAD_COLUMNS",
    "RIG_TABLE_COLUMNS",
    "active_rigs",
    "rig_sources",
    "rig_specs",
    "episode_rig_seeds",
    "per_rig_aggregates",
    "rig_spread",
    "rig_table_rows",
    "fit_error_messages",
]

#: Leaderboard statistics whose range over the rigs is reported as ``<name>_rig_min/max``.
SPREAD_COLUMNS = ("detection_rate", "auc")

#: Columns of ``leaderboard_by_rig.csv`` after the detector columns.
RIG_TABLE_COLUMNS = ("rig", "rig_index", "calibration_seed", "n_episodes", "n_faulty",
                     "n_fault_free", "detection_rate", "false_alarm_rate", "auc",
                     "delay_median_s", "detection_rate_at_fa", "threshold")


def active_rigs(suite: Suite) -> list[Rig]:
    """The rigs that have at least one test episode (all of them unless the suite was cut
    to fewer test episodes than rigs, e.g. by ``--max-episodes``)."""
    return [r for r in suite.rigs() if r.index < suite.n_test_episodes]


def rig_sources(suite: Suite, source, cache_dir) -> dict[int, object]:
    """Episode source per rig index.

    Without ``source`` each rig gets the :class:`~.episode_cache.ScenarioSource` of its
    one-rig view (its cache key covers the resolved scenario, so the rig seed). A given
    ``source`` is used as is for a one-rig suite; with several rigs it must provide
    ``for_rig(rig_seed)`` returning the source of that rig.
    """
    from .episode_cache import ScenarioSource

    rigs = active_rigs(suite)
    if source is None:
        out = {r.index: ScenarioSource.from_suite(suite.rig_suite(r.index), cache_dir=cache_dir)
               for r in rigs}
        for s in out.values():
            s.validate()
            duration = s.scenario.duration_s
            if not suite.warmup_s < duration:  # else nothing would be scored
                raise ValueError(f"[scoring] warmup_s must lie in [0, duration_s) = [0, "
                                 f"{duration:g}) s of the scenario, got {suite.warmup_s!r}")
        return out
    if suite.n_rigs == 1:
        return {0: source}
    if not callable(getattr(source, "for_rig", None)):
        raise ValueError(f"source: suite {suite.name!r} has n_rigs={suite.n_rigs}; a custom "
                         f"episode source must provide for_rig(rig_seed), "
                         f"{type(source).__name__} does not")
    return {r.index: source.for_rig(r.rig_seed) for r in rigs}


def rig_specs(spec: DetectorSpec, suite: Suite, factory: Callable) -> dict[int, DetectorSpec]:
    """The spec fitted on each active rig: the suite's calibration parameters of that rig.

    ``spec`` is the spec as given (before the suite's calibration parameters are filled
    in); a parameter the caller or the suite's ``[detectors.<name>]`` table set is kept.
    """
    out = {}
    det = factory(spec)
    for rig in active_rigs(suite):
        out[rig.index] = with_suite_calibration(spec, det, suite.rig_suite(rig.index),
                                                factory)[0]
    return out


def episode_rig_seeds(suite: Suite) -> list[int]:
    """``rig_seed`` of every test episode ``k`` (index ``k`` of the list)."""
    seeds = [r.rig_seed for r in suite.rigs()]
    return [seeds[suite.rig_of_episode(k)] for k in range(suite.n_test_episodes)]


def per_rig_aggregates(rows: Sequence[Mapping], aggregate: Callable, **kwargs
                       ) -> dict[int, dict]:
    """``aggregate(rows of rig, **kwargs)`` per ``rig`` value of the rows (sorted by rig)."""
    groups: dict[int, list] = {}
    for r in rows:
        groups.setdefault(int(r["rig"]), []).append(r)
    return {rig: aggregate(groups[rig], **kwargs) for rig in sorted(groups)}


def _finite(v) -> bool:
    try:
        return not math.isnan(float(v))
    except (TypeError, ValueError):
        return False


def rig_spread(per_rig: Mapping[int, Mapping], columns: Sequence[str] = SPREAD_COLUMNS
               ) -> dict:
    """``<c>_rig_min`` / ``<c>_rig_max`` of the per-rig aggregates ``per_rig[rig][c]``.

    Rigs where ``c`` is NaN are skipped; NaN when no rig has a value.
    """
    out = {}
    for c in columns:
        vals = [float(a[c]) for a in per_rig.values() if _finite(a.get(c))]
        out[f"{c}_rig_min"] = min(vals) if vals else math.nan
        out[f"{c}_rig_max"] = max(vals) if vals else math.nan
    return out


def rig_table_rows(head: Mapping, suite: Suite, per_rig: Mapping[int, Mapping],
                   thresholds: Mapping[int, object]) -> list[dict]:
    """Rows of ``leaderboard_by_rig.csv`` of one detector (``head``: its detector columns)."""
    rows = []
    for rig in suite.rigs():
        agg = per_rig.get(rig.rig_seed)
        if agg is None:
            continue
        thr = thresholds.get(rig.rig_seed)
        row = {**head, "rig": rig.rig_seed, "rig_index": rig.index,
               "calibration_seed": rig.calibration_seed,
               "threshold": thr if isinstance(thr, (int, float)) else math.nan}
        row.update({c: agg.get(c, math.nan) for c in RIG_TABLE_COLUMNS if c not in row})
        rows.append(row)
    return rows


def fit_error_messages(keys: list[str], suite: Suite, has_design: Callable[[str, int], bool],
                       error_of: Callable[[str, int], str | None]) -> dict[str, str]:
    """``{key: message}`` of the detectors without a design on some active rig.

    ``has_design(key, rig_seed)`` tells whether a design exists; ``error_of(key,
    rig_seed)`` gives the stored fit error (None: unknown). With several rigs the message
    lists each failed rig (``"rig R: ..."``).
    """
    out = {}
    for key in keys:
        failed = [(r.rig_seed, error_of(key, r.rig_seed) or "fit failed")
                  for r in active_rigs(suite) if not has_design(key, r.rig_seed)]
        if failed and suite.n_rigs == 1:
            out[key] = failed[0][1]
        elif failed:
            out[key] = "; ".join(f"rig {seed}: {msg}" for seed, msg in failed)
    return out
