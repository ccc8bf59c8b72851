"""The level-2 cascade as an LTI system; the reduced filter; optimality properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.analysis import level2, riccati, tuning
from workbench.models import errormodels, filters
from workbench.scenario import default_scenario

NOISE2 = errormodels.noise_model(default_scenario()).level2
S = 1j * np.array([1e-2, 0.1, 0.7, 3.0, 20.0])  # test points on the imaginary axis (rad/s)


def _freqresp(est, s):
    """q_hat(s)/y(s) of a LinearEstimator: C (sI - A)^-1 B + D, shape (len(s), k, m)."""
    n = est.A.shape[0]
    return np.array([est.C @ np.linalg.solve(si * np.eye(n) - est.A, est.B) + est.D for si in s])


def _F(name, T, s):
    num, den = filters.coefficients(name, T)
    return np.polyval(num, s) / np.polyval(den, s)


@pytest.mark.parametrize("Ts", [(1.0, 2.0, 5.0), (0.2, 30.0, 3.0)])
def test_realisation_matches_the_block_diagram(Ts):
    T, T2, T1 = Ts
    est = level2.cascade_estimator(T, T2, T1)
    H = _freqresp(est, S)
    F, F2, F1 = _F("paper3", T, S), _F("butter2", T2, S), _F("butter2", T1, S)
    Gv = F2 + (1 - F2) * F  # dV_hat / Z2
    np.testing.assert_allclose(H[:, 2, 1], S * F, rtol=1e-9)            # da_hat = pF Z2
    np.testing.assert_allclose(H[:, 2, 0], 0.0, atol=1e-14)
    np.testing.assert_allclose(H[:, 1, 1], Gv, rtol=1e-9)
    np.testing.assert_allclose(H[:, 1, 0], 0.0, atol=1e-14)
    np.testing.assert_allclose(H[:, 0, 0], F1, rtol=1e-9)               # dX_hat from Z1
    np.testing.assert_allclose(H[:, 0, 1], (1 - F1) * Gv / S, rtol=1e-9)
    # stable, with exactly the poles of the blocks
    eig = np.linalg.eigvals(est.A)
    assert np.max(eig.real) < 0
    assert est.A.shape[0] == 3 + 2 + 2 + 2 + 2


@pytest.mark.parametrize("Ts", [(1.0, 2.0, 5.0), (0.5, 4.0, 30.0)])
def test_noise_free_errors_vanish_with_astatism_4_in_x_and_3_in_v(Ts):
    """Z1 = dX, Z2 = p dX: the error TFs are (1-F1)(1-F2)(1-F) and (1-F2)(1-F)."""
    T, T2, T1 = Ts
    est = level2.cascade_estimator(T, T2, T1)
    H = _freqresp(est, S)
    F, F2, F1 = _F("paper3", T, S), _F("butter2", T2, S), _F("butter2", T1, S)
    ex = 1 - H[:, 0, 0] - S * H[:, 0, 1]
    ev = 1 - H[:, 1, 1]  # dV_hat/dV with Z2 = dV
    np.testing.assert_allclose(ex, (1 - F1) * (1 - F2) * (1 - F), rtol=1e-7, atol=1e-15)
    np.testing.assert_allclose(ev, (1 - F2) * (1 - F), rtol=1e-8, atol=1e-15)
    # low-frequency asymptotes: 1-butter2 ~ sqrt2 T p, 1-paper3 ~ 3 T^2 p^2
    s0 = 1e-4j
    H0 = _freqresp(est, [s0])[0]
    ex0 = 1 - H0[0, 0] - s0 * H0[0, 1]
    ev0 = 1 - H0[1, 1]
    assert ex0 / (2 * 3 * T1 * T2 * T**2 * s0**4) == pytest.approx(1.0, rel=1e-2)
    assert ev0 / (np.sqrt(2) * 3 * T2 * T**2 * s0**3) == pytest.approx(1.0, rel=1e-2)
    # the error is bounded for every source: the analysis finds the astatism
    r = level2.level2_error_rms(est, None, NOISE2).to_dict()
    assert all(v is not None for c in r["contrib"].values() for v in c.values())


def test_cascade_rejects_bad_time_constants():
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="T"):
            level2.cascade_estimator(bad, 1.0, 1.0)


def test_the_cascade_settings_record_reads_the_scenario_and_validates():
    from workbench.models.level2 import CascadeSettings, cascade_estimator

    sc = default_scenario().overlay({"level2": {"T_accel": 0.7, "T_velocity": 3.0,
                                                "T_position": 8.0}})
    c = CascadeSettings.from_scenario(sc)
    assert c.as_tuple() == (0.7, 3.0, 8.0)
    assert c.time_constants == {"T": 0.7, "T2": 3.0, "T1": 8.0}
    a, b = cascade_estimator(*c.as_tuple(), **c.filters), cascade_estimator(0.7, 3.0, 8.0)
    assert np.array_equal(a.A, b.A) and np.array_equal(a.B, b.B)
    for key, name in (("T", "T_accel"), ("T2", "T_velocity"), ("T1", "T_position")):
        kw = {"T": 1.0, "T2": 2.0, "T1": 5.0, key: 0.0}
        with pytest.raises(ValueError, match=f"level2.{name}"):
            CascadeSettings(**kw)
    with pytest.raises(ValueError, match="butter2"):
        CascadeSettings(1.0, 2.0, 5.0, velocity_filter="buter2")   # suggests the closest


def test_reduced_variant_b_is_stable_and_stationary():
    gb = level2.reduced_gains_optimal(NOISE2)
    assert riccati.reduced_is_stable(**gb)
    x0 = np.log([gb["K1"], gb["K2"], gb["K3"]])
    J0 = level2.reduced_cost(np.exp(x0), NOISE2)
    for i in range(3):  # a local minimum: no 1 % step along a gain lowers J
        for step in (-0.01, 0.01):
            x = x0.copy()
            x[i] += step
            assert level2.reduced_cost(np.exp(x), NOISE2) >= J0 * (1 - 1e-9)
    # J computed by the reduced filter's Lyapunov equation agrees with the generic budget
    r = level2.level2_error_rms("kf_reduced", gb, NOISE2).to_dict()
    assert r["cost_J"] == pytest.approx(J0, rel=1e-9)


def test_tuning_lowers_the_cascade_cost_and_stays_inside_bounds():
    P = riccati.level2_kalman(NOISE2.S_a, NOISE2.R_x, NOISE2.R_v).P
    start = (1.0, 2.0, 5.0)
    t = tuning.tune_cascade(NOISE2, start=start).to_dict()
    assert t["cost_J"] < tuning.cascade_cost(start, NOISE2, P)
    assert t["cost_J"] >= 2.0
    assert t["at_bound"] == []
    for k in ("T", "T2", "T1"):
        assert tuning.T_BOUNDS[0] < t[k] < tuning.T_BOUNDS[1]


log_uniform = lambda lo, hi: st.floats(lo, hi).map(lambda e: 10.0 ** e)  # noqa: E731


@settings(max_examples=15, deadline=None)
@given(S_a=log_uniform(-6, -1), R_x=log_uniform(-1, 1), R_v=log_uniform(-5, -2),
       T=log_uniform(-1, 1), T2=log_uniform(-1, 1.5), T1=log_uniform(-0.5, 2))
def test_no_estimator_beats_the_full_kf_and_b_never_worse_than_a(S_a, R_x, R_v, T, T2, T1):
    noise = errormodels.Level2Noise(S_a=S_a, R_x=R_x, R_v=R_v)
    P = riccati.level2_kalman(S_a, R_x, R_v).P
    ga = riccati.reduced_gains_from_full(riccati.level2_kalman(S_a, R_x, R_v).K)
    gb = level2.reduced_gains_optimal(noise)
    Ja, Jb = level2.reduced_cost(list(ga.values()), noise), level2.reduced_cost(
        list(gb.values()), noise)
    assert Jb <= Ja
    assert Jb >= 2.0 * (1 - 1e-9)
    for name, params in (("mc", {"T": T, "T2": T2, "T1": T1}), ("kf_reduced", ga),
                         ("kf_reduced_optimal", gb), ("kf_full", None)):
        r = level2.level2_error_rms(name, params, noise).to_dict()
        for key, j in (("rms_x_m", 0), ("rms_v_mps", 1), ("rms_a_mps2", 2)):
            if r[key] is not None:  # None = unbounded, trivially not better
                assert r[key] ** 2 >= P[j, j] * (1 - 1e-7), (name, key)
