"""Seeded Monte Carlo of level 2: the time-domain level-2 estimators on the full system and
on the design error model, and the autonomy through GNSS outages.

What is simulated and scored is described in :mod:`workbench.simulation.montecarlo` (its
"Level 2" and "Autonomy" sections); the streams, chunks and settling rules are shared with
level 1 there.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from workbench.analysis import gnss_errors as ge
from workbench.analysis import reduced, riccati, tuning
from workbench.models import errormodels
from workbench.simulation import chunks, generator, stats
from workbench.estimators import level1 as l1
from workbench.models import level2 as l2
from workbench.simulation.flight import flight_from_scenario
from workbench.simulation.gnss import GnssParams, gnss_params_from_scenario, simulate_gnss
from workbench.simulation.sensors import gauss_markov, simulate_imu
from workbench.simulation.strapdown import strapdown_ned
from workbench.core.validate import positive
from workbench.scenario import Scenario, ScenarioLike, as_scenario
from workbench.simulation.montecarlo import (
    MAX_SETTLE_L2_S,
    SEPARATION_WINDOW_S,
    Envelope,
    Progress,
    acc_pair,
    check_runs,
    deferred,
    imu_params,
    level1_estimator_configs,
    no_progress,
    scenario_gnss_errors,
    settle_time,
    stationary_window,
)

__all__ = ["level2_time_estimators", "simulate_level2"]


def level2_time_estimators(scenario: Scenario | Mapping, tuned: bool = True) -> dict[str, tuple]:
    """Time-domain level-2 estimators with the analysis' parameters.

    Returns
    -------
    dict
        name -> (Level2Estimator, params (gains or time constants)):
        ``kf_full``, ``kf_reduced`` (the paper's: gains from the full Riccati
        solution), ``kf_reduced_optimal`` (structure b optimised as the discrete
        filter, :mod:`workbench.analysis.reduced`), the readings ``kf_reduced_c``,
        ``kf_reduced_d``, ``kf_reduced_d_optimal``, ``mc`` (cascade at the scenario's T's)
        and, with ``tuned``, ``mc_tuned``.  With Gauss–Markov GNSS errors in the
        scenario ``kf_full`` is the KF augmented with their states
        (:func:`workbench.analysis.gnss_errors.augmented_time_estimator`) and
        ``kf_unaugmented`` the KF of the white model; the cascade is tuned
        against the coloured truth.  A dict is validated by
        :func:`workbench.scenario.as_scenario`.
    """
    scenario = as_scenario(scenario)
    noise = errormodels.noise_model(scenario).level2
    gerr = ge.gnss_errors(scenario)
    sol = riccati.level2_kalman(noise.S_a, noise.R_x, noise.R_v)
    red_a = riccati.reduced_gains_from_full(sol.K)
    readings = reduced.readings(gerr)        # (b) optimised as the discrete filter that runs
    red_b = readings["kf_reduced_optimal"].gains
    mc = l2.CascadeSettings.from_scenario(scenario).time_constants
    out = {
        "kf_full": (l2.kalman_estimator(sol.K, "kf_full"), None),
        "kf_reduced": (l2.kalman_estimator(riccati.reduced_gain_matrix(**red_a), "kf_reduced"),
                       red_a),
        "kf_reduced_optimal": (l2.kalman_estimator(riccati.reduced_gain_matrix(**red_b),
                                                   "kf_reduced_optimal"), red_b),
        "mc": (l2.cascade_estimator(mc["T"], mc["T2"], mc["T1"], name="mc"), mc),
    }
    for name in ("kf_reduced_c", "kf_reduced_d", "kf_reduced_d_optimal"):
        r = readings[name]
        out[name] = (l2.kalman_estimator(reduced.gain_matrix(r.structure, **r.gains), name),
                     r.gains)
    if gerr.coloured:
        out["kf_full"] = (ge.augmented_time_estimator(gerr, "kf_full"), None)
        out["kf_unaugmented"] = (l2.kalman_estimator(sol.K, "kf_unaugmented"), None)
    if tuned:
        from workbench.analysis.level2_compare import TUNE_OPTIONS

        t = tuning.tune_cascade(noise, start=(mc["T"], mc["T2"], mc["T1"]),
                                truth=ge.level2_truth(gerr), P_star=_optimal_P(gerr),
                                options=TUNE_OPTIONS)
        p = t.time_constants
        out["mc_tuned"] = (l2.cascade_estimator(p["T"], p["T2"], p["T1"], name="mc_tuned"), p)
    return out


def _optimal_P(gerr: ge.GnssErrors) -> np.ndarray:
    return (ge.augmented_kalman(gerr)[0].P if gerr.coloured
            else riccati.level2_kalman(gerr.S_a, gerr.R_x, gerr.R_v).P)


def _predicted_level2(est: l2.Level2Estimator, gerr: ge.GnssErrors) -> dict:
    """Continuous steady-state analysis of ``est`` against the scenario's truth (GM included)."""
    return ge.level2_rms(ge.as_linear(est), ge.level2_truth(gerr), _optimal_P(gerr)).to_dict()


