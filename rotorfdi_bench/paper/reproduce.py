"""Reproduction of the paper's Figures 6-11 and a residual-ratio table.

``rotorfdi-bench reproduce --out DIR`` (or :func:`reproduce`) writes

* ``fig6_outputs.{png,csv}`` - steady-state amplitude of sensors 1 and 7 over
  Omega = 1..150 Hz, fault-free vs faulty (8 sensors);
* ``fig7_uio_residuals.{png,csv}`` - the same for UIO residuals 1 and 7;
* ``fig8_mmp_residuals.{png,csv}`` - the same for the model-matching residuals;
* ``fig9_outputs_47hz.{png,csv}``, ``fig10_uio_47hz.{png,csv}``,
  ``fig11_mmp_47hz.{png,csv}`` - 47 Hz time series (t = 0.2..0.4 s), 4 sensors;
* ``residual_ratios.csv`` - ``detector, n_sensors, omega_hz, channel, ratio``:
  steady-state residual amplitude with fault / without fault;
* ``rig_fault_ratios.csv`` - per rig of the suites :data:`RIG_RATIO_SUITES`
  (:data:`rotorfdi_bench.paper.visibility.RIG_RATIO_COLUMNS`): the raw amplitude ratio
  of the suite's fault at the sensors (with / without, steady state at the operating
  speeds; median, min, max) and the left disc's share of the initial unbalance
  (:mod:`rotorfdi_bench.paper.visibility`);
* ``summary.json`` - design facts and ratio statistics.

Setup (paper Secs. 4.3 and 5):

* 8 sensors: scenario ``paper-8sensor``. The "truth" for the steady-state curves is
  the scenario's truth model (16 modal DOF) of the *nominal* rig with the rig's
  initial unbalance layout; the fault is the added left-disc unbalance of the same size
  as that disc's initial unbalance, orthogonal to it (+41 %). Steady state at constant
  Omega: X = (i Omega I - A_G(Omega))^-1 E_D [1, -i]^T Omega^2, Y = C X, and a residual
  generator with transfer R(s) from y gives r = R(i Omega) Y (continuous design).
  UIO: zero-speed model, E from 5 fault-free speeds over the range ("auto" directions);
  MMP: physical model, 2-column E, vertices 0 and Omega_max.
* 4 sensors at 47 Hz: scenario ``testrig-4sensor`` (300 Hz low-pass, 14.3 g mm added at
  the left disc), constant 47 Hz, simulated with noise; UIO with a 2-column E from 47 Hz
  data (4 modes), all poles 10x further left (paper Sec. 5); MMP on the physical model
  with E from 47 Hz. Ratios from the noise-free steady state as above.

The numbers are what the simulation gives; nothing is tuned to the paper.
"""

from __future__ import annotations

import io
import json
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..utils.jsonio import atomic_write_bytes

if TYPE_CHECKING:  # imported lazily at run time (matplotlib, detectors: heavy)
    from matplotlib.figure import Figure

    from ..detectors.base import BaseDetector
    from ..detectors.evaluation import ResidualEvaluator
    from ..detectors.lti import LinearResidualGenerator
    from ..episodes.recording import Recording
    from ..episodes.scenario import Scenario
    from ..physics.rotor import Unbalance
    from ..physics.statespace import RotorStateSpace

__all__ = ["reproduce", "steady_state_outputs", "ratio_summary", "rig_ratio_table",
           "RIG_RATIO_SUITES"]

#: Suites whose raw fault visibility is reported per rig (the paper's fault studies).
RIG_RATIO_SUITES = ("paper-8sensor", "paper-hidden", "testrig-4sensor")

#: Speeds of the steady-state curves, Hz.
DEFAULT_FREQS_HZ = np.linspace(1.0, 150.0, 150)


