"""The simulated multicopter flight: kinematic consistency of its truth, seeded
reproducibility, GNSS and vibration statistics, and a replay on it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from workbench.core import geometry as kin
from workbench.data.recording import geodetic_to_ned
from workbench.data.multicopter import (
    SMOOTHSTEP_MAX_D1,
    SMOOTHSTEP_MAX_D2,
    MulticopterProfile,
    _alias,
    default_gnss_params,
    multicopter_sensors,
    multicopter_truth,
    simulate_multicopter,
    smoothstep7_derivatives,
)
from workbench.simulation.sensors import GRAVITY
from workbench.simulation.strapdown import strapdown_ned

DUR = 120.0


@pytest.fixture(scope="module")
def truths():
    return {f: multicopter_truth(5, DUR, f) for f in (200.0, 400.0)}


@pytest.fixture(scope="module")
def rec():
    return simulate_multicopter(7, DUR)


def _att_err(tr):
    q = kin.integrate_body_rates(tr.quaternion[0], tr.body_rate, 1.0 / tr.rate_hz)
    return np.max(np.linalg.norm(kin.quat_to_rotvec(
        kin.quat_multiply(kin.quat_conjugate(tr.quaternion), q)), axis=1))


def _vel_err(tr):
    _, v = strapdown_ned(1.0 / tr.rate_hz, tr.specific_force, tr.euler, tr.position[0],
                         tr.velocity[0])
    return np.max(np.abs(v - tr.velocity)) / np.max(np.abs(tr.velocity))


def test_smoothstep_extrema_closed_form():
    x = np.linspace(0, 1, 200001)
    _, d1, d2, d3 = smoothstep7_derivatives(x)
    assert np.max(d1) == pytest.approx(SMOOTHSTEP_MAX_D1, rel=1e-9)
    assert np.max(np.abs(d2)) == pytest.approx(SMOOTHSTEP_MAX_D2, rel=1e-8)
    # d2 is the derivative of d1 (central differences, O(h²))
    h = x[1] - x[0]
    assert np.allclose(np.gradient(d1, h)[1:-1], d2[1:-1], atol=1e-6)
    assert np.allclose(np.gradient(d2, h)[1:-1], d3[1:-1], atol=1e-5)


def test_gyro_integrates_to_the_attitude(truths):
    # second-order integration of the truth body rates reproduces the truth quaternion;
    # the residual is the integrator's O(dt²) truncation (halving dt divides it by 4)
    e200, e400 = _att_err(truths[200.0]), _att_err(truths[400.0])
    assert e200 < 5e-5
    assert 3.5 < e200 / e400 < 4.5


def test_specific_force_integrates_to_the_velocity(truths):
    # trapezoidal strapdown of f_b with the truth attitude gives the truth velocity
    # to O(dt²) (relative to the largest velocity component)
    e200, e400 = _vel_err(truths[200.0]), _vel_err(truths[400.0])
    assert e200 < 2e-5
    assert 3.5 < e200 / e400 < 4.5


def test_derivatives_are_consistent(truths):
    # central differences of each quantity converge to its analytic derivative at O(h²):
    # the error at step h is a quarter of that at 2h, and small
    tr = truths[400.0]
    dt = 1.0 / tr.rate_hz
    for x, dx in ((tr.position, tr.velocity), (tr.velocity, tr.acceleration),
                  (tr.acceleration, tr.jerk), (tr.euler[:, :2], tr.euler_rate[:, :2]),
                  (np.unwrap(tr.euler[:, 2]), tr.euler_rate[:, 2])):
        e1 = np.max(np.abs((x[3:-1] - x[1:-3]) / (2 * dt) - dx[2:-2]))
        e2 = np.max(np.abs((x[4:] - x[:-4]) / (4 * dt) - dx[2:-2]))
        assert e1 < 1e-3 * max(1.0, np.max(np.abs(dx)))
        assert 3.0 < e2 / e1 < 5.0


def test_thrust_along_body_z_and_tilt_from_acceleration(truths):
    tr = truths[200.0]
    k = MulticopterProfile().rotor_drag_per_s
    C = tr.dcm
    vh = tr.velocity * [1, 1, 0]
    # f_b = C_bn (T_n + d_n) with the thrust T_n along -z_b: f_b,xy = (C_bn d_n)_xy
    d_b = np.einsum("nji,nj->ni", C, -k * vh)
    assert np.max(np.abs(tr.specific_force[:, :2] - d_b[:, :2])) < 1e-12
    # the tilt is the angle of the thrust from the vertical
    T = tr.acceleration - [0, 0, GRAVITY] + k * vh
    tilt = np.arctan2(np.hypot(T[:, 0], T[:, 1]), -T[:, 2])
    assert np.max(np.abs(tilt - tr.tilt)) < 1e-9
    # the accelerometer vertical is off the truth by atan(|a_h| / (g - a_z))
    av = kin.down_from_specific_force(tr.specific_force)
    err = np.arccos(np.clip(np.sum(av * tr.down, 1), -1, 1))
    a = tr.acceleration
    assert np.allclose(err, np.arctan2(np.hypot(a[:, 0], a[:, 1]), GRAVITY - a[:, 2]),
                       atol=1e-6)


def test_legs_respect_the_speed_and_acceleration_limits():
    p = MulticopterProfile(wobble_deg=0.0, wander_accel_mps2=0.0)
    tr = multicopter_truth(3, 300.0, 50.0, p)
    a = np.linalg.norm(tr.acceleration, axis=1)
    v = np.linalg.norm(tr.velocity, axis=1)
    assert a.max() <= p.max_accel_mps2 * (1 + 1e-9)
    assert v.max() <= p.speed_mps[1] * (1 + 1e-9)
    bound = math.atan((p.max_accel_mps2 + p.rotor_drag_per_s * p.speed_mps[1])
                      / (GRAVITY - p.max_accel_mps2))
    assert tr.tilt.max() <= bound
    assert np.rad2deg(np.max(np.abs(tr.euler_rate[:, 2]))) <= p.yaw_rate_dps[1] * (1 + 1e-9)
    # on the ground at both ends: at rest, level, motors off at the very start and end
    for i in (0, -1):
        assert np.allclose(tr.velocity[i], 0) and tr.tilt[i] == 0 and tr.rotor_ratio[i] == 0
    assert tr.position[-1, 2] == 0 and tr.position.min(0)[2] < -p.altitude_m[0] + 1e-9
    # the flight has holds, yaw turns and translations
    assert {0, 1, 2, 3, 4} <= set(np.unique(tr.phase))


def test_hover_tilt_matches_the_position_hold_motion():
    # hover holds without yaw turns: the tilt is the multisines' horizontal acceleration
    # over g (RMS per axis sqrt(wobble² + wander²)), to the drag of the small wander speed
    p = MulticopterProfile(rotor_drag_per_s=0.0)
    tr = multicopter_truth(4, 300.0, 50.0, p)
    m = tr.phase == 2
    a_rms = math.hypot(GRAVITY * math.tan(math.radians(p.wobble_deg)), p.wander_accel_mps2)
    tilt_rms = np.sqrt(np.mean(tr.tilt[m] ** 2))
    assert tilt_rms == pytest.approx(math.sqrt(2) * a_rms / GRAVITY, rel=0.35)


def test_same_seed_same_bits():
    a = simulate_multicopter(11, 70.0, 100.0)
    b = simulate_multicopter(11, 70.0, 100.0)
    c = simulate_multicopter(12, 70.0, 100.0)
    for x, y in ((a.gyro, b.gyro), (a.accel, b.accel), (a.gnss.position_ned, b.gnss.position_ned),
                 (a.gnss.velocity_ned, b.gnss.velocity_ned), (a.reference.quaternion,
                                                              b.reference.quaternion)):
        assert np.array_equal(x, y)
    assert not np.array_equal(a.gyro, c.gyro)
    assert not np.array_equal(a.reference.quaternion, c.reference.quaternion)
    # a Generator contributes one draw: equal states, equal recordings
    d = simulate_multicopter(np.random.default_rng(5), 70.0, 100.0)
    e = simulate_multicopter(np.random.default_rng(5), 70.0, 100.0)
    assert np.array_equal(d.accel, e.accel) and np.array_equal(d.gnss.velocity_ned,
                                                               e.gnss.velocity_ned)


def test_recording_layout(rec):
    assert rec.kind == "simulation" and rec.frd and rec.reference.source == "truth"
    g, tr = rec.gnss, rec.reference.track
    assert np.allclose(np.diff(g.time), 0.2)
    assert np.allclose(g.position_ned[0], 0.0, atol=1e-6)       # origin = first fix
    assert g.origin == tr.origin
    assert np.allclose(geodetic_to_ned(g.lat, g.lon, g.h, g.origin), g.position_ned)
    assert np.allclose(geodetic_to_ned(tr.lat, tr.lon, tr.h, tr.origin), tr.position_ned)
    assert g.position_std.shape == (3,) and g.velocity_std.shape == (3,)
    # the reference's down is the quaternion's, C_nbᵀ e_3
    d = kin.quat_to_dcm(rec.reference.quaternion)[:, 2, :]
    assert np.allclose(d, rec.reference.down, atol=1e-12)
    b = rec.metadata["simulation"]
    assert all(0.5 <= abs(x) <= 3.0 for x in np.rad2deg(b["gyro_turn_on_bias_rad_s"]))
    assert all(20 <= abs(x) / 9.80665e-3 <= 50 for x in b["accel_turn_on_bias_m_s2"])


def test_gnss_noise_matches_the_stated_sigma(rec):
    g, tr = rec.gnss, rec.reference.track
    k = np.searchsorted(tr.time, g.time)
    assert np.allclose(tr.time[k], g.time)
    ev = g.velocity_ned - tr.velocity_ned[k]
    ep = g.position_ned - tr.position_ned[k]
    n = ev.shape[0]
    # white velocity noise: sample σ within 4 standard errors (1/sqrt(2n)) of the stated σ
    assert np.allclose(np.std(ev, axis=0) / g.velocity_std, 1.0, atol=4 / math.sqrt(2 * n))
    # position: the white part from the first differences, Var = 2σ_w² + 2σ_g²(1 − φ)
    gp = default_gnss_params()
    phi = math.exp(-1.0 / (gp.rate * gp.gm_position_tau))
    scale = np.array([1, 1, gp.vertical_scale])
    var_d = 2 * (gp.position_sigma**2 + gp.gm_position_sigma**2 * (1 - phi)) * scale**2
    # first differences of white noise are MA(1) (lag-1 correlation −1/2): SE of the
    # variance ratio sqrt(2(1 + 2·¼)/n)
    assert np.allclose(np.var(np.diff(ep, axis=0), axis=0) / var_d, 1.0,
                       atol=4 * math.sqrt(3.0 / n))
    assert np.allclose(g.position_std,
                       math.hypot(gp.position_sigma, gp.gm_position_sigma) * scale)


def test_gnss_latency_and_outage_leave_no_invalid_fix():
    gp = dataclasses.replace(default_gnss_params(), latency=0.1, outages=((20.0, 30.0),))
    r = simulate_multicopter(9, 70.0, 100.0, gnss=gp)
    g = r.gnss
    assert np.all(np.isfinite(g.position_ned)) and np.all(np.isfinite(g.velocity_ned))
    assert g.time[0] >= 0.1 and not np.any((g.time >= 20.0) & (g.time < 30.0))
    assert np.allclose(g.position_ned[0], 0.0, atol=1e-6)
    # the fix stamped t reports the truth at t - latency (+ the receiver's error)
    k = np.searchsorted(r.time, g.time - 0.1)
    ev = g.velocity_ned - r.reference.track.velocity_ned[k]
    assert np.all(np.abs(ev) < 6 * g.velocity_std)


def test_gnss_position_sigma_over_seeds():
    # the stationary Gauss–Markov + white error at the first fix, pooled over seeds and
    # axes (normalised by the stated σ): variance 1 within 4 standard errors
    z = []
    for seed in range(24):
        r = simulate_multicopter(100 + seed, 70.0, 50.0)
        z.append(-r.reference.track.position_ned[0] / r.gnss.position_std)
    z = np.concatenate(z)
    assert np.mean(z**2) == pytest.approx(1.0, abs=4 * math.sqrt(2.0 / z.size))


def test_vibration_rms_and_aliases():
    p = MulticopterProfile()
    tr = multicopter_truth(8, DUR, 200.0, p)
    s = multicopter_sensors(tr, 8, p)
    hov = (tr.phase == 2) & (np.abs(tr.rotor_ratio - 1) < 0.02)
    rms = np.sqrt(np.mean(s["vib_accel"][hov] ** 2, axis=0))
    # r ≈ 1 in a hover: the per-axis RMS is the stated one (sum of many tones)
    assert np.allclose(rms, p.vibration_accel_rms_mps2, rtol=0.1)
    rmsg = np.sqrt(np.mean(s["vib_gyro"][hov] ** 2, axis=0))
    assert np.allclose(rmsg, np.deg2rad(p.vibration_gyro_rms_dps), rtol=0.1)
    f0 = s["blade_pass_hz"]
    assert np.all((f0 >= p.blade_pass_hz[0]) & (f0 <= p.blade_pass_hz[1]))
    harm = np.arange(1, len(p.vibration_harmonics) + 1)
    assert np.all(_alias(f0[:, None] * harm, 200.0) >= p.min_alias_hz)
    # point sampling aliases every tone: the power below min_alias/2 is the leakage only
    seg = np.flatnonzero(hov)[:4000]
    x = s["vib_accel"][seg, 2]
    P = np.abs(np.fft.rfft(x * np.hanning(x.size))) ** 2
    f = np.fft.rfftfreq(x.size, 1 / 200.0)
    assert P[f < p.min_alias_hz / 2].sum() < 1e-3 * P.sum()
    # no vibration with the motors off (the initial rest)
    assert np.all(s["vib_accel"][tr.time < p.ground_s] == 0)


def test_bad_input():
    with pytest.raises(ValueError, match="too short"):
        simulate_multicopter(1, 20.0)
    with pytest.raises(ValueError, match="speed_mps"):
        MulticopterProfile(speed_mps=(3.0, 1.0))
    with pytest.raises(ValueError, match="rate_hz"):
        multicopter_truth(1, 70.0, 0.0)
    with pytest.raises(ValueError, match="alias"):
        multicopter_sensors(multicopter_truth(1, 70.0, 200.0), 1,
                            dataclasses.replace(MulticopterProfile(), blade_pass_hz=(100., 100.)))


def test_replay_runs_on_it():
    from workbench.evaluation.replay import replay

    rec = simulate_multicopter(7, 90.0, 100.0)
    res = replay(rec, peers=("vqf",), budget=False, outages_s=())
    assert res.default_estimator == "double_deck"
    for name in ("double_deck", "kf2", "paper3_inertial_cal"):
        assert np.isfinite(res.estimators[name]["rms_inclination_deg"])
    assert np.isfinite(res.peers["vqf"]["rms_inclination_deg"])
    assert res.level2 and all(np.isfinite(v["rms_horizontal_m"]) for v in res.level2.values())
    st = res.settled_scores(["double_deck", "gnss_alone"])
    assert np.isfinite(st["double_deck"]["tilt_rms_rad"])
    assert np.isfinite(st["gnss_alone"]["position_rms_m"])
