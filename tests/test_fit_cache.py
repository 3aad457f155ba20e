"""The fit cache (harness/fit_cache.py): plain-data codec, keys, tamper checks, and the
runner loading cached fits with the same leaderboard as fresh fits."""

from __future__ import annotations

import json
from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import pytest
from suite_files import real_suite_text

from rotorfdi_bench.harness import fit_cache as fc
from rotorfdi_bench.harness import identity
from rotorfdi_bench.harness.leaderboard import TIMING_COLUMNS
from rotorfdi_bench.utils.scratch import ScratchBuffer


# the codec only builds classes of the package: test objects are made of package classes
# (ScratchBuffer: reduced as "class called"; ResidualEvaluator: a plain dataclass-like
# object) and of a test-only class that the tests pass as the one declared extra class
@dataclass(eq=False)
class Holder:
    a: object = None
    b: object = None
    c: dict = field(default_factory=dict)


Pair = namedtuple("Pair", "x y")


class Slotted:
    __slots__ = ("u", "v")


def _roundtrip(obj, extra=Holder):
    tree, arrays = fc.encode_state(obj, extra)
    json.dumps(tree, allow_nan=False)  # the tree is strict JSON
    specs, data = fc._pack(arrays)
    return fc.decode_state(tree, fc._unpack(specs, np.frombuffer(data, np.uint8)), extra)


def test_codec_round_trip_keeps_values_types_sharing_and_array_layout():
    shared = np.arange(6.0).reshape(2, 3)
    fortran = np.asfortranarray(np.arange(12.0).reshape(3, 4))
    frozen = np.linspace(0, 1, 5)
    frozen.flags.writeable = False
    inner = [1, 2]
    obj = Holder(a=[shared, shared, fortran, frozen, np.float32(1.5), np.int64(-3)],
                 b=(float("nan"), float("-inf"), 1e-310, 2**70, True, None, "s", 1 + 2j),
                 c={1: inner, (2, "k"): inner, 0.5: ScratchBuffer(), "e": [], "t": ()})
    obj.c["self"] = obj  # a cycle
    back = _roundtrip(obj)
    assert type(back) is Holder and back.c["self"] is back
    a = back.a
    assert a[0] is a[1] and np.array_equal(a[0], shared) and a[0].flags.writeable
    assert a[2].flags.f_contiguous and not a[2].flags.c_contiguous
    assert np.array_equal(a[2], fortran)
    assert not a[3].flags.writeable and np.array_equal(a[3], frozen)
    assert type(a[4]) is np.float32 and a[4] == 1.5 and type(a[5]) is np.int64
    assert np.isnan(back.b[0]) and back.b[1:] == (float("-inf"), 1e-310, 2**70, True, None,
                                                  "s", 1 + 2j)
    assert back.c[1] is back.c[(2, "k")] and back.c[1] == [1, 2]
    assert type(back.c[0.5]) is ScratchBuffer and back.c["t"] == ()


def test_codec_handles_namedtuples_and_slots_of_package_classes():
    from rotorfdi_bench.detectors.numerics import ErrorCoordinates

    ec = ErrorCoordinates(np.eye(2), np.eye(2), np.zeros((2, 2)), np.ones(2), 3.0)
    back = _roundtrip(Holder(a=ec))
    assert type(back.a) is ErrorCoordinates and back.a.eigenvector_condition == 3.0
    assert np.array_equal(back.a.SK1, np.ones(2))


@pytest.mark.parametrize("bad", [
    lambda: 1,  # a function
    np.random.default_rng(0),  # another library's object
    Pair(1, 2),  # a class outside the package (and not the declared one)
    Holder,  # a class object
    np.array([object()], dtype=object),  # an object array
    np,  # a module
])
def test_codec_refuses_what_has_no_plain_data_form(bad):
    with pytest.raises(fc.NotCacheable):
        fc.encode_state(Holder(a=bad), Holder)
    s = Slotted()
    s.u = 1
    with pytest.raises(fc.NotCacheable):  # not a package class, not the declared one
        fc.encode_state(s)


