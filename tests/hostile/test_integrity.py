"""Integrity of what is read back: results, manifest, caches, atomic writes.

Part of the hostile-input probes of issue 12 (docs/RELIABILITY.md tabulates them).
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from hostile_helpers import (
    fake_run,
)

from rotorfdi_bench.cli.main import main as cli_main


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
    first, _ = fake_run(tmp_path)
    ref = first.episodes.drop(columns=["score_time_s"])
    bad = next((tmp_path / "run" / "results").glob("*/000003.json"))
    _damage(bad, how)
    again, msgs = fake_run(tmp_path)
    assert (again.n_computed, again.n_reused) == (1, 3)
    assert any(str(bad) in m and "moved to" in m for m in msgs), msgs
    assert list((tmp_path / "run" / "quarantine" / "results").rglob("000003.json"))
    import pandas as pd

    pd.testing.assert_frame_equal(again.episodes.drop(columns=["score_time_s"]), ref)


def test_leaderboard_recompute_names_and_sets_aside_bad_files(tmp_path, capsys):
    fake_run(tmp_path)
    bad = next((tmp_path / "run" / "results").glob("*/000002.json"))
    _damage(bad, "truncated")
    rc = cli_main(["leaderboard", "--recompute", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert rc == 0 and str(bad) in err and "recomputed by the next run" in err
    import pandas as pd

    board = pd.read_csv(tmp_path / "run" / "leaderboard.csv")
    assert board.loc[0, "n_episodes"] == 3
    again, _ = fake_run(tmp_path)
    assert (again.n_computed, again.n_reused) == (1, 3)


def test_damaged_manifest_is_named(tmp_path, capsys):
    fake_run(tmp_path)
    manifest = tmp_path / "run" / "run.json"
    manifest.write_text(manifest.read_text()[:40])
    rc = cli_main(["leaderboard", "--recompute", str(tmp_path / "run")])
    assert rc == 2 and f"{manifest} is damaged" in capsys.readouterr().err


def _counting_source(tmp_path, monkeypatch, scenario):
    import rotorfdi_bench.episodes.assembly as scen
    from rotorfdi_bench.harness.episode_cache import ScenarioSource

    calls = []
    real = scen.make_episodes

    def counting(scenario, seeds, **kwargs):
        calls.append(list(seeds))
        return real(scenario, seeds, **kwargs)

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


def test_damaged_example_trace_is_named_and_left_out_of_the_report(tmp_path, capsys):
    from rotorfdi_bench.harness.report import make_report

    fake_run(tmp_path)
    trace = next((tmp_path / "run" / "examples").rglob("*.npz"))
    trace.write_bytes(trace.read_bytes()[:50])
    written = make_report(tmp_path / "run")
    assert written and all(Path(p).is_file() for p in written)
    assert f"warning: {trace}: unreadable example trace" in capsys.readouterr().err
