"""Geometry: closed forms, inverses, identities, independent references, convergence order."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from scipy.spatial.transform import Rotation

from workbench.core import geometry as geo


@pytest.fixture
def euler():
    rng = np.random.default_rng(7)
    n = 500
    return np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.5, 1.5, n),
                     rng.uniform(-np.pi, np.pi, n)], -1)


def test_dcm_matches_scipy_intrinsic_zyx(euler):
    # C_nb = Rz(psi) Ry(theta) Rx(phi) is scipy's intrinsic "ZYX" with angles (psi, theta, phi)
    ref = Rotation.from_euler("ZYX", euler[:, ::-1]).as_matrix()
    np.testing.assert_allclose(geo.euler_to_dcm(euler), ref, atol=1e-14)
    np.testing.assert_allclose(geo.euler_to_dcm(euler),
                               geo.rot_z(euler[:, 2]) @ geo.rot_y(euler[:, 1])
                               @ geo.rot_x(euler[:, 0]),
                               atol=1e-14)


def test_quaternion_matches_scipy(euler):
    q = geo.euler_to_quat(euler)
    ref = Rotation.from_euler("ZYX", euler[:, ::-1]).as_quat()  # x, y, z, w
    ref = np.concatenate([ref[:, 3:], ref[:, :3]], -1)
    np.testing.assert_allclose(q * np.sign(q[:, :1] * ref[:, :1]), ref, atol=1e-14)


def test_round_trips(euler):
    C = geo.euler_to_dcm(euler)
    np.testing.assert_allclose(geo.dcm_to_euler(C), euler, atol=1e-12)
    np.testing.assert_allclose(geo.quat_to_euler(geo.euler_to_quat(euler)), euler, atol=1e-12)
    np.testing.assert_allclose(geo.quat_to_dcm(geo.dcm_to_quat(C)), C, atol=1e-14)
    np.testing.assert_allclose(geo.quat_to_dcm(geo.euler_to_quat(euler)), C, atol=1e-14)
    # orthonormal, right-handed
    np.testing.assert_allclose(C @ np.swapaxes(C, -1, -2), np.broadcast_to(np.eye(3), C.shape),
                               atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(C), 1.0, atol=1e-14)


def test_shepperd_handles_every_pivot():
    # rotations by pi about x, y, z (trace -1) and near-identity
    for ax in np.eye(3):
        C = Rotation.from_rotvec(np.pi * ax).as_matrix()
        np.testing.assert_allclose(geo.quat_to_dcm(geo.dcm_to_quat(C)), C, atol=1e-15)
    q = geo.dcm_to_quat(np.eye(3))
    np.testing.assert_array_equal(q, [1.0, 0.0, 0.0, 0.0])


def test_known_values():
    # yaw 90 deg: body x (forward) points east
    C = geo.euler_to_dcm([0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(C @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    # pitch up 30 deg: body x has a negative down component
    C = geo.euler_to_dcm([0.0, np.pi / 6, 0.0])
    np.testing.assert_allclose(C @ [1.0, 0.0, 0.0], [np.cos(np.pi / 6), 0.0, -0.5], atol=1e-15)
    # roll right 90 deg: body y (right wing) points down
    C = geo.euler_to_dcm([np.pi / 2, 0.0, 0.0])
    np.testing.assert_allclose(C @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-15)


def test_quaternion_product_composes_like_dcm(euler):
    a, b = euler[:250], euler[250:]
    qa, qb = geo.euler_to_quat(a), geo.euler_to_quat(b)
    np.testing.assert_allclose(geo.quat_to_dcm(geo.quat_multiply(qa, qb)),
                               geo.euler_to_dcm(a) @ geo.euler_to_dcm(b), atol=1e-14)
    v = np.random.default_rng(1).normal(size=(250, 3))
    np.testing.assert_allclose(geo.quat_rotate(qa, v),
                               np.einsum("nij,nj->ni", geo.euler_to_dcm(a), v),
                               atol=1e-14)
    np.testing.assert_allclose(geo.quat_multiply(qa, geo.quat_conjugate(qa)),
                               np.broadcast_to([1.0, 0, 0, 0], qa.shape), atol=1e-15)


def test_rotvec_exp_log_and_small_angle_branch():
    rng = np.random.default_rng(3)
    u = rng.normal(size=(200, 3))
    rv = u / np.linalg.norm(u, axis=-1, keepdims=True) * rng.uniform(0, 3.1, (200, 1))  # angle < pi
    np.testing.assert_allclose(geo.quat_to_rotvec(geo.rotvec_to_quat(rv)), rv, atol=1e-13)
    ref = Rotation.from_rotvec(rv).as_matrix()
    np.testing.assert_allclose(geo.quat_to_dcm(geo.rotvec_to_quat(rv)), ref, atol=1e-14)
    # continuity across the 1e-4 switch of the series
    a = np.array([[0.99999e-4, 0, 0], [1.00001e-4, 0, 0]])
    q = geo.rotvec_to_quat(a)
    np.testing.assert_allclose(q[:, 1], np.sin(a[:, 0] / 2), rtol=1e-15)


def test_euler_rates_inverse_and_dcm_derivative():
    # smooth angle trajectory; C' = C [omega]x with omega the body rates
    t = np.linspace(0, 10, 20001)
    h = t[1] - t[0]
    e = np.stack([0.8 * np.sin(0.7 * t), 0.5 * np.sin(0.3 * t + 1), 2.0 * np.cos(0.2 * t)], -1)
    ed = np.stack([0.56 * np.cos(0.7 * t), 0.15 * np.cos(0.3 * t + 1), -0.4 * np.sin(0.2 * t)], -1)
    w = geo.euler_rates_to_body_rates(e, ed)
    np.testing.assert_allclose(geo.body_rates_to_euler_rates(e, w), ed, atol=1e-14)
    C = geo.euler_to_dcm(e)
    Cd = (C[2:] - C[:-2]) / (2 * h)
    Om = np.swapaxes(C[1:-1], -1, -2) @ Cd
    w_fd = np.stack([Om[:, 2, 1], Om[:, 0, 2], Om[:, 1, 0]], -1)
    # central difference error h²/6 |C'''| with |C'''| < 2 here
    np.testing.assert_allclose(w_fd, w[1:-1], atol=2 * h**2 / 6 * 2)
    np.testing.assert_allclose(Om + np.swapaxes(Om, -1, -2), 0.0, atol=1e-6)


def test_gimbal_guard_raises():
    with pytest.raises(ValueError, match="gimbal"):
        geo.body_rates_to_euler_rates([0.0, np.pi / 2, 0.0], [0.1, 0.1, 0.1])


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="trailing dimension 3"):
        geo.euler_to_dcm([1.0, 2.0])
    with pytest.raises(ValueError, match="dimension 4"):
        geo.quat_multiply([1.0, 0, 0], [1.0, 0, 0, 0])
    with pytest.raises(ValueError, match="zero quaternion"):
        geo.quat_normalize([0.0, 0, 0, 0])


def test_scan_equals_sequential_product():
    rng = np.random.default_rng(5)
    dq = geo.rotvec_to_quat(rng.normal(scale=0.3, size=(2, 37, 3)))
    q0 = geo.euler_to_quat(rng.normal(size=(2, 3)))
    out = geo.cumulative_quat_product(q0, dq)
    for b in range(2):
        q = q0[b]
        ref = [q]
        for k in range(37):
            q = geo.quat_multiply(q, dq[b, k])
            ref.append(q)
        np.testing.assert_allclose(out[b], np.array(ref), atol=1e-14)


def test_constant_rate_integration_is_exact():
    w = np.array([0.3, -0.2, 0.5])
    dt = 0.01
    n = 1001
    q = geo.integrate_body_rates([1.0, 0, 0, 0], np.tile(w, (n, 1)), dt)
    exact = geo.rotvec_to_quat(w * dt * np.arange(n)[:, None])
    np.testing.assert_allclose(q, exact, atol=1e-12)


def _angle_error(rate_hz: float) -> float:
    dt = 1.0 / rate_hz
    t = np.arange(int(20 * rate_hz) + 1) * dt
    e = np.stack([0.8 * np.sin(0.9 * t), 0.4 * np.sin(0.5 * t + 1), 1.5 * np.cos(0.4 * t)], -1)
    ed = np.stack([0.72 * np.cos(0.9 * t), 0.2 * np.cos(0.5 * t + 1), -0.6 * np.sin(0.4 * t)], -1)
    q = geo.integrate_body_rates(geo.euler_to_quat(e[0]), geo.euler_rates_to_body_rates(e, ed), dt)
    dq = geo.quat_multiply(geo.quat_conjugate(geo.euler_to_quat(e)), q)
    return float(np.max(np.linalg.norm(geo.quat_to_rotvec(dq), axis=-1)))


def test_integration_is_second_order():
    # global error O(dt²): halving the step divides it by 4; at 100 Hz over 20 s it is ~1e-5 rad
    e1, e2 = _angle_error(50.0), _angle_error(100.0)
    assert e2 < 3e-5
    assert e1 / e2 == pytest.approx(4.0, rel=0.1)


# --- the vertical, wrapping, rotation of the down vector ------------------------------

def _skew(v):
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def test_down_roll_pitch_round_trip_and_dcm_row():
    rng = np.random.default_rng(11)
    roll = rng.uniform(-np.pi, np.pi, 500)
    pitch = rng.uniform(-1.55, 1.55, 500)
    yaw = rng.uniform(-np.pi, np.pi, 500)
    d = geo.down_from_roll_pitch(roll, pitch)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-15)
    # d = C_nb^T e_3: the third row of C_nb, whatever the yaw
    C = geo.euler_to_dcm(np.stack([roll, pitch, yaw], -1))
    np.testing.assert_allclose(d, C[:, 2, :], atol=1e-15)
    r2, p2 = geo.roll_pitch_from_down(d)
    np.testing.assert_allclose(geo.wrap_angle(r2 - roll), 0.0, atol=1e-13)
    np.testing.assert_allclose(p2, pitch, atol=1e-14)
    # any positive length gives the same angles; roll/pitch broadcast
    r3, p3 = geo.roll_pitch_from_down(7.5 * d)
    np.testing.assert_allclose(r3, r2, atol=1e-15)
    np.testing.assert_allclose(p3, p2, atol=1e-15)
    assert geo.down_from_roll_pitch(roll[:, None], pitch[None, :3]).shape == (500, 3, 3)


def test_roll_pitch_from_down_edge_cases():
    np.testing.assert_array_equal(geo.down_from_roll_pitch(0.0, 0.0), [0.0, 0.0, 1.0])
    assert geo.down_from_roll_pitch(0.1, 0.0)[1] > 0      # right wing down: +y component
    assert geo.down_from_roll_pitch(0.0, 0.1)[0] < 0      # nose up: gravity towards -x
    r, p = geo.roll_pitch_from_down(np.zeros((2, 3)))
    assert np.all(np.isnan(r)) and np.all(np.isnan(p))
    with pytest.raises(ValueError, match="trailing shape"):
        geo.roll_pitch_from_down(np.zeros((3, 2)))


def test_down_from_specific_force_at_rest():
    d = geo.down_from_roll_pitch(np.array([0.3, -2.0]), np.array([-0.4, 1.2]))
    np.testing.assert_allclose(geo.down_from_specific_force(-9.80665 * d), d, atol=1e-15)
    r, p = geo.roll_pitch_from_down(geo.down_from_specific_force([1.0, -2.0, -9.0]))
    assert r == pytest.approx(np.arctan2(2.0, 9.0), abs=1e-15)
    assert p == pytest.approx(np.arctan2(1.0, np.hypot(2.0, 9.0)), abs=1e-15)


def test_wrap_angle_range_and_period():
    a = np.linspace(-20.0, 20.0, 4001)
    w = geo.wrap_angle(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-14)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-14)
    np.testing.assert_allclose(geo.wrap_angle(a + 6 * np.pi), w, atol=1e-13)
    assert geo.wrap_angle(np.pi) == pytest.approx(-np.pi)
    assert geo.wrap_angle(-np.pi) == pytest.approx(-np.pi)


def test_rotate_is_the_matrix_exponential():
    rng = np.random.default_rng(12)
    d = geo.down_from_roll_pitch(rng.uniform(-3, 3, 40), rng.uniform(-1.5, 1.5, 40))
    for scale in (1e-9, 1e-3, 0.5, 3.0):
        delta = scale * rng.normal(size=(40, 3))
        got = geo.rotate(d, delta)
        ref = np.stack([scipy.linalg.expm(-_skew(delta[i])) @ d[i] for i in range(40)])
        np.testing.assert_allclose(got, ref, atol=1e-14)
        np.testing.assert_allclose(np.linalg.norm(got, axis=-1), 1.0, atol=1e-14)
        np.testing.assert_allclose(geo.rotate(got, -delta), d, atol=1e-14)
    # first order: d' = d - Δ × d + O(|Δ|²)
    delta = 1e-9 * rng.normal(size=(40, 3))
    np.testing.assert_allclose(geo.rotate(d, delta), d - np.cross(delta, d), atol=1e-17)
    # broadcasting: one vector, many rotations
    assert geo.rotate(d[0], delta).shape == (40, 3)


def test_rotation_vector_between_and_renormalize():
    rng = np.random.default_rng(13)
    a = geo.down_from_roll_pitch(rng.uniform(-3, 3, 60), rng.uniform(-1.5, 1.5, 60))
    b = geo.down_from_roll_pitch(rng.uniform(-3, 3, 60), rng.uniform(-1.5, 1.5, 60))
    rho = geo.rotation_vector_between(a, b)
    np.testing.assert_allclose(geo.rotate(a, -rho), b, atol=1e-13)          # exp([ρ×]) a = b
    np.testing.assert_allclose(np.linalg.norm(rho, axis=-1),
                               np.arccos(np.clip(np.sum(a * b, -1), -1, 1)), atol=1e-10)
    np.testing.assert_allclose(geo.vdot(rho, a), 0.0, atol=1e-15)           # ρ ⊥ a
    np.testing.assert_array_equal(geo.rotation_vector_between(a, a), 0.0)
    np.testing.assert_allclose(geo.vcross(a, b), np.cross(a, b), atol=1e-16)
    np.testing.assert_allclose(geo.vdot(a, b), np.sum(a * b, -1), atol=1e-16)
    # one Newton step: a norm error eps becomes 1.5 eps² (+ rounding)
    v = a * (1.0 + 1e-6)
    err = np.abs(np.linalg.norm(geo.renormalize(v), axis=-1) - 1.0)
    assert np.max(err) < 1.5e-12 * 1.01 + 1e-15


def test_advance_samples_is_exact_on_a_ramp_and_causal():
    """x(t) linear: x̃_k = x(t_k + τ) exactly on a non-uniform grid; x̃_k depends on
    samples up to k only; the sum telescopes: Σ x̃ dt = Σ x dt + τ (x_n − x_0) on a
    uniform grid (the integrated white noise of a gyro does not grow)."""
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 400))
    x = np.stack([2.0 * t - 1.0, -0.5 * t + 3.0], axis=-1)
    tau = 3.5e-3
    y = geo.advance_samples(t, x, tau)
    np.testing.assert_allclose(y[1:], np.stack([2.0 * (t[1:] + tau) - 1.0,
                                                -0.5 * (t[1:] + tau) + 3.0], -1), atol=1e-12)
    z = x.copy()
    z[200:] = rng.standard_normal(z[200:].shape)
    np.testing.assert_array_equal(geo.advance_samples(t, z, tau)[:200], y[:200])
    dt = 1e-3
    tu = dt * np.arange(1000)
    w = rng.standard_normal((1000, 3))
    wa = geo.advance_samples(tu, w, 0.7 * dt)
    np.testing.assert_allclose(wa[1:].sum(0), w[1:].sum(0) + 0.7 * (w[-1] - w[0]), atol=1e-10)
    np.testing.assert_array_equal(geo.advance_samples(tu, w, 0.0), w)


@pytest.mark.parametrize("args, match", [
    ((np.arange(3.0), np.zeros((3, 2)), -1.0), "delay"),
    ((np.arange(3.0), np.zeros((3, 2)), float("nan")), "delay"),
    ((np.arange(3.0), np.zeros((4, 2)), 1.0), "t must be"),
    ((np.array([0.0, 2.0, 1.0]), np.zeros((3, 2)), 1.0), "increasing"),
])
def test_advance_samples_refuses_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        geo.advance_samples(*args)
