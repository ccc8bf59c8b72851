"""Compiled numerical kernels shared by the strapdown integrators (level 1, the closed double
deck, the in-motion alignment): one coning-corrected quaternion step and its DCM."""

from __future__ import annotations

import math

import numba

__all__ = ["coning_step", "dcm"]


@numba.njit(cache=True)
def _qmul_rotvec(q, rx, ry, rz):  # pragma: no cover - compiled
    """``q ⊗ exp(r)`` normalised (series of sin(a/2)/a below 1e-4, as rotvec_to_quat)."""
    a2 = rx * rx + ry * ry + rz * rz
    a = math.sqrt(a2)
    k = 0.5 - a2 / 48.0 if a < 1e-4 else math.sin(a / 2) / a
    w1, x1, y1, z1 = math.cos(a / 2), k * rx, k * ry, k * rz
    w0, x0, y0, z0 = q[0], q[1], q[2], q[3]
    w = w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1
    x = w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1
    y = w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1
    z = w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1
    s = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    q[0], q[1], q[2], q[3] = w * s, x * s, y * s, z * s


@numba.njit(cache=True)
def coning_step(q, w0x, w0y, w0z, w1x, w1y, w1z, dt):  # pragma: no cover - compiled
    """``q ← q ⊗ exp(r)`` for the rates ``w0``, ``w1`` (rad/s) at the ends of one step:
    ``r = (w0 + w1) dt/2 + (w0 × w1) dt²/12`` (trapezoid plus the coning term)."""
    h2 = dt * dt / 12.0
    _qmul_rotvec(q, 0.5 * (w0x + w1x) * dt + (w0y * w1z - w0z * w1y) * h2,
                 0.5 * (w0y + w1y) * dt + (w0z * w1x - w0x * w1z) * h2,
                 0.5 * (w0z + w1z) * dt + (w0x * w1y - w0y * w1x) * h2)


@numba.njit(cache=True)
def dcm(q, C):  # pragma: no cover - compiled
    """``C ← C(q)``: direction cosine matrix of the unit quaternion ``q`` (w first), in place."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    C[0, 0] = 1 - 2 * (y * y + z * z)
    C[0, 1] = 2 * (x * y - w * z)
    C[0, 2] = 2 * (x * z + w * y)
    C[1, 0] = 2 * (x * y + w * z)
    C[1, 1] = 1 - 2 * (x * x + z * z)
    C[1, 2] = 2 * (y * z - w * x)
    C[2, 0] = 2 * (x * z - w * y)
    C[2, 1] = 2 * (y * z + w * x)
    C[2, 2] = 1 - 2 * (x * x + y * y)
