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
from _synth import coordinated_flight

from workbench.evaluation import metrics
from workbench.estimators.double_deck.engine import (
    CLOSED_DECK,
    estimate_double_deck,
    heading_observability,
)
from workbench.models.double_deck import AlignmentSettings
from workbench.core.constants import normal_gravity

G = 9.80665
V = 16.0


def _flight(turns: bool, seed: int, **kw):
    return coordinated_flight(turns, seed, speed=V, **kw)


def _run(s, **kw):
    """The deck on flight ``s``; deck settings in ``kw`` change :data:`CLOSED_DECK`."""
    deck = {k: kw.pop(k) for k in list(kw) if k in CLOSED_DECK.as_dict()}
    return estimate_double_deck(s["t"], s["gyro"], s["accel"], s["tg"], s["vg"], gravity=G,
                                initial_down=s["down"][0], initial_north=s["north"],
                                config=CLOSED_DECK.with_(**deck), **kw)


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


def test_stale_heading_hold_lowers_the_tilt():
    """A yaw-gyro bias of 0.02 rad/s over 20 s straight legs (longer than
    ``stale_heading_s``) turns the heading by ~0.4 rad before each turn; holding the AV
    for ``turn_hold_s`` = 3 s at turn entry keeps ``δψ |a_h|`` out of it.  Mean over 3
    seeds after 40 s: the hold below 0.85 of no hold (measured 2.5 against 3.4 deg)."""
    rms = {0.0: [], 3.0: []}
    for seed in range(3):
        s = _flight(True, seed=seed, b_g=(0.004, -0.003, 0.02))
        for hold in rms:
            r = _run(s, turn_hold_s=hold)
            rms[hold].append(metrics.inclination_rms(r.down, s["down"], s["t"] > 40.0))
    assert np.mean(rms[3.0]) < 0.85 * np.mean(rms[0.0]), rms


def test_an_aligned_start_lowers_the_tilt():
    """The deck started from the in-motion alignment of the first 30 s (biases and
    attitude, :func:`workbench.estimators.double_deck.alignment.align_in_motion`) against the deck
    from the start: below half on each of 3 seeds (measured 0.29-0.44 deg against
    1.24-1.28 deg)."""
    from workbench.estimators.double_deck.alignment import align_in_motion

    for seed in range(3):
        s = _flight(True, seed=seed)
        d, n = s["down"][0], s["north"]
        a = align_in_motion(s["t"], s["gyro"], s["accel"], s["tg"], s["vg"],
                            np.stack([n, np.cross(d, n), d]), gravity=G,
                            settings=AlignmentSettings(
                                window=30.0, velocity_sigma=s["sigma_v"],
                                gyro_noise=1e-3 / 10, accel_noise=0.02 / 10,
                                gyro_bias_sd=math.radians(0.5)))
        k = a.end_index
        r0 = _run(s)
        r1 = estimate_double_deck(s["t"][k:], s["gyro"][k:], s["accel"][k:], s["tg"], s["vg"],
                                  gravity=G, initial_down=a.attitude_end[2],
                                  initial_north=a.attitude_end[0], gyro_bias=a.gyro_bias,
                                  accel_bias=a.accel_bias)
        late = s["t"] > 40.0
        e0 = metrics.inclination_rms(r0.down, s["down"], late)
        e1 = metrics.inclination_rms(r1.down, s["down"][k:], late[k:])
        assert e1 < 0.5 * e0, (seed, np.rad2deg(e0), np.rad2deg(e1))


@pytest.mark.parametrize("kw, msg", [({"turn_hold_s": -1.0}, "turn_hold_s"),
                                     ({"stale_heading_s": 0.0}, "stale_heading_s"),
                                     ({"accel_bias": [0.0, np.nan, 0.0]}, "accel_bias")])
def test_bad_settings_are_refused(kw, msg):
    s = _flight(True, seed=1, duration=20.0)
    with pytest.raises(ValueError, match=msg):
        _run(s, **kw)
