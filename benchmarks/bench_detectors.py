"""Scoring throughput of every built-in detector against scipy.signal.dlsim, in one run.

Workload: one fault-free recording of the ``paper-8sensor`` design kit, 1 s at 10 kHz
(10 000 samples of 8 sensors) at a constant speed (``--speed-hz``, default 64 Hz).
Every built-in detector is fitted on the kit (MMP from the design cache when present)
before any timing, then warmed up (``--warmup`` untimed calls of ``score()`` and of the
reference each), then timed in interleaved rounds: every round times a block of
``--block`` back-to-back calls of ``score(recording)`` of every detector and of dlsim of
every reference in turn, ``--repeat`` calls of each in all, and every rate is the best
call. Before, each detector was timed in one block of 20 calls right after its own fit:
in one sitting the first detectors of a run came out up to 1.8 times slower with alike
CPU times, which one block of 20 ms exposed to whatever else the machine (a VM with 2
shared cores) did then; measured again (load 3.5, each detector's 20 calls right after
its fit vs. two later rounds) the best times agreed to 4 % with no page faults, while
the first call after a fit takes 1.5-3 times longer (lifted matrices built on first
use, cold caches) - which a best-of excludes. Rounds spread such bursts over all
detectors and the reference alike; ``first_score_time_s`` keeps the cold first call.
The calls of a block run back to back (warm caches) for both rates: a ``score()`` right
after a 70 ms dlsim run takes 1.5 times its warm time (its 1.3 MB of data evicted from
the 1 MB L2 cache), while dlsim, bound by Python's per-sample overhead, hardly notices.
Both rates take the best of the same number of runs (a best of 3 for dlsim against a
best of 20 for ``score()`` favoured the detectors on a loaded machine).

Reference, measured in the same run: :func:`scipy.signal.dlsim` of the same
discretised residual generator (for a linear generator the standard form
x_{j+1} = Phi x_j + (Phi Gamma_b + Gamma_a) v_j, r_j = C x_j + (D + C Gamma_b) v_j of its
triangle-hold discretisation, driven by the same v = [u; y]; for the speed-scheduled
oracle the matrices of the recording's speed). ``speedup_vs_dlsim`` is the ratio of the
whole ``score()`` rate (residual generation plus evaluation) to the dlsim rate;
``max_rel_diff_vs_dlsim`` compares their residuals (max abs difference / max abs). The
signal detector has no state-space generator of its own size (demodulation and a
2nd-order low-pass per channel): no dlsim ratio. ``generator_time_s`` and
``evaluation_time_s`` split ``score_time_s`` into the residual generator and the
evaluation (normalisation, windowed RMS, threshold); the rest is the contract's overhead.
``score_cpu_time_s`` is the best process CPU time of ``score()``, ``dlsim_cpu_time_s``
that of dlsim and ``speedup_vs_dlsim_cpu`` their ratio: on a loaded machine a 70 ms
dlsim run is preempted on every call (its best wall time doubled from one run to the
next at load 4-6 while the 1 ms ``score()`` calls found unpreempted slots), which the
CPU times do not see (on a quiet machine both ratios agree);
``minor_page_faults_per_score`` the fresh memory pages touched per timed call (all
detectors' calls and the references together; on this
kind of virtual machine a page fault costs microseconds: 650 of them once doubled the
oracle's time); ``load_average_1min_start`` / ``_end`` record the machine's load.

Rates are time samples per second (a sample = one instant of all 8 sensors). BLAS runs
single-threaded (set before numpy is imported). Targets (issue 14): >= 10 M samples/s
and >= 100x dlsim for the linear detectors, >= 5 M samples/s for signal.

Usage::

    python benchmarks/bench_detectors.py --json
"""

from __future__ import annotations

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import time  # noqa: E402

import _timing  # noqa: I001  (pins BLAS to one thread before numpy loads)
import numpy as np  # noqa: E402
import scipy.signal as ss  # noqa: E402

LINEAR_TARGET_SAMPLES_PER_S = 10e6
LINEAR_TARGET_SPEEDUP = 100.0
SIGNAL_TARGET_SAMPLES_PER_S = 5e6


def _minor_faults() -> int:
    """Minor page faults of this process so far (fresh memory touched), 0 if unknown."""
    try:
        import resource
    except ImportError:  # not on POSIX
        return 0
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_minflt)


