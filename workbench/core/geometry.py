"""Attitude geometry: the vertical, Euler 3-2-1 angles, DCMs, quaternions, rotations, wrapping.

The innermost layer of the workbench: pure functions on arrays, no I/O, no
imports from the rest of the package.

Conventions (see :mod:`workbench`): body frame FRD, navigation frame NED.
Euler angles are the aerospace 3-2-1 sequence ``(phi, theta, psi)`` = (roll,
pitch, yaw) in rad; the body-to-navigation DCM is

.. math::

    C_{nb} = R_z(\\psi) R_y(\\theta) R_x(\\phi), \\qquad v^n = C_{nb} v^b .

Quaternions are Hamilton, scalar first ``q = [w, x, y, z]``, and describe the
same rotation: ``v^n = q \\otimes [0, v^b] \\otimes q^*``; their kinematics is
``\\dot q = \\tfrac12 q \\otimes [0, \\omega_b]`` with ``\\omega_b`` the body
angular rate of the body relative to NED, in body axes (rad/s).

The *vertical* is the unit down vector ``d = C_nb^T e_3`` (gravity direction in
body axes): ``d = (-sin θ, sin φ cos θ, cos φ cos θ)``
(:func:`down_from_roll_pitch`, inverse :func:`roll_pitch_from_down`); a body
rotation by the small vector ``Δ`` maps it to ``exp(-[Δ×]) d`` (:func:`rotate`).

Every function is vectorised over any number of leading axes: an Euler array
has shape ``(..., 3)``, a DCM ``(..., 3, 3)``, a quaternion ``(..., 4)``.
:class:`scipy.spatial.transform.Rotation` computes :func:`quat_to_dcm`,
:func:`dcm_to_quat`, :func:`rotvec_to_quat` and :func:`rotate`, where it is as
fast as or faster than numpy (measured on 1e5 rotations: 4.6x, 1.0x, 1.4x,
1.6x); the Euler conversions, the quaternion product and the logarithm stay
closed forms in numpy, which are 2-15x faster than scipy's (see
:func:`euler_to_quat`).  The compiled level-1 kernel has its own scalar
Rodrigues step (:mod:`workbench.estimators.level1.compiled`): it rotates one
vector per sample inside the numba loop, where no array call is possible.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "euler_to_dcm",
    "dcm_to_euler",
    "euler_to_quat",
    "quat_to_euler",
    "quat_to_dcm",
    "dcm_to_quat",
    "quat_multiply",
    "quat_conjugate",
    "quat_normalize",
    "quat_rotate",
    "rotvec_to_quat",
    "quat_to_rotvec",
    "euler_rates_to_body_rates",
    "body_rates_to_euler_rates",
    "cumulative_quat_product",
    "integrate_body_rates",
    "advance_samples",
    "rot_x",
    "rot_y",
    "rot_z",
    "wrap_angle",
    "down_from_roll_pitch",
    "roll_pitch_from_down",
    "down_from_specific_force",
    "rotate",
    "rotation_vector_between",
    "renormalize",
    "vdot",
    "vcross",
]


def _split3(a: np.ndarray):
    a = np.asarray(a, dtype=float)
    if a.shape[-1:] != (3,):
        raise ValueError(f"expected an array with trailing dimension 3, got shape {a.shape}")
    return a[..., 0], a[..., 1], a[..., 2]


def _check_quat(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise ValueError(f"a quaternion must have trailing dimension 4, got shape {q.shape}")
    return q


def rot_x(angle) -> np.ndarray:
    """Rotation matrix ``R_x(a)`` (frame rotated by ``a`` about x), shape ``(..., 3, 3)``.

    ``R_x(a) = [[1, 0, 0], [0, cos a, -sin a], [0, sin a, cos a]]``; it maps
    vectors of the rotated frame into the original one.
    """
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def rot_y(angle) -> np.ndarray:
    """Rotation matrix ``R_y(a) = [[cos a, 0, sin a], [0, 1, 0], [-sin a, 0, cos a]]``."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1),
                     np.stack([-s, z, c], -1)], -2)


