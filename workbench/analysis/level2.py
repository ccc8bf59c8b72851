"""Level-2 estimators as LTI systems: full KF, the paper's reduced KF, the compensation cascade.

All three take the GNSS/INS differences ``y = [Z1, Z2]`` (``Z1 = ΔX − ζx``,
``Z2 = ΔV − ζv``) and output ``q̂ = [ΔX̂, ΔV̂, Δâ]``; their errors are analysed
against :func:`workbench.models.errormodels.level2_truth` by
:func:`workbench.analysis.covariance.error_budget`.

The compensation cascade
---------------------------------------
::

    Δâ  = F(p)·(a_INS − p V_SNS)                       acceleration channel, filter (1)
    ΔV̂  = F2(p)·Z2 + [1 − F2(p)]·Δâ/p                  velocity channel, Butterworth F2
    ΔX̂  = F1(p)·Z1 + [1 − F1(p)]·ΔV̂/p                  coordinate channel, Butterworth F1

In error terms the acceleration channel's input is
``a_INS − p V_SNS = (a + Δa) − (a + p ζv) = Δa − p ζv = p Z2``, because
``V_INS = ∫a_INS`` gives ``a_INS − a = ΔV̇ = Δa`` and ``V_SNS = V + ζv``.  The
channel is therefore realised as the proper transfer function ``p·F(p)``
applied to ``Z2`` (the differentiation of the GNSS velocity happens inside it,
filtered by F, which has relative degree 2), and ``[1 − F_i]/p`` are proper
because ``1 − F_i`` has a zero at ``p = 0``.  Noise-free, the errors are

.. math::

    ΔV − ΔV̂ = (1-F_2)(1-F)\\,ΔV, \\qquad ΔX − ΔX̂ = (1-F_1)(1-F_2)(1-F)\\,ΔX

(astatism 1 + 1 + 2 = 4 in position with butter2 and filter (1)), and the GNSS
noises reach the estimates only through ``F1`` (ζx → ΔX̂), ``(1 − F1)G_v/p``
(ζv → ΔX̂) and ``G_v = 1 − (1 − F2)(1 − F)`` (ζv → ΔV̂).

The paper's reduced filter, two derivations
-------------------------------------------
Gain structure ``K = [[K1, 0], [0, K2], [K3, 0]]``:

(a) ``K1, K2, K3 = K11, K22, K31`` of the full steady-state gain
    (:func:`workbench.analysis.riccati.reduced_gains_from_full`);
(b) the three gains minimising the reduced filter's own steady-state error
    ``J = P_xx/P*_xx + P_vv/P*_vv`` (``P*`` the full KF's covariance, so ``J`` is
    dimensionless and ``J ≥ 2``), with ``P`` from the Lyapunov equation
    ``(A − KH)P + P(A − KH)ᵀ + G S_a Gᵀ + K R Kᵀ = 0`` and the search restricted
    to gains that make ``p³ + (K1+K2)p² + K1K2 p + K3`` Hurwitz
    (:func:`reduced_gains_optimal`).

The workbench calls (a) *the paper's*: the paper says its coefficients "can be
obtained as constants from steady-state Riccati equations", i.e. they are read
off the Riccati solution, not optimised for the reduced structure.  (b) is
reported beside it as the best the reduced structure can do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from workbench.analysis import riccati
from workbench.analysis.covariance import (
    ErrorBudget,
    LinearEstimator,
    controller_form,
    error_budget,
    estimator_from_gain,
    rms_or_none,
)
from workbench.models import errormodels, filters
from workbench.models.errormodels import Level2Noise
from workbench.core.validate import choice, positive

__all__ = [
    "ESTIMATORS",
    "cascade_estimator",
    "cascade_channel_tfs",
    "kf_full_estimator",
    "kf_reduced_estimator",
    "reduced_cost",
    "reduced_gains_optimal",
    "level2_estimator",
    "level2_error_rms",
    "Level2ErrorRMS",
    "normalised_cost",
    "RiccatiResult",
    "riccati_analysis",
]

#: Level-2 estimators known by name.
ESTIMATORS = ("kf_full", "kf_reduced", "kf_reduced_optimal", "mc")


def cascade_channel_tfs(T: float, T2: float, T1: float, acc_filter: str = "paper3",
                        vel_filter: str = "butter2", pos_filter: str = "butter2") -> dict:
    """The cascade's blocks as ``(num, den)`` pairs (descending powers of p).

    Keys: ``pF`` (Z2 → Δâ), ``F2`` (Z2 → ΔV̂ direct), ``W2 = (1 − F2)/p`` (Δâ → ΔV̂),
    ``F1`` (Z1 → ΔX̂ direct), ``W1 = (1 − F1)/p`` (ΔV̂ → ΔX̂).
    """
    T, T2, T1 = positive("T", T), positive("T2", T2), positive("T1", T1)
    n, d = filters.coefficients(acc_filter, T)
    if len(n) >= len(d):
        raise ValueError(f"the acceleration filter {acc_filter!r} must be strictly proper "
                         "so that p*F(p) is proper")
    return {
        "pF": (np.append(n, 0.0), d),
        "F2": filters.coefficients(vel_filter, T2),
        "W2": filters.lag_over_p(vel_filter, T2),
        "F1": filters.coefficients(pos_filter, T1),
        "W1": filters.lag_over_p(pos_filter, T1),
    }


def cascade_error_chain(T: float, T2: float, T1: float, acc_filter: str = "paper3",
                        vel_filter: str = "butter2", pos_filter: str = "butter2") -> tuple:
    """The cascade's error to the acceleration error's white driver ξ as a chain.

    With ``Δȧ = ξ``, ``Z1 = ΔX``, ``Z2 = ΔV`` the cascade's errors are

    .. math:: e_a = \\frac{1-F}{p}\\,\\xi,\\qquad e_v = \\frac{1-F_2}{p}\\,e_a,
              \\qquad e_x = \\frac{1-F_1}{p}\\,e_v

    (``Δâ = F ξ/p``, ``ΔV − ΔV̂ = (1 − F2)(1 − F) ξ/p²``, ``ΔX − ΔX̂ =
    (1 − F1)(ΔV − ΔV̂)/p``): each block ``(D − N)/p`` over ``D`` exactly, the zero at
    ``p = 0`` cancelled in the coefficients.

    Returns
    -------
    tuple of 3 (num, den)
        ``(L_a, L_v, L_x)`` for :attr:`LinearEstimator.error_chain`.
    """
    T, T2, T1 = positive("T", T), positive("T2", T2), positive("T1", T1)
    return (filters.lag_over_p(acc_filter, T), filters.lag_over_p(vel_filter, T2),
            filters.lag_over_p(pos_filter, T1))


def cascade_estimator(T: float, T2: float, T1: float, acc_filter: str = "paper3",
                      vel_filter: str = "butter2", pos_filter: str = "butter2") -> LinearEstimator:
    """The compensation cascade as one state-space system, inputs ``[Z1, Z2]``.

    State ``ξ = [ξ_a, ξ_F2, ξ_W2, ξ_F1, ξ_W1]`` (one controllable-form block per
    transfer function of :func:`cascade_channel_tfs`), outputs ``[ΔX̂, ΔV̂, Δâ]``::

        Δâ = pF·Z2,  ΔV̂ = F2·Z2 + W2·Δâ,  ΔX̂ = F1·Z1 + W1·ΔV̂.

    Parameters
    ----------
    T, T2, T1 : float
        Time constants (s) of the acceleration, velocity and coordinate filters.
    """
    b = {k: controller_form(*v) for k, v in cascade_channel_tfs(T, T2, T1, acc_filter, vel_filter,
                                                    pos_filter).items()}
    (Aa, Ba, Ca, Da), (A2, B2, C2, D2), (Aw2, Bw2, Cw2, Dw2) = b["pF"], b["F2"], b["W2"]
    (A1, B1, C1, D1), (Aw1, Bw1, Cw1, Dw1) = b["F1"], b["W1"]
    sizes = [Aa.shape[0], A2.shape[0], Aw2.shape[0], A1.shape[0], Aw1.shape[0]]
    off = np.concatenate([[0], np.cumsum(sizes)])
    r = int(off[-1])
    sl = [slice(off[i], off[i + 1]) for i in range(5)]
    A = np.zeros((r, r))
    B = np.zeros((r, 2))
    # output rows as (C row over states, D row over [Z1, Z2])
    ca = np.zeros((1, r)); ca[:, sl[0]] = Ca; da = np.array([[0.0, Da[0, 0]]])  # noqa: E702
    A[sl[0], sl[0]] = Aa; B[sl[0], 1:2] = Ba  # noqa: E702
    A[sl[1], sl[1]] = A2; B[sl[1], 1:2] = B2  # noqa: E702
    A[sl[2], sl[2]] = Aw2
    A[sl[2], :] += Bw2 @ ca; B[sl[2], :] += Bw2 @ da  # noqa: E702
    cv = np.zeros((1, r)); cv[:, sl[1]] = C2; cv[:, sl[2]] += Cw2  # noqa: E702
    cv += Dw2 @ ca
    dv = np.array([[0.0, D2[0, 0]]]) + Dw2 @ da
    A[sl[3], sl[3]] = A1; B[sl[3], 0:1] = B1  # noqa: E702
    A[sl[4], sl[4]] = Aw1
    A[sl[4], :] += Bw1 @ cv; B[sl[4], :] += Bw1 @ dv  # noqa: E702
    cx = np.zeros((1, r)); cx[:, sl[3]] = C1; cx[:, sl[4]] += Cw1  # noqa: E702
    cx += Dw1 @ cv
    dx = np.array([[D1[0, 0], 0.0]]) + Dw1 @ dv
    return LinearEstimator(A, B, np.vstack([cx, cv, ca]), np.vstack([dx, dv, da]), name="mc",
                           error_chain=cascade_error_chain(T, T2, T1, acc_filter, vel_filter,
                                                           pos_filter))


def kf_full_estimator(noise: Level2Noise) -> LinearEstimator:
    """The full steady-state KF with both measurements, ``x̂' = A x̂ + K(y − H x̂)``."""
    A, _, _, H, _ = errormodels.level2_matrices(noise.S_a, noise.R_x, noise.R_v)
    sol = riccati.level2_kalman(noise.S_a, noise.R_x, noise.R_v)
    return estimator_from_gain(A, sol.K, H, name="kf_full")


