"""Level-2 error predicted through a GNSS outage against a seeded Monte Carlo."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.analysis import gnss_errors as ge
from workbench.analysis import mission, reduced
from workbench.models import level2 as l2t
from workbench.simulation import stats

from _gm_truth import truth_and_measurements

E = ge.GnssErrors(S_a=1e-3, R_x=0.5**2 / 5, R_v=0.05**2 / 5, rate=5.0,
                  sigma_gx=1.0, tau_gx=10.0, sigma_gv=0.03, tau_gv=5.0)


def _truth_and_z(runs, m, dt, rng):
    return truth_and_measurements(E, runs, m, dt, rng)


def test_prediction_through_an_outage_matches_monte_carlo():
    dt, runs, m = 0.2, 600, 1400
    x, z = _truth_and_z(runs, m, dt, np.random.default_rng(5))
    valid = np.ones(m, bool)
    valid[1000:1150] = False                     # a 30 s outage after 200 s of settling
    ests = {"kf_full": ge.augmented_time_estimator(E),
            "kf_reduced_d": l2t.kalman_estimator(reduced.gain_matrix("d", **reduced.gains_d(E)))}
    for name, est in ests.items():
        disc = l2t.discretize(est, dt)
        var = mission.outage_error_variance(disc, E, valid)
        y = l2t.run_estimator(disc, z, valid)
        # before the outage the prediction is the stationary one
        np.testing.assert_allclose(var[500], np.diag(ge.discrete_covariance(disc, E)), rtol=1e-9)
        for lo, hi in ((1000, 1150), (1150, 1300), (700, 1000)):   # outage, recovery, before
            for j in (0, 1):
                err = (y[:, lo:hi, j] - x[:, lo:hi, j])
                pred = math.sqrt(float(np.mean(var[lo:hi, j])))
                # N_eff = runs: the window mean squares of different runs are independent
                # (the window is not stationary, so no autocorrelation-based N_eff)
                r = stats.rms_check(float(np.sqrt(np.mean(err**2))), pred, runs, k=4.0)
                assert r.ok, (name, lo, j, r)
        # the error grows through the outage
        assert var[1149, 0] > 3 * var[999, 0]
    fig = mission.band_figure(np.arange(m) * dt, var[:, 0], y[:50, :, 0] - x[:50, :, 0], valid)
    assert len(fig.axes) == 1 and len(fig.axes[0].lines) == 21


def test_cascade_is_refused_with_a_clear_message():
    disc = l2t.discretize(l2t.cascade_estimator(1.0, 2.0, 5.0), 0.2)
    with pytest.raises(ValueError, match="not of Kalman type"):
        mission.outage_error_variance(disc, E, np.ones(10, bool))
