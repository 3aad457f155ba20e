"""PNG report of a run directory (matplotlib, Agg canvas; no display needed).

:func:`make_report` writes into ``DIR/report/`` (or another directory):

``delay_vs_false_alarm.png``
    Median detection delay of the faulty episodes against the false-alarm rate
    (fraction of episodes alarming in their healthy segment), when each detector's
    threshold is swept over its healthy-segment maxima
    (:func:`rotorfdi_bench.harness.scoring.delay_vs_fa_curve`);
    a second panel shows the detection rate; a marker shows the operating point of the
    detector's own calibrated threshold.
``roc.png``
    Episode-level ROC curves (:func:`rotorfdi_bench.harness.scoring.roc_curve`) with AUC.
``detection_rate_by_speed_band.png``
    Detection rate (bars) per speed band and detector; every bar is labelled with its
    value (a zero rate is a labelled bar with a mark on the axis, ``n/a`` a band without
    faulty episodes).
``example_residuals.png``
    Residual channels (left, each divided by its RMS before the onset: dimensionless,
    whatever the detector's residual unit) and score traces (right, with the threshold
    and the fault onset) of stored example episodes; legends beside the axes.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from .report_isolation import confusion_figure_file
from .rundir import RunDir, load_manifest, load_results
from .scoring import breakdown_by_speed_band, delay_vs_fa_curve, roc_auc, roc_curve
from .suites import Suite
from .tables import as_float

__all__ = ["make_report", "REPORT_FILES"]

#: Files written by :func:`make_report`.
REPORT_FILES = ("delay_vs_false_alarm.png", "roc.png", "detection_rate_by_speed_band.png",
                "example_residuals.png")


def _figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    import io

    from ..utils.jsonio import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())
    return path


def _by_detector(run_dir: Path, manifest: dict):
    rows = load_results(run_dir, [d["key"] for d in manifest["detectors"]])
    out = {}
    for d in manifest["detectors"]:
        ok = [r for r in rows if r["detector_key"] == d["key"] and r.get("status") == "ok"]
        if ok:
            out[d["key"]] = (d["label"], ok)
    return out


def _threshold(run_dir: Path, key: str, rig):
    """Calibrated threshold of ``key`` on ``rig`` (the ``rig`` of a result row)."""
    thr = RunDir(run_dir).design_meta(key, rig).get("threshold")
    return float(thr) if isinstance(thr, (int, float)) else None


def make_report(run_dir, out_dir=None) -> list[Path]:
    """Write the report PNGs (see module docstring); returns their paths."""
    run_dir = Path(run_dir)
    manifest = load_manifest(run_dir)
    suite = Suite.from_dict(manifest["suite_data"])
    out = Path(out_dir) if out_dir is not None else RunDir(run_dir).report_dir
    dets = _by_detector(run_dir, manifest)
    if not dets:
        raise ValueError(f"{run_dir}: no scored episodes to report on")
    title = f"suite {suite.name} v{suite.version}"
    return [  # one figure at a time: each is saved before the next is drawn
        _save(_delay_vs_fa_figure(dets, title), out / "delay_vs_false_alarm.png"),
        _save(_roc_figure(dets, title), out / "roc.png"),
        _save(_speed_band_figure(dets, suite, title), out / "detection_rate_by_speed_band.png"),
        _save(_examples_figure(run_dir, dets, suite, title), out / "example_residuals.png"),
        # isolating detectors only: confusion_matrices.png (harness/report_isolation.py)
        *confusion_figure_file(run_dir, out, _figure, _save),
    ]


def _delay_vs_fa_figure(dets: dict, title: str):
    """Median delay and detection rate over the false-alarm rate of a threshold sweep."""
    fig = _figure(7, 7)
    ax, ax_rate = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    for label, rows in dets.values():
        # the false_alarm_rate population: every episode with a healthy segment
        neg = [r["max_score_healthy"] for r in rows if r["healthy_duration_s"] > 0]
        recs = [r.get("score_records") or [] for r in rows if r["is_faulty"]]
        alphas, med, rate = delay_vs_fa_curve(neg, recs)
        line, = ax.step(alphas, med, where="post", label=label)
        ax_rate.step(alphas, rate, where="post", color=line.get_color(), label=label)
        fa = np.mean([r["false_alarm"] for r in rows if r["healthy_duration_s"] > 0] or [np.nan])
        d = [r["detection_delay_s"] for r in rows if r["is_faulty"] and r["detected"]]
        faulty = [r for r in rows if r["is_faulty"]]
        if d:
            ax.plot([fa], [np.median(d)], "o", color=line.get_color(), mfc="none", ms=8)
        if faulty:
            ax_rate.plot([fa], [len(d) / len(faulty)], "o", color=line.get_color(), mfc="none",
                         ms=8)
    ax.set_ylabel("median detection delay (s)\n(detected episodes)")
    ax.set_title(f"{title}: threshold sweep (o: calibrated threshold)")
    ax_rate.set_ylabel("detection rate")
    ax_rate.set_ylim(-0.02, 1.02)
    ax_rate.set_xlabel("false-alarm rate (fraction of episodes alarming before any fault)")
    for a in (ax, ax_rate):
        a.set_xlim(-0.02, 1.02)
        a.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig



def _roc_figure(dets: dict, title: str):
    """Episode ROC (maximum healthy score of fault-free vs maximum fault score of faulty)."""
    fig = _figure(5.5, 5)
    ax = fig.add_subplot()
    for label, rows in dets.values():
        neg = [r["max_score_healthy"] for r in rows if not r["is_faulty"]]
        pos = [r["max_score_fault"] for r in rows if r["is_faulty"]]
        fpr, tpr, _ = roc_curve(neg, pos)
        if fpr.size:
            ax.plot(fpr, tpr, label=f"{label} (AUC {roc_auc(neg, pos):.3f})")
    ax.plot([0, 1], [0, 1], "k:", lw=0.8)
    ax.set_xlabel("false-positive rate (fault-free episodes)")
    ax.set_ylabel("true-positive rate (faulty episodes)")
    ax.set_title(f"{title}: episode ROC")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return fig



def _speed_band_figure(dets: dict, suite: Suite, title: str):
    """Detection rate per speed band (speed at the onset), one bar per detector."""
    tables = {key: breakdown_by_speed_band(rows, suite.speed_bands_hz,
                                           fa_rate_target=suite.fa_rate_target)
              for key, (_, rows) in dets.items()}
    bands = []
    for t in tables.values():
        for r in t:
            if r["speed_band"] not in bands:
                bands.append(r["speed_band"])
    order = {b: i for i, b in enumerate(bands)}
    fig = _figure(max(6, 1.1 * len(bands) + 2), 4.2)
    ax = fig.add_subplot()
    width = 0.8 / max(len(tables), 1)
    for j, (key, t) in enumerate(tables.items()):
        offset = (j - (len(tables) - 1) / 2) * width
        x = np.array([order[r["speed_band"]] for r in t], dtype=float) + offset
        y = np.array([r["detection_rate"] for r in t], dtype=float)
        bars = ax.bar(x, np.nan_to_num(y, nan=0.0), width=width, label=dets[key][0])
        # every bar carries its value, so a zero rate is visible (not a missing bar);
        # "n/a": no faulty episode in that band
        ax.bar_label(bars, labels=["n/a" if np.isnan(v) else "0" if v == 0 else f"{v:.2f}"
                                   for v in y], fontsize=6, padding=1,
                     rotation=90 if len(tables) > 3 else 0)
        if np.any(y == 0):
            ax.plot(x[y == 0], np.zeros(int(np.sum(y == 0))), "_", ms=12, mew=3,
                    color=bars.patches[0].get_facecolor())
    ax.set_xticks(range(len(bands)))
    ax.set_xticklabels(bands, rotation=30, ha="right", fontsize=8)
    ax.set_ylim(0, 1.15)
    ax.set_ylabel("detection rate")
    ax.set_title(f"{title}: detection rate per speed band (speed at onset)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    return fig



def _draw_examples(ex_dir: Path, rows: list, ax, ax_r, warmup_s: float = 0.0
                   ) -> tuple[list, bool]:
    """Scores of the chosen example episodes on ``ax``, residuals of the first on ``ax_r``."""
    files = sorted(ex_dir.glob("*.npz")) if ex_dir.is_dir() else []
    by_ep = {r["episode"]: r for r in rows}
    chosen = _pick_examples(files, by_ep)
    drew_resid = False
    for f in chosen:
        ep = int(f.stem)
        try:  # data only (no pickles); a damaged trace is named and left out of the plot
            with np.load(f, allow_pickle=False) as z:
                t, s = z["t_s"], z["scores"]
                resid = z["residuals"] if "residuals" in z.files else None
        except Exception as exc:
            print(f"warning: {f}: unreadable example trace ({type(exc).__name__}: {exc}); "
                  "left out of the plot", file=sys.stderr)
            continue
        r = by_ep.get(ep, {})
        ft = r.get("fault_type", "?")
        line, = ax.plot(t, s, lw=0.8, label=f"episode {ep} ({ft})")
        onset = as_float(r.get("onset_s"))  # missing or not a number: no onset line
        has_onset = not math.isnan(onset)
        if has_onset:
            ax.axvline(onset, color=line.get_color(), ls="--", lw=0.8)
        # residual channels of the first (preferably faulty) example
        if resid is not None and not drew_resid:
            scaled = _healthy_rms_scaled(t, resid if resid.ndim == 2 else resid[:, None],
                                         onset if has_onset else None, warmup_s)
            for c in range(scaled.shape[1]):
                ax_r.plot(t, scaled[:, c], lw=0.6, label=f"channel {c + 1}")
            if has_onset:
                ax_r.axvline(onset, color="k", ls="--", lw=0.8)
            ax_r.set_title(f"residual channels, episode {ep} ({ft})", fontsize=8)
            drew_resid = True
    return chosen, drew_resid


def _healthy_rms_scaled(t: np.ndarray, resid: np.ndarray, onset: float | None,
                        warmup_s: float = 0.0) -> np.ndarray:
    """Each residual channel divided by its RMS over the scored healthy part (after the
    warm-up, before the onset; the whole trace if that is empty): a dimensionless axis
    common to every detector, whatever unit its residuals have; 1 = the healthy level."""
    end = onset if onset is not None else np.inf
    sel = (t >= warmup_s) & (t < end)
    healthy = resid[sel] if np.any(sel) else resid
    rms = np.sqrt(np.nanmean(healthy ** 2, axis=0)) if len(healthy) else np.ones(resid.shape[1])
    rms = np.where(np.isfinite(rms) & (rms > 0), rms, 1.0)
    return resid / rms


def _examples_figure(run_dir: Path, dets: dict, suite: Suite, title: str):
    """Example residuals (left) and scores with threshold (right) for every detector;
    the legends sit in their own columns, beside the curves."""
    keys = list(dets)
    fig = _figure(14, 2.2 * len(keys) + 0.8)
    grid = fig.add_gridspec(len(keys), 4, width_ratios=(1.0, 0.16, 1.0, 0.30))
    for i, key in enumerate(keys):
        label, rows = dets[key]
        ax_r = fig.add_subplot(grid[i, 0])
        ax = fig.add_subplot(grid[i, 2])
        chosen, drew_resid = _draw_examples(RunDir(run_dir).examples_dir(key), rows, ax, ax_r,
                                            suite.warmup_s)
        by_ep = {r["episode"]: r for r in rows}
        # one line per rig threshold of the examples shown (each rig has its own design)
        thresholds = {_threshold(run_dir, key, by_ep.get(int(f.stem), {}).get("rig"))
                      for f in chosen}
        for j, thr in enumerate(sorted(t for t in thresholds if t is not None)):
            ax.axhline(thr, color="k", ls=":", lw=0.8, label="threshold" if j == 0 else None)
        ax.set_ylabel("score [1]")
        ax_r.set_ylabel(f"{label}\nresidual / healthy RMS [1]", fontsize=8)
        for a in (ax, ax_r):
            a.grid(alpha=0.3)
            if suite.warmup_s > 0:  # not scored
                a.axvspan(0.0, suite.warmup_s, color="0.85", alpha=0.5, lw=0)
        for a, col, size in ((ax_r, 1, 6), (ax, 3, 7)):  # legends in their own columns
            leg = fig.add_subplot(grid[i, col])
            leg.axis("off")
            handles, labels = a.get_legend_handles_labels()
            if handles:
                leg.legend(handles, labels, fontsize=size, loc="upper left", borderaxespad=0)
        if not chosen:
            ax.text(0.5, 0.5, "no stored example", transform=ax.transAxes, ha="center")
        if not drew_resid:
            ax_r.text(0.5, 0.5, "no residuals reported", transform=ax_r.transAxes,
                      ha="center")
    for a in (ax_r, ax):  # the bottom row
        a.set_xlabel("time [s]; dashed: fault onset; grey: warm-up (not scored)")
    fig.suptitle(f"{title}: example residuals (left) and detector scores (right)")
    fig.tight_layout()
    return fig


def _pick_examples(files, by_ep, n: int = 2):
    """One faulty and one fault-free example if available, else the first ones."""
    faulty = [f for f in files if by_ep.get(int(f.stem), {}).get("is_faulty")]
    healthy = [f for f in files if by_ep.get(int(f.stem), {}).get("is_faulty") is False]
    chosen = faulty[:1] + healthy[:1]
    for f in files:
        if len(chosen) >= n:
            break
        if f not in chosen:
            chosen.append(f)
    return chosen[:n]
