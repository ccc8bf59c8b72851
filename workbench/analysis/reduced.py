"""Every reading of the paper's reduced level-2 filter, evaluated as the discrete filter that runs.

The paper's reduced filter keeps three gains.  Two gain structures
(``Z1 − ΔX̂`` is the position residual, ``Z2 − ΔV̂`` the velocity residual)::

    "b": K = [[K1, 0], [0, K2], [K3, 0]]   Δâ' = K3 (Z1 − ΔX̂)     (the paper's words)
    "d": K = [[K1, 0], [0, K2], [0, K3]]   Δâ' = K3 (Z2 − ΔV̂)     (a likely misprint)

Readings (gains of the white design model of the paper, ``Δȧ = ξ``, white ζ):

(a) ``kf_reduced_a``: structure b with ``K11, K22, K31`` of the full steady-state gain
    designed with the receiver's *white* part ``R_x``, ``R_v`` (the paper's model has
    white GNSS errors; the Gauss–Markov part is left out of the design);
    ``kf_reduced_a_total`` (only with Gauss–Markov errors): the same with the *total*
    per-fix variance taken as white, ``R_x + σ_gx²/f``, ``R_v + σ_gv²/f`` (2.09 m per fix
    for the default receiver).  Both are readings of "the coefficients from the
    steady-state Riccati equations"; the verdict uses the first;
(c) ``kf_reduced_c``: structure b with the Riccati solutions of the sub-problems the
    structure implies: the position-only chain (Z1 only) gives ``K1, K3``
    (closed form ``2ω, ω³``, ``ω = (S_a/R_x)^{1/6}``); the velocity-only double
    integrator ``ΔV̇ = Δa, Δȧ = ξ`` with Z2 gives ``K2`` (closed form ``√2 (S_a/R_v)^{1/4}``);
(d) ``kf_reduced_d``: structure d with ``K11, K22, K32``;
``kf_reduced_optimal``: structure b with the gains minimising the *discrete* cost
    ``J_d = var_x/P*_xx + var_v/P*_vv`` of the Tustin-discretised filter at the GNSS
    rate against the scenario's truth (GM errors included), ``P*`` the error
    covariance of the discrete-time KF at the GNSS rate (``kf_discrete``, the optimum
    of the filters that run at that rate, so ``J_d ≥ 2``); every variance is
    the exact discrete Lyapunov solution of
    :func:`workbench.analysis.gnss_errors.discrete_covariance`;
``kf_reduced_d_optimal``: the same for structure d.

Characteristic polynomials: structure b ``p³ + (K1+K2)p² + K1K2 p + K3`` (Hurwitz iff
all > 0 and ``(K1+K2)K1K2 > K3``); structure d ``(p + K1)(p² + K2 p + K3)``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import scipy.optimize

from workbench.analysis import gnss_errors as ge
from workbench.analysis import riccati
from workbench.analysis.covariance import estimator_from_gain
from workbench.models import level2 as l2t
from workbench.core.validate import choice

__all__ = [
    "STRUCTURES",
    "READINGS",
    "gain_matrix",
    "is_stable",
    "gains_a",
    "gains_a_total",
    "total_white_intensities",
    "gains_c",
    "gains_d",
    "discrete_cost",
    "optimise_discrete",
    "optimal_discrete_P",
    "tustin_kf_discrete_P",
    "Reading",
    "readings",
    "continuous_optimum_b",
    "continuous_distance",
    "DISCRETE_COST",
]

STRUCTURES = ("b", "d")
READINGS = ("kf_reduced_a", "kf_reduced_a_total", "kf_reduced_c", "kf_reduced_d",
            "kf_reduced_optimal", "kf_reduced_d_optimal")
#: Name of the cost the optimised readings minimise.
DISCRETE_COST = ("J_d = var_x/P*_xx + var_v/P*_vv of the filter discretised (Tustin) at the "
                 "GNSS rate, exact discrete covariance (discrete Lyapunov) against the "
                 "scenario's truth; P* of kf_discrete, the discrete-time KF at the GNSS rate "
                 "(the optimum of the filters that run at that rate), so J_d >= 2")

_A = np.diag([1.0, 1.0], k=1)
_H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def gain_matrix(structure: str, K1: float, K2: float, K3: float) -> np.ndarray:
    """The 3 × 2 gain of structure ``"b"`` (K3 on Z1) or ``"d"`` (K3 on Z2)."""
    choice("reduced structure", structure, STRUCTURES)
    K = np.array([[K1, 0.0], [0.0, K2], [0.0, 0.0]])
    K[2, 0 if structure == "b" else 1] = K3
    return K


def is_stable(structure: str, K1: float, K2: float, K3: float) -> bool:
    """Routh–Hurwitz of the reduced filter's characteristic polynomial (module docstring)."""
    if structure == "b":
        return riccati.reduced_is_stable(K1, K2, K3)
    return bool(K1 > 0 and K2 > 0 and K3 > 0)


