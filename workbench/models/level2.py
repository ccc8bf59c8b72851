"""Level 2 in the time domain: INS-error estimators driven by GNSS differences.

Per horizontal axis the INS error obeys the design model
``ΔẊ = ΔV, ΔV̇ = Δa, Δȧ = ξ`` and GNSS gives ``Z1 = X_INS − X_SNS = ΔX − ζx`` and
``Z2 = V_INS − V_SNS = ΔV − ζv`` (white ζ with two-sided intensities ``R_x``,
``R_v``; a discrete σ at the GNSS rate f is ``R = σ²/f``).

Every estimator is written in innovation (feedback) form with the physical
estimates ``[ΔX̂, ΔV̂, Δâ]`` as its first three states, so a GNSS outage is the
same operation for all of them: the innovations are cut, auxiliary correction
states are frozen and ``[ΔX̂, ΔV̂, Δâ]`` coast on the model (``Δâ`` held).

* Kalman filters (full or reduced gain ``K``, 3 × 2)::

      x̂' = A x̂ + K (z − H x̂)

* The compensation cascade, with ``C_i(p) = p F_i(p) / (1 − F_i(p))`` the
  correction that closes an integrator into ``F_i``::

      ΔX̂' = ΔV̂ + C1(p) (Z1 − ΔX̂)         ⇒ ΔX̂ = F1 Z1 + (1 − F1) ΔV̂ / p
      ΔV̂' = Δâ + C2(p) (Z2 − ΔV̂)         ⇒ ΔV̂ = F2 Z2 + (1 − F2) Δâ / p
      Δâ  = C(p) (Z2 − ŵ),  ŵ' = Δâ        ⇒ Δâ = p F(p) Z2 = F(p)(a_INS − p V_SNS)

  The last line is the acceleration channel of the paper: because
  ``V_INS`` is the integral of ``a_INS``, ``a_INS − p V_SNS = p Z2`` exactly.

Discretisation: the bilinear (Tustin, trapezoidal) map at the GNSS rate in the
estimator's own coordinates, ``x[k+1] = Φ x[k] + Γ (z[k] + z[k+1])`` with
``Φ = (I − hA)⁻¹(I + hA)``, ``Γ = (I − hA)⁻¹ h B``, ``h = Δt/2``
(:func:`discretize`, :class:`DiscreteLevel2`): it keeps every estimator's astatism;
an outage coasts on the exact ``exp(A_coast Δt)``.  The discrete-time optimum at
the same rate is the discrete Kalman filter of the sampled model
(:func:`workbench.analysis.gnss_errors.discrete_kalman`, ``kf_discrete`` of ``compare``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg
import scipy.signal

from workbench.models import filters
from workbench.core.validate import choice, finite_array, positive

if TYPE_CHECKING:
    import control

    from workbench.scenario import Scenario

__all__ = [
    "CascadeSettings",
    "Level2Estimator",
    "kalman_estimator",
    "cascade_estimator",
    "DiscreteLevel2",
    "discretize",
    "run_estimator",
    "ERROR_MODEL_A",
    "ERROR_MODEL_H",
    "ENGINES",
]

#: Triple-integrator error model ΔẊ = ΔV, ΔV̇ = Δa, Δȧ = ξ (state [ΔX, ΔV, Δa]).
ERROR_MODEL_A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
#: Observation matrix of [Z1, Z2] = H [ΔX, ΔV, Δa] − [ζx, ζv].
ERROR_MODEL_H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class Level2Estimator:
    """A continuous-time level-2 estimator in innovation form.

    Attributes
    ----------
    name : str
        Estimator name (``kf_full``, ``kf_reduced``, ``mc``, ...).
    A : ndarray, shape (n, n)
        State matrix with GNSS (innovations closed).
    B : ndarray, shape (n, 2)
        Input matrix of ``[Z1, Z2]`` (m, m/s).
    A_coast : ndarray, shape (n, n)
        State matrix during an outage: ``[ΔX̂, ΔV̂, Δâ]`` follow the model with
        ``Δâ`` held, auxiliary states are frozen.
    C : ndarray, shape (3, n)
        ``[ΔX̂, ΔV̂, Δâ] = C x``.
    error_chain : tuple of (num, den), optional
        The error to the acceleration error's driver as a chain of blocks
        (:attr:`workbench.analysis.covariance.LinearEstimator.error_chain`), for
        the covariance analysis; the cascade has one.
    """

    name: str
    A: np.ndarray
    B: np.ndarray
    A_coast: np.ndarray
    C: np.ndarray
    error_chain: tuple | None = None

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    def system(self) -> control.StateSpace:
        """The estimator as a python-control system ``[Z1, Z2] → [ΔX̂, ΔV̂, Δâ]``."""
        import control

        return control.ss(self.A, self.B, self.C, np.zeros((3, 2)))


def _coast_matrix(n: int) -> np.ndarray:
    Ac = np.zeros((n, n))
    Ac[:3, :3] = ERROR_MODEL_A
    return Ac


def kalman_estimator(K, name: str = "kf") -> Level2Estimator:
    """Kalman-type estimator ``x̂' = A x̂ + K (z − H x̂)`` with a constant gain.

    Parameters
    ----------
    K : array_like, shape (3, 2)
        Gain on the innovations of ``[Z1, Z2]`` (full steady-state gain, or the
        reduced structure ``[[K1, 0], [0, K2], [K3, 0]]``).
    """
    K = finite_array("K", K, ndim=2)
    if K.shape != (3, 2):
        raise ValueError(f"K must have shape (3, 2), got {K.shape}")
    A = ERROR_MODEL_A - K @ ERROR_MODEL_H
    return Level2Estimator(name, A, K.copy(), _coast_matrix(3), np.eye(3))


def _correction_ss(name: str, T: float):
    """Minimal state-space realisation of ``C(p) = p F / (1 − F)`` (strictly proper).

    ``C = p·N / (D − N)``; the factor ``p`` cancels against the zero of
    ``D − N`` at ``p = 0`` (every filter has astatism ≥ 1).
    """
    num, den = filters.coefficients(name, T)
    comp = np.polysub(den, num)
    comp = np.trim_zeros(comp, "f")
    if abs(comp[-1]) > 0:
        raise ValueError(f"filter {name!r} has no astatism; C(p) = pF/(1-F) is improper")
    cden = comp[:-1]  # (D - N)/p
    cnum = np.asarray(num, dtype=float)
    if len(cnum) >= len(cden):
        raise ValueError(f"C(p) of filter {name!r} is not strictly proper")
    A, B, C, D = scipy.signal.tf2ss(cnum, cden)
    return A, B.reshape(-1), C.reshape(-1)


@dataclass(frozen=True)
class CascadeSettings:
    """Settings of the level-2 compensation cascade: one record for the analysis, the
    Monte Carlo, the replay and the export.

    Read from a scenario once (:meth:`from_scenario`, ``level2.T_accel``,
    ``level2.T_velocity``, ``level2.T_position``), validated here; the estimators take its
    values (``cascade_estimator(*settings.as_tuple())`` or ``**settings.filters``).

    Attributes
    ----------
    T : float
        Time constant (s) of the acceleration channel's filter F (``level2.T_accel``).
    T2 : float
        Time constant (s) of the velocity filter F2 (``level2.T_velocity``).
    T1 : float
        Time constant (s) of the coordinate filter F1 (``level2.T_position``).
    accel_filter, velocity_filter, position_filter : str
        The filters' names (paper: ``paper3`` in the acceleration channel, 2nd-order
        Butterworth F2 and F1).
    """

    T: float
    T2: float
    T1: float
    accel_filter: str = "paper3"
    velocity_filter: str = "butter2"
    position_filter: str = "butter2"

    def __post_init__(self):
        for key, name in (("T", "T_accel"), ("T2", "T_velocity"), ("T1", "T_position")):
            object.__setattr__(self, key, positive(f"level2.{name}", getattr(self, key)))
        for key in ("accel_filter", "velocity_filter", "position_filter"):
            choice(key, getattr(self, key), filters.names())

    @classmethod
    def from_scenario(cls, scenario: "Scenario") -> "CascadeSettings":
        """The scenario's cascade (``level2.T_accel``, ``T_velocity``, ``T_position``)."""
        l2 = scenario.level2
        return cls(float(l2.T_accel), float(l2.T_velocity), float(l2.T_position))

    def as_tuple(self) -> tuple[float, float, float]:
        """``(T, T2, T1)`` in seconds."""
        return (self.T, self.T2, self.T1)

    @property
    def time_constants(self) -> dict[str, float]:
        """``{"T": T, "T2": T2, "T1": T1}`` (s), as the tuning reports them."""
        return {"T": self.T, "T2": self.T2, "T1": self.T1}

    @property
    def filters(self) -> dict[str, str]:
        """The filters' names as keywords of :func:`cascade_estimator`."""
        return {"accel_filter": self.accel_filter, "velocity_filter": self.velocity_filter,
                "position_filter": self.position_filter}


