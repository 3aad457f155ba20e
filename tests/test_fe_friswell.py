"""FE validation against Friswell, Penny, Garvey & Lees, Dynamics of Rotating Machines, Ex. 5.9.1.

Steel shaft 1.5 m x 50 mm, 6 Timoshenko elements, E = 211 GPa, G = 81.2 GPa,
rho = 7810 kg/m^3; discs 70 mm wide with 50 mm bore at 0.5 m (280 mm) and
1.0 m (350 mm); isotropic undamped bearings of 1 MN/m at both ends.
"""

from __future__ import annotations

import numpy as np
import pytest

from rotorfdi_bench.physics.campbell import campbell_diagram
from rotorfdi_bench.physics.fe import Material
from rotorfdi_bench.physics.rotor import Bearing, Disc, RotorConfig, ShaftSection
from rotorfdi_bench.physics.statespace import full_state_space

RPM = 2 * np.pi / 60
PUBLISHED_RAD_S = {
    0: [86.66, 86.66, 274.31, 274.31],
    4000: [85.39, 87.80, 251.78, 294.71, 600.18],
}


@pytest.fixture(scope="module")
def friswell_rotor():
    steel = Material(211e9, 81.2e9, 7810.0, name="steel")
    cfg = RotorConfig(
        sections=(ShaftSection(1.5, 0.05, 0.0, steel, n_elements=6),),
        discs=(
            Disc.from_geometry(0.5, 0.28, 0.07, 0.05, 7810.0, name="d1"),
            Disc.from_geometry(1.0, 0.35, 0.07, 0.05, 7810.0, name="d2"),
        ),
        bearings=(Bearing(0.0, 1e6, 1e6), Bearing(1.5, 1e6, 1e6)),
        modal_damping_ratio=0.0,
        max_element_length_m=10.0,  # exactly the 6 elements of the book
    )
    rotor = cfg.build()
    assert rotor.nodes_m.size == 7
    return rotor


@pytest.mark.parametrize("rpm", sorted(PUBLISHED_RAD_S))
def test_natural_frequencies_match_published(friswell_rotor, rpm):
    model = full_state_space(friswell_rotor)
    ev = model.eigenvalues(rpm * RPM)
    w = np.sort(ev.imag[ev.imag > 0])
    published = np.array(PUBLISHED_RAD_S[rpm])
    np.testing.assert_allclose(w[: published.size], published, rtol=1e-3)


def test_whirl_directions_at_4000_rpm(friswell_rotor):
    """At 4000 rpm the lower member of each pair whirls backward, the upper forward."""
    diagram = campbell_diagram(full_state_space(friswell_rotor), [0.0, 2000 * RPM, 4000 * RPM], 4)
    order = np.argsort(diagram.frequencies_hz[-1])
    whirl = diagram.whirl[-1][order]
    np.testing.assert_array_equal(whirl, [-1, +1, -1, +1])
