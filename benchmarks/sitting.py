"""One benchmark sitting: every performance benchmark in turn, and every target judged.

Runs, one after the other in fresh processes on this machine (what issue 14's "measured
in one sitting on one machine" asks for):

* ``bench_detectors.py --json``
* ``bench_simulation.py --json``
* ``bench_design.py --json``
* ``bench_env.py --json`` (its PPO part needs the optional extra ``rl``)
* ``bench_runner.py --suite paper-8sensor --full-run --json``
* with ``--tests``: the README's test command (``python -m pytest -q -n 2 --dist loadgroup
  --no-loadscope-reorder --durations=10``, with ``-p no:cacheprovider`` so that the
  design cache is as cold as in CI), its wall time and its three slowest tests.

Each benchmark's JSON goes to ``OUT/<benchmark>.json`` and its stderr to
``OUT/<benchmark>.err``; ``OUT/sitting.json`` holds the commit, the host, the start
and end times, the 1-minute load average before and after every benchmark, the
references the benchmarks measured in the same run (scipy ``dlsim`` and ``lsim``
rates: they say which class of host this was), host-speed probes at the start and the
end (``host_probes``: dgemm, memory copy, small products, a Python loop; a shared host
has slow phases that the references hardly show, so compare the probes of two sittings
before their figures) and one row per target:
``{"target", "benchmark", "key", "measured", "limit", "op", "unit", "met", "note"}``.
A target whose benchmark failed, was skipped (``--only``) or did not report the key is
``met: false`` with ``measured: null`` and a note: a sitting meets the targets only if
``all_met`` is true. Every file is written atomically; a failing benchmark is recorded
(return code, the end of its stderr) and the sitting goes on with the next one. An earlier
sitting's ``sitting.json`` and the files of the benchmarks about to run are removed first
from ``OUT``, so that none of them passes for this sitting's (an interrupted sitting
leaves no ``sitting.json``).

The limits are the issue's; the detector and environment limits are read from the
benchmark scripts themselves (``bench_detectors``, ``bench_env``), so that the scripts'
own ``meets_target`` flags and this table cannot disagree.

Usage::

    python benchmarks/sitting.py --out sitting/              # 3-4 minutes on 2 cores
    python benchmarks/sitting.py --out sitting/ --tests      # plus the test suite
    python benchmarks/sitting.py --out s/ --only bench_design,bench_env \\
        --args bench_env="--ppo-repeats 1"
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

from rotorfdi_bench.utils.jsonio import atomic_write_bytes, write_json

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

#: The benchmarks of a sitting, in order, with their default arguments.
BENCHMARKS: dict[str, list[str]] = {
    "bench_detectors": [],
    "bench_simulation": [],
    "bench_design": [],
    "bench_env": [],
    "bench_runner": ["--suite", "paper-8sensor", "--full-run"],
}
#: The README's test command (without the interpreter), for ``--tests``.
TEST_COMMAND = ["-m", "pytest", "-q", "-n", "2", "--dist", "loadgroup",
                "--no-loadscope-reorder", "--durations=10", "-p", "no:cacheprovider"]
#: Issue 14's limit for the whole test suite, s.
TESTS_LIMIT_S = 240.0
LINEAR_DETECTORS = ("uio", "observer", "mmp", "riccati", "oracle")
_DURATION = re.compile(r"^\s*([0-9.]+)s\s+(call|setup|teardown)\s+(\S+)", re.M)
_SUMMARY = re.compile(r"^=*\s*(\d+ passed.*?) in ([0-9.]+)s", re.M)


def _bench_constants() -> dict[str, float]:
    """The limits the benchmark scripts judge themselves by (one source for both)."""
    sys.path.insert(0, str(HERE))
    saved = {n: os.environ.get(n) for n in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                           "MKL_NUM_THREADS")}
    try:
        import bench_detectors
        import bench_env
    finally:
        sys.path.remove(str(HERE))
        for n, v in saved.items():  # _timing pins the threads of the process importing it
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v
    return {
        "linear_samples_per_s": bench_detectors.LINEAR_TARGET_SAMPLES_PER_S,
        "linear_speedup": bench_detectors.LINEAR_TARGET_SPEEDUP,
        "signal_samples_per_s": bench_detectors.SIGNAL_TARGET_SAMPLES_PER_S,
        "reset_ms": bench_env.RESET_TARGET_MS,
        "step_ms": bench_env.STEP_TARGET_MS,
        "ppo_steps_per_s": bench_env.PPO_TARGET_STEPS_PER_S,
    }


def target_table(limits: dict[str, float] | None = None) -> list[dict]:
    """Issue 14's targets: ``{"target", "benchmark", "key" (a path into its JSON), "op"
    (">=" or "<="), "limit", "unit"}``, plus ``"requires"`` (a key that must be true for
    the measurement to count, e.g. a verified MMP design)."""
    c = _bench_constants() if limits is None else limits
    rows = []
    for name in LINEAR_DETECTORS:
        rows.append(dict(target=f"{name} score() rate", benchmark="bench_detectors",
                         key=["detectors", name, "samples_per_s"], op=">=",
                         limit=c["linear_samples_per_s"], unit="samples/s"))
        rows.append(dict(target=f"{name} speed-up vs dlsim", benchmark="bench_detectors",
                         key=["detectors", name, "speedup_vs_dlsim"], op=">=",
                         limit=c["linear_speedup"], unit="x"))
    rows += [
        dict(target="signal score() rate", benchmark="bench_detectors",
             key=["detectors", "signal", "samples_per_s"], op=">=",
             limit=c["signal_samples_per_s"], unit="samples/s"),
        dict(target="RotorFDI-v0 reset, median", benchmark="bench_env",
             key=["single", "reset_ms"], op="<=", limit=c["reset_ms"], unit="ms"),
        dict(target="RotorFDI-v0 step, median", benchmark="bench_env",
             key=["single", "step_ms"], op="<=", limit=c["step_ms"], unit="ms"),
        dict(target="PPO training rate", benchmark="bench_env", key=["ppo_steps_per_s"],
             op=">=", limit=c["ppo_steps_per_s"], unit="steps/s"),
        dict(target="episode generation in the runner (paper-8sensor)",
             benchmark="bench_runner", key=["simulation", "samples_per_s"], op=">=",
             limit=5e6, unit="samples/s"),
        dict(target="MMP design, 8 sensors, cold", benchmark="bench_design",
             key=["mmp_design_s"], op="<=", limit=5.0, unit="s",
             requires=["mmp_verified"]),
        dict(target="batch simulation vs lsim", benchmark="bench_simulation",
             key=["batch_speedup"], op=">=", limit=100.0, unit="x"),
        dict(target="single episode simulation vs lsim", benchmark="bench_simulation",
             key=["single_speedup"], op=">=", limit=60.0, unit="x"),
        dict(target="paper-8sensor, all detectors, warm design cache, 2 workers",
             benchmark="bench_runner", key=["full_run", "warm", "wall_time_s"], op="<=",
             limit=20.0, unit="s"),
        dict(target="test suite, slow tests included", benchmark="tests",
             key=["wall_time_s"], op="<=", limit=TESTS_LIMIT_S, unit="s"),
    ]
    return rows


def _lookup(obj, key):
    for part in key:
        if not isinstance(obj, dict) or part not in obj:
            return None
        obj = obj[part]
    return obj


def evaluate_targets(results: dict[str, dict | None], rows: list[dict]) -> list[dict]:
    """Judge every target row against ``results`` (benchmark name -> its JSON object;
    None: it failed; absent: not run). A measurement that is missing or not a finite
    number is not met (``measured`` None and a ``note`` saying why)."""
    judged = []
    for row in rows:
        out = {**row, "measured": None, "met": False, "note": ""}
        data = results.get(row["benchmark"])
        value = None if data is None else _lookup(data, row["key"])
        if row["benchmark"] not in results:
            out["note"] = f"{row['benchmark']} not run in this sitting"
        elif data is None:
            out["note"] = f"{row['benchmark']} failed (its error is in sitting.json)"
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            out["note"] = f"{'.'.join(row['key'])} not reported"
        elif value != value or value in (float("inf"), float("-inf")):
            out["note"] = f"{'.'.join(row['key'])} is not finite"
        else:
            out["measured"] = float(value)
            needed = row.get("requires")
            if needed and _lookup(data, needed) is not True:
                out["note"] = f"{'.'.join(needed)} is not true"
            else:
                out["met"] = value >= row["limit"] if row["op"] == ">=" else value <= row["limit"]
        judged.append(out)
    return judged


def _load() -> float | None:
    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):
        return None


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _run(command: list[str], err_path: Path, timeout_s: float) -> tuple[dict, bytes, str]:
    """Run ``command`` in the repository, its stderr to ``err_path`` (atomically):
    ``(record, stdout, the end of stderr)``."""
    entry = {"command": command, "started_utc": _now(), "load_average_before": _load()}
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(command, cwd=ROOT, capture_output=True, timeout=timeout_s)
        rc, out, err = proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired as exc:
        rc, out = None, exc.stdout or b""
        err = (exc.stderr or b"") + f"\ntimed out after {timeout_s:.0f} s\n".encode()
    entry.update(returncode=rc, wall_time_s=time.perf_counter() - t0,
                 load_average_after=_load(), stderr_file=err_path.name)
    atomic_write_bytes(err_path, err)
    return entry, out, err.decode(errors="replace")[-2000:]


def run_benchmark(name: str, args: list[str], out_dir: Path,
                  timeout_s: float = 3600.0) -> tuple[dict, dict | None]:
    """Run one benchmark script with ``--json``; returns (its record, its JSON object or
    None). The JSON is written to ``out_dir/<name>.json`` only when the script succeeded
    and printed one JSON object."""
    entry, stdout, tail = _run([sys.executable, str(HERE / f"{name}.py"), "--json", *args],
                               out_dir / f"{name}.err", timeout_s)
    data, error = None, None
    if entry["returncode"] != 0:
        error = f"exit status {entry['returncode']}: {tail.strip()[-500:]}"
    else:
        try:
            data = json.loads(stdout)
        except ValueError as exc:
            error = f"stdout is not JSON ({exc})"
        else:
            if not isinstance(data, dict):
                data, error = None, f"stdout is a JSON {type(data).__name__}, not an object"
    if data is not None:
        write_json(out_dir / f"{name}.json", data)
        entry["json_file"] = f"{name}.json"
    entry["error"] = error
    return entry, data


def run_tests(out_dir: Path, timeout_s: float = 5400.0) -> tuple[dict, dict | None]:
    """The README's test command; (record, {"wall_time_s", "summary", "slowest"} or None)."""
    entry, stdout, tail = _run([sys.executable, *TEST_COMMAND], out_dir / "tests.err",
                               timeout_s)
    atomic_write_bytes(out_dir / "tests.out", stdout)
    text = stdout.decode(errors="replace")
    parsed = parse_pytest_output(text)
    if entry["returncode"] != 0 or parsed is None:
        entry["error"] = (f"exit status {entry['returncode']}: "
                          f"{(text.strip() or tail.strip())[-500:]}")
        return entry, None
    entry["error"] = None
    return entry, {"wall_time_s": entry["wall_time_s"], **parsed}


