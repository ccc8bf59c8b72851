"""The ``compare`` result: analytic steady-state error of every estimator on one noise model.

Every estimator is designed from the noise of the scenario passed in, at each
call: ``kf2`` and the level-2 Kalman filters are never taken from the shipped
scenario.  The result is a :class:`CompareResult` in SI units (radians);
the CLI's document with degrees is built in :mod:`workbench.shell`.

Level 1: every registered compensation filter (and ``kf2``) against the
single-axis truth of :func:`workbench.models.errormodels.level1_truth`, with the
gyro drift of the scenario's ``level1.bias_model``; each result also says
whether the error would stay bounded under a random-walk drift.

Level 2: :mod:`workbench.analysis.level2_compare` — the optimal filter for the
scenario (``kf_full``, augmented with the Gauss–Markov GNSS states when the
scenario has them, with ``kf_unaugmented`` beside it), every reading of the
paper's reduced filter and the compensation cascade ``mc``, against the
scenario's truth, each with its continuous and exact discrete (GNSS-rate)
covariance and the ``cost`` its parameters minimise.  ``claims`` holds one
verdict per claim of the paper (:mod:`workbench.analysis.claims`).

``paper_claim`` checks the paper's level-2 statement, "the compensation scheme
is not inferior to optimal Kalman filtering in accuracy and even exceeds it in
filtering the SNS noise", with the *tuned* cascade: ratios of total RMS and of
the GNSS-noise part (the RMS of the ζx and ζv contributions together) of the
cascade to those of the full and reduced KF.  "Not inferior" is read as a
total-RMS ratio ≤ 1 + ``NOT_INFERIOR_TOL`` in both position and velocity;
"exceeds in filtering the SNS noise" as a GNSS-noise ratio < 1.  The ratios are those
of the cascade's own cost (continuous time, ``J``); the same ratios as both filters run
at the GNSS rate are beside them (``*_ratio_discrete``), the cost ``kf_reduced_optimal``
was chosen by.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from workbench.analysis import claims, designs, level2_compare, tuning
from workbench.analysis.covariance import AngleErrorRMS, level1_error_rms
from workbench.analysis.exact import astatism_order
from workbench.models import errormodels
from workbench.models.filters import FilterLike
from workbench.models.level2 import CascadeSettings
from workbench.core.validate import positive
from workbench.scenario import ScenarioLike, as_scenario

__all__ = ["CompareResult", "Level1Row", "Level2Row", "compare_estimators",
           "paper_claim_level1", "paper_claim_level2", "NOT_INFERIOR_TOL",
           "REDUCED_VARIANT", "COST"]

#: Relative excess of RMS error still read as "not inferior" (5 %).
NOT_INFERIOR_TOL = 0.05

REDUCED_VARIANT = (
    "a: K1 = K11, K2 = K22, K3 = K31 of the full steady-state gain, because the paper says "
    "its coefficients 'can be obtained as constants from steady-state Riccati equations'; "
    "variant b with the discrete cost (gains minimising J_d, the reduced filter's own error "
    "as the discrete filter at the GNSS rate against kf_discrete) is kf_reduced_optimal "
    "(riccati's gain_reduced_optimal is variant b with the continuous cost J); "
    "kf_reduced_a/c/d are the other readings")

#: The cost the level-2 cascade is tuned for (continuous time, against the scenario's truth).
COST = level2_compare.COST_J


@dataclass(frozen=True)
class Level1Row:
    """One level-1 estimator in :class:`CompareResult` (SI: rad, s).

    Attributes
    ----------
    name : str
    T : float or None
        Time constant used (s); None for non-parametric filters (``kf2``).
    error : AngleErrorRMS
        RMS angle error (rad) with the scenario's gyro drift, per source.
    rms_random_walk_bias : float or None
        RMS angle error (rad) had the drift been a random walk (None: unbounded).
    astatism_order : int
    tuned : bool
        ``T`` was chosen to minimise the error.
    T_at_search_bound : bool
    """

    name: str
    T: float | None
    error: AngleErrorRMS
    rms_random_walk_bias: float | None
    astatism_order: int
    tuned: bool
    T_at_search_bound: bool

    @property
    def rms(self) -> float | None:
        """Total RMS angle error (rad)."""
        return self.error.rms

    def to_dict(self) -> dict:
        """SI entry: ``rms_angle_rad``, ``T``, ``contrib_rad``, ``astatism_order``, ..."""
        return {"rms_angle_rad": self.error.rms, "T": self.T,
                "contrib_rad": dict(self.error.contrib), "astatism_order": self.astatism_order,
                "rms_angle_rad_random_walk_bias": self.rms_random_walk_bias,
                "tuned": self.tuned, "T_at_search_bound": self.T_at_search_bound}


@dataclass(frozen=True)
class Level2Row:
    """One level-2 estimator in :class:`CompareResult`: its analysis as an SI dict.

    ``entry`` holds ``rms_x_m``, ``rms_v_mps``, ``contrib``, ``gnss_noise``,
    ``cost_J`` (continuous time), ``rms_x_m_discrete``, ``rms_v_mps_discrete``,
    ``cost_J_discrete`` (the filter as it runs at the GNSS rate), ``cost`` (what its
    parameters minimise) and its design facts (gains, time constants).
    """

    name: str
    entry: dict

    @property
    def rms_x(self) -> float | None:
        """RMS error of ΔX̂ (m), continuous-time analysis; None if unbounded."""
        return self.entry["rms_x_m"]

    @property
    def rms_v(self) -> float | None:
        """RMS error of ΔV̂ (m/s), continuous-time analysis; None if unbounded."""
        return self.entry["rms_v_mps"]

    @property
    def cost_J(self) -> float | None:
        """``J = σ_x²/P*_xx + σ_v²/P*_vv`` against the optimal filter's ``P*``."""
        return self.entry["cost_J"]

    @property
    def gnss_noise(self) -> dict:
        """``{"x_m", "v_mps"}``: RMS of the GNSS sources together."""
        return self.entry["gnss_noise"]

    def to_dict(self) -> dict:
        return dict(self.entry)


