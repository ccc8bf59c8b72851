"""NEB, bandwidth, peak gain, slopes; time-domain responses against the final-value theorem."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.integrate
import scipy.signal

from workbench.analysis import exact, frequency
from workbench.models import filters

# One-sided NEB ∫0^∞|F(j2πf)|²df closed forms (Hz), T in s.
NEB = {
    "aperiodic": lambda T: 1 / (4 * T),
    "paper3": lambda T: 3 / (8 * T),
    "astatic3": lambda T: 33 / (32 * T),
    "butter2": lambda T: math.sqrt(2) / (8 * T),
}


@pytest.mark.parametrize("name", list(NEB))
@pytest.mark.parametrize("T", [0.05, 0.5, 1.0, 20.0])
def test_neb_closed_form(name, T):
    assert frequency.noise_equivalent_bandwidth_hz(name, T) == pytest.approx(NEB[name](T),
                                                                               rel=1e-10)


@pytest.mark.parametrize("name", list(NEB))
def test_h2_norm_against_quadrature(name):
    T = 0.8
    F = filters.transfer_function(name, T)
    g2 = lambda f: abs(F(2j * math.pi * f)) ** 2  # noqa: E731
    # split at the corner: the integrand is smooth, the tail decays at least as f^-2
    fc = 1 / (2 * math.pi * T)
    quad = sum(scipy.integrate.quad(g2, a, b, limit=200, epsabs=1e-13, epsrel=1e-12)[0]
               for a, b in [(0, fc), (fc, 100 * fc), (100 * fc, math.inf)])
    assert frequency.noise_equivalent_bandwidth_hz(name, T) == pytest.approx(quad, rel=1e-8)


def test_peak_of_paper3_closed_form():
    # |F|² = (1+9x)/(1+x)³, x = (Tω)²: maximum at x = 1/3, value 27/16.
    T = 0.5
    db, f = frequency.peak_gain("paper3", T)
    assert db == pytest.approx(10 * math.log10(27 / 16), rel=1e-12)
    assert f == pytest.approx(1 / (2 * math.pi * T * math.sqrt(3)), rel=1e-9)


def test_peak_of_astatic3_closed_form():
    # |F|² = (1+3x+9x²)/(1+x)³: maximum at x = 4/3, value 567/343.
    T = 2.0
    db, f = frequency.peak_gain("astatic3", T)
    assert db == pytest.approx(10 * math.log10(567 / 343), rel=1e-12)
    assert f == pytest.approx(math.sqrt(4 / 3) / (2 * math.pi * T), rel=1e-9)


@pytest.mark.parametrize("name", ["aperiodic", "butter2"])
def test_no_overshoot_filters_peak_at_dc(name):
    db, f = frequency.peak_gain(name, 1.0)
    assert db == pytest.approx(0.0, abs=1e-12) and f == 0.0


def test_bandwidth_closed_forms():
    T = 0.25
    # aperiodic and Butterworth: half power at ω = 1/T.
    for name in ("aperiodic", "butter2"):
        assert frequency.bandwidth_3db_hz(name, T) == pytest.approx(1 / (2 * math.pi * T),
                                                                    rel=1e-12)
    # paper3: (1+9x)/(1+x)^3 = 1/2  ->  x^3 + 3x^2 - 15x - 1 = 0, positive root
    x = max(r.real for r in np.roots([1, 3, -15, -1]) if abs(r.imag) < 1e-12)
    assert frequency.bandwidth_3db_hz("paper3", T) == pytest.approx(
        math.sqrt(x) / (2 * math.pi * T), rel=1e-10)


def test_slopes():
    want = {"aperiodic": (-20, 20), "paper3": (-40, 40), "astatic3": (-20, 60),
            "butter2": (-40, 20)}
    for name, (hf, lf) in want.items():
        assert frequency.slopes_db_per_decade(name) == (hf, lf)
        # and the Bode data show them: one decade far above / below the corner
        d = frequency.bode_data(name, 1.0, f_hz=np.array([1e-4, 1e-3, 1e3, 1e4]))
        assert d["mag_F_db"][3] - d["mag_F_db"][2] == pytest.approx(hf, abs=0.05)
        assert d["mag_1mF_db"][1] - d["mag_1mF_db"][0] == pytest.approx(lf, abs=0.05)


def test_bode_figure_returned_not_shown():
    fig = frequency.bode_figure(1.0)
    assert len(fig.axes) == 3
    assert len(fig.axes[0].lines) == len(filters.names())


POLY_INPUTS = {"ramp": (1, lambda t: t), "parabola": (2, lambda t: t**2 / 2)}


@pytest.mark.parametrize("name", ["aperiodic", "paper3", "astatic3", "butter2"])
@pytest.mark.parametrize("signal", list(POLY_INPUTS))
def test_tf_ss_and_discrete_runs_agree_with_final_value(name, signal):
    T, dt, tend = 0.5, 1e-3, 30.0
    k, u_of_t = POLY_INPUTS[signal]
    t = np.arange(0.0, tend, dt)
    u = u_of_t(t)
    C = filters.complement(name, T)
    y_tf = control.forced_response(C, t, u).outputs
    y_ss = control.forced_response(control.ss(C), t, u).outputs
    Cd = control.sample_system(C, dt, method="bilinear")
    y_d = scipy.signal.lfilter(np.ravel(Cd.num[0][0]), np.ravel(Cd.den[0][0]), u)
    scale = max(1.0, np.max(np.abs(y_tf)))
    np.testing.assert_allclose(y_ss, y_tf, atol=1e-9 * scale)
    np.testing.assert_allclose(y_d, y_tf, atol=2e-5 * scale)  # O(dt²) bilinear error
    res = exact.residual(name, k, T)
    tail = y_tf[-1]
    if res.bounded:
        # 30 s = 60 T: the transient e^{-t/T} t^n is far below 1e-9
        assert tail == pytest.approx(res.value, abs=1e-7)
    else:
        assert abs(y_tf[-1] - y_tf[-1001]) > 0.1  # still growing: unbounded