def cascade_estimator(T_accel: float, T_velocity: float, T_position: float,
                      accel_filter: str = "paper3", velocity_filter: str = "butter2",
                      position_filter: str = "butter2", name: str = "mc") -> Level2Estimator:
    """The paper's compensation cascade in innovation form (see the module docstring).

    State: ``[ΔX̂, ΔV̂, ŵ, x_C (accel), x_C2 (velocity), x_C1 (position)]`` where ŵ is the
    acceleration channel's own velocity-error integral and ``Δâ = c_C·x_C``.

    Parameters
    ----------
    T_accel, T_velocity, T_position : float
        Time constants (s) of F (acceleration channel), F2 and F1.
    """
    Ta = positive("T_accel", T_accel)
    Tv = positive("T_velocity", T_velocity)
    Tp = positive("T_position", T_position)
    Aa, Ba, Ca = _correction_ss(accel_filter, Ta)
    A2, B2, C2 = _correction_ss(velocity_filter, Tv)
    A1, B1, C1 = _correction_ss(position_filter, Tp)
    na, n2, n1 = len(Ba), len(B2), len(B1)
    # indices
    iX, iV, iW = 0, 1, 2
    sa = slice(3, 3 + na)
    s2 = slice(3 + na, 3 + na + n2)
    s1 = slice(3 + na + n2, 3 + na + n2 + n1)
    n = 3 + na + n2 + n1
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    # acceleration channel: e_a = Z2 − ŵ drives x_C; Δâ = Ca·x_C; ŵ' = Δâ
    A[sa, sa] = Aa
    A[sa, iW] = -Ba
    B[sa, 1] = Ba
    A[iW, sa] = Ca
    # velocity: ΔV̂' = Δâ + C2·x_C2, x_C2' = A2 x_C2 + B2 (Z2 − ΔV̂)
    A[iV, sa] = Ca
    A[iV, s2] = C2
    A[s2, s2] = A2
    A[s2, iV] = -B2
    B[s2, 1] = B2
    # position: ΔX̂' = ΔV̂ + C1·x_C1, x_C1' = A1 x_C1 + B1 (Z1 − ΔX̂)
    A[iX, iV] = 1.0
    A[iX, s1] = C1
    A[s1, s1] = A1
    A[s1, iX] = -B1
    B[s1, 0] = B1
    # coasting: ΔX̂' = ΔV̂, ΔV̂' = Δâ (held: x_C frozen), everything else frozen
    Ac = np.zeros((n, n))
    Ac[iX, iV] = 1.0
    Ac[iV, sa] = Ca
    C = np.zeros((3, n))
    C[0, iX] = 1.0
    C[1, iV] = 1.0
    C[2, sa] = Ca
    # the error to the acceleration error's driver, e_a = [(1−F)/p] ξ, e_v = [(1−F2)/p] e_a,
    # e_x = [(1−F1)/p] e_v (workbench.analysis.level2.cascade_error_chain)
    chain = tuple(filters.lag_over_p(f, T) for f, T in
                  ((accel_filter, Ta), (velocity_filter, Tv), (position_filter, Tp)))
    return Level2Estimator(name, A, B, Ac, C, chain)


