"""Shared pieces of the built-in isolators: hypotheses, 1x/DC features, subspace matching.

Hypotheses (:func:`force_planes`, :func:`hypothesis_classes`, :func:`kit_hypotheses`)
    A process fault is a synchronous force at a known axial *plane*: an added unbalance
    on the left or right disc, an unbalance on the shaft (hypothesis plane: mid-length),
    or a loss of bearing stiffness, whose effect is the force ``-Delta k x_b`` at the
    bearing (synchronous with the unbalance response). Its direction is the model's point
    force input at that plane, ``F_h`` (n, 2). A sensor fault on sensor i acts on output
    i only.

Features (:class:`LowPass`)
    Causal, block-exact Butterworth low-pass filters (2nd order) of a p-channel signal x:
    its 1x phasor ``R = LPF{2 x e^{-i phi}}`` and its slow part ``D = LPF{x}``.

Matching (:func:`subspace_mismatch`)
    The whitened feature vector ``z(k)`` (d real numbers) is compared with each
    hypothesis's signature subspace ``span Q_h`` (orthonormal d x k_h basis, a function
    of the speed): the mismatch is the half energy left outside it plus half its
    dimension, ``m_h = (||z||^2 - ||Q_h^T z||^2 + k_h) / 2`` (the Gaussian negative
    log-likelihood of the least-squares fit with an AIC-like penalty, so that a bigger
    subspace does not win by absorbing noise). This is the directional-residual
    isolation of Gertler, *Fault Detection and Diagnosis in Engineering Systems* (1998),
    ch. 7, and of the influence-coefficient method of field balancing (Thearle 1934;
    Goodman 1964), which fits a measured 1x change to the influence vector of a plane.
"""

from __future__ import annotations

import numpy as np

from ...sim.faults import ISOLATION_CLASSES

__all__ = ["PROCESS_CLASSES", "force_planes", "hypothesis_classes", "kit_hypotheses", "LowPass",
           "ExponentialSmoother",
           "complex_columns", "orthonormal", "subspace_mismatch"]

#: Process-fault classes with a force plane.
PROCESS_CLASSES = ("unbalance_left_disc", "unbalance_right_disc", "unbalance_shaft",
                   "bearing_active", "bearing_passive")


def force_planes(model) -> dict[str, float]:
    """``{class: axial position (m)}`` of the process hypotheses of a rotor model."""
    cfg = model.rotor.config
    discs = {d.name: d.position_m for d in cfg.discs}
    planes = {}
    for side in ("left", "right"):
        if side in discs:
            planes[f"unbalance_{side}_disc"] = float(discs[side])
    planes["unbalance_shaft"] = 0.5 * float(cfg.length_m)
    if cfg.active_bearings:
        planes["bearing_active"] = float(cfg.active_bearings[0].position_m)
    if cfg.bearings:
        planes["bearing_passive"] = float(cfg.bearings[0].position_m)
    return planes


def hypothesis_classes(requested, n_sensors: int, process=PROCESS_CLASSES) -> tuple[str, ...]:
    """The hypotheses to form: ``requested`` (None = every process class of ``process`` and
    ``sensor_1`` .. ``sensor_<n_sensors>``), in :data:`ISOLATION_CLASSES` order."""
    sensors = tuple(f"sensor_{i}" for i in range(1, n_sensors + 1))
    possible = tuple(process) + sensors
    if requested is None:
        wanted = set(possible)
    else:
        wanted = {str(c) for c in requested}
        bad = sorted(wanted - set(possible))
        if bad or not wanted:
            raise ValueError(f"hypotheses must be a non-empty subset of {possible}, got "
                             f"{list(requested)!r} (unknown: {bad})")
    return tuple(c for c in ISOLATION_CLASSES if c in wanted)


