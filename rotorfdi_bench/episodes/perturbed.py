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

Mode order (ascending, x before y in a degenerate pair) and sign (largest entry
positive) follow :meth:`~rotorfdi_bench.physics.rotor.RotorModel.undamped_modes`.
Rig families whose planes are coupled, or truth models other than ``modal<k>``,
have no fast form (:func:`fast_truth_supported`); the caller uses the exact one.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ..physics.fe import DOF_PER_NODE
from ..physics.rotor import RotorConfig, RotorModel
from ..physics.statespace import RotorStateSpace
from .sampling import varied_rig_config
from .scenario import Scenario, parse_truth_model

__all__ = [
    "BLOCK",
    "ITERATIONS",
    "VariedRotorModel",
    "fast_truth_supported",
    "fast_truth_state_space",
]

#: Subspace block size per plane and number of subspace iterations.
BLOCK = 16
ITERATIONS = 3
#: Extra modes computed per plane beyond the nominal count among the retained ones.
_MARGIN = 2
#: Arrays of :class:`RotorModel` that a varied model shares with the nominal one or owns.
_OWN_ARRAYS = ("nodes_m", "M", "K", "G", "D_bearing", "Bq", "Cq")


class VariedRotorModel(RotorModel):
    """:class:`RotorModel` of a varied rig from the nominal mesh and the affine matrices.

    Mesh, sensor matrix and bearing damping are the nominal model's (read-only,
    shared); M, K, G and the actuator matrix Bq are given. ``D`` and :meth:`undamped_modes` are
    computed exactly on first access (full eigenproblem), since the fast truth
    model needs only the lowest modes.
    """

    def __init__(self, nominal: RotorModel, config, M, K, G, Bq, memo=None,
                 disc_factors=None):  # noqa: D107
        # no super().__init__: that would mesh and assemble again (the cost avoided here)
        self._config = config  # a RotorConfig, or a function building it on first access
        self._nominal = nominal
        self._disc_factors = disc_factors  # mass/inertia factors of the discs, None: nominal
        self.nodes_m = nominal.nodes_m
        self._section_of_element = nominal._section_of_element
        self.n_dof = nominal.n_dof
        self.M, self.K, self.G = M, K, G
        self.D_bearing = nominal.D_bearing
        self.Bq, self.Cq = Bq, nominal.Cq
        self.actuator_names = list(nominal.actuator_names)
        self.max_voltage_v = list(nominal.max_voltage_v)
        self._modes = None
        self._damping = None
        self._memo = {} if memo is None else memo  # shared by the rigs of one family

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
        E = self._memo.get(key)
        if E is None:
            if len(self._memo) > 256:
                self._memo.clear()
            E = super().unbalance_distribution(key)
            E.flags.writeable = False
            self._memo[key] = E
        return E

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
        for name in _OWN_ARRAYS:
            getattr(self, name).flags.writeable = False
        for arr in (self._damping,) + tuple(self._modes or ()):
            if arr is not None:
                arr.flags.writeable = False
        return self


@dataclass(frozen=True)
class _Family:
    """What every varied rig of one scenario family shares (built once)."""

    nominal: RotorModel
    dM: np.ndarray  # (4, n_dof, n_dof): M(u_i) - M_0, and alike
    dK: np.ndarray
    dG: np.ndarray
    dB: np.ndarray
    planes: np.ndarray  # (2, n_plane_dof) dof indices of the x and the y plane
    starts: np.ndarray  # (2, n_plane_dof, BLOCK) nominal modes per plane
    wanted: tuple  # modes computed per plane
    n_modes: int
    w2_scale: float  # eigenvalue scale of the x/y tie-break rounding
    memo: dict  # unbalance distributions per layout (mesh-only quantities)


#: Scenario fields that define a rig family (all that :func:`varied_rig_config` reads).
_FAMILY_FIELDS = ("n_sensors", "modal_damping_ratio", "variation_bearing_stiffness",
                  "variation_damping", "variation_disc_mass", "truth_model", "rig_file",
                  "rig_sensor_planes_m", "rig_actuator_position_m", "rig_actuator_stiffness_n_m",
                  "rig_coefficient_speed_rad_s")


def _family_key(scenario: Scenario) -> tuple:
    return tuple(getattr(scenario, name) for name in _FAMILY_FIELDS)


