"""``rotorfdi-bench design`` and ``rotorfdi-bench reproduce``.

* ``design NAME [--sensors 4|8] [--scenario S] [--param key=value ...] [--json]``
  fits a detector (``uio``, ``mmp``, ``riccati``, ``observer``, ``signal``, ``oracle``, an
  entry-point name or ``module:Class``) on the design kit of the scenario (default:
  ``paper-8sensor`` for 8 sensors, ``testrig-4sensor`` for 4) and prints its
  ``design_info_`` (with ``design_time_s``; MMP adds ``gamma``, ``solver_status``,
  ``verified``, ``degenerate``; ``null`` for other detectors) and ``threshold``.
* ``reproduce --out DIR`` writes the paper's Figures 6-11 (PNG + CSV),
  ``residual_ratios.csv`` and ``summary.json`` (see :mod:`rotorfdi_bench.paper.reproduce`).
"""

from __future__ import annotations

import json

import numpy as np

from ..utils.jsonio import json_safe
from .options import DEFAULT_SENSORS, add_command, add_json_option, add_sensors_option
from .paths import output_dir

__all__ = ["register", "design_info", "DEFAULT_SCENARIOS"]

#: Scenario used by ``design`` for each sensor count.
DEFAULT_SCENARIOS = {8: "paper-8sensor", 4: "testrig-4sensor"}


def _parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def design_info(
    name: str,
    n_sensors: int = DEFAULT_SENSORS,
    scenario: str | None = None,
    params: dict | None = None,
    use_cache: bool = True,
) -> dict:
    """Fit detector ``name`` on the scenario's design kit; return its design info."""
    from ..detectors import get_detector
    from ..episodes.designkit import DesignKit

    if n_sensors not in DEFAULT_SCENARIOS:
        raise ValueError(f"--sensors must be one of {sorted(DEFAULT_SCENARIOS)}, got {n_sensors!r}")
    kit = DesignKit(scenario or DEFAULT_SCENARIOS[n_sensors])
    if kit.n_sensors != n_sensors:
        raise ValueError(
            f"scenario {kit.scenario.name!r} has {kit.n_sensors} sensors, not --sensors {n_sensors}"
        )
    params = dict(params or {})
    det = get_detector(name, **params)
    if not use_cache and "cache" in det.get_params():
        det.set_params(cache=False)
    det.fit(kit)
    info = dict(det.design_info_)
    info["threshold"] = float(det.threshold_)
    info["scenario"] = kit.scenario.name
    info.setdefault("gamma", None)
    info.setdefault("solver_status", None)
    info.setdefault("verified", None)
    info.setdefault("degenerate", None)
    return info


def _run_design(args) -> int:
    params = {}
    for item in args.param or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--param must look like key=value, got {item!r}")
        params[key] = _parse_value(value)
    info = design_info(args.detector, args.sensors, args.scenario, params, not args.no_cache)
    if args.json:
        print(json.dumps(info, indent=2, default=json_safe))
    else:
        keys = (
            "detector",
            "scenario",
            "n_sensors",
            "design_time_s",
            "gamma",
            "solver_status",
            "verified",
            "degenerate",
            "n_directions",
            "threshold",
        )
        for k in keys:
            if k in info:
                print(f"{k:>14}: {info[k]}")
    return 0


def _run_reproduce(args) -> int:
    from ..paper.reproduce import reproduce

    if args.n_speeds < 2:
        raise ValueError(f"--n-speeds must be an integer >= 2, got {args.n_speeds}")
    summary = reproduce(
        args.out, freqs_hz=np.linspace(1.0, 150.0, args.n_speeds), verbose=not args.quiet
    )
    if not args.quiet:
        print(json.dumps(summary["ratios"], indent=2))
        print("raw amplitude ratio of the fault per rig (median over speeds and sensors):")
        print(json.dumps(summary["rig_fault_ratio_median"], indent=2))
        print(f"written to {args.out}")
    return 0


def register(subparsers) -> None:
    p = add_command(
        subparsers, "design", "design (fit) a detector and print its design info",
        "Fit a detector on a scenario's design kit (the scenario's calibration episodes "
        "included) and print its design info: design time, threshold and, for MMP, gamma, "
        "solver status, verification and degeneracy.", _run_design)
    p.add_argument("detector",
                   help="uio, mmp, riccati, observer, signal, oracle, an entry point name "
                        "or module:Class")
    add_sensors_option(p, "of the default scenario")
    p.add_argument("--scenario", default=None,
                   help="scenario (suite) name (default paper-8sensor for 8 sensors, "
                        "testrig-4sensor for 4)")
    p.add_argument("--param", action="append", metavar="KEY=VALUE",
                   help="detector parameter (value parsed as JSON when possible); repeatable")
    p.add_argument("--no-cache", action="store_true", help="do not use the MMP design cache")
    add_json_option(p, "the design info")

    r = add_command(
        subparsers, "reproduce", "reproduce the paper's figures 6-11",
        "Write PNG + CSV of the paper's Figures 6-11, residual_ratios.csv and summary.json "
        "(steady-state residual amplitudes of the UIO and MMP designs over speed).",
        _run_reproduce)
    r.add_argument("--out", required=True, type=output_dir, metavar="DIR", help="output directory")
    r.add_argument("--quiet", action="store_true", help="no progress output")
    r.add_argument("--n-speeds", type=int, default=150,
                   help="speeds of the steady-state curves over 1..150 Hz (default 150)")
