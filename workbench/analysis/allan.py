"""Overlapping Allan deviation of an inertial sensor axis, and the noise terms fitted to it.

PSD convention (the package's): a white rate noise ``w`` of density ``N``
(unit/√Hz) is a two-sided PSD ``S = N²``, ``E[w(t)w(t')] = S δ(t − t')``.  Its
average over ``τ`` has the variance ``S/τ``, so its Allan variance is

.. math::  \\sigma_A^2(\\tau) = N^2/\\tau

and the Allan white-noise coefficient (the −½ asymptote read at τ = 1 s) *is*
the density of the package convention, ``S = N²``.  (A one-sided PSD of the same
noise is ``2N²``; a discrete sequence of σ at rate ``f`` has ``N² = σ²/f``.)

The Allan-variance model fitted here (IEEE Std 952, Annex C), every term
independent so the variances add:

=========================  ==========================  ===========  =====================
term                       Allan variance              slope of σ   coefficient (SI, gyro)
=========================  ==========================  ===========  =====================
quantisation ``Q``         ``3 Q²/τ²``                 −1           rad
white noise ``N``          ``N²/τ``                    −½           rad/s/√Hz = rad/√s
bias instability ``B``     ``(2 ln 2/π) B²``           0            rad/s
random walk ``K``          ``K² τ/3``                  +½           rad/s/√s (``ḃ = w``, S = K²)
=========================  ==========================  ===========  =====================

The fit is a non-negative least-squares fit of the Allan *variance*, each point
weighted by its relative uncertainty (from the equivalent degrees of freedom),
so it is linear in ``Q², N², B², K²``.  A term counts as identified only where
it carries more than half of the fitted variance, and the fitted model matches the
curve (within 3σ of the point or 25 %), at three or more τ (otherwise the data do
not show its asymptote), quantisation moreover only where
the measured curve falls at least as steeply as τ^(−3/4) at its short end; the
model is then refitted without the terms that carry less than a quarter of the
variance at every τ.  The equivalent first-order
Gauss–Markov drift ``ḃ = −b/τ_c + w``, ``E[w w'] = (2σ²/τ_c) δ`` — the drift model
of the scenario and of the Kalman filters — has the Allan variance

.. math::  \\sigma_A^2(\\tau) = \\frac{2\\sigma^2\\tau_c}{\\tau}
           \\Bigl[1 - \\frac{\\tau_c}{2\\tau}\\bigl(3 - 4e^{-\\tau/\\tau_c}
           + e^{-2\\tau/\\tau_c}\\bigr)\\Bigr]

(a random walk of ``K² = 2σ²/τ_c`` for ``τ ≪ τ_c``, a white noise for
``τ ≫ τ_c``; peak ``0.62 σ`` near ``τ = 1.89 τ_c``), fitted with the white and
quantisation terms by non-linear least squares on ``log σ_A²``.

Confidence intervals are χ² intervals of the overlapping Allan deviation with
Greenhall's equivalent degrees of freedom (``allantools.edf_greenhall``) for
the noise type that dominates the fitted model at each τ; the interval of a
coefficient is that of the deviation at the τ where its term dominates most.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from workbench.core.validate import positive

__all__ = [
    "AllanCurve",
    "AllanFit",
    "FLICKER_FACTOR",
    "TERMS",
    "allan_deviation",
    "fit_allan",
    "gauss_markov_avar",
    "model_avar",
    "default_taus",
]

#: ``σ_A`` of a flicker floor of bias instability ``B`` is ``√(2 ln2/π) B ≈ 0.664 B``.
FLICKER_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
#: Terms of the Allan-variance model, in column order.
TERMS = ("quantization", "white", "bias_instability", "random_walk")
#: Power-law exponent α of the frequency (rate) PSD of each term, for the EDF.
_ALPHA = {"quantization": 2, "white": 0, "bias_instability": -1, "random_walk": -2}


def default_taus(n: int, rate_hz: float, per_decade: int = 10,
                 tau_range: tuple[float | None, float | None] = (None, None)) -> np.ndarray:
    """Averaging times (s): integer multiples ``m/rate`` log-spaced, ``1 ≤ m ≤ n/4``.

    ``tau_range`` (s) restricts them; the result is empty if nothing fits.
    """
    positive("rate_hz", rate_hz)
    m_max = max(n // 4, 1)
    m = np.unique(np.round(np.logspace(0, math.log10(m_max), max(
        int(per_decade * math.log10(max(m_max, 10))) + 1, 2))).astype(int))
    tau = m / rate_hz
    lo, hi = tau_range
    keep = np.ones(tau.size, dtype=bool)
    if lo is not None:
        keep &= tau >= lo * (1 - 1e-9)
    if hi is not None:
        keep &= tau <= hi * (1 + 1e-9)
    return tau[keep]


@dataclass(frozen=True)
class AllanCurve:
    """Overlapping Allan deviation of one axis.

    Attributes
    ----------
    tau : ndarray, shape (k,)
        Averaging times (s).
    adev : ndarray, shape (k,)
        Overlapping Allan deviation (unit of the input, e.g. rad/s).
    n_pairs : ndarray, shape (k,)
        Number of overlapping differences behind each point.
    n : int
        Samples of the series.
    rate_hz : float
        Sample rate of the series.
    """

    tau: np.ndarray
    adev: np.ndarray
    n_pairs: np.ndarray
    n: int
    rate_hz: float

    def edf(self, alpha: np.ndarray | int = 0) -> np.ndarray:
        """Greenhall's equivalent degrees of freedom of each point for noise exponent ``alpha``."""
        import allantools

        a = np.broadcast_to(np.asarray(alpha, dtype=int), self.tau.shape)
        m = np.round(self.tau * self.rate_hz).astype(int)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out = [allantools.edf_greenhall(alpha=int(ai), d=2, m=int(mi), N=self.n,
                                            overlapping=True, modified=False)
                   for ai, mi in zip(a, m, strict=True)]
        return np.maximum(np.asarray(out, dtype=float), 1.0)

    def interval(self, alpha: np.ndarray | int = 0, ci: float = 0.6826894921370859):
        """χ² confidence interval ``(lo, hi)`` of each deviation, shapes (k,)."""
        import allantools

        edf = self.edf(alpha)
        lo, hi = np.empty_like(self.adev), np.empty_like(self.adev)
        for i, (d, e) in enumerate(zip(self.adev, edf, strict=True)):
            lo[i], hi[i] = allantools.confidence_interval(float(d), float(e), ci=ci)
        return lo, hi


