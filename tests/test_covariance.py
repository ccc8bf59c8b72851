"""Covariance analysis: Riccati identity, closed-form H2 norms, unboundedness by astatism."""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.analysis import covariance, designs, level2, riccati
from workbench.analysis.exact import astatism_order
from workbench.analysis.frequency import h2_norm_squared
from workbench.models import errormodels, filters
from workbench.scenario import default_scenario

NOISE = errormodels.noise_model(default_scenario())
L1_RW = dataclasses.replace(NOISE.level1, bias_model="random_walk", sigma_b0=0.0)
L1_GM = dataclasses.replace(NOISE.level1, bias_model="gauss_markov", sigma_b0=0.0)


def test_noise_model_conversions():
    s = default_scenario()
    n = errormodels.noise_model(s)
    assert n.level1.S_g == pytest.approx((0.005 * math.pi / 180) ** 2, rel=1e-12)
    sb = 4.5 * math.pi / 180 / 3600
    assert n.level1.S_b == pytest.approx(2 * sb**2 / 300.0, rel=1e-12)
    assert n.level1.S_av == pytest.approx(400e-6**2, rel=1e-12)
    assert n.level2.R_x == pytest.approx(0.6**2 / 5.0, rel=1e-12)  # white part (default.toml)
    assert n.level2.R_v == pytest.approx(0.05**2 / 5.0, rel=1e-12)
    assert n.level2.S_a == s["level2"]["accel_error_psd"]


def test_full_kf_lyapunov_covariance_equals_riccati_P():
    n2 = NOISE.level2
    b = covariance.error_budget(errormodels.level2_truth(n2), level2.kf_full_estimator(n2))
    P = riccati.level2_kalman(n2.S_a, n2.R_x, n2.R_v).P
    np.testing.assert_allclose(b.total, P, rtol=1e-9)
    # and the contributions add up to it
    np.testing.assert_allclose(sum(b.contributions.values()), P, rtol=1e-9)


def test_level1_kf_lyapunov_variance_equals_riccati_P():
    sol = riccati.level1_kalman(L1_RW)
    k1, k2 = riccati.level1_kf_coefficients(L1_RW)
    est = covariance.estimator_from_tf([k1, k2], [1.0, k1, k2])
    b = covariance.error_budget(errormodels.level1_truth(L1_RW), est)
    assert b.variance("angle") == pytest.approx(sol.P[0, 0], rel=1e-9)
    r = covariance.level1_error_rms("kf2", None, L1_RW)
    assert r.rms == pytest.approx(math.sqrt(sol.P[0, 0]), rel=1e-9)


@pytest.mark.parametrize("T", [0.1, 1.0, 7.0])
def test_level1_closed_forms(T):
    """Variances from the textbook H2 norms of the error transfer functions."""
    Sg, Sb, Sav, a = L1_GM.S_g, L1_GM.S_b, L1_GM.S_av, 1 / L1_GM.tau_b
    r = covariance.level1_error_rms("aperiodic", T, L1_GM).contrib
    assert r["accel_noise"] ** 2 == pytest.approx(Sav / (2 * T), rel=1e-9)  # F = 1/(Tp+1)
    assert r["gyro_noise"] ** 2 == pytest.approx(Sg * T / 2, rel=1e-9)  # (1-F)/p = T/(Tp+1)
    # drift: T/((Tp+1)(p+a)) = 1/((p+1/T)(p+a)), H2^2 = 1/(2 (1/T) a (1/T + a))
    assert r["gyro_bias_drift"] ** 2 == pytest.approx(Sb / (2 * a / T * (1 / T + a)), rel=1e-8)
    r3 = covariance.level1_error_rms("paper3", T, L1_GM).contrib
    assert r3["accel_noise"] ** 2 == pytest.approx(Sav * 3 / (4 * T), rel=1e-9)  # 2*NEB = 3/(4T)
    # turn-on bias: aperiodic leaves T*b0 (ramp residual T), paper3 leaves nothing
    n0 = dataclasses.replace(L1_GM, sigma_b0=1e-3)
    assert covariance.level1_error_rms("aperiodic", T, n0).contrib["gyro_turn_on_bias"] \
        == pytest.approx(1e-3 * T, rel=1e-12)
    assert covariance.level1_error_rms("paper3", T, n0).contrib["gyro_turn_on_bias"] == 0.0


@pytest.mark.parametrize("name", ["aperiodic", "paper3", "astatic3", "butter2", "kf2"])
def test_random_walk_drift_bounded_iff_astatism_at_least_two(name):
    r = covariance.level1_error_rms(name, 1.0, L1_RW)
    order = astatism_order(designs.level1_filter(name, L1_RW))
    assert (r.contrib["gyro_bias_drift"] is None) == (order < 2)
    assert (r.rms is None) == (order < 2)
    # white gyro noise enters through (1-F)/p: bounded for every order >= 1
    assert r.contrib["gyro_noise"] is not None
    # a Gauss-Markov drift is stationary: bounded for every filter
    assert covariance.level1_error_rms(name, 1.0, L1_GM).rms is not None


def _strip_p(num):
    """Divide a coefficient list by p as often as its trailing coefficients are exactly 0."""
    num = list(num)
    while num and num[-1] == 0.0:
        num.pop()
    return num


