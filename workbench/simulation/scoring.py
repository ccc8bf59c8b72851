"""Tilt scoring of level-1 estimates in one compiled pass (used by the Monte Carlo).

For down vectors ``d`` (R, n, 3) of ``R`` runs against the true roll and pitch
(n,), the wrapped errors

.. math:: e_\\phi = \\operatorname{wrap}(\\operatorname{atan2}(d_y, d_z) - \\phi),\\qquad
          e_\\theta = \\operatorname{wrap}(\\operatorname{atan2}(-d_x, \\sqrt{d_y^2+d_z^2})
          - \\theta)

(rad) are computed sample by sample and, in the same pass, kept only where the
scoring mask is set and summed as squares over the flight mask — the (R, n)
error arrays of the whole flight are never formed.  The kept errors are
bit-identical to those of ``montecarlo._tilt_errors`` (same operations in the
same order); the flight sums are taken sample by sample in time order, run by
run, so they do not depend on how the runs are chunked.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["tilt_scores", "tilt_pair"]


@numba.njit(cache=True, inline="always")
def tilt_pair(dx, dy, dz, roll, pitch):  # pragma: no cover - compiled
    """Wrapped roll and pitch errors (rad) of one down vector against the truth."""
    a = np.arctan2(dy, dz) - roll
    b = np.arctan2(-dx, np.sqrt(dy * dy + dz * dz)) - pitch
    if a > np.pi:
        a -= 2 * np.pi
    elif a < -np.pi:
        a += 2 * np.pi
    if b > np.pi:
        b -= 2 * np.pi
    elif b < -np.pi:
        b += 2 * np.pi
    return a, b


@numba.njit(cache=True, parallel=True)
def _kernel(down, roll_t, pitch_t, idx, flight, use_flight):  # pragma: no cover - compiled
    R, n = down.shape[0], down.shape[1]
    m = idx.size
    er = np.empty((R, m))
    ep = np.empty((R, m))
    sums = np.zeros((R, 3))
    for r in numba.prange(R):  # element-wise: the same numbers on any number of threads
        j = 0
        s1 = 0.0
        s2 = 0.0
        c = 0.0
        for k in range(n):
            kept = j < m and idx[j] == k
            summed = use_flight and flight[k]
            if not (kept or summed):    # only the samples used are converted to angles
                continue
            a, b = tilt_pair(down[r, k, 0], down[r, k, 1], down[r, k, 2], roll_t[k], pitch_t[k])
            if summed:
                s1 += a * a
                s2 += b * b
                c += 1.0
            if kept:
                er[r, j] = a
                ep[r, j] = b
                j += 1
        sums[r, 0] = s1
        sums[r, 1] = s2
        sums[r, 2] = c
    return er, ep, sums


def tilt_scores(down: np.ndarray, attitude: np.ndarray, mask: np.ndarray,
                flight: np.ndarray | None = None):
    """Roll and pitch errors where ``mask`` is set, and flight sums, in one pass.

    Parameters
    ----------
    down : ndarray, shape (R, n, 3)
        Estimated down unit vectors (body FRD).
    attitude : ndarray, shape (n, 3)
        True roll, pitch, yaw (rad); yaw is not used.
    mask : ndarray of bool, shape (n,)
        Samples kept.
    flight : ndarray of bool, shape (n,), optional
        Samples summed.

    Returns
    -------
    er, ep : ndarray, shape (R, mask.sum())
        Wrapped roll and pitch errors (rad).
    sums : ndarray, shape (3,) or None
        ``[Σ e_φ², Σ e_θ², count]`` over ``flight`` and every run (rad², rad², samples),
        added run by run in run order (None without ``flight``).
    """
    d = np.ascontiguousarray(down, dtype=float)
    n = d.shape[1]
    m = np.asarray(mask, dtype=bool)
    if d.ndim != 3 or d.shape[2] != 3 or m.shape != (n,):
        raise ValueError(f"down must be (R, n, 3) and mask ({n},), got {d.shape}, {m.shape}")
    fl = np.zeros(n, dtype=bool) if flight is None else np.asarray(flight, dtype=bool)
    if fl.shape != (n,):
        raise ValueError(f"flight must have shape ({n},), got {fl.shape}")
    er, ep, per_run = _kernel(d, np.ascontiguousarray(attitude[:, 0], dtype=float),
                              np.ascontiguousarray(attitude[:, 1], dtype=float),
                              np.flatnonzero(m).astype(np.int64), fl, flight is not None)
    if flight is None:
        return er, ep, None
    sums = np.zeros(3)
    for row in per_run:  # run order: independent of the chunk size
        sums += row
    return er, ep, sums
