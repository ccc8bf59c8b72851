"""Exact analysis of the level-1 filters: astatism orders and residuals derived by hand."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import sympy as sp

from workbench.analysis import designs, exact
from workbench.models import filters

T = sp.Symbol("T", positive=True)
p = sp.Symbol("p")

# Hand derivations (den - num of each F = N/D):
#   aperiodic: (Tp+1) - 1                 = Tp                 -> order 1, ramp residual T
#   paper3:    (Tp+1)^3 - (3Tp+1)         = T^3p^3 + 3T^2p^2   -> order 2, parabola residual 3T^2
#   astatic3:  (Tp+1)^3 - (3T^2p^2+3Tp+1) = T^3p^3             -> order 3, all residuals 0
#   butter2:   (T^2p^2+sqrt2 Tp+1) - 1    = T^2p^2 + sqrt2 Tp  -> order 1, ramp residual sqrt2 T
HAND = {
    "aperiodic": (1, {"step": 0, "ramp": T, "parabola": None}),
    "paper3": (2, {"step": 0, "ramp": 0, "parabola": 3 * T**2}),
    "astatic3": (3, {"step": 0, "ramp": 0, "parabola": 0}),
    "butter2": (1, {"step": 0, "ramp": sp.sqrt(2) * T, "parabola": None}),
}


@pytest.mark.parametrize("name", list(HAND))
def test_astatism_order(name):
    assert exact.astatism_order(name) == HAND[name][0]


@pytest.mark.parametrize("name", list(HAND))
@pytest.mark.parametrize("Tval", [0.01, 0.5, 1.0, 7.0])
def test_residuals_closed_form_and_value(name, Tval):
    res = exact.residuals(name, Tval)
    for key, want in HAND[name][1].items():
        if want is None:
            assert not res[key].bounded and res[key].value is None
        else:
            assert sp.simplify(res[key].expression - want) == 0
            assert res[key].value == pytest.approx(float(sp.sympify(want).subs(T, Tval)),
                                                   rel=1e-14, abs=1e-300)


@pytest.mark.parametrize("name", list(HAND))
def test_complement_identity_exact(name):
    num, den = filters.exact_polynomials(name)
    num_c, den_c = exact.complement_polynomials(name)
    assert sp.simplify(num.as_expr() / den.as_expr() + num_c.as_expr() / den_c.as_expr() - 1) == 0


@pytest.mark.parametrize("name", list(HAND))
def test_complement_identity_numeric(name):
    w = np.logspace(-3, 3, 200)
    F = filters.transfer_function(name, 0.7)(1j * w)
    C = filters.complement(name, 0.7)(1j * w)
    np.testing.assert_allclose(F + C, 1.0, rtol=0, atol=1e-12)


def test_paper_claim_is_checked_exactly():
    c = exact.paper_claim_check()
    assert c["exact_astatism_order"] == 2 and c["claimed_astatism_order"] == 3
    # 1 - F = T^2 p^2 (Tp + 3)/(Tp + 1)^3, parabola residual 3 T^2
    assert sp.simplify(sp.sympify(c["exact_complement"], locals={"T": T, "p": p})
                       - T**2 * p**2 * (T * p + 3) / (T * p + 1) ** 3) == 0
    assert sp.simplify(sp.sympify(c["parabola_residual"], locals={"T": T}) - 3 * T**2) == 0
    assert c["filters_with_exact_T3p3_complement"] == ["astatic3"]
    assert c["verdict"].startswith("wrong")


def test_float_coefficients_cancel_exactly(filter_registry):
    # A filter given by floats (as kf2 is) keeps its exact astatism: den - num is exact.
    spec = filters.FilterSpec("tmp_float", "x", "x",
                              build=lambda T: ([0.1 * 3, 0.1], [1.0, 0.1 * 3, 0.1]),
                              parametric=False)
    filter_registry.register(spec)
    assert exact.astatism_order("tmp_float") == 2
    assert exact.residual("tmp_float", 2).value == pytest.approx(1 / 0.1, rel=1e-15)
    # the same filter as a spec or as a control.TransferFunction, unregistered
    assert exact.astatism_order(spec) == 2
    tf = control.tf([0.1 * 3, 0.1], [1.0, 0.1 * 3, 0.1])
    assert exact.astatism_order(tf) == 2
    assert exact.residual(tf, 2).value == pytest.approx(1 / 0.1, rel=1e-15)


def test_filters_are_pure_at_import():
    # kf2 is designed from a noise model on request, never registered at import
    assert "kf2" not in filters.names()
    with pytest.raises(ValueError, match="designed from a scenario's noise"):
        designs.level1_filter("kf2")


@pytest.mark.parametrize("bad", [control.tf([1], [1, 1], 0.1),
                                 control.tf([[[1], [1]]], [[[1, 1], [1, 2]]]),
                                 control.tf([1, 0, 0], [1, 1]), 3.0])
def test_bad_filter_objects_are_value_errors(bad):
    with pytest.raises(ValueError):
        filters.resolve(bad)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, -math.inf, "x"])
def test_bad_T_is_a_value_error(bad):
    with pytest.raises(ValueError, match="T must be"):
        filters.transfer_function("paper3", bad)
    with pytest.raises(ValueError, match="T must be"):
        exact.residuals("paper3", bad)


def test_unknown_filter_suggests():
    with pytest.raises(ValueError, match="did you mean 'paper3'"):
        filters.get("paper")
