"""Output of the level-1 estimator: :class:`Level1Result`."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from workbench.core.geometry import roll_pitch_from_down
from workbench.estimators.level1.config import Level1Config

__all__ = ["Level1Result"]


@dataclass(frozen=True)
class Level1Result:
    """Output of the level-1 estimator (``...`` = leading Monte Carlo axes).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time (s).
    down : ndarray, shape (..., n, 3)
        Estimated unit vector along gravity in the sensor axes.
    gyro_bias : ndarray, shape (..., n, 3)
        Gyro-bias estimate (rad/s): the calibration state with calibration,
        else the initial bias minus the loop's integrator ``u_I`` (zero where
        neither is active).
    turning : ndarray of bool, shape (..., n)
        True where the AV was disconnected by the yaw-rate test (turn: the
        low-passed rate with hysteresis).
    gv_down : ndarray, shape (..., n, 3), or None
        GV alone: the raw (uncalibrated) gyro integrated from the initial
        vertical (None with ``diagnostics=False``).
    av_down : ndarray, shape (..., n, 3), or None
        AV alone: ``-f/|f|`` (after ``accel_correction``).
    config : Level1Config
        The options used.
    """

    t: np.ndarray
    down: np.ndarray
    gyro_bias: np.ndarray
    turning: np.ndarray
    gv_down: np.ndarray | None
    av_down: np.ndarray | None
    config: Level1Config = field(repr=False)
    gated: np.ndarray | None = None
    """Bool, shape (..., n): True where the acceleration/angle gate disconnected
    the AV (all False without gates; None from :func:`estimate_euler`).  The AV
    was connected where ``~(turning | gated)``."""

    @functools.cached_property
    def _rp(self):
        return roll_pitch_from_down(self.down)

    @property
    def roll(self) -> np.ndarray:
        """Estimated roll φ (rad), shape (..., n)."""
        return self._rp[0]

    @property
    def pitch(self) -> np.ndarray:
        """Estimated pitch θ (rad), shape (..., n)."""
        return self._rp[1]

    def _diag(self, name: str) -> np.ndarray:
        v = getattr(self, name)
        if v is None:
            raise ValueError(f"{name} was not computed: run the estimator with diagnostics=True")
        return v

    @property
    def gv_roll(self) -> np.ndarray:
        """Roll of the GV alone (rad), shape (..., n)."""
        return roll_pitch_from_down(self._diag("gv_down"))[0]

    @property
    def gv_pitch(self) -> np.ndarray:
        """Pitch of the GV alone (rad), shape (..., n)."""
        return roll_pitch_from_down(self._diag("gv_down"))[1]

    @property
    def av_roll(self) -> np.ndarray:
        """Roll of the AV alone (rad), ``atan2(-f_y, -f_z)``, shape (..., n)."""
        return roll_pitch_from_down(self._diag("av_down"))[0]

    @property
    def av_pitch(self) -> np.ndarray:
        """Pitch of the AV alone (rad), ``atan2(f_x, sqrt(f_y²+f_z²))``, shape (..., n)."""
        return roll_pitch_from_down(self._diag("av_down"))[1]