def gains_a(e: ge.GnssErrors) -> dict[str, float]:
    """Reading (a): ``K11, K22, K31`` of the white-model full gain."""
    return riccati.reduced_gains_from_full(riccati.level2_kalman(e.S_a, e.R_x, e.R_v).K)


def total_white_intensities(e: ge.GnssErrors) -> tuple[float, float]:
    """``(R_x, R_v)`` of the total GNSS error taken as white: ``R + σ_g²/f`` (m²·s, m²/s)."""
    return e.R_x + e.sigma_gx**2 / e.rate, e.R_v + e.sigma_gv**2 / e.rate


def gains_a_total(e: ge.GnssErrors) -> dict[str, float]:
    """Reading (a) designed from the total GNSS error as if white (module docstring)."""
    Rx, Rv = total_white_intensities(e)
    return riccati.reduced_gains_from_full(riccati.level2_kalman(e.S_a, Rx, Rv).K)


def gains_c(e: ge.GnssErrors) -> dict[str, float]:
    """Reading (c): Riccati solutions of the position-only and velocity-only sub-problems."""
    Kx = riccati.level2_kalman(e.S_a, e.R_x).K[:, 0]
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    Kv = riccati.steady_state_kalman(A, np.array([[0.0], [1.0]]), np.array([[e.S_a]]),
                                     np.array([[1.0, 0.0]]), np.array([[e.R_v]])).K[:, 0]
    return {"K1": float(Kx[0]), "K2": float(Kv[0]), "K3": float(Kx[2])}


def gains_d(e: ge.GnssErrors) -> dict[str, float]:
    """Reading (d): ``K11, K22, K32`` of the white-model full gain (structure d)."""
    K = riccati.level2_kalman(e.S_a, e.R_x, e.R_v).K
    return {"K1": float(K[0, 0]), "K2": float(K[1, 1]), "K3": float(K[2, 1])}


def _disc(structure: str, gains, dt: float) -> ge.Tustin:
    """The reduced filter as it runs: Tustin map of ``x̂' = (A − KH) x̂ + K z`` at period dt."""
    K = gain_matrix(structure, *gains)
    return ge.tustin(_A - K @ _H, K, np.eye(3), dt)


def optimal_discrete_P(e: ge.GnssErrors) -> np.ndarray:
    """``P*`` of ``J_d``: error covariance of the discrete-time KF at the GNSS rate.

    :func:`workbench.analysis.gnss_errors.discrete_kalman` (``kf_discrete``), the
    optimum of every filter that runs at that rate, so ``J_d ≥ 2`` for all of them.
    """
    return ge.discrete_kalman(e).P


def tustin_kf_discrete_P(e: ge.GnssErrors) -> np.ndarray:
    """Exact discrete error covariance of the Tustin-discretised continuous KF ``kf_full``."""
    est = ge.augmented_time_estimator(e) if e.coloured else \
        l2t.kalman_estimator(riccati.level2_kalman(e.S_a, e.R_x, e.R_v).K, "kf_full")
    P = ge.discrete_covariance(l2t.discretize(est, 1.0 / e.rate), e)
    if P is None:  # pragma: no cover - the KF is stable and astatic
        raise ValueError("the discretised optimal filter has no bounded covariance")
    return P


def discrete_cost(structure: str, gains, e: ge.GnssErrors, P_star: np.ndarray) -> float:
    """``J_d`` of the reduced filter with ``gains = (K1, K2, K3)``; ``inf`` if unbounded."""
    K1, K2, K3 = (float(g) for g in gains)
    if not is_stable(structure, K1, K2, K3):
        return math.inf
    P = ge.discrete_covariance(_disc(structure, (K1, K2, K3), 1.0 / e.rate), e)
    if P is None:
        return math.inf
    return float(P[0, 0] / P_star[0, 0] + P[1, 1] / P_star[1, 1])


