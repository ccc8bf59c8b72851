"""What can be judged on a flight without a truth: innovation consistency of level 2,
the agreement between the estimators, the accelerometer vertical's misfit, the closed
double deck's channel statistics.

Level 2's check runs the discrete-time steady-state Kalman filter of the paper's error
model at the GNSS period ``Δt`` per horizontal axis, state ``x = [ΔX, ΔV, Δa]``,

.. math::

    x_{k+1} = Φ x_k + w_k,\\quad Φ = e^{AΔt},\\quad
    Q = \\int_0^{Δt} e^{As} G S_a Gᵀ e^{Aᵀs} ds,\\qquad
    z_k = H x_k − ζ_k,\\quad R = \\mathrm{diag}(σ_x^2, σ_v^2),

(``A`` the chain ΔẊ=ΔV, ΔV̇=Δa, Δȧ=ξ with ``E[ξ(t)ξ(τ)] = S_a δ(t−τ)``; ``σ`` the
receiver's discrete one-sigma errors per fix, so ``R_x = σ_x²Δt`` as a two-sided PSD)
on the measured ``z = [Z1, Z2]``.  With the model right, the innovations
``ν_k = z_k − HΦx̂_{k−1}`` are white with covariance ``S = HP⁻Hᵀ + R`` and the
normalised innovation squared ``ν_kᵀS⁻¹ν_k`` is χ²(2): its mean over ``N`` epochs lies
in ``χ²_{α/2}(2N)/N … χ²_{1−α/2}(2N)/N`` with probability ``1 − α``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.stats

from workbench.evaluation import metrics

__all__ = ["innovation_statistics", "agreement", "av_misfit", "deck_channel_statistics"]

#: Epochs (s) after the start and after every outage left out of the innovation check
#: (the steady-state gain assumes a converged filter).
SETTLE_S = 30.0
#: Lags (epochs) of the whiteness test.
WHITENESS_LAGS = 10


def _discrete_model(S_a: float, dt: float):
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    G = np.array([[0.0], [0.0], [1.0]])
    # Van Loan: expm([[-A, G S Gᵀ], [0, Aᵀ]] dt) -> Φ and Q
    M = np.zeros((6, 6))
    M[:3, :3] = -A
    M[:3, 3:] = G @ G.T * S_a
    M[3:, 3:] = A.T
    E = scipy.linalg.expm(M * dt)
    Phi = E[3:, 3:].T
    Q = Phi @ E[:3, 3:]
    return Phi, 0.5 * (Q + Q.T)


def innovation_statistics(gnss_time: np.ndarray, z: np.ndarray, valid: np.ndarray,
                          S_a: float, sigma_x: float, sigma_v: float,
                          alpha: float = 0.05) -> dict:
    """Innovation consistency of level 2 on ``z`` (see the module docstring).

    Parameters
    ----------
    gnss_time : ndarray, shape (m,)
        GNSS epochs (s), uniformly spaced.
    z : ndarray, shape (2, m, 2)
        ``[Z1, Z2]`` (m, m/s) per horizontal axis at the epochs.
    valid : ndarray of bool, shape (m,)
        Fixes used (the filter coasts elsewhere).
    S_a : float
        Driving-noise intensity of ``Δa`` (m²/s⁵, two-sided).
    sigma_x, sigma_v : float
        Discrete one-sigma GNSS position (m) and velocity (m/s) error per fix and axis.
    alpha : float
        Two-sided level of the χ² band.

    Returns
    -------
    dict
        ``epochs`` (N, both axes pooled), ``nis_mean`` (expected 2), ``nis_band``
        ``[lo, hi]``, ``consistent`` (mean inside the band), ``nis_mean_position``,
        ``nis_mean_velocity`` (each normalised component squared, expected 1),
        ``lag1_autocorrelation`` (of the normalised velocity innovation, mean of the
        axes), ``whiteness_band`` (``±z_{1−α/2}/√N``), ``white_fraction`` (lags
        1..:data:`WHITENESS_LAGS` inside the band), ``white`` (at least 1 − 2α of them).
    """
    t = np.asarray(gnss_time, float)
    z = np.asarray(z, float)
    valid = np.asarray(valid, bool)
    if z.ndim != 3 or z.shape[0] != 2 or z.shape[2] != 2 or z.shape[1] != t.size:
        raise ValueError(f"z must have shape (2, {t.size}, 2), got {z.shape}")
    if t.size < 10:
        raise ValueError(f"need at least 10 GNSS epochs, got {t.size}")
    dt = float(np.median(np.diff(t)))
    Phi, Q = _discrete_model(float(S_a), dt)
    H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    R = np.diag([float(sigma_x) ** 2, float(sigma_v) ** 2])
    P = scipy.linalg.solve_discrete_are(Phi.T, H.T, Q, R)
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    L = np.linalg.cholesky(S)
    m = t.size
    nu = np.full((2, m, 2), np.nan)
    x = np.zeros((2, 3))
    x[:, :2] = z[:, 0, :]
    last_gap = t[0]
    use = np.zeros(m, bool)
    for k in range(1, m):
        x = x @ Phi.T
        if valid[k] and valid[k - 1]:
            v = z[:, k, :] - x[:, :2]
            nu[:, k, :] = v
            x = x + v @ K.T
            use[k] = t[k] - last_gap >= SETTLE_S
        else:
            last_gap = t[k]
    w = np.linalg.solve(L, nu[:, use, :].reshape(-1, 2).T).T.reshape(2, -1, 2)  # whitened
    n = w.shape[1]
    if n < 10:
        raise ValueError(f"only {n} settled epochs with GNSS for the innovation check")
    nis = np.sum(w ** 2, axis=2)                 # (2, n): χ²(2) each
    N = 2 * n
    lo, hi = scipy.stats.chi2.ppf([alpha / 2, 1 - alpha / 2], 2 * N) / N
    zq = float(scipy.stats.norm.ppf(1 - alpha / 2))
    band = zq / np.sqrt(n)
    ac = []
    for ax in range(2):
        s = w[ax, :, 1] - w[ax, :, 1].mean()
        c0 = float(s @ s)
        ac.append([float(s[:-h] @ s[h:]) / c0 for h in range(1, WHITENESS_LAGS + 1)])
    ac = np.array(ac)
    inside = float(np.mean(np.abs(ac) <= band))
    nis_mean = float(nis.mean())
    return {"epochs": int(N), "nis_mean": nis_mean, "nis_band": [float(lo), float(hi)],
            "consistent": bool(lo <= nis_mean <= hi),
            "nis_mean_position": float(np.mean(w[..., 0] ** 2)),
            "nis_mean_velocity": float(np.mean(w[..., 1] ** 2)),
            "lag1_autocorrelation": float(ac[:, 0].mean()), "whiteness_band": float(band),
            "white_fraction": inside, "white": bool(inside >= 1 - 2 * alpha),
            "model": {"S_a": float(S_a), "sigma_x_m": float(sigma_x),
                      "sigma_v_mps": float(sigma_v), "gnss_period_s": dt}}


def agreement(down: dict, reference_name: str, mask: np.ndarray | None = None) -> dict:
    """RMS angle (rad) between ``reference_name``'s down vector and every other's.

    ``down``: name -> (n, 3) unit vectors.  Returns name -> RMS inclination difference
    (rad) over ``mask`` (default all samples); no truth is involved.
    """
    d0 = down[reference_name]
    return {k: float(metrics.inclination_rms(d, d0, mask)) for k, d in down.items()
            if k != reference_name}


def av_misfit(down: np.ndarray, accel_down: np.ndarray, mask: np.ndarray | None = None
              ) -> float:
    """RMS angle (rad) between an estimate's down and the accelerometer vertical ``−f/|f|``:
    how much acceleration (and noise) the estimate rejected."""
    return float(metrics.inclination_rms(down, accel_down, mask))


def deck_channel_statistics(info: dict, gyro_bias: np.ndarray, accel_bias: np.ndarray,
                            time: np.ndarray) -> dict:
    """The closed double deck's channels as the flight shows them (no truth).

    ``heading_observable_fraction`` (share of samples whose last GNSS update had
    ``w > 1/2``), the final gyro (rad/s) and accelerometer (m/s²) bias estimates and
    their standard deviation over the last half of the flight (settling: a channel
    still moving shows a large spread), the alignment's χ²/n when it ran.
    """
    w = np.asarray(info.get("heading_weight"), float)
    half = time >= time[0] + 0.5 * (time[-1] - time[0])
    al = info.get("alignment")
    return {"heading_observable_fraction": float(np.mean(w > 0.5)) if w.size else None,
            "gyro_bias_final": gyro_bias[-1].tolist(),
            "gyro_bias_sd_last_half": np.std(gyro_bias[half], axis=0).tolist(),
            "accel_bias_final": accel_bias[-1].tolist(),
            "accel_bias_sd_last_half": np.std(accel_bias[half], axis=0).tolist(),
            "alignment_chi2": None if al is None else float(al.chi2)}
