"""The design card: tuned time constants, predicted error with its shares, discrete filters.

From a ``compare`` document (:func:`workbench.shell.documents.compare_document` of
:func:`workbench.analysis.compare.compare_estimators`, best with ``tune=True``) and its scenario:

* level 1, every parametric compensation filter at its (tuned) T: the predicted RMS
  angle error, the share of each noise source in its variance (``c_i²/Σc_j²``), and
  ``F(p)`` discretised by Tustin at the IMU rate ``imu.rate_hz`` as second-order
  sections (``scipy.signal.sosfilt`` rows ``b0 b1 b2 1 a1 a2``: what the estimators run);
* level 2, the cascade's filters at its (tuned) T, T2, T1, discretised at ``gnss.rate_hz``.
"""

from __future__ import annotations

import math
import warnings

from workbench.scenario import Scenario

__all__ = ["design_card", "card_rows"]


def _shares(contrib: dict) -> dict:
    if any(v is None for v in contrib.values()):
        return {k: None for k in contrib}
    tot = sum(v * v for v in contrib.values())
    return {k: (v * v / tot if tot > 0 else 0.0) for k, v in contrib.items()}


def design_card(compare: dict, scenario: Scenario) -> dict:
    """The design card of a compare document (SI; ``_deg`` named).

    Returns
    -------
    dict
        ``level1``: filter -> ``{T, rms_angle_deg, share, sos, rate_hz}``;
        ``level2``: ``{T, T2, T1, rms_x_m, rms_v_mps, share_x, sos, rate_hz}``.
    """
    from workbench.models import filters
    from workbench.models.discretize import compensation_sos

    f_imu = float(scenario.imu.rate_hz)
    f_gnss = float(scenario.gnss.rate_hz)
    l1 = {}
    for name, e in compare["level1"]["estimators"].items():
        if name not in filters.names() or not filters.get(name).parametric or e["T"] is None:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            sos = compensation_sos(name, float(e["T"]), 1.0 / f_imu)
        l1[name] = {"T": e["T"], "tuned": e.get("tuned", False),
                    "rms_angle_deg": e["rms_angle_deg"], "share": _shares(e["contrib_deg"]),
                    "sos": sos.tolist(), "rate_hz": f_imu}
    mc = compare["level2"]["estimators"]["mc"]
    sos2 = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for ch, key in (("acceleration", "T"), ("velocity", "T2"), ("position", "T1")):
            sos2[ch] = compensation_sos(mc["filters"][ch], float(mc[key]), 1.0 / f_gnss).tolist()
    l2 = {"T": mc["T"], "T2": mc["T2"], "T1": mc["T1"], "tuned": mc.get("tuned", False),
          "rms_x_m": mc["rms_x_m"], "rms_v_mps": mc["rms_v_mps"],
          "share_x": _shares({k: c["x_m"] for k, c in mc["contrib"].items()}),
          "filters": mc["filters"], "sos": sos2, "rate_hz": f_gnss}
    return {"level1": l1, "level2": l2,
            "sos_convention": "rows [b0, b1, b2, 1, a1, a2] in powers of z^-1 (scipy sosfilt), "
                              "Tustin p -> (2/dt)(1 - z^-1)/(1 + z^-1)"}


def card_rows(card: dict) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the level-1 design card as text (for terminals and reports)."""
    def pct(x):
        return "—" if x is None else f"{100 * x:.0f}%"

    def g(x, spec=".4g"):
        return "unbounded" if x is None or (isinstance(x, float) and not math.isfinite(x)) \
            else format(x, spec)

    head = ["filter", "T s", "RMS deg", "gyro noise", "bias drift", "AV noise", "turn-on bias",
            f"F(z) at {card['level1'][next(iter(card['level1']))]['rate_hz']:g} Hz (SOS b | a)"
            if card["level1"] else "F(z)"]
    rows = []
    for n, e in card["level1"].items():
        s = e["share"]
        secs = "; ".join(" ".join(f"{v:.6g}" for v in r[:3]) + " | " +
                         " ".join(f"{v:.6g}" for v in r[4:]) for r in e["sos"])
        rows.append([n, g(e["T"]), g(e["rms_angle_deg"]), pct(s.get("gyro_noise")),
                     pct(s.get("gyro_bias_drift")), pct(s.get("accel_noise")),
                     pct(s.get("gyro_turn_on_bias")), secs])
    return head, rows
