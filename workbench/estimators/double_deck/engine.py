"""The closed double deck: level 2's GNSS acceleration feeds level 1, which calibrates the IMU.

The paper's level 1 (``x̂ = x_GV − F(p)(x_GV − x_AV)``) evaluated, as
:mod:`workbench.estimators.level1.inertial` does, on gravity vectors in the frame
``I`` of the first sample propagated by the calibrated gyros, where the gyro
vertical is constant.  What closes the loop is the accelerometer vertical: between
two GNSS fixes ``j−1, j`` (period ``Δt``) the specific force integrated in ``I`` and
the GNSS velocity difference describe the same interval,

.. math::

    \\bar f_I = \\frac{1}{Δt}\\int C_{Ib}(f_b − \\hat b_a)\\,dt
              = R\\,(\\bar a_n − g_n) + C_{Ib}(b_a − \\hat b_a),
    \\qquad \\bar a_n = \\frac{V_j − V_{j−1}}{Δt},

so the AV corrected for the manoeuvre acceleration is the gravity vector
``x_AV = R̂ ā_n − f̄_I ≈ g d_I`` (``R̂``: NED → ``I`` from the estimated down
``d̂_I`` and the estimated north ``N̂_I``).  Matched averaging removes the lag a
differentiated GNSS velocity would carry; the estimate it gives belongs to the
middle of the interval, which does not matter in ``I`` (the vertical there is
constant).  ``F`` runs at the GNSS rate (Tustin sections); between fixes the
vertical is held in ``I`` and carried into the body by the gyros.  Four slow
channels, all first-order compensation loops (``κ = 1 − e^{−Δt/τ}``), and one
disconnection rule; no Kalman filter (the biases' start values may come from the
in-motion alignment of :mod:`workbench.estimators.double_deck.alignment`):

* **heading** — the horizontal kinematic acceleration seen in ``I``,
  ``h = f̄_I + g d̂_I`` projected on the horizontal, against ``R̂ ā_n``; the
  angle between them about ``d̂`` turns ``N̂`` with gain ``κ_ψ w``,
  ``w = min(1, |ā_h|²/a_0²)``: heading is observable only under horizontal
  acceleration (turns, speed changes), and only then is it needed (``R̂ ā_n``
  with ``ā_n = 0`` does not depend on it);
* **gyro bias across gravity** — as ``paper3_inertial_cal``: a residual bias turns
  ``I`` so that ``ḋ_I = b_I × d_I``; ``b̂ += κ_g C̄ᵀ(d̂ × Δd̂/Δt)`` — observable
  always, in straight flight and in turns (the AV is no longer disconnected);
* **gyro bias about gravity** — the heading channel's correction rate
  ``φ/Δt`` is ``b_I·d`` in steady state: ``b̂ += κ_g C̄ᵀ d̂ (φ/Δt)`` —
  observable when the heading is (under acceleration);
* **stale heading** — the yaw-gyro bias is not observable in straight flight, so the
  heading error grows there (``δψ = δb_d t``); the first horizontal acceleration
  after a long straight (``w > 1/2`` after more than ``stale_heading_s`` without)
  would put ``δψ |ā_h|`` into the AV.  The AV is disconnected (held at the
  estimate, ``x_AV = g d̂_I``: the paper's disconnection in turns) for
  ``turn_hold_s`` ≈ 3 τ_ψ, while the heading channel removes 95 % of ``δψ`` and,
  through its correction rate, the yaw-gyro bias channel learns ``δb_d`` (the
  channels keep running: freezing them during the hold was worse on NaveGo and in
  simulation);
* **accelerometer bias** — the body-frame residual between the measured specific
  force and the GNSS-derived one, ``r_b = C̄ᵀ(g d̂_I − x_AV)``, integrated,
  ``b̂_a += κ_a r_b``.  Its component along gravity is observable always; the
  horizontal components only as the heading changes: in straight flight a body-fixed
  bias is constant in ``I``, ``F`` passes it (``F(0) = 1``), the tilt absorbs it
  (``δθ = b_h/g``) and the residual vanishes; in a turn the bias rotates in ``I``
  at the yaw rate ``Ω`` and the residual keeps ``|1 − F(jΩ)|`` of it.

Inputs in SI: rad/s, m/s², s; NED GNSS velocity in m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from workbench.models import discretize
from workbench.models.double_deck import CLOSED_DECK, DoubleDeckConfig
from workbench.core.constants import G0
from workbench.core.kernels import coning_step, dcm
from workbench.core.validate import finite_array, positive

__all__ = ["DoubleDeckConfig", "CLOSED_DECK", "DoubleDeckResult", "DeckParams",
           "deck_parameters", "estimate_double_deck", "heading_observability",
           "yaw_from_down_north"]




def heading_observability(accel_ned: np.ndarray, a0: float = 1.0) -> np.ndarray:
    """``w = min(1, |a_h|²/a_0²)``: the weight of the heading channel, shape (m,).

    ``accel_ned`` (m/s², shape (m, 3)) is the GNSS kinematic acceleration; ``w`` is 0
    in unaccelerated flight (heading, horizontal accelerometer bias and the gyro bias
    about gravity unobservable) and 1 in a turn of more than ``a0`` (m/s²) centripetal.
    """
    a = np.asarray(accel_ned, float)
    return np.minimum(1.0, (a[:, 0] ** 2 + a[:, 1] ** 2) / a0 ** 2)


@dataclass
class DoubleDeckResult:
    """Output of :func:`estimate_double_deck`, at the IMU samples.

    Attributes
    ----------
    down : ndarray, shape (n, 3)
        Unit vector along gravity in the sensor axes.
    gyro_bias : ndarray, shape (n, 3)
        Gyro bias estimate (rad/s, sensor axes).
    accel_bias : ndarray, shape (n, 3)
        Accelerometer bias estimate (m/s², sensor axes).
    heading_weight : ndarray, shape (n,)
        ``w`` of the last GNSS update (0: heading unobservable, 1: fully).
    north : ndarray, shape (n, 3)
        Unit vector along the estimated north (horizontal) in the sensor axes: with
        ``down`` it gives the whole attitude, ``C_nb = [north; down × north; down]``
        (rows in sensor axes), and the heading :attr:`yaw`.
    """

    down: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    heading_weight: np.ndarray
    north: np.ndarray

    @property
    def yaw(self) -> np.ndarray:
        """Heading ψ (rad, shape (n,)) of ``C_nb = R_z(ψ) R_y(θ) R_x(φ)``:
        ``ψ = atan2(C_nb[1, 0], C_nb[0, 0])``, the sensor x axis's east and north parts."""
        return yaw_from_down_north(self.down, self.north)


