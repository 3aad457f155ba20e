"""Model signatures of the fault-physics classes (crack, misalignment, rub) for ``oracle-iso``.

A physics fault acts on the rotor as a force at one axial station whose harmonics of the
rotation are characteristic (:mod:`rotorfdi_bench.sim.crack`,
:mod:`~rotorfdi_bench.sim.misalignment`, :mod:`~rotorfdi_bench.sim.rub`):

- ``crack_shaft``: at the scenario's ``crack_position_m`` (mid-span when drawn per
  episode), harmonic 2 (the breathing stiffness ``f(theta) dK`` times the sag);
- ``misalignment_coupling``: at the coupling node, harmonic 2 (the coupling's principal
  axes);
- ``rub_stator``: at the rub station, harmonic 0, static (the offset stator's push).

One harmonic each: the one that tells the fault from an unbalance (whose signature is the
1x force at a plane). Each hypothesis then has the dimension of a plane's (2), so no
hypothesis wins by its size: with a span over all of a fault's harmonics (crack 1x-3x:
6 dimensions of the 8 outputs) the larger subspaces absorbed the nominal model's
mismatch and took most unbalance faults (measured on ``rotor-faults`` v1.0, 2 rigs: 0 of
the 8 detected left-disc unbalances isolated, overall isolation accuracy 0.07; with these
signatures 2 of 8 and 0.14). The fault's other harmonics count as misfit.

In steady state the observer residual of such a force is ``r(t) = sum_n Re(g_n c_n e^{i n
phi(t)})`` with ``g_n = G(i n Omega) F_z [1, -i]^T / sigma`` (``F_z`` the model's point
force input at the station; n = 0: the two real columns ``G(0) F_z / sigma``), so at every
sample r lies in ``span{Re g_n, Im g_n}``: the hypothesis subspace (the same time-domain
matching as the unbalance planes, :mod:`.subspace`). Modelled: the translational force,
forward whirl at n >= 1 (one complex ``c_n``: exact for the misalignment model's forces;
the backward parts of the crack's elliptical forcing and of the rub, the misalignment's
slope moment and the rub's sub-harmonics fall outside the span and count as misfit; a
span with both whirl directions would take 4 real dimensions per harmonic and fill the
8-sensor output space). The classes are
hypotheses of ``oracle-iso`` only when the kit's scenario can draw the fault.
"""

from __future__ import annotations

import numpy as np

from ...episodes.physics_fields import physics_fault_stations
from ...sim.faults import PHYSICS_FAULTS, isolation_class

__all__ = ["PHYSICS_HARMONICS", "physics_hypotheses", "physics_signature"]

#: class -> harmonics of its signature (module table)
PHYSICS_HARMONICS = {"crack_shaft": (2,), "misalignment_coupling": (2,), "rub_stator": (0,)}


def physics_hypotheses(kit, requested=None) -> dict[str, float]:
    """``{class: station (m)}`` of the physics faults the kit's scenario can draw (all of
    them, or those in ``requested``)."""
    sc = kit.scenario
    stations = physics_fault_stations(sc, sc.nominal_config())
    length = float(kit.nominal_model().rotor.config.length_m)
    out = {}
    for ft in PHYSICS_FAULTS:
        cls = isolation_class(ft, {})
        if ft not in sc.fault_types or (requested is not None and cls not in requested):
            continue
        out[cls] = float(stations.get(ft, 0.5 * length))
    return out


def physics_signature(A_cl: np.ndarray, C: np.ndarray, F: np.ndarray, omega_rad_s: float,
                      harmonics, sigma) -> np.ndarray:
    """Real (p, 2 k) matrix of the columns ``Re g_n, Im g_n`` (module docstring) for the
    closed-loop error matrix ``A_cl = A_G - L C``, the force input F (n, 2), the speed
    (rad/s) and the per-output residual scale ``sigma`` (p,)."""
    n = A_cl.shape[0]
    cols = []
    for h in harmonics:
        if h == 0:
            g0 = (C @ np.linalg.solve(-A_cl, F)).real / np.asarray(sigma)[:, None]
            cols += [g0[:, 0], g0[:, 1]]
            continue
        g = C @ np.linalg.solve(1j * h * omega_rad_s * np.eye(n) - A_cl,
                                F @ np.array([1.0, -1.0j])) / sigma
        cols += [g.real, g.imag]
    return np.column_stack(cols)
