"""Structural invariants of the FE matrices, property-based over random valid rotors."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rotorfdi_bench.physics.fe import STEEL, timoshenko_element
from rotorfdi_bench.physics.rotor import (
    ActiveBearing,
    Bearing,
    Disc,
    RotorConfig,
    Sensor,
    ShaftSection,
)


@st.composite
def rotor_configs(draw):
    n_sec = draw(st.integers(1, 3))
    sections = []
    for _ in range(n_sec):
        do = draw(st.floats(0.005, 0.1))
        di = draw(st.floats(0.0, 0.8)) * do
        sections.append(ShaftSection(draw(st.floats(0.02, 0.6)), do, di, STEEL))
    length = sum(s.length_m for s in sections)
    discs = tuple(
        Disc.from_geometry(
            draw(st.floats(0.0, 1.0)) * length,
            draw(st.floats(0.05, 0.4)),
            draw(st.floats(0.005, 0.08)),
            name=f"d{i}",
        )
        for i in range(draw(st.integers(0, 2)))
    )
    k = draw(st.floats(1e4, 1e8))
    bearings = (Bearing(0.0, k, draw(st.floats(0.5, 2.0)) * k, cxx=draw(st.floats(0, 100))),)
    active = (ActiveBearing(length, draw(st.floats(1e5, 1e7)), draw(st.floats(0, 1e6))),)
    sensors = (Sensor("a", draw(st.floats(0, 1)) * length, "x"), Sensor("b", 0.5 * length, "y"))
    return RotorConfig(
        sections=tuple(sections),
        discs=discs,
        bearings=bearings,
        active_bearings=active,
        sensors=sensors,
        modal_damping_ratio=draw(st.floats(0.0, 0.05)),
        max_element_length_m=length / draw(st.integers(2, 12)),
    )


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rotor_configs())
def test_assembled_matrices_have_the_right_symmetry(cfg):
    r = cfg.build()
    scale_m, scale_k = np.abs(r.M).max(), np.abs(r.K).max()
    np.testing.assert_allclose(r.M, r.M.T, atol=1e-12 * scale_m)
    np.testing.assert_allclose(r.K, r.K.T, atol=1e-12 * scale_k)
    scale_g = max(np.abs(r.G).max(), 1e-30)
    np.testing.assert_allclose(r.G, -r.G.T, atol=1e-12 * scale_g)
    assert np.linalg.eigvalsh(r.M).min() > 0.0
    assert np.linalg.eigvalsh(0.5 * (r.K + r.K.T)).min() > 0.0
    # damping: symmetric positive semi-definite
    ev_d = np.linalg.eigvalsh(0.5 * (r.D + r.D.T))
    assert ev_d.min() > -1e-9 * max(np.abs(ev_d).max(), 1e-30)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.005, 1.0), st.floats(0.002, 0.2), st.floats(0.0, 0.9))
def test_element_rigid_body_modes(length, do, ratio):
    """A free element stores no strain energy in the two rigid-body motions per plane."""
    _, k, g = timoshenko_element(length, do, ratio * do, STEEL)
    translation = np.array([1, 0, 0, 0, 1, 0, 0, 0], dtype=float)
    rotation = np.array([0, 0, 1, 0, length, 0, 1, 0], dtype=float)  # x = z*theta, phi_x = theta
    for v in (translation, rotation):
        assert np.abs(k @ v).max() <= 1e-9 * np.abs(k).max()
    np.testing.assert_allclose(g, -g.T, atol=1e-15)


def test_mesh_convergence_of_first_frequencies():
    """Refining the mesh converges monotonically (from above) to the same frequencies."""
    from rotorfdi_bench.physics.rig import paper_rig_config

    freqs = []
    for h in (0.04, 0.02, 0.01, 0.005):
        r = paper_rig_config(4, max_element_length_m=h).build()
        freqs.append(r.natural_frequencies_hz(8)[::2])
    freqs = np.array(freqs)
    diffs = np.abs(np.diff(freqs, axis=0))
    # errors shrink with refinement, and the default mesh (1 cm) is converged to 0.05 %
    assert np.all(diffs[-1] <= diffs[0] + 1e-12)
    np.testing.assert_allclose(freqs[2], freqs[3], rtol=5e-4)
    assert np.all(freqs[0] >= freqs[-1] - 1e-9)


def test_component_nanometres_from_a_node_gives_a_definite_mass_matrix():
    """Regression (found by Hypothesis): a disc 75 nm from the bearing node made a 7.5e-8 m
    element whose mass matrix had a negative eigenvalue of round-off size."""
    length = 0.3
    cfg = RotorConfig(
        sections=(ShaftSection(length, 0.01, 0.0, STEEL),),
        discs=(Disc.from_geometry(7.5e-8, 0.1, 0.02, name="d0"),),
        bearings=(Bearing(0.0, 1e6, 1e6),),
        active_bearings=(ActiveBearing(length, 1e6, 0.0),),
        sensors=(Sensor("a", 0.1, "x"), Sensor("b", 0.15, "y")),
        max_element_length_m=length / 6,
    )
    r = cfg.build()
    assert np.diff(r.nodes_m).min() >= 1e-5 * length
    assert r.nodes_m[0] == 0.0 and r.nodes_m[-1] == length
    assert np.linalg.eigvalsh(r.M).min() > 0.0
