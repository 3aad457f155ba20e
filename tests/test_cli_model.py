"""``rotorfdi-bench model`` command line contract."""

from __future__ import annotations

import json

import pytest

from rotorfdi_bench.cli.main import main


@pytest.mark.parametrize("n_sensors", [4, 8])
def test_model_json(capsys, n_sensors):
    assert main(["model", "--sensors", str(n_sensors), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in (
        "natural_frequencies_hz",
        "critical_speeds_hz",
        "n_states_nominal",
        "n_states_truth",
        "n_sensors",
        "sensors",
    ):
        assert key in out
    assert out["n_sensors"] == n_sensors == len(out["sensors"])
    assert out["natural_frequencies_hz"] == sorted(out["natural_frequencies_hz"])
    assert out["n_states_nominal"] == 16 and out["n_states_truth"] > 16
    assert set(out["sensors"][0]) >= {"name", "axial_position_m", "direction"}
    assert 46.0 <= out["critical_speeds_hz"][0] <= 48.5


def test_model_campbell_png(tmp_path, capsys):
    png = tmp_path / "campbell.png"
    assert main(["model", "--campbell", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "critical speeds" in capsys.readouterr().out


def test_model_bad_sensor_count(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["model", "--sensors", "6"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err
