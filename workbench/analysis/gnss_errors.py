"""Coloured (Gauss–Markov) GNSS errors in level 2: truth, augmented KF, discrete covariance.

Error model of the receiver (per horizontal axis), as simulated by
:mod:`workbench.simulation.gnss`::

    X_SNS = X + ζx + g_x,     V_SNS = V + ζv + g_v
    ġ_x = −g_x/τ_x + w_x,     ġ_v = −g_v/τ_v + w_v,    E[w w'] = 2σ²/τ · δ

``ζx``, ``ζv`` are white with two-sided intensities ``R_x = σ_x²/f`` (m²·s) and
``R_v = σ_v²/f`` (m²/s) (a per-fix σ at the GNSS rate f); ``g`` are first-order
Gauss–Markov processes of stationary standard deviation σ and correlation time
τ, so the drive intensity is ``2σ²/τ``.  The measured differences are

    Z1 = X_INS − X_SNS = ΔX − ζx − g_x,      Z2 = ΔV − ζv − g_v.

The truth of the covariance analysis (:func:`level2_truth`) augments the INS
error chain ``[ΔX, ΔV, Δa]`` with the active GM states; the optimal comparator
(:func:`augmented_kalman`) is the steady-state KF of that augmented model, and
the KF that ignores the GM states (the paper's model) is the mismatched design
``kf_unaugmented``.  Any estimator with inputs ``[Z1, Z2]`` is analysed against
the same truth by :func:`level2_rms` (continuous) or :func:`discrete_covariance`
(exact, as the Tustin-discretised filter runs at the GNSS rate).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np
import scipy.linalg

from workbench.analysis import riccati
from workbench.analysis.covariance import (
    ErrorBudget,
    LinearEstimator,
    error_budget,
    estimator_from_gain,
)
from workbench.models.errormodels import TruthModel
from workbench.scenario import Scenario, as_scenario
from workbench.core.validate import nonnegative, positive

__all__ = [
    "GnssErrors",
    "gnss_errors",
    "compute_gnss_errors",
    "level2_truth",
    "augmented_matrices",
    "augmented_kalman",
    "kf_unaugmented",
    "Level2Rms",
    "level2_rms",
    "as_linear",
    "augmented_time_estimator",
    "discrete_covariance",
    "sampled_model",
    "DiscreteKalman",
    "discrete_kalman",
    "Tustin",
    "tustin",
    "SOURCES",
]

#: Noise sources of the level-2 truth (the GM ones only when their σ > 0).
SOURCES = ("accel_error", "gnss_pos_noise", "gnss_vel_noise", "gnss_pos_gm", "gnss_vel_gm")


@dataclass(frozen=True)
class GnssErrors:
    """GNSS error statistics of one horizontal axis plus the INS drive, SI.

    Attributes
    ----------
    S_a : float
        Intensity of the INS acceleration-error drive ξ, m²/s⁵.
    R_x, R_v : float
        White position / velocity intensities, m²·s and m²/s (``σ²/f``).
    rate : float
        GNSS rate f, Hz.
    sigma_gx, tau_gx : float
        Stationary σ (m) and correlation time (s) of the GM position error.
    sigma_gv, tau_gv : float
        The same for the GM velocity error (m/s, s).
    """

    S_a: float
    R_x: float
    R_v: float
    rate: float = 5.0
    sigma_gx: float = 0.0
    tau_gx: float = 60.0
    sigma_gv: float = 0.0
    tau_gv: float = 60.0

    def __post_init__(self):
        positive("S_a", self.S_a)
        positive("R_x (white GNSS position noise)", self.R_x)
        positive("R_v (white GNSS velocity noise)", self.R_v)
        positive("gnss.rate_hz", self.rate)
        nonnegative("gnss.gm_position_sigma_m", self.sigma_gx)
        nonnegative("gnss.gm_velocity_sigma_mps", self.sigma_gv)
        positive("gnss.gm_position_tau_s", self.tau_gx)
        positive("gnss.gm_velocity_tau_s", self.tau_gv)

    @property
    def gm(self) -> tuple[tuple[int, float, float], ...]:
        """Active GM states as ``(measurement row, σ, τ)``: row 0 position, row 1 velocity."""
        out = []
        if self.sigma_gx > 0:
            out.append((0, self.sigma_gx, self.tau_gx))
        if self.sigma_gv > 0:
            out.append((1, self.sigma_gv, self.tau_gv))
        return tuple(out)

    @property
    def coloured(self) -> bool:
        return bool(self.gm)

    def scaled(self, **factors: float) -> "GnssErrors":
        """A copy with fields multiplied by factors (``S_a=3.0, tau_gx=0.1``)."""
        d = asdict(self)
        for k, f in factors.items():
            d[k] = d[k] * f
        return GnssErrors(**d)

    def to_dict(self) -> dict:
        return asdict(self)


def gnss_errors(scenario: Scenario | Mapping) -> GnssErrors:
    """The level-2 error statistics of a scenario, computed once per Scenario.

    A plain dict is validated into a :class:`~workbench.scenario.Scenario` first; a
    the value of :func:`compute_gnss_errors` is kept in the Scenario
    (:meth:`~workbench.scenario.Scenario.cached`), so it is computed once per scenario.
    """
    return as_scenario(scenario).cached("gnss_errors", compute_gnss_errors)


def compute_gnss_errors(scenario: Scenario) -> GnssErrors:
    """The level-2 error statistics of a scenario (conversions to SI intensities).

    ``R_x = σ_x²/f``, ``R_v = σ_v²/f`` from ``gnss.position_sigma_m`` and
    ``gnss.velocity_sigma_mps``; the GM σ and τ from ``gnss.gm_position_*`` and
    ``gnss.gm_velocity_*`` (σ = 0 switches a GM part off); ``S_a`` is
    ``level2.accel_error_psd``.  Raises ``ValueError`` naming the key and the value.
    Use :func:`gnss_errors` (cached); this function computes afresh.
    """
    g, l2 = scenario.gnss, scenario.level2
    f = positive("gnss.rate_hz", g.rate_hz)
    sx = positive("gnss.position_sigma_m", g.position_sigma_m)
    sv = positive("gnss.velocity_sigma_mps", g.velocity_sigma_mps)
    return GnssErrors(
        S_a=positive("level2.accel_error_psd", l2.accel_error_psd),
        R_x=sx**2 / f, R_v=sv**2 / f, rate=f,
        sigma_gx=nonnegative("gnss.gm_position_sigma_m", g.gm_position_sigma_m),
        tau_gx=positive("gnss.gm_position_tau_s", g.gm_position_tau_s),
        sigma_gv=nonnegative("gnss.gm_velocity_sigma_mps", g.gm_velocity_sigma_mps),
        tau_gv=positive("gnss.gm_velocity_tau_s", g.gm_velocity_tau_s),
    )


def augmented_matrices(e: GnssErrors):
    """Augmented model ``[ΔX, ΔV, Δa, g...]`` (one GM state per active part).

    Returns
    -------
    A (n, n), G (n, q), Q (q, q), H (2, n), R (2, 2) : ndarray
        ``ẋ = A x + G w``, ``[Z1, Z2] = H x − ζ`` with ``E[w w'] = Q δ`` (w = [ξ, w_g...])
        and ``E[ζ ζ'] = R δ``.
    """
    gm = e.gm
    n = 3 + len(gm)
    A = np.zeros((n, n))
    A[0, 1] = A[1, 2] = 1.0
    G = np.zeros((n, 1 + len(gm)))
    G[2, 0] = 1.0
    q = [e.S_a]
    H = np.zeros((2, n))
    H[0, 0] = H[1, 1] = 1.0
    for i, (row, sig, tau) in enumerate(gm):
        A[3 + i, 3 + i] = -1.0 / tau
        G[3 + i, 1 + i] = 1.0
        q.append(2.0 * sig**2 / tau)
        H[row, 3 + i] = -1.0          # Z = ΔX − ζ − g
    return A, G, np.diag(q), H, np.diag([e.R_x, e.R_v])


def level2_truth(e: GnssErrors) -> TruthModel:
    """Truth model of level 2 with the GM GNSS errors as extra states.

    Estimated quantities ``ΔX, ΔV, Δa``; sources ``accel_error`` (S_a),
    ``gnss_pos_noise`` (R_x), ``gnss_vel_noise`` (R_v) and, when on,
    ``gnss_pos_gm`` / ``gnss_vel_gm`` (2σ²/τ).  With no GM part it equals
    :func:`workbench.models.errormodels.level2_truth`.
    """
    A, G, Q, H, R = augmented_matrices(e)
    n = A.shape[0]
    sources = {
        "accel_error": (G[:, 0], np.zeros(2), float(Q[0, 0])),
        "gnss_pos_noise": (np.zeros(n), np.array([-1.0, 0.0]), e.R_x),
        "gnss_vel_noise": (np.zeros(n), np.array([0.0, -1.0]), e.R_v),
    }
    for i, (row, _, _) in enumerate(e.gm):
        sources["gnss_pos_gm" if row == 0 else "gnss_vel_gm"] = (G[:, 1 + i], np.zeros(2),
                                                                 float(Q[1 + i, 1 + i]))
    E = np.zeros((3, n))
    E[:, :3] = np.eye(3)
    return TruthModel(A=A, C=H, E=E, sources=sources, outputs=("x", "v", "a"),
                      inputs=("Z1", "Z2"))


def augmented_kalman(e: GnssErrors) -> tuple[riccati.KalmanSolution, LinearEstimator]:
    """Steady-state KF of the augmented model and its ``[Z1, Z2] → [ΔX̂, ΔV̂, Δâ]`` estimator.

    Raises
    ------
    ValueError
        If the augmented model is not detectable/stabilisable (message from
        :func:`workbench.analysis.riccati.steady_state_kalman`).
    """
    A, G, Q, H, R = augmented_matrices(e)
    try:
        sol = riccati.steady_state_kalman(A, G, Q, H, R)
    except ValueError as exc:
        raise ValueError(f"the augmented level-2 Kalman filter cannot be designed: {exc}") from None
    n = A.shape[0]
    C = np.zeros((3, n))
    C[:, :3] = np.eye(3)
    return sol, LinearEstimator(A - sol.K @ H, sol.K, C, np.zeros((3, 2)), name="kf_full")


def kf_unaugmented(e: GnssErrors) -> tuple[riccati.KalmanSolution, LinearEstimator]:
    """The KF designed on the white model only (the GM errors ignored): gains and estimator."""
    sol = riccati.level2_kalman(e.S_a, e.R_x, e.R_v)
    A = np.diag([1.0, 1.0], k=1)
    H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return sol, estimator_from_gain(A, sol.K, H, name="kf_unaugmented")


def _rms(v: float) -> float | None:
    return float(math.sqrt(max(v, 0.0))) if np.isfinite(v) else None


@dataclass(frozen=True)
class Level2Rms:
    """Analytic steady-state RMS errors of one level-2 estimator against one truth (SI).

    Attributes
    ----------
    rms_x_m, rms_v_mps, rms_a_mps2 : float or None
        Total RMS (None if unbounded).
    contrib : dict
        source → {"x_m", "v_mps", "a_mps2"} RMS of that source alone.
    gnss_noise : dict
        {"x_m", "v_mps"}: RMS of all GNSS sources together (white and GM).
    cost_J : float or None
        ``var_x/P*_xx + var_v/P*_vv`` with ``P*`` of the optimal filter for the truth.
    """

    rms_x_m: float | None
    rms_v_mps: float | None
    rms_a_mps2: float | None
    contrib: dict
    gnss_noise: dict
    cost_J: float | None

    def to_dict(self) -> dict:
        return asdict(self)


def _kalman_type_budget(truth: TruthModel, est: LinearEstimator):
    """Error covariances per source for an estimator that tracks the INS chain exactly.

    If ``A_e M₀ + B_e C − M₀ A`` vanishes on the chain columns, with
    ``M₀ = [[I₃, 0], [0, 0]]`` (every Kalman-type filter whose first three
    states are ``[ΔX̂, ΔV̂, Δâ]``), ``ε = ξ − M₀ x`` obeys
    ``ε̇ = A_e ε + B_e H_g g + (B_e D_i − M₀ G_i) w_i`` with the stable GM states
    ``g``, and the error is ``C_e ε``: one continuous Lyapunov equation per source,
    with no Sylvester solve (whose accuracy degrades as a filter pole nears 0).
    Returns None when the condition does not hold or ``est`` is unstable.
    """
    Ae, Be, Ce, De = est.A, est.B, est.C, est.D
    n_e, n_t = Ae.shape[0], truth.A.shape[0]
    if n_e < 3 or np.any(De) or not est.stable:
        return None
    M0 = np.zeros((n_e, n_t))
    M0[:3, :3] = np.eye(3)
    N = Ae @ M0 + Be @ truth.C - M0 @ truth.A
    scale = 1.0 + np.linalg.norm(Ae) + np.linalg.norm(Be)
    if np.linalg.norm(N[:, :3]) > 1e-10 * scale or not np.allclose(Ce @ M0, truth.E, atol=1e-12):
        return None
    ng = n_t - 3
    Az = np.block([[Ae, N[:, 3:]], [np.zeros((ng, n_e)), truth.A[3:, 3:]]])
    Cz = np.hstack([Ce, np.zeros((Ce.shape[0], ng))])
    out = {}
    for name, (G, D, S) in truth.sources.items():
        G, D = np.asarray(G, float), np.asarray(D, float)
        Bz = np.concatenate([Be @ D - M0 @ G, G[3:]])[:, None]
        X = scipy.linalg.solve_continuous_lyapunov(Az, -S * (Bz @ Bz.T))
        c = Cz @ X @ Cz.T
        out[name] = 0.5 * (c + c.T)
    return out


def level2_rms(est: LinearEstimator, truth: TruthModel, P_star: np.ndarray) -> Level2Rms:
    """Error budget of ``est`` against ``truth``, as RMS.

    Kalman-type estimators by :func:`_kalman_type_budget`, any other by
    :func:`workbench.analysis.covariance.error_budget`.
    """
    kt = _kalman_type_budget(truth, est)
    b = error_budget(truth, est) if kt is None else ErrorBudget(kt, sum(kt.values()),
                                                                truth.outputs)
    keys = {"x": "x_m", "v": "v_mps", "a": "a_mps2"}
    contrib = {s: {u: _rms(b.variance(o, s)) for o, u in keys.items()} for s in b.contributions}
    gn = [s for s in b.contributions if s.startswith("gnss")]
    gnss = {u: _rms(sum(b.variance(o, s) for s in gn)) for o, u in keys.items() if o != "a"}
    J = b.variance("x") / P_star[0, 0] + b.variance("v") / P_star[1, 1]
    return Level2Rms(_rms(b.variance("x")), _rms(b.variance("v")), _rms(b.variance("a")),
                     contrib, gnss, float(J) if np.isfinite(J) else None)


def as_linear(est) -> LinearEstimator:
    """A time-domain :class:`~workbench.models.level2.Level2Estimator` as a LinearEstimator.

    The innovation form ``x' = A x + B z``, ``[ΔX̂, ΔV̂, Δâ] = C x`` is already a
    state-space estimator with no feed-through.
    """
    return LinearEstimator(np.asarray(est.A, float), np.asarray(est.B, float),
                           np.asarray(est.C, float), np.zeros((3, 2)), name=est.name,
                           error_chain=getattr(est, "error_chain", None))


def augmented_time_estimator(e: GnssErrors, name: str = "kf_full"):
    """The augmented KF as a time-domain ``Level2Estimator`` (innovation form).

    States ``[ΔX̂, ΔV̂, Δâ, ĝ...]``; during an outage ``[ΔX̂, ΔV̂, Δâ]`` coast on
    the model (``Δâ`` held) and each ``ĝ`` decays as ``ĝ' = −ĝ/τ`` (its prediction).
    """
    from workbench.models.level2 import ERROR_MODEL_A, Level2Estimator

    sol, lin = augmented_kalman(e)
    A, _, _, _, _ = augmented_matrices(e)
    Ac = np.zeros_like(A)
    Ac[:3, :3] = ERROR_MODEL_A
    for i in range(3, A.shape[0]):
        Ac[i, i] = A[i, i]
    return Level2Estimator(name, lin.A, lin.B, Ac, lin.C)


def _sampled_chain(dt: float, S_a: float):
    Phi = np.array([[1.0, dt, dt**2 / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    Q = S_a * np.array([[dt**5 / 20, dt**4 / 8, dt**3 / 6],
                        [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                        [dt**3 / 6, dt**2 / 2, dt]])
    return Phi, Q


@dataclass(frozen=True)
class Tustin:
    """``s_{k+1} = Φ s_k + Γ (z_k + z_{k+1})``, ``q̂_k = output · s_k`` at period ``dt`` (s).

    The same recursion as :class:`workbench.models.level2.DiscreteLevel2`
    with GNSS at every epoch (no coasting matrix).
    """

    dt: float
    Phi: np.ndarray
    Gamma: np.ndarray
    output: np.ndarray


def tustin(A, B, C, dt: float) -> Tustin:
    """Bilinear map ``Φ = (I − hA)⁻¹(I + hA)``, ``Γ = (I − hA)⁻¹ h B``, ``h = dt/2``."""
    A = np.asarray(A, float)
    h = positive("dt", dt) / 2
    M = np.eye(A.shape[0]) - h * A
    return Tustin(float(dt), np.linalg.solve(M, np.eye(A.shape[0]) + h * A),
                  np.linalg.solve(M, h * np.asarray(B, float)), np.asarray(C, float))


def _tracking_matrix(Pe: np.ndarray, Phi: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``M`` with ``M Φ − Φ_e M = rhs``.

    Estimators whose first three states are the physical estimates and whose
    other states stay at zero on noise-free polynomial truth (every Kalman-type
    filter: the Tustin map of the nilpotent chain is its exact sampling) have
    ``M = [I; 0]`` exactly; that candidate is used when it satisfies the
    equation, because the Sylvester solver loses accuracy as ~1/δ³ when a filter
    pole ``1 − δ`` approaches the triple eigenvalue 1 of Φ.
    """
    n = Pe.shape[0]
    M0 = np.zeros((n, 3))
    M0[:3, :3] = np.eye(3)
    res = M0 @ Phi - Pe @ M0 - rhs
    if np.linalg.norm(res) <= 1e-12 * (1.0 + np.linalg.norm(Pe) + np.linalg.norm(rhs)):
        return M0
    return scipy.linalg.solve_sylvester(-Pe, Phi, rhs)


def joint_matrices(disc, e: GnssErrors) -> dict | None:
    """The stable joint recursion ``s_{k+1} = A s_k + B v_k`` of :func:`discrete_covariance`.

    ``s = [ε, g, ζ_k]``, ``v = [w, u, ζ_{k+1}]`` with ``Cov v = W``.  Returns a dict
    with ``A``, ``B``, ``W``, ``n`` (estimator order), ``M`` (tracking matrix),
    ``Phi`` (sampled chain), ``Qx``, ``phi`` (GM factors); None if the filter is
    unstable or does not track the sampled polynomial truth (``C M ≠ I``).
    """
    dt = disc.dt
    Phi, Qx = _sampled_chain(dt, e.S_a)
    Pe, Gm, C = disc.Phi, disc.Gamma, disc.output
    if np.max(np.abs(np.linalg.eigvals(Pe))) >= 1.0:
        return None
    H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    M = _tracking_matrix(Pe, Phi, Gm @ H @ (np.eye(3) + Phi))
    if not np.allclose(C @ M, np.eye(3), atol=1e-4):
        return None
    gm = e.gm
    ng, n = len(gm), Pe.shape[0]
    phi = np.array([math.exp(-dt / tau) for _, _, tau in gm])
    Hg = np.zeros((2, ng))
    for i, (row, _, _) in enumerate(gm):
        Hg[row, i] = -1.0
    N = n + ng + 2
    A = np.zeros((N, N))
    A[:n, :n] = Pe
    A[:n, n:n + ng] = Gm @ Hg @ np.diag(1.0 + phi)
    A[:n, n + ng:] = -Gm
    A[n:n + ng, n:n + ng] = np.diag(phi)
    # inputs: w (3), u (ng), ζ_{k+1} (2)
    B = np.zeros((N, 3 + ng + 2))
    B[:n, :3] = Gm @ H - M
    B[:n, 3:3 + ng] = Gm @ Hg
    B[:n, 3 + ng:] = -Gm
    B[n:n + ng, 3:3 + ng] = np.eye(ng)
    B[n + ng:, 3 + ng:] = np.eye(2)
    gm_var = [s**2 * (1 - p**2) for (_, s, _), p in zip(gm, phi, strict=True)]
    W = scipy.linalg.block_diag(Qx, np.diag(gm_var),
                                np.diag([e.R_x / dt, e.R_v / dt]))
    return {"A": A, "B": B, "W": W, "n": n, "M": M, "Phi": Phi, "Qx": Qx, "phi": phi,
            "ng": ng}


def discrete_covariance(disc, e: GnssErrors) -> np.ndarray | None:
    """Exact steady-state error covariance of a discretised estimator at the GNSS rate.

    Truth sampled exactly at period ``dt = disc.dt``: the INS chain
    ``x_{k+1} = Φ x_k + w_k`` (``Cov w = S_a Q₀(dt)``), each GM part
    ``g_{k+1} = φ g_k + u_k`` (``φ = e^{−dt/τ}``, ``Var u = σ²(1 − φ²)``) and the
    white per-fix noise ``ζ_k`` of variances ``R_x/dt``, ``R_v/dt``;
    ``z_k = H x_k + H_g g_k − ζ_k`` with ``H_g = −1`` on the GM's row.  The
    filter ``s_{k+1} = Φ_e s_k + Γ (z_k + z_{k+1})`` tracks ``M x`` with
    ``M Φ − Φ_e M = Γ H (I + Φ)``; ``ε = s − M x`` and the stored ``g_k``,
    ``ζ_k`` form a stable linear system

    .. math::

        ε_{k+1} = Φ_e ε_k + Γ H_g (I + φ) g_k − Γ ζ_k + (Γ H − M) w_k + Γ H_g u_k − Γ ζ_{k+1},

    whose covariance solves a discrete Lyapunov equation.  The error of
    ``[ΔX̂, ΔV̂, Δâ]`` is ``C ε`` when ``C M = I`` (discrete astatism), otherwise
    unbounded.  With no GM part this is
    :func:`workbench.models.level2.discrete_error_covariance`.

    Returns
    -------
    ndarray (3, 3) or None
        Error covariance (m², m²/s², m²/s⁴ on the diagonal); None if unbounded or unstable.
    """
    j = joint_matrices(disc, e)
    if j is None:
        return None
    A, B, W, n = j["A"], j["B"], j["W"], j["n"]
    C = disc.output
    P = scipy.linalg.solve_discrete_lyapunov(A, B @ W @ B.T)
    out = C @ P[:n, :n] @ C.T
    return 0.5 * (out + out.T)


def sampled_model(e: GnssErrors, dt: float | None = None) -> dict:
    """The augmented truth sampled exactly at period ``dt`` (default the GNSS period).

    ``x_{k+1} = F x_k + w_k``, ``z_k = H x_k − ζ_k`` with ``x = [ΔX, ΔV, Δa, g...]``,
    ``Cov w = Q`` (the chain's ``S_a Q₀(dt)`` and, per GM part, ``σ²(1 − φ²)``,
    ``φ = e^{−dt/τ}``) and ``Cov ζ = R = diag(R_x/dt, R_v/dt)`` (the per-fix
    variances of the two-sided intensities).  The same sampling as
    :func:`discrete_covariance`.

    Returns
    -------
    dict
        ``F`` (n, n), ``Q`` (n, n), ``H`` (2, n), ``R`` (2, 2), ``dt`` (s) and
        ``blocks``: source name → index array of its entries of ``w`` (``"Q"``) or
        of ``ζ`` (``"R"``), as ``(kind, indices)``.
    """
    dt = 1.0 / e.rate if dt is None else positive("dt", dt)
    Phi, Qx = _sampled_chain(dt, e.S_a)
    gm = e.gm
    ng = len(gm)
    phi = [math.exp(-dt / tau) for _, _, tau in gm]
    F = scipy.linalg.block_diag(Phi, np.diag(phi)) if ng else Phi
    Q = scipy.linalg.block_diag(Qx, np.diag([s**2 * (1 - p**2) for (_, s, _), p
                                             in zip(gm, phi, strict=True)])) if ng else Qx
    H = np.zeros((2, 3 + ng))
    H[0, 0] = H[1, 1] = 1.0
    blocks = {"accel_error": ("Q", np.arange(3)), "gnss_pos_noise": ("R", np.array([0])),
              "gnss_vel_noise": ("R", np.array([1]))}
    for i, (row, _, _) in enumerate(gm):
        H[row, 3 + i] = -1.0
        blocks["gnss_pos_gm" if row == 0 else "gnss_vel_gm"] = ("Q", np.array([3 + i]))
    return {"F": F, "Q": Q, "H": H, "R": np.diag([e.R_x / dt, e.R_v / dt]), "dt": dt,
            "blocks": blocks}


@dataclass(frozen=True)
class DiscreteKalman:
    """Steady-state discrete-time KF of the sampled augmented model (SI).

    Attributes
    ----------
    dt : float
        Period (s), the GNSS period.
    K : ndarray (n, 2)
        Kalman gain, ``x̂_k = x̂_k⁻ + K (z_k − H x̂_k⁻)``, ``x̂_k⁻ = F x̂_{k−1}``.
    P_prior, P_post : ndarray (n, n)
        Error covariance before and after the update at a fix.
    contributions : dict
        Source → its part of ``P_post`` (n, n); they sum to ``P_post``.
    """

    dt: float
    K: np.ndarray
    P_prior: np.ndarray
    P_post: np.ndarray
    contributions: dict

    @property
    def P(self) -> np.ndarray:
        """Error covariance of ``[ΔX̂, ΔV̂, Δâ]`` after the update (m², m²/s², m²/s⁴)."""
        return self.P_post[:3, :3]


def discrete_kalman(e: GnssErrors) -> DiscreteKalman:
    """The optimum of every linear filter that runs at the GNSS rate: the discrete KF.

    ``P⁻`` solves the discrete algebraic Riccati equation
    ``P⁻ = F (P⁻ − P⁻Hᵀ(H P⁻ Hᵀ + R)⁻¹ H P⁻) Fᵀ + Q`` of :func:`sampled_model`
    (``scipy.linalg.solve_discrete_are``); ``K = P⁻Hᵀ(H P⁻ Hᵀ + R)⁻¹`` and
    ``P⁺ = (I − K H) P⁻``.  The a-posteriori estimate uses every fix up to and
    including the current one, as the Tustin-discretised filters do, so no
    filter fed by the same fixes has a smaller error covariance at the fixes
    (``P_filter − P⁺ ⪰ 0``).  The error ``ε_k = (I − KH) F ε_{k−1} + (I − KH) w + K ζ_k``
    splits by source into discrete Lyapunov equations (``contributions``).
    """
    m = sampled_model(e)
    F, Q, H, R = m["F"], m["Q"], m["H"], m["R"]
    Pm = scipy.linalg.solve_discrete_are(F.T, H.T, Q, R)
    Pm = 0.5 * (Pm + Pm.T)
    K = np.linalg.solve(H @ Pm @ H.T + R, H @ Pm).T
    n = F.shape[0]
    IKH = np.eye(n) - K @ H
    Acl = IKH @ F
    contrib = {}
    for src, (kind, idx) in m["blocks"].items():
        if kind == "Q":
            Wq = np.zeros_like(Q)
            Wq[np.ix_(idx, idx)] = Q[np.ix_(idx, idx)]
            drive = IKH @ Wq @ IKH.T
        else:
            Wr = np.zeros_like(R)
            Wr[np.ix_(idx, idx)] = R[np.ix_(idx, idx)]
            drive = K @ Wr @ K.T
        Pc = scipy.linalg.solve_discrete_lyapunov(Acl, drive)
        contrib[src] = 0.5 * (Pc + Pc.T)
    Pp = IKH @ Pm
    return DiscreteKalman(m["dt"], K, Pm, 0.5 * (Pp + Pp.T), contrib)
