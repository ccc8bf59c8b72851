"""Property tests over the filter family (hypothesis): identities that hold for every F(p)."""

from __future__ import annotations

import math

import numpy as np
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.analysis import exact, frequency
from workbench.models import filters

registered = st.sampled_from(["aperiodic", "paper3", "astatic3", "butter2"])
time_constants = st.floats(min_value=1e-3, max_value=1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(name=registered, T=time_constants)
def test_F_plus_complement_is_one(name, T):
    w = np.logspace(-3, 3, 50) / T
    F = filters.transfer_function(name, T)(1j * w)
    C = filters.complement(name, T)(1j * w)
    np.testing.assert_allclose(F + C, 1.0, atol=1e-10)


@settings(max_examples=40, deadline=None)
@given(name=registered, T=time_constants)
def test_neb_positive_and_scales_as_one_over_T(name, T):
    neb = frequency.noise_equivalent_bandwidth_hz(name, T)
    assert neb > 0
    # every registered family is F(Tp): NEB(T) = NEB(1)/T
    assert math.isclose(neb * T, frequency.noise_equivalent_bandwidth_hz(name, 1.0), rel_tol=1e-8)


# Random stable filters with F(0) = 1 and a prescribed number r of matched low-order
# coefficients: D = prod(tau_i p + 1), N = the low-order part of D up to p^(r-1) plus a
# random perturbation at order >= r.  By construction 1 - F has astatism exactly r.
@settings(max_examples=40, deadline=None)
@given(taus=st.lists(st.integers(min_value=1, max_value=9), min_size=1, max_size=4),
       r=st.integers(min_value=1, max_value=4), bump=st.integers(min_value=1, max_value=5))
def test_astatism_equals_leading_zero_coefficients(taus, r, bump):
    p = filters.P
    r = min(r, len(taus))
    D = sp.Poly(sp.prod([sp.Rational(t, 3) * p + 1 for t in taus]), p)
    asc = list(reversed(D.all_coeffs()))  # ascending powers
    num_asc = asc[:r] + ([asc[r] + bump] if r < len(asc) - 1 else [])
    N = sp.Poly(list(reversed(num_asc)), p)
    spec = filters.FilterSpec("tmp_prop", "x", "x", parametric=False,
                              build=lambda T: ([float(c) for c in N.all_coeffs()],
                                               [float(c) for c in D.all_coeffs()]))
    # a spec is analysed without registering it
    num_c, _ = exact.complement_polynomials(spec)
    ascending = list(reversed(num_c.all_coeffs()))
    leading_zeros = next(i for i, c in enumerate(ascending) if c != 0)
    assert exact.astatism_order(spec) == leading_zeros
    want = r if r < len(asc) - 1 else len(asc) - 1
    assert leading_zeros == want
