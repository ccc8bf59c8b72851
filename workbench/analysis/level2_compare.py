"""Level 2 of ``compare``: every estimator against the scenario's truth, GM errors included.

* ``kf_full``: the optimal filter for the scenario, the steady-state KF of the
  model augmented with the Gauss–Markov GNSS states when the scenario has them
  (:func:`workbench.analysis.gnss_errors.augmented_kalman`), else the KF of the
  white model; ``kf_unaugmented`` (only with GM errors): the KF designed on the
  white model, run against the coloured truth (a mismatched design).
* the readings of the reduced filter (:mod:`workbench.analysis.reduced`);
  ``kf_reduced`` is reading (a), the paper's.
* ``kf_discrete``: the discrete-time steady-state KF of the same augmented model
  sampled at the GNSS rate (:func:`workbench.analysis.gnss_errors.discrete_kalman`),
  the optimum of every filter that runs at that rate and the ``P*`` of every
  discrete ratio and of ``J_d`` (so ``J_d ≥ 2``, with 2 for ``kf_discrete``).  It
  has no continuous-time analysis: its ``rms_x_m``, ``rms_v_mps``, ``cost_J`` and
  the values in ``contrib``/``gnss_noise`` are None, the per-source discrete
  parts are in ``contrib_discrete``/``gnss_noise_discrete``.
* ``mc``: the compensation cascade, at the scenario's time constants or tuned
  for the continuous cost ``J`` against the same truth.

Every entry also has ``ratios`` (RMS over ``kf_full``'s, cost ``J``, and as it runs
over ``kf_discrete``'s, cost ``J_d``) and ``ratio_cost``, the cost its parameters were
chosen by (:func:`add_ratios`): quote that ratio, name the other when it is given.

Every entry holds the continuous-time analysis (``rms_*``, ``contrib``,
``gnss_noise``, ``cost_J``), the exact discrete analysis at the GNSS rate
(``rms_x_m_discrete``, ``rms_v_mps_discrete``, ``cost_J_discrete``) and
``cost``, naming what its parameters minimise.
"""

from __future__ import annotations

import math

from workbench.analysis import gnss_errors as ge
from workbench.analysis import level2, reduced, riccati, tuning
from workbench.analysis.covariance import LinearEstimator
from workbench.models.errormodels import Level2Noise
from workbench.models import level2 as l2t
from workbench.scenario import Scenario

__all__ = ["level2_estimators", "mc_entry", "kf_discrete_entry", "COST_J", "COST_J_DISCRETE"]

COST_J = ("J = var_x/P*_xx + var_v/P*_vv, equal weights on x and v (each relative to the "
          "optimum's variance), continuous-time steady state against the scenario's "
          "truth; P* of kf_full (the optimal filter for that truth), so J >= 2")
#: Entries whose parameters minimise the discrete cost ``J_d`` (or are its optimum); every
#: other entry was designed in continuous time (Riccati, ``J``, or the scenario's values).
DISCRETE_DESIGNS = ("kf_discrete", "kf_reduced_optimal", "kf_reduced_d_optimal")


def _ratio(a, b):
    return None if a is None or b is None or b == 0 else float(a / b)


def add_ratios(d: dict, name: str, P_cont, P_disc) -> dict:
    """``d`` with ``ratios`` under both costs and ``ratio_cost`` naming its own.

    ``ratios["continuous"]``: RMS over ``kf_full``'s (continuous-time analysis, the
    cost ``J``); ``ratios["discrete"]``: RMS as the filter runs at the GNSS rate over
    ``kf_discrete``'s (the cost ``J_d``).  ``ratio_cost`` is the one its parameters
    were chosen by (:data:`DISCRETE_DESIGNS` → ``"discrete"``), the ratio to quote first.
    """
    sx, sv = (P_cont[0, 0] ** 0.5, P_cont[1, 1] ** 0.5)
    dx, dv = (P_disc[0, 0] ** 0.5, P_disc[1, 1] ** 0.5)
    d["ratios"] = {
        "continuous": {"reference": "kf_full", "cost": "J", "x": _ratio(d.get("rms_x_m"), sx),
                       "v": _ratio(d.get("rms_v_mps"), sv)},
        "discrete": {"reference": "kf_discrete", "cost": "J_d",
                     "x": _ratio(d.get("rms_x_m_discrete"), dx),
                     "v": _ratio(d.get("rms_v_mps_discrete"), dv)}}
    d["ratio_cost"] = "discrete" if name in DISCRETE_DESIGNS else "continuous"
    return d
