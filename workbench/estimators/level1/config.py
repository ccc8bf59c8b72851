"""Options of the level-1 estimator and their validation.

:class:`Level1Config` is what a user sets; :meth:`Level1Config.validated`
checks it (one ``ValueError`` naming the bad field), and
:func:`workbench.estimators.level1.plan.compile_params` turns it into the plain
numbers both engines run on.  The equations are in ``docs/level1.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from workbench.analysis import designs
from workbench.models import filters
from workbench.core.validate import nonnegative, positive
from workbench.core.constants import G0

__all__ = ["Level1Config", "calibration_characteristic", "resolve_config", "ENGINES"]

#: Engines of :func:`workbench.estimators.level1.estimate`: compiled core or the numpy loop.
ENGINES = ("fast", "reference")


@dataclass(frozen=True)
class Level1Config:
    """Options of the level-1 estimator.

    Attributes
    ----------
    filter : str or FilterSpec
        Compensation filter F(p): a registered name (``workbench.models.filters.names()``)
        or a spec, e.g. ``kf2`` designed from a scenario's noise by
        :func:`workbench.analysis.designs.level1_filter`.
    T : float
        Its time constant (s).
    gv_correction : bool
        True: correction loop (corrected GV); False: open-loop paper form.
    calibration : bool
        In-flight gyro calibration on/off.
    calibration_tau : float
        Time constant ``τ`` (s) of the calibration low-pass.
    turn_threshold : float or None
        Yaw-rate threshold (rad/s) above which the AV is disconnected; None: never.
    accel_gate : float or None
        Acceleration-disturbance gate (m/s²): the AV is disconnected while
        ``| |f| − gravity | > accel_gate``; None: never.
    angle_gate : float or None
        Angle gate (rad, in (0, π)): the AV is disconnected while the angle
        between the AV and the a-priori estimate exceeds it; None: never.
    gate_timeout : float or None
        Longest continuous disconnection by the gates (s); after it the AV is
        reconnected until the gate condition clears (recovery from a wrong
        estimate, which the angle gate alone would lock out); None: no limit.
    gate_tau : float or None
        Time constant (s) of the rotation-compensated low-pass of ``f`` the
        gate tests look at (vibration averages out, gravity and sustained
        accelerations do not); None: the raw ``f``.
    gravity : float
        Magnitude of gravity (m/s²) the accelerometer gate compares ``|f̄|`` with.
    turn_tau : float or None
        Time constant (s) of the low-pass of the yaw rate the turn test looks
        at (turbulence averages out, a sustained turn does not); None: the raw
        rate (every sample tested on its own).
    turn_release : float or None
        Yaw rate (rad/s, at most ``turn_threshold``) below which a detected
        turn ends (hysteresis); None: ``turn_threshold``.
    turn_rollback : float
        At the onset of a turn the estimator state is restored to the one
        this many seconds earlier (at most back to the last disconnection) and
        propagated on the gyros alone: the AV's pull during the roll-in before
        detection is undone (s, 0: off).
    calibration_holdoff : float
        The calibration stays frozen for this long after every reconnection of
        the AV, while the loop pulls the estimate back to it (s, 0: off).
    turn_gyros_only : bool or None
        In a turn the (calibrated) gyros alone propagate the estimate: the held
        integrating correction ``u_I`` is not applied.  None (default): only when
        the calibration is on (then the calibration is the bias estimate);
        True without calibration is the *uncalibrated* GV of the paper: raw
        gyros in turns, no bias knowledge at all.
    """

    filter: str = "paper3"
    T: float = 1.0
    gv_correction: bool = True
    calibration: bool = False
    calibration_tau: float = 20.0
    turn_threshold: float | None = None
    accel_gate: float | None = None
    angle_gate: float | None = None
    gate_timeout: float | None = None
    gate_tau: float | None = None
    gravity: float = G0
    turn_tau: float | None = None
    turn_release: float | None = None
    turn_rollback: float = 0.0
    calibration_holdoff: float = 0.0
    turn_gyros_only: bool | None = None

    def validated(self) -> "Level1Config":
        """Return a checked copy (``ValueError`` naming the bad field)."""
        designs.level1_filter(self.filter)  # a designed name (kf2) needs its noise: a spec
        T = positive("T", self.T)
        tau = positive("calibration_tau", self.calibration_tau)
        thr = self.turn_threshold
        if thr is not None:
            thr = positive("turn_threshold", thr)
        gates = {}
        for name in ("accel_gate", "angle_gate", "gate_timeout", "gate_tau"):
            v = getattr(self, name)
            gates[name] = None if v is None else positive(name, v)
        if gates["angle_gate"] is not None and not gates["angle_gate"] < np.pi:
            raise ValueError(f"angle_gate must be below pi rad, got {self.angle_gate!r}")
        gates["gravity"] = positive("gravity", self.gravity)
        if self.turn_tau is not None:
            gates["turn_tau"] = positive("turn_tau", self.turn_tau)
        rel = self.turn_release
        if rel is not None:
            rel = positive("turn_release", rel)
            if thr is not None and rel > thr:
                raise ValueError(f"turn_release must not exceed turn_threshold={thr!r} rad/s, "
                                 f"got {self.turn_release!r}")
        gates["turn_release"] = rel
        gates["turn_rollback"] = nonnegative("turn_rollback", self.turn_rollback)
        gates["calibration_holdoff"] = nonnegative("calibration_holdoff",
                                                   self.calibration_holdoff)
        for name in ("gv_correction", "calibration"):
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {v!r}")
        gonly = self.turn_gyros_only
        if gonly is not None and not isinstance(gonly, (bool, np.bool_)):
            raise ValueError(f"turn_gyros_only must be True, False or None, got {gonly!r}")
        gates["turn_gyros_only"] = bool(self.calibration if gonly is None else gonly)
        cfg = replace(self, T=T, calibration_tau=tau, turn_threshold=thr, **gates)
        if cfg.calibration:
            roots = np.roots(calibration_characteristic(cfg.filter, T, tau))
            if np.any(roots.real >= 0):
                raise ValueError(
                    f"calibration_tau={tau!r} s makes the calibrated loop with "
                    f"{filters.resolve(cfg.filter).name!r} "
                    f"at T={T!r} s unstable (roots of tau*p*D+N: {np.round(roots, 4).tolist()}); "
                    f"increase calibration_tau")
        return cfg


def calibration_characteristic(name: str, T: float, tau: float) -> np.ndarray:
    """Characteristic polynomial ``τ p D(p) + N(p)`` of the calibrated scheme.

    Returns
    -------
    ndarray
        Coefficients in descending powers of ``p``; the scheme with in-flight
        calibration of time constant ``τ`` (s) converges iff all roots have
        negative real parts.
    """
    num, den = filters.coefficients(name, positive("T", T))
    c = np.concatenate([tau * den, [0.0]])
    c[c.size - num.size:] += num
    return c


def resolve_config(config: Level1Config | None, options: dict) -> Level1Config:
    """``config`` (default :class:`Level1Config`) with keyword ``options`` replaced."""
    cfg = config or Level1Config()
    return replace(cfg, **options) if options else cfg