def rot_z(angle) -> np.ndarray:
    """Rotation matrix ``R_z(a) = [[cos a, -sin a, 0], [sin a, cos a, 0], [0, 0, 1]]``."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


def euler_to_dcm(euler) -> np.ndarray:
    """Body-to-NED DCM from 3-2-1 Euler angles.

    Parameters
    ----------
    euler : array_like, shape (..., 3)
        ``(phi, theta, psi)`` roll, pitch, yaw in rad.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        :math:`C_{nb} = R_z(\\psi) R_y(\\theta) R_x(\\phi)`.
    """
    phi, th, psi = _split3(euler)
    cf, sf, ct, st = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th)
    cp, sp = np.cos(psi), np.sin(psi)
    r0 = np.stack([ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp], -1)
    r1 = np.stack([ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp], -1)
    r2 = np.stack([-st, sf * ct, cf * ct], -1)
    return np.stack([r0, r1, r2], -2)


def dcm_to_euler(dcm) -> np.ndarray:
    """3-2-1 Euler angles of a body-to-NED DCM.

    Parameters
    ----------
    dcm : array_like, shape (..., 3, 3)
        :math:`C_{nb}`.

    Returns
    -------
    ndarray, shape (..., 3)
        ``phi = atan2(C32, C33)``, ``theta = -asin(C31)`` in [-pi/2, pi/2],
        ``psi = atan2(C21, C11)`` in (-pi, pi] (1-based indices).  At
        ``theta = +-pi/2`` roll and yaw are not separable (gimbal lock); the
        result is then one valid decomposition.
    """
    C = np.asarray(dcm, dtype=float)
    if C.shape[-2:] != (3, 3):
        raise ValueError(f"a DCM must have trailing shape (3, 3), got {C.shape}")
    phi = np.arctan2(C[..., 2, 1], C[..., 2, 2])
    th = -np.arcsin(np.clip(C[..., 2, 0], -1.0, 1.0))
    psi = np.arctan2(C[..., 1, 0], C[..., 0, 0])
    return np.stack([phi, th, psi], -1)


def euler_to_quat(euler) -> np.ndarray:
    """Quaternion ``q_nb`` (scalar first) of 3-2-1 Euler angles.

    ``q = q_z(psi) ⊗ q_y(theta) ⊗ q_x(phi)``.

    Parameters
    ----------
    euler : array_like, shape (..., 3)
        Roll, pitch, yaw (rad).

    Returns
    -------
    ndarray, shape (..., 4)
        Unit quaternion ``[w, x, y, z]`` (its sign is not normalised).

    Notes
    -----
    Closed form kept (not ``Rotation.from_euler``): on 1e5 angles scipy's
    Euler conversion is about 14x slower.  The same holds for
    :func:`euler_to_dcm` (9x), :func:`quat_multiply` (15x),
    :func:`quat_to_rotvec` (4x) and :func:`quat_to_euler` (2x).
    """
    phi, th, psi = _split3(euler)
    cf, sf = np.cos(phi / 2), np.sin(phi / 2)
    ct, st = np.cos(th / 2), np.sin(th / 2)
    cp, sp = np.cos(psi / 2), np.sin(psi / 2)
    w = cp * ct * cf + sp * st * sf
    x = cp * ct * sf - sp * st * cf
    y = cp * st * cf + sp * ct * sf
    z = sp * ct * cf - cp * st * sf
    return np.stack([w, x, y, z], -1)


def quat_to_dcm(q) -> np.ndarray:
    """Body-to-NED DCM of a quaternion ``q_nb`` (normalised first), shape ``(..., 3, 3)``.

    ``C = (w² - |v|²) I + 2 v vᵀ + 2 w [v×]`` for ``q = [w, v]``; computed by
    :class:`scipy.spatial.transform.Rotation` (about 4x faster than the
    closed form in numpy on 1e5 quaternions).
    """
    q = quat_normalize(q)
    flat = q.reshape(-1, 4)
    if flat.shape[0] == 0:
        return np.zeros(q.shape[:-1] + (3, 3))
    return Rotation.from_quat(flat, scalar_first=True).as_matrix().reshape(q.shape[:-1] + (3, 3))


def quat_to_euler(q) -> np.ndarray:
    """3-2-1 Euler angles ``(phi, theta, psi)`` of a quaternion ``q_nb``, shape ``(..., 3)``.

    Same formulas as :func:`dcm_to_euler` written in quaternion components.
    """
    q = quat_normalize(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    phi = np.arctan2(2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
    th = np.arcsin(np.clip(2 * (w * y - x * z), -1.0, 1.0))
    psi = np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
    return np.stack([phi, th, psi], -1)


def dcm_to_quat(dcm) -> np.ndarray:
    """Quaternion (scalar first, ``w >= 0``) of a DCM, shape ``(..., 4)``.

    :meth:`scipy.spatial.transform.Rotation.from_matrix` (pivoting on the
    largest of ``4w², 4x², 4y², 4z²``, accurate for every rotation; as fast as
    Shepperd's method written in numpy).

    Parameters
    ----------
    dcm : array_like, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    C = np.asarray(dcm, dtype=float)
    if C.shape[-2:] != (3, 3):
        raise ValueError(f"a DCM must have trailing shape (3, 3), got {C.shape}")
    flat = C.reshape(-1, 3, 3)
    if flat.shape[0] == 0:
        return np.zeros(C.shape[:-2] + (4,))
    q = Rotation.from_matrix(flat).as_quat(canonical=True, scalar_first=True)
    return q.reshape(C.shape[:-2] + (4,))


def quat_multiply(p, q) -> np.ndarray:
    """Hamilton product ``p ⊗ q`` (scalar first), broadcasting, shape ``(..., 4)``."""
    p, q = _check_quat(p), _check_quat(q)
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ], -1)


