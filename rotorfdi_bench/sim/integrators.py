"""Time simulation of the truth model: :func:`simulate` (one episode) and :func:`simulate_batch`.

The truth dynamics and the types (:class:`~rotorfdi_bench.sim.system.TruthSystem`,
:class:`~rotorfdi_bench.sim.system.FaultTiming`,
:class:`~rotorfdi_bench.sim.system.SimulationResult`) are in
:mod:`rotorfdi_bench.sim.system`, the speed profiles in :mod:`rotorfdi_bench.sim.profiles`.
Two paths:

* ``"exact"`` (:mod:`rotorfdi_bench.sim.exact`): at constant speed without actuator
  input, one matrix exponential of the system augmented by the unbalance oscillator
  propagates the sinusoidal forcing exactly; the samples come from a lifted recursion;
* ``"variable"`` (:mod:`rotorfdi_bench.sim.variable`): one exponential step per sample
  (exponential midpoint rule and exponential quadrature of the forcing), matrices
  tabulated on a speed grid.

Both paths exist for one episode (:func:`simulate`) and for a list of
episodes (:func:`simulate_batch`), which gives results identical to one by
one (it shares work, e.g. the tabulated matrices of identical systems).
"""

from __future__ import annotations

import numpy as np

from ..utils.validation import check_choice, check_int, check_positive
from .exact import exact_signature, simulate_exact_group
from .profiles import ConstantSpeed, SpeedProfile
from .system import FaultTiming, SimulationResult, TruthSystem, steady_states
from .variable import simulate_variable

__all__ = ["simulate", "simulate_batch"]


def _check_common(
    system: TruthSystem, n_samples: int, sample_rate_hz: float, u
) -> np.ndarray | None:
    check_int("n_samples", n_samples, 1)
    check_positive("sample_rate_hz", sample_rate_hz, "Hz")
    if u is None:
        return None
    u = np.asarray(u, dtype=float)
    if u.shape != (n_samples, system.n_inputs):
        raise ValueError(f"u must have shape ({n_samples}, {system.n_inputs}), got {u.shape}")
    if not np.any(u):
        return None
    return u


class _SteadyStart(tuple):
    """``x0 = "steady"`` pending: the arguments of :func:`steady_state`, solved per batch."""


def _check_options(method, grid_step_rad_s, bearing_ramp_stages) -> None:
    check_choice("method", method, ("auto", "exact", "variable"))
    check_positive("grid_step_rad_s", grid_step_rad_s, "rad/s")
    check_int("bearing_ramp_stages", bearing_ramp_stages, 1)


def _prepare(
    system,
    profile,
    n_samples,
    sample_rate_hz,
    timing,
    u,
    x0,
    method,
    grid_step_rad_s,
    bearing_ramp_stages,
    t,
    rows=None,
):
    """Checks and set-up of one episode; ``t`` = the sample times (shared by a batch).

    The fault level is None when the fault never acts (all zero). ``rows`` = (angle, speed,
    level) rows of the batch's arrays (:func:`_prepare_all`): a constant-speed profile
    writes its samples there (the same numbers as ``profile.evaluate(t)``, without three
    temporaries), and the returned angle and speed are then None; an acting fault's level
    is written to its row (zeros otherwise) and returned as None.
    """
    timing = timing or FaultTiming()
    if rows is None:
        u = _check_common(system, n_samples, sample_rate_hz, u)
        _check_options(method, grid_step_rad_s, bearing_ramp_stages)
    elif u is not None:  # a batch (_prepare_all): sizes and options checked there
        u = _check_common(system, n_samples, sample_rate_hz, u)
    exact = method == "exact" or (method == "auto" and profile.is_constant and u is None)
    if exact and not profile.is_constant:
        raise ValueError("method='exact' needs a constant speed profile")
    if exact and u is not None:
        raise ValueError(
            "method='exact' supports u = 0 only; use method='variable' with actuator input"
        )
    h = 1.0 / float(sample_rate_hz)
    if rows is not None and type(profile) is ConstantSpeed:
        # phase + Omega t, Omega (ConstantSpeed.evaluate, written in place: the same bits)
        phi, om = rows[:2]
        np.multiply(profile.omega_rad_s, t, out=phi)
        phi += profile.phase_rad
        om.fill(profile.omega_rad_s)
        phi0, om0, al0 = float(profile.phase_rad + 0.0), float(profile.omega_rad_s), 0.0
        samples = (None, None)
    else:
        phi, om, al = profile.evaluate(t)
        phi0, om0, al0 = float(phi[0]), float(om[0]), float(al[0])
        samples = (phi, om)
    if isinstance(x0, str):
        if x0 != "steady":
            raise ValueError(f"x0 must be an array or 'steady', got {x0!r}")
        r0 = timing.level_at(0.0, h)
        x0 = _SteadyStart((system, om0, phi0, al0, r0, r0))
    else:
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (system.n_states,):
            raise ValueError(f"x0 must have shape ({system.n_states},), got {x0.shape}")
    level = None
    if timing.onset_index < n_samples:
        if rows is None:
            level = timing.level(t, h)
        else:
            timing.level(t, h, out=rows[2])
    return exact, timing, u, x0, (*samples, level)


