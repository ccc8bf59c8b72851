"""Steady-state continuous Kalman filters of both levels, and the paper's reduced gains.

For ``ẋ = A x + G w``, ``z = H x + v`` with ``E[w w'] = Q δ``, ``E[v v'] = R δ``
the steady-state error covariance ``P`` solves the filter Riccati equation

.. math::

    A P + P A^T - P H^T R^{-1} H P + G Q G^T = 0,\\qquad K = P H^T R^{-1},

solved here by :func:`scipy.linalg.solve_continuous_are` (the dual of the
control problem: ``a = Aᵀ, b = Hᵀ``).  A stabilising solution exists iff
``(A, H)`` is detectable and ``(A, G Q^{1/2})`` stabilisable; both are checked
by the PBH rank test first, so an unsuitable model gives a ``ValueError`` that
names the failing property, never a ``LinAlgError``.

:func:`level1_kf_filter` writes the level-1 steady-state Kalman filter as the
compensation filter ``kf2`` for the noise it is given; nothing is designed at
import.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from workbench.models import errormodels, filters
from workbench.core.validate import finite_array, positive

__all__ = [
    "KalmanSolution",
    "steady_state_kalman",
    "level2_kalman",
    "level1_kalman",
    "level1_kf_coefficients",
    "level1_kf_filter",
    "reduced_gains_from_full",
    "reduced_characteristic_polynomial",
    "reduced_is_stable",
    "reduced_gain_matrix",
]


@dataclass(frozen=True)
class KalmanSolution:
    """Steady-state Kalman filter.

    Attributes
    ----------
    K : ndarray (n, m)
        Gain ``P Hᵀ R⁻¹``.
    P : ndarray (n, n)
        Steady-state error covariance (units of the states squared).
    poles : ndarray (n,), complex
        Eigenvalues of ``A − K H`` (1/s), sorted by real part.
    """

    K: np.ndarray
    P: np.ndarray
    poles: np.ndarray


def _unstable_eigs(A: np.ndarray) -> list[complex]:
    lam = np.linalg.eigvals(A)
    scale = 1.0 + np.linalg.norm(A, 2)
    out: list[complex] = []
    for x in lam:
        if x.real >= -1e-9 * scale and not any(abs(x - y) <= 1e-6 * scale for y in out):
            out.append(complex(x))
    return out


def _rank_deficient(M: np.ndarray, scale: float) -> bool:
    s = np.linalg.svd(M, compute_uv=False)
    return s.size < min(M.shape) or s[-1] <= 1e-10 * scale


def steady_state_kalman(A, G, Q, H, R) -> KalmanSolution:
    """Steady-state Kalman gain and covariance of a continuous LTI model.

    Parameters
    ----------
    A : array_like (n, n)
        System matrix, 1/s.
    G : array_like (n, q)
        Noise input matrix.
    Q : array_like (q, q)
        Process-noise intensity (two-sided PSD), symmetric positive semidefinite.
    H : array_like (m, n)
        Measurement matrix.
    R : array_like (m, m)
        Measurement-noise intensity, symmetric positive definite.

    Returns
    -------
    KalmanSolution
        ``P`` solving ``A P + P Aᵀ − P Hᵀ R⁻¹ H P + G Q Gᵀ = 0``, ``K = P Hᵀ R⁻¹``.

    Raises
    ------
    ValueError
        Non-finite or mis-shaped input, ``R`` not positive definite, ``Q`` not
        positive semidefinite, ``(A, H)`` not detectable or ``(A, G Q^½)`` not
        stabilisable.
    """
    A = finite_array("A", A, ndim=2)
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"A must be square, got shape {A.shape}")
    G = finite_array("G", G, ndim=2, shape_tail=None)
    H = finite_array("H", H, ndim=2)
    Q = finite_array("Q", np.atleast_2d(Q), ndim=2)
    R = finite_array("R", np.atleast_2d(R), ndim=2)
    if G.shape[0] != n or H.shape[1] != n:
        raise ValueError(f"G must have {n} rows and H {n} columns, got {G.shape}, {H.shape}")
    if Q.shape != (G.shape[1],) * 2 or R.shape != (H.shape[0],) * 2:
        raise ValueError(f"Q must be {G.shape[1]}x{G.shape[1]} and R {H.shape[0]}x{H.shape[0]}, "
                         f"got {Q.shape}, {R.shape}")
    if not np.allclose(R, R.T) or np.min(np.linalg.eigvalsh(0.5 * (R + R.T))) <= 0:
        raise ValueError(f"R must be symmetric positive definite, got {R.tolist()}")
    qe = np.linalg.eigvalsh(0.5 * (Q + Q.T))
    if not np.allclose(Q, Q.T) or np.min(qe) < -1e-12 * max(1.0, np.max(np.abs(qe))):
        raise ValueError(f"Q must be symmetric positive semidefinite, got {Q.tolist()}")
    Qs = G @ scipy.linalg.sqrtm(0.5 * (Q + Q.T)).real
    scale = 1.0 + np.linalg.norm(A, 2)
    for lam in _unstable_eigs(A):
        M = lam * np.eye(n) - A
        if _rank_deficient(np.vstack([M, H / (1e-300 + np.linalg.norm(H, 2)) * scale]), scale):
            raise ValueError(f"the model is not detectable: the mode at {lam.real:+.3g}"
                             f"{lam.imag:+.3g}j is not seen by the measurements H")
        Gn = Qs / (1e-300 + np.linalg.norm(Qs, 2)) * scale if np.any(Qs) else Qs
        if _rank_deficient(np.hstack([M, Gn]), scale):
            raise ValueError(f"the model is not stabilisable: the mode at {lam.real:+.3g}"
                             f"{lam.imag:+.3g}j is not driven by the process noise G Q G^T")
    # Measurement balancing: with D = diag(R_ii^-1/2), H' = D H and R' = D R D have a unit
    # diagonal; P is invariant and K = P H'^T R'^-1 D.  Without it, measurement intensities
    # 1e16 apart (e.g. R_x = 1e-4, R_v = 1e12) make R numerically singular for the solver.
    D = np.diag(1.0 / np.sqrt(np.diag(R)))
    Hs, Rs = D @ H, D @ R @ D
    what = f"Q = {np.diag(Q).tolist()}, R = {np.diag(R).tolist()}"
    try:
        P = scipy.linalg.solve_continuous_are(A.T, Hs.T, G @ Q @ G.T, 0.5 * (Rs + Rs.T))
    except (np.linalg.LinAlgError, ValueError) as exc:  # pragma: no cover - PBH guards this
        raise ValueError(f"the Riccati equation has no stabilising solution for {what}: "
                         f"{exc}") from None
    P = 0.5 * (P + P.T)
    K = P @ Hs.T @ np.linalg.solve(Rs, D)
    poles = np.linalg.eigvals(A - K @ H)
    if not np.all(np.isfinite(P)) or not np.all(np.isfinite(K)) or np.max(poles.real) >= 0:
        raise ValueError(f"the Riccati solution is not stabilising for {what} "
                         f"(noise ratios beyond double precision)")
    return KalmanSolution(K=K, P=P, poles=poles[np.argsort(poles.real, kind="stable")])


def level2_kalman(S_a: float, R_x: float, R_v: float | None = None) -> KalmanSolution:
    """Steady-state KF of the level-2 error model (:func:`errormodels.level2_matrices`).

    With position only the closed form is ``K = [2ω, 2ω², ω³]``,
    ``ω = (S_a/R_x)^{1/6}`` and
    ``P = R_x [[2ω, 2ω², ω³], [2ω², 3ω³, 2ω⁴], [ω³, 2ω⁴, 2ω⁵]]``.

    Parameters
    ----------
    S_a : float
        Intensity of the acceleration-error drive ξ, m²/s⁵.
    R_x : float
        GNSS position noise intensity, m²·s.
    R_v : float, optional
        GNSS velocity noise intensity, m²/s (omit for position only).
    """
    S_a = positive("S_a", S_a)
    R_x = positive("R_x", R_x)
    if R_v is not None:
        R_v = positive("R_v", R_v)
    return steady_state_kalman(*errormodels.level2_matrices(S_a, R_x, R_v))


def level1_kalman(noise: errormodels.Level1Noise) -> KalmanSolution:
    """Steady-state KF of the level-1 design model (states ``[θ, b]``, random-walk bias)."""
    A, G, Q, H, R = errormodels.level1_design_matrices(noise)
    return steady_state_kalman(A, G, Q, H, R)


def level1_kf_coefficients(noise: errormodels.Level1Noise) -> tuple[float, float]:
    """Coefficients ``(k1, k2)`` of the level-1 KF as a compensation filter.

    The steady-state filter ``θ̂' = ω_gyro − b̂ + l1 (θ_AV − θ̂)``,
    ``b̂' = l2 (θ_AV − θ̂)`` gives, with ``θ_GV = ω_gyro/p``,

    .. math::

        \\hat\\theta = \\theta_{GV} - F_{kf}(p)(\\theta_{GV} - \\theta_{AV}),\\qquad
        F_{kf}(p) = \\frac{k_1 p + k_2}{p^2 + k_1 p + k_2},\\quad k_1 = l_1,\\; k_2 = -l_2 ,

    (the bias gain ``l2`` is negative because the bias enters ``θ̇`` with a minus
    sign).  Closed form: ``k2 = √(S_b/S_av)``, ``k1 = √(S_g/S_av + 2 k2)``.
    ``1 − F_kf = p²/(p² + k1 p + k2)``: astatism of order 2.

    Returns
    -------
    k1 : float
        1/s.
    k2 : float
        1/s².
    """
    K = level1_kalman(noise).K
    return float(K[0, 0]), float(-K[1, 0])


# --- the paper's reduced filter -----------------------------------------

def reduced_gains_from_full(K: np.ndarray) -> dict[str, float]:
    """Variant (a) of the paper's reduced filter: entries of the full gain.

    The reduced filter ``ΔX̂' = ΔV̂ + K1(Z1 − ΔX̂)``, ``ΔV̂' = Δâ + K2(Z2 − ΔV̂)``,
    ``Δâ' = K3(Z1 − ΔX̂)`` keeps of the full 3×2 steady-state gain only
    ``K1 = K11``, ``K2 = K22``, ``K3 = K31`` (the paper: "coefficients of
    filtering, which can be obtained as constants from steady-state Riccati
    equations").  This is the variant the workbench calls *the paper's*.
    """
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 2):
        raise ValueError(f"the reduced gains need the 3x2 gain of both measurements, got {K.shape}")
    return {"K1": float(K[0, 0]), "K2": float(K[1, 1]), "K3": float(K[2, 0])}


def reduced_gain_matrix(K1: float, K2: float, K3: float) -> np.ndarray:
    """The reduced gain structure ``[[K1, 0], [0, K2], [K3, 0]]`` (3, 2)."""
    return np.array([[K1, 0.0], [0.0, K2], [K3, 0.0]], dtype=float)


def reduced_characteristic_polynomial(K1: float, K2: float, K3: float) -> np.ndarray:
    """``det(pI − A + K H) = p³ + (K1+K2)p² + K1K2·p + K3`` (descending coefficients)."""
    return np.array([1.0, K1 + K2, K1 * K2, K3])


def reduced_is_stable(K1: float, K2: float, K3: float) -> bool:
    """Routh–Hurwitz for the reduced filter: all coefficients > 0 and ``(K1+K2)K1K2 > K3``."""
    a2, a1, a0 = K1 + K2, K1 * K2, K3
    return bool(a2 > 0 and a1 > 0 and a0 > 0 and a2 * a1 > a0)


def level1_kf_filter(noise: errormodels.Level1Noise, name: str = "kf2") -> filters.FilterSpec:
    """The level-1 steady-state KF for ``noise`` as a compensation filter ``F(p)``.

    Parameters
    ----------
    noise : Level1Noise
        Noise intensities (two-sided PSDs) of the scenario in use.
    name : str
        Name of the returned spec (default ``"kf2"``).

    Returns
    -------
    FilterSpec
        Non-parametric (``T`` is ignored):
        ``F_kf(p) = (k1 p + k2)/(p² + k1 p + k2)`` with ``(k1, k2)`` from
        :func:`level1_kf_coefficients`, i.e. from the Riccati solution of the
        level-1 design model.
    """
    k1, k2 = level1_kf_coefficients(noise)
    return filters.FilterSpec(
        name=name,
        formula=f"(k1p+k2)/(p^2+k1p+k2), k1={k1:.4g}/s, k2={k2:.4g}/s^2",
        description="level-1 steady-state Kalman filter (angle + random-walk gyro bias, "
                    "the scenario's noise) written as a compensation filter",
        build=lambda T: ([k1, k2], [1.0, k1, k2]),
        parametric=False,
    )
