"""Several rigs per suite: rig seeds, per-rig fits, spread columns, resume, paper-hidden.

The fast tests use a synthetic episode source whose rigs differ by a known offset and a
detector that only works when fitted on the rig it scores, so a mix-up of rigs shows as
false alarms or error rows; the real-scenario tests run the package's simulator.
"""

from __future__ import annotations

import json
import math
import pickle
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest

from rotorfdi_bench.episodes.recording import GroundTruth, Recording
from rotorfdi_bench.harness.leaderboard import build_leaderboard
from rotorfdi_bench.harness.rigs import rig_spread
from rotorfdi_bench.harness.rundir import RunDir, seal_result
from rotorfdi_bench.harness.runner import DetectorSpec, run_suite
from rotorfdi_bench.harness.scoring import aggregate
from rotorfdi_bench.harness.suites import Rig, Suite, load_suite

FS = 1000.0
N = 400


# ----------------------------------------------------------------------------------------
# synthetic rigs: rig R adds an offset of R mm to every sensor
# ----------------------------------------------------------------------------------------
def _episode(seed: int, rig_seed: int, healthy: bool = False) -> Recording:
    rng = np.random.default_rng(np.random.SeedSequence([seed, rig_seed]))
    faulty = (not healthy) and rng.random() < 0.5
    y = rng.normal(0.0, 0.05, (N, 2)) + float(rig_seed)
    active = np.zeros(N, bool)
    if faulty:
        k = int(rng.integers(150, 250))
        y[k:] += 1.0
        active[k:] = True
        truth = GroundTruth(active, "disc", k / FS, 1.0)
    else:
        truth = GroundTruth(active)
    speed = np.full(N, 100.0)
    return Recording(FS, y, speed, np.cumsum(speed) / FS, np.zeros((N, 2)), ("s1", "s2"),
                     truth, {"seed": seed})


class RigKit:
    def __init__(self, rig_seed: int):
        self.rig_seed = rig_seed

    def calibration_episodes(self, n, seed=0):
        return [_episode(10_000_000 + 1000 * seed + k, self.rig_seed, True) for k in range(n)]


@dataclass
class RigSource:
    rig_seed: int = 0

    def for_rig(self, rig_seed):
        return RigSource(int(rig_seed))

    def episodes(self, seeds):
        return [_episode(int(s), self.rig_seed) for s in seeds]

    def design_kit(self):
        return RigKit(self.rig_seed)


@dataclass
class _Result:
    scores: np.ndarray
    alarms: np.ndarray
    first_alarm_s: float
    residuals: object = None


class OffsetDetector:
    """|mean(y) - learned healthy mean|: works only on the rig whose kit it was fitted on."""

    def __init__(self, n_calibration=3, calibration_seed=0):
        self.n_calibration, self.calibration_seed = n_calibration, calibration_seed

    def get_params(self):
        return {"n_calibration": self.n_calibration, "calibration_seed": self.calibration_seed}

    def fit(self, kit):
        cal = kit.calibration_episodes(self.n_calibration, seed=self.calibration_seed)
        self.offset_ = float(np.mean([r.y.mean() for r in cal]))
        self.threshold_ = 0.5
        self.design_info_ = {"kit_rig": kit.rig_seed, "calibration_seed": self.calibration_seed,
                             "calibration_y0": float(cal[0].y[0, 0])}
        self.rig_ = kit.rig_seed
        return self

    def score(self, rec):
        s = np.abs(rec.y.mean(axis=1) - self.offset_)
        a = s > self.threshold_
        return _Result(s, a, float(np.flatnonzero(a)[0] / FS) if a.any() else math.nan)


def _factory(spec):
    return OffsetDetector(**spec.params)


def _suite(n_rigs=3, n_test=12, rig_seed=7, cal=5, n_cal=4) -> Suite:
    return Suite.from_dict({
        "suite": {"name": "rigs", "version": "1", "n_test_episodes": n_test,
                  "n_calibration_episodes": n_cal, "n_rigs": n_rigs},
        "seeds": {"test_start": 100, "calibration": cal},
        "scenario": {"rig_seed": rig_seed}})


