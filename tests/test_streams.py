"""Stream checks: GNSS delay, reference clock offset and IMU mounting
(workbench.evaluation.streams)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from workbench.evaluation import streams
from workbench.data import read_recording
from workbench.data.recording import Recording, Reference, Track, down_from_quaternion
from workbench.core.geometry import down_from_roll_pitch, euler_rates_to_body_rates, euler_to_dcm

G = 9.80665
RATE = 100.0


def _profile(t, turns: bool = True):
    """Speed V (m/s), course χ (rad) and pitch θ (rad) of a coordinated flight, closed form."""
    v = 20.0 + 2.0 * np.sin(2 * np.pi * t / 37.0)
    if turns:
        chi = -0.15 * 23.0 / (2 * np.pi) * np.cos(2 * np.pi * t / 23.0) \
            - 0.10 * 9.1 / (2 * np.pi) * np.cos(2 * np.pi * t / 9.1 + 1.0)
        chidot = 0.15 * np.sin(2 * np.pi * t / 23.0) + 0.10 * np.sin(2 * np.pi * t / 9.1 + 1.0)
    else:
        chi, chidot = np.full_like(t, 0.3), np.zeros_like(t)
    return v, chi, chidot, 0.05 * np.sin(2 * np.pi * t / 31.0)


def _synthetic(gnss_delay: float = 0.0, seed: int = 0, duration: float = 240.0,
               turns: bool = True, ref_shift: float = 0.0, mount: Rotation | None = None,
               with_ref: bool = True) -> Recording:
    """A 100 Hz IMU (noise, bias) on a turning, speed-varying flight; 5 Hz GNSS velocity whose
    fix stamped t is the vehicle's velocity at t − gnss_delay; the truth attitude as a
    reference stamped ``ref_shift`` late; IMU axes ``v_imu = mount⁻¹ v_body``."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / RATE)
    v, chi, chidot, theta = _profile(t, turns)
    phi = np.arctan(v * chidot / G)                        # coordinated turn
    euler = np.stack([phi, theta, chi], axis=1)
    rates = np.gradient(euler, t, axis=0)
    omega = euler_rates_to_body_rates(euler, rates)
    vel = np.stack([v * np.cos(chi), v * np.sin(chi), np.zeros_like(t)], axis=1)
    acc = np.gradient(vel, t, axis=0)
    c_nb = euler_to_dcm(euler)
    f = np.einsum("nji,nj->ni", c_nb, acc - np.array([0.0, 0.0, G]))
    gyro = omega + np.deg2rad([0.5, -0.3, 0.4]) + rng.normal(0, np.deg2rad(0.02), omega.shape)
    accel = f + rng.normal(0, 0.02, f.shape)
    if mount is not None:
        gyro, accel = mount.inv().apply(gyro), mount.inv().apply(accel)
    tg = np.arange(0.0, duration - 1.0, 0.2)
    vg, cg, _, _ = _profile(tg - gnss_delay, turns)
    gvel = np.stack([vg * np.cos(cg), vg * np.sin(cg), np.zeros_like(tg)], axis=1)
    gvel += rng.normal(0, 0.05, gvel.shape)
    ref = None
    if with_ref:
        q = Rotation.from_euler("ZYX", euler[:, ::-1]).as_quat()[:, [3, 0, 1, 2]]
        ref = Reference("truth", t + ref_shift, down_from_quaternion(q, "NED"), quaternion=q,
                        earth_frame="NED")
    return Recording(name="synthetic", kind="csv", time=t, gyro=gyro, accel=accel, rate_hz=RATE,
                     sensor_frame="FRD", frd=True, gnss=Track(time=tg, velocity_ned=gvel),
                     reference=ref)


@pytest.fixture(scope="module")
def navego(data_dir):
    return read_recording(data_dir / "navego" / "imu1.mat")


