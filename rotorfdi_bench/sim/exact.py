"""Exact simulation at constant speed (path ``"exact"`` of :func:`~.integrators.simulate`).

The unbalance oscillator is appended to the state, ``z = [x, cos phi,
sin phi, r cos phi, r sin phi]``. With Omega constant and r(t) affine on
each piece (abrupt: constant; incipient ramp: slope rho = 1/ramp_s),
``z' = M z`` with the constant matrix

.. math::

    M = \\begin{bmatrix} A & \\Omega^2 E_D & \\Omega^2 E_F \\\\
                         0 & \\Omega J & 0 \\\\ 0 & \\rho I & \\Omega J \\end{bmatrix},
    \\quad J = \\begin{bmatrix} 0 & -1 \\\\ 1 & 0 \\end{bmatrix},

so one matrix exponential ``expm(h M)`` propagates the sinusoidal (and
ramped sinusoidal) forcing exactly. The samples of a piece are computed
without a per-sample Python loop ("lifted" recursion): with block length
K, ``y[jK + l] = (C Phi^l) (Phi^K)^j z_0``, both power sequences built by
doubling, the outputs one matrix product. An incipient bearing fault
(which changes A itself) is applied as a staircase of
``bearing_ramp_stages`` equal steps of the stiffness loss.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .profiles import ConstantSpeed
from .system import FaultTiming, TruthSystem, expm_balanced_each

__all__ = ["exact_signature", "simulate_exact_group"]

_J = np.array([[0.0, -1.0], [1.0, 0.0]])


def _augmented(
    A: np.ndarray, omega: float, E_D: np.ndarray, E_F: np.ndarray | None, rho: float
) -> np.ndarray:
    n = A.shape[0]
    m = n + (4 if E_F is not None else 2)
    M = np.zeros((m, m))
    M[:n, :n] = A
    M[:n, n : n + 2] = omega**2 * E_D
    M[n : n + 2, n : n + 2] = omega * _J
    if E_F is not None:
        M[:n, n + 2 : n + 4] = omega**2 * E_F
        M[n + 2 : n + 4, n : n + 2] = rho * np.eye(2)
        M[n + 2 : n + 4, n + 2 : n + 4] = omega * _J
    return M


def _block_length(n_samples: int, n_outputs: int) -> int:
    k = max(1.0, math.sqrt(n_samples / max(n_outputs, 1)))
    return int(2 ** max(0, round(math.log2(k))))


def _lifted(
    Phi: np.ndarray,
    Cz: np.ndarray,
    z0: np.ndarray,
    L,
    out=None,
    work: dict | None = None,
    same_as_last: bool = False,
):
    """Outputs y_l = Cz Phi^l z0 (l < L) and z_L = Phi^L z0 for a stack of N systems.

    ``Phi`` (N, m, m), ``Cz`` (ny, m) or one per system (N, ny, m), ``z0`` (N, m) -> ``Y``
    (N, L, ny), ``z_L`` (N, m).
    No per-sample loop: with K a power of two, ``Obs[l] = Cz Phi^l`` (l < K) and
    ``Z[j] = (Phi^K)^j z0`` are built by doubling, and ``y[jK + l] = Obs[l] Z[j]``
    is one matrix product per system. A single system is a stack of one, so
    batched and one-by-one results are identical.

    ``L`` may also be one length per system (N,), all with the same block length K
    (:func:`_block_length`): the doubling then runs for the longest, and each system's
    rows are those it computes alone (whole tiles of rows, :func:`_row_blocks_exact`),
    its output product and z_L its own; ``Y`` is then a list of the systems' outputs.

    ``out`` ((N, R, ny) with R >= ceil(L / K) K, see :func:`_padded_length`; each system's
    rows contiguous; or a list of N such (R_i, ny) arrays) receives the products in its
    first rows (``Y`` is then a view of it);
    ``work`` is a dict of doubling buffers reused between calls (fewer fresh pages).
    ``same_as_last``: ``Phi`` and ``Cz`` hold the values of the previous call with this
    ``work`` (the next constant-matrix piece of the same episodes): its ``Obs[l]`` and
    powers of Phi (those of the ``Z`` doubling included) are reused (a prefix, or the
    doubling continued where it stopped: the same products). None of these changes the
    arithmetic.
    """
    N, m, _ = Phi.shape
    ny = Cz.shape[-2]
    Ls = [int(L)] * N if np.ndim(L) == 0 else [int(v) for v in L]
    K = _block_length(Ls[0], ny)
    if any(_block_length(v, ny) != K for v in Ls):
        raise ValueError("_lifted: the lengths of one call must have the same block length")
    flat, trim = _row_blocks_exact(m, ny)
    # the doubling fills preallocated buffers (no regrown concatenations); every product
    # has the shape it always had, or one that gives the same bits (_row_blocks_exact),
    # so the samples are unchanged
    last = work.get("last") if (same_as_last and work is not None) else None
    if last is not None and last[0] >= K:  # a prefix of the last call's
        Obs = last[1][:, :K]
        powers = last[2]
        s = K
    else:
        Obs = _buffer(work, "obs", (N, K, ny, m))
        if last is not None:  # continue the last call's doubling
            s = last[0]
            Obs[:, :s] = last[1][:, :s]
            powers = list(last[2])
        else:
            Obs[:, 0] = Cz
            powers = [Phi]  # Phi^(2^i), reused for the Z doubling and z_L below
            s = 1
    while s < K:  # Obs[:, l] = Cz Phi^l, P = Phi^s
        P = _square_to(powers, s.bit_length() - 1)
        if flat:  # the s blocks as one (s ny, m) x (m, m) product per system
            Of = Obs.reshape(N, K * ny, m)
            np.matmul(Of[:, : s * ny], P, out=Of[:, s * ny : 2 * s * ny])
        else:
            np.matmul(Obs[:, :s], P[:, None], out=Obs[:, s : 2 * s])
        s *= 2
    log_K = K.bit_length() - 1
    _square_to(powers, log_K)  # Phi^K (z_L's powers below it are there already)
    if work is not None and (last is None or last[0] < K):
        work["last"] = (K, Obs, powers)
    nbs = [-(-v // K) for v in Ls]
    nb = max(nbs)
    Z = _buffer(work, "z", (N, 1 << max(0, (nb - 1).bit_length()), m))
    Z[:, 0] = z0
    s, j = 1, 0
    while s < nb:  # Z[:, j] = (Phi^K)^j z0, with Q = Phi^(K s) = powers[log_K + log2 s]
        Q = _square_to(powers, log_K + j)
        # the last step needs nb - s of its s rows: a multiple of _TILE rows of them
        k = min(s, -(-(nb - s) // _TILE) * _TILE) if trim else s
        np.matmul(Z[:, :k], np.swapaxes(Q, 1, 2), out=Z[:, s : s + k])
        s *= 2
        j += 1
    return _lifted_outputs(Z, Obs, powers, Ls, nbs, out)


def _lifted_outputs(Z, Obs, powers, Ls, nbs, out):
    """:func:`_lifted`'s outputs ``y[jK + l] = Obs[l] Z[j]`` (into ``out``) and z_L, from its
    doublings (``Obs`` (N, K, ny, m), ``Z`` (N, >= max nbs, m), ``powers`` up to Phi^K)."""
    N, K, ny, m = Obs.shape
    log_K = K.bit_length() - 1
    nb = max(nbs)
    Ot = np.swapaxes(Obs.reshape(N, K * ny, m), 1, 2)  # (N, m, K ny)
    if out is None:
        out = _buffer(None, "y", (N, nb * K, ny))
    if isinstance(out, np.ndarray) and len(set(nbs)) == 1:
        prod = out[:, : nb * K]
        blocks = prod.view()
        blocks.shape = (N, nb, K * ny)  # raises unless a view (the products land in out)
        np.matmul(Z[:, :nb], Ot, out=blocks)
        Y = prod[:, : Ls[0]]
    else:  # one product per system, of its own rows (the same as alone)
        Y = []
        for i in range(N):
            prod = out[i][: nbs[i] * K]
            blocks = prod.view()
            blocks.shape = (nbs[i], K * ny)
            np.matmul(Z[i, : nbs[i]], Ot[i], out=blocks)
            Y.append(prod[: Ls[i]])
    rems = [v - (b - 1) * K for v, b in zip(Ls, nbs, strict=True)]
    if len(set(rems)) == 1 and len(set(nbs)) == 1:
        zL = (_power(powers, rems[0]) @ Z[:, nb - 1, :, None])[..., 0]
    else:  # each system's power of its own remainder (stacks of one: the same products)
        zL = np.empty((N, m))
        for i in range(N):
            own = [P[i : i + 1] for P in powers[: log_K + 1]]
            zL[i] = (_power(own, rems[i]) @ Z[i : i + 1, nbs[i] - 1, :, None])[0, :, 0]
    return Y, zL


def _square_to(powers: list[np.ndarray], i: int) -> np.ndarray:
    """``powers[i]`` of the squarings ``powers[j + 1] = powers[j] @ powers[j]``, computed
    (and kept in the list) where missing."""
    while len(powers) <= i:
        powers.append(powers[-1] @ powers[-1])
    return powers[i]


#: Rows of the tiles of the BLAS matrix products (OpenBLAS's Haswell/Zen dgemm: 8 columns
#: of its column-major view): whole tiles of rows are computed alike in any product.
_TILE = 8
_EXACT_PROBES: dict[tuple[int, int], bool] = {}


def _row_blocks_exact(m: int, ny: int) -> tuple[bool, bool]:
    """Whether two short cuts of :func:`_lifted`'s doubling give the same bits as the
    products it always computed, on this BLAS, for state size ``m`` and ``ny`` outputs.

    ``(flat, trim)``: ``flat``, the s observability blocks (ny rows each) as one product
    of s ny rows (ny a multiple of ``_TILE``); ``trim``, only the rows up to the first
    ``_TILE`` boundary past ``nb`` in the last Z step. A BLAS computes an element from the
    same operations in any product where it lies in a whole tile of rows; that is checked
    once per (m, ny) on random data with both forms (the order of the operations does not
    depend on the values), and a short cut is used only where every probe agrees bit for bit.
    """
    key = (m, ny)
    ok = _EXACT_PROBES.get(key)
    if ok is None:
        rng = np.random.default_rng(0)
        P = rng.standard_normal((2, m, m))
        flat = ny % _TILE == 0
        for s in (1, 2, 4) if flat else ():
            Ob = rng.standard_normal((2, 2 * s, ny, m))
            flat = flat and np.array_equal(
                (Ob @ P[:, None]).reshape(2, -1, m), Ob.reshape(2, -1, m) @ P)
        Zr = rng.standard_normal((2, 64, m))
        Qt = np.swapaxes(P, 1, 2)
        full = Zr @ Qt
        trim = all(np.array_equal(full[:, :k], Zr[:, :k] @ Qt) for k in (8, 16, 40))
        _EXACT_PROBES[key] = ok = (bool(flat), bool(trim))
    return ok


def _padded_length(L: int, ny: int) -> int:
    """Rows ceil(L / K) K of the products :func:`_lifted` computes for L samples."""
    K = _block_length(L, ny)
    return -(-L // K) * K


def _buffer(work: dict | None, name: str, shape: tuple) -> np.ndarray:
    """An uninitialised array of ``shape``, from ``work`` when it holds one large enough."""
    if work is None:
        return np.empty(shape)
    key = (name, shape[1:])
    buf = work.get(key)
    if buf is None or buf.shape[0] < shape[0]:
        buf = work[key] = np.empty(shape)
    return buf[: shape[0]]


def _power(powers: list[np.ndarray], k: int) -> np.ndarray:
    """``numpy.linalg.matrix_power(powers[0], k)`` (1 <= k <= 2^(len(powers) - 1)), bit for bit.

    ``powers[i] = powers[i-1] @ powers[i-1]`` are the squarings that matrix_power would
    compute; the products are taken in its order (its short cuts for k = 2, 3 included),
    so the result is the same bit for bit, without repeating the squarings.
    """
    if k == 1:
        return powers[0]
    if k == 2:
        return powers[1]
    if k == 3:
        return powers[1] @ powers[0]
    result = None
    i = 0
    while k:
        k, bit = divmod(k, 2)
        if bit:
            result = powers[i] if result is None else result @ powers[i]
        i += 1
    return result


@functools.lru_cache(maxsize=4096)
def _pieces(n_samples: int, timing: FaultTiming, has_bearing: bool, stages: int) -> tuple:
    """Constant-matrix pieces ``(start, stop, kind)`` (a tuple: memoised, since a batch's
    episodes mostly share their timing; FaultTiming is a frozen dataclass of ints)."""
    on = timing.onset_index
    R = timing.ramp_samples
    bounds = [(0, min(on, n_samples), "pre")]
    if on < n_samples:
        if R == 0:
            bounds.append((on, n_samples, "full"))
        else:
            end = min(on + R, n_samples)
            if has_bearing:
                st = max(1, min(stages, R))
                edges = [on + (R * j) // st for j in range(st + 1)]
                for j in range(st):
                    a, b = edges[j], min(edges[j + 1], n_samples)
                    if a < b:
                        bounds.append((a, b, ("stage", (j + 0.5) / st)))
            else:
                bounds.append((on, end, "ramp"))
            if on + R < n_samples:
                bounds.append((on + R, n_samples, "full"))
    return tuple(b for b in bounds if b[0] < b[1])


def _piece_params(system: TruthSystem, timing: FaultTiming, kind, h: float) -> tuple[float, float]:
    """(rho, bearing level) of one constant-matrix piece."""
    rho = 1.0 / (timing.ramp_samples * h) if kind == "ramp" else 0.0
    b_level = 0.0
    if system.dA_fault is not None:
        b_level = kind[1] if isinstance(kind, tuple) else (0.0 if kind == "pre" else 1.0)
    return rho, b_level


def exact_signature(system: TruthSystem, n_samples: int, timing: FaultTiming, stages: int) -> tuple:
    """Episodes with equal signatures are simulated as one stack (each system with its own
    matrices, C included: a stack only shares the loop over its systems): the block
    length of :func:`_lifted` per constant-matrix piece (the pieces themselves may start
    and end at other samples, e.g. faults with other onsets) and the state and output
    sizes."""
    ny = system.n_outputs
    pieces = _pieces(n_samples, timing, system.dA_fault is not None, stages)
    return (
        tuple(_block_length(b - a, ny) for a, b, _ in pieces),
        system.n_states,
        ny,
        system.E_fault is not None,
    )


def simulate_exact_group(
    items: list[tuple],
    n_samples: int,
    h: float,
    bearing_ramp_stages: int,
    cache: dict | None,
    stack: int = 16,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Exact path for episodes ``(system, profile, timing, x0)`` with one signature.

    The episodes are propagated in stacks of at most ``stack`` (the working set stays
    cache-sized), piece by piece (one :func:`_lifted` call per piece of a stack, whose
    episodes' pieces may start at different samples); the outputs of all episodes are
    views of one array and the doubling buffers are reused from stack to stack (one
    allocation instead of one per stack and piece: fewer first-touch page faults). Each
    episode's samples are those it gets alone. Returns ``(y, x_final)`` per episode.
    """
    N = len(items)
    sys0 = items[0][0]
    n = sys0.n_states
    ny = sys0.n_outputs
    m = n + (4 if sys0.E_fault is not None else 2)
    # one output matrix for the stack where the systems share C (e.g. one truth model at
    # many speeds), else one per system (each episode's own truth model): the same numbers
    shared_C = all(it[0].C is sys0.C or np.array_equal(it[0].C, sys0.C) for it in items)
    if shared_C:
        Cz = np.zeros((ny, m))
        Cz[:, :n] = sys0.C
    else:
        Cz_all = np.zeros((N, ny, m))
        for i, it in enumerate(items):
            Cz_all[i, :, :n] = it[0].C
    piece_lists = [
        _pieces(n_samples, it[2], it[0].dA_fault is not None, bearing_ramp_stages) for it in items
    ]
    # every piece's products land in the outputs directly (no copy): a piece's padding rows
    # fall on the next piece's rows (computed afterwards) or on rows past n_samples
    end = max(a + _padded_length(b - a, ny) for pieces in piece_lists for a, b, _ in pieces)
    ys = np.empty((N, end, ny))[:, :n_samples]
    x_final = np.empty((N, n))
    # constant speed: Omega is read once per episode
    omegas = [_speed_of(it[1]) for it in items]
    work: dict = {}
    for c in range(0, N, stack):
        chunk = range(c, min(c + stack, N))
        X = np.stack([items[i][3] for i in chunk])
        if not shared_C:
            Cz = Cz_all[c : c + len(chunk)]
        keys = None
        for p in range(len(piece_lists[c])):
            Phis, Z0, new_keys = _piece_matrices(items, chunk, piece_lists, p, omegas, X, h, m,
                                                 cache)
            # the same matrices as the last piece (e.g. before and after an abrupt fault)
            same = p > 0 and new_keys == keys
            keys = new_keys
            spans = [piece_lists[i][p][:2] for i in chunk]
            if len(set(spans)) == 1:
                out = ys.base[c : c + len(chunk), spans[0][0]:]
            else:  # each episode's rows from its own piece start
                out = [ys.base[i, a:] for i, (a, _) in zip(chunk, spans, strict=True)]
            _, ZL = _lifted(Phis, Cz, Z0, [b - a for a, b in spans], out=out, work=work,
                            same_as_last=same)
            X = ZL[:, :n]
        x_final[c : c + len(chunk)] = X
    return [(ys[i], x_final[i]) for i in range(N)]