def kf_reduced_estimator(K1: float, K2: float, K3: float,
                         name: str = "kf_reduced") -> LinearEstimator:
    """The reduced filter with gains ``[[K1, 0], [0, K2], [K3, 0]]``."""
    A, _, _, H, _ = errormodels.level2_matrices(1.0, 1.0, 1.0)
    return estimator_from_gain(A, riccati.reduced_gain_matrix(K1, K2, K3), H, name=name)


def normalised_cost(budget: ErrorBudget, noise: Level2Noise) -> float:
    """``J = σ_x²/P*_xx + σ_v²/P*_vv`` (full-KF normalised; ``J ≥ 2``, ``inf`` if unbounded)."""
    P = riccati.level2_kalman(noise.S_a, noise.R_x, noise.R_v).P
    return budget.variance("x") / P[0, 0] + budget.variance("v") / P[1, 1]


def reduced_cost(gains, noise: Level2Noise, P_star: np.ndarray | None = None) -> float:
    """Cost ``J`` of the reduced filter with ``gains = (K1, K2, K3)``; ``inf`` if unstable.

    ``P`` solves ``(A − KH)P + P(A − KH)ᵀ + G S_a Gᵀ + K R Kᵀ = 0``.
    """
    K1, K2, K3 = (float(g) for g in gains)
    if not riccati.reduced_is_stable(K1, K2, K3):
        return np.inf
    A, G, Q, H, R = errormodels.level2_matrices(noise.S_a, noise.R_x, noise.R_v)
    K = riccati.reduced_gain_matrix(K1, K2, K3)
    P = scipy.linalg.solve_continuous_lyapunov(A - K @ H, -(G @ Q @ G.T + K @ R @ K.T))
    if P_star is None:
        P_star = riccati.level2_kalman(noise.S_a, noise.R_x, noise.R_v).P
    return float(P[0, 0] / P_star[0, 0] + P[1, 1] / P_star[1, 1])


