"""Seeded Monte Carlo of the double-deck system and the frequency-separation check.

One seed fixes everything (streams in :mod:`workbench.simulation`).  Runs are
processed in chunks (``montecarlo.chunk_runs``) so memory grows with the chunk,
not with the run count; a chunk's runs are identical to the same runs of a
one-shot Monte Carlo.  All errors are estimate minus truth.

Level 1 (:func:`simulate_level1`)
    The mission truth feeds the IMU model; every level-1 estimator runs on the
    same measurements.  ``estimators`` scores roll/pitch over the mission's
    stationary leg (calm straight level cruise) after each estimator's settling
    time (5 × its slowest closed-loop time constant, capped so that 60 s stay
    scored): this is the flight as flown, transients of the preceding turn
    included, and its ``predicted_*`` is the mission prediction for exactly those
    samples (:mod:`workbench.simulation.prediction`: the estimator's deterministic
    error along the truth plus the covariance propagated through the flight with
    the turn disconnection switching as the engine switches it; the steady-state
    value is kept as ``predicted_steady_*``).  ``separation`` is the
    frequency-separation check proper: the same sensors on a steady cruise long enough for every
    estimator to settle, against the covariance analysis of
    :func:`workbench.analysis.covariance.level1_error_rms` for the same noise
    spectra, plus the accelerometer-bias floor ``σ_ab/g`` (a constant AV error
    passes F(0) = 1 unchanged) — the per-run constants that are not part of the
    spectral model (scale factors) are outside it.

    Level-1 errors are scored every :data:`SCORE_STEP_S` (20 Hz; every sample of
    the truth is still simulated and estimated).  A mean square over a subset of
    a process's samples is unbiased; the estimators' errors are correlated over
    their time constants (≥ 0.1 s), so the 200 Hz samples in between add almost
    no information, and the white part of the accelerometer vertical's error
    (independent from sample to sample) only loses precision it has in excess.
    The ``N_eff`` of every check is computed from the scored samples themselves,
    so its tolerance accounts for the decimation.

Level 2 (:func:`~workbench.simulation.montecarlo_level2.simulate_level2`)
    Strapdown in NED with the level-1 attitude (paper's scheme with in-flight
    calibration and turn disconnection; true yaw), GNSS differences
    ``Z1 = X_INS − X_SNS`` and ``Z2 = V_INS − V_SNS`` per horizontal axis at the
    GNSS epochs, and the estimators of :mod:`workbench.models.level2`.  The
    error is ``ΔX̂ − ΔX`` with ``ΔX = X_INS − X``.  ``estimators`` is the full
    system (Δa from attitude errors through gravity, sensor biases, scale
    factors) over the stationary leg; ``separation`` runs the same discrete
    estimators on the design error model (``Δȧ = ξ`` with the scenario's
    ``S_a``, white GNSS noise of the scenario's σ) long enough to settle, against
    :func:`workbench.analysis.level2.level2_error_rms`.

Autonomy
    GNSS outages of the given lengths start 5 s before the first turn after the
    stationary leg (the paper's case: during a turn the AV is disconnected and
    the GV runs on the gyros alone).  During an outage every estimator coasts on
    the model.  "Calibrated" = level 1 with in-flight gyro calibration and
    level 2 coasting on its Δâ; "uncalibrated" = level 1 without calibration,
    the GV running on the raw gyros in turns, and no Δâ.  ``autonomy_s`` is the
    median over runs of the time until the horizontal error first exceeds the
    threshold (the outage length if never).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numba
import numpy as np

from workbench.analysis import covariance, designs
from workbench.analysis import gnss_errors as ge
from workbench.models import errormodels, filters
from workbench.simulation import chunks, scoring, stats
from workbench.estimators import level1 as l1
from workbench.simulation.flight import (FlightProfile, Segment, Turbulence, flight_from_scenario,
                                         generate_flight)
from workbench.simulation.sensors import ImuParams, imu_params_from_scenario, simulate_imu
from workbench.core.constants import G0
from workbench.core.validate import positive
from workbench.scenario import Scenario, ScenarioLike, as_scenario

__all__ = [
    "LEVEL1_ESTIMATORS",
    "level1_estimator_configs",
    "simulate_level1",
    "steady_cruise",
    "Envelope",
]

#: Minimum settling time skipped at the start of a scored window (s).
SETTLE_S = 30.0
#: Interval between the scored samples of the level-1 errors (s); see the module docstring.
SCORE_STEP_S = 0.05
#: Length of the scored window of the separation check after settling (s).
SEPARATION_WINDOW_S = 600.0
#: Cap of the level-2 separation settling time (s); a slower estimator is flagged by its N_eff.
MAX_SETTLE_L2_S = 2000.0

LEVEL1_ESTIMATORS = ("aperiodic", "paper3", "astatic3", "kf2", "paper3_calibrated")

Progress = Callable[[str, int, int], None]


def no_progress(msg: str, done: int, total: int) -> None:
    pass


def deferred(workers: int, local: Callable[[], dict], remote, *args):
    """A callable giving ``local()``, or, with ``workers > 1`` outside a worker process,
    ``remote(*args, no_progress)`` started now in one spawned worker.

    ``local`` reuses what the caller has built; ``remote`` rebuilds it from picklable
    inputs (the level-1 configurations hold filter closures).  Both use the run's own
    random streams, so the result is the same bits either way; the worker reports no
    progress.
    """
    import multiprocessing

    if int(workers) > 1 and multiprocessing.parent_process() is None:
        from workbench.core.processes import spawn_pool

        pool = spawn_pool(1)
        fut = pool.submit(remote, *args, no_progress)

        def result():
            try:
                return fut.result()
            finally:
                pool.shutdown()
        return result
    return local


def scenario_gnss_errors(scenario: Scenario, ideal: bool) -> ge.GnssErrors:
    """The scenario's GNSS error model; with ``ideal`` its white part only."""
    gerr = ge.gnss_errors(scenario)
    if ideal:
        gerr = ge.GnssErrors(S_a=gerr.S_a, R_x=gerr.R_x, R_v=gerr.R_v, rate=gerr.rate)
    return gerr


