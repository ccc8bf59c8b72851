"""The design card: tuned time constants, predicted error with its shares, discrete filters.

From a :class:`~workbench.analysis.compare.CompareResult` (of
:func:`workbench.analysis.compare.compare_estimators`, best with ``tune=True``) and its
scenario, in SI units (the CLI's document with degrees is built in :mod:`workbench.shell`):

* level 1, every parametric compensation filter at its (tuned) T: the predicted RMS
  angle error (rad), the share of each noise source in its variance (``c_i²/Σc_j²``), and
  ``F(p)`` discretised by Tustin at the IMU rate ``imu.rate_hz`` as second-order
  sections (``scipy.signal.sosfilt`` rows ``b0 b1 b2 1 a1 a2``: what the estimators run);
* level 2, the cascade's filters at its (tuned) T, T2, T1, discretised at ``gnss.rate_hz``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from workbench.analysis.compare import CompareResult
from workbench.scenario import Scenario

__all__ = ["DesignCard", "Level1Card", "CascadeCard", "design_card", "SOS_CONVENTION"]

#: How the SOS rows of the card read.
SOS_CONVENTION = ("rows [b0, b1, b2, 1, a1, a2] in powers of z^-1 (scipy sosfilt), "
                  "Tustin p -> (2/dt)(1 - z^-1)/(1 + z^-1)")


def shares(contrib: dict) -> dict:
    """``c_i² / Σ c_j²`` of each source (all None if one contribution is unbounded)."""
    if any(v is None for v in contrib.values()):
        return {k: None for k in contrib}
    tot = sum(v * v for v in contrib.values())
    return {k: (v * v / tot if tot > 0 else 0.0) for k, v in contrib.items()}


@dataclass(frozen=True)
class Level1Card:
    """One level-1 compensation filter of the card (SI).

    Attributes
    ----------
    T : float
        Time constant (s).
    tuned : bool
    rms_angle : float or None
        Predicted RMS tilt error (rad); None if unbounded.
    contrib : dict
        Source -> its RMS contribution (rad).
    share : dict
        Source -> its share of the variance (``c_i²/Σc_j²``).
    sos : ndarray, shape (k, 6)
        ``F(z)`` by Tustin at ``rate_hz``.
    rate_hz : float
    """

    T: float
    tuned: bool
    rms_angle: float | None
    contrib: dict
    share: dict
    sos: np.ndarray
    rate_hz: float

    def to_dict(self) -> dict:
        return {"T": self.T, "tuned": self.tuned, "rms_angle_rad": self.rms_angle,
                "contrib_rad": dict(self.contrib), "share": dict(self.share),
                "sos": self.sos.tolist(), "rate_hz": self.rate_hz}


@dataclass(frozen=True)
class CascadeCard:
    """The level-2 cascade of the card (SI).

    Attributes
    ----------
    T, T2, T1 : float
        Time constants of the acceleration, velocity and position filters (s).
    tuned : bool
    rms_x, rms_v : float or None
        Predicted RMS error of ΔX̂ (m) and ΔV̂ (m/s).
    share_x : dict
        Source -> its share of the position error variance.
    filters : dict
        Channel -> the compensation filter's name.
    sos : dict
        Channel (``acceleration``, ``velocity``, ``position``) -> SOS at ``rate_hz``.
    rate_hz : float
    """

    T: float
    T2: float
    T1: float
    tuned: bool
    rms_x: float | None
    rms_v: float | None
    share_x: dict
    filters: dict
    sos: dict
    rate_hz: float

    def to_dict(self) -> dict:
        return {"T": self.T, "T2": self.T2, "T1": self.T1, "tuned": self.tuned,
                "rms_x_m": self.rms_x, "rms_v_mps": self.rms_v, "share_x": dict(self.share_x),
                "filters": dict(self.filters),
                "sos": {k: v.tolist() for k, v in self.sos.items()}, "rate_hz": self.rate_hz}


@dataclass(frozen=True)
class DesignCard:
    """The design card of a scenario (SI: rad, m, m/s, s).

    Attributes
    ----------
    level1 : dict
        Filter name -> :class:`Level1Card`.
    level2 : CascadeCard
    sos_convention : str
    """

    level1: dict
    level2: CascadeCard
    sos_convention: str = SOS_CONVENTION

    def to_dict(self) -> dict:
        """The card as nested dicts in SI (angles in rad)."""
        return {"level1": {n: c.to_dict() for n, c in self.level1.items()},
                "level2": self.level2.to_dict(), "sos_convention": self.sos_convention}

    def table(self):
        """pandas DataFrame of the level-1 filters: ``T``, ``rms_angle_rad`` and the share of
        each source (``share_<source>``), one row per filter."""
        import pandas as pd

        rows = {n: {"T": c.T, "tuned": c.tuned, "rms_angle_rad": c.rms_angle,
                    **{f"share_{k}": v for k, v in c.share.items()}, "rate_hz": c.rate_hz}
                for n, c in self.level1.items()}
        return pd.DataFrame.from_dict(rows, orient="index").rename_axis("filter")


def design_card(compare: CompareResult, scenario: Scenario) -> DesignCard:
    """The design card of a :class:`~workbench.analysis.compare.CompareResult` and its scenario.

    Returns
    -------
    DesignCard
        ``level1``: parametric filter -> :class:`Level1Card`; ``level2``: the cascade
        ``mc`` as a :class:`CascadeCard`.
    """
    from workbench.models import filters
    from workbench.models.discretize import compensation_sos

    f_imu = float(scenario.imu.rate_hz)
    f_gnss = float(scenario.gnss.rate_hz)
    l1 = {}
    for name, row in compare.level1.items():
        if name not in filters.names() or not filters.get(name).parametric or row.T is None:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            sos = compensation_sos(name, float(row.T), 1.0 / f_imu)
        contrib = dict(row.error.contrib)
        l1[name] = Level1Card(T=row.T, tuned=row.tuned, rms_angle=row.error.rms,
                              contrib=contrib, share=shares(contrib), sos=np.asarray(sos),
                              rate_hz=f_imu)
    mc = compare.level2["mc"].entry
    sos2 = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for ch, key in (("acceleration", "T"), ("velocity", "T2"), ("position", "T1")):
            sos2[ch] = np.asarray(compensation_sos(mc["filters"][ch], float(mc[key]),
                                                   1.0 / f_gnss))
    l2 = CascadeCard(T=mc["T"], T2=mc["T2"], T1=mc["T1"], tuned=mc.get("tuned", False),
                     rms_x=mc["rms_x_m"], rms_v=mc["rms_v_mps"],
                     share_x=shares({k: c["x_m"] for k, c in mc["contrib"].items()}),
                     filters=dict(mc["filters"]), sos=sos2, rate_hz=f_gnss)
    return DesignCard(level1=l1, level2=l2)
