"""Rig families of the fast truth model: what every varied rig of a scenario shares.

A family is the set of rigs that :func:`~rotorfdi_bench.episodes.sampling.varied_rig_config`
makes from one scenario's fields (:data:`_FAMILY_FIELDS`) with different variation draws
``e``. Its FE matrices depend affinely on ``e[:4]`` (bearing stiffness, disc mass and
inertia), so :func:`rig_family` assembles the nominal rig and one rig per unit draw once
and keeps (:class:`RigFamily`) the deltas, the plane blocks that the fast truth model of
:mod:`rotorfdi_bench.episodes.perturbed` works on (one vector affine in the draws), the
nominal modes that start its subspace iteration and the low-rank form of the stiffness
variation. Families without a fast form (coupled planes, a truth model other than
``modal<k>``, too few modes per plane) are None.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ..physics.fe import plane_dofs
from ..physics.rotor import RotorModel
from .sampling import varied_rig_config
from .scenario import Scenario, parse_truth_model

__all__ = ["BLOCK", "RigFamily", "family_key", "rig_family"]

#: Subspace block size per plane of the fast truth model.
BLOCK = 16
#: Extra modes computed per plane beyond the nominal count among the retained ones.
_MARGIN = 2


@dataclass(frozen=True)
class RigFamily:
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
        return {name: a[0] for name, a in self.plane_matrices_stack(np.asarray(w)[None]).items()}

    def plane_matrices_stack(self, W: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`plane_matrices` of the rows of ``W`` (N, 4): arrays (N, ...), each rig's
        the same bits as alone (one vector-matrix product per rig, as for one)."""
        W = np.asarray(W, dtype=float)
        N = W.shape[0]
        values = np.empty((N, self.plane_base.size))
        values[...] = self.plane_base
        for i in range(N):
            values[i, self.plane_varied] += W[i].copy() @ self.plane_delta
        return {name: values[:, a:b].reshape((N, *shape))
                for name, a, b, shape in self.plane_layout}


#: Scenario fields that define a rig family (all that :func:`varied_rig_config` reads).
_FAMILY_FIELDS = ("n_sensors", "modal_damping_ratio", "variation_bearing_stiffness",
                  "variation_damping", "variation_disc_mass", "truth_model", "rig_file",
                  "rig_sensor_planes_m", "rig_actuator_position_m", "rig_actuator_stiffness_n_m",
                  "rig_coefficient_speed_rad_s")


def family_key(scenario: Scenario) -> tuple:
    """The fields of ``scenario`` that define its rig family (the key of :func:`rig_family`)."""
    return tuple(getattr(scenario, name) for name in _FAMILY_FIELDS)


def _coupled(mats, x, y) -> bool:
    return any(np.abs(A[np.ix_(x, y)]).max() > 0.0 or np.abs(A[np.ix_(y, x)]).max() > 0.0
               for A in mats)


@functools.lru_cache(maxsize=16)
def rig_family(key: tuple) -> RigFamily | None:
    """The rig family ``key`` (:func:`family_key`), or None without a fast form (coupled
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
    return RigFamily(nominal, dM, dK, dG, dB, planes, starts, tuple(wanted), k,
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
