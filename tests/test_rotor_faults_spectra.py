"""Order spectra of the physics faults (figure function of issue 11): content, not just files.

References: the misalignment's 1x and 2x lines against the exact frequency response
(:func:`~rotorfdi_bench.sim.misalignment.misalignment_steady_state`), the crack's 1x/2x/3x
lines against the harmonic balance, and what the models cannot produce (misalignment: no
3x or higher; crack and misalignment: nothing between the integer orders at steady state).
"""

from __future__ import annotations

import numpy as np
import pytest

from rotorfdi_bench.episodes import assembly as A
from rotorfdi_bench.episodes.sampling import episode_seed_sequence
from rotorfdi_bench.episodes.scenario import get_scenario
from rotorfdi_bench.paper.fault_spectra import (
    fault_spectra,
    order_spectrum,
    plot_fault_spectra,
    revolution_locked_speed,
    write_fault_spectra,
)
from rotorfdi_bench.sim.crack import BreathingCrack, CrackHarmonicBalance
from rotorfdi_bench.sim.misalignment import CouplingMisalignment, misalignment_steady_state

#: the rotor-faults suite's scenario with 10 % damping: the start transient of the abrupt
#: fault (tau = 0.04 s) is gone after the 0.3 s settling time
SCENARIO = {**get_scenario("rotor-faults").to_dict(), "modal_damping_ratio": 0.1}
SPEEDS = (200.0, 450.0)


@pytest.fixture(scope="module")
def spectra():
    return fault_spectra(speeds_rad_s=SPEEDS, settle_s=0.3, n_revolutions=12,
                         scenario=SCENARIO, seed=3, ramp_s=0.0)


def test_order_spectrum_of_known_lines():
    per_rev, n_rev = 50, 8
    phi = 2 * np.pi * np.arange(per_rev * n_rev) / per_rev
    x = 0.3 + 2.0 * np.cos(phi + 0.4) + 0.5 * np.sin(2 * phi) + 0.1 * np.cos(1.5 * phi)
    orders, amp = order_spectrum(x, per_rev, n_rev, max_order=4.0)
    want = {0.0: 0.3, 1.0: 2.0, 1.5: 0.1, 2.0: 0.5}
    for o, a in want.items():
        assert amp[np.argmin(np.abs(orders - o))] == pytest.approx(a, rel=1e-12)
    others = [a for o, a in zip(orders, amp, strict=True) if o not in want]
    assert max(others) < 1e-12
    assert revolution_locked_speed(300.0, 10_000.0) == pytest.approx(
        (2 * np.pi * 10_000.0 / 209, 209))


def _tail_model(seed):
    sc = get_scenario({**SCENARIO, "noise_std_m": 0.0, "variation_bearing_stiffness": 0.0,
                       "variation_disc_mass": 0.0, "variation_damping": 0.0})
    return A.build_episode_spec(sc, episode_seed_sequence(seed), seed,
                                {"fault_type": "none"}).truth_model


def _params(seed, ftype, speed):
    sc = get_scenario({**SCENARIO, "speed_min_rad_s": speed, "speed_max_rad_s": speed,
                       "magnitude_scale_min": 1.0, "magnitude_scale_max": 1.0})
    return A.build_episode_spec(sc, episode_seed_sequence(seed), seed,
                                {"fault_type": ftype}).fault


def test_spectra_peaks_are_the_model_harmonics(spectra):
    model = _tail_model(3)
    off_integer = np.abs(spectra.orders - np.round(spectra.orders)) > 1e-9
    for i, speed in enumerate(spectra.speeds_rad_s):
        mis = spectra.amplitudes["misalignment"][i]
        f = _params(3, "misalignment", speed)
        X = misalignment_steady_state(model, CouplingMisalignment(
            f.params["position_m"], f.magnitude, f.params["alpha_rad"], f.params["psi_rad"],
            f.params["stiffness_n_m"], eps1=f.params["eps1"], eps2=f.params["eps2"]), speed)
        for k in (1, 2):
            assert spectra.amplitude_at("misalignment", k)[i] == pytest.approx(
                abs(model.C[0] @ X[k]), rel=0.02)
        assert spectra.amplitude_at("misalignment", 3)[i] < 1e-3 * mis.max()
        assert mis[off_integer].max() < 5e-2 * mis[1:].max()  # steady: integer orders only
        crack = spectra.amplitudes["crack"][i]
        c = _params(3, "crack", speed)
        hb = CrackHarmonicBalance(model, BreathingCrack(c.params["position_m"], c.magnitude,
                                                        c.params["angle_rad"]), 6)
        ref = hb.output_amplitudes(speed)[:, 0]
        for k in (1, 2, 3):  # the unbalance orbit couples in through f dK q: a few %
            assert spectra.amplitude_at("crack", k)[i] == pytest.approx(ref[k], rel=0.1)
        assert crack[off_integer].max() < 1e-2 * crack[1:].max()
        # the offset stator pushes the rotor: a static line of the rub's own size
        rub = spectra.amplitudes["rub"][i]
        assert rub[0] > 0.1 * rub.max()
    # at the lower speed the rub is partial (one contact per revolution): a series of
    # super-harmonics up to 5x, where the misalignment has nothing above 2x
    rub, mis = spectra.amplitudes["rub"][0], spectra.amplitudes["misalignment"][0]
    for k in (3, 4, 5):
        assert spectra.amplitude_at("rub", k)[0] > 1e-3 * rub[1:].max()
        assert spectra.amplitude_at("misalignment", k)[0] < 1e-3 * mis[1:].max()


def test_figure_shows_the_peaks(spectra, tmp_path):
    fig = plot_fault_spectra(spectra, reference_speed_index=0)
    axes = np.array(fig.axes).reshape(2, 3)
    for col, fault in enumerate(spectra.amplitudes):
        x, y = axes[0, col].lines[0].get_data()
        np.testing.assert_allclose(y, np.maximum(spectra.amplitudes[fault][0] * 1e6, 1e-9))
        order_of_peak = x[1:][np.argmax(y[1:])]
        if fault == "misalignment":
            assert order_of_peak in (1.0, 2.0)
            assert y[np.argmin(np.abs(x - 2))] > 100 * y[np.argmin(np.abs(x - 3))]
        if fault == "crack":
            for o in (1, 2, 3):  # a local maximum at each of 1x, 2x, 3x
                j = int(np.argmin(np.abs(x - o)))
                assert y[j] > y[j - 1] and y[j] > y[j + 1]
        labels = [ln.get_label() for ln in axes[1, col].lines]
        assert labels == ["0.5x", "1x", "2x", "3x"]
        xs, ys = axes[1, col].lines[2].get_data()  # the 2x track versus speed
        np.testing.assert_allclose(xs, spectra.speeds_rad_s)
        np.testing.assert_allclose(ys, np.maximum(spectra.amplitude_at(fault, 2) * 1e6, 1e-9))


def test_write_fault_spectra_files(tmp_path):
    paths = write_fault_spectra(tmp_path, speeds_rad_s=(450.0,), settle_s=0.1, ramp_s=0.05,
                                n_revolutions=4, scenario=SCENARIO, faults=("misalignment",))
    assert paths["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = paths["csv"].read_text().splitlines()
    assert rows[0] == "fault,speed_rad_s,order,amplitude_m" and len(rows) == 1 + 21
    with pytest.raises(ValueError, match="faults entry"):
        fault_spectra(faults=("spall",), speeds_rad_s=(450.0,))
