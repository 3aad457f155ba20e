"""Plots: units on every axis, legends beside the curves, zero values visible, rad/s axes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_runner import _run

from rotorfdi_bench.harness import report
from rotorfdi_bench.harness.rundir import load_manifest
from rotorfdi_bench.harness.suites import Suite


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("plots") / "run"
    _run(out, workers=1)
    return out


def _texts(ax) -> list[str]:
    return [t.get_text() for t in ax.texts]


def test_speed_band_plot_labels_zero_and_missing_rates(run_dir, monkeypatch):
    manifest = load_manifest(run_dir)
    suite = Suite.from_dict(manifest["suite_data"])
    dets = report._by_detector(run_dir, manifest)
    keys = list(dets)
    rates = {keys[0]: [("0-50 Hz", 0.0), ("50-100 Hz", math.nan)],
             keys[1]: [("0-50 Hz", 0.5), ("50-100 Hz", 0.25)]}

    def fake_breakdown(rows, bands, **kw):
        key = next(k for k, (_, r) in dets.items() if r is rows)
        return [{"speed_band": b, "detection_rate": v} for b, v in rates[key]]

    monkeypatch.setattr(report, "breakdown_by_speed_band", fake_breakdown)
    fig = report._speed_band_figure(dets, suite, "t")
    ax = fig.axes[0]
    labels = _texts(ax)
    assert sorted(labels) == sorted(["0", "n/a", "0.50", "0.25"])  # one label per bar
    # the zero bar also has a mark on the axis in its detector's colour
    marks = [ln for ln in ax.lines if ln.get_marker() == "_"]
    assert len(marks) == 1 and list(marks[0].get_ydata()) == [0.0]
    assert ax.get_legend() is not None  # outside the axes, not over the bars
    box = ax.get_legend().get_bbox_to_anchor().transformed(ax.transAxes.inverted())
    assert box.x0 >= 1.0 - 1e-9


def test_example_residuals_axes_have_units_and_legends_beside_the_curves(run_dir):
    manifest = load_manifest(run_dir)
    suite = Suite.from_dict(manifest["suite_data"])
    dets = report._by_detector(run_dir, manifest)
    fig = report._examples_figure(run_dir, dets, suite, "t")
    data_axes = [a for a in fig.axes if a.axison]
    legend_axes = [a for a in fig.axes if not a.axison]
    assert len(data_axes) == 2 * len(dets)
    assert all(a.get_legend() is None for a in data_axes)  # no legend over a curve
    labels = [t.get_text() for a in legend_axes if a.get_legend()
              for t in a.get_legend().get_texts()]
    assert "threshold" in labels
    for a in data_axes:
        assert "[" in a.get_ylabel()  # a unit (dimensionless: [1])
    assert "time [s]" in data_axes[-1].get_xlabel()


def test_residuals_scaled_by_their_healthy_rms():
    t = np.linspace(0, 1, 1001)
    resid = np.column_stack([2.0 * np.sin(40 * np.pi * t), 1e-6 * np.cos(40 * np.pi * t)])
    resid[t >= 0.5] *= 5  # the fault
    resid[t < 0.1] = 100.0  # warm-up transient, not part of the healthy level
    scaled = report._healthy_rms_scaled(t, resid, 0.5, 0.1)
    healthy = (t >= 0.1) & (t < 0.5)
    assert np.sqrt(np.mean(scaled[healthy] ** 2, axis=0)) == pytest.approx([1.0, 1.0])
    assert np.sqrt(np.mean(scaled[t >= 0.5] ** 2, axis=0)) == pytest.approx([5.0, 5.0],
                                                                              rel=1e-2)


def test_campbell_has_rad_per_s_axes():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from rotorfdi_bench.physics.campbell import campbell_diagram, plot_campbell
    from rotorfdi_bench.physics.rig import NOMINAL_MODAL_DOF, paper_rig
    from rotorfdi_bench.physics.statespace import modal_state_space

    model = modal_state_space(paper_rig(4), NOMINAL_MODAL_DOF)
    diagram = campbell_diagram(model, np.linspace(0.0, 600.0, 31), n_branches=4)
    fig = Figure()
    FigureCanvasAgg(fig)
    ax = plot_campbell(diagram, ax=fig.add_subplot(), critical_speeds_hz=[47.0])
    fig.canvas.draw()
    secondary = ax.child_axes
    assert len(secondary) == 2
    top = next(a for a in secondary if "Omega" in a.get_xlabel())
    right = next(a for a in secondary if a.get_ylabel())
    assert "rad/s" in top.get_xlabel() and "rad/s" in right.get_ylabel()
    # the rad/s axis is 2 pi times the Hz axis
    assert top.get_xlim()[1] == pytest.approx(2 * np.pi * ax.get_xlim()[1])
    assert right.get_ylim()[1] == pytest.approx(2 * np.pi * ax.get_ylim()[1])
    assert any("295 rad/s" in t for t in _texts(ax))
