"""Frequency-domain figures of merit of compensation filters.

All computations are in rad/s internally; the ``_hz`` / ``_db`` results are
display conversions.  Noise-equivalent bandwidth (one-sided, Hz) of a filter
with ``F(0) = 1`` driven by white noise of two-sided PSD ``S``:

.. math::

    B_n = \\int_0^\\infty |F(j 2\\pi f)|^2 df = \\tfrac12 \\|F\\|_2^2,
    \\qquad \\|F\\|_2^2 = \\frac{1}{2\\pi}\\int_{-\\infty}^{\\infty}|F(j\\omega)|^2 d\\omega
                     = C W C^T,\\; A W + W A^T + B B^T = 0,

so the output variance is ``S * ||F||_2^2 = 2 S B_n``.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import matplotlib.figure
import matplotlib.pyplot as plt
import numpy as np
import scipy.linalg
import scipy.optimize

from workbench.models import filters
from workbench.core.validate import positive

__all__ = [
    "h2_norm_squared",
    "noise_equivalent_bandwidth_hz",
    "bandwidth_3db_hz",
    "peak_gain",
    "slopes_db_per_decade",
    "bode_data",
    "bode_figure",
    "FrequencySummary",
    "summarize",
]


def h2_norm_squared(sys: control.TransferFunction | control.StateSpace) -> float:
    """Squared H2 norm ``(1/2π)∫|G(jω)|² dω`` of a stable, strictly proper SISO system.

    Computed from the controllability Gramian (``A W + W Aᵀ + B Bᵀ = 0``,
    ``‖G‖² = C W Cᵀ``), solved by ``scipy.linalg.solve_continuous_lyapunov``.

    Raises
    ------
    ValueError
        If the system is unstable or not strictly proper (infinite H2 norm).
    """
    ss = control.ss(sys)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (ss.A, ss.B, ss.C, ss.D))
    if np.any(np.abs(D) > 0):
        raise ValueError("H2 norm is infinite: the system is not strictly proper")
    if A.size and np.max(np.linalg.eigvals(A).real) >= 0:
        raise ValueError("H2 norm is infinite: the system is not asymptotically stable")
    W = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    return float((C @ W @ C.T).item())


def noise_equivalent_bandwidth_hz(name: str, T: float) -> float:
    """One-sided noise-equivalent bandwidth ``∫0^∞ |F(j2πf)|² df`` of filter ``name`` (Hz)."""
    return 0.5 * h2_norm_squared(filters.transfer_function(name, T))


def _mag2_polys(num: np.ndarray, den: np.ndarray) -> tuple[np.poly1d, np.poly1d]:
    """|N(jω)|² and |D(jω)|² as real polynomials in ω (numpy.poly1d)."""
    def mag2(c):
        c = np.asarray(c, dtype=float)
        n = len(c) - 1
        # c_k p^(n-k) at p = jω: j^(n-k); split into real and imaginary poly in ω
        re = np.zeros(n + 1)
        im = np.zeros(n + 1)
        for k, ck in enumerate(c):
            power = n - k
            ph = power % 4
            sign = (1, 1, -1, -1)[ph]
            (re if ph % 2 == 0 else im)[k] = sign * ck
        return np.poly1d(re) ** 2 + np.poly1d(im) ** 2
    return mag2(num), mag2(den)


def _gain2(num, den, w):
    return np.abs(np.polyval(num, 1j * w)) ** 2 / np.abs(np.polyval(den, 1j * w)) ** 2


def bandwidth_3db_hz(name: str, T: float) -> float | None:
    """Lowest frequency (Hz) where ``|F|`` falls to half power, ``|F|² = |F(0)|²/2``.

    The crossing is located among the real positive roots of the polynomial
    ``|N(jω)|² - ½|F(0)|²|D(jω)|²`` and polished with Brent's method on the
    exact gain; ``None`` if ``|F|`` never falls that far.
    """
    num, den = filters.coefficients(name, T)
    g0 = (num[-1] / den[-1]) ** 2
    n2, d2 = _mag2_polys(num, den)
    poly = n2 - 0.5 * g0 * d2
    roots = poly.roots
    cand = sorted(r.real for r in roots if abs(r.imag) <= 1e-9 * max(1.0, abs(r)) and r.real > 0)
    if not cand:
        return None
    w0 = cand[0]
    f = lambda w: _gain2(num, den, w) - 0.5 * g0  # noqa: E731
    lo, hi = w0 * (1 - 1e-6), w0 * (1 + 1e-6)
    if f(lo) * f(hi) < 0:
        w0 = scipy.optimize.brentq(f, lo, hi, xtol=1e-15, rtol=1e-14)
    return w0 / (2 * np.pi)


def peak_gain(name: str, T: float) -> tuple[float, float]:
    """Maximum of ``|F(j2πf)|`` over f ≥ 0: ``(peak_gain_db, peak_freq_hz)``.

    Stationary points are the real positive roots of
    ``(|N|²)'|D|² - |N|²(|D|²)'`` (polynomials in ω), polished by Newton steps
    on that polynomial; the largest gain among them and ω = 0 is returned.
    """
    num, den = filters.coefficients(name, T)
    n2, d2 = _mag2_polys(num, den)
    crit = n2.deriv() * d2 - n2 * d2.deriv()
    ws = [0.0] + [r.real for r in crit.roots
                  if abs(r.imag) <= 1e-7 * max(1.0, abs(r)) and r.real > 0]
    dcrit = crit.deriv()
    polished = []
    for w in ws:  # Newton on the stationarity polynomial: its roots are simple
        for _ in range(4 if w > 0 else 0):
            d = dcrit(w)
            if d == 0:
                break
            w = w - crit(w) / d
        polished.append(w)
    gains = [_gain2(num, den, w) for w in polished]
    i = int(np.argmax(gains))
    w = polished[i]
    return 10 * np.log10(_gain2(num, den, w)), w / (2 * np.pi)


def slopes_db_per_decade(name: str) -> tuple[float, float]:
    """Asymptotic slopes: high-frequency slope of F and low-frequency slope of 1 - F.

    Exact from the polynomial degrees and the astatism order:
    ``-20·(deg D - deg N)`` and ``+20·r`` dB/decade.
    """
    from workbench.analysis.exact import astatism_order

    num, den = filters.exact_polynomials(name, 1.0)
    hf = -20.0 * (den.degree() - num.degree())
    lf = 20.0 * astatism_order(name)
    return hf, lf


def bode_data(name: str, T: float, f_hz: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Bode data of F and 1 - F on a frequency grid in Hz.

    Returns
    -------
    dict
        ``f_hz`` (n,), ``mag_F_db``, ``mag_1mF_db``, ``phase_F_deg``,
        ``phase_1mF_deg`` (n,) each.
    """
    T = positive("T", T)
    if f_hz is None:
        f_hz = np.logspace(-3, 2, 600) / T
    w = 2 * np.pi * np.asarray(f_hz, dtype=float)
    F = filters.transfer_function(name, T)(1j * w)
    C = filters.complement(name, T)(1j * w)
    with np.errstate(divide="ignore"):
        return {
            "f_hz": np.asarray(f_hz, dtype=float),
            "mag_F_db": 20 * np.log10(np.abs(F)),
            "mag_1mF_db": 20 * np.log10(np.abs(C)),
            "phase_F_deg": np.degrees(np.unwrap(np.angle(F))),
            "phase_1mF_deg": np.degrees(np.unwrap(np.angle(C))),
        }


