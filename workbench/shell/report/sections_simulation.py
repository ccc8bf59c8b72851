"""Report sections 5 and 6: time-domain simulation and GNSS-outage autonomy.

Both sections share one level-1 and one level-2 Monte Carlo (``opts.runs``,
``opts.seed``), computed once per report (:func:`simulations`).  Every verdict
is computed from the Monte Carlo numbers shown beside it.
"""

from __future__ import annotations

import functools
import math

from workbench.shell.report.content import Figure, Paragraph, Section, Table

__all__ = ["section_simulation", "section_autonomy", "simulations", "NOT_WORSE_TOL",
           "AUTONOMY_GAIN"]

#: "not worse than" tolerance on an RMS ratio (the Monte Carlo spread is shown separately).
NOT_WORSE_TOL = 0.05
#: Ratio of autonomy times that counts as a "significant" increase.
AUTONOMY_GAIN = 1.5

_PAPER = {
    "calibration": ("“… it is expedient to carry out periodic or continuous flight's calibration "
                    "of MMAVS and correction of GV on the information about the estimated values "
                    "of the parameters of angular orientation.” (Fig. 3)"),
    "autonomy": ("“Flight's calibration of the block of inertial sensors with simultaneous "
                 "correction of MMAVS significantly increases the autonomous operation time of "
                 "the navigation system of an unmanned aerial vehicle.”"),
    "level1_vs_kf": ("“… not even worse than the scheme of optimal Kalman filtration.” "
                     "(level 1, simulation)"),
    "level2_vs_kf": ("“… is not inferior to the scheme of optimal Kalman filtration, but even "
                     "exceeds the quality of filtration of the noise components of the SNS.” "
                     "(level 2, simulation)"),
}


def _g(x, spec: str = ".3g") -> str:
    return "—" if x is None or not math.isfinite(x) else format(x, spec)


@functools.lru_cache(maxsize=4)
def simulations(runs: int, seed: int, scenario: str | None) -> tuple[dict, dict]:
    """The level-1 and level-2 Monte Carlo behind sections 5 and 6 (cached per report):
    the ``simulate`` documents (degrees) with their traces (SI) for the figures."""
    from workbench.scenario import as_scenario
    from workbench.shell.documents import simulate_document
    from workbench.simulation import montecarlo, montecarlo_level2
    from workbench.simulation.results import MonteCarloResult

    sc = as_scenario(scenario)
    r1 = MonteCarloResult.from_simulation(
        "level1", montecarlo.simulate_level1(sc, runs, seed, keep_traces=True))
    r2 = MonteCarloResult.from_simulation(
        "level2", montecarlo_level2.simulate_level2(sc, runs, seed, keep_traces=True))
    return simulate_document(r1, traces=True), simulate_document(r2, traces=True)


def _check_cell(row: dict, key: str) -> str:
    c = row.get(key)
    if not c:
        return "—"
    lo, hi = c['lower'] / c['predicted'], c['upper'] / c['predicted']
    return f"{c['ratio']:.3f} [{lo:.2f}, {hi:.2f}] " \
           f"{'ok' if c['ok'] else 'OUTSIDE'}"


