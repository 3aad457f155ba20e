"""Variable-speed simulation (path ``"variable"`` of :func:`~.integrators.simulate`).

One exponential step per sample with the system matrix frozen at the
interval midpoint, A_k = A(Omega(t_k + h/2)) (exponential midpoint rule,
second order in the speed variation), and the forcing integrated with
A_k exactly for its cubic interpolant through the exact forcing at
t_k + i h/3, i = 0..3 (exponential quadrature; phi, phi', phi'' come
from the analytic speed profile, so the angle is integrated exactly and
the angular acceleration enters w). The weights are matrix phi-functions
``phi_j(h A)``, obtained from one exponential of a block matrix; they are
tabulated on a speed grid (spacing <= ``grid_step_rad_s``, default 1 rad/s)
and linearly interpolated in Omega (error ~ grid step squared).
``tests/test_simulation.py`` compares the path with :func:`scipy.integrate.solve_ivp`
(rtol 1e-10) on run-ups through both resonances at 10 kHz and requires a relative
error below 1e-4 at the default grid step.
"""

from __future__ import annotations

import math

import numpy as np

from .profiles import SpeedProfile
from .system import FaultTiming, TruthSystem, expm_balanced

__all__ = ["simulate_variable"]


_SIGMA = np.array([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0])
# Q_i = sum_j (V^-1)_{j i} j! phi_{j+1}(hA) hG with V_{ij} = sigma_i^j
_VINV = np.linalg.inv(np.vander(_SIGMA, 4, increasing=True))
_FACT = np.array([1.0, 1.0, 2.0, 6.0])


def _phi_table(
    A0: np.ndarray, Ag: np.ndarray, G: np.ndarray, speeds: np.ndarray, h: float
) -> np.ndarray:
    """(n_speeds, n, n + 4 n_in) tables [Phi | Q_0 | Q_1 | Q_2 | Q_3] at the given speeds."""
    n, n_in = G.shape
    size = n + 4 * n_in
    big = np.zeros((speeds.size, size, size))
    big[:, :n, :n] = h * (A0[None] + speeds[:, None, None] * Ag[None])
    big[:, :n, n : n + n_in] = h * G
    for j in range(3):
        a = n + j * n_in
        big[:, a : a + n_in, a + n_in : a + 2 * n_in] = np.eye(n_in)
    ex = expm_balanced(big)
    Phi = ex[:, :n, :n]
    blocks = [ex[:, :n, n + j * n_in : n + (j + 1) * n_in] for j in range(4)]  # phi_{j+1}(hA) hG
    Qs = [sum(_VINV[j, i] * _FACT[j] * blocks[j] for j in range(4)) for i in range(4)]
    return np.concatenate([Phi] + Qs, axis=2)


def _grid(lo: float, hi: float, step: float) -> np.ndarray:
    """Nodes j * step (a lattice fixed by ``step`` alone) covering [lo, hi], at least 2.

    A fixed lattice makes the interpolated matrices depend on the speed only,
    not on the range an episode happens to cover: the samples before a fault
    onset are then the same as in the fault-free episode.
    """
    j0 = math.floor(lo / step)
    j1 = max(math.ceil(hi / step), j0 + 1)
    return np.arange(j0, j1 + 1) * step


