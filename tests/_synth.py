"""Synthetic ideal IMU data and schema-CSV recordings for the bad-input and reproducibility tests.

A sensor rotating about its centre (no translation) in FRD axes: the gravity
direction in the sensor axes ``d`` obeys ``dd/dt = d × ω`` and an ideal
accelerometer measures the specific force ``f = -g·d`` (m/s²).  A rotation about
the body x axis at rate ``φ̇`` gives ``d = (0, sin φ, cos φ)``; about body y at
``θ̇`` gives ``d = (-sin θ, 0, cos θ)`` (:func:`workbench.core.geometry.down_from_roll_pitch`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from workbench.core import geometry as kin

G = 9.80665
COLUMNS = ("time_s", "gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s",
           "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2")


def single_axis_sweep(axis: int, knots_deg, rate_hz: float = 100.0, hold_s: float = 10.0):
    """Ideal rotation about body ``axis`` (0 roll, 1 pitch) through angle knots.

    The angle is piecewise linear in time between ``knots_deg`` (one knot every
    ``hold_s`` seconds); the rate is the exact piecewise-constant derivative.

    Returns
    -------
    t : ndarray, shape (n,)  time (s)
    gyro : ndarray, shape (n, 3)  rad/s
    accel : ndarray, shape (n, 3)  m/s², ``-g·d``
    down : ndarray, shape (n, 3)  the true gravity direction in sensor axes
    angle : ndarray, shape (n,)  rad
    """
    knots = np.deg2rad(np.asarray(knots_deg, float))
    tk = hold_s * np.arange(knots.size)
    t = np.arange(0.0, tk[-1], 1.0 / rate_hz)
    ang = np.interp(t, tk, knots)
    seg = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, knots.size - 2)
    rate = (knots[seg + 1] - knots[seg]) / hold_s
    gyro = np.zeros((t.size, 3))
    gyro[:, axis] = rate
    s, c = np.sin(ang), np.cos(ang)
    z = np.zeros_like(ang)
    down = np.stack([z, s, c], 1) if axis == 0 else np.stack([-s, z, c], 1)
    return t, gyro, -G * down, down, ang


def write_csv(path: Path, t, gyro, accel, down=None, extra: dict | None = None,
              header: list[str] | None = None, frd: bool = True) -> Path:
    """Write a recording in the schema of :mod:`workbench.data.csvlog`.

    ``down`` adds the ``ref_down_*`` reference columns; ``extra`` maps further
    column names to (n,) arrays (e.g. ``accel_clipped``); ``header`` replaces
    the column names (to declare wrong units).  NaN is written as ``nan``.
    """
    cols = [np.asarray(t)[:, None], np.asarray(gyro), np.asarray(accel)]
    names = list(COLUMNS)
    if down is not None:
        cols.append(np.asarray(down))
        names += ["ref_down_x", "ref_down_y", "ref_down_z"]
    for k, v in (extra or {}).items():
        cols.append(np.asarray(v, float)[:, None])
        names.append(k)
    data = np.concatenate(cols, axis=1)
    lines = (["# sensor_frame: FRD"] if frd else []) + [",".join(header or names)]
    lines += [",".join(repr(float(x)) for x in row) for row in data]
    path.write_text("\n".join(lines) + "\n")
    return path


def static_recording(rate_hz: float = 100.0, duration_s: float = 30.0, seed: int = 0,
                     noise: float = 0.0):
    """A level sensor at rest (FRD): gyro 0, accel (0, 0, -g), plus optional white noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    n = t.size
    gyro = noise * 0.01 * rng.standard_normal((n, 3))
    accel = np.tile([0.0, 0.0, -G], (n, 1)) + noise * rng.standard_normal((n, 3))
    down = np.tile([0.0, 0.0, 1.0], (n, 1))
    return t, gyro, accel, down


#: Scenario overlay: a 25 s flight (ground, cruise, stationary leg), calm air.  Enough for
#: level 1; level 2 needs a turn after the stationary leg (:data:`SHORT_MISSION`).
SHORT_FLIGHT = ('[flight]\nsegments = [{ label = "ground", duration_s = 5.0, speed_mps = 0.0 },\n'
                '  { label = "cruise", duration_s = 10.0, speed_mps = 20.0, transition_s = 3.0 },\n'
                '  { label = "stat", duration_s = 10.0, stationary = true }]\n'
                '[flight.turbulence]\nenabled = false\n')