COST_J_DISCRETE = reduced.DISCRETE_COST
#: Nelder-Mead options of the cascade tuning: J to 1e-6 (with Gauss-Markov errors the
#: optimum is flat along T1, and the default tolerances cost minutes for digits nobody reads).
TUNE_OPTIONS = {"xatol": 1e-3, "fatol": 1e-6, "maxiter": 400}


def _discrete(est_t, e: ge.GnssErrors, P_disc) -> dict:
    P = ge.discrete_covariance(l2t.discretize(est_t, 1.0 / e.rate), e)
    if P is None:
        return {"rms_x_m_discrete": None, "rms_v_mps_discrete": None, "cost_J_discrete": None}
    return {"rms_x_m_discrete": float(math.sqrt(P[0, 0])),
            "rms_v_mps_discrete": float(math.sqrt(P[1, 1])),
            "cost_J_discrete": float(P[0, 0] / P_disc[0, 0] + P[1, 1] / P_disc[1, 1])}


def _entry(lin: LinearEstimator, est_t, e, truth, P_cont, P_disc, cost: str) -> dict:
    d = ge.level2_rms(lin, truth, P_cont).to_dict()
    d.update(_discrete(est_t, e, P_disc))
    d["cost"] = cost
    return d


def kf_discrete_entry(e: ge.GnssErrors) -> dict:
    """The entry of ``kf_discrete`` (module docstring), keys as every other entry."""
    kd = ge.discrete_kalman(e)
    P = kd.P
    keys = {0: "x_m", 1: "v_mps", 2: "a_mps2"}
    contrib_d = {s: {u: float(math.sqrt(max(C[i, i], 0.0))) for i, u in keys.items()}
                 for s, C in kd.contributions.items()}
    gn = [C for s, C in kd.contributions.items() if s.startswith("gnss")]
    return {"rms_x_m": None, "rms_v_mps": None, "rms_a_mps2": None,
            "contrib": {s: dict.fromkeys(keys.values()) for s in kd.contributions},
            "gnss_noise": {"x_m": None, "v_mps": None}, "cost_J": None,
            "rms_x_m_discrete": float(math.sqrt(P[0, 0])),
            "rms_v_mps_discrete": float(math.sqrt(P[1, 1])),
            "rms_a_mps2_discrete": float(math.sqrt(P[2, 2])),
            "cost_J_discrete": 2.0,
            "contrib_discrete": contrib_d,
            "gnss_noise_discrete": {u: float(math.sqrt(sum(C[i, i] for C in gn)))
                                    for i, u in ((0, "x_m"), (1, "v_mps"))},
            "cost": "none: steady-state discrete-time Kalman filter of the scenario's model"
                    + (" augmented with its Gauss-Markov GNSS states" if e.coloured else "")
                    + f", sampled at the GNSS rate ({e.rate:g} Hz); the optimum of the "
                      "filters that run at that rate",
            "gain": kd.K.tolist(), "augmented": e.coloured, "discrete_only": True,
            "period_s": kd.dt}


