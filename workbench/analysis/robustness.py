"""Robustness to model mismatch: estimators designed at the scenario, judged against other truths.

Every estimator of both levels is designed once, from the scenario in use; the
truth is then the scenario's with **one** parameter multiplied by a factor
``f`` (``0.1 … 10``), and the steady-state RMS error of each design against that
truth (continuous-time Lyapunov analysis, :mod:`workbench.analysis.covariance`)
is divided by the error of the Kalman filter designed *for that truth*
(``ratio_to_optimal`` ≥ 1 up to the optimal filter's own model, see below).

Which design is judged (``designed_at``): ``"scenario"`` — the compensation filters
at the scenario's ``level1.T`` and the cascade at the scenario's time constants;
``"tuned"`` — each compensation filter at the T minimising its own error for the
scenario (:func:`workbench.analysis.tuning.tune_filter_T`) and the cascade at the
time constants minimising ``J`` (:func:`workbench.analysis.tuning.tune_cascade`),
what a designer would fly.  ``kf2``, ``kf_full`` and the reduced readings have no
time constant: the same design either way.

Level 1 (one tilt axis, :func:`workbench.models.errormodels.level1_truth`):
parameters ``gyro_noise`` (S_g), ``gyro_bias_drift`` (S_b), ``accel_noise``
(S_av); estimators ``aperiodic``, ``paper3``, ``astatic3``, ``butter2`` (at the
T of ``designed_at``) and ``kf2``, the steady-state KF
``(k1 p + k2)/(p² + k1 p + k2)`` of the scenario's noise.  The reference is
``kf2`` redesigned for the truth; its model has a random-walk drift, so against
a Gauss–Markov drift truth a ratio can fall slightly below 1.  The turn-on
bias (a per-run constant) is left out: it is not a noise intensity.

Level 2 (:func:`workbench.analysis.gnss_errors.level2_truth`): parameters
``accel_error`` (S_a), ``gnss_pos_noise`` (R_x), ``gnss_vel_noise`` (R_v) and,
when the scenario has them, ``gm_position_sigma``, ``gm_position_tau``,
``gm_velocity_sigma``, ``gm_velocity_tau``; estimators ``kf_full`` (augmented
KF of the scenario), ``kf_unaugmented`` (with GM errors), the reduced readings
(:mod:`workbench.analysis.reduced`) and ``mc`` (the cascade, at the time constants
of ``designed_at``).  The reference is the KF of the scaled truth, augmented when it has
GM errors: exactly optimal, so every ratio is ≥ 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from workbench.analysis import gnss_errors as ge
from workbench.analysis import reduced, riccati, tuning
from workbench.analysis import level2 as l2a
from workbench.analysis.covariance import error_budget, estimator_from_gain, estimator_from_tf
from workbench.models import errormodels, filters
from workbench.models.errormodels import Level1Noise, Level2Noise
from workbench.models.level2 import CascadeSettings
from workbench.core.validate import positive
from workbench.scenario import Scenario, ScenarioLike, as_scenario

__all__ = ["DEFAULT_FACTORS", "parse_factors", "RobustnessResult", "robustness", "figure",
           "level1_design_T", "cascade_design",
           "LEVEL1_PARAMETERS", "LEVEL2_PARAMETERS"]

DEFAULT_FACTORS = (0.1, 0.3, 1.0, 3.0, 10.0)
#: Level-1 parameter name → field of :class:`Level1Noise` scaled.
LEVEL1_PARAMETERS = {"gyro_noise": "S_g", "gyro_bias_drift": "S_b", "accel_noise": "S_av"}
#: Level-2 parameter name → field of :class:`GnssErrors` scaled.
LEVEL2_PARAMETERS = {"accel_error": "S_a", "gnss_pos_noise": "R_x", "gnss_vel_noise": "R_v",
                     "gm_position_sigma": "sigma_gx", "gm_position_tau": "tau_gx",
                     "gm_velocity_sigma": "sigma_gv", "gm_velocity_tau": "tau_gv"}
_L1_FILTERS = ("aperiodic", "paper3", "astatic3", "butter2")
#: Ratio to the optimal filter above which an estimator is called "not robust" (×2).
ROBUST_RATIO = 2.0


def parse_factors(text) -> tuple[float, ...]:
    """``"0.1,0.3,1"`` or a sequence → factors; each must be finite and > 0 (``ValueError``)."""
    items = text.split(",") if isinstance(text, str) else list(text)
    if not items or (isinstance(text, str) and not text.strip()):
        raise ValueError("--factors must list at least one factor")
    out = []
    for it in items:
        try:
            x = float(it)
        except (TypeError, ValueError):
            raise ValueError(f"--factors: factor must be a number, got {it!r}") from None
        if not (math.isfinite(x) and x > 0):
            raise ValueError(f"--factors: factor must be positive and finite, got {it!r}")
        out.append(x)
    return tuple(out)


@dataclass(frozen=True)
class RobustnessResult:
    """Errors of the scenario's designs against scaled truths (SI; angles in rad).

    Attributes
    ----------
    factors : tuple of float
    level1 : dict
        estimator → parameter → list of ``{"factor", "rms_angle_rad", "ratio_to_optimal"}``.
    level2 : dict
        estimator → parameter → list of ``{"factor", "rms_x_m", "rms_v_mps",
        "ratio_to_optimal_x", "ratio_to_optimal_v"}``.
    verdicts : dict
        level → estimator → ``{"worst_ratio", "worst_parameter", "worst_factor",
        "bounded_everywhere", "robust"}`` (robust: bounded and worst ratio ≤ ROBUST_RATIO).
    designed_at : str
        ``"tuned"`` or ``"scenario"`` (module docstring).
    design : dict
        The time constants judged (s): ``level1`` filter → T, ``mc`` → ``T``, ``T2``, ``T1``.
    """

    factors: tuple
    level1: dict
    level2: dict
    verdicts: dict = field(default_factory=dict)
    designed_at: str = "scenario"
    design: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"factors": list(self.factors), "designed_at": self.designed_at,
                "design": self.design, "level1": self.level1, "level2": self.level2,
                "verdicts": self.verdicts, "robust_ratio": ROBUST_RATIO}


def _ratio(a, b):
    return None if a is None or b is None or b == 0 else float(a / b)


def _l1_rms(est, noise: Level1Noise) -> float | None:
    v = error_budget(errormodels.level1_truth(noise), est).variance("angle")
    return float(math.sqrt(v)) if np.isfinite(v) else None


def _kf2(noise: Level1Noise):
    k1, k2 = riccati.level1_kf_coefficients(noise)
    return estimator_from_tf([k1, k2], [1.0, k1, k2], name="kf2")


def level1_design_T(scenario: Scenario, tune: bool) -> dict[str, float]:
    """T (s) of each compensation filter: the scenario's, or the one minimising its error."""
    noise = errormodels.noise_model(scenario).level1
    T0 = positive("level1.T", scenario.level1.T)
    if not tune:
        return dict.fromkeys(_L1_FILTERS, T0)
    out = {}
    for n in _L1_FILTERS:
        t = tuning.tune_filter_T(n, noise)
        out[n] = float(t.T) if t.T is not None else T0
    return out