@dataclass(frozen=True)
class CompareResult:
    """The ``compare`` result: analytic steady-state errors of both levels (SI).

    Attributes
    ----------
    tuned : bool
    noise : NoiseModel
        The scenario's noise intensities every estimator was designed from.
    level1 : dict
        name -> :class:`Level1Row`.
    level1_claim : dict
        :func:`paper_claim_level1`.
    level2 : dict
        name -> :class:`Level2Row`.
    level2_claim : dict
        :func:`paper_claim_level2` (always with the tuned cascade).
    claims : list of ClaimRow
        One verdict per claim, judged at the tuned design, shown at the scenario's.
    gnss_errors : dict
        The scenario's GNSS error model (white and Gauss–Markov parts, SI).
    """

    tuned: bool
    noise: errormodels.NoiseModel
    level1: dict
    level1_claim: dict
    level2: dict
    level2_claim: dict
    claims: list = field(default_factory=list)
    gnss_errors: dict = field(default_factory=dict)
    reduced_variant: str = REDUCED_VARIANT
    cost: str = COST
    cost_discrete: str = level2_compare.COST_J_DISCRETE

    def to_dict(self) -> dict:
        """The whole result as nested dicts in SI (angles in rad)."""
        return {
            "claims": [c.to_dict() for c in self.claims],
            "tuned": self.tuned,
            "noise": self.noise.as_dict(),
            "level1": {"bias_model": self.noise.level1.bias_model,
                       "estimators": {n: r.to_dict() for n, r in self.level1.items()},
                       "paper_claim": self.level1_claim},
            "level2": {"estimators": {n: r.to_dict() for n, r in self.level2.items()},
                       "reduced_variant": self.reduced_variant,
                       "gnss_errors": self.gnss_errors,
                       "cost": self.cost,
                       "cost_discrete": self.cost_discrete,
                       "paper_claim": self.level2_claim},
        }

    def table(self, level: int = 2):
        """pandas DataFrame of one level: level 1 in rad (total, per source), level 2 in m, m/s."""
        import pandas as pd

        if level == 1:
            rows = {n: {"T": r.T, "rms_rad": r.rms,
                        **{f"{k}_rad": v for k, v in r.error.contrib.items()},
                        "rms_rad_random_walk_bias": r.rms_random_walk_bias}
                    for n, r in self.level1.items()}
        elif level == 2:
            rows = {n: {"rms_x_m": r.rms_x, "rms_v_mps": r.rms_v,
                        "gnss_noise_x_m": r.gnss_noise["x_m"],
                        "gnss_noise_v_mps": r.gnss_noise["v_mps"], "cost_J": r.cost_J,
                        "rms_x_m_discrete": r.entry.get("rms_x_m_discrete"),
                        "rms_v_mps_discrete": r.entry.get("rms_v_mps_discrete"),
                        "cost": r.entry.get("cost")}
                    for n, r in self.level2.items()}
        else:
            raise ValueError(f"level must be 1 or 2, got {level!r}")
        return pd.DataFrame.from_dict(rows, orient="index").rename_axis("estimator")

    def plot(self):
        """Bar charts of the RMS errors of both levels (a matplotlib Figure, not shown)."""
        import math

        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 3, figsize=(11.0, 3.6))
        l1 = {n: r.rms for n, r in self.level1.items() if r.rms is not None}
        axes[0].bar(list(l1), [math.degrees(v) for v in l1.values()])
        axes[0].set_ylabel("RMS angle error (deg)")
        axes[0].set_title("level 1")
        l2 = self.level2
        for ax, key, unit in ((axes[1], "x", "m"), (axes[2], "v", "m/s")):
            vals = {n: getattr(r, f"rms_{key}") for n, r in l2.items()}
            vals = {n: v for n, v in vals.items() if v is not None}
            ax.bar(list(vals), list(vals.values()))
            ax.set_ylabel(f"RMS {key} error ({unit})")
            ax.set_title(f"level 2, {'position' if key == 'x' else 'velocity'}")
        for ax in axes:
            ax.tick_params(axis="x", labelrotation=45)
            ax.grid(True, axis="y", alpha=0.3)
        fig.tight_layout()
        return fig


