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
Rig families whose planes are coupled, or truth models other than ``modal<k>``,
have no fast form (:func:`fast_truth_supported`); the caller uses the exact one.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ..physics.fe import plane_dofs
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
        for name in _SHARED_ARRAYS:
            getattr(self, name).flags.writeable = False
        lazy = () if callable(self._matrices) else tuple(self._matrices.values())
        for arr in (self._damping,) + tuple(self._modes or ()) + lazy:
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
    # the varied matrices on the planes, all in one vector affine in the draws:
    # plane_base + w @ delta (nonzero only at plane_varied), cut by plane_layout into Kp (2, n_p,
    # n_p; symmetric part of each plane's stiffness), Mp (2, n_p, n_p), Gb (2, 2, n_p, n_p;
    # gyroscopic block (p, q)) and Bp (2, n_p, n_u; actuator rows of each plane)
    plane_base: np.ndarray
    plane_delta: np.ndarray  # (4, n_varied): the delta of the entries that vary
    plane_varied: np.ndarray  # (n_varied,) their indices in the vector
    plane_layout: tuple  # (name, start, stop, shape) per matrix
    Db: np.ndarray  # (2, 2, n_p, n_p) bearing damping blocks (do not vary)
    Cp: np.ndarray  # (2, n_y, n_p) sensor columns of each plane (do not vary)
    G_pairs: tuple  # (p, q) with a nonzero gyroscopic block (nominal or varied)
    D_pairs: tuple  # (p, q) with a nonzero bearing damping block
    # low-rank stiffness variation K_p(w) = K_p(0) + U S(w) U^T (None: a dense inverse):
    # Z = K_p(0)^-1 U (2, n_p, r), H = U^T Z (2, r, r); the plane vector then also holds
    # KiM = K_p(0)^-1 M_p(w), ZtM = Z^T M_p(w) and S(w), all affine in w
    Z: np.ndarray | None = None
    H: np.ndarray | None = None

    def stiffness_solve_mass(self, mats: dict[str, np.ndarray]) -> np.ndarray:
        """``K_p^-1 M_p`` of both planes: Woodbury ``K^-1 = K0^-1 - Z S (I + H S)^-1 Z^T``
        on the low-rank variation, else a dense inverse."""
        if self.Z is None:
            return np.linalg.inv(mats["Kp"]) @ mats["Mp"]
        S = mats["S"]
        T = S @ np.linalg.inv(np.eye(S.shape[-1]) + self.H @ S)
        return mats["KiM"] - self.Z @ (T @ mats["ZtM"])

    def plane_matrices(self, w: np.ndarray) -> dict[str, np.ndarray]:
        """Kp, Mp, Gb and Bp of the rig varied by ``w`` (views into one new vector).

        Only the entries that vary are updated (bearing DOFs, disc nodes and the columns
        K_p(0)^-1 maps them to: a few percent of the vector)."""
        values = self.plane_base.copy()
        values[self.plane_varied] += w @ self.plane_delta
        return {name: values[a:b].reshape(shape) for name, a, b, shape in self.plane_layout}


#: Scenario fields that define a rig family (all that :func:`varied_rig_config` reads).
_FAMILY_FIELDS = ("n_sensors", "modal_damping_ratio", "variation_bearing_stiffness",
                  "variation_damping", "variation_disc_mass", "truth_model", "rig_file",
                  "rig_sensor_planes_m", "rig_actuator_position_m", "rig_actuator_stiffness_n_m",
                  "rig_coefficient_speed_rad_s")


def _family_key(scenario: Scenario) -> tuple:
    return tuple(getattr(scenario, name) for name in _FAMILY_FIELDS)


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
    x, y = plane_dofs(nominal.n_dof)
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
    r, c = planes[:, :, None], planes[:, None, :]  # plane p's block of a matrix: A[r[p], c[p]]
    rr, cc = planes[:, None, :, None], planes[None, :, None, :]  # block (p, q): A[rr, cc][p, q]

    def sym(A):
        return 0.5 * (A + np.swapaxes(A, -1, -2))

    Gb, dGb = nominal.G[rr, cc], dG[:, rr, cc]
    Db = nominal.D_bearing[rr, cc]
    pairs = [(p, q) for p in range(2) for q in range(2)]
    G_pairs = tuple(pq for pq in pairs if np.any(Gb[pq]) or np.any(dGb[(slice(None),) + pq]))
    D_pairs = tuple(pq for pq in pairs if np.any(Db[pq]))
    parts = {"Kp": (sym(nominal.K)[r, c], sym(dK)[:, r, c]), "Mp": (nominal.M[r, c], dM[:, r, c]),
             "Gb": (Gb, dGb), "Bp": (nominal.Bq[planes], dB[:, planes])}
    Z = H = None
    low_rank = _low_rank_stiffness(*parts["Kp"])
    if low_rank is not None:  # K_p(w)^-1 M_p(w) by Woodbury: its affine parts join the vector
        K0_inv, U, S = low_rank
        Z = K0_inv @ U
        H = np.swapaxes(U, 1, 2) @ Z
        Zt = np.swapaxes(Z, 1, 2)
        Mp, dMp = parts["Mp"]
        parts.update(KiM=(K0_inv @ Mp, K0_inv @ dMp), ZtM=(Zt @ Mp, Zt @ dMp),
                     S=(np.zeros(S.shape[1:]), S))
    layout, stop = [], 0
    for name, (base, _) in parts.items():
        layout.append((name, stop, stop + base.size, base.shape))
        stop += base.size
    plane_base = np.concatenate([b.ravel() for b, _ in parts.values()])
    plane_delta = np.concatenate([d.reshape(4, -1) for _, d in parts.values()], axis=1)
    varied = np.flatnonzero(np.any(plane_delta != 0.0, axis=0))
    plane_delta = np.ascontiguousarray(plane_delta[:, varied])
    Cp = np.stack([nominal.Cq[:, d] for d in planes])
    for arr in (dM, dK, dG, dB, planes, starts, plane_base, plane_delta, varied, Db, Cp):
        arr.flags.writeable = False
    return _Family(nominal, dM, dK, dG, dB, planes, starts, tuple(wanted), k,
                   float(max(omega.max() ** 2, 1.0)), {}, plane_base, plane_delta,
                   varied, tuple(layout), Db, Cp,
                   G_pairs, D_pairs, Z, H)


