"""``rotorfdi-bench generate``: episode files, index CSV, resume, errors."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from rotorfdi_bench.cli.data import INDEX_COLUMNS
from rotorfdi_bench.cli.main import main
from rotorfdi_bench.episodes.assembly import make_episode
from rotorfdi_bench.episodes.recording import Recording


def _index(path):
    with open(path / "index.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_generate_writes_episodes_and_index(tmp_path, capsys):
    out = tmp_path / "data"
    assert (
        main(
            [
                "generate",
                "--scenario",
                "quick",
                "--episodes",
                "4",
                "--seed",
                "10",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    rows = _index(out)
    assert [r["seed"] for r in rows] == ["10", "11", "12", "13"]
    assert tuple(rows[0]) == INDEX_COLUMNS
    assert (out / "scenario.json").exists()
    for r in rows:
        rec = Recording.load_npz(out / r["file"])
        ref = make_episode("quick", int(r["seed"]))
        np.testing.assert_array_equal(rec.y, ref.y)
        np.testing.assert_array_equal(rec.truth.fault_active, ref.truth.fault_active)
        assert r["fault_type"] == ref.truth.fault_type
        if ref.truth.is_faulty:
            assert float(r["onset_s"]) == ref.truth.onset_s
            assert float(r["magnitude"]) == ref.truth.magnitude
        else:
            assert r["onset_s"] == "" and math.isnan(rec.truth.onset_s)
        assert r["speed_profile"] == "constant" and r["scenario"] == "quick"
        assert float(r["speed_start_rad_s"]) == ref.speed_rad_s[0]
    assert not list(out.glob(".*.tmp"))  # no temporary leftovers
    assert "wrote 4 episodes" in capsys.readouterr().out


def test_generate_resumes_and_refuses_other_scenario(tmp_path):
    out = tmp_path / "d"
    args = ["generate", "--scenario", "quick", "--episodes", "3", "--seed", "0", "--out", str(out)]
    assert main(args) == 0
    (out / "episode-1.npz").unlink()
    kept = (out / "episode-0.npz").stat().st_mtime_ns
    assert main(args) == 0
    assert (out / "episode-1.npz").exists()
    assert (out / "episode-0.npz").stat().st_mtime_ns == kept
    assert len(_index(out)) == 3
    other = ["generate", "--scenario", "testrig-4sensor", "--episodes", "1", "--out", str(out)]
    assert main(other) == 2
    assert main(other + ["--overwrite"]) == 0


def test_generate_from_toml(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text(
        '[scenario]\nbase = "quick"\nname = "tiny"\nduration_s = 0.2\n'
        'onset_min_s = 0.05\nonset_max_s = 0.1\nfault_types = ["sensor_bias"]\n'
    )
    out = tmp_path / "t"
    assert main(["generate", "--scenario", str(toml), "--episodes", "2", "--out", str(out)]) == 0
    rows = _index(out)
    assert {r["scenario"] for r in rows} == {"tiny"}
    assert {r["fault_type"] for r in rows} <= {"none", "sensor_bias"}


@pytest.mark.parametrize(
    "argv, word",
    [
        (["--scenario", "nope", "--episodes", "1"], "--scenario"),
        (["--scenario", "quick", "--episodes", "0"], "--episodes"),
        (["--scenario", "quick", "--episodes", "1", "--seed", "-3"], "--seed"),
    ],
)
def test_generate_bad_input(tmp_path, capsys, argv, word):
    assert main(["generate", *argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert word in err and "error" in err
