"""The paper's Euler-angle form of level 1 (the small-angle reference).

``x̂ = x_GV - F_d (x_GV - x_AV)`` on roll and pitch, with the GV integrated by
the Euler-angle kinematics; singular at pitch ±90° (``docs/level1.md``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from workbench.core.geometry import (
    down_from_roll_pitch,
    down_from_specific_force,
    vdot,
    wrap_angle,
)
from workbench.estimators.level1.config import Level1Config, resolve_config
from workbench.estimators.level1.plan import make_plan
from workbench.estimators.level1.reference import sos_step
from workbench.estimators.level1.result import Level1Result
from workbench.core.validate import positive

__all__ = ["estimate_euler"]


def _euler_rates(phi, theta, w):
    """``φ̇ = p + tanθ (q sinφ + r cosφ)``, ``θ̇ = q cosφ - r sinφ``; w shape (R, 3)."""
    sf, cf = np.sin(phi), np.cos(phi)
    tq = np.tan(theta)
    return (w[:, 0] + tq * (w[:, 1] * sf + w[:, 2] * cf),
            w[:, 1] * cf - w[:, 2] * sf)


def _heun(phi, theta, w, dt):
    f1 = _euler_rates(phi, theta, w)
    p2, t2 = phi + dt * f1[0], theta + dt * f1[1]
    f2 = _euler_rates(p2, t2, w)
    return phi + 0.5 * dt * (f1[0] + f2[0]), theta + 0.5 * dt * (f1[1] + f2[1])


def estimate_euler(t, gyro, accel, config: Level1Config | None = None, *,
                   accel_correction=None, initial_bias=None, time_rtol: float = 1e-3,
                   pitch_limit: float = np.deg2rad(85.0), **options) -> Level1Result:
    """The paper's Euler-angle form: ``x̂ = x_GV - F_d (x_GV - x_AV)`` on (φ, θ).

    GV: ``φ̇ = ω_x + tanθ (ω_y sinφ + ω_z cosφ)``, ``θ̇ = ω_y cosφ - ω_z sinφ``
    (calibrated gyro, Heun steps with the interval-mean rate); AV:
    ``φ = atan2(-f_y, -f_z)``, ``θ = atan2(f_x, sqrt(f_y²+f_z²))``; ``F_d``
    the Tustin image of F; the GV runs free (open-loop form, ``gv_correction``
    is ignored).  Calibration: the paper's ``ω̂_x ≈ dφ̂/dt``,
    ``ω̂_y ≈ dθ̂/dt cos φ̂`` linearise the exact inverse used here,
    ``Δω_y = Δθ̇/cos φ̂``, ``Δω_x = Δφ̇ - sin φ̂ tan θ̂ Δω_y`` (yaw-axis bias
    unobservable, kept): ``b̂ ← b̂ + (1/τ) M⁻¹(φ̂, θ̂) Δy`` where ``Δy`` is the
    step of the GV-minus-estimate difference.  Turn disconnection on the raw
    yaw rate (no low-pass, hysteresis, rollback or hold-off: those and the
    gates are in :func:`estimate` only).

    Raises
    ------
    ValueError
        Besides the input checks of :func:`estimate`, if the GV or the estimate
        reaches ``|θ| > pitch_limit`` (the Euler kinematics are singular at ±90°;
        use :func:`estimate` there), naming the sample.
    """
    cfg = replace(resolve_config(config, options), gv_correction=False)
    for name in ("accel_gate", "angle_gate"):
        if getattr(cfg, name) is not None:
            raise ValueError(f"{name}={getattr(cfg, name)!r}: the gates are implemented in "
                             f"level1.estimate only, not in the Euler form (set it to None)")
    for name, off in (("turn_tau", None), ("turn_release", None), ("turn_rollback", 0.0),
                      ("calibration_holdoff", 0.0)):
        if getattr(cfg, name) != off:
            raise ValueError(f"{name}={getattr(cfg, name)!r}: implemented in level1.estimate "
                             f"only, not in the Euler form (set it to {off!r})")
    t, plan = make_plan(t, gyro, accel, cfg, accel_correction, None, initial_bias, time_rtol)
    cfg, dt = plan.config, plan.dt
    G, Fz = plan.gyro, plan.f
    R, n, _ = G.shape
    Fd = plan.params.sos
    thr = cfg.turn_threshold
    lim = positive("pitch_limit", pitch_limit)
    av_phi = np.arctan2(-Fz[..., 1], -Fz[..., 2])
    av_th = np.arctan2(Fz[..., 0], np.hypot(Fz[..., 1], Fz[..., 2]))

    phi = np.empty((R, n))
    th = np.empty((R, n))
    gphi = np.empty((R, n))
    gth = np.empty((R, n))
    bias = np.empty((R, n, 3))
    turn = np.zeros((R, n), dtype=bool)
    b = plan.b0.copy()
    xg = [av_phi[:, 0].copy(), av_th[:, 0].copy()]     # calibrated GV
    xr = [av_phi[:, 0].copy(), av_th[:, 0].copy()]     # raw GV
    zF = np.zeros((2 * Fd.shape[0], R, 2))
    y = np.zeros((R, 2))
    phi[:, 0], th[:, 0] = xg
    gphi[:, 0], gth[:, 0] = xr
    bias[:, 0] = b

    def guard(theta, what, k):
        bad = np.abs(theta) > lim
        if np.any(bad):
            raise ValueError(
                f"Euler form: {what} pitch {np.rad2deg(theta[bad][0]):.2f} deg at sample {k} "
                f"(t={t[k]:.6g} s) exceeds pitch_limit={np.rad2deg(lim):.1f} deg; the Euler "
                f"kinematics are singular at +-90 deg, use level1.estimate (vector form)")

    if thr is not None:
        d = down_from_roll_pitch(phi[:, 0], th[:, 0])
        turn[:, 0] = np.abs(vdot(G[:, 0] - b, d)) > thr
    for k in range(1, n):
        wbar = 0.5 * (G[:, k - 1] + G[:, k])
        wc = wbar - b
        xr = list(_heun(xr[0], xr[1], wbar, dt))
        xg = list(_heun(xg[0], xg[1], wc, dt))
        guard(xg[1], "GV", k)
        if thr is None:
            on = np.ones(R, dtype=bool)
        else:
            d = down_from_roll_pitch(phi[:, k - 1], th[:, k - 1])
            on = np.abs(vdot(wc, d)) <= thr
        m = on[:, None]
        delta = np.stack([wrap_angle(xg[0] - av_phi[:, k]), xg[1] - av_th[:, k]], axis=-1)
        zF_new = zF.copy()
        y_new = sos_step(Fd, zF_new, delta)
        dy = np.where(m, y_new - y, 0.0)
        zF = np.where(m[None], zF_new, zF)
        y = np.where(m, y_new, y)
        phi[:, k] = wrap_angle(xg[0] - y[:, 0])
        th[:, k] = xg[1] - y[:, 1]
        guard(th[:, k], "estimated", k)
        if cfg.calibration:
            dq = dy[:, 1] / np.cos(phi[:, k])
            dp = dy[:, 0] - np.sin(phi[:, k]) * np.tan(th[:, k]) * dq
            b = b.copy()
            b[:, 0] += dp / cfg.calibration_tau
            b[:, 1] += dq / cfg.calibration_tau
        gphi[:, k], gth[:, k] = xr
        bias[:, k] = b
        turn[:, k] = ~on
    lead = plan.lead
    shp = lead + (n, 3)
    return Level1Result(t=t, down=down_from_roll_pitch(phi, th).reshape(shp),
                        gyro_bias=bias.reshape(shp), turning=turn.reshape(lead + (n,)),
                        gv_down=down_from_roll_pitch(gphi, gth).reshape(shp),
                        av_down=down_from_specific_force(Fz).reshape(shp), config=cfg)
