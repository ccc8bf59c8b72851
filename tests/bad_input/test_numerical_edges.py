"""Numerical edge cases.

Riccati gains across noise ratios 1e-12..1e12 (finite and stabilising, or a
clear ``ValueError``), discretisation warnings when T nears the sample period,
pitch through ±90° and roll through ±180° in the level-1 estimator and in the
replay path, and saturated sensors.
"""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest

import _synth as S
from workbench.analysis import covariance, designs, riccati
from workbench.models import errormodels
from workbench.scenario import default_scenario
from workbench.models import discretize
from workbench.estimators import level1

EXPONENTS = range(-12, 13, 2)
L1 = errormodels.noise_model(default_scenario()).level1


@pytest.mark.parametrize("e", EXPONENTS)
@pytest.mark.parametrize("rv", [None, "same", "ratio"])
def test_level2_riccati_across_noise_ratios(e, rv):
    S_a, R_x = 10.0 ** e * 1e-4, 1e-4
    R_v = None if rv is None else (1e-4 if rv == "same" else 10.0 ** e)
    sol = riccati.level2_kalman(S_a, R_x, R_v)
    assert np.all(np.isfinite(sol.K)) and np.all(np.isfinite(sol.P))
    A, _, _, H, _ = errormodels.level2_matrices(S_a, R_x, R_v)
    assert np.max(np.linalg.eigvals(A - sol.K @ H).real) < 0
    if R_v is None:  # closed form K = [2w, 2w^2, w^3], w = (S_a/R_x)^(1/6)
        w = (S_a / R_x) ** (1 / 6)
        np.testing.assert_allclose(sol.K[:, 0], [2 * w, 2 * w**2, w**3], rtol=1e-6)


@pytest.mark.parametrize("S_a,R_x", [(1e-30, 1e30), (1e30, 1e-30), (1e-60, 1e60)])
def test_riccati_far_beyond_the_range_is_right_or_a_clear_error(S_a, R_x):
    """Ratios 1e±60: either the closed form or a ValueError naming Q and R."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            sol = riccati.level2_kalman(S_a, R_x)
    except ValueError as e:
        assert "Q = " in str(e) and "R = " in str(e)
        return
    w = (S_a / R_x) ** (1 / 6)
    np.testing.assert_allclose(sol.K[:, 0], [2 * w, 2 * w**2, w**3], rtol=1e-5)


@pytest.mark.parametrize("e", EXPONENTS)
@pytest.mark.parametrize("which", ["S_b", "S_av"])
def test_level1_riccati_and_lyapunov_across_noise_ratios(e, which):
    noise = dataclasses.replace(L1, bias_model="random_walk", sigma_b0=0.0,
                                **{which: getattr(L1, which) * 10.0 ** e})
    sol = riccati.level1_kalman(noise)
    A, _, _, H, _ = errormodels.level1_design_matrices(noise)
    assert np.all(np.isfinite(sol.K)) and np.max(np.linalg.eigvals(A - sol.K @ H).real) < 0
    k1, k2 = riccati.level1_kf_coefficients(noise)     # Lyapunov of the same filter
    est = covariance.estimator_from_tf([k1, k2], [1.0, k1, k2])
    b = covariance.error_budget(errormodels.level1_truth(noise), est)
    assert b.variance("angle") == pytest.approx(sol.P[0, 0], rel=1e-6)


@pytest.mark.parametrize("T", [1e-3, 1e-2, 1e-1, 1.0, 1e1, 1e2, 1e3])
@pytest.mark.parametrize("name", ["aperiodic", "paper3", "butter2"])
def test_discretisation_warns_when_T_nears_the_sample_period(T, name):
    dt = 1.0 / 200.0
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        F = discretize.compensation(name, T, dt)
    tau = discretize.check_sample_period(name, T, 1.0)  # fastest time constant (any dt >= it)
    warned = any(issubclass(x.category, RuntimeWarning) and "sample periods" in str(x.message)
                 for x in w)
    assert warned == (tau < discretize.MIN_SAMPLES_PER_TIME_CONSTANT * dt)
    assert np.all(np.isfinite(F.b)) and np.all(np.isfinite(F.a))
    # Tustin maps each continuous pole p to z = (1 + p dt/2)/(1 - p dt/2): inside the unit
    # circle for every T (np.roots of the coefficients is too ill-conditioned to check it)
    from workbench.models import filters
    p = np.roots(filters.coefficients(name, T)[1])
    assert np.all(np.abs((1 + p * dt / 2) / (1 - p * dt / 2)) < 1.0)


@pytest.mark.parametrize("T", [1e-2, 1e-1, 1e3])
def test_sos_form_dc_gain_is_one_across_time_constants(T):
    """The SOS form has F_d(1) = 1 from T = 10 ms to 1000 s at 200 Hz."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # the short-T warping warning
        sos = discretize.compensation_sos("paper3", T, 1.0 / 200.0)
    dc = np.prod(np.sum(sos[:, :3], axis=1) / np.sum(sos[:, 3:], axis=1))
    assert dc == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.abs(np.roots([1.0, *sos[0, 4:]])) < 1.0)   # stable poles


@pytest.mark.parametrize("T", [1e-2, 1e-1, 1.0, 1e1])
@pytest.mark.parametrize("name", ["paper3"])
def test_discrete_dc_gain_is_one(T, name):
    """The (b, a) form keeps F_d(1) = F(0) up to T/dt = 2e3; beyond (T/dt >= ~2e4) it
    cannot and warns (test_coefficient_form_dc_gain_loss_is_not_silent) — which is
    why the estimators run the SOS form."""
    F = discretize.compensation(name, T, 1.0 / 200.0)
    assert np.sum(F.b) / np.sum(F.a) == pytest.approx(1.0, rel=1e-5)         # F_d(1) = F(0)


