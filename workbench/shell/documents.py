"""The CLI's JSON documents built from the library's result objects (degrees live here).

The library returns results in SI units (:mod:`workbench.analysis`,
:mod:`workbench.simulation.results`, :mod:`workbench.evaluation.design_card`); the
documents of ``shared/CLI.md`` show level-1 angles in degrees (``_deg`` keys).
"""

from __future__ import annotations

import math
import re

import numpy as np

from workbench.analysis.compare import CompareResult, Level1Row
from workbench.evaluation.design_card import DesignCard, shares
from workbench.models.errormodels import DEG
from workbench.simulation.results import MonteCarloResult

__all__ = ["to_deg", "level1_row_document", "compare_document", "design_card_document",
           "card_rows", "simulate_document"]


def to_deg(x: float | None) -> float | None:
    """Radians to degrees (``None`` for an unbounded value stays ``None``)."""
    return None if x is None else x / DEG


def level1_row_document(row: Level1Row) -> dict:
    """One entry of ``level1.estimators``: ``rms_angle_deg``, ``T``, ``contrib_deg``, ..."""
    return {
        "rms_angle_deg": to_deg(row.error.rms),
        "T": row.T,
        "contrib_deg": {k: to_deg(v) for k, v in row.error.contrib.items()},
        "astatism_order": row.astatism_order,
        "rms_angle_deg_random_walk_bias": to_deg(row.rms_random_walk_bias),
        "tuned": row.tuned,
        "T_at_search_bound": row.T_at_search_bound,
    }


def compare_document(result: CompareResult) -> dict:
    """The ``workbench compare`` document (keys of ``shared/CLI.md`` plus extras)."""
    doc = result.to_dict()
    doc["level1"]["estimators"] = {n: level1_row_document(r) for n, r in result.level1.items()}
    return doc


def design_card_document(card: DesignCard) -> dict:
    """The ``design_card`` of ``compare --json``: level-1 ``rms_angle_deg``, the rest SI.

    The level-1 shares are taken of the contributions in degrees, as the document always
    had them: the same numbers as :attr:`Level1Card.share` to the last bit or two, and
    the same bytes as before the card was computed in SI.
    """
    l1 = {n: {"T": c.T, "tuned": c.tuned, "rms_angle_deg": to_deg(c.rms_angle),
              "share": shares({k: to_deg(v) for k, v in c.contrib.items()}),
              "sos": c.sos.tolist(), "rate_hz": c.rate_hz}
          for n, c in card.level1.items()}
    c2 = card.level2
    l2 = {"T": c2.T, "T2": c2.T2, "T1": c2.T1, "tuned": c2.tuned,
          "rms_x_m": c2.rms_x, "rms_v_mps": c2.rms_v, "share_x": dict(c2.share_x),
          "filters": dict(c2.filters), "sos": {k: v.tolist() for k, v in c2.sos.items()},
          "rate_hz": c2.rate_hz}
    return {"level1": l1, "level2": l2, "sos_convention": card.sos_convention}


def card_rows(card: dict) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the level-1 design card (:func:`design_card_document`) as text
    (for terminals and reports)."""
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


_RAD = re.compile(r"_rad(?=_|$)")


def _deg(v):
    if isinstance(v, dict):
        return {k: _deg(x) for k, x in v.items()}
    return None if v is None else float(np.degrees(v))


def _simulate_row(row: dict) -> dict:
    """One row of ``simulate``: ``*_rad*`` entries in degrees as ``*_deg*``, per-run arrays
    left out; the χ² checks (``check_*``) stay as the library gives them."""
    out = {}
    for k, v in row.items():
        if k.endswith("_per_run"):
            continue
        if _RAD.search(k):
            out[_RAD.sub("_deg", k)] = _deg(v)
        else:
            out[k] = v
    return out


def _simulate_part(part: dict) -> dict:
    return {k: (_simulate_row(v) if isinstance(v, dict) else v) for k, v in part.items()}


def simulate_document(result: MonteCarloResult, traces: bool = False) -> dict:
    """The ``workbench simulate --json`` document of a :class:`MonteCarloResult`
    (keys of ``shared/CLI.md``: level-1 angles in degrees), with ``level``; with
    ``traces`` the kept time histories (SI) as ``traces`` for the figures."""
    doc = {"runs": result.runs, "seed": result.seed, "ideal": result.ideal,
           "estimators": {n: _simulate_row(r) for n, r in result.estimators.items()}}
    if result.separation is not None:
        doc["separation"] = _simulate_part(result.separation)
    if result.outage is not None:
        doc["outage"] = result.outage
    if result.outages is not None:
        doc["outages"] = result.outages
    if traces and result.traces is not None:
        doc["traces"] = result.traces
    doc["level"] = result.level
    return doc