def _speed_of(profile) -> float:
    """Omega of a constant-speed profile (``evaluate`` at t = 0; ConstantSpeed read directly)."""
    if type(profile) is ConstantSpeed:
        return float(profile.omega_rad_s)
    return float(profile.evaluate(np.array([0.0]))[1][0])


def _angle_at(profile, t_s: float) -> float:
    """phi(t_s) as ``profile.evaluate`` gives it (ConstantSpeed: phase + Omega t, the same
    two float64 operations on a scalar)."""
    if type(profile) is ConstantSpeed:
        return float(profile.phase_rad + profile.omega_rad_s * float(t_s))
    return float(profile.evaluate(np.array([t_s]))[0][0])


def _piece_matrices(items, chunk, piece_lists, p, omegas, X, h, m, cache):
    """Transition matrices (len(chunk), m, m), start states and the matrices' cache keys
    of piece ``p`` of a stack."""
    n = X.shape[1]
    Phis = np.empty((len(chunk), m, m))
    Z0 = np.zeros((len(chunk), m))
    missing: dict[tuple, list[int]] = {}  # discretisations to compute, by cache key
    keys = []
    system_keys: dict[int, tuple] = {}  # system.key() once per system object of the stack
    for k, i in enumerate(chunk):
        system, profile, timing, _ = items[i]
        t_start = piece_lists[i][p][0] * h
        rho, b_level = _piece_params(system, timing, piece_lists[i][p][2], h)
        skey = system_keys.get(id(system))
        if skey is None:
            skey = system_keys[id(system)] = system.key()
        key = (skey, omegas[i], rho, b_level, h)
        keys.append(key)
        Phi = None if cache is None else cache.get(key)
        if Phi is not None:
            Phis[k] = Phi
        else:
            missing.setdefault(key, []).append(k)
        phi = _angle_at(profile, t_start)
        Z0[k, :n] = X[k]
        Z0[k, n : n + 2] = (math.cos(phi), math.sin(phi))
        if system.E_fault is not None:
            r_start = timing.level_at(t_start, h)
            Z0[k, n + 2 : n + 4] = r_start * Z0[k, n : n + 2]
    if missing:
        # one expm call for all new discretisations of the piece (each balanced alone)
        Ms = np.empty((len(missing), m, m))
        plain: list[int] = []  # the new matrices without a bearing fault
        for j, (key, ks) in enumerate(missing.items()):
            system, _, timing, _ = items[chunk[ks[0]]]
            omega, rho, b_level = key[1], key[2], key[3]
            if not b_level:
                plain.append(j)
                continue
            A = system.A0 + omega * system.Ag
            A = A + b_level * system.dA_fault
            Ms[j] = h * _augmented(A, omega, system.E_unbalance, system.E_fault, rho)
        if plain:
            new_keys = list(missing)  # not ``keys``: that is the per-episode list returned
            systems = [items[chunk[missing[new_keys[j]][0]]][0] for j in plain]
            params = [(new_keys[j][1], new_keys[j][2]) for j in plain]
            Ms[plain] = _augmented_stack(systems, params, h)
        for (key, ks), Phi in zip(missing.items(), expm_balanced_each(Ms), strict=True):
            Phis[ks] = Phi
            if cache is not None:
                cache[key] = Phi
    return Phis, Z0, keys


