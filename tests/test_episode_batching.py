"""Episodes built as batches against the code they replaced, bit for bit.

The published leaderboards are regenerated from the same seeds and compared as exact
text, so a batched path must give the *same bits* as one episode at a time did:

* :func:`rotorfdi_bench.episodes.perturbed.fast_truth_state_spaces` (the fast truth
  models of many rigs as stacks) against the one-rig code it replaced, kept here verbatim
  as the reference (:func:`_fast_truth_previous`), and against one rig at a time, also
  when the rigs' modes come in different orders (several stacks);
* :func:`rotorfdi_bench.episodes.assembly.build_episode_specs` against
  :func:`~rotorfdi_bench.episodes.assembly.build_episode_spec` one by one (scenario
  overrides, fast and exact truth models, physics faults);
* :func:`rotorfdi_bench.episodes.sampling.component_generator` (one generator of an
  episode alone) against ``component_generators`` (all five spawned).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from rotorfdi_bench.episodes import perturbed
from rotorfdi_bench.episodes.assembly import build_episode_spec, build_episode_specs
from rotorfdi_bench.episodes.perturbed import (
    VariedRotorModel,
    fast_truth_state_space,
    fast_truth_state_spaces,
)
from rotorfdi_bench.episodes.rig_family import family_key, rig_family
from rotorfdi_bench.episodes.sampling import (
    BRANCH_DESIGN,
    component_generator,
    component_generators,
    draw_rig_variation,
    episode_seed_sequence,
    varied_rig_config,
)
from rotorfdi_bench.episodes.scenario import get_scenario
from rotorfdi_bench.physics.statespace import RotorStateSpace
from rotorfdi_bench.sim.faults import SENSOR_FAULTS

MODEL_ARRAYS = ("A0", "Ag", "B", "C", "force_map", "position_basis")
#: variation draws: random ones and the clipping corners (+-3 sigma)
DRAWS = [draw_rig_variation(np.random.default_rng(s)) for s in range(12)] + [
    np.array([3.0, -3.0, 3.0, -3.0, 3.0]),
    np.array([-3.0, 3.0, -3.0, 3.0, -3.0]),
]


# -- the previous implementation (reference) ---------------------------------------------
def _fast_truth_previous(scenario, e):
    """fast_truth_state_space as it was before the stacked form (one rig per call)."""
    fam = rig_family(family_key(scenario))
    e = np.asarray(e, dtype=float)
    config = functools.partial(varied_rig_config, scenario, e.copy())
    nom = fam.nominal
    w = e[:4].copy()
    values = fam.plane_base.copy()
    values[fam.plane_varied] += w @ fam.plane_delta
    mats = {name: values[a:b].reshape(shape) for name, a, b, shape in fam.plane_layout}
    Kp, Mp, Gb, Bp = mats["Kp"], mats["Mp"], mats["Gb"], mats["Bp"]
    lam, vec = perturbed._plane_modes(Kp, Mp, fam.starts, fam.stiffness_solve_mass(mats))
    n0, n1 = fam.wanted
    w2 = np.concatenate([lam[0, :n0], lam[1, :n1]])
    plane_id = np.repeat([0, 1], [n0, n1])
    column = np.concatenate([np.arange(n0), np.arange(n1)])
    order = np.lexsort((plane_id, np.round(w2 / fam.w2_scale, 10)))[: fam.n_modes]
    w2, plane_id, column = w2[order], plane_id[order], column[order]
    omega = np.sqrt(np.clip(w2, 0.0, None))
    k = fam.n_modes
    idx, V = [], []
    for p in range(2):
        i = np.flatnonzero(plane_id == p)
        v = vec[p][:, column[i]]
        flip = np.sign(v[np.argmax(np.abs(v), axis=0), np.arange(i.size)])
        idx.append(i)
        V.append(v * np.where(flip == 0, 1.0, flip))
    phi = np.zeros((nom.n_dof, k))
    K_r, G_r, Db_r = np.zeros((k, k)), np.zeros((k, k)), np.zeros((k, k))
    B = np.zeros((2 * k, nom.n_inputs))
    C = np.zeros((nom.n_sensors, 2 * k))
    for p in range(2):
        i = idx[p]
        phi[fam.planes[p][:, None], i] = V[p]
        K_r[np.ix_(i, i)] = V[p].T @ Kp[p] @ V[p]
        B[k + i] = V[p].T @ Bp[p]
        C[:, i] = fam.Cp[p] @ V[p]
    for p, q in fam.G_pairs:
        G_r[np.ix_(idx[p], idx[q])] = V[p].T @ Gb[p, q] @ V[q]
    for p, q in fam.D_pairs:
        Db_r[np.ix_(idx[p], idx[q])] = V[p].T @ fam.Db[p, q] @ V[q]
    zeta = nom.config.modal_damping_ratio * (1 + scenario.variation_damping * e[4])
    factors = None
    if scenario.variation_disc_mass:
        factors = tuple(float(1 + scenario.variation_disc_mass * e[i]) for i in (2, 3))
    rotor = VariedRotorModel(nom, config, functools.partial(perturbed._full_matrices, fam, w),
                             fam.memo, factors)
    D_r = np.diag(2.0 * zeta * omega) + Db_r
    A0 = np.zeros((2 * k, 2 * k))
    A0[:k, k:] = np.eye(k)
    A0[k:, :k] = -K_r
    A0[k:, k:] = -D_r
    Ag = np.zeros((2 * k, 2 * k))
    Ag[k:, k:] = -G_r
    return RotorStateSpace(A0, Ag, B, C, phi.T.copy(), phi, rotor, kind="modal").make_read_only()


def _assert_same_model(a, b):
    for attr in MODEL_ARRAYS:
        x, y = getattr(a, attr), getattr(b, attr)
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), attr
    assert a.rotor._disc_factors == b.rotor._disc_factors
    assert a.rotor.config == b.rotor.config
    for name in ("M", "K", "G", "Bq"):
        assert getattr(a.rotor, name).tobytes() == getattr(b.rotor, name).tobytes(), name


# -- tests ----------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["paper-8sensor", "quick", "testrig-4sensor"])
def test_stacked_fast_models_equal_the_previous_one_rig_code(name):
    sc = get_scenario(name)
    stacked = fast_truth_state_spaces(sc, DRAWS)
    for e, model in zip(DRAWS, stacked, strict=True):
        ref = _fast_truth_previous(sc, e)
        _assert_same_model(model, ref)
        _assert_same_model(fast_truth_state_space(sc, e), ref)
        with pytest.raises(ValueError, match="read-only"):
            model.A0[0, 0] = 1.0


def test_stacked_fast_models_with_different_mode_orders(monkeypatch):
    """Rigs whose retained modes come in different orders are projected in separate stacks
    (the paper rig's modes never reorder, so the order is perturbed here: the first two
    modes swapped on the rigs with a low first eigenvalue, a property of the rig alone)."""
    sc = get_scenario("paper-8sensor")
    fam = rig_family(family_key(sc))
    cut = np.median([_plane_eigenvalues(fam, e)[:, 0].min() for e in DRAWS])
    real = perturbed._mode_orders

    def swapped(w2, plane, w2_scale, k):
        orders = real(w2, plane, w2_scale, k).copy()
        low = w2.min(axis=1) < cut
        orders[low, :2] = orders[low, 1::-1]
        return orders

    monkeypatch.setattr(perturbed, "_mode_orders", swapped)
    stacked = fast_truth_state_spaces(sc, DRAWS)
    for e, model in zip(DRAWS, stacked, strict=True):
        _assert_same_model(model, fast_truth_state_space(sc, e))
    # both kinds of rig occurred, and the swapped ones differ from the unswapped reference
    same = [m.C.tobytes() == _fast_truth_previous(sc, e).C.tobytes()
            for e, m in zip(DRAWS, stacked, strict=True)]
    assert any(same) and not all(same)


def _plane_eigenvalues(fam, e):
    mats = fam.plane_matrices(e[:4])
    lam, _ = perturbed._plane_modes(mats["Kp"], mats["Mp"], fam.starts,
                                    fam.stiffness_solve_mass(mats))
    return lam


def _spec_bytes(spec) -> tuple:
    s = spec.system
    arrays = (s.A0, s.Ag, s.B, s.C, s.E_unbalance, s.E_fault, s.dA_fault,
              spec.truth_model.force_map)
    return (tuple(None if a is None else (a.shape, a.tobytes()) for a in arrays),
            spec.timing, spec.fault, spec.profile, repr(spec.meta), spec.seed)


@pytest.mark.parametrize("fast_truth", [True, False])
@pytest.mark.parametrize("name, overrides", [
    ("mixed", None),
    ("quick", {"noise_std_m": 2e-7, "fault_type": "disc_unbalance", "onset_s": 0.2}),
    ("rotor-faults", None),  # physics faults: the exact model inside a fast batch
])
def test_episode_specs_in_a_batch_equal_one_by_one(name, overrides, fast_truth):
    sc = get_scenario(name)
    seeds = list(range(10, 22))
    items = [(episode_seed_sequence(s), s, overrides) for s in seeds]
    batch = build_episode_specs(sc, items, fast_truth)
    for s, spec in zip(seeds, batch, strict=True):
        alone = build_episode_spec(sc, episode_seed_sequence(s), s, overrides, fast_truth)
        assert _spec_bytes(spec) == _spec_bytes(alone)
        assert spec.scenario.to_dict() == alone.scenario.to_dict()
        # the generators are handed over untouched: the same states as alone
        assert spec.noise_rng.bit_generator.state == alone.noise_rng.bit_generator.state
        assert (spec.fault_rng is None) == (alone.fault_rng is None)
        if spec.fault_rng is not None:
            assert spec.fault_rng.bit_generator.state == alone.fault_rng.bit_generator.state
    if overrides and "noise_std_m" in overrides:
        assert len({id(sp.scenario) for sp in batch}) == 1  # one overridden scenario


@pytest.mark.parametrize("branch", [None, BRANCH_DESIGN])
def test_component_generators_made_one_by_one_are_the_spawned_ones(branch):
    """The episode's generators made alone (only those it draws from) have the states of
    ``component_generators`` (SeedSequence.spawn); the fault-noise one exists for sensor
    faults only, with the spawned one's state."""
    sc = get_scenario("mixed")
    kinds = set()
    for seed in range(30):
        seq = episode_seed_sequence(seed, branch, 3)
        spawned = component_generators(episode_seed_sequence(seed, branch, 3))
        for i, rng in enumerate(spawned):
            assert component_generator(seq, i).bit_generator.state == rng.bit_generator.state
        spec = build_episode_spec(sc, episode_seed_sequence(seed, branch, 3), seed)
        kinds.add(spec.fault.fault_type in SENSOR_FAULTS)
        if spec.fault.fault_type in SENSOR_FAULTS:
            assert spec.fault_rng.bit_generator.state == spawned[4].bit_generator.state
        else:
            assert spec.fault_rng is None
        assert spec.noise_rng.bit_generator.state == spawned[2].bit_generator.state
    assert kinds == {True, False}
    seq.spawn(1)
    with pytest.raises(ValueError, match="not spawned"):
        component_generator(seq, 0)
