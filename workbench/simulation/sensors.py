"""MEMS IMU error model (gyro and accelerometer triads), vectorised over Monte Carlo runs.

Model, per axis ``i`` of each triad and per run::

    y_i(t_k) = (1 + s_i) u_i(t_k) + b0_i + d_i(t_k) + n_i(t_k)

``u`` is the truth (body rate, rad/s, or specific force, m/s², FRD), ``s`` the
scale-factor error (random constant per run, N(0, σ_s²)), ``b0`` the turn-on
bias (random constant per run, N(0, σ_b0²)), ``d`` the in-run bias drift and
``n`` white noise.

White noise
    A noise density ``N`` (unit/√Hz) is a two-sided PSD ``S = N²``; sampled at
    ``f`` it is a white sequence of ``σ = N √f`` (``S = σ²/f``).  Integrated over a
    step ``dt`` it gives the variance ``N² dt`` (angle / velocity random walk).
Bias drift ``"gauss_markov"``
    ``ḋ = −d/τ + w``, ``E[w w'] = (2σ²/τ) δ``, stationary standard deviation
    ``σ`` = the Allan *bias instability* figure (the same identification as
    :func:`workbench.models.errormodels.noise_model`, so the analysis and the
    simulation see one process).  Exact discretisation::

        d_{k+1} = φ d_k + w_k,   φ = exp(−dt/τ),   Var(w_k) = σ²(1 − φ²),   d_0 ~ N(0, σ²)

    computed as the AR(1) filter ``lfilter([1], [1, −φ])`` along time.  The IMU
    draws it exactly on knots every ``M`` samples (``φ^M``) and interpolates linearly
    between them (:func:`gauss_markov_knots`): for ``h = M dt ≪ τ`` the
    interpolation residual is a Brownian bridge of variance ``2f(1−f)(1−e^{−h/τ})σ²
    ≤ σ² h/(2τ)`` at the fraction ``f`` of a knot interval, and ``M`` is the
    largest step that keeps its RMS within :data:`DRIFT_INTERP_REL` of ``σ`` (1 %:
    ``h`` = 60 ms at τ = 300 s).  The estimators' bandwidths are below 1 Hz, so they
    do not see the difference; the in-run drift costs ``1/M`` of the random draws.
Bias drift ``"random_walk"``
    ``ḋ = w``, ``E[w w'] = K² δ`` with the rate-random-walk density ``K``
    (default ``K = σ √(2/τ)``, the Gauss–Markov drive, so both grow alike for
    ``t ≪ τ``); exact: ``d_{k+1} = d_k + N(0, K² dt)``, ``d_0 = 0``.
Bias drift ``"none"``
    ``d = 0``.

Random streams (see :mod:`workbench.simulation`): run ``r`` and component ``c``
of :data:`COMPONENTS` draw from ``stream(seed, "imu", r, c)`` only, so any run
can be regenerated alone (chunking) and switching one error source on or off
leaves the others' numbers unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numba
import numpy as np
import scipy.signal

from workbench.simulation import SeedLike, generator, run_ids
from workbench.core.validate import choice, finite_array, nonnegative, positive
from workbench.core.constants import G0
from workbench.scenario import Scenario

__all__ = [
    "GRAVITY",
    "DEG",
    "DEG_PER_HOUR",
    "MICRO_G",
    "MILLI_G",
    "PPM",
    "DRIFT_MODELS",
    "DRIFT_INTERP_REL",
    "COMPONENTS",
    "SensorErrors",
    "ImuParams",
    "ImuErrors",
    "ImuOutput",
    "imu_params_from_scenario",
    "simulate_imu",
    "gauss_markov",
    "gauss_markov_knots",
    "drift_knot_step",
    "random_walk",
    "white_sigma",
]

#: Standard gravity (m/s²) used for g-based units.
GRAVITY = G0
#: Unit conversions to SI: multiply a value in the named unit.
DEG = math.pi / 180.0                 # deg -> rad (deg/s -> rad/s)
DEG_PER_HOUR = DEG / 3600.0           # deg/h -> rad/s
MICRO_G = 1e-6 * GRAVITY              # µg -> m/s² (µg/√Hz -> m/s²/√Hz)
MILLI_G = 1e-3 * GRAVITY              # mg -> m/s²
PPM = 1e-6                            # ppm -> dimensionless ratio

DRIFT_MODELS = ("gauss_markov", "random_walk", "none")

#: Component index of each random source in the IMU spawn key ``(1, run, c)``.
COMPONENTS = {
    "gyro_turn_on": 0, "gyro_scale": 1, "gyro_drift": 2, "gyro_white": 3,
    "accel_turn_on": 4, "accel_scale": 5, "accel_drift": 6, "accel_white": 7,
}


def white_sigma(noise_density: float, rate_hz: float) -> float:
    """Per-sample σ of white noise of density ``N`` sampled at ``f``: ``σ = N √f``.

    Two-sided PSD ``S = N² = σ²/f``.
    """
    return nonnegative("noise_density", noise_density) * math.sqrt(positive("rate_hz", rate_hz))


def _axis3(name: str, v) -> np.ndarray:
    """``v`` as three non-negative per-axis values (a scalar applies to all three)."""
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full(3, float(a))
    if a.shape != (3,):
        raise ValueError(f"{name} must be a scalar or 3 values (x, y, z), got {v!r}")
    for x in a:
        nonnegative(name, x)
    return a


@dataclass(frozen=True)
class SensorErrors:
    """Error statistics of one triad (SI; scalar = same on the three axes, or 3 values).

    Attributes
    ----------
    noise_density : float or (3,)
        White-noise density ``N`` (rad/s/√Hz or m/s²/√Hz); ``S = N²``.
    turn_on_sigma : float or (3,)
        1-σ turn-on bias (rad/s or m/s²), constant in a run.
    drift_sigma : float or (3,)
        Stationary σ of the Gauss–Markov drift = bias instability (rad/s or m/s²).
    drift_tau : float
        Correlation time of the Gauss–Markov drift (s).
    drift_model : str
        One of :data:`DRIFT_MODELS`.
    random_walk_density : float or (3,) or None
        ``K`` of the random-walk drift (unit/s/√Hz); ``None`` = ``drift_sigma √(2/τ)``.
    scale_factor_sigma : float or (3,)
        1-σ scale-factor error (dimensionless), constant in a run.
    """

    noise_density: float | tuple = 0.0
    turn_on_sigma: float | tuple = 0.0
    drift_sigma: float | tuple = 0.0
    drift_tau: float = math.inf
    drift_model: str = "gauss_markov"
    random_walk_density: float | tuple | None = None
    scale_factor_sigma: float | tuple = 0.0

    def __post_init__(self):
        for k in ("noise_density", "turn_on_sigma", "drift_sigma", "scale_factor_sigma"):
            _axis3(k, getattr(self, k))
        choice("drift_model", self.drift_model, DRIFT_MODELS)
        if self.drift_model == "gauss_markov" and \
                np.any(_axis3("drift_sigma", self.drift_sigma) > 0):
            positive("drift_tau", self.drift_tau)
        if self.random_walk_density is not None:
            _axis3("random_walk_density", self.random_walk_density)

    @property
    def rw_density(self) -> np.ndarray:
        """Random-walk density ``K`` (3,), default ``σ √(2/τ)``."""
        if self.random_walk_density is not None:
            return _axis3("random_walk_density", self.random_walk_density)
        sig = _axis3("drift_sigma", self.drift_sigma)
        return sig * math.sqrt(2.0 / self.drift_tau) if math.isfinite(self.drift_tau) else 0 * sig

    @property
    def white_psd(self) -> np.ndarray:
        """Two-sided PSD of the white noise ``S = N²`` (3,)."""
        return _axis3("noise_density", self.noise_density) ** 2

    @property
    def drift_psd(self) -> np.ndarray:
        """Intensity of the drift's driving noise (3,): ``2σ²/τ`` (Gauss–Markov) or ``K²``."""
        if self.drift_model == "gauss_markov":
            sig = _axis3("drift_sigma", self.drift_sigma)
            return 2 * sig**2 / self.drift_tau if math.isfinite(self.drift_tau) else 0 * sig
        if self.drift_model == "random_walk":
            return self.rw_density**2
        return np.zeros(3)