def level2_estimators(scenario: Scenario, tune: bool) -> tuple[dict, tuning.CascadeTuning]:
    """``(estimators, tuned cascade time constants)`` of the ``compare`` level-2 section.

    Parameters
    ----------
    scenario : Scenario
        From :func:`workbench.scenario.load_scenario`; everything is designed from it.
    tune : bool
        ``mc`` at the tuned time constants (else at the scenario's).

    Returns
    -------
    estimators : dict
        name → entry (module docstring).
    tuned : CascadeTuning
        ``T``, ``T2``, ``T1`` (s) and ``cost_J`` of the tuned cascade (the paper's
        claim is judged with it).
    """
    e = ge.gnss_errors(scenario)
    truth = ge.level2_truth(e)
    white = Level2Noise(e.S_a, e.R_x, e.R_v)
    sol_w = riccati.level2_kalman(e.S_a, e.R_x, e.R_v)
    if e.coloured:
        sol, lin_full = ge.augmented_kalman(e)
        t_full = ge.augmented_time_estimator(e)
    else:
        sol = sol_w
        lin_full = level2.kf_full_estimator(white)
        t_full = l2t.kalman_estimator(sol_w.K, "kf_full")
    P_cont = sol.P
    P_disc = reduced.optimal_discrete_P(e)
    est: dict = {"kf_full": _entry(lin_full, t_full, e, truth, P_cont, P_disc,
                                   "none: steady-state Kalman filter of the scenario's model"
                                   + (" augmented with its Gauss-Markov GNSS states"
                                      if e.coloured else ""))}
    est["kf_full"]["gain"] = sol.K.tolist()
    est["kf_full"]["augmented"] = e.coloured
    est["kf_discrete"] = kf_discrete_entry(e)
    if e.coloured:
        _, lin_u = ge.kf_unaugmented(e)
        est["kf_unaugmented"] = _entry(lin_u, l2t.kalman_estimator(sol_w.K, "kf_unaugmented"),
                                       e, truth, P_cont, P_disc,
                                       "none: Kalman filter of the white model (GM errors "
                                       "ignored), run against the scenario's truth")
        est["kf_unaugmented"]["gain"] = sol_w.K.tolist()
    for name, r in reduced.readings(e).items():
        est[name] = r.to_dict()
    est["kf_reduced"] = dict(est["kf_reduced_a"], variant="a")
    est["kf_reduced_optimal"]["variant"] = "b"
    est["kf_reduced_optimal"]["distance_from_continuous_optimum"] = reduced.continuous_distance(
        e, est["kf_reduced_optimal"]["gains"], reduced.continuous_optimum_b(e))
    cascade = l2t.CascadeSettings.from_scenario(scenario)
    T_sc = cascade.time_constants
    tuned = tuning.tune_cascade(white, start=cascade.as_tuple(), truth=truth,
                                P_star=P_cont, options=TUNE_OPTIONS)
    T_mc = tuned.time_constants if tune else T_sc
    est["mc"] = _mc_entry(T_mc, e, truth, P_cont, P_disc, tune)
    for name, d in est.items():
        add_ratios(d, name, P_cont, P_disc)
    return est, tuned


def _mc_entry(T_mc: dict, e, truth, P_cont, P_disc, tuned: bool) -> dict:
    lin = level2.cascade_estimator(T_mc["T"], T_mc["T2"], T_mc["T1"])
    t_est = l2t.cascade_estimator(T_mc["T"], T_mc["T2"], T_mc["T1"], name="mc")
    d = _entry(lin, t_est, e, truth, P_cont, P_disc,
               COST_J if tuned else "none: the scenario's time constants")
    d.update(T_mc, tuned=tuned, filters={"acceleration": "paper3", "velocity": "butter2",
                                         "position": "butter2"},
             weights={"x": 1.0, "v": 1.0})
    return add_ratios(d, "mc", P_cont, P_disc)


def mc_entry(scenario: Scenario, T_mc: dict, tuned: bool) -> dict:
    """The cascade's entry at time constants ``T_mc`` against the scenario's truth."""
    e = ge.gnss_errors(scenario)
    truth = ge.level2_truth(e)
    P_cont = (ge.augmented_kalman(e)[0].P if e.coloured
              else riccati.level2_kalman(e.S_a, e.R_x, e.R_v).P)
    return _mc_entry(T_mc, e, truth, P_cont, reduced.optimal_discrete_P(e), tuned)
