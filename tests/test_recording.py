"""Recording container: validation, NPZ round trip, atomic writes."""

from __future__ import annotations

import dataclasses
import os
import stat

import numpy as np
import pytest

from rotorfdi_bench.episodes.recording import GroundTruth, Recording
from rotorfdi_bench.utils.jsonio import atomic_write_bytes


def _recording(n=50, with_truth=True):
    rng = np.random.default_rng(0)
    truth = (
        GroundTruth(np.arange(n) >= 20, "disc_unbalance", 0.002, 1.0, {"disc": "left"})
        if with_truth
        else None
    )
    return Recording(
        10_000.0,
        rng.normal(size=(n, 4)),
        np.full(n, 300.0),
        np.linspace(0, 1.5, n),
        np.zeros((n, 2)),
        ("s1", "s2", "s3", "s4"),
        truth,
        {"seed": 7},
    )


def test_npz_round_trip(tmp_path):
    rec = _recording()
    rec.save_npz(tmp_path / "r.npz")
    back = Recording.load_npz(tmp_path / "r.npz")
    np.testing.assert_array_equal(back.y, rec.y)
    np.testing.assert_array_equal(back.truth.fault_active, rec.truth.fault_active)
    assert back.truth.fault_type == "disc_unbalance" and back.truth.params == {"disc": "left"}
    assert back.meta == {"seed": 7} and back.sensor_names == rec.sensor_names
    assert rec.without_truth().truth is None


def test_shape_validation_names_the_field():
    with pytest.raises(ValueError, match=r"speed_rad_s must have shape \(50,\)"):
        Recording(1e4, np.zeros((50, 2)), np.zeros(49), np.zeros(50), np.zeros((50, 0)), ("a", "b"))
    with pytest.raises(ValueError, match=r"sensor_names must have 2 entries"):
        Recording(1e4, np.zeros((50, 2)), np.zeros(50), np.zeros(50), np.zeros((50, 0)), ("a",))


def test_atomic_write_leaves_no_temp_files_and_normal_mode(tmp_path):
    target = tmp_path / "sub" / "out.csv"
    atomic_write_bytes(target, b"a,b\n1,2\n")
    assert target.read_bytes() == b"a,b\n1,2\n"
    assert os.listdir(target.parent) == ["out.csv"]
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask


def test_atomic_write_failure_keeps_old_content(tmp_path, monkeypatch):
    target = tmp_path / "out.csv"
    target.write_bytes(b"old")

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["out.csv"]


def _assert_same_recording(back, rec):
    assert back.sample_rate_hz == rec.sample_rate_hz and back.sensor_names == rec.sensor_names
    for name in ("y", "speed_rad_s", "angle_rad", "u"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rec, name), err_msg=name)
    assert back.meta == rec.meta
    if rec.truth is None:
        assert back.truth is None
    else:
        np.testing.assert_array_equal(back.truth.fault_active, rec.truth.fault_active)
        assert (back.truth.fault_type, back.truth.onset_s, back.truth.magnitude,
                back.truth.params) == (rec.truth.fault_type, rec.truth.onset_s,
                                       rec.truth.magnitude, rec.truth.params)


def test_to_pandas_columns_units_index_and_labels():
    rec = _recording()
    df = rec.to_pandas()
    assert list(df.columns) == ["s1_m", "s2_m", "s3_m", "s4_m", "speed_rad_s", "angle_rad",
                                "u0_V", "u1_V", "fault_active", "fault_type"]
    assert df.index.name == "t_s" and len(df) == rec.n_samples
    np.testing.assert_allclose(np.diff(df.index), 1e-4, rtol=1e-9)  # 10 kHz: 0.1 ms steps
    assert df.index[0] == 0.0
    np.testing.assert_array_equal(df["s3_m"], rec.y[:, 2])
    np.testing.assert_array_equal(df["u1_V"], rec.u[:, 1])
    assert df["fault_active"].dtype == bool and df["fault_active"].sum() == 30
    assert set(df["fault_type"]) == {"disc_unbalance"}
    assert df.attrs["units"]["s1_m"] == "m" and df.attrs["units"]["speed_rad_s"] == "rad/s"
    assert df.attrs["truth"]["onset_s"] == 0.002 and df.attrs["sample_rate_hz"] == 10_000.0
    # the first faulty sample is at the onset time (label columns agree with the truth)
    assert df.index[df["fault_active"].to_numpy()][0] == pytest.approx(20 / 10_000.0)
    assert rec.to_frame is not None and list(rec.to_frame().columns) == list(df.columns)


