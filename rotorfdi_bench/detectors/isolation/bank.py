"""``uio-bank``: a bank of unknown input observers with structured residuals.

Detection is that of the ``uio`` detector (:class:`~rotorfdi_bench.detectors.uio.UIODetector`):
one UIO on the zero-speed model decoupling the estimated unknown-input directions E
(gyroscopic effect and healthy unbalance forcing). Isolation adds one UIO per hypothesis
h (Frank, "Fault diagnosis in dynamic systems using analytical and knowledge-based
redundancy", Automatica 26, 1990; Chen & Patton, *Robust Model-Based Fault Diagnosis
for Dynamic Systems*, 1999, ch. 3), each **insensitive to fault h** and sensitive to the
others, all on the bank's design model ``A_b`` with its own estimated directions ``E_b``
(``model="mid_speed"``, default: ``A_b = A_G(Omega_m)`` at the middle of the kit's speed
range, ``E_b`` estimated on the physical model (unbalances only); ``"zero_speed"``: the
detection UIO's ``A = A_G(0)`` and E. With the zero-speed model the fault's *own*
gyroscopic moments are an undecoupled input, so the residual that should stay quiet
under fault h grows with the fault's steady-state response):

* process fault at plane h (a disc, mid-shaft, a bearing; :mod:`.subspace`): a UIO
  that also decouples the fault's direction, ``E_h = [E_b, F_h]`` (the dedicated
  observer scheme turned around: the residual of h stays quiet under fault h). E acts
  on the modal positions (``eta' = eta_dot + d``); a synchronous force ``F_h`` at
  ``Omega_m`` enters the same position outputs as the position input ``d(t) = Re(d_c
  e^{i phi})`` with ``d_c`` solving ``[(i Omega_m - A_b)^-1 S_p d_c]_pos = [(i Omega_m -
  A_b)^-1 F_h [1, -i]^T]_pos``, so ``F_h = S_p [Re d_c, Im d_c]`` (two columns, exact
  at ``Omega_m``);
* sensor fault on sensor i: the generalised observer scheme, a UIO driven by every
  sensor but i (``C_i`` = C without row i), so sensor i cannot affect it.

Existence, checked per hypothesis and reported in ``design_info_["existence"]``:
``rank(C_h E_h) = rank(E_h)``, ``(C_h, T_h A)`` detectable
(:func:`~rotorfdi_bench.detectors.uio.check_uio_existence`), and ``rank(C_h E_h) <
p_h`` (at least one output combination left free, else the residual is identically
zero). A hypothesis that fails is left out of the bank with its reason (for example with
4 sensors and a 2-column E, ``E_h`` has 4 columns: no free output for a process
hypothesis). The *fault signature table* ``S[h][j]`` (1: residual h responds to fault j)
is computed from the same ranks: residual h sees process fault j iff ``rank(C_h [E_h,
F_j]) > rank(C_h E_h)`` and sensor fault j iff ``e_j`` (in the outputs of h) is not in
``span(C_h E_h)``.

Residual set (``bank_residuals``): by default one observer for every isolable class of
the sensor set, also for the classes not asked for in ``hypotheses`` (every residual
carries information about every fault; only ``hypotheses`` are reported, each needs its
own observer).

Directional decision (``decision="directional"``, default), calibrated on fault-free
design-kit data only. The bank's residuals are stacked, ``z(k) = W [r_1(k); ...;
r_H(k)]``, and whitened with ``W = L^-1``, ``L L^T`` the second-moment matrix of the
stacked residual over the kit's fault-free calibration episodes (after the warm-up):
healthy, ``z`` is white, and the directions in which the healthy residual is large
(the rig's own unbalance response not quite decoupled) weigh little. A fault of class j
moves ``z`` within a known subspace, computed from the bank's model ``A_b`` and each
observer's steady-state gain from y to r, ``R_h(s)`` (``gain_from_y``):

* process fault at plane j, speed Omega: ``z = Re(v_j c e^{i phi})``, ``v_j = W [R_h(i
  Omega) (C (i Omega I - A_b)^-1 F_j [1, -i]^T Omega^2)_{outputs of h}]_h`` (c the
  unknown complex unbalance; the plane's own block is ~0 by design - the structured
  part of the signature - the others give its direction);
* sensor fault on sensor i: ``z`` in ``span W [R_h(i Omega) e_i, R_h(0) e_i, R_h(inf)
  e_i]_h`` (real and imaginary part of the 1x part - gain, frozen value -, the slow part
  - bias, drift - and the direct feed-through for any faster time course - noise, an
  abrupt step); its own block is exactly 0 (generalised scheme).

The mismatch of class j is the least-squares misfit ``(||z||^2 - ||Q_j^T z||^2 +
k_j) / 2`` of :func:`~rotorfdi_bench.detectors.isolation.subspace.subspace_mismatch`
(``Q_j`` an orthonormal basis, ``k_j`` its dimension), smoothed by a first-order
low-pass of time constant ``directional_window_s``; at varying speed ``v_j`` is tabulated
on ``n_signature_speeds`` speeds (nearest is used; frequency responses only, no
simulation). This is the directional-residual isolation of Gertler (1998, ch. 7) applied
to the structured residuals of the bank.

Signature-table decision (``decision="signature_table"``, the rule of bank version 1):
every hypothesis residual has its own
:class:`~rotorfdi_bench.detectors.evaluation.ResidualEvaluator` (the detector's
evaluation parameters; its threshold ``tau_h`` from the kit's fault-free calibration
episodes), giving ``rho_h(k) = score_h(k) / tau_h``. The mismatch of class j with the
signature table is ``m_j = kappa (sum_{S[h][j]=0} rho_h + sum_{S[h][j]=1} max(0, 1 -
rho_h))`` (residuals expected quiet but loud, expected loud but quiet; ``kappa = 2``).
Both rules report the class of least mismatch
(:mod:`rotorfdi_bench.detectors.isolation.base`). Why the binary rule is weak on
``isolation-mixed`` (measured, README "Fault isolation"): at the first alarm (1-6 ms
after an abrupt onset) the windowed RMS ``rho_h`` of every hypothesis residual is still
at its healthy level, and a large fault leaks into the residual that should stay quiet
(the 30 g mm mid-shaft unbalance: the rig's response differs from the nominal model's by
4 %, enough to drive the "quiet" residual to 30 times its threshold).

Varying speed: with ``bank_normalisation="global"`` (default) the hypothesis residuals'
evaluators take one scale per channel from the calibration episodes, which at varying
speed cover the whole range; ``"detection"`` gives them the detection evaluator's speed
table, 360 fault-free recordings per hypothesis (its cost made the bank take minutes per
rig on a run-up). The directional rule needs no table either (only ``W`` and the
signature grid).

The bank's ``E_b`` has at most ``max(2, p - 4)`` columns with ``n_directions="auto"``
(a process hypothesis needs two more free outputs; the paper's 6 columns for the whole
speed range leave none with 8 sensors); the detection UIO keeps ``uio``'s own rule.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_triangular

from ...episodes.recording import Frame
from ..estimation import estimate_unknown_input_matrix
from ..lti import modal_scaling
from ..uio import (
    UIODetector,
    _rank,
    check_uio_existence,
    design_uio,
    estimation_speeds_rad_s,
)
from .base import IsolatingDetector
from .signal_iso import nearest_index
from .subspace import (
    ExponentialSmoother,
    force_planes,
    hypothesis_classes,
    orthonormal,
    subspace_mismatch,
)

__all__ = ["UIOBankIsolator", "SHARPNESS", "BANK_NORMALISATIONS", "BANK_RESIDUALS",
           "DECISIONS"]

#: Values of ``bank_normalisation``.
BANK_NORMALISATIONS = ("global", "detection")
#: Values of ``bank_residuals``.
BANK_RESIDUALS = ("all", "hypotheses")
#: Values of ``decision``.
DECISIONS = ("directional", "signature_table")

#: kappa of the decision rule (module docstring).
SHARPNESS = 2.0


def _masked(frame: Frame, keep: np.ndarray) -> Frame:
    return Frame(np.asarray(frame.y)[:, keep], frame.speed_rad_s, frame.angle_rad, frame.u,
                 frame.t_s)


def _position_direction(A: np.ndarray, F: np.ndarray, omega: float) -> np.ndarray:
    """(n, 2) position-input direction ``S_p [Re d_c, Im d_c]`` equivalent to the
    synchronous force input ``F`` (n, 2) at ``omega`` (rad/s) for the model ``A``
    (module docstring; positions are the first n/2 states)."""
    n = A.shape[0]
    half = n // 2
    R = np.linalg.inv(1j * float(omega) * np.eye(n) - A)
    target = (R @ F @ np.array([1.0, -1.0j]))[:half]
    d_c = np.linalg.lstsq(R[:half, :half], target, rcond=None)[0]
    out = np.zeros((n, 2))
    out[:half, 0], out[:half, 1] = d_c.real, d_c.imag
    return out


@dataclass(eq=False, repr=False)
class UIOBankIsolator(IsolatingDetector, UIODetector):
    """Bank of UIOs (dedicated / generalised observer schemes) with a signature table.

    Parameters
    ----------
    n_directions, speeds_hz, estimation, n_modes, rel_threshold : see UIODetector
    estimation_duration_s, pole_shift, far_left_factor, evaluator : see UIODetector
        As :class:`~rotorfdi_bench.detectors.uio.UIODetector` (``"auto"`` capped at
        ``max(2, p - 4)`` columns, module docstring); poles by the paper's rule.
    hypotheses : sequence of str or None
        Classes to form an observer for (None: the five process planes and every sensor).
    model : {"mid_speed", "zero_speed"}
        Design model of the bank (module docstring).
    bank_window_s : float or None
        RMS window (s) of the hypothesis residuals' evaluators (None: the detection
        evaluator's ``window_s``); shorter reacts faster after the first alarm.
    bank_normalisation : {"global", "detection"}
        Channel scales of the hypothesis residuals' evaluators: ``"global"`` (default) one
        scale per channel from the fault-free calibration episodes, no speed table;
        ``"detection"`` that of the detection evaluator (at varying speed its speed
        table: 360 fault-free recordings per hypothesis). Module docstring, "Varying
        speed".
    bank_residuals : {"all", "hypotheses"}
        Observers formed: one per isolable class of the sensor set (``"all"``, default:
        every residual informs the decision, also about the classes not asked for) or
        only those of ``hypotheses``. Classes are reported from ``hypotheses`` only.
    decision : {"directional", "signature_table"}
        Decision rule (module docstring): the directional test of the stacked bank
        residual (default) or the binary signature table on the residuals' RMS.
    directional_window_s : float
        Time constant (s, > 0) of the first-order smoothing of the directional
        mismatches.
    n_signature_speeds : int
        Speeds of the directional signature grid over a varying-speed kit's range (>= 1;
        nearest is used; one at constant speed).
    """

    name = "uio-bank"

    # the bank uses the paper's pole rule: explicit poles are not a parameter here
    poles: None = field(default=None, init=False)
    hypotheses: Sequence[str] | None = None
    model: str = "mid_speed"
    bank_window_s: float | None = None
    bank_normalisation: str = "global"
    bank_residuals: str = "all"
    decision: str = "directional"
    directional_window_s: float = 0.005
    n_signature_speeds: int = 24

    def _bank_model(self, kit) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """(A_b, B, C, E_b, Omega_m) of the bank (module docstring)."""
        if self.model not in ("mid_speed", "zero_speed"):
            raise ValueError(f"model must be 'mid_speed' or 'zero_speed', got {self.model!r}")
        lo, hi = (float(v) for v in kit.speed_range_rad_s)
        om = 0.5 * (lo + hi)
        A0, B, C = (np.asarray(M, dtype=float) for M in kit.zero_speed_model())
        cap = max(2, C.shape[0] - 4)
        if self.model == "zero_speed":
            E = self.E_[:, :cap] if isinstance(self.n_directions, str) else self.E_
            return A0, B, C, E, om
        est = estimate_unknown_input_matrix(
            kit, estimation_speeds_rad_s(kit, self.speeds_hz), method=self.estimation,
            design_model="physical", basis="position", n_modes=self.n_modes,
            n_directions=self.n_directions, rel_threshold=self.rel_threshold,
            duration_s=self.estimation_duration_s,
            settle_s=min(0.2, 0.5 * self.estimation_duration_s))
        E = est.E[:, :cap] if isinstance(self.n_directions, str) else est.E
        return np.asarray(kit.nominal_model().A(om), dtype=float), B, C, E, om

    # -- the bank ------------------------------------------------------------------
    def _hypothesis(self, cls: str, C: np.ndarray, directions: dict):
        """(output mask, E_h, scheme) of a hypothesis."""
        p = C.shape[0]
        keep = np.ones(p, dtype=bool)
        if cls.startswith("sensor_"):
            keep[int(cls.split("_")[1]) - 1] = False
            return keep, self.bank_E_, f"generalised: all sensors but {cls}"
        return keep, np.hstack([self.bank_E_, directions[cls]]), (
            f"dedicated: decouples the force at {cls}")

    def _existence(self, A, C, keep, E_h) -> dict:
        # in the modal-scaled coordinates of design_uio (the PBH test is relative)
        sc = modal_scaling(A)
        A, C, E_h = sc[:, None] * A / sc[None, :], C / sc[None, :], sc[:, None] * E_h
        C_h = C[keep]
        out = {"n_outputs": int(keep.sum()), "rank_E": _rank(E_h), "rank_CE": _rank(C_h @ E_h)}
        out["free_outputs"] = out["n_outputs"] - out["rank_CE"]
        problems = []
        if out["free_outputs"] < 1:
            problems.append(
                f"cannot be isolated on {C.shape[0]} sensors: rank(C E_h) = {out['rank_CE']} "
                f"= number of outputs {out['n_outputs']}, no output combination is left free "
                "of the unknown inputs and the fault (needs more sensors or fewer E "
                "directions)")
        try:
            check_uio_existence(A, C_h, E_h)
            out["detectable"] = True
        except ValueError as exc:
            out["detectable"] = "not detectable" not in str(exc)
            problems.append(str(exc))
        out["exists"] = not problems
        out["message"] = "; ".join(problems) if problems else "ok"
        return out

    def _sees(self, C, keep, E_h, other: str, directions: dict) -> int:
        """Signature-table entry: 1 if the residual of (keep, E_h) responds to ``other``."""
        C_h = C[keep]
        r0 = _rank(C_h @ E_h)
        if other.startswith("sensor_"):
            j = int(other.split("_")[1]) - 1
            if not keep[j]:
                return 0
            e = np.zeros((int(keep.sum()), 1))
            e[int(np.sum(keep[:j]))] = 1.0
            return int(_rank(np.hstack([C_h @ E_h, e])) > r0)
        return int(_rank(C_h @ np.hstack([E_h, directions[other]])) > r0)

    def _design_isolation(self, kit) -> dict:
        self._check_isolation_params()
        A, B, C, self.bank_E_, om = self._bank_model(kit)
        self.bank_model_ = (A, C)
        model = kit.nominal_model()
        planes = force_planes(model)
        wanted = hypothesis_classes(self.hypotheses, C.shape[0])
        # the residual set: every hypothesis of the sensor set ("all") or the requested ones
        formed = (hypothesis_classes(None, C.shape[0]) if self.bank_residuals == "all"
                  else wanted)
        directions = {c: _position_direction(A, model.point_force_input(z), om)
                      for c, z in planes.items()}
        report, bank = {}, []
        for cls in formed:
            keep, E_h, scheme = self._hypothesis(cls, C, directions)
            ex = self._existence(A, C, keep, E_h)
            ex["scheme"] = scheme
            if ex["exists"]:
                try:
                    d = design_uio(A, B[:, :], C[keep], E_h, None, self.pole_shift,
                                   self.far_left_factor)
                except ValueError as exc:
                    ex.update(exists=False, message=f"design failed: {exc}")
                else:
                    bank.append((cls, keep, E_h, d.residual_generator(1.0 / kit.sample_rate_hz)))
            if cls in wanted:
                report[cls] = ex
        # a class is reported only with its own (dedicated / generalised) residual
        classes = tuple(c for c, *_ in bank if c in wanted)
        if not classes:
            raise ValueError("uio-bank: no hypothesis can be isolated on this sensor set: "
                             + "; ".join(f"{c}: {r['message']}" for c, r in report.items()))
        table = np.array([[self._sees(C, keep, E_h, j, directions) for j in classes]
                          for _, keep, E_h, _ in bank], dtype=float)
        self.isolation_classes_ = classes
        self.signature_table_ = table
        self.bank_residual_classes_ = tuple(c for c, *_ in bank)
        self.bank_keep_ = [keep for _, keep, _, _ in bank]
        self.bank_generators_ = [g for *_, g in bank]
        self.bank_evaluators_ = self._fit_bank_evaluators(kit)
        self.whitening_ = self._fit_whitening(kit)
        self.signature_speeds_rad_s_ = self._signature_speeds(kit)
        self.directional_bases_ = [
            self._directional_bases(A, C, w, planes, model, classes)
            for w in self.signature_speeds_rad_s_]
        self.smoothing_ = ExponentialSmoother(float(self.directional_window_s),
                                              kit.sample_rate_hz)
        self._isolation_reset()
        return {
            "isolation_method": "UIO bank (dedicated / generalised observer schemes)",
            "bank_model": self.model, "bank_speed_rad_s": om,
            "bank_n_directions": int(self.bank_E_.shape[1]),
            "existence": report,
            "not_isolable": {c: r["message"] for c, r in report.items() if not r["exists"]},
            "bank_residuals": list(self.bank_residual_classes_),
            "signature_table": {h: dict(zip(classes, map(int, row), strict=True))
                                for h, row in zip(self.bank_residual_classes_, table,
                                                  strict=True)},
            "bank_thresholds": [float(ev.threshold_) for ev in self.bank_evaluators_],
            "decision": self.decision,
            "signature_speeds_rad_s": [float(w) for w in self.signature_speeds_rad_s_],
        }

    def _check_isolation_params(self) -> None:
        if self.bank_normalisation not in BANK_NORMALISATIONS:
            raise ValueError(f"bank_normalisation must be one of {BANK_NORMALISATIONS}, got "
                             f"{self.bank_normalisation!r}")
        if self.bank_residuals not in BANK_RESIDUALS:
            raise ValueError(f"bank_residuals must be one of {BANK_RESIDUALS}, got "
                             f"{self.bank_residuals!r}")
        if self.decision not in DECISIONS:
            raise ValueError(f"decision must be one of {DECISIONS}, got {self.decision!r}")
        if not float(self.directional_window_s) > 0:
            raise ValueError(f"directional_window_s must be > 0 s, got "
                             f"{self.directional_window_s!r}")
        n = self.n_signature_speeds
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"n_signature_speeds must be an integer >= 1, got {n!r}")

    def _fit_bank_evaluators(self, kit) -> list:
        """One evaluator per hypothesis residual, fitted on the kit's fault-free data."""
        out = []
        for keep, gen in zip(self.bank_keep_, self.bank_generators_, strict=True):
            ev = self.evaluator_.clone()
            if self.bank_window_s is not None:
                ev.set_params(window_s=float(self.bank_window_s))
            if self.bank_normalisation == "global":
                ev.set_params(normalisation="global")

            def residual_of(rec, gen=gen, keep=keep):
                gen.reset()
                return gen.process(_masked(rec.frame(0, rec.n_samples), keep))

            ev.fit_kit(kit, residual_of)
            out.append(ev)
        return out

    def _signature_speeds(self, kit) -> np.ndarray:
        """Speeds (rad/s) of the directional signature grid: ``n_signature_speeds`` over
        the kit's range (one at constant speed)."""
        lo, hi = (float(v) for v in kit.speed_range_rad_s)
        return np.unique(np.linspace(lo, hi, int(self.n_signature_speeds) if hi > lo else 1))

    def _directional_bases(self, A, C, omega, planes, model, classes) -> list[np.ndarray]:
        """Orthonormal bases of every class's direction in the stacked, scaled bank
        residual at speed ``omega`` (rad/s; module docstring, "Directional decision")."""
        n = A.shape[0]
        w = max(float(omega), 1e-6)
        gains1 = [g.gain_from_y(w) for g in self.bank_generators_]
        gains0 = [g.gain_from_y(0.0).real for g in self.bank_generators_]
        gains_inf = [g.D_y for g in self.bank_generators_]
        scales = [np.ones(int(keep.sum())) for keep in self.bank_keep_]
        out = []
        for cls in classes:
            if cls.startswith("sensor_"):
                y1 = np.zeros(C.shape[0], dtype=complex)
                y1[int(cls.split("_")[1]) - 1] = 1.0
                y0 = y1.real
            else:
                force = model.point_force_input(planes[cls]) @ np.array([1.0, -1.0j]) * w**2
                y1 = C @ np.linalg.solve(1j * w * np.eye(n) - A, force)
                y0 = None
            v1 = np.concatenate([G @ y1[keep] / sc for G, keep, sc
                                 in zip(gains1, self.bank_keep_, scales, strict=True)])
            cols = [v1.real, v1.imag]
            if y0 is not None:  # a sensor fault of any time course: DC and direct feedthrough
                for gains in (gains0, gains_inf):
                    cols.append(np.concatenate([G @ y0[keep] / sc for G, keep, sc
                                                in zip(gains, self.bank_keep_, scales,
                                                       strict=True)]))
            out.append(orthonormal(self.whitening_ @ np.column_stack(cols)))
        return out

    def _fit_whitening(self, kit) -> np.ndarray:
        """``W = L^-1`` with ``L L^T`` the second-moment matrix of the stacked bank
        residual over the kit's fault-free calibration episodes (after the warm-up),
        regularised by ``1e-9 tr / d``: healthy residuals become white (module
        docstring, "Directional decision")."""
        ev = self.evaluator_
        episodes = kit.calibration_episodes(int(ev.n_calibration), seed=int(ev.calibration_seed))
        skip = int(round(float(ev.warmup_s) * float(kit.sample_rate_hz)))
        d = sum(int(keep.sum()) for keep in self.bank_keep_)
        M, count = np.zeros((d, d)), 0
        for rec in episodes:
            z = []
            for keep, gen in zip(self.bank_keep_, self.bank_generators_, strict=True):
                gen.reset()
                z.append(gen.process(_masked(rec.frame(0, rec.n_samples), keep)))
            z = np.hstack(z)[skip:]
            M += z.T @ z
            count += z.shape[0]
        M /= max(count, 1)
        M += 1e-9 * np.trace(M) / d * np.eye(d)
        L = np.linalg.cholesky(0.5 * (M + M.T))
        return solve_triangular(L, np.eye(d), lower=True)

    def _isolation_reset(self) -> None:
        for gen, ev in zip(self.bank_generators_, self.bank_evaluators_, strict=True):
            gen.reset()
            ev.reset()
        self.smoothing_.reset()

    def _isolation_process(self, frame: Frame, residuals: np.ndarray) -> np.ndarray:
        k = residuals.shape[0]
        raw = [gen.process(_masked(frame, keep))
               for keep, gen in zip(self.bank_keep_, self.bank_generators_, strict=True)]
        if self.decision == "directional":
            if k == 0:
                return np.empty((0, len(self.isolation_classes_)))
            z = np.hstack(raw) @ self.whitening_.T
            idx = nearest_index(self.signature_speeds_rad_s_, np.asarray(frame.speed_rad_s))
            return self.smoothing_(subspace_mismatch(z, idx, self.directional_bases_))
        rho = np.empty((k, len(self.bank_generators_)))
        for h, (r, ev) in enumerate(zip(raw, self.bank_evaluators_, strict=True)):
            s, _ = ev.process(r, frame.speed_rad_s)
            rho[:, h] = s / ev.threshold_
        S = self.signature_table_
        quiet_but_loud = rho @ (1.0 - S)
        loud_but_quiet = np.maximum(0.0, 1.0 - rho) @ S
        return SHARPNESS * (quiet_but_loud + loud_but_quiet)
