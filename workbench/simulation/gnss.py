"""GNSS receiver model: NED position and velocity fixes, vectorised over Monte Carlo runs.

Model of the fix at epoch ``t_j = j / f_gnss`` (``j = 0, 1, ...`` within the truth's span)::

    p_j = p(t_j − L) + e_p,j + g_j        v_j = v(t_j − L) + e_v,j + h_j

* ``e_p``, ``e_v``: white, per axis N(0, σ_x²), N(0, σ_v²) (the down axis scaled by
  ``vertical_scale``).  As intensities of the continuous-time equivalent
  (package convention ``S = σ²/f``): ``R_x = σ_x²/f``, ``R_v = σ_v²/f``.
* ``g``: optional first-order Gauss–Markov position error of stationary σ_g and
  correlation time τ_g, exactly discretised at the GNSS rate
  (``φ = exp(−1/(f τ_g))``, drive variance ``σ_g²(1 − φ²)``, stationary start).
  In continuous time ``ġ = −g/τ_g + w``, ``E[w w'] = 2σ_g²/τ_g δ``.
* ``h``: optional Gauss–Markov velocity error (σ_h, τ_h), modelled likewise.
* ``L``: latency; the truth at ``t_j − L`` is interpolated by cubic Hermite
  splines (position with the velocity as derivative, velocity with the
  acceleration), exact at the truth's samples.  Epochs with ``t_j − L`` before
  the first truth sample are invalid.
* Outages: epochs with ``start <= t_j < end`` for any window are invalid.

Invalid epochs are flagged in ``valid`` and their ``pos`` / ``vel`` are set to
``invalid_fill`` (default NaN, so an estimator that uses them fails loudly).
The noise of every epoch is drawn whatever its validity, so adding an outage
changes no other epoch's numbers.

Random streams (see :mod:`workbench.simulation`): run ``r``, component ``c`` of
:data:`COMPONENTS` draw from ``stream(seed, "gnss", r, c)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from workbench.simulation import SeedLike, generator, run_ids
from workbench.simulation.sensors import gauss_markov
from workbench.core.validate import finite_array, nonnegative, positive
from workbench.scenario import Scenario

__all__ = ["COMPONENTS", "GnssParams", "GnssOutput", "gnss_params_from_scenario", "simulate_gnss"]

#: Component index of each random source in the GNSS spawn key ``(2, run, c)``.
COMPONENTS = {"pos_white": 0, "vel_white": 1, "pos_gm": 2, "vel_gm": 3}


@dataclass(frozen=True)
class GnssParams:
    """GNSS error statistics (SI).

    Attributes
    ----------
    rate : float
        Fix rate ``f`` (Hz).
    position_sigma : float
        White position noise σ_x per axis per fix (m).
    velocity_sigma : float
        White velocity noise σ_v per axis per fix (m/s).
    gm_position_sigma : float
        Stationary σ of the Gauss–Markov position error (m); 0 = off.
    gm_position_tau : float
        Its correlation time (s).
    gm_velocity_sigma : float
        Stationary σ of the Gauss–Markov velocity error (m/s); 0 = off.
    gm_velocity_tau : float
        Its correlation time (s).
    latency : float
        The fix stamped ``t`` reports the truth at ``t - latency`` (s).
    outages : tuple of (start, end)
        Windows without fixes (s).
    vertical_scale : float
        Factor on every σ of the down axis (1 = same as horizontal).
    """

    rate: float = 5.0
    position_sigma: float = 0.0
    velocity_sigma: float = 0.0
    gm_position_sigma: float = 0.0
    gm_position_tau: float = 60.0
    gm_velocity_sigma: float = 0.0
    gm_velocity_tau: float = 60.0
    latency: float = 0.0
    outages: tuple[tuple[float, float], ...] = ()
    vertical_scale: float = 1.0

    def __post_init__(self):
        positive("gnss rate", self.rate)
        nonnegative("gnss position_sigma", self.position_sigma)
        nonnegative("gnss velocity_sigma", self.velocity_sigma)
        nonnegative("gnss gm_position_sigma", self.gm_position_sigma)
        if self.gm_position_sigma > 0:
            positive("gnss gm_position_tau", self.gm_position_tau)
        nonnegative("gnss gm_velocity_sigma", self.gm_velocity_sigma)
        if self.gm_velocity_sigma > 0:
            positive("gnss gm_velocity_tau", self.gm_velocity_tau)
        nonnegative("gnss latency", self.latency)
        nonnegative("gnss vertical_scale", self.vertical_scale)
        for i, w in enumerate(self.outages):
            if len(w) != 2:
                raise ValueError(f"gnss outage {i} must be [start, end], got {w!r}")
            a = nonnegative(f"gnss outage {i} start", w[0])
            b = positive(f"gnss outage {i} end", w[1])
            if b <= a:
                raise ValueError(f"gnss outage {i} must end after it starts, got {list(w)!r}")

    @property
    def R_x(self) -> float:
        """Intensity of the white position noise ``σ_x²/f`` (m²·s)."""
        return self.position_sigma**2 / self.rate

    @property
    def R_v(self) -> float:
        """Intensity of the white velocity noise ``σ_v²/f`` (m²/s)."""
        return self.velocity_sigma**2 / self.rate

    @classmethod
    def ideal(cls, rate: float = 5.0) -> "GnssParams":
        """Error-free receiver: fixes equal the truth at the epochs."""
        return cls(rate=rate)


def gnss_params_from_scenario(scenario: Scenario) -> GnssParams:
    """GNSS statistics of a scenario's ``[gnss]`` table (already SI; outages as [start, end] s)."""
    g = scenario.gnss
    outages = g.outages_s
    if not isinstance(outages, (list, tuple)):
        raise ValueError(f"gnss.outages_s must be a list of [start, end] windows, got {outages!r}")
    for i, w in enumerate(outages):
        if not isinstance(w, (list, tuple)):
            raise ValueError(f"gnss.outages_s[{i}] must be [start, end], got {w!r}")
    return GnssParams(
        rate=positive("gnss.rate_hz", g.rate_hz),
        position_sigma=nonnegative("gnss.position_sigma_m", g.position_sigma_m),
        velocity_sigma=nonnegative("gnss.velocity_sigma_mps", g.velocity_sigma_mps),
        gm_position_sigma=nonnegative("gnss.gm_position_sigma_m", g.gm_position_sigma_m),
        gm_position_tau=positive("gnss.gm_position_tau_s", g.gm_position_tau_s),
        gm_velocity_sigma=nonnegative("gnss.gm_velocity_sigma_mps", g.gm_velocity_sigma_mps),
        gm_velocity_tau=positive("gnss.gm_velocity_tau_s", g.gm_velocity_tau_s),
        latency=nonnegative("gnss.latency_s", g.latency_s),
        outages=tuple((float(w[0]), float(w[1])) if len(w) == 2 else tuple(w) for w in outages),
    )