def bode_figure(T: float, names: "list[filters.FilterLike] | None" = None
                ) -> "matplotlib.figure.Figure":
    """Figure of |F|, |1 - F| (dB) and the phase of F for the given filters (Hz axis).

    The figure is returned, never shown.
    """
    names = names or filters.names()
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.0), sharex=True)
    for name in names:
        d = bode_data(name, T)
        label = filters.resolve(name).name
        axes[0].semilogx(d["f_hz"], d["mag_F_db"], label=label)
        axes[1].semilogx(d["f_hz"], d["mag_1mF_db"], label=label)
        axes[2].semilogx(d["f_hz"], d["phase_F_deg"], label=label)
    axes[0].set_ylabel("|F| (dB)")
    axes[0].set_ylim(-80, 10)
    axes[1].set_ylabel("|1 - F| (dB)")
    axes[1].set_ylim(-120, 10)
    axes[2].set_ylabel("phase F (deg)")
    axes[2].set_xlabel("frequency (Hz)")
    axes[0].set_title(f"Compensation filters at T = {T:g} s")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8, ncol=3)
    fig.tight_layout()
    return fig


@dataclass(frozen=True)
class FrequencySummary:
    """Frequency-domain figures of one filter at one T (all SI, display units named)."""

    neb_hz: float
    bandwidth_3db_hz: float | None
    peak_gain_db: float
    peak_freq_hz: float
    hf_slope_F_db_per_decade: float
    lf_slope_1mF_db_per_decade: float


def summarize(name: str, T: float) -> FrequencySummary:
    """All frequency-domain figures of filter ``name`` at time constant ``T`` (s)."""
    peak_db, peak_f = peak_gain(name, T)
    hf, lf = slopes_db_per_decade(name)
    return FrequencySummary(
        neb_hz=noise_equivalent_bandwidth_hz(name, T),
        bandwidth_3db_hz=bandwidth_3db_hz(name, T),
        peak_gain_db=float(peak_db),
        peak_freq_hz=float(peak_f),
        hf_slope_F_db_per_decade=hf,
        lf_slope_1mF_db_per_decade=lf,
    )