def _level1(scenario: Scenario, factors, T_design: dict) -> dict:
    noise = errormodels.noise_model(scenario).level1
    ests = {n: estimator_from_tf(*filters.coefficients(n, T_design[n]), name=n)
            for n in _L1_FILTERS}
    ests["kf2"] = _kf2(noise)
    out: dict = {n: {} for n in ests}
    for par, fld in LEVEL1_PARAMETERS.items():
        if getattr(noise, fld) == 0:
            continue
        rows = {n: [] for n in ests}
        for f in factors:
            truth = Level1Noise(**{**noise.__dict__, fld: getattr(noise, fld) * f})
            ref = _l1_rms(_kf2(truth), truth)
            for n, est in ests.items():
                r = _l1_rms(est, truth)
                rows[n].append({"factor": f, "rms_angle_rad": r,
                                "ratio_to_optimal": _ratio(r, ref)})
        for n in ests:
            out[n][par] = rows[n]
    return out


def cascade_design(e: ge.GnssErrors, scenario: Scenario, tune: bool) -> dict[str, float]:
    """``T``, ``T2``, ``T1`` (s) of the cascade: the scenario's, or those minimising ``J``."""
    from workbench.analysis.level2_compare import TUNE_OPTIONS

    cascade = CascadeSettings.from_scenario(scenario)
    if not tune:
        return cascade.time_constants
    t = tuning.tune_cascade(Level2Noise(e.S_a, e.R_x, e.R_v), start=cascade.as_tuple(),
                            truth=ge.level2_truth(e), P_star=ge.augmented_kalman(e)[0].P,
                            options=TUNE_OPTIONS)
    return t.time_constants


def _level2_designs(e: ge.GnssErrors, T_mc: dict) -> dict:
    A = np.diag([1.0, 1.0], k=1)
    H = np.eye(2, 3)
    d = {"kf_full": ge.augmented_kalman(e)[1]}
    if e.coloured:
        d["kf_unaugmented"] = ge.kf_unaugmented(e)[1]
    for name, r in reduced.readings(e).items():
        d[name] = estimator_from_gain(A, reduced.gain_matrix(r.structure, **r.gains), H, name)
    d["mc"] = l2a.cascade_estimator(T_mc["T"], T_mc["T2"], T_mc["T1"])
    return d