def _plane_dofs(n_dof: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.sort(np.concatenate([np.arange(i, n_dof, DOF_PER_NODE) for i in (0, 2)]))
    y = np.sort(np.concatenate([np.arange(i, n_dof, DOF_PER_NODE) for i in (1, 3)]))
    return x, y


def _coupled(mats, x, y) -> bool:
    return any(np.abs(A[np.ix_(x, y)]).max() > 0.0 or np.abs(A[np.ix_(y, x)]).max() > 0.0
               for A in mats)


@functools.lru_cache(maxsize=16)
def _family(key: tuple) -> _Family | None:
    """The rig family ``key`` (:func:`_family_key`), or None without a fast form (coupled
    planes or a non-modal truth model)."""
    scenario = SimpleNamespace(**dict(zip(_FAMILY_FIELDS, key, strict=True)))
    k = parse_truth_model(scenario.truth_model)
    nominal = varied_rig_config(scenario, np.zeros(5)).build().make_read_only()
    if k is None or k > nominal.n_dof:
        return None
    units = []
    for i in range(4):
        e = np.zeros(5)
        e[i] = 1.0
        units.append(varied_rig_config(scenario, e).build())
    dM = np.stack([u.M - nominal.M for u in units])
    dK = np.stack([u.K - nominal.K for u in units])
    dG = np.stack([u.G - nominal.G for u in units])
    dB = np.stack([u.Bq - nominal.Bq for u in units])  # piezo force per volt follows the stack
    for u in units:  # everything else must not vary with the draws
        for name in ("nodes_m", "D_bearing", "Cq"):
            if not np.array_equal(getattr(u, name), getattr(nominal, name)):
                return None
    x, y = _plane_dofs(nominal.n_dof)
    if x.size != y.size or _coupled((nominal.K, nominal.M, *dK, *dM), x, y):
        return None
    omega, phi = nominal.undamped_modes()
    plane_of_mode = np.array([0 if np.abs(phi[y, j]).max() == 0.0 else 1
                              for j in range(phi.shape[1])])
    starts, wanted = [], []
    for p, dofs in enumerate((x, y)):
        cols = np.flatnonzero(plane_of_mode == p)
        n_p = int(np.sum(plane_of_mode[:k] == p))
        if n_p + _MARGIN > BLOCK or cols.size < BLOCK:
            return None
        starts.append(np.ascontiguousarray(phi[np.ix_(dofs, cols[:BLOCK])]))
        wanted.append(n_p + _MARGIN)
    planes, starts = np.stack([x, y]), np.stack(starts)
    for arr in (dM, dK, dG, dB, planes, starts):
        arr.flags.writeable = False
    return _Family(nominal, dM, dK, dG, dB, planes, starts, tuple(wanted), k,
                   float(max(omega.max() ** 2, 1.0)), {})


def fast_truth_supported(scenario: Scenario) -> bool:
    """Whether :func:`fast_truth_state_space` has a fast form for the scenario's rig family."""
    return _family(_family_key(scenario)) is not None


def _ritz(K: np.ndarray, M: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rayleigh-Ritz on span(V) for a stack of problems: ascending Ritz values and
    M-orthonormal Ritz vectors (K, M (p, n, n); V (p, n, q))."""
    Vt = np.swapaxes(V, 1, 2)
    Li = np.linalg.inv(np.linalg.cholesky(Vt @ M @ V))
    S = Li @ (Vt @ K @ V) @ np.swapaxes(Li, 1, 2)
    lam, U = np.linalg.eigh(0.5 * (S + np.swapaxes(S, 1, 2)))
    return lam, V @ (np.swapaxes(Li, 1, 2) @ U)


def _plane_modes(K: np.ndarray, M: np.ndarray, V: np.ndarray):
    """Lowest eigenpairs of the stacked plane problems (K, M) by subspace iteration from V."""
    K_inv = np.linalg.inv(K)  # rounding in K^-1 only slows the iteration; Ritz uses K itself
    for _ in range(ITERATIONS):
        lam, V = _ritz(K, M, K_inv @ (M @ V))
    return lam, V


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
    fam = _family(_family_key(scenario))
    if fam is None:
        raise ValueError(f"scenario {scenario.name!r}: no fast truth model for truth_model="
                         f"{scenario.truth_model!r} on this rig (use the exact one)")
    e = np.asarray(e, dtype=float)
    if config is None:
        config = functools.partial(varied_rig_config, scenario, e.copy())
    nom = fam.nominal
    w = e[:4]
    M = nom.M + np.tensordot(w, fam.dM, 1)
    K = nom.K + np.tensordot(w, fam.dK, 1)
    G = nom.G + np.tensordot(w, fam.dG, 1)
    Bq = nom.Bq + np.tensordot(w, fam.dB, 1)
    Ks = 0.5 * (K + K.T)
    rows, cols = fam.planes[:, :, None], fam.planes[:, None, :]
    lam, vec = _plane_modes(Ks[rows, cols], M[rows, cols], fam.starts)
    w2_parts, vec_parts, plane_ids = [], [], []
    for p, n in enumerate(fam.wanted):
        full = np.zeros((nom.n_dof, n))
        full[fam.planes[p]] = vec[p, :, :n]
        w2_parts.append(lam[p, :n])
        vec_parts.append(full)
        plane_ids.append(np.full(n, p))
    w2 = np.concatenate(w2_parts)
    plane_id = np.concatenate(plane_ids)
    order = np.lexsort((plane_id, np.round(w2 / fam.w2_scale, 10)))[: fam.n_modes]
    phi = np.hstack(vec_parts)[:, order]
    w2 = w2[order]
    flip = np.sign(phi[np.argmax(np.abs(phi), axis=0), np.arange(phi.shape[1])])
    phi = phi * np.where(flip == 0, 1.0, flip)
    omega = np.sqrt(np.clip(w2, 0.0, None))
    zeta = nom.config.modal_damping_ratio * (1 + scenario.variation_damping * e[4])
    factors = None
    if scenario.variation_disc_mass:  # as varied_rig_config
        factors = tuple(float(1 + scenario.variation_disc_mass * e[i]) for i in (2, 3))
    rotor = VariedRotorModel(nom, config, M, K, G, Bq, fam.memo, factors)
    k = fam.n_modes
    K_r = phi.T @ K @ phi
    D_r = np.diag(2.0 * zeta * omega) + phi.T @ nom.D_bearing @ phi  # as varied_rig_config
    G_r = phi.T @ G @ phi
    A0 = np.zeros((2 * k, 2 * k))
    A0[:k, k:] = np.eye(k)
    A0[k:, :k] = -K_r
    A0[k:, k:] = -D_r
    Ag = np.zeros((2 * k, 2 * k))
    Ag[k:, k:] = -G_r
    B = np.zeros((2 * k, nom.n_inputs))
    B[k:] = phi.T @ Bq
    C = np.zeros((nom.n_sensors, 2 * k))
    C[:, :k] = nom.Cq @ phi
    return RotorStateSpace(A0, Ag, B, C, phi.T.copy(), phi, rotor, kind="modal").make_read_only()