@dataclass(frozen=True)
class ImuParams:
    """Error statistics of the IMU: gyro (rad/s units) and accelerometer (m/s² units)."""

    gyro: SensorErrors = field(default_factory=SensorErrors)
    accel: SensorErrors = field(default_factory=SensorErrors)

    @classmethod
    def ideal(cls) -> "ImuParams":
        """Error-free IMU: the output equals the truth exactly."""
        return cls(SensorErrors(drift_model="none"), SensorErrors(drift_model="none"))

    def with_drift_model(self, model: str) -> "ImuParams":
        """The same statistics with another drift model for both triads."""
        return ImuParams(replace(self.gyro, drift_model=model),
                         replace(self.accel, drift_model=model))


def imu_params_from_scenario(scenario: Scenario, drift_model: str | None = None) -> ImuParams:
    """IMU error statistics of a scenario's ``[imu.gyro]`` / ``[imu.accel]`` tables, in SI.

    Conversions (constants of this module): °/s/√Hz × :data:`DEG`, °/h ×
    :data:`DEG_PER_HOUR`, °/s × :data:`DEG`, µg/√Hz and µg × :data:`MICRO_G`,
    mg × :data:`MILLI_G`, ppm × :data:`PPM`.  The bias instability is used as the
    stationary σ of the Gauss–Markov drift.

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario.
    drift_model : str, optional
        Drift model of both triads; default the scenario's ``level1.bias_model``.
    """
    g, a = scenario.imu.gyro, scenario.imu.accel
    model = drift_model or scenario.level1.bias_model
    model = choice("drift model", model, DRIFT_MODELS)
    gyro = SensorErrors(
        noise_density=nonnegative("imu.gyro.noise_density_dps_rthz",
                                  g.noise_density_dps_rthz) * DEG,
        turn_on_sigma=nonnegative("imu.gyro.turn_on_bias_dps", g.turn_on_bias_dps) * DEG,
        drift_sigma=nonnegative("imu.gyro.bias_instability_dph",
                                g.bias_instability_dph) * DEG_PER_HOUR,
        drift_tau=positive("imu.gyro.bias_correlation_time_s", g.bias_correlation_time_s),
        drift_model=model,
        scale_factor_sigma=nonnegative("imu.gyro.scale_factor_ppm", g.scale_factor_ppm) * PPM,
    )
    accel = SensorErrors(
        noise_density=nonnegative("imu.accel.noise_density_ug_rthz",
                                  a.noise_density_ug_rthz) * MICRO_G,
        turn_on_sigma=nonnegative("imu.accel.turn_on_bias_mg", a.turn_on_bias_mg) * MILLI_G,
        drift_sigma=nonnegative("imu.accel.bias_instability_ug",
                                a.bias_instability_ug) * MICRO_G,
        drift_tau=positive("imu.accel.bias_correlation_time_s", a.bias_correlation_time_s),
        drift_model=model,
        scale_factor_sigma=nonnegative("imu.accel.scale_factor_ppm", a.scale_factor_ppm) * PPM,
    )
    return ImuParams(gyro, accel)


