"""The closed double deck: bias estimates converge where they are observable.

Simulation: a level coordinated flight at V = 16 m/s, straight legs and 360° turns at
Ω = 0.2 rad/s (bank atan(VΩ/g) = 18°), an IMU with constant gyro and accelerometer
biases and white noise, GNSS velocity at 5 Hz with white noise σ_v (seeded).

Tolerances from the channels' analysis: the accelerometer-bias channel is an
integrator ``b̂ += κ_a r`` on a residual whose noise per GNSS update is the
GNSS-derived acceleration noise ``σ_r = √2 σ_v/Δt``; its steady-state standard
deviation is ``σ_b = σ_r √(κ_a/(2 − κ_a))`` (a first-order loop driven by white noise),
and 5 σ_b is allowed.  The gyro-bias channel is driven by the change of the filtered
vertical; its bound is set the same way from the vertical's noise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench import metrics
from workbench import geometry as kin
from workbench.simulation.double_deck import (
    estimate_double_deck,
    heading_observability,
    normal_gravity,
)

G = 9.80665
V = 16.0


def _flight(turns: bool, seed: int, duration=400.0, rate=100.0, b_a=(0.3, -0.2, 0.15),
            b_g=(0.004, -0.003, 0.005), sigma_v=0.05, gyro_noise=1e-3, accel_noise=0.02):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / rate)
    # yaw rate: straight 20 s, then a 360° turn with 2 s raised-cosine entry/exit, repeated
    Om = 0.2
    period = 20.0 + 2 * math.pi / Om + 2.0
    ph = np.mod(t, period) - 20.0
    r = np.where((ph > 0) & (ph < 2 * math.pi / Om + 2.0), Om, 0.0)
    ramp = (ph > 0) & (ph < 2.0)
    r[ramp] = Om * 0.5 * (1 - np.cos(np.pi * ph[ramp] / 2.0))
    down_ramp = (ph > 2 * math.pi / Om) & (ph < 2 * math.pi / Om + 2.0)
    r[down_ramp] = Om * 0.5 * (1 + np.cos(np.pi * (ph[down_ramp] - 2 * math.pi / Om) / 2.0))
    if not turns:
        r[:] = 0.0
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (r[1:] + r[:-1]) / rate)]) + 0.3
    phi = np.arctan(V * r / G)
    euler = np.stack([phi, np.zeros_like(phi), psi], -1)
    C = kin.euler_to_dcm(euler)                                   # body -> NED
    v_n = V * np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], -1)
    a_n = V * r[:, None] * np.stack([-np.sin(psi), np.cos(psi), np.zeros_like(psi)], -1)
    f_b = np.einsum("nji,nj->ni", C, a_n - [0.0, 0.0, G])
    q = kin.euler_to_quat(euler)
    w = kin.quat_to_rotvec(kin.quat_multiply(kin.quat_conjugate(q[:-1]), q[1:])) * rate
    w_b = np.vstack([w[:1], 0.5 * (w[1:] + w[:-1]), w[-1:]])      # at the samples
    gyro = w_b + b_g + rng.normal(0, gyro_noise, w_b.shape)
    accel = f_b + b_a + rng.normal(0, accel_noise, f_b.shape)
    tg = t[::int(rate / 5)]
    vg = v_n[::int(rate / 5)] + rng.normal(0, sigma_v, (tg.size, 3))
    down = C[:, 2, :]                                             # C_nb^T e3
    return dict(t=t, gyro=gyro, accel=accel, tg=tg, vg=vg, down=down, north=C[0, 0, :],
                b_a=np.asarray(b_a), b_g=np.asarray(b_g), sigma_v=sigma_v, a_n=a_n)


def _run(s, **kw):
    return estimate_double_deck(s["t"], s["gyro"], s["accel"], s["tg"], s["vg"], gravity=G,
                                initial_down=s["down"][0], initial_north=s["north"], **kw)


def _sigma_b(s, tau=30.0, dtg=0.2):
    k = -math.expm1(-dtg / tau)
    return math.sqrt(2) * s["sigma_v"] / dtg * math.sqrt(k / (2 - k))


@pytest.fixture(scope="module")
def turning():
    s = _flight(True, seed=7)
    return s, _run(s)


def test_accel_bias_converges_in_turns(turning):
    s, r = turning
    late = s["t"] > 300.0
    err = r.accel_bias[late].mean(axis=0) - s["b_a"]
    assert np.all(np.abs(err) < 5 * _sigma_b(s)), (err, _sigma_b(s))
    # and it moved from zero by most of the bias: the test can fail
    assert np.all(np.abs(r.accel_bias[late].mean(axis=0)) > 0.5 * np.abs(s["b_a"]))


def test_gyro_bias_converges_in_turns(turning):
    s, r = turning
    late = s["t"] > 300.0
    err = r.gyro_bias[late].mean(axis=0) - s["b_g"]
    assert np.all(np.abs(err) < 1e-3), err          # 0.06 deg/s, against biases of 0.2-0.3


def test_tilt_after_convergence_is_below_the_bias_floor(turning):
    s, r = turning
    late = s["t"] > 300.0
    rms = metrics.inclination_rms(r.down, s["down"], late)
    floor = np.hypot(*s["b_a"][:2]) / G            # tilt of a sensor that absorbs b_a
    assert rms < 0.3 * floor, (np.rad2deg(rms), np.rad2deg(floor))


def test_straight_flight_horizontal_accel_bias_unobservable():
    """Without heading changes the horizontal bias is not found (the estimate wanders
    on noise, far from the truth), the vertical one converges, and the tilt absorbs
    the horizontal bias: b_h/g."""
    s = _flight(False, seed=8)
    r = _run(s)
    late = s["t"] > 300.0
    b = r.accel_bias[late].mean(axis=0)
    assert abs(b[2] - s["b_a"][2]) < 5 * _sigma_b(s)
    assert np.linalg.norm(b[:2] - s["b_a"][:2]) > 0.5 * np.linalg.norm(s["b_a"][:2])
    rms = metrics.inclination_rms(r.down, s["down"], late)
    floor = np.hypot(*s["b_a"][:2]) / G
    assert rms == pytest.approx(floor, rel=0.2)
    assert heading_observability(s["a_n"]).max() == 0.0


def test_normal_gravity_values():
    assert normal_gravity(0.0, 0.0) == pytest.approx(9.7803253359)
    assert normal_gravity(np.pi / 2, 0.0) == pytest.approx(9.8321849378, abs=1e-6)


@pytest.mark.parametrize("tg, msg", [(np.array([0.0]), ">= 2 GNSS"),
                                     (np.array([0.0, 0.4, 0.2]), "strictly increasing")])
def test_bad_gnss_is_refused(tg, msg):
    t = np.arange(100) * 0.01
    f = np.tile([0.0, 0.0, -G], (100, 1))
    with pytest.raises(ValueError, match=msg):
        estimate_double_deck(t, np.zeros((100, 3)), f, tg, np.zeros((tg.size, 3)))
