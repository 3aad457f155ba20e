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

import math

import numpy as np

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
    L: int,
    out: np.ndarray | None = None,
    work: dict | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Outputs y_l = Cz Phi^l z0 (l < L) and z_L = Phi^L z0 for a stack of N systems.

    ``Phi`` (N, m, m), ``Cz`` (ny, m), ``z0`` (N, m) -> ``Y`` (N, L, ny), ``z_L`` (N, m).
    No per-sample loop: with K a power of two, ``Obs[l] = Cz Phi^l`` (l < K) and
    ``Z[j] = (Phi^K)^j z0`` are built by doubling, and ``y[jK + l] = Obs[l] Z[j]``
    is one matrix product per system. A single system is a stack of one, so
    batched and one-by-one results are identical.

    ``out`` (C-contiguous, N (ceil(L / K) K) ny values, see :func:`_padded_length`)
    receives the products (``Y`` is then a view of it); ``work`` is a dict of doubling
    buffers reused between calls (fewer fresh pages). Neither changes the arithmetic.
    """
    N, m, _ = Phi.shape
    ny = Cz.shape[0]
    K = _block_length(L, ny)
    # the doubling fills preallocated buffers (no regrown concatenations); every product
    # has the shape it always had, so the BLAS results (which depend on the shapes) and
    # hence the samples are unchanged
    Obs = _buffer(work, "obs", (N, K, ny, m))
    Obs[:, 0] = Cz
    powers = [Phi]  # Phi^(2^i), reused for z_L below
    P = Phi
    s = 1
    while s < K:  # Obs[:, l] = Cz Phi^l, P = Phi^s
        np.matmul(Obs[:, :s], P[:, None], out=Obs[:, s : 2 * s])
        P = P @ P
        powers.append(P)
        s *= 2
    nb = -(-L // K)
    Z = _buffer(work, "z", (N, 1 << max(0, (nb - 1).bit_length()), m))
    Z[:, 0] = z0
    Q = P  # Phi^K
    s = 1
    while s < nb:  # Z[:, j] = (Phi^K)^j z0
        np.matmul(Z[:, :s], np.swapaxes(Q, 1, 2), out=Z[:, s : 2 * s])
        s *= 2
        if s < nb:
            Q = Q @ Q
    Z = Z[:, :nb]
    Ot = np.swapaxes(Obs.reshape(N, K * ny, m), 1, 2)  # (N, m, K ny)
    if out is None:
        out = _buffer(None, "y", (N, nb, K * ny))
    np.matmul(Z, Ot, out=out.reshape(N, nb, K * ny))
    Y = out.reshape(N, nb * K, ny)[:, :L]
    rem = L - (nb - 1) * K
    zL = (_power(powers, rem) @ Z[:, -1, :, None])[..., 0]
    return Y, zL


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


def _pieces(n_samples: int, timing: FaultTiming, has_bearing: bool, stages: int) -> list[tuple]:
    """Constant-matrix pieces: (start, stop, r_start, rho_per_s_factor, bearing_level)."""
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
    return [b for b in bounds if b[0] < b[1]]


def _piece_params(system: TruthSystem, timing: FaultTiming, kind, h: float) -> tuple[float, float]:
    """(rho, bearing level) of one constant-matrix piece."""
    rho = 1.0 / (timing.ramp_samples * h) if kind == "ramp" else 0.0
    b_level = 0.0
    if system.dA_fault is not None:
        b_level = kind[1] if isinstance(kind, tuple) else (0.0 if kind == "pre" else 1.0)
    return rho, b_level


def exact_signature(system: TruthSystem, n_samples: int, timing: FaultTiming, stages: int) -> tuple:
    """Episodes with equal signatures are simulated as one stack."""
    pieces = _pieces(n_samples, timing, system.dA_fault is not None, stages)
    return (
        tuple((a, b) for a, b, _ in pieces),
        system.n_states,
        system.n_outputs,
        system.E_fault is not None,
        system.C.tobytes() if system.C.size < 4096 else id(system.C),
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
    cache-sized); the outputs of all episodes are views of one array and the doubling
    buffers are reused from stack to stack (one allocation instead of one per stack and
    piece: fewer first-touch page faults). Returns ``(y, x_final)`` per episode.
    """
    N = len(items)
    sys0 = items[0][0]
    n = sys0.n_states
    ny = sys0.n_outputs
    m = n + (4 if sys0.E_fault is not None else 2)
    Cz = np.zeros((ny, m))
    Cz[:, :n] = sys0.C
    piece_lists = [
        _pieces(n_samples, it[2], it[0].dA_fault is not None, bearing_ramp_stages) for it in items
    ]
    bounds = [b[:2] for b in piece_lists[0]]
    one_piece = len(bounds) == 1
    if one_piece:  # the products land in the outputs directly (no copy)
        products = np.empty((N, _padded_length(n_samples, ny), ny))
        ys = products[:, :n_samples]
    else:
        ys = np.empty((N, n_samples, ny))
    x_final = np.empty((N, n))
    # constant speed: Omega is read once per episode
    omegas = [float(it[1].evaluate(np.array([0.0]))[1][0]) for it in items]
    work: dict = {}
    for c in range(0, N, stack):
        chunk = range(c, min(c + stack, N))
        X = np.stack([items[i][3] for i in chunk])
        for p, (start, stop) in enumerate(bounds):
            Phis, Z0 = _piece_matrices(items, chunk, piece_lists, p, omegas, X, h, m, cache)
            if one_piece:
                _, ZL = _lifted(
                    Phis, Cz, Z0, stop - start, out=products[c : c + len(chunk)], work=work
                )
            else:
                buf = _buffer(work, "y", (len(chunk), _padded_length(stop - start, ny), ny))
                Y, ZL = _lifted(Phis, Cz, Z0, stop - start, out=buf, work=work)
                ys[c : c + len(chunk), start:stop] = Y
            X = ZL[:, :n]
        x_final[c : c + len(chunk)] = X
    return [(ys[i], x_final[i]) for i in range(N)]


