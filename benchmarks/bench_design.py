"""Design time of the model-matching observer (MMP) for the 8-sensor rig.

Target (issue 14): <= 5 s cold on the 2-core reference machine, cache disabled
(``--target-s``; issue 4 had asked for <= 30 s); ``mmp_design_s`` and ``uio_design_s``
are the keys issue 14 names.
Measured in one run:

* ``mmp``: :func:`rotorfdi_bench.detectors.mmp.design_mmp` on the problem of
  ``MMPDetector()`` for the ``paper-8sensor`` kit (E estimation excluded, reported
  separately), ``--repeat`` times; the independent verification time;
* ``uio``: the UIO design (closed form) for comparison;
* with ``--reference``: the same LMI problem *without* the model scaling (physical
  units), to show what scaling buys (time and solver status), and the ratio.

BLAS runs single-threaded (``_timing``, set before numpy is imported), as in the runner's
fit tasks (``harness/executors.py``). The cvxpy import (seconds on a cold process) is
timed separately (``cvxpy_import_s``; the design itself no longer needs cvxpy unless it
falls back to the conic route) and the design split into ``mmp_build_s`` (scaled model,
reference design and norms) and ``mmp_solve_s`` (the central point: the structured
barrier method of :mod:`rotorfdi_bench.detectors.mmp.structured`, ``mmp_newton_steps``
Newton steps, ``mmp_phase_one_steps`` of them in phase I; ``mmp_method`` says which route
gave the design).

Usage::

    python benchmarks/bench_design.py            # table
    python benchmarks/bench_design.py --json --reference
"""

from __future__ import annotations

import argparse
import json
import time

import _timing  # noqa: F401  (pins BLAS to one thread before numpy loads)


def _unscaled_design(prob):
    """The same LMIs in physical units (no scaling): reference for the scaling speed-up."""
    from unittest import mock

    import numpy as np

    from rotorfdi_bench.detectors.mmp import design_mmp, lmis

    def no_scaling(p):
        return np.ones(p.A_nominal.shape[0]), 1.0, 1.0

    with mock.patch.object(lmis, "_scalings", no_scaling):
        return design_mmp(prob)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--reference", action="store_true", help="also time the unscaled LMI")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--target-s", type=float, default=5.0,
                    help="MMP design-time target in s (issue 14: <= 5 s cold on the 8-sensor rig)")
    args = ap.parse_args(argv)

    import numpy as np

    from rotorfdi_bench.detectors.mmp import MMPDetector, design_mmp, verify_mmp
    from rotorfdi_bench.detectors.uio import UIODetector
    from rotorfdi_bench.episodes.designkit import DesignKit

    t0 = time.perf_counter()
    import cvxpy  # noqa: F401  (import cost measured apart from the design)

    t_import = time.perf_counter() - t0
    kit = DesignKit("paper-8sensor")
    det = MMPDetector(cache=False)
    t0 = time.perf_counter()
    prob, A_of, _ = det.problem(kit)
    t_estimation = time.perf_counter() - t0
    times, statuses, gammas = [], [], []
    design = None
    for _ in range(max(1, args.repeat)):
        t0 = time.perf_counter()
        design = design_mmp(prob)
        times.append(time.perf_counter() - t0)
        statuses.append(design.solver_status)
        gammas.append(design.gamma)
    t0 = time.perf_counter()
    check = verify_mmp(prob, design, np.linspace(0.0, kit.speed_max_rad_s, 41), A_of)
    t_verify = time.perf_counter() - t0
    t0 = time.perf_counter()
    uio = UIODetector().set_params(evaluator__n_calibration=1).fit(kit)
    t_uio = uio.design_info_["design_time_s"]
    result = {
        "machine_cores": __import__("os").cpu_count(),
        "mmp_design_time_s": min(times),
        "mmp_design_times_s": times,
        "mmp_target_s": args.target_s,
        "mmp_within_target": bool(min(times) <= args.target_s),
        "mmp_gamma": gammas[0],
        "mmp_solver_status": statuses[0],
        "mmp_verified": check["verified"],
        "mmp_lmi_size": design.info["lmi_size"],
        "mmp_solver_iterations": design.info["solver_iterations"],
        "mmp_method": design.info["central_point"].get("method", design.info["solver"]),
        "mmp_newton_steps": design.info["central_point"].get("total_newton_steps"),
        "mmp_phase_one_steps": design.info["central_point"].get("phase_one_steps"),
        "mmp_build_s": design.info["build_time_s"],
        "mmp_solve_s": design.info["solve_time_s"],
        "cvxpy_import_s": t_import,
        "estimation_time_s": t_estimation,
        "verification_time_s": t_verify,
        "uio_design_time_s": t_uio,
        # issue 14 names
        "mmp_design_s": min(times),
        "uio_design_s": t_uio,
    }
    if args.reference:
        t0 = time.perf_counter()
        try:
            ref = _unscaled_design(prob)
            ref_status, ref_gamma = ref.solver_status, ref.gamma
        except Exception as exc:  # the unscaled problem may fail outright: that is the point
            ref_status, ref_gamma = f"failed: {exc.__class__.__name__}", None
        t_ref = time.perf_counter() - t0
        result.update(
            {
                "unscaled_time_s": t_ref,
                "unscaled_status": ref_status,
                "unscaled_gamma": ref_gamma,
                "speedup_vs_unscaled": t_ref / min(times),
            }
        )
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for k, v in result.items():
            print(f"{k:>26}: {v}")
    return 0 if result["mmp_within_target"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
