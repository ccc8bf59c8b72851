"""The level-1 mission prediction: the linear step against the discrete filter, and the
prediction against the seeded Monte Carlo over exactly the samples scored."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from workbench.scenario import load_scenario
from workbench.models import discretize
from workbench.simulation import prediction, stats
from workbench.estimators import level1 as l1
from workbench.simulation import montecarlo as mc
from workbench.simulation.sensors import ImuParams, SensorErrors

# The default mission shortened (take-off, a 25° turn, an acceleration, the stationary leg)
# with the per-run constants switched off except the scale factors (which the prediction
# models): turn-on gyro and accelerometer biases and the accelerometer's in-run drift.
_SHORT = """
[imu.gyro]
turn_on_bias_dps = 0.0
[imu.accel]
turn_on_bias_mg = 0.0
bias_instability_ug = 0.0
[flight]
segments = [
  { label = "ground", duration_s = 10.0, speed_mps = 0.0, turbulence = false },
  { label = "takeoff", duration_s = 15.0, speed_mps = 22.0, transition_s = 15.0 },
  { label = "climb", duration_s = 20.0, climb_deg = 6.0, alpha_deg = 3.0, turbulence = true },
  { label = "level-off", duration_s = 10.0, climb_deg = 0.0, transition_s = 6.0 },
  { label = "turn-left", duration_s = 20.0, bank_deg = -25.0, transition_s = 3.0 },
  { label = "roll-out", duration_s = 10.0, bank_deg = 0.0, transition_s = 3.0 },
  { label = "decelerate", duration_s = 10.0, speed_mps = 20.0, transition_s = 10.0 },
  { label = "cruise-stationary", duration_s = 130.0, stationary = true },
]
"""


@pytest.fixture(scope="module")
def short_mission(tmp_path_factory):
    p = tmp_path_factory.mktemp("sc") / "short.toml"
    p.write_text(_SHORT)
    sc = load_scenario(p)
    return sc, mc.simulate_level1(sc, 8, 5, separation=False, keep_traces=True)


@pytest.mark.parametrize("name", [*mc.LEVEL1_ESTIMATORS, "av"])
def test_mission_prediction_agrees_with_the_monte_carlo(short_mission, name):
    row = short_mission[1]["estimators"][name]
    for axis in ("roll", "pitch"):
        chk = row[f"check_{axis}"]
        # the bound: 3 σ of the mean square over N_eff independent samples (stats.rms_bounds)
        assert chk["ok"], (name, axis, chk)
        assert chk["predicted"] == pytest.approx(row[f"predicted_rms_{axis}_rad"])
        # a real constraint, not a formality: ±15 % where noise dominates the scored leg;
        # kf2's error there is almost all deterministic (the transient of the turn and the
        # deceleration, common to every run), so N_eff estimated from the data is ~R and the
        # bound is wide, yet it still rejects the steady-state value (test below)
        assert chk["upper"] / chk["predicted"] < (1.15 if chk["n_eff"] > 300 else 1.75)


def test_steady_state_value_is_kept_and_fails_where_the_leg_is_transient(short_mission):
    # kf2 (slow PI loop) still carries the deceleration's pitch error on the scored leg:
    # the steady-state value is rejected by the same bound the mission prediction passes
    row = short_mission[1]["estimators"]["kf2"]
    chk = row["check_pitch"]
    steady = row["predicted_steady_rms_pitch_rad"]
    assert not stats.rms_check(chk["simulated"], steady, chk["n_eff"]).ok
    assert chk["ok"]


@pytest.mark.parametrize("name", ["aperiodic", "paper3", "astatic3"])
def test_connected_step_is_the_tustin_filter(name):
    # AV input to the error, gyros error-free: the linearised loop is F_d = Tustin(F) exactly
    dt, T = 0.005, 1.0
    cfg = l1.Level1Config(filter=name, T=T).validated()
    p = l1.compile_params(cfg, dt)
    Phi, Gam, _, _ = prediction.step_matrices(p, ImuParams.ideal(), 0, 1)
    n = 3000
    x = np.zeros(Phi.shape[1])
    a = np.zeros(n)
    a[1] = 1.0
    y = np.zeros(n)
    for k in range(1, n):
        x = Phi[prediction.CONNECTED] @ x + Gam[prediction.CONNECTED][:, 4] * a[k]
        y[k] = x[0]
    ref = scipy.signal.sosfilt(discretize.compensation_sos(name, T, dt), a)
    np.testing.assert_allclose(y, ref, atol=1e-12 * np.abs(ref).max() + 1e-15)


def test_steady_covariance_is_the_white_noise_response_of_the_filter():
    # accelerometer white noise only: P_∞ = σ² Σ h_k² with h the impulse response of F_d
    dt, T, N = 0.005, 1.0, 400e-6 * 9.80665
    imu = ImuParams(SensorErrors(drift_model="none"),
                    SensorErrors(noise_density=N, drift_model="none"))
    cfg = l1.Level1Config(filter="paper3", T=T).validated()
    p = l1.compile_params(cfg, dt)
    Phi, Gam, W, P0 = prediction.step_matrices(p, imu, 0, 1)
    Q = np.einsum("mik,k,mjk->mij", Gam, W, Gam)
    n = 6000
    mode = np.full(n, prediction.CONNECTED)
    var = prediction._lyapunov(Phi, Q, mode, np.zeros(n, dtype=np.int64), P0, 1)
    imp = np.zeros(n)
    imp[0] = 1.0
    h = scipy.signal.sosfilt(discretize.compensation_sos("paper3", T, dt), imp)
    assert var[-1] == pytest.approx(N**2 / dt / 9.80665**2 * np.sum(h**2), rel=1e-9)


def test_open_loop_form_is_not_predicted():
    cfg = l1.Level1Config(filter="paper3", gv_correction=False)
    assert "open-loop" in prediction.not_predicted_reason(cfg)
    assert prediction.not_predicted_reason(l1.Level1Config()) is None


def test_traces_hold_the_prediction_behind_the_rows_and_the_figure_draws_it(short_mission):
    from workbench.simulation import figures

    r = short_mission[1]
    tr = r["traces"]
    row = r["estimators"]["kf2"]
    mask = mc._mission_mask(flight_truth(short_mission[0]), row["settle_s"])
    p = tr["prediction"]["kf2"]["pitch"]
    assert np.sqrt(np.mean(p["mean"][mask] ** 2 + p["var"][mask])) == \
        pytest.approx(row["predicted_rms_pitch_rad"], rel=1e-12)
    fig = figures.mission_prediction_figure(r)
    assert len(fig.axes) == 2
    with pytest.raises(ValueError, match="no traces"):
        figures.mission_prediction_figure({"runs": 1})


def flight_truth(sc):
    from workbench.simulation.flight import flight_from_scenario

    return flight_from_scenario(sc, 5)


def test_row_of_an_estimator_outside_the_model_is_null_with_a_reason():
    acc = stats.MeanSquareAccumulator()
    acc.add(np.full((2, 50), 0.01))
    pred = {"rms_rad": 0.01, "contrib_rad": {"accel_noise": 0.01}}
    row = mc._rms_rows(acc, acc, pred, "open-loop form (no GV correction) not modelled",
                       np.ones(50, bool))
    assert row["predicted_rms_roll_rad"] is None and row["predicted_rms_pitch_rad"] is None
    assert "open-loop" in row["predicted_reason"]
    assert row["predicted_steady_rms_roll_rad"] == pytest.approx(0.01)
    assert "check_roll" not in row


# ------------------------------------------------------------- the engine, an independent route
@pytest.mark.parametrize("name, num, den", [
    ("paper3", lambda T: [3 * T, 1.0], lambda T: [T**3, 3 * T**2, 3 * T, 1.0]),
    ("aperiodic", lambda T: [1.0], lambda T: [T, 1.0]),
    ("butter2", lambda T: [1.0], lambda T: [T**2, np.sqrt(2.0) * T, 1.0]),
])
def test_engine_error_is_the_forced_response_of_the_transfer_functions(name, num, den):
    """The engine itself, not its linearised copy: level, at rest, gyro and accelerometer
    white noise only.  The error of x̂ = x_GV − F(x_GV − x_AV) is F e_AV + (1 − F) e_GV with
    e_GV the trapezoidal integral of the gyro noise (the Tustin integrator) and e_AV the
    accelerometer vertical's error; python-control's forced_response of the Tustin image of
    F(p), written here from the paper's formulas, on the same noise reproduces the engine's
    roll and pitch error after the start transient (40 T) to 1e-4 of its RMS (what is left
    is second order in the angles)."""
    import control

    from workbench.core.geometry import down_from_specific_force, roll_pitch_from_down

    rate, T, dur = 200.0, 1.0, 80.0
    dt = 1.0 / rate
    n = int(dur * rate)
    t = np.arange(n) * dt
    rng = np.random.default_rng(11)
    gyro = np.zeros((n, 3))
    accel = np.zeros((n, 3))
    accel[:, 2] = -9.80665
    gyro[:, :2] = 1e-3 * rng.standard_normal((n, 2))
    accel[:, :2] += 0.02 * rng.standard_normal((n, 2))
    res = l1.estimate(t, gyro, accel, l1.Level1Config(filter=name, T=T, calibration=False,
                                                      turn_threshold=None))
    est = roll_pitch_from_down(res.down)
    av = roll_pitch_from_down(down_from_specific_force(accel))
    Fd = control.sample_system(control.tf(num(T), den(T)), dt, method="tustin")
    late = t >= 40 * T
    for ax in (0, 1):        # roll from gyro x, pitch from gyro y
        w = gyro[:, ax]
        gv = np.concatenate([[0.0], np.cumsum(0.5 * dt * (w[1:] + w[:-1]))])
        ref = (control.forced_response(Fd, t, av[ax]).outputs
               + control.forced_response(1 - Fd, t, gv).outputs)
        rms = np.sqrt(np.mean(est[ax][late] ** 2))
        assert rms > 1e-5
        assert np.sqrt(np.mean((est[ax][late] - ref[late]) ** 2)) < 1e-4 * rms, (name, ax)


# ------------------------------------------------------------- the shipped scenario
RUNS_SHIPPED = 16


@pytest.fixture(scope="module")
def shipped():
    return mc.simulate_level1(load_scenario(None), RUNS_SHIPPED, 3, separation=False)


@pytest.mark.parametrize("name", [*mc.LEVEL1_ESTIMATORS, "av"])
def test_mission_prediction_on_the_shipped_scenario(shipped, name):
    """The shipped default, per-run constants on: on the scored leg the turn-on
    accelerometer bias is almost all of the predicted mean square (one draw per run), so
    the band is that of R samples (N_eff ≤ R/c²), and the Monte Carlo falls in it, scored
    and over the whole flight (N_eff of the scored samples, at most R/c²: conservative where
    the turns' deterministic error dominates); for the filters (c > 0.9) the prediction
    without the constants' variance is rejected by the same band (the test can fail)."""
    row = shipped["estimators"][name]
    R = RUNS_SHIPPED
    for axis in ("roll", "pitch"):
        c = row["predicted_constant_share"][axis]
        chk = row[f"check_{axis}"]
        assert c > 0.4 and chk["n_eff"] <= R / c**2 * (1 + 1e-9), (name, axis, c, chk)
        assert chk["ok"], (name, axis, chk)
        pred = row[f"predicted_rms_{axis}_rad"]
        assert chk["predicted"] == pytest.approx(pred)
        if c > 0.9:     # the filters: the constants' variance left out is rejected
            without = pred * np.sqrt(1.0 - c)
            assert not stats.rms_check(chk["simulated"], without, chk["n_eff"]).ok, (name, axis)
        fl = row[f"check_{axis}_flight"]
        assert fl["ok"], (name, axis, fl)
        assert fl["predicted"] == pytest.approx(row[f"predicted_rms_{axis}_rad_flight"])
        assert fl["simulated"] == pytest.approx(row[f"rms_{axis}_rad_flight"])
    assert shipped["estimators"]["gv"]["predicted_rms_roll_rad_flight"] is None