def _load_average() -> float | None:
    """1-minute load average of the machine (None where unknown): a loaded machine
    slows long calls more than short ones, so the rates are only comparable at equal load."""
    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):
        return None


def _dlsim_problem(det, rec):
    """(system, inputs, x0, residual of the detector's own generator) for dlsim, or None."""
    frame = rec.frame(0, rec.n_samples)
    gen = getattr(det, "generator_", None)
    if gen is not None and hasattr(gen, "filter"):
        f = gen.filter
        u = np.zeros((rec.n_samples, gen.n_u))
        v = np.hstack([u, rec.y])
        x0 = np.zeros(f.n_states) if f.x0_from_first is None else f.x0_from_first(v[0])
        system = (f.Phi, f.Phi @ f.Gb + f.Ga, f.C, f.D + f.C @ f.Gb, f.dt_s)
        det._generator_reset()
        return system, v, x0 - f.Gb @ v[0], det._generator_process(frame)
    sched = getattr(det, "filter_", None)
    if sched is not None and hasattr(sched, "Phi"):  # speed-scheduled oracle
        om = rec.speed_rad_s
        w = (om**2)[:, None] * np.column_stack([np.cos(rec.angle_rad), np.sin(rec.angle_rad)])
        v = np.hstack([np.zeros((rec.n_samples, det.n_inputs_)), rec.y, w])
        i = int(np.clip(np.rint(np.median(om) / det.speed_step_rad_s), 0, len(sched.Phi) - 1))
        Phi, Ga, Gb = sched.Phi[i], sched.Ga[i], sched.Gb[i]
        system = (Phi, Phi @ Gb + Ga, sched.C, sched.D + sched.C @ Gb, 1.0 / rec.sample_rate_hz)
        return system, v, np.zeros(Phi.shape[0]), None
    return None


def _shares(det, rec, repeat: int) -> dict:
    """Best times (s) of score()'s two parts: the residual generator on the whole
    recording (from a reset) and the evaluation of its residuals (normalisation,
    windowed RMS, threshold); the rest of score() is the contract's overhead (checks,
    the frame view, the result)."""
    frame = rec.frame(0, rec.n_samples)

    def generate():
        det._generator_reset()
        return det._generator_process(frame)

    residuals = generate()
    ev = det.evaluator_

    def evaluate():
        ev.reset()
        ev.process(residuals, frame.speed_rad_s)

    out = {
        "generator_time_s": _timing.best_time(generate, repeat),
        "evaluation_time_s": _timing.best_time(evaluate, repeat),
    }
    det.reset()
    return out