def check_runs(runs) -> int:
    if isinstance(runs, bool) or int(runs) != runs or runs < 1:
        raise ValueError(f"runs must be at least 1, got {runs!r}")
    return int(runs)


def level1_estimator_configs(scenario: Scenario) -> dict[str, l1.Level1Config]:
    """The level-1 estimators compared in the simulation, by name.

    ``kf2`` is designed from this scenario's level-1 noise
    (:func:`workbench.analysis.designs.level1_filter`).

    The plain filters run without calibration and without turn disconnection
    (the paper's Fig. 2); ``paper3_calibrated`` is filter (1) with in-flight
    calibration, GV correction and turn disconnection (Fig. 3), with the
    scenario's ``[level1.calibration]`` and ``[level1.turns]`` settings.
    """
    T = positive("level1.T", scenario.level1.T)
    base = l1.config_from_scenario(scenario, T=T, calibration=False, turn_threshold=None)
    cal, turns = scenario.level1.calibration, scenario.level1.turns
    thr = np.deg2rad(turns.yaw_rate_threshold_dps) if turns.enabled else None
    tau = float(cal.tau)
    return {
        "aperiodic": replace(base, filter="aperiodic"),
        "paper3": replace(base, filter="paper3"),
        "astatic3": replace(base, filter="astatic3"),
        "kf2": replace(base, filter=designs.level1_filter(
            "kf2", errormodels.noise_model(scenario).level1)),
        "paper3_calibrated": replace(base, filter="paper3", calibration=True,
                                     calibration_tau=tau, turn_threshold=thr).validated(),
    }


def _slowest_time_constant(cfg: l1.Level1Config) -> float:
    num, den = filters.coefficients(cfg.filter, cfg.T)
    if cfg.calibration:
        num, den = covariance.calibrated_coefficients(num, den, cfg.calibration_tau)
    return float(1.0 / np.min(np.abs(np.roots(den).real)))


def settle_time(tau_slow: float) -> float:
    return max(SETTLE_S, 5.0 * tau_slow)