# --- the IMU's own vertical and heading rate ------------------------------------------
def test_horizontal_gyro_bias_recovers_the_bias_across_the_vertical():
    """Without linear acceleration the accelerometer vertical is the true one, and the
    steps ``d_{k+1} - d_k - d_k × Δθ_k`` determine the bias across the vertical."""
    t = np.arange(0.0, 200.0, 0.02)
    phi, theta = 0.3 * np.sin(2 * np.pi * t / 7.0), 0.2 * np.sin(2 * np.pi * t / 11.0 + 1.0)
    euler = np.stack([phi, theta, 0.1 * t], axis=1)
    bias = np.deg2rad([1.0, -2.0, 0.5])
    gyro = euler_rates_to_body_rates(euler, np.gradient(euler, t, axis=0)) + bias
    angle = np.concatenate([np.zeros((1, 3)),
                            np.cumsum(0.5 * (gyro[1:] + gyro[:-1]) * 0.02, axis=0)])
    est = streams.horizontal_gyro_bias(t, np.diff(angle, axis=0), down_from_roll_pitch(phi, theta))
    np.testing.assert_allclose(est[:2], bias[:2], atol=np.deg2rad(0.03))
    assert abs(est[2]) < 0.1 * abs(bias[2])     # along the (mean) vertical: held at zero


def test_heading_rate_of_a_coordinated_flight():
    """The complementary vertical keeps the bank the accelerometer does not see: the heading
    rate is right to 3 % of the turn rate, up to the constant bias along the vertical."""
    rec = _synthetic(seed=1)
    _, _, chidot, _ = _profile(rec.time)
    err = streams.vertical_rate(rec.time, rec.gyro, rec.accel, rec.rate_hz) - chidot
    assert np.std(err) < 0.03 * np.sqrt(np.mean(chidot ** 2))
    assert abs(np.mean(err) - np.deg2rad(0.4)) < np.deg2rad(0.1)   # the z bias, 0.4 deg/s


# --- GNSS delay ------------------------------------------------------------------------
@pytest.mark.parametrize("delay", [0.1, 0.2, 0.3])
def test_gnss_delay_recovered_on_synthetic_flight(delay):
    est = streams.identify_gnss_delay(_synthetic(delay, seed=int(delay * 10)))
    assert abs(est.delay_s - delay) < 0.010
    assert est.significant and est.applied and est.correction_s == est.delay_s
    assert 0 < est.sd_s < 0.010 and est.r2 > 0.9
    assert abs(est.gnss_period_s - 0.2) < 1e-9


def test_applying_the_identified_delay_removes_it():
    rec = _synthetic(0.2, seed=5)
    est = streams.identify_gnss_delay(rec)
    fixed = streams.apply_gnss_delay(rec, est.delay_s)
    np.testing.assert_allclose(fixed.gnss.time, rec.gnss.time - est.delay_s, rtol=0, atol=1e-12)
    assert fixed.reference is rec.reference and fixed.gyro is rec.gyro
    again = streams.identify_gnss_delay(fixed)
    assert abs(again.delay_s) < 0.005 and not again.significant


def test_gnss_delay_without_turns_is_not_significant():
    est = streams.identify_gnss_delay(_synthetic(0.2, seed=3, turns=False))
    assert not est.significant
    assert any("excitation" in n or "singular" in n for n in est.notes)


def test_gnss_delay_differs_by_the_artificial_delay_on_navego(navego):
    orig = streams.identify_gnss_delay(navego)
    late = streams.identify_gnss_delay(streams.apply_gnss_delay(navego, -0.15))
    assert abs((late.delay_s - orig.delay_s) - 0.15) < 0.01
    assert late.significant and orig.r2 > 0.9 and late.r2 > 0.9
    # the original is within two GNSS periods/10 of zero (simulated without latency)
    assert abs(orig.delay_s) < 0.02


def test_gnss_delay_bad_arguments_and_missing_gnss():
    rec = _synthetic(0.1, duration=60.0)
    with pytest.raises(ValueError, match="max_delay_s"):
        streams.identify_gnss_delay(rec, max_delay_s=0.0)
    with pytest.raises(ValueError, match="segments"):
        streams.identify_gnss_delay(rec, segments=1)
    bare = dataclasses.replace(rec, gnss=None)
    assert streams.identify_gnss_delay(bare) is None
    with pytest.raises(ValueError, match="no GNSS"):
        streams.apply_gnss_delay(bare, 0.1)


