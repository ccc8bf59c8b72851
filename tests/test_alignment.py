"""In-motion alignment by velocity matching (:mod:`workbench.estimators.double_deck.alignment`).

Checked: the Jacobian of the gyro bias against finite differences of the kernel's
integrals; exact recovery of the biases and the attitude from noise-free data; the
posterior covariance against a seeded Monte Carlo (normalised errors of mean square
1 within the χ² spread of the run count); what is observable when — in straight
flight the horizontal accelerometer bias is known only as well as the level prior
allows (``σ_b ≈ g σ_level``), with a turn in the window it is known from the data;
and the refusals of bad input.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _synth import coordinated_flight

from workbench.estimators.double_deck import alignment
from workbench.estimators.double_deck.alignment import align_in_motion
from workbench.models.double_deck import DEFAULT_ALIGNMENT, AlignmentSettings

G = 9.80665


def _truth_attitude(s):
    """C_nb at the first sample: rows north, east, down in the sensor axes."""
    d, n = s["down"][0], s["north"]
    return np.stack([n, np.cross(d, n), d])


def _align(s, window, **kw):
    """The alignment on flight ``s`` with settings ``kw`` (GNSS noise: the flight's)."""
    st = AlignmentSettings(window=window, **{"velocity_sigma": s["sigma_v"], **kw})
    return align_in_motion(s["t"], s["gyro"], s["accel"], s["tg"], s["vg"],
                           _truth_attitude(s), settings=st, gravity=G)


def test_gyro_bias_jacobian_matches_finite_differences():
    """``∂u_j/∂b_g = G_j`` (module docstring) to the finite difference's O(δ) error."""
    s = coordinated_flight(True, seed=3, duration=40.0, gyro_noise=0.0, accel_noise=0.0)
    tf = s["tg"][1:150]
    bg = np.array([0.01, -0.02, 0.015])
    U, _, GM, _, _ = alignment._integrals(s["gyro"], s["accel"], s["t"], tf, bg,
                                          np.zeros(3), np.zeros(3))
    h = 1e-6
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        U2 = alignment._integrals(s["gyro"], s["accel"], s["t"], tf, bg + d, np.zeros(3),
                                  np.zeros(3))[0]
        fd = (U2 - U) / h
        assert np.allclose(fd, GM[:, :, i], rtol=1e-3, atol=1e-6 * np.abs(GM).max())


def test_noise_free_data_give_the_biases_exactly():
    """No noise, a turn in the window: biases of 3 deg/s and 50 mg come back to 1e-4 of
    their size, and the start attitude to 5e-5 rad (the synthetic IMU's own sampling
    error: its rates are mid-interval averages)."""
    b_g, b_a = np.deg2rad([3.0, -2.0, 2.5]), np.array([0.49, -0.3, 0.2])
    s = coordinated_flight(True, seed=1, duration=60.0, b_g=b_g, b_a=b_a, gyro_noise=0.0,
                           accel_noise=0.0, sigma_v=0.0)
    s["sigma_v"] = 1e-3      # weights only: the data are exact
    r = _align(s, 50.0, attitude_sd=(1e-3, 1e-3, 1e-3))
    assert np.allclose(r.gyro_bias, b_g, atol=1e-4 * np.abs(b_g).max())
    assert np.allclose(r.accel_bias, b_a, atol=1e-4 * np.abs(b_a).max())
    ang = np.arccos(np.clip((np.trace(r.attitude_start.T @ _truth_attitude(s)) - 1) / 2,
                            -1, 1))
    assert ang < 5e-5
    # the attitude handed on equals the truth at the window's end
    assert np.allclose(r.attitude_end[2], s["down"][r.end_index], atol=1e-5)
    assert r.chi2 < 1e-2


def test_posterior_covariance_matches_monte_carlo():
    """40 seeds, each with its biases and start-attitude error drawn from the priors
    the fit is given (so the posterior covariance is the error's covariance), gyro,
    accelerometer and GNSS noise, 30 s windows with a turn from 20 s: the errors of
    the attitude and of the six biases, divided by their posterior SDs, have mean
    square 1 within ±3√(2/N) each, and within ±3√(2/9N) together."""
    N = 40
    att_sd = np.deg2rad([1.0, 1.0, 2.0])
    sg, sa = 0.02, 0.2
    z2 = []
    for seed in range(N):
        rng = np.random.default_rng(1000 + seed)
        s = coordinated_flight(True, seed=100 + seed, duration=35.0, gyro_noise=1e-3,
                               accel_noise=0.02, b_g=rng.normal(0, sg, 3),
                               b_a=rng.normal(0, sa, 3))
        C = _truth_attitude(s)
        start = alignment._rotation(rng.normal(0, att_sd)) @ C
        st = AlignmentSettings(window=30.0, velocity_sigma=s["sigma_v"],
                               gyro_noise=1e-3 / math.sqrt(100.0),
                               accel_noise=0.02 / math.sqrt(100.0), attitude_sd=tuple(att_sd),
                               gyro_bias_sd=sg, accel_bias_sd=sa)
        r = align_in_motion(s["t"], s["gyro"], s["accel"], s["tg"], s["vg"], start,
                            settings=st, gravity=G)
        dC = r.attitude_start @ C.T            # small rotation, NED: (I + [δ×])
        d_att = np.array([dC[2, 1], dC[0, 2], dC[1, 0]])
        err = np.r_[d_att, r.gyro_bias - s["b_g"], r.accel_bias - s["b_a"]]
        sd = np.sqrt(np.diag(r.covariance))[:9]
        z2.append((err / sd) ** 2)
    ms = np.mean(z2, axis=0)
    assert np.all(np.abs(ms - 1) < 3 * math.sqrt(2 / N)), ms
    assert np.abs(ms.mean() - 1) < 3 * math.sqrt(2 / (9 * N)), ms.mean()


def test_straight_flight_leaves_the_horizontal_accel_bias_to_the_level_prior():
    """Straight and level: the horizontal accelerometer bias and the level are one
    unknown, so the bias's posterior SD is the level prior's ``g σ_level`` (combined
    with its own prior); a window with a turn splits them."""
    lev, sb = math.radians(1.0), 0.5
    implied = 1 / math.sqrt(1 / (G * lev) ** 2 + 1 / sb ** 2)
    straight = _align(coordinated_flight(False, seed=5, duration=60.0), 50.0,
                      attitude_sd=(lev, lev, math.radians(2.0)), accel_bias_sd=sb)
    turning = _align(coordinated_flight(True, seed=5, duration=60.0), 50.0,
                     attitude_sd=(lev, lev, math.radians(2.0)), accel_bias_sd=sb)
    sd_s, sd_t = straight.sd, turning.sd
    for ax in ("accel_bias_x", "accel_bias_y"):
        assert sd_s[ax] == pytest.approx(implied, rel=0.05)
        assert sd_t[ax] < 0.2 * implied
    # along gravity it is observable either way
    assert sd_s["accel_bias_z"] < 0.05 * implied


@pytest.mark.parametrize("kw, msg", [
    ({"window": 500.0}, "longer than the recording"),
    ({"window": 1.0}, "GNSS fixes"),
    ({"initial_attitude": 2 * np.eye(3)}, "rotation matrix"),
    ({"window": -1.0}, "window"),
    ({"attitude_sd": (0.01, 0.0, 0.01)}, "attitude_sd"),
])
def test_bad_input_is_refused(kw, msg):
    s = coordinated_flight(True, seed=2, duration=40.0)
    args = {"window": 30.0, "initial_attitude": _truth_attitude(s), **kw}
    C = args.pop("initial_attitude")
    with pytest.raises(ValueError, match=msg):
        align_in_motion(s["t"], s["gyro"], s["accel"], s["tg"], s["vg"], C,
                        settings=DEFAULT_ALIGNMENT.with_(**args))


def test_nan_gyro_is_refused():
    s = coordinated_flight(True, seed=2, duration=40.0)
    g = s["gyro"].copy()
    g[10, 1] = np.nan
    with pytest.raises(ValueError, match="gyro"):
        align_in_motion(s["t"], g, s["accel"], s["tg"], s["vg"], _truth_attitude(s))


def test_heading_search_finds_an_unknown_heading():
    """The start attitude's heading 150° off and no azimuth prior: 12 trial headings
    and the refinement put the start heading within 1° of the truth (the window holds
    a turn, so heading is observable); the level is kept."""
    s = coordinated_flight(True, seed=11, duration=60.0)
    C = _truth_attitude(s)
    wrong = alignment._rotation(np.array([0.0, 0.0, math.radians(150.0)])) @ C
    st = AlignmentSettings(window=50.0, velocity_sigma=s["sigma_v"], heading_search=12,
                           attitude_sd=(math.radians(2.0), math.radians(2.0), math.pi))
    r = align_in_motion(s["t"], s["gyro"], s["accel"], s["tg"], s["vg"], wrong, settings=st,
                        gravity=G)
    dC = r.attitude_start @ C.T
    yaw_err = math.degrees(math.atan2(dC[1, 0], dC[0, 0]))
    assert abs(yaw_err) < 1.0, yaw_err
    assert r.heading_searched
    tilt = math.degrees(math.acos(np.clip(r.attitude_start[2] @ C[2], -1, 1)))
    assert tilt < 0.5
