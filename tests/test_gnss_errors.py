"""Gauss–Markov GNSS errors: simulated statistics, augmented KF optimality, reduced readings."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _gm_truth import truth_and_measurements
from workbench.analysis import gnss_errors as ge
from workbench.analysis import level2, reduced, riccati
from workbench.analysis.covariance import estimator_from_gain
from workbench.models import errormodels
from workbench.scenario import load_scenario
from workbench.shell.cli import main
from workbench.models import level2 as l2t
from workbench.simulation import stats
from workbench.simulation.gnss import GnssParams, simulate_gnss

WHITE = ge.GnssErrors(S_a=1e-4, R_x=2.5**2 / 5, R_v=0.05**2 / 5, rate=5.0)


def _static_truth(duration: float, rate: float):
    t = np.arange(int(duration * rate) + 1) / rate
    z = np.zeros((t.size, 3))
    return types.SimpleNamespace(time=t, position=z, velocity=z, acceleration=z)


@pytest.mark.parametrize("kind", ["pos", "vel"])
def test_simulated_gm_autocorrelation_is_the_exponential(kind):
    sigma, tau, rate, runs = 1.5, 2.0, 5.0, 1500
    p = GnssParams(rate=rate, **({"gm_position_sigma": sigma, "gm_position_tau": tau}
                                 if kind == "pos" else
                                 {"gm_velocity_sigma": sigma, "gm_velocity_tau": tau}))
    g = simulate_gnss(_static_truth(8.0, 50.0), p, seed=3, runs=runs)
    x = (g.pos_gm if kind == "pos" else g.vel_gm)[:, :, :2]      # (R, m, 2) horizontal axes
    k0 = 5
    n = runs * 2                                                 # independent products
    for lag_s in (0.0, 0.2, 1.0, 2.0, 4.0):
        lag = int(round(lag_s * rate))
        prod = x[:, k0] * x[:, k0 + lag]
        rho = math.exp(-lag_s / tau)
        expected = sigma**2 * rho
        # Var(x_k x_{k+l}) = σ⁴ (1 + ρ²) for jointly Gaussian samples
        tol = 4.5 * sigma**2 * math.sqrt((1 + rho**2) / n)
        assert abs(prod.mean() - expected) < tol, (lag_s, prod.mean(), expected, tol)


def test_white_gnss_truth_and_discrete_covariance_reduce_to_the_white_model():
    t_w = errormodels.level2_truth(errormodels.Level2Noise(WHITE.S_a, WHITE.R_x, WHITE.R_v))
    t_g = ge.level2_truth(WHITE)
    np.testing.assert_array_equal(t_w.A, t_g.A)
    assert set(t_w.sources) == set(t_g.sources)
    sol = riccati.level2_kalman(WHITE.S_a, WHITE.R_x, WHITE.R_v)
    for K in (sol.K, reduced.gain_matrix("b", 0.3, 1.0, 0.01)):
        d = l2t.discretize(l2t.kalman_estimator(K), 0.2)
        ref = l2t.discrete_error_covariance(d, WHITE.S_a, WHITE.R_x, WHITE.R_v)
        np.testing.assert_allclose(ge.discrete_covariance(d, WHITE), ref, rtol=1e-7, atol=1e-12)
    d = l2t.discretize(l2t.cascade_estimator(1.0, 2.0, 5.0), 0.2)
    np.testing.assert_allclose(ge.discrete_covariance(d, WHITE),
                               l2t.discrete_error_covariance(d, WHITE.S_a, WHITE.R_x, WHITE.R_v),
                               rtol=1e-6)


def test_augmented_kf_without_gm_is_the_white_kf():
    sol, _ = ge.augmented_kalman(WHITE)
    np.testing.assert_allclose(sol.K, riccati.level2_kalman(WHITE.S_a, WHITE.R_x, WHITE.R_v).K,
                               rtol=1e-9)


def test_reading_c_gains_are_the_closed_forms():
    g = reduced.gains_c(WHITE)
    w = (WHITE.S_a / WHITE.R_x) ** (1 / 6)
    assert g["K1"] == pytest.approx(2 * w, rel=1e-9)
    assert g["K3"] == pytest.approx(w**3, rel=1e-9)
    assert g["K2"] == pytest.approx(math.sqrt(2) * (WHITE.S_a / WHITE.R_v) ** 0.25, rel=1e-9)


intensities = st.fixed_dictionaries({
    "S_a": st.floats(1e-7, 1e-2), "sx": st.floats(0.1, 5.0), "sv": st.floats(0.005, 0.5),
    "sgx": st.floats(0.0, 5.0), "tgx": st.floats(5.0, 1000.0),
    "sgv": st.floats(0.0, 0.2), "tgv": st.floats(2.0, 300.0)})


def _errors(d) -> ge.GnssErrors:
    return ge.GnssErrors(S_a=d["S_a"], R_x=d["sx"] ** 2 / 5, R_v=d["sv"] ** 2 / 5, rate=5.0,
                         sigma_gx=d["sgx"], tau_gx=d["tgx"], sigma_gv=d["sgv"], tau_gv=d["tgv"])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(intensities, st.tuples(st.floats(0.1, 20), st.floats(0.1, 50), st.floats(0.5, 500)))
def test_augmented_kf_is_below_every_level2_estimator(d, Ts):
    e = _errors(d)
    truth = ge.level2_truth(e)
    sol, kf = ge.augmented_kalman(e)
    best = ge.level2_rms(kf, truth, sol.P)
    # the KF's own covariance is what the Lyapunov analysis finds
    assert best.rms_x_m == pytest.approx(math.sqrt(sol.P[0, 0]), rel=1e-6)
    others = [ge.kf_unaugmented(e)[1], level2.cascade_estimator(*Ts)]
    A = np.diag([1.0, 1.0], k=1)
    H = np.eye(2, 3)
    for name, g in (("b", reduced.gains_a(e)), ("b", reduced.gains_c(e)),
                    ("d", reduced.gains_d(e))):
        others.append(estimator_from_gain(A, reduced.gain_matrix(name, **g), H))
    for est in others:
        r = ge.level2_rms(est, truth, sol.P)
        for mine, ref in ((r.rms_x_m, best.rms_x_m), (r.rms_v_mps, best.rms_v_mps)):
            assert mine is None or mine >= ref * (1 - 1e-6), (est.name, mine, ref)


def test_discrete_covariance_with_gm_matches_seeded_monte_carlo():
    """Exact discrete Lyapunov covariance vs the discretised filter run on sampled truth."""
    e = ge.GnssErrors(S_a=1e-3, R_x=0.5**2 / 5, R_v=0.05**2 / 5, rate=5.0,
                      sigma_gx=1.0, tau_gx=10.0, sigma_gv=0.03, tau_gv=5.0)
    dt, runs, m = 0.2, 400, 1500
    ests = {"kf_full": ge.augmented_time_estimator(e),
            "kf_reduced_d": l2t.kalman_estimator(reduced.gain_matrix("d", **reduced.gains_d(e))),
            "mc": l2t.cascade_estimator(1.0, 2.0, 5.0)}
    rng = np.random.default_rng(11)
    x, z = truth_and_measurements(e, runs, m, dt, rng)
    settle = 500
    for name, est in ests.items():
        disc = l2t.discretize(est, dt)
        P = ge.discrete_covariance(disc, e)
        y = l2t.run_estimator(disc, z)
        for j in (0, 1):
            err = (y[..., j] - x[..., j])[:, settle:]
            r = stats.rms_check(float(np.sqrt(np.mean(err**2))), math.sqrt(P[j, j]),
                                stats.n_eff_from_data(err), k=4.0)
            assert r.ok, (name, j, r)


def test_reduced_optimal_is_not_worse_than_its_starts_and_reports_the_distance():
    e = ge.gnss_errors(load_scenario())
    assert e.coloured
    r = reduced.readings(e)
    Jo = r["kf_reduced_optimal"].cost_J_discrete
    assert Jo <= r["kf_reduced_a"].cost_J_discrete and Jo <= r["kf_reduced_c"].cost_J_discrete
    assert r["kf_reduced_d_optimal"].cost_J_discrete <= r["kf_reduced_d"].cost_J_discrete
    for v in r.values():
        assert v.cost and v.to_dict()["cost"] == v.cost
    d = reduced.continuous_distance(WHITE, reduced.readings(WHITE)["kf_reduced_optimal"].gains,
                                    level2.reduced_gains_optimal(
                                        errormodels.Level2Noise(WHITE.S_a, WHITE.R_x, WHITE.R_v)))
    assert d["cost_J_discrete_at_discrete_gains"] <= d["cost_J_discrete_at_continuous_gains"]
    assert d["max_abs_log_gain_ratio"] > 0 and d["K2_dt"] > 0.5  # K2·Δt = 0.82 at 5 Hz


@pytest.mark.parametrize("key,value", [("gm_position_tau_s", 0.0), ("gm_position_tau_s", -5.0),
                                       ("gm_position_sigma_m", -1.0),
                                       ("gm_velocity_tau_s", 0.0),
                                       ("gm_velocity_sigma_mps", -0.1)])
def test_bad_gm_parameters_exit_2_one_line(tmp_path, capsys, key, value):
    f = tmp_path / "s.toml"
    f.write_text(f"[gnss]\n{key} = {value}\n")
    assert main(["compare", "--scenario", str(f), "--json"]) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert cap.out == "" and len(lines) == 1
    assert f"gnss.{key}" in lines[0] and repr(value) in lines[0]


def test_white_gnss_is_a_shipped_scenario():
    s = load_scenario("white_gnss")
    e = ge.gnss_errors(s)
    assert not e.coloured and e.R_x == pytest.approx(2.5**2 / 5)


@pytest.fixture(scope="module")
def compare_docs():
    from workbench.analysis.compare import compare_estimators
    from workbench.shell.documents import compare_document

    def compare_result(sc, tune):
        return compare_document(compare_estimators(sc, tune=tune))


    s = load_scenario()
    return compare_result(s, tune=False), compare_result(s, tune=True)


def test_compare_level2_has_every_reading_and_the_augmented_kf(compare_docs):
    for doc in compare_docs:
        est = doc["level2"]["estimators"]
        for k in ("kf_reduced_a", "kf_reduced_c", "kf_reduced_d", "kf_reduced_optimal",
                  "kf_reduced", "kf_unaugmented", "kf_full", "mc"):
            assert isinstance(est[k]["cost"], str) and est[k]["cost"], k
        assert est["kf_full"]["augmented"]
        kd = est["kf_discrete"]
        assert kd["discrete_only"] and kd["cost_J_discrete"] == 2.0
        for k, e in est.items():   # the scenario's own KF ranks first, in x and in v
            if e.get("discrete_only"):
                continue
            assert e["rms_x_m"] >= est["kf_full"]["rms_x_m"] * (1 - 1e-6), k
            assert e["rms_v_mps"] >= est["kf_full"]["rms_v_mps"] * (1 - 1e-6), k
            # as the filters run at the GNSS rate, the discrete KF ranks first
            if e["rms_x_m_discrete"] is not None:
                assert e["rms_x_m_discrete"] >= kd["rms_x_m_discrete"] * (1 - 1e-9), k
                assert e["rms_v_mps_discrete"] >= kd["rms_v_mps_discrete"] * (1 - 1e-9), k
                assert e["cost_J_discrete"] >= 2.0 - 1e-9, k
        d = est["kf_reduced_optimal"]["distance_from_continuous_optimum"]
        assert d["cost_J_discrete_at_discrete_gains"] <= d["cost_J_discrete_at_continuous_gains"]


def test_one_verdict_per_claim_whatever_the_tune_flag(compare_docs):
    a, b = ({r["claim"]: r for r in doc["claims"]} for doc in compare_docs)
    assert set(a) == {"level1_not_worse_than_kf", "reduced_gains_from_riccati",
                      "cascade_not_inferior_and_filters_gnss_better"}
    for k in a:
        assert a[k]["holds"] == b[k]["holds"] and a[k]["verdict"] == b[k]["verdict"], k
        assert a[k]["verdict"].startswith("confirmed") == a[k]["holds"]
    c = a["cascade_not_inferior_and_filters_gnss_better"]["tuned"]
    holds = (c["rms_x_ratio"] <= 1.05 and c["rms_v_ratio"] <= 1.05
             and (c["gnss_noise_x_ratio"] < 1 or c["gnss_noise_v_ratio"] < 1))
    assert a["cascade_not_inferior_and_filters_gnss_better"]["holds"] == holds
    l1 = a["level1_not_worse_than_kf"]
    assert l1["holds"] == (l1["tuned"]["rms_ratio"] <= 1.05)
    # the tuned design is never worse than the scenario's
    assert l1["tuned"]["rms_ratio"] <= l1["scenario"]["rms_ratio"] * (1 + 1e-9)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(1e-10, 1e-6), st.floats(1e-14, 1e-9), st.floats(1e-9, 1e-5))
def test_kf2_of_the_noise_is_below_every_tuned_level1_filter(S_g, S_b, S_av):
    from workbench.analysis import claims, tuning

    noise = errormodels.Level1Noise(S_g=S_g, S_b=S_b, S_av=S_av, bias_model="random_walk")
    kf = claims.kf2_rms_rad(noise)
    k1, k2 = riccati.level1_kf_coefficients(noise)   # closed form of the level-1 KF gains
    assert k2 == pytest.approx(math.sqrt(S_b / S_av), rel=1e-6)
    assert k1 == pytest.approx(math.sqrt(S_g / S_av + 2 * k2), rel=1e-6)
    for name in ("paper3", "astatic3", "butter2"):
        t = tuning.tune_filter_T(name, noise)
        # None: unbounded (astatism 1 against a random-walk drift), above any bounded error
        assert t.rms is None or t.rms >= kf * (1 - 1e-6), name


def _quad_variance(blocks) -> float:
    """``(1/π) ∫_0^∞ |Π_i L_i(jω)|² dω`` by adaptive quadrature in log ω: the variance
    per unit two-sided PSD of white noise through the product of the blocks."""
    from scipy.integrate import quad

    def g(u):
        w = math.exp(u)
        h = 1.0
        for num, den in blocks:
            h *= np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
        return abs(h) ** 2 * w / math.pi

    return quad(g, -30.0, 30.0, limit=800, epsabs=0.0, epsrel=1e-11)[0]


@pytest.mark.parametrize("Ts", [(1.0, 2.0, 5.0), (0.1, 22.0, 121.0), (0.88, 22.1, 942.0),
                                (0.05, 50.0, 1000.0)])
def test_cascade_acceleration_error_budget_matches_quadrature(Ts):
    """The acceleration error's share of the cascade's error,
    ``e_x = (1−F1)(1−F2)(1−F)/p³ ξ``, ``e_v = (1−F2)(1−F)/p² ξ``, ``e_a = (1−F)/p ξ``,
    against quadrature of ``|H(jω)|²``, including time-constant spreads of 10⁴ where
    the general route's Sylvester subtraction loses the position variance."""
    from workbench.analysis.covariance import error_budget

    e = _errors({"S_a": 0.0078125, "sx": 1.0, "sv": 0.015625, "sgx": 2.0, "tgx": 180.0,
                 "sgv": 0.0, "tgv": 2.0})
    b = error_budget(ge.level2_truth(e), level2.cascade_estimator(*Ts))
    La, Lv, Lx = level2.cascade_error_chain(*Ts)
    for out, blocks in (("a", [La]), ("v", [La, Lv]), ("x", [La, Lv, Lx])):
        assert b.variance(out, "accel_error") == pytest.approx(
            e.S_a * _quad_variance(blocks), rel=1e-7), out