def section_simulation(opts, progress):
    """Section 5: Fig. 2 / Fig. 3 / Fig. 5 analogues and the frequency-separation tables."""
    from workbench.shell.report.build import SECTION_TITLES, Finding
    from workbench.simulation import figures

    progress(f"simulation: Monte Carlo, {opts.runs} runs, seed {opts.seed}")
    r1, r2 = simulations(opts.runs, opts.seed, opts.scenario)
    s = Section(SECTION_TITLES[4])
    s.add(Paragraph(
        "The default mission (take-off, climb, turns of 20–30° bank, accelerations, turbulence, a "
        "calm stationary cruise leg) flown with the MPU-6050 sensor model; every estimator sees "
        "the "
        f"same measurements; {r1['runs']} Monte Carlo runs, seed {r1['seed']}. Errors are estimate "
        "minus truth. The plain filters run as in the paper's Fig. 2 (no calibration, no turn "
        "disconnection); paper3_calibrated adds in-flight gyro calibration, GV correction and "
        "turn disconnection (Fig. 3)."))
    s.add(Figure.of(figures.fig2_level1(r1),
                 caption="Fig. 2 analogue: level-1 roll and pitch error, RMS over the runs."))
    s.add(Figure.of(figures.fig3_calibration(r1),
                 caption="Fig. 3 analogue: with and without in-flight calibration; the bias "
                         "estimates of the first run against the simulated biases."))
    rows = [[name, _g(m["rms_roll_deg"]), _g(m["predicted_rms_roll_deg"]),
             _check_cell(m, "check_roll"), _g(m["rms_pitch_deg"]), _g(m["predicted_rms_pitch_deg"]),
             _check_cell(m, "check_pitch"), _g(m.get("predicted_steady_rms_roll_deg"))]
            for name, m in r1["estimators"].items() if m.get("predicted_rms_roll_deg") is not None]
    s.add(Table(["estimator", "roll MC (deg)", "roll predicted", "MC/predicted [3σ bounds]",
                 "pitch MC", "pitch predicted", "MC/predicted [3σ bounds]", "steady-state value"],
                rows,
                caption="Level-1 mission prediction over the scored stationary leg (after each "
                        "estimator's settling time): the estimator's deterministic error along the "
                        "truth (its own recursion on error-free sensors, turn disconnection "
                        "included) plus the noise covariance propagated through the flight, "
                        "switching where the scheme switches; predicted RMS = √mean(m² + P) over "
                        "exactly the samples scored. The steady-state value ignores the transient "
                        "the leg inherits from the turns and accelerations before it."))
    rows = [[name, _g(m["rms_roll_deg_flight"]), _g(m["predicted_rms_roll_deg_flight"]),
             _check_cell(m, "check_roll_flight"), _g(m["rms_pitch_deg_flight"]),
             _g(m["predicted_rms_pitch_deg_flight"]), _check_cell(m, "check_pitch_flight")]
            for name, m in r1["estimators"].items()
            if m.get("predicted_rms_roll_deg_flight") is not None]
    s.add(Table(["estimator", "roll MC, whole flight (deg)", "predicted",
                 "MC/predicted [3σ bounds]", "pitch MC", "predicted", "MC/predicted [3σ bounds]"],
                rows,
                caption="The same prediction over the whole flight (the samples of the whole-"
                        "flight RMS). The per-run constants (turn-on biases, scale factors) are "
                        "one draw per run: their share c of the predicted mean square bounds "
                        "the effective number of samples by R/c², which sets the bounds."))
    s.add(Figure.of(figures.mission_prediction_figure(r1),
                 caption="Mission prediction (mean ± σ band) against the Monte Carlo mean ± σ. "
                         "Inside turns the per-axis covariance over-states σ of the calibrated "
                         "scheme: the tilt error turns with the heading, which it does not model."))
    rows = []
    for name, m in r1["estimators"].items():
        sep = r1["separation"][name]
        rows.append([name, _g(m["rms_roll_deg_flight"]), _g(m["rms_roll_deg"]),
                     _g(sep["rms_roll_deg"]),
                     _g(sep["predicted_rms_roll_deg"]), _check_cell(sep, "check_roll"),
                     _g(sep["rms_pitch_deg"]), _check_cell(sep, "check_pitch")])
    s.add(Table(["estimator", "roll RMS whole flight (deg)", "roll RMS stationary leg",
                 "steady cruise: roll MC", "predicted", "MC/predicted [3σ bounds]",
                 "pitch MC", "MC/predicted [3σ bounds]"], rows,
                caption="Level-1 frequency-separation table. Steady cruise: the same sensors on a "
                        "calm cruise long enough for every estimator to settle, against the "
                        "covariance analysis for the same noise spectra plus the "
                        "accelerometer-bias "
                        "floor σ_ab/g; bounds from the χ² distribution with the N_eff estimated "
                        "from the errors' autocorrelation."))
    s.add(Figure.of(figures.fig5_level2(r2),
                 caption="Fig. 5 analogue: level-2 estimation of the INS coordinate error."))
    rows_x, rows_v = [], []
    for name, m in r2["estimators"].items():
        sep = r2["separation"][name]
        rows_x.append([name, _g(m["rms_x_m"]), _g(m["rms_v_mps"]), _g(sep["rms_x_m"]),
                       _g(sep.get("predicted_discrete_rms_x_m")), _g(sep["predicted_rms_x_m"]),
                       _check_cell(sep, "check_x")])
        rows_v.append([name, _g(sep["rms_v_mps"]), _g(sep.get("predicted_discrete_rms_v_mps")),
                       _g(sep.get("predicted_rms_v_mps")), _check_cell(sep, "check_v")])
    s.add(Table(["estimator", "system x (m)", "system v (m/s)", "model x MC",
                 "x predicted (discrete)", "x predicted (continuous)", "MC/discrete [bounds]"],
                rows_x,
                caption="Level-2 table, position. System: the full simulation (strapdown with the "
                        "level-1 attitude) over the stationary leg. Model: the same discrete "
                        "estimators on the design error model (Δȧ = ξ, S_a of the scenario, white "
                        "GNSS noise), against the exact discrete-time covariance and the "
                        "continuous analysis of `compare`; their difference is the 5 Hz "
                        "sampling."))
    s.add(Table(["estimator", "model v MC", "v predicted (discrete)", "v predicted (continuous)",
                 "MC/discrete [bounds]"], rows_v,
                caption="Level-2 table, velocity, on the design error model as above."))

    findings = []
    e1 = r1["separation"]
    ratio = e1["paper3"]["rms_roll_deg"] / e1["kf2"]["rms_roll_deg"]
    findings.append(Finding(
        "Level-1 accuracy is not worse than Kalman filtering (simulation)", _PAPER["level1_vs_kf"],
        f"steady cruise, default sensors: paper3 roll {e1['paper3']['rms_roll_deg']:.3f}° vs kf2 "
        f"{e1['kf2']['rms_roll_deg']:.3f}° (ratio {ratio:.3f}); both dominated by the "
        f"accelerometer-bias floor {e1['paper3']['predicted_contrib_deg']['accel_bias']:.3f}°.",
        "confirmed, because the accelerometer floor dominates both" if ratio <= 1 + NOT_WORSE_TOL
        else f"not confirmed: {ratio:.2f}× the Kalman filter's error",
        short=f"steady cruise: {ratio:.3f}× kf2's roll error"))
    m1 = r1["estimators"]
    cal, unc = m1["paper3_calibrated"]["rms_roll_deg_flight"], m1["paper3"]["rms_roll_deg_flight"]
    findings.append(Finding(
        "In-flight calibration and GV correction reduce the error", _PAPER["calibration"],
        f"whole-flight roll RMS: {cal:.3g}° with calibration, GV correction and turn "
        f"disconnection vs {unc:.3g}° for paper3 alone (ratio {cal / unc:.2f}).",
        "confirmed" if cal < unc else "not confirmed",
        short=f"whole-flight roll {cal:.3g}° against {unc:.3g}°"))
    sep2 = r2["separation"]
    best = "mc_tuned" if "mc_tuned" in sep2 else "mc"
    rx = sep2[best]["rms_x_m"] / sep2["kf_full"]["rms_x_m"]
    rv = sep2[best]["rms_v_mps"] / sep2["kf_full"]["rms_v_mps"]
    findings.append(Finding(
        "The level-2 cascade is not inferior to Kalman filtering (simulation)",
        _PAPER["level2_vs_kf"],
        f"Monte Carlo on the design model: {best} / kf_full = {rx:.3f} (position), {rv:.3f} "
        f"(velocity).",
        "confirmed" if max(rx, rv) <= 1 + NOT_WORSE_TOL else
        f"not confirmed: the tuned cascade is {max(rx, rv):.2f}× the optimal filter's error",
        short=f"{best}: x {rx:.2f}×, v {rv:.2f}× kf_full"))
    return s, findings


