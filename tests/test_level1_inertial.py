"""The paper's formula in the gyro-propagated frame (:mod:`workbench.estimators.level1.inertial`).

* A sensor that does not rotate: the frame never turns, and the estimate is the
  paper's linear formula ``x̂ = x_GV − F(x_GV − x_AV)`` per component, exactly
  (against ``scipy.signal.lfilter`` of the Tustin ``F``).
* A sinusoidal horizontal acceleration ``A sin ωt`` while the sensor spins about
  the vertical at Ω: the tilt error is ``|F(jω)|·A/g`` (small angle) whatever Ω —
  the filter acts in a frame that does not turn (to 1e-3: Tustin warping and the small-angle
  approximation) — while a body-frame filter sees
  the disturbance at ω ± Ω.
* Gyro bias: a known constant is removed exactly; the start-up rest estimate is
  the mean over the rest.
* The SOS discretisation keeps ``F_d(1) = 1`` where the coefficient form loses it.
* BROAD: the form beats the body-frame scheme on the trials where the sensor turns
  while it is accelerated (10, 27).
"""

from __future__ import annotations

import dataclasses

import warnings

import numpy as np
import pytest
import scipy.signal

from workbench.models import filters
from workbench.models import discretize
from workbench.estimators.level1.inertial import estimate_inertial, initial_rest_bias

G = 9.80665


def _tilted_static(n, dt, roll=0.3, pitch=-0.2):
    d = np.array([-np.sin(pitch), np.sin(roll) * np.cos(pitch), np.cos(roll) * np.cos(pitch)])
    return np.arange(n) * dt, d


def test_non_rotating_sensor_gives_the_papers_linear_formula_exactly():
    rng = np.random.default_rng(1)
    n, dt, T = 6000, 0.01, 1.5
    t, d = _tilted_static(n, dt)
    f = -G * d + rng.normal(0.0, 0.3, (n, 3))             # AV noise, m/s²
    est = estimate_inertial(t, np.zeros((n, 3)), f, filter="paper3", T=T)
    F = discretize.compensation("paper3", T, dt)
    x_av = -f
    x = x_av[0] - scipy.signal.lfilter(F.b, F.a, x_av[0] - x_av, axis=0)
    np.testing.assert_allclose(est, x / np.linalg.norm(x, axis=1, keepdims=True),
                               rtol=0, atol=1e-10)


@pytest.mark.parametrize("spin_dps", [0.0, 90.0, 360.0])
def test_error_from_a_horizontal_oscillation_is_F_of_jw_whatever_the_spin(spin_dps):
    """Level sensor spinning about the vertical at Ω; world acceleration A sin ωt north.

    Small-angle tilt error ≈ |F(jω)|·A/g in steady state: the same for every Ω."""
    dt, T, A, w = 0.005, 1.0, 0.5, 2 * np.pi * 0.5
    n = int(60.0 / dt)
    t = np.arange(n) * dt
    Om = np.deg2rad(spin_dps)
    psi = Om * t
    a_n = np.column_stack([A * np.sin(w * t), np.zeros(n), np.zeros(n)])
    # body = yaw psi about down; f_b = C_bn (a_n - g_n), g_n = [0, 0, G]
    c, s = np.cos(psi), np.sin(psi)
    fx = c * a_n[:, 0] + s * a_n[:, 1]
    fy = -s * a_n[:, 0] + c * a_n[:, 1]
    f = np.column_stack([fx, fy, -G * np.ones(n)])
    gyro = np.column_stack([np.zeros(n), np.zeros(n), Om * np.ones(n)])
    est = estimate_inertial(t, gyro, f, filter="paper3", T=T)
    err = np.arccos(np.clip(est[:, 2], -1, 1))            # truth: down = +z in the body
    tail = t > 30.0
    num, den = filters.coefficients("paper3", T)
    gain = abs(np.polyval(num, 1j * w) / np.polyval(den, 1j * w))
    predicted_rms = gain * A / G / np.sqrt(2)
    assert np.sqrt(np.mean(err[tail] ** 2)) == pytest.approx(predicted_rms, rel=1e-3)
    if spin_dps == 360.0:
        # the body-frame scheme (same F, T) does not keep |F(jω)|: it filters at ω ± Ω
        from workbench.estimators import level1
        cfg = level1.Level1Config(filter="paper3", T=T, gv_correction=True,
                                  calibration=False).validated()
        body = level1.estimate(t, gyro, f, cfg).down.reshape(n, 3)
        e_body = np.arccos(np.clip(body[:, 2], -1, 1))
        assert abs(np.sqrt(np.mean(e_body[tail] ** 2)) / predicted_rms - 1) > 0.2