def test_error_chain_route_equals_the_general_route_where_both_are_exact():
    """At a moderate spread of time constants the general (Schur/Sylvester) route is
    exact to round-off: both routes give the same acceleration-error covariance, for
    the analysis cascade and the time-domain (innovation-form) one alike."""
    import dataclasses

    from workbench.analysis.covariance import error_budget

    e = _errors({"S_a": 0.01, "sx": 1.5, "sv": 0.05, "sgx": 1.0, "tgx": 60.0,
                 "sgv": 0.02, "tgv": 10.0})
    truth = ge.level2_truth(e)
    for est in (level2.cascade_estimator(1.0, 2.0, 5.0),
                ge.as_linear(l2t.cascade_estimator(1.0, 2.0, 5.0))):
        assert est.error_chain is not None
        chain = error_budget(truth, est)
        general = error_budget(truth, dataclasses.replace(est, error_chain=None))
        for src in truth.sources:
            np.testing.assert_allclose(chain.contributions[src], general.contributions[src],
                                       rtol=1e-8, atol=1e-14, err_msg=src)


def test_chain_covariance_closed_form_of_two_first_order_blocks():
    """``u1 = w/(p+a)``, ``u2 = u1/(p+b)``: ``E u1² = 1/(2a)``,
    ``E u1u2 = 1/(2a(a+b))``, ``E u2² = 1/(2ab(a+b))`` (last tap first)."""
    from workbench.analysis.covariance import chain_covariance

    a, b = 0.3, 7.0
    c = chain_covariance([([1.0], [1.0, a]), ([1.0], [1.0, b])])
    np.testing.assert_allclose(c, [[1 / (2 * a * b * (a + b)), 1 / (2 * a * (a + b))],
                                   [1 / (2 * a * (a + b)), 1 / (2 * a)]], rtol=1e-12)
    with pytest.raises(ValueError, match="strictly proper"):
        chain_covariance([([1.0, 0.0], [1.0, a])])
    assert np.all(np.isinf(chain_covariance([([1.0], [1.0, -a])])))


def test_error_budget_keeps_precision_across_a_wide_time_constant_spread():
    """The cascade (0.1, 22, 121) s once got a negative position variance from the
    acceleration error on the general route, while its neighbours at T1 = 120 and
    122 s got +1.8e-4 m²: the budget is now smooth and positive there."""
    e = _errors({"S_a": 0.0078125, "sx": 1.0, "sv": 0.015625, "sgx": 0.0, "tgx": 5.0,
                 "sgv": 0.0, "tgv": 2.0})
    truth = ge.level2_truth(e)
    from workbench.analysis.covariance import error_budget

    v = [error_budget(truth, level2.cascade_estimator(0.1, 22.0, T1)).variance(
        "x", "accel_error") for T1 in (120.0, 121.0, 122.0)]
    assert min(v) > 0
    assert v[1] == pytest.approx(0.5 * (v[0] + v[2]), rel=0.05)
