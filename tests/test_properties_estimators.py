"""Property tests over the estimators (hypothesis, derandomised).

1. No estimator's analytic steady-state error is below the full Kalman filter's
   designed for the same noises: level 2 (``mc`` cascades with random time
   constants, ``kf_reduced``, ``kf_reduced_optimal``) per output x and v; level 1
   (every registered filter at a random T, plain and with in-flight calibration,
   against a random-walk drift).  The level-1 bound is built independently of
   :func:`workbench.analysis.riccati.level1_kalman`'s compensation form: the
   Kalman observer of the error model ``[ξ1, b]`` (input ``y = ξ1 − n_a``) via
   :func:`covariance.estimator_from_gain`, checked equal to the Riccati ``P``.
   (:mod:`tests.test_covariance` has the paper3/astatic3 case without calibration.)
   An unbounded error (``None``) counts as +∞.
2. The analytic variance of a filter driven by white noise equals its Monte Carlo
   variance within the statistical bound: white noise of variance σ² per sample
   at step dt is a two-sided PSD ``S = σ²·dt``; through F the output variance is
   ``S·‖F‖₂²`` (:func:`h2_norm_squared`).  The Monte Carlo filters seeded noise
   with the Tustin image of F (:func:`discretize.compensation`,
   :func:`scipy.signal.lfilter`), vectorised over independent runs.  The
   tolerance is 4.5 standard errors of the mean of y², ``SE² = 2 Σ_k γ_k² / N``
   (Gaussian y, γ_k the output autocovariance from the discrete impulse
   response, N the number of samples): ``N_eff = N γ_0²/Σ_k γ_k²`` independent
   samples (over 5000 here: tolerance under 10 %).  dt is 1/200..1/300 of F's
   fastest time constant, so the discretisation (Tustin warping) error
   ``|σ²Σh_n² − S‖F‖₂²|/(S‖F‖₂²)`` is at most 0.55 % (astatic3 at 200 samples;
   0.25 % aperiodic and kf2, 1.5e-5 paper3, 6e-6 butter2), asserted below to be
   under a third of the statistical tolerance.
"""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.analysis import covariance, designs, level2, riccati
from workbench.analysis.frequency import h2_norm_squared
from workbench.models import errormodels, filters
from workbench.scenario import default_scenario
from workbench.models import discretize

INF = float("inf")
#: Every level-1 filter, kf2 designed from the default scenario's noise.
FILTERS = list(designs.level1_filters(
    errormodels.noise_model(default_scenario()).level1).values())
SETTINGS = settings(max_examples=30, deadline=None, derandomize=True)


def log_uniform(lo: float, hi: float):
    """10**U(lo, hi)."""
    return st.floats(lo, hi).map(lambda e: 10.0 ** e)


def _v(x):
    return INF if x is None else x


# ------------------------------------------------------------------ level 2
@SETTINGS
@given(S_a=log_uniform(-7, -1), R_x=log_uniform(-2, 2), R_v=log_uniform(-5, -1),
       T=log_uniform(-1, 1), T2=log_uniform(-1, 1.5), T1=log_uniform(-0.5, 2))
def test_no_level2_estimator_beats_the_full_kalman_filter(S_a, R_x, R_v, T, T2, T1):
    noise = errormodels.Level2Noise(S_a=S_a, R_x=R_x, R_v=R_v)
    kf = level2.level2_error_rms("kf_full", None, noise).to_dict()
    # the bound itself is the Riccati P (Lyapunov of the KF = its Riccati solution)
    P = riccati.level2_kalman(S_a, R_x, R_v).P
    assert kf["rms_x_m"] ** 2 == pytest.approx(P[0, 0], rel=1e-6)
    assert kf["rms_v_mps"] ** 2 == pytest.approx(P[1, 1], rel=1e-6)
    others = {
        "mc": level2.level2_error_rms("mc", {"T": T, "T2": T2, "T1": T1}, noise).to_dict(),
        "kf_reduced": level2.level2_error_rms("kf_reduced", None, noise).to_dict(),
        "kf_reduced_optimal": level2.level2_error_rms("kf_reduced_optimal", None,
                                                      noise).to_dict(),
    }
    for name, r in others.items():
        for key in ("rms_x_m", "rms_v_mps"):
            assert _v(r[key]) >= kf[key] * (1 - 1e-7), (name, key, r[key], kf[key])


# ------------------------------------------------------------------ level 1
def _level1_kf_variance(noise: errormodels.Level1Noise) -> float:
    """Angle-error variance of the Kalman observer of the level-1 error model.

    States ``[ξ1, b]``, ``ξ̇1 = b + n_g``, ``ḃ = n_b``, measurement ``y = ξ1 − n_a``
    (the scheme's input x_GV − x_AV), E[n n'] = diag(S_g, S_b), E[n_a²] = S_av.
    """
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    H = np.array([[1.0, 0.0]])
    sol = riccati.steady_state_kalman(A, np.eye(2), np.diag([noise.S_g, noise.S_b]), H,
                                      np.array([[noise.S_av]]))
    obs = covariance.estimator_from_gain(A, sol.K, H, name="kf_error_model")
    angle_only = dataclasses.replace(obs, C=obs.C[:1], D=obs.D[:1])
    b = covariance.error_budget(errormodels.level1_truth(noise), angle_only)
    return b.variance("angle")


