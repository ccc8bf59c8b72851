"""Turn low-pass with hysteresis and the acceleration gate of ``estimate_inertial_scheme``.

* Hysteresis: a yaw-rate profile that crosses the threshold, then stays between the
  release and the threshold, stays cut; without a release it reconnects.
* Turn low-pass: the cut starts and ends at the samples where the discrete first-order
  low-pass of the rate steps, ``r̄_m = r₁(1 − (1−β)^m)``, crosses threshold and release.
* Gate: a constant extra acceleration beyond the gate cuts the AV; the estimate then
  follows the gyros exactly (held in frame ``I``) and the calibration is frozen.
* Timeout: the cut lasts exactly ``round(timeout/dt)`` samples, then the AV is
  reconnected while the calibration stays frozen.
* A gate that never fires leaves the recursion bit for bit as without it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from workbench.estimators.level1.inertial import (
    SchemeSettings,
    estimate_inertial_scheme,
    scheme_parameters,
)

G = 9.80665
DT = 0.005


def _scheme(t, gyro, accel, **kw):
    """``estimate_inertial_scheme`` with the settings of :class:`SchemeSettings` in ``kw``
    gathered into its record (the rest passed as they are)."""
    names = {f.name for f in dataclasses.fields(SchemeSettings)}
    st = SchemeSettings(**{k: kw.pop(k) for k in list(kw) if k in names})
    return estimate_inertial_scheme(t, gyro, accel, scheme=st, **kw)


def _yaw_profile(segments):
    """Level sensor, f = (0, 0, -g), yaw rate piecewise constant: [(duration_s, rate_dps)]."""
    rate = np.concatenate([np.full(int(round(d / DT)), np.deg2rad(r)) for d, r in segments])
    n = rate.size
    gyro = np.column_stack([np.zeros(n), np.zeros(n), rate])
    return np.arange(n) * DT, gyro, np.tile([0.0, 0.0, -G], (n, 1))


def _runs(mask):
    """(start, stop) index pairs of the True runs of a bool array."""
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0], strict=True))


def test_hysteresis_keeps_the_cut_between_release_and_threshold():
    """20 deg/s (above 10), then 7 deg/s (between release 5 and threshold 10), then 2 deg/s."""
    t, gyro, f = _yaw_profile([(5.0, 0.0), (5.0, 20.0), (5.0, 7.0), (5.0, 2.0)])
    thr, rel = np.deg2rad(10.0), np.deg2rad(5.0)
    _, _, cut = _scheme(t, gyro, f, turn_threshold=thr, turn_release=rel)
    k = np.arange(t.size)
    n5 = int(round(5.0 / DT))
    # the raw rate of sample k (calibrated, about the last vertical = +z) decides sample k
    assert not cut[k < n5].any()
    assert cut[(k >= n5) & (k < 3 * n5)].all()
    assert not cut[k >= 3 * n5].any()
    # without hysteresis the 7 deg/s segment reconnects
    _, _, cut0 = _scheme(t, gyro, f, turn_threshold=thr)
    assert cut0[(k >= n5) & (k < 2 * n5)].all() and not cut0[k >= 2 * n5].any()


def test_turn_lowpass_cuts_and_reconnects_at_the_predicted_samples():
    tau, r1, r2 = 0.5, 20.0, 1.0
    thr, rel = np.deg2rad(10.0), np.deg2rad(5.0)
    t, gyro, f = _yaw_profile([(5.0, 0.0), (5.0, r1), (5.0, r2)])
    _, _, cut = _scheme(t, gyro, f, turn_threshold=thr, turn_release=rel,
                                         turn_tau=tau)
    beta = -np.expm1(-DT / tau)
    n5 = int(round(5.0 / DT))
    m = np.arange(1, n5 + 1)
    # after m samples of the step r1: r1 (1 - (1 - beta)^m); cut on the first one above thr
    rise = np.deg2rad(r1) * (1.0 - (1.0 - beta) ** m)
    on = n5 + np.argmax(rise > thr)
    # then from r_end towards r2: r2 + (r_end - r2)(1 - beta)^m; ends at the first <= rel
    r_end = rise[-1]
    fall = np.deg2rad(r2) + (r_end - np.deg2rad(r2)) * (1.0 - beta) ** m
    off = 2 * n5 + np.argmax(fall <= rel)
    assert _runs(cut) == [(on, off)]
    # the delay is about tau ln(r1 / (r1 - thr)) = 0.35 s: turbulence averaging, not instant
    assert (on - n5) * DT == pytest.approx(tau * np.log(r1 / (r1 - 10.0)), abs=DT)


def _accelerated_roll(a_x=5.0, roll_dps=2.0, pre_s=10.0, acc_s=5.0, post_s=10.0):
    """Level at rest, then a constant acceleration a_x (world x) for acc_s while rolling at
    roll_dps about x, then at rest with the roll kept.  Returns t, gyro, f, down_true, mask."""
    n0, n1, n2 = (int(round(s / DT)) for s in (pre_s, acc_s, post_s))
    n = n0 + n1 + n2
    k = np.arange(n)
    acc = (k >= n0) & (k < n0 + n1)
    w = np.deg2rad(roll_dps)
    phi = w * DT * np.clip(k - n0, 0, n1)
    gyro = np.zeros((n, 3))
    gyro[acc, 0] = w
    ax = np.where(acc, a_x, 0.0)
    f = np.column_stack([ax, -G * np.sin(phi), -G * np.cos(phi)])
    down = np.column_stack([np.zeros(n), np.sin(phi), np.cos(phi)])
    return k * DT, gyro, f, down, acc


def test_gate_cuts_a_constant_acceleration_and_the_estimate_follows_the_gyros():
    t, gyro, f, truth, acc = _accelerated_roll()
    kw = dict(T=1.0, calibration_tau=20.0, accel_gate=1.0, angle_gate=np.deg2rad(20.0),
              gate_tau=0.05)
    down, bias, cut = _scheme(t, gyro, f, **kw)
    plain, _, _ = _scheme(t, gyro, f, T=1.0, calibration_tau=20.0)
    runs = _runs(cut)
    assert len(runs) == 1
    k0, k1 = runs[0]
    a0 = int(np.argmax(acc))
    # detection: the first sample where the low-passed f in I (a rotation of the
    # body-frame low-pass; here f_I ~ (a_x, 0, -g) from the step on) fails a test
    alpha = -np.expm1(-DT / 0.05)
    m = np.arange(1, 200)
    fx = 5.0 * (1.0 - (1.0 - alpha) ** m)
    fail = (np.abs(np.hypot(fx, G) - G) > 1.0) | (np.arctan2(fx, G) > np.deg2rad(20.0))
    assert k0 - a0 == pytest.approx(np.argmax(fail), abs=1)
    # reconnection once the low-passed f has decayed back inside both tests
    clear = ~((np.abs(np.hypot(5.0 * (1.0 - alpha) ** m, G) - G) > 1.0)
              | (np.arctan2(5.0 * (1.0 - alpha) ** m, G) > np.deg2rad(20.0)))
    assert k1 - (a0 + int(acc.sum())) == pytest.approx(np.argmax(clear), abs=1)
    # while cut the vertical is carried by the calibrated gyros alone (the calibration took
    # a little of the leak before detection as a bias, and is then frozen): a constant
    # rate w - b, so the body sees the held vertical turn by -(w - b) dt m, exactly
    np.testing.assert_array_equal(bias[k0:k1], np.tile(bias[k0 - 1], (k1 - k0, 1)))
    wc = gyro[k0 + 1] - bias[k0 - 1]
    for k in (k0 + 200, a0 + int(acc.sum()) - 1):
        turned = Rotation.from_rotvec(-wc * DT * (k - k0 + 1)).apply(down[k0 - 1])
        np.testing.assert_allclose(down[k], turned, rtol=0, atol=1e-9)
    err = lambda d: np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", d, truth), -1, 1)))  # noqa: E731
    # the few samples before detection leak into the estimate; the formula follows the AV
    assert err(down)[k1 - 1] < 2.0 and err(plain)[k1 - 1] > 20.0


def test_gate_timeout_reconnects_after_timeout_s_with_calibration_frozen():
    t, gyro, f, _, acc = _accelerated_roll(roll_dps=0.0)
    kw = dict(T=1.0, calibration_tau=20.0, accel_gate=1.0, gate_timeout=1.0)
    _, bias, cut = _scheme(t, gyro, f, **kw)
    runs = _runs(cut)
    assert len(runs) == 1
    k0, k1 = runs[0]
    a0 = int(np.argmax(acc))
    assert k0 == a0                                      # raw f (no gate_tau): immediate
    assert k1 - k0 == int(round(1.0 / DT))               # exactly the timeout
    a1 = a0 + int(acc.sum())
    # reconnected while the condition still holds, calibration frozen all along
    assert not cut[k1:a1].any()
    np.testing.assert_array_equal(bias[a0:a1], np.tile(bias[a0 - 1], (a1 - a0, 1)))
    assert np.any(bias[a1 + 10:] != bias[a1 - 1])        # and resumes afterwards


def test_a_gate_that_never_fires_changes_nothing_bit_for_bit():
    """The gate path (low-pass in I, both tests, timeout counter) with unreachable limits
    leaves the turn/calibration recursion exactly as without it."""
    rng = np.random.default_rng(5)
    t, gyro, f = _yaw_profile([(5.0, 0.0), (10.0, 20.0), (5.0, 7.0), (10.0, 0.0)])
    gyro = gyro + np.deg2rad([0.3, -0.2, 0.1]) + rng.normal(0.0, 2e-3, gyro.shape)
    f = f + rng.normal(0.0, 0.2, f.shape)
    kw = dict(T=1.0, calibration_tau=20.0, turn_threshold=np.deg2rad(10.0),
              turn_release=np.deg2rad(5.0), turn_tau=0.5)
    ref = _scheme(t, gyro, f, **kw)
    gated = _scheme(t, gyro, f, accel_gate=1e6, angle_gate=3.14,
                                     gate_timeout=1.0, gate_tau=0.05, **kw)
    for a, b in zip(ref, gated, strict=True):
        np.testing.assert_array_equal(a, b)
    assert ref[2].any() and np.any(ref[1] != 0.0)       # turns and calibration were active


@pytest.mark.parametrize("kw, needle", [
    ({"turn_threshold": 0.1, "turn_release": 0.2}, "turn_release"),
    ({"turn_threshold": 0.1, "turn_tau": 0.0}, "turn_tau"),
    ({"angle_gate": np.pi}, "angle_gate"),
    ({"accel_gate": -1.0}, "accel_gate"),
    ({"accel_gate": 1.0, "gate_timeout": 0.0}, "gate_timeout"),
    ({"accel_gate": 1.0, "gate_tau": np.nan}, "gate_tau"),
])
def test_bad_gate_options_name_the_field(kw, needle):
    with pytest.raises(ValueError, match=needle):
        scheme_parameters(DT, **kw)
    t, g, f = np.arange(4) * DT, np.zeros((4, 3)), np.tile([0.0, 0.0, -G], (4, 1))
    with pytest.raises(ValueError, match=needle):
        _scheme(t, g, f, **kw)


def test_scheme_parameters_are_the_discrete_coefficients():
    p = scheme_parameters(DT, calibration_tau=20.0, turn_threshold=0.2, turn_tau=0.5,
                          accel_gate=1.0, angle_gate=0.3, gate_timeout=10.0, gate_tau=0.05)
    assert p.kcal == -np.expm1(-DT / 20.0) and p.turn_beta == -np.expm1(-DT / 0.5)
    assert p.turn_off == p.turn_on == 0.2                 # no release: no hysteresis
    assert p.gate_alpha == -np.expm1(-DT / 0.05) and p.gate_max == 2000
    assert p.cos_angle_gate == np.cos(0.3) and p.gating
    off = scheme_parameters(DT)
    assert off.turn_on < 0 and not off.gating and off.turn_beta == 1.0 and off.gate_max < 0
