"""Rotation kinematics: closed forms, inverses, an independent reference (scipy), convergence order."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from workbench import geometry as kin


@pytest.fixture
def euler():
    rng = np.random.default_rng(7)
    n = 500
    return np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.5, 1.5, n),
                     rng.uniform(-np.pi, np.pi, n)], -1)


def test_dcm_matches_scipy_intrinsic_zyx(euler):
    # C_nb = Rz(psi) Ry(theta) Rx(phi) is scipy's intrinsic "ZYX" with angles (psi, theta, phi)
    ref = Rotation.from_euler("ZYX", euler[:, ::-1]).as_matrix()
    np.testing.assert_allclose(kin.euler_to_dcm(euler), ref, atol=1e-14)
    np.testing.assert_allclose(kin.euler_to_dcm(euler),
                               kin.rot_z(euler[:, 2]) @ kin.rot_y(euler[:, 1]) @ kin.rot_x(euler[:, 0]),
                               atol=1e-14)


def test_quaternion_matches_scipy(euler):
    q = kin.euler_to_quat(euler)
    ref = Rotation.from_euler("ZYX", euler[:, ::-1]).as_quat()  # x, y, z, w
    ref = np.concatenate([ref[:, 3:], ref[:, :3]], -1)
    np.testing.assert_allclose(q * np.sign(q[:, :1] * ref[:, :1]), ref, atol=1e-14)


def test_round_trips(euler):
    C = kin.euler_to_dcm(euler)
    np.testing.assert_allclose(kin.dcm_to_euler(C), euler, atol=1e-12)
    np.testing.assert_allclose(kin.quat_to_euler(kin.euler_to_quat(euler)), euler, atol=1e-12)
    np.testing.assert_allclose(kin.quat_to_dcm(kin.dcm_to_quat(C)), C, atol=1e-14)
    np.testing.assert_allclose(kin.quat_to_dcm(kin.euler_to_quat(euler)), C, atol=1e-14)
    # orthonormal, right-handed
    np.testing.assert_allclose(C @ np.swapaxes(C, -1, -2), np.broadcast_to(np.eye(3), C.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(C), 1.0, atol=1e-14)


def test_shepperd_handles_every_pivot():
    # rotations by pi about x, y, z (trace -1) and near-identity
    for ax in np.eye(3):
        C = Rotation.from_rotvec(np.pi * ax).as_matrix()
        np.testing.assert_allclose(kin.quat_to_dcm(kin.dcm_to_quat(C)), C, atol=1e-15)
    q = kin.dcm_to_quat(np.eye(3))
    np.testing.assert_array_equal(q, [1.0, 0.0, 0.0, 0.0])


def test_known_values():
    # yaw 90 deg: body x (forward) points east
    C = kin.euler_to_dcm([0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(C @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    # pitch up 30 deg: body x has a negative down component
    C = kin.euler_to_dcm([0.0, np.pi / 6, 0.0])
    np.testing.assert_allclose(C @ [1.0, 0.0, 0.0], [np.cos(np.pi / 6), 0.0, -0.5], atol=1e-15)
    # roll right 90 deg: body y (right wing) points down
    C = kin.euler_to_dcm([np.pi / 2, 0.0, 0.0])
    np.testing.assert_allclose(C @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-15)


def test_quaternion_product_composes_like_dcm(euler):
    a, b = euler[:250], euler[250:]
    qa, qb = kin.euler_to_quat(a), kin.euler_to_quat(b)
    np.testing.assert_allclose(kin.quat_to_dcm(kin.quat_multiply(qa, qb)),
                               kin.euler_to_dcm(a) @ kin.euler_to_dcm(b), atol=1e-14)
    v = np.random.default_rng(1).normal(size=(250, 3))
    np.testing.assert_allclose(kin.quat_rotate(qa, v), np.einsum("nij,nj->ni", kin.euler_to_dcm(a), v),
                               atol=1e-14)
    np.testing.assert_allclose(kin.quat_multiply(qa, kin.quat_conjugate(qa)),
                               np.broadcast_to([1.0, 0, 0, 0], qa.shape), atol=1e-15)


def test_rotvec_exp_log_and_small_angle_branch():
    rng = np.random.default_rng(3)
    u = rng.normal(size=(200, 3))
    rv = u / np.linalg.norm(u, axis=-1, keepdims=True) * rng.uniform(0, 3.1, (200, 1))  # angle < pi
    np.testing.assert_allclose(kin.quat_to_rotvec(kin.rotvec_to_quat(rv)), rv, atol=1e-13)
    ref = Rotation.from_rotvec(rv).as_matrix()
    np.testing.assert_allclose(kin.quat_to_dcm(kin.rotvec_to_quat(rv)), ref, atol=1e-14)
    # continuity across the 1e-4 switch of the series
    a = np.array([[0.99999e-4, 0, 0], [1.00001e-4, 0, 0]])
    q = kin.rotvec_to_quat(a)
    np.testing.assert_allclose(q[:, 1], np.sin(a[:, 0] / 2), rtol=1e-15)


def test_euler_rates_inverse_and_dcm_derivative():
    # smooth angle trajectory; C' = C [omega]x with omega the body rates
    t = np.linspace(0, 10, 20001)
    h = t[1] - t[0]
    e = np.stack([0.8 * np.sin(0.7 * t), 0.5 * np.sin(0.3 * t + 1), 2.0 * np.cos(0.2 * t)], -1)
    ed = np.stack([0.56 * np.cos(0.7 * t), 0.15 * np.cos(0.3 * t + 1), -0.4 * np.sin(0.2 * t)], -1)
    w = kin.euler_rates_to_body_rates(e, ed)
    np.testing.assert_allclose(kin.body_rates_to_euler_rates(e, w), ed, atol=1e-14)
    C = kin.euler_to_dcm(e)
    Cd = (C[2:] - C[:-2]) / (2 * h)
    Om = np.swapaxes(C[1:-1], -1, -2) @ Cd
    w_fd = np.stack([Om[:, 2, 1], Om[:, 0, 2], Om[:, 1, 0]], -1)
    # central difference error h²/6 |C'''| with |C'''| < 2 here
    np.testing.assert_allclose(w_fd, w[1:-1], atol=2 * h**2 / 6 * 2)
    np.testing.assert_allclose(Om + np.swapaxes(Om, -1, -2), 0.0, atol=1e-6)


def test_gimbal_guard_raises():
    with pytest.raises(ValueError, match="gimbal"):
        kin.body_rates_to_euler_rates([0.0, np.pi / 2, 0.0], [0.1, 0.1, 0.1])


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="trailing dimension 3"):
        kin.euler_to_dcm([1.0, 2.0])
    with pytest.raises(ValueError, match="dimension 4"):
        kin.quat_multiply([1.0, 0, 0], [1.0, 0, 0, 0])
    with pytest.raises(ValueError, match="zero quaternion"):
        kin.quat_normalize([0.0, 0, 0, 0])


def test_scan_equals_sequential_product():
    rng = np.random.default_rng(5)
    dq = kin.rotvec_to_quat(rng.normal(scale=0.3, size=(2, 37, 3)))
    q0 = kin.euler_to_quat(rng.normal(size=(2, 3)))
    out = kin.cumulative_quat_product(q0, dq)
    for b in range(2):
        q = q0[b]
        ref = [q]
        for k in range(37):
            q = kin.quat_multiply(q, dq[b, k])
            ref.append(q)
        np.testing.assert_allclose(out[b], np.array(ref), atol=1e-14)


def test_constant_rate_integration_is_exact():
    w = np.array([0.3, -0.2, 0.5])
    dt = 0.01
    n = 1001
    q = kin.integrate_body_rates([1.0, 0, 0, 0], np.tile(w, (n, 1)), dt)
    exact = kin.rotvec_to_quat(w * dt * np.arange(n)[:, None])
    np.testing.assert_allclose(q, exact, atol=1e-12)


def _angle_error(rate_hz: float) -> float:
    dt = 1.0 / rate_hz
    t = np.arange(int(20 * rate_hz) + 1) * dt
    e = np.stack([0.8 * np.sin(0.9 * t), 0.4 * np.sin(0.5 * t + 1), 1.5 * np.cos(0.4 * t)], -1)
    ed = np.stack([0.72 * np.cos(0.9 * t), 0.2 * np.cos(0.5 * t + 1), -0.6 * np.sin(0.4 * t)], -1)
    q = kin.integrate_body_rates(kin.euler_to_quat(e[0]), kin.euler_rates_to_body_rates(e, ed), dt)
    dq = kin.quat_multiply(kin.quat_conjugate(kin.euler_to_quat(e)), q)
    return float(np.max(np.linalg.norm(kin.quat_to_rotvec(dq), axis=-1)))


def test_integration_is_second_order():
    # global error O(dt²): halving the step divides it by 4; at 100 Hz over 20 s it is ~1e-5 rad
    e1, e2 = _angle_error(50.0), _angle_error(100.0)
    assert e2 < 3e-5
    assert e1 / e2 == pytest.approx(4.0, rel=0.1)
