"""The published isolation leaderboards are consistent: every confusion matrix row sums
to the episode count of its true class, and the leaderboard's isolation columns are
recomputed from episodes.csv."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

BOARD = Path(__file__).resolve().parents[1] / "benchmarks" / "leaderboard"
SUITES = sorted(p.name for p in BOARD.glob("isolation-*") if (p / "confusion.csv").exists())


def test_every_isolation_suite_is_published():
    assert {"isolation-unbalance", "isolation-sensors", "isolation-mixed",
            "isolation-runup"} <= set(SUITES)


@pytest.mark.parametrize("suite", SUITES)
def test_confusion_rows_sum_to_episode_counts(suite):
    conf = pd.read_csv(BOARD / suite / "confusion.csv")
    eps = pd.read_csv(BOARD / suite / "episodes.csv")
    lb = pd.read_csv(BOARD / suite / "leaderboard.csv").set_index("detector")
    faulty = eps[eps["isolation_true_class"] != "none"]
    for det, rows in conf.groupby("detector"):
        mine = faulty[faulty["detector"] == det]
        assert rows["count"].sum() == len(mine) == lb.loc[det, "n_faulty"]
        per_class = rows.groupby("true_class")["count"].sum()
        expected = mine.groupby("isolation_true_class").size()
        pd.testing.assert_series_equal(per_class.sort_index(), expected.sort_index(),
                                       check_names=False)
        missed = rows.loc[rows["predicted_class"] == "none", "count"].sum()
        assert missed == int((~mine["detected"].astype(bool)).sum())


@pytest.mark.parametrize("suite", SUITES)
def test_isolation_columns_recomputed_from_episodes(suite):
    conf = pd.read_csv(BOARD / suite / "confusion.csv")
    eps = pd.read_csv(BOARD / suite / "episodes.csv")
    lb = pd.read_csv(BOARD / suite / "leaderboard.csv").set_index("detector")
    for det, rows in conf.groupby("detector"):
        detected = rows[rows["predicted_class"] != "none"]
        correct = detected.loc[detected["true_class"] == detected["predicted_class"],
                               "count"].sum()
        np.testing.assert_allclose(correct / detected["count"].sum(),
                                   lb.loc[det, "isolation_accuracy"], rtol=1e-9)
        mine = eps[(eps["detector"] == det) & (eps["isolation_true_class"] != "none")
                   & eps["detected"].astype(bool)]
        delays = mine["isolation_delay_s"].dropna()
        np.testing.assert_allclose(len(delays) / len(mine), lb.loc[det, "isolation_rate"],
                                   rtol=1e-9)
        if len(delays):
            np.testing.assert_allclose(np.median(delays),
                                       lb.loc[det, "isolation_delay_median_s"], rtol=1e-6)
