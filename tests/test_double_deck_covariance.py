"""Tilt covariance of the closed double deck in straight flight: identities, limits, Monte Carlo.

The analysis (:mod:`workbench.analysis.double_deck`) is checked three ways:

* identities — the discrete Lyapunov solution equals the integral of the transfer
  functions on the unit circle (two independent constructions of the same loop), and
  with the gyro-bias channel off it is the complementary form
  ``∫ |F|² S_AV + |1 − FH|² S_GV`` built here from the SOS alone;
* limits — as ``Δt → 0`` the paper's filter ``F = (3Tp+1)/(Tp+1)³`` gives the continuous
  closed forms ``σ² = ¾ S_g T + ¾ S_a/(g²T) + (7/4) S_v/(g²T³)`` (``S_v = σ_v²Δt``;
  residuals of order ``Δt/T``), the gyro part is linear in ``S_g``, a longer ``T``
  lowers the GNSS part;
* seeded Monte Carlo of :func:`~workbench.estimators.double_deck.engine.estimate_double_deck` on
  straight flights (biases 0, true start), tolerances from the effective number of
  independent samples (:mod:`workbench.simulation.stats`): ``N_eff`` from the model's
  own autocorrelation for the stationary case, from the data when the heading weight
  makes the accelerometer-bias estimate random-walk.

Sensors of the flight (tests/_synth.py): gyro σ 1e-3 rad/s and accelerometer σ 0.02 m/s²
at 100 Hz (PSDs σ²/100), GNSS velocity σ_v = 0.05 m/s at 5 Hz.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.signal
from _synth import coordinated_flight

from workbench.analysis import double_deck as dd
from workbench.models import discretize
from workbench.simulation import stats
from workbench.estimators.double_deck.engine import CLOSED_DECK, estimate_double_deck

G = 9.80665
RATE = 100.0
NOISE = dict(gyro_psd=1e-3**2 / RATE, accel_psd=0.02**2 / RATE, sigma_v=0.05)


def _rel(a, b):
    return abs(a / b - 1.0)


def _split(kw: dict) -> dict:
    """``kw`` with its deck settings gathered into ``deck`` (changes of ``CLOSED_DECK``)."""
    deck = {k: v for k, v in kw.items() if k in CLOSED_DECK.as_dict()}
    return {**{k: v for k, v in kw.items() if k not in deck},
            "deck": CLOSED_DECK.with_(**deck)}


def _cov(**kw):
    return dd.closed_deck_tilt_covariance(**_split(kw))


def _freq(**kw):
    return dd.closed_deck_tilt_variance_frequency(**_split(kw))


def _hist(duration, **kw):
    return dd.closed_deck_tilt_history(duration, **_split(kw))


@pytest.mark.parametrize("filter, T, dtg, rate, tau_g", [
    ("paper3", 4.0, 0.2, 100.0, 60.0),
    ("paper3", 4.0, 0.2, 100.0, math.inf),
    ("paper3", 8.0, 0.1, 200.0, 20.0),
    ("butter2", 2.0, 0.1, 100.0, 30.0),
])
def test_lyapunov_equals_frequency_integral(filter, T, dtg, rate, tau_g):
    kw = dict(filter=filter, T=T, dtg=dtg, imu_rate_hz=rate, calibration_tau=tau_g, **NOISE)
    c = _cov(heading_accel=math.inf, **kw)
    f = _freq(**kw)
    for s in dd.SOURCES:
        assert _rel(f[s], getattr(c, s)) < 1e-6, (s, f[s], getattr(c, s))
    assert _rel(f["variance"], c.variance) < 1e-6
    assert _rel(f["variance_at_fixes"], c.variance_at_fixes) < 1e-6
    assert c.variance == pytest.approx(c.gnss_velocity + c.accel + c.gyro, rel=1e-12)
    assert c.rms == pytest.approx(math.sqrt(c.variance))
    assert c.autocorrelation[0] == 1.0 and abs(c.autocorrelation[-1]) < 1e-8


def test_complementary_form_without_gyro_calibration():
    """κ_g = 0: the tilt error at the fixes is e = F v − (1 − FH) y with y a random walk,
    σ² = (1/π)∫_0^π |F|² γ_AV + |1 − FH|² S_gΔt/|1 − z⁻¹|² dω (F from the SOS here)."""
    dtg, M = 0.2, 20
    c = _cov(dtg=dtg, imu_rate_hz=RATE, calibration_tau=math.inf,
                                       heading_accel=math.inf, **NOISE)
    sos = discretize.compensation_sos("paper3", 4.0, dtg)
    w = np.linspace(1e-9, math.pi, 2**17 + 1)
    _, F = scipy.signal.sosfreqz(sos, worN=w)
    q = np.exp(-1j * w)
    H = 0.5 * (1 + q)
    Sg, sa2, sv = NOISE["gyro_psd"], NOISE["accel_psd"] * RATE, NOISE["sigma_v"]
    g_av = (sv**2 * np.abs(1 - q) ** 2 / (G * dtg) ** 2
            + sa2 * ((M - 1) + 0.25 * np.abs(1 + q) ** 2) / (G * M) ** 2 + Sg * dtg / 12)
    g_gv = Sg * dtg / np.abs(1 - q) ** 2
    integrand = np.abs(F) ** 2 * g_av + np.abs(1 - F * H) ** 2 * g_gv
    var = scipy.integrate.simpson(integrand, x=w) / math.pi
    assert _rel(var, c.variance_at_fixes) < 1e-6, (var, c.variance_at_fixes)


def test_continuous_limit_of_the_paper_filter():
    """Δt → 0, κ_g = 0: ¾ S_g T, ¾ S_a/(g²T), (7/4) σ_v²Δt/(g²T³), each within 3Δt/T,
    and the residual shrinks with Δt (it is discretisation, not a modelling gap)."""
    T = 4.0
    cases = {"gyro": (dict(gyro_psd=1e-8, accel_psd=0.0, sigma_v=0.0), lambda dt: 0.75e-8 * T),
             "accel": (dict(gyro_psd=0.0, accel_psd=4e-6, sigma_v=0.0),
                       lambda dt: 0.75 * 4e-6 / (G**2 * T)),
             "gnss_velocity": (dict(gyro_psd=0.0, accel_psd=0.0, sigma_v=0.05),
                               lambda dt: 1.75 * 0.05**2 * dt / (G**2 * T**3))}
    for name, (kw, closed) in cases.items():
        err = {}
        for dt in (0.04, 0.01):
            c = _cov(T=T, dtg=dt, imu_rate_hz=1000.0,
                                               calibration_tau=math.inf,
                                               heading_accel=math.inf, **kw)
            err[dt] = _rel(getattr(c, name), closed(dt))
            assert err[dt] < 3 * dt / T, (name, dt, err[dt])
        assert err[0.01] < 0.5 * err[0.04], (name, err)


def test_gyro_part_scales_with_the_psd_and_a_longer_T_lowers_the_gnss_part():
    a = _cov(heading_accel=math.inf, **NOISE)
    b = _cov(heading_accel=math.inf,
                                       **{**NOISE, "gyro_psd": 3 * NOISE["gyro_psd"]})
    assert b.gyro == pytest.approx(3 * a.gyro, rel=1e-9)
    assert b.gnss_velocity == pytest.approx(a.gnss_velocity, rel=1e-9)
    slow = _cov(T=8.0, heading_accel=math.inf, **NOISE)
    assert slow.gnss_velocity < 0.25 * a.gnss_velocity        # ~(4/8)³ in the continuous limit
    assert slow.accel < a.accel and slow.gyro > a.gyro
    # the gyro-bias channel (proportional feedback of ŷ on the frame's rate) is in the model
    off = _cov(calibration_tau=math.inf, heading_accel=math.inf,
                                         **NOISE)
    assert off.gyro != pytest.approx(a.gyro, rel=1e-3)


def test_heading_weight_statistics_against_sampling():
    """w̄, K, γ₀, γ₁ of ``w a`` against a seeded sequence of differenced GNSS velocity
    noise (5 standard errors of each sample moment)."""
    sv, dt, a0 = 0.05, 0.2, 2.0
    h = dd.heading_weight_statistics(sv, dt, a0)
    rng = np.random.default_rng(11)
    nu = rng.normal(0.0, sv, (2_000_001, 2))
    a = np.diff(nu, axis=0) / dt
    X = np.sum(a**2, axis=1)
    w = X / (X + a0**2)
    assert h.accel_var == pytest.approx(2 * sv**2 / dt**2)
    eps = (w - h.gain) * a[:, 0]
    for val, sample in ((h.mean, w), (h.gain, w * a[:, 0] ** 2 / h.accel_var),
                        (h.eps_var, eps**2), (h.eps_lag1, eps[1:] * eps[:-1])):
        se = sample.std() / math.sqrt(sample.size)
        assert abs(sample.mean() - val) < 5 * se, (val, sample.mean(), se)
    # ε is uncorrelated with the acceleration noise at lags 0 and ±1 (the linearisation)
    for lag_prod in (eps * a[:, 0], eps[1:] * a[:-1, 0], eps[:-1] * a[1:, 0]):
        assert abs(lag_prod.mean()) < 5 * lag_prod.std() / math.sqrt(lag_prod.size)
    off = dd.heading_weight_statistics(sv, dt, math.inf)
    assert (off.mean, off.gain, off.eps_var, off.eps_lag1) == (0.0, 0.0, 0.0, 0.0)


def test_history_converges_without_heading_weight_and_grows_with_it():
    kw = dict(**NOISE)
    st = _cov(**kw)
    h0 = _hist(400.0, heading_accel=math.inf, **kw)
    assert _rel(h0.variance[-1], st.variance) < 1e-6
    assert _rel(h0.variance_at_fixes[-1], st.variance_at_fixes) < 1e-6
    assert np.all(h0.accel_bias_variance == 0.0)
    h = _hist(600.0, **kw)
    assert st.heading_weight == pytest.approx(dd.heading_weight_statistics(0.05, 0.2, 2.0).mean)
    late = h.time > 400.0
    slope = np.polyfit(h.time[late], h.variance[late], 1)[0]
    bslope = np.polyfit(h.time[late], h.accel_bias_variance[late], 1)[0]
    assert slope == pytest.approx(st.tilt_variance_rate, rel=0.02)
    assert bslope == pytest.approx(st.accel_bias_diffusion, rel=0.02)
    # the tilt absorbs b̂_h/g: the rates differ by g²
    assert st.tilt_variance_rate * G**2 == pytest.approx(st.accel_bias_diffusion, rel=0.02)


@pytest.mark.parametrize("kw, msg", [
    (dict(gyro_psd=-1.0, accel_psd=0.0, sigma_v=0.0), "gyro_psd"),
    (dict(heading_accel=0.0, **NOISE), "heading_accel"),
    (dict(calibration_tau=0.0, **NOISE), "calibration_tau"),
    (dict(dtg=-0.2, **NOISE), "dtg"),
])
def test_bad_input_is_refused(kw, msg):
    with pytest.raises(ValueError, match=msg):
        _cov(**kw)


def test_history_refuses_a_duration_below_one_fix():
    with pytest.raises(ValueError, match="shorter than one GNSS period"):
        _hist(0.1, **NOISE)


# --------------------------------------------------------------------------- Monte Carlo

T0 = 40.0          # transient discarded: 10 T (the history shows < 0.5 % left after it)


def _monte_carlo(runs: int, duration: float, seed0: int, **kw):
    """Tilt error (body x, y components of d̂ − d, rad) after T0 as (2·runs, N) pooled axes,
    and the horizontal accelerometer-bias estimates at the end, (2·runs,)."""
    acc = stats.MeanSquareAccumulator(decimate=1)
    late = stats.MeanSquareAccumulator(decimate=1)
    b_end = []
    for r in range(runs):
        s = coordinated_flight(False, seed0 + r, duration=duration, rate=RATE,
                               b_a=(0.0, 0.0, 0.0), b_g=(0.0, 0.0, 0.0))
        res = estimate_double_deck(s["t"], s["gyro"], s["accel"], s["tg"], s["vg"],
                                   gravity=G, initial_down=s["down"][0],
                                   initial_north=s["north"], gyro_bias=np.zeros(3),
                                   config=CLOSED_DECK.with_(**kw))
        e = (res.down - s["down"])[:, :2].T
        acc.add(e[:, s["t"] >= T0])
        late.add(e[:, s["t"] >= duration - 100.0])
        b_end.append(res.accel_bias[-1, :2])
    return acc, late, np.concatenate(b_end)


def test_monte_carlo_matches_the_steady_state_covariance():
    """Heading weight switched off in both (a_0 = 10⁴ m/s²): the tilt error is stationary
    after the transient; its MC mean square against ``closed_deck_tilt_covariance``."""
    runs, duration = 96, 300.0
    kw = dict(heading_accel=1e4)
    c = _cov(**kw, **NOISE)
    assert c.tilt_variance_rate * duration < 1e-3 * c.variance
    h = _hist(duration, **kw, **NOISE)
    win = (h.time >= T0) & (h.time < duration)
    assert _rel(h.variance[win].mean(), c.variance) < 5e-3
    acc, _, _ = _monte_carlo(runs, duration, 5000, **kw)
    n_fix = int(round((duration - T0) / c.dt))
    n_eff = stats.n_eff_from_autocorrelation(c.autocorrelation, n_fix, 2 * runs)
    chk = stats.rms_check(acc.rms(), c.rms, n_eff, k=3.0)
    print(f"steady state: MC/prediction variance {chk.ratio**2:.4f}, N_eff {n_eff:.0f}, "
          f"band [{(chk.lower / c.rms)**2:.3f}, {(chk.upper / c.rms)**2:.3f}]")
    assert chk.ok, chk


def test_monte_carlo_matches_the_history_with_the_heading_weight():
    """Default heading weight (a_0 = 2 m/s²): w̄ ≈ 0.056 on noise alone, the horizontal
    accelerometer-bias estimate random-walks and the tilt grows; MC against
    ``closed_deck_tilt_history`` (tilt over the window, N_eff from the data; the bias at the
    end, 2·runs independent values), and well above the w = 0 steady state late on."""
    runs, duration = 128, 400.0
    h = _hist(duration, **NOISE)
    win = (h.time >= T0) & (h.time < duration)
    lwin = (h.time >= duration - 100.0) & (h.time < duration)
    acc, late, b_end = _monte_carlo(runs, duration, 7000)
    tilt = stats.rms_check(acc.rms(), math.sqrt(h.variance[win].mean()), acc.n_eff(), k=3.0)
    bias = stats.rms_check(math.sqrt(np.mean(b_end**2)),
                           math.sqrt(h.accel_bias_variance[lwin][-1]), b_end.size, k=3.0)
    st = _cov(**NOISE)
    _, hi = stats.rms_bounds(st.rms, late.n_eff(), k=3.0)
    print(f"with heading weight: MC/prediction tilt variance {tilt.ratio**2:.4f} "
          f"(N_eff {tilt.n_eff:.0f}), accel-bias variance {bias.ratio**2:.4f} (N {b_end.size}); "
          f"last 100 s / w=0 steady state {(late.rms() / st.rms)**2:.2f}")
    assert tilt.ok, tilt
    assert bias.ok, bias
    assert late.rms() > hi, (late.rms(), hi)


# --------------------------------------------------------------------------- one record
def test_the_analysis_describes_exactly_the_replayed_deck():
    """The covariance analysis, the engine and the replay take the same settings: the deck
    record of the analysis functions (``deck``) and of ``estimate_double_deck``
    (``config``) defaults to the replay's ``DD_CLOSED``, which the replay hands to the
    engine; and the analysis at its defaults equals the analysis given ``DD_CLOSED``
    explicitly."""
    import dataclasses
    import inspect

    from workbench.evaluation.replay.settings import DD_CLOSED
    from workbench.estimators.double_deck.engine import CLOSED_DECK, DoubleDeckConfig

    assert DD_CLOSED is CLOSED_DECK and isinstance(DD_CLOSED, DoubleDeckConfig)
    names = [f.name for f in dataclasses.fields(DD_CLOSED)]
    engine = inspect.signature(estimate_double_deck).parameters
    assert engine["config"].default is DD_CLOSED
    assert not set(names) & set(engine), "deck settings are the record's, not keywords"
    for fn in (dd.closed_deck_tilt_covariance, dd.closed_deck_tilt_history,
               dd.closed_deck_tilt_variance_frequency):
        p = inspect.signature(fn).parameters
        assert p["deck"].default is DD_CLOSED, fn.__name__
        assert not set(names) & set(p), fn.__name__
    same = DoubleDeckConfig(**DD_CLOSED.as_dict())
    assert dd.closed_deck_tilt_covariance(**NOISE).variance == \
        dd.closed_deck_tilt_covariance(deck=same, **NOISE).variance
    assert DD_CLOSED.calibration_tau == 45.0
