"""The discrete-time Kalman filter at the GNSS rate, the reference of every discrete ratio.

1. Its steady state agrees with python-control's ``dlqe`` on the same sampled
   model (an independent Riccati solver; ``dlqe`` returns the prior covariance and
   the predictor gain ``F K``), and its per-source parts sum to ``P⁺``.
2. No filter that runs at the GNSS rate has a smaller error covariance at the
   fixes: for random scenarios (white and Gauss–Markov GNSS errors) and random
   designs (the Tustin images of the continuous KF, of structure-b/d reduced
   filters with random stable gains and of cascades with random time constants),
   ``P_filter − P⁺`` is positive semidefinite (the KF minimises the whole
   covariance given the fixes up to the current one, which every Tustin filter
   also uses), so ``J_d ≥ 2``.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.analysis import gnss_errors as ge
from workbench.analysis import level2_compare, reduced, riccati
from workbench.scenario import load_scenario
from workbench.models import level2 as l2t

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True)


def log_uniform(lo: float, hi: float):
    return st.floats(lo, hi).map(lambda x: 10.0 ** x)


@pytest.mark.parametrize("name", ["default", "white_gnss"])
def test_discrete_kalman_agrees_with_dlqe_and_its_parts_sum(name):
    e = ge.gnss_errors(load_scenario(name))
    m = ge.sampled_model(e)
    kd = ge.discrete_kalman(e)
    n = m["F"].shape[0]
    L, P, _ = control.dlqe(m["F"], np.eye(n), m["H"], m["Q"], m["R"])
    np.testing.assert_allclose(kd.P_prior, P, rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(m["F"] @ kd.K, L, rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(sum(kd.contributions.values()), kd.P_post, rtol=1e-8,
                               atol=1e-14)
    # the a-posteriori P is below the prior and below the Tustin image of the continuous KF
    assert np.all(np.diag(kd.P_post) <= np.diag(kd.P_prior))
    Pt = reduced.tustin_kf_discrete_P(e)
    assert np.min(np.linalg.eigvalsh(Pt - kd.P)) >= -1e-9 * np.max(np.diag(Pt))


def test_every_compare_entry_has_j_d_of_at_least_two():
    e = ge.gnss_errors(load_scenario("default"))
    entry = level2_compare.kf_discrete_entry(e)
    P = ge.discrete_kalman(e).P
    assert entry["rms_v_mps_discrete"] ** 2 == pytest.approx(P[1, 1], rel=1e-12)
    assert entry["cost_J_discrete"] == 2.0
    for name, r in reduced.readings(e).items():
        assert r.cost_J_discrete is None or r.cost_J_discrete >= 2.0 - 1e-9, name


def _psd_excess(P: np.ndarray | None, P_kf: np.ndarray) -> float:
    """Smallest eigenvalue of ``P − P_kf`` scaled by each state's KF σ (inf if unbounded)."""
    if P is None:
        return np.inf
    s = 1.0 / np.sqrt(np.diag(P_kf))
    return float(np.min(np.linalg.eigvalsh(s[:, None] * (P - P_kf) * s[None, :])))


@SETTINGS
@given(S_a=log_uniform(-7, -2), sx=log_uniform(-1, 0.7), sv=log_uniform(-2.5, -0.5),
       rate=st.sampled_from([1.0, 5.0, 10.0]), gx=st.floats(0.0, 3.0),
       gv=st.floats(0.0, 0.05), tau=log_uniform(0.5, 2.5),
       k=st.tuples(log_uniform(-1, 1), log_uniform(-1, 1), log_uniform(-1, 1)),
       T=st.tuples(log_uniform(-0.5, 1), log_uniform(-0.5, 1.5), log_uniform(0, 2)))
def test_no_filter_at_the_gnss_rate_beats_the_discrete_kalman_filter(S_a, sx, sv, rate, gx, gv,
                                                                     tau, k, T):
    e = ge.GnssErrors(S_a=S_a, R_x=sx**2 / rate, R_v=sv**2 / rate, rate=rate,
                      sigma_gx=gx, tau_gx=tau, sigma_gv=gv, tau_gv=tau)
    P_kf = ge.discrete_kalman(e).P
    dt = 1.0 / rate
    sol = riccati.level2_kalman(e.S_a, e.R_x, e.R_v)
    filters = {"kf_white": l2t.kalman_estimator(sol.K, "kf")}
    if e.coloured:
        filters["kf_augmented"] = ge.augmented_time_estimator(e)
    filters["mc"] = l2t.cascade_estimator(*T)
    covs = {n: ge.discrete_covariance(l2t.discretize(f, dt), e) for n, f in filters.items()}
    # reduced filters at the continuous optimum of the white model scaled by random factors
    g = riccati.reduced_gains_from_full(sol.K)
    for structure in reduced.STRUCTURES:
        gains = (g["K1"] * k[0], g["K2"] * k[1], g["K3"] * k[2])
        if reduced.is_stable(structure, *gains):
            covs[f"reduced_{structure}"] = ge.discrete_covariance(
                reduced._disc(structure, gains, dt), e)
    assert any(c is not None for c in covs.values())
    for name, P in covs.items():
        assert _psd_excess(P, P_kf) >= -1e-6, (name, P, P_kf)
