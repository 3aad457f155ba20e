"""Isolation figure of a run directory: one confusion matrix per isolating detector.

:func:`confusion_figure_file` reads ``confusion.csv`` (docs/SCORING.md, "Isolation") and
writes ``confusion_matrices.png``: a panel per detector, rows the true class, columns the
class reported at the first true alarm (``none``: missed), each cell the episode count
and coloured by the row's share (so rows with few episodes read alike). Nothing is
written for a run without isolating detectors.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..sim.faults import ISOLATION_CLASSES
from .rundir import RunDir

__all__ = ["CONFUSION_FIGURE", "confusion_figure_file"]

CONFUSION_FIGURE = "confusion_matrices.png"
_ORDER = (*ISOLATION_CLASSES, "none", "unknown")


def _matrix(df: pd.DataFrame) -> tuple[list[str], list[str], np.ndarray]:
    true = [c for c in _ORDER if c in set(df["true_class"])]
    pred = [c for c in _ORDER if c in set(df["predicted_class"]) | set(true)]
    M = np.zeros((len(true), len(pred)), dtype=int)
    for r in df.itertuples():
        M[true.index(r.true_class), pred.index(r.predicted_class)] += int(r.count)
    return true, pred, M


def confusion_figure_file(run_dir, out_dir, figure, save) -> list[Path]:
    """Draw the confusion matrices of ``run_dir`` into ``out_dir`` (``figure(w, h)`` and
    ``save(fig, path)`` are the report's figure helpers); the written paths."""
    path = RunDir(Path(run_dir)).table_path("confusion")
    if not path.is_file():
        return []
    df = pd.read_csv(path, keep_default_na=False)
    if df.empty:
        return []
    dets = list(dict.fromkeys(df["detector"]))
    mats = [_matrix(df[df["detector"] == d]) for d in dets]
    size = max(len(p) for _, p, _ in mats)
    fig = figure(1.5 + (0.6 * size + 0.8) * len(dets), 2.2 + 0.45 * size)
    for i, (det, (true, pred, M)) in enumerate(zip(dets, mats, strict=True)):
        ax = fig.add_subplot(1, len(dets), i + 1)
        share = M / np.maximum(M.sum(axis=1, keepdims=True), 1)
        ax.imshow(share, cmap="Blues", vmin=0.0, vmax=1.0, aspect="auto")
        for (a, b), n in np.ndenumerate(M):
            if n:
                ax.text(b, a, str(n), ha="center", va="center", fontsize=7,
                        color="white" if share[a, b] > 0.6 else "black")
        ax.set_xticks(range(len(pred)), pred, rotation=70, fontsize=6)
        ax.set_yticks(range(len(true)), true if i == 0 else [""] * len(true), fontsize=6)
        ax.set_xlabel("reported class", fontsize=7)
        acc = sum(int(M[a, pred.index(t)]) for a, t in enumerate(true))
        n_det = M.sum() - (M[:, pred.index("none")].sum() if "none" in pred else 0)
        ax.set_title(f"{det}: {acc}/{n_det} correct", fontsize=8)
    fig.suptitle("isolation: true class (rows) vs class reported at the first true alarm",
                 fontsize=9)
    fig.tight_layout()
    return [save(fig, Path(out_dir) / CONFUSION_FIGURE)]