def reduced_gains_optimal(noise: Level2Noise) -> dict[str, float]:
    """Variant (b): reduced gains minimising :func:`reduced_cost` (Nelder–Mead on log K).

    Starts from variant (a) when it is stable and from the decoupled
    position-only / velocity-only Kalman gains (``K1 = 2ω, K3 = ω³`` with
    ``ω = (S_a/R_x)^{1/6}``, ``K2 = √2 (S_a/R_v)^{1/4}``); the returned gains are
    never worse than (a).
    """
    P_star = riccati.level2_kalman(noise.S_a, noise.R_x, noise.R_v).P
    ga = riccati.reduced_gains_from_full(riccati.level2_kalman(noise.S_a, noise.R_x,
                                                               noise.R_v).K)
    w = (noise.S_a / noise.R_x) ** (1 / 6)
    starts = [np.array([2 * w, np.sqrt(2) * (noise.S_a / noise.R_v) ** 0.25, w**3])]
    a = np.array([ga["K1"], ga["K2"], ga["K3"]])
    if riccati.reduced_is_stable(*a):
        starts.insert(0, a)
    f = lambda lk: reduced_cost(np.exp(lk), noise, P_star)  # noqa: E731
    best_x, best_f = None, np.inf
    for s in starts:
        if not riccati.reduced_is_stable(*s):
            continue
        res = scipy.optimize.minimize(f, np.log(s), method="Nelder-Mead",
                                      options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": 4000})
        for x, fx in ((res.x, res.fun), (np.log(s), f(np.log(s)))):
            if fx < best_f:
                best_x, best_f = x, fx
    if best_x is None:  # pragma: no cover - the decoupled start is always stable
        raise ValueError("no stable reduced gains found")
    K = np.exp(best_x)
    return {"K1": float(K[0]), "K2": float(K[1]), "K3": float(K[2])}


def level2_estimator(estimator: str, params: dict | None, noise: Level2Noise) -> LinearEstimator:
    """A level-2 estimator by name.

    Parameters
    ----------
    estimator : {"kf_full", "kf_reduced", "kf_reduced_optimal", "mc"}
        ``kf_reduced`` is variant (a), ``kf_reduced_optimal`` variant (b).
    params : dict or None
        ``mc``: ``T``, ``T2``, ``T1`` (s) and optionally ``acc_filter``,
        ``vel_filter``, ``pos_filter``; reduced filters: optional ``K1, K2, K3``
        overriding the derived gains.
    noise : Level2Noise
    """
    choice("level-2 estimator", estimator, ESTIMATORS)
    params = dict(params or {})
    if estimator == "kf_full":
        return kf_full_estimator(noise)
    if estimator == "mc":
        return cascade_estimator(params["T"], params["T2"], params["T1"],
                                 params.get("acc_filter", "paper3"),
                                 params.get("vel_filter", "butter2"),
                                 params.get("pos_filter", "butter2"))
    if all(k in params for k in ("K1", "K2", "K3")):
        g = {k: float(params[k]) for k in ("K1", "K2", "K3")}
    elif estimator == "kf_reduced":
        g = riccati.reduced_gains_from_full(
            riccati.level2_kalman(noise.S_a, noise.R_x, noise.R_v).K)
    else:
        g = reduced_gains_optimal(noise)
    return kf_reduced_estimator(name=estimator, **g)


_OUT_KEYS = {"x": "x_m", "v": "v_mps", "a": "a_mps2"}


@dataclass(frozen=True)
class Level2ErrorRMS:
    """Analytic steady-state RMS errors of one level-2 estimator (SI), total and per source.

    Attributes
    ----------
    estimator : str
        Estimator name.
    rms_x, rms_v, rms_a : float or None
        RMS error of ΔX̂ (m), ΔV̂ (m/s), Δâ (m/s²); None if unbounded.
    contrib : dict
        source -> {"x", "v", "a"} RMS contributions (m, m/s, m/s²) of the
        independent sources ``accel_error``, ``gnss_pos_noise``, ``gnss_vel_noise``.
    gnss_noise : dict
        {"x", "v"}: RMS of both GNSS sources together (m, m/s).
    cost_J : float or None
        ``J = σ_x²/P*_xx + σ_v²/P*_vv`` (:func:`normalised_cost`); None if unbounded.
    """

    estimator: str
    rms_x: float | None
    rms_v: float | None
    rms_a: float | None
    contrib: dict
    gnss_noise: dict
    cost_J: float | None

    def to_dict(self) -> dict:
        """``rms_x_m``, ``rms_v_mps``, ``rms_a_mps2``, ``contrib``, ``gnss_noise``, ``cost_J``."""
        return {
            "rms_x_m": self.rms_x, "rms_v_mps": self.rms_v, "rms_a_mps2": self.rms_a,
            "contrib": {s: {u: c[o] for o, u in _OUT_KEYS.items()}
                        for s, c in self.contrib.items()},
            "gnss_noise": {u: self.gnss_noise[o] for o, u in _OUT_KEYS.items() if o != "a"},
            "cost_J": self.cost_J,
        }

    def table(self):
        """pandas DataFrame: rows sources, ``gnss_noise``, ``total``; columns x_m, v_mps, a_mps2."""
        import pandas as pd

        rows = {s: [c[o] for o in _OUT_KEYS] for s, c in self.contrib.items()}
        rows["gnss_noise"] = [self.gnss_noise["x"], self.gnss_noise["v"], None]
        rows["total"] = [self.rms_x, self.rms_v, self.rms_a]
        return pd.DataFrame.from_dict(rows, orient="index", columns=list(_OUT_KEYS.values()))


def level2_error_rms(estimator: str | LinearEstimator, params: dict | None,
                     noise: Level2Noise) -> Level2ErrorRMS:
    """Analytic steady-state RMS errors of a level-2 estimator, total and per source.

    Parameters
    ----------
    estimator : str or LinearEstimator
        A name of :data:`ESTIMATORS` (built by :func:`level2_estimator`) or an estimator.
    params : dict or None
        Parameters of a named estimator (see :func:`level2_estimator`).
    noise : Level2Noise
        Intensities (two-sided PSDs) of the truth model.

    Returns
    -------
    Level2ErrorRMS
        From the error covariance of :func:`workbench.analysis.covariance.error_budget`.
    """
    est = estimator if isinstance(estimator, LinearEstimator) else \
        level2_estimator(estimator, params, noise)
    b = error_budget(errormodels.level2_truth(noise), est)
    rms = {o: rms_or_none(b.variance(o)) for o in _OUT_KEYS}
    contrib = {s: {o: rms_or_none(b.variance(o, s)) for o in _OUT_KEYS} for s in b.contributions}
    gnss = {o: rms_or_none(b.variance(o, "gnss_pos_noise") + b.variance(o, "gnss_vel_noise"))
            for o in ("x", "v")}
    J = normalised_cost(b, noise)
    name = est.name or (estimator if isinstance(estimator, str) else "")
    return Level2ErrorRMS(estimator=name, rms_x=rms["x"], rms_v=rms["v"], rms_a=rms["a"],
                          contrib=contrib, gnss_noise=gnss,
                          cost_J=float(J) if np.isfinite(J) else None)


# --- the ``riccati`` analysis ------------------------------------------------

@dataclass(frozen=True)
class RiccatiResult:
    """Steady-state KF of the level-2 error model and the paper's reduced gains (SI).

    Attributes
    ----------
    S_a : float
        Acceleration-error drive intensity (m²/s⁵).
    R_x : float
        GNSS position noise intensity (m²·s).
    R_v : float or None
        GNSS velocity noise intensity (m²/s); None for position only.
    solution : KalmanSolution
        ``K`` (3, m), ``P`` (3, 3), ``poles`` (3,).
    omega : float or None
        Position only: ``ω = (S_a/R_x)^{1/6}`` (1/s) of the closed form.
    reduced : dict or None
        Both measurements: variant (a) gains ``K1, K2, K3`` (entries of ``K``).
    reduced_optimal : dict or None
        Both measurements: variant (b) with the continuous cost, the gains minimising the
        continuous-time reduced filter's ``J`` (not ``compare``'s ``kf_reduced_optimal``,
        which minimises the discrete cost ``J_d``).
    """

    S_a: float
    R_x: float
    R_v: float | None
    solution: riccati.KalmanSolution
    omega: float | None = None
    reduced: dict | None = None
    reduced_optimal: dict | None = None

    @property
    def K(self) -> np.ndarray:
        """Steady-state gain (3, m)."""
        return self.solution.K

    @property
    def P(self) -> np.ndarray:
        """Steady-state error covariance (3, 3), m², m²/s², m²/s⁴."""
        return self.solution.P

    @property
    def rms_x(self) -> float:
        """``√P_xx`` (m)."""
        return float(np.sqrt(self.solution.P[0, 0]))

    @property
    def rms_v(self) -> float:
        """``√P_vv`` (m/s)."""
        return float(np.sqrt(self.solution.P[1, 1]))

    def to_dict(self) -> dict:
        """The ``workbench riccati`` document (keys of ``shared/CLI.md`` plus extras)."""
        sol = self.solution
        out: dict = {
            "S_a": float(self.S_a), "R_x": float(self.R_x),
            "R_v": None if self.R_v is None else float(self.R_v),
            "measurements": ["x"] if self.R_v is None else ["x", "v"],
            "gain_full": sol.K.tolist(),
            "P": sol.P.tolist(),
            "poles": [[float(p.real), float(p.imag)] for p in sol.poles],
            "rms_x_m": self.rms_x,
            "rms_v_mps": self.rms_v,
        }
        if self.omega is not None:
            w = self.omega
            out["closed_form"] = {"omega": w, "gain": [2 * w, 2 * w**2, w**3],
                                  "P": (self.R_x * np.array([[2 * w, 2 * w**2, w**3],
                                                             [2 * w**2, 3 * w**3, 2 * w**4],
                                                             [w**3, 2 * w**4, 2 * w**5]])).tolist()}
        if self.reduced is not None:
            ga, gb = self.reduced, self.reduced_optimal
            out["gain_reduced"] = ga
            out["gain_reduced_stable"] = riccati.reduced_is_stable(**ga)
            out["gain_reduced_variant"] = "a: entries K11, K22, K31 of the full steady-state gain"
            out["gain_reduced_optimal"] = gb
            out["gain_reduced_optimal_stable"] = riccati.reduced_is_stable(**gb)
            out["gain_reduced_optimal_cost"] = (
                "continuous: J = var_x/P*_xx + var_v/P*_vv of the continuous-time reduced "
                "filter, P* of the full KF (variant (b), continuous cost; compare's "
                "kf_reduced_optimal is variant (b) with the discrete cost J_d)")
        return out

    def table(self):
        """pandas DataFrame of the gains: rows dX, dV, da; a column per measurement
        (full KF) and, with both measurements, the reduced variants (a) and (b)."""
        import pandas as pd

        cols = ["x"] if self.R_v is None else ["x", "v"]
        df = pd.DataFrame(self.solution.K, index=["dX", "dV", "da"],
                          columns=[f"K_{c}" for c in cols])
        if self.reduced is not None:
            df["reduced_a"] = [self.reduced[k] for k in ("K1", "K2", "K3")]
            df["reduced_b"] = [self.reduced_optimal[k] for k in ("K1", "K2", "K3")]
        return df


def riccati_analysis(S_a: float, R_x: float, R_v: float | None = None) -> RiccatiResult:
    """Steady-state KF of the level-2 error model, with the reduced gains when ``R_v`` is given.

    ``reduced`` is variant (a) (:func:`workbench.analysis.riccati.reduced_gains_from_full`);
    ``reduced_optimal`` is variant (b) (:func:`reduced_gains_optimal`).
    """
    sol = riccati.level2_kalman(S_a, R_x, R_v)
    if R_v is None:
        return RiccatiResult(float(S_a), float(R_x), None, sol, omega=(S_a / R_x) ** (1.0 / 6.0))
    noise = errormodels.Level2Noise(S_a=S_a, R_x=R_x, R_v=R_v)
    return RiccatiResult(float(S_a), float(R_x), float(R_v), sol,
                         reduced=riccati.reduced_gains_from_full(sol.K),
                         reduced_optimal=reduced_gains_optimal(noise))
