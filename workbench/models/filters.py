"""Registry of compensation filters F(p) and their complements 1 - F(p).

A compensation (complementary) scheme estimates ``x`` from two meters
``x_GV = x + xi1`` (gyro vertical, low-frequency error) and
``x_AV = x + xi2`` (accelerometer vertical, high-frequency error):

.. math::

    \\hat x = x_{GV} - F(p)\\,(x_{GV} - x_{AV})
            = x + [1 - F(p)]\\,\\xi_1 + F(p)\\,\\xi_2 ,

so ``1 - F`` is the transfer function from the GV error to the estimation error
and ``F`` the one from the AV error.  Every filter here has ``F(0) = 1``.

Each registered :class:`FilterSpec` gives its coefficients as a function of
the time constant ``T``; the function is called with a ``sympy`` symbol for
exact analysis and with a float for numerics, so one definition serves both.
Users extend the registry with :func:`register`.  Wherever a filter is named,
a registered name, a :class:`FilterSpec` or a python-control
``TransferFunction`` is accepted (:func:`resolve`).

This module is pure: nothing is designed, registered from elsewhere or read
at import.  Filters designed from a scenario's noise (the level-1 Kalman
filter ``kf2``) are built on request by :mod:`workbench.analysis.designs`.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Union

import numpy as np
import sympy as sp

from workbench.core.validate import choice, positive

if TYPE_CHECKING:   # python-control is imported where a transfer function is built
    import control

__all__ = [
    "FilterSpec",
    "FilterLike",
    "register",
    "resolve",
    "from_transfer_function",
    "get",
    "names",
    "exact_polynomials",
    "coefficients",
    "transfer_function",
    "complement",
    "lag_over_p",
    "P",
    "T_SYMBOL",
]

#: Laplace variable and time-constant symbol used in all exact expressions.
P = sp.Symbol("p")
T_SYMBOL = sp.Symbol("T", positive=True)


@dataclass(frozen=True)
class FilterSpec:
    """One compensation filter F(p).

    Attributes
    ----------
    name : str
        Registry key (the name used by the CLI and the JSON output).
    formula : str
        F(p) in plain text, for tables.
    description : str
        One line saying what the filter is and where it comes from.
    build : callable
        ``build(T) -> (num, den)``: coefficient sequences of F(p) in descending
        powers of ``p``.  ``T`` is a float (s) or the sympy symbol ``T``.
    parametric : bool
        True if the coefficients depend on ``T``; False for filters whose
        dynamics come from elsewhere (e.g. Riccati gains), which ignore ``T``.
    """

    name: str
    formula: str
    description: str
    build: Callable[[Any], tuple[Sequence, Sequence]] = field(repr=False)
    parametric: bool = True


_REGISTRY: dict[str, FilterSpec] = {}

#: Anything that names a compensation filter: a registered name, a spec or a TF.
FilterLike = Union[str, FilterSpec, "control.TransferFunction"]  # noqa: UP007


def register(spec: FilterSpec, *, replace: bool = False) -> FilterSpec:
    """Add a filter to the registry and return it.

    Raises
    ------
    ValueError
        If the name is taken and ``replace`` is False.
    """
    if spec.name in _REGISTRY and not replace:
        raise ValueError(f"filter {spec.name!r} is already registered")
    _REGISTRY[spec.name] = spec
    return spec


def names() -> list[str]:
    """Names of all registered filters, in registration order."""
    return list(_REGISTRY)


def get(name: str) -> FilterSpec:
    """Return the spec of ``name``; ``ValueError`` (with a suggestion) if unknown."""
    choice("filter", name, _REGISTRY)
    return _REGISTRY[name]


def from_transfer_function(tf: control.TransferFunction, name: str | None = None,
                           description: str = "user transfer function") -> FilterSpec:
    """A fixed (non-parametric) :class:`FilterSpec` from a SISO python-control TF.

    Parameters
    ----------
    tf : control.TransferFunction
        Continuous-time, single input and output, with ``F(0) = 1`` for a
        compensation filter (not checked here: the analyses report what it gives).
    name : str, optional
        Name used in tables (default ``"tf"``).

    Raises
    ------
    ValueError
        A discrete-time or MIMO transfer function.
    """
    if not _is_control_tf(tf):
        raise ValueError(f"expected a control.TransferFunction, got {type(tf).__name__}")
    if tf.ninputs != 1 or tf.noutputs != 1:
        raise ValueError(f"the filter must be SISO, got {tf.noutputs}x{tf.ninputs}")
    if tf.dt not in (0, None):
        raise ValueError(f"the filter must be continuous-time, got dt={tf.dt!r}")
    num = np.trim_zeros(np.asarray(tf.num[0][0], dtype=float), "f")
    den = np.trim_zeros(np.asarray(tf.den[0][0], dtype=float), "f")
    if not num.size:
        num = np.zeros(1)
    if not np.all(np.isfinite(num)) or not np.all(np.isfinite(den)) or not den.size:
        raise ValueError("the transfer function has non-finite or empty coefficients")
    if num.size > den.size:
        raise ValueError("the filter must be proper (numerator degree <= denominator degree)")
    n, d = tuple(float(c) for c in num), tuple(float(c) for c in den)
    label = name or "tf"
    return FilterSpec(name=label, formula=f"({_poly_text(n)})/({_poly_text(d)})",
                      description=description, build=lambda T: (n, d), parametric=False)


def _poly_text(c: Sequence[float]) -> str:
    deg = len(c) - 1
    terms = [f"{x:.4g}" + ("" if deg - i == 0 else "p" if deg - i == 1 else f"p^{deg - i}")
             for i, x in enumerate(c) if x != 0]
    return "+".join(terms).replace("+-", "-") or "0"


def resolve(f: FilterLike) -> FilterSpec:
    """The :class:`FilterSpec` of a registered name, a spec or a ``TransferFunction``.

    Raises
    ------
    ValueError
        An unknown name (with a suggestion) or anything else.
    """
    if isinstance(f, FilterSpec):
        return f
    if isinstance(f, str):
        return get(f)
    if _is_control_tf(f):
        return from_transfer_function(f)
    raise ValueError(f"a filter is a registered name, a FilterSpec or a control.TransferFunction, "
                     f"got {type(f).__name__}")


def check_T(T) -> Any:
    if isinstance(T, sp.Basic):
        return T
    return positive("T", T)


def exact_polynomials(name: FilterLike, T=T_SYMBOL) -> tuple[sp.Poly, sp.Poly]:
    """Numerator and denominator of F(p) as exact sympy polynomials in ``p``.

    Floats are converted to rationals exactly (``sympy.Rational(float)`` keeps
    every binary digit), so cancellations such as ``den - num`` are exact.

    Parameters
    ----------
    name : str, FilterSpec or control.TransferFunction
        The filter (:func:`resolve`).
    T : float or sympy.Expr
        Time constant in s, or the symbol ``T`` for closed forms.
    """
    spec = resolve(name)
    T = check_T(T)
    if isinstance(T, float):
        T = sp.Rational(T)
    num, den = spec.build(T)

    def to_poly(coeffs):
        exact = [sp.Rational(c) if isinstance(c, float) else sp.sympify(c) for c in coeffs]
        return sp.Poly(exact, P)

    return to_poly(num), to_poly(den)


def coefficients(name: FilterLike, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Float coefficients ``(num, den)`` of F(p), descending powers of ``p``.

    ``T`` (s) is checked but ignored by non-parametric filters.
    """
    spec = resolve(name)
    T = positive("T", T)
    num, den = spec.build(T)
    return np.asarray(num, dtype=float), np.asarray(den, dtype=float)