def _tf(num, den):
    return control.tf(np.asarray(num, float), np.asarray(den, float))


@pytest.mark.parametrize("Ts", [(1.0, 2.0, 5.0), (0.3, 8.0, 40.0), (2.0, 0.5, 1.0)])
def test_cascade_budget_matches_h2_norms_of_closed_form_error_tfs(Ts):
    T, T2, T1 = Ts
    n2 = NOISE.level2
    b = covariance.error_budget(errormodels.level2_truth(n2), level2.cascade_estimator(T, T2, T1))
    nF, dF = filters.coefficients("paper3", T)
    n2c, d2 = filters.coefficients("butter2", T2)
    n1c, d1 = filters.coefficients("butter2", T1)
    one_m = lambda n, d: np.polysub(d, n)  # noqa: E731  (1-F numerator; exact zeros kept)
    # zeta_x -> e_x = F1
    assert b.variance("x", "gnss_pos_noise") == pytest.approx(
        n2.R_x * h2_norm_squared(_tf(n1c, d1)), rel=1e-8)
    # xi -> e_v = (1-F2)(1-F)/p^2
    num = _strip_p(np.polymul(one_m(n2c, d2), one_m(nF, dF)))
    assert len(np.polymul(one_m(n2c, d2), one_m(nF, dF))) - len(num) == 3  # astatism 1 + 2
    ev = _tf(np.append(num, 0.0), np.polymul(d2, dF))  # keep one p: p^3/p^2
    assert b.variance("v", "accel_error") == pytest.approx(
        n2.S_a * h2_norm_squared(ev), rel=1e-7)
    # xi -> e_x = (1-F1)(1-F2)(1-F)/p^3 : astatism 4, one p left over
    numx = _strip_p(np.polymul(one_m(n1c, d1), np.polymul(one_m(n2c, d2), one_m(nF, dF))))
    ex = _tf(np.append(numx, 0.0), np.polymul(d1, np.polymul(d2, dF)))
    assert b.variance("x", "accel_error") == pytest.approx(
        n2.S_a * h2_norm_squared(ex), rel=1e-7)
    # zeta_v -> e_v = G_v = 1 - (1-F2)(1-F)
    dv = np.polymul(d2, dF)
    gv = _tf(np.polysub(dv, np.polymul(one_m(n2c, d2), one_m(nF, dF))), dv)
    assert b.variance("v", "gnss_vel_noise") == pytest.approx(
        n2.R_v * h2_norm_squared(gv), rel=1e-8)
    # zeta_x does not reach the velocity estimate at all
    assert b.variance("v", "gnss_pos_noise") < 1e-20


def test_white_feedthrough_is_unbounded_not_a_number():
    n2 = NOISE.level2
    # p*F with an aperiodic F = 1/(Tp+1) has the direct term 1/T: the GNSS velocity noise
    # reaches da_hat white (unbounded), while dV_hat and dX_hat stay finite
    r = level2.level2_error_rms("mc", {"T": 1.0, "T2": 2.0, "T1": 5.0,
                                       "acc_filter": "aperiodic"}, n2).to_dict()
    assert r["rms_a_mps2"] is None and r["contrib"]["gnss_vel_noise"]["a_mps2"] is None
    assert r["rms_x_m"] is not None and r["rms_v_mps"] is not None
def test_unstable_estimator_is_unbounded():
    n2 = NOISE.level2
    r = level2.level2_error_rms("kf_reduced", {"K1": 1.0, "K2": 1.0, "K3": 5.0}, n2).to_dict()
    assert not riccati.reduced_is_stable(1.0, 1.0, 5.0)
    assert r["rms_x_m"] is None and r["rms_v_mps"] is None and r["cost_J"] is None


log_uniform = lambda lo, hi: st.floats(lo, hi).map(lambda e: 10.0 ** e)  # noqa: E731


@settings(max_examples=25, deadline=None)
@given(Sg=log_uniform(-10, -6), Sb=log_uniform(-14, -9), Sav=log_uniform(-8, -5),
       T=log_uniform(-1.5, 1.5), name=st.sampled_from(["paper3", "astatic3"]))
def test_no_level1_filter_beats_the_kalman_filter(Sg, Sb, Sav, T, name):
    noise = errormodels.Level1Noise(S_g=Sg, S_b=Sb, S_av=Sav, bias_model="random_walk")
    P = riccati.level1_kalman(noise).P
    r = covariance.level1_error_rms(name, T, noise)
    assert r.rms ** 2 >= P[0, 0] * (1 - 1e-9)


@pytest.mark.parametrize("name", ["paper3", "butter2", "aperiodic", "astatic3"])
def test_controller_form_is_tf2ss(name):
    """The directly built controller canonical form is the array tf2ss returns, for F,
    its complement over p and p·F (a non-zero D)."""
    import scipy.signal

    num, den = filters.coefficients(name, 1.7)
    for n, d in ((num, den), filters.lag_over_p(name, 1.7), (np.append(num, 0.0), den)):
        if len(np.trim_zeros(n, "f")) > len(d):
            continue
        for x, y in zip(covariance.controller_form(n, d), scipy.signal.tf2ss(n, d), strict=True):
            np.testing.assert_array_equal(x, np.atleast_2d(y).reshape(x.shape))