def yaw_from_down_north(down: np.ndarray, north: np.ndarray) -> np.ndarray:
    """Heading ψ (rad) from the down and north unit vectors in sensor axes, shape (n, 3).

    The rows of ``C_nb`` are north, east ``= down × north`` and down in sensor axes,
    so ``ψ = atan2(e_x, n_x)`` (first column of ``C_nb``).  Shape (n,).
    """
    d = np.asarray(down, float)
    nn = np.asarray(north, float)
    e = np.cross(d, nn)
    return np.arctan2(e[..., 0], nn[..., 0])


class DeckParams(NamedTuple):
    """:class:`DoubleDeckConfig` compiled at the IMU and GNSS periods: the kernel's record.

    Plain numbers and one array (numba-friendly), built and checked by
    :func:`deck_parameters`, as :class:`~workbench.estimators.level1.plan.Level1Params`
    is for level 1.
    """

    dt: float
    """IMU sample period (s)."""
    dtg: float
    """GNSS period ``Δt`` (s, the median fix interval)."""
    sos: np.ndarray
    """``F(p)`` at ``Δt`` as second-order sections, shape (n_s, 6)."""
    gravity: float
    """Gravity magnitude ``g`` (m/s²)."""
    kg: float
    """Gyro-bias gain ``κ_g = 1 − exp(−Δt/τ_g)``."""
    ka: float
    """Accelerometer-bias gain ``κ_a``."""
    kp: float
    """Heading gain ``κ_ψ``."""
    a0: float
    """``a_0`` of the heading weight (m/s²)."""
    ks: float
    """Gain of the slow AV mean ``1 − exp(−Δt/τ_s)``."""
    hold: float
    """Stale-heading hold of the AV (s; 0: never)."""
    stale: float
    """Time without heading information after which a manoeuvre starts the hold (s)."""


