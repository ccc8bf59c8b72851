"""The Monte Carlo result as an object: the ``simulate`` document with tables and figures.

:func:`workbench.simulation.montecarlo.simulate_level1` and
:func:`workbench.simulation.montecarlo_level2.simulate_level2`
return JSON-ready documents (the keys of ``shared/CLI.md``);
:class:`MonteCarloResult` wraps one so that a notebook reads rows as
DataFrames and draws the paper's figures without handling the nesting.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["MonteCarloResult"]


@dataclass(frozen=True)
class MonteCarloResult:
    """A seeded Monte Carlo run of one level.

    Attributes
    ----------
    level : {"level1", "level2"}
    runs : int
        Number of Monte Carlo runs.
    seed : int
        Seed of every random process.
    document : dict
        The ``simulate`` document (``estimators``, ``separation``, and for level 2
        ``outage``; traces when kept).
    """

    level: str
    runs: int
    seed: int
    document: dict

    def to_dict(self) -> dict:
        """The ``simulate`` document (keys of ``shared/CLI.md``), with ``level``."""
        return {**self.document, "level": self.level}

    def rows(self, part: str = "estimators") -> dict:
        """The per-estimator entries of ``part`` (``estimators``, ``separation``, ``outage``)."""
        if part not in self.document:
            parts = [k for k, v in self.document.items() if isinstance(v, dict)]
            raise ValueError(f"no part {part!r} in this result; choose from {', '.join(parts)}")
        return {k: v for k, v in self.document[part].items() if isinstance(v, dict)}

    def check(self, estimator: str, part: str = "separation") -> bool:
        """True if every χ² check (``check_*``) of ``estimator`` in ``part`` holds."""
        row = self.rows(part)[estimator]
        checks = [v["ok"] for k, v in row.items() if k.startswith("check_") and isinstance(v, dict)]
        if not checks:
            raise ValueError(f"{estimator!r} has no check in {part!r}")
        return all(checks)

    def table(self, part: str = "estimators"):
        """pandas DataFrame of ``part``: one row per estimator, its scalar entries as columns."""
        import pandas as pd

        rows = {n: {k: v for k, v in r.items() if isinstance(v, (int, float, str, type(None)))}
                for n, r in self.rows(part).items()}
        return pd.DataFrame.from_dict(rows, orient="index").rename_axis("estimator")

    def plot(self, kind: str | None = None):
        """The paper's figure of this level (a matplotlib Figure, not shown); needs kept traces.

        Parameters
        ----------
        kind : str, optional
            Level 1: ``"estimates"`` (Fig. 2, default), ``"calibration"`` (Fig. 3) or
            ``"mission"`` (the mission prediction's band over the Monte Carlo);
            level 2: ``"estimates"`` (Fig. 5, default) or ``"autonomy"``.
        """
        from workbench.simulation import figures

        kinds = {"level1": {"estimates": figures.fig2_level1,
                            "calibration": figures.fig3_calibration,
                            "mission": figures.mission_prediction_figure},
                 "level2": {"estimates": figures.fig5_level2,
                            "autonomy": figures.autonomy_figure}}[self.level]
        kind = kind or "estimates"
        if kind not in kinds:
            raise ValueError(f"unknown figure {kind!r} for {self.level}; choose from "
                             f"{', '.join(kinds)}")
        return kinds[kind](self.document)
