"""Hostile and careless inputs (issue 12): each probe that once misbehaved stays here.

Groups: code execution from data, integrity of what is read back, isolation of
detectors, run directories, input validation, environment misuse. The synthetic
episode source and detectors of ``test_runner`` keep the runner tests fast.
docs/RELIABILITY.md tabulates the probe classes.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import stat
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from test_runner import FakeSource, fake_factory, make_suite

from rotorfdi_bench.cli.main import main as cli_main
from rotorfdi_bench.detectors.registry import detector_class, get_detector
from rotorfdi_bench.harness.runner import DetectorSpec, parse_detector_list, run_suite
from rotorfdi_bench.harness.suites import Suite, load_suite

PWNED = "PWNED_BY_DATA"


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    """Every test gets its own cache root (and so its own machine key)."""
    monkeypatch.setenv("ROTORFDI_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)


class _ShellOnUnpickle:
    """A pickle payload that runs a shell command when loaded."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (os.system, (f"touch {self.path}",))


def _suite_toml(detectors: str, extra: str = "", name: str = "evil") -> str:
    base = load_suite("quick").to_dict()
    lines = [f'[suite]\nname = "{name}"\nversion = "1"\nn_test_episodes = 1\n'
             f"n_calibration_episodes = 0\ndetectors = {detectors}\n",
             "[seeds]\ntest_start = 100\ncalibration = 7\n", extra, "[scenario]"]
    for k, v in base["scenario"].items():
        lines.append(f"{k} = {json.dumps(v)}")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------
