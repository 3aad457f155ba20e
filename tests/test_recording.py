"""Recording container: validation, NPZ round trip, atomic writes."""

from __future__ import annotations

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
