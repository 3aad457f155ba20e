"""Benchmark scoring: pure functions on alarm sequences, scores and labels.

The definitions here are the benchmark's contract; ``docs/SCORING.md`` quotes
them with examples. Times are in s from the episode start, sample ``i`` is at
``t_i = i / f_s`` (``f_s`` the sample rate in Hz), the horizon is
``T = n / f_s``.

Per episode (:func:`score_episode`)
-----------------------------------
* Only samples with ``t_i >= warmup_s`` are evaluated (the *evaluated* samples);
  alarms and scores during the warm-up are ignored (observer start transients
  are an artefact of cutting episodes, not of the monitored machine).
* The *healthy segment* is the evaluated samples with ``t_i < onset_s``
  (all evaluated samples of a fault-free episode); its length is
  ``healthy_duration_s`` = number of its samples / ``f_s``.
* The *fault segment* is the evaluated samples with ``t_i >= onset_s``.
* ``first_alarm_s``: time of the first evaluated sample with an alarm (NaN if none).
* ``false_alarm``: True when any sample of the healthy segment has an alarm
  (an alarm before the onset, or any alarm in a fault-free episode).
  ``n_false_alarms`` counts alarm *events* in the healthy segment: maximal runs
  of consecutive alarm samples (rising edges; a run already on at the segment
  start counts once).
* ``detection_time_s``: time of the first fault-segment sample with an alarm;
  ``detection_delay_s = detection_time_s - onset_s`` (NaN if none). An alarm
  that is on before the onset and stays on counts as a detection at the onset
  sample *and* as a false alarm.
* ``detected`` = faulty and a detection time exists; ``missed`` = faulty and no
  alarm in the fault segment up to the horizon.
* ``max_score_healthy`` / ``max_score_fault``: maximum detector score over the
  healthy / fault segment (NaN for an empty segment); these are the episode
  scores of the ROC analysis.
* ``score_records``: the running maximum of the score over the fault segment as
  its record points ``(delay_s, value)`` (times where a new maximum is reached),
  so that the delay for *any* threshold ``tau`` is the first record with
  ``value >= tau``. Exact when there are at most :data:`MAX_SCORE_RECORDS`
  records, otherwise thinned (see :func:`score_records`).

Aggregates (:func:`aggregate`), over the episodes that were scored without error
--------------------------------------------------------------------------------
* ``detection_rate`` = detected / faulty episodes, ``missed_rate`` = missed / faulty
  (they add to 1); NaN without faulty episodes.
* ``false_alarm_rate`` = episodes with a false alarm / episodes with a non-empty
  healthy segment (fault-free episodes and faulty episodes with onset after the warm-up).
* ``false_alarm_rate_fault_free`` = the same over fault-free episodes only.
* ``false_alarms_per_hour`` = total false-alarm events / total healthy duration in hours.
* ``delay_mean_s``, ``delay_median_s``, ``delay_p90_s`` over detected episodes
  (p90: linear interpolation between order statistics, ``numpy.percentile`` default).
* ``auc``: episode-level, threshold-free ROC AUC. Positives: faulty episodes,
  scored by ``max_score_fault``; negatives: fault-free episodes, scored by
  ``max_score_healthy``. ``auc = P(pos > neg) + P(pos == neg) / 2`` over all
  positive/negative pairs (Mann-Whitney U / (n_pos n_neg)). Thresholding the
  per-sample score at ``tau`` (alarm when ``score >= tau``) gives an episode
  alarm exactly when its maximum is ``>= tau``, so this ROC is the one of the
  detector's alarm rule swept over all thresholds. NaN without positives or
  negatives.
* ``delay_median_at_test_fa_s`` and ``detection_rate_at_fa``: delay and detection rate
  when the detector's threshold is replaced by ``tau_alpha``, the smallest
  threshold at which the ``false_alarm_rate`` would be at most ``alpha``
  (``alpha`` = ``fa_rate_target``, default 5 %): at most ``floor(alpha n_h)`` of the
  ``n_h`` episodes with a non-empty healthy segment have ``max_score_healthy >= tau_alpha``.
  This compares detectors at the same false-alarm rate; it is an evaluation
  device computed on test data and never feeds back into a detector. It is a
  **label-tuned reference, not a detector's result**: ``tau_alpha`` is chosen with
  the test labels (the healthy segments of the test episodes), which no deployed
  detector could do; hence the ``test`` in the name. A detector's own result is
  ``delay_median_s`` at its calibrated threshold.
* ``nab_<profile>``: a NAB-like normalised score for each :class:`ScoringProfile`.
  Raw ``S = sum_faulty [detected] A_tp 2^(-delay / t_half) - [missed] A_fn
  - A_fp * sum_all n_false_alarms``; normalised ``100 (S - S_null) / (S_perfect - S_null)``
  with the null detector (never alarms, ``S_null = -A_fn n_faulty``) at 0 and the
  perfect detector (delay 0, no false alarm, ``S_perfect = A_tp n_faulty``) at 100.
"""

from .aggregate import (
                        AGGREGATE_COLUMNS,
                        aggregate,
                        breakdown_by_fault_type,
                        breakdown_by_speed_band,
                        nab_score,
                        speed_band_label,
)
from .curves import delay_vs_fa_curve, roc_auc, roc_curve, threshold_at_fa_rate
from .episode import (
                        MAX_SCORE_RECORDS,
                        SCORING_PROFILES,
                        EpisodeScore,
                        ScoringProfile,
                        delay_at_threshold,
                        score_episode,
                        score_records,
)

__all__ = [
    "EpisodeScore",
    "ScoringProfile",
    "SCORING_PROFILES",
    "MAX_SCORE_RECORDS",
    "score_episode",
    "score_records",
    "delay_at_threshold",
    "roc_auc",
    "roc_curve",
    "threshold_at_fa_rate",
    "delay_vs_fa_curve",
    "nab_score",
    "aggregate",
    "speed_band_label",
    "breakdown_by_speed_band",
    "breakdown_by_fault_type",
    "AGGREGATE_COLUMNS",
]