def _prepare_all(systems, profiles, n_samples, sample_rate_hz, timings, us, x0s, options):
    """:func:`_prepare` of every episode; the sampled angle, speed and level as (N, n) arrays.

    One allocation each (large ones get huge pages) instead of 3 N fresh ones, whose first
    touch (page faults) cost about a third of a batch's time on the shared machine; the
    levels start as calloc'd zeros, written only for episodes whose fault acts.
    """
    check_int("n_samples", n_samples, 1)
    check_positive("sample_rate_hz", sample_rate_hz, "Hz")
    N = len(systems)
    t = np.arange(n_samples) * (1.0 / float(sample_rate_hz))
    angles, speeds = (np.empty((N, n_samples)) for _ in range(2))
    levels = np.zeros((N, n_samples))
    prepared = []
    checked = False
    for i, (s, p, tm, u, x0) in enumerate(zip(systems, profiles, timings, us, x0s, strict=True)):
        if not checked:  # the options once (after the first episode's input, as before)
            _check_common(s, n_samples, sample_rate_hz, u)
            _check_options(*options)
            checked = True
        # an acting fault's level is written into levels[i] (the rows): none is returned
        *head, (phi, om, _) = _prepare(s, p, n_samples, sample_rate_hz, tm, u, x0, *options,
                                       t, (angles[i], speeds[i], levels[i]))
        if phi is not None:
            angles[i], speeds[i] = phi, om
        prepared.append(tuple(head))
    # the steady starts of all episodes in one stacked solve (same bits as one by one)
    starts = [i for i, head in enumerate(prepared) if isinstance(head[3], _SteadyStart)]
    x0s = steady_states([prepared[i][3] for i in starts])
    for i, x0 in zip(starts, x0s, strict=True):
        prepared[i] = (*prepared[i][:3], x0)
    return angles, speeds, levels, prepared