def _level1(T0: float, noise: errormodels.Level1Noise, tune: bool,
            estimators: list[FilterLike] | None) -> dict:
    rw = dataclasses.replace(noise, bias_model="random_walk")
    out: dict = {}
    for name, spec in designs.level1_filters(noise, estimators).items():
        T = T0 if spec.parametric else None
        at_bound = False
        if tune and spec.parametric:
            t = tuning.tune_filter_T(spec, noise)
            T, at_bound = (t.T if t.T is not None else T0), t.at_bound
        out[name] = Level1Row(
            name=name, T=T, error=level1_error_rms(spec, T, noise),
            rms_random_walk_bias=level1_error_rms(spec, T, rw).rms,
            astatism_order=astatism_order(spec), tuned=bool(tune and spec.parametric),
            T_at_search_bound=at_bound)
    return out


def paper_claim_level2(est: dict) -> dict:
    """Ratios and verdict of the paper's level-2 claim from the ``level2.estimators`` dicts."""
    mc = est["mc"]

    def ratio(a, b):
        return None if a is None or b is None or b == 0 else a / b

    out: dict = {"statement": "the compensation scheme is not inferior to optimal Kalman "
                              "filtering in accuracy and even exceeds it in filtering the SNS "
                              "noise",
                 "not_inferior_tolerance": NOT_INFERIOR_TOL,
                 "cascade_time_constants": {k: mc.get(k) for k in ("T", "T2", "T1")}}
    verdicts = []
    for ref in ("kf_full", "kf_reduced", "kf_reduced_optimal"):
        r = est[ref]
        d = {
            "cost": "J: continuous-time RMS of both (the cascade's tuning cost)",
            "rms_x_ratio": ratio(mc["rms_x_m"], r["rms_x_m"]),
            "rms_v_ratio": ratio(mc["rms_v_mps"], r["rms_v_mps"]),
            "gnss_noise_x_ratio": ratio(mc["gnss_noise"]["x_m"], r["gnss_noise"]["x_m"]),
            "gnss_noise_v_ratio": ratio(mc["gnss_noise"]["v_mps"], r["gnss_noise"]["v_mps"]),
            # both as they run at the GNSS rate: the cost the reference may have been chosen by
            "rms_x_ratio_discrete": ratio(mc.get("rms_x_m_discrete"), r.get("rms_x_m_discrete")),
            "rms_v_ratio_discrete": ratio(mc.get("rms_v_mps_discrete"),
                                          r.get("rms_v_mps_discrete")),
        }
        acc = [d["rms_x_ratio"], d["rms_v_ratio"]]
        gn = [d["gnss_noise_x_ratio"], d["gnss_noise_v_ratio"]]
        d["not_inferior_in_accuracy"] = all(x is not None and x <= 1 + NOT_INFERIOR_TOL
                                            for x in acc)
        d["exceeds_in_gnss_noise_filtering"] = {
            "x": gn[0] is not None and gn[0] < 1, "v": gn[1] is not None and gn[1] < 1}
        out[f"vs_{ref}"] = d
        fmt = lambda x: "unbounded" if x is None else f"{x:.3g}"  # noqa: E731
        verdicts.append(
            f"vs {ref}: RMS ratio x {fmt(acc[0])}, v {fmt(acc[1])} -> "
            f"{'not inferior' if d['not_inferior_in_accuracy'] else 'inferior'}; "
            f"GNSS-noise ratio x {fmt(gn[0])}, v {fmt(gn[1])} -> "
            + ("filters GNSS noise better in " + " and ".join(
                k for k, v in d["exceeds_in_gnss_noise_filtering"].items() if v)
               if any(d["exceeds_in_gnss_noise_filtering"].values())
               else "does not filter GNSS noise better"))
    full = out["vs_kf_full"]
    claim_holds = full["not_inferior_in_accuracy"] and any(
        full["exceeds_in_gnss_noise_filtering"].values())
    out["claim_holds_vs_full_kf"] = claim_holds
    out["verdict"] = ("confirmed against the full KF" if claim_holds else
                      "not confirmed against the full KF") + ". " + "; ".join(verdicts)
    return out