def _level2(scenario: Scenario, factors, T_mc: dict) -> dict:
    e = ge.gnss_errors(scenario)
    designs = _level2_designs(e, T_mc)
    out: dict = {n: {} for n in designs}
    for par, fld in LEVEL2_PARAMETERS.items():
        if fld.startswith(("sigma_g", "tau_g")):
            which = "sigma_gx" if fld.endswith("x") else "sigma_gv"
            if getattr(e, which) == 0:
                continue
        rows = {n: [] for n in designs}
        for f in factors:
            te = e.scaled(**{fld: f})
            truth = ge.level2_truth(te)
            sol, kf = ge.augmented_kalman(te)
            ref = ge.level2_rms(kf, truth, sol.P)
            for n, est in designs.items():
                r = ge.level2_rms(est, truth, sol.P)
                rows[n].append({"factor": f, "rms_x_m": r.rms_x_m, "rms_v_mps": r.rms_v_mps,
                                "ratio_to_optimal_x": _ratio(r.rms_x_m, ref.rms_x_m),
                                "ratio_to_optimal_v": _ratio(r.rms_v_mps, ref.rms_v_mps)})
        for n in designs:
            out[n][par] = rows[n]
    return out


def _verdicts(level: dict, keys) -> dict:
    out = {}
    for n, pars in level.items():
        worst, where, bounded = 0.0, (None, None), True
        for par, rows in pars.items():
            for row in rows:
                for k in keys:
                    x = row[k]
                    if x is None:
                        bounded = False
                    elif x > worst:
                        worst, where = x, (par, row["factor"])
        out[n] = {"worst_ratio": worst if bounded else None, "worst_parameter": where[0],
                  "worst_factor": where[1], "bounded_everywhere": bounded,
                  "robust": bool(bounded and worst <= ROBUST_RATIO)}
    return out


def robustness(scenario: ScenarioLike, factors=DEFAULT_FACTORS,
               tune: bool = False) -> RobustnessResult:
    """Errors of every estimator designed at ``scenario`` against truths scaled by ``factors``.

    Parameters
    ----------
    scenario : Scenario, dict, path or None
        From :func:`workbench.scenario.load_scenario` (anything
        :func:`workbench.scenario.as_scenario` takes); every design comes from it.
    factors : sequence of float or str
        Multipliers of one truth parameter at a time (each finite and > 0).
    tune : bool
        Judge each compensation filter at its tuned T and the cascade at its tuned
        time constants (``designed_at = "tuned"``); else at the scenario's.

    Returns
    -------
    RobustnessResult
    """
    factors = parse_factors(factors)
    scenario = as_scenario(scenario)
    T1 = level1_design_T(scenario, tune)
    T_mc = cascade_design(ge.gnss_errors(scenario), scenario, tune)
    l1 = _level1(scenario, factors, T1)
    l2 = _level2(scenario, factors, T_mc)
    return RobustnessResult(factors, l1, l2, {
        "level1": _verdicts(l1, ("ratio_to_optimal",)),
        "level2": _verdicts(l2, ("ratio_to_optimal_x", "ratio_to_optimal_v"))},
        designed_at="tuned" if tune else "scenario",
        design={"level1": T1, "mc": dict(T_mc)})


def figure(result: RobustnessResult):
    """Heat maps of ``log10(ratio_to_optimal)``: estimators × (parameter, factor), per level.

    Level 2 shows the larger of the x and v ratios.  Returns a Matplotlib figure.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 6.5), layout="constrained")
    axes = fig.subplots(2, 1)
    for ax, (lvl, data, keys) in zip(axes, (
            ("level 1", result.level1, ("ratio_to_optimal",)),
            ("level 2", result.level2, ("ratio_to_optimal_x", "ratio_to_optimal_v"))),
            strict=True):
        names = list(data)
        pars = list(next(iter(data.values()))) if names else []
        M = np.full((len(names), len(pars) * len(result.factors)), np.nan)
        for i, n in enumerate(names):
            for j, p in enumerate(pars):
                for k, row in enumerate(data[n][p]):
                    vals = [row[x] for x in keys]
                    M[i, j * len(result.factors) + k] = (
                        np.nan if any(v is None for v in vals) else math.log10(max(vals)))
        # cells as vector patches (an image would be a raster in the SVG and the PDF)
        im = ax.pcolormesh(np.arange(M.shape[1] + 1) - 0.5, np.arange(M.shape[0] + 1) - 0.5,
                           np.ma.masked_invalid(M), cmap="magma_r", vmin=0.0,
                           vmax=max(1.0, float(np.nanmax(M)) if np.isfinite(M).any() else 1.0))
        ax.invert_yaxis()
        ax.set_yticks(range(len(names)), names)
        ax.set_xticks(range(M.shape[1]), [f"{p}\n×{f:g}" if k == 0 else f"×{f:g}"
                                          for p in pars
                                          for k, f in enumerate(result.factors)],
                      fontsize=6)
        for j in range(1, len(pars)):
            ax.axvline(j * len(result.factors) - 0.5, color="white", lw=1.5)
        ax.set_title(f"{lvl}: log10(RMS / RMS of the KF designed for the truth)"
                     + (" (max of x, v)" if lvl == "level 2" else ""), fontsize=9)
        cb = fig.colorbar(im, ax=ax, shrink=0.8)
        cb.solids.set_rasterized(False)         # matplotlib rasterises long colour bars
    return fig

