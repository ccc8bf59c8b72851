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
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from workbench.analysis import designs, level2, riccati
from workbench.analysis.covariance import error_budget, level1_error_rms
from workbench.models import errormodels
from workbench.models.errormodels import Level1Noise, Level2Noise
from workbench.models.filters import FilterLike
from workbench.core.validate import positive

__all__ = ["T_BOUNDS", "FilterTuning", "CascadeTuning", "tune_filter_T", "tune_cascade",
           "cascade_cost"]

#: Search interval of every time constant (s).
T_BOUNDS = (1e-2, 1e3)


def _check_bounds(bounds):
    lo, hi = positive("lower T bound", bounds[0]), positive("upper T bound", bounds[1])
    if not lo < hi:
        raise ValueError(f"T bounds must satisfy lower < upper, got {bounds!r}")
    return lo, hi


@dataclass(frozen=True)
class FilterTuning:
    """The time constant minimising one level-1 filter's analytic RMS angle error.

    Attributes
    ----------
    filter : str
        Filter name.
    T : float or None
        Optimal time constant (s); None for non-parametric filters, or when the
        error is unbounded for every T in the bounds.
    rms : float or None
        RMS angle error at ``T`` (rad); None if unbounded.
    at_bound : bool
        True if the optimum sits on a bound of the search.
    """

    filter: str
    T: float | None
    rms: float | None
    at_bound: bool

    def to_dict(self) -> dict:
        """``T``, ``rms_rad``, ``at_bound`` (SI, JSON-ready)."""
        return {"T": self.T, "rms_rad": self.rms, "at_bound": self.at_bound}

    def table(self):
        """pandas DataFrame with one row (the filter)."""
        import pandas as pd

        return pd.DataFrame([self.to_dict()], index=pd.Index([self.filter], name="filter"))


def tune_filter_T(filter_name: FilterLike, noise: Level1Noise, bounds=T_BOUNDS) -> FilterTuning:
    """``T`` (s) minimising the level-1 RMS angle error of one compensation filter.

    Parameters
    ----------
    filter_name : str, FilterSpec or control.TransferFunction
        The filter (``"kf2"`` is designed from ``noise``).
    noise : Level1Noise
        Level-1 noise intensities (two-sided PSDs).
    bounds : (float, float)
        Search interval of ``T`` (s).

    Returns
    -------
    FilterTuning
        ``T* = argmin_T σ²(T)`` with ``σ`` from
        :func:`workbench.analysis.covariance.level1_error_rms` (bounded scalar
        search on ``log T`` after a 25-point grid).
    """
    lo, hi = _check_bounds(bounds)
    spec = designs.level1_filter(filter_name, noise)
    if not spec.parametric:
        return FilterTuning(spec.name, None, level1_error_rms(spec, None, noise).rms, False)

    def var(logT):
        r = level1_error_rms(spec, math.exp(logT), noise).rms
        return np.inf if r is None else r**2

    grid = np.linspace(math.log(lo), math.log(hi), 25)
    vals = np.array([var(x) for x in grid])
    if not np.any(np.isfinite(vals)):
        return FilterTuning(spec.name, None, None, False)
    i = int(np.argmin(vals))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    res = scipy.optimize.minimize_scalar(var, bounds=(a, b), method="bounded",
                                         options={"xatol": 1e-6})
    x = res.x if res.fun <= vals[i] else grid[i]
    T = float(math.exp(x))
    return FilterTuning(spec.name, T, float(math.sqrt(var(x))),
                        bool(abs(x - grid[0]) < 1e-3 or abs(x - grid[-1]) < 1e-3))


def cascade_cost(Ts, noise: Level2Noise, P_star=None, truth=None, weights=(1.0, 1.0),
                 **filters_kw) -> float:
    """Normalised cost ``J`` of the cascade with ``Ts = (T, T2, T1)`` (s); ``inf`` if unbounded.

    ``J = w_x σ_x²/P*_xx + w_v σ_v²/P*_vv`` with ``weights = (w_x, w_v)``, equal
    weights (1, 1) by default: position and velocity count alike, each relative to
    the optimum's variance.  ``truth`` (default the white model of ``noise``) and
    ``P_star`` (default the white KF's covariance) let the cascade be judged against
    another truth, e.g. with Gauss–Markov GNSS errors
    (:mod:`workbench.analysis.gnss_errors`).
    """
    est = level2.cascade_estimator(*Ts, **filters_kw)
    b = error_budget(errormodels.level2_truth(noise) if truth is None else truth, est)
    if P_star is None:
        P_star = riccati.level2_kalman(noise.S_a, noise.R_x, noise.R_v).P
    wx, wv = weights
    return float(wx * b.variance("x") / P_star[0, 0] + wv * b.variance("v") / P_star[1, 1])


