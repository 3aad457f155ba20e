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

from .system import FaultTiming, TruthSystem, expm_balanced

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
    Phi: np.ndarray, Cz: np.ndarray, z0: np.ndarray, L: int
) -> tuple[np.ndarray, np.ndarray]:
    """Outputs y_l = Cz Phi^l z0 (l < L) and z_L = Phi^L z0 for a stack of N systems.

    ``Phi`` (N, m, m), ``Cz`` (ny, m), ``z0`` (N, m) -> ``Y`` (N, L, ny), ``z_L`` (N, m).
    No per-sample loop: with K a power of two, ``Obs[l] = Cz Phi^l`` (l < K) and
    ``Z[j] = (Phi^K)^j z0`` are built by doubling, and ``y[jK + l] = Obs[l] Z[j]``
    is one matrix product per system. A single system is a stack of one, so
    batched and one-by-one results are identical.
    """
    N, m, _ = Phi.shape
    ny = Cz.shape[0]
    K = _block_length(L, ny)
    # the doubling fills preallocated buffers (no regrown concatenations); every product
    # has the shape it always had, so the BLAS results (which depend on the shapes) and
    # hence the samples are unchanged
    Obs = np.empty((N, K, ny, m))
    Obs[:, 0] = Cz
    P = Phi
    s = 1
    while s < K:  # Obs[:, l] = Cz Phi^l, P = Phi^s
        np.matmul(Obs[:, :s], P[:, None], out=Obs[:, s : 2 * s])
        P = P @ P
        s *= 2
    nb = -(-L // K)
    Z = np.empty((N, 1 << max(0, (nb - 1).bit_length()), m))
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
    Y = (Z @ Ot).reshape(N, nb * K, ny)[:, :L]
    rem = L - (nb - 1) * K
    zL = (np.linalg.matrix_power(Phi, rem) @ Z[:, -1, :, None])[..., 0]
    return Y, zL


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


def exact_signature(
    system: TruthSystem, n_samples: int, timing: FaultTiming, stages: int
) -> tuple:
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
    items: list[tuple], n_samples: int, h: float, bearing_ramp_stages: int, cache: dict | None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Exact path for episodes ``(system, profile, timing, x0)`` with one signature."""
    N = len(items)
    sys0 = items[0][0]
    n = sys0.n_states
    m = n + (4 if sys0.E_fault is not None else 2)
    Cz = np.zeros((sys0.n_outputs, m))
    Cz[:, :n] = sys0.C
    ys = None
    X = np.stack([it[3] for it in items])
    piece_lists = [
        _pieces(n_samples, it[2], it[0].dA_fault is not None, bearing_ramp_stages) for it in items
    ]
    for p in range(len(piece_lists[0])):
        start, stop = piece_lists[0][p][:2]
        Phis = np.empty((N, m, m))
        Z0 = np.zeros((N, m))
        for i, (system, profile, timing, _) in enumerate(items):
            kind = piece_lists[i][p][2]
            omega = float(profile.evaluate(np.array([0.0]))[1][0])
            rho, b_level = _piece_params(system, timing, kind, h)
            key = (system.key(), omega, rho, b_level, h)
            Phi = None if cache is None else cache.get(key)
            if Phi is None:
                A = system.A0 + omega * system.Ag
                if b_level:
                    A = A + b_level * system.dA_fault
                Phi = expm_balanced(
                    h * _augmented(A, omega, system.E_unbalance, system.E_fault, rho)
                )
                if cache is not None:
                    cache[key] = Phi
            Phis[i] = Phi
            t_start = start * h
            phi = float(profile.evaluate(np.array([t_start]))[0][0])
            Z0[i, :n] = X[i]
            Z0[i, n : n + 2] = (math.cos(phi), math.sin(phi))
            if system.E_fault is not None:
                r_start = float(timing.level(np.array([t_start]), h)[0])
                Z0[i, n + 2 : n + 4] = r_start * Z0[i, n : n + 2]
        Y, ZL = _lifted(Phis, Cz, Z0, stop - start)
        if start == 0 and stop == n_samples:
            ys = Y  # one piece: no copy
        else:
            if ys is None:
                ys = np.empty((N, n_samples, sys0.n_outputs))
            ys[:, start:stop] = Y
        X = ZL[:, :n]
    return [(ys[i], X[i].copy()) for i in range(N)]
