"""Discretisation of the compensation filters F(p) and of their correction C(p).

Method: the bilinear (Tustin) transform
---------------------------------------

.. math::

    p \\;\\to\\; \\frac{2}{\\Delta t}\\,\\frac{1 - z^{-1}}{1 + z^{-1}} .

Why Tustin and not the matched-pole or zero-order-hold transform: Tustin is a
*substitution*, so every algebraic identity between transfer functions survives
it.  In particular

* ``F_d(z=1) = F(p=0) = 1`` — the scheme stays unbiased for a constant input;
* ``p = 0`` maps to ``z = 1``, and a factor ``p**r`` of ``1 - F(p) = (D-N)/D``
  becomes the factor ``(2/Δt)**r (1 - z**-1)**r / (1 + z**-1)**r``.  The zero of
  ``1 - F_d`` at ``z = 1`` therefore has exactly the multiplicity ``r`` of the
  zero of ``1 - F`` at ``p = 0``: **the astatism order survives discretisation**
  (a ZOH transform of ``F`` does not keep it, because ZOH maps poles, not the
  zeros of ``1 - F``);
* the final-value residual of a sampled ``t**r/r!`` GV error equals the
  continuous residual ``c_r/D(0)`` (the sampled polynomial's z-transform tends
  to the Laplace one at ``z -> 1``);
* sums and feedback loops commute with the transform: a loop built of a Tustin
  integrator and the Tustin image of ``C(p) = p F/(1-F)`` has the closed-loop
  transfer function ``Tustin(F)`` exactly (used by
  :mod:`workbench.estimators.level1`).

The price is frequency warping, ``ω_d = (2/Δt) tan(ω Δt / 2)``, which is
negligible while the filter's time constants are long against the sample
period; :func:`check_sample_period` warns (``warnings.warn``) when the fastest
time constant of ``F`` is below ``5 Δt``.

Discrete polynomials here are coefficient arrays in ascending powers of
``z**-1`` with ``a[0] = 1`` (the ``scipy.signal.lfilter`` convention).
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.signal
import sympy as sp

from workbench.models import filters
from workbench.models.filters import P
from workbench.core.validate import positive

__all__ = [
    "MIN_SAMPLES_PER_TIME_CONSTANT",
    "DiscreteTF",
    "DiscreteCorrection",
    "CorrectionParts",
    "tustin",
    "check_sample_period",
    "compensation",
    "compensation_sos",
    "complement",
    "correction_parts",
    "correction",
    "discrete_astatism_order",
]

#: Warn when the fastest time constant of F(p) is shorter than this many samples.
MIN_SAMPLES_PER_TIME_CONSTANT = 5.0


@dataclass(frozen=True)
class DiscreteTF:
    """A discrete transfer function ``b(z**-1)/a(z**-1)``.

    Attributes
    ----------
    b, a : ndarray, shape (L,)
        Coefficients in ascending powers of ``z**-1`` (same length), ``a[0] = 1``.
    dt : float
        Sample period (s).
    """

    b: np.ndarray
    a: np.ndarray
    dt: float


@dataclass(frozen=True)
class CorrectionParts:
    """Partial-fraction split of the correction ``C(p) = p F(p) / (1 - F(p))``.

    .. math::

        C(p) = \\sum_{j=1}^{m} \\frac{k_j}{p^j} + \\frac{n_0(p)}{d_0(p)},

    where ``m = r - 1`` (``r`` the astatism order of ``F``) and ``n0/d0`` is
    proper with ``d0(0) != 0``.

    Attributes
    ----------
    k : tuple of float
        ``k_1 .. k_m`` (units s**-(j+1)): gains of the integrator chain.  The
        integrating part of the correction is the loop's gyro-bias estimate.
    num0, den0 : ndarray
        ``n0``, ``d0`` in descending powers of ``p``.
    """

    k: tuple[float, ...]
    num0: np.ndarray
    den0: np.ndarray


@dataclass(frozen=True)
class DiscreteCorrection:
    """Tustin image of :class:`CorrectionParts` at sample period ``dt``.

    Realisation (per vector component): a chain of ``m`` trapezoidal
    integrators ``I_j[k] = I_j[k-1] + dt/2 (x_j[k] + x_j[k-1])`` with
    ``x_1 = e``, ``x_{j+1} = I_j`` (the Tustin image of ``1/p**j``), tapped with
    gains ``k_j``, in parallel with ``C0_d = b0/a0`` (transposed direct form II).

    Attributes
    ----------
    k : ndarray, shape (m,)
        Integrator-chain gains.
    b0, a0 : ndarray, shape (L,)
        ``C0_d`` in ascending powers of ``z**-1``, ``a0[0] = 1``.
    dt : float
        Sample period (s).
    feedthrough : float
        ``c0 = b0[0] + sum_j k_j (dt/2)**j``: the instantaneous gain from the
        error to the correction rate (1/s), needed to solve the loop.
    """

    k: np.ndarray
    b0: np.ndarray
    a0: np.ndarray
    dt: float
    feedthrough: float


def _pad(b: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    L = max(b.size, a.size)
    return np.pad(b, (0, L - b.size)), np.pad(a, (0, L - a.size))


def tustin(num, den, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear transform of a proper ``num(p)/den(p)``.

    Parameters
    ----------
    num, den : array_like
        Coefficients in descending powers of ``p``; ``deg num <= deg den``.
    dt : float
        Sample period (s).

    Returns
    -------
    b, a : ndarray, shape (deg den + 1,)
        ``num/den`` at ``p = (2/dt)(1 - z**-1)/(1 + z**-1)``, ascending powers
        of ``z**-1``, normalised to ``a[0] = 1``.
    """
    dt = positive("dt", dt)
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if den.size == 0:
        raise ValueError("den must have a non-zero coefficient")
    if num.size > den.size:
        raise ValueError(f"transfer function is improper (deg num {num.size - 1} > "
                         f"deg den {den.size - 1}); Tustin needs a proper one")
    if num.size == 0:
        num = np.zeros(1)
    b, a = scipy.signal.bilinear(num, den, fs=1.0 / dt)
    b, a = _pad(np.atleast_1d(b), np.atleast_1d(a))
    return b / a[0], a / a[0]