# ----------------------------------------------------------------------------------------
# rig seeds
# ----------------------------------------------------------------------------------------
def test_rig_seeds_are_deterministic_and_documented():
    s = _suite()
    assert s.rigs() == [Rig(0, 7, 5), Rig(1, 8, 6), Rig(2, 9, 7)]
    assert Suite.from_dict(s.to_dict()).rigs() == s.rigs()
    assert [s.rig_of_episode(k) for k in range(6)] == [0, 1, 2, 0, 1, 2]
    views = [s.rig_suite(i) for i in range(3)]
    assert [v.scenario["rig_seed"] for v in views] == [7, 8, 9]
    assert [v.calibration_seed for v in views] == [5, 6, 7]
    assert all(v.n_rigs == 1 and v.test_seeds() == s.test_seeds() for v in views)
    # every test seed on exactly one rig; calibration seeds never test seeds
    per_rig = [{s.test_seeds()[k] for k in range(12) if s.rig_of_episode(k) == i}
               for i in range(3)]
    assert set().union(*per_rig) == set(s.test_seeds()) and sum(map(len, per_rig)) == 12
    assert {r.calibration_seed for r in s.rigs()}.isdisjoint(s.test_seeds())
    assert set(r.calibration_seed for r in s.rigs()) <= set(s.calibration_seed_range())
    assert _suite(n_rigs=2).suite_hash != s.suite_hash  # n_rigs is part of the suite


def test_builtin_suites_rigs():
    for name, at_least in (("paper-8sensor", 5), ("testrig-4sensor", 5), ("paper-hidden", 5)):
        s = load_suite(name)
        assert s.n_rigs >= at_least and s.version == "1.2"
        assert [r.rig_seed for r in s.rigs()] == list(range(s.n_rigs))
        assert [r.calibration_seed for r in s.rigs()] == [s.calibration_seed + i
                                                          for i in range(s.n_rigs)]
        assert load_suite(name).rigs() == s.rigs()
    from rotorfdi_bench.episodes.sampling import rig_unbalances

    s = load_suite("paper-8sensor")
    layouts = {tuple((u.position_m, u.magnitude_kg_m) for u in
                     rig_unbalances(s.rig_suite(i).build_scenario())) for i in range(s.n_rigs)}
    assert len(layouts) == s.n_rigs  # five different unbalance layouts


@pytest.mark.parametrize("bad, match", [
    ({"n_rigs": 0}, "n_rigs"), ({"n_rigs": 13}, "n_rigs"), ({"n_rigs": 2.5}, "n_rigs")])
def test_bad_n_rigs_is_refused(bad, match):
    d = _suite().to_dict()
    d["suite"].update(bad)
    with pytest.raises(ValueError, match=match):
        Suite.from_dict(d)


def test_calibration_seeds_of_all_rigs_must_miss_the_test_seeds():
    d = _suite(n_rigs=5, cal=95, n_cal=1).to_dict()  # seeds 95..99: fine
    Suite.from_dict(d)
    d["suite"]["n_rigs"] = 6  # rig 5 would calibrate on seed 100, a test seed
    with pytest.raises(ValueError, match="overlap"):
        Suite.from_dict(d)


def test_several_rigs_need_a_source_with_for_rig(tmp_path):
    class OneRig:
        def episodes(self, seeds):
            return []

        def design_kit(self):
            return RigKit(0)

    with pytest.raises(ValueError, match="for_rig"):
        run_suite(_suite(), [DetectorSpec("d", "d")], tmp_path / "o", workers=1,
                  progress=False, detector_factory=_factory, source=OneRig())


