"""IMU and GNSS models: error-free identity, statistics against closed forms, seeds and chunks.

Statistical tolerances are 4-5 standard deviations of the estimator used, computed from the
number of runs / effective samples (see workbench.simulation.stats).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from workbench.scenario import load_scenario
from workbench.simulation import chunks, generator, run_ids, stream
from workbench.simulation.flight import flight_from_scenario, generate_flight, profile_from_scenario
from workbench.simulation.gnss import GnssParams, gnss_params_from_scenario, simulate_gnss
from workbench.simulation.sensors import (DEG, DEG_PER_HOUR, DRIFT_INTERP_REL, MICRO_G,
                                          MILLI_G, ImuParams, SensorErrors, drift_knot_step,
                                          gauss_markov, gauss_markov_knots,
                                          imu_params_from_scenario, random_walk, simulate_imu,
                                          white_sigma)


@dataclass
class _Still:
    """A trajectory at rest, for statistics of the errors alone."""

    time: np.ndarray
    body_rate: np.ndarray
    specific_force: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


def still(n: int, rate: float = 100.0) -> _Still:
    t = np.arange(n) / rate
    z = np.zeros((n, 3))
    return _Still(t, z, np.tile([0.0, 0.0, -9.80665], (n, 1)), z, z, z)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


@pytest.fixture(scope="module")
def truth(scenario):
    return flight_from_scenario(scenario, seed=1)


# ------------------------------------------------------------------ conversions
def test_scenario_conversions(scenario):
    p = imu_params_from_scenario(scenario)
    assert p.gyro.noise_density == pytest.approx(0.005 * math.pi / 180, rel=1e-15)
    assert p.gyro.drift_sigma == pytest.approx(4.5 * math.pi / 180 / 3600, rel=1e-15)
    assert p.gyro.turn_on_sigma == pytest.approx(0.05 * math.pi / 180, rel=1e-15)
    assert p.gyro.scale_factor_sigma == pytest.approx(0.01, rel=1e-15)
    assert p.accel.noise_density == pytest.approx(400e-6 * 9.80665, rel=1e-15)
    assert p.accel.turn_on_sigma == pytest.approx(5e-3 * 9.80665, rel=1e-15)
    assert p.accel.drift_sigma == pytest.approx(36e-6 * 9.80665, rel=1e-15)
    # S = N², sigma = N sqrt(f), drift drive 2 sigma²/tau
    np.testing.assert_allclose(p.gyro.white_psd, p.gyro.noise_density**2, rtol=1e-15)
    assert white_sigma(p.gyro.noise_density, 200.0) == pytest.approx(
        p.gyro.noise_density * math.sqrt(200))
    np.testing.assert_allclose(p.gyro.drift_psd, 2 * p.gyro.drift_sigma**2 / 300.0, rtol=1e-15)
    assert pytest.approx(DEG) == DEG_PER_HOUR * 3600
    assert pytest.approx(1000 * MICRO_G) == MILLI_G
    g = gnss_params_from_scenario(scenario)
    gs = scenario["gnss"]      # white parts: R = sigma² / f
    assert g.R_x == pytest.approx(gs["position_sigma_m"] ** 2 / gs["rate_hz"])
    assert g.R_v == pytest.approx(gs["velocity_sigma_mps"] ** 2 / gs["rate_hz"])


def test_bad_parameters_raise():
    with pytest.raises(ValueError, match="drift_model"):
        SensorErrors(drift_model="gauss-markv")
    with pytest.raises(ValueError, match="noise_density"):
        SensorErrors(noise_density=(1.0, 2.0))
    with pytest.raises(ValueError, match="outage 0"):
        GnssParams(outages=((10.0, 5.0),))
    with pytest.raises(ValueError, match="runs"):
        run_ids(0)
    with pytest.raises(ValueError, match="distinct"):
        run_ids([1, 1])
    with pytest.raises(ValueError, match="seed"):
        stream(-1, "imu")


# ------------------------------------------------------------------ IMU
def test_ideal_imu_reproduces_truth(truth):
    out = simulate_imu(truth, ImuParams.ideal(), seed=5, runs=3)
    for r in range(3):
        np.testing.assert_array_equal(out.gyro[r], truth.body_rate)
        np.testing.assert_array_equal(out.accel[r], truth.specific_force)
    assert not np.any(out.errors.gyro_bias) and not np.any(out.errors.accel_scale)


def test_error_decomposition_is_exact(truth, scenario):
    p = imu_params_from_scenario(scenario)
    out = simulate_imu(truth, p, seed=5, runs=[0, 7])
    e = out.errors
    white_g = out.gyro - (1 + e.gyro_scale[:, None]) * truth.body_rate - e.gyro_bias
    white_a = out.accel - (1 + e.accel_scale[:, None]) * truth.specific_force - e.accel_bias
    # white noise sigma = N sqrt(f) (2 x 120000 x 3 samples: relative std of sigma ~ 1e-3)
    assert white_g.std() == pytest.approx(p.gyro.noise_density * math.sqrt(200.0), rel=5e-3)
    assert white_a.std() == pytest.approx(p.accel.noise_density * math.sqrt(200.0), rel=5e-3)
    assert abs(white_g.mean()) < 5 * white_g.std() / math.sqrt(white_g.size)


def test_seeds_and_chunks(truth, scenario):
    p = imu_params_from_scenario(scenario)
    a = simulate_imu(truth, p, seed=9, runs=4)
    b = simulate_imu(truth, p, seed=9, runs=4)
    np.testing.assert_array_equal(a.gyro, b.gyro)
    np.testing.assert_array_equal(a.accel, b.accel)
    c = simulate_imu(truth, p, seed=10, runs=4)
    assert np.all(np.abs(c.gyro - a.gyro).max(axis=(1, 2)) > 0)
    # runs differ from each other
    assert np.abs(a.gyro[0] - a.gyro[1]).max() > 0
    # chunks reproduce the one-shot run
    parts = [simulate_imu(truth, p, seed=9, runs=ids) for ids in chunks(4, 3)]
    np.testing.assert_array_equal(np.concatenate([q.gyro for q in parts]), a.gyro)
    np.testing.assert_array_equal(np.concatenate([q.errors.accel_drift for q in parts]),
                                  a.errors.accel_drift)
    np.testing.assert_array_equal(simulate_imu(truth, p, seed=9, runs=[2]).accel[0], a.accel[2])


def test_switching_a_source_keeps_the_others(truth, scenario):
    p = imu_params_from_scenario(scenario)
    a = simulate_imu(truth, p, seed=2, runs=2)
    rw = simulate_imu(truth, p.with_drift_model("random_walk"), seed=2, runs=2)
    np.testing.assert_array_equal(rw.errors.gyro_turn_on, a.errors.gyro_turn_on)
    def white(o):
        return o.gyro - (1 + o.errors.gyro_scale[:, None]) * truth.body_rate - o.errors.gyro_bias

    np.testing.assert_allclose(white(rw), white(a), atol=1e-15)
    assert np.abs(rw.errors.gyro_drift - a.errors.gyro_drift).max() > 0
    # different streams for IMU and GNSS with one root seed
    assert generator(2, "imu", 0, 0).random() != generator(2, "gnss", 0, 0).random()


def test_turn_on_bias_and_scale_statistics():
    R = 4000
    e = SensorErrors(turn_on_sigma=0.02, scale_factor_sigma=(0.01, 0.02, 0.03), drift_model="none")
    out = simulate_imu(still(2), ImuParams(e, e), seed=3, runs=R)
    tol = 5 / math.sqrt(2 * (R - 1))          # relative std of a sample std
    np.testing.assert_allclose(out.errors.gyro_turn_on.std(axis=0, ddof=1), 0.02, rtol=tol)
    np.testing.assert_allclose(out.errors.accel_scale.std(axis=0, ddof=1), [0.01, 0.02, 0.03],
                               rtol=tol)
    # the turn-on bias is constant in a run; scale factor multiplies the truth exactly
    np.testing.assert_array_equal(out.gyro[:, 0], out.gyro[:, 1])
    np.testing.assert_allclose(out.accel[:, 0, 2], -9.80665 * (1 + out.errors.accel_scale[:, 2])
                               + out.errors.accel_turn_on[:, 2], rtol=1e-15)


def test_gauss_markov_closed_forms():
    # stationary variance sigma² at every time and lag-k autocorrelation exp(-k dt/tau)
    R, n, dt, tau, sig = 3000, 200, 0.01, 0.5, 0.3
    rng = np.random.default_rng(1)
    d = np.stack([gauss_markov(rng, n, sig, tau, dt)[:, 0] for _ in range(R)])
    tol = 5 * math.sqrt(2 / R)              # relative std of a variance over R runs
    for k in (0, n // 2, n - 1):
        assert np.var(d[:, k]) == pytest.approx(sig**2, rel=tol)
    for lag in (1, 10, 50):
        rho = np.mean(d[:, 0] * d[:, lag]) / sig**2
        # std of the mean of a product of two unit-variance correlated normals: sqrt((1+rho²)/R)
        assert rho == pytest.approx(math.exp(-lag * dt / tau), abs=5 * math.sqrt(2 / R))


def _bridge_variance(f, h, tau):
    """Var of d(fh) − [(1−f) d(0) + f d(h)] over σ² for a stationary GM of time τ (exact)."""
    r = lambda s: math.exp(-s / tau)  # noqa: E731
    return (1 + (1 - f)**2 + f**2 - 2 * (1 - f) * r(f * h) - 2 * f * r((1 - f) * h)
            + 2 * f * (1 - f) * r(h))


@pytest.mark.parametrize("tau, dt", [(300.0, 1 / 200), (30.0, 1 / 1000), (0.5, 0.01)])
def test_drift_knot_step_keeps_the_interpolation_residual_within_its_bound(tau, dt):
    M = drift_knot_step(tau, dt)
    h = M * dt
    # the samples between knots sit at f = i/M (M = 1: every sample is a knot, exact)
    worst = max(_bridge_variance(i / M, h, tau) for i in range(M + 1))
    assert worst <= DRIFT_INTERP_REL**2 * (1 + 1e-9)
    assert max(_bridge_variance(f, h, tau) for f in np.linspace(0, 1, 101)) <= \
        DRIFT_INTERP_REL**2 * (1 + 1e-9) or M == 1
    # the largest such step under the documented bound h/(2τ) ≤ rel²
    assert (M + 1) * dt / (2 * tau) > DRIFT_INTERP_REL**2
    assert drift_knot_step(0.5, 0.01) == 1       # short correlation: every sample exact


def test_gauss_markov_knots_statistics():
    """Knots every M samples are the exact GM at M·dt (variance σ², correlation φ^M);
    between them the samples are the linear interpolation; the residual against an
    exact GM path has the bridge variance ``2f(1−f)(1−e^{−h/τ})σ²``."""
    R, n, dt, tau, sig, M = 4000, 121, 0.01, 2.0, 0.3, 12
    rng = np.random.default_rng(3)
    d = np.stack([gauss_markov_knots(rng, n, sig, tau, dt, M)[:, 0] for _ in range(R)])
    assert d.shape == (R, n)
    tol = 5 * math.sqrt(2 / R)
    for k in (0, 60, 120):                           # knots
        assert np.var(d[:, k]) == pytest.approx(sig**2, rel=tol)
    rho = np.mean(d[:, 0] * d[:, 12]) / sig**2
    assert rho == pytest.approx(math.exp(-M * dt / tau), abs=5 * math.sqrt(2 / R))
    f = np.arange(M + 1) / M
    np.testing.assert_allclose(d[:, 12:25], (1 - f) * d[:, [12]] + f * d[:, [24]],
                               rtol=0, atol=1e-15)
    # variance at mid-interval: (1 − 2f(1−f)(1 − φ^M)) σ² (knot correlation φ^M)
    phi = math.exp(-M * dt / tau)
    assert np.var(d[:, 6]) == pytest.approx(sig**2 * (1 - 0.5 * (1 - phi)), rel=tol)
    # step 1 is the exact sequence, draw for draw
    a = gauss_markov_knots(np.random.default_rng(9), 50, [0.1, 0.2], 3.0, 0.01, 1)
    np.testing.assert_array_equal(a, gauss_markov(np.random.default_rng(9), 50, [0.1, 0.2],
                                                  3.0, 0.01))
    # written into a caller's buffer: the same numbers
    buf = np.empty((50, 2))
    b = gauss_markov_knots(np.random.default_rng(9), 50, [0.1, 0.2], 3.0, 0.01, 7, out=buf)
    assert b is buf
    np.testing.assert_array_equal(buf, gauss_markov_knots(np.random.default_rng(9), 50,
                                                          [0.1, 0.2], 3.0, 0.01, 7))
    with pytest.raises(ValueError, match="step"):
        gauss_markov_knots(rng, 10, 0.1, 1.0, 0.01, 0)
    with pytest.raises(ValueError, match="out must have shape"):
        gauss_markov_knots(rng, 10, 0.1, 1.0, 0.01, 3, out=np.empty((9, 1)))


def test_random_walk_variance_grows_linearly():
    R, n, dt, K = 3000, 100, 0.01, 0.2
    rng = np.random.default_rng(2)
    d = np.stack([random_walk(rng, n, K, dt)[:, 0] for _ in range(R)])
    assert np.all(d[:, 0] == 0)
    tol = 5 * math.sqrt(2 / R)
    for k in (10, 99):
        assert np.var(d[:, k]) == pytest.approx(K**2 * k * dt, rel=tol)


def test_imu_drift_models_through_simulate():
    R, n, rate = 2000, 300, 100.0
    e = SensorErrors(drift_sigma=0.01, drift_tau=1.0)
    out = simulate_imu(still(n, rate), ImuParams(e, e), seed=4, runs=R)
    d = out.errors.gyro_drift
    tol = 5 * math.sqrt(2 / (3 * R))
    assert np.var(d[:, -1]) == pytest.approx(0.01**2, rel=tol)
    # default random-walk density sigma sqrt(2/tau): Var d(t) = 2 sigma² t / tau
    rw = simulate_imu(still(n, rate), ImuParams(e, e).with_drift_model("random_walk"), seed=4,
                      runs=R)
    t_end = (n - 1) / rate
    assert np.var(rw.errors.accel_drift[:, -1]) == pytest.approx(2 * 0.01**2 * t_end / 1.0, rel=tol)


# ------------------------------------------------------------------ GNSS
def test_ideal_gnss_reproduces_truth(truth):
    g = simulate_gnss(truth, GnssParams.ideal(5.0), seed=1, runs=2)
    assert g.time.size == 3000 and np.all(np.diff(g.time) == pytest.approx(0.2))
    np.testing.assert_array_equal(truth.time[g.imu_index], g.time)
    np.testing.assert_array_equal(g.pos[1], truth.position[g.imu_index])
    np.testing.assert_array_equal(g.vel[0], truth.velocity[g.imu_index])
    assert g.valid.all()


def test_gnss_latency_reports_delayed_truth(scenario):
    prof = profile_from_scenario(scenario)
    t200 = generate_flight(prof, 200.0, turbulence=True, seed=4)
    # latency a whole number of samples: exactly the earlier truth sample
    g = simulate_gnss(t200, GnssParams(rate=10.0, latency=0.1), seed=1)
    v = g.valid
    assert not v[0] and v[1:].all()
    np.testing.assert_array_equal(g.pos[0, v], t200.position[g.imu_index[v] - 20])
    # latency of half a sample: the Hermite interpolant equals the 400 Hz truth at the odd sample
    t400 = generate_flight(prof, 400.0, turbulence=True, seed=4)
    g = simulate_gnss(t200, GnssParams(rate=10.0, latency=0.0025), seed=1)
    v = g.valid
    ref_idx = np.rint((g.time[v] - 0.0025) * 400).astype(int)
    np.testing.assert_allclose(g.pos[0, v], t400.position[ref_idx], atol=1e-6)
    np.testing.assert_allclose(g.vel[0, v], t400.velocity[ref_idx], atol=1e-5)
    # the total error includes the latency: about -latency * velocity
    np.testing.assert_allclose(g.pos_error[0, v], -0.0025 * t400.velocity[ref_idx], atol=5e-4)


def test_gnss_noise_statistics():
    R, n = 400, 30001
    p = GnssParams(rate=10.0, position_sigma=2.0, velocity_sigma=0.1, gm_position_sigma=1.5,
                   gm_position_tau=5.0, vertical_scale=2.0)
    g = simulate_gnss(still(n, 100.0), p, seed=8, runs=R)
    m = g.time.size
    white = g.pos_noise - g.pos_gm
    tol = 5 * math.sqrt(2 / (R * m))
    np.testing.assert_allclose(white.std(axis=(0, 1)), [2.0, 2.0, 4.0], rtol=tol)
    np.testing.assert_allclose(g.vel_noise.std(axis=(0, 1)), [0.1, 0.1, 0.2], rtol=tol)
    # Gauss-Markov: stationary sigma and lag-1 correlation exp(-1/(f tau))
    gm = g.pos_gm[..., 0]
    assert np.std(gm[:, 0]) == pytest.approx(1.5, rel=5 * math.sqrt(2 / R))
    phi = math.exp(-1 / (10.0 * 5.0))
    rho1 = np.mean(gm[:, 1:] * gm[:, :-1]) / np.mean(gm**2)
    assert rho1 == pytest.approx(phi, abs=5e-3)
    np.testing.assert_array_equal(g.pos, g.pos_noise)      # the truth at rest is zero


def test_outages_flag_and_leave_other_epochs_alone(truth):
    p = GnssParams(rate=5.0, position_sigma=2.5, velocity_sigma=0.05)
    base = simulate_gnss(truth, p, seed=3, runs=2)
    out = simulate_gnss(truth, replace(p, outages=((100.0, 160.0), (300.0, 300.4))), seed=3, runs=2)
    inside = ((out.time >= 100.0) & (out.time < 160.0)) | ((out.time >= 300.0) & (out.time < 300.4))
    np.testing.assert_array_equal(out.valid, ~inside)
    assert inside.sum() == 300 + 2
    assert np.isnan(out.pos[:, inside]).all() and np.isnan(out.vel[:, inside]).all()
    np.testing.assert_array_equal(out.pos[:, ~inside], base.pos[:, ~inside])
    kept = simulate_gnss(truth, replace(p, outages=((100.0, 160.0),)), seed=3, runs=2,
                         invalid_fill=None)
    np.testing.assert_array_equal(kept.pos, base.pos)


def test_gnss_seeds_and_chunks(truth, scenario):
    p = gnss_params_from_scenario(scenario)
    a = simulate_gnss(truth, p, seed=6, runs=5)
    np.testing.assert_array_equal(simulate_gnss(truth, p, seed=6, runs=range(2, 5)).pos, a.pos[2:])
    assert np.abs(simulate_gnss(truth, p, seed=7, runs=5).pos - a.pos).min() > 0
    with pytest.raises(ValueError, match="exceeds the truth rate"):
        simulate_gnss(truth, replace(p, rate=500.0), seed=6)