@dataclass(frozen=True)
class GnssOutput:
    """Simulated fixes of ``R`` runs at ``m`` epochs.

    Attributes
    ----------
    time : ndarray, shape (m,)
        Epoch time stamps ``t_j`` (s).
    pos, vel : ndarray, shape (R, m, 3)
        Reported NED position (m) and velocity (m/s); ``invalid_fill`` where not valid.
    valid : ndarray of bool, shape (m,)
        False during outages and before the first latency-delayed truth.
    imu_index : ndarray of int, shape (m,)
        Index of the first truth/IMU sample at or after ``t_j`` (the fix becomes
        usable there); equals ``t_j * f_imu`` when the rates divide.
    pos_noise, vel_noise : ndarray, shape (R, m, 3)
        Realised receiver errors w.r.t. the truth at ``t_j - latency``
        (white + Gauss–Markov each).
    pos_gm : ndarray, shape (R, m, 3)
        Gauss–Markov part of ``pos_noise``.
    vel_gm : ndarray, shape (R, m, 3)
        Gauss–Markov part of ``vel_noise``.
    pos_error, vel_error : ndarray, shape (R, m, 3)
        Total error w.r.t. the truth at the stamp ``t_j`` (includes the latency
        effect): what an estimator that ignores latency sees.
    runs : ndarray of int, shape (R,)
    rate_hz : float
    """

    time: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    valid: np.ndarray
    imu_index: np.ndarray
    pos_noise: np.ndarray
    vel_noise: np.ndarray
    pos_gm: np.ndarray
    vel_gm: np.ndarray
    pos_error: np.ndarray
    vel_error: np.ndarray
    runs: np.ndarray
    rate_hz: float


