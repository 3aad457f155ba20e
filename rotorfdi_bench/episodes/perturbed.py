"""Fast modal truth models of the varied rig (perturbation of the nominal model).

The exact truth model of an episode (:func:`~rotorfdi_bench.episodes.assembly.truth_state_space`)
meshes and assembles the varied rig and solves its full generalised eigenproblem
(two 72-DOF planes for the 8-sensor rig): about 4 ms per episode, most of an
environment reset. Every episode has its own rig (the variation draws are
continuous), so caching does not help. This module obtains the same model from
the nominal one:

1. **Matrices.** The FE matrices depend affinely on the variation draws
   ``e[:4]`` (bearing stiffness, disc mass and inertia; see
   :func:`~rotorfdi_bench.episodes.sampling.varied_rig_config`):
   ``M(e) = M_0 + sum_i e_i dM_i`` and alike for K and G, with ``dM_i = M(u_i) - M_0``
   from one exact assembly per unit draw ``u_i`` (once per rig family); likewise the
   actuator matrix (the piezo force per volt follows the stack stiffness). Mesh,
   bearing damping and sensor matrix do not vary (checked when the family is built).
   An episode forms only the plane blocks it needs (both planes' K and M, the
   gyroscopic x-y blocks, the actuator rows: one vector ``base + w @ delta``); the full
   M, K, G and Bq of :class:`VariedRotorModel` are formed on first access.
2. **Modes.** The lowest modes of each uncoupled plane, ``K_p phi = omega^2 M_p phi``,
   by block subspace iteration started from the nominal modes:
   ``W = K_p^{-1} M_p V``, then Rayleigh-Ritz on ``span(W)``. With a block of
   :data:`BLOCK` vectors the error of mode i shrinks by about
   ``(omega_i / omega_{BLOCK+1})^2`` per step; :data:`ITERATIONS` steps bring the
   modes of the paper rig to the rounding level of the exact solver (measured against
   it: eigenvectors to 1e-9, eigenvalues to 4e-9, the exact ``eigh``'s own error on
   these ill-conditioned 72-DOF plane matrices; signals of whole episodes to 1e-9 ..
   8.5e-9 of their peak, ``tests/test_perturbed.py``).
3. **Reduction.** As in :func:`~rotorfdi_bench.physics.statespace.modal_state_space`,
   with the modal damping of the retained modes ``Phi^T D Phi = diag(2 zeta omega) +
   Phi^T D_b Phi`` (exact for M-orthonormal modes; the full model needs all modes).
   Each mode lives on one plane, so the projections are products of plane blocks
   (``Phi_p^T K_p Phi_p``, ``Phi_p^T G_pq Phi_q``, ...) instead of full-size ones.

Mode order (ascending, x before y in a degenerate pair) and sign (largest entry
positive) follow :meth:`~rotorfdi_bench.physics.rotor.RotorModel.undamped_modes`.

:func:`fast_truth_state_spaces` builds the models of many rigs at once: every step is
one call for the stack of all rigs' plane matrices (numpy's linear algebra and matmul
call the same LAPACK / BLAS routine per matrix of a stack), so each model is the same
bits as :func:`fast_truth_state_space` of its rig alone, at about half the cost per
rig for a runner batch of 16 (0.30 vs 0.64 ms CPU, ``tests/test_episode_batching.py``).
Rig families whose planes are coupled, or truth models other than ``modal<k>``,
have no fast form (:func:`fast_truth_supported`); the caller uses the exact one.
"""

from __future__ import annotations

import functools

import numpy as np

from ..physics.rotor import RotorConfig, RotorModel
from ..physics.statespace import RotorStateSpace
from .rig_family import BLOCK, RigFamily, family_key, rig_family
from .sampling import varied_rig_config
from .scenario import Scenario

__all__ = [
    "BLOCK",
    "ITERATIONS",
    "VariedRotorModel",
    "fast_truth_supported",
    "fast_truth_state_space",
    "fast_truth_state_spaces",
]

#: Number of subspace iterations (the block size per plane is :data:`BLOCK`).
ITERATIONS = 3
#: Arrays of :class:`RotorModel` that a varied model shares with the nominal one.
_SHARED_ARRAYS = ("nodes_m", "D_bearing", "Cq")


