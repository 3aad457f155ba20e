"""Scenario fields of the fault physics (crack, misalignment, rub): meaning and checks.

The fields belong to :class:`~rotorfdi_bench.episodes.scenario.Scenario` (defaults in
brackets); models in :mod:`rotorfdi_bench.sim.crack`, :mod:`~rotorfdi_bench.sim.misalignment`
and :mod:`~rotorfdi_bench.sim.rub`, magnitudes and their ranges in
:mod:`rotorfdi_bench.sim.physics_faults`. The magnitude of a drawn fault is base x
U(``magnitude_scale_min``, ``magnitude_scale_max``) as for every fault; both ends must
lie in the fault's range (:func:`validate_physics_fields`). The random parameters come
from the episode's fault generator (:func:`rotorfdi_bench.episodes.sampling.draw_fault`).

``crack``
    magnitude = depth / diameter in [0, 0.9] [0.3], at ``crack_position_m`` (m; < 0:
    U(0.2 L, 0.8 L) per episode; or a name of
    :data:`~rotorfdi_bench.episodes.scenario.FAULT_POSITIONS`), crack angle U(0, 2 pi)
    relative to the rotor key.
``misalignment``
    magnitude = parallel offset delta in m, [0, 1e-2] [5e-5]; angular misalignment
    ``misalignment_angle_rad`` in [0, 0.1] rad [0], both in a direction U(0, 2 pi); the
    coupling sits at the FE node ``misalignment_position_m`` (m; < 0: the shaft end z = L)
    with lateral stiffness ``misalignment_stiffness_n_m`` [1e5 N/m] and the harmonic ratios
    ``misalignment_eps1`` [0.1] (1x) and ``misalignment_eps2`` [0.3] (2x), in [0, 1].
``rub``
    magnitude = radial clearance in m, (0, 1e-2] [4e-5] (smaller: the more severe rub),
    at ``rub_position_m`` (m; < 0: mid-span L / 2; or a station name), the stator centre
    ``rub_stator_offset_m`` [0 m, in [0, 1e-2]] from the rotor's rest position in a
    direction U(0, 2 pi), contact stiffness ``rub_contact_stiffness_n_m`` [1e6 N/m, in
    (0, 1e9]] and Coulomb coefficient ``rub_friction_coefficient`` [0.1, in [0, 1]].
``nonlinear_substeps``
    RK4 steps per sample of the nonlinear branch [2, in 1..64]; too few for the fastest
    mode is an error when the episode is simulated. The rub contact is the stiffest part:
    measured against ``solve_ivp``, 4 / 8 / 16 steps per sample give 2.2e-3 / 2.0e-4 /
    1.4e-5 of the largest signal (``tests/test_rotor_faults.py``).

An episode with a physics fault is simulated by the nonlinear branch of
:mod:`rotorfdi_bench.episodes.assembly` (RK4 in deviation form,
:func:`~rotorfdi_bench.sim.nonlinear.simulate_deviation`).
"""

from __future__ import annotations

import functools

from ..physics.rotor import RotorConfig
from ..sim.faults import DEFAULT_MAGNITUDES, PHYSICS_FAULTS
from ..sim.physics_faults import check_physics_magnitude
from ..utils.validation import check_range

__all__ = ["physics_fault_stations", "check_coupling_node", "validate_physics_fields"]


@functools.lru_cache(maxsize=32)
def _rig_nodes(config: RotorConfig) -> tuple[tuple[float, ...], float]:
    rotor = config.build()
    return tuple(float(z) for z in rotor.nodes_m), float(config.length_m)


def physics_fault_stations(scenario, config: RotorConfig) -> dict[str, float]:
    """Axial stations (m) of the scenario's physics faults on its nominal rig ``config``:
    ``"misalignment"`` (the coupling), ``"rub"`` and, when fixed (``crack_position_m``
    >= 0), ``"crack"`` (else drawn per episode: key absent). Module docstring for the
    defaults."""
    _, length = _rig_nodes(config)
    out = {
        "misalignment": length if scenario.misalignment_position_m < 0
        else float(scenario.misalignment_position_m),
        "rub": 0.5 * length if scenario.rub_position_m < 0 else float(scenario.rub_position_m),
    }
    if scenario.crack_position_m >= 0:
        out["crack"] = float(scenario.crack_position_m)
    for name, z in out.items():
        check_range(f"{name} station", z, 0.0, length, unit="m", hi_name="shaft length")
    return out


def check_coupling_node(scenario, config: RotorConfig) -> float:
    """The coupling station (m); a ValueError naming ``misalignment_position_m`` unless it
    is an FE node of the rig (the coupling acts on a node's four DOF)."""
    nodes, _ = _rig_nodes(config)
    z = physics_fault_stations(scenario, config)["misalignment"]
    nearest = min(nodes, key=lambda n: abs(n - z))
    if abs(nearest - z) > 1e-9:
        raise ValueError(f"misalignment_position_m must be an FE node of the rig (the coupling "
                         f"acts on a node), got {z!r} m; the nearest node is {nearest!r} m "
                         f"(< 0 selects the shaft end)")
    return z


def validate_physics_fields(scenario, config: RotorConfig) -> None:
    """Checks that involve several fields: base x ``magnitude_scale_min`` and ``_max`` in
    each drawn physics fault's range, and the coupling on a node (module docstring)."""
    for ft in PHYSICS_FAULTS:
        if ft not in scenario.fault_types:
            continue
        base = scenario.fault_magnitudes.get(ft, DEFAULT_MAGNITUDES[ft])
        for which in ("min", "max"):
            check_physics_magnitude(ft, base * getattr(scenario, f"magnitude_scale_{which}"),
                                    f"{ft} magnitude x magnitude_scale_{which}")
    if "misalignment" in scenario.fault_types:
        check_coupling_node(scenario, config)
