"""Independent verification of a model-matching design (no LMI, no solver involved).

:func:`verify_mmp` checks, on the physical model family the design claims to cover:

* the observer A_n - L C is stable and its poles lie in the region (41)
  (real part <= -delta (1 - rtol), modulus <= r (1 + rtol));
* the H-infinity bound: max over a fine speed grid of ||G_xi_w(s, Omega)||_inf,
  computed by a frequency sweep of the augmented system (35), is <= gamma (1 + rtol);
* **non-degeneracy**: V = 0 (a residual identically zero) already achieves
  ||G_xi_w|| = ||G_ref||_inf, so problem (34) always has gamma <= ||G_ref||_inf. A design
  with gamma >= 0.999 ||G_ref||_inf matches the reference no better than the zero
  filter; its (L, V) is an arbitrary point of a flat optimum (fault gains near zero)
  and it is reported ``degenerate`` and not ``verified``;
* the solver status: ``central_point`` (converged, :mod:`.central`) or ``optimal``; an
  ``optimal_inaccurate`` solve is accepted only
  with the independently verified bound, and its margin is reported
  (``verification_margin_rel`` = 1 - max ||G_xi_w|| / gamma).

``verification_message`` says which check failed (or "verified").
"""

from __future__ import annotations

import numpy as np

from ..lti import hinf_norm_sweep
from .problem import MMPDesign, MMPProblem, augmented_system

__all__ = ["verify_mmp", "reference_hinf_norm", "DEGENERACY_RATIO"]

#: gamma >= DEGENERACY_RATIO * ||G_ref||_inf counts as the trivial (zero-filter) solution.
DEGENERACY_RATIO = 0.999


def reference_hinf_norm(prob: MMPProblem, design: MMPDesign) -> float:
    """||G_ref||_inf of the reference model (33) from w = [u; f; d] to r_ref (sweep)."""
    n, p = prob.A_nominal.shape[0], prob.C.shape[0]
    nu, nf = prob.B.shape[1], prob.F.shape[1]
    Lr, Vr = design.L_ref, design.V_ref
    B = np.hstack([np.zeros((n, nu)), prob.F, prob.E_ext - Lr @ prob.Dd])
    D = np.hstack([np.zeros((p, nu + nf)), Vr @ prob.Dd])
    g, _ = hinf_norm_sweep(prob.A_nominal - Lr @ prob.C, B, Vr @ prob.C, D, n_grid=600)
    return float(g)


def _hinf_over_grid(prob, design, omega_grid_rad_s, A_of_omega):
    worst, worst_omega, count = 0.0, float("nan"), 0
    for om in np.asarray(omega_grid_rad_s, dtype=float):
        A, B, C, D = augmented_system(
            A_of_omega(om),
            prob.A_nominal,
            prob.B,
            prob.C,
            prob.E_ext,
            prob.F,
            prob.Dd,
            design.L,
            design.V,
            design.L_ref,
            design.V_ref,
        )
        g, _ = hinf_norm_sweep(A, B, C, D, n_grid=300)
        count += 1
        if g > worst:
            worst, worst_omega = g, float(om)
    return worst, worst_omega, count


def verify_mmp(
    prob: MMPProblem, design: MMPDesign, omega_grid_rad_s, A_of_omega, rtol: float = 1e-2
) -> dict:
    """Independent check of a design (see the module docstring).

    Parameters
    ----------
    omega_grid_rad_s : array_like
        Fine speed grid (rad/s) for the H-infinity sweep.
    A_of_omega : callable
        Omega -> A_G(Omega) (the model family the design claims to cover).
    rtol : float
        Relative tolerance on the pole region and on ||G_xi_w|| <= gamma.
    """
    poles = np.linalg.eigvals(prob.A_nominal - design.L @ prob.C)
    stable = bool(np.max(poles.real) < 0)
    in_region = bool(
        np.max(poles.real) <= -prob.delta * (1 - rtol)
        and np.max(np.abs(poles)) <= prob.radius * (1 + rtol)
    )
    worst, worst_omega, count = _hinf_over_grid(prob, design, omega_grid_rad_s, A_of_omega)
    bound_ok = bool(worst <= design.gamma * (1 + rtol))
    g_ref = reference_hinf_norm(prob, design)
    degenerate = bool(design.gamma >= DEGENERACY_RATIO * g_ref)
    status = str(design.solver_status)
    solver_ok = status in ("optimal", "central_point") or (
        status == "optimal_inaccurate" and bound_ok)
    problems = []
    if not stable:
        problems.append("observer unstable")
    elif not in_region:
        problems.append(f"observer poles outside the region Re < -{prob.delta}, "
                        f"|s| < {prob.radius}")
    if not bound_ok:
        problems.append(f"H-infinity sweep {worst:.6g} exceeds gamma {design.gamma:.6g} "
                        f"(1 + {rtol})")
    if degenerate:
        problems.append(
            f"degenerate: gamma = {design.gamma:.6g} >= {DEGENERACY_RATIO} ||G_ref||_inf = "
            f"{DEGENERACY_RATIO * g_ref:.6g}; the zero residual (V = 0) matches the reference "
            "as well, so the filter is an arbitrary point of a flat optimum (widen Dd or "
            "narrow the speed range)"
        )
    if not solver_ok:
        problems.append(f"solver status {status}")
    out = {
        "verified": not problems,
        "verification_message": "; ".join(problems) if problems else "verified",
        "degenerate": degenerate,
        "gref_hinf": g_ref,
        "gamma_over_gref": float(design.gamma / g_ref),
        "observer_stable": stable,
        "poles_in_region": in_region,
        "hinf_max_over_grid": float(worst),
        "hinf_worst_omega_rad_s": worst_omega,
        "hinf_bound_holds": bound_ok,
        "verify_rtol": rtol,
        "verify_grid_points": count,
        "poles_re_im": [
            [float(z.real), float(z.imag)] for z in poles[np.lexsort((poles.imag, poles.real))]
        ],
        "pole_max_real": float(np.max(poles.real)),
        "pole_max_modulus": float(np.max(np.abs(poles))),
    }
    if status == "optimal_inaccurate":
        out["verification_margin_rel"] = float(1.0 - worst / design.gamma)
    return out