def kit_hypotheses(kit, requested) -> tuple[int, tuple[str, ...], object, dict[str, float]]:
    """What a 1x signature table is built from: ``(p, classes, model, planes)``.

    ``p`` the kit's number of sensors, ``classes`` the :func:`hypothesis_classes` of
    ``requested`` for them, ``model`` the kit's nominal model and ``planes`` its
    :func:`force_planes` (m).
    """
    p = int(kit.n_sensors)
    classes = hypothesis_classes(requested, p)
    model = kit.nominal_model()
    return p, classes, model, force_planes(model)


def _lfilter(*args, **kwargs):
    """``scipy.signal.lfilter``, imported on first use (importing scipy.signal costs about
    1 s: every process of a run would pay it at start-up)."""
    from scipy.signal import lfilter

    return lfilter(*args, **kwargs)


class LowPass:
    """Streaming 2nd-order Butterworth low-pass of real multichannel signals (block exact)."""

    def __init__(self, cutoff_hz: float, sample_rate_hz: float):
        if not 0 < float(cutoff_hz) < 0.5 * float(sample_rate_hz):
            raise ValueError(f"cutoff must lie in (0, {0.5 * sample_rate_hz}) Hz, got "
                             f"{cutoff_hz!r}")
        from scipy.signal import butter  # here: importing scipy.signal costs about 1 s

        self.b, self.a = butter(2, float(cutoff_hz) / (0.5 * float(sample_rate_hz)))
        self.zi = None

    def reset(self) -> None:
        self.zi = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if self.zi is None:
            self.zi = np.zeros((max(len(self.a), len(self.b)) - 1, x.shape[1]))
        out, self.zi = _lfilter(self.b, self.a, x, axis=0, zi=self.zi)
        return out


class ExponentialSmoother:
    """Streaming first-order low-pass ``s(k) = a s(k-1) + (1 - a) x(k)``,
    ``a = exp(-1 / (tau f_s))`` (block exact; starts from the first sample's value)."""

    def __init__(self, tau_s: float, sample_rate_hz: float):
        self.a = float(np.exp(-1.0 / (float(tau_s) * float(sample_rate_hz))))
        self.zi = None

    def reset(self) -> None:
        self.zi = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape[0] == 0:
            return x.copy()
        if self.zi is None:
            self.zi = (self.a * x[0])[None, :]
        out, self.zi = _lfilter([1.0 - self.a], [1.0, -self.a], x, axis=0, zi=self.zi)
        return out


def complex_columns(g: np.ndarray) -> np.ndarray:
    """Real (2 p, 2) basis of ``{g c : c complex}`` in ``[Re; Im]`` coordinates."""
    g = np.asarray(g, dtype=complex)
    return np.column_stack([np.concatenate([g.real, g.imag]),
                            np.concatenate([-g.imag, g.real])])


def orthonormal(B: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Orthonormal basis (d, r) of the column span of B (rank r by relative SVD)."""
    U, s, _ = np.linalg.svd(np.asarray(B, dtype=float), full_matrices=False)
    r = int(np.sum(s > rtol * s[0])) if s.size and s[0] > 0 else 0
    return U[:, :r]


def subspace_mismatch(z: np.ndarray, idx: np.ndarray, bases: list[list[np.ndarray]]):
    """(k, H) mismatches ``m_h`` (module docstring) of features ``z`` (k, d).

    ``bases[j][h]`` is the orthonormal basis of hypothesis h at speed-grid point j;
    sample k uses grid point ``idx[k]``.
    """
    z = np.asarray(z, dtype=float)
    H = len(bases[0]) if bases else 0
    out = np.empty((z.shape[0], H))
    total = np.einsum("kd,kd->k", z, z)
    for j in np.unique(idx):
        rows = np.flatnonzero(idx == j)
        zj = z[rows]
        for h, Q in enumerate(bases[int(j)]):
            proj = zj @ Q
            out[rows, h] = 0.5 * (total[rows] - np.einsum("kr,kr->k", proj, proj) + Q.shape[1])
    return out