def test_known_gyro_bias_is_removed_and_rest_bias_is_the_rest_mean():
    rng = np.random.default_rng(2)
    n, dt, T = 4000, 0.01, 2.0
    t, d = _tilted_static(n, dt)
    f = np.tile(-G * d, (n, 1))
    b = np.deg2rad([0.5, -0.3, 0.2])
    gyro = b + rng.normal(0.0, 1e-3, (n, 3))
    rest = np.zeros(n, bool)
    rest[:1000] = True
    est_b = initial_rest_bias(gyro, rest, 1 / dt)
    np.testing.assert_allclose(est_b, gyro[:1000].mean(0), rtol=0, atol=1e-15)
    assert initial_rest_bias(gyro, np.zeros(n, bool), 1 / dt) is None
    exact = estimate_inertial(t, gyro, f, T=T, gyro_bias=b)
    none = estimate_inertial(t, np.full((n, 3), 0.0), f, T=T)
    # with the bias removed, the residual rate noise (1e-3 rad/s) leaves a tiny tilt
    assert np.degrees(np.arccos(np.clip(exact @ d, -1, 1))).max() < 0.05
    assert np.abs(none - d).max() < 1e-12
    # an unremoved 0.5 deg/s bias is a ramp in frame I: filter (1) (astatism 2) rejects it
    # in steady state, the aperiodic filter (astatism 1) keeps a lag ~ T * bias
    drift_p3 = estimate_inertial(t, gyro, f, filter="paper3", T=T)
    drift_ap = estimate_inertial(t, gyro, f, filter="aperiodic", T=T)
    e3 = np.degrees(np.arccos(np.clip(drift_p3[-500:] @ d, -1, 1))).mean()
    ea = np.degrees(np.arccos(np.clip(drift_ap[-500:] @ d, -1, 1))).mean()
    # the vertical seen in I turns at |b_⊥| (the bias across gravity): a ramp of that rate
    lag = np.degrees(T * np.linalg.norm(b - (b @ d) * d))   # velocity error T·rate of 1/(Tp+1)
    assert e3 < 0.1 * lag and ea == pytest.approx(lag, rel=0.02)


@pytest.mark.parametrize("T", [10.0, 100.0, 1000.0])
def test_sos_form_keeps_unit_dc_gain_where_the_coefficient_form_loses_it(T):
    dt = 0.005
    sos = discretize.compensation_sos("paper3", T, dt)
    dc = np.prod(np.sum(sos[:, :3], axis=1) / np.sum(sos[:, 3:], axis=1))
    assert dc == pytest.approx(1.0, abs=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        F = discretize.compensation("paper3", min(T, 10.0), dt)
    if T == 10.0:   # where (b, a) is still usable, both are the same filter
        w = np.linspace(1e-4, np.pi, 400)
        h_sos = scipy.signal.sosfreqz(sos, worN=w)[1]
        h_ba = scipy.signal.freqz(F.b, F.a, worN=w)[1]
        assert np.abs(h_sos - h_ba).max() < 1e-5


@pytest.mark.parametrize("kw, needle", [
    ({"T": 0.0}, "T"),
    ({"t": np.r_[0.0, 0.01, 0.005, 0.03]}, "uniformly"),
    ({"gyro": np.zeros((3, 3))}, "same number"),
    ({"accel": np.zeros((4, 3))}, "zero"),
    ({"gyro_bias": np.zeros(2)}, "gyro_bias"),
    ({"filter": "nope"}, "nope"),
])
def test_bad_input_names_the_problem(kw, needle):
    args = {"t": np.arange(4) * 0.01, "gyro": np.zeros((4, 3)),
            "accel": np.tile([0.0, 0.0, -G], (4, 1)), "T": 1.0} | kw
    t, g, a = args.pop("t"), args.pop("gyro"), args.pop("accel")
    with pytest.raises(ValueError, match=needle):
        estimate_inertial(t, g, a, **args)


@pytest.mark.parametrize("trial", ["10", "27"])
def test_broad_turning_while_accelerated_beats_the_body_frame_scheme(data_dir, trial):
    """Trials where the sensor turns while it is accelerated: the frame matters.

    Same F, same T (tuned on the rotation trials 02/07 for the body-frame scheme)."""
    from workbench.evaluation import replay as R
    from workbench.data import read_recording
    path = next((data_dir / "broad").glob(f"{trial}_*.hdf5"))
    rec = read_recording(path)
    res = R.replay(rec, estimators=["paper3_inertial", "paper3_cal_nogate", "av"], peers=(),
                   level2=False)
    e = {k: v["rms_inclination_deg"] for k, v in res.estimators.items()}
    assert e["paper3_inertial"] < 0.5 * e["paper3_cal_nogate"] < e["av"], e
    assert res.outputs["paper3_inertial"].info["inertial_gyro_bias_dps"] is not None  # at rest
    assert res.to_dict()["tuning"]["inertial_gyro_bias_dps"] is not None


# ------------------------------------------------------------------ the whole scheme in frame I
from workbench.estimators.level1.inertial import (  # noqa: E402
    SchemeSettings,
    estimate_inertial_scheme,
)


def _scheme(t, gyro, accel, **kw):
    """``estimate_inertial_scheme`` with the settings of :class:`SchemeSettings` in ``kw``
    gathered into its record (the rest passed as they are)."""
    names = {f.name for f in dataclasses.fields(SchemeSettings)}
    st = SchemeSettings(**{k: kw.pop(k) for k in list(kw) if k in names})
    return estimate_inertial_scheme(t, gyro, accel, scheme=st, **kw)


def test_scheme_without_calibration_or_turns_is_the_formula():
    """The sequential kernel with both options off equals the vectorised formula."""
    rng = np.random.default_rng(3)
    n, dt = 20000, 0.01
    t, d = _tilted_static(n, dt)
    f = -G * d + rng.normal(0.0, 0.3, (n, 3))
    g = np.array([0.3, -0.5, 1.0]) + rng.normal(0.0, 0.01, (n, 3))   # turning all the time
    a = estimate_inertial(t, g, f, T=1.5)
    b, bias, turning = _scheme(t, g, f, T=1.5)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)
    assert not turning.any() and np.all(bias == 0.0)


