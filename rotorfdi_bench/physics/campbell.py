"""Campbell diagram, whirl direction and synchronous critical speeds.

Whirl direction: a mode with eigenvalue :math:`i\\omega` (omega > 0) and complex
translations :math:`x = a e^{i\\omega t}, y = b e^{i\\omega t}` whirls forward
(in the sense of the spin, from +x towards +y) when
:math:`\\sum \\operatorname{Im}(\\bar a\\, b) < 0` over all nodes, backward
otherwise.

Critical speeds (1x crossings) of the undamped rotor are computed exactly,
without sweeping: iOmega is an eigenvalue at spin speed Omega iff

.. math::

    K v = \\Omega^2 (M - i G) v,

a Hermitian-definite pencil (G is skew, so -iG is Hermitian, and K > 0)
solved with ``scipy.linalg.eigh``. Each root is then classified forward or
backward by its mode shape.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.optimize import linear_sum_assignment

from ..utils.validation import check_int
from .fe import DOF_PER_NODE
from .rotor import RotorModel
from .statespace import RotorStateSpace

__all__ = [
    "CampbellDiagram",
    "campbell_diagram",
    "critical_speeds",
    "whirl_direction",
    "plot_campbell",
]


def whirl_direction(q: np.ndarray) -> int:
    """+1 forward, -1 backward, for complex FE displacement vectors ``q`` (n_dof,)."""
    a = q[0::DOF_PER_NODE]
    b = q[1::DOF_PER_NODE]
    s = float(np.sum(np.imag(np.conj(a) * b)))
    return 1 if s < 0 else -1


@dataclass
class CampbellDiagram:
    """Damped whirl frequencies versus spin speed, tracked branch by branch.

    Attributes
    ----------
    speeds_rad_s : (n_speeds,) ndarray
    frequencies_hz : (n_speeds, n_branches) ndarray
        Damped natural frequency Im(lambda)/(2 pi) of each tracked branch; branch j
        is the j-th lowest mode at the first speed, followed by MAC.
    damping_ratios : (n_speeds, n_branches) ndarray
        -Re(lambda)/abs(lambda).
    whirl : (n_speeds, n_branches) ndarray of int
        +1 forward, -1 backward.
    """

    speeds_rad_s: np.ndarray
    frequencies_hz: np.ndarray
    damping_ratios: np.ndarray
    whirl: np.ndarray

    def synchronous_crossings_hz(self, whirl: int = +1, harmonic: float = 1.0) -> np.ndarray:
        """Speeds (Hz) where a branch of the given whirl crosses ``harmonic`` x speed.

        Linear interpolation between grid speeds; use :func:`critical_speeds` for the
        exact undamped values.
        """
        s_hz = self.speeds_rad_s / (2 * np.pi)
        out = []
        for j in range(self.frequencies_hz.shape[1]):
            g = self.frequencies_hz[:, j] - harmonic * s_hz
            for i in range(len(s_hz) - 1):
                if self.whirl[i, j] != whirl and self.whirl[i + 1, j] != whirl:
                    continue
                if g[i] == 0 or g[i] * g[i + 1] < 0:
                    t = g[i] / (g[i] - g[i + 1]) if g[i] != g[i + 1] else 0.0
                    out.append(s_hz[i] + t * (s_hz[i + 1] - s_hz[i]))
        return np.sort(np.array(out))


def _modes_at(model: RotorStateSpace, omega: float, n_branches: int):
    lam, vec = sla.eig(model.A(omega))
    keep = lam.imag > 1e-9
    lam, vec = lam[keep], vec[:, keep]
    order = np.argsort(lam.imag)[:n_branches]
    lam, vec = lam[order], vec[:, order]
    half = model.n_states // 2
    q = model.position_basis @ vec[:half]
    q = q / np.linalg.norm(q, axis=0)
    return lam, q


def campbell_diagram(model: RotorStateSpace, speeds_rad_s, n_branches: int = 8) -> CampbellDiagram:
    """Whirl frequencies of ``model`` over ``speeds_rad_s``, with mode tracking.

    Branches are matched from one speed to the next by maximum modal assurance
    criterion (MAC) between complex mode shapes (Hungarian assignment), so
    crossing branches keep their identity.

    Parameters
    ----------
    model : RotorStateSpace
    speeds_rad_s : array_like
        Increasing spin speeds in rad/s (>= 0).
    n_branches : int
        Number of lowest-frequency oscillatory modes to follow.
    """
    speeds = np.asarray(speeds_rad_s, dtype=float)
    if speeds.ndim != 1 or speeds.size < 1 or np.any(np.diff(speeds) <= 0) or speeds[0] < 0:
        raise ValueError("speeds_rad_s must be a 1-D increasing array of speeds >= 0 rad/s")
    max_branches = model.n_states // 2
    check_int("n_branches", n_branches, 1, max_branches)
    # Track extra branches: a branch from higher up (e.g. a backward branch
    # falling with speed) may enter the lowest n_branches and must not steal
    # the identity of a tracked one.
    n_track = min(max_branches, 2 * n_branches + 4)
    freqs = np.empty((speeds.size, n_track))
    zetas = np.empty_like(freqs)
    whirl = np.empty((speeds.size, n_track), dtype=int)
    prev_q = None
    for i, om in enumerate(speeds):
        lam, q = _modes_at(model, om, n_track)
        if prev_q is not None and q.shape[1] == prev_q.shape[1]:
            mac = np.abs(prev_q.conj().T @ q) ** 2
            _, col = linear_sum_assignment(-mac)
            lam, q = lam[col], q[:, col]
        freqs[i] = lam.imag / (2 * np.pi)
        zetas[i] = -lam.real / np.abs(lam)
        whirl[i] = [whirl_direction(q[:, j]) for j in range(q.shape[1])]
        prev_q = q
    # branches are labelled by their order at the first speed
    return CampbellDiagram(
        speeds, freqs[:, :n_branches], zetas[:, :n_branches], whirl[:, :n_branches]
    )


def critical_speeds(
    rotor: RotorModel, speed_max_rad_s: float = np.inf, whirl: int | None = +1
) -> np.ndarray:
    """Undamped synchronous (1x) critical speeds in rad/s, ascending.

    Parameters
    ----------
    rotor : RotorModel
        FE model; K must be symmetric positive definite (no cross-coupled
        bearing stiffness).
    speed_max_rad_s : float
        Return only speeds up to this value.
    whirl : {+1, -1, None}
        +1 forward-whirl crossings (the resonances an unbalance excites),
        -1 backward, None both.
    """
    K = rotor.K
    if not np.allclose(K, K.T, rtol=0, atol=1e-9 * np.abs(K).max()):
        raise ValueError("critical_speeds needs a symmetric K (no cross-coupled bearing stiffness)")
    mu, vec = sla.eigh(rotor.M - 1j * rotor.G, K)
    out = []
    for j in np.flatnonzero(mu > 0):
        omega = 1.0 / np.sqrt(mu[j])
        if omega > speed_max_rad_s:
            continue
        if whirl is None or whirl_direction(vec[:, j]) == whirl:
            out.append(omega)
    return np.sort(np.array(out))


def plot_campbell(diagram: CampbellDiagram, ax=None, critical_speeds_hz=None, title=None):
    """Matplotlib Campbell plot: forward whirl solid, backward dashed, 1x line.

    The bottom and left axes are in Hz; a top axis gives the spin speed and a right axis
    the whirl frequency in rad/s (the unit of the command line and the environment),
    omega = 2 pi f. Critical speeds are annotated in both units.

    Returns the matplotlib Axes (the Hz axes; the secondary axes are its children).
    """
    import matplotlib

    if ax is None:
        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(7, 5))
    s_hz = diagram.speeds_rad_s / (2 * np.pi)
    for j in range(diagram.frequencies_hz.shape[1]):
        f = diagram.frequencies_hz[:, j]
        fw = np.where(diagram.whirl[:, j] > 0, f, np.nan)
        bw = np.where(diagram.whirl[:, j] < 0, f, np.nan)
        ax.plot(s_hz, fw, "-", color="C0", lw=1.5, label="forward whirl" if j == 0 else None)
        ax.plot(s_hz, bw, "--", color="C1", lw=1.5, label="backward whirl" if j == 0 else None)
    ax.plot(s_hz, s_hz, ":", color="k", lw=1, label="1x")
    if critical_speeds_hz is not None:
        for k, c in enumerate(critical_speeds_hz):
            ax.plot([c], [c], "o", color="C3", ms=6, label="critical speed" if k == 0 else None)
            ax.annotate(f"{c:.1f} Hz = {2 * np.pi * c:.0f} rad/s", (c, c),
                        textcoords="offset points", xytext=(6, -12))
    ax.set_xlabel("spin speed  Omega / (2 pi)  [Hz]")
    ax.set_ylabel("whirl frequency  [Hz]")
    to_rad, to_hz = (lambda f: 2 * np.pi * f), (lambda w: w / (2 * np.pi))
    ax.secondary_xaxis("top", functions=(to_rad, to_hz)).set_xlabel(
        "spin speed  Omega  [rad/s]")
    ax.secondary_yaxis("right", functions=(to_rad, to_hz)).set_ylabel(
        "whirl frequency  [rad/s]")
    ax.set_xlim(s_hz[0], s_hz[-1])
    top = np.nanmax(diagram.frequencies_hz)
    ax.set_ylim(0, min(top * 1.05, max(3 * s_hz[-1], 1.0)))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left")
    if title:
        ax.set_title(title)
    return ax