@dataclass(frozen=True)
class CascadeTuning:
    """Time constants of the level-2 cascade minimising the normalised cost ``J``.

    Attributes
    ----------
    T, T2, T1 : float
        Acceleration, velocity and coordinate filter time constants (s).
    cost_J : float
        ``J = σ_x²/P*_xx + σ_v²/P*_vv`` at the optimum (``J ≥ 2``).
    at_bound : list of str
        Names of the time constants that sit on a bound of the search.
    """

    T: float
    T2: float
    T1: float
    cost_J: float
    at_bound: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """``T``, ``T2``, ``T1`` (s), ``cost_J``, ``at_bound`` (JSON-ready)."""
        return {"T": self.T, "T2": self.T2, "T1": self.T1, "cost_J": self.cost_J,
                "at_bound": list(self.at_bound)}

    @property
    def time_constants(self) -> dict:
        """``{"T": .., "T2": .., "T1": ..}`` (s)."""
        return {"T": self.T, "T2": self.T2, "T1": self.T1}

    def table(self):
        """pandas DataFrame with one row."""
        import pandas as pd

        return pd.DataFrame([self.to_dict()], index=pd.Index(["mc"], name="estimator"))


def tune_cascade(noise: Level2Noise, start=(1.0, 2.0, 5.0), bounds=T_BOUNDS,
                 truth=None, P_star=None, options: dict | None = None,
                 weights=(1.0, 1.0), **filters_kw) -> CascadeTuning:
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
    weights : (float, float)
        ``(w_x, w_v)`` of :func:`cascade_cost`; equal by default.  ``(1, 0)`` or
        ``(0, 1)`` give the best the cascade can do in position or velocity alone.

    Returns
    -------
    CascadeTuning
        ``argmin J(T, T2, T1)`` with ``J`` of :func:`cascade_cost`.

    Notes
    -----
    Nelder–Mead in ``log T`` from each start to a coarse optimum (``xatol`` 1e-2,
    ``fatol`` 1e-4, at most 150 iterations), then from the best of them to the
    requested tolerances: the starts only pick the basin.
    """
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
        return cascade_cost(np.exp(x), noise, P_star, truth, weights, **filters_kw)

    fine = {"xatol": 1e-5, "fatol": 1e-9, "maxiter": 2000, **(options or {})}
    # every start to a coarse optimum, then only the best one refined to ``fine``
    coarse = {"xatol": max(fine["xatol"], 1e-2), "fatol": max(fine["fatol"], 1e-4),
              "maxiter": min(fine["maxiter"], 150)}
    best_x, best_f = None, np.inf
    for s in starts:
        x0 = np.clip(np.log(s), lb, ub)
        res = scipy.optimize.minimize(f, x0, method="Nelder-Mead", bounds=[(lb, ub)] * 3,
                                      options=coarse)
        if res.fun < best_f:
            best_x, best_f = res.x, res.fun
    if best_x is not None and np.isfinite(best_f):
        res = scipy.optimize.minimize(f, best_x, method="Nelder-Mead", bounds=[(lb, ub)] * 3,
                                      options=fine)
        if res.fun <= best_f:
            best_x, best_f = res.x, res.fun
    if best_x is None or not np.isfinite(best_f):
        raise ValueError("no time constants in the bounds give the cascade a bounded error")
    names = ("T", "T2", "T1")
    Ts = [float(math.exp(v)) for v in best_x]
    return CascadeTuning(*Ts, cost_J=float(best_f),
                         at_bound=[n for n, v in zip(names, best_x, strict=True)
                                   if min(v - lb, ub - v) < 1e-3])