def quat_conjugate(q) -> np.ndarray:
    """Conjugate ``[w, -x, -y, -z]`` (the inverse of a unit quaternion)."""
    q = _check_quat(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q) -> np.ndarray:
    """``q / |q|``; raises ``ValueError`` for a zero quaternion."""
    q = _check_quat(q)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise ValueError("cannot normalise a zero quaternion")
    return q / n


def quat_rotate(q, v) -> np.ndarray:
    """Rotate body vectors into NED: ``v^n = q ⊗ [0, v^b] ⊗ q*``, shape ``(..., 3)``."""
    v = np.asarray(v, dtype=float)
    return np.einsum("...ij,...j->...i", quat_to_dcm(q), v)


def rotvec_to_quat(rotvec) -> np.ndarray:
    """Exponential map: quaternion of the rotation vector ``r`` (angle ``|r|`` about ``r/|r|``).

    .. math:: q = [\\cos(|r|/2),\\; \\tfrac{\\sin(|r|/2)}{|r|} r]

    by :meth:`scipy.spatial.transform.Rotation.from_rotvec` (Taylor series of
    ``sin(x/2)/x`` at small angles), which is faster than the closed form in
    numpy.

    Parameters
    ----------
    rotvec : array_like, shape (..., 3)
        Rotation vector (rad).
    """
    r = np.asarray(rotvec, dtype=float)
    if r.shape[-1:] != (3,):
        raise ValueError(f"a rotation vector must have trailing dimension 3, got shape {r.shape}")
    flat = r.reshape(-1, 3)
    if flat.shape[0] == 0:
        return np.zeros(r.shape[:-1] + (4,))
    return Rotation.from_rotvec(flat).as_quat(scalar_first=True).reshape(r.shape[:-1] + (4,))


def quat_to_rotvec(q) -> np.ndarray:
    """Logarithmic map: rotation vector of ``q`` with angle in [0, pi], shape ``(..., 3)``."""
    q = quat_normalize(q)
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    ang = 2 * np.arctan2(s, q[..., 0])
    small = s < 1e-12
    k = np.where(small, 2.0 / np.where(small, q[..., 0], 1.0), ang / np.where(small, 1.0, s))
    return k[..., None] * v


