"""Subcommands ``run``, ``leaderboard`` and ``report`` of ``rotorfdi-bench``.

::

    rotorfdi-bench run --suite quick --detectors uio,mmp,riccati,observer,signal,oracle --out runs/quick
    rotorfdi-bench run --suite paper-8sensor --detector mypkg.mod:MyDetector --workers 2
    rotorfdi-bench run --suite mixed --dask local            # dask.distributed LocalCluster
    rotorfdi-bench run --suite mixed --dask tcp://scheduler:8786
    rotorfdi-bench leaderboard runs/quick                    # markdown table
    rotorfdi-bench report runs/quick                         # PNG plots in runs/quick/report
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import time

from ..harness.executors import DEFAULT_TASK_TIMEOUT_S
from .paths import output_dir

__all__ = ["register"]


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {v}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds > 0, got {text!r}"
                                         ) from None
    if not 0 < v < float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds > 0, got {v}")
    return v


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "run", help="run detectors on a benchmark suite (resumable)",
        description="Fit each detector once on the suite's design kit, score the test "
                    "episodes in parallel and write episodes.csv and leaderboard.csv to --out. "
                    "Re-running with the same arguments resumes an interrupted run.")
    p.add_argument("--suite", required=True,
                   help="suite name (rotorfdi_bench/harness/suites/NAME.toml) or path to a suite TOML")
    p.add_argument("--detectors", default=None,
                   help="comma-separated detector names (default: the suite's list), "
                        "e.g. uio,mmp,riccati,observer,signal,oracle")
    p.add_argument("--detector", action="append", default=[], metavar="MODULE:CLASS",
                   help="additional detector by import path (repeatable); without "
                        "--detectors only these are run")
    p.add_argument("--out", default=None, type=output_dir,
                   help="run directory (default runs/<suite>); existing runs are resumed")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="worker processes (default: CPU count; 1 = in-process); with "
                        "--dask local the number of LocalCluster workers")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on dask.distributed: 'local' (LocalCluster) or a scheduler address "
                        "(needs the optional extra: pip install 'rotorfdi-bench[dask]')")
    p.add_argument("--episode-cache", default=None, metavar="DIR", type=output_dir,
                   help="cache simulated episodes here (keyed by the resolved scenario, the "
                        "package sources and the seed)")
    p.add_argument("--max-episodes", type=_positive_int, default=None, metavar="N",
                   help="only the first N test episodes (a smaller suite: its results are not "
                        "comparable with the full suite's)")
    p.add_argument("--task-timeout", type=_positive_float, default=DEFAULT_TASK_TIMEOUT_S,
                   metavar="S",
                   help="time limit of one task (a detector fit, or the scoring of a few "
                        f"episodes) in s (default {DEFAULT_TASK_TIMEOUT_S:g}); a task over it "
                        "gives error rows, retried by the next run")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_run)

    p = subparsers.add_parser("leaderboard", help="print the leaderboard of run directories",
                              description="Print leaderboard.csv of a run directory (or of "
                                          "every run below a directory) as a markdown table.")
    p.add_argument("dir", nargs="+",
                   help="run directory, leaderboard CSV, or directory of runs (several are "
                        "concatenated in the given order)")
    p.add_argument("--format", choices=("markdown", "csv"), default="markdown")
    p.add_argument("--all-columns", action="store_true", help="every column, not the summary")
    p.add_argument("--by", choices=("speed_band", "fault_type", "rig"), default=None,
                   help="print a breakdown table instead (run directory only)")
    p.add_argument("--recompute", action="store_true",
                   help="rebuild the tables from the per-episode results first "
                        "(also works on an interrupted run)")
    p.set_defaults(func=_cmd_leaderboard)

    p = subparsers.add_parser("report", help="write PNG plots of a run directory")
    p.add_argument("dir", help="run directory")
    p.add_argument("--out", default=None, type=output_dir,
                   help="output directory (default DIR/report)")
    p.set_defaults(func=_cmd_report)


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM ends a run like Ctrl-C: workers stopped, finished results kept, exit 130."""
    def on_term(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    try:
        previous = signal.signal(signal.SIGTERM, on_term)
    except ValueError:  # not the main thread: leave the default
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _cmd_run(args) -> int:
    from ..harness.leaderboard import to_markdown
    from ..harness.runner import parse_detector_list, run_suite
    from ..harness.suites import load_suite

    suite = load_suite(args.suite)
    if args.max_episodes is not None and args.max_episodes < suite.n_test_episodes:
        import dataclasses

        suite = dataclasses.replace(suite, n_test_episodes=args.max_episodes)
    specs = parse_detector_list(args.detectors, args.detector, suite)
    out = args.out or os.path.join("runs", suite.name)
    t0 = time.perf_counter()
    try:
        with _sigterm_as_interrupt():
            res = run_suite(suite, specs, out, workers=args.workers, dask=args.dask,
                            progress=not args.no_progress, episode_cache=args.episode_cache,
                            log=lambda msg: print(msg, file=sys.stderr, flush=True),
                            task_timeout_s=args.task_timeout)
    except KeyboardInterrupt:
        print(f"\ninterrupted: completed episodes are kept in {out}; run the same command "
              "again to resume", file=sys.stderr)
        return 130
    wall = time.perf_counter() - t0
    sys.stdout.write(to_markdown(res.leaderboard))
    print(f"\nsuite {suite.name} v{suite.version}: {len(specs)} detector(s), "
          f"{suite.n_test_episodes} test episodes, {res.n_computed} computed, "
          f"{res.n_reused} reused, wall time {wall:.1f} s; results in {out}", file=sys.stderr)
    n_err = int(res.leaderboard["n_errors"].sum()) if len(res.leaderboard) else 0
    if n_err:
        print(f"warning: {n_err} error row(s); see the 'error' column of {out}/episodes.csv",
              file=sys.stderr)
    failed = res.leaderboard.loc[res.leaderboard["n_episodes"] == 0, "detector"].tolist()
    if failed:
        print(f"error: no episode scored for {', '.join(map(str, failed))}", file=sys.stderr)
        return 1
    return 0


def _cmd_leaderboard(args) -> int:
    from pathlib import Path

    import pandas as pd

    from ..harness.leaderboard import MARKDOWN_COLUMNS, read_leaderboard, to_markdown, write_outputs
    from ..harness.rundir import RunDir

    dirs = [Path(d) for d in args.dir]
    if args.recompute:
        for d in dirs:
            if not (d / "run.json").is_file():
                raise ValueError(f"--recompute needs run directories (with run.json): {d}")
            with RunDir(d).lock("leaderboard --recompute"):
                write_outputs(d)
    if args.by:
        frames = []
        for d in dirs:
            f = d / f"leaderboard_by_{args.by}.csv"
            if not f.is_file():
                raise ValueError(f"{f} not found (is {d} a finished run directory?)")
            frames.append(pd.read_csv(f))
        df = pd.concat(frames, ignore_index=True)
        cols = None if args.all_columns else [
            "suite", "detector", args.by, "n_episodes", "n_faulty", "detection_rate",
            "false_alarm_rate", "delay_median_s", "auc"] + (["threshold"] if args.by == "rig"
                                                            else [])
    else:
        df = pd.concat([read_leaderboard(d) for d in dirs], ignore_index=True)
        cols = None if args.all_columns else list(MARKDOWN_COLUMNS)
    if args.format == "csv":
        sys.stdout.write(df.to_csv(index=False, columns=[c for c in (cols or df.columns)
                                                         if c in df.columns]))
    else:
        sys.stdout.write(to_markdown(df, cols))
    return 0


def _cmd_report(args) -> int:
    from ..harness.report import make_report

    for p in make_report(args.dir, args.out):
        print(p)
    return 0