# ---------------------------------------------------------------- processes
def gauss_markov(rng: np.random.Generator, n: int, sigma, tau: float, dt: float) -> np.ndarray:
    """Stationary first-order Gauss–Markov sequence, exact discretisation.

    .. math:: d_{k+1} = \\varphi d_k + w_k,\\quad \\varphi = e^{-dt/\\tau},\\quad
              w_k \\sim N(0, \\sigma^2(1-\\varphi^2)),\\quad d_0 \\sim N(0, \\sigma^2)

    Parameters
    ----------
    rng : numpy.random.Generator
    n : int
        Number of samples.
    sigma : float or ndarray, shape (m,)
        Stationary standard deviation of each of ``m`` independent channels.
    tau : float
        Correlation time (s).
    dt : float
        Sample interval (s).

    Returns
    -------
    ndarray, shape (n, m)
    """
    sig = np.atleast_1d(np.asarray(sigma, dtype=float))
    phi = math.exp(-positive("dt", dt) / positive("tau", tau))
    x = rng.standard_normal((n, sig.size))
    x[0] *= sig
    x[1:] *= sig * math.sqrt(-math.expm1(-2 * dt / tau))    # sqrt(1 - phi²), accurate for dt ≪ τ
    return scipy.signal.lfilter([1.0], [1.0, -phi], x, axis=0)


