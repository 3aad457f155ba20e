"""Component generators of many episodes at once, the same streams as ``SeedSequence``.

An episode's generators are ``PCG64(SeedSequence(entropy, spawn_key + (i,)))``
(:func:`~rotorfdi_bench.episodes.sampling.component_generator`). Building each
SeedSequence and its PCG64 state one by one costs about 13 us per generator
(four or five per episode), mostly wrapper overhead around a few dozen 32-bit
hash steps. :func:`component_generators_of` computes the same hash (numpy's
``SeedSequence``: the pool mixing of its entropy words and ``generate_state(4,
uint64)``) for all children of a batch as uint32 array operations, one column
per child (the hash constants do not depend on the data, so every child of one
entropy length runs the same sequence of steps), and hands each PCG64 its
precomputed state through :class:`PrecomputedSeedSequence`. Every generator's
state equals the one numpy builds (``tests/test_episode_seeding.py``); anything
outside the hashed form (non-integer entropy, another pool size) takes numpy's
own path. Because this re-states numpy's algorithm, each process checks it once
against the installed numpy (:func:`hash_agrees_with_numpy`: roots of 1, 2 and 5
entropy words with spawn keys) and uses numpy's own path for every generator if
they ever differ (e.g. a future numpy with another SeedSequence).
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.random.bit_generator import ISpawnableSeedSequence

__all__ = ["PrecomputedSeedSequence", "component_generators_of", "hash_agrees_with_numpy"]

# numpy's SeedSequence constants (numpy/random/bit_generator.pyx)
_INIT_A = 0x43B0D7E5
_MULT_A = 0x931E8875
_INIT_B = 0x8B51F9DD
_MULT_B = 0x58F38DED
_MIX_MULT_L = np.uint32(0xCA01F9DD)
_MIX_MULT_R = np.uint32(0x4973F715)
_MASK32 = 0xFFFFFFFF
_POOL_SIZE = 4
_SHIFT = np.uint32(16)


class PrecomputedSeedSequence(ISpawnableSeedSequence):
    """``SeedSequence(entropy, spawn_key=spawn_key)`` whose PCG64 state is already known.

    ``generate_state(4, np.uint64)`` (what PCG64 asks for) returns ``state``; any other
    request, and :meth:`spawn`, go to the real SeedSequence, built on first use.
    """

    def __init__(self, entropy: int, spawn_key: tuple, state: np.ndarray):
        self.entropy = entropy
        self.spawn_key = tuple(spawn_key)
        self.pool_size = _POOL_SIZE
        self._state = state
        self._real = None

    def _sequence(self) -> np.random.SeedSequence:
        if self._real is None:
            self._real = np.random.SeedSequence(self.entropy, spawn_key=self.spawn_key,
                                                pool_size=self.pool_size)
        return self._real

    @property
    def n_children_spawned(self) -> int:
        """Children spawned so far (0 until :meth:`spawn` builds the real SeedSequence)."""
        return 0 if self._real is None else self._real.n_children_spawned

    def generate_state(self, n_words, dtype=np.uint32):
        """The SeedSequence's state words: the precomputed ones for ``(4, np.uint64)``
        (a copy), else those of the real SeedSequence."""
        if int(n_words) == 4 and np.dtype(dtype) == np.dtype(np.uint64):
            return self._state.copy()
        return self._sequence().generate_state(n_words, dtype)

    def spawn(self, n_children):
        """``n_children`` child SeedSequences, spawned by the real SeedSequence (so that
        their keys and the spawn counter are numpy's own)."""
        return self._sequence().spawn(n_children)

    def __repr__(self) -> str:
        return f"PrecomputedSeedSequence(entropy={self.entropy!r}, spawn_key={self.spawn_key!r})"


def _words(value: int) -> list[int]:
    """numpy's uint32 words of a non-negative int (least significant first; 0 -> [0])."""
    out = [value & _MASK32]
    value >>= 32
    while value:
        out.append(value & _MASK32)
        value >>= 32
    return out


def _hashable(seq) -> bool:
    """Whether ``seq`` is a SeedSequence this module hashes (int entropy and key, pool 4)."""
    return (
        isinstance(seq, np.random.SeedSequence)
        and seq.pool_size == _POOL_SIZE
        and not seq.n_children_spawned
        and isinstance(seq.entropy, int) and seq.entropy >= 0
        and all(isinstance(k, int) and k >= 0 for k in seq.spawn_key)
    )


def _hash_constants(n: int, init: int, mult: int) -> tuple:
    """The first ``n`` hash constants of a SeedSequence step: ``(c_i, c_{i+1})`` pairs as
    uint32 scalars (``c_0 = init``, ``c_{i+1} = c_i mult mod 2^32``)."""
    out, c = [], init
    for _ in range(n):
        nxt = (c * mult) & _MASK32
        out.append((np.uint32(c), np.uint32(nxt)))
        c = nxt
    return tuple(out)


_HASH_A = _hash_constants(64, _INIT_A, _MULT_A)  # 4 L steps: entropy of up to 16 words
_HASH_B = _hash_constants(8, _INIT_B, _MULT_B)


def _states(entropy_words: np.ndarray) -> np.ndarray:
    """PCG64 seeds ``generate_state(4, uint64)`` (C, 4) of the SeedSequences whose
    assembled entropy words (run entropy padded to the pool, then the spawn key) are the
    rows of ``entropy_words`` (C, L) uint32."""
    E = np.ascontiguousarray(entropy_words.T)  # (L, C): one row per word, one column per child
    L, C = E.shape
    steps = iter(_HASH_A)

    def hashmix(v):  # v ^ c, times the next constant, then the xor-shift
        c, nxt = next(steps)
        v = v ^ c
        v *= nxt
        v ^= v >> _SHIFT
        return v

    def mix(x, y):
        r = _MIX_MULT_L * x
        r -= _MIX_MULT_R * y
        r ^= r >> _SHIFT
        return r

    zero = np.zeros(C, dtype=np.uint32)
    pool = [hashmix(E[i] if i < L else zero) for i in range(_POOL_SIZE)]
    for src in range(_POOL_SIZE):
        for dst in range(_POOL_SIZE):
            if src != dst:
                pool[dst] = mix(pool[dst], hashmix(pool[src]))
    for src in range(_POOL_SIZE, L):
        for dst in range(_POOL_SIZE):
            pool[dst] = mix(pool[dst], hashmix(E[src]))
    out = np.empty((C, 8), dtype=np.uint32)
    for i, (c, nxt) in enumerate(_HASH_B):
        d = pool[i % _POOL_SIZE] ^ c
        d *= nxt
        d ^= d >> _SHIFT
        out[:, i] = d
    # little-endian word pairs, as generate_state's view('<u8')
    return out.astype("<u4").view("<u8").astype(np.uint64)


#: Roots of the self-check: entropy of 1, 2 and 5 words, spawn keys of 1-3 entries.
_PROBE_ROOTS = ((12345, (7,)), (2**40 + 3, (1, 0)), (2**150 + 2**97 + 11, (3, 2**33, 5)))


def _root_words(entropy: int, spawn_key) -> list[int]:
    """The uint32 words numpy mixes for a child of ``SeedSequence(entropy, spawn_key)``,
    without the child's own index: the entropy's words padded to the pool size (a
    child has a spawn key), then the words of each key entry."""
    run = _words(entropy)
    run += [0] * (_POOL_SIZE - len(run))
    return run + [w for k in spawn_key for w in _words(k)]


@functools.cache
def hash_agrees_with_numpy() -> bool:
    """Whether :func:`_states` gives the installed numpy's PCG64 seeds for the probe roots
    and children 0-4 (computed once per process, about 0.1 ms)."""
    try:
        for entropy, key in _PROBE_ROOTS:
            words = _root_words(entropy, key)
            got = _states(np.array([words + _words(i) for i in range(5)], dtype=np.uint32))
            for i in range(5):
                ref = np.random.SeedSequence(entropy, spawn_key=(*key, i)).generate_state(
                    4, np.uint64)
                if not np.array_equal(got[i], ref):
                    return False
    except Exception:  # any failure of the re-stated hash: numpy's own path
        return False
    return True


def component_generators_of(seed_seqs, indices) -> list[list[np.random.Generator | None]]:
    """Generators ``component_generator(seq, i)`` for each root ``seq`` of ``seed_seqs`` and
    each ``i`` of ``indices``, as ``[[gen(seq, i) for i in indices] for seq in seed_seqs]``.

    The same states as numpy's SeedSequence (module docstring); a root outside the
    hashed form gets numpy's own children.
    """
    from .sampling import component_generator  # sampling imports nothing from here

    indices = [int(i) for i in indices]
    out: list[list] = [[None] * len(indices) for _ in seed_seqs]
    groups: dict[int, list[tuple[int, list[int]]]] = {}  # by entropy length
    fast = hash_agrees_with_numpy()
    for r, seq in enumerate(seed_seqs):
        if not (fast and _hashable(seq)):
            out[r] = [component_generator(seq, i) for i in indices]
            continue
        words = _root_words(seq.entropy, seq.spawn_key)
        if len(words) + 1 > len(_HASH_A) // _POOL_SIZE:  # longer than the table: numpy's
            out[r] = [component_generator(seq, i) for i in indices]
            continue
        groups.setdefault(len(words) + 1, []).append((r, words))
    for members in groups.values():
        rows = [words + _words(i) for _, words in members for i in indices]
        if any(len(w) != len(rows[0]) for w in rows):  # an index of two words: one by one
            for r, _ in members:
                out[r] = [component_generator(seed_seqs[r], i) for i in indices]
            continue
        states = _states(np.array(rows, dtype=np.uint32))
        for j, (r, _) in enumerate(members):
            seq = seed_seqs[r]
            for c, i in enumerate(indices):
                child = PrecomputedSeedSequence(seq.entropy, (*seq.spawn_key, i),
                                                states[j * len(indices) + c])
                out[r][c] = np.random.Generator(np.random.PCG64(child))
    return out
