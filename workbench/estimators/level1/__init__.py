"""Level 1 in the time domain: roll/pitch by mutual compensation of GV and AV.

The gyro vertical (GV, the down vector propagated by the gyros) and the
accelerometer vertical (AV, ``-f/|f|``) are fused as the paper's
``x̂ = x_GV - F(p)(x_GV - x_AV)``, in any orientation, with in-flight gyro
calibration, optional GV correction and the AV disconnected in turns (and by
optional acceleration/angle gates).  The derivation, the discretisation and
every option are in `docs/level1.md <../../../docs/level1.md>`_.

Modules: :mod:`.config` (options, validation), :mod:`.plan` (input checks and
the compiled-parameter record), :mod:`.engine` (:func:`estimate`),
:mod:`.reference` and :mod:`.compiled` (the two engines, same recursion),
:mod:`.euler` (the paper's Euler-angle form), :mod:`.result`,
:mod:`.scenario` (options from a scenario file).
"""

from __future__ import annotations

from workbench.core.geometry import (
    down_from_roll_pitch,
    down_from_specific_force,
    rotate,
)
from workbench.core.geometry import roll_pitch_from_down as roll_pitch
from workbench.estimators.level1.config import (
    ENGINES,
    Level1Config,
    calibration_characteristic,
)
from workbench.estimators.level1.engine import estimate
from workbench.estimators.level1.euler import estimate_euler
from workbench.estimators.level1.plan import Level1Params, compile_params
from workbench.estimators.level1.result import Level1Result
from workbench.estimators.level1.scenario import config_from_scenario

__all__ = [
    "Level1Config",
    "Level1Result",
    "Level1Params",
    "estimate",
    "estimate_euler",
    "config_from_scenario",
    "compile_params",
    "calibration_characteristic",
    "ENGINES",
    # geometry re-exported for existing callers (defined in workbench.core.geometry)
    "down_from_specific_force",
    "down_from_roll_pitch",
    "roll_pitch",
    "rotate",
]
