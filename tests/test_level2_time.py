"""Level-2 time-domain estimators: transfer functions, discretisation, coasting."""

from __future__ import annotations

import control
import numpy as np
import pytest

from workbench.models import filters
from workbench.models import level2 as l2


def _fr(sys, w):
    return np.asarray(sys(1j * w))  # (outputs, inputs)


@pytest.mark.parametrize("w", [1e-3, 0.03, 0.4, 2.0, 9.0])
def test_cascade_transfer_functions_match_the_paper_structure(w):
    Ta, Tv, Tp = 1.3, 2.0, 4.5
    est = l2.cascade_estimator(Ta, Tv, Tp)
    G = _fr(est.system(), w)
    s = 1j * w
    F = filters.transfer_function("paper3", Ta)(s)
    F2 = filters.transfer_function("butter2", Tv)(s)
    F1 = filters.transfer_function("butter2", Tp)(s)
    da = s * F                                   # Δâ = p F Z2
    dv = F2 + (1 - F2) * da / s                  # ΔV̂ = F2 Z2 + (1 − F2) Δâ / p
    np.testing.assert_allclose(G[2], [0, da], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(G[1], [0, dv], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(G[0], [F1, (1 - F1) * dv / s], rtol=1e-9, atol=1e-12)


def test_kalman_estimator_transfer_function():
    K = np.array([[1.2, 0.1], [0.6, 0.9], [0.05, 0.3]])
    est = l2.kalman_estimator(K)
    w = 0.7
    G = _fr(est.system(), w)
    want = np.linalg.solve(1j * w * np.eye(3) - (l2.ERROR_MODEL_A - K @ l2.ERROR_MODEL_H), K)
    np.testing.assert_allclose(G, want, rtol=1e-12)


def test_estimators_are_stable():
    est = l2.cascade_estimator(1.0, 2.0, 5.0)
    assert np.max(np.linalg.eigvals(est.A).real) < 0


def test_tustin_run_converges_to_continuous_response_at_second_order():
    est = l2.cascade_estimator(1.0, 2.0, 5.0)
    tend = 60.0
    u_of_t = lambda t: np.stack([np.sin(0.3 * t) * 3, np.cos(0.2 * t)], axis=0)  # noqa: E731
    tf = np.linspace(0, tend, 60001)
    ref = control.forced_response(est.system(), tf, u_of_t(tf)).outputs
    errs = []
    for dt in (0.2, 0.1):
        t = np.arange(0, tend + dt / 2, dt)
        y = l2.run_estimator(l2.discretize(est, dt), u_of_t(t).T)
        idx = np.round(t / (tend / 60000)).astype(int)
        errs.append(np.max(np.abs(y.T - ref[:, idx])))
    assert errs[1] < 1e-2
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.15)  # O(dt²)


def test_noise_free_errors_are_tracked_exactly_in_steady_state():
    # ΔX = c t² / 2 (constant Δa = c): every estimator has astatism ≥ 3 on ΔX from Z1/Z2
    dt, m, c = 0.2, 6000, 0.01
    t = np.arange(m) * dt
    z = np.stack([c * t**2 / 2, c * t], axis=-1)
    for est in (l2.cascade_estimator(1.0, 2.0, 5.0),
                l2.kalman_estimator([[1.0, 0.0], [0.0, 1.0], [0.2, 0.0]])):
        y = l2.run_estimator(l2.discretize(est, dt), z)
        np.testing.assert_allclose(y[-1], [c * t[-1] ** 2 / 2, c * t[-1], c], rtol=1e-12, atol=1e-9)


def test_coasting_follows_the_model_with_held_acceleration():
    est = l2.kalman_estimator([[1.0, 0.0], [0.0, 1.0], [0.2, 0.0]])
    dt, m, c = 0.2, 3000, 0.02
    t = np.arange(m) * dt
    z = np.stack([c * t**2 / 2, c * t], axis=-1)
    valid = t < 400
    y = l2.run_estimator(l2.discretize(est, dt), z, valid)
    # during the outage the estimate keeps extrapolating ΔX = c t²/2 (Δâ held at c)
    np.testing.assert_allclose(y[-1, 0], c * t[-1] ** 2 / 2, rtol=1e-3)
    np.testing.assert_allclose(y[~valid, 2], y[np.argmin(valid) - 1, 2], rtol=1e-12)


def test_bad_inputs():
    with pytest.raises(ValueError, match="K must have shape"):
        l2.kalman_estimator(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="T_velocity must be positive"):
        l2.cascade_estimator(1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="z must have shape"):
        l2.run_estimator(l2.discretize(l2.cascade_estimator(1, 2, 5), 0.2), np.zeros(10))
