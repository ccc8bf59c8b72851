"""The closed double deck's settings: one record for the replay, the engine and the analysis.

:func:`workbench.estimators.double_deck.engine.estimate_double_deck` takes the record
(:data:`CLOSED_DECK` by default), the replay runs ``double_deck`` with it, and the covariance
analysis of :mod:`workbench.analysis.double_deck` describes it.  The in-motion alignment
before the deck (:func:`workbench.estimators.double_deck.alignment.align_in_motion`) takes
its own record, :class:`AlignmentSettings` (:data:`DEFAULT_ALIGNMENT`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

__all__ = ["DoubleDeckConfig", "CLOSED_DECK", "AlignmentSettings", "DEFAULT_ALIGNMENT"]


@dataclass(frozen=True)
class DoubleDeckConfig:
    """Settings of the closed double deck: one record for the replay, the engine and the analysis.

    :func:`estimate_double_deck` takes it as ``config`` (:data:`CLOSED_DECK` by default),
    the replay runs ``double_deck`` with it (``workbench.evaluation.replay.settings.DD_CLOSED``
    is this record) and the covariance analysis of :mod:`workbench.analysis.double_deck`
    takes it as ``deck`` (the same default).  The engine compiles it into its kernel's
    record (:func:`workbench.estimators.double_deck.engine.deck_parameters`, which checks
    the values).

    Attributes
    ----------
    filter : str
        Compensation filter ``F(p)`` of level 1, run at the GNSS rate.
    T : float
        Its time constant (s).
    calibration_tau : float
        Gyro-bias channel (s).
    accel_bias_tau : float
        Accelerometer-bias channel (s).
    heading_tau : float
        Heading channel (s).
    heading_accel : float
        ``a_0`` (m/s²) of the heading weight.
    accel_mean_tau : float
        Slow mean of the corrected AV (s).
    stale_heading_s, turn_hold_s : float
        Stale-heading hold of the AV (s): after ``stale_heading_s`` without heading
        information the AV is disconnected for ``turn_hold_s`` when a manoeuvre starts.
    """

    filter: str = "paper3"
    T: float = 4.0
    calibration_tau: float = 45.0
    accel_bias_tau: float = 30.0
    heading_tau: float = 1.0
    heading_accel: float = 2.0
    accel_mean_tau: float = 40.0
    stale_heading_s: float = 10.0
    turn_hold_s: float = 3.0

    def as_dict(self) -> dict:
        return asdict(self)

    def with_(self, **changes) -> "DoubleDeckConfig":
        """A copy with some settings changed (unknown names raise ``TypeError``)."""
        return replace(self, **changes)


#: The closed double deck as replayed (``double_deck``), chosen on the seeded simulation
#: with turns of ``tests/test_double_deck.py``: F = paper3 with T = 4 s at the GNSS rate
#: (the AV is corrected for manoeuvres, so T need not be short), accelerometer-bias
#: channel 30 s, heading channel 1 s with a_0 = 2 m/s², slow AV mean 40 s; gyro
#: calibration 45 s, chosen on NaveGo ``imu1`` (tilt after the first 10 %: 3.20° at
#: 60 s, 1.89° at 45 s, 1.64° at 30 s) with the simulation as the check (mean of six
#: seeds 1.53°, 1.58°, 1.78°): 30 s fits the one file's 3 °/s turn-on biases.
CLOSED_DECK = DoubleDeckConfig()


@dataclass(frozen=True)
class AlignmentSettings:
    """Settings of the in-motion alignment before the deck: the window, the priors, the search.

    :func:`workbench.estimators.double_deck.alignment.align_in_motion` takes it as
    ``settings`` (:data:`DEFAULT_ALIGNMENT` by default); the replay's closed deck builds
    one per recording from the file's sensor model.  The values are checked when the
    alignment runs (a ``ValueError`` naming the setting).

    Attributes
    ----------
    window : float
        Length of the fit ``W`` (s).
    velocity_sigma : float
        One-sigma white GNSS velocity error per fix and axis (m/s).
    gyro_noise, accel_noise : float
        White-noise densities ``N_g`` (rad/s/√Hz) and ``N_a`` (m/s²/√Hz); two-sided
        PSD ``S = N²`` (0: not modelled).
    attitude_sd : tuple of 3 floats
        Prior SDs (rad) of the initial attitude about north, east and down.
    gyro_bias_sd, accel_bias_sd : float
        Prior SDs of the biases (rad/s, m/s²) about the prior mean gyro bias and zero.
    max_iterations : int
        Gauss–Newton iterations per stage at most.
    heading_search : int
        0: the heading of the initial attitude is the prior mean (``attitude_sd[2]``).
        N > 0: the heading is unknown and N trial headings are fitted
        (:func:`~workbench.estimators.double_deck.alignment.align_in_motion`).
    """

    window: float = 30.0
    velocity_sigma: float = 0.05
    gyro_noise: float = 0.0
    accel_noise: float = 0.0
    attitude_sd: tuple[float, float, float] = (math.radians(1.0), math.radians(1.0),
                                               math.radians(2.0))
    gyro_bias_sd: float = math.radians(3.0)
    accel_bias_sd: float = 0.5
    max_iterations: int = 8
    heading_search: int = 0

    def as_dict(self) -> dict:
        return asdict(self)

    def with_(self, **changes) -> "AlignmentSettings":
        """A copy with some settings changed (unknown names raise ``TypeError``)."""
        return replace(self, **changes)


#: The alignment's shipped settings: a 30 s window (the replay's ``DD_ALIGNMENT_S``),
#: 5 cm/s GNSS velocity noise, sensor noise not modelled, a 1° level and 2° azimuth
#: prior, 3 °/s and 0.5 m/s² bias priors, 8 Gauss–Newton iterations per stage, the
#: heading not searched.
DEFAULT_ALIGNMENT = AlignmentSettings()
