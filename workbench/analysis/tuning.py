"""Time constants that minimise an estimator's analytic steady-state error.

Level 1: the ``T`` of one compensation filter minimising the total angle
variance of :func:`workbench.analysis.covariance.level1_error_rms`
(bounded scalar search on ``log T``).

Level 2: the cascade's ``(T, T2, T1)`` minimising the full-KF-normalised cost
``J = σ_x²/P*_xx + σ_v²/P*_vv`` of :func:`workbench.analysis.level2.normalised_cost`
(bounded Nelder–Mead on ``log T``, several starts).  Using the same ``J`` as
the reduced filter's variant (b) keeps the comparison fair: every estimator is
tuned for the same figure of merit, whose minimum 2 is reached by the full KF.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.optimize

from workbench.analysis import level2
from workbench.analysis.covariance import error_budget, level1_error_rms
from workbench.models import errormodels, filters
from workbench.models.errormodels import Level1Noise, Level2Noise
from workbench.validate import positive

__all__ = ["T_BOUNDS", "tune_level1", "tune_cascade", "cascade_cost"]

#: Search interval of every time constant (s).
T_BOUNDS = (1e-2, 1e3)


def _check_bounds(bounds):
    lo, hi = positive("lower T bound", bounds[0]), positive("upper T bound", bounds[1])
    if not lo < hi:
        raise ValueError(f"T bounds must satisfy lower < upper, got {bounds!r}")
    return lo, hi


def tune_level1(filter_name: str, noise: Level1Noise, bounds=T_BOUNDS) -> dict:
    """``T`` (s) minimising the level-1 RMS angle error of filter ``filter_name``.

    Returns
    -------
    dict
        ``T`` (None for non-parametric filters, or when the error is unbounded
        for every T in the bounds), ``rms_rad`` at that T (None if unbounded),
        ``at_bound`` (True if the optimum sits on a bound of the search).
    """
    lo, hi = _check_bounds(bounds)
    if not filters.get(filter_name).parametric:
        return {"T": None, "rms_rad": level1_error_rms(filter_name, None, noise)["rms_rad"],
                "at_bound": False}

    def var(logT):
        r = level1_error_rms(filter_name, math.exp(logT), noise)["rms_rad"]
        return np.inf if r is None else r**2

    grid = np.linspace(math.log(lo), math.log(hi), 25)
    vals = np.array([var(x) for x in grid])
    if not np.any(np.isfinite(vals)):
        return {"T": None, "rms_rad": None, "at_bound": False}
    i = int(np.argmin(vals))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    res = scipy.optimize.minimize_scalar(var, bounds=(a, b), method="bounded",
                                         options={"xatol": 1e-6})
    x = res.x if res.fun <= vals[i] else grid[i]
    T = float(math.exp(x))
    return {"T": T, "rms_rad": float(math.sqrt(var(x))),
            "at_bound": bool(abs(x - grid[0]) < 1e-3 or abs(x - grid[-1]) < 1e-3)}


def cascade_cost(Ts, noise: Level2Noise, P_star=None, truth=None, **filters_kw) -> float:
    """Normalised cost ``J`` of the cascade with ``Ts = (T, T2, T1)`` (s); ``inf`` if unbounded.

    ``truth`` (default the white model of ``noise``) and ``P_star`` (default the
    white KF's covariance) let the cascade be judged against another truth, e.g.
    with Gauss–Markov GNSS errors (:mod:`workbench.analysis.gnss_errors`).
    """
    est = level2.cascade_estimator(*Ts, **filters_kw)
    b = error_budget(errormodels.level2_truth(noise) if truth is None else truth, est)
    if P_star is None:
        from workbench.analysis import riccati

        P_star = riccati.level2_kalman(noise.S_a, noise.R_x, noise.R_v).P
    return float(b.variance("x") / P_star[0, 0] + b.variance("v") / P_star[1, 1])


def tune_cascade(noise: Level2Noise, start=(1.0, 2.0, 5.0), bounds=T_BOUNDS,
                 truth=None, P_star=None, options: dict | None = None, **filters_kw) -> dict:
    """``(T, T2, T1)`` minimising the cascade's normalised cost ``J``.

    Parameters
    ----------
    noise : Level2Noise
    start : tuple of 3 float
        Initial time constants (s); the search also starts from time constants
        scaled from the full KF's slowest and fastest poles.
    bounds : (float, float)
        Search interval of every time constant (s).
    truth, P_star : optional
        Truth model and normaliser of :func:`cascade_cost` (default: white model).
    options : dict, optional
        Overrides of the Nelder–Mead options (``xatol``, ``fatol``, ``maxiter``).

    Returns
    -------
    dict
        ``T``, ``T2``, ``T1`` (s), ``cost_J``, ``at_bound`` (list of names on a bound).
    """
    from workbench.analysis import riccati

    lo, hi = _check_bounds(bounds)
    if P_star is None:
        P_star = riccati.level2_kalman(noise.S_a, noise.R_x, noise.R_v).P
    poles = np.abs(riccati.level2_kalman(noise.S_a, noise.R_x, noise.R_v).poles)
    tau_fast, tau_slow = 1.0 / np.max(poles), 1.0 / np.min(poles)
    starts = [np.asarray(start, float),
              np.array([tau_fast, tau_fast, tau_slow]),
              np.array([tau_slow, tau_fast, tau_slow]),
              np.sqrt(tau_fast * tau_slow) * np.ones(3)]
    lb, ub = math.log(lo), math.log(hi)

    def f(x):
        if np.any(x < lb) or np.any(x > ub):
            return np.inf
        return cascade_cost(np.exp(x), noise, P_star, truth, **filters_kw)

    best_x, best_f = None, np.inf
    for s in starts:
        x0 = np.clip(np.log(s), lb, ub)
        res = scipy.optimize.minimize(f, x0, method="Nelder-Mead",
                                      bounds=[(lb, ub)] * 3,
                                      options={"xatol": 1e-5, "fatol": 1e-9, "maxiter": 2000,
                                               **(options or {})})
        if res.fun < best_f:
            best_x, best_f = res.x, res.fun
    if best_x is None or not np.isfinite(best_f):
        raise ValueError("no time constants in the bounds give the cascade a bounded error")
    names = ("T", "T2", "T1")
    out = {n: float(math.exp(v)) for n, v in zip(names, best_x)}
    out["cost_J"] = float(best_f)
    out["at_bound"] = [n for n, v in zip(names, best_x) if min(v - lb, ub - v) < 1e-3]
    return out
