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

Decision rule, calibrated on fault-free design-kit data only: every hypothesis residual
has its own :class:`~rotorfdi_bench.detectors.evaluation.ResidualEvaluator` (the
detector's evaluation parameters; its threshold ``tau_h`` from the kit's fault-free
calibration episodes), giving ``rho_h(k) = score_h(k) / tau_h``. The mismatch of class j
with the signature table is ``m_j = kappa (sum_{S[h][j]=0} rho_h + sum_{S[h][j]=1}
max(0, 1 - rho_h))`` (residuals expected quiet but loud, expected loud but quiet;
``kappa = 2``), the class the one of least mismatch
(:mod:`rotorfdi_bench.detectors.isolation.base`).

The bank's ``E_b`` has at most ``max(2, p - 4)`` columns with ``n_directions="auto"``
(a process hypothesis needs two more free outputs; the paper's 6 columns for the whole
speed range leave none with 8 sensors); the detection UIO keeps ``uio``'s own rule.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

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
from .subspace import force_planes, hypothesis_classes

__all__ = ["UIOBankIsolator", "SHARPNESS"]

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
    """

    name = "uio-bank"

    # the bank uses the paper's pole rule: explicit poles are not a parameter here
    poles: None = field(default=None, init=False)
    hypotheses: Sequence[str] | None = None
    model: str = "mid_speed"
    bank_window_s: float | None = None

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
        A, B, C, self.bank_E_, om = self._bank_model(kit)
        model = kit.nominal_model()
        planes = force_planes(model)
        wanted = hypothesis_classes(self.hypotheses, C.shape[0])
        directions = {c: _position_direction(A, model.point_force_input(z), om)
                      for c, z in planes.items()}
        report, bank = {}, []
        for cls in wanted:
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
            report[cls] = ex
        if not bank:
            raise ValueError("uio-bank: no hypothesis can be isolated on this sensor set: "
                             + "; ".join(f"{c}: {r['message']}" for c, r in report.items()))
        classes = tuple(c for c, *_ in bank)
        table = np.array([[self._sees(C, keep, E_h, j, directions) for j in classes]
                          for _, keep, E_h, _ in bank], dtype=float)
        self.isolation_classes_ = classes
        self.signature_table_ = table
        self.bank_keep_ = [keep for _, keep, _, _ in bank]
        self.bank_generators_ = [g for *_, g in bank]
        self.bank_evaluators_ = []
        for keep, gen in zip(self.bank_keep_, self.bank_generators_, strict=True):
            ev = self.evaluator_.clone()
            if self.bank_window_s is not None:
                ev.set_params(window_s=float(self.bank_window_s))

            def residual_of(rec, gen=gen, keep=keep):
                gen.reset()
                return gen.process(_masked(rec.frame(0, rec.n_samples), keep))

            ev.fit_kit(kit, residual_of)
            self.bank_evaluators_.append(ev)
        self._isolation_reset()
        return {
            "isolation_method": "UIO bank (dedicated / generalised observer schemes)",
            "bank_model": self.model, "bank_speed_rad_s": om,
            "bank_n_directions": int(self.bank_E_.shape[1]),
            "existence": report,
            "not_isolable": {c: r["message"] for c, r in report.items() if not r["exists"]},
            "signature_table": {h: dict(zip(classes, map(int, row), strict=True))
                                for h, row in zip(classes, table, strict=True)},
            "bank_thresholds": [float(ev.threshold_) for ev in self.bank_evaluators_],
        }

    def _isolation_reset(self) -> None:
        for gen, ev in zip(self.bank_generators_, self.bank_evaluators_, strict=True):
            gen.reset()
            ev.reset()

    def _isolation_process(self, frame: Frame, residuals: np.ndarray) -> np.ndarray:
        k = residuals.shape[0]
        rho = np.empty((k, len(self.bank_generators_)))
        for h, (keep, gen, ev) in enumerate(zip(self.bank_keep_, self.bank_generators_,
                                                self.bank_evaluators_, strict=True)):
            s, _ = ev.process(gen.process(_masked(frame, keep)), frame.speed_rad_s)
            rho[:, h] = s / ev.threshold_
        S = self.signature_table_
        quiet_but_loud = rho @ (1.0 - S)
        loud_but_quiet = np.maximum(0.0, 1.0 - rho) @ S
        return SHARPNESS * (quiet_but_loud + loud_but_quiet)
