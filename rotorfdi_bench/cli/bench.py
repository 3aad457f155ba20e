"""Subcommands ``run``, ``leaderboard`` and ``report`` of ``rotorfdi-bench``.

::

    rotorfdi-bench run --suite quick --out runs/quick      # the suite's detectors
    rotorfdi-bench run --suite paper-8sensor --detector mypkg.mod:MyDetector --workers 2
    rotorfdi-bench run --suite mixed --dask local            # dask.distributed LocalCluster
    rotorfdi-bench run --suite mixed --dask tcp://scheduler:8786
    rotorfdi-bench leaderboard runs/quick                    # readable table (--format ...)
    rotorfdi-bench report runs/quick --html       # PNGs + index.html in runs/quick/report
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import time

from ..harness.executors import DEFAULT_TASK_TIMEOUT_S
from ..harness.tables import BREAKDOWNS
from .options import add_command, add_format_option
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
    p = add_command(
        subparsers, "run", "run detectors on a benchmark suite (resumable)",
        "Fit each detector once per rig on the suite's design kit, score the test "
        "episodes in parallel, write episodes.csv and leaderboard.csv (and the breakdowns) "
        "to --out and print the leaderboard once. Re-running with the same arguments "
        "resumes an interrupted run.", _cmd_run)
    p.add_argument("--suite", required=True,
                   help="suite name (rotorfdi_bench/harness/suites/NAME.toml) or path to a "
                        "suite TOML")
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
    p.add_argument("--no-progress", action="store_true",
                   help="no progress display (by default: bars on a terminal, a status line "
                        "every few seconds otherwise, on stderr)")
    p.add_argument("--no-fit-cache", action="store_true",
                   help="fit every detector, neither loading nor storing fitted detectors in "
                        "the fit cache (<cache root>/fits; also ROTORFDI_BENCH_FIT_CACHE=0)")
    add_format_option(p)

    p = add_command(
        subparsers, "leaderboard", "print the leaderboard of run directories",
        "Print leaderboard.csv of a run directory (or of every run below a directory) "
        "as a table with readable headers and units (--format for markdown, CSV or JSON), "
        "or one of its breakdowns with --by.", _cmd_leaderboard)
    p.add_argument("dir", nargs="+",
                   help="run directory, leaderboard CSV, or directory of runs (several are "
                        "concatenated in the given order)")
    add_format_option(p, html=True)
    p.add_argument("--all-columns", action="store_true",
                   help="every column of the CSV, not the summary")
    p.add_argument("--by", choices=BREAKDOWNS, default=None,
                   help="print a breakdown table instead (run directory only): per speed "
                        "band, per fault type (each row with all fault-free episodes as "
                        "negatives) or per rig")
    p.add_argument("--recompute", action="store_true",
                   help="rebuild the tables from the per-episode results first "
                        "(also works on an interrupted run)")

    p = add_command(
        subparsers, "report", "write the plots (PNG) and an HTML page of a run directory",
        "Write the report PNGs of a run directory (delay vs false-alarm rate, ROC, "
        "detection rate per speed band, example residuals); with --html also one "
        "self-contained HTML page (tables and plots inline, no network needed).",
        _cmd_report)
    p.add_argument("dir", help="run directory")
    p.add_argument("--out", default=None, type=output_dir,
                   help="output directory (default DIR/report)")
    p.add_argument("--html", action="store_true",
                   help="also write OUT/index.html: sortable tables, breakdowns and the "
                        "plots in one file")


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM ends a run like Ctrl-C: workers stopped, finished results kept, exit 130.

    Also, while the run lasts, SIGUSR1 prints the stack of every thread of the main
    process to stderr (``faulthandler``, at C level: it works even when the main thread
    is blocked), so that a run that seems stuck can be looked into with ``kill -USR1``.
    """
    import faulthandler

    def on_term(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    try:
        previous = signal.signal(signal.SIGTERM, on_term)
    except ValueError:  # not the main thread: leave the default
        yield
        return
    usr1 = hasattr(signal, "SIGUSR1")
    if usr1:
        try:  # needs a real file descriptor (not so when stderr is captured in-process)
            faulthandler.register(signal.SIGUSR1, file=sys.stderr, all_threads=True)
        except (AttributeError, ValueError, OSError):  # io.UnsupportedOperation included
            usr1 = False
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
        if usr1:
            faulthandler.unregister(signal.SIGUSR1)


def _log(msg: str) -> None:
    """A status line on stderr that does not break an active progress bar."""
    from tqdm import tqdm

    tqdm.write(msg, file=sys.stderr)
    sys.stderr.flush()


def _cmd_run(args) -> int:
    from ..harness.leaderboard import read_leaderboard
    from ..harness.runner import parse_detector_list, run_suite
    from ..harness.suites import load_suite
    from ..harness.tables import leaderboard_text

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
                            log=_log, task_timeout_s=args.task_timeout,
                            fit_cache=not args.no_fit_cache)
    except KeyboardInterrupt:
        print(f"\ninterrupted: completed episodes are kept in {out}; run the same command "
              "again to resume", file=sys.stderr)
        return 130
    wall = time.perf_counter() - t0
    print(f"suite {suite.name} v{suite.version}: {len(specs)} detector(s), "
          f"{suite.n_test_episodes} test episodes on {suite.n_rigs} rig(s), "
          f"{res.n_computed} computed, {res.n_reused} reused, wall time {wall:.1f} s; "
          f"results in {out}", file=sys.stderr, flush=True)
    # printed from the written CSV, so that `run` and `leaderboard` show the same digits
    sys.stdout.write(leaderboard_text(read_leaderboard(out), args.format))
    sys.stdout.flush()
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

    from ..harness.leaderboard import read_leaderboard, write_outputs
    from ..harness.rundir import RunDir
    from ..harness.tables import leaderboard_text

    dirs = [Path(d) for d in args.dir]
    if args.format == "html" and (args.by or args.all_columns):
        raise ValueError("--format html writes the whole page (leaderboard and every "
                         "breakdown); leave out --by and --all-columns")
    if args.recompute:
        for d in dirs:
            if not (d / "run.json").is_file():
                raise ValueError(f"--recompute needs run directories (with run.json): {d}")
            with RunDir(d).lock("leaderboard --recompute"):
                write_outputs(d)
    if args.format == "html":
        from ..harness.html import leaderboard_page, read_suite_page

        sys.stdout.write(leaderboard_page([read_suite_page(d) for d in dirs]))
        return 0
    if args.by:
        frames = []
        for d in dirs:
            f = d / f"leaderboard_by_{args.by}.csv"
            if not f.is_file():
                raise ValueError(f"{f} not found (is {d} a finished run directory?)")
            frames.append(pd.read_csv(f))
        df = pd.concat(frames, ignore_index=True)
    else:
        df = pd.concat([read_leaderboard(d) for d in dirs], ignore_index=True)
    sys.stdout.write(leaderboard_text(df, args.format, args.by, args.all_columns))
    return 0


def _cmd_report(args) -> int:
    from ..harness.report import make_report

    paths = make_report(args.dir, args.out)
    if args.html:
        from ..harness.html import write_html_report

        paths.append(write_html_report(args.dir, paths[0].parent))
    for p in paths:
        print(p)
    return 0
