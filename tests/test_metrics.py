"""Inclination metric and frame helpers against hand-computed cases and identities."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.core import geometry
from workbench.evaluation import metrics
from workbench.data.recording import down_from_quaternion


def _qmul(a, b):
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2],
                    axis=-1)


def _axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def _random_quats(rng, n):
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@pytest.mark.parametrize("deg", [0.0, 1e-4, 0.5, 30.0, 90.0, 135.0, 179.9])
def test_known_tilt_gives_known_error(deg):
    """BROAD-style: reference q (sensor->ENU) tilted by a about x, estimate level."""
    a = np.radians(deg)
    q_ref = _axis_angle([1, 0, 0], a)
    q_est = np.array([1.0, 0, 0, 0])
    d_ref = down_from_quaternion(q_ref[None], "ENU")
    d_est = down_from_quaternion(q_est[None], "ENU")
    # hand computation: R_x(a)^T (0,0,-1) = (0, -sin a, -cos a)
    assert np.allclose(d_ref[0], [0, -np.sin(a), -np.cos(a)], atol=1e-15)
    e = metrics.inclination_error(d_est, d_ref)
    assert e[0] == pytest.approx(a, abs=1e-12)


def test_heading_only_rotation_gives_zero():
    rng = np.random.default_rng(1)
    q = _random_quats(rng, 200)
    yaw = _axis_angle([0, 0, 1], 1.234)
    for frame in ("ENU", "NED"):
        q2 = _qmul(np.broadcast_to(yaw, q.shape), q)  # earth-frame heading change
        e = metrics.inclination_error(down_from_quaternion(q2, frame),
                                      down_from_quaternion(q, frame))
        assert np.max(e) < 1e-7
        assert np.max(metrics.inclination_error_quaternion(q2, q)) < 1e-7


def test_down_angle_equals_swing_of_error_quaternion():
    rng = np.random.default_rng(2)
    qa, qb = _random_quats(rng, 500), _random_quats(rng, 500)
    e1 = metrics.inclination_error(down_from_quaternion(qa, "ENU"), down_from_quaternion(qb, "ENU"))
    e2 = metrics.inclination_error_quaternion(qa, qb)
    assert np.allclose(e1, e2, atol=1e-6)


def test_enu_and_ned_quaternions_give_the_same_down():
    """q_NED = q(ENU->NED) q_ENU for the same physical attitude."""
    rng = np.random.default_rng(3)
    q_enu = _random_quats(rng, 100)
    # ENU->NED: swap x/y, negate z: rotation by pi about (1, 1, 0)/sqrt(2)
    q_en = _axis_angle([1, 1, 0], np.pi)
    q_ned = _qmul(np.broadcast_to(q_en, q_enu.shape), q_enu)
    assert np.allclose(down_from_quaternion(q_enu, "ENU"), down_from_quaternion(q_ned, "NED"),
                       atol=1e-12)


def test_euler_helpers_consistent():
    rng = np.random.default_rng(4)
    roll = rng.uniform(-np.pi, np.pi, 300)
    pitch = rng.uniform(-1.5, 1.5, 300)
    yaw = rng.uniform(-np.pi, np.pi, 300)
    d = geometry.down_from_roll_pitch(roll, pitch)
    q = geometry.euler_to_quat(np.stack([roll, pitch, yaw], -1))
    assert np.allclose(down_from_quaternion(q, "NED"), d,
                       atol=1e-12)
    r2, p2 = geometry.roll_pitch_from_down(d)
    assert np.allclose(geometry.wrap_angle(r2 - roll), 0, atol=1e-9)
    assert np.allclose(p2, pitch, atol=1e-9)
    # an inclination error of a pure roll error equals |roll error| at zero pitch
    zero = 0 * roll
    e = metrics.inclination_error(geometry.down_from_roll_pitch(roll + 0.1, zero),
                                geometry.down_from_roll_pitch(roll, zero))
    assert np.allclose(e, 0.1, atol=1e-12)


def test_roll_pitch_errors_wrap():
    er, ep = metrics.roll_pitch_errors(np.radians(179.0), 0.1, np.radians(-179.0), 0.1)
    assert np.degrees(er) == pytest.approx(-2.0, abs=1e-9) and ep == 0.0
    assert geometry.wrap_angle(np.pi) == pytest.approx(-np.pi)


def test_rms_mask_nan_and_empty():
    x = np.array([3.0, 4.0, np.nan, 100.0])
    assert metrics.rms(x, [True, True, True, False]) == pytest.approx(np.sqrt(12.5))
    with pytest.raises(ValueError, match="no scored samples"):
        metrics.rms(x, [False, False, True, False])
    with pytest.raises(ValueError, match="mask shape"):
        metrics.rms(x, [True])
    with pytest.raises(ValueError, match="trailing shape"):
        metrics.inclination_error(np.zeros((3, 2)), np.zeros((3, 2)))


def test_inclination_rms_known():
    ref = np.tile([0.0, 0.0, 1.0], (4, 1))
    a = np.radians([1.0, 2.0, 3.0, 50.0])
    est = np.stack([np.sin(a), 0 * a, np.cos(a)], axis=1)
    got = metrics.inclination_rms(est, ref, [True, True, True, False])
    assert got == pytest.approx(np.sqrt(np.mean(a[:3] ** 2)), rel=1e-12)
