"""Monte Carlo statistics for arrays of shape (runs, samples[, components]).

Mean ± kσ envelopes, percentiles across runs, and the statistical tolerance
for comparing a Monte Carlo RMS with a predicted one (the RMS itself is
:func:`workbench.evaluation.metrics.rms`).

Tolerance of a Monte Carlo RMS (derivation)
-------------------------------------------
Let the error ``e`` be zero-mean Gaussian with variance ``σ²`` and normalised
autocorrelation ``ρ(k)`` between samples ``k`` apart, independent between runs.
The Monte Carlo mean square over ``R`` runs and ``N`` masked samples per run is

.. math:: \\widehat{\\sigma^2} = \\frac{1}{RN}\\sum_{r}\\sum_{i} e_{r,i}^2,
          \\qquad E[\\widehat{\\sigma^2}] = \\sigma^2 .

For jointly Gaussian variables ``Cov(e_i², e_j²) = 2σ⁴ρ(i−j)²`` (Isserlis), so

.. math:: \\operatorname{Var}\\widehat{\\sigma^2}
          = \\frac{2\\sigma^4}{R N^2}\\sum_{i,j}\\rho(i-j)^2
          = \\frac{2\\sigma^4}{N_\\text{eff}},\\qquad
          N_\\text{eff} = R\\,\\frac{N^2}{N + 2\\sum_{k=1}^{N-1}(N-k)\\rho(k)^2},

i.e. the relative standard deviation of the mean square is ``sqrt(2/N_eff)``
and, to first order, that of the RMS is ``sqrt(1/(2 N_eff))``.  Limits:
white samples give ``N_eff = R N``; samples fully correlated within a run
(``ρ ≡ 1``, e.g. a constant per-run bias, or a correlation time much longer
than the window) give ``N_eff = R``: the run count.  For an exponential
correlation ``ρ(k) = φ^|k|``, ``φ = exp(−dt/τ)``, and ``N ≫ τ/dt``:
``N_eff ≈ R N (1 − φ²)/(1 + φ²) ≈ R T/τ`` (``T = N dt``).

For the bounds the mean square is approximated (Satterthwaite) by
``σ² χ²_ν / ν`` with ``ν = N_eff`` degrees of freedom, which has exactly this
mean and variance, so a predicted RMS ``σ_p`` is accepted at ``k`` standard
deviations if

.. math:: \\sigma_p \\sqrt{\\chi^2_\\nu(\\Phi(-k))/\\nu} \\le \\widehat{\\sigma}
          \\le \\sigma_p \\sqrt{\\chi^2_\\nu(\\Phi(k))/\\nu} .

The errors must be zero-mean and (over the mask) stationary; a non-zero mean
common to all runs is not noise and is not covered.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.stats

from workbench.core.validate import finite_array, positive

__all__ = [
    "Envelope",
    "envelope",
    "percentiles",
    "ms_relative_std",
    "n_eff_exponential",
    "n_eff_from_autocorrelation",
    "autocorrelation",
    "n_eff_from_data",
    "rms_bounds",
    "RmsCheck",
    "rms_check",
    "MeanSquareAccumulator",
    "auto_decimation",
    "n_eff_decimated_exponential",
]


def _runs_samples(name: str, x) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim < 2:
        raise ValueError(f"{name} must have shape (runs, samples[, ...]), got {a.shape}")
    return a


def _mask(mask, n: int) -> np.ndarray:
    if mask is None:
        return np.ones(n, dtype=bool)
    m = np.asarray(mask)
    if m.dtype != bool or m.shape != (n,):
        raise ValueError(f"mask must be a boolean array of shape ({n},), got {m.dtype} {m.shape}")
    if not m.any():
        raise ValueError("mask selects no samples")
    return m


@dataclass(frozen=True)
class Envelope:
    """Across-run mean, standard deviation and ``mean ± k·std`` bands, each shape (n, ...)."""

    mean: np.ndarray
    std: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    k: float


def envelope(x, k: float = 3.0) -> Envelope:
    """Mean ± ``k`` σ envelope across runs (σ with ``ddof = 1``).

    Parameters
    ----------
    x : array_like, shape (R, n[, c]), R >= 2
    k : float
        Number of standard deviations.
    """
    a = _runs_samples("x", x)
    if a.shape[0] < 2:
        raise ValueError(f"an envelope needs at least 2 runs, got {a.shape[0]}")
    k = positive("k", k)
    mu = a.mean(axis=0)
    sd = a.std(axis=0, ddof=1)
    return Envelope(mu, sd, mu - k * sd, mu + k * sd, k)


def percentiles(x, q=(5.0, 50.0, 95.0)) -> np.ndarray:
    """Percentiles across runs (linear interpolation between order statistics).

    Parameters
    ----------
    x : array_like, shape (R, n[, c])
    q : sequence of float
        Percentiles in [0, 100].

    Returns
    -------
    ndarray, shape (len(q), n[, c])
    """
    a = _runs_samples("x", x)
    qq = finite_array("q", q, ndim=1)
    if np.any((qq < 0) | (qq > 100)):
        raise ValueError(f"percentiles must lie in [0, 100], got {list(qq)!r}")
    return np.percentile(a, qq, axis=0)


def ms_relative_std(n_eff: float) -> float:
    """Relative standard deviation of a Monte Carlo mean square: ``sqrt(2 / N_eff)``."""
    return float(np.sqrt(2.0 / positive("n_eff", n_eff)))


def n_eff_from_autocorrelation(rho, n_samples: int, runs: int = 1) -> float:
    """Effective number of independent samples of a mean square (see the module docstring).

    .. math:: N_\\text{eff} = R\\,\\frac{N^2}{N + 2\\sum_{k=1}^{N-1}(N-k)\\rho(k)^2}

    Parameters
    ----------
    rho : array_like, shape (L,)
        Normalised autocorrelation at lags ``0, 1, ..., L-1`` (``rho[0] = 1``);
        lags beyond ``L - 1`` are taken as zero.
    n_samples : int
        Samples per run ``N`` in the window.
    runs : int
        Independent runs ``R``.
    """
    r = finite_array("rho", rho, ndim=1)
    N = int(positive("n_samples", n_samples))
    R = int(positive("runs", runs))
    L = min(r.size, N)
    k = np.arange(1, L)
    s = N + 2.0 * np.sum((N - k) * r[1:L] ** 2)
    return float(R * N**2 / s)


def n_eff_exponential(n_samples: int, dt: float, tau: float, runs: int = 1) -> float:
    """``N_eff`` for an exponential autocorrelation ``ρ(k) = exp(−k dt/τ)`` (exact finite-N sum).

    ``tau = 0`` gives ``R N`` (white), ``tau = inf`` gives ``R`` (constant per run).

    Parameters
    ----------
    n_samples : int
        Samples per run ``N``.
    dt : float
        Sample interval (s).
    tau : float
        Correlation time (s), ``>= 0`` (``inf`` allowed).
    runs : int
        Independent runs.
    """
    N = int(positive("n_samples", n_samples))
    R = int(positive("runs", runs))
    dt = positive("dt", dt)
    if not tau >= 0:
        raise ValueError(f"tau must be non-negative, got {tau!r}")
    if tau == 0:
        return float(R * N)
    r2 = np.exp(-2.0 * dt / tau)          # ρ(1)²
    k = np.arange(1, N)
    s = N + 2.0 * np.sum((N - k) * r2 ** k)
    return float(R * N**2 / s)


def autocorrelation(x, max_lag: int, mask=None) -> np.ndarray:
    """Normalised autocorrelation (about zero, not about the mean) pooled over runs.

    .. math:: \\hat\\rho(k) = \\frac{\\sum_r\\sum_i x_{r,i}x_{r,i+k} / (N-k)}
                                 {\\sum_r\\sum_i x_{r,i}^2 / N}

    over a contiguous masked window.  Second moments are taken about zero, so a
    constant offset of a run counts as correlation (which it is, for an RMS).

    Parameters
    ----------
    x : array_like, shape (R, n)
    max_lag : int
        Largest lag returned.
    mask : array_like of bool, shape (n,), optional
        Must select one contiguous window.

    Returns
    -------
    ndarray, shape (max_lag + 1,)
    """
    a = _runs_samples("x", x)
    if a.ndim != 2:
        raise ValueError(f"x must have shape (runs, samples), got {a.shape}")
    m = _mask(mask, a.shape[1])
    idx = np.flatnonzero(m)
    if idx[-1] - idx[0] + 1 != idx.size:
        raise ValueError("the mask must select one contiguous window")
    w = a[:, idx]
    N = w.shape[1]
    L = int(min(max(int(max_lag), 0), N - 1))
    nfft = 1 << int(np.ceil(np.log2(2 * N)))
    F = np.fft.rfft(w, nfft, axis=1)
    acov = (np.fft.irfft(np.sum(np.abs(F) ** 2, axis=0), nfft)[:L + 1]
            / (w.shape[0] * (N - np.arange(L + 1))))
    return acov / acov[0]


def n_eff_from_data(x, mask=None, max_lag: int | None = None) -> float:
    """``N_eff`` of the mean square of ``x`` with the autocorrelation estimated from ``x``.

    The estimated ``ρ̂`` is summed up to its first non-positive lag (beyond it
    the estimate is noise, whose squares would bias ``N_eff`` down), or up to
    ``max_lag`` (default ``N - 1``, so a correlation that never decays within the
    window gives ``N_eff`` = the run count).

    Parameters
    ----------
    x : array_like, shape (R, n)
    mask : array_like of bool, shape (n,), optional
        One contiguous window.
    max_lag : int, optional
    """
    a = _runs_samples("x", x)
    m = _mask(mask, a.shape[1])
    N = int(m.sum())
    L = max(1, N - 1) if max_lag is None else int(max_lag)
    rho = autocorrelation(a, L, m)
    nonpos = np.flatnonzero(rho <= 0)
    if nonpos.size:
        rho = rho[:nonpos[0]]
    return n_eff_from_autocorrelation(rho, N, a.shape[0])


def rms_bounds(predicted_rms: float, n_eff: float, k: float = 3.0) -> tuple[float, float]:
    """Acceptance interval of a Monte Carlo RMS around a predicted RMS.

    ``σ_p sqrt(χ²_ν(Φ(∓k)) / ν)`` with ``ν = N_eff`` (module docstring); for large
    ``ν`` about ``σ_p (1 ± k / sqrt(2ν))``.

    Parameters
    ----------
    predicted_rms : float
        ``σ_p`` (> 0).
    n_eff : float
        Effective number of independent samples.
    k : float
        Half-width in standard deviations (two-sided probability of
        ``2 Φ(−k)`` of rejecting a correct prediction).

    Returns
    -------
    (lower, upper) : tuple of float
    """
    sp = positive("predicted_rms", predicted_rms)
    nu = positive("n_eff", n_eff)
    k = positive("k", k)
    p = scipy.stats.norm.sf(k)
    lo = scipy.stats.chi2.ppf(p, nu) / nu
    hi = scipy.stats.chi2.isf(p, nu) / nu
    return float(sp * np.sqrt(lo)), float(sp * np.sqrt(hi))


@dataclass(frozen=True)
class RmsCheck:
    """Outcome of :func:`rms_check`."""

    simulated: float
    predicted: float
    ratio: float
    lower: float
    upper: float
    n_eff: float
    ok: bool

    def as_dict(self) -> dict:
        return {"simulated": self.simulated, "predicted": self.predicted, "ratio": self.ratio,
                "lower": self.lower, "upper": self.upper, "n_eff": self.n_eff, "ok": self.ok}


def rms_check(simulated_rms: float, predicted_rms: float, n_eff: float, k: float = 3.0) -> RmsCheck:
    """Whether a Monte Carlo RMS agrees with a prediction within :func:`rms_bounds`."""
    lo, hi = rms_bounds(predicted_rms, n_eff, k)
    s = float(simulated_rms)
    return RmsCheck(s, float(predicted_rms), s / float(predicted_rms), lo, hi, float(n_eff),
                    bool(lo <= s <= hi))


#: The automatic decimation of :class:`MeanSquareAccumulator` keeps at least this many
#: samples per run in the autocorrelation (and never decimates by more than
#: :data:`MAX_DECIMATION`).
MIN_DECIMATED_SAMPLES = 4096
MAX_DECIMATION = 16


def auto_decimation(n_samples: int) -> int:
    """Decimation factor ``q`` of the autocorrelation of a window of ``N`` samples.

    The largest power of two ``q <= MAX_DECIMATION`` with ``N / q >=
    MIN_DECIMATED_SAMPLES`` (1 for windows shorter than twice that).  See
    :class:`MeanSquareAccumulator` for when decimating is conservative.
    """
    N = int(positive("n_samples", n_samples))
    q = 1
    while 2 * q <= MAX_DECIMATION and N // (2 * q) >= MIN_DECIMATED_SAMPLES:
        q *= 2
    return q


def n_eff_decimated_exponential(n_samples: int, dt: float, tau: float, q: int,
                                runs: int = 1) -> float:
    """``N_eff`` that :class:`MeanSquareAccumulator` with decimation ``q`` reports for an
    exponential autocorrelation ``ρ(k) = exp(−k dt/τ)`` (exact expectation of its formula):
    :func:`n_eff_exponential` of the ``floor(N/q)`` samples ``q dt`` apart."""
    N = int(positive("n_samples", n_samples))
    q = min(int(positive("q", q)), N)
    return n_eff_exponential(N // q, q * positive("dt", dt), tau, runs)


class MeanSquareAccumulator:
    """Mean square and pooled autocorrelation of (runs, samples) windows, chunk by chunk.

    Adding the runs of a Monte Carlo in chunks gives :func:`workbench.evaluation.metrics.rms` and
    :func:`n_eff_from_data` of the concatenated array (same pooled
    autocorrelation about zero, summed over runs in the frequency domain), while
    memory stays that of one chunk.  Sums are taken run by run in run order, so
    the result is bit-for-bit independent of the chunk size.

    Decimated autocorrelation
        The mean square is always that of every sample.  ``N_eff`` is estimated
        from every ``q``-th sample (``q = decimate``; ``None`` =
        :func:`auto_decimation` of the window, 1 for short windows): the
        ``N_eff`` of the mean square of the ``N_q = floor(N/q)`` samples
        ``x_0, x_q, …, x_{(N_q−1)q}``,

        .. math:: N_\\text{eff}^{(q)} = R\\,\\frac{N_q^2}{N_q + 2\\sum_{j\\ge1}
                  (N_q-j)\\rho(qj)^2},

        which costs ``q`` times fewer FFT points.  It never overstates the
        ``N_eff`` of all samples when ``ρ²`` is a non-negative mixture of
        exponentials (white noise, Gauss–Markov processes, per-run constants and
        their independent sums: every error source of the Monte Carlo): for one
        exponential ``ρ(k) = e^{−ak/2}``, ``N → ∞``, the full sum is
        ``N coth(a/2)`` and the decimated one ``q² N_q coth(qa/2) = N q coth(qa/2)``,
        and ``u coth u`` increases with ``u``; both are linear in ``ρ²``, and a
        constant (``a = 0``) gives equality.  For finite ``N`` (with ``⌊N/q⌋``,
        not ``⌈N/q⌉``, samples) the exact sums keep the inequality (checked over
        correlation times from white to ``10⁵`` samples, constant shares 0–0.8).
        So the acceptance interval of :func:`rms_check` only widens (by at most
        ``√q`` for white noise) and is unchanged when the correlation time is long against
        ``q dt`` — which is the case of the tilt errors (time constants ≥ 1 s against ``q dt`` ≤
        0.08 s at 200 Hz, ``N_eff`` dominated by the per-run constants).  Tested
        against the exact finite-``N`` sums and on seeded data
        (tests/test_stats.py).
    """

    def __init__(self, decimate: int | None = None) -> None:
        if decimate is not None:
            decimate = int(positive("decimate", decimate))
        self.decimate = decimate
        self.N: int | None = None
        self.R = 0
        self.ss = 0.0
        self._row_ss: list[float] = []
        self._q = 1
        self._power: np.ndarray | None = None
        self._nfft = 0

    @property
    def n_decimated(self) -> int:
        """Samples per run of the decimated autocorrelation, ``floor(N / q)``."""
        self._check()
        return self.N // self._q

    def add(self, x) -> None:
        """Add runs ``x`` of shape (R, N) (every chunk must have the same N)."""
        a = _runs_samples("x", x)
        if a.ndim != 2:
            raise ValueError(f"x must have shape (runs, samples), got {a.shape}")
        R, N = a.shape
        if self.N is None:
            self.N = N
            q = auto_decimation(max(N, 1)) if self.decimate is None else self.decimate
            self._q = max(1, min(q, N))
            Nq = N // self._q
            self._nfft = scipy.fft.next_fast_len(2 * max(Nq, 1), real=True)
            self._power = np.zeros(self._nfft // 2 + 1)
        elif N != self.N:
            raise ValueError(f"every chunk must have {self.N} samples per run, got {N}")
        self.R += R
        q = self._q
        nq = (N // q) * q
        for r in range(R):
            # run by run on a fresh copy: neither the summation order nor the memory
            # alignment (SIMD paths of the sums/FFT) depends on how the runs are chunked;
            # einsum, not dot: no BLAS thread pool (which stalls a loaded machine)
            row = np.array(a[r])
            ss = float(np.einsum("i,i->", row, row))
            self._row_ss.append(ss)
            self.ss += ss
            F = scipy.fft.rfft(np.array(row[:nq:q]) if q > 1 else row, self._nfft)
            self._power += F.real**2 + F.imag**2

    def _check(self):
        if not self.R:
            raise ValueError("no runs were added")

    def rms(self) -> float:
        """Root mean square over every run and sample added."""
        self._check()
        return float(np.sqrt(self.ss / (self.R * self.N)))

    def rms_per_run(self, rows_per_run: int = 1) -> np.ndarray:
        """Root mean square of each run, in the order added, shape (runs,).

        ``rows_per_run`` rows of the (R, N) windows belong to one run (e.g. the two
        horizontal axes of level 2, added run by run); their samples are pooled.
        """
        self._check()
        k = int(positive("rows_per_run", rows_per_run))
        ss = np.asarray(self._row_ss)
        if ss.size % k:
            raise ValueError(f"{ss.size} rows are not runs of {k} rows each")
        return np.sqrt(ss.reshape(-1, k).sum(axis=1) / (k * self.N))

    def n_eff(self) -> float:
        """Effective number of independent samples (as :func:`n_eff_from_data`; of the
        decimated samples when ``q > 1``, see the class docstring)."""
        N = self.n_decimated
        acov = scipy.fft.irfft(self._power, self._nfft)[:N] / (self.R * (N - np.arange(N)))
        rho = acov / acov[0]
        nonpos = np.flatnonzero(rho <= 0)
        if nonpos.size:
            rho = rho[:nonpos[0]]
        return n_eff_from_autocorrelation(rho, N, self.R)
