"""Isolation of the physics faults: classes, the oracle's signatures, scoring (issue 11)."""

from __future__ import annotations

import numpy as np
import pytest

from rotorfdi_bench.detectors.isolation.physics_signatures import (
    PHYSICS_HARMONICS,
    physics_hypotheses,
    physics_signature,
)
from rotorfdi_bench.detectors.isolation.subspace import orthonormal
from rotorfdi_bench.episodes.designkit import DesignKit
from rotorfdi_bench.episodes.scenario import Scenario
from rotorfdi_bench.harness.scoring.isolation import score_isolation

SC = dict(name="rf-iso", n_sensors=8, duration_s=0.3, speed_min_rad_s=300.0,
          speed_max_rad_s=300.0, fault_types=["crack", "misalignment", "disc_unbalance"],
          crack_position_m=0.12, onset_min_s=0.1, onset_max_s=0.1)


def test_hypotheses_follow_the_scenario():
    kit = DesignKit(Scenario(**SC))
    assert physics_hypotheses(kit) == {"crack_shaft": 0.12, "misalignment_coupling": 0.32}
    assert physics_hypotheses(kit, ["crack_shaft"]) == {"crack_shaft": 0.12}
    rub = DesignKit(Scenario(**{**SC, "fault_types": ["rub"], "crack_position_m": -1.0}))
    assert physics_hypotheses(rub) == {"rub_stator": 0.16}


@pytest.mark.parametrize("cls", sorted(PHYSICS_HARMONICS))
def test_signature_spans_the_steady_observer_error(cls):
    """Independent reference: the observer error of a station force with the class's
    harmonics, ``e_n = (i n Omega - A_cl)^-1 F v_n`` (v_n = c_n [1, -i], c_n random
    complex: forward whirl, as the misalignment force; n = 0: any real v_0), gives
    residuals ``C Re(sum e_n e^{i n phi})`` inside the signature span at every angle; a
    harmonic the class does not have (4x) falls outside it."""
    kit = DesignKit(Scenario(**SC))
    nom = kit.nominal_model()
    rng = np.random.default_rng(1)
    L = rng.standard_normal((nom.n_states, nom.n_outputs)) * 1e2
    omega = 300.0
    A_cl = nom.A(omega) - L @ nom.C
    A_cl -= (np.abs(np.linalg.eigvals(A_cl).real).max() + 10.0) * np.eye(nom.n_states)  # stable
    F = nom.point_force_input(0.2)
    sigma = np.full(nom.n_outputs, 2.0)
    Q = orthonormal(physics_signature(A_cl, nom.C, F, omega, PHYSICS_HARMONICS[cls], sigma))
    assert Q.shape[1] == 2 * len(PHYSICS_HARMONICS[cls])

    def residual(harmonics, phi):
        r = np.zeros(nom.n_outputs)
        for n in harmonics:
            v = rng.standard_normal(2) if n == 0 else (
                (rng.standard_normal() + 1j * rng.standard_normal()) * np.array([1.0, -1.0j]))
            if n == 0:
                e = np.linalg.solve(-A_cl, F @ v.real)
            else:
                e = np.linalg.solve(1j * n * omega * np.eye(nom.n_states) - A_cl, F @ v)
            r += (nom.C @ e * np.exp(1j * n * phi)).real / sigma
        return r

    for phi in (0.0, 1.3, 4.0):
        r = residual(PHYSICS_HARMONICS[cls], phi)
        assert np.linalg.norm(r - Q @ (Q.T @ r)) < 1e-10 * np.linalg.norm(r)
        r4 = residual((4,), phi)
        assert np.linalg.norm(r4 - Q @ (Q.T @ r4)) > 1e-3 * np.linalg.norm(r4)


def test_a_class_outside_the_hypotheses_scores_as_wrong():
    """An isolator without a physics hypothesis reports another class: a detected but
    wrongly isolated episode (counted in the accuracy's denominator), never skipped."""
    alarms = np.zeros(100, dtype=bool)
    alarms[40:] = True
    classes = np.array(["unbalance_shaft"] * 100, dtype=object)
    out = score_isolation(alarms, classes, 100.0, 0.3, "crack_shaft")
    assert out["isolation_predicted_class"] == "unbalance_shaft"
    assert out["isolation_correct"] is False and np.isnan(out["isolation_delay_s"])
    right = score_isolation(alarms, np.array(["crack_shaft"] * 100, dtype=object), 100.0, 0.3,
                            "crack_shaft")
    assert right["isolation_correct"] is True and right["isolation_delay_s"] == pytest.approx(0.1)


@pytest.mark.slow
def test_oracle_iso_has_the_physics_hypotheses():
    from rotorfdi_bench.detectors.isolation.oracle_iso import OracleIsolator

    kit = DesignKit(Scenario(**{**SC, "speed_min_rad_s": 250.0, "speed_max_rad_s": 350.0}))
    det = OracleIsolator(n_scale_speeds=4).fit(kit)
    assert det.isolation_classes_[-2:] == ("crack_shaft", "misalignment_coupling")
    assert det.design_info_["physics_stations_m"] == {"crack_shaft": 0.12,
                                                      "misalignment_coupling": 0.32}
    plain = OracleIsolator(n_scale_speeds=4, hypotheses=["unbalance_left_disc",
                                                         "misalignment_coupling"]).fit(kit)
    assert plain.isolation_classes_ == ("unbalance_left_disc", "misalignment_coupling")