def _piece_matrices(items, chunk, piece_lists, p, omegas, X, h, m, cache):
    """Transition matrices (len(chunk), m, m) and start states of piece ``p`` of a stack."""
    n = X.shape[1]
    t_start = piece_lists[chunk[0]][p][0] * h
    Phis = np.empty((len(chunk), m, m))
    Z0 = np.zeros((len(chunk), m))
    missing: dict[tuple, list[int]] = {}  # discretisations to compute, by cache key
    for k, i in enumerate(chunk):
        system, profile, timing, _ = items[i]
        rho, b_level = _piece_params(system, timing, piece_lists[i][p][2], h)
        key = (system.key(), omegas[i], rho, b_level, h)
        Phi = None if cache is None else cache.get(key)
        if Phi is not None:
            Phis[k] = Phi
        else:
            missing.setdefault(key, []).append(k)
        phi = float(profile.evaluate(np.array([t_start]))[0][0])
        Z0[k, :n] = X[k]
        Z0[k, n : n + 2] = (math.cos(phi), math.sin(phi))
        if system.E_fault is not None:
            r_start = float(timing.level(np.array([t_start]), h)[0])
            Z0[k, n + 2 : n + 4] = r_start * Z0[k, n : n + 2]
    if missing:
        # one expm call for all new discretisations of the piece (each balanced alone)
        Ms = np.empty((len(missing), m, m))
        for j, (key, ks) in enumerate(missing.items()):
            system, _, timing, _ = items[chunk[ks[0]]]
            omega, rho, b_level = key[1], key[2], key[3]
            A = system.A0 + omega * system.Ag
            if b_level:
                A = A + b_level * system.dA_fault
            Ms[j] = h * _augmented(A, omega, system.E_unbalance, system.E_fault, rho)
        for (key, ks), Phi in zip(missing.items(), expm_balanced_each(Ms), strict=True):
            Phis[ks] = Phi
            if cache is not None:
                cache[key] = Phi
    return Phis, Z0
