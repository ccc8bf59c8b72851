"""Spectra: two-sided PSD convention, predicted tilt noise ∫S|F|²df, vibration diagnostics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.data.recording import Recording, Reference
from workbench.evaluation.spectrum import predicted_tilt_rms, spectrum, vibration, welch_two_sided

G = 9.80665


def test_welch_two_sided_integrates_to_the_variance():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((100_000, 2)) * [0.3, 2.0]
    f, S = welch_two_sided(x, 200.0, 1024)
    var = 2 * np.trapezoid(S, f, axis=0)
    assert var == pytest.approx([0.09, 4.0], rel=0.02)
    assert np.mean(S[5:-5], axis=0) == pytest.approx(np.array([0.09, 4.0]) / 200.0, rel=0.02)


@pytest.mark.parametrize("T", [0.5, 2.0])
def test_predicted_white_tilt_is_S_times_the_two_sided_bandwidth(T):
    """White S through 1/(Tp+1): σ² = S·∫_{−∞}^{∞}|F|²df = S/(2T); paper3: NEB 3/(8T) one-sided."""
    f = np.linspace(0, 500, 200_001)
    S = np.full_like(f, 1e-6)
    assert predicted_tilt_rms(f, S, "aperiodic", T) == pytest.approx(math.sqrt(1e-6 / (2 * T)),
                                                                     rel=1e-3)
    assert predicted_tilt_rms(f, S, "paper3", T) == pytest.approx(
        math.sqrt(1e-6 * 2 * 3 / (8 * T)), rel=1e-3)


def _static_rec(accel_noise, n=60_000, rate=200.0, seed=1):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    acc = rng.standard_normal((n, 3)) * accel_noise + [0, 0, -G]
    gyr = rng.standard_normal((n, 3)) * 1e-7         # negligible gyro noise: the AV part alone
    ref = Reference(source="truth", time=t, down=np.tile([0.0, 0.0, 1.0], (n, 1)))
    return Recording(name="s", kind="csv", time=t, gyro=gyr, accel=acc, rate_hz=rate,
                     sensor_frame="FRD", frd=True, reference=ref)


def test_static_white_accel_predicts_the_replayed_tilt():
    """At rest with white accelerometer noise the AV error is all there is: replay ≈ prediction."""
    rec = _static_rec(0.05)
    r = spectrum(rec, estimators=("aperiodic", "paper3"))
    for e in r.estimators.values():
        # two horizontal axes of S = σ²/f / g² each, through F: σ² = 2·S·NEB_two-sided
        assert e["replayed_deg"] == pytest.approx(math.degrees(e["predicted_rad"]), rel=0.15)
    assert r.vibration["clean"]


def test_vibration_reports_clipping_and_range():
    rec = _static_rec(0.05, n=2000)
    acc = rec.accel.copy()
    acc[100:110, 0] = 2 * G
    import dataclasses

    clipped = np.zeros(rec.n, dtype=bool)
    clipped[100:110] = True
    rec2 = dataclasses.replace(rec, accel=acc, accel_clipped=clipped)
    v = vibration(rec2, rec2.accel + G * rec2.reference_down_imu)
    assert v["clipping"]["accel_samples"] == 10
    assert not v["clean"]
    assert any("±2 g" in w for w in v["warnings"])
    assert v["accel_peak_mps2"] == pytest.approx(np.hypot(2 * G, 0.0), rel=0.05)