def parse_pytest_output(text: str) -> dict | None:
    """``{"pytest_time_s", "summary", "slowest"}`` (the three longest of ``--durations``)
    from the output of a passing pytest run, or None without its final summary line."""
    summary = _SUMMARY.search(text)
    if summary is None:
        return None
    slowest = [{"seconds": float(s), "phase": phase, "test": test}
               for s, phase, test in _DURATION.findall(text)]
    slowest.sort(key=lambda d: -d["seconds"])
    return {"pytest_time_s": float(summary.group(2)), "summary": summary.group(1),
            "slowest": slowest[:3]}


#: Host-speed probes, run in a fresh process with one BLAS thread at the start and at the end
#: of a sitting: the benchmarks' own references (``dlsim``, ``lsim``) are bound by Python's
#: per-sample cost, which a slow phase of a shared host barely moves, while a slow phase can
#: halve torch's and the memory-heavy steps' speed (measured: reset 3.6 -> 7.4 ms of CPU
#: time 45 minutes apart, ``dlsim`` 66 -> 60 k samples/s).
PROBE_CODE = r"""
import json, time
import numpy as np
def best(f, r):
    b = float("inf")
    for _ in range(r):
        t = time.perf_counter(); f(); b = min(b, time.perf_counter() - t)
    return b
rng = np.random.default_rng(0)
a, b = rng.random((1000, 1000)), rng.random((1000, 1000))
x = rng.random(8_000_000); y = np.empty_like(x)
small = rng.random((64, 64)); v = rng.random(64)
def small_products():
    for _ in range(10_000):
        small @ v
out = {
    "dgemm_1000_gflop_per_s": 2e9 / best(lambda: a @ b, 3) / 1e9,
    "copy_64mb_gb_per_s": 2 * x.nbytes / best(lambda: np.copyto(y, x), 5) / 1e9,
    "small_matvec_k_per_s": 10_000 / best(small_products, 3) / 1e3,
    "python_loop_m_per_s": 5e5 / best(lambda: sum(1 for _ in range(500_000)), 3) / 1e6,
}
print(json.dumps(out))
"""


