"""``rotorfdi-bench report``: PNG plots of a run directory."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imread
from test_runner import _run

from rotorfdi_bench.cli.main import main
from rotorfdi_bench.harness.report import REPORT_FILES, make_report


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("rep") / "run"
    _run(out, workers=1)
    return out


def test_report_writes_all_pngs(run_dir):
    paths = make_report(run_dir)
    assert [p.name for p in paths] == list(REPORT_FILES)
    for p in paths:
        img = imread(p)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
        assert np.std(img[..., :3]) > 0.01  # something was drawn


def test_report_command(run_dir, tmp_path, capsys):
    assert main(["report", str(run_dir), "--out", str(tmp_path / "plots")]) == 0
    printed = capsys.readouterr().out.split()
    assert sorted(printed) == sorted(str(tmp_path / "plots" / f) for f in REPORT_FILES)


def test_report_of_non_run_dir_fails_cleanly(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "not a run directory" in capsys.readouterr().err