# ----------------------------------------------------------------------------------------
# the runner: per-rig fits, rig column, resume
# ----------------------------------------------------------------------------------------
def test_detectors_are_fitted_per_rig_and_score_only_their_rig(tmp_path):
    suite = _suite()
    out = tmp_path / "run"
    res = run_suite(suite, [DetectorSpec("d", "d")], out, workers=1, progress=False,
                    detector_factory=_factory, source=RigSource(7))
    assert res.n_fits == 3 and res.n_computed == 12
    ep = pd.read_csv(out / "episodes.csv")
    assert (ep["status"] == "ok").all(), ep["error"].tolist()
    assert ep.sort_values("episode")["rig"].tolist() == [7, 8, 9] * 4
    # a detector fitted on another rig is off by >= 1 and would alarm at once
    assert ep["false_alarm"].sum() == 0 and (ep["max_score_healthy"] < 0.5).all()
    rd = RunDir(out)
    key = json.loads((out / "run.json").read_text())["detectors"][0]["key"]
    metas = [rd.design_meta(key, r) for r in (7, 8, 9)]
    assert [m["rig"] for m in metas] == [7, 8, 9]
    assert [m["calibration_seed"] for m in metas] == [5, 6, 7]
    info = [m["design_info"] for m in metas]
    assert [i["kit_rig"] for i in info] == [7, 8, 9]  # each rig's own kit
    assert [i["calibration_seed"] for i in info] == [5, 6, 7]
    assert len({i["calibration_y0"] for i in info}) == 3  # different calibration episodes
    board = res.leaderboard.iloc[0]
    assert board["n_rigs"] == 3 and board["n_episodes"] == 12
    assert json.loads(board["threshold"]) == [0.5, 0.5, 0.5]
    by_rig = pd.read_csv(out / "leaderboard_by_rig.csv")
    assert by_rig["rig"].tolist() == [7, 8, 9] and by_rig["n_episodes"].tolist() == [4, 4, 4]


def test_resume_reuses_results_of_the_same_rig_only(tmp_path):
    suite = _suite()
    out = tmp_path / "run"
    kw = dict(workers=1, progress=False, detector_factory=_factory, source=RigSource(7))
    run_suite(suite, [DetectorSpec("d", "d")], out, **kw)
    again = run_suite(suite, [DetectorSpec("d", "d")], out, **kw)
    assert (again.n_fits, again.n_computed, again.n_reused) == (0, 0, 12)
    rd = RunDir(out)
    key = json.loads((out / "run.json").read_text())["detectors"][0]["key"]
    p = rd.result_path(key, 4)  # episode 4 is on rig 8
    row = json.loads(p.read_text())
    assert row["rig"] == 8
    # an intact (sealed) result of another rig is not reused
    p.write_text(json.dumps(seal_result({**row, "rig": 9})))
    assert rd.stored_result_rigs(key)[4] == 9
    rd.design_pickle(key, 9).unlink()  # nor is a missing design of one rig kept missing
    third = run_suite(suite, [DetectorSpec("d", "d")], out, **kw)
    assert (third.n_fits, third.n_computed, third.n_reused) == (1, 1, 11)
    assert json.loads(p.read_text())["rig"] == 8
    ep = pd.read_csv(out / "episodes.csv")
    assert (ep["status"] == "ok").all() and len(ep) == 12


def test_workers_2_same_results_as_in_process(tmp_path):
    suite = _suite()
    kw = dict(progress=False, detector_factory=_factory, source=RigSource(7))
    a = run_suite(suite, [DetectorSpec("d", "d")], tmp_path / "a", workers=1, **kw)
    b = run_suite(suite, [DetectorSpec("d", "d")], tmp_path / "b", workers=2, **kw)
    cols = ["episode", "rig", "detected", "false_alarm", "max_score_healthy", "max_score_fault"]
    pd.testing.assert_frame_equal(a.episodes[cols], b.episodes[cols])


