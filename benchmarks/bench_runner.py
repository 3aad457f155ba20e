"""Throughput of the benchmark harness: episodes/s and samples/s per detector.

Measured in one run on the same episodes of a suite:

* ``simulation``: ``make_episodes`` (batched) of the test episodes, after an untimed
  batch of as many other episodes (seeds after the suite's test seeds) that warms the
  per-scenario caches and the process heap to the batch's size, as in a runner worker
  after its first batch; ``samples_per_s`` (time samples per second of wall time; target
  5 M, issue 14) and ``samples_per_s_cpu`` (per second of process CPU time, what a quiet
  machine would show);
* per detector: ``fit(kit)`` wall time, then ``score(recording)`` over the episodes
  (one process), as episodes/s and samples/s;
* ``io``: writing every episode once (``Recording.save_npz``, what the episode cache
  does) and reading it back (``load_npz``), plus one JSON result file per episode and
  detector;
* ``pipeline``: these stages in one process, one after the other, as the runner does
  them: ``episodes_per_s`` = episodes / (simulation + design + scoring + io wall time)
  and ``wall_time_share`` of each stage (shares sum to 1);
* optionally (``--runner``) the whole :func:`rotorfdi_bench.harness.runner.run_suite` with
  1 and with ``--workers`` processes (designs included), and the speed-up ratio;
* optionally (``--full-run``) ``run_suite`` of the *whole* suite (every test episode, not
  ``--episodes``) with ``--workers`` processes, three times in fresh run directories:
  ``first`` warms the design caches (``$ROTORFDI_BENCH_CACHE``: the MMP designs and the
  fit cache of fitted detectors, ``harness/fit_cache.py``), ``warm`` is the issue-14
  figure "with a warm design cache" (target 20 s for ``paper-8sensor`` on 2 cores;
  every fit loaded from the fit cache), ``warm_refit`` the same with
  ``fit_cache=False`` (every detector fitted again, the MMP designs from their
  cache); wall time and CPU time of this process and its workers (``os.times``), the
  main process's phases (``RunResult.phase_times_s``: setup, fits, scoring, tables;
  wall and main-process CPU) and the 1-minute load average before each run.

Episodes and design kits use the fast perturbation truth model of the varied rig
(``fast_truth=True``), as the runner does
(:class:`~rotorfdi_bench.harness.episode_cache.ScenarioSource`).

BLAS runs single-threaded (set before numpy is imported), as in the runner's fit and
scoring tasks (``harness/executors.py``) and episode generation; unpinned, the small
matrix products of the lifted recursions ran 10x slower on the shared 2-core machine.

Usage::

    python benchmarks/bench_runner.py --suite quick --detectors uio,observer,signal --json
    python benchmarks/bench_runner.py --suite paper-8sensor --episodes 32 --runner --workers 2
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import _timing  # noqa: F401  (pins BLAS to one thread before numpy loads)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="quick")
    ap.add_argument("--detectors", default=None, help="comma-separated (default: the suite's)")
    ap.add_argument("--episodes", type=int, default=16, help="test episodes to time")
    ap.add_argument("--runner", action="store_true", help="also time run_suite end to end")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--full-run", action="store_true",
                    help="also time run_suite of the whole suite, cold and warm design cache")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)

    import dataclasses

    from rotorfdi_bench.episodes.assembly import make_episodes
    from rotorfdi_bench.episodes.designkit import DesignKit
    from rotorfdi_bench.harness.runner import (
        default_detector_factory,
        parse_detector_list,
        run_suite,
    )
    from rotorfdi_bench.harness.specs import with_suite_calibration
    from rotorfdi_bench.harness.suites import load_suite
    from rotorfdi_bench.utils.memory import retain_freed_memory

    keep_memory = retain_freed_memory()  # as run_suite and its workers do (utils/memory.py)
    suite = load_suite(args.suite)
    n = min(args.episodes, suite.n_test_episodes)
    suite = dataclasses.replace(suite, n_test_episodes=n)
    specs = parse_detector_list(args.detectors, (), suite)
    scenario = suite.build_scenario()
    seeds = suite.test_seeds()

    # warm the per-scenario caches (imports, nominal rig, sample-rate check) and the heap
    # (utils/memory.py: freed blocks are reused, no first-touch page faults) with a batch
    # of the same size that is not timed: the timed one then costs what every further
    # batch costs
    make_episodes(scenario, [int(max(seeds)) + 1 + i for i in range(len(seeds))],
                  fast_truth=True)
    t0, c0 = time.perf_counter(), time.process_time()
    recs = make_episodes(scenario, seeds, fast_truth=True)
    t_sim, c_sim = time.perf_counter() - t0, time.process_time() - c0
    n_samples = sum(r.n_samples for r in recs)
    result = {
        "suite": suite.name,
        "suite_version": suite.version,
        "n_episodes": n,
        "samples_per_episode": recs[0].n_samples,
        "retain_freed_memory": keep_memory,
        "simulation": {
            "episodes_per_s": n / t_sim,
            "samples_per_s": n_samples / t_sim,
            "samples_per_s_cpu": n_samples / c_sim,
            "wall_time_s": t_sim,
            "cpu_time_s": c_sim,
        },
        "detectors": {},
    }
    kit = DesignKit(scenario, fast_truth=True)
    for spec in specs:
        entry = {}
        try:
            det = default_detector_factory(spec)
            spec, det = with_suite_calibration(spec, det, suite, default_detector_factory)
            t0 = time.perf_counter()
            det.fit(kit)
            entry["design_time_s"] = time.perf_counter() - t0
            inputs = [r.without_truth() for r in recs]
            t0 = time.perf_counter()
            for r in inputs:
                det.score(r)
            dt = time.perf_counter() - t0
            entry.update(
                episodes_per_s=n / dt,
                samples_per_s=n_samples / dt,
                score_time_s=dt,
                score_time_per_sample_s=dt / n_samples,
            )
        except Exception as exc:  # report and go on: a benchmark of the others is still useful
            entry["error"] = f"{type(exc).__name__}: {exc}"
        result["detectors"][spec.label] = entry

    t_io = _io_time(recs, result["detectors"])
    t_design = sum(e.get("design_time_s", 0.0) for e in result["detectors"].values())
    t_score = sum(e.get("score_time_s", 0.0) for e in result["detectors"].values())
    stages = {"simulation": t_sim, "design": t_design, "scoring": t_score, "io": t_io}
    total = sum(stages.values())
    result["load_average_1min"] = os.getloadavg()[0]
    result["pipeline"] = {
        "episodes_per_s": n / total,
        "wall_time_s": stages,
        "wall_time_share": {k: v / total for k, v in stages.items()},
    }

    if args.runner:
        times = {}
        for w in sorted({1, args.workers}):
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                run_suite(suite, specs, d, workers=w, progress=False)
                times[w] = time.perf_counter() - t0
        result["runner"] = {f"workers_{w}_s": t for w, t in times.items()}
        if args.workers != 1:
            result["runner"]["speedup"] = times[1] / times[args.workers]

    if args.full_run:
        result["full_run"] = _full_runs(args.suite, specs, args.workers, run_suite, load_suite)

    if args.json:
        print(json.dumps(result, indent=1))
    else:
        sim = result["simulation"]
        print(
            f"{suite.name}: {n} episodes x {result['samples_per_episode']} samples; "
            f"simulation {sim['episodes_per_s']:.1f} episodes/s, "
            f"{sim['samples_per_s']:.3g} samples/s"
        )
        for name, e in result["detectors"].items():
            if "error" in e:
                print(f"  {name:10s} ERROR {e['error']}")
            else:
                print(
                    f"  {name:10s} design {e['design_time_s']:7.2f} s   "
                    f"{e['episodes_per_s']:8.1f} episodes/s   {e['samples_per_s']:.3g} samples/s"
                )
        pipe = result["pipeline"]
        print(
            f"  pipeline {pipe['episodes_per_s']:.2f} episodes/s, shares "
            + ", ".join(f"{k} {v:.0%}" for k, v in pipe["wall_time_share"].items())
        )
        if "runner" in result:
            print("  runner:", json.dumps(result["runner"]))
        if "full_run" in result:
            print("  full run:", json.dumps(result["full_run"]))
    return 0


def _full_runs(suite_name: str, specs, workers: int, run_suite, load_suite) -> dict:
    """``run_suite`` of the whole suite three times (see the module docstring): wall and
    CPU time (s) of each, CPU of this process plus its finished workers."""
    out = {"workers": workers}
    for name, fit_cache in (("first", True), ("warm", True), ("warm_refit", False)):
        load = os.getloadavg()[0]
        with tempfile.TemporaryDirectory() as d:
            t0, c0 = time.perf_counter(), os.times()
            res = run_suite(load_suite(suite_name), specs, d, workers=workers, progress=False,
                            fit_cache=fit_cache)
            wall, c1 = time.perf_counter() - t0, os.times()
        main_cpu = c1.user + c1.system - c0.user - c0.system
        workers_cpu = (c1.children_user + c1.children_system
                       - c0.children_user - c0.children_system)
        out[name] = {"wall_time_s": wall, "cpu_time_s": main_cpu + workers_cpu,
                     "main_cpu_time_s": main_cpu, "workers_cpu_time_s": workers_cpu,
                     "n_fits": res.n_fits, "n_fits_cached": res.n_fits_cached,
                     "n_computed": res.n_computed, "phases": res.phase_times_s,
                     "load_average_1min": load}
    return out


def _io_time(recs, detectors: dict) -> float:
    """Wall time to write and read every episode (npz) and one result JSON per episode
    and detector, in a temporary directory."""

    from rotorfdi_bench.episodes.recording import Recording

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        for i, rec in enumerate(recs):
            path = os.path.join(d, f"episode_{i}.npz")
            rec.save_npz(path)
            Recording.load_npz(path)
            for name in detectors:
                with open(os.path.join(d, f"{name}_{i}.json"), "w") as f:
                    json.dump({"episode": i, "detector": name, "scores_max": 0.0}, f)
    return time.perf_counter() - t0


if __name__ == "__main__":
    sys.exit(main())