def euler_rates_to_body_rates(euler, euler_rates) -> np.ndarray:
    """Body angular rate from Euler-angle rates (3-2-1).

    .. math::

        \\omega_x = \\dot\\phi - \\dot\\psi \\sin\\theta,\\quad
        \\omega_y = \\dot\\theta\\cos\\phi + \\dot\\psi\\sin\\phi\\cos\\theta,\\quad
        \\omega_z = -\\dot\\theta\\sin\\phi + \\dot\\psi\\cos\\phi\\cos\\theta

    Parameters
    ----------
    euler : array_like, shape (..., 3)
        ``(phi, theta, psi)`` (rad).
    euler_rates : array_like, shape (..., 3)
        ``(dphi/dt, dtheta/dt, dpsi/dt)`` (rad/s).

    Returns
    -------
    ndarray, shape (..., 3)
        Body rate FRD (rad/s).
    """
    phi, th, _ = _split3(euler)
    dphi, dth, dpsi = _split3(euler_rates)
    cf, sf, ct, st = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th)
    return np.stack([dphi - dpsi * st, dth * cf + dpsi * sf * ct, -dth * sf + dpsi * cf * ct], -1)


def body_rates_to_euler_rates(euler, omega, *, min_cos_pitch: float = 1e-6) -> np.ndarray:
    """Euler-angle rates from body rates (3-2-1), the inverse of :func:`euler_rates_to_body_rates`.

    .. math::

        \\dot\\phi = \\omega_x + (\\omega_y\\sin\\phi + \\omega_z\\cos\\phi)\\tan\\theta,\\quad
        \\dot\\theta = \\omega_y\\cos\\phi - \\omega_z\\sin\\phi,\\quad
        \\dot\\psi = (\\omega_y\\sin\\phi + \\omega_z\\cos\\phi)/\\cos\\theta

    Parameters
    ----------
    euler : array_like, shape (..., 3)
        ``(phi, theta, psi)`` (rad).
    omega : array_like, shape (..., 3)
        Body rate FRD (rad/s).
    min_cos_pitch : float
        The map is singular at ``theta = +-pi/2``; if any ``|cos theta|`` is below
        this value a ``ValueError`` is raised instead of returning huge rates.

    Returns
    -------
    ndarray, shape (..., 3)
        ``(dphi/dt, dtheta/dt, dpsi/dt)`` (rad/s).
    """
    phi, th, _ = _split3(euler)
    wx, wy, wz = _split3(omega)
    ct = np.cos(th)
    if np.any(np.abs(ct) < min_cos_pitch):
        worst = float(np.max(np.abs(th)))
        raise ValueError(
            f"euler pitch {worst!r} rad is within the gimbal-lock guard (|cos theta| < "
            f"{min_cos_pitch}); Euler rates are singular there: integrate a quaternion instead")
    cf, sf = np.cos(phi), np.sin(phi)
    u = wy * sf + wz * cf
    return np.stack([wx + u * np.tan(th), wy * cf - wz * sf, u / ct], -1)


def cumulative_quat_product(q0, dq) -> np.ndarray:
    """Running product ``q_k = q0 ⊗ dq_1 ⊗ ... ⊗ dq_k`` by a parallel prefix scan.

    Quaternion multiplication is associative, so the Hillis-Steele scan
    (``ceil(log2 m)`` vectorised passes) gives the same products as the
    sequential loop, without a Python loop over samples.

    Parameters
    ----------
    q0 : array_like, shape (..., 4)
        Initial quaternion.
    dq : array_like, shape (..., m, 4)
        Increments, applied on the right (body-frame increments).

    Returns
    -------
    ndarray, shape (..., m + 1, 4)
        ``[q0, q0⊗dq_1, ...]``, normalised.
    """
    q0 = _check_quat(q0)
    x = np.array(_check_quat(dq), dtype=float, copy=True)
    m = x.shape[-2]
    d = 1
    while d < m:
        # x[i] covers increments (i-d, i]; left-multiply by the block ending at i-d
        x[..., d:, :] = quat_multiply(x[..., :-d, :], x[..., d:, :])
        d *= 2
    out = np.concatenate([q0[..., None, :] * np.ones_like(x[..., :1, :]),
                          quat_multiply(q0[..., None, :], x)], axis=-2)
    return quat_normalize(out)