def stationary_window(truth) -> tuple[float, float]:
    st = truth.stationary
    if not np.any(st):
        raise ValueError("the scenario's flight has no segment marked stationary")
    t = truth.time
    return float(t[np.argmax(st)]), float(t[len(st) - 1 - np.argmax(st[::-1])])


def _mission_mask(truth, settle_s: float, min_window_s: float = 60.0) -> np.ndarray:
    t0, t1 = stationary_window(truth)
    start = min(t0 + settle_s, t1 - min_window_s)
    return truth.stationary & (truth.time >= start) & _scored(truth)


def _scored(truth) -> np.ndarray:
    """Every ``SCORE_STEP_S``-th sample (one in ``round(SCORE_STEP_S·f)``, at least 1)."""
    step = max(1, int(round(SCORE_STEP_S * truth.rate_hz)))
    return np.arange(truth.n) % step == 0


@numba.njit(cache=True, parallel=True)
def _tilt_errors_kernel(down, roll_t, pitch_t):  # pragma: no cover - compiled
    R, n = down.shape[0], down.shape[1]
    er = np.empty((R, n))
    ep = np.empty((R, n))
    for r in numba.prange(R):  # element-wise: the same numbers on any number of threads
        for k in range(n):
            a, b = scoring.tilt_pair(down[r, k, 0], down[r, k, 1], down[r, k, 2], roll_t[k],
                                     pitch_t[k])
            er[r, k] = a
            ep[r, k] = b
    return er, ep