@pytest.mark.parametrize("T, engine", [(1e2, "fast"), (1e3, "fast"), (1e2, "reference")])
def test_open_loop_estimator_keeps_unit_dc_gain_for_long_T(T, engine):
    """GV correction off (F_d as a filter), T/dt = 2e4 and 2e5: a 5° GV error step (a wrong
    initial vertical) is removed completely, F_d(1) = 1 — the (b, a) form would leave
    (1 − 1.0025)·5° at T = 100 s and diverge at 1000 s."""
    dt, T = 1.0 / 200.0, float(T)
    n = int(20 * T / dt) if engine == "fast" else int(T / dt)
    t = np.arange(n) * dt
    accel = np.tile([0.0, 0.0, -9.80665], (n, 1))
    d0 = np.array([np.sin(np.radians(5.0)), 0.0, np.cos(np.radians(5.0))])
    cfg = level1.Level1Config(filter="aperiodic" if engine == "reference" else "paper3", T=T,
                              gv_correction=False, calibration=False).validated()
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)         # no DC-gain warning any more
        r = level1.estimate(t, np.zeros((n, 3)), accel, cfg, initial_down=d0, engine=engine)
    err = np.degrees(np.arccos(np.clip(r.down.reshape(n, 3)[-1, 2], -1, 1)))
    # paper3 after 20 T: residual ~ (20)^2 e^-20 of 5°; aperiodic after 1 T: e^-1 of 5°
    expected = 0.0 if engine == "fast" else 5.0 * np.exp(-1.0)
    assert err == pytest.approx(expected, abs=1e-3)   # (b, a) would be off by ~0.008° here


SWEEPS = {"roll": (0, [0, 200, -200, 0]), "pitch": (1, [0, 100, -100, 0])}


@pytest.mark.parametrize("axis", sorted(SWEEPS))
@pytest.mark.parametrize("filt,cal", [("paper3", True), ("aperiodic", False), ("kf2", False)])
def test_level1_through_vertical_pitch_and_inverted_roll(axis, filt, cal):
    ax, knots = SWEEPS[axis]
    t, g, a, d, ang = S.single_axis_sweep(ax, knots)
    r = level1.estimate(t, g, a, filter=designs.level1_filter(filt, L1), T=1.0, calibration=cal)
    err = np.degrees(np.arccos(np.clip(np.sum(r.down * d, axis=1), -1, 1)))
    # ideal data: the only error is the one-sample ambiguity of which rate applies at a
    # rate step (|delta rate| * dt = 40 deg/s * 0.01 s = 0.4 deg for roll), then decays
    tol = np.degrees(np.abs(np.diff(g[:, ax])).max()) * (t[1] - t[0]) + 0.1
    assert np.all(np.isfinite(r.down)) and err.max() < tol
    if axis == "roll":   # pitch stays 0: the roll angle is defined, wrapped to (-pi, pi]
        dphi = np.angle(np.exp(1j * (r.roll - ang)))
        assert np.degrees(np.abs(dphi)).max() < tol


@pytest.mark.parametrize("axis", sorted(SWEEPS))
def test_replay_through_vertical_pitch_and_inverted_roll(tmp_path, axis):
    from workbench.evaluation import replay
    from workbench.data import read_recording
    ax, knots = SWEEPS[axis]
    t, g, a, d, _ = S.single_axis_sweep(ax, knots)
    rec = read_recording(S.write_csv(tmp_path / f"{axis}.csv", t, g, a, down=d))
    res = replay.replay(rec, estimators=["paper3_cal", "paper3", "av"], peers=(), level2=False)
    out = res.to_dict()["estimators"]
    for name in ("paper3_cal", "paper3", "av"):
        assert out[name]["rms_inclination_deg"] < 0.3, (name, out[name])


def _clipped_recording(tmp_path, flag: bool):
    """Level sensor at rest; accel x saturated at +2 g (true 0) during 20-30 s."""
    t, g, a, d = S.static_recording(duration_s=60.0)
    clip = (t >= 20.0) & (t < 30.0)
    a = a.copy()
    a[clip, 0] = 2 * S.G
    extra = {"accel_clipped": clip.astype(float)} if flag else None
    return S.write_csv(tmp_path / "clip.csv", t, g, a, down=d, extra=extra), clip


def test_clipping_flags_are_read_and_reported_by_replay(tmp_path, capsys):
    from workbench.data import read_recording
    from workbench.shell.cli import main
    f, clip = _clipped_recording(tmp_path, True)
    rec = read_recording(f)
    assert np.array_equal(rec.accel_clipped, clip) and not rec.gyro_clipped.any()
    assert main(["replay", str(f), "--peers", "none", "--estimator", "paper3_cal", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert any("accel_clipped" in s for s in doc["issues"])


def test_replay_honours_accel_clipping(tmp_path):
    """Honoured = the AV is disconnected on flagged samples, as during a turn: a level
    sensor at rest then keeps its vertical although the saturated x reading says 63°."""
    from workbench.evaluation import replay
    from workbench.data import read_recording
    f, _ = _clipped_recording(tmp_path, True)
    res = replay.replay(read_recording(f), estimators=["paper3"], peers=(), level2=False)
    assert res.to_dict()["estimators"]["paper3"]["max_inclination_deg"] < 1.0


@pytest.mark.parametrize("T", [1e2, 1e3])
def test_coefficient_form_dc_gain_loss_is_not_silent(T):
    with pytest.warns(RuntimeWarning, match="DC gain"):
        discretize.compensation("paper3", T, 1.0 / 200.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        discretize.compensation("paper3", 1.0, 1.0 / 200.0)  # a normal T: no warning