# ----------------------------------------------------------------------------------------
# aggregation over rigs on a hand-made table
# ----------------------------------------------------------------------------------------
def _row(k, rig, faulty, score, detected=False):
    return {"detector_key": "d-k", "episode": k, "seed": 100 + k, "rig": rig, "status": "ok",
            "is_faulty": faulty, "detected": detected, "false_alarm": False,
            "n_false_alarms": 0, "healthy_duration_s": 0.2, "fault_type": "disc" if faulty
            else "none", "detection_delay_s": 0.01 if detected else math.nan,
            "max_score_healthy": 0.0 if faulty else score,
            "max_score_fault": score if faulty else math.nan, "n_samples": 10,
            "score_time_s": 1e-3, "speed_hz": 40.0, "score_records": []}


def test_spread_columns_on_a_synthetic_table():
    # rig 0: faulty maxima 3 (detected), 1 (missed); fault-free 2, 0.5 -> DR 0.5, AUC 3/4
    # rig 1: faulty 5, 4, 6 (all detected); fault-free 1, 7 -> DR 1, AUC 3/6
    # rig 2: one fault-free episode (0.1): DR and AUC undefined, left out of min/max
    rows = [_row(0, 0, True, 3.0, True), _row(3, 0, True, 1.0), _row(6, 0, False, 2.0),
            _row(9, 0, False, 0.5),
            _row(1, 1, True, 5.0, True), _row(4, 1, True, 4.0, True),
            _row(7, 1, True, 6.0, True), _row(10, 1, False, 1.0), _row(13, 1, False, 7.0),
            _row(2, 2, False, 0.1)]
    suite = Suite.from_dict({"suite": {"name": "t", "version": "1", "n_test_episodes": 14,
                                       "n_calibration_episodes": 2, "n_rigs": 3},
                             "seeds": {"test_start": 100, "calibration": 0},
                             "scenario": {}})
    manifest = {"detectors": [{"key": "d-k", "label": "d", "params_hash": "p"}],
                "package_version": "0"}
    board, _, _, by_rig = build_leaderboard(rows, manifest, suite)
    b = board.iloc[0]
    assert b["detection_rate"] == pytest.approx(4 / 5)  # pooled over the rigs
    # pooled AUC by hand: pairs won over {2, 0.5, 1, 7, 0.1}: 3 -> 4, 1 -> 2 + tie 0.5,
    # 5, 4, 6 -> 4 each
    assert b["auc"] == pytest.approx((4 + 2.5 + 12) / 25)
    assert (b["detection_rate_rig_min"], b["detection_rate_rig_max"]) == (0.5, 1.0)
    assert (b["auc_rig_min"], b["auc_rig_max"]) == (0.5, 0.75)
    assert b["n_rigs"] == 3
    assert by_rig["rig"].tolist() == [0, 1, 2]
    assert by_rig["detection_rate"].tolist()[:2] == [0.5, 1.0]
    assert math.isnan(by_rig["detection_rate"].tolist()[2])
    assert by_rig["auc"].tolist()[:2] == [0.75, 0.5]
    # the per-rig rows are aggregate() of each rig's episodes alone
    for rig in (0, 1):
        own = aggregate([r for r in rows if r["rig"] == rig])
        got = by_rig.loc[by_rig["rig"] == rig].iloc[0]
        assert got["false_alarm_rate"] == own["false_alarm_rate"]
        assert got["n_faulty"] == own["n_faulty"]


def test_rig_spread_all_undefined_is_nan():
    out = rig_spread({0: {"detection_rate": math.nan, "auc": 0.7}})
    assert math.isnan(out["detection_rate_rig_min"]) and math.isnan(out["detection_rate_rig_max"])
    assert out["auc_rig_min"] == out["auc_rig_max"] == 0.7


