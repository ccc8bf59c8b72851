"""Seeded Monte Carlo of the double-deck system and the frequency-separation check.

One seed fixes everything (streams in :mod:`workbench.simulation`).  Runs are
processed in chunks (``montecarlo.chunk_runs``) so memory grows with the chunk,
not with the run count; a chunk's runs are identical to the same runs of a
one-shot Monte Carlo.

Level 1
    The flight truth feeds the IMU model; every level-1 estimator runs on the
    same measurements; roll/pitch errors are scored over the stationary leg
    (calm straight level cruise), skipping its first ``SETTLE_S`` seconds so
    that the transients of the preceding turn are over.  The prediction is the
    covariance analysis of :func:`workbench.analysis.covariance.level1_error_rms`
    for the scenario's noise spectra, plus the accelerometer-bias floor
    ``σ_ab/g`` (a constant AV error passes F(0) = 1 unchanged).

Level 2
    Strapdown in NED with the level-1 attitude (paper's scheme with in-flight
    calibration, true yaw), GNSS differences ``Z1 = X_INS − X_SNS``,
    ``Z2 = V_INS − V_SNS`` per horizontal axis at the GNSS epochs, and the
    estimators of :mod:`workbench.simulation.level2`.  The error is
    ``ΔX̂ − ΔX`` with ``ΔX = X_INS − X``.  Two truths are scored:

    * the full system (real Δa from attitude errors through gravity, sensor
      biases, scale factors), reported as ``rms_*``;
    * the design error model (``Δȧ = ξ`` with the scenario's ``S_a`` and the
      same GNSS noise), reported under ``separation``: this is the check that
      the analysis and the simulation describe the same system.

Autonomy
    GNSS outages of the given lengths start in the stationary leg; during an
    outage every estimator coasts on the model.  "Calibrated" = level 1 with
    in-flight gyro calibration and level 2 coasting on its Δâ (accelerometer
    error estimate); "uncalibrated" = level 1 without calibration and no Δâ.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from workbench.analysis import covariance
from workbench.analysis import level2 as l2a
from workbench.analysis import riccati, tuning
from workbench.models import errormodels
from workbench.simulation import chunks, generator, stats
from workbench.simulation import level1 as l1
from workbench.simulation import level2 as l2
from workbench.simulation.flight import flight_from_scenario
from workbench.simulation.gnss import gnss_params_from_scenario, simulate_gnss
from workbench.simulation.sensors import imu_params_from_scenario, simulate_imu
from workbench.simulation.strapdown import G0, strapdown_ned
from workbench.validate import positive

__all__ = [
    "LEVEL1_ESTIMATORS",
    "level1_configs",
    "simulate_level1",
    "simulate_level2",
    "level2_time_estimators",
    "SETTLE_S",
]

#: Seconds of the stationary leg skipped before scoring (transient of the preceding turn).
SETTLE_S = 30.0
#: Default yaw-rate threshold of the turn disconnection (rad/s): 3 °/s.
TURN_THRESHOLD = np.deg2rad(3.0)
#: Default calibration low-pass time constant (s).
CALIBRATION_TAU = 20.0

LEVEL1_ESTIMATORS = ("aperiodic", "paper3", "astatic3", "kf2", "paper3_calibrated")

Progress = Callable[[str, int, int], None]


def _no_progress(msg: str, done: int, total: int) -> None:
    pass


def level1_configs(scenario: dict) -> dict[str, l1.Level1Config]:
    """The level-1 estimators compared in the simulation, by name."""
    T = positive("level1.T", scenario["level1"]["T"])
    base = l1.config_from_scenario(scenario, T=T, calibration=False, turn_threshold=None)
    cal = scenario["level1"].get("calibration", {})
    turns = scenario["level1"].get("turns", {})
    thr = np.deg2rad(turns["yaw_rate_threshold_dps"]) if "yaw_rate_threshold_dps" in turns \
        else TURN_THRESHOLD
    tau = float(cal.get("tau", CALIBRATION_TAU))
    return {
        "aperiodic": replace(base, filter="aperiodic"),
        "paper3": replace(base, filter="paper3"),
        "astatic3": replace(base, filter="astatic3"),
        "kf2": replace(base, filter="kf2"),
        "paper3_calibrated": replace(base, filter="paper3", calibration=True,
                                     calibration_tau=tau, turn_threshold=thr).validated(),
    }


def _scored_mask(truth, settle_s: float = SETTLE_S) -> np.ndarray:
    t = truth.time
    st = truth.stationary
    if not np.any(st):
        raise ValueError("the scenario's flight has no segment marked stationary")
    t0 = t[np.argmax(st)]
    return st & (t >= t0 + settle_s)


def _settle_time(cfg: l1.Level1Config) -> float:
    """Seconds to skip: 5 × the slowest closed-loop time constant, within [SETTLE_S, 180 s]."""
    from workbench.models import filters

    _, den = filters.coefficients(cfg.filter, cfg.T)
    slow = 1.0 / np.min(np.abs(np.roots(den).real))
    return float(np.clip(5.0 * slow, SETTLE_S, 180.0))


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _level1_prediction(name: str, cfg: l1.Level1Config, noise: errormodels.NoiseModel,
                       accel_bias_sigma: float) -> dict:
    """Analytic RMS (rad) of one tilt axis, with the accelerometer-bias floor added."""
    if cfg.calibration:
        return {"rms_rad": None, "contrib_rad": {}}
    r = covariance.level1_error_rms(cfg.filter, cfg.T, noise.level1)
    contrib = dict(r["contrib_rad"])
    contrib["accel_bias"] = accel_bias_sigma / G0
    total = None if r["rms_rad"] is None else float(np.hypot(r["rms_rad"], contrib["accel_bias"]))
    return {"rms_rad": total, "contrib_rad": contrib}


def simulate_level1(scenario: dict, runs: int, seed: int, *, progress: Progress = _no_progress,
                    keep_traces: bool = False) -> dict:
    """Monte Carlo of the level-1 estimators on the scenario's flight.

    Returns
    -------
    dict
        ``runs``, ``seed``, ``estimators``: {name: {``rms_roll_deg``,
        ``rms_pitch_deg``, ``predicted_rms_roll_deg``, ``predicted_rms_pitch_deg``,
        ``check_roll``, ``check_pitch`` (see :func:`stats.rms_check`)}} over the
        scored stationary samples, plus ``gv`` and ``av`` (the meters alone);
        with ``keep_traces`` also ``traces`` (time, errors of every estimator,
        bias estimates and true biases of the calibrated estimator).
    """
    runs = int(runs)
    if runs < 1:
        raise ValueError(f"runs must be at least 1, got {runs}")
    truth = flight_from_scenario(scenario, seed)
    params = imu_params_from_scenario(scenario)
    noise = errormodels.noise_model(scenario)
    cfgs = level1_configs(scenario)
    mask = _scored_mask(truth)
    chunk = int(scenario.get("montecarlo", {}).get("chunk_runs", 10))
    errs_roll: dict[str, list] = {k: [] for k in [*cfgs, "gv", "av"]}
    errs_pitch: dict[str, list] = {k: [] for k in errs_roll}
    traces: dict = {"bias_est": [], "bias_true": []}
    done = 0
    for ids in chunks(runs, chunk):
        imu = simulate_imu(truth, params, seed, ids)
        for name, cfg in cfgs.items():
            res = l1.estimate(truth.time, imu.gyro, imu.accel, cfg,
                              diagnostics=(name == "paper3"))
            er = _wrap(res.roll - truth.attitude[:, 0])
            ep = _wrap(res.pitch - truth.attitude[:, 1])
            m_ = _scored_mask(truth, _settle_time(cfg))
            errs_roll[name].append(er if keep_traces else er[:, m_])
            errs_pitch[name].append(ep if keep_traces else ep[:, m_])
            if name == "paper3":
                for meter, d in (("gv", res.gv_down), ("av", res.av_down)):
                    r_, p_ = l1.roll_pitch(d)
                    er = _wrap(r_ - truth.attitude[:, 0])
                    ep = _wrap(p_ - truth.attitude[:, 1])
                    errs_roll[meter].append(er if keep_traces else er[:, mask])
                    errs_pitch[meter].append(ep if keep_traces else ep[:, mask])
            if name == "paper3_calibrated" and keep_traces:
                traces["bias_est"].append(res.gyro_bias)
                traces["bias_true"].append(imu.errors.gyro_bias)
        done += len(ids)
        progress("level 1", done, runs)
    acc_sigma = float(np.hypot(np.ravel(params.accel.turn_on_sigma)[0],
                               np.ravel(params.accel.drift_sigma)[0]))
    out = {"runs": runs, "seed": seed, "estimators": {}}
    for name in errs_roll:
        er = np.concatenate(errs_roll[name])
        ep = np.concatenate(errs_pitch[name])
        scored = (_scored_mask(truth, _settle_time(cfgs[name])) if name in cfgs else mask) \
            if keep_traces else slice(None)
        ers, eps = er[:, scored], ep[:, scored]
        row = {"rms_roll_deg": float(np.degrees(stats.rms(ers))),
               "rms_pitch_deg": float(np.degrees(stats.rms(eps)))}
        if name in cfgs:
            pred = _level1_prediction(name, cfgs[name], noise, acc_sigma)
        elif name == "av":
            s = np.hypot(np.sqrt(noise.level1.S_av * truth.rate_hz), acc_sigma / G0)
            pred = {"rms_rad": float(s), "contrib_rad": {}}
        else:
            pred = {"rms_rad": None, "contrib_rad": {}}
        p = pred["rms_rad"]
        row["predicted_rms_roll_deg"] = None if p is None else float(np.degrees(p))
        row["predicted_rms_pitch_deg"] = row["predicted_rms_roll_deg"]
        row["predicted_contrib_deg"] = {k: (None if v is None else float(np.degrees(v)))
                                        for k, v in pred["contrib_rad"].items()}
        if p is not None:
            for axis, e in (("roll", ers), ("pitch", eps)):
                n_eff = stats.n_eff_from_data(e)
                row[f"check_{axis}"] = stats.rms_check(stats.rms(e), p, n_eff).as_dict()
        out["estimators"][name] = row
        if keep_traces:
            traces.setdefault("roll_err", {})[name] = er
            traces.setdefault("pitch_err", {})[name] = ep
    if keep_traces:
        traces["time"] = truth.time
        traces["scored"] = mask
        traces["turning"] = truth.turning
        traces["bias_est"] = np.concatenate(traces["bias_est"])
        traces["bias_true"] = np.concatenate(traces["bias_true"])
        out["traces"] = traces
    return out


# --------------------------------------------------------------------------- level 2

def level2_time_estimators(scenario: dict, tuned: bool = True) -> dict[str, tuple]:
    """Time-domain level-2 estimators with the analysis' parameters.

    Returns
    -------
    dict
        name -> (Level2Estimator, params for :func:`l2a.level2_error_rms`).
    """
    noise = errormodels.noise_model(scenario).level2
    sol = riccati.level2_kalman(noise.S_a, noise.R_x, noise.R_v)
    red_a = riccati.reduced_gains_from_full(sol.K)
    red_b = l2a.reduced_gains_optimal(noise)
    sc2 = scenario["level2"]
    mc = {"T": sc2["T_accel"], "T2": sc2["T_velocity"], "T1": sc2["T_position"]}
    out = {
        "kf_full": (l2.kalman_estimator(sol.K, "kf_full"), None),
        "kf_reduced": (l2.kalman_estimator(riccati.reduced_gain_matrix(**red_a), "kf_reduced"),
                       red_a),
        "kf_reduced_optimal": (l2.kalman_estimator(riccati.reduced_gain_matrix(**red_b),
                                                   "kf_reduced_optimal"), red_b),
        "mc": (l2.cascade_estimator(mc["T"], mc["T2"], mc["T1"], name="mc"), mc),
    }
    if tuned:
        t = tuning.tune_cascade(noise, start=(mc["T"], mc["T2"], mc["T1"]))
        p = {"T": t["T"], "T2": t["T2"], "T1": t["T1"]}
        out["mc_tuned"] = (l2.cascade_estimator(p["T"], p["T2"], p["T1"], name="mc_tuned"), p)
    return out


def _predicted_level2(name: str, params, noise) -> dict:
    key = "mc" if name.startswith("mc") else name
    return l2a.level2_error_rms(key, params, noise)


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


def _first_exceed(err: np.ndarray, thr: float, dt: float) -> np.ndarray:
    """Time (s) until ``err`` (runs, m) first exceeds ``thr``; the window length if never."""
    over = err > thr
    idx = np.where(over.any(axis=1), np.argmax(over, axis=1), err.shape[1])
    return idx * dt


def simulate_level2(scenario: dict, runs: int, seed: int, *, progress: Progress = _no_progress,
                    outage_durations=(30.0, 60.0, 120.0), outage_start: float | None = None,
                    threshold_m: float = 20.0, keep_traces: bool = False,
                    tuned: bool = True) -> dict:
    """Monte Carlo of level 2 (see the module docstring).

    Returns
    -------
    dict
        ``runs``, ``seed``, ``estimators``: {name: {``rms_x_m``, ``rms_v_mps``,
        ``predicted_rms_x_m``, ``predicted_rms_v_mps``}}, ``separation``:
        {name: {``rms_x_m``, ``rms_v_mps``, predicted, checks}} on the design
        error model, ``outage``: {``duration_s``, ``calibrated``/``uncalibrated``:
        {``final_error_m``, ``autonomy_s``}} for the longest outage and
        ``outages`` for every duration.
    """
    runs = int(runs)
    if runs < 1:
        raise ValueError(f"runs must be at least 1, got {runs}")
    threshold_m = positive("threshold_m", threshold_m)
    truth = flight_from_scenario(scenario, seed)
    imu_p = imu_params_from_scenario(scenario)
    gnss_p = gnss_params_from_scenario(scenario)
    noise = errormodels.noise_model(scenario)
    cfgs = level1_configs(scenario)
    ests = level2_time_estimators(scenario, tuned=tuned)
    dt_g = 1.0 / gnss_p.rate
    discs = {k: l2.discretize(e, dt_g) for k, (e, _) in ests.items()}
    disc_uncal = l2.discretize(ests["mc"][0], dt_g, coast_with_accel=False)
    chunk = int(scenario.get("montecarlo", {}).get("chunk_runs", 10))
    st = truth.stationary
    t_st0 = truth.time[np.argmax(st)]
    t_st1 = truth.time[len(st) - 1 - np.argmax(st[::-1])]
    if outage_start is None:
        outage_start = t_st0 + 2 * SETTLE_S
    durations = [positive("outage duration", d) for d in outage_durations]
    if outage_start + max(durations) > t_st1:
        raise ValueError(f"outages of up to {max(durations):g} s from {outage_start:g} s do not fit "
                         f"in the stationary leg ending at {t_st1:g} s")
    acc_x = {k: [] for k in ests}
    acc_v = {k: [] for k in ests}
    sep_x = {k: [] for k in ests}
    sep_v = {k: [] for k in ests}
    outage_err = {d: {"calibrated": [], "uncalibrated": []} for d in durations}
    tr = {"err_x": {k: [] for k in ests}, "meas_x": []}
    done = 0
    for ids in chunks(runs, chunk):
        imu = simulate_imu(truth, imu_p, seed, ids)
        gn = simulate_gnss(truth, gnss_p, seed, ids, invalid_fill=None)
        idx = gn.imu_index
        tg = gn.time
        scored = _scored_mask(truth)[np.minimum(idx, truth.n - 1)]
        ins = {}
        for variant, cfg in (("calibrated", cfgs["paper3_calibrated"]),
                             ("uncalibrated", replace(cfgs["paper3_calibrated"],
                                                      calibration=False))):
            att = l1.estimate(truth.time, imu.gyro, imu.accel, cfg, diagnostics=False)
            euler = np.stack([att.roll, att.pitch,
                              np.broadcast_to(truth.attitude[:, 2], att.roll.shape)], -1)
            r, v = strapdown_ned(truth.dt, imu.accel, euler, truth.position[0], truth.velocity[0])
            dX = r[:, idx, :2] - truth.position[idx, :2]
            dV = v[:, idx, :2] - truth.velocity[idx, :2]
            # Z1 = X_INS − X_SNS = ΔX − ζx (X_SNS = X + ζx)
            z = np.stack([r[:, idx, :2] - gn.pos[:, :, :2], v[:, idx, :2] - gn.vel[:, :, :2]], -1)
            ins[variant] = (np.moveaxis(dX, -1, 1), np.moveaxis(dV, -1, 1),
                            np.moveaxis(z, 2, 1))  # (R, 2 axes, m[, 2])
            del r, v, att
        dX, dV, z = ins["calibrated"]
        valid = gn.valid
        for name, disc in discs.items():
            y = l2.run_estimator(disc, z, valid)
            ex, ev = y[..., 0] - dX, y[..., 1] - dV
            acc_x[name].append(ex[..., scored].reshape(-1, int(scored.sum())))
            acc_v[name].append(ev[..., scored].reshape(-1, int(scored.sum())))
            if keep_traces:
                tr["err_x"][name].append(ex[:, 0])
        if keep_traces:
            tr["meas_x"].append(z[:, 0, :, 0] - dX[:, 0])
        # the design error model: Δȧ = ξ (S_a), same GNSS noise, same epochs
        x_, v_ = _design_model_errors(seed, ids, tg.size, dt_g, noise.level2.S_a)
        zeta_x = np.moveaxis(gn.pos_noise[..., :2], -1, 1)
        zeta_v = np.moveaxis(gn.vel_noise[..., :2], -1, 1)
        zm = np.stack([x_ - zeta_x, v_ - zeta_v], -1)
        for name, disc in discs.items():
            y = l2.run_estimator(disc, zm)
            sep_x[name].append((y[..., 0] - x_)[..., scored].reshape(-1, int(scored.sum())))
            sep_v[name].append((y[..., 1] - v_)[..., scored].reshape(-1, int(scored.sum())))
        # outages, paper's cascade (mc): calibrated vs uncalibrated
        disc = discs["mc"]
        for d in durations:
            win = (tg >= outage_start) & (tg < outage_start + d)
            vmask = valid & ~win
            for variant in ("calibrated", "uncalibrated"):
                dXv, _, zv = ins[variant]
                dd = disc if variant == "calibrated" else disc_uncal
                y = l2.run_estimator(dd, zv, vmask)
                e = np.linalg.norm(y[..., win, 0] - dXv[..., win], axis=1)  # horizontal (R, w)
                outage_err[d][variant].append(e)
        done += len(ids)
        progress("level 2", done, runs)
    out = {"runs": runs, "seed": seed, "estimators": {}, "separation": {}}
    for name, (_, params) in ests.items():
        pred = _predicted_level2(name, params, noise.level2)
        ex, ev = np.concatenate(acc_x[name]), np.concatenate(acc_v[name])
        out["estimators"][name] = {
            "rms_x_m": stats.rms(ex), "rms_v_mps": stats.rms(ev),
            "predicted_rms_x_m": pred["rms_x_m"], "predicted_rms_v_mps": pred["rms_v_mps"],
            "params": params}
        sx, sv = np.concatenate(sep_x[name]), np.concatenate(sep_v[name])
        row = {"rms_x_m": stats.rms(sx), "rms_v_mps": stats.rms(sv),
               "predicted_rms_x_m": pred["rms_x_m"], "predicted_rms_v_mps": pred["rms_v_mps"]}
        for key, e, p in (("x", sx, pred["rms_x_m"]), ("v", sv, pred["rms_v_mps"])):
            if p is not None:
                row[f"check_{key}"] = stats.rms_check(stats.rms(e), p,
                                                      stats.n_eff_from_data(e)).as_dict()
        out["separation"][name] = row
    outs = {}
    for d in durations:
        outs[f"{d:g}"] = {}
        for variant in ("calibrated", "uncalibrated"):
            e = np.concatenate(outage_err[d][variant])
            outs[f"{d:g}"][variant] = {
                "final_error_m": float(np.sqrt(np.mean(e[:, -1] ** 2))),
                "autonomy_s": float(np.median(_first_exceed(e, threshold_m, dt_g))),
                "autonomy_capped": bool(np.median(_first_exceed(e, threshold_m, dt_g)) >= d - dt_g),
            }
    longest = f"{max(durations):g}"
    out["outage"] = {"duration_s": max(durations), "start_s": outage_start,
                     "threshold_m": threshold_m, **outs[longest]}
    out["outages"] = outs
    if keep_traces:
        out["traces"] = {"time": gn.time, "scored": scored,
                         "err_x": {k: np.concatenate(v) for k, v in tr["err_x"].items()},
                         "meas_x": np.concatenate(tr["meas_x"])}
    return out
