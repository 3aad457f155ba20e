"""Order spectra of the physics faults (crack, misalignment, rub) versus speed (issue 11).

Usage: python scripts/fault_spectra.py [--out DIR] [--sensor I] [--speeds W1 W2 ...]

Writes DIR/fault_spectra.png and DIR/fault_spectra.csv (default DIR:
benchmarks/leaderboard/rotor-faults/spectra) from the rotor-faults suite's scenario,
see :mod:`rotorfdi_bench.paper.fault_spectra`.
"""

from __future__ import annotations

import argparse

from rotorfdi_bench.paper.fault_spectra import DEFAULT_SPEEDS_RAD_S, write_fault_spectra


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="benchmarks/leaderboard/rotor-faults/spectra")
    p.add_argument("--sensor", type=int, default=1, help="sensor number, 1-based (default 1)")
    p.add_argument("--speeds", type=float, nargs="+", default=list(DEFAULT_SPEEDS_RAD_S),
                   help="constant speeds in rad/s")
    p.add_argument("--settle", type=float, default=1.0, help="s from onset to the window")
    args = p.parse_args(argv)
    paths = write_fault_spectra(args.out, sensor=args.sensor - 1, speeds_rad_s=args.speeds,
                                settle_s=args.settle)
    for kind, path in paths.items():
        print(f"{kind}: {path}")


if __name__ == "__main__":
    main()