#: Largest RMS of the in-run drift's interpolation residual, as a fraction of its σ.
DRIFT_INTERP_REL = 0.01


def drift_knot_step(tau: float, dt: float, rel: float = DRIFT_INTERP_REL) -> int:
    """Samples between the drift's knots: ``M = max(1, ⌊2τ·rel²/dt⌋)``.

    The residual of linear interpolation between exact Gauss–Markov knots ``h = M dt``
    apart has the variance ``2f(1−f)(1 − e^{−h/τ})σ² ≤ σ² h/(2τ)`` at the fraction
    ``f`` of an interval (maximal at ``f = ½``), so its RMS stays within ``rel·σ``.
    """
    tau, dt = positive("tau", tau), positive("dt", dt)
    return max(1, int(math.floor(2.0 * tau * rel**2 / dt)))


def gauss_markov_knots(rng: np.random.Generator, n: int, sigma, tau: float, dt: float,
                       step: int, out: np.ndarray | None = None) -> np.ndarray:
    """Gauss–Markov sequence exact on every ``step``-th sample, linear in between.

    The knots ``d_{jM}`` are :func:`gauss_markov` at the interval ``M dt`` (``φ^M``);
    sample ``jM + i`` is ``(1 − i/M) d_{jM} + (i/M) d_{(j+1)M}``.  ``step = 1`` is
    :func:`gauss_markov` itself.  ``out`` (n, m), if given, receives the result.

    Returns
    -------
    ndarray, shape (n, m)
    """
    step = int(step)
    if step < 1:
        raise ValueError(f"step must be a positive integer, got {step}")
    if step == 1:
        d = gauss_markov(rng, n, sigma, tau, dt)
        if out is None:
            return d
        out[...] = d
        return out
    m = (n - 1) // step + 2                       # knots 0 .. m-1 cover samples 0 .. n-1
    k = gauss_markov(rng, m, sigma, tau, dt * step)
    if out is None:
        out = np.empty((n, k.shape[1]))
    elif out.shape != (n, k.shape[1]):
        raise ValueError(f"out must have shape {(n, k.shape[1])}, got {out.shape}")
    _interpolate_knots(k, step, out)
    return out


@numba.njit(cache=True)
def _interpolate_knots(k, step, out):  # pragma: no cover - compiled
    """``out[jM + i] = (1 − i/M) k[j] + (i/M) k[j+1]`` in one pass."""
    for s in range(out.shape[0]):
        j = s // step
        f = (s - j * step) / step
        for c in range(out.shape[1]):
            out[s, c] = k[j, c] * (1.0 - f) + k[j + 1, c] * f


