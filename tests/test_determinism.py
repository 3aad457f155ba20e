"""Same leaderboard on every executor and BLAS thread count (issue 8, section 1).

The real CLI (``python -m rotorfdi_bench.cli run --suite quick --detectors <all built-in>``)
runs in subprocesses once per executor: ``--workers 1`` (the reference, BLAS threads at
their default), ``--workers 2`` with ``OPENBLAS_NUM_THREADS=1`` and ``--dask local``; the
``leaderboard.csv`` files must be identical in every non-timing column (values compared
exactly, as written to the CSV). The BLAS thread count is varied in the process-pool run
(whose parent and workers all inherit it) rather than in a fourth run of the serial
executor: every executor run is compared with the reference, so a leaderboard that
depended on the executor or on the thread count would differ there.

Speed: the runs share an episode cache and the MMP design cache (both keyed by the
exact inputs, so a run whose inputs differed in one bit would simulate / solve again
and still be compared), so only the first run pays for simulation and for the two rigs'
MMP designs; the design cache is the session's shared one (conftest.py). The fit cache
is off (``--no-fit-cache``): it would hand the later runs the first run's fitted
detectors (its key holds no executor or thread count: fits run on one BLAS thread by
design), and the fits are part of what must not depend on the executor. These designs
are not the one tests/test_detector_contract.py fits in process on the same rig-0 kit:
the runner fits with one BLAS thread, and the last bits of the nominal model, and so
the design's cache key, depend on the BLAS thread count it was built with (measured:
keys 7f889bb9... with 1 thread, 5550011... with 2). Fitting and scoring of every detector
is repeated by every run.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pandas as pd
import pytest
from optional_extras import importorskip_extra

from rotorfdi_bench.detectors.registry import BUILTIN_DETECTORS
from rotorfdi_bench.harness.leaderboard import TIMING_COLUMNS

#: (label, extra CLI arguments, environment changes; None = remove the variable)
RUNS = (
    ("workers1", ["--workers", "1"], {"OPENBLAS_NUM_THREADS": None}),
    ("workers2_openblas1", ["--workers", "2"], {"OPENBLAS_NUM_THREADS": "1"}),
    ("dask_local", ["--dask", "local", "--workers", "2"], {"OPENBLAS_NUM_THREADS": None}),
)


def _run_cli(out, extra, env_changes, caches, design_cache_root):
    env = dict(os.environ)
    for key in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.pop(key, None)  # only OPENBLAS_NUM_THREADS is varied, the rest default
    for key, value in env_changes.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    env["ROTORFDI_BENCH_CACHE"] = str(design_cache_root)
    env["XDG_CACHE_HOME"] = str(caches / "xdg")
    cmd = [
        sys.executable, "-m", "rotorfdi_bench.cli", "run", "--suite", "quick",
        "--detectors", ",".join(sorted(BUILTIN_DETECTORS)), "--out", str(out),
        "--episode-cache", str(caches / "episodes"), "--no-progress", "--no-fit-cache",
        *extra,
    ]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=1500, env=env)


@pytest.mark.slow
def test_quick_leaderboard_identical_across_executors_and_blas_threads(tmp_path,
                                                                      design_cache_root):
    importorskip_extra("dask.distributed", "dask")
    caches = tmp_path / "caches"
    boards = {}
    for label, extra, env_changes in RUNS:
        out = tmp_path / label
        r = _run_cli(out, extra, env_changes, caches, design_cache_root)
        assert r.returncode == 0, f"{label}: {r.stderr[-3000:]}"
        assert "fitting" in r.stderr and "from the fit cache" not in r.stderr, label
        board = pd.read_csv(out / "leaderboard.csv", dtype=str, keep_default_na=False)
        boards[label] = board.drop(columns=[c for c in TIMING_COLUMNS if c in board.columns])
    reference = boards["workers1"]
    assert sorted(reference["detector"]) == sorted(BUILTIN_DETECTORS)
    assert (reference["n_episodes"].astype(int) > 0).all()
    if "error" in reference.columns:
        assert (reference["error"] == "").all(), reference["error"].tolist()
    for label, board in boards.items():
        assert list(board.columns) == list(reference.columns), label
        # exact comparison of the CSV text of every non-timing cell
        rows, cols = board.ne(reference).to_numpy().nonzero()
        cells = [
            f"{board['detector'].iloc[i]}.{board.columns[j]}: "
            f"{reference.iat[i, j]} != {board.iat[i, j]}"
            for i, j in zip(rows, cols, strict=True)
        ]
        assert not cells, f"{label} differs from workers1: {cells}"