def run(speed_hz: float = 64.0, repeat: int = 20, dlsim_repeat: int | None = None,
        warmup: int = 3, block: int = 5) -> dict:
    dlsim_repeat = repeat if dlsim_repeat is None else dlsim_repeat
    from rotorfdi_bench.detectors import BUILTIN_DETECTORS, get_detector
    from rotorfdi_bench.episodes.designkit import DesignKit

    kit = DesignKit("paper-8sensor")
    rec = kit.fault_free_recording(2 * np.pi * speed_hz, duration_s=1.0, seed=7).without_truth()
    out = {
        "load_average_1min_start": _load_average(),
        "suite_kit": "paper-8sensor",
        "n_samples": rec.n_samples,
        "n_sensors": rec.n_sensors,
        "sample_rate_hz": rec.sample_rate_hz,
        "speed_hz": speed_hz,
        "warmup_calls": int(warmup),
        "calls": int(repeat),
        "block": int(block),
        "detectors": {},
    }
    names = sorted(BUILTIN_DETECTORS)
    dets, problems, entries = {}, {}, {}
    for name in names:  # every fit before any timing
        det = get_detector(name)
        if "evaluator__n_calibration" in det.get_params():  # scoring speed does not depend on it
            det.set_params(evaluator__n_calibration=2)
        det.fit(kit)
        t0 = time.perf_counter()
        det.score(rec)
        entries[name] = {"first_score_time_s": time.perf_counter() - t0}
        dets[name] = det
        problems[name] = _dlsim_problem(det, rec)
    for _ in range(max(0, int(warmup))):
        for name in names:
            dets[name].score(rec)
            if problems[name] is not None:
                system, v, x0, _ = problems[name]
                ss.dlsim(system, v, x0=x0)
    best = {name: [np.inf, np.inf] for name in names}
    best_dlsim = {name: [np.inf, np.inf] for name in names}
    faults0 = _minor_faults()
    block = max(1, int(block))
    for r0 in range(0, max(repeat, dlsim_repeat), block):
        for name in names:
            calls = min(block, repeat - r0)
            if calls > 0:
                wall, cpu = _timing.best_times(lambda d=dets[name]: d.score(rec), calls)
                best[name] = [min(best[name][0], wall), min(best[name][1], cpu)]
            calls = min(block, dlsim_repeat - r0)
            if problems[name] is not None and calls > 0:
                system, v, x0, _ = problems[name]
                wall, cpu = _timing.best_times(
                    lambda s=system, v=v, x=x0: ss.dlsim(s, v, x0=x), calls)
                best_dlsim[name] = [min(best_dlsim[name][0], wall),
                                    min(best_dlsim[name][1], cpu)]
    faults = (_minor_faults() - faults0) / (repeat * len(names))
    for name in names:
        det = dets[name]
        t_score, cpu_score = best[name]
        entry = {
            "samples_per_s": rec.n_samples / t_score,
            "score_time_s": t_score,
            "score_cpu_time_s": cpu_score,
            "first_score_time_s": entries[name]["first_score_time_s"],
            # all detectors' score() and the references together, per score() call
            "minor_page_faults_per_score": faults,
        }
        entry.update(_shares(det, rec, repeat))
        gen = getattr(det, "generator_", None)
        if gen is not None and hasattr(gen, "filter"):
            entry["method"] = gen.filter.method_
            entry["n_states"] = gen.filter.n_states
        problem = problems[name]
        if problem is not None:
            system, v, x0, r_own = problem
            t_dlsim, cpu_dlsim = best_dlsim[name]
            entry["dlsim_samples_per_s"] = rec.n_samples / t_dlsim
            entry["speedup_vs_dlsim"] = t_dlsim / t_score
            entry["dlsim_cpu_time_s"] = cpu_dlsim
            entry["speedup_vs_dlsim_cpu"] = cpu_dlsim / cpu_score
            if r_own is not None:
                _, r_ref, _ = ss.dlsim(system, v, x0=x0)
                entry["max_rel_diff_vs_dlsim"] = float(
                    np.max(np.abs(r_own - r_ref)) / np.max(np.abs(r_ref))
                )
            entry["meets_target"] = bool(
                entry["samples_per_s"] >= LINEAR_TARGET_SAMPLES_PER_S
                and entry["speedup_vs_dlsim"] >= LINEAR_TARGET_SPEEDUP
            )
        else:
            entry["speedup_vs_dlsim"] = None
            entry["meets_target"] = bool(entry["samples_per_s"] >= SIGNAL_TARGET_SAMPLES_PER_S)
        out["detectors"][name] = entry
    out["load_average_1min_end"] = _load_average()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--speed-hz", type=float, default=64.0, help="recording speed (Hz)")
    ap.add_argument("--repeat", type=int, default=20,
                    help="timed rounds (one score() per detector each; the best counts)")
    ap.add_argument("--warmup", type=int, default=3,
                    help="untimed rounds before the timing (>= 0)")
    ap.add_argument("--block", type=int, default=5,
                    help="back-to-back calls per detector and round (>= 1)")
    args = ap.parse_args(argv)
    if not args.speed_hz > 0:
        ap.error(f"--speed-hz must be > 0 Hz, got {args.speed_hz}")
    if args.repeat < 1:
        ap.error(f"--repeat must be >= 1, got {args.repeat}")
    if args.warmup < 0:
        ap.error(f"--warmup must be >= 0, got {args.warmup}")
    if args.block < 1:
        ap.error(f"--block must be >= 1, got {args.block}")
    res = run(args.speed_hz, args.repeat, warmup=args.warmup, block=args.block)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        for name, e in res["detectors"].items():
            ratio = e["speedup_vs_dlsim"]
            print(
                f"{name:10s} {e['samples_per_s'] / 1e6:8.2f} M samples/s  "
                + (f"{ratio:7.1f}x dlsim" if ratio is not None else "  (no dlsim)")
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
