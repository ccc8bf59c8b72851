"""Level-2 noise identified from a recording's innovations (no reference needed).

The paper's level-2 error model, per horizontal axis: ``ΔV̇ = Δa``, ``Δȧ = ξ`` with
``E[ξ(t)ξ(τ)] = S_a δ(t − τ)`` (two-sided, m²/s⁵), and a white GNSS velocity error
``ζ_v`` of variance ``σ_v²`` per fix (``R_v = σ_v²/f`` at the GNSS rate ``f``).  The
level-2 measurement ``Z2 = V_INS − V_GNSS = ΔV − ζ_v`` is available on any flight.
Its third difference at lag ``L = mΔt``,

.. math::

    D_L(t) = Z_2(t + 3L) - 3 Z_2(t + 2L) + 3 Z_2(t + L) - Z_2(t),

removes ``ΔV``'s and ``Δa``'s unknown values (any quadratic trend) and has

.. math::

    E[D_L^2] = 20\\,\\sigma_v^2 + S_a L^3 :

the white part is ``(1 + 9 + 9 + 1) σ_v²``; the process part is
``S_a ∫ h(s)² ds`` with ``h`` the third difference of ``ΔV``'s Green's function
``(t − s)_+``, piecewise linear (``−u``, ``2u − 3``, ``3 − u`` on the three
intervals, in units of ``L``), so ``∫ h² = L³ (1/3 + 1/3 + 1/3) = L³`` exactly.
:func:`identify_level2_noise` fits that line in ``L³`` to the sample variances of
``D_L`` over a set of lags (least squares on relative residuals), which gives
``S_a`` and ``σ_v`` from the recording itself — the noise the level-2 filters of
that recording should be designed for.  The model is the design model: a real
acceleration error (tilt errors that change at turns) is not a random walk, and
the fit gives the ``S_a`` that matches its growth over the lags fitted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.core.validate import finite_array, positive

__all__ = ["Level2NoiseFit", "third_difference_variance", "identify_level2_noise"]


@dataclass(frozen=True)
class Level2NoiseFit:
    """``S_a`` and ``σ_v`` identified from ``Z2`` (SI units).

    Attributes
    ----------
    S_a : float
        Intensity of the acceleration-error driving noise (m²/s⁵, two-sided).
    sigma_v : float
        One-sigma white velocity error per fix (m/s).
    R_v : float
        Its two-sided intensity ``σ_v² Δt`` (m²/s).
    lags_s : ndarray, shape (k,)
        Lags ``L`` fitted (s).
    variance : ndarray, shape (k,)
        Sample variance of ``D_L`` at each lag (m²/s²).
    fitted : ndarray, shape (k,)
        ``20 σ_v² + S_a L³`` at each lag (m²/s²).
    rms_relative_residual : float
        RMS of ``fitted/variance − 1`` over the lags.
    samples : int
        Epochs of ``Z2`` used (per axis).
    """

    S_a: float
    sigma_v: float
    R_v: float
    lags_s: np.ndarray
    variance: np.ndarray
    fitted: np.ndarray
    rms_relative_residual: float
    samples: int

    def to_dict(self) -> dict:
        return {"S_a": self.S_a, "sigma_v_mps": self.sigma_v, "R_v": self.R_v,
                "lags_s": [float(x) for x in self.lags_s],
                "rms_relative_residual": self.rms_relative_residual, "samples": self.samples}


def third_difference_variance(z: np.ndarray, m: int) -> float:
    """Sample mean of ``D_L²`` at lag ``m`` epochs over every start and every row of ``z``.

    ``z``: shape (n,) or (axes, n); returns m²/s² for ``Z2`` in m/s.
    """
    z = np.atleast_2d(np.asarray(z, dtype=float))
    if m < 1 or z.shape[1] <= 3 * m:
        raise ValueError(f"lag {m} needs more than {3 * m} epochs, got {z.shape[1]}")
    d = z[:, 3 * m:] - 3.0 * z[:, 2 * m:-m] + 3.0 * z[:, m:-2 * m] - z[:, :-3 * m]
    return float(np.mean(d * d))


def identify_level2_noise(z2: np.ndarray, dt: float, max_lag_s: float = 12.0,
                          n_lags: int = 20) -> Level2NoiseFit:
    """``S_a`` and ``σ_v`` from the velocity innovations ``Z2`` of a recording.

    Fits ``E[D_L²] = 20 σ_v² + S_a L³`` (module docstring) to the sample variances at
    ``n_lags`` log-spaced lags from one epoch to ``max_lag_s`` (at most a sixth of
    the record), minimising the relative residuals; a negative white part is set
    to zero and the fit repeated.

    Parameters
    ----------
    z2 : ndarray, shape (n,) or (axes, n)
        ``V_INS − V_GNSS`` at uniformly spaced GNSS epochs (m/s); rows are axes with
        the same noise (north and east).
    dt : float
        GNSS period (s).
    max_lag_s : float
        Longest lag fitted (s).
    n_lags : int
        Number of lags (before rounding to whole epochs and removing repeats).

    Returns
    -------
    Level2NoiseFit

    Raises
    ------
    ValueError
        Non-finite or too short input (fewer than 40 epochs), non-positive ``dt``, or
        innovations that do not grow with the lag (no positive ``S_a`` fits).
    """
    z = np.atleast_2d(finite_array("z2", z2))
    if z.ndim != 2:
        raise ValueError(f"z2 must be (n,) or (axes, n), got shape {np.shape(z2)}")
    dt = positive("dt", dt)
    n = z.shape[1]
    if n < 40:
        raise ValueError(f"z2 has {n} epochs; identifying S_a needs at least 40")
    m_max = max(2, min(int(round(positive("max_lag_s", max_lag_s) / dt)), (n - 1) // 6))
    ms = np.unique(np.round(np.logspace(0.0, np.log10(m_max), int(n_lags))).astype(int))
    if ms.size < 3:
        raise ValueError(f"only {ms.size} distinct lags up to {m_max} epochs: record too short")
    V = np.array([third_difference_variance(z, int(m)) for m in ms])
    if np.any(V <= 0):
        raise ValueError("z2 is constant over some lag: no noise to identify")
    L3 = (ms * dt) ** 3
    A = np.stack([np.full(ms.size, 20.0), L3], axis=-1) / V[:, None]
    (w, S), *_ = np.linalg.lstsq(A, np.ones(ms.size), rcond=None)
    if w < 0:
        w = 0.0
        S = float(np.sum(L3 / V) / np.sum((L3 / V) ** 2))
    if not S > 0:
        raise ValueError("the innovations Z2 do not grow with the lag: S_a is not "
                         "identifiable from this record (no acceleration error seen)")
    fitted = 20.0 * w + S * L3
    return Level2NoiseFit(S_a=float(S), sigma_v=float(np.sqrt(w)), R_v=float(w * dt),
                          lags_s=ms * dt, variance=V, fitted=fitted,
                          rms_relative_residual=float(np.sqrt(np.mean((fitted / V - 1) ** 2))),
                          samples=int(n))