def _complement_coefficients(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    n = np.zeros_like(den)
    n[len(den) - len(num):] = num
    return den - n


def lag_over_p(name: FilterLike, T: float) -> tuple[np.ndarray, np.ndarray]:
    """``[1 − F(p)]/p`` as exact coefficients ``(num, den)``: ``(D − N)/p`` over ``D``.

    The zero of ``1 − F`` at ``p = 0`` (astatism ≥ 1) is cancelled in the
    coefficients, not numerically.

    Raises
    ------
    ValueError
        If ``F(0) ≠ 1`` (then ``[1 − F]/p`` is improper at ``p = 0``).
    """
    num, den = coefficients(name, T)
    c = _complement_coefficients(num, den)
    if c[-1] != 0.0:
        raise ValueError(f"filter {name!r} has F(0) != 1: [1 - F]/p is improper at p = 0")
    return c[:-1], den


def _is_control_tf(x) -> bool:
    """``isinstance(x, control.TransferFunction)`` without importing python-control: if it
    is not imported, nothing can be one."""
    ctl = sys.modules.get("control")
    return ctl is not None and isinstance(x, ctl.TransferFunction)


def transfer_function(name: FilterLike, T: float) -> control.TransferFunction:
    """F(p) of filter ``name`` at time constant ``T`` (s) as a python-control TF."""
    import control

    num, den = coefficients(name, T)
    return control.tf(num, den)


def complement(name: FilterLike, T: float) -> control.TransferFunction:
    """1 - F(p) as a python-control TF, numerator ``den - num`` formed coefficient-wise.

    Forming ``den - num`` directly (rather than ``1 - F`` by TF algebra) keeps
    the exact zeros at ``p = 0`` that give the scheme its astatism.
    """
    import control

    num, den = coefficients(name, T)
    c = _complement_coefficients(num, den)
    nz = np.flatnonzero(c)
    c = c[nz[0]:] if nz.size else np.zeros(1)
    return control.tf(c, den)


# --- the level-1 family ---------------------------------------------------

register(FilterSpec(
    name="aperiodic",
    formula="1/(Tp+1)",
    description="classical first-order (aperiodic) complementary filter",
    build=lambda T: ([1], [T, 1]),
))

register(FilterSpec(
    name="paper3",
    formula="(3Tp+1)/(Tp+1)^3",
    description="the paper's filter (1): third-order lag with forcing link 3Tp+1",
    build=lambda T: ([3 * T, 1], [T**3, 3 * T**2, 3 * T, 1]),
))

register(FilterSpec(
    name="astatic3",
    formula="(3T^2p^2+3Tp+1)/(Tp+1)^3",
    description="the filter whose complement is exactly T^3p^3/(Tp+1)^3 (third-order astatism)",
    build=lambda T: ([3 * T**2, 3 * T, 1], [T**3, 3 * T**2, 3 * T, 1]),
))

register(FilterSpec(
    name="butter2",
    formula="1/(T^2p^2+sqrt(2)Tp+1)",
    description="second-order Butterworth low-pass (the paper's F1, F2 at level 2)",
    build=lambda T: ([1], [T**2, (sp.sqrt(2) if isinstance(T, sp.Basic) else np.sqrt(2.0)) * T, 1]),
))