def deck_parameters(config: DoubleDeckConfig, dt: float, dtg: float,
                    gravity: float = G0) -> DeckParams:
    """Checked kernel record of :func:`estimate_double_deck`.

    Parameters
    ----------
    config : DoubleDeckConfig
        The deck's settings (time constants in s, ``heading_accel`` in m/s²).
    dt, dtg : float
        IMU sample period and GNSS period (s).
    gravity : float
        Gravity magnitude (m/s²).

    Returns
    -------
    DeckParams
        The gains ``κ = −expm1(−Δt/τ)`` and the SOS of ``F`` at ``Δt``.

    Raises
    ------
    ValueError
        Naming the setting: non-positive ``T``, ``gravity``, ``stale_heading_s``, time
        constants or ``heading_accel``; negative or non-finite ``turn_hold_s``; an
        unknown filter.
    """
    if not isinstance(config, DoubleDeckConfig):
        raise TypeError(f"config must be a DoubleDeckConfig, got {type(config).__name__}")
    c = config
    positive("T", c.T)
    positive("gravity", gravity)
    positive("stale_heading_s", c.stale_heading_s)
    if not (math.isfinite(c.turn_hold_s) and c.turn_hold_s >= 0):
        raise ValueError(f"turn_hold_s must be finite and >= 0, got {c.turn_hold_s!r}")
    kg = -math.expm1(-dtg / positive("calibration_tau", c.calibration_tau))
    ka = -math.expm1(-dtg / positive("accel_bias_tau", c.accel_bias_tau))
    kp = -math.expm1(-dtg / positive("heading_tau", c.heading_tau))
    sos = np.ascontiguousarray(discretize.compensation_sos(c.filter, c.T, dtg))
    a0 = positive("heading_accel", c.heading_accel)
    ks = -math.expm1(-dtg / positive("accel_mean_tau", c.accel_mean_tau))
    return DeckParams(float(dt), float(dtg), sos, float(gravity), kg, ka, kp, a0, ks,
                      float(c.turn_hold_s), float(c.stale_heading_s))


