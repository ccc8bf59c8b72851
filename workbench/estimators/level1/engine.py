"""The level-1 estimator's entry point: checks the inputs and runs the chosen engine."""

from __future__ import annotations

import numpy as np

from workbench.core.geometry import down_from_specific_force
from workbench.estimators.level1.config import ENGINES, Level1Config, resolve_config
from workbench.estimators.level1.plan import ZERO_F2, check_av, make_plan
from workbench.estimators.level1.reference import run_reference
from workbench.estimators.level1.result import Level1Result
from workbench.core.validate import choice

__all__ = ["estimate"]


def estimate(t, gyro, accel, config: Level1Config | None = None, *,
             accel_correction=None, initial_down=None, initial_bias=None,
             engine: str = "fast", time_rtol: float = 1e-3, diagnostics: bool = True,
             av_invalid=None, **options) -> Level1Result:
    """Run the level-1 estimator (any orientation) on gyro and accelerometer data.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times (s), uniform within ``time_rtol`` of the mean interval.
    gyro : array_like, shape (..., n, 3)
        Angular rate (rad/s) in the sensor axes; leading axes are Monte Carlo runs.
    accel : array_like, shape (..., n, 3)
        Specific force (m/s²) in the same axes (≈ (0, 0, -g) level at rest, FRD).
    config : Level1Config, optional
        Options; keyword ``options`` (``filter=``, ``T=``, ``gv_correction=``,
        ``calibration=``, ``calibration_tau=``, ``turn_threshold=``,
        ``accel_gate=``, ``angle_gate=``, ``gate_timeout=``, ``gate_tau=``,
        ``gravity=``, ``turn_tau=``, ``turn_release=``, ``turn_rollback=``,
        ``calibration_holdoff=``) override it.
    accel_correction : array_like, broadcastable to accel, optional
        External acceleration estimate (m/s², sensor axes) subtracted from
        ``accel`` before forming the AV.
    initial_down : array_like, shape (3,) or (..., 3), optional
        Initial vertical; default the AV at the first sample.
    initial_bias : array_like, shape (3,) or (..., 3), optional
        Initial gyro-bias estimate (rad/s); default zero.
    engine : {"fast", "reference"}
        Compiled core (:mod:`~workbench.estimators.level1.compiled`) or the numpy
        per-sample loop (:mod:`~workbench.estimators.level1.reference`); same recursion.
    time_rtol : float
        Allowed relative deviation of any sample interval from the mean.
    diagnostics : bool
        Also return the GV-alone and AV-alone vertical (``gv_down``,
        ``av_down``; None when False, which saves time in long runs).
    av_invalid : array_like of bool, broadcastable to (..., n), optional
        Samples whose accelerometer vertical must not be used (e.g. a clipped
        accelerometer): the AV is cut there exactly as by the gate (states held,
        calibration frozen), without timeout.

    Returns
    -------
    Level1Result
        Down vector, gyro-bias estimate, turn and gate flags (equations in
        ``docs/level1.md``).

    Raises
    ------
    ValueError
        Naming the bad input: non-finite or mis-shaped arrays, non-uniform
        time, ``T <= 0``, unknown filter or engine, unstable calibration.
    """
    choice("engine", engine, ENGINES)
    cfg = resolve_config(config, options)
    t, plan = make_plan(t, gyro, accel, cfg, accel_correction, initial_down, initial_bias,
                        time_rtol, av_invalid)
    if engine == "fast":
        from workbench.estimators.level1 import compiled
        down, bias, turn, gv, av, bad, gated = compiled.run(plan, diagnostics)
        check_av(t, bad)
    else:
        f2 = np.einsum("rni,rni->rn", plan.f, plan.f)
        small = f2 < ZERO_F2
        check_av(t, np.where(small.any(axis=1), np.argmax(small, axis=1), -1))
        down, bias, turn, gv, gated = run_reference(plan)
        av = down_from_specific_force(plan.f) if diagnostics else None
        gv = gv if diagnostics else None
    n = t.size
    shp = plan.lead + (n, 3)
    return Level1Result(t=t, down=down.reshape(shp), gyro_bias=bias.reshape(shp),
                        turning=turn.reshape(plan.lead + (n,)),
                        gv_down=None if gv is None else gv.reshape(shp),
                        av_down=None if av is None else av.reshape(shp), config=plan.config,
                        gated=gated.reshape(plan.lead + (n,)))
