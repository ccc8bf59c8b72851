"""The ``compare`` result: analytic steady-state error of every estimator on one noise model.

Level 1: every registered compensation filter (``kf2`` included) against the
single-axis truth of :func:`workbench.models.errormodels.level1_truth`, with the
gyro drift of the scenario's ``level1.bias_model``; each result also says
whether the error would stay bounded under a random-walk drift.

Level 2 (:mod:`workbench.analysis.level2_compare`): the optimal KF of the
scenario (augmented with its Gauss–Markov GNSS states when it has them), the KF
that ignores them, every reading of the paper's reduced KF and the compensation
cascade ``mc``, against the scenario's truth
(:func:`workbench.analysis.gnss_errors.level2_truth`).

``paper_claim`` checks the paper's level-2 statement, "the compensation scheme
is not inferior to optimal Kalman filtering in accuracy and even exceeds it in
filtering the SNS noise", with the *tuned* cascade: ratios of total RMS and of
the GNSS-noise part (the RMS of the ζx and ζv contributions together) of the
cascade to those of the full and reduced KF.  "Not inferior" is read as a
total-RMS ratio ≤ 1 + ``NOT_INFERIOR_TOL`` in both position and velocity;
"exceeds in filtering the SNS noise" as a GNSS-noise ratio < 1.
"""

from __future__ import annotations

import dataclasses

from workbench.analysis import claims, level2_compare, tuning
from workbench.analysis.covariance import level1_error_rms
from workbench.analysis.exact import astatism_order
from workbench.models import errormodels, filters
from workbench.validate import positive

__all__ = ["compare_result", "paper_claim_level1", "paper_claim_level2", "NOT_INFERIOR_TOL"]

#: Relative excess of RMS error still read as "not inferior" (5 %).
NOT_INFERIOR_TOL = 0.05

REDUCED_VARIANT = (
    "a: K1 = K11, K2 = K22, K3 = K31 of the full steady-state gain, because the paper says "
    "its coefficients 'can be obtained as constants from steady-state Riccati equations'; "
    "variant b (gains minimising the reduced filter's own error as the discrete filter at the "
    "GNSS rate) is kf_reduced_optimal; kf_reduced_a/c/d are the other readings")


def _level1(scenario: dict, noise: errormodels.Level1Noise, tune: bool) -> dict:
    T0 = positive("level1.T", scenario["level1"]["T"])
    rw = dataclasses.replace(noise, bias_model="random_walk")
    out: dict = {}
    for name in filters.names():
        spec = filters.get(name)
        T = T0 if spec.parametric else None
        at_bound = False
        if tune and spec.parametric:
            t = tuning.tune_level1(name, noise)
            T, at_bound = (t["T"] if t["T"] is not None else T0), t["at_bound"]
        r = level1_error_rms(name, T, noise)
        r_rw = level1_error_rms(name, T, rw)
        out[name] = {
            "rms_angle_deg": r["rms_deg"],
            "T": T,
            "contrib_deg": r["contrib_deg"],
            "astatism_order": astatism_order(name),
            "rms_angle_deg_random_walk_bias": r_rw["rms_deg"],
            "tuned": bool(tune and spec.parametric),
            "T_at_search_bound": at_bound,
        }
    return out


def paper_claim_level2(est: dict) -> dict:
    """Ratios and verdict of the paper's level-2 claim from the ``level2.estimators`` dict."""
    mc = est["mc"]

    def ratio(a, b):
        return None if a is None or b is None or b == 0 else a / b

    out: dict = {"statement": "the compensation scheme is not inferior to optimal Kalman "
                              "filtering in accuracy and even exceeds it in filtering the SNS noise",
                 "not_inferior_tolerance": NOT_INFERIOR_TOL,
                 "cascade_time_constants": {k: mc.get(k) for k in ("T", "T2", "T1")}}
    verdicts = []
    for ref in ("kf_full", "kf_reduced", "kf_reduced_optimal"):
        r = est[ref]
        d = {
            "rms_x_ratio": ratio(mc["rms_x_m"], r["rms_x_m"]),
            "rms_v_ratio": ratio(mc["rms_v_mps"], r["rms_v_mps"]),
            "gnss_noise_x_ratio": ratio(mc["gnss_noise"]["x_m"], r["gnss_noise"]["x_m"]),
            "gnss_noise_v_ratio": ratio(mc["gnss_noise"]["v_mps"], r["gnss_noise"]["v_mps"]),
        }
        acc = [d["rms_x_ratio"], d["rms_v_ratio"]]
        gn = [d["gnss_noise_x_ratio"], d["gnss_noise_v_ratio"]]
        d["not_inferior_in_accuracy"] = all(x is not None and x <= 1 + NOT_INFERIOR_TOL for x in acc)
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
    """
    a, b = est["paper3"]["rms_angle_deg"], est["kf2"]["rms_angle_deg"]
    ratio = None if a is None or b is None else a / b
    ok = ratio is not None and ratio <= 1 + NOT_INFERIOR_TOL
    T = est["paper3"]["T"]
    return {"rms_ratio_paper3_to_kf2": ratio, "paper3_T": T, "not_inferior": ok,
            "verdict": ("unbounded error" if ratio is None else
                        f"paper3 at T = {T:.3g} s has {ratio:.3g} x the RMS angle error of kf2: "
                        + ("not inferior" if ok else "inferior")
                        + f" (tolerance {NOT_INFERIOR_TOL:.0%})")}


def compare_result(scenario: dict, tune: bool = False) -> dict:
    """The ``workbench compare`` document (keys of ``shared/CLI.md`` plus extras).

    Parameters
    ----------
    scenario : dict
        From :func:`workbench.scenario.load_scenario`.
    tune : bool
        Choose each estimator's time constants to minimise its analytic error
        (level 1: total angle variance; level 2: the normalised cost ``J``).
        The ``paper_claim`` always uses the tuned cascade; ``claims`` holds one
        verdict per claim, judged at the tuned design and shown at the
        scenario's (:mod:`workbench.analysis.claims`), whatever ``tune`` is.
    """
    noise = errormodels.noise_model(scenario)
    est, tuned = level2_compare.level2_estimators(scenario, tune)
    claim_est = dict(est)
    if not tune:
        claim_est["mc"] = level2_compare.mc_entry(
            scenario, {k: tuned[k] for k in ("T", "T2", "T1")}, True)
    l1 = _level1(scenario, noise.level1, tune)
    l2s = scenario["level2"]
    mc_sc = est["mc"] if not tune else level2_compare.mc_entry(
        scenario, {"T": l2s["T_accel"], "T2": l2s["T_velocity"], "T1": l2s["T_position"]}, False)
    rows = claims.claim_rows(scenario, est, mc_sc, claim_est["mc"], NOT_INFERIOR_TOL)
    return {
        "claims": [r.to_dict() for r in rows],
        "tuned": bool(tune),
        "noise": noise.as_dict(),
        "level1": {"bias_model": noise.level1.bias_model,
                   "estimators": l1,
                   "paper_claim": paper_claim_level1(l1)},
        "level2": {"estimators": est,
                   "reduced_variant": REDUCED_VARIANT,
                   "gnss_errors": level2_compare.ge.gnss_errors(scenario).to_dict(),
                   "cost": level2_compare.COST_J,
                   "cost_discrete": level2_compare.COST_J_DISCRETE,
                   "paper_claim": paper_claim_level2(claim_est)},
    }
