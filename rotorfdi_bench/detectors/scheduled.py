"""Triangle-hold residual filter with matrices scheduled per sample interval (speed).

:class:`ScheduledDiscreteFilter` evaluates

.. math::

    x_j = \\Phi_i x_{j-1} + \\Gamma_{a,i} v_{j-1} + \\Gamma_{b,i} v_j, \\qquad
    r_j = C x_j + D v_j, \\qquad i = \\mathrm{idx}_{j-1},

the table entry i of each interval being that of its starting sample (e.g. its
measured speed on a speed grid). Every run of equal indices is evaluated like
:class:`~rotorfdi_bench.detectors.lti.DiscreteFilter`: the standard form of the shifted
state x_j - Gamma_b v_j, lifted with matrix-matrix products in the coordinates
:func:`~rotorfdi_bench.utils.lifted.lifted_realization` chooses for that entry (cached
per entry). A constant-speed signal is one run; runs shorter than a few lifting blocks
(fast run-ups) fall back to the sample recursion. Results equal the sample recursion,
and streaming equals whole-signal processing, to rounding (not bit for bit).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..utils.lifted import lifted_realization
from ..utils.scratch import scratch_of

__all__ = ["ScheduledDiscreteFilter"]


class ScheduledDiscreteFilter:
    """Streaming speed-scheduled triangle-hold filter (see the module docstring).

    Parameters
    ----------
    Phi, Ga, Gb : (n_table, n, n), (n_table, n, m), (n_table, n, m) array_like
        Discrete matrices of every table entry.
    C : (p, n) array_like
    D : (p, m) array_like
    """

    def __init__(self, Phi: ArrayLike, Ga: ArrayLike, Gb: ArrayLike, C: ArrayLike,
                 D: ArrayLike) -> None:
        self.Phi = np.asarray(Phi, dtype=float)
        self.Ga = np.asarray(Ga, dtype=float)
        self.Gb = np.asarray(Gb, dtype=float)
        self.C = np.asarray(C, dtype=float)
        self.D = np.asarray(D, dtype=float)
        n_table, n = self.Phi.shape[:2]
        m = self.Ga.shape[2]
        if self.Gb.shape != self.Ga.shape or self.Ga.shape[:2] != (n_table, n):
            raise ValueError(
                f"Phi {self.Phi.shape}, Ga {self.Ga.shape}, Gb {self.Gb.shape} must be "
                "(n_table, n, n), (n_table, n, m), (n_table, n, m)"
            )
        if self.C.shape[1] != n or self.D.shape != (self.C.shape[0], m):
            raise ValueError(f"C {self.C.shape} must be (p, {n}) and D {self.D.shape} (p, {m})")
        self._entries: dict[int, tuple] = {}
        self.reset()

    def reset(self) -> None:
        """Start a new episode."""
        self._x = self._v = self._i = None

    def _entry(self, i: int) -> tuple:
        if i not in self._entries:
            B_std = self.Phi[i] @ self.Gb[i] + self.Ga[i]
            D_std = self.D + self.C @ self.Gb[i]
            # the same choice as with the exact growth, from its bounds when they decide
            system, T, T_inv, method, _ = lifted_realization(
                self.Phi[i], B_std, self.C, D_std, exact_growth=False)
            self._entries[i] = (system, T, T_inv, method == "loop")
        return self._entries[i]

    def process(
        self,
        v: np.ndarray,
        idx: np.ndarray | int,
        x0: np.ndarray | None = None,
        first_input: int = 0,
    ) -> np.ndarray:
        """Outputs (k, p) for inputs v (k, m) and table indices idx (k,), or one index
        (an int) for every sample of the block (e.g. a constant speed: no per-sample
        checks and run search; the same results as the array of that index).

        ``x0`` is the state at the first sample of an episode (zeros if None); it is
        ignored once the filter runs (after the first non-empty block since a reset).
        With ``first_input`` = j > 0, ``v`` holds the inputs j .. m - 1 only, (k, m - j):
        the first j inputs are zero in this block (no zero columns to copy, fewer flops).
        """
        v = np.asarray(v, dtype=float)
        k = v.shape[0]
        m = self.Ga.shape[2]
        first = int(first_input)
        if not 0 <= first <= m:
            raise ValueError(f"first_input must lie in [0, {m}], got {first_input!r}")
        if v.ndim != 2 or v.shape[1] != m - first:
            raise ValueError(f"v must have shape (k, {m - first}), got {v.shape}")
        single = isinstance(idx, (int, np.integer))  # one entry for the whole block
        if single:
            if not 0 <= idx < self.Phi.shape[0]:
                raise ValueError(f"idx must lie in [0, {self.Phi.shape[0] - 1}], got {idx!r}")
        else:
            idx = np.asarray(idx, dtype=np.int64).reshape(-1)  # no copy of int64 indices
            if idx.size != k:
                raise ValueError(f"idx must have one entry per sample ({k}), got {idx.size}")
            if k and (idx.min() < 0 or idx.max() >= self.Phi.shape[0]):
                raise ValueError(f"idx must lie in [0, {self.Phi.shape[0] - 1}]")
        out = np.empty((k, self.C.shape[0]))
        if k == 0:
            return out
        Gb = self.Gb[:, :, first:]
        if self._x is None:
            x = np.zeros(self.Phi.shape[1]) if x0 is None else np.asarray(x0, dtype=float)
        else:  # the interval from the last sample of the previous block to v[0]
            i = self._i
            x = self.Phi[i] @ self._x + self.Ga[i] @ self._v + Gb[i] @ v[0]
        # x is the state at v[0]; interval j -> j + 1 uses idx[j]: runs of equal indices
        # over idx[:k-1], each lifted on a view of v (no copies of the block)
        work = scratch_of(self)  # one work memory for all runs (reused by every call)
        if single:
            bounds = [0, k - 1]
        else:
            changes = (np.flatnonzero(idx[1 : k - 1] != idx[: k - 2]) if k > 2
                       else np.empty(0, int))
            bounds = np.concatenate([[0], changes + 1, [k - 1]])
        for p0, p1 in zip(bounds[:-1], bounds[1:], strict=True):
            if p1 == p0:
                continue
            i = int(idx if single else idx[p0])
            system, T, T_inv, loop = self._entry(i)
            z = x - Gb[i] @ v[p0]
            if T_inv is not None:
                z = T_inv @ z
            # the arguments are checked above (a run-up changes the entry every ~12
            # samples); a short run goes by the sample recursion, as simulate() chooses
            _, z = system.simulate_unchecked(z, v[p0:p1], loop, first, out[p0:p1], work)
            if T is not None:
                z = T @ z
            x = z + Gb[i] @ v[p1]
        out[k - 1] = self.C @ x + self.D[:, first:] @ v[k - 1]
        self._x, self._i = x, int(idx if single else idx[k - 1])
        self._v = np.zeros(m)  # the full input vector of the last sample
        self._v[first:] = v[k - 1]
        return out
