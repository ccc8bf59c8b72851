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
rate, in one compiled pass per run (``numba``; runs spread over threads): no
(runs, n, 3, 3) direction-cosine array is formed.
"""

from __future__ import annotations

import numba
import numpy as np

from workbench.core.validate import finite_array, positive
from workbench.core.constants import G0

__all__ = ["strapdown_ned"]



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
    try:
        ok = accel.shape == np.broadcast_shapes(accel.shape, euler.shape)
        shape = np.broadcast_shapes(accel.shape[:-2], np.shape(r0)[:-1], np.shape(v0)[:-1])
    except ValueError:
        ok = False
    if not ok or np.shape(r0)[-1:] != (3,) or np.shape(v0)[-1:] != (3,):
        raise ValueError(f"accel {accel.shape}, euler {euler.shape}, r0 {np.shape(r0)} and "
                         f"v0 {np.shape(v0)} shapes do not match: (..., n, 3) and (..., 3)")
    n = accel.shape[-2]
    f = np.ascontiguousarray(np.broadcast_to(accel, (*shape, n, 3))).reshape(-1, n, 3)
    e = np.ascontiguousarray(np.broadcast_to(euler, (*shape, n, 3))).reshape(-1, n, 3)
    r0 = np.ascontiguousarray(np.broadcast_to(np.asarray(r0, dtype=float), (*shape, 3)))
    r0 = r0.reshape(-1, 3)
    v0 = np.ascontiguousarray(np.broadcast_to(np.asarray(v0, dtype=float), (*shape, 3)))
    v0 = v0.reshape(-1, 3)
    r, v = _strapdown_kernel(float(dt), f, e, r0, v0, float(g))
    return r.reshape(*shape, n, 3), v.reshape(*shape, n, 3)


@numba.njit(cache=True, inline="always")
def _to_ned(e, f, g, out):  # pragma: no cover - compiled
    """``out = C_nb(φ, θ, ψ) f + [0, 0, g]`` with ``C_nb = R_z(ψ) R_y(θ) R_x(φ)``."""
    cf, sf = np.cos(e[0]), np.sin(e[0])
    ct, st = np.cos(e[1]), np.sin(e[1])
    cp, sp = np.cos(e[2]), np.sin(e[2])
    out[0] = ct * cp * f[0] + (sf * st * cp - cf * sp) * f[1] + (cf * st * cp + sf * sp) * f[2]
    out[1] = ct * sp * f[0] + (sf * st * sp + cf * cp) * f[1] + (cf * st * sp - sf * cp) * f[2]
    out[2] = -st * f[0] + sf * ct * f[1] + cf * ct * f[2] + g


@numba.njit(cache=True, parallel=True)
def _strapdown_kernel(dt, f, e, r0, v0, g):  # pragma: no cover - compiled
    R, n = f.shape[0], f.shape[1]
    r = np.empty((R, n, 3))
    v = np.empty((R, n, 3))
    h = 0.5 * dt
    for k in numba.prange(R):
        a0 = np.empty(3)
        a1 = np.empty(3)
        _to_ned(e[k, 0], f[k, 0], g, a0)
        for j in range(3):
            v[k, 0, j] = v0[k, j]
            r[k, 0, j] = r0[k, j]
        for i in range(1, n):
            _to_ned(e[k, i], f[k, i], g, a1)
            for j in range(3):
                v[k, i, j] = v[k, i - 1, j] + h * (a1[j] + a0[j])
                r[k, i, j] = r[k, i - 1, j] + h * (v[k, i, j] + v[k, i - 1, j])
                a0[j] = a1[j]
    return r, v