def optimise_discrete(structure: str, e: ge.GnssErrors, starts, P_star: np.ndarray
                      ) -> dict[str, float]:
    """Gains of ``structure`` minimising :func:`discrete_cost` (Nelder–Mead on log K).

    Never worse than the best stable start.
    """
    f = lambda lk: discrete_cost(structure, np.exp(lk), e, P_star)  # noqa: E731
    best_x, best_f = None, math.inf
    for s in starts:
        s = np.asarray(s, float)
        if not (np.all(s > 0) and is_stable(structure, *s)):
            continue
        x0 = np.log(s)
        f0 = f(x0)
        if f0 < best_f:
            best_x, best_f = x0, f0
        res = scipy.optimize.minimize(f, x0, method="Nelder-Mead",
                                      options={"xatol": 1e-5, "fatol": 1e-9, "maxiter": 1500})
        if res.fun < best_f:
            best_x, best_f = res.x, float(res.fun)
    if best_x is None:
        raise ValueError(f"no stable start for the reduced structure {structure!r}")
    K = np.exp(best_x)
    return {"K1": float(K[0]), "K2": float(K[1]), "K3": float(K[2])}


@dataclass(frozen=True)
class Reading:
    """One reading of the reduced filter, analysed against the scenario's truth (SI).

    Attributes
    ----------
    name, structure, reading : str
        Estimator key, gain structure (``b``/``d``), what the gains are.
    gains : dict
        ``K1`` (1/s), ``K2`` (1/s), ``K3`` (1/s³ in b, 1/s² in d).
    stable : bool
    cost : str
        What the gains minimise (or how they were obtained).
    continuous : Level2Rms
        Continuous-time analysis (Lyapunov) against the truth.
    rms_x_m_discrete, rms_v_mps_discrete : float or None
        Exact discrete analysis at the GNSS rate.
    cost_J_discrete : float or None
        ``J_d`` (module docstring).
    """

    name: str
    structure: str
    reading: str
    gains: dict
    stable: bool
    cost: str
    continuous: ge.Level2Rms
    rms_x_m_discrete: float | None
    rms_v_mps_discrete: float | None
    cost_J_discrete: float | None

    def to_dict(self) -> dict:
        d = asdict(self)
        c = d.pop("continuous")
        return {**c, **d}


_WHAT = {
    "kf_reduced_a": ("b", "(a) K11, K22, K31 of the full steady-state gain (paper's model), "
                     "R_x, R_v of the receiver's white part"),
    "kf_reduced_a_total": ("b", "(a) K11, K22, K31 of the full steady-state gain, R_x, R_v of "
                           "the total GNSS error (white + Gauss-Markov) taken as white"),
    "kf_reduced_c": ("b", "(c) position-only Riccati K1, K3; velocity-only Riccati K2"),
    "kf_reduced_d": ("d", "(d) Δâ from the velocity residual; K11, K22, K32 of the full gain"),
    "kf_reduced_optimal": ("b", "(b) structure b optimised as the discrete filter"),
    "kf_reduced_d_optimal": ("d", "(d) structure d optimised as the discrete filter"),
}


def _reading(name, gains, cost, e, truth, P_cont, P_disc) -> Reading:
    structure, what = _WHAT[name]
    g = (gains["K1"], gains["K2"], gains["K3"])
    K = gain_matrix(structure, *g)
    cont = ge.level2_rms(estimator_from_gain(_A, K, _H, name=name), truth, P_cont)
    Pd = ge.discrete_covariance(_disc(structure, g, 1.0 / e.rate), e) \
        if is_stable(structure, *g) else None
    if Pd is None:
        dx = dv = J = None
    else:
        dx, dv = float(math.sqrt(Pd[0, 0])), float(math.sqrt(Pd[1, 1]))
        J = float(Pd[0, 0] / P_disc[0, 0] + Pd[1, 1] / P_disc[1, 1])
    return Reading(name, structure, what, dict(gains), is_stable(structure, *g), cost, cont,
                   dx, dv, J)


