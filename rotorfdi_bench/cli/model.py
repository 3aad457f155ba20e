"""``rotorfdi-bench model``: summary of the rig model (frequencies, critical speeds, sensors)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .options import DEFAULT_SENSORS, add_command, add_json_option, add_sensors_option
from .paths import png_file

__all__ = ["register", "model_summary"]


def model_summary(n_sensors: int = DEFAULT_SENSORS) -> dict:
    """JSON-ready summary of the paper rig with ``n_sensors`` sensors.

    Keys: ``natural_frequencies_hz`` (non-rotating lateral eigenfrequencies up to
    1 kHz, ascending; x/y pairs appear twice), ``critical_speeds_hz``
    (forward-whirl 1x crossings up to the maximum speed, ascending),
    ``n_states_nominal``, ``n_states_truth``, ``n_sensors``, ``sensors``, plus the
    geometry of discs and bearings.
    """
    from ..physics.campbell import critical_speeds
    from ..physics.rig import (
        NOMINAL_MODAL_DOF,
        PAPER_RIG_GEOMETRY,
        SPEED_MAX_RAD_S,
        TRUTH_MODAL_DOF,
        paper_rig,
    )

    rotor = paper_rig(n_sensors)
    f = rotor.natural_frequencies_hz()
    crit = critical_speeds(rotor, SPEED_MAX_RAD_S) / (2 * np.pi)
    summary = rotor.summary()
    geom = {k: v for k, v in PAPER_RIG_GEOMETRY.__dict__.items() if k != "material"}
    return {
        "rig": rotor.config.name,
        "natural_frequencies_hz": [round(float(x), 3) for x in f[f <= 1000.0]],
        "critical_speeds_hz": [round(float(x), 3) for x in crit],
        "critical_speeds_rad_s": [round(float(x) * 2 * np.pi, 2) for x in crit],
        "speed_max_rad_s": SPEED_MAX_RAD_S,
        "n_states_nominal": 2 * NOMINAL_MODAL_DOF,
        "n_states_truth": 2 * TRUTH_MODAL_DOF,
        "n_states_full_fe": 2 * rotor.n_dof,
        "n_sensors": rotor.n_sensors,
        "sensors": summary["sensors"],
        "actuators": rotor.actuator_names,
        "shaft": {
            "length_m": geom["shaft_length_m"],
            "diameter_m": geom["shaft_diameter_m"],
            "material": PAPER_RIG_GEOMETRY.material.name,
        },
        "discs": [
            {
                "name": d["name"],
                "position_m": d["position_m"],
                "mass_kg": round(d["mass_kg"], 5),
                "polar_inertia_kg_m2": round(d["polar_inertia_kg_m2"], 8),
                "diametral_inertia_kg_m2": round(d["diametral_inertia_kg_m2"], 8),
            }
            for d in summary["discs"]
        ],
        "geometry": geom,
    }


def _print_text(s: dict) -> None:
    print(
        f"{s['rig']}: {s['shaft']['length_m'] * 1e3:.0f} mm x "
        f"{s['shaft']['diameter_m'] * 1e3:.0f} mm "
        f"{s['shaft']['material']} shaft, speed range 0..{s['speed_max_rad_s']:.0f} rad/s"
    )
    distinct = s["natural_frequencies_hz"][::2]
    print(
        "non-rotating natural frequencies [Hz]:",
        ", ".join(f"{x:.2f}" for x in distinct),
        "(x/y pairs)",
    )
    print(
        "forward-whirl critical speeds [Hz]:   ",
        ", ".join(f"{x:.2f}" for x in s["critical_speeds_hz"]),
    )
    print(
        f"states: nominal {s['n_states_nominal']}, truth {s['n_states_truth']}, "
        f"full FE {s['n_states_full_fe']}"
    )
    for d in s["discs"]:
        print(
            f"disc {d['name']:>5}: z = {d['position_m'] * 1e3:6.1f} mm, "
            f"m = {d['mass_kg']:.3f} kg, Ip = {d['polar_inertia_kg_m2']:.3e} kg m^2, "
            f"Id = {d['diametral_inertia_kg_m2']:.3e} kg m^2"
        )
    for sen in s["sensors"]:
        print(
            f"sensor {sen['name']:>3}: z = {sen['axial_position_m'] * 1e3:6.1f} mm, "
            f"{sen['direction']}"
        )


def _run(args) -> int:
    s = model_summary(args.sensors)
    if args.campbell:
        import matplotlib

        from ..physics.campbell import campbell_diagram, plot_campbell
        from ..physics.rig import NOMINAL_MODAL_DOF, SPEED_MAX_RAD_S, paper_rig
        from ..physics.statespace import modal_state_space

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        model = modal_state_space(paper_rig(args.sensors), NOMINAL_MODAL_DOF)
        diagram = campbell_diagram(model, np.linspace(0.0, SPEED_MAX_RAD_S, 201), n_branches=8)
        fig, ax = plt.subplots(figsize=(7, 5))
        plot_campbell(
            diagram,
            ax=ax,
            critical_speeds_hz=s["critical_speeds_hz"],
            title=f"Campbell diagram, {s['rig']} (nominal 16-state model)",
        )
        ax.set_ylim(0, 250)
        fig.tight_layout()
        Path(args.campbell).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.campbell, dpi=120)
        plt.close(fig)
        s["campbell_png"] = str(args.campbell)
    if args.json:
        print(json.dumps(s, indent=2))
    else:
        _print_text(s)
        if args.campbell:
            print(f"Campbell diagram written to {args.campbell}")
    return 0


def register(subparsers) -> None:
    p = add_command(
        subparsers, "model", "print the rig model summary",
        "Summary of the paper rig's rotor model: natural frequencies, critical speeds "
        "(Hz and rad/s), model sizes, discs and sensors; optionally a Campbell diagram.",
        _run)
    add_sensors_option(p, "of the rig")
    add_json_option(p, "the summary")
    p.add_argument("--campbell", metavar="FILE.png", type=png_file,
                   help="also write a Campbell diagram PNG (a file name ending in .png)")