def integrate_body_rates(q0, omega, dt: float) -> np.ndarray:
    """Attitude quaternions by integrating sampled body rates (second order, coning-corrected).

    Over each step the rate is taken as linear between samples; the rotation
    vector of the step is, to third order in ``dt`` (Bortz),

    .. math::

        \\Delta\\theta_k = \\tfrac12(\\omega_k + \\omega_{k+1})\\,dt
                         + \\tfrac{1}{12}(\\omega_k \\times \\omega_{k+1})\\,dt^2,
        \\qquad q_{k+1} = q_k \\otimes \\exp(\\Delta\\theta_k),

    so the global error is O(dt²).

    Parameters
    ----------
    q0 : array_like, shape (..., 4)
        Attitude ``q_nb`` at the first sample.
    omega : array_like, shape (..., n, 3)
        Body rates FRD (rad/s) at uniform spacing ``dt``.
    dt : float
        Sample interval (s).

    Returns
    -------
    ndarray, shape (..., n, 4)
    """
    w = np.asarray(omega, dtype=float)
    if w.ndim < 2 or w.shape[-1] != 3:
        raise ValueError(f"omega must have shape (..., n, 3), got {w.shape}")
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt!r}")
    w0, w1 = w[..., :-1, :], w[..., 1:, :]
    dth = 0.5 * (w0 + w1) * dt + np.cross(w0, w1) * (dt * dt / 12.0)
    return cumulative_quat_product(q0, rotvec_to_quat(dth))


def advance_samples(t, x, delay: float) -> np.ndarray:
    """Samples advanced by ``delay`` by causal linear extrapolation (latency compensation).

    .. math:: \\tilde x_k = x_k + \\frac{\\tau}{t_k - t_{k-1}}\\,(x_k - x_{k-1}),
              \\qquad \\tilde x_0 = x_0 ,

    which is ``x(t_k + τ)`` for a signal linear in time, using only samples up to
    ``t_k``: a sensor whose output lags the others by ``τ`` is put back in step with
    them without waiting for later samples.  The integral of ``x̃`` is that of ``x``
    plus ``τ (x_n − x_0)`` (the sum telescopes), so an integrated white noise (a
    gyro's angle random walk) does not grow; each sample's white noise does, by
    ``√(1 + 2c + 2c²)`` with ``c = τ/dt``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times (s), increasing.
    x : array_like, shape (n, m)
        Samples (any unit).
    delay : float
        Latency to remove, ``τ`` (s, ≥ 0; 0 returns a copy).

    Returns
    -------
    ndarray, shape (n, m)
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or t.shape != (x.shape[0],):
        raise ValueError(f"t must be (n,) and x (n, m), got {t.shape} and {x.shape}")
    if not (np.isfinite(delay) and delay >= 0):
        raise ValueError(f"delay must be finite and >= 0 s, got {delay!r}")
    out = x.copy()
    if delay == 0 or x.shape[0] < 2:
        return out
    dt = np.diff(t)
    if not np.all(dt > 0):
        raise ValueError("t must be increasing")
    out[1:] += (delay / dt)[:, None] * (x[1:] - x[:-1])
    return out


# --- angles ------------------------------------------------------------------

def wrap_angle(a) -> np.ndarray:
    """Wrap angles (rad) into ``[-pi, pi)``: ``(a + pi) mod 2 pi - pi``."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


# --- the vertical (down vector in body axes) ------------------------------------

def down_from_roll_pitch(roll, pitch) -> np.ndarray:
    """Gravity direction in FRD body axes from 3-2-1 roll and pitch (rad).

    ``d = C_nb^T e_3 = (-sin θ, sin φ cos θ, cos φ cos θ)`` (yaw does not enter);
    ``roll``, ``pitch`` broadcast to shape (...) → shape (..., 3).
    """
    roll, pitch = np.broadcast_arrays(np.asarray(roll, dtype=float),
                                      np.asarray(pitch, dtype=float))
    cp = np.cos(pitch)
    return np.stack([-np.sin(pitch), np.sin(roll) * cp, np.cos(roll) * cp], axis=-1)


