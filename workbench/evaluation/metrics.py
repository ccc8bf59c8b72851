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
leaves it zero.  All angles in rad.  Roll/pitch conversions and angle wrapping
are in :mod:`workbench.core.geometry`.
"""

from __future__ import annotations

import numpy as np

from workbench.core.geometry import wrap_angle

__all__ = [
    "inclination_error",
    "inclination_error_quaternion",
    "rms",
    "inclination_rms",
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


def rms(x, mask=None, *, per_run: bool = False) -> np.ndarray | float:
    """Root mean square over the masked, finite samples (and over runs).

    .. math:: \\mathrm{RMS} = \\sqrt{\\frac{1}{|S|}\\sum_{(r, i) \\in S} x_{r,i}^2},

    ``S`` the finite entries of the masked samples (of every run, or of one
    run with ``per_run``); components ``c`` are kept apart.

    Parameters
    ----------
    x : array_like, shape (n,), (R, n) or (R, n, c)
        One series, or the errors of ``R`` runs at ``n`` samples.
    mask : array_like of bool, shape (n,), optional
        Samples to include (default all).
    per_run : bool
        Return the RMS of each run (shape (R,) or (R, c)); ``x`` must have runs.

    Returns
    -------
    float or ndarray, shape (c,), (R,) or (R, c)

    Raises
    ------
    ValueError
        On a mask of the wrong shape, or when no sample is left for some
        output (never a silent NaN).
    """
    a = np.asarray(x, dtype=float)
    if a.ndim < 1 or (per_run and a.ndim < 2):
        raise ValueError(f"x must have shape (n,) or (runs, n[, c]), got {a.shape}"
                         + (" (per_run needs runs)" if per_run else ""))
    axis = 0 if a.ndim == 1 else 1
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != (a.shape[axis],):
            raise ValueError(f"mask shape {m.shape} differs from the sample axis of data "
                             f"shape {a.shape}")
        a = np.compress(m, a, axis=axis)
    ok = np.isfinite(a)
    axes = (axis,) if per_run or a.ndim == 1 else (0, 1)
    count = np.sum(ok, axis=axes)
    if np.any(count == 0):
        raise ValueError("no scored samples (mask selects no samples or every value is NaN)")
    if a.ndim == 1:
        out = np.sqrt(np.mean(a[ok] ** 2))
    elif ok.all():
        out = np.sqrt(np.mean(a**2, axis=axes))
    else:
        out = np.sqrt(np.sum(np.where(ok, a, 0.0) ** 2, axis=axes) / count)
    return float(out) if np.ndim(out) == 0 else out


def inclination_rms(est_down, ref_down, mask=None) -> float:
    """RMS inclination error (rad) over ``mask`` (shape (n,)) and finite samples.

    ``sqrt(mean(e_inc^2))`` with ``e_inc`` from :func:`inclination_error`.
    """
    return rms(inclination_error(est_down, ref_down), mask)


def roll_pitch_errors(est_roll, est_pitch, ref_roll, ref_pitch) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch errors (rad), each wrapped into [-pi, pi)."""
    return (wrap_angle(np.asarray(est_roll, float) - np.asarray(ref_roll, float)),
            wrap_angle(np.asarray(est_pitch, float) - np.asarray(ref_pitch, float)))
