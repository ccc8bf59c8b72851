"""Steady-state Kalman gains: closed forms, python-control cross-check, bad models, kf2."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest

from workbench.analysis import compare, designs, riccati
from workbench.analysis.exact import astatism_order, residual
from workbench.analysis.level1_filters import analyze_filters
from workbench.models import errormodels, filters
from workbench.scenario import default_scenario


def position_only_closed_form(S_a, R_x):
    w = (S_a / R_x) ** (1 / 6)
    K = np.array([2 * w, 2 * w**2, w**3])
    P = R_x * np.array([[2 * w, 2 * w**2, w**3],
                        [2 * w**2, 3 * w**3, 2 * w**4],
                        [w**3, 2 * w**4, 2 * w**5]])
    return K, P


@pytest.mark.parametrize("S_a,R_x", [(1e-4, 0.4), (1.0, 1.0), (3e-7, 25.0), (10.0, 1e-3)])
def test_position_only_closed_form(S_a, R_x):
    sol = riccati.level2_kalman(S_a, R_x)
    K, P = position_only_closed_form(S_a, R_x)
    np.testing.assert_allclose(sol.K[:, 0], K, rtol=1e-9)
    np.testing.assert_allclose(sol.P, P, rtol=1e-9)
    # poles: the third-order Butterworth pattern of radius omega
    w = (S_a / R_x) ** (1 / 6)
    np.testing.assert_allclose(np.sort(np.abs(sol.poles)), w * np.ones(3), rtol=1e-9)


@pytest.mark.parametrize("q,R", [(1.0, 1.0), (2e-3, 7.0), (50.0, 0.01)])
def test_double_integrator_closed_form(q, R):
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    sol = riccati.steady_state_kalman(A, [[0.0], [1.0]], [[q]], [[1.0, 0.0]], [[R]])
    w = (q / R) ** 0.25
    np.testing.assert_allclose(sol.K[:, 0], [np.sqrt(2) * w, w**2], rtol=1e-10)


def test_large_velocity_noise_tends_to_position_only():
    S_a, R_x = 1e-4, 0.4
    K0, P0 = position_only_closed_form(S_a, R_x)
    errs = []
    for R_v in (1e2, 1e4, 1e6):
        sol = riccati.level2_kalman(S_a, R_x, R_v)
        errs.append(np.max(np.abs(sol.K[:, 0] - K0) / K0))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 1e-3


@pytest.mark.parametrize("R_v", [None, 1e-3, 5e-4])
def test_agrees_with_control_lqe_and_solves_riccati(R_v):
    S_a, R_x = 1e-4, 1.25
    A, G, Q, H, R = errormodels.level2_matrices(S_a, R_x, R_v)
    sol = riccati.level2_kalman(S_a, R_x, R_v)
    L, P, E = control.lqe(A, G, H, Q, R)
    np.testing.assert_allclose(sol.K, L, rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(sol.P, P, rtol=1e-8, atol=1e-16)
    terms = [A @ sol.P, sol.P @ H.T @ np.linalg.inv(R) @ H @ sol.P, G @ Q @ G.T]
    res = terms[0] + terms[0].T - terms[1] + terms[2]
    assert np.max(np.abs(res)) < 1e-12 * max(np.max(np.abs(t)) for t in terms)
    assert np.all(sol.poles.real < 0)


@pytest.mark.parametrize("args", [(0.0, 1.0, None), (-1.0, 1.0, None), (1e-4, 0.0, None),
                                  (1e-4, -2.0, 1e-3), (1e-4, 1.0, 0.0), (float("nan"), 1.0, None),
                                  (1e-4, float("inf"), None), (1e-4, 1.0, float("nan"))])
def test_bad_intensities_raise_value_error(args):
    with pytest.raises(ValueError, match="S_a|R_x|R_v"):
        riccati.level2_kalman(*args)


def test_undetectable_and_unstabilisable_models_give_clear_errors():
    A, G, Q, _, _ = errormodels.level2_matrices(1e-4, 1.0)
    with pytest.raises(ValueError, match="not detectable"):  # velocity only: position unseen
        riccati.steady_state_kalman(A, G, Q, [[0.0, 1.0, 0.0]], [[1.0]])
    with pytest.raises(ValueError, match="not stabilisable"):  # no process noise at all
        riccati.steady_state_kalman(A, G, [[0.0]], [[1.0, 0.0, 0.0]], [[1.0]])
    with pytest.raises(ValueError, match="positive definite"):
        riccati.steady_state_kalman(A, G, Q, [[1.0, 0.0, 0.0]], [[-1.0]])
    # a stable undetectable mode is fine (detectability, not observability)
    A2 = np.array([[0.0, 0.0], [0.0, -1.0]])
    sol = riccati.steady_state_kalman(A2, np.eye(2), np.eye(2), [[1.0, 0.0]], [[1.0]])
    assert sol.P[1, 1] == pytest.approx(0.5, rel=1e-10)


def test_level1_kf_closed_form_and_sign_of_bias_gain():
    noise = errormodels.noise_model(default_scenario()).level1
    sol = riccati.level1_kalman(noise)
    assert sol.K[1, 0] < 0  # the bias enters theta' with a minus sign
    k1, k2 = riccati.level1_kf_coefficients(noise)
    k2_cf = np.sqrt(noise.S_b / noise.S_av)
    assert k2 == pytest.approx(k2_cf, rel=1e-9)
    assert k1 == pytest.approx(np.sqrt(noise.S_g / noise.S_av + 2 * k2_cf), rel=1e-9)


def test_kf2_is_designed_from_the_noise_it_is_given(tf_close):
    assert "kf2" not in filters.names()               # nothing is registered at import
    noise = errormodels.noise_model(default_scenario()).level1
    spec = designs.level1_filter("kf2", noise)
    assert spec.name == "kf2" and not spec.parametric
    k1, k2 = riccati.level1_kf_coefficients(noise)
    num, den = filters.coefficients(spec, 3.0)  # T is ignored
    np.testing.assert_allclose(num, [k1, k2], rtol=1e-15)
    np.testing.assert_allclose(den, [1.0, k1, k2], rtol=1e-15)
    assert astatism_order(spec) == 2
    assert residual(spec, 2).value == pytest.approx(1 / k2, rel=1e-12)  # 1-F = p^2/den
    res = analyze_filters(1.0, noise=noise)
    assert res["kf2"].astatism_order == 2
    # NEB of (k1 p + k2)/(p^2 + k1 p + k2): (k1^2 + k2)/(4 k1) in Hz
    assert res["kf2"].frequency.neb_hz == pytest.approx((k1**2 + k2) / (4 * k1), rel=1e-10)
    # another noise gives another filter: k2 = sqrt(S_b/S_av) scales as 1/sqrt(S_av)
    loud = dataclasses.replace(noise, S_av=100 * noise.S_av)
    k1l, k2l = riccati.level1_kf_coefficients(loud)
    assert k2l == pytest.approx(k2 / 10, rel=1e-9)
    tf_close(filters.transfer_function(designs.level1_filter("kf2", loud), 1.0),
             ([k1l, k2l], [1.0, k1l, k2l]), rtol=1e-12)


def test_kf2_wins_on_a_noisier_accelerometer():
    """On its own model the steady-state KF beats every linear filter at its tuned T."""
    sc = default_scenario().overlay({"imu": {"accel": {"noise_density_ug_rthz": 4000.0}}})
    res = compare.compare_estimators(sc, tune=True)
    kf = res.level1["kf2"].rms
    others = {n: r.rms for n, r in res.level1.items() if n != "kf2" and r.rms is not None}
    assert others and all(kf <= v * (1 + 1e-9) for v in others.values()), (kf, others)


def test_reduced_characteristic_polynomial_and_routh_hurwitz():
    rng = np.random.default_rng(3)
    A, _, _, H, _ = errormodels.level2_matrices(1.0, 1.0, 1.0)
    for _ in range(200):
        K1, K2, K3 = 10 ** rng.uniform(-3, 1, 3) * rng.choice([-1, 1], 3, p=[0.1, 0.9])
        K = riccati.reduced_gain_matrix(K1, K2, K3)
        np.testing.assert_allclose(np.poly(A - K @ H),
                                   riccati.reduced_characteristic_polynomial(K1, K2, K3),
                                   rtol=1e-9, atol=1e-12)
        eig = np.linalg.eigvals(A - K @ H)
        margin = np.max(eig.real)
        if abs(margin) > 1e-6:
            assert riccati.reduced_is_stable(K1, K2, K3) == (margin < 0)


def test_reduced_variant_a_reads_the_full_gain():
    sol = riccati.level2_kalman(1e-4, 0.4, 1e-3)
    g = riccati.reduced_gains_from_full(sol.K)
    assert g == {"K1": sol.K[0, 0], "K2": sol.K[1, 1], "K3": sol.K[2, 0]}
    with pytest.raises(ValueError, match="3x2"):
        riccati.reduced_gains_from_full(riccati.level2_kalman(1e-4, 0.4).K)