# ----------------------------------------------------------------------------------------
# paper-hidden: the left disc carries at most 25 % of the initial unbalance
# ----------------------------------------------------------------------------------------
def test_paper_hidden_share_holds_on_every_rig():
    from rotorfdi_bench.episodes.sampling import rig_unbalances

    hidden, paper = load_suite("paper-hidden"), load_suite("paper-8sensor")
    assert hidden.n_rigs == paper.n_rigs and hidden.rigs() == paper.rigs()
    sc_h, sc_p = hidden.build_scenario(), paper.build_scenario()
    assert sc_h.left_disc_unbalance_share_max == 0.25
    # apart from the share and the name it is the paper-8sensor scenario
    diff = {k for k, v in sc_h.to_dict().items() if sc_p.to_dict()[k] != v}
    assert diff <= {"name", "description", "left_disc_unbalance_share_max"}
    assert {"name", "left_disc_unbalance_share_max"} <= diff
    for i in range(hidden.n_rigs):
        lay_h = rig_unbalances(hidden.rig_suite(i).build_scenario())
        lay_p = rig_unbalances(paper.rig_suite(i).build_scenario())
        total = sum(u.magnitude_kg_m for u in lay_h)
        assert lay_h[0].position_m == pytest.approx(0.0665)  # the left disc
        assert lay_h[0].magnitude_kg_m <= 0.25 * total * (1 + 1e-12)
        # paired with paper-8sensor: the same layout except the left disc's m e
        assert lay_h[1:] == lay_p[1:]
        assert lay_h[0].angle_rad == lay_p[0].angle_rad
        assert lay_h[0].magnitude_kg_m < lay_p[0].magnitude_kg_m


@pytest.mark.parametrize("value", [0.0, -0.1, 1.5, float("nan")])
def test_share_parameter_is_validated(value):
    from rotorfdi_bench.episodes.scenario import Scenario

    with pytest.raises(ValueError, match="left_disc_unbalance_share_max"):
        Scenario(left_disc_unbalance_share_max=value)


def test_share_one_keeps_every_layout():
    from rotorfdi_bench.episodes.sampling import rig_unbalances
    from rotorfdi_bench.episodes.scenario import Scenario

    for seed in range(5):
        sc = Scenario(rig_seed=seed)
        assert rig_unbalances(sc) == rig_unbalances(sc.replace(left_disc_unbalance_share_max=1))
        capped = rig_unbalances(sc.replace(left_disc_unbalance_share_max=0.1))
        total = sum(u.magnitude_kg_m for u in capped)
        assert capped[0].magnitude_kg_m == pytest.approx(0.1 * total, rel=1e-12)


# ----------------------------------------------------------------------------------------
# a small real run on two rigs, resumed
# ----------------------------------------------------------------------------------------
@pytest.mark.slow
def test_real_two_rig_run_fits_per_rig_and_resumes(tmp_path):
    from rotorfdi_bench.episodes.designkit import DesignKit

    d = load_suite("quick").to_dict()
    d["suite"].update(n_test_episodes=6, n_calibration_episodes=3, n_rigs=2)
    suite = Suite.from_dict(d)
    out = tmp_path / "quick2"
    specs = [DetectorSpec("observer", "observer")]
    res = run_suite(suite, specs, out, workers=1, progress=False)
    assert res.n_fits == 2 and res.n_computed == 6
    ep = pd.read_csv(out / "episodes.csv")
    assert (ep["status"] == "ok").all(), ep["error"].tolist()
    assert ep.sort_values("episode")["rig"].tolist() == [0, 1] * 3
    # the two rigs' kits differ (unbalance layout), and so do the fitted designs
    kits = [DesignKit(suite.rig_suite(i).build_scenario()) for i in range(2)]
    y = [k.fault_free_recording(295.31, 0.05).y for k in kits]
    assert not np.allclose(y[0], y[1])
    rd = RunDir(out)
    key = json.loads((out / "run.json").read_text())["detectors"][0]["key"]
    dets = [pickle.loads(rd.stored_design(key, rig=r)) for r in (0, 1)]
    seeds = [[v for k, v in det.get_params().items() if k.endswith("calibration_seed")]
             for det in dets]
    assert seeds == [[1], [2]]
    assert [rd.design_meta(key, r)["calibration_seed"] for r in (0, 1)] == [1, 2]
    assert dets[0].threshold_ != dets[1].threshold_
    board = res.leaderboard.iloc[0]
    assert board["n_rigs"] == 2
    lo, hi = board["auc_rig_min"], board["auc_rig_max"]
    assert lo <= hi or (math.isnan(lo) and math.isnan(hi))
    again = run_suite(suite, specs, out, workers=2, progress=False)
    assert (again.n_fits, again.n_computed, again.n_reused) == (0, 0, 6)
    pd.testing.assert_frame_equal(again.episodes, res.episodes)