class VariedRotorModel(RotorModel):
    """:class:`RotorModel` of a varied rig from the nominal mesh and the affine matrices.

    Mesh, sensor matrix and bearing damping are the nominal model's (read-only,
    shared); M, K, G and the actuator matrix Bq are given. ``D`` and :meth:`undamped_modes` are
    computed exactly on first access (full eigenproblem), since the fast truth
    model needs only the lowest modes.
    """

    def __init__(self, nominal: RotorModel, config, matrices, memo=None,
                 disc_factors=None):  # noqa: D107
        # no super().__init__: that would mesh and assemble again (the cost avoided here)
        self._config = config  # a RotorConfig, or a function building it on first access
        self._nominal = nominal
        self._disc_factors = disc_factors  # mass/inertia factors of the discs, None: nominal
        self.nodes_m = nominal.nodes_m
        self._section_of_element = nominal._section_of_element
        self.n_dof = nominal.n_dof
        # M, K, G, Bq: a dict of the arrays, or a function giving it (on first access; the
        # fast truth model works on the planes and needs none of them)
        self._matrices = matrices
        self.D_bearing = nominal.D_bearing
        self.Cq = nominal.Cq
        self.actuator_names = list(nominal.actuator_names)
        self.max_voltage_v = list(nominal.max_voltage_v)
        self._modes = None
        self._mode_planes = None  # set with the modes (RotorModel.undamped_modes)
        self._damping = None
        self._memo = {} if memo is None else memo  # shared by the rigs of one family

    def _matrix(self, name: str) -> np.ndarray:
        if callable(self._matrices):
            mats = self._matrices()
            for arr in mats.values():
                arr.flags.writeable = not getattr(self, "_read_only", False)
            self._matrices = mats
        return self._matrices[name]

    @property
    def M(self) -> np.ndarray:
        """Mass matrix (kg), varied rig."""
        return self._matrix("M")

    @property
    def K(self) -> np.ndarray:
        """Stiffness matrix (N/m), varied rig."""
        return self._matrix("K")

    @property
    def G(self) -> np.ndarray:
        """Gyroscopic matrix (per rad/s), varied rig."""
        return self._matrix("G")

    @property
    def Bq(self) -> np.ndarray:
        """Actuator force per volt (N/V), varied rig."""
        return self._matrix("Bq")

    def disc(self, name_or_index):
        """Disc by name or index (the nominal disc scaled, without building the config)."""
        if not callable(self._config):
            return super().disc(name_or_index)
        d = self._nominal.disc(name_or_index)
        if self._disc_factors is None:
            return d
        return d.scaled(self._disc_factors[self._nominal.config.discs.index(d)])

    @property
    def sensor_names(self) -> list[str]:
        """The nominal rig's sensor names (the variation moves no sensor; read without
        building the varied config, which costs about as much as the rest of a reset)."""
        if callable(self._config):
            return self._nominal.sensor_names
        return super().sensor_names

    def unbalance_distribution(self, unbalances) -> np.ndarray:
        """As :meth:`RotorModel.unbalance_distribution` (it depends on the mesh only, which
        every rig of the family shares): memoised per layout, read-only."""
        key = tuple(unbalances)
        return self._memoised(
            key, lambda: super(VariedRotorModel, self).unbalance_distribution(key))

    def point_force_matrix(self, position_m: float) -> np.ndarray:
        """As :meth:`RotorModel.point_force_matrix` (mesh only, shared by the family):
        memoised per position, read-only (e.g. every fault unbalance on a disc)."""
        return self._memoised(("point_force", float(position_m)),
                              lambda: super(VariedRotorModel, self).point_force_matrix(position_m))

    def _memoised(self, key, compute) -> np.ndarray:
        """``self._memo[key]``, computed by ``compute()`` and made read-only on a miss
        (the memo is cleared past 256 entries)."""
        value = self._memo.get(key)
        if value is None:
            if len(self._memo) > 256:
                self._memo.clear()
            value = compute()
            value.flags.writeable = False
            self._memo[key] = value
        return value

    @property
    def config(self) -> RotorConfig:
        """The varied rig's :class:`RotorConfig` (built on first access)."""
        if callable(self._config):
            self._config = self._config()
        return self._config

    @property
    def D(self) -> np.ndarray:
        """Damping matrix (N s/m): modal damping of all modes plus bearing damping."""
        if self._damping is None:
            D = self._modal_damping() + self.D_bearing
            D.flags.writeable = not getattr(self, "_read_only", False)
            self._damping = D
        return self._damping

    def make_read_only(self) -> "VariedRotorModel":
        """As :meth:`RotorModel.make_read_only` (without computing ``D`` or the modes)."""
        self._read_only = True
        for name in _SHARED_ARRAYS:
            getattr(self, name).flags.writeable = False
        lazy = () if callable(self._matrices) else tuple(self._matrices.values())
        for arr in (self._damping,) + tuple(self._modes or ()) + lazy:
            if arr is not None:
                arr.flags.writeable = False
        return self