def _augmented_stack(systems, params: list[tuple[float, float]], h: float):
    """``h _augmented(A0 + omega Ag, omega, E_D, E_F, rho)`` for each ``(omega, rho)`` of
    ``params`` and its system (``systems``: one per entry, or one for all), as one stack:
    the same elementwise operations, so the same bits."""
    if isinstance(systems, TruthSystem) or all(x is systems[0] for x in systems):
        system = systems if isinstance(systems, TruthSystem) else systems[0]
        A0, Ag, E_D, E_F = system.A0, system.Ag, system.E_unbalance, system.E_fault
    else:  # the systems' matrices as stacks (E_F of all or none: one stack signature)
        A0, Ag, E_D = (np.stack([getattr(x, a) for x in systems])
                       for a in ("A0", "Ag", "E_unbalance"))
        E_F = None if systems[0].E_fault is None else np.stack([x.E_fault for x in systems])
    n = A0.shape[-1]
    m = n + (4 if E_F is not None else 2)
    k = len(params)
    omegas = np.array([p[0] for p in params], dtype=float)
    w2 = np.array([p[0] ** 2 for p in params], dtype=float)[:, None, None]
    w = omegas[:, None, None]
    M = np.zeros((k, m, m))
    M[:, :n, :n] = A0 + w * Ag
    M[:, :n, n : n + 2] = w2 * E_D
    M[:, n : n + 2, n : n + 2] = w * _J
    if E_F is not None:
        M[:, :n, n + 2 : n + 4] = w2 * E_F
        rhos = np.array([p[1] for p in params], dtype=float)[:, None, None]
        M[:, n + 2 : n + 4, n : n + 2] = rhos * np.eye(2)
        M[:, n + 2 : n + 4, n + 2 : n + 4] = w * _J
    M *= h
    return M