def allan_deviation(x: np.ndarray, rate_hz: float, taus: np.ndarray | None = None) -> AllanCurve:
    """Overlapping Allan deviation of a rate series (allantools ``oadev``, ``data_type='freq'``).

    .. math:: \\sigma_A^2(\\tau) = \\frac{1}{2(N-2m)\\tau^2}\\sum_k (\\theta_{k+2m}
              - 2\\theta_{k+m} + \\theta_k)^2,\\qquad \\theta_k = \\frac{1}{f}\\sum_{j<k} x_j

    Parameters
    ----------
    x : ndarray, shape (n,)
        Rate samples at a constant rate (rad/s or m/s²); the mean is irrelevant.
    rate_hz : float
        Sample rate (Hz).
    taus : ndarray, optional
        Averaging times (s); default :func:`default_taus`.

    Raises
    ------
    ValueError
        Fewer than 8 samples, non-finite samples, or no τ in range.
    """
    import allantools

    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 8:
        raise ValueError(f"Allan deviation needs a 1-D series of at least 8 samples, got "
                         f"shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("Allan deviation: the series contains non-finite samples")
    rate_hz = positive("rate_hz", rate_hz)
    if taus is None:
        taus = default_taus(x.size, rate_hz)
    taus = np.asarray(taus, dtype=float)
    if taus.size == 0:
        raise ValueError("Allan deviation: no averaging time inside the series")
    t, d, _, n = allantools.oadev(x - x.mean(), rate=rate_hz, data_type="freq", taus=taus)
    ok = np.isfinite(d) & (d > 0)
    return AllanCurve(tau=np.asarray(t)[ok], adev=np.asarray(d)[ok],
                      n_pairs=np.asarray(n)[ok], n=int(x.size), rate_hz=float(rate_hz))


def _basis(tau: np.ndarray) -> np.ndarray:
    """Columns of the Allan-variance model for ``[Q², N², B², K²]``, shape (k, 4)."""
    return np.stack([3.0 / tau**2, 1.0 / tau, np.full_like(tau, FLICKER_FACTOR**2), tau / 3.0],
                    axis=1)


def model_avar(tau: np.ndarray, quantization: float = 0.0, white: float = 0.0,
               bias_instability: float = 0.0, random_walk: float = 0.0) -> np.ndarray:
    """Allan variance ``3Q²/τ² + N²/τ + (2 ln2/π) B² + K² τ/3`` of the four terms, shape (k,)."""
    tau = np.asarray(tau, dtype=float)
    c = np.array([quantization, white, bias_instability, random_walk]) ** 2
    return _basis(tau) @ c


def gauss_markov_avar(tau: np.ndarray, sigma: float, tau_c: float) -> np.ndarray:
    """Allan variance of a first-order Gauss–Markov rate of stationary σ and correlation time τ_c.

    ``σ_A² = (2σ²τ_c/τ)[1 − (τ_c/2τ)(3 − 4e^{−τ/τ_c} + e^{−2τ/τ_c})]`` (see module doc).
    """
    tau = np.asarray(tau, dtype=float)
    x = tau / tau_c
    # 3 - 4e^-x + e^-2x = 2x - 2x^3/3 + x^4/2 - ...: use the series for small x
    g = np.where(x > 1e-3, 3.0 - 4.0 * np.exp(-x) + np.exp(-2.0 * x),
                 2.0 * x - 2.0 * x**3 / 3.0 + x**4 / 2.0)
    bracket = np.where(x > 1e-3, 1.0 - g / (2.0 * x), x**2 / 3.0 - x**3 / 4.0)
    return 2.0 * sigma**2 * tau_c / tau * bracket


@dataclass(frozen=True)
class AllanFit:
    """Noise coefficients fitted to one Allan curve (SI: rad/s-based for a gyro, m/s² for an accel).

    Attributes
    ----------
    curve : AllanCurve
    coef : dict
        ``quantization`` (rad or m/s), ``white`` N (unit/√Hz), ``bias_instability`` B
        (unit), ``random_walk`` K (unit/√s): the NNLS values, also where not identified.
    identified : dict of bool
        Whether the data show each term's asymptote (see module doc).
    interval : dict of (lo, hi)
        Confidence interval of each identified coefficient.
    gm_sigma, gm_tau : float or None
        Equivalent Gauss–Markov drift (unit, s); None if the curve shows no drift
        bump inside its τ range.
    share : ndarray, shape (4, k)
        Share of each term in the fitted Allan variance at each τ.
    """

    curve: AllanCurve
    coef: dict
    identified: dict
    interval: dict
    gm_sigma: float | None
    gm_tau: float | None
    share: np.ndarray

    def value(self, term: str) -> float | None:
        """The coefficient if identified, else None."""
        return self.coef[term] if self.identified[term] else None

    def model_adev(self, tau: np.ndarray | None = None) -> np.ndarray:
        """Allan deviation of the fitted four-term model at ``tau`` (default: the curve's)."""
        tau = self.curve.tau if tau is None else tau
        return np.sqrt(model_avar(tau, **self.coef))


def _nnls(tau, avar, rel):
    return _nnls_cols(tau, avar, rel, np.ones(len(TERMS), dtype=bool))


def _nnls_cols(tau, avar, rel, cols, iterations: int = 3):
    """Weighted NNLS of the Allan variance, weights ``1/(model·rel)`` iterated from the data.

    Weighting by the *model* variance (not the measured one) avoids the downward bias
    of weighting each point by its own noisy value.
    """
    B = _basis(tau)[:, cols]
    scale = np.maximum(B.max(axis=0), 1e-300)
    m = avar
    for _ in range(iterations):
        w = 1.0 / (np.maximum(m, 1e-300) * rel)
        c, _ = scipy.optimize.nnls(B / scale * w[:, None], avar * w)
        c = c / scale
        m_new = B @ c
        if not np.all(m_new > 0):
            break
        m = m_new
    return c


def _robust(tau, avar, rel, c0, cols=None):
    """Refit ``c ≥ 0`` on ``log(model/σ_A²)/rel`` with a soft-L1 loss, from ``c0``.

    A tone or a filter resonance lifts a few points of the curve far above every
    power law; the robust loss lets them go instead of bending the fit.
    """
    cols = np.ones(len(TERMS), dtype=bool) if cols is None else cols
    Bn = _basis(tau)[:, cols] / avar[:, None]         # model/σ_A² = Bn @ c
    colmax = Bn.max(axis=0)
    Bs = Bn / colmax                                  # c' = c·colmax is O(1) at most
    th0 = np.sqrt(np.maximum(c0[cols] * colmax, 0.0))
    if not np.any(th0 > 0):
        return c0
    th0 = np.maximum(th0, 1e-4 * th0.max())

    def res(th):
        return np.log(np.maximum(Bs @ th**2, 1e-300)) / rel

    sol = scipy.optimize.least_squares(res, th0, bounds=(0.0, np.inf), loss="soft_l1",
                                       f_scale=2.0)
    c = np.zeros(len(TERMS))
    c[cols] = sol.x**2 / colmax
    return c


def _fit_gm(curve: AllanCurve, white: float, quant: float, weight: np.ndarray):
    """(σ, τ_c) of the Gauss–Markov drift fitted with white + quantisation terms, or None."""
    tau, avar = curve.tau, curve.adev**2
    resid_avar = avar - model_avar(tau, quantization=quant, white=white)
    if not np.any(resid_avar > 0.5 * avar):
        return None
    i0 = int(np.argmax(np.where(resid_avar > 0, resid_avar, 0)))
    tc0 = max(tau[i0] / 1.89, tau[0])
    s0 = math.sqrt(max(resid_avar[i0], avar[i0] * 0.1)) / 0.62

    def res(p):
        q, n, s, tc = np.exp(p)
        m = 3 * q**2 / tau**2 + n**2 / tau + gauss_markov_avar(tau, s, tc)
        return (np.log(m) - np.log(avar)) * weight

    p0 = np.log([max(quant, 1e-6 * white, 1e-300), max(white, 1e-300), s0, tc0])
    sol = scipy.optimize.least_squares(res, p0, method="trf")
    _, _, s, tc = np.exp(sol.x)
    # identifiable only if the bump's peak (1.89 τ_c) lies inside the measured τ range
    if not (tau[0] <= 1.89 * tc <= tau[-1]):
        return None
    return float(s), float(tc)


def fit_allan(curve: AllanCurve, ci: float = 0.6826894921370859, min_points: int = 3) -> AllanFit:
    """Fit quantisation, white noise, bias instability and random walk to an Allan curve.

    Parameters
    ----------
    curve : AllanCurve
        From :func:`allan_deviation`.
    ci : float
        Confidence level of the intervals (default 1σ, 68.3 %).
    min_points : int
        τ points on which a term must carry > 50 % of the fitted variance to count as identified.

    Returns
    -------
    AllanFit
    """
    tau, avar = curve.tau, curve.adev**2
    if tau.size < 3:
        raise ValueError(f"Allan fit needs at least 3 averaging times, got {tau.size}")
    # first pass: white-noise EDF for the weights, second pass: EDF of the dominant term
    rel = np.sqrt(2.0 / curve.edf(0))
    c = _nnls(tau, avar, rel)
    parts = _basis(tau) * c
    alpha = np.array([_ALPHA[TERMS[j]] for j in np.argmax(parts, axis=1)])
    rel = np.sqrt(2.0 / curve.edf(alpha))
    c = _robust(tau, avar, rel, _nnls(tau, avar, rel))
    parts = _basis(tau) * c
    total = np.maximum(parts.sum(axis=1), 1e-300)
    share = (parts / total[:, None]).T
    identified = {t: bool(np.sum(share[j] > 0.5) >= min_points and c[j] > 0)
                  for j, t in enumerate(TERMS)}
    # quantisation only where the curve itself falls faster than white noise at its short end
    # (slope ≤ −3/4); otherwise a bump of the anti-aliasing filter or a tone would pass for it
    k = min(3, tau.size - 1)
    slope0 = math.log(curve.adev[k] / curve.adev[0]) / math.log(tau[k] / tau[0])
    identified["quantization"] &= bool(slope0 <= -0.75)
    # refit without the terms that matter nowhere (max share < 1/4) or are not quantisation;
    # a term that matters but dominates at fewer than min_points τ stays in the model (it
    # shapes the curve) and is reported as not identified
    keep = np.array([share[j].max() >= 0.25 and c[j] > 0 for j in range(len(TERMS))])
    keep[0] &= identified["quantization"]
    if not keep.any():
        keep[1] = True                  # nothing matters anywhere: keep white noise alone
    if not np.array_equal(keep, c > 0):
        c = _robust(tau, avar, rel, np.where(keep, c, 0.0), keep)
        parts = _basis(tau) * c
        total = np.maximum(parts.sum(axis=1), 1e-300)
        share = (parts / total[:, None]).T
        ident_q = identified["quantization"]
        identified = {t: bool(np.sum(share[j] > 0.5) >= min_points and c[j] > 0)
                      for j, t in enumerate(TERMS)}
        identified["quantization"] &= ident_q
    # ... and only where the fitted model also matches the curve there (within 3 σ of the
    # point or 25 %): a single power law laid through a curve it does not follow shows nothing
    fits_here = np.abs(np.log(np.maximum(total, 1e-300) / avar)) <= np.maximum(3 * rel, 0.25)
    for j, t in enumerate(TERMS):
        identified[t] &= bool(np.sum((share[j] > 0.5) & fits_here) >= min_points)
    coef = {t: float(math.sqrt(max(v, 0.0))) for t, v in zip(TERMS, c, strict=True)}
    lo, hi = curve.interval(alpha, ci=ci)
    interval = {}
    for j, t in enumerate(TERMS):
        if identified[t]:
            i = int(np.argmax(share[j]))
            interval[t] = (coef[t] * lo[i] / curve.adev[i], coef[t] * hi[i] / curve.adev[i])
    gm = _fit_gm(curve, coef["white"], coef["quantization"], 1.0 / rel)
    return AllanFit(curve=curve, coef=coef, identified=identified, interval=interval,
                    gm_sigma=None if gm is None else gm[0], gm_tau=None if gm is None else gm[1],
                    share=share)
