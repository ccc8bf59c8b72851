"""The closed double deck's settings: one record for the replay, the engine and the analysis.

:func:`workbench.estimators.double_deck.engine.estimate_double_deck` takes its defaults
from :data:`CLOSED_DECK`, the replay runs ``double_deck`` with it, and the covariance
analysis of :mod:`workbench.analysis.double_deck` describes it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

__all__ = ["DoubleDeckConfig", "CLOSED_DECK"]


@dataclass(frozen=True)
class DoubleDeckConfig:
    """Settings of the closed double deck: one record for the replay, the engine and the analysis.

    :func:`estimate_double_deck` takes its defaults from :data:`CLOSED_DECK`, the replay
    runs ``double_deck`` with it (``workbench.evaluation.replay.settings.DD_CLOSED`` is this
    record) and the covariance analysis of :mod:`workbench.analysis.double_deck`
    describes it by default.  The record unpacks as keyword arguments
    (``estimate_double_deck(..., **config)``).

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

    def keys(self):
        """Field names, so that ``**config`` and ``{**config}`` work as with a dict."""
        return [f.name for f in fields(self)]

    def __getitem__(self, key: str):
        if key not in self.keys():
            raise KeyError(key)
        return getattr(self, key)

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
