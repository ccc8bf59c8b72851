"""Strapdown mechanisation in a local NED frame (flat Earth).

At UAV ranges (a few km, minutes) Earth rate (7.3e-5 rad/s), transport rate
and the change of gravity with position are far below MEMS sensor errors, so a
flat, non-rotating local NED frame with constant gravity is used:

.. math::

    \\dot v^n = C_{nb}(\\hat\\phi, \\hat\\theta, \\psi)\\, f^b + g^n, \\qquad
    \\dot r^n = v^n, \\qquad g^n = [0, 0, g_0].

Roll and pitch come from level 1, so attitude errors reach the INS
acceleration error through gravity (``Δa ≈ g·δθ`` on the horizontal axes) as
they do in a real system.  The paper's level 1 does not estimate heading; the
yaw used here is the caller's (the simulation passes the true yaw: heading
error is outside the paper's scheme).  Integration is trapezoidal at the IMU
rate.
"""

from __future__ import annotations

import numpy as np

from workbench.simulation.kinematics import euler_to_dcm
from workbench.validate import finite_array, positive

__all__ = ["G0", "strapdown_ned"]

#: Standard gravity (m/s²), positive down in NED.
G0 = 9.80665


def strapdown_ned(dt: float, accel: np.ndarray, euler: np.ndarray, r0: np.ndarray,
                  v0: np.ndarray, g: float = G0) -> tuple[np.ndarray, np.ndarray]:
    """Integrate specific force to NED velocity and position.

    Parameters
    ----------
    dt : float
        IMU sample period (s).
    accel : ndarray, shape (..., n, 3)
        Measured specific force in body FRD (m/s²).
    euler : ndarray, shape (..., n, 3)
        Attitude (roll, pitch, yaw) used to rotate it (rad).
    r0, v0 : ndarray, shape (..., 3)
        Initial NED position (m) and velocity (m/s).
    g : float
        Gravity (m/s², down).

    Returns
    -------
    r, v : ndarray, shape (..., n, 3)
        NED position (m) and velocity (m/s) at the IMU samples.
    """
    dt = positive("dt", dt)
    accel = finite_array("accel", accel, shape_tail=(3,))
    euler = finite_array("euler", euler, shape_tail=(3,))
    if accel.shape != np.broadcast_shapes(accel.shape, euler.shape):
        raise ValueError(f"accel {accel.shape} and euler {euler.shape} shapes do not match")
    a_n = np.einsum("...ij,...j->...i", euler_to_dcm(euler), accel)
    a_n[..., 2] += g
    v = np.empty_like(a_n)
    v[..., 0, :] = 0.0
    v[..., 1:, :] = np.cumsum(0.5 * dt * (a_n[..., 1:, :] + a_n[..., :-1, :]), axis=-2)
    v += np.asarray(v0, dtype=float)[..., None, :]
    r = np.empty_like(v)
    r[..., 0, :] = 0.0
    r[..., 1:, :] = np.cumsum(0.5 * dt * (v[..., 1:, :] + v[..., :-1, :]), axis=-2)
    r += np.asarray(r0, dtype=float)[..., None, :]
    return r, v
