"""Input planning: checked arrays and the compiled-parameter record shared by both engines.

:func:`compile_params` is the one place where a validated
:class:`~workbench.estimators.level1.config.Level1Config` and the sample period
become plain numbers (:class:`Level1Params`); :func:`make_plan` checks and
reshapes the inputs into :class:`Plan`.  The reference engine, the compiled
engine and the Euler form all read the same record.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from workbench.core.geometry import down_from_specific_force
from workbench.models import discretize
from workbench.estimators.level1.compiled import ZERO_F2, time_check
from workbench.estimators.level1.config import Level1Config
from workbench.core.validate import finite_array, positive

__all__ = ["Level1Params", "compile_params", "Plan", "make_plan", "check_av", "ZERO_F2"]


class Level1Params(NamedTuple):
    """The level-1 options as plain numbers at sample period ``dt`` (numba-friendly).

    Every switch is a bool beside its value (no sentinels); the value of a
    switched-off option is a neutral placeholder the engines never read.
    """

    dt: float
    """Sample period (s)."""
    loop: bool
    """GV correction on (correction loop) or off (open-loop paper form)."""
    calibration: bool
    """In-flight gyro calibration on."""
    gyros_only: bool
    """In a turn the calibrated gyros alone propagate the estimate (held ``u = 0``)."""
    kcal: float
    """Calibration gain per sample ``dt / τ``."""
    turn: bool
    """Turn disconnection on."""
    turn_on: float
    """Yaw rate (rad/s) above which a turn starts."""
    turn_off: float
    """Yaw rate (rad/s) at or below which a turn ends."""
    turn_beta: float
    """Turn-test low-pass coefficient ``1 - exp(-dt/τ_t)`` (1: raw rate)."""
    rollback: int
    """Rollback at a turn onset (samples, 0: off)."""
    holdoff: int
    """Calibration hold-off after a reconnection (samples, 0: off)."""
    accel_gate: bool
    """Accelerometer-magnitude gate on."""
    accel_limit: float
    """Gate on ``| |f̄| - gravity | > accel_limit`` (m/s²)."""
    gravity: float
    """Gravity magnitude (m/s²)."""
    angle_gate: bool
    """Angle gate on."""
    cos_angle: float
    """Cosine of the angle gate."""
    timeout: bool
    """Gate timeout on."""
    timeout_samples: int
    """Longest continuous gate cut (samples, >= 1)."""
    gate_alpha: float
    """Gate-signal low-pass coefficient ``1 - exp(-dt/τ_g)`` (1: raw ``f``)."""
    k: np.ndarray
    """Integrator-chain gains of ``C_d`` (m,); empty in the open-loop form."""
    cb: np.ndarray
    """Numerator of ``C0_d`` (L,)."""
    ca: np.ndarray
    """Denominator of ``C0_d`` (L,)."""
    c0: float
    """Feedthrough of ``C0_d``."""
    sos: np.ndarray
    """``F_d`` as second-order sections (n_s, 6); empty in the loop form."""

    @property
    def gating(self) -> bool:
        """Either gate on (the gate signal is needed)."""
        return self.accel_gate or self.angle_gate


def _lowpass_coefficient(dt: float, tau: float | None) -> float:
    """``1 - exp(-dt/τ)``, 1 (no low-pass) for ``τ = None``."""
    return 1.0 if tau is None else float(-np.expm1(-dt / tau))


def _floats(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


def compile_params(cfg: Level1Config, dt: float) -> Level1Params:
    """The plain numbers of a validated configuration at sample period ``dt`` (s).

    The correction ``C(p)`` (loop form) or the compensation ``F(p)`` (open-loop
    form) is discretised here, once (:mod:`workbench.models.discretize`).
    """
    dt = float(dt)
    thr = cfg.turn_threshold
    if cfg.gv_correction:
        C = discretize.correction(cfg.filter, cfg.T, dt)
        k, cb, ca, c0 = C.k, C.b0, C.a0, C.feedthrough
        sos = np.zeros((0, 6))
    else:
        k, cb, ca, c0 = np.zeros(0), np.zeros(1), np.ones(1), 0.0
        # the open-loop filter runs as second-order sections: the expanded (b, a) form loses
        # F_d(1) = 1 when T/dt >= ~2e4 (poles too close to z = 1)
        sos = discretize.compensation_sos(cfg.filter, cfg.T, dt)
    return Level1Params(
        dt=dt, loop=bool(cfg.gv_correction), calibration=bool(cfg.calibration),
        gyros_only=bool(cfg.turn_gyros_only), kcal=float(dt / cfg.calibration_tau),
        turn=thr is not None, turn_on=0.0 if thr is None else float(thr),
        turn_off=(0.0 if thr is None else float(thr)) if cfg.turn_release is None
        else float(cfg.turn_release),
        turn_beta=_lowpass_coefficient(dt, cfg.turn_tau),
        rollback=int(round(cfg.turn_rollback / dt)) if thr is not None else 0,
        holdoff=int(round(cfg.calibration_holdoff / dt)),
        accel_gate=cfg.accel_gate is not None,
        accel_limit=0.0 if cfg.accel_gate is None else float(cfg.accel_gate),
        gravity=float(cfg.gravity),
        angle_gate=cfg.angle_gate is not None,
        cos_angle=-1.0 if cfg.angle_gate is None else float(np.cos(cfg.angle_gate)),
        timeout=cfg.gate_timeout is not None,
        timeout_samples=1 if cfg.gate_timeout is None
        else max(1, int(round(cfg.gate_timeout / dt))),
        gate_alpha=_lowpass_coefficient(dt, cfg.gate_tau),
        k=_floats(k), cb=_floats(cb), ca=_floats(ca), c0=float(c0), sos=_floats(sos))


@dataclass(frozen=True)
class Plan:
    """Checked inputs of one estimator call, flattened to ``R`` runs."""

    config: Level1Config
    params: Level1Params
    lead: tuple           # leading (Monte Carlo) axes of the inputs
    gyro: np.ndarray      # (R, n, 3) rad/s
    f: np.ndarray         # (R, n, 3) specific force after the external correction, m/s²
    d0: np.ndarray        # (R, 3) initial down vector
    b0: np.ndarray        # (R, 3) initial gyro-bias estimate, rad/s
    av_invalid: np.ndarray  # (R, n) bool: samples whose AV must not be used

    @property
    def dt(self) -> float:
        """Sample period (s)."""
        return self.params.dt


def _finite(name: str, value) -> np.ndarray:
    """``finite_array`` with a fast path: a finite sum implies finite elements."""
    a = np.asarray(value, dtype=float)
    if a.size and np.isfinite(a.sum()):
        return a
    return finite_array(name, a)


def _uniform_dt(t: np.ndarray, rtol: float) -> float:
    """Mean sample interval of a strictly increasing, uniform time vector (s)."""
    if t.ndim != 1:
        raise ValueError(f"t must have 1 dimension(s), got shape {t.shape}")
    if t.size < 2:
        raise ValueError(f"t must have at least 2 samples, got {t.size}")
    code, i, dt = time_check(np.ascontiguousarray(t, dtype=float), float(rtol))  # one pass each
    if code == 1:
        raise ValueError(f"t must be strictly increasing; sample {i + 1} ({t[i + 1]!r} s) "
                         f"does not follow sample {i} ({t[i]!r} s)")
    if code == 2:
        raise ValueError(
            f"t must be uniformly sampled (within {rtol:g} of dt={dt:.6g} s); interval "
            f"{i}->{i + 1} is {t[i + 1] - t[i]:.6g} s (resample or split the recording)")
    return float(dt)


def check_av(t: np.ndarray, bad: np.ndarray) -> None:
    """Raise if the (corrected) specific force vanished.

    ``bad`` holds the first such sample of each run, or -1.
    """
    if np.any(bad >= 0):
        i = int(bad[bad >= 0].min())
        raise ValueError(f"accel (after accel_correction) has zero norm at sample {i} "
                         f"(t={t[i]:.6g} s): the accelerometer vertical is undefined")


def _broadcast(name: str, value, shape: tuple) -> np.ndarray:
    a = finite_array(name, value)
    try:
        return np.broadcast_to(a, shape)
    except ValueError:
        raise ValueError(f"{name} with shape {a.shape} does not broadcast to {shape}") from None


def _sensor_arrays(gyro, accel, n: int, accel_correction):
    """Checked ``(gyro, f)`` of shape (..., n, 3), ``f = accel - accel_correction``."""
    gyro = _finite("gyro", gyro)
    accel = _finite("accel", accel)
    for name, a in (("gyro", gyro), ("accel", accel)):
        if a.ndim < 2 or a.shape[-2:] != (n, 3):
            raise ValueError(f"{name} must have shape (..., n, 3) with n = len(t) = {n}, "
                             f"got {a.shape}")
    if gyro.shape != accel.shape:
        raise ValueError(f"gyro and accel must have the same shape, got {gyro.shape} and "
                         f"{accel.shape}")
    if accel_correction is None:
        return gyro, accel
    return gyro, accel - _broadcast("accel_correction", accel_correction, accel.shape)


def _initial_down(t, Fz: np.ndarray, initial_down, lead: tuple) -> np.ndarray:
    R = Fz.shape[0]
    if initial_down is None:
        check_av(t, np.where(np.einsum("ri,ri->r", Fz[:, 0], Fz[:, 0]) < ZERO_F2, 0, -1))
        return down_from_specific_force(Fz[:, 0, :])
    d0 = _broadcast("initial_down", initial_down, lead + (3,)).reshape(R, 3)
    nd = np.linalg.norm(d0, axis=-1)
    if np.any(nd < 1e-12):
        raise ValueError("initial_down must be a non-zero vector")
    return d0 / nd[:, None]


def _av_invalid(av_invalid, lead: tuple, R: int, n: int) -> np.ndarray:
    if av_invalid is None:
        return np.zeros((R, n), dtype=bool)
    m = np.asarray(av_invalid)
    if m.dtype != bool:
        raise ValueError(f"av_invalid must be a boolean array, got dtype {m.dtype}")
    try:
        return np.ascontiguousarray(np.broadcast_to(m, lead + (n,)).reshape(R, n))
    except ValueError:
        raise ValueError(f"av_invalid must broadcast to {lead + (n,)}, got shape {m.shape}") \
            from None


def make_plan(t, gyro, accel, config: Level1Config, accel_correction, initial_down,
              initial_bias, time_rtol: float, av_invalid=None) -> tuple[np.ndarray, Plan]:
    """Check the inputs (``ValueError`` naming the problem) and build the :class:`Plan`.

    Returns ``(t, plan)`` with ``t`` as a float array.
    """
    cfg = config.validated()
    t = _finite("t", t)
    dt = _uniform_dt(t, positive("time_rtol", time_rtol))
    n = t.size
    gyro, f = _sensor_arrays(gyro, accel, n, accel_correction)
    lead = gyro.shape[:-2]
    R = int(np.prod(lead)) if lead else 1
    G = np.ascontiguousarray(gyro.reshape(R, n, 3))
    Fz = np.ascontiguousarray(f.reshape(R, n, 3))
    d0 = _initial_down(t, Fz, initial_down, lead)
    if initial_bias is None:
        b0 = np.zeros((R, 3))
    else:
        b0 = np.array(_broadcast("initial_bias", initial_bias, lead + (3,)).reshape(R, 3))
    return t, Plan(cfg, compile_params(cfg, dt), lead, G, Fz, np.ascontiguousarray(d0),
                   np.ascontiguousarray(b0), _av_invalid(av_invalid, lead, R, n))