# --- reference alignment -------------------------------------------------------------
def test_aligned_reference_gives_zero_offset_and_identity():
    ra = streams.identify_reference_alignment(_synthetic(seed=7))
    assert abs(ra.reference_delay_s) < 0.002
    assert ra.angle_rad < np.deg2rad(0.2)
    np.testing.assert_allclose(ra.gyro_bias, np.deg2rad([0.5, -0.3, 0.4]), atol=np.deg2rad(0.02))
    assert ra.correlation > 0.99
    rep = streams.check_streams(_synthetic(seed=7))
    assert not any("reference" in w or "rotated" in w for w in rep.warnings)


def test_shifted_and_rotated_reference_detected_on_synthetic_flight():
    mount = Rotation.from_euler("z", -90.0, degrees=True)
    rec = _synthetic(seed=8, ref_shift=4.7, mount=mount)
    rep = streams.check_streams(rec)
    ra = rep.reference
    assert abs(ra.reference_delay_s - 4.7) < 0.005
    assert np.rad2deg((ra.rotation * mount.inv()).magnitude()) < 0.2
    assert abs(np.rad2deg(ra.yaw) + 90.0) < 0.2
    assert abs(ra.roll) < np.deg2rad(0.2) and abs(ra.pitch) < np.deg2rad(0.2)
    # the bias is estimated in the IMU's own axes
    np.testing.assert_allclose(ra.gyro_bias, mount.inv().apply(np.deg2rad([0.5, -0.3, 0.4])),
                               atol=np.deg2rad(0.02))
    assert any(w.startswith("reference clock offset 4.70") for w in rep.warnings)
    assert any(w.startswith("IMU axes rotated 90.0 deg") for w in rep.warnings)


def test_shifted_and_rotated_reference_detected_on_navego(navego):
    mount = Rotation.from_euler("z", -90.0, degrees=True)
    ref = dataclasses.replace(navego.reference, time=navego.reference.time + 4.7)
    rec = dataclasses.replace(navego, reference=ref, gyro=mount.inv().apply(navego.gyro),
                              accel=mount.inv().apply(navego.accel))
    base = streams.identify_reference_alignment(navego)
    rep = streams.check_streams(rec)
    ra = rep.reference
    assert abs(ra.reference_delay_s - base.reference_delay_s - 4.7) < 0.005
    assert abs(ra.reference_delay_s - 4.7) < 0.005          # the original is within 5 ms
    assert np.rad2deg((ra.rotation * mount.inv()).magnitude()) < 0.2
    assert ra.reference_delay_sd_s < 0.005 and np.all(ra.rotation_sd_rad < np.deg2rad(0.2))
    assert len([w for w in rep.warnings if "reference clock offset" in w or "rotated" in w]) == 2
    # the unmodified recording raises neither
    assert abs(base.reference_delay_s) < 0.005 and base.angle_rad < np.deg2rad(0.2)


def test_no_reference_gives_nulls():
    rec = _synthetic(0.1, duration=60.0, with_ref=False)
    assert streams.identify_reference_alignment(rec) is None
    rep = streams.check_streams(rec)
    assert rep.reference is None and rep.to_dict()["reference"] is None
    bare = dataclasses.replace(rec, gnss=None)
    rep = streams.check_streams(bare)
    assert rep.gnss_delay is None and rep.reference is None and rep.warnings == []


def test_reference_residual_beyond_gyro_noise_is_reported():
    rec = _synthetic(seed=9, duration=120.0)
    # a gyro model 100x quieter than the simulated 0.02 deg/s per 100 Hz sample
    quiet = {"gyro_noise": np.deg2rad(0.02) / np.sqrt(RATE) / 100.0, "gyro_scale": 0.0}
    rep = streams.check_streams(rec, sensor_model=quiet)
    assert any(w.startswith("gyro and reference rates differ") for w in rep.warnings)
    honest = {"gyro_noise": np.deg2rad(0.02) / np.sqrt(RATE), "gyro_scale": 0.0}
    ra = streams.identify_reference_alignment(rec, sensor_model=honest)
    # the residual is the gyro noise averaged on the grid (same rate here): ratio ~1
    assert 0.8 < ra.residual_rms / ra.allowed_rms < 1.5