@dataclass(frozen=True)
class DiscreteLevel2:
    """Bilinear (trapezoidal) discretisation of a :class:`Level2Estimator` at period ``dt``.

    ``x[k+1] = Φ x[k] + Γ (z[k] + z[k+1])`` with ``Φ = (I − hA)⁻¹(I + hA)``,
    ``Γ = (I − hA)⁻¹ h B``, ``h = dt/2``: the Tustin map in the estimator's own
    (physical) coordinates.  It maps ``s = 0`` to ``z = 1`` with its
    multiplicity, so the astatism of every estimator survives discretisation
    (a sampled polynomial error below the astatism order is tracked without
    steady-state error).  Coasting uses the exact ``Φ_coast = exp(A_coast dt)``.
    """

    name: str
    dt: float
    Phi: np.ndarray
    Gamma: np.ndarray
    Phi_coast: np.ndarray
    output: np.ndarray  # (3, n): [ΔX̂, ΔV̂, Δâ] = output @ state


def discretize(est: Level2Estimator, dt: float, coast_with_accel: bool = True) -> DiscreteLevel2:
    """Tustin discretisation at the GNSS period ``dt`` (s); see :class:`DiscreteLevel2`.

    With ``coast_with_accel=False`` an outage extrapolates ``ΔX̂`` with the held
    ``ΔV̂`` only (no accelerometer-error estimate: the uncalibrated INS).
    """
    dt = positive("dt", dt)
    n = est.n_states
    h = dt / 2
    M = np.eye(n) - h * est.A
    Phi = np.linalg.solve(M, np.eye(n) + h * est.A)
    Gamma = np.linalg.solve(M, h * est.B)
    A_coast = est.A_coast.copy()
    if not coast_with_accel:
        A_coast[1, :] = 0.0  # ΔV̂' = Δâ  →  ΔV̂' = 0
    Phi_c = scipy.linalg.expm(A_coast * dt)
    return DiscreteLevel2(est.name, dt, Phi, Gamma, Phi_c, est.C.copy())


