"""Attitude error metrics on the gravity direction in the sensor frame.

The standard *inclination error* (BROAD, Laidig et al. 2021) is the tilt part of
the orientation error, heading excluded.  With ``d_est`` and ``d_ref`` the unit
gravity directions in the sensor frame,

.. math::  e_{inc} = \\angle(d_{est}, d_{ref})
           = \\operatorname{atan2}(\\lVert d_{est} \\times d_{ref} \\rVert,\\;
                                   d_{est} \\cdot d_{ref})

which equals the swing angle of the earth-frame error rotation
``E = R_ref R_est^T`` about the vertical, ``2 arccos(sqrt(w^2 + z^2))`` for
``E``'s quaternion ``(w, x, y, z)`` with ``z`` vertical (see
:func:`inclination_error_quaternion`): a rotation about the vertical (heading)
leaves it zero.  All angles in rad.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "inclination_error",
    "inclination_error_quaternion",
    "rms",
    "inclination_rms",
    "wrap_angle",
    "roll_pitch_from_down",
    "roll_pitch_errors",
]


def _unit(name: str, v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.ndim < 1 or v.shape[-1] != 3:
        raise ValueError(f"{name} must have trailing shape (3,), got shape {v.shape}")
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, v / n, np.nan)


def inclination_error(est_down, ref_down) -> np.ndarray:
    """Angle (rad) between estimated and reference gravity directions.

    Parameters
    ----------
    est_down, ref_down : ndarray, shape (..., 3)
        Gravity directions in the sensor frame (normalised here); NaN rows give NaN.

    Returns
    -------
    ndarray, shape (...)
        ``atan2(|a x b|, a . b)`` in [0, pi] (accurate at small and large angles).
    """
    a, b = _unit("est_down", est_down), _unit("ref_down", ref_down)
    if a.shape != b.shape:
        raise ValueError(f"est_down shape {a.shape} differs from ref_down shape {b.shape}")
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def inclination_error_quaternion(q_est, q_ref, earth_up_axis: int = 2) -> np.ndarray:
    """Inclination error (rad) from sensor->earth quaternions (w first).

    ``E = q_ref * conj(q_est)`` (earth-frame error); the inclination is the swing
    angle of ``E`` about the earth's vertical axis ``earth_up_axis`` (2 for z in
    ENU/NED): ``2 arccos(sqrt(w^2 + q_axis^2))``.  Shape (...,).
    """
    qe = np.asarray(q_est, float)
    qr = np.asarray(q_ref, float)
    qe = qe / np.linalg.norm(qe, axis=-1, keepdims=True)
    qr = qr / np.linalg.norm(qr, axis=-1, keepdims=True)
    w1, x1, y1, z1 = np.moveaxis(qr, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(qe * np.array([1, -1, -1, -1]), -1, 0)
    e = np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                  w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                  w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                  w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)
    s = np.sqrt(e[..., 0] ** 2 + e[..., 1 + earth_up_axis] ** 2)
    return 2.0 * np.arccos(np.clip(s, 0.0, 1.0))


def rms(x, mask=None) -> float:
    """Root mean square of ``x`` (shape (n,)) over ``mask`` and finite entries.

    Raises ``ValueError`` when no sample is left (never returns a silent NaN).
    """
    x = np.asarray(x, dtype=float)
    m = np.isfinite(x)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != x.shape:
            raise ValueError(f"mask shape {mask.shape} differs from data shape {x.shape}")
        m &= mask
    if not m.any():
        raise ValueError("no scored samples (mask empty or every value NaN)")
    return float(np.sqrt(np.mean(x[m] ** 2)))


def inclination_rms(est_down, ref_down, mask=None) -> float:
    """RMS inclination error (rad) over ``mask`` (shape (n,)) and finite samples.

    ``sqrt(mean(e_inc^2))`` with ``e_inc`` from :func:`inclination_error`.
    """
    return rms(inclination_error(est_down, ref_down), mask)


def wrap_angle(a) -> np.ndarray:
    """Wrap angles (rad) into [-pi, pi)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def roll_pitch_from_down(down) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (rad) of a FRD body from its gravity direction.

    Inverts ``d = (-sin(theta), sin(phi) cos(theta), cos(phi) cos(theta))``:
    ``phi = atan2(d_y, d_z)``, ``theta = atan2(-d_x, hypot(d_y, d_z))``.
    Roll is undefined at pitch +-90 deg.
    """
    d = _unit("down", down)
    return (np.arctan2(d[..., 1], d[..., 2]),
            np.arctan2(-d[..., 0], np.hypot(d[..., 1], d[..., 2])))


def roll_pitch_errors(est_roll, est_pitch, ref_roll, ref_pitch) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch errors (rad), each wrapped into [-pi, pi)."""
    return (wrap_angle(np.asarray(est_roll, float) - np.asarray(ref_roll, float)),
            wrap_angle(np.asarray(est_pitch, float) - np.asarray(ref_pitch, float)))