def _forcing(
    system: TruthSystem,
    profile: SpeedProfile,
    n_samples: int,
    h: float,
    timing: FaultTiming,
    u: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Input matrix G and, per step k, the forcing channels at the 4 quadrature nodes.

    Returns ``G`` (n, n_in) and ``g`` (n_samples, 4 n_in) with
    ``g[k] = [channels at node 0 | node 1 | node 2 | node 3]``.
    """
    k = np.arange(n_samples)
    # exact forcing at the 4 quadrature nodes of every step (the nodes 0 and 1 are shared)
    t_nodes = (k[:, None] + _SIGMA[None, :]) * h
    phi, om, al = profile.evaluate(t_nodes)
    w1 = om**2 * np.cos(phi) + al * np.sin(phi)
    w2 = om**2 * np.sin(phi) - al * np.cos(phi)
    channels = [w1, w2]
    Gcols = [system.E_unbalance]
    if system.E_fault is not None:
        # abrupt fault: level constant on each step (jump at a step boundary)
        if timing.ramp_samples == 0:
            r = (k >= timing.onset_index).astype(float)[:, None] * np.ones((1, 4))
        else:
            r = timing.level(t_nodes, h)
        channels += [r * w1, r * w2]
        Gcols.append(system.E_fault)
    if u is not None:
        for j in range(u.shape[1]):
            channels.append(np.repeat(u[:, j : j + 1], 4, axis=1))
        Gcols.append(system.B)
    G = np.hstack(Gcols)
    ch = np.stack(channels, axis=-1)  # (n_samples, 4, n_in)
    return G, ch.reshape(n_samples, 4 * G.shape[1])


def _bearing_levels(
    system: TruthSystem, timing: FaultTiming, n_samples: int, bearing_ramp_stages: int
) -> np.ndarray:
    """Bearing-fault level per step (a staircase of equal steps during a ramp)."""
    b_level = np.zeros(n_samples)
    if system.dA_fault is None:
        return b_level
    k = np.arange(n_samples)
    on, R = timing.onset_index, timing.ramp_samples
    if R == 0:
        b_level[k >= on] = 1.0
    else:
        st = max(1, min(bearing_ramp_stages, R))
        edges = np.array([on + (R * j) // st for j in range(st + 1)])
        b_level[k >= on] = 1.0
        for j in range(st):
            b_level[(k >= edges[j]) & (k < edges[j + 1])] = (j + 0.5) / st
    return b_level


def _interpolation(
    system: TruthSystem,
    G: np.ndarray,
    om_mid: np.ndarray,
    b_level: np.ndarray,
    grid_step_rad_s: float,
    h: float,
    cache: dict | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stacked tables of every bearing level, and per step the table index and weight.

    Step k uses ``T[index[k]] + weight[k] (T[index[k] + 1] - T[index[k]])``.
    """
    n_samples = om_mid.size
    n_in = G.shape[1]
    tables = []
    index = np.empty(n_samples, dtype=np.int64)
    weight = np.empty(n_samples)
    offset = 0
    for level in np.unique(b_level):
        sel = b_level == level
        lo, hi = float(om_mid[sel].min()), float(om_mid[sel].max())
        speeds = _grid(lo, hi, grid_step_rad_s)
        A0 = system.A0 if level == 0.0 else system.A0 + level * system.dA_fault
        key = (system.key(), "var", float(level), lo, hi, grid_step_rad_s, h, n_in)
        tab = None if cache is None else cache.get(key)
        if tab is None:
            tab = _phi_table(A0, system.Ag, G, speeds, h)
            if cache is not None:
                cache[key] = tab
        pos = (om_mid[sel] - speeds[0]) / (speeds[1] - speeds[0])
        i = np.clip(np.floor(pos).astype(np.int64), 0, speeds.size - 2)
        index[sel] = i + offset
        weight[sel] = pos - i
        tables.append(tab)
        offset += speeds.size
    return np.concatenate(tables, axis=0), index, weight


def simulate_variable(
    system: TruthSystem,
    profile: SpeedProfile,
    n_samples: int,
    h: float,
    timing: FaultTiming,
    x0: np.ndarray,
    u: np.ndarray | None,
    grid_step_rad_s: float,
    bearing_ramp_stages: int,
    cache: dict | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Sampled outputs ``(n_samples, n_y)`` and final state of one variable-speed episode.

    ``h`` is the sample interval in s; ``cache`` memoises the speed tables (keyed by
    the system's identity, bearing level, speed range and step).
    """
    G, g = _forcing(system, profile, n_samples, h, timing, u)
    om_mid = profile.evaluate((np.arange(n_samples) + 0.5) * h)[1]
    b_level = _bearing_levels(system, timing, n_samples, bearing_ramp_stages)
    table, index, weight = _interpolation(system, G, om_mid, b_level, grid_step_rad_s, h, cache)
    n = system.n_states
    # x_{k+1} = W_k [x_k; g_k] with W_k = T[i] + w (T[i+1] - T[i]) (linear interpolation in Omega).
    # The forcing part does not depend on x: computed for all steps first, grouped by node.
    q = np.empty((n_samples, n))
    for i in np.unique(index):
        sel = np.flatnonzero(index == i)
        Qi = table[i, :, n:]
        dQ = table[i + 1, :, n:] - Qi
        gs = g[sel]
        q[sel] = gs @ Qi.T + weight[sel, None] * (gs @ dQ.T)
    # state part: one (2n x n) product per step with the stacked [Phi_i; Phi_{i+1} - Phi_i]
    Phi = table[:, :, :n]
    stacked = np.concatenate([Phi[:-1], Phi[1:] - Phi[:-1]], axis=1)
    # x_{k+1} = (r[:n] + w r[n:]) + q_k, r = stacked_i x_k: the operations of the
    # expression, in its order, written in place (no temporaries; the same bits)
    X = np.empty((n_samples + 1, n))
    X[0] = x0
    r = np.empty(2 * n)
    r_top, r_bottom = r[:n], r[n:]
    dot, multiply, add = np.dot, np.multiply, np.add
    for step, (i, w) in enumerate(zip(index.tolist(), weight.tolist(), strict=True)):
        x_next = X[step + 1]
        dot(stacked[i], X[step], out=r)
        multiply(w, r_bottom, out=x_next)
        add(r_top, x_next, out=x_next)
        add(x_next, q[step], out=x_next)
    return X[:-1] @ system.C.T, X[-1].copy()
