"""One verdict per claim of the paper: judged at the tuned design, shown at the scenario's design.

Each row of :func:`claim_rows` states the tolerance rule, the ratios at the
tuned design (which decide the verdict) and the same ratios at the scenario's
design (shown only), so a claim has one verdict whatever ``--tune`` says.

* ``level1_not_worse_than_kf``: RMS angle error of filter (1) ``paper3`` over that
  of ``kf2``, the steady-state KF designed from the scenario's noise; confirmed
  iff ratio ≤ 1 + tol.  Tuned design: paper3 at the T minimising its own error.
* ``reduced_gains_from_riccati``: reading (a) of the reduced filter (K11, K22,
  K31) over ``kf_full`` in x and v; confirmed iff both ≤ 1 + tol (it has no
  time constant: tuned = scenario design).  With Gauss–Markov GNSS errors the two
  R_x readings are shown: designed from the receiver's white part (the verdict) and
  from the total error taken as white (``total_R_x``).
* ``cascade_not_inferior_and_filters_gnss_better``: cascade ``mc`` over
  ``kf_full``; confirmed iff both RMS ratios ≤ 1 + tol and the GNSS-noise part is
  below the KF's (ratio < 1) in x or v.  Tuned design: T, T2, T1 minimising J.

``tol`` is :data:`workbench.analysis.compare.NOT_INFERIOR_TOL` (5 %).

A claim judged on a real recording needs data that can support it
(:func:`recording_support`): at least :data:`MIN_SETTLED_FLIGHT_S` of settled,
airborne flight with GNSS and no crash; elsewhere the row says "not judged" and why.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from workbench.analysis import riccati, tuning
from workbench.analysis.covariance import error_budget, estimator_from_tf, level1_error_rms
from workbench.models import errormodels
from workbench.scenario import Scenario

__all__ = ["ClaimRow", "claim_rows", "kf2_rms_rad", "RecordingSupport", "recording_support",
           "MIN_SETTLED_FLIGHT_S", "SETTLE_S", "GNSS_GAP_S"]

#: Least settled, airborne flight with GNSS (s) on which a real-recording claim is judged:
#: a few minutes, many times the level-2 filters' time constants (tens of seconds).
MIN_SETTLED_FLIGHT_S = 180.0
#: Time (s) after the first airborne sample before the flight counts as settled (the
#: take-off or launch transient and the filters' start-up).
SETTLE_S = 30.0
#: A sample has GNSS when a fix lies within this time (s) of it.
GNSS_GAP_S = 1.0


@dataclass(frozen=True)
class ClaimRow:
    """One claim, one verdict (ratios dimensionless).

    Attributes
    ----------
    claim : str
        Key of the claim (module docstring).
    statement : str
    tolerance_rule : str
    judged_at : str
        Which design decides the verdict.
    tuned, scenario : dict
        Ratios at the tuned design and at the scenario's design.
    holds : bool
    verdict : str
    """

    claim: str
    statement: str
    tolerance_rule: str
    judged_at: str
    tuned: dict
    scenario: dict
    holds: bool
    verdict: str

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class RecordingSupport:
    """Whether a recording can support a real-recording claim.

    Attributes
    ----------
    judged : bool
    reason : str
        Why not (or what was found).
    settled_flight_s : float
        Settled, airborne time with GNSS (s).
    """

    judged: bool
    reason: str
    settled_flight_s: float


def recording_support(time: np.ndarray, airborne: np.ndarray, gnss_time: np.ndarray | None,
                      crashed: bool, min_flight_s: float = MIN_SETTLED_FLIGHT_S,
                      settle_s: float = SETTLE_S) -> RecordingSupport:
    """Settled, airborne flight with GNSS in a recording, and whether it supports a claim.

    Parameters
    ----------
    time : ndarray, shape (n,)
        IMU sample times (s), increasing.
    airborne : ndarray of bool, shape (n,)
        Samples in flight (the reader's flying phase and scoring mask).
    gnss_time : ndarray, shape (m,) or None
        GNSS epochs (s).
    crashed : bool
        The recording ends in an impact.
    min_flight_s, settle_s : float
        Least settled flight (s) and the settling time after the first airborne sample (s).

    Returns
    -------
    RecordingSupport
        Settled = airborne, at least ``settle_s`` after the first airborne sample, and
        within :data:`GNSS_GAP_S` of a GNSS fix; judged iff no crash and at least
        ``min_flight_s`` of it.
    """
    t = np.asarray(time, float)
    air = np.asarray(airborne, bool)
    if t.shape != air.shape or t.size < 2:
        raise ValueError(f"time {t.shape} and airborne {air.shape} must be the same length >= 2")
    dt = float(np.median(np.diff(t)))
    if gnss_time is None or np.size(gnss_time) == 0:
        return RecordingSupport(False, "no GNSS", 0.0)
    if not air.any():
        return RecordingSupport(False, "never airborne", 0.0)
    tg = np.sort(np.asarray(gnss_time, float))
    i = np.clip(np.searchsorted(tg, t), 1, tg.size - 1)
    near = np.minimum(np.abs(t - tg[i - 1]), np.abs(t - tg[i])) <= GNSS_GAP_S
    settled = air & near & (t >= t[np.argmax(air)] + settle_s)
    flight = float(settled.sum() * dt)
    total = float(t[-1] - t[0] + dt)
    what = (f"{flight:.0f} s of settled airborne flight with GNSS in a {total:.0f} s recording"
            + (", ending in a crash" if crashed else ""))
    if crashed:
        return RecordingSupport(False, what + ": a crash", flight)
    if flight < min_flight_s:
        return RecordingSupport(False, f"{what}: under the {min_flight_s:.0f} s needed", flight)
    return RecordingSupport(True, what, flight)


def kf2_rms_rad(noise: errormodels.Level1Noise) -> float | None:
    """RMS angle error (rad) of the level-1 KF designed from ``noise``, against ``noise``.

    ``F = (k1 p + k2)/(p² + k1 p + k2)`` has astatism 2, so a turn-on bias leaves
    no steady error; the variance is the Lyapunov budget of the truth.
    """
    k1, k2 = riccati.level1_kf_coefficients(noise)
    v = error_budget(errormodels.level1_truth(noise),
                     estimator_from_tf([k1, k2], [1.0, k1, k2])).variance("angle")
    return float(math.sqrt(v)) if np.isfinite(v) else None


def _ratio(a, b):
    return None if a is None or b is None or b == 0 else float(a / b)


def _fmt(x) -> str:
    return "unbounded" if x is None else f"{x:.3g}"


def claim_rows(scenario: Scenario, level2_estimators: dict, mc_scenario: dict, mc_tuned: dict,
               tol: float) -> list[ClaimRow]:
    """The verdict rows (module docstring).

    Parameters
    ----------
    scenario : Scenario
    level2_estimators : dict
        ``compare``'s level-2 entries (``kf_full``, ``kf_reduced_a``).
    mc_scenario, mc_tuned : dict
        The cascade's entries at the scenario's and at the tuned time constants.
    tol : float
        Relative excess still read as "not inferior".
    """
    noise = errormodels.noise_model(scenario).level1
    kf = kf2_rms_rad(noise)
    T0 = float(scenario.level1.T)
    t = tuning.tune_filter_T("paper3", noise)
    r_sc = _ratio(level1_error_rms("paper3", T0, noise).rms, kf)
    r_tu = _ratio(t.rms, kf)
    ok1 = r_tu is not None and r_tu <= 1 + tol
    rows = [ClaimRow(
        "level1_not_worse_than_kf",
        "filter (1) gives accuracy not even worse than optimal Kalman filtration",
        f"confirmed iff RMS(paper3)/RMS(kf2) <= 1 + {tol:g}",
        f"paper3 at its tuned T = {t.T:.3g} s",
        {"rms_ratio": r_tu, "T": t.T}, {"rms_ratio": r_sc, "T": T0}, ok1,
        ("confirmed" if ok1 else "not confirmed") + f": ratio {_fmt(r_tu)} at the tuned T "
        f"({_fmt(r_sc)} at the scenario's T = {T0:g} s)")]
    full = level2_estimators["kf_full"]
    ra = level2_estimators["kf_reduced_a"]
    rx, rv = _ratio(ra["rms_x_m"], full["rms_x_m"]), _ratio(ra["rms_v_mps"], full["rms_v_mps"])
    ok2 = all(x is not None and x <= 1 + tol for x in (rx, rv))
    d = {"rms_x_ratio": rx, "rms_v_ratio": rv, "R_x_reading": "white part"}
    other = ""
    tot = level2_estimators.get("kf_reduced_a_total")
    if tot is not None:
        tx = _ratio(tot["rms_x_m"], full["rms_x_m"])
        tv = _ratio(tot["rms_v_mps"], full["rms_v_mps"])
        d["total_R_x"] = {"rms_x_ratio": tx, "rms_v_ratio": tv}
        other = (f"; designed from the total GNSS error taken as white (kf_reduced_a_total, "
                 f"shown only) x {_fmt(tx)}x, v {_fmt(tv)}x")
    rows.append(ClaimRow(
        "reduced_gains_from_riccati",
        "the reduced filter's coefficients can be obtained from steady-state Riccati equations",
        f"confirmed iff reading (a) / kf_full <= 1 + {tol:g} in x and in v",
        "reading (a): K11, K22, K31 of the full gain designed with R_x, R_v of the receiver's "
        "white part (no time constant to tune)",
        d, d, ok2, ("confirmed" if ok2 else "not confirmed") + f": x {_fmt(rx)}x, v {_fmt(rv)}x"
        + (" (R_x of the white part, which the verdict uses" + other + ")" if other else "")))

    def ratios(mc):
        return {"rms_x_ratio": _ratio(mc["rms_x_m"], full["rms_x_m"]),
                "rms_v_ratio": _ratio(mc["rms_v_mps"], full["rms_v_mps"]),
                "gnss_noise_x_ratio": _ratio(mc["gnss_noise"]["x_m"], full["gnss_noise"]["x_m"]),
                "gnss_noise_v_ratio": _ratio(mc["gnss_noise"]["v_mps"],
                                             full["gnss_noise"]["v_mps"]),
                "T": mc["T"], "T2": mc["T2"], "T1": mc["T1"]}

    tu, sc = ratios(mc_tuned), ratios(mc_scenario)
    acc = all(tu[k] is not None and tu[k] <= 1 + tol for k in ("rms_x_ratio", "rms_v_ratio"))
    gn = any(tu[k] is not None and tu[k] < 1 for k in ("gnss_noise_x_ratio", "gnss_noise_v_ratio"))
    ok3 = acc and gn
    rows.append(ClaimRow(
        "cascade_not_inferior_and_filters_gnss_better",
        "the compensation scheme is not inferior to optimal Kalman filtering in accuracy and "
        "even exceeds it in filtering the SNS noise",
        f"confirmed iff mc/kf_full <= 1 + {tol:g} in x and v and the GNSS-noise part "
        "mc/kf_full < 1 in x or v",
        "mc at the T, T2, T1 minimising J", tu, sc, ok3,
        ("confirmed" if ok3 else "not confirmed")
        + f": x {_fmt(tu['rms_x_ratio'])}x, v {_fmt(tu['rms_v_ratio'])}x, GNSS part "
        f"{_fmt(tu['gnss_noise_x_ratio'])}x, {_fmt(tu['gnss_noise_v_ratio'])}x at the tuned T "
        f"(x {_fmt(sc['rms_x_ratio'])}x, v {_fmt(sc['rms_v_ratio'])}x at the scenario's T)"))
    return rows