def _tilt_errors(down: np.ndarray, attitude: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wrapped roll and pitch errors (rad, (R, n)) of down vectors (R, n, 3) vs the truth.

    Same as ``wrap_angle(roll_pitch_from_down(down) - truth)`` (:mod:`workbench.core.geometry`),
    in one compiled pass: kept compiled because the Monte Carlo calls it on every chunk of
    runs, where the numpy form makes several (R, n) temporaries and is about 2.5x slower
    (16 runs x 120 000 samples).
    """
    d = np.ascontiguousarray(down, dtype=float)
    return _tilt_errors_kernel(d, np.ascontiguousarray(attitude[:, 0]),
                               np.ascontiguousarray(attitude[:, 1]))


def steady_cruise(scenario: Scenario, duration_s: float) -> FlightProfile:
    """A calm straight level cruise at the speed of the scenario's stationary leg."""
    truth = flight_from_scenario(scenario, 0, turbulence=False)
    t0, _ = stationary_window(truth)
    V = float(truth.speed[np.searchsorted(truth.time, t0)])
    return FlightProfile(segments=(Segment("steady-cruise", positive("duration_s", duration_s),
                                           speed=V, climb=0.0, bank=0.0, stationary=True),),
                         initial_speed=V, turbulence=Turbulence(enabled=False))


class Envelope:
    """Running mean and standard deviation over runs of errors sampled on a time grid."""

    def __init__(self, n: int):
        self.count = 0
        self.s1 = np.zeros(n)
        self.s2 = np.zeros(n)

    def add(self, x: np.ndarray) -> None:
        self.count += x.shape[0]
        for row in x:  # run by run: independent of the chunk size
            self.s1 += row
            self.s2 += row**2

    def result(self) -> dict:
        mean = self.s1 / self.count
        var = np.maximum(self.s2 / self.count - mean**2, 0.0)
        return {"mean": mean, "std": np.sqrt(var), "rms": np.sqrt(self.s2 / self.count)}


def imu_params(scenario: Scenario, ideal: bool) -> ImuParams:
    return ImuParams.ideal() if ideal else imu_params_from_scenario(scenario)


def _accel_floor(params: ImuParams) -> float:
    """1-σ per-run constant accelerometer bias (turn-on and slow drift), m/s²."""
    return float(np.hypot(np.ravel(params.accel.turn_on_sigma)[0],
                          np.ravel(params.accel.drift_sigma)[0]))


def _level1_prediction(cfg: l1.Level1Config, noise: errormodels.NoiseModel,
                       accel_bias_sigma: float) -> dict:
    """Analytic RMS (rad) of one tilt axis, with the accelerometer-bias floor added."""
    tau = cfg.calibration_tau if cfg.calibration else None
    r = covariance.level1_error_rms(cfg.filter, cfg.T, noise.level1, calibration_tau=tau)
    contrib = dict(r.contrib)
    contrib["accel_bias"] = accel_bias_sigma / G0
    total = None if r.rms is None else float(np.hypot(r.rms, contrib["accel_bias"]))
    return {"rms_rad": total, "contrib_rad": contrib}


def _av_prediction(noise: errormodels.NoiseModel, rate_hz: float, floor: float) -> dict:
    """The AV alone: white accelerometer noise per sample (σ = sqrt(S f)) and the bias floor."""
    white = float(np.sqrt(noise.level1.S_av * rate_hz))
    return {"rms_rad": float(np.hypot(white, floor / G0)),
            "contrib_rad": {"accel_noise": white, "accel_bias": floor / G0}}


def acc_pair() -> tuple[stats.MeanSquareAccumulator, stats.MeanSquareAccumulator]:
    return stats.MeanSquareAccumulator(), stats.MeanSquareAccumulator()


def _prediction_for(name: str, cfgs: dict, noise, rate_hz: float, floor: float) -> dict | None:
    """The analytic prediction of a level-1 estimator or meter (None for the GV alone)."""
    if name in cfgs:
        return _level1_prediction(cfgs[name], noise, floor)
    if name == "av":
        return _av_prediction(noise, rate_hz, floor)
    return None


def _rms_rows(er: stats.MeanSquareAccumulator, ep: stats.MeanSquareAccumulator,
              pred: dict | None, mission=None, mask: np.ndarray | None = None) -> dict:
    """RMS rows (rad) against the steady-state ``pred`` or, given ``mission`` (a
    :class:`~workbench.simulation.prediction.MissionPrediction` or the reason why the
    estimator is not predicted), against the mission prediction over ``mask``."""
    row = {"rms_roll_rad": er.rms(), "rms_pitch_rad": ep.rms()}
    p = None if pred is None else pred["rms_rad"]
    steady = None if p is None else float(p)
    row["predicted_rms_roll_rad"] = row["predicted_rms_pitch_rad"] = steady
    if pred is not None:
        row["predicted_contrib_rad"] = {k: (None if v is None else float(v))
                                        for k, v in pred["contrib_rad"].items()}
    if p is None:
        return _per_run(row, er, ep)
    # per-run constants (accelerometer bias, turn-on gyro bias, scale factors) are one
    # sample per run: with a variance share c of them N_eff ≤ R/c² (Gaussian mean-square
    # variance); the data alone cannot see this when few runs happen to draw small constants
    const = sum((v or 0.0) ** 2 for k, v in pred["contrib_rad"].items()
                if k in ("accel_bias", "gyro_turn_on_bias")) / p**2
    axes = {"roll": (er, p, const), "pitch": (ep, p, const)}
    if mission is not None:
        row["predicted_steady_rms_roll_rad"] = row["predicted_steady_rms_pitch_rad"] = steady
        if isinstance(mission, str):
            row["predicted_rms_roll_rad"] = row["predicted_rms_pitch_rad"] = None
            row["predicted_reason"] = mission
            return _per_run(row, er, ep)
        pr_, pp_ = mission.rms(mask)
        # the mission's constant share holds the turn-on biases and the scale factors
        cr, cp = mission.constant_share(mask)
        row["predicted_rms_roll_rad"] = float(pr_)
        row["predicted_rms_pitch_rad"] = float(pp_)
        row["predicted_constant_share"] = {"roll": cr, "pitch": cp}
        row["predicted_source"] = f"mission ({mission.mean_source} mean + covariance)"
        axes = {"roll": (er, pr_, min(1.0, cr)), "pitch": (ep, pp_, min(1.0, cp))}
    for axis, (e, pa, c) in axes.items():
        n_eff = e.n_eff()
        if c > 0:
            n_eff = min(n_eff, e.R / c**2)
        row[f"check_{axis}"] = stats.rms_check(e.rms(), pa, n_eff).as_dict()
    return _per_run(row, er, ep)


def _per_run(row: dict, er: stats.MeanSquareAccumulator,
             ep: stats.MeanSquareAccumulator) -> dict:
    """``rms_roll_rad_per_run``, ``rms_pitch_rad_per_run``: each run's RMS (rad), shape (R,)."""
    row["rms_roll_rad_per_run"] = er.rms_per_run()
    row["rms_pitch_rad_per_run"] = ep.rms_per_run()
    return row


def _flight_rows(row: dict, er: stats.MeanSquareAccumulator, ep: stats.MeanSquareAccumulator,
                 mission, flight: np.ndarray, runs: int) -> None:
    """``predicted_rms_*_rad_flight`` (the mission prediction over the whole flight, exactly
    the samples of ``rms_*_rad_flight``) and ``check_*_flight`` beside ``rms_*_rad_flight``.

    The flight's N_eff: that of the scored samples (``er``/``ep``, where the random part
    is almost all of the mean square), at most ``R/c²`` with ``c`` the per-run
    constants' share of the flight's predicted mean square (one draw per run).  Over
    the flight the deterministic error of the turns (the same in every run) is most of
    the mean square, so the band is conservative: it is that of the random part alone
    at least, and leaves room for the second-order effect of the noise on the mean in
    the turns, which the mission model (mean of the error-free run plus covariance)
    does not have.
    """
    if mission is None or isinstance(mission, str):
        row["predicted_rms_roll_rad_flight"] = row["predicted_rms_pitch_rad_flight"] = None
        return
    pr_, pp_ = mission.rms(flight)
    cr, cp = mission.constant_share(flight)
    row["predicted_rms_roll_rad_flight"] = float(pr_)
    row["predicted_rms_pitch_rad_flight"] = float(pp_)
    for axis, e, pa, c in (("roll", er, pr_, cr), ("pitch", ep, pp_, cp)):
        n_eff = e.n_eff()
        if c > 0:
            n_eff = min(n_eff, runs / min(1.0, c) ** 2)
        sim = row[f"rms_{axis}_rad_flight"]
        row[f"check_{axis}_flight"] = stats.rms_check(sim, pa, n_eff).as_dict()


def _mission_predictions(truth, cfgs: dict, params: ImuParams) -> dict:
    """{name: MissionPrediction or the reason it is not predicted} incl. ``av``."""
    from workbench.simulation import prediction

    out: dict = {}
    for name, cfg in cfgs.items():
        reason = prediction.not_predicted_reason(cfg)
        out[name] = reason if reason else prediction.predict_level1(truth, cfg, params)
    out["av"] = prediction.predict_av(truth, params)
    return out


def _level1_pass(truth, imu, cfgs, masks, diagnostics_from: str | None,
                 flight: np.ndarray | None = None, keep_full: bool = False):
    """Run every configuration on one chunk.

    Returns ``scored`` {name: (roll err, pitch err) restricted to ``masks[name]``},
    ``sums`` {name: [Σ roll², Σ pitch², count] over ``flight``} (if ``flight``) and, with
    ``keep_full``,
    ``full`` {name: (roll err, pitch err, result)} — otherwise each estimator's
    full-length arrays are dropped as soon as they are scored.
    """
    scored, sums, full = {}, {}, {}

    def score(name, down, res):
        # one compiled pass: the scored window and the flight sums, no (R, n) arrays
        er, ep, s = scoring.tilt_scores(down, truth.attitude, masks[name], flight)
        scored[name] = (er, ep)
        if flight is not None:
            sums[name] = s
        if keep_full:
            full[name] = (*_tilt_errors(down, truth.attitude), res)

    for name, cfg in cfgs.items():
        res = l1.estimate(truth.time, imu.gyro, imu.accel, cfg,
                          diagnostics=(name == diagnostics_from))
        score(name, res.down, res)
        if name == diagnostics_from:
            for meter, d in (("gv", res.gv_down), ("av", res.av_down)):
                score(meter, d, None)
        del res
    return scored, sums, (full if keep_full else None)


def simulate_level1(scenario: ScenarioLike, runs: int, seed: int, *,
                    progress: Progress = no_progress,
                    keep_traces: bool = False, ideal: bool = False,
                    separation: bool = True, workers: int = 1) -> dict:
    """Monte Carlo of the level-1 estimators (see the module docstring).

    Parameters
    ----------
    scenario : Scenario, dict, path or None
        A loaded scenario (anything :func:`workbench.scenario.as_scenario` takes).
    runs, seed : int
        Monte Carlo size and root seed.
    keep_traces : bool
        Also return time histories for the figures (``traces``): mean/σ/RMS
        envelopes of every estimator's roll and pitch error, the first run's
        errors, the calibrated estimator's bias estimate with the true bias, and
        the mission prediction (``prediction``: {name: {axis: {``mean`` (rad),
        ``var`` (rad²)}}}).
    ideal : bool
        Error-free sensors (the estimators keep the scenario's design model).
    separation : bool
        Also run the steady-cruise frequency-separation check.
    workers : int
        With 2 or more, the separation check runs in a spawned worker process while
        this one runs the mission (same result; its progress is not reported).

    Returns
    -------
    dict
        In SI (angles in rad; :class:`workbench.simulation.results.MonteCarloResult`
        wraps it, the shell writes the CLI's degree document):
        ``runs``, ``seed``, ``estimators`` (mission stationary leg):
        {name: {``rms_roll_rad``, ``rms_pitch_rad``, ``predicted_rms_roll_rad``,
        ``predicted_rms_pitch_rad`` (the mission prediction of
        :mod:`workbench.simulation.prediction` for exactly the samples scored; None with
        ``predicted_reason`` for an estimator outside its model),
        ``predicted_steady_rms_roll_rad``, ``predicted_steady_rms_pitch_rad`` (the
        steady-state covariance analysis), ``predicted_source``,
        ``predicted_contrib_rad`` (steady-state shares), ``check_roll``,
        ``check_pitch``, ``settle_s``, ``rms_roll_rad_flight``,
        ``rms_pitch_rad_flight`` (whole flight after ``SETTLE_S``),
        ``rms_roll_rad_per_run``, ``rms_pitch_rad_per_run`` (each run's RMS over the
        scored samples, arrays of shape (runs,))}} incl. ``gv`` and ``av``
        (the meters alone); ``separation``: the same rows on the steady cruise.
    """
    runs = check_runs(runs)
    scenario = as_scenario(scenario)
    truth = flight_from_scenario(scenario, seed)
    params = imu_params(scenario, ideal)
    noise = errormodels.noise_model(scenario)
    cfgs = level1_estimator_configs(scenario)
    taus = {k: _slowest_time_constant(c) for k, c in cfgs.items()}
    settle = {k: settle_time(v) for k, v in taus.items()} | {"gv": SETTLE_S, "av": SETTLE_S}
    masks = {k: _mission_mask(truth, s) for k, s in settle.items()}
    chunk = int(scenario.montecarlo.chunk_runs)
    floor = _accel_floor(params)
    acc = {k: acc_pair() for k in [*cfgs, "gv", "av"]}
    flight = (truth.time >= SETTLE_S) & _scored(truth)
    flight_ms = {k: np.zeros(3) for k in acc}
    env = {k: (Envelope(truth.n), Envelope(truth.n)) for k in acc} if keep_traces else None
    first: dict = {}
    done = 0
    sep = deferred(workers, lambda: _separation_level1(
        scenario, runs, seed, params, noise, cfgs, taus, floor, ideal, progress),
        _separation_level1_of, scenario, runs, seed, ideal) if separation else None
    for ids in chunks(runs, chunk):
        imu = simulate_imu(truth, params, seed, ids)
        scored, sums, full = _level1_pass(truth, imu, cfgs, masks, diagnostics_from="paper3",
                                          flight=flight, keep_full=keep_traces)
        for k, (er, ep) in scored.items():
            acc[k][0].add(er)
            acc[k][1].add(ep)
            flight_ms[k] += sums[k]
        del scored
        if keep_traces:
            for k, (er, ep, _res) in full.items():
                env[k][0].add(er)
                env[k][1].add(ep)
                if not first.get(k):
                    first[k] = (er[0], ep[0])
            if "bias" not in first:
                res = full["paper3_calibrated"][2]
                first["bias"] = (res.gyro_bias[0], imu.errors.gyro_bias[0], res.turning[0])
        del full, imu
        done += len(ids)
        progress("level 1", done, runs)
    out = {"runs": runs, "seed": seed, "ideal": bool(ideal), "estimators": {}}
    mission = {} if ideal else _mission_predictions(truth, cfgs, params)
    for name, (er, ep) in acc.items():
        pred = _prediction_for(name, cfgs, noise, truth.rate_hz, floor)
        row = _rms_rows(er, ep, None if ideal else pred, mission.get(name), masks[name])
        sr, sp, cnt = flight_ms[name]
        row["rms_roll_rad_flight"] = float(np.sqrt(sr / cnt))
        row["rms_pitch_rad_flight"] = float(np.sqrt(sp / cnt))
        if not ideal:
            _flight_rows(row, er, ep, mission.get(name), flight, runs)
        row["settle_s"] = settle[name]
        out["estimators"][name] = row
    if sep is not None:
        out["separation"] = sep()
    if keep_traces:
        out["traces"] = {
            "time": truth.time, "turning": truth.turning, "stationary": truth.stationary,
            "roll": {k: v[0].result() for k, v in env.items()},
            "pitch": {k: v[1].result() for k, v in env.items()},
            "first_run": {k: v for k, v in first.items() if k != "bias"},
            "bias_est": first["bias"][0], "bias_true": first["bias"][1],
            "bias_turning": first["bias"][2],
            "truth_attitude": truth.attitude,
            "prediction": {k: {"roll": {"mean": v.mean_roll, "var": v.var_roll},
                               "pitch": {"mean": v.mean_pitch, "var": v.var_pitch}}
                           for k, v in mission.items() if not isinstance(v, str)},
        }
    return out


def _separation_level1_of(scenario: Scenario, runs, seed, ideal, progress):
    """:func:`_separation_level1` with its inputs built from the scenario (what a
    worker process is sent: the configurations hold filter closures)."""
    params = imu_params(scenario, ideal)
    cfgs = level1_estimator_configs(scenario)
    taus = {k: _slowest_time_constant(c) for k, c in cfgs.items()}
    return _separation_level1(scenario, runs, seed, params, errormodels.noise_model(scenario),
                              cfgs, taus, _accel_floor(params), ideal, progress)


def _separation_level1(scenario: Scenario, runs, seed, params, noise, cfgs, taus, floor, ideal,
                       progress):
    duration = max(settle_time(t) for t in taus.values()) + SEPARATION_WINDOW_S
    profile = steady_cruise(scenario, duration)
    truth = generate_flight(profile, float(scenario.imu.rate_hz), turbulence=False)
    scored = _scored(truth)
    masks = {k: (truth.time >= settle_time(t)) & scored for k, t in taus.items()}
    masks["gv"] = masks["av"] = (truth.time >= SETTLE_S) & scored
    chunk = int(scenario.montecarlo.chunk_runs)
    acc = {k: acc_pair() for k in [*cfgs, "gv", "av"]}
    done = 0
    for ids in chunks(runs, chunk):
        # an independent stream: runs offset so the check never reuses the mission's noise
        imu = simulate_imu(truth, params, seed, [int(i) + 1_000_000 for i in ids])
        scored = _level1_pass(truth, imu, cfgs, masks, diagnostics_from="paper3")[0]
        for k, (er, ep) in scored.items():
            acc[k][0].add(er)
            acc[k][1].add(ep)
        del scored, imu
        done += len(ids)
        progress("level 1 separation check", done, runs)
    out = {"duration_s": duration}
    for name, (er, ep) in acc.items():
        pred = _prediction_for(name, cfgs, noise, truth.rate_hz, floor)
        out[name] = _rms_rows(er, ep, None if ideal else pred)
        out[name]["settle_s"] = settle_time(taus[name]) if name in taus else SETTLE_S
    return out