def _low_rank_stiffness(K0: np.ndarray, dK: np.ndarray):
    """``(K0^-1, U, S)`` with ``dK[i, p] = U[p] S[i, p] U[p]^T`` (U orthonormal, r columns)
    when the stiffness variation of each plane has a low rank r (bearings: one DOF each;
    the discs vary M and G only), else None. K0 (2, n, n), dK (4, 2, n, n)."""
    n = K0.shape[-1]
    Us = []
    for p in range(K0.shape[0]):
        stacked = np.concatenate(list(dK[:, p]), axis=1)  # (n, 4 n)
        u, sv, _ = np.linalg.svd(stacked, full_matrices=False)
        r = int(np.sum(sv > 1e-12 * max(sv[0], 1e-300)))
        if r > n // 4:
            return None
        Us.append(u[:, :r])
    if len({u.shape[1] for u in Us}) != 1:  # one stack: the same rank on both planes
        r = max(u.shape[1] for u in Us)
        Us = [np.linalg.svd(np.concatenate(list(dK[:, p]), axis=1))[0][:, :r]
              for p in range(K0.shape[0])]
    U = np.stack(Us)
    Ut = np.swapaxes(U, 1, 2)
    S = Ut[None] @ dK @ U[None]  # (4, 2, r, r)
    if np.abs(U[None] @ S @ Ut[None] - dK).max() > 1e-12 * max(np.abs(dK).max(), 1e-300):
        return None
    return np.linalg.inv(K0), U, S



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


def _m_orthonormal(M: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``W L^-T`` with ``L L^T = W^T M W``: M-orthonormal columns spanning ``span(W)``.

    Gram-Schmidt in the M inner product: columns that are nearly modes (M-orthogonal)
    stay nearly modes, so the next step's columns keep their independence.
    """
    Li = np.linalg.inv(np.linalg.cholesky(np.swapaxes(W, 1, 2) @ M @ W))
    return W @ np.swapaxes(Li, 1, 2)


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
    fam = _family(_family_key(scenario))
    if fam is None:
        raise ValueError(f"scenario {scenario.name!r}: no fast truth model for truth_model="
                         f"{scenario.truth_model!r} on this rig (use the exact one)")
    e = np.asarray(e, dtype=float)
    if config is None:
        config = functools.partial(varied_rig_config, scenario, e.copy())
    nom = fam.nominal
    w = e[:4].copy()
    # the planes' matrices (affine in w); the full FE matrices only if someone asks
    mats = fam.plane_matrices(w)
    Kp, Mp, Gb, Bp = mats["Kp"], mats["Mp"], mats["Gb"], mats["Bp"]
    lam, vec = _plane_modes(Kp, Mp, fam.starts, fam.stiffness_solve_mass(mats))
    n0, n1 = fam.wanted
    w2 = np.concatenate([lam[0, :n0], lam[1, :n1]])
    plane_id = np.repeat([0, 1], [n0, n1])
    column = np.concatenate([np.arange(n0), np.arange(n1)])
    order = np.lexsort((plane_id, np.round(w2 / fam.w2_scale, 10)))[: fam.n_modes]
    w2, plane_id, column = w2[order], plane_id[order], column[order]
    omega = np.sqrt(np.clip(w2, 0.0, None))
    k = fam.n_modes
    idx, V = [], []  # per plane: positions among the retained modes, plane mode shapes
    for p in range(2):
        i = np.flatnonzero(plane_id == p)
        v = vec[p][:, column[i]]
        # deterministic sign: largest-magnitude entry positive (as RotorModel.undamped_modes)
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
    if scenario.variation_disc_mass:  # as varied_rig_config
        factors = tuple(float(1 + scenario.variation_disc_mass * e[i]) for i in (2, 3))
    rotor = VariedRotorModel(nom, config, functools.partial(_full_matrices, fam, w), fam.memo,
                             factors)
    D_r = np.diag(2.0 * zeta * omega) + Db_r  # as varied_rig_config
    A0 = np.zeros((2 * k, 2 * k))
    A0[:k, k:] = np.eye(k)
    A0[k:, :k] = -K_r
    A0[k:, k:] = -D_r
    Ag = np.zeros((2 * k, 2 * k))
    Ag[k:, k:] = -G_r
    return RotorStateSpace(A0, Ag, B, C, phi.T.copy(), phi, rotor, kind="modal").make_read_only()


def _full_matrices(fam: _Family, w: np.ndarray) -> dict[str, np.ndarray]:
    """The varied rig's FE matrices M, K, G and Bq (affine in the draws ``w``)."""
    nom = fam.nominal
    return {name: getattr(nom, name) + np.tensordot(w, d, 1)
            for name, d in (("M", fam.dM), ("K", fam.dK), ("G", fam.dG), ("Bq", fam.dB))}
