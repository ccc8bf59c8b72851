"""The paper's compensation formula evaluated in a gyro-propagated (quasi-inertial) frame.

The paper writes the level-1 estimate as ``x̂ = x_GV − F(p)(x_GV − x_AV)`` for
small angles of a nearly level vehicle, where body axes and level axes almost
coincide.  For a sensor that turns through large angles (the BROAD trials, a
hand-held or vibrating device) the linear filter ``F(p)`` must act on vector
components in a frame that does *not* turn with the sensor, or the filter mixes
components as the body rotates (a disturbance at ω appears at ω ± Ω, and the
filter state points the wrong way after a fast rotation).

Frame ``I`` is the sensor frame at the first sample, propagated by the gyros:
``q_k`` (sensor → I) from :func:`workbench.core.geometry.integrate_body_rates`
(coning-corrected, O(dt²)).  In ``I`` the gyro vertical is *constant* — that is
what integrating the gyros means — so with gravity vectors (m/s², pointing down)

.. math::

    x_{GV} = -f_I(t_0), \\qquad x_{AV}(t) = -f_I(t) = -q_k\\, f_b(t)\\, q_k^*,

    \\hat x_I = x_{GV} - F(p)\\,\\bigl(x_{GV} - x_{AV}\\bigr),
    \\qquad \\hat d_b = q_k^*\\, \\frac{\\hat x_I}{|\\hat x_I|}\\, q_k ,

the paper's formula verbatim, per component, with ``F`` discretised by Tustin
(:func:`workbench.models.discretize.compensation_sos`: second-order sections,
no loss of DC gain for long ``T``).  Gravity *vectors* are filtered,
not unit vectors: the mean of the specific force over a window is gravity plus
``Δv/Δt`` of the translation, which vanishes for back-and-forth motion, while
the mean of unit vectors does not.

Gyro drift rotates ``I`` slowly against the world, so the true vertical in ``I``
drifts; for a constant rate about a fixed axis that is a ramp in each small-angle
component, which filter (1) rejects in steady state (``1 − F`` has a double zero
at ``p = 0``).  A constant gyro bias known from an initial rest (``gyro_bias``)
is removed first.  The linearised transfer function from AV error to estimate is
``F(p)``, as in the paper's scheme (tested for a non-rotating sensor, where the two
forms coincide exactly).

:func:`estimate_inertial` is the plain formula (vectorised: ``sosfilt``).
:func:`estimate_inertial_scheme` adds the rest of the paper's level 1, run sample by
sample (numba):

* **turn disconnection** — while the calibrated rate about the estimated vertical
  exceeds the threshold, the filter is not stepped and ``x̂_I`` is held: the
  vertical is then carried by the gyros alone (in ``I`` a held ``x̂_I`` *is* the
  gyro-propagated vertical), and the filter resumes from its frozen state;
* **in-flight gyro calibration** — with a residual bias ``b`` the frame ``I``
  turns at ``b`` against the world, so the vertical seen in ``I`` moves as
  ``ḋ_I = b_I × d_I``; the bias across the vertical is ``d_I × ḋ_I``, estimated
  from the filtered vertical's rate and fed back to the gyros through a
  first-order low-pass of time constant ``τ`` (``b̂ += κ·Cᵀ(d̂_I × Δd̂_I/dt)``,
  ``κ = 1 − e^{−dt/τ}``),
  the analogue of the paper's ``ω̂ ≈ dϑ̂/dt``; frozen in turns.  The bias
  component along gravity is unobservable from the vertical and stays as it is;
* **turn low-pass and hysteresis** (optional, ``turn_tau``, ``turn_release``) — the
  tested rate ``r_k = (ω_k − b̂)·d̂_{k−1}`` is low-passed,
  ``r̄_k = (1−β) r̄_{k−1} + β r_k``, ``β = 1 − e^{−dt/τ_t}``,
  ``r̄_0 = (ω_0 − b̂_0)·d̂_0``; a turn starts when ``|r̄_k|`` exceeds the threshold
  and ends when it falls to ``turn_release`` or below
  (``s_k = |r̄_k| > (r_off if s_{k−1} else r_on)``), as in the body-frame engine
  (:mod:`workbench.estimators.level1`);
* **acceleration gate** (optional, ``accel_gate``, ``angle_gate``, ``gate_timeout``,
  ``gate_tau``) — ``f`` low-passed in ``I`` (the frame does not turn with the sensor, so
  this is the body engine's rotation-compensated low-pass),
  ``f̄_k = (1−α) f̄_{k−1} + α C_k f_k``, ``α = 1 − e^{−dt/τ_g}``, ``f̄_0 = f_0``; the
  condition ``G_k = | |f̄_k| − g | > a_gate ∨ ∠(−f̄_k, d̂_{I,k−1}) > ε_gate`` (the
  a-priori estimate in ``I`` is the held ``d̂_{I,k−1}``, tested as
  ``−f̄·d̂ < |f̄| cos ε``) cuts the AV like a turn, for at most
  ``N = max(1, round(timeout/dt))`` consecutive samples of ``G``, then the AV is
  reconnected until ``G`` clears; the calibration is frozen whenever ``G_k`` holds.

With the optional settings at their defaults the recursion is the single raw
threshold above, bit for bit.  The settings travel as one frozen record,
:class:`SchemeSettings` (:data:`PLAIN_SCHEME`: all off), and reach the kernel as one
record of discrete parameters, :class:`SchemeParameters`, built by
:func:`scheme_parameters` (:meth:`SchemeSettings.parameters`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import NamedTuple

import numba
import numpy as np
import scipy.signal

from workbench.core.kernels import coning_step, dcm
from workbench.models import discretize
from workbench.core.geometry import integrate_body_rates, quat_to_dcm
from workbench.core.validate import finite_array, positive
from workbench.core.constants import G0

__all__ = ["estimate_inertial", "estimate_inertial_scheme", "initial_rest_bias",
           "SchemeSettings", "PLAIN_SCHEME", "SchemeParameters", "scheme_parameters"]


def _check_inputs(t, gyro, accel):
    """Checked (t, gyro, accel, dt): finite, (n, 3), uniform increasing time, non-zero f."""
    t = finite_array("t", t, ndim=1)
    n = t.size
    g = finite_array("gyro", gyro, ndim=2, shape_tail=(3,))
    f = finite_array("accel", accel, ndim=2, shape_tail=(3,))
    if g.shape[0] != n or f.shape[0] != n or n < 2:
        raise ValueError(f"t {t.shape}, gyro {g.shape} and accel {f.shape} must have the same "
                         f"number (>= 2) of samples")
    d = np.diff(t)
    dt = float((t[-1] - t[0]) / (n - 1))
    if not np.all(d > 0) or np.abs(d - dt).max() > 1e-3 * dt:
        raise ValueError("t must be uniformly spaced and increasing")
    if np.any(np.einsum("ij,ij->i", f, f) < 1e-12):
        raise ValueError("accel is (numerically) zero on some samples: no accelerometer vertical")
    return t, g, f, dt


def estimate_inertial(t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, *,
                      filter: str = "paper3", T: float = 1.0,
                      gyro_bias: np.ndarray | None = None) -> np.ndarray:
    """Down vector in the sensor axes from the paper's formula in frame ``I``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniformly spaced sample times (s).
    gyro : ndarray, shape (n, 3)
        Angular rate in the sensor axes (rad/s).
    accel : ndarray, shape (n, 3)
        Specific force in the sensor axes (m/s²).
    filter : str
        Registered compensation filter ``F(p)`` (:mod:`workbench.models.filters`).
    T : float
        Its time constant (s).
    gyro_bias : ndarray, shape (3,), optional
        Constant gyro bias subtracted first (rad/s), e.g. :func:`initial_rest_bias`.

    Returns
    -------
    ndarray, shape (n, 3)
        Unit vector along gravity (down) in the sensor axes.
    """
    t, g, f, dt = _check_inputs(t, gyro, accel)
    positive("T", T)
    if gyro_bias is not None:
        g = g - finite_array("gyro_bias", gyro_bias, ndim=1, shape_tail=(3,))
    C = quat_to_dcm(integrate_body_rates(np.array([1.0, 0.0, 0.0, 0.0]), g, dt))  # sensor -> I
    x_av = -np.einsum("nij,nj->ni", C, f)
    x_gv = x_av[0]
    sos = discretize.compensation_sos(filter, T, dt)
    x = x_gv - scipy.signal.sosfilt(sos, x_gv - x_av, axis=0)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return np.einsum("nji,nj->ni", C, x)


def initial_rest_bias(gyro: np.ndarray, rest: np.ndarray, rate_hz: float,
                      within_s: float = 30.0, min_s: float = 2.0) -> np.ndarray | None:
    """Mean gyro rate over the rest samples of the first ``within_s`` seconds.

    The start-up calibration any IMU user does before moving; causal (it uses
    only samples before the motion starts).  Returns None when there are fewer
    than ``min_s`` seconds of rest there.
    """
    g = finite_array("gyro", gyro, ndim=2, shape_tail=(3,))
    rest = np.asarray(rest, dtype=bool)
    if rest.shape != (g.shape[0],):
        raise ValueError(f"rest must have shape ({g.shape[0]},), got {rest.shape}")
    k = min(g.shape[0], int(round(positive("within_s", within_s) * positive("rate_hz", rate_hz))))
    m = rest[:k]
    if m.sum() < min_s * rate_hz:
        return None
    return g[:k][m].mean(axis=0)


class SchemeParameters(NamedTuple):
    """Discrete parameters of :func:`estimate_inertial_scheme`'s kernel (one record).

    Built by :func:`scheme_parameters`; a negative value switches a test off.

    Attributes
    ----------
    kcal : float
        Calibration gain ``κ = 1 − exp(−dt/τ)``; 0: no calibration.
    turn_on, turn_off : float
        Turn threshold and release on ``|r̄|`` (rad/s); ``turn_on < 0``: no turn test.
    turn_beta : float
        Low-pass coefficient ``β = 1 − exp(−dt/τ_t)`` of the turn test (1: raw rate).
    accel_gate : float
        ``a_gate`` (m/s²); < 0: no magnitude test.
    gravity : float
        ``g`` the magnitude test compares ``|f̄|`` with (m/s²).
    cos_angle_gate : float
        ``cos ε_gate``; < −1: no angle test.
    gate_max : int
        Longest gate cut in samples ``N``; < 0: no timeout.
    gate_alpha : float
        Low-pass coefficient ``α = 1 − exp(−dt/τ_g)`` of ``f`` for the gate (1: raw).
    """

    kcal: float
    turn_on: float
    turn_off: float
    turn_beta: float
    accel_gate: float
    gravity: float
    cos_angle_gate: float
    gate_max: int
    gate_alpha: float

    @property
    def gating(self) -> bool:
        """True when either gate test is on."""
        return self.accel_gate >= 0.0 or self.cos_angle_gate >= -1.0


def _lowpass_coefficient(name: str, tau: float | None, dt: float) -> float:
    return 1.0 if tau is None else float(-math.expm1(-dt / positive(name, tau)))


def scheme_parameters(dt: float, *, calibration_tau: float | None = None,
                      turn_threshold: float | None = None, turn_tau: float | None = None,
                      turn_release: float | None = None, accel_gate: float | None = None,
                      angle_gate: float | None = None, gate_timeout: float | None = None,
                      gate_tau: float | None = None, gravity: float = G0,
                      ) -> SchemeParameters:
    """Checked kernel record of :func:`estimate_inertial_scheme` at the sample period ``dt``.

    Parameters
    ----------
    dt : float
        Sample period (s).
    calibration_tau, turn_threshold, turn_tau, turn_release, accel_gate, angle_gate, \
