"""Flight truth: consistency of attitude, rates, specific force, velocity, position.

Also the segment masks and the seeds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.scenario import load_scenario
from workbench.core import geometry as kin
from workbench.simulation.flight import (G_NED, GRAVITY, FlightProfile, Segment, Turbulence,
                                         flight_from_scenario, generate_flight,
                                         profile_from_scenario, smoothstep7,
                                         turbulence_components)

DEG = math.pi / 180


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


@pytest.fixture(scope="module")
def profile(scenario):
    return profile_from_scenario(scenario)


@pytest.fixture(scope="module")
def truths(profile):
    """Deterministic and turbulent default mission at 100 and 200 Hz."""
    return {(rate, turb): generate_flight(profile, rate, turbulence=turb, seed=11)
            for rate in (100.0, 200.0) for turb in (False, True)}


def test_default_mission_shape(truths):
    tr = truths[(200.0, True)]
    assert tr.n == 120000 and tr.time[-1] == pytest.approx(599.995)
    assert tr.attitude.shape == tr.body_rate.shape == tr.specific_force.shape == (tr.n, 3)
    assert tr.position.shape == tr.velocity.shape == tr.acceleration.shape == (tr.n, 3)
    assert tr.dcm.shape == (tr.n, 3, 3) and tr.quaternion.shape == (tr.n, 4)
    assert tr.stationary.dtype == bool and tr.turning.dtype == bool
    # the stationary leg: 200 s = 40000 samples, never turning
    assert tr.stationary.sum() == 40000
    assert not np.any(tr.stationary & tr.turning)


def test_smoothstep_closed_forms():
    x = np.linspace(-0.5, 1.5, 2001)
    s, d1, d2 = smoothstep7(x)
    h = x[1] - x[0]
    assert s[0] == 0 and s[-1] == 1
    np.testing.assert_allclose(np.gradient(s, h)[1:-1], d1[1:-1], atol=3e-5)
    np.testing.assert_allclose(np.gradient(d1, h)[1:-1], d2[1:-1], atol=3e-4)
    assert smoothstep7(0.5)[0] == pytest.approx(0.5, abs=1e-15)


def test_at_rest_reads_gravity(truths):
    tr = truths[(200.0, True)]
    ground = tr.mask("ground")
    np.testing.assert_array_equal(tr.specific_force[ground],
                                  np.tile([0.0, 0.0, -GRAVITY], (ground.sum(), 1)))
    np.testing.assert_array_equal(tr.body_rate[ground], 0.0)
    np.testing.assert_array_equal(tr.position[ground], 0.0)


@pytest.mark.parametrize("turb", [False, True])
def test_body_rates_integrate_to_attitude(truths, turb):
    # second-order integrator: the error must fall by 4 when the step halves
    errs = []
    for rate in (100.0, 200.0):
        tr = truths[(rate, turb)]
        q = kin.integrate_body_rates(tr.quaternion[0], tr.body_rate, tr.dt)
        dq = kin.quat_multiply(kin.quat_conjugate(tr.quaternion), q)
        errs.append(np.max(np.linalg.norm(kin.quat_to_rotvec(dq), axis=-1)))
    assert errs[1] < 2e-5
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.15)
    # and the Euler angles of the stored DCM are the stored attitude
    tr = truths[(200.0, turb)]
    np.testing.assert_allclose(kin.euler_to_dcm(tr.attitude), tr.dcm, atol=1e-12)
    np.testing.assert_allclose(kin.quat_to_dcm(tr.quaternion), tr.dcm, atol=1e-12)


@pytest.mark.parametrize("turb", [False, True])
def test_specific_force_is_derivative_of_velocity(truths, turb):
    tr = truths[(200.0, turb)]
    h = tr.dt
    a_from_f = np.einsum("nij,nj->ni", tr.dcm, tr.specific_force) + G_NED
    np.testing.assert_allclose(a_from_f, tr.acceleration, atol=1e-12)
    dv = (tr.velocity[2:] - tr.velocity[:-2]) / (2 * h)
    # central-difference error h²/6 |v'''|; |v'''| = |a''| bounded from the data
    a2 = np.max(np.abs(tr.acceleration[2:] - 2 * tr.acceleration[1:-1]
                       + tr.acceleration[:-2])) / h**2
    tol = 1.5 * h**2 / 6 * a2
    assert np.max(np.abs(dv - a_from_f[1:-1])) <= tol
    assert tol < 1e-3


@pytest.mark.parametrize("turb", [False, True])
def test_velocity_integrates_to_position(truths, turb):
    tr = truths[(200.0, turb)]
    h = tr.dt
    dp = (tr.position[2:] - tr.position[:-2]) / (2 * h)
    a1 = np.max(np.abs(np.diff(tr.acceleration, axis=0))) / h   # |p'''| = |a'|
    assert np.max(np.abs(dp - tr.velocity[1:-1])) <= 1.5 * h**2 / 6 * a1
    # and the trapezoid of v reproduces the position to O(h²) over the whole flight
    trap = np.concatenate([[tr.position[0]], tr.position[0] + np.cumsum(
        0.5 * (tr.velocity[1:] + tr.velocity[:-1]) * h, axis=0)])
    assert np.max(np.abs(trap - tr.position)) <= tr.time[-1] * h**2 / 12 * a1


def test_euler_rates_are_derivatives_of_attitude(truths):
    tr = truths[(200.0, True)]
    att = np.unwrap(tr.attitude, axis=0)
    h = tr.dt
    d = (att[2:] - att[:-2]) / (2 * h)
    r = tr.euler_rate
    r2 = np.max(np.abs(r[2:] - 2 * r[1:-1] + r[:-2]), axis=0) / h**2    # |angle'''| per axis
    assert np.all(np.max(np.abs(d - r[1:-1]), axis=0) <= 1.5 * h**2 / 6 * r2)


def test_coordinated_turn_closed_form():
    V, bank = 25.0, 30 * DEG
    prof = FlightProfile(segments=(
        Segment("cruise", 10.0, speed=V),
        Segment("turn", 30.0, bank=bank, transition=3.0),
    ), initial_speed=V)
    tr = generate_flight(prof, 200.0, turbulence=False)
    steady = tr.time > 15.0
    rate = GRAVITY * math.tan(bank) / V                       # tan(phi) = V psi'/g
    np.testing.assert_allclose(tr.euler_rate[steady, 2], rate, rtol=1e-12)
    np.testing.assert_allclose(tr.attitude[steady, 0], bank, atol=1e-12)
    # no lateral specific force anywhere (coordination); load factor 1/cos(bank) in the turn
    np.testing.assert_allclose(tr.specific_force[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(tr.specific_force[steady, 2], -GRAVITY / math.cos(bank), rtol=1e-12)
    # circle of radius V²/(g tan bank): speed constant, centripetal acceleration V·rate
    np.testing.assert_allclose(np.linalg.norm(tr.acceleration[steady], axis=1), V * rate,
                               rtol=1e-12)
    assert tr.turning[steady].all() and not tr.turning[tr.time < 10].any()


def test_coordinated_in_climb_and_deterministic_default(truths):
    tr = truths[(200.0, False)]
    np.testing.assert_allclose(tr.specific_force[:, 1], 0.0, atol=1e-12)
    # bank limits of the default mission: turns of 20-30 degrees (the body roll differs from
    # the wind-axis bank by the angle of attack's projection, below 0.1 degree here)
    assert np.degrees(np.max(tr.attitude[:, 0])) == pytest.approx(30.0, abs=0.1)
    assert np.degrees(np.min(tr.attitude[:, 0])) == pytest.approx(-20.0, abs=0.1)


def test_stationary_leg_is_steady_without_turbulence(truths, profile):
    tr = truths[(200.0, False)]
    s = tr.stationary
    np.testing.assert_allclose(tr.body_rate[s], 0.0, atol=1e-15)
    np.testing.assert_allclose(tr.acceleration[s], 0.0, atol=1e-12)
    np.testing.assert_allclose(tr.attitude[s, :2], np.tile([0.0, 3 * DEG], (s.sum(), 1)),
                               atol=1e-12)
    np.testing.assert_allclose(tr.speed[s], 22.0, rtol=1e-15)


def test_turbulence_rms_and_determinism(truths, profile):
    det, tur = truths[(200.0, False)], truths[(200.0, True)]
    # a 210 s turbulent window (climb to the calm roll-out before the stationary leg)
    s = (tur.time >= 35.0) & (tur.time < 245.0)
    # the stationary leg is flown in calm air (scenario default)
    np.testing.assert_array_equal(tur.acceleration[tur.stationary],
                                  det.acceleration[tur.stationary])
    # attitude perturbation: roll deviation RMS = configured sigma (16 sinusoids, 240 s window)
    droll = tur.attitude[s, 0] - det.attitude[s, 0]
    assert np.sqrt(np.mean(droll**2)) == pytest.approx(profile.turbulence.attitude_sigma, rel=0.15)
    da = tur.acceleration[s] - det.acceleration[s]
    np.testing.assert_allclose(np.sqrt(np.mean(da**2, axis=0)), profile.turbulence.accel_sigma,
                               rtol=0.15)
    # off on the ground, same seed same flight, another seed another one
    np.testing.assert_array_equal(tur.body_rate[tur.mask("ground")], 0.0)
    again = generate_flight(profile, 200.0, turbulence=True, seed=11)
    np.testing.assert_array_equal(again.specific_force, tur.specific_force)
    other = generate_flight(profile, 200.0, turbulence=True, seed=12)
    assert np.max(np.abs(other.specific_force[s] - tur.specific_force[s])) > 0.01
    # disabling turbulence in the profile gives the deterministic flight
    quiet = FlightProfile(segments=profile.segments, turbulence=Turbulence(enabled=False))
    np.testing.assert_array_equal(generate_flight(quiet, 200.0, seed=11).position, det.position)


def test_flight_from_scenario_uses_imu_rate(scenario):
    tr = flight_from_scenario(scenario, seed=3, turbulence=False)
    assert tr.rate_hz == scenario["imu"]["rate_hz"] and tr.n == 120000
    assert not tr.turbulent


def test_user_scenario_overrides_segments(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[flight]\nsegments = [{ label = "a", duration_s = 5.0, speed_mps = 10.0 },\n'
                 '  { label = "b", duration_s = 5.0, stationary = true }]\n'
                 '[flight.turbulence]\nenabled = false\n')
    tr = flight_from_scenario(load_scenario(p))
    assert tr.n == 2000 and tr.segment_labels == ("a", "b") and tr.stationary.sum() == 1000


@pytest.mark.parametrize("seg, msg", [
    ({"label": "x", "duration_s": 5.0, "speed_mp": 3.0}, "did you mean 'speed_mps'"),
    ({"label": "x"}, "duration_s is required"),
    ({"label": "x", "duration_s": -1.0}, "duration_s must be positive"),
    ({"label": "x", "duration_s": 5.0, "bank_deg": 20.0}, "below 1 m/s"),
    ({"label": "x", "duration_s": 5.0, "speed_mps": 10.0, "stationary": True}, "stationary"),
])
def test_bad_segments_raise(seg, msg):
    sc = load_scenario().overlay({"flight": {"segments": [seg], "turbulence": {"enabled": False}},
                                  "imu": {"rate_hz": 100.0}})
    with pytest.raises(ValueError, match=msg):
        flight_from_scenario(sc)


def test_turbulence_needs_a_seed(profile):
    with pytest.raises(ValueError, match="seed is required"):
        generate_flight(profile, 200.0, turbulence=True)


def test_turbulence_components_reconstruct_the_perturbation(truths, profile):
    det, tur = truths[(200.0, False)], truths[(200.0, True)]
    tc = turbulence_components(profile, 11)
    lo, hi = profile.turbulence.band
    assert np.all((tc["freq_hz"] >= lo) & (tc["freq_hz"] <= hi))
    np.testing.assert_allclose(np.sum(tc["amplitude"] ** 2 / 2, axis=1),
                               [profile.turbulence.attitude_sigma**2] * 3
                               + [profile.turbulence.accel_sigma**2] * 3, rtol=1e-12)
    s = (tur.time >= 60.0) & (tur.time < 230.0)  # inside the envelope (the stationary leg is calm)
    t = tur.time[s]
    arg = 2 * np.pi * tc["freq_hz"][3:, None, :] * t[None, :, None] + tc["phase"][3:, None, :]
    da = np.einsum("ctk,ck->tc", np.sin(arg), tc["amplitude"][3:])
    np.testing.assert_allclose(tur.acceleration[s] - det.acceleration[s], da, atol=1e-12)