def paper_claim_level1(est: dict) -> dict:
    """Level 1: RMS ratio of the paper's filter (1) to the steady-state KF ``kf2``.

    The paper: filter (1) gives accuracy "not even worse than the scheme of
    optimal Kalman filtration"; read as ratio ≤ 1 + ``NOT_INFERIOR_TOL``.

    Parameters
    ----------
    est : dict
        name -> :class:`Level1Row`, with ``paper3`` and ``kf2``.
    """
    a, b = est["paper3"].rms, est["kf2"].rms
    ratio = None if a is None or b is None else a / b
    ok = ratio is not None and ratio <= 1 + NOT_INFERIOR_TOL
    T = est["paper3"].T
    return {"rms_ratio_paper3_to_kf2": ratio, "paper3_T": T, "not_inferior": ok,
            "verdict": ("unbounded error" if ratio is None else
                        f"paper3 at T = {T:.3g} s has {ratio:.3g} x the RMS angle error of kf2: "
                        + ("not inferior" if ok else "inferior")
                        + f" (tolerance {NOT_INFERIOR_TOL:.0%})")}


def compare_estimators(scenario: ScenarioLike, tune: bool = False,
                       level1: list[FilterLike] | None = None) -> CompareResult:
    """Analytic steady-state error of every estimator of both levels on one scenario.

    Parameters
    ----------
    scenario : Scenario, dict, path or None
        From :func:`workbench.scenario.load_scenario` (anything
        :func:`workbench.scenario.as_scenario` takes); every estimator is designed from it.
    tune : bool
        Choose each estimator's time constants to minimise its analytic error
        (level 1: total angle variance; level 2: the normalised cost ``J``).
        The ``level2_claim`` always uses the tuned cascade; ``claims`` holds one
        verdict per claim, judged at the tuned design and shown at the
        scenario's, whatever ``tune`` is.
    level1 : list, optional
        Level-1 filters (names, specs or TFs); default every registered filter and ``kf2``.

    Returns
    -------
    CompareResult
    """
    scenario = as_scenario(scenario)
    noise = errormodels.noise_model(scenario)
    est, tuned = level2_compare.level2_estimators(scenario, tune)
    claim_est = dict(est)
    if not tune:
        claim_est["mc"] = level2_compare.mc_entry(scenario, tuned.time_constants, True)
    T0 = positive("level1.T", scenario.level1.T)
    l1 = _level1(T0, noise.level1, tune, level1)
    mc_sc = est["mc"] if not tune else level2_compare.mc_entry(
        scenario, CascadeSettings.from_scenario(scenario).time_constants, False)
    rows = claims.claim_rows(scenario, est, mc_sc, claim_est["mc"], NOT_INFERIOR_TOL)
    return CompareResult(tuned=bool(tune), noise=noise, level1=l1,
                         level1_claim=paper_claim_level1(l1),
                         level2={n: Level2Row(n, e) for n, e in est.items()},
                         level2_claim=paper_claim_level2(claim_est), claims=rows,
                         gnss_errors=level2_compare.ge.gnss_errors(scenario).to_dict())