@SETTINGS
@given(Sg=log_uniform(-10, -6), Sb=log_uniform(-14, -9), Sav=log_uniform(-8, -5),
       T=log_uniform(-1.5, 1.5), tau_ratio=log_uniform(0, 2))
def test_no_level1_filter_or_calibrated_loop_beats_the_kalman_filter(Sg, Sb, Sav, T, tau_ratio):
    noise = errormodels.Level1Noise(S_g=Sg, S_b=Sb, S_av=Sav, bias_model="random_walk")
    bound = _level1_kf_variance(noise)
    assert bound == pytest.approx(riccati.level1_kalman(noise).P[0, 0], rel=1e-6)
    tau = tau_ratio * T  # calibration time constant, 1..100 T (stable loops; None if not)
    for name in designs.level1_names():        # kf2 is designed from this noise: the bound
        plain = covariance.level1_error_rms(name, T, noise).rms
        cal = covariance.level1_error_rms(name, T, noise, calibration_tau=tau).rms
        assert _v(plain) ** 2 >= bound * (1 - 1e-7), (name, plain, bound)
        assert _v(cal) ** 2 >= bound * (1 - 1e-7), (name, "calibrated", tau, cal, bound)


def test_calibrated_loop_of_a_first_order_filter_is_bounded_under_a_random_walk():
    """Non-vacuity of the calibrated case: calibration adds one astatism order, so the
    aperiodic filter (unbounded alone against a random-walk drift) gives a finite
    error that the property above really compares."""
    noise = errormodels.Level1Noise(S_g=1e-8, S_b=1e-11, S_av=1e-6, bias_model="random_walk")
    assert covariance.level1_error_rms("aperiodic", 1.0, noise).rms is None
    cal = covariance.level1_error_rms("aperiodic", 1.0, noise, calibration_tau=20.0).rms
    assert cal is not None and cal**2 > _level1_kf_variance(noise)


# ------------------------------------------------------------------ white noise through F
RUNS, SAMPLES = 16, 2**18


def _mc_vs_analytic(name: str, T: float, r: float, sigma: float, seed: int) -> dict:
    num, den = filters.coefficients(name, T)
    taus = 1.0 / np.abs(np.roots(den))
    dt = float(taus.min() / r)
    F = discretize.compensation(name, T, dt)
    S = sigma**2 * dt                                     # two-sided PSD of the input
    analytic = S * h2_norm_squared(control.tf(num, den))
    # discrete impulse response (to 30 slowest time constants) -> autocovariance
    L = int(30 * taus.max() / dt)
    imp = np.zeros(L)
    imp[0] = 1.0
    h = scipy.signal.lfilter(F.b, F.a, imp)
    gamma = sigma**2 * scipy.signal.fftconvolve(h, h[::-1])  # γ_k, k = -(L-1)..L-1
    var_discrete = float(gamma[L - 1])
    M = int(10 * taus.max() / dt)                        # transient dropped
    rng = np.random.default_rng(seed)
    w = sigma * rng.standard_normal((RUNS, M + SAMPLES))
    y = scipy.signal.lfilter(F.b, F.a, w, axis=-1)[:, M:]
    N = RUNS * SAMPLES
    se = float(np.sqrt(2.0 * np.sum(gamma**2) / N))
    return {"mc": float(np.mean(y**2)), "analytic": analytic, "discrete": var_discrete,
            "se": se, "n_eff": N * var_discrete**2 / float(np.sum(gamma**2))}


@settings(max_examples=15, deadline=None, derandomize=True)
@given(name=st.sampled_from(FILTERS), T=log_uniform(-1, 0.7), r=st.floats(200, 300),
       sigma=log_uniform(-3, 1), seed=st.integers(0, 2**31))
def test_white_noise_variance_through_F_matches_monte_carlo(name, T, r, sigma, seed):
    res = _mc_vs_analytic(name, T, r, sigma, seed)
    tol = 4.5 * res["se"]
    assert res["n_eff"] > 5000          # the bound is a real constraint (rel. tol < 10 %)
    # discretisation error negligible against the statistical tolerance
    assert abs(res["discrete"] - res["analytic"]) < tol / 3, res
    assert abs(res["mc"] - res["analytic"]) < tol, res


def test_white_noise_variance_check_detects_a_psd_convention_error():
    """Non-vacuity: a one-sided/two-sided (factor 2) PSD mix-up is far outside the bound."""
    res = _mc_vs_analytic("paper3", 1.0, 250.0, 1.0, 3)
    assert abs(res["mc"] - res["analytic"]) < 4.5 * res["se"]
    assert abs(res["mc"] - 2 * res["analytic"]) > 20 * res["se"]
    assert abs(res["mc"] - 0.5 * res["analytic"]) > 20 * res["se"]