def section_autonomy(opts, progress):
    """Section 6: GNSS outages after calibrated and uncalibrated operation."""
    from workbench.shell.report.build import SECTION_TITLES, Finding
    from workbench.simulation import figures

    progress("GNSS-outage autonomy")
    _, r2 = simulations(opts.runs, opts.seed, opts.scenario)
    o = r2["outage"]
    s = Section(SECTION_TITLES[5])
    s.add(Paragraph(
        f"GNSS is lost {o['start_s']:g} s into the mission, 5 s before the first turn after the "
        "stationary leg (in the turn the AV is disconnected and the attitude runs on the gyros). "
        "During the outage every level-2 estimator coasts on the error model. Calibrated: level 1 "
        "with in-flight gyro calibration and level 2 coasting on its acceleration-error estimate "
        "Δâ; uncalibrated: no gyro calibration and no Δâ. Autonomy: median over the runs of the "
        f"time until the horizontal error first exceeds {o['threshold_m']:g} m."))
    rows = []
    for est, byd in r2["outages"].items():
        for d, row in byd.items():
            c, u = row["calibrated"], row["uncalibrated"]
            rows.append([est, d, _g(c["final_error_m"]), _g(c["autonomy_s"]) +
                         (" (never exceeded)" if c["autonomy_capped"] else ""),
                         _g(u["final_error_m"]), _g(u["autonomy_s"]) +
                         (" (never exceeded)" if u["autonomy_capped"] else "")])
    s.add(Table(["estimator", "outage (s)", "calibrated: final error (m)", "autonomy (s)",
                 "uncalibrated: final error (m)", "autonomy (s)"], rows))
    s.add(Figure.of(figures.autonomy_figure(r2),
                 caption=f"Horizontal error during the {o['duration_s']:g} s outage, "
                         "RMS over runs."))
    c, u = o["calibrated"]["autonomy_s"], o["uncalibrated"]["autonomy_s"]
    gain = c / u if u > 0 else math.inf
    verdict = ("confirmed" if gain >= AUTONOMY_GAIN else
               "not significant" if gain > 1 else "not confirmed")
    finding = Finding(
        "Calibration significantly increases the autonomous operation time", _PAPER["autonomy"],
        f"{o['duration_s']:g} s outage, paper's cascade: autonomy {c:.3g} s calibrated vs "
        f"{u:.3g} s "
        f"uncalibrated (×{gain:.2f}); final error {o['calibrated']['final_error_m']:.3g} m vs "
        f"{o['uncalibrated']['final_error_m']:.3g} m.",
        f"{verdict} (threshold ×{AUTONOMY_GAIN:g})",
        short=f"{c:.3g} s calibrated against {u:.3g} s (×{gain:.2f})")
    return s, [finding]