gate_timeout, gate_tau, gravity
        As :class:`SchemeSettings` (s, rad/s, s, rad/s, m/s², rad, s, s) and gravity for
        the magnitude test (m/s²).

    Returns
    -------
    SchemeParameters
        ``κ = −expm1(−dt/τ)``, ``β = −expm1(−dt/τ_t)``, ``α = −expm1(−dt/τ_g)``,
        ``cos ε_gate``, ``N = max(1, round(timeout/dt))``: what the compiled kernel and the
        exported C use.
    """
    dt = positive("dt", dt)
    kcal = 0.0 if calibration_tau is None else \
        -math.expm1(-dt / positive("calibration_tau", calibration_tau))
    thr = -1.0 if turn_threshold is None else positive("turn_threshold", turn_threshold)
    rel = thr if turn_release is None else positive("turn_release", turn_release)
    if thr >= 0.0 and rel > thr:
        raise ValueError(f"turn_release must not exceed turn_threshold={thr!r} rad/s, "
                         f"got {turn_release!r}")
    if thr < 0.0:               # no turn test: release and low-pass are not used
        rel = thr
    agate = -1.0 if accel_gate is None else positive("accel_gate", accel_gate)
    if angle_gate is None:
        cgate = -2.0
    else:
        eps = positive("angle_gate", angle_gate)
        if not eps < math.pi:
            raise ValueError(f"angle_gate must be below pi rad, got {angle_gate!r}")
        cgate = math.cos(eps)
    nmax = -1 if gate_timeout is None else \
        max(1, int(round(positive("gate_timeout", gate_timeout) / dt)))
    return SchemeParameters(float(kcal), float(thr), float(rel),
                            _lowpass_coefficient("turn_tau", turn_tau, dt),
                            float(agate), float(positive("gravity", gravity)), float(cgate),
                            int(nmax), _lowpass_coefficient("gate_tau", gate_tau, dt))


@dataclass(frozen=True)
class SchemeSettings:
    """The settings of :func:`estimate_inertial_scheme` beyond ``F`` and ``T``: one record.

    Every setting is off by default (None); :meth:`parameters` checks them and compiles
    them into the kernel's :class:`SchemeParameters` at a sample period.

    Attributes
    ----------
    scheme : SchemeSettings
        The calibration, turn-disconnection and gate settings (:class:`SchemeSettings`;
        default :data:`PLAIN_SCHEME`, all off), e.g.
        ``SchemeSettings(calibration_tau=20.0, turn_threshold=0.2)``.
    """

    calibration_tau: float | None = None
    turn_threshold: float | None = None
    turn_tau: float | None = None
    turn_release: float | None = None
    accel_gate: float | None = None
    angle_gate: float | None = None
    gate_timeout: float | None = None
    gate_tau: float | None = None

    def parameters(self, dt: float, gravity: float = G0) -> SchemeParameters:
        """The checked kernel record at sample period ``dt`` (s) with gravity ``gravity``
        (m/s²): :func:`scheme_parameters` (``ValueError`` naming a bad setting)."""
        return scheme_parameters(dt, gravity=gravity, **asdict(self))

    def with_(self, **changes) -> "SchemeSettings":
        """A copy with some settings changed (unknown names raise ``TypeError``)."""
        return replace(self, **changes)


#: The formula alone: no calibration, no turn disconnection, no gate.
PLAIN_SCHEME = SchemeSettings()


def estimate_inertial_scheme(t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, *,
                             filter: str = "paper3", T: float = 1.0,
                             gyro_bias: np.ndarray | None = None,
                             scheme: SchemeSettings = PLAIN_SCHEME,
                             gravity: float = G0,
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's level 1 in frame ``I``: formula, turn disconnection, calibration, gate.

    Parameters
    ----------
    t, gyro, accel, filter, T
        As :func:`estimate_inertial` (s, rad/s, m/s², name, s).
    gyro_bias : ndarray, shape (3,), optional
        Initial gyro bias estimate (rad/s), e.g. :func:`initial_rest_bias`.
    scheme : SchemeSettings
        The calibration, turn-disconnection and gate settings (:class:`SchemeSettings`;
        default :data:`PLAIN_SCHEME`, all off), e.g.
        ``SchemeSettings(calibration_tau=20.0, turn_threshold=0.2)``.
    gravity : float
        Magnitude of gravity for the magnitude test (m/s²).

    Returns
    -------
    down : ndarray, shape (n, 3)
        Unit vector along gravity in the sensor axes.
    bias : ndarray, shape (n, 3)
        Gyro bias estimate (rad/s) after each sample.
    turning : ndarray, shape (n,), bool
        Samples where the scheme was disconnected (turn test or gate).
    """
    t, g, f, dt = _check_inputs(t, gyro, accel)
    positive("T", T)
    b0 = np.zeros(3) if gyro_bias is None else \
        finite_array("gyro_bias", gyro_bias, ndim=1, shape_tail=(3,))
    if not isinstance(scheme, SchemeSettings):
        raise TypeError(f"scheme must be a SchemeSettings, got {type(scheme).__name__}")
    p = scheme.parameters(dt, gravity)
    sos = np.ascontiguousarray(discretize.compensation_sos(filter, T, dt))
    return _scheme_kernel(np.ascontiguousarray(g), np.ascontiguousarray(f), dt, sos,
                          np.array(b0, dtype=float), p)


