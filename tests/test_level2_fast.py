"""The compiled level-2 recursion equals the per-epoch loop (same inputs, 1e-9)."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.models import level2 as l2


def _estimators():
    return [l2.cascade_estimator(1.0, 2.0, 5.0),
            l2.cascade_estimator(0.7, 3.0, 8.0, accel_filter="paper3",
                                 velocity_filter="paper3", position_filter="paper3"),
            l2.kalman_estimator([[1.2, 0.1], [0.6, 0.9], [0.05, 0.3]]),
            l2.kalman_estimator([[1.0, 0.0], [0.0, 1.0], [0.2, 0.0]])]


@pytest.mark.parametrize("est", _estimators(), ids=lambda e: f"{e.name}-{e.n_states}")
@pytest.mark.parametrize("with_outage", [False, True])
@pytest.mark.parametrize("coast_with_accel", [True, False])
def test_fast_equals_loop(est, with_outage, coast_with_accel):
    rng = np.random.default_rng(7)
    R, m, dt = 3, 1500, 0.2
    t = np.arange(m) * dt
    z = np.stack([0.01 * t**2 / 2, 0.01 * t], -1) + rng.standard_normal((R, 2, m, 2))
    valid = np.ones((R, 2, m), dtype=bool)
    if with_outage:
        valid[:, :, 400:700] = False
        valid[1, 0, 900:905] = False          # per-run, per-axis gaps
        z[~valid] = np.nan                    # ignored where not valid
    x0 = rng.standard_normal((R, 2, est.n_states))
    disc = l2.discretize(est, dt, coast_with_accel=coast_with_accel)
    fast = l2.run_estimator(disc, z, valid, x0=x0, engine="fast")
    loop = l2.run_estimator(disc, z, valid, x0=x0, engine="loop")
    assert fast.shape == loop.shape == (R, 2, m, 3)
    assert np.max(np.abs(fast - loop)) <= 1e-9


def test_single_run_and_default_engine():
    est = l2.cascade_estimator(1.0, 2.0, 5.0)
    disc = l2.discretize(est, 0.2)
    z = np.random.default_rng(1).standard_normal((800, 2))
    np.testing.assert_allclose(l2.run_estimator(disc, z), l2.run_estimator(disc, z, engine="loop"),
                               rtol=0, atol=1e-9)


def test_unknown_engine_is_rejected():
    disc = l2.discretize(l2.cascade_estimator(1.0, 2.0, 5.0), 0.2)
    with pytest.raises(ValueError, match="engine 'lop'.*did you mean 'loop'"):
        l2.run_estimator(disc, np.zeros((10, 2)), engine="lop")


@pytest.mark.parametrize("m", [1, 2, 5, 8, 9, 17, 1000])
def test_blocked_form_at_every_length(m):
    """Lengths below, at and across the block size of the blocked form."""
    est = l2.cascade_estimator(1.0, 2.0, 5.0)
    disc = l2.discretize(est, 0.2)
    rng = np.random.default_rng(m)
    z = rng.standard_normal((4, m, 2))
    x0 = rng.standard_normal((4, est.n_states))
    fast = l2.run_estimator(disc, z, x0=x0)
    loop = l2.run_estimator(disc, z, x0=x0, engine="loop")
    assert np.max(np.abs(fast - loop)) <= 1e-9


def test_non_finite_measurements_at_valid_epochs_are_rejected():
    disc = l2.discretize(l2.cascade_estimator(1.0, 2.0, 5.0), 0.2)
    z = np.zeros((2, 50, 2))
    z[1, 10, 0] = np.nan
    for valid in (None, np.ones(50, dtype=bool)):
        with pytest.raises(ValueError, match="non-finite"):
            l2.run_estimator(disc, z, valid)
    ok = np.ones(50, dtype=bool)
    ok[10] = False                                  # NaN where not valid: ignored
    assert np.all(np.isfinite(l2.run_estimator(disc, z, ok)))