def check_sample_period(name: str, T: float, dt: float) -> float:
    """Warn if the fastest time constant of F(p) is below ``5 dt``.

    Returns
    -------
    float
        The fastest time constant ``1/max|pole of F|`` (s).
    """
    dt = positive("dt", dt)
    _, den = filters.coefficients(name, T)
    poles = np.roots(den)
    tau = 1.0 / float(np.max(np.abs(poles))) if poles.size else np.inf
    if tau < MIN_SAMPLES_PER_TIME_CONSTANT * dt:
        warnings.warn(
            f"filter {name!r} at T={T!r} s has a time constant of {tau:.4g} s, shorter than "
            f"{MIN_SAMPLES_PER_TIME_CONSTANT:g} sample periods (dt={dt:.4g} s): the Tustin "
            f"discretisation warps its frequency response; raise T or the sample rate",
            RuntimeWarning, stacklevel=3)
    return tau


def compensation(name: str, T: float, dt: float) -> DiscreteTF:
    """Tustin image ``F_d(z)`` of the registered filter ``F(p)``.

    Warns (see :func:`check_sample_period`) when ``T`` is too short for ``dt``.
    """
    num, den = filters.coefficients(name, T)
    dt = positive("dt", dt)
    check_sample_period(name, T, dt)
    b, a = tustin(num, den, dt)
    dc = float(np.sum(b) / np.sum(a)) if np.sum(a) != 0 else np.inf
    if not abs(dc - 1.0) <= 1e-6:
        # the coefficient form cannot hold the poles near z = 1 (T ≫ dt): say so, never silently
        warnings.warn(
            f"filter {name!r} at T={T!r} s, dt={dt:.4g} s: the (b, a) coefficient form of F_d has "
            f"DC gain {dc:.10g} instead of 1 (poles too close to z = 1 for double precision); "
            f"use compensation_sos (what the estimators run) or a shorter T/dt",
            RuntimeWarning, stacklevel=2)
    return DiscreteTF(b, a, dt)


def compensation_sos(name: str, T: float, dt: float) -> np.ndarray:
    """Tustin image of ``F(p)`` as second-order sections (``scipy.signal.sosfilt`` form).

    Built from the zeros and poles of ``F(p)`` (``bilinear_zpk``) rather than from
    the expanded ``(b, a)``, so poles near ``z = 1`` (``T ≫ dt``) keep their
    distance from 1 to relative precision; the gain is then set so that
    ``F_d(1) = F(0)`` exactly (the numerical roots of a multiple pole carry a
    relative error of order ``eps**(1/m)``, which would otherwise show in the
    DC gain).  Same transfer function as :func:`compensation` where that one is
    accurate.

    Returns
    -------
    ndarray, shape (n_sections, 6)
    """
    num, den = filters.coefficients(name, T)
    dt = positive("dt", dt)
    check_sample_period(name, T, dt)
    z, p, k = scipy.signal.tf2zpk(num, den)
    zd, pd, kd = scipy.signal.bilinear_zpk(z, p, k, 1.0 / dt)
    sos = scipy.signal.zpk2sos(zd, pd, kd)
    dc = np.prod(np.sum(sos[:, :3], axis=1) / np.sum(sos[:, 3:], axis=1))
    sos[0, :3] *= (num[-1] / den[-1]) / dc
    return sos