@numba.njit(cache=True)
def _turn_test(rbar, turn, r, thr, thr_off, tbeta):  # pragma: no cover - compiled
    """(r̄, s): low-pass of the rate (tbeta < 1) and the hysteresis test."""
    rbar = (1.0 - tbeta) * rbar + tbeta * r if tbeta < 1.0 else r
    return rbar, abs(rbar) > (thr_off if turn else thr)


@numba.njit(cache=True)
def _gate_test(h, cf, dI, count, agate, grav, cgate, nmax, alpha):  # pragma: no cover
    """(condition, cut, count): f low-passed in I (``h`` in place), both tests, timeout."""
    for j in range(3):
        h[j] = (1.0 - alpha) * h[j] + alpha * cf[j] if alpha < 1.0 else cf[j]
    hn = math.sqrt(h[0] * h[0] + h[1] * h[1] + h[2] * h[2])
    cond = (agate >= 0.0 and abs(hn - grav) > agate) or \
        (cgate >= -1.0 and -(h[0] * dI[0] + h[1] * dI[1] + h[2] * dI[2]) < cgate * hn)
    gate = cond and (nmax < 0 or count < nmax)
    return cond, gate, (count + 1 if cond else 0)


@numba.njit(cache=True)
def _scheme_kernel(G, F, dt, sos, b0, p):  # pragma: no cover - compiled
    kcal, thr, thr_off, tbeta = p.kcal, p.turn_on, p.turn_off, p.turn_beta
    agate, grav, cgate, nmax, alpha = p.accel_gate, p.gravity, p.cos_angle_gate, \
        p.gate_max, p.gate_alpha
    gating = agate >= 0.0 or cgate >= -1.0
    n = G.shape[0]
    ns = sos.shape[0]
    down = np.empty((n, 3))
    bias = np.empty((n, 3))
    turning = np.zeros(n, dtype=np.bool_)
    z = np.zeros((ns, 2, 3))
    q = np.array([1.0, 0.0, 0.0, 0.0])
    C = np.eye(3)
    b = b0.copy()
    xgv = np.empty(3)
    xh = np.empty(3)
    dI = np.empty(3)
    cf = np.empty(3)
    for j in range(3):
        xgv[j] = -F[0, j]
        xh[j] = xgv[j]
    nx = math.sqrt(xh[0] ** 2 + xh[1] ** 2 + xh[2] ** 2)
    for j in range(3):
        dI[j] = xh[j] / nx
        down[0, j] = dI[j]
        bias[0, j] = b[j]
    # turn-test state (low-passed rate, hysteresis) and gate state (low-passed f in I)
    rbar = (G[0, 0] - b[0]) * dI[0] + (G[0, 1] - b[1]) * dI[1] + (G[0, 2] - b[2]) * dI[2]
    turn = False
    h = np.empty(3)
    for j in range(3):
        h[j] = F[0, j]
    count = 0
    for k in range(1, n):
        w0x, w0y, w0z = G[k - 1, 0] - b[0], G[k - 1, 1] - b[1], G[k - 1, 2] - b[2]
        w1x, w1y, w1z = G[k, 0] - b[0], G[k, 1] - b[1], G[k, 2] - b[2]
        coning_step(q, w0x, w0y, w0z, w1x, w1y, w1z, dt)
        dcm(q, C)
        # turn test: calibrated rate about the last estimated vertical (sensor axes),
        # low-passed (tbeta < 1), with hysteresis (thr_off < thr)
        if thr >= 0.0:
            r = w1x * down[k - 1, 0] + w1y * down[k - 1, 1] + w1z * down[k - 1, 2]
            rbar, turn = _turn_test(rbar, turn, r, thr, thr_off, tbeta)
        if gating or not turn:
            for j in range(3):
                cf[j] = C[j, 0] * F[k, 0] + C[j, 1] * F[k, 1] + C[j, 2] * F[k, 2]  # C f = -x_AV
        # acceleration gate on f low-passed in I, against the a-priori estimate d_I
        cond = False
        gate = False
        if gating:
            cond, gate, count = _gate_test(h, cf, dI, count, agate, grav, cgate, nmax, alpha)
        cut = turn or gate
        turning[k] = cut
        if not cut:
            for j in range(3):
                u = xgv[j] + cf[j]
                # u = x_GV - x_AV with x_AV = -C f; y = F(u) by DF2T sections
                x = u
                for s in range(ns):
                    y = sos[s, 0] * x + z[s, 0, j]
                    z[s, 0, j] = sos[s, 1] * x - sos[s, 4] * y + z[s, 1, j]
                    z[s, 1, j] = sos[s, 2] * x - sos[s, 5] * y
                    x = y
                xh[j] = xgv[j] - x
        nx = math.sqrt(xh[0] ** 2 + xh[1] ** 2 + xh[2] ** 2)
        px, py, pz = dI[0], dI[1], dI[2]
        dI[0], dI[1], dI[2] = xh[0] / nx, xh[1] / nx, xh[2] / nx
        if kcal > 0.0 and not turn and not cond:
            # residual bias across the vertical, in I: d x (dd/dt); to sensor axes: C^T
            vx, vy, vz = (dI[0] - px) / dt, (dI[1] - py) / dt, (dI[2] - pz) / dt
            cx = dI[1] * vz - dI[2] * vy
            cy = dI[2] * vx - dI[0] * vz
            cz = dI[0] * vy - dI[1] * vx
            for j in range(3):
                b[j] += kcal * (C[0, j] * cx + C[1, j] * cy + C[2, j] * cz)
        for j in range(3):
            down[k, j] = C[0, j] * dI[0] + C[1, j] * dI[1] + C[2, j] * dI[2]
            bias[k, j] = b[j]
    return down, bias, turning
