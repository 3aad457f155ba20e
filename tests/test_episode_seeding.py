"""seeding.component_generators_of against numpy's own SeedSequence children.

The batched hash must give every generator the state that
``PCG64(SeedSequence(entropy, spawn_key + (i,)))`` gets (the streams of all published
episodes depend on it), for test roots, design-kit branch roots, entropy of one to five
32-bit words (the padding to the pool and the words past it), spawn-key entries of two
words, and roots it does not hash (falling back to numpy's path).
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from rotorfdi_bench.episodes.sampling import (
    BRANCH_CALIBRATION,
    BRANCH_DESIGN,
    component_generator,
    episode_seed_sequence,
)
from rotorfdi_bench.episodes.seeding import PrecomputedSeedSequence, component_generators_of

SEEDS = [0, 1, 2, 7, 1000, 123456789, 2**31, 2**32 - 1, 2**32, 2**63 + 11, 2**64 + 5,
         2**96 + 1, 2**128 - 1, 2**130 + 3, 2**479 + 9, 2**480 + 1, 2**700 + 5]


def _roots():
    roots = [episode_seed_sequence(s) for s in SEEDS]
    roots += [episode_seed_sequence(s, b, i) for s in (0, 5, 2**40) for b in
              (BRANCH_DESIGN, BRANCH_CALIBRATION) for i in (0, 3, 2**32 - 1, 2**33)]
    rng = np.random.default_rng(2024)
    roots += [episode_seed_sequence(int(s)) for s in rng.integers(0, 2**62, 40)]
    return roots


def _state(g):
    return g.bit_generator.state


def test_states_equal_numpy_children():
    roots = _roots()
    got = component_generators_of(roots, range(5))
    assert len(got) == len(roots)
    for root, gens in zip(roots, got, strict=True):
        assert len(gens) == 5
        for i, g in enumerate(gens):
            ref = component_generator(root, i)
            assert _state(g) == _state(ref), (root, i)
            assert np.array_equal(g.standard_normal(7), ref.standard_normal(7))


def test_single_index_and_subsets():
    roots = _roots()[:6]
    for indices in ([3], [4, 0], [2, 2]):
        got = component_generators_of(roots, indices)
        for root, gens in zip(roots, got, strict=True):
            assert [_state(g) for g in gens] == [
                _state(component_generator(root, i)) for i in indices]


def test_a_root_it_does_not_hash_gets_numpy_children():
    roots = [np.random.SeedSequence([1, 2, 3]), np.random.SeedSequence(5, pool_size=8),
             episode_seed_sequence(9)]
    got = component_generators_of(roots, range(4))
    for root, gens in zip(roots, got, strict=True):
        assert [_state(g) for g in gens] == [
            _state(component_generator(root, i)) for i in range(4)]


def test_a_spawned_root_is_refused_as_before():
    root = episode_seed_sequence(3)
    root.spawn(1)
    with pytest.raises(ValueError, match="has not spawned"):
        component_generators_of([root], range(4))


def test_precomputed_sequence_behaves_as_the_seed_sequence():
    root = episode_seed_sequence(11)
    g = component_generators_of([root], [2])[0][0]
    seq = g.bit_generator.seed_seq
    assert isinstance(seq, PrecomputedSeedSequence)
    real = np.random.SeedSequence(11, spawn_key=(2,))
    assert (seq.entropy, seq.spawn_key, seq.pool_size) == (11, (2,), 4)
    assert np.array_equal(seq.generate_state(4, np.uint64), real.generate_state(4, np.uint64))
    assert np.array_equal(seq.generate_state(3), real.generate_state(3))
    kids, ref = seq.spawn(2), real.spawn(2)
    assert [k.spawn_key for k in kids] == [k.spawn_key for k in ref]
    assert seq.n_children_spawned == 2
    # generators copy and pickle as numpy's (state and seed sequence)
    for clone in (copy.deepcopy(g), pickle.loads(pickle.dumps(g))):
        assert np.array_equal(clone.random(4), copy.deepcopy(g).random(4))


def test_self_check_holds_and_a_wrong_hash_falls_back_to_numpy(monkeypatch):
    # the re-stated hash agrees with the installed numpy; were it wrong (a future numpy
    # with another SeedSequence), every generator must come from numpy's own path
    from rotorfdi_bench.episodes import seeding

    assert seeding.hash_agrees_with_numpy()
    roots = _roots()[:6]
    want = [[_state(component_generator(r, i)) for i in (0, 1, 2)] for r in roots]

    def wrong_states(words):
        return np.zeros((words.shape[0], 4), dtype=np.uint64)

    monkeypatch.setattr(seeding, "_states", wrong_states)
    seeding.hash_agrees_with_numpy.cache_clear()
    try:
        assert not seeding.hash_agrees_with_numpy()
        got = seeding.component_generators_of(roots, (0, 1, 2))
        assert [[_state(g) for g in row] for row in got] == want
        assert not any(isinstance(g.bit_generator.seed_seq, PrecomputedSeedSequence)
                       for row in got for g in row)
    finally:
        monkeypatch.undo()
        seeding.hash_agrees_with_numpy.cache_clear()
    assert seeding.hash_agrees_with_numpy()