def test_to_pandas_without_truth_has_no_label_columns():
    df = _recording().without_truth().to_pandas()
    assert not {"fault_active", "fault_type"} & set(df.columns)
    assert "truth" not in df.attrs and df.attrs["meta"] == {}


@pytest.mark.parametrize("with_truth", [True, False])
def test_pandas_round_trip(with_truth):
    rec = _recording(with_truth=with_truth)
    _assert_same_recording(Recording.from_pandas(rec.to_pandas()), rec)


def test_from_pandas_rejects_foreign_frames():
    df = _recording().to_pandas()
    with pytest.raises(ValueError, match="lacks the signal columns"):
        Recording.from_pandas(df.drop(columns="s2_m"))
    resampled = df.iloc[::2].copy()
    resampled.attrs = df.attrs
    with pytest.raises(ValueError, match="sample times"):
        Recording.from_pandas(resampled)
    bare = df.copy()
    bare.attrs = {}
    with pytest.raises(ValueError, match="attrs lacks"):
        Recording.from_pandas(bare)


def test_simulated_episode_round_trips_through_pandas():
    from rotorfdi_bench.episodes.assembly import make_episode

    rec = make_episode("quick", 3, {"fault_type": "disc_unbalance", "onset_s": 0.3})
    df = rec.to_pandas()
    assert df.index[df["fault_active"].to_numpy()][0] == pytest.approx(0.3)
    _assert_same_recording(Recording.from_pandas(df), rec)


@pytest.mark.parametrize("fs", [10_000.0, 3_000.0, 44_100.0, 7.0])
def test_frame_sample_times_cached_equal_fresh_arange(fs):
    """frame's t_s (a view of the times shared per length and rate) equals the sample
    times computed afresh as arange(start, stop) / fs bit for bit, for any slice, also
    after the rate or the signals are replaced; recordings and their copies share the
    times, which are no part of a recording's state (pickles hold the fields only)."""
    import pickle

    rec = _recording(n=1237)
    rec.sample_rate_hz = fs
    for start, stop in [(0, 1237), (5, 17), (1200, 5000), (-10, None), (3, 3), (None, 40)]:
        sl = slice(start, stop)
        t = rec.frame(start, stop).t_s
        ref = np.arange(*sl.indices(rec.n_samples)) / fs
        assert t.dtype == ref.dtype and t.shape == ref.shape
        assert t.tobytes() == ref.tobytes()
        assert not t.flags.writeable  # a view of the shared cache
    assert rec.t_s.tobytes() == (np.arange(1237) / fs).tobytes() and rec.t_s.flags.writeable
    rec.sample_rate_hz = 2 * fs
    assert rec.frame(0, 9).t_s.tobytes() == (np.arange(9) / (2 * fs)).tobytes()
    rec.y = rec.y[:100]
    assert rec.frame(0, 1000).t_s.shape == (100,)
    one, other = _recording(n=321), _recording(n=321, with_truth=False)
    one.sample_rate_hz = other.sample_rate_hz = fs
    assert one.frame(0, 10).t_s.base is one.without_truth().frame(5, 50).t_s.base
    assert one.frame(0, 10).t_s.base is other.frame(0, 1).t_s.base
    fields = {f.name for f in dataclasses.fields(Recording)}
    for rate in (np.array(fs), np.float32(fs), int(fs) if fs == int(fs) else fs):
        one.sample_rate_hz = rate  # any real scalar, as the division takes it
        assert one.frame(2, 9).t_s.tobytes() == (np.arange(2, 9) / rate).tobytes()
        assert one.t_s.tobytes() == (np.arange(321) / rate).tobytes()
    assert set(vars(one)) == fields == set(vars(pickle.loads(pickle.dumps(one))))