def roll_pitch_from_down(down) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (rad) of an FRD body from its gravity direction.

    Inverts :func:`down_from_roll_pitch`: ``φ = atan2(d_y, d_z)``,
    ``θ = atan2(-d_x, hypot(d_y, d_z))`` (any positive length of ``d``; a zero
    vector gives NaN).  Roll is undefined at pitch ±90°.

    Parameters
    ----------
    down : array_like, shape (..., 3)

    Returns
    -------
    roll, pitch : ndarray, shape (...)
        ``roll`` in ``(-pi, pi]``, ``pitch`` in ``[-pi/2, pi/2]``.
    """
    d = np.asarray(down, dtype=float)
    if d.ndim < 1 or d.shape[-1] != 3:
        raise ValueError(f"down must have trailing shape (3,), got shape {d.shape}")
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    roll = np.arctan2(dy, dz)
    pitch = np.arctan2(-dx, np.hypot(dy, dz))
    zero = (dx == 0) & (dy == 0) & (dz == 0)
    if np.any(zero):
        roll = np.where(zero, np.nan, roll)
        pitch = np.where(zero, np.nan, pitch)
    return roll, pitch


def down_from_specific_force(f) -> np.ndarray:
    """Accelerometer vertical ``d_AV = -f/|f|`` of a specific force ``f`` (m/s²), shape (..., 3).

    At rest ``f = -g d``, so ``d_AV`` is the down vector; roll and pitch of it
    are ``φ = atan2(-f_y, -f_z)``, ``θ = atan2(f_x, hypot(f_y, f_z))``.
    """
    f = np.asarray(f, dtype=float)
    return -f / np.linalg.norm(f, axis=-1, keepdims=True)


# --- rotation of the vertical (Rodrigues) ------------------------------------------

def vdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a · b`` over the last axis (length 3), broadcasting; shape (...)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def vcross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` over the last axis (length 3), broadcasting; shape (..., 3).

    Component-wise; faster than :func:`numpy.cross` on many short vectors.
    """
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def rotate(d: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Effect on a world-fixed vector's body components of a body rotation ``delta``.

    .. math:: d' = \\exp(-[\\Delta\\times])\\,d
              = d - \\frac{\\sin a}{a}\\,\\Delta\\times d
                  + \\frac{1-\\cos a}{a^2}\\,\\Delta\\times(\\Delta\\times d),
              \\quad a = |\\Delta| ,

    the exact solution of ``ḋ = d × ω`` for a constant ``ω = Δ/Δt``.
    ``d``, ``delta`` broadcast to shape (..., 3) (``delta`` in rad).
    Computed as ``Rotation.from_rotvec(delta).apply(d, inverse=True)``
    (faster than Rodrigues' formula written in numpy); the compiled level-1
    kernel has its own scalar Rodrigues step.
    """
    d, delta = np.asarray(d, dtype=float), np.asarray(delta, dtype=float)
    if d.shape != delta.shape:
        d, delta = (np.array(x) for x in np.broadcast_arrays(d, delta))
    if d.shape[-1:] != (3,):
        raise ValueError(f"d and delta must have trailing dimension 3, got shape {d.shape}")
    flat = d.reshape(-1, 3)
    if flat.shape[0] == 0:
        return np.zeros(d.shape)
    out = Rotation.from_rotvec(delta.reshape(-1, 3)).apply(flat, inverse=True)
    return out.reshape(d.shape)


def renormalize(v: np.ndarray) -> np.ndarray:
    """Renormalise vectors of norm ``1 + O(eps)``: ``v (3 - |v|²)/2``.

    One Newton step for ``1/|v|``; rotations preserve the norm, this only
    removes the rounding drift of a long recursion.  Shape (..., 3).
    """
    return v * (1.5 - 0.5 * vdot(v, v))[..., None]


def rotation_vector_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation vector ``angle·unit(a × b)`` of the shortest rotation taking unit ``a`` to ``b``.

    ``exp([ρ×]) a = b`` with ``|ρ| = atan2(|a × b|, a · b)`` in ``[0, pi]``.
    Zero where ``a × b = 0`` (parallel or antiparallel).  Shape (..., 3).
    """
    c = vcross(a, b)
    s = np.sqrt(vdot(c, c))
    ang = np.arctan2(s, vdot(a, b))
    scale = np.where(s > 0.0, ang / np.where(s > 0.0, s, 1.0), 0.0)
    return c * scale[..., None]
