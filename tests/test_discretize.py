"""Tustin discretisation of F(p) and C(p): identities, astatism, final values, warnings."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import scipy.signal
import sympy as sp

from workbench.analysis import designs, exact
from workbench.models import filters
from workbench.models.errormodels import noise_model
from workbench.scenario import default_scenario
from workbench.models import discretize

#: Every level-1 filter, kf2 designed from the default scenario's noise.
FILTERS = list(designs.level1_filters(noise_model(default_scenario()).level1).values())
DT = 0.005
T = 0.8


def _zpoly(b: np.ndarray, z: complex) -> complex:
    """b(z**-1) = sum b_i z**-i."""
    return complex(np.sum(b * z ** -np.arange(b.size)))


def _symbolic_tustin(name: str, T_: sp.Rational, dt: sp.Rational):
    """Exact Tustin image: numerator/denominator polynomials in q = z**-1."""
    q = sp.Symbol("q")
    N, D = filters.exact_polynomials(name, T_)
    n = D.degree()
    s_num, s_den = 2 * (1 - q), dt * (1 + q)          # p = s_num / s_den

    def sub(poly):
        c = poly.all_coeffs()[::-1]                    # ascending powers of p
        return sp.expand(sum(ci * s_num**i * s_den**(n - i) for i, ci in enumerate(c)))

    return q, sub(N), sub(D)


@pytest.mark.parametrize("name", FILTERS, ids=lambda s: s.name)
def test_tustin_keeps_unit_dc_gain(name):
    F = discretize.compensation(name, T, DT)
    assert F.a[0] == 1.0
    assert abs(F.b.sum() - F.a.sum()) <= 1e-12 * np.abs(F.a).sum()


@pytest.mark.parametrize("name", FILTERS, ids=lambda s: s.name)
def test_symbolic_tustin_keeps_astatism_exactly(name):
    # 1 - F_d = (A - B)/A has the factor (1 - q)^r exactly, r = continuous astatism order
    r = exact.astatism_order(name)
    q, B, A = _symbolic_tustin(name, sp.Rational(4, 5), sp.Rational(1, 200))
    diff = sp.Poly(sp.expand(A - B), q)
    quo, rem = sp.div(diff, sp.Poly((1 - q) ** r, q))
    assert rem.is_zero
    assert quo.eval(1) != 0                           # exactly r, not more
    # the numeric transform matches the exact one
    F = discretize.compensation(name, 0.8, 0.005)
    a = np.array([float(c) for c in sp.Poly(A, q).all_coeffs()[::-1]])
    b = np.array([float(c) for c in sp.Poly(B, q).all_coeffs()[::-1]])
    b = np.pad(b, (0, a.size - b.size))
    np.testing.assert_allclose(F.a, a / a[0], rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(F.b, b / a[0], rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("name", FILTERS, ids=lambda s: s.name)
def test_numeric_discrete_astatism_equals_continuous(name):
    F = discretize.compensation(name, T, DT)
    assert discretize.discrete_astatism_order(F.b, F.a) == exact.astatism_order(name)


@pytest.mark.parametrize("name", FILTERS, ids=lambda s: s.name)
@pytest.mark.parametrize("k", [0, 1, 2])
def test_sampled_polynomial_leaves_the_continuous_residual(name, k):
    """1 - F_d on a sampled t^k/k! GV error tends to lim (D-N)/(p^k D) (final-value theorem)."""
    C = discretize.complement(name, T, DT)
    spec = filters.resolve(name)
    # long enough for the slowest pole of F to die out (e^-30)
    poles = np.roots(filters.coefficients(name, T)[1])
    t_end = 30.0 / np.min(np.abs(poles.real))
    t = np.arange(int(t_end / DT) + 1) * DT
    x = t**k / math.factorial(k)
    out = scipy.signal.lfilter(C.b, C.a, x)
    res = exact.residual(name, k, T if spec.parametric else None)
    scale = np.max(np.abs(x)) * 1e-12 + 1e-12
    if res.bounded:
        assert out[-1] == pytest.approx(res.value, abs=1e-6 * max(1.0, abs(res.value)) + scale)
        # and it has settled
        assert abs(out[-1] - out[-1 - int(1.0 / DT)]) < 1e-6 * max(1.0, abs(res.value)) + scale
    else:
        # unbounded: the output keeps growing like t^(k - r)
        r = exact.astatism_order(name)
        half = out[len(out) // 2]
        assert out[-1] / half == pytest.approx(2.0 ** (k - r), rel=0.05)


@pytest.mark.parametrize("name", FILTERS, ids=lambda s: s.name)
def test_correction_parts_reconstruct_C(name):
    parts = discretize.correction_parts(name, T)
    num, den = filters.coefficients(name, T)
    nc = np.polysub(den, num)
    for p in [0.3 + 0.4j, -0.2 + 2j, 5.0 + 0.1j]:
        C = p * np.polyval(num, p) / np.polyval(nc, p)
        Cp = sum(kj / p ** (j + 1) for j, kj in enumerate(parts.k))
        Cp += np.polyval(parts.num0, p) / np.polyval(parts.den0, p)
        assert Cp == pytest.approx(C, rel=1e-10)
    assert len(parts.k) == max(exact.astatism_order(name) - 1, 0)


def test_correction_closed_forms():
    Tv = 0.7
    ap = discretize.correction_parts("aperiodic", Tv)
    assert ap.k == () and np.polyval(ap.num0, 0) / np.polyval(ap.den0, 0) == pytest.approx(1 / Tv)
    p3 = discretize.correction_parts("paper3", Tv)
    assert p3.k[0] == pytest.approx(1 / (3 * Tv**2), rel=1e-14)
    # paper3: C = (3Tp+1)/(T^2 p (Tp+3))
    for p in [0.5j, 1 + 1j]:
        C = (3 * Tv * p + 1) / (Tv**2 * p * (Tv * p + 3))
        got = p3.k[0] / p + np.polyval(p3.num0, p) / np.polyval(p3.den0, p)
        assert got == pytest.approx(C, rel=1e-12)
    a3 = discretize.correction_parts("astatic3", Tv)
    np.testing.assert_allclose(a3.k, [3 / Tv**2, 1 / Tv**3], rtol=1e-13)
    kf2 = designs.level1_filter("kf2", noise_model(default_scenario()).level1)
    num, _ = filters.coefficients(kf2, 1.0)          # F = (k1 p + k2)/(p^2 + k1 p + k2)
    kf = discretize.correction_parts(kf2, 1.0)       # C = k1 + k2/p (PI)
    assert kf.k[0] == pytest.approx(num[1], rel=1e-12)
    assert np.polyval(kf.num0, 0) / np.polyval(kf.den0, 0) == pytest.approx(num[0], rel=1e-12)


@pytest.mark.parametrize("name", FILTERS, ids=lambda s: s.name)
def test_discrete_loop_closes_to_tustin_F(name):
    """Trapezoid integrator I(z) and C_d(z): I C_d / (1 + I C_d) = F_d(z) on the unit circle."""
    F = discretize.compensation(name, T, DT)
    C = discretize.correction(name, T, DT)
    for w in [1e-3, 0.05, 0.5, 2.0]:
        z = np.exp(1j * w)
        integ = DT / 2 * (1 + 1 / z) / (1 - 1 / z)
        Cd = sum(kj * integ ** (j + 1) for j, kj in enumerate(C.k)) + \
            _zpoly(C.b0, z) / _zpoly(C.a0, z)
        loop = integ * Cd / (1 + integ * Cd)
        assert loop == pytest.approx(_zpoly(F.b, z) / _zpoly(F.a, z), rel=1e-8)
    # the instantaneous gain used to solve the algebraic loop
    assert C.feedthrough == pytest.approx(
        C.b0[0] + sum(kj * (DT / 2) ** (j + 1) for j, kj in enumerate(C.k)))


def test_warns_when_T_is_close_to_the_sample_period():
    with pytest.warns(RuntimeWarning, match=r"T=0.01 s.*5 sample periods"):
        discretize.compensation("paper3", 0.01, DT)
    with pytest.warns(RuntimeWarning, match="sample periods"):
        discretize.correction("aperiodic", 0.02, DT)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        discretize.compensation("paper3", 5 * DT * 1.01, DT)
        discretize.correction("paper3", 1.0, DT)


def test_bad_input_raises_naming_it():
    with pytest.raises(ValueError, match="unknown filter 'paper4'.*paper3"):
        discretize.compensation("paper4", 1.0, DT)
    with pytest.raises(ValueError, match="T must be positive"):
        discretize.compensation("paper3", 0.0, DT)
    with pytest.raises(ValueError, match="T must be positive"):
        discretize.correction("paper3", -1.0, DT)
    with pytest.raises(ValueError, match="dt must be positive"):
        discretize.compensation("paper3", 1.0, 0.0)
    with pytest.raises(ValueError, match="improper"):
        discretize.tustin([1.0, 0.0, 0.0], [1.0, 1.0], DT)