#: Engines of :func:`run_estimator`.
ENGINES = ("fast", "loop")


def run_estimator(disc: DiscreteLevel2, z: np.ndarray, valid: np.ndarray | None = None,
                  x0: np.ndarray | None = None, engine: str = "fast") -> np.ndarray:
    """Run a discretised estimator over GNSS epochs, vectorised over leading axes.

    Parameters
    ----------
    disc : DiscreteLevel2
        The discretised estimator.
    z : ndarray, shape (..., m, 2)
        ``[Z1, Z2]`` at the GNSS epochs (m, m/s); ignored where not valid.
    valid : ndarray of bool, shape (m,) or (..., m), optional
        GNSS available at the epoch.  A step from epoch k to k+1 uses the
        measurements only if both are valid; otherwise the estimator coasts.
    x0 : ndarray, shape (..., n), optional
        State at epoch 0 (default zero).
    engine : {"fast", "loop"}
        ``fast``: the compiled per-run loop of
        :mod:`workbench.models.level2_fast`; ``loop``: a per-epoch Python
        loop vectorised over runs.  Same recursion (equal to 1e-9).

    Returns
    -------
    ndarray, shape (..., m, 3)
        ``[ΔX̂, ΔV̂, Δâ]`` at each epoch (index 0 is the initial state).
    """
    choice("engine", engine, ENGINES)
    z = np.asarray(z, dtype=float)
    if z.ndim < 2 or z.shape[-1] != 2:
        raise ValueError(f"z must have shape (..., m, 2), got {z.shape}")
    lead, m = z.shape[:-2], z.shape[-2]
    zz = z.reshape(-1, m, 2)
    if valid is None or bool(np.all(valid)):      # no outage: one cheap check, no copy
        if not bool(np.isfinite(zz).all()):
            raise ValueError("z contains non-finite values at epochs marked valid")
        valid = np.ones((zz.shape[0], m), dtype=bool)
    else:
        valid = np.broadcast_to(np.asarray(valid, dtype=bool), lead + (m,)).reshape(-1, m)
        if np.any(valid & ~np.all(np.isfinite(zz), axis=-1)):
            raise ValueError("z contains non-finite values at epochs marked valid")
        zz = np.where(valid[..., None], zz, 0.0)
    n = disc.Phi.shape[0]
    x = np.zeros((zz.shape[0], n)) if x0 is None else np.array(
        np.broadcast_to(x0, lead + (n,)), dtype=float).reshape(-1, n)
    step_ok = valid[:, :-1] & valid[:, 1:]
    if engine == "fast":
        from workbench.models import level2_fast
        return level2_fast.run(disc, zz, step_ok, x).reshape(lead + (m, 3))
    PhiT, GamT, PhicT = disc.Phi.T, disc.Gamma.T, disc.Phi_coast.T
    states = np.empty((zz.shape[0], m, n))
    states[:, 0] = x
    all_ok = bool(np.all(step_ok))
    zsum = zz[:, :-1] + zz[:, 1:]
    for k in range(m - 1):
        upd = x @ PhiT + zsum[:, k] @ GamT
        x = upd if all_ok else np.where(step_ok[:, k:k + 1], upd, x @ PhicT)
        states[:, k + 1] = x
    est = states @ disc.output.T
    return est.reshape(lead + (m, 3))