def steady_state_outputs(model: RotorStateSpace, unbalances: Iterable[Unbalance],
                         omegas_rad_s: ArrayLike) -> np.ndarray:
    """Complex steady-state outputs Y (len(omegas), p) of an unbalance layout."""
    ED = model.unbalance_input(list(unbalances))
    n = model.n_states
    out = []
    for om in omegas_rad_s:
        X = np.linalg.solve(1j * om * np.eye(n) - model.A(om), ED @ np.array([1.0, -1.0j])) * om**2
        out.append(model.C @ X)
    return np.array(out)


def _residual_amplitudes(gen: LinearResidualGenerator, Y: np.ndarray,
                         omegas_rad_s: ArrayLike) -> np.ndarray:
    return np.array(
        [np.abs(gen.gain_from_y(om) @ y) for om, y in zip(omegas_rad_s, Y, strict=True)]
    )


def _csv_bytes(header: list[str], rows: Iterable[Sequence]) -> bytes:
    buf = io.StringIO()
    buf.write(",".join(header) + "\n")
    for row in rows:
        buf.write(",".join(r if isinstance(r, str) else f"{r:.10g}" for r in row) + "\n")
    return buf.getvalue().encode()


def _png_bytes(fig: Figure) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def _freq_figure(freqs: np.ndarray, amp0: np.ndarray, amp1: np.ndarray, channels: list[int],
                 ylabel: str, title: str) -> Figure:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(channels), figsize=(10, 3.8))
    for ax, ch in zip(np.atleast_1d(axes), channels, strict=True):
        ax.semilogy(freqs, amp0[:, ch], label="Disturbances")
        ax.semilogy(freqs, amp1[:, ch], "--", label="Disturbances and fault")
        ax.set_xlabel("Rotary frequency Omega (Hz)")
        ax.set_ylabel(f"{ylabel} {ch + 1}")
        ax.set_title(f"{title}: channel {ch + 1}")
        ax.legend(fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def _time_figure(t: np.ndarray, r0: np.ndarray, r1: np.ndarray, title: str,
                 ylabel: str) -> Figure:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = r0.shape[1]
    fig, axes = plt.subplots(2, (k + 1) // 2, figsize=(10, 6))
    for j, ax in enumerate(np.ravel(axes)[:k]):
        ax.plot(t, r0[:, j], label="Without fault")
        ax.plot(t, r1[:, j], "--", label="With fault")
        ax.set_xlabel("Time (s)")
        ax.set_ylabel(f"{ylabel} {j + 1}")
        ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _freq_csv(freqs: np.ndarray, amp0: np.ndarray, amp1: np.ndarray, channels: list[int],
              name: str) -> bytes:
    header = ["omega_hz"]
    for ch in channels:
        header += [f"{name}{ch + 1}_fault_free", f"{name}{ch + 1}_faulty"]
    rows = []
    for i, f in enumerate(freqs):
        row = [f]
        for ch in channels:
            row += [amp0[i, ch], amp1[i, ch]]
        rows.append(row)
    return _csv_bytes(header, rows)


def _time_csv(t: np.ndarray, r0: np.ndarray, r1: np.ndarray, name: str) -> bytes:
    k = r0.shape[1]
    header = (
        ["t_s"]
        + [f"{name}{j + 1}_fault_free" for j in range(k)]
        + [f"{name}{j + 1}_faulty" for j in range(k)]
    )
    rows = [[t[i], *r0[i], *r1[i]] for i in range(len(t))]
    return _csv_bytes(header, rows)


def ratio_summary(rows: Iterable[tuple]) -> dict:
    """Median / min / max ratio and share above 2 per (detector, n_sensors)."""
    out: dict = {}
    for det, ns, _f, _ch, ratio in rows:
        out.setdefault(f"{det}/{ns}", []).append(ratio)
    summary = {}
    for key, vals in out.items():
        v = np.asarray(vals)
        summary[key] = {
            "n": int(v.size),
            "median": float(np.median(v)),
            "min": float(v.min()),
            "max": float(v.max()),
            "share_above_2": float(np.mean(v > 2.0)),
            "share_above_1": float(np.mean(v > 1.0)),
        }
    return summary


def rig_ratio_table(suites: Sequence[str] = RIG_RATIO_SUITES) -> tuple[bytes, dict]:
    """``rig_fault_ratios.csv`` bytes and ``{suite: {rig: median ratio}}`` of ``suites``."""
    from ..harness.suites import load_suite
    from .visibility import RIG_RATIO_COLUMNS, rig_fault_ratios

    rows, summary = [], {}
    for name in suites:
        for r in rig_fault_ratios(load_suite(name)):
            rows.append([r[c] if isinstance(r[c], (float, np.floating)) else str(r[c])
                         for c in RIG_RATIO_COLUMNS])
            summary.setdefault(name, {})[str(r["rig"])] = r["ratio_median"]
    return _csv_bytes(list(RIG_RATIO_COLUMNS), rows), summary


def reproduce(out_dir: str | Path, freqs_hz: ArrayLike | None = None,
              verbose: bool = False) -> dict:
    """Write all figures, CSVs, ``residual_ratios.csv`` and ``summary.json`` to ``out_dir``.

    Returns the summary dict.
    """
    from ..detectors.evaluation import ResidualEvaluator

    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    freqs = DEFAULT_FREQS_HZ if freqs_hz is None else np.asarray(freqs_hz, dtype=float)
    summary: dict = {"paper": "Wang, Wahrburg, Rinderknecht 2012, IJRM 640794"}

    def log(msg: str) -> None:
        if verbose:
            print(f"[reproduce {time.perf_counter() - t_start:6.1f} s] {msg}", flush=True)

    # only the residual generators are used here: a small global evaluation suffices
    fast = ResidualEvaluator(n_calibration=2, normalisation="global")
    facts8, rows8, left_disc_m = _whole_range_figures(out, freqs, fast, log)
    summary.update(facts8)
    facts4, rows4 = _testrig_figures(out, fast, left_disc_m, log)
    summary.update(facts4)
    ratio_rows = rows8 + rows4

    atomic_write_bytes(
        out / "residual_ratios.csv",
        _csv_bytes(
            ["detector", "n_sensors", "omega_hz", "channel", "ratio"],
            [(d, str(n), f, str(c), r) for d, n, f, c, r in ratio_rows],
        ),
    )
    summary["ratios"] = ratio_summary(ratio_rows)
    table, summary["rig_fault_ratio_median"] = rig_ratio_table()
    atomic_write_bytes(out / "rig_fault_ratios.csv", table)
    log("raw fault ratios per rig done")
    summary["elapsed_s"] = time.perf_counter() - t_start
    atomic_write_bytes(out / "summary.json", json.dumps(summary, indent=2).encode())
    log("done")
    return summary


def _whole_range_figures(out: Path, freqs: np.ndarray, evaluator: ResidualEvaluator,
                         log: Callable[[str], None]) -> tuple[dict, list, float]:
    """Figures 6-8 (8 sensors, whole speed range): summary entries, ratio rows and the
    left disc's axial position (m)."""
    from ..detectors.mmp import MMPDetector
    from ..detectors.uio import UIODetector
    from ..episodes.assembly import truth_state_space
    from ..episodes.designkit import DesignKit
    from ..episodes.sampling import rig_unbalances
    from ..episodes.scenario import get_scenario
    from ..sim.faults import disc_fault_unbalance

    omegas = 2 * np.pi * freqs
    summary: dict = {}
    ratio_rows: list = []
    sc8 = get_scenario("paper-8sensor")
    kit8 = DesignKit(sc8)
    truth8 = truth_state_space(sc8.nominal_config(), sc8.truth_model)
    layout = rig_unbalances(sc8)
    left = truth8.rotor.disc(sc8.fault_disc).position_m
    fault_ub = disc_fault_unbalance(layout, left, 1.0, np.deg2rad(sc8.fault_angle_deg))
    Y0 = steady_state_outputs(truth8, layout, omegas)
    Y1 = steady_state_outputs(truth8, [*layout, fault_ub], omegas)
    A0, A1 = np.abs(Y0), np.abs(Y1)
    channels = [0, 6]
    atomic_write_bytes(out / "fig6_outputs.csv", _freq_csv(freqs, A0, A1, channels, "sensor"))
    atomic_write_bytes(
        out / "fig6_outputs.png",
        _png_bytes(
            _freq_figure(freqs, A0, A1, channels, "Amplitude (m), sensor", "Fig. 6 outputs")
        ),
    )
    summary["fig6_output_ratio_sensor1_median"] = float(np.median(A1[:, 0] / A0[:, 0]))
    summary["fig6_output_ratio_sensor7_median"] = float(np.median(A1[:, 6] / A0[:, 6]))
    log("figure 6 done")

    uio8 = UIODetector(evaluator=evaluator).fit(kit8)
    log("UIO 8 sensors designed")
    mmp8 = MMPDetector(evaluator=evaluator).fit(kit8)
    log("MMP 8 sensors designed")
    for det, fig, title in (
        (uio8, "fig7_uio_residuals", "Fig. 7 UIO"),
        (mmp8, "fig8_mmp_residuals", "Fig. 8 MMP"),
    ):
        R0 = _residual_amplitudes(det.generator_, Y0, omegas)
        R1 = _residual_amplitudes(det.generator_, Y1, omegas)
        atomic_write_bytes(out / f"{fig}.csv", _freq_csv(freqs, R0, R1, channels, "residual"))
        atomic_write_bytes(
            out / f"{fig}.png", _png_bytes(_freq_figure(freqs, R0, R1, channels, "Residual", title))
        )
        ratio = R1 / np.maximum(R0, np.finfo(float).tiny)
        for i, f in enumerate(freqs):
            for ch in range(ratio.shape[1]):
                ratio_rows.append((det.name, 8, float(f), ch + 1, float(ratio[i, ch])))
    summary["uio_8"] = _design_facts(uio8)
    summary["mmp_8"] = _design_facts(mmp8)
    return summary, ratio_rows, left


def _testrig_figures(out: Path, evaluator: ResidualEvaluator, left_disc_m: float,
                     log: Callable[[str], None]) -> tuple[dict, list]:
    """Figures 9-11 (4 sensors at 47 Hz) and the 47 Hz ratios: summary entries and ratio
    rows (``left_disc_m``: fault position, m, if the episode's fault names none)."""
    from ..detectors.mmp import MMPDetector
    from ..detectors.uio import UIODetector
    from ..episodes.assembly import make_episode
    from ..episodes.designkit import DesignKit
    from ..episodes.scenario import get_scenario

    summary: dict = {}
    sc4 = get_scenario("testrig-4sensor")
    om47 = 2 * np.pi * 47.0
    const = {
        "speed_profile": "constant",
        "speed_min_rad_s": om47,
        "speed_max_rad_s": om47,
        "duration_s": 0.5,
        "onset_min_s": 0.0,
        "onset_max_s": 0.0,
    }
    sc4c = sc4.replace(**const)
    ep0 = make_episode(sc4c, 7, {"fault_type": "none"})
    ep1 = make_episode(sc4c, 7, {"fault_type": sc4.fault_types[0], "onset_s": 0.0})
    kit4 = DesignKit(sc4)
    # paper Sec. 5: 2-column E from 47 Hz data, first 4 modes, all poles 10x further left
    uio4 = UIODetector(
        n_directions=2, speeds_hz=[47.0], n_modes=4, far_left_factor=1e9, evaluator=evaluator
    ).fit(kit4)
    log("UIO 4 sensors designed")
    mmp4 = MMPDetector(n_directions=2, speeds_hz=[47.0], evaluator=evaluator).fit(kit4)
    log("MMP 4 sensors designed")
    t = ep0.t_s
    sel = (t >= 0.2) & (t <= 0.4)
    atomic_write_bytes(
        out / "fig9_outputs_47hz.csv", _time_csv(t[sel], ep0.y[sel], ep1.y[sel], "sensor")
    )
    atomic_write_bytes(
        out / "fig9_outputs_47hz.png",
        _png_bytes(
            _time_figure(
                t[sel], ep0.y[sel], ep1.y[sel], "Fig. 9 measurements at 47 Hz", "Sensor signal (m)"
            )
        ),
    )
    for det, fig, title in (
        (uio4, "fig10_uio_47hz", "Fig. 10 residual generated by UIO"),
        (mmp4, "fig11_mmp_47hz", "Fig. 11 residual by model matching"),
    ):
        r0 = det.score(ep0.without_truth()).residuals
        r1 = det.score(ep1.without_truth()).residuals
        atomic_write_bytes(out / f"{fig}.csv", _time_csv(t[sel], r0[sel], r1[sel], "residual"))
        atomic_write_bytes(
            out / f"{fig}.png",
            _png_bytes(_time_figure(t[sel], r0[sel], r1[sel], title, "Residual")),
        )
    summary["uio_4"] = _design_facts(uio4)
    summary["mmp_4"] = _design_facts(mmp4)
    ratios = _ratios_47hz(sc4, (uio4, mmp4), ep0, ep1, left_disc_m)
    summary["ratio_47hz_time_series_rms"], summary["output_ratio_47hz_4sensor"], ratio_rows = ratios
    return summary, ratio_rows


def _ratios_47hz(sc4: Scenario, detectors: Sequence[BaseDetector], ep0: Recording,
                 ep1: Recording, left_disc_m: float) -> tuple[dict, list, list]:
    """47 Hz ratios of the 4-sensor rig: time-series RMS ratio per detector, output ratio
    per sensor and the ratio rows (noise-free steady state on the nominal truth with the
    rig's unbalance layout plus the fault of ``ep1``)."""
    from ..episodes.assembly import truth_state_space
    from ..episodes.sampling import rig_unbalances
    from ..physics.rotor import Unbalance

    om47 = 2 * np.pi * 47.0
    t = ep0.t_s
    ratio_rows: list = []
    # noise-free steady-state ratios at 47 Hz on the nominal truth with the rig's layout
    truth4 = truth_state_space(sc4.nominal_config(), sc4.truth_model)
    layout4 = rig_unbalances(sc4)
    fp = ep1.truth.params
    added = Unbalance(
        float(fp.get("position_m", left_disc_m)),
        float(ep1.truth.magnitude) * 1e-6,
        float(fp.get("angle_rad", 0.0)),
    )
    Y40 = steady_state_outputs(truth4, layout4, [om47])
    Y41 = steady_state_outputs(truth4, [*layout4, added], [om47])
    ts_ratio = {}
    for det in detectors:
        R0 = _residual_amplitudes(det.generator_, Y40, [om47])[0]
        R1 = _residual_amplitudes(det.generator_, Y41, [om47])[0]
        for ch in range(R0.size):
            ratio_rows.append((det.name, 4, 47.0, ch + 1, float(R1[ch] / max(R0[ch], 1e-300))))
        # noisy time-series RMS ratio over the steady part (for reference)
        r0 = det.score(ep0.without_truth()).residuals[t >= 0.2]
        r1 = det.score(ep1.without_truth()).residuals[t >= 0.2]
        ts_ratio[det.name] = [float(v) for v in np.sqrt(np.mean(r1**2, 0) / np.mean(r0**2, 0))]
    return ts_ratio, [float(v) for v in np.abs(Y41[0]) / np.abs(Y40[0])], ratio_rows


def _design_facts(det: BaseDetector) -> dict:
    keys = (
        "n_directions",
        "singular_values_rel",
        "gamma",
        "solver_status",
        "verified",
        "design_time_s",
        "from_cache",
        "decoupling_error",
        "rank_E",
        "rank_CE",
        "kept_poles_re_im",
        "hinf_max_over_grid",
        "pole_max_real",
        "pole_max_modulus",
    )
    return {k: det.design_info_[k] for k in keys if k in det.design_info_}