def random_walk(rng: np.random.Generator, n: int, density, dt: float) -> np.ndarray:
    """Random walk ``d_0 = 0``, ``d_{k+1} = d_k + N(0, K² dt)`` (exact for ``ḋ = w``, ``S = K²``).

    Returns
    -------
    ndarray, shape (n, m) for ``density`` of shape (m,)
    """
    K = np.atleast_1d(np.asarray(density, dtype=float))
    x = rng.standard_normal((n, K.size)) * (K * math.sqrt(positive("dt", dt)))
    x[0] = 0.0
    return np.cumsum(x, axis=0)


# ---------------------------------------------------------------- outputs
@dataclass(frozen=True)
class ImuErrors:
    """Realised errors of ``R`` runs (for checking calibration against them).

    Attributes
    ----------
    gyro_turn_on, accel_turn_on : ndarray, shape (R, 3)
        Turn-on biases (rad/s, m/s²).
    gyro_scale, accel_scale : ndarray, shape (R, 3)
        Scale-factor errors (dimensionless).
    gyro_drift, accel_drift : ndarray, shape (R, n, 3)
        In-run bias drift (rad/s, m/s²).
    """

    gyro_turn_on: np.ndarray
    gyro_scale: np.ndarray
    gyro_drift: np.ndarray
    accel_turn_on: np.ndarray
    accel_scale: np.ndarray
    accel_drift: np.ndarray

    @property
    def gyro_bias(self) -> np.ndarray:
        """Total gyro bias ``b0 + d(t)``, shape (R, n, 3) (rad/s)."""
        return self.gyro_turn_on[:, None, :] + self.gyro_drift

    @property
    def accel_bias(self) -> np.ndarray:
        """Total accelerometer bias ``b0 + d(t)``, shape (R, n, 3) (m/s²)."""
        return self.accel_turn_on[:, None, :] + self.accel_drift


@dataclass(frozen=True)
class ImuOutput:
    """Simulated IMU measurements of ``R`` runs.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times (s), those of the truth.
    gyro : ndarray, shape (R, n, 3)
        Measured body rate FRD (rad/s).
    accel : ndarray, shape (R, n, 3)
        Measured specific force FRD (m/s²).
    errors : ImuErrors
    runs : ndarray of int, shape (R,)
        Run indices (the spawn-key entries) of the leading axis.
    rate_hz : float
    """

    time: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    errors: ImuErrors
    runs: np.ndarray
    rate_hz: float


def _rate_of(time: np.ndarray) -> float:
    d = np.diff(time)
    if d.size == 0 or np.any(d <= 0) or np.ptp(d) > 1e-9 * d.mean():
        raise ValueError("truth.time must be uniformly sampled and increasing")
    return 1.0 / float(d.mean())


def _triad(rng_of, truth_u: np.ndarray, dt: float, e: SensorErrors, prefix: str,
           meas: np.ndarray, drift: np.ndarray):
    """One triad of one run, written in place: ``meas`` (n, 3) and ``drift`` (n, 3).

    Returns the turn-on bias (3,) and the scale-factor error (3,).
    """
    sig0 = _axis3("turn_on_sigma", e.turn_on_sigma)
    sigs = _axis3("scale_factor_sigma", e.scale_factor_sigma)
    sigd = _axis3("drift_sigma", e.drift_sigma)
    N = _axis3("noise_density", e.noise_density)
    b0 = rng_of(prefix + "turn_on").standard_normal(3) * sig0 if np.any(sig0) else np.zeros(3)
    s = rng_of(prefix + "scale").standard_normal(3) * sigs if np.any(sigs) else np.zeros(3)
    if e.drift_model == "gauss_markov" and np.any(sigd):
        gauss_markov_knots(rng_of(prefix + "drift"), truth_u.shape[0], sigd, e.drift_tau, dt,
                           drift_knot_step(e.drift_tau, dt), out=drift)
    elif e.drift_model == "random_walk" and np.any(e.rw_density):
        drift[...] = random_walk(rng_of(prefix + "drift"), truth_u.shape[0], e.rw_density, dt)
    else:
        drift[...] = 0.0
    if np.any(N):
        rng_of(prefix + "white").standard_normal(out=meas)
    else:
        meas[...] = 0.0
    # sigma = N sqrt(f); one pass, same operations in the same order as
    # meas = meas * (N/√dt) + drift + b0 + u * (1 + s) evaluated left to right
    _compose(meas, N / math.sqrt(dt), drift, b0, truth_u, 1.0 + s)
    return b0, s