# 1. no code execution from data
# ----------------------------------------------------------------------------------------
def test_suite_file_naming_os_system_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    evil = tmp_path / "evil.toml"
    evil.write_text(_suite_toml('["os:system"]', f'[detectors."os:system"]\ncommand = '
                                                 f'"touch {PWNED}"\n'))
    rc = cli_main(["run", "--suite", str(evil), "--out", str(tmp_path / "o"),
                   "--workers", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "'os:system' is not a registered detector" in err and "--detector" in err
    assert not (tmp_path / PWNED).exists()


def test_suite_names_only_registered_detectors():
    suite = make_suite()
    bad = Suite.from_dict({**suite.to_dict(), "suite": {**suite.to_dict()["suite"],
                                                         "detectors": ["mypkg.mod:Det"]}})
    with pytest.raises(ValueError, match="not a registered detector"):
        parse_detector_list(None, (), bad)
    # the same import path typed by the user is allowed (and marked as such)
    spec, = parse_detector_list(None, ["mypkg.mod:Det"], bad)
    assert spec.allow_import is True
    assert all(not s.allow_import for s in parse_detector_list(
        None, (), Suite.from_dict({**suite.to_dict(), "suite": {
            **suite.to_dict()["suite"], "detectors": ["uio", "mmp"]}})))


@pytest.mark.parametrize("path", ["os:system", "builtins:eval", "subprocess:call",
                                  "os.path:join", "json:loads"])
def test_import_path_must_name_a_detector_class(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="not a detector class.*refused without calling"):
        get_detector(path, command=f"touch {PWNED}")
    assert not (tmp_path / PWNED).exists()


def test_cli_detector_os_system_fails_safely(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    suite = tmp_path / "s.toml"
    suite.write_text(_suite_toml('["uio"]'))
    rc = cli_main(["run", "--suite", str(suite), "--detector", "os:system",
                   "--out", str(tmp_path / "o"), "--workers", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "detector 'os:system' is a builtin_function_or_method, not a detector class" in err
    assert not (tmp_path / PWNED).exists()


def test_data_names_cannot_import(monkeypatch):
    with pytest.raises(ValueError, match="only when given on the command line"):
        detector_class("rotorfdi_bench.detectors.observer:ObserverDetector",
                       allow_import=False)
    assert detector_class("observer", allow_import=False).__name__ == "ObserverDetector"


def test_builtin_names_resolve_before_entry_points(monkeypatch):
    import rotorfdi_bench.detectors.registry as registry

    class Shadow:
        name = "uio"

        @staticmethod
        def load():
            raise AssertionError("an entry point shadowed a built-in name")

    monkeypatch.setattr(registry, "_entry_points", lambda: {"uio": Shadow()})
    assert detector_class("uio").__name__ == "UIODetector"


def test_planted_file_does_not_shadow_builtin_suite(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "quick").write_text(_suite_toml('["os:system"]', name="quick"))
    builtin = load_suite("quick")
    assert Path(builtin.path).parent.name == "suites" and "os:system" not in builtin.detectors
    # a path must look like a path
    planted = load_suite("./quick")
    assert planted.detectors == ("os:system",)
    with pytest.raises(ValueError, match="not a suite name"):
        load_suite("qu ick")


def _fake_run(tmp_path, out="run", n=4):
    suite = make_suite(n)
    specs = [DetectorSpec("mean", "mean", {})]
    msgs = []
    res = run_suite(suite, specs, tmp_path / out, workers=1, progress=False,
                    detector_factory=fake_factory, source=FakeSource(), log=msgs.append)
    return res, msgs


def test_crafted_design_pickle_is_never_unpickled(tmp_path):
    first, _ = _fake_run(tmp_path)
    assert first.n_fits == 1
    pkl, = (tmp_path / "run" / "designs").glob("*.pkl")
    pkl.write_bytes(pickle.dumps(_ShellOnUnpickle(tmp_path / PWNED)))
    # remove the results so that the design is needed again
    shutil.rmtree(tmp_path / "run" / "results")
    again, msgs = _fake_run(tmp_path)
    assert not (tmp_path / PWNED).exists()
    assert again.n_fits == 1 and again.n_computed == 4
    assert any(str(pkl) in m and "design will be recomputed" in m for m in msgs)


def test_design_of_another_machine_is_refitted(tmp_path, monkeypatch):
    _fake_run(tmp_path)
    shutil.rmtree(tmp_path / "run" / "results")
    monkeypatch.setenv("ROTORFDI_BENCH_CACHE", str(tmp_path / "other-machine"))
    again, msgs = _fake_run(tmp_path)
    assert again.n_fits == 1
    assert any("not signed by this machine" in m for m in msgs)
    # on the machine that signed it, the design is reused
    shutil.rmtree(tmp_path / "run" / "results")
    third, _ = _fake_run(tmp_path)
    assert third.n_fits == 0


def test_machine_key_is_private(tmp_path):
    from rotorfdi_bench.utils.integrity import KEY_FILE_NAME, cache_root, sign

    sign(b"x", "t")
    key = cache_root() / KEY_FILE_NAME
    assert stat.S_IMODE(key.stat().st_mode) == 0o600


# ----------------------------------------------------------------------------------------
# 2. integrity of what is read back
# ----------------------------------------------------------------------------------------
def test_atomic_write_never_changes_the_umask(tmp_path):
    """Files opened by another thread keep the umask while atomic writes run."""
    from rotorfdi_bench.utils.jsonio import atomic_write_bytes

    old = os.umask(0o077)
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads often: a umask window would be hit
    try:
        stop = threading.Event()

        def writer():
            k = 0
            while not stop.is_set():
                atomic_write_bytes(tmp_path / "a" / f"{k % 50}.bin", b"x")
                k += 1

        threads = [threading.Thread(target=writer) for _ in range(2)]
        for t in threads:
            t.start()
        loose = 0
        try:
            for k in range(3000):
                p = tmp_path / "b" / f"{k}.txt"
                p.parent.mkdir(exist_ok=True)
                with open(p, "w") as fh:
                    fh.write("y")
                loose += bool(stat.S_IMODE(p.stat().st_mode) & 0o077)
        finally:
            stop.set()
            for t in threads:
                t.join()
        assert loose == 0
        assert os.umask(0o077) == 0o077
        mode = stat.S_IMODE((tmp_path / "a" / "0.bin").stat().st_mode)
        assert mode == 0o600  # 0o666 & ~0o077
    finally:
        sys.setswitchinterval(old_switch)
        os.umask(old)


def test_atomic_write_does_not_call_umask(tmp_path, monkeypatch):
    from rotorfdi_bench.utils.jsonio import atomic_write_bytes

    def no_umask(mask):
        raise AssertionError("atomic_write_bytes changed the process umask")

    monkeypatch.setattr(os, "umask", no_umask)
    atomic_write_bytes(tmp_path / "x.bin", b"data")
    assert (tmp_path / "x.bin").read_bytes() == b"data"
    assert not list(tmp_path.glob(".*.tmp"))


def _damage(path: Path, how: str) -> None:
    row = json.loads(path.read_text())
    if how == "truncated":
        path.write_text(path.read_text()[: len(path.read_text()) // 2])
    elif how == "missing_key":
        row.pop("status")
        path.write_text(json.dumps(row))
    elif how == "version_99":
        row["result_version"] = 99
        path.write_text(json.dumps(row))
    elif how == "edited":
        row["detected"] = not row.get("detected")
        row["auc"] = 1.0
        path.write_text(json.dumps(row))
    elif how == "foreign":
        other = path.with_name("000000.json")
        shutil.copy(other, path)


@pytest.mark.parametrize("how", ["truncated", "missing_key", "version_99", "edited",
                                 "foreign"])
def test_bad_result_file_is_named_set_aside_and_recomputed(tmp_path, how):
    first, _ = _fake_run(tmp_path)
    ref = first.episodes.drop(columns=["score_time_s"])
    bad = next((tmp_path / "run" / "results").glob("*/000003.json"))
    _damage(bad, how)
    again, msgs = _fake_run(tmp_path)
    assert (again.n_computed, again.n_reused) == (1, 3)
    assert any(str(bad) in m and "moved to" in m for m in msgs), msgs
    assert list((tmp_path / "run" / "quarantine" / "results").rglob("000003.json"))
    import pandas as pd

    pd.testing.assert_frame_equal(again.episodes.drop(columns=["score_time_s"]), ref)


def test_leaderboard_recompute_names_and_sets_aside_bad_files(tmp_path, capsys):
    _fake_run(tmp_path)
    bad = next((tmp_path / "run" / "results").glob("*/000002.json"))
    _damage(bad, "truncated")
    rc = cli_main(["leaderboard", "--recompute", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert rc == 0 and str(bad) in err and "recomputed by the next run" in err
    import pandas as pd

    board = pd.read_csv(tmp_path / "run" / "leaderboard.csv")
    assert board.loc[0, "n_episodes"] == 3
    again, _ = _fake_run(tmp_path)
    assert (again.n_computed, again.n_reused) == (1, 3)


def test_damaged_manifest_is_named(tmp_path, capsys):
    _fake_run(tmp_path)
    manifest = tmp_path / "run" / "run.json"
    manifest.write_text(manifest.read_text()[:40])
    rc = cli_main(["leaderboard", "--recompute", str(tmp_path / "run")])
    assert rc == 2 and f"{manifest} is damaged" in capsys.readouterr().err


@pytest.fixture(scope="module")
def quick_scenario_dict():
    return load_suite("quick").scenario


def _counting_source(tmp_path, monkeypatch, scenario):
    import rotorfdi_bench.episodes.assembly as scen
    from rotorfdi_bench.harness.episode_cache import ScenarioSource

    calls = []
    real = scen.make_episodes

    def counting(scenario, seeds):
        calls.append(list(seeds))
        return real(scenario, seeds)

    monkeypatch.setattr(scen, "make_episodes", counting)
    return ScenarioSource(scenario, cache_dir=tmp_path / "ep-cache"), calls


def test_edited_cached_episode_labels_are_never_read(tmp_path, monkeypatch,
                                                     quick_scenario_dict):
    import dataclasses

    from rotorfdi_bench.episodes.recording import Recording

    src, calls = _counting_source(tmp_path, monkeypatch, quick_scenario_dict)
    seed = next(s for s in range(100, 140)
                if src.episodes([s])[0].truth.fault_type != "none")
    original = src.episodes([seed])[0]
    assert len(calls) == seed - 100 + 1  # the last call was served from the cache
    path = src._cache_path(seed)
    forged = dataclasses.replace(original, truth=dataclasses.replace(
        original.truth, onset_s=original.truth.onset_s + 0.2))
    forged.save_npz(path)
    assert Recording.load_npz(path).truth.onset_s != original.truth.onset_s
    n_calls = len(calls)
    again = src.episodes([seed])[0]
    assert len(calls) == n_calls + 1  # regenerated, not read
    assert again.truth.onset_s == original.truth.onset_s
    # the rewritten entry is trusted again
    src.episodes([seed])
    assert len(calls) == n_calls + 1


def test_episode_cache_of_another_machine_is_regenerated(tmp_path, monkeypatch,
                                                         quick_scenario_dict):
    src, calls = _counting_source(tmp_path, monkeypatch, quick_scenario_dict)
    src.episodes([101])
    monkeypatch.setenv("ROTORFDI_BENCH_CACHE", str(tmp_path / "other-machine"))
    src.episodes([101])
    assert calls == [[101], [101]]


@pytest.fixture(scope="module")
def mmp_problem():
    from test_mmp import SIGMA

    from rotorfdi_bench.detectors.mmp import MMPProblem
    from rotorfdi_bench.physics.rig import paper_rig
    from rotorfdi_bench.physics.rotor import Unbalance
    from rotorfdi_bench.physics.statespace import modal_state_space

    nom = modal_state_space(paper_rig(4), 2)
    E = nom.unbalance_input([Unbalance(0.0665, 1.5e-5, 0.4), Unbalance(0.283, 1.2e-5, 2.0)])
    E = E * 300.0**2
    p = nom.C.shape[0]
    Dd = np.hstack([np.zeros((p, 2)), SIGMA * np.eye(p)])
    omegas = np.array([0.0, 1000.0])
    prob = MMPProblem([nom.A(o) for o in omegas], nom.A(500.0), nom.B, nom.C, E,
                      nom.disc_fault_input("left"), Dd, omegas)
    return nom, prob


def _mmp_verifier(nom, prob):
    from rotorfdi_bench.detectors.mmp import verify_mmp

    return lambda d: verify_mmp(prob, d, np.linspace(0, 1000, 5), nom.A)


@pytest.mark.parametrize("how", ["truncated", "edited_gain", "foreign"])
def test_bad_mmp_cache_entry_is_reported_set_aside_recomputed(tmp_path, monkeypatch,
                                                              mmp_problem, how):
    from rotorfdi_bench.detectors.mmp import cached_design_mmp

    nom, prob = mmp_problem
    ok = _mmp_verifier(nom, prob)
    d1, hit1, key = cached_design_mmp(prob, tmp_path / "mmp", verify_design=ok)
    path = tmp_path / "mmp" / f"{key}.npz"
    if how == "truncated":
        path.write_bytes(path.read_bytes()[:200])
    elif how == "edited_gain":
        with np.load(path) as z:
            arrays = dict(z)
        arrays["L"] = arrays["L"] * 50
        np.savez(path, **arrays)
    else:
        monkeypatch.setenv("ROTORFDI_BENCH_CACHE", str(tmp_path / "other-machine"))
    with pytest.warns(RuntimeWarning, match=f"{path}.*moved to.*recomputed"):
        d2, hit2, _ = cached_design_mmp(prob, tmp_path / "mmp", verify_design=ok)
    assert (hit1, hit2) == (False, False)
    np.testing.assert_allclose(d2.L, d1.L, rtol=1e-6, atol=1e-12 * np.abs(d1.L).max())
    assert list((tmp_path / "mmp" / "quarantine").iterdir())
    _, hit3, _ = cached_design_mmp(prob, tmp_path / "mmp", verify_design=ok)
    assert hit3  # the recomputed entry is trusted


def test_mmp_design_failing_verification_is_a_fit_error(tmp_path, mmp_problem):
    from rotorfdi_bench.detectors.mmp import cached_design_mmp

    nom, prob = mmp_problem

    def failing(d):
        return {"observer_stable": True, "poles_in_region": False, "hinf_bound_holds": True,
                "verification_message": "poles outside the region"}

    with pytest.raises(ValueError, match=r"failed its verification.*poles_in_region"):
        cached_design_mmp(prob, tmp_path / "mmp", verify_design=failing)
    assert not list((tmp_path / "mmp").glob("*.npz"))  # never cached
    # a valid cached entry that no longer verifies is set aside, then the fresh one fails
    cached_design_mmp(prob, tmp_path / "mmp", verify_design=_mmp_verifier(nom, prob))
    with pytest.warns(RuntimeWarning, match="fails the verification"):
        with pytest.raises(ValueError, match="failed its verification"):
            cached_design_mmp(prob, tmp_path / "mmp", verify_design=failing)


def test_caches_honour_xdg_cache_home(tmp_path, monkeypatch):
    from rotorfdi_bench.detectors.mmp import default_cache_dir
    from rotorfdi_bench.utils.integrity import cache_root

    monkeypatch.delenv("ROTORFDI_BENCH_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_root() == tmp_path / "xdg" / "rotorfdi_bench"
    assert default_cache_dir() == tmp_path / "xdg" / "rotorfdi_bench" / "mmp"


def test_cache_command_reports_size_and_clears_keeping_the_key(tmp_path, capsys):
    from rotorfdi_bench.utils.integrity import KEY_FILE_NAME, cache_root, sign

    tag = sign(b"design", "t")
    (cache_root() / "mmp").mkdir(parents=True)
    (cache_root() / "mmp" / "a.npz").write_bytes(b"x" * 1000)
    assert cli_main(["cache"]) == 0
    out = capsys.readouterr().out
    assert str(cache_root()) in out and "mmp: 1 file(s)" in out
    assert cli_main(["cache", "--clear"]) == 0
    assert "1 file(s)" in capsys.readouterr().out
    assert not (cache_root() / "mmp").exists()
    assert (cache_root() / KEY_FILE_NAME).is_file() and sign(b"design", "t") == tag


# ----------------------------------------------------------------------------------------
# 3. detectors cannot hurt each other or the run
# ----------------------------------------------------------------------------------------
from test_runner import MeanShiftDetector, _episode, _Result  # noqa: E402


class WriterDetector(MeanShiftDetector):
    """Writes into the recording it is given (as a careless detector might)."""

    def score(self, rec):
        rec.y[:] = 0.0
        return super().score(rec)


class HostileDetector(MeanShiftDetector):
    """Misbehaves on one seed: ``mode`` in nan, float_alarms, exit, die, hang."""

    def __init__(self, mode="nan", seed=1001, **kw):
        super().__init__(**kw)
        self.mode, self.seed = mode, seed

    def get_params(self):
        return {**super().get_params(), "mode": self.mode, "seed": self.seed}

    def score(self, rec):
        res = super().score(rec)
        if not np.array_equal(rec.y, _episode(self.seed).y):  # detectors see no seed
            return res
        if self.mode == "nan":
            res.scores[5] = np.nan
        elif self.mode == "float_alarms":
            return _Result(res.scores, res.alarms.astype(float) * 0.5, res.first_alarm_s, None)
        elif self.mode == "exit":
            raise SystemExit(3)
        elif self.mode == "die":
            os._exit(7)
        elif self.mode == "hang":
            while True:  # a hang that even swallows exceptions
                try:
                    threading.Event().wait(0.05)
                except Exception:
                    pass
        return res


HOSTILE = {"mean": MeanShiftDetector, "writer": WriterDetector, "hostile": HostileDetector}


def hostile_factory(spec):
    return HOSTILE[spec.name](**spec.params)


class NaNSource(FakeSource):
    """Episodes with one non-finite sample in sensor 0 (a dropout)."""

    def episodes(self, seeds):
        recs = super().episodes(seeds)
        for r in recs:
            r.y[100, 0] = np.nan
            r.speed_rad_s[0] = np.inf
        return recs


def _hostile_run(tmp_path, specs, out="run", n=6, source=None, **kw):
    return run_suite(make_suite(n), specs, tmp_path / out, progress=False,
                     detector_factory=hostile_factory, source=source or FakeSource(), **kw)


def _rows(res, label):
    return res.episodes[res.episodes["detector"] == label].reset_index(drop=True)


@pytest.mark.parametrize("workers", [1, 2])
def test_detector_writing_its_input_cannot_change_another(tmp_path, workers):
    alone = _hostile_run(tmp_path, [DetectorSpec("mean", "mean")], "alone", workers=1)
    both = _hostile_run(tmp_path, [DetectorSpec("writer", "writer"),
                                   DetectorSpec("mean", "mean")], "both", workers=workers)
    cols = ["episode", "detected", "first_alarm_s", "max_score_healthy", "max_score_fault",
            "status"]
    import pandas as pd

    pd.testing.assert_frame_equal(_rows(both, "mean")[cols], _rows(alone, "mean")[cols],
                                  check_dtype=False)
    writer = _rows(both, "writer")
    assert (writer["status"] == "error").all()
    assert writer["error"].str.contains("read-only").all()


def test_nan_sample_is_held_and_flagged_not_silencing(tmp_path):
    from rotorfdi_bench.harness.isolation import hold_last_finite

    held, bad = hold_last_finite(np.array([[np.nan, 1.0], [2.0, np.inf], [3.0, 4.0]]))
    np.testing.assert_array_equal(held, [[2.0, 1.0], [2.0, 1.0], [3.0, 4.0]])
    np.testing.assert_array_equal(bad, [True, True, False])
    res = _hostile_run(tmp_path, [DetectorSpec("mean", "mean")], source=NaNSource(),
                       workers=1)
    assert (res.episodes["status"] == "ok").all()
    assert np.isfinite(res.episodes[["max_score_healthy", "max_score_fault"]].fillna(0)).all(None)
    row = json.loads(next((tmp_path / "run" / "results").glob("*/000000.json")).read_text())
    assert row["n_nonfinite_samples"] == 2  # samples 0 (speed) and 100 (y)


@pytest.mark.parametrize("mode,message", [
    ("nan", r"scores: 1 of 500 non-finite \(first at sample 5"),
    ("float_alarms", "alarms must be boolean, got dtype float64"),
    ("exit", "SystemExit: 3"),
])
@pytest.mark.parametrize("workers", [1, 2])
def test_bad_output_or_exit_is_an_error_row(tmp_path, mode, message, workers):
    res = _hostile_run(tmp_path, [DetectorSpec("hostile", "hostile", {"mode": mode}),
                                  DetectorSpec("mean", "mean")], workers=workers,
                       episodes_per_task=1)
    hostile = _rows(res, "hostile")
    bad = hostile[hostile["seed"] == 1001]
    assert list(bad["status"]) == ["error"]
    assert bad["error"].str.contains(message).all(), bad["error"].tolist()
    assert (hostile[hostile["seed"] != 1001]["status"] == "ok").all()
    assert (_rows(res, "mean")["status"] == "ok").all() and len(res.episodes) == 12


@pytest.mark.parametrize("workers", [1, 2])
def test_hanging_detector_is_stopped_by_the_task_timeout(tmp_path, workers):
    import time

    t0 = time.monotonic()
    res = _hostile_run(tmp_path, [DetectorSpec("hostile", "hostile", {"mode": "hang"}),
                                  DetectorSpec("mean", "mean")], workers=workers,
                       episodes_per_task=1, task_timeout_s=2.0)
    assert time.monotonic() - t0 < 60
    bad = res.episodes[(res.episodes["seed"] == 1001) & (res.episodes["status"] == "error")]
    assert len(bad) >= 1 and bad["error"].str.contains("time limit of 2 s").all()
    ok = res.episodes[res.episodes["seed"] != 1001]
    assert (ok["status"] == "ok").all() and len(ok) == 10


def test_dying_worker_gives_error_rows_and_the_pool_is_rebuilt(tmp_path):
    res = _hostile_run(tmp_path, [DetectorSpec("hostile", "hostile", {"mode": "die"}),
                                  DetectorSpec("mean", "mean")], workers=2,
                       episodes_per_task=1)
    bad = res.episodes[res.episodes["status"] == "error"]
    assert set(bad["seed"]) == {1001}
    assert bad["error"].str.contains("worker process running this task died").all()
    assert (res.episodes[res.episodes["seed"] != 1001]["status"] == "ok").all()
    # not stored: the next run tries again
    again = _hostile_run(tmp_path, [DetectorSpec("mean", "mean")], workers=2)
    assert again.n_computed == 1


SLEEPY = '''
import os, time


class Sleepy:
    def __init__(self, n_calibration=0, calibration_seed=0):
        self.n_calibration, self.calibration_seed = n_calibration, calibration_seed

    def get_params(self):
        return {"n_calibration": self.n_calibration, "calibration_seed": self.calibration_seed}

    def fit(self, kit):
        self.threshold_ = 1.0
        return self

    def score(self, rec):
        open(os.path.join(os.environ["SLEEPY_MARKS"], str(os.getpid())), "w").close()
        time.sleep(120)
'''


def _children(pid: int) -> list[int]:
    out = []
    for stat_file in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat_file.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat_file.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_signal_stops_the_run_without_orphaned_workers(tmp_path, sig):
    import signal
    import subprocess
    import time

    from test_runner import _real_suite

    (tmp_path / "sleepy_plugin.py").write_text(SLEEPY)
    marks = tmp_path / "marks"
    marks.mkdir()
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "SLEEPY_MARKS": str(marks)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "rotorfdi_bench.cli", "run", "--suite",
         str(_real_suite(tmp_path, 4)), "--detector", "sleepy_plugin:Sleepy",
         "--out", str(tmp_path / "o"), "--workers", "2", "--no-progress"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while len(list(marks.iterdir())) < 2 and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.2)
        workers = [int(p.name) for p in marks.iterdir()]
        assert len(workers) == 2 and set(workers) <= set(_children(proc.pid))
        proc.send_signal(getattr(signal, sig))
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted" in err and "Traceback" not in err
    time.sleep(0.5)
    assert not [w for w in workers if _alive(w)]


# ----------------------------------------------------------------------------------------
# 4. run directories
# ----------------------------------------------------------------------------------------
def test_second_run_on_a_locked_out_fails_clearly(tmp_path, capsys):
    from rotorfdi_bench.harness.rundir import RunDir

    _fake_run(tmp_path)
    with RunDir(tmp_path / "run").lock("run"):
        with pytest.raises(ValueError, match=r"--out .*run is in use by this process "
                                             rf"\(pid {os.getpid()} run since"):
            _fake_run(tmp_path)
        assert cli_main(["leaderboard", "--recompute", str(tmp_path / "run")]) == 2
        assert "is in use by this process" in capsys.readouterr().err
    again, _ = _fake_run(tmp_path)  # released
    assert again.n_reused == 4


def test_concurrent_cli_runs_on_one_out(tmp_path):
    """Two processes 0.15 s apart: one runs, the other fails with the lock message."""
    import subprocess
    import time

    from test_runner import _real_suite

    (tmp_path / "sleepy_plugin.py").write_text(SLEEPY)
    (tmp_path / "marks").mkdir()
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "SLEEPY_MARKS": str(tmp_path / "marks")}
    suite = _real_suite(tmp_path, 1)
    cmd = [sys.executable, "-m", "rotorfdi_bench.cli", "run", "--suite", str(suite),
           "--out", str(tmp_path / "o"), "--workers", "1", "--no-progress"]
    first = subprocess.Popen(cmd + ["--detector", "sleepy_plugin:Sleepy"], env=env,
                             stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (tmp_path / "o" / ".lock").exists() or not (tmp_path / "o" / ".lock").read_text():
        assert time.monotonic() < deadline and first.poll() is None
        time.sleep(0.05)
    time.sleep(0.15)
    try:
        second = subprocess.run(cmd + ["--detectors", "uio"], env=env, capture_output=True,
                                text=True, timeout=300)
        assert first.poll() is None  # the first still runs (it sleeps 120 s in score)
    finally:
        first.terminate()
        first.communicate(timeout=60)
    assert second.returncode == 2
    assert "is in use by another process" in second.stderr
    assert "Traceback" not in second.stderr


@pytest.mark.parametrize("name", ["../../../ESCAPED_RUN", "/tmp/ESCAPED_ABS", "a/b", "..",
                                  ".", "quick run", ""])
def test_suite_name_cannot_leave_the_working_directory(tmp_path, name):
    suite = make_suite()
    data = suite.to_dict()
    data["suite"]["name"] = name
    with pytest.raises(ValueError, match=r"\[suite\] name must match \[A-Za-z0-9._-\]\+"
                       if name else "non-empty"):
        Suite.from_dict(data)


# ----------------------------------------------------------------------------------------
# 5. input validation: one line naming parameter, value and allowed range; exit code 2
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("key,value,message", [
    ("speed_max_rad_s", 1200.0, r"speed_max_rad_s must be a finite number <= 1000 rad/s, "
                                r"got 1200"),
    ("speed_min_rad_s", 1500.0, r"speed_max_rad_s must be a finite number >= speed_min_rad_s"),
    ("fault_weights", [float("nan")], r"fault_weights must be >= 0 with a positive sum"),
    ("duration_s", 1e9, r"duration_s must lie in \(0, 3600\] s, got 1000000000"),
    ("duration_s", float("inf"), r"duration_s must lie in \(0, 3600\] s, got inf"),
])
def test_scenario_bounds(quick_scenario_dict, key, value, message):
    from rotorfdi_bench.episodes.scenario import Scenario

    with pytest.raises(ValueError, match=message):
        Scenario.from_dict({**quick_scenario_dict, key: value})


@pytest.mark.parametrize("table,key,value,message", [
    ("scoring", "warmup_s", float("inf"), r"warmup_s must be a finite number >= 0 s, got inf"),
    ("scoring", "warmup_s", "0.1", r"warmup_s must be a finite number >= 0 s, got '0.1'"),
    ("scoring", "fa_rate_target", [0.1], r"fa_rate_target must lie in \[0, 1\], got \[0.1\]"),
    ("scoring", "speed_bands_hz", "0,50", "speed_bands_hz must be a list of numbers"),
    ("scoring", "speed_bands_hz", [0, "50"], "speed_bands_hz entries must be a finite number"),
    ("scoring", "n_examples", 2.5, r"n_examples must be an integer >= 0, got 2.5"),
    ("scoring", "profiles", 3, "profiles must be a table"),
    ("scoring", "profiles", {"standard": {"fp_weight": "high"}},
     r"\[scoring.profiles.standard\] fp_weight must be a finite number >= 0, got 'high'"),
    ("suite", "n_test_episodes", 10**12, r"n_test_episodes must be an integer in \[1, 1000000\]"),
    ("suite", "n_calibration_episodes", 10**9,
     r"n_calibration_episodes must be an integer in \[0, 100000\]"),
])
def test_suite_types_and_bounds(table, key, value, message):
    data = make_suite().to_dict()
    data[table][key] = value
    with pytest.raises(ValueError, match=message):
        Suite.from_dict(data)


def test_warmup_not_shorter_than_the_episode_is_refused(tmp_path, capsys):
    suite = tmp_path / "w.toml"
    suite.write_text(_suite_toml('["uio"]', "[scoring]\nwarmup_s = 0.6\n"))
    rc = cli_main(["run", "--suite", str(suite), "--out", str(tmp_path / "o"), "--workers",
                   "1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "warmup_s must lie in [0, duration_s) = [0, 0.6) s" in err
    assert len(err.strip().splitlines()) == 1


def _argparse_error(argv, capsys) -> str:
    with pytest.raises(SystemExit) as info:
        cli_main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


def test_out_pointing_at_a_file_or_unwritable_place(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("x")
    err = _argparse_error(["run", "--suite", "quick", "--out", str(f)], capsys)
    assert f"argument --out: directory '{f}' is an existing file" in err
    err = _argparse_error(["run", "--suite", "quick", "--out", str(f / "sub")], capsys)
    assert f"'{f}' is a file, not a directory" in err
    err = _argparse_error(["report", str(tmp_path), "--out", str(f)], capsys)
    assert "argument --out" in err
    if os.geteuid() != 0:  # root may write anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        err = _argparse_error(["run", "--suite", "quick", "--out", str(ro / "x")], capsys)
        assert "is not writable" in err


@pytest.mark.parametrize("value,message", [
    (".", "is a directory; give a file name ending in .png"),
    ("diagram", "must end in .png"),
])
def test_campbell_must_be_a_png_file(tmp_path, monkeypatch, capsys, value, message):
    monkeypatch.chdir(tmp_path)
    err = _argparse_error(["model", "--campbell", value], capsys)
    assert f"argument --campbell: '{value}' {message}" in err
    assert not list(tmp_path.glob("*.png"))


def test_campbell_into_a_missing_directory_is_created(tmp_path, capsys):
    target = tmp_path / "new" / "c.png"
    assert cli_main(["model", "--campbell", str(target)]) == 0
    assert target.is_file() and f"written to {target}" in capsys.readouterr().out


def test_os_errors_are_one_line_and_bugs_keep_their_traceback(tmp_path, monkeypatch, capsys):
    import rotorfdi_bench.cli.bench as bench

    def denied(args):
        raise PermissionError(13, "Permission denied", str(tmp_path / "x"))

    monkeypatch.setattr(bench, "_cmd_report", denied)
    assert cli_main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rotorfdi-bench report: error: [Errno 13] Permission denied")

    def bug(args):
        raise TypeError("a real bug")

    monkeypatch.setattr(bench, "_cmd_report", bug)
    with pytest.raises(TypeError, match="a real bug"):
        cli_main(["report", str(tmp_path)])


# ----------------------------------------------------------------------------------------
# 6. environment misuse
# ----------------------------------------------------------------------------------------
ENV_FAST = {"scenario": "quick", "frame_s": 0.05}


def test_step_after_termination_raises_until_reset():
    from rotorfdi_bench.envs import RotorFDIEnv

    env = RotorFDIEnv(**ENV_FAST)
    env.reset(seed=100)
    _, reward, terminated, truncated, _ = env.step(1)  # an alarm ends the episode
    assert terminated or truncated
    with pytest.raises(RuntimeError, match=r"episode has ended.*call reset\(\)"):
        env.step(1)
    with pytest.raises(RuntimeError, match="episode has ended"):
        env.step(0)
    env.reset(seed=100)
    env.step(0)  # fine again


def test_step_after_truncation_raises():
    from rotorfdi_bench.envs import RotorFDIEnv

    env = RotorFDIEnv(terminate_on_alarm=False, **ENV_FAST)
    env.reset(seed=100)
    for _ in range(1000):
        *_, terminated, truncated, _ = env.step(0)
        if terminated or truncated:
            break
    assert truncated
    with pytest.raises(RuntimeError, match="episode has ended"):
        env.step(0)


@pytest.mark.parametrize("seed", [2**63, -1, 1.5, "7", True])
def test_reset_with_a_bad_seed_is_a_clear_error(seed):
    from rotorfdi_bench.envs import RotorFDIEnv

    env = RotorFDIEnv(**ENV_FAST)
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2\*\*63 - 1\]"):
        env.reset(seed=seed)
    env.reset(seed=2**63 - 1)  # the largest seed works


@pytest.mark.parametrize("actions,message", [
    ([0.5, 0], "actions must be integers"),
    (np.array([1.0, 0.0]), "dtype float64 is not cast"),
    ([True, False], "actions must be integers"),
    ([0], "num_envs=2 entries"),
])
def test_vector_env_rejects_non_integer_actions(actions, message):
    from rotorfdi_bench.envs.vector import RotorFDIVectorEnv

    env = RotorFDIVectorEnv(num_envs=2, **ENV_FAST)
    env.reset(seed=100)
    with pytest.raises(ValueError, match=message):
        env.step(actions)
    with pytest.raises(ValueError, match=r"seed \+ num_envs - 1"):
        env.reset(seed=2**63 - 1)
    env.step(np.array([0, 0]))