def simulate_gnss(truth, params: GnssParams, seed: SeedLike, runs: int | Sequence[int] = 1, *,
                  invalid_fill: float | None = np.nan) -> GnssOutput:
    """GNSS fixes of a trajectory for a set of Monte Carlo runs (model in the module docstring).

    Parameters
    ----------
    truth : Truth
        Anything with ``time`` (n,), ``position``, ``velocity``, ``acceleration`` (n, 3), NED.
    params : GnssParams
        Receiver statistics (:func:`gnss_params_from_scenario`, :meth:`GnssParams.ideal`).
    seed : int, SeedSequence or Generator
        Root seed of the simulation; run ``r`` uses ``stream(seed, "gnss", r, c)``.
    runs : int or sequence of int
        Number of runs or the run indices (chunks reproduce a one-shot call).
    invalid_fill : float or None
        Value written to ``pos`` / ``vel`` at invalid epochs; ``None`` keeps the
        simulated numbers.

    Returns
    -------
    GnssOutput
    """
    t = finite_array("truth.time", truth.time, ndim=1)
    if t.size < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("truth.time must be increasing with at least 2 samples")
    P = finite_array("truth.position", truth.position, ndim=2, shape_tail=(3,))
    V = finite_array("truth.velocity", truth.velocity, ndim=2, shape_tail=(3,))
    A = finite_array("truth.acceleration", truth.acceleration, ndim=2, shape_tail=(3,))
    f_imu = (t.size - 1) / (t[-1] - t[0])
    if params.rate > f_imu * (1 + 1e-9):
        raise ValueError(f"gnss rate {params.rate!r} Hz exceeds the truth rate {f_imu!r} Hz")
    eps = 1e-9 / f_imu
    j0 = math.ceil(t[0] * params.rate - 1e-9)
    j1 = math.floor(t[-1] * params.rate + 1e-9)
    time = np.arange(j0, j1 + 1) / params.rate
    m = time.size
    imu_index = np.minimum(np.searchsorted(t, time - eps, side="left"), t.size - 1)
    on = np.abs(t[imu_index] - time) <= eps
    time[on] = t[imu_index[on]]            # stamps on IMU samples use the IMU's own time values
    tr = time - params.latency
    valid = tr >= t[0] - eps
    for a, b in params.outages:
        valid &= ~((time >= a - eps) & (time < b - eps))
    sp_p = CubicHermiteSpline(t, P, V, axis=0)
    sp_v = CubicHermiteSpline(t, V, A, axis=0)

    def truth_at(times):
        """Truth position/velocity at ``times``: exact on truth samples, Hermite between."""
        tc = np.clip(times, t[0], t[-1])
        p, v = sp_p(tc), sp_v(tc)
        k = np.clip(np.rint((tc - t[0]) * f_imu).astype(int), 0, t.size - 1)
        on = np.abs(t[k] - tc) <= eps
        p[on], v[on] = P[k[on]], V[k[on]]
        return p, v

    p_true, v_true = truth_at(tr)

    ids = run_ids(runs)
    R = ids.size
    scale = np.array([1.0, 1.0, params.vertical_scale])
    pos_w = np.zeros((R, m, 3))
    vel_w = np.zeros((R, m, 3))
    pos_gm = np.zeros((R, m, 3))
    vel_gm = np.zeros((R, m, 3))
    for i, r in enumerate(ids):
        r = int(r)
        if params.position_sigma > 0:
            pos_w[i] = generator(seed, "gnss", r, COMPONENTS["pos_white"]).standard_normal((m, 3)) \
                * (params.position_sigma * scale)
        if params.velocity_sigma > 0:
            vel_w[i] = generator(seed, "gnss", r, COMPONENTS["vel_white"]).standard_normal((m, 3)) \
                * (params.velocity_sigma * scale)
        if params.gm_position_sigma > 0:
            pos_gm[i] = gauss_markov(generator(seed, "gnss", r, COMPONENTS["pos_gm"]), m,
                                     params.gm_position_sigma * scale, params.gm_position_tau,
                                     1.0 / params.rate)
        if params.gm_velocity_sigma > 0:
            vel_gm[i] = gauss_markov(generator(seed, "gnss", r, COMPONENTS["vel_gm"]), m,
                                     params.gm_velocity_sigma * scale, params.gm_velocity_tau,
                                     1.0 / params.rate)
    pos_noise = pos_w + pos_gm
    vel_noise = vel_w + vel_gm
    pos = p_true + pos_noise
    vel = v_true + vel_noise
    p_stamp, v_stamp = (p_true, v_true) if params.latency == 0 else truth_at(time)
    pos_error = pos - p_stamp
    vel_error = vel - v_stamp
    if invalid_fill is not None:
        pos[:, ~valid] = invalid_fill
        vel[:, ~valid] = invalid_fill
    return GnssOutput(time=time, pos=pos, vel=vel, valid=valid, imu_index=imu_index,
                      pos_noise=pos_noise, vel_noise=vel_noise, pos_gm=pos_gm, vel_gm=vel_gm,
                      pos_error=pos_error, vel_error=vel_error, runs=ids, rate_hz=params.rate)