def complement(name: str, T: float, dt: float) -> DiscreteTF:
    """``1 - F_d(z) = (a - b)/a``, formed coefficient-wise (keeps the zeros at z = 1)."""
    F = compensation(name, T, dt)
    return DiscreteTF(F.a - F.b, F.a.copy(), F.dt)


def discrete_astatism_order(b, a, rtol: float = 1e-9) -> int:
    """Multiplicity of the zero of ``1 - b/a`` at ``z = 1``, numerically.

    ``a - b`` is re-expanded in powers of ``w = 1 - z**-1``; the order is the
    number of leading coefficients below ``rtol * sum|a - b|``.
    """
    c = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    # c(z^-1) = sum_i c_i (1 - w)^i  ->  coefficients in w
    L = c.size
    cw = np.zeros(L)
    for i, ci in enumerate(c):
        # (1 - w)^i = sum_j C(i,j) (-w)^j
        for j in range(i + 1):
            cw[j] += ci * sp.binomial(i, j) * (-1) ** j
    scale = np.sum(np.abs(c))
    if scale == 0.0:
        raise ValueError("1 - F_d is identically zero")
    r = 0
    while r < L and abs(cw[r]) <= rtol * scale:
        r += 1
    return r


@functools.lru_cache(maxsize=256)
def _parts_cached(name: str, T: float, key: tuple) -> CorrectionParts:
    N, D = filters.exact_polynomials(name, T)
    M = D - N
    if M.is_zero:
        raise ValueError(f"filter {name!r}: 1 - F(p) is identically zero, "
                         f"no correction loop exists")
    coeffs = M.all_coeffs()
    r = 0
    while sp.simplify(coeffs[-1 - r]) == 0:
        r += 1
    if N.degree() >= D.degree():
        raise ValueError(f"filter {name!r} has F(inf) != 0: its correction C(p) = pF/(1-F) is "
                         f"improper; use gv_correction=False (the open-loop form)")
    # C = p N / (p^r M0) = N / (p^m M0), m = r - 1
    M0 = sp.Poly(sp.quo(M.as_expr(), P ** r, P), P)
    m = r - 1
    if m < 0:
        # r = 0 (F(0) != 1): C = p N / M, no integrator
        return CorrectionParts((), _flt(sp.Poly(P * N.as_expr(), P)), _flt(M))
    # Taylor coefficients c_0..c_{m-1} of N/M0 at p = 0
    ser = sp.series(N.as_expr() / M0.as_expr(), P, 0, m).removeO() if m > 0 else sp.Integer(0)
    S = sp.Poly(ser, P) if m > 0 else sp.Poly(0, P)
    c = [S.coeff_monomial(P ** i) for i in range(m)]
    k = tuple(float(c[m - j]) for j in range(1, m + 1))
    R = sp.expand(N.as_expr() - S.as_expr() * M0.as_expr())
    R0, rem = sp.div(R, P ** m, P) if m > 0 else (R, 0)
    if sp.simplify(rem) != 0:  # pragma: no cover - guaranteed by the Taylor construction
        raise RuntimeError("partial-fraction remainder is not divisible by p**m")
    return CorrectionParts(k, _flt(sp.Poly(R0, P)), _flt(M0))


def _flt(poly: sp.Poly) -> np.ndarray:
    return np.array([float(c) for c in poly.all_coeffs()], dtype=float)


def correction_parts(name: str, T: float) -> CorrectionParts:
    """Exact partial-fraction split of ``C(p) = p F(p)/(1 - F(p))`` (see :class:`CorrectionParts`).

    Examples: ``aperiodic`` → ``C = 1/T``; ``paper3`` →
    ``C = (3Tp+1)/(T^2 p (Tp+3)) = (1/(3T^2))/p + (8/3)/(T^2 p + 3T)``;
    ``astatic3`` → ``C = 3/T + 3/(T^2 p) + 1/(T^3 p^2)``; ``kf2`` → ``k1 + k2/p``.
    """
    T = positive("T", T)
    num, den = filters.coefficients(name, T)
    return _parts_cached(name, T, (tuple(num), tuple(den)))


def correction(name: str, T: float, dt: float) -> DiscreteCorrection:
    """Tustin image of the correction ``C(p)`` (integrator chain + ``C0_d``).

    With this correction, a trapezoidal integration of the correction rate and
    any exact integration of the gyro increments, the closed loop from the
    GV/AV to the estimate is ``Tustin(F)`` exactly (module docstring).
    Warns when ``T`` is too short for ``dt`` (:func:`check_sample_period`).
    """
    dt = positive("dt", dt)
    check_sample_period(name, T, dt)
    parts = correction_parts(name, T)
    b0, a0 = tustin(parts.num0, parts.den0, dt)
    k = np.asarray(parts.k, dtype=float)
    c0 = float(b0[0] + sum(kj * (dt / 2.0) ** (j + 1) for j, kj in enumerate(k)))
    return DiscreteCorrection(k, b0, a0, dt, c0)
