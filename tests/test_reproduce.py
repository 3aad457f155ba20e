"""``rotorfdi-bench reproduce``: files, CSV contracts and the paper's qualitative findings."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from rotorfdi_bench.cli.main import main


@pytest.fixture(scope="module")
def outdir(tmp_path_factory, design_cache_root):
    # the session's shared design cache (conftest.py): the 8-sensor MMP design is the one
    # that tests/test_mmp.py solves cold through the CLI
    out = tmp_path_factory.mktemp("reproduce")
    assert main(["reproduce", "--out", str(out), "--quiet", "--n-speeds", "16"]) == 0
    return out


@pytest.mark.slow
def test_all_files_written(outdir):
    for stem in (
        "fig6_outputs",
        "fig7_uio_residuals",
        "fig8_mmp_residuals",
        "fig9_outputs_47hz",
        "fig10_uio_47hz",
        "fig11_mmp_47hz",
    ):
        png = (outdir / f"{stem}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
        with open(outdir / f"{stem}.csv") as fh:
            rows = list(csv.reader(fh))
        assert len(rows) > 10 and all(len(r) == len(rows[0]) for r in rows)
    assert not list(outdir.glob(".*.tmp"))  # atomic writes leave no temporaries


@pytest.mark.slow
def test_residual_ratio_table_contract(outdir):
    with open(outdir / "residual_ratios.csv") as fh:
        reader = csv.DictReader(fh)
        assert reader.fieldnames == ["detector", "n_sensors", "omega_hz", "channel", "ratio"]
        rows = list(reader)
    eight = [r for r in rows if r["n_sensors"] == "8"]
    four = [r for r in rows if r["n_sensors"] == "4"]
    assert {r["detector"] for r in eight} == {"uio", "mmp"}
    assert len(eight) == 2 * 16 * 8 and len(four) == 2 * 4
    assert all(float(r["omega_hz"]) == 47.0 for r in four)
    assert all(np.isfinite(float(r["ratio"])) and float(r["ratio"]) > 0 for r in rows)


@pytest.mark.slow
def test_findings(outdir):
    """What the simulation shows (recorded, not tuned): the paper's 6 / 2 directions, and
    the UIO separating the fault over most of the range with 8 sensors."""
    summary = json.loads((outdir / "summary.json").read_text())
    assert summary["uio_8"]["n_directions"] == 6
    assert summary["uio_4"]["n_directions"] == 2
    assert summary["mmp_8"]["verified"] and summary["mmp_4"]["verified"]
    uio8 = summary["ratios"]["uio/8"]
    assert uio8["median"] > 2.0 and uio8["share_above_1"] > 0.9
    # Figure 6 CSV: outputs with and without fault share their order of magnitude
    data = np.genfromtxt(outdir / "fig6_outputs.csv", delimiter=",", names=True)
    ratio = data["sensor1_faulty"] / data["sensor1_fault_free"]
    assert np.all((ratio > 0.1) & (ratio < 10))


@pytest.mark.slow
def test_rig_fault_ratio_table_per_rig(outdir):
    with open(outdir / "rig_fault_ratios.csv") as fh:
        rows = list(csv.DictReader(fh))
    suites = {"paper-8sensor": 5, "paper-hidden": 5, "testrig-4sensor": 5}
    assert {r["suite"] for r in rows} == set(suites)
    for name, n in suites.items():
        assert [r["rig"] for r in rows if r["suite"] == name] == [str(i) for i in range(n)]
    assert all(float(r["ratio_min"]) <= float(r["ratio_median"]) <= float(r["ratio_max"])
               for r in rows)
    summary = json.loads((outdir / "summary.json").read_text())
    assert set(summary["rig_fault_ratio_median"]) == set(suites)