def readings(e: ge.GnssErrors) -> dict[str, Reading]:
    """All readings (module docstring) against the truth of ``e``.

    The optimised readings start from (a), (c), (d) and the continuous optimum of
    structure b for the white model; ``kf_reduced_optimal`` also carries how far
    the discrete optimum is from that continuous optimum (see
    :func:`continuous_distance`).
    """
    truth = ge.level2_truth(e)
    P_cont = (ge.augmented_kalman(e)[0].P if e.coloured
              else riccati.level2_kalman(e.S_a, e.R_x, e.R_v).P)
    P_disc = optimal_discrete_P(e)
    ga, gc, gd = gains_a(e), gains_c(e), gains_d(e)
    v = lambda g: [g["K1"], g["K2"], g["K3"]]  # noqa: E731
    gb = optimise_discrete("b", e, [v(gc), v(ga)], P_disc)
    gdo = optimise_discrete("d", e, [v(gd)], P_disc)
    out = {
        "kf_reduced_a": _reading("kf_reduced_a", ga, "none: read off the Riccati solution",
                                 e, truth, P_cont, P_disc),
        "kf_reduced_c": _reading("kf_reduced_c", gc, "none: Riccati solutions of the "
                                 "sub-problems", e, truth, P_cont, P_disc),
        "kf_reduced_d": _reading("kf_reduced_d", gd, "none: read off the Riccati solution",
                                 e, truth, P_cont, P_disc),
        "kf_reduced_optimal": _reading("kf_reduced_optimal", gb, DISCRETE_COST, e, truth,
                                       P_cont, P_disc),
        "kf_reduced_d_optimal": _reading("kf_reduced_d_optimal", gdo, DISCRETE_COST, e, truth,
                                         P_cont, P_disc),
    }
    if e.coloured:
        out["kf_reduced_a_total"] = _reading(
            "kf_reduced_a_total", gains_a_total(e), "none: read off the Riccati solution of "
            "the total GNSS error taken as white", e, truth, P_cont, P_disc)
    return out


def continuous_optimum_b(e: ge.GnssErrors) -> dict[str, float]:
    """Structure-b gains minimising the *continuous* cost ``J`` against the truth of ``e``.

    ``J = var_x/P*_xx + var_v/P*_vv`` (continuous-time Lyapunov against
    :func:`workbench.analysis.gnss_errors.level2_truth`, Gauss–Markov errors
    included; ``P*`` of the continuous optimal filter of that truth).  With white
    GNSS errors this is :func:`workbench.analysis.level2.reduced_gains_optimal`
    (``gain_reduced_optimal_continuous`` of ``riccati``).  Nelder–Mead on log K from
    that white optimum and from reading (a).
    """
    from workbench.analysis.level2 import reduced_gains_optimal
    from workbench.models.errormodels import Level2Noise

    gw = reduced_gains_optimal(Level2Noise(e.S_a, e.R_x, e.R_v))
    if not e.coloured:
        return gw
    truth = ge.level2_truth(e)
    P_cont = ge.augmented_kalman(e)[0].P

    def f(lk):
        K = np.exp(lk)
        if not is_stable("b", *K):
            return math.inf
        J = ge.level2_rms(estimator_from_gain(_A, gain_matrix("b", *K), _H), truth,
                          P_cont).cost_J
        return math.inf if J is None else J

    best_x, best_f = None, math.inf
    for g in (gw, gains_a(e)):
        x0 = np.log([g["K1"], g["K2"], g["K3"]])
        res = scipy.optimize.minimize(f, x0, method="Nelder-Mead",
                                      options={"xatol": 1e-6, "fatol": 1e-10, "maxiter": 2000})
        for x, fx in ((res.x, float(res.fun)), (x0, f(x0))):
            if fx < best_f:
                best_x, best_f = x, fx
    K = np.exp(best_x)
    return {"K1": float(K[0]), "K2": float(K[1]), "K3": float(K[2])}


def continuous_distance(e: ge.GnssErrors, discrete_gains: dict, continuous_gains: dict) -> dict:
    """How far the discrete optimum of structure b is from a continuous-time optimum.

    Returns
    -------
    dict
        ``continuous_gains``; ``max_abs_log_gain_ratio`` = max |ln(K_d/K_c)|;
        ``cost_J_discrete_at_continuous_gains`` and ``cost_J_discrete_at_discrete_gains``
        (the continuous optimum run as the discrete filter, and the discrete optimum);
        ``K2_dt`` = K2·Δt of the continuous optimum (≪ 1 for the continuous design to
        mean something at the GNSS rate).
    """
    P_disc = optimal_discrete_P(e)
    gd = [discrete_gains[k] for k in ("K1", "K2", "K3")]
    gc = [continuous_gains[k] for k in ("K1", "K2", "K3")]
    return {"continuous_gains": dict(continuous_gains),
            "max_abs_log_gain_ratio": float(max(abs(math.log(a / b))
                                                for a, b in zip(gd, gc, strict=True))),
            "cost_J_discrete_at_continuous_gains": discrete_cost("b", gc, e, P_disc),
            "cost_J_discrete_at_discrete_gains": discrete_cost("b", gd, e, P_disc),
            "K2_dt": float(gc[1] / e.rate)}
