"""ROSS interoperability: this package's FE model of ROSS's example rotors versus ROSS itself.

The reference is ROSS's own modal analysis (``Rotor.run_modal``), run inside the test: the
lateral eigenvalues of the converted model must agree to 1e-6 relative at 0, 500 and
1000 rad/s (speed-dependent bearings and seals of the compressor example evaluated at each
speed). Needs the optional extra ``ross``; without it the tests skip with that reason.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest
from optional_extras import importorskip_extra

from rotorfdi_bench.physics.components import Seal, ShaftLayer, ShaftSection
from rotorfdi_bench.physics.fe import DOF_PER_NODE
from rotorfdi_bench.physics.rig import paper_rig_config
from rotorfdi_bench.physics.ross_interop import (
    ROSS_INSTALL_HINT,
    config_from_ross,
    from_ross,
    lateral_dof_map,
    load_ross_config,
    require_ross,
    to_ross,
)
from rotorfdi_bench.physics.statespace import full_state_space

SPEEDS_RAD_S = (0.0, 500.0, 1000.0)
N_COMPARED = 8  # lateral modes compared per speed (ROSS's default num_modes=12 gives 6 wn)


def test_missing_extra_names_the_pip_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ross", None)  # makes `import ross` fail
    with pytest.raises(ImportError, match=r'pip install "rotorfdi-bench\[ross\]"'):
        require_ross()
    assert "rotorfdi-bench[ross]" in ROSS_INSTALL_HINT


def test_shaft_layers_add_their_element_matrices():
    """A section with a layer has the FE matrices of both tubes summed (ROSS's stacking)."""
    from rotorfdi_bench.physics.rotor import Bearing, RotorConfig

    inner = ShaftSection(0.3, 0.02, 0.0, n_elements=3)
    outer = ShaftSection(0.3, 0.04, 0.02, n_elements=3)
    both = ShaftSection(0.3, 0.02, 0.0, n_elements=3, layers=(ShaftLayer(0.04, 0.02),))
    brg = (Bearing(0.0, 1e6, 1e6), Bearing(0.3, 1e6, 1e6))
    models = [RotorConfig((s,), bearings=brg, modal_damping_ratio=0.0).build()
              for s in (inner, outer, both)]
    for attr in ("M", "G"):
        np.testing.assert_allclose(getattr(models[2], attr),
                                   getattr(models[0], attr) + getattr(models[1], attr),
                                   rtol=0, atol=1e-14)
    shaft_k = [m.K - _bearing_only_k(m) for m in models]
    np.testing.assert_allclose(shaft_k[2], shaft_k[0] + shaft_k[1], rtol=0,
                               atol=1e-9 * np.abs(shaft_k[2]).max())
    with pytest.raises(ValueError, match="ShaftSection.layers"):
        ShaftSection(0.3, 0.02, layers=("sleeve",))
    with pytest.raises(ValueError, match="ShaftLayer.inner_diameter_m"):
        ShaftLayer(0.02, 0.03)


def _bearing_only_k(model):
    k = np.zeros_like(model.K)
    for b in model.all_bearings:
        dofs = DOF_PER_NODE * model.node_index(b.position_m) + np.arange(2)
        k[np.ix_(dofs, dofs)] += b.stiffness
    return k


def test_seal_allows_negative_direct_coefficients_but_not_nan():
    Seal(0.1, -2e4, -2e4, cxx=-1.0)
    with pytest.raises(ValueError, match="Seal.kxx"):
        Seal(0.1, float("nan"), 1.0)


# -- with ROSS ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ross():
    importorskip_extra("ross", "ross")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return require_ross()


def _ross_lateral_eigenvalues(rotor, speed):
    """ROSS's eigenvalues of the lateral modes with Im > 0, by Im.

    The eigenvalues ``rotor.run_modal(speed, sparse=False)`` reports: ``scipy.linalg.eig``
    of ROSS's state matrix ``rotor.A(speed)`` without its rigid-body modes (|lambda| <= 0.1),
    computed here without run_modal's mode-shape post-processing (orbits at every node
    of every mode, 35 of the 38 s the compressor's three speeds took, plus a first-call
    numba compilation). ROSS nodes also carry axial and torsional DOF; a mode counts as
    lateral when its x, y, alpha, beta components carry most of the displacement norm.
    """
    import scipy.linalg as sla

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # extrapolated bearing tables at 0 and 500 rad/s
        evalues, evectors = sla.eig(rotor.A(speed=speed))
    keep = np.abs(evalues) > 1e-1  # run_modal's filter of rigid-body modes
    evalues, evectors = evalues[keep], evectors[:, keep]
    ndof = rotor.ndof
    lateral = np.zeros(ndof, bool)
    n_nodes = ndof // rotor.number_dof
    idx, _ = lateral_dof_map(n_nodes, rotor.number_dof)
    lateral[idx] = True
    vec = np.abs(evectors[:ndof]) ** 2
    share = vec[lateral].sum(axis=0) / vec.sum(axis=0)
    ev = evalues[(share > 0.5) & (evalues.imag > 0)]
    return ev[np.argsort(ev.imag)]


def _our_eigenvalues(model, speed):
    ev = np.linalg.eigvals(full_state_space(model).A(speed))
    ev = ev[ev.imag > 0]
    return ev[np.argsort(ev.imag)]


def _compare(rotor, speed):
    model = from_ross(rotor, speed)
    ours = _our_eigenvalues(model, speed)[:N_COMPARED]
    theirs = _ross_lateral_eigenvalues(rotor, speed)[:N_COMPARED]
    rel_wn = np.abs(np.abs(ours) - np.abs(theirs)) / np.abs(theirs)
    rel_ev = np.abs(ours - theirs) / np.abs(theirs)
    return ours, theirs, rel_wn, rel_ev


def _check_modal_agreement(rotor):
    for speed in SPEEDS_RAD_S:
        ours, theirs, rel_wn, rel_ev = _compare(rotor, speed)
        assert ours.size == theirs.size == N_COMPARED
        assert rel_wn.max() < 1e-6, (speed, np.abs(ours), np.abs(theirs))
        assert rel_ev.max() < 1e-6, (speed, ours, theirs)


def test_rotor_example_natural_frequencies_match_ross(ross):
    _check_modal_agreement(ross.rotor_example())


@pytest.mark.slow
def test_compressor_example_natural_frequencies_match_ross(ross):
    """91 elements with sleeves (shaft layers), 2 bearings and 12 seals, all speed dependent."""
    rotor = ross.compressor_example()
    cfg = config_from_ross(rotor, 500.0)
    assert any(s.layers for s in cfg.sections)
    assert sum(isinstance(b, Seal) for b in cfg.bearings) == 12
    _check_modal_agreement(rotor)


def _assert_same_ross_matrices(a, b, speed):
    np.testing.assert_allclose(a.nodes_pos, b.nodes_pos, rtol=1e-14, atol=1e-15)
    idx, _ = lateral_dof_map(len(a.nodes_pos), a.number_dof)
    lat = np.ix_(idx, idx)
    for name, ma, mb in (
        ("M", a.M(speed), b.M(speed)),
        ("G", a.G(), b.G()),
        ("K", a.K(speed)[lat], b.K(speed)[lat]),
        ("C", a.C(speed)[lat], b.C(speed)[lat]),
    ):
        scale = max(np.abs(mb).max(), 1e-300)
        assert np.abs(ma - mb).max() <= 1e-12 * scale, name


def test_round_trip_rotor_example(ross):
    rotor = ross.rotor_example()
    back = to_ross(from_ross(rotor))
    _assert_same_ross_matrices(back, rotor, 0.0)
    assert [d.tag for d in back.disk_elements] == [d.tag for d in rotor.disk_elements]


@pytest.mark.slow
def test_round_trip_compressor_at_speed(ross):
    rotor = ross.compressor_example()
    back = to_ross(from_ross(rotor, 700.0))
    _assert_same_ross_matrices(back, rotor, 700.0)
    assert sum(type(b).__name__ == "SealElement" for b in back.bearing_elements) == 12


def test_round_trip_paper_rig_through_ross(ross):
    """from_ross(to_ross(model)) keeps M, K, G and the bearing damping of this package's rig."""
    cfg = paper_rig_config(8, modal_damping_ratio=0.0)
    model = cfg.build()
    again = from_ross(to_ross(model))
    # the mesher rounds key points to 1e-12 m, and from_ross rebuilds them as sums of
    # element lengths: positions agree to ~5e-13 m, the 8 mm elements' matrices to ~1e-10
    np.testing.assert_allclose(again.nodes_m, model.nodes_m, rtol=0, atol=1e-12)
    for attr in ("M", "K", "G", "D"):
        a, b = getattr(again, attr), getattr(model, attr)
        assert np.abs(a - b).max() <= 1e-9 * max(np.abs(b).max(), 1.0), attr


def test_to_ross_warns_about_dropped_modal_damping(ross):
    with pytest.warns(UserWarning, match="modal_damping_ratio"):
        to_ross(paper_rig_config(4))


def test_unsupported_ross_elements_are_clear_errors(ross):
    steel = ross.materials.steel
    shaft = [ross.ShaftElement(0.25, 0.0, 0.05, odr=0.06, material=steel),
             ross.ShaftElement(0.25, 0.0, 0.05, material=steel)]
    brg = [ross.BearingElement(0, kxx=1e6, cxx=0), ross.BearingElement(2, kxx=1e6, cxx=0)]
    with pytest.raises(ValueError, match="tapered elements are not supported"):
        from_ross(ross.Rotor(shaft, [], brg))
    euler = [ross.ShaftElement(0.25, 0.0, 0.05, material=steel, shear_effects=False)] * 2
    with pytest.raises(ValueError, match="shear_effects=False"):
        from_ross(ross.Rotor(euler, [], brg))
    with pytest.raises(ValueError, match="speed_rad_s"):
        from_ross(ross.rotor_example(), -1.0)


def test_load_ross_file(ross, tmp_path):
    path = tmp_path / "rotor.toml"
    ross.rotor_example().save(path)
    cfg = load_ross_config(path)
    ref = config_from_ross(ross.rotor_example())
    assert cfg == ref
    with pytest.raises(ValueError, match="does not exist"):
        load_ross_config(tmp_path / "missing.toml")
