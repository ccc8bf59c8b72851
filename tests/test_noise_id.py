"""Level-2 noise identification from the innovations: the closed form and the fit.

The model is sampled exactly: (ΔV, Δa) with Δa a random walk of intensity S_a,
``Φ = [[1, Δt], [0, 1]]``, ``Q = S_a [[Δt³/3, Δt²/2], [Δt²/2, Δt]]``, plus white
``ζ_v`` of standard deviation σ_v per epoch.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.analysis.noise_id import identify_level2_noise, third_difference_variance

DT = 0.2
S_A, SIGMA_V = 4e-3, 0.05


def _z2(rng, runs, n, S_a=S_A, sigma_v=SIGMA_V, dt=DT):
    Q = S_a * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
    Lc = np.linalg.cholesky(Q) if S_a > 0 else np.zeros((2, 2))
    v = np.zeros(runs)
    a = rng.standard_normal(runs) * 0.3        # any initial Δa: the third difference removes it
    out = np.empty((runs, n))
    for k in range(n):
        out[:, k] = v
        w = Lc @ rng.standard_normal((2, runs))
        v, a = v + a * dt + w[0], a + w[1]
    return out - sigma_v * rng.standard_normal((runs, n))


@pytest.mark.parametrize("m", [1, 5, 20])
def test_third_difference_variance_is_20_sigma2_plus_Sa_L3(m):
    """One D_L per run from 4000 independent runs: the mean of D² has relative standard
    deviation √(2/R) (D Gaussian); 4.5 of them are allowed."""
    R = 4000
    z = _z2(np.random.default_rng(11 + m), R, 3 * m + 1)
    d = z[:, 3 * m] - 3 * z[:, 2 * m] + 3 * z[:, m] - z[:, 0]
    expected = 20 * SIGMA_V ** 2 + S_A * (m * DT) ** 3
    assert np.mean(d ** 2) == pytest.approx(expected, rel=4.5 * math.sqrt(2 / R))
    # and the helper computes the same statistic over starts and rows
    assert third_difference_variance(z[:, :3 * m + 1], m) == pytest.approx(np.mean(d ** 2))


def test_identification_is_unbiased_over_seeds():
    """40 records of 3000 epochs (10 min at 5 Hz): the mean of the estimates is within
    3.5 standard errors (their spread / √40) of the truth, and each σ_v within 5 %
    (the per-record spread of σ_v is about 1.2 %)."""
    z = _z2(np.random.default_rng(5), 80, 3000)
    fits = [identify_level2_noise(z[2 * i:2 * i + 2], DT) for i in range(40)]
    S = np.array([f.S_a for f in fits])
    s = np.array([f.sigma_v for f in fits])
    assert abs(S.mean() - S_A) < 3.5 * S.std(ddof=1) / math.sqrt(S.size)
    assert abs(s.mean() - SIGMA_V) < 3.5 * s.std(ddof=1) / math.sqrt(s.size)
    assert np.all(np.abs(s / SIGMA_V - 1) < 0.05)
    f = fits[0]
    assert f.R_v == pytest.approx(f.sigma_v ** 2 * DT) and f.samples == 3000
    np.testing.assert_allclose(f.fitted, 20 * f.sigma_v ** 2 + f.S_a * f.lags_s ** 3)


@pytest.mark.parametrize("seed", range(6))
def test_white_part_alone_is_refused_or_negligible(seed):
    """Without an acceleration error the fit either refuses (no growth: a negative
    slope, about half the records) or finds S_a·L³ at the longest lag below a tenth
    of the white part 20σ_v² (the sampling noise of the slope; measured ≤ 0.045)."""
    z = _z2(np.random.default_rng(seed), 2, 3000, S_a=0.0)
    try:
        f = identify_level2_noise(z, DT)
    except ValueError as e:
        assert "not identifiable" in str(e)
        return
    assert f.S_a * f.lags_s[-1] ** 3 < 0.1 * 20 * f.sigma_v ** 2


@pytest.mark.parametrize("z, dt, match", [
    (np.full(100, np.nan), DT, "non-finite"),
    (np.zeros(10), DT, "at least 40"),
    (np.ones(100), DT, "constant"),
    (np.zeros((2, 2, 50)), DT, "axes, n"),
    (np.random.default_rng(0).standard_normal(100), 0.0, "dt"),
])
def test_bad_input_is_refused(z, dt, match):
    with pytest.raises(ValueError, match=match):
        identify_level2_noise(z, dt)
