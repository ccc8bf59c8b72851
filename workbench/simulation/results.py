"""The Monte Carlo result as an object in SI: RMS arrays per estimator and per run, tables
and figures.

:func:`workbench.simulation.montecarlo.simulate_level1` and
:func:`workbench.simulation.montecarlo_level2.simulate_level2` return nested dicts in SI
units (angles in rad, positions in m, velocities in m/s);
:class:`MonteCarloResult` holds one so that a notebook reads arrays and DataFrames and
draws the paper's figures without handling the nesting.  The CLI's ``simulate``
document (degrees, the keys of ``shared/CLI.md``) is written by the shell
(:mod:`workbench.shell.documents`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["MonteCarloResult", "QUANTITIES"]

#: The scored quantities of each level and their SI keys' suffix: ``rms_<q>_<unit>``.
QUANTITIES = {"level1": {"roll": "rad", "pitch": "rad"},
              "level2": {"x": "m", "v": "mps"}}


def _rows(part: dict | None) -> dict:
    return {} if part is None else {k: v for k, v in part.items() if isinstance(v, dict)}


@dataclass(frozen=True)
class MonteCarloResult:
    """A seeded Monte Carlo run of one level, in SI units.

    Attributes
    ----------
    level : {"level1", "level2"}
    runs : int
        Number of Monte Carlo runs.
    seed : int
        Seed of every random process.
    estimators : dict
        Name -> SI row over the mission's stationary leg: ``rms_roll_rad``,
        ``rms_pitch_rad`` (level 1) or ``rms_x_m``, ``rms_v_mps`` (level 2), the
        per-run arrays ``rms_<q>_<unit>_per_run`` (shape (runs,)), the predictions and
        the χ² checks (``check_*``: ``simulated``, ``predicted``, ``lower``, ``upper`` in
        the same units, ``ratio``, ``n_eff``, ``ok``).
    separation : dict or None
        The frequency-separation check: ``duration_s`` and name -> SI row as above.
    outage : dict or None
        Level 2: the paper's cascade through the longest GNSS outage (``duration_s``,
        ``start_s``, ``threshold_m``, ``estimator``, ``calibrated``/``uncalibrated``:
        ``final_error_m``, ``autonomy_s``, ``autonomy_capped``).
    outages : dict or None
        Level 2: estimator -> outage duration -> the same per variant.
    ideal : bool
        Error-free sensors.
    traces : dict or None
        Time histories (rad, m, m/s) when kept, for :meth:`plot`.
    """

    level: str
    runs: int
    seed: int
    estimators: dict
    separation: dict | None = None
    outage: dict | None = None
    outages: dict | None = None
    ideal: bool = False
    traces: dict | None = field(default=None, repr=False)

    @classmethod
    def from_simulation(cls, level: str, out: dict) -> MonteCarloResult:
        """The result of ``simulate_level1`` / ``simulate_level2`` (their SI dict)."""
        if level not in QUANTITIES:
            raise ValueError(f"level must be 'level1' or 'level2', got {level!r}")
        return cls(level=level, runs=int(out["runs"]), seed=int(out["seed"]),
                   estimators=out["estimators"], separation=out.get("separation"),
                   outage=out.get("outage"), outages=out.get("outages"),
                   ideal=bool(out.get("ideal", False)), traces=out.get("traces"))

    # -- arrays ----------------------------------------------------------------------
    def _key(self, quantity: str) -> str:
        units = QUANTITIES[self.level]
        if quantity not in units:
            raise ValueError(f"no quantity {quantity!r} in {self.level}; choose from "
                             f"{', '.join(units)}")
        return f"rms_{quantity}_{units[quantity]}"

    def names(self, part: str = "estimators") -> list[str]:
        """The estimators of ``part`` (``estimators`` or ``separation``), in order."""
        return list(self.rows(part))

    def rms(self, quantity: str, part: str = "estimators") -> np.ndarray:
        """RMS over every run and scored sample, one per estimator of :meth:`names`
        (``roll``/``pitch`` in rad, ``x`` in m, ``v`` in m/s)."""
        key = self._key(quantity)
        return np.array([r[key] for r in self.rows(part).values()], dtype=float)

    def rms_per_run(self, quantity: str, part: str = "estimators") -> np.ndarray:
        """Each run's RMS, shape (estimators, runs), rows in the order of :meth:`names`."""
        key = self._key(quantity) + "_per_run"
        return np.array([np.asarray(r[key], float) for r in self.rows(part).values()])

    # -- rows, checks, dict, table, figure ---------------------------------------------
    def rows(self, part: str = "estimators") -> dict:
        """The per-estimator SI rows of ``part`` (``estimators``, ``separation``, ``outage``)."""
        parts = {"estimators": self.estimators, "separation": self.separation,
                 "outage": self.outage}
        if parts.get(part) is None:
            have = [k for k, v in parts.items() if v is not None]
            raise ValueError(f"no part {part!r} in this result; choose from {', '.join(have)}")
        return _rows(parts[part])

    def check(self, estimator: str, part: str = "separation") -> bool:
        """True if every χ² check (``check_*``) of ``estimator`` in ``part`` holds."""
        row = self.rows(part)[estimator]
        checks = [v["ok"] for k, v in row.items() if k.startswith("check_") and isinstance(v, dict)]
        if not checks:
            raise ValueError(f"{estimator!r} has no check in {part!r}")
        return all(checks)

    def to_dict(self) -> dict:
        """The result as nested dicts in SI (units named in the keys; per-run arrays as
        lists; traces left out)."""
        def plain(v):
            if isinstance(v, dict):
                return {k: plain(x) for k, x in v.items()}
            return v.tolist() if isinstance(v, np.ndarray) else v

        out = {"level": self.level, "runs": self.runs, "seed": self.seed, "ideal": self.ideal,
               "estimators": plain(self.estimators)}
        for k in ("separation", "outage", "outages"):
            if getattr(self, k) is not None:
                out[k] = plain(getattr(self, k))
        return out

    def table(self, part: str = "estimators"):
        """pandas DataFrame of ``part``: one row per estimator, its scalar SI entries as
        columns (``rms_roll_rad``, ``predicted_rms_roll_rad``, ... or ``rms_x_m``, ...)."""
        import pandas as pd

        rows = {n: {k: v for k, v in r.items()
                    if isinstance(v, (bool, int, float, str, type(None)))}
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
        if self.traces is None:
            raise ValueError("the result has no traces: run the simulation with keep_traces=True")
        return kinds[kind]({"runs": self.runs, "seed": self.seed, "outage": self.outage,
                            "traces": self.traces})
