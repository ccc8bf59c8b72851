"""Monte Carlo statistics against closed forms on seeded synthetic data."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal
import scipy.stats

from workbench.evaluation import metrics
from workbench.simulation import stats


def ar1(rng, runs, n, phi, sigma=1.0):
    """Stationary AR(1) with unit variance: rho(k) = phi^k."""
    x = rng.standard_normal((runs, n))
    x[:, 0] *= sigma
    x[:, 1:] *= sigma * math.sqrt(1 - phi**2)
    return scipy.signal.lfilter([1.0], [1.0, -phi], x, axis=1)


def test_rms_closed_form_and_mask():
    t = np.arange(1000) / 100.0
    x = np.stack([2.0 * np.sin(2 * np.pi * t), 3.0 * np.ones_like(t)])   # whole periods
    assert metrics.rms(x) == pytest.approx(math.sqrt((2.0**2 / 2 + 9.0) / 2), rel=1e-12)
    np.testing.assert_allclose(metrics.rms(x, per_run=True), [math.sqrt(2.0), 3.0], rtol=1e-12)
    mask = t >= 5.0
    x2 = x.copy()
    x2[:, ~mask] = 100.0
    assert metrics.rms(x2, mask) == pytest.approx(metrics.rms(x), rel=1e-12)
    comp = metrics.rms(np.stack([x, 2 * x], -1))
    np.testing.assert_allclose(comp, [metrics.rms(x), 2 * metrics.rms(x)], rtol=1e-12)
    with pytest.raises(ValueError, match="mask"):
        metrics.rms(x, mask[:10])
    with pytest.raises(ValueError, match="no samples"):
        metrics.rms(x, np.zeros(1000, bool))


def test_envelope_and_percentiles_against_gaussian():
    R, n = 4000, 50
    rng = np.random.default_rng(1)
    mu = np.linspace(-1, 1, n)
    sd = np.linspace(0.5, 2.0, n)
    x = mu + sd * rng.standard_normal((R, n))
    env = stats.envelope(x, k=3.0)
    assert np.all(np.abs(env.mean - mu) < 5 * sd / math.sqrt(R))
    np.testing.assert_allclose(env.std, sd, rtol=5 / math.sqrt(2 * (R - 1)))
    np.testing.assert_allclose(env.upper - env.lower, 6 * env.std, rtol=1e-12)
    q = (5.0, 50.0, 95.0)
    p = stats.percentiles(x, q)
    assert p.shape == (3, n)
    for i, qi in enumerate(q):
        z = scipy.stats.norm.ppf(qi / 100)
        # std of a sample quantile: sqrt(p(1-p)/R) / pdf(z) (in units of sd)
        se = math.sqrt(qi / 100 * (1 - qi / 100) / R) / scipy.stats.norm.pdf(z)
        assert np.all(np.abs(p[i] - (mu + z * sd)) < 5 * se * sd)


def test_n_eff_limits_and_exponential_closed_form():
    assert stats.n_eff_exponential(1000, 0.01, 0.0, runs=7) == 7000
    assert stats.n_eff_exponential(1000, 0.01, math.inf, runs=7) == pytest.approx(7.0)
    # N >> tau/dt: N_eff -> R N (1 - phi²) / (1 + phi²)
    phi = math.exp(-0.01 / 0.5)
    n = 200000
    assert stats.n_eff_exponential(n, 0.01, 0.5) == pytest.approx(n * (1 - phi**2) / (1 + phi**2),
                                                                 rel=1e-3)
    rho = phi ** np.arange(5000)
    assert stats.n_eff_from_autocorrelation(rho, 5000, 3) == pytest.approx(
        stats.n_eff_exponential(5000, 0.01, 0.5, 3), rel=1e-12)
    assert stats.ms_relative_std(200) == pytest.approx(0.1)


def test_n_eff_predicts_the_spread_of_the_mean_square():
    # Var(MS) = 2 sigma⁴ / N_eff, checked over M independent trials
    M, n, dt, tau = 4000, 400, 0.01, 0.1
    phi = math.exp(-dt / tau)
    x = ar1(np.random.default_rng(2), M, n, phi)
    ms = np.mean(x**2, axis=1)
    neff = stats.n_eff_exponential(n, dt, tau)
    # relative std of a sample variance over M trials: sqrt((2 + excess kurtosis)/M),
    # kurtosis 12/neff
    tol = 5 * math.sqrt((2 + 12 / neff) / M)
    assert np.var(ms, ddof=1) == pytest.approx(2 / neff, rel=tol)
    assert np.mean(ms) == pytest.approx(1.0, abs=5 * math.sqrt(2 / neff / M))


def test_n_eff_from_data_matches_model():
    R, n, dt, tau = 50, 4000, 0.01, 0.2
    x = ar1(np.random.default_rng(3), R, n, math.exp(-dt / tau))
    est = stats.n_eff_from_data(x)
    assert est == pytest.approx(stats.n_eff_exponential(n, dt, tau, R), rel=0.15)
    rho = stats.autocorrelation(x, 40)
    np.testing.assert_allclose(rho, np.exp(-np.arange(41) * dt / tau), atol=0.03)
    # a constant per run is fully correlated: N_eff = number of runs
    c = np.random.default_rng(4).standard_normal((30, 1)) * np.ones((30, 500))
    assert stats.n_eff_from_data(c) == pytest.approx(30.0, rel=1e-9)


def test_rms_bounds_closed_form_and_large_sample_limit():
    lo, hi = stats.rms_bounds(2.0, 10.0, k=2.0)
    p = scipy.stats.norm.sf(2.0)
    assert lo == pytest.approx(2.0 * math.sqrt(scipy.stats.chi2.ppf(p, 10) / 10), rel=1e-12)
    assert hi == pytest.approx(2.0 * math.sqrt(scipy.stats.chi2.isf(p, 10) / 10), rel=1e-12)
    lo, hi = stats.rms_bounds(1.0, 1e6, k=3.0)
    assert lo == pytest.approx(1 - 3 / math.sqrt(2e6), rel=1e-5)
    assert hi == pytest.approx(1 + 3 / math.sqrt(2e6), rel=1e-5)


@pytest.mark.parametrize("tau", [0.0, 0.05])
def test_rms_check_false_alarm_rate(tau):
    # with k = 2 a correct prediction is rejected in 2 Phi(-2) = 4.55 % of the trials
    trials, R, n, dt = 2000, 10, 200, 0.01
    rng = np.random.default_rng(5 if tau else 6)
    phi = math.exp(-dt / tau) if tau else 0.0
    neff = stats.n_eff_exponential(n, dt, tau, R)
    x = ar1(rng, trials * R, n, phi).reshape(trials, R, n)
    sim = np.sqrt(np.mean(x**2, axis=(1, 2)))
    lo, hi = stats.rms_bounds(1.0, neff, k=2.0)
    rejected = np.mean((sim < lo) | (sim > hi))
    p = 2 * scipy.stats.norm.sf(2.0)
    assert rejected == pytest.approx(p, abs=4 * math.sqrt(p * (1 - p) / trials))
    chk = stats.rms_check(sim[0], 1.0, neff, k=2.0)
    assert chk.ok == bool(lo <= sim[0] <= hi) and chk.ratio == pytest.approx(sim[0])
    assert set(chk.as_dict()) == {"simulated", "predicted", "ratio", "lower", "upper", "n_eff",
                                  "ok"}


def test_rms_check_rejects_a_wrong_prediction():
    x = np.random.default_rng(7).standard_normal((20, 1000)) * 1.1
    neff = 20 * 1000
    assert not stats.rms_check(metrics.rms(x), 1.0, neff).ok
    assert stats.rms_check(metrics.rms(x), 1.1, neff).ok


def test_mean_square_accumulator_equals_one_shot_statistics():
    from workbench.evaluation.metrics import rms
    from workbench.simulation.stats import MeanSquareAccumulator, n_eff_from_data

    rng = np.random.default_rng(4)
    x = scipy.signal.lfilter([1.0], [1.0, -0.9], rng.normal(size=(7, 500)), axis=1) + 0.3
    acc = MeanSquareAccumulator()
    for a, b in ((0, 3), (3, 4), (4, 7)):
        acc.add(x[a:b])
    assert acc.rms() == pytest.approx(rms(x), rel=1e-12)
    assert acc.n_eff() == pytest.approx(n_eff_from_data(x), rel=1e-9)
    with pytest.raises(ValueError, match="samples per run"):
        acc.add(x[:, :10])


def _rho_mixture(N, tau, const, white):
    """rho of a sum of independent parts: a per-run constant (share ``const``), white noise
    (``white``) and a Gauss-Markov process of correlation time ``tau`` samples (the rest)."""
    k = np.arange(N)
    gm = np.exp(-k / tau) if tau else (k == 0).astype(float)
    return const + (1 - const) * ((1 - white) * gm + white * (k == 0))


@pytest.mark.parametrize("N", [1001, 4111, 34000])
@pytest.mark.parametrize("q", [2, 4, 16])
def test_decimated_n_eff_never_overstates_the_exact_sum(N, q):
    # the N_eff of floor(N/q) samples q apart is <= that of all N samples for every
    # non-negative mixture of exponentials (white, Gauss-Markov, constant), and equal
    # to it when the correlation time is long against q samples
    Nq = N // q
    for tau in (0.0, 0.3, 1.0, 3.0, 10.0, 100.0, 1e3, 1e5):
        for const in (0.0, 0.3, 0.8):
            for white in (0.0, 0.5):
                rho = _rho_mixture(N, tau, const, white)
                full = stats.n_eff_from_autocorrelation(rho, N)
                dec = stats.n_eff_from_autocorrelation(rho[:Nq * q:q], Nq)
                assert dec <= full * (1 + 1e-12)
                if tau >= 100 * q and white == 0:
                    assert dec == pytest.approx(full, rel=0.02)
        # white noise loses at most the factor q
        assert stats.n_eff_decimated_exponential(N, 0.01, 0.0, q) == Nq


def test_decimated_accumulator_on_data():
    # seeded AR(1) + per-run constant: the decimated estimate agrees with the closed form
    # of the decimated samples and does not exceed the exact estimate beyond its noise
    R, n, dt, tau = 40, 40000, 0.005, 1.0
    rng = np.random.default_rng(8)
    x = ar1(rng, R, n, math.exp(-dt / tau))
    assert stats.auto_decimation(n) == 8 and stats.auto_decimation(5000) == 1
    exact, auto = stats.MeanSquareAccumulator(decimate=1), stats.MeanSquareAccumulator()
    for a, b in ((0, 15), (15, 40)):
        exact.add(x[a:b])
        auto.add(x[a:b])
    assert auto.rms() == pytest.approx(exact.rms(), rel=1e-12)   # every sample, always
    assert auto.n_decimated == n // 8
    pred = stats.n_eff_decimated_exponential(n, dt, tau, 8, R)
    assert pred <= stats.n_eff_exponential(n, dt, tau, R)
    assert auto.n_eff() == pytest.approx(pred, rel=0.15)
    assert auto.n_eff() <= exact.n_eff() * 1.05
    one = stats.MeanSquareAccumulator()
    one.add(x)
    assert one.n_eff() == auto.n_eff() and one.rms() == auto.rms()   # chunk-invariant
