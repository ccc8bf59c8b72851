"""Monte Carlo of both levels: reproducibility, error-free sensors, frequency separation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.scenario import load_scenario
from workbench.shell.jsonout import dumps
from workbench.models import level2 as l2
from workbench.simulation import montecarlo as mc
from workbench.simulation import montecarlo_level2 as mc2


@pytest.fixture(scope="module")
def quiet_scenario(tmp_path_factory):
    # No turn-on biases and no scale-factor errors (per-run constants that are not part
    # of the spectral model): the errors are then driven by the stochastic sources only,
    # so N_eff is large (thousands) and the comparison with the analysis is sharp.
    p = tmp_path_factory.mktemp("sc") / "quiet.toml"
    p.write_text("[imu.gyro]\nturn_on_bias_dps = 0.0\nscale_factor_ppm = 0.0\n"
                 "[imu.accel]\nturn_on_bias_mg = 0.0\nbias_instability_ug = 0.0\n"
                 "scale_factor_ppm = 0.0\n")
    return load_scenario(p)


@pytest.fixture(scope="module")
def level1_quiet(quiet_scenario):
    return mc.simulate_level1(quiet_scenario, 4, 7)


@pytest.mark.parametrize("name", ["aperiodic", "paper3", "astatic3", "kf2", "paper3_calibrated",
                                  "av"])
def test_level1_frequency_separation(level1_quiet, name):
    e = level1_quiet["separation"][name]
    for axis in ("roll", "pitch"):
        chk = e[f"check_{axis}"]
        assert chk["ok"], (name, axis, chk)
        assert chk["n_eff"] > 200  # the bound is a real constraint, not a formality


def test_level1_separation_with_default_sensors_includes_the_accelerometer_floor():
    r = mc.simulate_level1(load_scenario(), 4, 3)
    for name in ("paper3", "kf2"):
        row = r["separation"][name]
        # the per-run constant accelerometer bias dominates: σ_ab/g with σ_ab = hypot(5 mg,
        # 36 µg) (turn-on and in-run bias of the scenario), i.e. hypot(5e-3, 36e-6) rad ≈ 0.29°
        assert row["predicted_contrib_rad"]["accel_bias"] == pytest.approx(
            np.hypot(5e-3, 36e-6), rel=1e-6)
        assert row["check_roll"]["ok"] and row["check_pitch"]["ok"]


@pytest.fixture(scope="module")
def level2_run():
    # white GNSS errors: the position errors decorrelate in tens of seconds, so N_eff is large
    return mc2.simulate_level2(load_scenario("white_gnss"), 4, 3, outage_durations=(30.0,),
                              tuned=False)


@pytest.fixture(scope="module")
def level2_gm_run():
    # the default receiver: Gauss-Markov position error (tau 180 s) in truth and analysis
    return mc2.simulate_level2(load_scenario(), 6, 3, outage_durations=(30.0,), tuned=False)


@pytest.mark.parametrize("name", ["kf_full", "kf_reduced_optimal", "mc"])
def test_level2_frequency_separation(level2_run, name):
    s = level2_run["separation"][name]
    assert s["check_x"]["ok"] and s["check_v"]["ok"], s
    assert s["check_x"]["n_eff"] > 100 and s["check_v"]["n_eff"] > 1000


@pytest.mark.parametrize("name", ["kf_full", "kf_unaugmented", "kf_reduced", "mc"])
def test_level2_separation_with_gauss_markov_gnss_errors(level2_gm_run, name):
    s = level2_gm_run["separation"][name]
    assert s["check_x"]["ok"] and s["check_v"]["ok"], s
    assert s["check_x"]["n_eff"] > 10 and s["check_v"]["n_eff"] > 100


def test_level2_augmented_kf_beats_the_unaugmented_with_gm_errors(level2_gm_run):
    sep = level2_gm_run["separation"]
    assert sep["kf_full"]["predicted_discrete_rms_x_m"] < sep["kf_unaugmented"][
        "predicted_discrete_rms_x_m"]
    assert sep["kf_full"]["rms_x_m"] < sep["kf_unaugmented"]["check_x"]["lower"]


def test_level2_discrete_prediction_converges_to_the_continuous_analysis():
    est = mc2.level2_time_estimators(load_scenario(), tuned=False)["kf_reduced_optimal"][0]
    from workbench.analysis.level2 import level2_error_rms
    from workbench.models.errormodels import noise_model
    n = noise_model(load_scenario()).level2
    red = mc2.level2_time_estimators(load_scenario(), tuned=False)["kf_reduced_optimal"][1]
    cont = level2_error_rms("kf_reduced_optimal", red, n).to_dict()
    errs = []
    for dt in (0.02, 0.01):
        P = l2.discrete_error_covariance(l2.discretize(est, dt), n.S_a, n.R_x, n.R_v)
        errs.append(abs(np.sqrt(P[1, 1]) - cont["rms_v_mps"]))
    assert errs[1] < errs[0] and errs[1] / cont["rms_v_mps"] < 0.01


def test_level2_full_kf_is_best_on_the_design_model(level2_run, level2_gm_run):
    sep = level2_run["separation"]
    kf = sep["kf_full"]["check_x"]
    for name in ("kf_reduced_optimal", "mc"):
        assert sep[name]["rms_x_m"] > kf["lower"]
    sep = level2_gm_run["separation"]
    for name in ("kf_unaugmented", "kf_reduced", "kf_reduced_optimal", "mc"):
        assert sep[name]["predicted_discrete_rms_x_m"] > sep["kf_full"][
            "predicted_discrete_rms_x_m"]


def test_error_free_sensors_reproduce_the_truth(quiet_scenario):
    r = mc.simulate_level1(quiet_scenario, 2, 5, ideal=True)
    rows = {k: v for k, v in r["separation"].items() if isinstance(v, dict)}
    assert len(rows) == 7
    for name, row in rows.items():  # steady cruise: no linear acceleration
        assert max(row["rms_roll_rad"], row["rms_pitch_rad"]) < np.radians(1e-9), name


def test_same_seed_same_numbers_different_seed_different(quiet_scenario):
    a = dumps(mc.simulate_level1(quiet_scenario, 2, 11, separation=False))
    b = dumps(mc.simulate_level1(quiet_scenario, 2, 11, separation=False))
    c = json.loads(dumps(mc.simulate_level1(quiet_scenario, 2, 12, separation=False)))
    assert a == b
    assert json.loads(a)["estimators"]["paper3"]["rms_roll_rad"] != \
        c["estimators"]["paper3"]["rms_roll_rad"]


def test_bad_runs():
    with pytest.raises(ValueError, match="runs must be at least 1"):
        mc.simulate_level1(load_scenario(), 0, 1)
    with pytest.raises(ValueError, match="do not fit"):
        mc2.simulate_level2(load_scenario(), 1, 1, outage_durations=(1000.0,))


def test_design_model_sampler_has_the_exact_covariance():
    # Var ΔV(t) = S_a t³/3 and Var ΔX(t) = S_a t⁵/20 for ΔV̇ = Δa, Δȧ = ξ from rest
    S_a, dt, m = 2.0, 0.5, 40
    x, v = mc2._design_model_errors(5, np.arange(400), m, dt, S_a)
    t = m * dt
    rel = np.sqrt(2 / v[..., -1].size)  # relative std of a variance estimate
    assert np.var(v[..., -1]) == pytest.approx(S_a * t**3 / 3, rel=4 * rel)
    assert np.var(x[..., -1]) == pytest.approx(S_a * t**5 / 20, rel=4 * rel)


def test_calibration_estimates_the_tilt_plane_gyro_bias():
    """The calibrated scheme's bias estimate converges to the observable part of the true bias.

    Closed-form noise of the estimate (``workbench.estimators.level1``, calibration of time
    constant τ on filter (1) at T): var = S_av/(2τ²T) + S_g/(2τ).
    """
    from workbench.models.errormodels import noise_model
    from workbench.estimators.level1 import down_from_roll_pitch

    sc = load_scenario()
    r = mc.simulate_level1(sc, 1, 2, keep_traces=True, separation=False)
    tr = r["traces"]
    n = noise_model(sc).level1
    tau, T = sc["level1"]["calibration"]["tau"], sc["level1"]["T"]
    sigma = np.sqrt(n.S_av / (2 * tau**2 * T) + n.S_g / (2 * tau))
    t = tr["time"]
    k = np.searchsorted(t, 455.0)  # end of the stationary leg, 200 s after the last turn
    d = down_from_roll_pitch(tr["truth_attitude"][k, 0], tr["truth_attitude"][k, 1])
    b = tr["bias_true"][k]
    b_perp = b - np.dot(b, d) * d            # the part the AV can see
    err = tr["bias_est"][k] - b_perp
    assert np.all(np.abs(err[:2]) < 5 * sigma), (np.degrees(err), np.degrees(sigma))
    assert np.max(np.abs(b_perp[:2])) > 10 * sigma  # a real bias was there to be found


def test_calibration_extends_autonomy_when_the_gyro_bias_matters(tmp_path):
    """An outage across a turn with a 0.5 °/s gyro turn-on bias: the uncalibrated GV runs
    on the raw gyros in the turn and the INS error grows much faster."""
    p = tmp_path / "bias.toml"
    p.write_text("[imu.gyro]\nturn_on_bias_dps = 0.5\n")
    r = mc2.simulate_level2(load_scenario(p), 4, 1, outage_durations=(30.0,), tuned=False,
                           separation=False)
    for est in ("mc", "kf_full"):
        row = r["outages"][est]["30"]
        assert row["calibrated"]["autonomy_s"] > row["uncalibrated"]["autonomy_s"], row
        assert row["calibrated"]["final_error_m"] < 0.5 * row["uncalibrated"]["final_error_m"]


def test_tilt_error_kernel_equals_wrapped_roll_pitch_difference():
    """The compiled scorer is ``wrap(roll_pitch(down) − truth)``, roll through ±180° included."""
    from workbench.estimators.level1 import down_from_roll_pitch, roll_pitch
    from workbench.simulation.montecarlo import _tilt_errors
    rng = np.random.default_rng(5)
    n = 4000
    truth = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.5, 1.5, n),
                             np.zeros(n)])
    est = truth[:, :2] + rng.normal(0.0, 0.3, (3, n, 2))            # errors wrap near ±180°
    down = down_from_roll_pitch(est[..., 0], est[..., 1])
    er, ep = _tilt_errors(down, truth)
    r, p = roll_pitch(down)
    wrap = lambda a: (a + np.pi) % (2 * np.pi) - np.pi              # noqa: E731
    np.testing.assert_allclose(er, wrap(r - truth[:, 0]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(ep, wrap(p - truth[:, 1]), rtol=0, atol=1e-12)
    assert np.abs(er).max() <= np.pi and np.abs(er).max() > 0.5


# ------------------------------------------------------- the result object and the CLI document
def _doc(level: str, out: dict):
    from workbench.shell.documents import simulate_document
    from workbench.simulation.results import MonteCarloResult

    res = MonteCarloResult.from_simulation(level, out)
    return res, simulate_document(res)


@pytest.mark.parametrize("part", ["estimators", "separation"])
def test_level1_si_arrays_are_the_document_degrees(level1_quiet, part):
    res, doc = _doc("level1", level1_quiet)
    names = res.names(part)
    assert names == [k for k, v in doc[part].items() if isinstance(v, dict)]
    for q in ("roll", "pitch"):
        rad = res.rms(q, part)
        np.testing.assert_array_equal(np.rad2deg(rad),
                                      [doc[part][n][f"rms_{q}_deg"] for n in names])
        pred = [res.rows(part)[n][f"predicted_rms_{q}_rad"] for n in names]
        assert [None if p is None else float(np.rad2deg(p)) for p in pred] == \
            [doc[part][n][f"predicted_rms_{q}_deg"] for n in names]
        per_run = res.rms_per_run(q, part)
        assert per_run.shape == (len(names), res.runs) == (len(names), 4)
        # equal samples per run: the pooled RMS is the quadratic mean of the runs'
        np.testing.assert_allclose(np.sqrt(np.mean(per_run**2, axis=1)), rad, rtol=1e-12)
        assert not any(k.endswith("_per_run") for r in doc[part].values()
                       if isinstance(r, dict) for k in r)
    if part == "estimators":
        for n in names:
            row = res.estimators[n]
            assert float(np.rad2deg(row["rms_roll_rad_flight"])) == \
                doc[part][n]["rms_roll_deg_flight"]
            assert doc[part][n].get("check_roll") == row.get("check_roll")  # checks stay in rad


def test_level2_si_arrays_are_the_document_values(level2_run):
    res, doc = _doc("level2", level2_run)
    for part in ("estimators", "separation"):
        names = res.names(part)
        for q, key in (("x", "rms_x_m"), ("v", "rms_v_mps")):
            np.testing.assert_array_equal(res.rms(q, part), [doc[part][n][key] for n in names])
            per_run = res.rms_per_run(q, part)
            assert per_run.shape == (len(names), 4)
            np.testing.assert_allclose(np.sqrt(np.mean(per_run**2, axis=1)), res.rms(q, part),
                                       rtol=1e-12)
    assert doc["outage"] == res.outage and doc["level"] == "level2"
    with pytest.raises(ValueError, match="no quantity"):
        res.rms("roll")


def test_result_table_and_dict_are_si(level1_quiet, level2_run):
    import pandas as pd

    res = _doc("level1", level1_quiet)[0]
    for part in ("estimators", "separation"):
        t = res.table(part)
        assert isinstance(t, pd.DataFrame) and list(t.index) == res.names(part)
        np.testing.assert_array_equal(t["rms_roll_rad"].to_numpy(), res.rms("roll", part))
        np.testing.assert_array_equal(t["rms_pitch_rad"].to_numpy(), res.rms("pitch", part))
    d = res.to_dict()
    assert d["level"] == "level1" and d["runs"] == 4
    assert d["estimators"]["paper3"]["rms_roll_rad_per_run"] == \
        res.rms_per_run("roll")[res.names().index("paper3")].tolist()
    json.dumps(d)
    res2 = _doc("level2", level2_run)[0]
    t2 = res2.table()
    assert list(t2.index) == res2.names()
    np.testing.assert_array_equal(t2["rms_x_m"].to_numpy(), res2.rms("x"))
    assert res2.check("kf_full")


def test_result_plot_is_a_figure():
    import matplotlib.figure
    import matplotlib.pyplot as plt

    from workbench.simulation.results import MonteCarloResult

    res = MonteCarloResult.from_simulation("level1", mc.simulate_level1(
        load_scenario(), 1, 2, keep_traces=True, separation=False))
    fig = res.plot("calibration")
    try:
        assert isinstance(fig, matplotlib.figure.Figure)
    finally:
        plt.close(fig)
    bare = MonteCarloResult.from_simulation("level1", {**res.to_dict(), "traces": None})
    with pytest.raises(ValueError, match="no traces"):
        bare.plot()
