"""Time integration of a rotor with state- or angle-dependent fault forces (crack, rub, ...).

The linear truth path (:mod:`rotorfdi_bench.sim.integrators`) is exact for
``x' = A_G(Omega) x + inputs``. The fault physics of :mod:`rotorfdi_bench.sim.crack`,
:mod:`rotorfdi_bench.sim.misalignment` and :mod:`rotorfdi_bench.sim.rub` add a
generalised force that depends on the rotation angle and (crack, rub) on the state:

.. math::

    \\dot x = (A_0 + \\Omega(t) A_g) x + \\sum_i b_i(t, \\phi, \\Omega, x),

with each ``b_i`` a state-space force contribution (``RotorStateSpace.force_input`` of
the FE force). :func:`simulate_forced` integrates it with the classical fourth-order
Runge-Kutta method on a fixed step ``h = 1 / (sample_rate_hz * substeps)`` (local error
O(h^5)); the fault forces are smooth (the rub contact is smoothed, see
:mod:`rotorfdi_bench.sim.rub`), so the fixed-step method converges at its order. The
step must resolve the fastest retained mode and the contact: ``h |lambda_max| < 2.8``
(RK4 stability), checked before integrating.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..physics.statespace import RotorStateSpace
from ..utils.validation import check_int, check_positive

__all__ = ["StateForce", "ForcedResult", "simulate_forced", "simulate_deviation",
           "check_rk4_step", "constant_speed", "UnbalanceForce"]

#: A force contribution ``(t_s, angle_rad, speed_rad_s, x) -> dx/dt`` part, shape (n_states,).
StateForce = Callable[[float, float, float, np.ndarray], np.ndarray]

#: RK4's stability limit on the negative real axis is 2.785; keep a margin.
_RK4_STABILITY = 2.5


def constant_speed(speed_rad_s: float, angle0_rad: float = 0.0):
    """``t -> (angle, speed)`` of a constant spin speed (rad/s) from ``angle0_rad``."""
    w, a0 = float(speed_rad_s), float(angle0_rad)
    return lambda t: (a0 + w * t, w)


class UnbalanceForce:
    """State-space force ``E_D w`` of a layout of unbalances at (locally) constant speed.

    ``w = Omega^2 [cos phi, sin phi]`` (the angular-acceleration terms of
    :class:`~rotorfdi_bench.physics.components.Unbalance` are left out: the callers of
    :func:`simulate_forced` run at constant speed).
    """

    def __init__(self, model: RotorStateSpace, unbalances):
        self.E = model.unbalance_input(list(unbalances))

    def __call__(self, t, angle_rad, speed_rad_s, x):
        return self.E @ (speed_rad_s**2 * np.array([np.cos(angle_rad), np.sin(angle_rad)]))


@dataclass
class ForcedResult:
    """States (n_samples, n_states) and outputs y = C x (n_samples, n_y) at the sample times."""

    t_s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    angle_rad: np.ndarray
    speed_rad_s: np.ndarray


def check_rk4_step(model: RotorStateSpace, step_s: float, speed_rad_s: float,
                   what: str = "substeps") -> None:
    """ValueError unless ``step_s |lambda_max(A_G(speed))| <= 2.5`` (RK4 stability margin)."""
    lam = float(np.abs(np.linalg.eigvals(model.A(float(speed_rad_s)))).max())
    if step_s * lam > _RK4_STABILITY:
        raise ValueError(f"{what}: RK4 step {step_s:.3g} s is too long for the fastest mode "
                         f"({lam:.3g} rad/s); it needs h |lambda| <= {_RK4_STABILITY}, i.e. a "
                         f"step <= {_RK4_STABILITY / lam:.3g} s")


def simulate_deviation(
    model: RotorStateSpace,
    forces: Sequence[StateForce],
    x_lin: np.ndarray,
    angle_rad: np.ndarray,
    speed_rad_s: np.ndarray,
    fine_step_s: float,
    substeps: int,
    start_sample: int,
) -> np.ndarray:
    """Output deviation ``C e`` (n_samples, n_y) of the deviation form (module docstring).

    Parameters
    ----------
    model : RotorStateSpace
        Truth model (its A0, Ag and C).
    forces : sequence of StateForce
        Fault forces ``f(t, angle, speed, x)`` (state derivatives).
    x_lin : (m, n_states) ndarray
        Linear-path states on the fine grid ``t_j = j fine_step_s``, with
        ``m = 2 substeps (n_samples - 1) + 1`` (RK4 evaluates steps of ``2 fine_step_s`` at
        their start, middle and end).
    angle_rad, speed_rad_s : (m,) ndarray
        Rotation angle (rad) and speed (rad/s) on the fine grid.
    fine_step_s : float
        Fine-grid step (s): a sample interval is ``2 substeps fine_step_s``.
    substeps : int
        RK4 steps per sample (>= 1).
    start_sample : int
        First sample of the fault (e = 0 up to and including it).
    """
    substeps = check_int("substeps", substeps, 1)
    hf = check_positive("fine_step_s", fine_step_s, "s")
    m = x_lin.shape[0]
    if (m - 1) % (2 * substeps):
        raise ValueError(f"x_lin must have 2 substeps (n_samples - 1) + 1 rows, got {m}")
    n_samples = (m - 1) // (2 * substeps) + 1
    out = np.zeros((n_samples, model.n_outputs))
    k0 = check_int("start_sample", start_sample, 0)
    if k0 >= n_samples - 1 or not forces:
        return out
    check_rk4_step(model, 2 * hf, float(np.max(speed_rad_s)))
    A0, Ag, C = model.A0, model.Ag, model.C
    h = 2.0 * hf
    t_f = np.arange(m) * hf

    # at constant speed one matrix A_G(Omega) serves every step
    A_const = A0 + speed_rad_s[0] * Ag if np.all(speed_rad_s == speed_rad_s[0]) else None

    # the times, angles and speeds as Python floats: the forces' scalar arithmetic on
    # them is that of numpy's float64 scalars (the same bits) at a fraction of the cost
    t_l, angle_l, speed_l = t_f.tolist(), angle_rad.tolist(), speed_rad_s.tolist()

    def rhs(j: int, e: np.ndarray) -> np.ndarray:
        x = x_lin[j] + e
        d = A_const @ e if A_const is not None else A0 @ e + speed_l[j] * (Ag @ e)
        for f in forces:
            d += f(t_l[j], angle_l[j], speed_l[j], x)
        return d

    e = np.zeros(model.n_states)
    per = 2 * substeps
    for k in range(k0, n_samples - 1):
        for s in range(substeps):
            j = k * per + 2 * s
            k1 = rhs(j, e)
            k2 = rhs(j + 1, e + 0.5 * h * k1)
            k3 = rhs(j + 1, e + 0.5 * h * k2)
            k4 = rhs(j + 2, e + h * k3)
            e = e + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if not np.all(np.isfinite(e)):
            raise FloatingPointError(f"simulate_deviation: state not finite at sample {k + 1}")
        out[k + 1] = C @ e
    return out


def simulate_forced(
    model: RotorStateSpace,
    forces: Sequence[StateForce],
    sample_rate_hz: float,
    n_samples: int,
    rotation: Callable[[float], tuple[float, float]],
    x0: np.ndarray | None = None,
    substeps: int = 8,
    max_speed_rad_s: float | None = None,
) -> ForcedResult:
    """RK4 integration of ``x' = A_G(Omega(t)) x + sum(forces)``, sampled at ``sample_rate_hz``.

    Parameters
    ----------
    model : RotorStateSpace
        Truth model (modal or full).
    forces : sequence of StateForce
        Force contributions ``f(t, angle, speed, x)`` returning state derivatives.
    sample_rate_hz : float
        Output rate in Hz (> 0); sample k is at t = k / sample_rate_hz.
    n_samples : int
        Number of samples (>= 1).
    rotation : callable
        ``t -> (angle_rad, speed_rad_s)``, e.g. :func:`constant_speed`.
    x0 : (n_states,) array, optional
        Initial state (default zero).
    substeps : int
        RK4 steps per sample (>= 1).
    max_speed_rad_s : float, optional
        Highest speed of the run, for the stability check (default: the speed at t = 0).

    Notes
    -----
    The state products are BLAS matrix-vector products, which a multi-threaded BLAS
    splits by its thread count: the last bits of the result can then depend on it
    (measured: a breathing-crack run of 1200 samples, 4 substeps each, on the 16-state
    model gives outputs 8e-13 of their peak apart with 1 and 2 OpenBLAS threads: rounding
    differences, grown by the integration). The suites' episodes do not use this function
    (the nonlinear faults run :func:`simulate_deviation`, whose episodes are the same bits
    with 1 and 2 threads); for bit-reproducible results here, pin the BLAS to one thread
    (``OPENBLAS_NUM_THREADS=1``), as the runner's workers do.
    """
    fs = check_positive("sample_rate_hz", sample_rate_hz, "Hz")
    n_samples = check_int("n_samples", n_samples, 1)
    substeps = check_int("substeps", substeps, 1)
    n = model.n_states
    x = np.zeros(n) if x0 is None else np.array(x0, dtype=float).reshape(n)
    h = 1.0 / (fs * substeps)
    w_max = rotation(0.0)[1] if max_speed_rad_s is None else float(max_speed_rad_s)
    lam = np.abs(np.linalg.eigvals(model.A(w_max))).max()
    if h * lam > _RK4_STABILITY:
        need = int(np.ceil(lam / (fs * _RK4_STABILITY)))
        raise ValueError(f"substeps={substeps} is too few for the fastest mode ({lam:.3g} rad/s): "
                         f"RK4 needs h |lambda| < {_RK4_STABILITY}, i.e. substeps >= {need}")

    def rhs(t: float, state: np.ndarray) -> np.ndarray:
        angle, speed = rotation(t)
        out = model.A0 @ state + speed * (model.Ag @ state)
        for f in forces:
            out = out + f(t, angle, speed, state)
        return out

    xs = np.empty((n_samples, n))
    angles = np.empty(n_samples)
    speeds = np.empty(n_samples)
    t = 0.0
    for k in range(n_samples):
        xs[k] = x
        angles[k], speeds[k] = rotation(k / fs)
        if k == n_samples - 1:
            break
        for j in range(substeps):
            t = (k * substeps + j) * h
            k1 = rhs(t, x)
            k2 = rhs(t + 0.5 * h, x + 0.5 * h * k1)
            k3 = rhs(t + 0.5 * h, x + 0.5 * h * k2)
            k4 = rhs(t + h, x + h * k3)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if not np.all(np.isfinite(x)):
            raise FloatingPointError(f"simulate_forced: state not finite at t = {(k + 1) / fs} s")
    t_s = np.arange(n_samples) / fs
    return ForcedResult(t_s, xs, xs @ model.C.T, angles, speeds)