@numba.njit(cache=True)
def _compose(meas, scale, drift, b0, u, s1):  # pragma: no cover - compiled
    """``meas = ((meas·scale + drift) + b0) + u·s1`` per element, in place (IEEE, no
    contraction: bit-identical to the numpy expression, in one pass over memory)."""
    for i in range(meas.shape[0]):
        for c in range(3):
            meas[i, c] = ((meas[i, c] * scale[c] + drift[i, c]) + b0[c]) + u[i, c] * s1[c]


def simulate_imu(truth, params: ImuParams, seed: SeedLike,
                 runs: int | Sequence[int] = 1) -> ImuOutput:
    """Gyro and accelerometer measurements of a trajectory for a set of Monte Carlo runs.

    .. math:: \\tilde\\omega = (1+s_g)\\,\\omega_b + b_{g0} + d_g(t) + n_g,\\qquad
              \\tilde f = (1+s_a)\\,f_b + b_{a0} + d_a(t) + n_a

    with ``n ~ N(0, N² f)`` per sample (``S = N²``) and the drift of the module
    docstring.

    Parameters
    ----------
    truth : Truth
        Anything with ``time`` (n,), ``body_rate`` (n, 3) rad/s and
        ``specific_force`` (n, 3) m/s² (:class:`workbench.simulation.flight.Truth`).
    params : ImuParams
        Error statistics (:func:`imu_params_from_scenario`, :meth:`ImuParams.ideal`).
    seed : int, SeedSequence or Generator
        Root seed of the simulation; run ``r`` uses ``stream(seed, "imu", r, c)``.
    runs : int or sequence of int
        Number of runs (``0 .. runs-1``) or the run indices to generate; a chunk
        ``runs=range(a, b)`` reproduces exactly those runs of a one-shot call.

    Returns
    -------
    ImuOutput
        ``gyro`` and ``accel`` of shape (R, n, 3) and the realised errors.
    """
    time = finite_array("truth.time", truth.time, ndim=1)
    rate = _rate_of(time)
    dt = 1.0 / rate
    n = time.size
    om = finite_array("truth.body_rate", truth.body_rate, ndim=2, shape_tail=(3,))
    fb = finite_array("truth.specific_force", truth.specific_force, ndim=2, shape_tail=(3,))
    if om.shape[0] != n or fb.shape[0] != n:
        raise ValueError(f"truth arrays must have {n} samples, got body_rate {om.shape}, "
                         f"specific_force {fb.shape}")
    ids = run_ids(runs)
    R = ids.size
    gyro = np.empty((R, n, 3))
    accel = np.empty((R, n, 3))
    out = {k: np.zeros((R, 3)) for k in ("g0", "gs", "a0", "as")}
    gd = np.empty((R, n, 3))
    ad = np.empty((R, n, 3))
    om = np.ascontiguousarray(om)
    fb = np.ascontiguousarray(fb)
    for j, r in enumerate(ids):
        def rng_of(name, r=r):
            return generator(seed, "imu", int(r), COMPONENTS[name])
        out["g0"][j], out["gs"][j] = _triad(rng_of, om, dt, params.gyro, "gyro_", gyro[j], gd[j])
        out["a0"][j], out["as"][j] = _triad(rng_of, fb, dt, params.accel, "accel_", accel[j],
                                            ad[j])
    errors = ImuErrors(out["g0"], out["gs"], gd, out["a0"], out["as"], ad)
    return ImuOutput(time=time, gyro=gyro, accel=accel, errors=errors, runs=ids, rate_hz=rate)