@pytest.mark.parametrize("ref", ["os:system", "builtins:eval", "subprocess:Popen",
                                 "rotorfdi_bench.harness.fit_cache:_class_ref",
                                 "rotorfdi_bench.nonexistent:X",
                                 "rotorfdi_bench.detectors.nonexistent:X",
                                 "rotorfdi_bench.harness.runner:RunResult",
                                 "rotorfdi_bench.cli.__main__:X",
                                 "rotorfdi_bench.detectors.__main__:X",
                                 "rotorfdi_bench..detectors:X",
                                 "rotorfdi_bench:DesignKit"])
def test_decoder_builds_only_package_classes(ref):
    # a class outside the library layers is refused before its module is imported
    # (rotorfdi_bench.cli.__main__ would run the command line on import)
    import sys

    module = ref.split(":")[0]
    was_imported = module in sys.modules
    tree = {"O": ref, "n": 0, "s": {"D": [], "n": 1}}
    with pytest.raises(ValueError):
        fc.decode_state(tree, [])
    with pytest.raises(ValueError):
        fc.decode_state({"N": ref, "n": 0, "a": {"T": ["echo"], "n": 1}}, [])
    assert (module in sys.modules) == was_imported


# -- entries --------------------------------------------------------------------------------
def _fitted_evaluator():
    from rotorfdi_bench.detectors.evaluation import ResidualEvaluator

    ev = ResidualEvaluator()
    ev.threshold_ = 1.25
    ev.calibration_maxima_ = np.array([0.5, 1.0])
    return ev


def test_store_then_load_and_every_tampering_is_a_miss(tmp_path):
    ev = _fitted_evaluator()
    key = "ab" + "1" * 62
    assert fc.store_fit(tmp_path, key, ev, {"design_time_s": 2.5})
    det, meta = fc.load_fit(tmp_path, key, type(ev))
    assert det.threshold_ == 1.25 and np.array_equal(det.calibration_maxima_, [0.5, 1.0])
    assert meta == {"design_time_s": 2.5}
    path = fc.entry_path(tmp_path, key)
    tag = path.with_name(path.name + ".hmac")
    good, good_tag = path.read_bytes(), tag.read_bytes()

    # one byte of the threshold's array changed: the tag no longer matches
    raw = bytearray(good)
    i = raw.rfind(np.array([0.5, 1.0]).tobytes())
    assert i > 0
    raw[i] ^= 1
    path.write_bytes(bytes(raw))
    assert fc.load_fit(tmp_path, key, type(ev)) is None
    path.write_bytes(good)
    assert fc.load_fit(tmp_path, key, type(ev)) is not None
    tag.unlink()  # untagged (a crash between the two writes)
    assert fc.load_fit(tmp_path, key, type(ev)) is None
    tag.write_bytes(b"0" * 64)  # a tag not made with this machine's key
    assert fc.load_fit(tmp_path, key, type(ev)) is None
    tag.write_bytes(good_tag)
    # the intact entry copied under another key: the tag covers the key
    other = "cd" + "2" * 62
    dest = fc.entry_path(tmp_path, other)
    dest.parent.mkdir(parents=True)
    dest.write_bytes(good)
    dest.with_name(dest.name + ".hmac").write_bytes(good_tag)
    assert fc.load_fit(tmp_path, other, type(ev)) is None
    # asked for another class than the one stored
    assert fc.load_fit(tmp_path, key, ScratchBuffer) is None


def test_key_depends_on_what_determines_the_fit(monkeypatch):
    from types import SimpleNamespace

    from rotorfdi_bench.detectors.observer import ObserverDetector

    src = SimpleNamespace(kit_key="k1")
    suite = SimpleNamespace(n_calibration_episodes=10, calibration_seed=2)
    key = fc.fit_cache_key(ObserverDetector(), src, suite)
    assert key == fc.fit_cache_key(ObserverDetector(), SimpleNamespace(kit_key="k1"), suite)
    others = [
        fc.fit_cache_key(ObserverDetector(), SimpleNamespace(kit_key="k2"), suite),
        fc.fit_cache_key(ObserverDetector(), src, SimpleNamespace(n_calibration_episodes=11,
                                                                  calibration_seed=2)),
        fc.fit_cache_key(ObserverDetector(), src, SimpleNamespace(n_calibration_episodes=10,
                                                                  calibration_seed=3)),
        fc.fit_cache_key(ObserverDetector().set_params(evaluator__window_s=0.031), src, suite),
    ]
    # edited package files (code or data, identity.source_hash) are another fit too
    monkeypatch.setattr(identity, "source_hash", lambda: "edited")
    others.append(fc.fit_cache_key(ObserverDetector(), src, suite))
    monkeypatch.undo()
    assert None not in others and len({key, *others}) == 6
    assert fc.fit_cache_key(ObserverDetector(), SimpleNamespace(kit_key=None), suite) is None