def simulate(
    system: TruthSystem,
    profile: SpeedProfile,
    n_samples: int,
    sample_rate_hz: float,
    timing: FaultTiming | None = None,
    u: np.ndarray | None = None,
    x0: np.ndarray | str = "steady",
    method: str = "auto",
    grid_step_rad_s: float = 1.0,
    bearing_ramp_stages: int = 20,
    cache: dict | None = None,
) -> SimulationResult:
    """Sampled noise-free response of ``system`` driven by its unbalance along ``profile``.

    Parameters
    ----------
    system : TruthSystem
    profile : SpeedProfile
        Speed, angle and angular acceleration (analytic).
    n_samples : int
        Samples at t_k = k / sample_rate_hz, k = 0..n_samples-1.
    sample_rate_hz : float
        Hz.
    timing : FaultTiming, optional
        When ``system.E_fault`` / ``system.dA_fault`` act (default: never).
    u : (n_samples, n_u) ndarray, optional
        Actuator voltages (V), zero-order hold; default 0.
    x0 : (n,) ndarray or ``"steady"``
        Initial state; ``"steady"`` (default) starts in the (quasi-)steady
        unbalance response at t = 0, so episodes have no start-up transient.
    method : ``"auto"`` | ``"exact"`` | ``"variable"``
        ``"auto"`` uses the exact path when the speed is constant and u = 0.
    grid_step_rad_s : float
        Tabulation step of the variable-speed path, rad/s.
    bearing_ramp_stages : int
        Staircase steps of an incipient bearing fault (>= 1).
    cache : dict, optional
        Memo for discretised matrices (shared within a batch).
    """
    return simulate_batch(
        [system],
        [profile],
        n_samples,
        sample_rate_hz,
        timings=[timing],
        us=[u],
        x0s=[x0],
        method=method,
        grid_step_rad_s=grid_step_rad_s,
        bearing_ramp_stages=bearing_ramp_stages,
        cache=cache,
    )[0]


#: Episodes per stacked exact-path computation (one huge stack of matrices falls out of
#: the CPU caches).
_STACK = 16


def simulate_batch(
    systems,
    profiles,
    n_samples: int,
    sample_rate_hz: float,
    timings=None,
    us=None,
    x0s=None,
    method: str = "auto",
    grid_step_rad_s: float = 1.0,
    bearing_ramp_stages: int = 20,
    cache: dict | None = None,
) -> list[SimulationResult]:
    """:func:`simulate` for many episodes; results identical to one-by-one calls.

    Constant-speed episodes with the same fault-piece layout are propagated as
    one stack of systems (:func:`_lifted`); discretised matrices are shared
    between episodes with the same ``TruthSystem`` object and speed. A single
    :func:`simulate` call is a batch of one, so the arithmetic is the same. The
    results share memory: the ``y`` of the constant-speed episodes of one stack layout
    are rows of one array, as the angles, speeds and levels of all episodes are.
    """
    systems = list(systems)
    profiles = list(profiles)
    N = len(systems)
    if len(profiles) != N:
        raise ValueError(f"profiles must have one entry per system ({N}), got {len(profiles)}")
    timings = [None] * N if timings is None else list(timings)
    us = [None] * N if us is None else list(us)
    x0s = ["steady"] * N if x0s is None else list(x0s)
    for name, lst in (("timings", timings), ("us", us), ("x0s", x0s)):
        if len(lst) != N:
            raise ValueError(f"{name} must have one entry per system ({N}), got {len(lst)}")
    cache = {} if cache is None else cache
    angles, speeds, levels, prepared = _prepare_all(
        systems,
        profiles,
        n_samples,
        sample_rate_hz,
        timings,
        us,
        x0s,
        (method, grid_step_rad_s, bearing_ramp_stages),
    )
    h = 1.0 / float(sample_rate_hz)
    outputs: list[tuple | None] = [None] * N
    groups: dict[tuple, list[int]] = {}
    for i, (exact, timing, u, x0) in enumerate(prepared):
        if exact:
            sig = exact_signature(systems[i], n_samples, timing, bearing_ramp_stages)
            groups.setdefault(sig, []).append(i)
        else:
            outputs[i] = simulate_variable(
                systems[i],
                profiles[i],
                n_samples,
                h,
                timing,
                x0,
                u,
                grid_step_rad_s,
                bearing_ramp_stages,
                cache,
            )
    for group in groups.values():
        items = [(systems[i], profiles[i], prepared[i][1], prepared[i][3]) for i in group]
        outs = simulate_exact_group(items, n_samples, h, bearing_ramp_stages, cache, _STACK)
        for i, out in zip(group, outs, strict=True):
            outputs[i] = out
    return [
        SimulationResult(y, angles[i], speeds[i], xf, levels[i])
        for i, (y, xf) in enumerate(outputs)
    ]
