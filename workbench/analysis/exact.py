"""Exact (rational / symbolic) analysis of compensation filters.

The estimation error of the scheme ``x̂ = x_GV - F(p)(x_GV - x_AV)`` is
``e = [1 - F(p)] xi1 + F(p) xi2``.  With ``F = N/D`` the complement is
``1 - F = (D - N)/D``; its astatism order is the multiplicity of the root
``p = 0`` of ``D - N`` (``D(0) != 0`` for every stable filter), obtained here
by exact polynomial arithmetic in sympy -- never from floating-point roots.

Residuals follow from the final-value theorem: a GV error ``t**k / k!``
(Laplace ``1/p**(k+1)``) leaves

.. math::

    e_\\infty = \\lim_{p\\to 0} p\\,[1-F(p)]\\,p^{-(k+1)}
              = \\lim_{p\\to 0} \\frac{D(p)-N(p)}{p^k D(p)} ,

which is 0 for ``k < r``, ``c_r / D(0)`` for ``k = r`` (``c_r`` the lowest
non-zero coefficient of ``D - N``) and unbounded for ``k > r``.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from workbench.models import filters
from workbench.models.filters import P, T_SYMBOL

__all__ = [
    "astatism_order",
    "complement_polynomials",
    "residual",
    "residuals",
    "Residual",
    "paper_claim_check",
    "RESIDUAL_INPUTS",
]

#: GV-error test signals: name -> power k of t**k/k!.
RESIDUAL_INPUTS = {"step": 0, "ramp": 1, "parabola": 2}


def complement_polynomials(name: str, T=T_SYMBOL) -> tuple[sp.Poly, sp.Poly]:
    """Exact numerator ``D - N`` and denominator ``D`` of ``1 - F(p)``."""
    num, den = filters.exact_polynomials(name, T)
    return den - num, den


def _zero_multiplicity(poly: sp.Poly) -> int:
    """Multiplicity of the root p = 0: the number of trailing zero coefficients."""
    if poly.is_zero:
        raise ValueError("1 - F(p) is identically zero: F(p) = 1 has no astatism order")
    coeffs = poly.all_coeffs()  # descending powers, exact
    r = 0
    for c in reversed(coeffs):
        if sp.simplify(c) != 0:
            break
        r += 1
    return r


def astatism_order(name: str) -> int:
    """Exact astatism order of the scheme with filter ``name``.

    The multiplicity of the zero of ``1 - F(p)`` at ``p = 0``, computed for the
    symbolic time constant ``T`` (or the filter's fixed coefficients), so it
    holds for every ``T > 0``.
    """
    spec = filters.resolve(name)
    T = T_SYMBOL if spec.parametric else sp.Rational(1)
    num_c, den = complement_polynomials(name, T)
    if sp.simplify(den.eval(0)) == 0:
        raise ValueError(f"filter {name!r} has a pole at p = 0; "
                         "its complement is not defined there")
    return _zero_multiplicity(num_c)


@dataclass(frozen=True)
class Residual:
    """Steady-state error left by a GV error ``t**k/k!``.

    Attributes
    ----------
    expression : sympy.Expr or None
        Closed form in ``T`` (s); ``None`` if unbounded.
    value : float or None
        The expression at the requested ``T``; ``None`` if unbounded.
    """

    expression: sp.Expr | None
    value: float | None

    @property
    def bounded(self) -> bool:
        return self.expression is not None


def residual(name: str, k: int, T: float | None = None) -> Residual:
    """Final-value residual of filter ``name`` for a GV error ``t**k / k!``.

    Parameters
    ----------
    name : str
        Registered filter name.
    k : int
        Power of the test signal: 0 step (1), 1 ramp (t), 2 parabola (t²/2).
    T : float, optional
        Time constant (s) at which to evaluate the closed form.

    Returns
    -------
    Residual
        ``lim_{p->0} (D - N) / (p**k D)`` in closed form and as a number, in the
        units of the test signal's coefficient times s**k.
    """
    if int(k) != k or k < 0:
        raise ValueError(f"k must be a non-negative integer, got {k!r}")
    spec = filters.resolve(name)
    Ts = T_SYMBOL if spec.parametric else sp.Rational(1)
    num_c, den = complement_polynomials(name, Ts)
    r = _zero_multiplicity(num_c)
    if k < r:
        expr = sp.Integer(0)
    elif k == r:
        expr = sp.simplify(num_c.all_coeffs()[-1 - r] / den.eval(0))
    else:
        return Residual(None, None)
    if not spec.parametric:
        value = float(expr)
    elif T is not None:
        value = float(expr.subs(T_SYMBOL, filters.check_T(T)))
    else:
        value = None
    return Residual(expr, value)


def residuals(name: str, T: float | None = None) -> dict[str, Residual]:
    """Residuals for the step, ramp and parabola GV errors (see :func:`residual`)."""
    return {key: residual(name, k, T) for key, k in RESIDUAL_INPUTS.items()}


def paper_claim_check() -> dict:
    """Check the paper's statement about filter (1), ``paper3``, exactly.

    The paper writes ``1 - F(p) ≈ T³p³/(T³p³+3T²p²+3Tp+1)`` and calls it
    third-order astatism that passes no error growing as t or t²/2.  Exactly,
    ``1 - F = T²p²(Tp+3)/(Tp+1)³``: the order is 2, and a GV error t²/2 leaves
    the residual ``3T²``.  The filter whose complement *is*
    ``T³p³/(Tp+1)³`` is ``astatic3`` = (3T²p²+3Tp+1)/(Tp+1)³.

    Returns
    -------
    dict
        Plain-text statements (paper vs exact) and the numbers behind them.
    """
    T = T_SYMBOL
    num_c, den = complement_polynomials("paper3", T)
    exact = sp.factor(num_c.as_expr() / den.as_expr())
    claimed = T**3 * P**3 / (T * P + 1) ** 3

    def complement_expr(n):
        c, d = complement_polynomials(n, T)
        return c.as_expr() / d.as_expr()

    matches = [n for n in filters.names() if filters.resolve(n).parametric
               and sp.simplify(complement_expr(n) - claimed) == 0]
    order = astatism_order("paper3")
    par = residual("paper3", 2)
    if order >= 3:
        verdict = "confirmed: filter (1) has third-order astatism"
    else:
        verdict = (f"wrong: filter (1) has astatism of order {order}, not 3; a GV error t^2/2 "
                   f"leaves the residual {sp.sstr(par.expression)}. The complement "
                   f"T^3p^3/(Tp+1)^3 belongs to {', '.join(matches) or 'no registered filter'}.")
    return {
        "paper_statement": "1 - F(p) ≈ T^3 p^3/(T^3 p^3 + 3T^2 p^2 + 3Tp + 1): "
                           "third-order astatism, errors growing as t and t^2/2 are not passed",
        "exact_complement": sp.sstr(exact),
        "exact_astatism_order": order,
        "claimed_astatism_order": 3,
        "parabola_residual": sp.sstr(par.expression) if par.bounded else None,
        "ramp_residual": sp.sstr(residual("paper3", 1).expression),
        "filters_with_exact_T3p3_complement": matches,
        "verdict": verdict,
    }


_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def pretty(expr: "sp.Expr | str | None") -> str:
    """One-line Unicode form of an expression: ``T**2*p**2`` → ``T²·p²``, ``sqrt(2)`` → ``√2``."""
    import re

    if expr is None:
        return "unbounded"
    text = expr if isinstance(expr, str) else sp.sstr(expr)
    text = re.sub(r"\*\*(-?\d+)", lambda m: m.group(1).translate(_SUPERSCRIPT), text)
    text = re.sub(r"sqrt\((\w+)\)", r"√\1", text)
    return text.replace("*", "·")