#: Scenario overlay: a 165 s mission with a turn after a 20 s stationary leg and a 120 s
#: level leg, so that the level-2 GNSS outages (30, 60, 120 s, from 5 s before the turn) fit.
SHORT_MISSION = ('[flight]\nsegments = [{ label = "ground", duration_s = 5.0, speed_mps = 0.0 },\n'
                 '  { label = "cruise", duration_s = 10.0, speed_mps = 20.0, '
                 'transition_s = 3.0 },\n'
                 '  { label = "stat", duration_s = 20.0, stationary = true },\n'
                 '  { label = "turn", duration_s = 10.0, bank_deg = 20.0, transition_s = 3.0 },\n'
                 '  { label = "level", duration_s = 120.0, bank_deg = 0.0, transition_s = 3.0 }]\n'
                 '[flight.turbulence]\nenabled = false\n')


def coordinated_flight(turns: bool, seed: int, duration=400.0, rate=100.0,
                       b_a=(0.3, -0.2, 0.15), b_g=(0.004, -0.003, 0.005), sigma_v=0.05,
                       gyro_noise=1e-3, accel_noise=0.02, speed=16.0):
    """Level coordinated flight at ``speed`` (m/s) with an IMU and 5 Hz GNSS velocity (seeded).

    Yaw rate: straight 20 s, then a 360° turn at Ω = 0.2 rad/s with 2 s raised-cosine
    entry and exit, repeated (``turns=False``: straight throughout); bank
    ``atan(VΩ/g)``, heading 0.3 rad at the start.  Sensors: constant biases ``b_a``
    (m/s²) and ``b_g`` (rad/s) plus white noise of discrete σ ``accel_noise`` (m/s²)
    and ``gyro_noise`` (rad/s) at ``rate`` (Hz), i.e. PSDs ``σ²/rate``; GNSS NED
    velocity every ``rate/5`` samples with white noise σ ``sigma_v`` (m/s) per axis.

    Returns
    -------
    dict
        ``t`` (n,) s, ``gyro`` (n, 3) rad/s, ``accel`` (n, 3) m/s², ``tg`` (m,) s,
        ``vg`` (m, 3) m/s, ``down`` (n, 3) true gravity direction (sensor axes),
        ``north`` (3,) true north at the start (sensor axes), ``b_a``, ``b_g``,
        ``sigma_v``, ``a_n`` (n, 3) true kinematic acceleration (NED, m/s²).
    """
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / rate)
    Om = 0.2
    period = 20.0 + 2 * math.pi / Om + 2.0
    ph = np.mod(t, period) - 20.0
    r = np.where((ph > 0) & (ph < 2 * math.pi / Om + 2.0), Om, 0.0)
    ramp = (ph > 0) & (ph < 2.0)
    r[ramp] = Om * 0.5 * (1 - np.cos(np.pi * ph[ramp] / 2.0))
    down_ramp = (ph > 2 * math.pi / Om) & (ph < 2 * math.pi / Om + 2.0)
    r[down_ramp] = Om * 0.5 * (1 + np.cos(np.pi * (ph[down_ramp] - 2 * math.pi / Om) / 2.0))
    if not turns:
        r[:] = 0.0
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (r[1:] + r[:-1]) / rate)]) + 0.3
    phi = np.arctan(speed * r / G)
    euler = np.stack([phi, np.zeros_like(phi), psi], -1)
    C = kin.euler_to_dcm(euler)                                   # body -> NED
    v_n = speed * np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], -1)
    a_n = speed * r[:, None] * np.stack([-np.sin(psi), np.cos(psi), np.zeros_like(psi)], -1)
    f_b = np.einsum("nji,nj->ni", C, a_n - [0.0, 0.0, G])
    q = kin.euler_to_quat(euler)
    w = kin.quat_to_rotvec(kin.quat_multiply(kin.quat_conjugate(q[:-1]), q[1:])) * rate
    w_b = np.vstack([w[:1], 0.5 * (w[1:] + w[:-1]), w[-1:]])      # at the samples
    gyro = w_b + b_g + rng.normal(0, gyro_noise, w_b.shape)
    accel = f_b + b_a + rng.normal(0, accel_noise, f_b.shape)
    tg = t[::int(rate / 5)]
    vg = v_n[::int(rate / 5)] + rng.normal(0, sigma_v, (tg.size, 3))
    down = C[:, 2, :]                                             # C_nb^T e3
    return dict(t=t, gyro=gyro, accel=accel, tg=tg, vg=vg, down=down, north=C[0, 0, :],
                b_a=np.asarray(b_a), b_g=np.asarray(b_g), sigma_v=sigma_v, a_n=a_n)