def estimate_double_deck(t: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                         gnss_time: np.ndarray, gnss_velocity_ned: np.ndarray, *,
                         config: DoubleDeckConfig = CLOSED_DECK,
                         gravity: float = G0,
                         initial_down: np.ndarray | None = None,
                         initial_north: np.ndarray | None = None,
                         gyro_bias: np.ndarray | None = None,
                         accel_bias: np.ndarray | None = None,
                         ) -> DoubleDeckResult:
    """The closed double deck on uniformly sampled IMU data (see the module docstring).

    The settings are one record, :data:`CLOSED_DECK` by default (the deck the replay
    runs); change some with ``CLOSED_DECK.with_(T=2.0)``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniform, increasing IMU time (s).
    gyro, accel : ndarray, shape (n, 3)
        Angular rate (rad/s) and specific force (m/s²), sensor axes.
    gnss_time : ndarray, shape (m,)
        Increasing GNSS epochs (s), m >= 2.
    gnss_velocity_ned : ndarray, shape (m, 3)
        GNSS velocity (m/s, NED).
    config : DoubleDeckConfig
        The deck's settings (:class:`~workbench.models.double_deck.DoubleDeckConfig`):
        the compensation filter ``F(p)`` and its time constant ``T`` (s), run at the
        GNSS rate; the time constants (s) of the gyro-bias, accelerometer-bias and
        heading channels and of the slow mean of the corrected AV in ``I`` against
        which the horizontal accelerometer-bias residual is formed (a body-fixed bias
        rotates in ``I`` as the heading changes; the slow mean does not follow it);
        ``a_0`` (m/s²) of the heading weight (:func:`heading_observability`); and the
        stale-heading hold: the AV is disconnected for ``turn_hold_s`` (s) when
        horizontal acceleration (``w > 1/2``) appears after the heading has gone
        unobserved (``w ≤ 1/2``) for longer than ``stale_heading_s`` (s);
        ``turn_hold_s = 0`` never disconnects.
    gravity : float
        Local gravity magnitude (m/s², e.g. :func:`workbench.core.constants.normal_gravity`).
    initial_down, initial_north : ndarray, shape (3,), optional
        Initial down and north directions in the sensor axes (default: the first
        specific force's vertical; north: the sensor x axis levelled).
    gyro_bias : ndarray, shape (3,), optional
        Initial gyro bias (rad/s), e.g. of an initial rest.
    accel_bias : ndarray, shape (3,), optional
        Initial accelerometer bias (m/s²), e.g. of the in-motion alignment.

    Returns
    -------
    DoubleDeckResult

    Raises
    ------
    ValueError
        Non-finite or mis-shaped inputs, non-uniform IMU time, fewer than 2 GNSS
        fixes or unordered GNSS time, non-positive time constants.
    """
    t = finite_array("t", t, ndim=1)
    g = finite_array("gyro", gyro, ndim=2, shape_tail=(3,))
    f = finite_array("accel", accel, ndim=2, shape_tail=(3,))
    n = t.size
    if g.shape[0] != n or f.shape[0] != n or n < 2:
        raise ValueError(f"t {t.shape}, gyro {g.shape} and accel {f.shape} must have the same "
                         f"number (>= 2) of samples")
    dt = float((t[-1] - t[0]) / (n - 1))
    if not np.all(np.diff(t) > 0) or np.abs(np.diff(t) - dt).max() > 1e-3 * dt:
        raise ValueError("t must be uniformly spaced and increasing")
    tg = finite_array("gnss_time", gnss_time, ndim=1)
    vg = finite_array("gnss_velocity_ned", gnss_velocity_ned, ndim=2, shape_tail=(3,))
    if tg.size < 2 or vg.shape[0] != tg.size:
        raise ValueError(f"need >= 2 GNSS fixes with one velocity each, got {tg.size} times and "
                         f"{vg.shape[0]} velocities")
    if not np.all(np.diff(tg) > 0):
        raise ValueError("gnss_time must be strictly increasing")
    dtg = float(np.median(np.diff(tg)))
    p = deck_parameters(config, dt, dtg, gravity)
    d0 = -f[0] / np.linalg.norm(f[0]) if initial_down is None else \
        finite_array("initial_down", initial_down, ndim=1, shape_tail=(3,))
    d0 = d0 / np.linalg.norm(d0)
    n0 = np.array([1.0, 0.0, 0.0]) if initial_north is None else \
        finite_array("initial_north", initial_north, ndim=1, shape_tail=(3,))
    n0 = n0 - (n0 @ d0) * d0
    if np.linalg.norm(n0) < 1e-6:
        n0 = np.array([0.0, 1.0, 0.0]) - d0[1] * d0
    n0 = n0 / np.linalg.norm(n0)
    b0 = np.zeros(3) if gyro_bias is None else \
        finite_array("gyro_bias", gyro_bias, ndim=1, shape_tail=(3,))
    ba0 = np.zeros(3) if accel_bias is None else \
        finite_array("accel_bias", accel_bias, ndim=1, shape_tail=(3,))
    start = (np.array(d0, float), np.array(n0, float), np.array(b0, float),
             np.array(ba0, float))
    down, bg, ba, w, north = _kernel(np.ascontiguousarray(t), np.ascontiguousarray(g),
                                     np.ascontiguousarray(f), np.ascontiguousarray(tg),
                                     np.ascontiguousarray(vg), p, start)
    return DoubleDeckResult(down, bg, ba, w, north)