# ----------------------------------------------------------------------------------------
# raw visibility of the fault per rig (rotorfdi-bench reproduce)
# ----------------------------------------------------------------------------------------
def test_raw_ratio_equals_the_simulated_episodes_amplitudes():
    """Steady-state formula vs a noise-free simulated episode (second method)."""
    from rotorfdi_bench.episodes.assembly import make_episode
    from rotorfdi_bench.paper.visibility import raw_fault_ratios

    sc = load_suite("paper-8sensor").rig_suite(1).build_scenario().replace(
        variation_bearing_stiffness=0.0, variation_disc_mass=0.0, variation_damping=0.0,
        noise_std_m=0.0, speed_min_rad_s=200.0, speed_max_rad_s=200.0, duration_s=1.5,
        onset_min_s=0.0, onset_max_s=0.0)

    def amplitude(rec):  # synchronous amplitude per sensor over the last 0.5 s
        sel = rec.t_s >= 1.0
        basis = np.column_stack([np.cos(rec.angle_rad[sel]), np.sin(rec.angle_rad[sel])])
        coef = np.linalg.lstsq(basis, rec.y[sel], rcond=None)[0]
        return np.hypot(coef[0], coef[1])

    healthy = make_episode(sc, 5, {"fault_type": "none"})
    faulty = make_episode(sc, 5, {"fault_type": "disc_unbalance", "onset_s": 0.0})
    rho, change = raw_fault_ratios(sc, [200.0])
    np.testing.assert_allclose(rho[0, 0], amplitude(faulty) / amplitude(healthy), rtol=1e-6)
    assert rho.shape == change.shape == (1, 1, 8)


def test_rig_fault_ratio_rows_and_the_hidden_fault():
    from rotorfdi_bench.paper.reproduce import RIG_RATIO_SUITES, rig_ratio_table
    from rotorfdi_bench.paper.visibility import RIG_RATIO_COLUMNS, rig_fault_ratios

    assert set(RIG_RATIO_SUITES) == {"paper-8sensor", "paper-hidden", "testrig-4sensor"}
    paper = rig_fault_ratios(load_suite("paper-8sensor"))
    hidden = rig_fault_ratios(load_suite("paper-hidden"))
    assert [r["rig"] for r in paper] == [r["rig"] for r in hidden] == [0, 1, 2, 3, 4]
    assert all(list(r) == list(RIG_RATIO_COLUMNS) for r in paper + hidden)
    assert all(r["left_disc_share"] == pytest.approx(0.25) for r in hidden)
    assert all(r["left_disc_share"] > 0.25 for r in paper)
    # the default rig: sensor amplitudes rise by a median 53 % (0.91-2.26 over 40 rigs)
    assert paper[0]["ratio_median"] == pytest.approx(1.534, abs=2e-3)
    # the capped left disc carries a smaller fault: less change of the raw response on
    # every rig
    for p, h in zip(paper, hidden, strict=True):
        assert h["change_median"] < p["change_median"]
    table, summary = rig_ratio_table(["paper-hidden"])
    lines = table.decode().splitlines()
    assert lines[0].split(",") == list(RIG_RATIO_COLUMNS) and len(lines) == 6
    assert summary["paper-hidden"]["0"] == pytest.approx(hidden[0]["ratio_median"])