def test_reported_sds_match_the_spread_over_seeds():
    """Seeded Monte Carlo: the spread of the estimates over 10 runs against the mean reported
    SD.  For n = 10 a sample SD over the true one lies in [0.52, 1.45] with 95 % (χ², 9
    degrees of freedom): a ratio above 1.45 means an optimistic SD.  Both SDs are known to
    be conservative (jackknife and sandwich: ratios 0.5-0.7 here, 1.2 for two rotation
    axes), so the lower bound only rules out SDs more than three times too large."""
    d_g, sd_g, d_r, sd_r, rv, sd_rv = [], [], [], [], [], []
    for seed in range(10):
        rec = _synthetic(0.2, seed=100 + seed, duration=120.0)
        g = streams.identify_gnss_delay(rec)
        a = streams.identify_reference_alignment(rec)
        d_g.append(g.delay_s)
        sd_g.append(g.sd_s)
        d_r.append(a.reference_delay_s)
        sd_r.append(a.reference_delay_sd_s)
        rv.append(a.rotation.as_rotvec())
        sd_rv.append(a.rotation_sd_rad)
    ratios = np.r_[np.std(d_g, ddof=1) / np.mean(sd_g), np.std(d_r, ddof=1) / np.mean(sd_r),
                   np.std(rv, axis=0, ddof=1) / np.mean(sd_rv, axis=0)]
    assert np.all((ratios > 0.3) & (ratios < 1.45)), ratios
    # unbiased: the mean GNSS delay within 3 standard errors (+1 ms for the method)
    assert abs(np.mean(d_g) - 0.2) < 3 * np.std(d_g, ddof=1) / np.sqrt(10) + 0.001
    assert abs(np.mean(d_r)) < 3 * np.std(d_r, ddof=1) / np.sqrt(10) + 1e-4


def test_ardupilot_streams(data_dir):
    """A 5 s flight: too few fast GNSS fixes for a delay; the EKF3 board attitude (XKQ) is
    the IMU's own, so neither a clock offset nor a rotation is reported."""
    rec = read_recording(data_dir / "ardupilot" / "sample.bin")
    rep = streams.check_streams(rec)
    g = rep.gnss_delay
    assert not g.significant and np.isnan(g.delay_s) and "only" in g.notes[0]
    assert not any("reference clock" in w or "rotated" in w for w in rep.warnings)
    ra = rep.reference
    assert ra.n_trimmed > 0     # the impact (rates up to 51 rad/s) is left out


def test_euler_reference_equals_quaternion_reference():
    rec = _synthetic(seed=11, duration=60.0, ref_shift=0.3)
    q = rec.reference.quaternion
    yaw, pitch, roll = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_euler("ZYX").T
    euler = Reference("truth", rec.reference.time, rec.reference.down, roll=roll, pitch=pitch,
                      yaw=yaw)
    a = streams.identify_reference_alignment(rec)
    b = streams.identify_reference_alignment(dataclasses.replace(rec, reference=euler))
    assert abs(a.reference_delay_s - 0.3) < 0.002
    assert abs(a.reference_delay_s - b.reference_delay_s) < 1e-9
    assert (a.rotation * b.rotation.inv()).magnitude() < 1e-9


def test_unidentified_delay_is_null_in_the_dictionary():
    rec = _synthetic(0.1, duration=60.0, turns=False)
    rec = dataclasses.replace(rec, gnss=Track(time=rec.gnss.time,
                                              velocity_ned=rec.gnss.velocity_ned * 0.05))
    d = streams.check_streams(rec).to_dict()["gnss_delay"]
    assert d["delay_s"] is None and d["significant"] is False and "only 0" in d["notes"][0]