def design_model_discrete(dt: float, S_a: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact sampling of ΔẊ = ΔV, ΔV̇ = Δa, Δȧ = ξ (E[ξξ'] = S_a δ) at period ``dt``.

    Returns
    -------
    Phi, Q : ndarray, shape (3, 3)
        ``x[k+1] = Φ x[k] + w[k]``, ``Cov w = Q = S_a [[dt⁵/20, dt⁴/8, dt³/6],
        [dt⁴/8, dt³/3, dt²/2], [dt³/6, dt²/2, dt]]``.
    """
    dt = positive("dt", dt)
    S_a = positive("S_a", S_a)
    Phi = np.array([[1.0, dt, dt**2 / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    Q = S_a * np.array([[dt**5 / 20, dt**4 / 8, dt**3 / 6],
                        [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                        [dt**3 / 6, dt**2 / 2, dt]])
    return Phi, Q


def discrete_error_covariance(disc: DiscreteLevel2, S_a: float, R_x: float,
                              R_v: float) -> np.ndarray | None:
    """Exact steady-state error covariance of the *discretised* estimator.

    The truth is the exactly sampled design model (:func:`design_model_discrete`)
    and the GNSS noise is white with per-fix variances ``R_x/dt`` and ``R_v/dt``
    (``σ² = R f``).  The estimator state tracks ``M x`` for noise-free truth,
    with ``M Φ − Φ_e M = Γ H (I + Φ)`` (a Sylvester equation, unique because Φ_e
    is stable and Φ has its eigenvalues at 1); the deviation ``ε = s − M x``
    obeys

    .. math:: ε_{k+1} = Φ_e ε_k + (Γ H − M) w_k − Γ ζ_k − Γ ζ_{k+1},

    stationary with the noise ``ζ_k`` as an extra state, so its covariance is a
    discrete Lyapunov solution.  The estimation error is ``C ε + (C M − I) x``;
    it is bounded iff ``C M = I`` (exact tracking of the sampled polynomial
    truth, the discrete astatism).

    Returns
    -------
    ndarray, shape (3, 3) or None
        Covariance of ``[ΔX̂ − ΔX, ΔV̂ − ΔV, Δâ − Δa]``; None if unbounded.
    """
    dt = disc.dt
    Phi, Q = design_model_discrete(dt, S_a)
    Pe, G, C = disc.Phi, disc.Gamma, disc.output
    if np.max(np.abs(np.linalg.eigvals(Pe))) >= 1.0:
        return None
    H = ERROR_MODEL_H
    # M Φ − Pe M = G H (I + Φ)  →  solve_sylvester(A, B, Q): A X + X B = Q with A = −Pe, B = Φ
    M = scipy.linalg.solve_sylvester(-Pe, Phi, G @ H @ (np.eye(3) + Phi))
    if not np.allclose(C @ M, np.eye(3), atol=1e-6):  # Sylvester residual ~1e-7 for slow poles
        return None
    n = Pe.shape[0]
    A = np.zeros((n + 2, n + 2))
    A[:n, :n] = Pe
    A[:n, n:] = -G
    B = np.zeros((n + 2, 5))
    B[:n, :3] = G @ H - M
    B[:n, 3:] = -G
    B[n:, 3:] = np.eye(2)
    W = scipy.linalg.block_diag(Q, np.diag([R_x / dt, R_v / dt]))
    P = scipy.linalg.solve_discrete_lyapunov(A, B @ W @ B.T)
    return C @ P[:n, :n] @ C.T