def _est_time_constant(est: l2.Level2Estimator) -> float:
    return float(1.0 / np.min(np.abs(np.linalg.eigvals(est.A).real)))


def _first_exceed(err: np.ndarray, thr: float, dt: float) -> np.ndarray:
    """Time (s) until ``err`` (runs, m) first exceeds ``thr``; the window length if never."""
    over = err > thr
    idx = np.where(over.any(axis=1), np.argmax(over, axis=1), err.shape[1])
    return idx * dt


def _design_model_errors(seed: int, ids, m: int, dt: float, S_a: float):
    """Exact samples of ΔẊ = ΔV, ΔV̇ = Δa, Δȧ = ξ (E[ξξ'] = S_a δ) at period ``dt``.

    ``x[k+1] = Φ x[k] + w[k]`` with ``Φ = exp(A dt)`` and the exact discrete
    covariance ``Q_d = S_a [[dt⁵/20, dt⁴/8, dt³/6], [dt⁴/8, dt³/3, dt²/2],
    [dt³/6, dt²/2, dt]]``; one stream per run, two horizontal axes.

    Returns
    -------
    x, v : ndarray, shape (R, 2, m)
    """
    Q = S_a * np.array([[dt**5 / 20, dt**4 / 8, dt**3 / 6],
                        [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                        [dt**3 / 6, dt**2 / 2, dt]])
    L = np.linalg.cholesky(Q)
    Phi = np.array([[1.0, dt, dt**2 / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    w = np.stack([generator(seed, "estimator", int(r), 0).standard_normal((2, m, 3))
                  for r in ids]) @ L.T
    state = np.zeros(w.shape[:2] + (3,))
    out = np.empty(w.shape)
    for k in range(m):
        state = state @ Phi.T + w[:, :, k]
        out[:, :, k] = state
    return out[..., 0], out[..., 1]


def _ins_errors(truth, imu, gn, cfg: l1.Level1Config):
    """INS with the level-1 attitude: ΔX, ΔV (R, 2, m) and z = [Z1, Z2] (R, 2, m, 2)."""
    idx = gn.imu_index
    att = l1.estimate(truth.time, imu.gyro, imu.accel, cfg, diagnostics=False)
    euler = np.stack([att.roll, att.pitch,
                      np.broadcast_to(truth.attitude[:, 2], att.roll.shape)], -1)
    r, v = strapdown_ned(truth.dt, imu.accel, euler, truth.position[0], truth.velocity[0])
    dX = r[:, idx, :2] - truth.position[idx, :2]
    dV = v[:, idx, :2] - truth.velocity[idx, :2]
    # Z1 = X_INS − X_SNS = ΔX − ζx  (X_SNS = X + ζx), Z2 likewise
    z = np.stack([r[:, idx, :2] - gn.pos[:, :, :2], v[:, idx, :2] - gn.vel[:, :, :2]], -1)
    return np.moveaxis(dX, -1, 1), np.moveaxis(dV, -1, 1), np.moveaxis(z, 2, 1)


def _outage_start(truth, durations: list, outage_start: float | None, t_st1: float) -> float:
    """Start (s) of the GNSS outages: 5 s before the first turn after the stationary leg
    unless given; ``ValueError`` if the longest outage does not fit in the flight."""
    if outage_start is None:
        after = truth.turning & (truth.time > t_st1)
        if not np.any(after):
            raise ValueError("the flight has no turn after its stationary leg to place the outages")
        outage_start = float(truth.time[np.argmax(after)]) - 5.0
    t_end = float(truth.time[-1])
    if outage_start < 0 or outage_start + max(durations) > t_end:
        raise ValueError(f"outages of up to {max(durations):g} s from {outage_start:g} s do "
                         f"not fit in the flight ending at {t_end:g} s")
    return outage_start


def _outage_rows(outage_err: dict, threshold_m: float, dt_g: float) -> dict:
    """{estimator: {duration: {variant: final error, autonomy}}} of the coasted runs."""
    outs: dict = {}
    for name, by_d in outage_err.items():
        outs[name] = {}
        for d, by_variant in by_d.items():
            row = {}
            for variant, parts in by_variant.items():
                e = np.concatenate(parts)
                aut = _first_exceed(e, threshold_m, dt_g)
                row[variant] = {"final_error_m": float(np.sqrt(np.mean(e[:, -1] ** 2))),
                                "autonomy_s": float(np.median(aut)),
                                "autonomy_capped": bool(np.median(aut) >= e.shape[1] * dt_g)}
            outs[name][f"{d:g}"] = row
    return outs


def simulate_level2(scenario: ScenarioLike, runs: int, seed: int, *,
                    progress: Progress = no_progress,
                    outage_durations=(30.0, 60.0, 120.0), outage_start: float | None = None,
                    threshold_m: float = 20.0, keep_traces: bool = False,
                    tuned: bool = True, ideal: bool = False, separation: bool = True,
                    workers: int = 1) -> dict:
    """Monte Carlo of level 2 (see the module docstring).

    ``workers`` >= 2 runs the separation check in a spawned worker process while this
    one runs the mission (same result; its progress is not reported).  ``scenario`` is
    anything :func:`workbench.scenario.as_scenario` takes.

    Returns
    -------
    dict
        In SI: ``runs``, ``seed``, ``estimators``: {name: {``rms_x_m``, ``rms_v_mps``,
        ``predicted_rms_x_m``, ``predicted_rms_v_mps``, ``params``, ``rms_x_m_per_run``,
        ``rms_v_mps_per_run`` (each run's RMS over both horizontal axes)}} (full system,
        stationary leg), ``separation``: {name: {``rms_x_m``, ``rms_v_mps``,
        predicted, ``check_x``, ``check_v``}} (design error model), ``outage``:
        {``duration_s``, ``start_s``, ``threshold_m``, ``calibrated``/
        ``uncalibrated``: {``final_error_m``, ``autonomy_s``}} for the paper's
        cascade and the longest outage, and ``outages``: {estimator: {duration:
        {...}}} for every estimator coasted and every duration.
    """
    runs = check_runs(runs)
    threshold_m = positive("threshold_m", threshold_m)
    scenario = as_scenario(scenario)
    truth = flight_from_scenario(scenario, seed)
    imu_p = imu_params(scenario, ideal)
    gnss_p = gnss_params_from_scenario(scenario)
    if ideal:
        gnss_p = GnssParams.ideal(gnss_p.rate)
    cfgs = level1_estimator_configs(scenario)
    cal_cfg = cfgs["paper3_calibrated"]
    # uncalibrated: the paper's GV on raw gyros in the turns (no bias knowledge at all)
    uncal_cfg = replace(cal_cfg, calibration=False, turn_gyros_only=True).validated()
    ests = level2_time_estimators(scenario, tuned=tuned)
    dt_g = 1.0 / gnss_p.rate
    discs = {k: l2.discretize(e, dt_g) for k, (e, _) in ests.items()}
    coasted = ("mc", "kf_full")
    discs_uncal = {k: l2.discretize(ests[k][0], dt_g, coast_with_accel=False) for k in coasted}
    chunk = int(scenario.montecarlo.chunk_runs)
    t_st0, t_st1 = stationary_window(truth)
    durations = [positive("outage duration", d) for d in outage_durations]
    outage_start = _outage_start(truth, durations, outage_start, t_st1)
    settle = {k: settle_time(_est_time_constant(e)) for k, (e, _) in ests.items()}
    acc = {k: acc_pair() for k in ests}
    outage_err = {k: {d: {"calibrated": [], "uncalibrated": []} for d in durations}
                  for k in coasted}
    env = None
    traces_first = None
    done = 0
    gerr = scenario_gnss_errors(scenario, ideal)
    # the worker gets the estimators built here (plain arrays: picklable), not the tuning
    sep = deferred(workers, lambda: _separation_level2(
        ests, discs, gerr, runs, seed, settle, dt_g, progress),
        _separation_level2, ests, discs, gerr, runs, seed, settle, dt_g) if separation else None
    for ids in chunks(runs, chunk):
        imu = simulate_imu(truth, imu_p, seed, ids)
        gn = simulate_gnss(truth, gnss_p, seed, ids, invalid_fill=None)
        tg = gn.time
        t_imu = truth.time[np.minimum(gn.imu_index, truth.n - 1)]
        ins = {"calibrated": _ins_errors(truth, imu, gn, cal_cfg),
               "uncalibrated": _ins_errors(truth, imu, gn, uncal_cfg)}
        dX, dV, z = ins["calibrated"]
        valid = gn.valid
        if keep_traces and env is None:
            env = {k: (Envelope(tg.size), Envelope(tg.size)) for k in ests}
        for name, disc in discs.items():
            y = l2.run_estimator(disc, z, valid)
            ex, ev = y[..., 0] - dX, y[..., 1] - dV
            start = min(t_st0 + settle[name], t_st1 - 60.0)
            scored = (t_imu >= start) & (t_imu <= t_st1)
            acc[name][0].add(ex[..., scored].reshape(-1, int(scored.sum())))
            acc[name][1].add(ev[..., scored].reshape(-1, int(scored.sum())))
            if keep_traces:
                env[name][0].add(ex.reshape(-1, tg.size))
                env[name][1].add(ev.reshape(-1, tg.size))
                if traces_first is None:
                    traces_first = {"dX": dX[0, 0], "Z1": z[0, 0, :, 0], "est": {}}
                traces_first["est"].setdefault(name, y[0, 0, :, 0])
        for name in coasted:
            for d in durations:
                win = (tg >= outage_start) & (tg < outage_start + d)
                vmask = valid & ~win
                for variant in ("calibrated", "uncalibrated"):
                    dXv, _, zv = ins[variant]
                    dd = discs[name] if variant == "calibrated" else discs_uncal[name]
                    y = l2.run_estimator(dd, zv, vmask)
                    e = np.linalg.norm(y[..., win, 0] - dXv[..., win], axis=1)  # (R, w) horizontal
                    outage_err[name][d][variant].append(e)
        del ins, z, dX, dV
        done += len(ids)
        progress("level 2", done, runs)
    out = {"runs": runs, "seed": seed, "ideal": bool(ideal), "estimators": {}}
    for name, (est_t, params) in ests.items():
        pred = _predicted_level2(est_t, gerr)
        ex, ev = acc[name]
        out["estimators"][name] = {
            "rms_x_m": ex.rms(), "rms_v_mps": ev.rms(),
            "predicted_rms_x_m": pred["rms_x_m"], "predicted_rms_v_mps": pred["rms_v_mps"],
            "predicted_gnss_noise_x_m": pred["gnss_noise"]["x_m"],
            "settle_s": settle[name], "params": params,
            "rms_x_m_per_run": ex.rms_per_run(2), "rms_v_mps_per_run": ev.rms_per_run(2)}
    if sep is not None:
        out["separation"] = sep()
    outs = _outage_rows(outage_err, threshold_m, dt_g)
    longest = f"{max(durations):g}"
    out["outage"] = {"duration_s": max(durations), "start_s": outage_start,
                     "threshold_m": threshold_m, "estimator": "mc", **outs["mc"][longest]}
    out["outages"] = outs
    if keep_traces:
        out["traces"] = {"time": tg, "stationary": (t_imu >= t_st0) & (t_imu <= t_st1),
                         "x": {k: v[0].result() for k, v in env.items()},
                         "v": {k: v[1].result() for k, v in env.items()},
                         "first_run": traces_first, "outage_start": outage_start,
                         "outage_curves": {
                             (name, variant): (np.arange(e.shape[1]) * dt_g,
                                               np.sqrt(np.mean(e**2, axis=0)))
                             for name in coasted for variant in ("calibrated", "uncalibrated")
                             for e in [np.concatenate(outage_err[name][max(durations)][variant])]}}
    return out


def _separation_level2(ests, discs, noise: ge.GnssErrors, runs: int, seed: int, settle: dict,
                       dt_g: float, progress) -> dict:
    """Estimators on the design error model with the scenario's GNSS errors (GM included).

    ``Z = ΔX − ζ − g``: ζ white (σ = √(R f)), g the Gauss–Markov parts, exactly
    sampled (streams ``("estimator", run, 2)`` and ``("estimator", run, 3)``);
    predictions: the continuous analysis and the exact discrete covariance
    (:func:`workbench.analysis.gnss_errors.discrete_covariance`).
    """
    settle = {k: min(v, MAX_SETTLE_L2_S) for k, v in settle.items()}
    duration = max(settle.values()) + SEPARATION_WINDOW_S
    m = int(round(duration / dt_g)) + 1
    sx = np.sqrt(noise.R_x / dt_g)  # σ = sqrt(R f)
    sv = np.sqrt(noise.R_v / dt_g)
    acc = {k: acc_pair() for k in ests}
    t = np.arange(m) * dt_g
    done = 0
    for ids in chunks(runs, 10):
        x, v = _design_model_errors(seed, ids, m, dt_g, noise.S_a)
        zeta = np.stack([generator(seed, "estimator", int(r), 1).standard_normal((2, m, 2))
                         for r in ids]) * np.array([sx, sv])
        for row, sig, tau in noise.gm:
            g = np.stack([gauss_markov(generator(seed, "estimator", int(r), 2 + row), m,
                                       np.full(2, sig), tau, dt_g).T for r in ids])
            zeta[..., row] += g                  # (R, 2 axes, m)
        z = np.stack([x, v], -1) - zeta  # Z = ΔX − ζ − g
        for name, disc in discs.items():
            y = l2.run_estimator(disc, z)
            m_ = t >= settle[name]
            acc[name][0].add((y[..., 0] - x)[..., m_].reshape(-1, int(m_.sum())))
            acc[name][1].add((y[..., 1] - v)[..., m_].reshape(-1, int(m_.sum())))
        done += len(ids)
        progress("level 2 separation check", done, runs)
    out = {"duration_s": duration}
    for name, (est_t, _) in ests.items():
        pred = _predicted_level2(est_t, noise)
        Pd = ge.discrete_covariance(discs[name], noise)
        dx, dv = ((None, None) if Pd is None
                  else (float(np.sqrt(Pd[0, 0])), float(np.sqrt(Pd[1, 1]))))
        ex, ev = acc[name]
        row = {"rms_x_m": ex.rms(), "rms_v_mps": ev.rms(),
               "predicted_rms_x_m": pred["rms_x_m"], "predicted_rms_v_mps": pred["rms_v_mps"],
               "predicted_discrete_rms_x_m": dx, "predicted_discrete_rms_v_mps": dv,
               "settle_s": settle[name]}
        # the check is against the exact discrete prediction; the continuous analysis
        # (compare) differs from it by the 5 Hz sampling, shown by the ratio below
        for key, e, p, pc in (("x", ex, dx, pred["rms_x_m"]), ("v", ev, dv, pred["rms_v_mps"])):
            if p is not None:
                row[f"check_{key}"] = stats.rms_check(e.rms(), p, e.n_eff()).as_dict()
            if p is not None and pc is not None:
                row[f"discrete_over_continuous_{key}"] = p / pc
        row["rms_x_m_per_run"], row["rms_v_mps_per_run"] = ex.rms_per_run(2), ev.rms_per_run(2)
        out[name] = row
    return out