def test_calibration_converges_to_the_bias_across_the_vertical():
    """Static tilted sensor, gyro bias b: the estimate tends to b − (b·d)d (the part the
    vertical can see); the component along gravity is unobservable and stays at 0."""
    rng = np.random.default_rng(4)
    n, dt, tau = 30000, 0.01, 20.0
    t, d = _tilted_static(n, dt)
    b = np.deg2rad([0.5, -0.3, 0.2])
    g = b + rng.normal(0.0, 1e-3, (n, 3))
    f = -G * d + rng.normal(0.0, 0.05, (n, 3))
    down, bias, _ = _scheme(t, g, f, T=1.0, calibration_tau=tau)
    b_perp = b - (b @ d) * d
    tail = bias[-3000:].mean(0)
    np.testing.assert_allclose(tail, b_perp, rtol=0, atol=np.deg2rad(0.01))
    assert abs(tail @ d) < np.deg2rad(0.01)
    # and the vertical is right to the noise level
    assert np.degrees(np.arccos(np.clip(down[-3000:] @ d, -1, 1))).mean() < 0.05


def test_turn_disconnection_holds_the_vertical_through_a_coordinated_turn():
    """Level sensor in a 20 s turn at 20 °/s with the centripetal force tilting the AV by
    atan(a_c/g) = 20°: the formula alone follows the AV, the scheme keeps the vertical."""
    n, dt, T = 8000, 0.005, 1.0
    t = np.arange(n) * dt
    rate = np.where((t > 10.0) & (t < 30.0), np.deg2rad(20.0), 0.0)
    ac = G * np.tan(np.deg2rad(20.0)) * (rate > 0)                   # body y, m/s²
    f = np.column_stack([np.zeros(n), ac, -G * np.ones(n)])
    gyro = np.column_stack([np.zeros(n), np.zeros(n), rate])
    plain = estimate_inertial(t, gyro, f, T=T)
    down, _, turning = _scheme(t, gyro, f, T=T,
                                                turn_threshold=np.deg2rad(10.0))
    err = lambda x: np.degrees(np.arccos(np.clip(x[:, 2], -1, 1)))   # noqa: E731
    in_turn = (t > 12.0) & (t < 30.0)
    assert turning[in_turn].all() and not turning[t < 10.0].any()
    assert err(down)[in_turn].max() < 1e-6
    assert err(plain)[in_turn].max() > 15.0


def test_scheme_bad_options_name_the_field():
    t, g, f = np.arange(4) * 0.01, np.zeros((4, 3)), np.tile([0.0, 0.0, -G], (4, 1))
    with pytest.raises(ValueError, match="calibration_tau"):
        _scheme(t, g, f, calibration_tau=0.0)
    with pytest.raises(ValueError, match="turn_threshold"):
        _scheme(t, g, f, turn_threshold=-1.0)


def test_navego_turns_need_the_disconnection_in_frame_I_too(data_dir):
    """Coordinated turns: the formula alone in frame I is no better than the AV; with the
    paper's disconnection and calibration it matches the body-frame scheme."""
    from workbench.evaluation import replay as R
    from workbench.data import read_recording
    rec = read_recording(data_dir / "navego" / "imu1.mat")
    res = R.replay(rec, estimators=["paper3_inertial", "paper3_inertial_cal", "paper3_cal",
                                    "av"], peers=(), level2=False, budget=False)
    e = {k: v["rms_inclination_deg"] for k, v in res.estimators.items()}
    assert e["paper3_inertial"] > 0.9 * e["av"], e
    assert e["paper3_inertial_cal"] < 0.5 * e["paper3_inertial"], e
    assert e["paper3_inertial_cal"] < 1.1 * e["paper3_cal"], e