@numba.njit(cache=True)
def _cross(a, b, out):  # pragma: no cover - compiled
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@numba.njit(cache=True)
def _unit(a):  # pragma: no cover - compiled
    s = 1.0 / math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    for j in range(3):
        a[j] *= s


@numba.njit(cache=True)
def _kernel(t, G, F, tg, vg, p, start):  # noqa: C901  # pragma: no cover - compiled
    """One compiled sample loop, kept flat for numba.  ``p``: :class:`DeckParams`;
    ``start = (d0, n0, b0, ba0)``: initial down, north, gyro and accelerometer bias."""
    dt, dtg, sos, grav = p.dt, p.dtg, p.sos, p.gravity
    kg, ka, kp, a0, ks, hold, stale = p.kg, p.ka, p.kp, p.a0, p.ks, p.hold, p.stale
    d0, n0, b0, ba0 = start
    n = G.shape[0]
    m = tg.shape[0]
    ns = sos.shape[0]
    down = np.empty((n, 3))
    north = np.empty((n, 3))
    bias = np.empty((n, 3))
    abias = np.empty((n, 3))
    wout = np.zeros(n)
    z = np.zeros((ns, 2, 3))
    q = np.array([1.0, 0.0, 0.0, 0.0])
    C = np.eye(3)
    b = b0.copy()
    ba = ba0.copy()
    dI = d0.copy()
    nI = n0.copy()
    eI = np.empty(3)
    xgv = grav * d0
    xh = xgv.copy()
    xs = xgv.copy()         # slow mean of the corrected AV in I (accelerometer-bias channel)
    dv = np.zeros(3)        # integral of C (f - ba) dt over the current GNSS interval
    cs = np.zeros((3, 3))   # integral of C dt over the interval
    acc_t = 0.0
    tmp = np.empty(3)
    fprev = np.empty(3)
    for r in range(3):
        fprev[r] = F[0, r] - ba[r]
    xav = np.empty(3)
    u = np.empty(3)
    j = 0
    while j < m and tg[j] <= t[0]:
        j += 1
    last = j - 1            # index of the fix that opened the current interval (-1: none)
    w = 0.0
    age = 1e300             # time since the heading was last observed (w > 1/2)
    cut_end = -1e300        # the AV is disconnected until then
    for k in range(n):
        if k > 0:
            w0x, w0y, w0z = G[k - 1, 0] - b[0], G[k - 1, 1] - b[1], G[k - 1, 2] - b[2]
            w1x, w1y, w1z = G[k, 0] - b[0], G[k, 1] - b[1], G[k, 2] - b[2]
            coning_step(q, w0x, w0y, w0z, w1x, w1y, w1z, dt)
            dcm(q, C)
            for r in range(3):
                # trapezoid: the interval between samples k-1 and k, both ends in I
                fr = C[r, 0] * (F[k, 0] - ba[0]) + C[r, 1] * (F[k, 1] - ba[1]) + \
                    C[r, 2] * (F[k, 2] - ba[2])
                dv[r] += 0.5 * (fr + fprev[r]) * dt
                fprev[r] = fr
                for c in range(3):
                    cs[r, c] += C[r, c] * dt
            acc_t += dt
        if j < m and t[k] >= tg[j]:
            ok = last >= 0 and tg[j] - tg[last] < 2.5 * dtg and acc_t > 0.5 * dtg
            if ok:
                h = tg[j] - tg[last]
                an0 = (vg[j, 0] - vg[last, 0]) / h
                an1 = (vg[j, 1] - vg[last, 1]) / h
                an2 = (vg[j, 2] - vg[last, 2]) / h
                _cross(dI, nI, eI)
                # corrected AV (gravity vector in I) and the horizontal acceleration in I
                for r in range(3):
                    fr = dv[r] / acc_t
                    xav[r] = an0 * nI[r] + an1 * eI[r] + an2 * dI[r] - fr
                    tmp[r] = fr + grav * dI[r]
                hd = tmp[0] * dI[0] + tmp[1] * dI[1] + tmp[2] * dI[2]
                for r in range(3):
                    tmp[r] -= hd * dI[r]
                # heading channel: angle from predicted (an0 N + an1 E) to measured tmp
                pc = an0 * (tmp[0] * nI[0] + tmp[1] * nI[1] + tmp[2] * nI[2]) + \
                    an1 * (tmp[0] * eI[0] + tmp[1] * eI[1] + tmp[2] * eI[2])
                ps = an0 * (tmp[0] * eI[0] + tmp[1] * eI[1] + tmp[2] * eI[2]) - \
                    an1 * (tmp[0] * nI[0] + tmp[1] * nI[1] + tmp[2] * nI[2])
                a2 = an0 * an0 + an1 * an1
                w = a2 / (a2 + a0 * a0)
                phi = kp * ps / (max(pc, 0.0) + a0 * a0)
                cp, sp = math.cos(phi), math.sin(phi)
                for r in range(3):
                    nI[r] = cp * nI[r] + sp * eI[r]
                # stale heading: hold the AV at the estimate while the heading converges
                if w > 0.5:
                    if age > stale and hold > 0:
                        cut_end = t[k] + hold
                    age = 0.0
                else:
                    age += h
                if t[k] < cut_end:
                    for r in range(3):
                        xav[r] = grav * dI[r]
                # level 1: x = x_GV - F(x_GV - x_AV) at the GNSS rate
                for r in range(3):
                    x = xgv[r] - xav[r]
                    for s in range(ns):
                        y = sos[s, 0] * x + z[s, 0, r]
                        z[s, 0, r] = sos[s, 1] * x - sos[s, 4] * y + z[s, 1, r]
                        z[s, 1, r] = sos[s, 2] * x - sos[s, 5] * y
                        x = y
                    xh[r] = xgv[r] - x
                for r in range(3):
                    u[r] = dI[r]
                    tmp[r] = xh[r]
                _unit(tmp)
                for r in range(3):
                    dI[r] = tmp[r]
                # keep N horizontal
                nd = nI[0] * dI[0] + nI[1] * dI[1] + nI[2] * dI[2]
                for r in range(3):
                    nI[r] -= nd * dI[r]
                _unit(nI)
                # gyro bias: across gravity d x dd/dt, about gravity d * phi/dt (in I)
                for r in range(3):
                    u[r] = (dI[r] - u[r]) / h
                _cross(dI, u, tmp)
                for r in range(3):
                    tmp[r] += dI[r] * phi / h
                # accelerometer-bias residual (in I): across gravity, the slow mean of the
                # AV minus the AV (a body-fixed bias rotates in I as the heading changes);
                # along gravity, g minus the AV's vertical component
                for r in range(3):
                    xs[r] += ks * (xav[r] - xs[r])
                vd = grav - (xav[0] * dI[0] + xav[1] * dI[1] + xav[2] * dI[2])
                sd = (xs[0] - xav[0]) * dI[0] + (xs[1] - xav[1]) * dI[1] + \
                    (xs[2] - xav[2]) * dI[2]
                for r in range(3):
                    u[r] = w * (xs[r] - xav[r] - sd * dI[r]) + vd * dI[r]
                for c in range(3):
                    sg = 0.0
                    sa = 0.0
                    for r in range(3):
                        sg += cs[r, c] / acc_t * tmp[r]
                        sa += cs[r, c] / acc_t * u[r]
                    b[c] += kg * sg
                    ba[c] += ka * sa
            last = j
            j += 1
            while j < m and tg[j] <= t[k]:
                last = j
                j += 1
            for r in range(3):
                dv[r] = 0.0
                for c in range(3):
                    cs[r, c] = 0.0
            acc_t = 0.0
        for r in range(3):
            down[k, r] = C[0, r] * dI[0] + C[1, r] * dI[1] + C[2, r] * dI[2]
            north[k, r] = C[0, r] * nI[0] + C[1, r] * nI[1] + C[2, r] * nI[2]
            bias[k, r] = b[r]
            abias[k, r] = ba[r]
        wout[k] = w
    return down, bias, abias, wout, north