def host_probes(timeout_s: float = 300.0) -> dict | None:
    """The :data:`PROBE_CODE` rates (single-threaded dgemm Gflop/s, 64 MB copy GB/s, 64 x 64
    matrix-vector products and a Python loop per second), or None if the probe failed."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    try:
        proc = subprocess.run([sys.executable, "-c", PROBE_CODE], capture_output=True,
                              text=True, timeout=timeout_s, env=env)
        data = json.loads(proc.stdout) if proc.returncode == 0 else None
    except (OSError, subprocess.SubprocessError, ValueError):
        return None
    ok = isinstance(data, dict) and all(isinstance(v, float) for v in data.values())
    return data if ok else None


def _host() -> dict:
    cpu = None
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f
                        if line.startswith("model name")), None)
    except OSError:
        pass
    import numpy
    import scipy

    return {"platform": platform.platform(), "cpu_model": cpu, "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "numpy": numpy.__version__,
            "scipy": scipy.__version__}


def _commit() -> str | None:
    try:
        proc = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    if proc.returncode != 0:
        return None
    return proc.stdout.strip() or None


def _references(results: dict) -> dict:
    """The reference rates measured in the same run (the class of host)."""
    det = (results.get("bench_detectors") or {}).get("detectors", {})
    dlsim = sorted(v["dlsim_samples_per_s"] for v in det.values()
                   if isinstance(v, dict) and isinstance(v.get("dlsim_samples_per_s"), float))
    sim = results.get("bench_simulation") or {}
    return {"dlsim_samples_per_s": dlsim or None,
            "lsim_samples_per_s": sim.get("lsim_samples_per_s")}


def markdown(judged: list[dict]) -> str:
    """The targets as a GitHub table."""
    lines = ["| target | measured | limit | met |", "| --- | --- | --- | --- |"]
    for row in judged:
        value = "-" if row["measured"] is None else f"{row['measured']:.4g} {row['unit']}"
        met = "yes" if row["met"] else ("no" if row["measured"] is not None
                                        else f"no ({row['note']})")
        lines.append(f"| {row['target']} | {value} | {row['op']} {row['limit']:.4g} "
                     f"{row['unit']} | {met} |")
    return "\n".join(lines)


def sitting(out_dir: Path, only: list[str] | None = None, tests: bool = False,
            extra_args: dict[str, list[str]] | None = None, probes: bool = True) -> dict:
    """Run the sitting into ``out_dir`` and return (and write) ``sitting.json``
    (``probes=False``: no host probes, ``host_probes`` null)."""
    rows = target_table()  # first: a missing dependency fails before an hour of benchmarks
    out_dir.mkdir(parents=True, exist_ok=True)
    extra_args = extra_args or {}
    names = list(BENCHMARKS) if only is None else list(only)
    # an earlier sitting's files in the same directory must not pass for this one's: its
    # verdict goes first (an interrupted sitting leaves none), then every file this one writes
    stale = ["sitting.json", *(f"{n}{ext}" for n in names for ext in (".json", ".err"))]
    if tests:
        stale += ["tests.out", "tests.err"]
    for name in stale:
        (out_dir / name).unlink(missing_ok=True)
    record = {"started_utc": _now(), "commit": _commit(), "host": _host(),
              "host_probes": {"start": host_probes()} if probes else None,
              "benchmarks": {}, "tests": None}
    results: dict[str, dict | None] = {}
    for name in names:
        entry, data = run_benchmark(name, [*BENCHMARKS[name], *extra_args.get(name, [])],
                                    out_dir)
        record["benchmarks"][name] = entry
        results[name] = data
        print(f"{name}: {'ok' if data is not None else entry['error']} "
              f"({entry['wall_time_s']:.0f} s)", file=sys.stderr, flush=True)
    if tests:
        entry, data = run_tests(out_dir)
        record["tests"] = {**entry, **(data or {})}
        results["tests"] = data
        print(f"tests: {'ok' if data is not None else entry['error']} "
              f"({entry['wall_time_s']:.0f} s)", file=sys.stderr, flush=True)
    if probes:
        record["host_probes"]["end"] = host_probes()
    record["references"] = _references(results)
    record["targets"] = evaluate_targets(results, rows)
    record["all_met"] = all(row["met"] for row in record["targets"])
    record["finished_utc"] = _now()
    write_json(out_dir / "sitting.json", record)
    return record


def _parse_args_option(values: list[str], known: list[str]) -> dict[str, list[str]]:
    parsed: dict[str, list[str]] = {}
    for item in values:
        name, sep, rest = item.partition("=")
        if not sep or name not in known:
            raise ValueError(f"--args must be NAME=\"ARGS\" with NAME one of {known}, "
                             f"got {item!r}")
        parsed[name] = shlex.split(rest)
    return parsed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path, help="directory for the results")
    ap.add_argument("--only", default=None,
                    help=f"comma-separated benchmarks to run (default all: {','.join(BENCHMARKS)})")
    ap.add_argument("--tests", action="store_true", help="also run the README's test command")
    ap.add_argument("--args", action="append", default=[], metavar='NAME="ARGS"',
                    help="extra arguments of one benchmark (repeatable)")
    ap.add_argument("--no-probes", action="store_true",
                    help="skip the host-speed probes at the start and the end")
    ap.add_argument("--json", action="store_true", help="print sitting.json instead of a table")
    args = ap.parse_args(argv)
    only = None
    if args.only is not None:
        only = [s.strip() for s in args.only.split(",") if s.strip()]
        unknown = sorted(set(only) - set(BENCHMARKS))
        if unknown or not only:
            ap.error(f"--only must list benchmarks among {list(BENCHMARKS)}, got {args.only!r}")
    try:
        extra = _parse_args_option(args.args, list(BENCHMARKS))
    except ValueError as exc:
        ap.error(str(exc))
    record = sitting(args.out, only, args.tests, extra, probes=not args.no_probes)
    if args.json:
        print(json.dumps(record, indent=1, sort_keys=True))
    else:
        print(markdown(record["targets"]))
        probes = record["host_probes"]
        if probes and probes["start"] and probes["end"]:
            print("\nhost probes, start / end of the sitting: " + ", ".join(
                f"{k} {probes['start'][k]:.3g} / {probes['end'][k]:.3g}" for k in probes["start"]))
        print(f"\nall targets met: {'yes' if record['all_met'] else 'no'}; "
              f"details in {args.out / 'sitting.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