def fast_truth_supported(scenario: Scenario) -> bool:
    """Whether :func:`fast_truth_state_space` has a fast form for the scenario's rig family."""
    return rig_family(family_key(scenario)) is not None


def _ritz(K: np.ndarray, M: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rayleigh-Ritz on span(V) for a stack of problems: ascending Ritz values and
    M-orthonormal Ritz vectors (K, M (..., n, n); V (..., n, q))."""
    Vt = np.swapaxes(V, -1, -2)
    Li = np.linalg.inv(np.linalg.cholesky(Vt @ M @ V))
    S = Li @ (Vt @ K @ V) @ np.swapaxes(Li, -1, -2)
    lam, U = np.linalg.eigh(0.5 * (S + np.swapaxes(S, -1, -2)))
    return lam, V @ (np.swapaxes(Li, -1, -2) @ U)


def _m_orthonormal(M: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``W L^-T`` with ``L L^T = W^T M W``: M-orthonormal columns spanning ``span(W)``.

    Gram-Schmidt in the M inner product: columns that are nearly modes (M-orthogonal)
    stay nearly modes, so the next step's columns keep their independence.
    """
    Li = np.linalg.inv(np.linalg.cholesky(np.swapaxes(W, -1, -2) @ M @ W))
    return W @ np.swapaxes(Li, -1, -2)


def _plane_modes(K: np.ndarray, M: np.ndarray, V: np.ndarray, KM: np.ndarray | None = None):
    """Lowest eigenpairs of the stacked plane problems (K, M) by subspace iteration from V.

    Each step maps the block to ``K^-1 M V`` (``KM`` = K^-1 M if given) and
    M-orthonormalises it (:func:`_m_orthonormal`: the same subspace as a Rayleigh-Ritz
    step, at a third of its cost); the Rayleigh-Ritz step is done once, on the last
    subspace.
    """
    if KM is None:
        KM = np.linalg.inv(K) @ M  # rounding in K^-1 only slows the iteration
    for _ in range(ITERATIONS - 1):
        V = _m_orthonormal(M, KM @ V)
    return _ritz(K, M, KM @ V)  # Ritz uses K itself


def fast_truth_state_space(scenario: Scenario, e: np.ndarray,
                           config: RotorConfig | None = None) -> RotorStateSpace:
    """Modal truth model of the rig varied by ``e`` (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        Must satisfy :func:`fast_truth_supported`.
    e : (5,) ndarray
        Variation draws (:func:`~rotorfdi_bench.episodes.sampling.draw_rig_variation`).
    config : RotorConfig, optional
        ``varied_rig_config(scenario, e)`` if already built (the model's ``rotor.config``).
    """
    return fast_truth_state_spaces(scenario, np.asarray(e, dtype=float)[None], [config])[0]


def fast_truth_state_spaces(scenario: Scenario, es, configs=None) -> list[RotorStateSpace]:
    """:func:`fast_truth_state_space` of many variation draws (rows of ``es``, (N, 5)).

    The rigs are computed as stacks (one LAPACK or BLAS call per step for all of them,
    which call the same routine per matrix as for one rig: every model is the same bits
    as alone); ``configs`` (optional, one entry per rig, None: built on first access)
    as ``config`` there.
    """
    fam = rig_family(family_key(scenario))
    if fam is None:
        raise ValueError(f"scenario {scenario.name!r}: no fast truth model for truth_model="
                         f"{scenario.truth_model!r} on this rig (use the exact one)")
    E = np.array(es, dtype=float).reshape(-1, 5)  # a copy: the models keep rows of it
    N = E.shape[0]
    configs = [None] * N if configs is None else list(configs)
    nom = fam.nominal
    # the planes' matrices (affine in w); the full FE matrices only if someone asks
    mats = fam.plane_matrices_stack(E[:, :4])
    Kp, Mp, Gb, Bp = mats["Kp"], mats["Mp"], mats["Gb"], mats["Bp"]
    lam, vec = _plane_modes(Kp, Mp, fam.starts, fam.stiffness_solve_mass(mats))
    n0, n1 = fam.wanted
    k = fam.n_modes
    w2_all = np.concatenate([lam[:, 0, :n0], lam[:, 1, :n1]], axis=1)
    plane_all, column_all, diagonal = _mode_tables(n0, n1, k)
    orders = _mode_orders(w2_all, plane_all, fam.w2_scale, k)
    # rigs with the same mode order (usually all) are projected as one stack
    groups: dict[bytes, list[int]] = {}
    for i in range(N):
        groups.setdefault(orders[i].tobytes(), []).append(i)
    out: list = [None] * N
    zeta_all = nom.config.modal_damping_ratio * (1 + scenario.variation_damping * E[:, 4])
    for rows in groups.values():
        # all rigs in order (usually): views instead of copies (the same values)
        g = slice(None) if len(rows) == N else np.array(rows)
        order = orders[rows[0]]
        w2 = w2_all[g][:, order]
        plane_id, column = plane_all[order], column_all[order]
        omega = np.sqrt(np.clip(w2, 0.0, None))
        idx, V, Vt = [], [], []  # per plane: positions among the retained modes, mode shapes
        for p in range(2):
            i = np.flatnonzero(plane_id == p)
            v = vec[g, p][:, :, column[i]]
            # deterministic sign: largest-magnitude entry positive (as RotorModel.undamped_modes)
            top = np.argmax(np.abs(v), axis=1)
            flip = np.sign(v[np.arange(v.shape[0])[:, None], top, np.arange(i.size)])
            idx.append(i)
            V.append(v * np.where(flip == 0, 1.0, flip)[:, None, :])
            Vt.append(np.swapaxes(V[p], 1, 2))
        G = len(rows)
        phi = np.zeros((G, nom.n_dof, k))
        K_r, G_r, Db_r = (np.zeros((G, k, k)) for _ in range(3))
        B = np.zeros((G, 2 * k, nom.n_inputs))
        C = np.zeros((G, nom.n_sensors, 2 * k))
        for p in range(2):
            i = idx[p]
            phi[:, fam.planes[p][:, None], i] = V[p]
            K_r[:, i[:, None], i] = Vt[p] @ Kp[g, p] @ V[p]
            B[:, k + i] = Vt[p] @ Bp[g, p]
            C[:, :, i] = fam.Cp[p] @ V[p]
        for p, q in fam.G_pairs:
            G_r[:, idx[p][:, None], idx[q]] = Vt[p] @ Gb[g, p, q] @ V[q]
        for p, q in fam.D_pairs:
            Db_r[:, idx[p][:, None], idx[q]] = Vt[p] @ fam.Db[p, q] @ V[q]
        zeta = zeta_all[g]
        D_r = np.zeros((G, k, k))  # diag(2 zeta omega) + Db_r, as varied_rig_config
        D_r[:, diagonal, diagonal] = 2.0 * zeta[:, None] * omega
        D_r += Db_r
        A0 = np.zeros((G, 2 * k, 2 * k))
        A0[:, diagonal, k + diagonal] = 1.0
        A0[:, k:, :k] = -K_r
        A0[:, k:, k:] = -D_r
        Ag = np.zeros((G, 2 * k, 2 * k))
        Ag[:, k:, k:] = -G_r
        force_map = np.ascontiguousarray(np.swapaxes(phi, 1, 2))
        for j, r in enumerate(rows):
            e = E[r]
            factors = None
            if scenario.variation_disc_mass:  # as varied_rig_config
                factors = tuple(float(1 + scenario.variation_disc_mass * e[i]) for i in (2, 3))
            config = configs[r]
            if config is None:
                config = functools.partial(varied_rig_config, scenario, e.copy())
            full = functools.partial(_full_matrices, fam, e[:4].copy())
            rotor = VariedRotorModel(nom, config, full, fam.memo, factors)
            out[r] = RotorStateSpace(A0[j], Ag[j], B[j], C[j], force_map[j], phi[j], rotor,
                                     kind="modal").make_read_only()
    return out


def _mode_orders(w2: np.ndarray, plane: np.ndarray, w2_scale: float, k: int) -> np.ndarray:
    """Indices (N, k) of the ``k`` retained modes among each rig's candidates ``w2`` (N, c):
    ascending, x before y in a degenerate pair (``plane`` (c,): 0 x, 1 y)."""
    return np.lexsort((np.broadcast_to(plane, w2.shape), np.round(w2 / w2_scale, 10)),
                      axis=-1)[:, :k]


@functools.lru_cache(maxsize=16)
def _mode_tables(n0: int, n1: int, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plane and column of the ``n0 + n1`` candidate modes, and ``arange(k)`` (read-only)."""
    tables = (np.repeat([0, 1], [n0, n1]), np.concatenate([np.arange(n0), np.arange(n1)]),
              np.arange(k))
    for t in tables:
        t.flags.writeable = False
    return tables


def _full_matrices(fam: RigFamily, w: np.ndarray) -> dict[str, np.ndarray]:
    """The varied rig's FE matrices M, K, G and Bq (affine in the draws ``w``)."""
    nom = fam.nominal
    return {name: getattr(nom, name) + np.tensordot(w, d, 1)
            for name, d in (("M", fam.dM), ("K", fam.dK), ("G", fam.dG), ("Bq", fam.dB))}
