"""The CLI's JSON documents built from the library's result objects (degrees live here).

The library returns results in SI units (:mod:`workbench.analysis`); the
documents of ``shared/CLI.md`` show level-1 angles in degrees (``_deg`` keys).
"""

from __future__ import annotations

from workbench.analysis.compare import CompareResult, Level1Row
from workbench.models.errormodels import DEG

__all__ = ["to_deg", "level1_row_document", "compare_document"]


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