def test_every_package_data_file_is_in_the_result_and_fit_keys(tmp_path, monkeypatch):
    """identity.source_hash is the one hash of the package's code *and* data files: one
    changed byte of any data file (a suite table, the ROSS rotor's table) changes the
    code hash (so every run-directory key: stored results are not reused) and every fit
    cache key; bytecode does not count."""
    import shutil
    from pathlib import Path
    from types import SimpleNamespace

    from rotorfdi_bench.detectors.observer import ObserverDetector

    copy = tmp_path / "rotorfdi_bench"
    shutil.copytree(identity.PACKAGE_ROOT, copy,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    data = sorted(p.relative_to(copy) for p in copy.rglob("*")
                  if p.is_file() and p.suffix != ".py")
    assert {Path("harness/suites/quick.toml"), Path("harness/suites/sensor-faults.toml"),
            Path("physics/data/ross_rotor_example.toml")} <= set(data)
    src = SimpleNamespace(kit_key="k1")
    suite = SimpleNamespace(n_calibration_episodes=10, calibration_seed=2)
    monkeypatch.setattr(identity, "PACKAGE_ROOT", copy)

    def keys() -> tuple:
        identity.source_hash.cache_clear()
        return (identity.source_hash(), identity.code_hash(ObserverDetector),
                fc.fit_cache_key(ObserverDetector(), src, suite))

    try:
        base = keys()
        assert base[0] == identity.files_hash(copy)
        (copy / "harness" / "__pycache__").mkdir()
        (copy / "harness" / "__pycache__" / "identity.cpython-311.pyc").write_bytes(b"x")
        assert keys() == base
        for rel in data:
            path = copy / rel
            text = path.read_bytes()
            path.write_bytes(text.replace(b"=", b"= ", 1) if b"=" in text else text + b" ")
            changed = keys()
            path.write_bytes(text)
            assert all(a != b for a, b in zip(base, changed, strict=True)), rel
        assert keys() == base
    finally:
        identity.source_hash.cache_clear()  # the real package's hash again


def test_user_detector_is_cached_only_when_it_declares_its_state():
    from types import SimpleNamespace

    from rotorfdi_bench.detectors.observer import ObserverDetector

    class Plain(ObserverDetector):
        pass

    class Declared(ObserverDetector):
        fit_state_cacheable = True

    Declared.__qualname__ = "Declared"  # a module-level class in a user's plugin
    src = SimpleNamespace(kit_key="k1")
    suite = SimpleNamespace(n_calibration_episodes=1, calibration_seed=0)
    assert fc.fit_cache_key(Plain(), src, suite) is None

    class Sub(Declared):  # inherits the declaration: not declared by itself
        pass

    assert fc.fit_cache_key(Sub(), src, suite) is None
    assert fc.fit_cache_key(Declared(), src, suite) is not None


# -- the runner -------------------------------------------------------------------------------



def _tables(out):
    return {name: pd.read_csv(out / name, dtype=str, keep_default_na=False).drop(
        columns=list(TIMING_COLUMNS), errors="ignore")
        for name in ("leaderboard.csv", "episodes.csv")}


def test_runner_loads_cached_fits_with_the_same_leaderboard_and_refits_a_tampered_one(
        tmp_path, monkeypatch):
    pytest.importorskip("rotorfdi_bench.episodes.scenario")
    from rotorfdi_bench.harness.runner import parse_detector_list, run_suite
    from rotorfdi_bench.harness.suites import load_suite

    monkeypatch.setenv("ROTORFDI_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("ROTORFDI_BENCH_FIT_CACHE", raising=False)
    path = tmp_path / "suite.toml"
    path.write_text(real_suite_text("fit-cache-small", 4, 200.0, n_examples=1))
    suite = load_suite(path)
    specs = parse_detector_list("observer,signal", (), suite)

    def run(name, **kw):
        res = run_suite(suite, specs, tmp_path / name, workers=1, progress=False, **kw)
        metas = sorted((tmp_path / name / "designs").glob("*.json"))
        return res, [json.loads(p.read_text())["fit_cache"] for p in metas]

    res, states = run("fresh", fit_cache=False)
    assert states == ["off", "off"] and res.n_fits == 2
    _, states = run("first")
    assert states == ["stored", "stored"]
    entries = sorted((tmp_path / "cache" / "fits").rglob("*.npz"))
    assert len(entries) == 2
    res, states = run("second")
    assert states == ["hit", "hit"] and res.n_fits == 2 and res.n_computed == 8
    assert res.n_fits_cached == 2 and set(res.phase_times_s) == {"setup", "fits", "scoring",
                                                                  "tables"}
    # the tables the run built from the rows it wrote equal those rebuilt from the files
    from rotorfdi_bench.harness.leaderboard import write_outputs

    written = {n: (tmp_path / "second" / n).read_bytes() for n in ("leaderboard.csv",
                                                                    "episodes.csv")}
    write_outputs(tmp_path / "second")
    for n, data in written.items():
        text, again = data.decode(), (tmp_path / "second" / n).read_text()
        # the timing columns come from the same files: everything is equal
        assert text == again, n
    reference = _tables(tmp_path / "fresh")
    for name in ("first", "second"):
        for table, df in _tables(tmp_path / name).items():
            pd.testing.assert_frame_equal(df, reference[table], obj=f"{name} {table}")

    # a tampered entry (one byte of its data) is refitted and stored again
    raw = bytearray(entries[0].read_bytes())
    raw[-100] ^= 0xFF
    entries[0].write_bytes(bytes(raw))
    _, states = run("third")
    assert sorted(states) == ["hit", "stored"]
    for table, df in _tables(tmp_path / "third").items():
        pd.testing.assert_frame_equal(df, reference[table], obj=f"third {table}")
    # the environment switch turns it off
    monkeypatch.setenv("ROTORFDI_BENCH_FIT_CACHE", "0")
    _, states = run("fourth")
    assert states == ["off", "off"]


def test_cache_is_bounded_least_recently_used_first(tmp_path, monkeypatch):
    import os
    import time

    ev = _fitted_evaluator()
    keys = [c * 64 for c in "abcd"]
    for i, key in enumerate(keys[:3]):
        assert fc.store_fit(tmp_path, key, ev, {})
        t = time.time() - 100 + i  # a before b before c
        os.utime(fc.entry_path(tmp_path, key), (t, t))
    size = sum(p.stat().st_size for p in tmp_path.rglob("*") if p.is_file())
    assert fc.load_fit(tmp_path, keys[0], type(ev)) is not None  # a used last now
    # room for about three entries: the fourth pushes out the least recently used (b)
    monkeypatch.setenv("ROTORFDI_BENCH_FIT_CACHE_MAX_MB", str(size / 3 * 3.5 / 2**20))
    assert fc.store_fit(tmp_path, keys[3], ev, {})
    left = {key for key in keys if fc.entry_path(tmp_path, key).is_file()}
    assert left == {keys[0], keys[3]} or left == {keys[0], keys[2], keys[3]}
    assert keys[1] not in left and not fc.entry_path(tmp_path, keys[1]).with_name(
        keys[1] + ".npz.hmac").exists()
    for bad in ("0", "-1", "x", "nan"):
        monkeypatch.setenv("ROTORFDI_BENCH_FIT_CACHE_MAX_MB", bad)
        with pytest.raises(ValueError, match="ROTORFDI_BENCH_FIT_CACHE_MAX_MB"):
            fc.fit_cache_max_bytes()
    monkeypatch.delenv("ROTORFDI_BENCH_FIT_CACHE_MAX_MB")
    assert fc.fit_cache_max_bytes() == fc.DEFAULT_MAX_BYTES
