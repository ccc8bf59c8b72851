"""Level 1 in the time domain: roll/pitch by mutual compensation of GV and AV.

This is the reference implementation (a clear per-sample loop, vectorised over
Monte Carlo runs).  :mod:`workbench.simulation._level1_fast` runs exactly the
same recursion compiled with numba; :func:`estimate` picks the engine.

Formulation on the gravity direction (any orientation)
------------------------------------------------------
The state is the unit *down vector* ``d`` (direction of gravity) in the
sensor's own axes (FRD for a body-mounted IMU, but nothing here assumes z
down: tilts up to 180° and pitch 90° are regular points).  For body rate ``ω``

.. math::

    \\dot d = d \\times \\omega = -\\omega \\times d ,

so a body rotation by the small vector ``Δ`` maps ``d -> exp(-[Δ×]) d``
(:func:`rotate`).  The two meters are

* **GV** (gyro vertical): ``d`` propagated with the gyro alone;
* **AV** (accelerometer vertical): ``d_AV = -f/|f|`` with ``f`` the specific
  force (m/s²) after subtracting an optional external acceleration estimate
  ``a_c`` (level 2's, the double-deck coupling): ``f = accel - a_c``.

The tilt error between AV and an estimate ``d̂`` is the small-angle rotation
vector ``e = d_AV × d̂`` (rad; ``e ⊥ d̂``).  At level attitude ``e_x`` is the
roll error ``φ_AV - φ̂`` and ``e_y`` the pitch error, i.e. ``e`` plays the
role of ``x_AV - x̂`` of the scalar scheme.

GV correction on: the correction loop
    The estimate is the GV corrected by a rate ``u``:

    .. math::

        \\dot{\\hat d} = \\hat d \\times (\\omega_g - \\hat b_c + u), \\qquad
        u = C(p)\\, e, \\qquad C(p) = \\frac{p F(p)}{1 - F(p)} .

    Linearised (scalar ``x``): ``p x̂ = p x_GV + C (x_AV - x̂)``, hence
    ``x̂ = (1-F) x_GV + F x_AV = x_GV - F (x_GV - x_AV)`` — the paper's scheme.
    ``C`` is split (:func:`workbench.simulation.discretize.correction_parts`)
    into an integrator chain ``Σ k_j/p^j`` and a proper rest ``C0``; the
    integrating part ``u_I`` is the loop's gyro-bias estimate (``-u_I``).
    aperiodic: ``C = 1/T``; paper3: ``C = (3Tp+1)/(T²p(Tp+3))`` (one
    integrator); astatic3: two; butter2: none; kf2: ``k1 + k2/p`` (PI).

GV correction off: the open-loop paper form
    A calibrated GV ``d_GV`` runs free; ``δ`` = angle·unit(``d_GV × d_AV``)
    (``x_GV - x_AV``, exact angle), ``y = F(p) δ`` per body axis and
    ``d̂ = exp([y×]) d_GV`` (``x̂ = x_GV - y``).  Valid while the GV error stays
    moderate (it grows without bound without calibration, as in Fig. 2).
    ``F_d`` runs as second-order sections
    (:func:`workbench.simulation.discretize.compensation_sos`), which keep
    ``F_d(1) = 1`` for any ``T/Δt``.

Discretisation (sample period ``Δt``, sample ``k``)
    ``ω̄_k = (ω_{k-1} + ω_k)/2`` (trapezoid).  Loop form::

        Δ⁻  = Δt (ω̄_k - b̂_{k-1}) + Δt/2 u_{k-1}
        d⁻  = rotate(d̂_{k-1}, Δ⁻)
        e⁻  = d_AV,k × d⁻                           (a-priori error)
        s   = C_d's free response (zero input)
        e_k = (e⁻ - Δt/2 P⊥ s) / (1 + c0 Δt/2)       (solves the loop exactly, linearised)
        u_k = C_d step with input e_k                 (= s + c0 e_k)
        d̂_k = rotate(d̂_{k-1}, Δ⁻ + Δt/2 u_k)          (one rotation for the whole step)

    i.e. the correction rate is integrated by the trapezoid rule and ``C`` by
    Tustin; with any exact integration of the gyro increments the linearised
    closed loop is *exactly* ``x̂ = x_GV - F_d (x_GV - x_AV)`` with
    ``F_d = Tustin(F)`` — the same discrete filter as the open-loop form, so
    the two forms agree to second order in the angles, and astatism survives.
    ``P⊥ = I - d⁻ d⁻ᵀ``; the error fed to ``C`` is always ⊥ ``d̂``.  The step
    is one rotation of ``d̂_{k-1}`` (splitting it into two rotations would add
    their commutator, an ``O(Δt |b||u|)`` rate that the bias estimate absorbs).

In-flight calibration (the paper's "rate from the differentiated estimate")
    The paper forms the body rates of the estimate by differentiating it
    (``ω̂_x ≈ dφ̂/dt``, ``ω̂_y ≈ dθ̂/dt cos φ̂``), takes ``ω_gyro - ω̂`` as the
    bias and low-passes it with time constant ``τ``, feeding the result back
    to the gyros.  On the down vector only the tilt-plane part is observable:

    .. math::

        \\dot{\\hat b}_c = \\frac{1}{\\tau}\\,P_\\perp
            \\left[(\\omega_g - \\hat b_c) - \\hat\\omega\\right] .

    The estimate's rate is differentiated *exactly*, as the rotation the
    recursion applied in the step, not by differencing two down vectors
    (``-(d̂_{k-1} × d̂_k)/Δt`` is only first-order and adds a spurious
    ``O(Δt |ω|²)`` rate under rotation, which would be "calibrated" into the
    gyros).  What this means when the estimate already contains the loop:
    the estimate turns at ``ω_g - b̂_c + u``, so ``ω_g - b̂_c - ω̂ = -u`` and

    * loop form:  ``b̂_k = b̂_{k-1} - (Δt/τ) P⊥ ū_k``, ``ū_k = (u_{k-1} + u_k)/2``
      (the correction rate actually applied in the step);
    * open-loop form: ``b̂_k = b̂_{k-1} + (1/τ) P⊥ (y_k - y_{k-1})`` (GV minus
      estimate drift), i.e. ``b̂_c = b̂_0 + (y - y_0)/τ``.

    Both are the same linear discrete system.  The calibration is an integral
    action on the correction: the effective correction becomes
    ``C(p)(1 + 1/(τp))`` and the closed loop ``F_eff = C_eff/(p + C_eff)``,
    whose characteristic polynomial is ``τ p D(p) + N(p)`` (``F = N/D``): one
    more order of astatism; it converges iff ``τpD + N`` is Hurwitz (checked
    by :meth:`Level1Config.validated`; paper3 needs ``τ > 0.55 T``).  ``P⊥``
    (w.r.t. ``d̂_k``) matters: the component of the bias along ``d``
    (heading axis) is not observable from the AV, and without the projection
    a held along-``d`` integrator state would drive ``b̂_c`` without bound.  It
    is never updated (kept at its initial value); as the sensor changes
    attitude other body axes become horizontal and are estimated.
    Reported bias: with calibration the calibration state ``b̂ = b̂_c`` (what
    corrects the gyros; the loop's integrator ``u_I`` is then a transient that
    returns to zero and carries the AV's recent errors); without calibration
    ``b̂ = b̂_0 - u_I``, the loop's integrator being its bias estimate.

Turn disconnection
    Turn test: the yaw rate about gravity ``r_k = (ω̄_k - b̂_{k-1})·d̂_{k-1}``,
    low-passed with time constant ``τ_t`` (``turn_tau``; ``r̄ = r`` when None),

    .. math::

        \\bar r_0 = (\\omega_0 - \\hat b_0)\\cdot\\hat d_0, \\qquad
        \\bar r_k = (1-\\beta)\\,\\bar r_{k-1} + \\beta\\, r_k, \\quad
        \\beta = 1 - e^{-\\Delta t/\\tau_t},

    with hysteresis: a turn starts when ``|r̄_k| > r_on`` (``turn_threshold``)
    and ends when ``|r̄_k| <= r_off`` (``turn_release``, default ``r_on``):
    ``s_k = |r̄_k| > (r_off if s_{k-1} else r_on)``.  Turbulence makes the raw
    yaw rate of a small UAV chatter across any useful threshold (several °/s
    RMS at 1–5 Hz); a raw test reconnects the wrong AV for single samples in
    the middle of a turn.  While ``s_k`` the AV is cut: every filter,
    integrator and calibration state is held and the estimate runs on the
    calibrated gyros, ``d̂_k = rotate(d̂_{k-1}, Δt(ω̄_k - b̂_c) + Δt u_d)``
    with the held correction ``u_d = 0`` when calibration is on (the paper:
    "the GV runs on calibrated gyros alone") and ``u_d = u_I`` (the loop's
    own bias estimate) without calibration; open-loop form: ``y`` held.  Why
    not ``u_I`` with calibration: ``u_I`` follows the AV's errors of the last
    few ``T`` (the roll-in before detection, a preceding acceleration), the
    calibration averages over ``τ``; integrating a wrong ``u_I`` over a
    20-s turn is what made the estimate drift by tens of degrees.

    Rollback (``turn_rollback`` = ``Δ_r``, ``N_r = round(Δ_r/Δt)``): a
    yaw-rate test trips only some way into the roll-in, when the bank (and the
    AV's error, ≈ the bank in a coordinated turn) is already large.  At the
    onset sample ``k`` (``s_k ∧ ¬s_{k-1}``) the estimator state — ``d̂``,
    ``b̂_c``, C's (or F's) states, ``u``, ``u_I`` (open-loop form: ``d_GV``,
    ``y``) — is restored to the state after sample ``k-1-M``,
    ``M = min(N_r, c_{k-1})``, ``c`` the number of consecutive connected
    samples before ``k`` (never back into an earlier disconnection), and the
    ``M`` samples ``k-M … k-1`` are re-run as disconnected steps (gyros only,
    held states) before the regular step ``k``.  The outputs already given
    out are not changed (causal); the estimate jumps back at detection.  The
    turn test's ``r̄`` and the gate signals are not rolled back.

Calibration hold-off (``calibration_holdoff`` = ``Δ_h``, ``N_h = round(Δ_h/Δt)``)
    After a disconnection the loop pulls the estimate back to the AV by the
    angle ``a`` the GV drifted meanwhile; the correction rate integrates to
    ``∫u dt = a``, which the calibration would take as a bias
    ``Δb̂_c = -a/τ``.  The calibration is therefore frozen until the AV has
    been trusted (turn test clear and no gate condition) for ``N_h``
    consecutive samples: with ``q_k = q_{k-1} + 1`` on a trusted sample and 0
    otherwise (``q_0 = N_h``: no hold-off at the start), ``b̂_c`` is updated
    iff the sample is trusted and ``q_k > N_h``.

Acceleration-disturbance gate (off by default)
    The same disconnection, triggered by the accelerometer instead of the yaw
    rate (the paper cuts the compensation during manoeuvres; a linear
    acceleration ``a`` turns the AV by up to ``|a|/g`` rad).  At sample ``k``
    the gate condition is

    .. math::

        G_k = \\big|\\,|\\bar f_k| - g\\,\\big| > a_{gate}
              \\;\\lor\\; \\angle(-\\bar f_k, d^-_k) > \\epsilon_{gate},

    where ``f̄`` is ``f`` low-passed in a frame that follows the body
    (time constant ``τ_g`` = ``gate_tau``; ``f̄ = f`` when None):
    ``f̄_0 = f_0``, ``f̄_k = (1-α) rotate(f̄_{k-1}, Δt(ω̄_k - b̂_{k-1})) + α f_k``,
    ``α = 1 - exp(-Δt/τ_g)`` — the rotation keeps gravity in place under fast
    rotation, so only vibration and linear acceleration are smoothed — and
    ``d⁻_k`` the a-priori estimate *as if connected* (loop form:
    ``rotate(d̂_{k-1}, Δt(ω̄_k − b̂) + Δt/2 u_{k-1})``; open-loop form:
    ``rotate(d_GV,k, −y_{k-1})``), tested as ``−f̄·d⁻ < |f̄| cos ε_gate``.
    The AV itself stays the raw ``−f_k/|f_k|``.  The magnitude test is second
    order in a horizontal acceleration (``|f| ≈ g + a_h²/(2g)``), the angle
    test first order; the angle test alone could lock the AV out for good once
    the estimate is off by more than ``ε_gate``, hence the optional timeout:
    with ``N = round(gate_timeout/Δt)`` and ``c_k`` the number of consecutive
    samples with ``G`` true (``c_k = c_{k-1} + 1`` if ``G_k`` else 0), the AV
    is gated iff ``G_k ∧ c_{k-1} < N`` — after ``N`` gated samples it is
    reconnected until ``G`` clears.  Gated samples are treated as turn
    samples (every state held), but the held correction is the loop's ``u_I``
    also with calibration and there is no rollback: a gate cut starts without
    detection lag (the AV before it passed the gate) and is short (≤ the
    timeout), and over a short horizon the loop's current total bias estimate
    ``b̂_c − u_I`` is the better rate (on the BROAD training trials ``u_d = 0``
    in gate cuts raised the tuned cost from 1.47° to 1.63°).  The calibration is frozen
    whenever ``G_k`` holds, also during a forced reconnection (a disturbed AV
    must not be calibrated into the gyros): a sample is trusted iff
    ``¬turn_k ∧ ¬G_k`` (and the hold-off above counts trusted samples).
    Without gates the recursion is the one above, bit for bit.  A smooth
    de-weighting (``e`` scaled by a weight ``w ∈ [0, 1]`` falling with the
    disturbance) is not implemented: ``w → 0`` does not reduce to the paper's
    hold (C's states keep their free response) and a time-varying ``w``
    changes ``F`` sample by sample, so the linearised scheme would no longer be
    ``x̂ = x_GV − F(p)(x_GV − x_AV)``; the low-passed gate signal gives the
    smoothness instead.

Outputs are down vectors; roll ``φ = atan2(d_y, d_z)`` and pitch
``θ = atan2(-d_x, sqrt(d_y² + d_z²))`` (FRD) follow from them (AV:
``φ = atan2(-f_y, -f_z)``, ``θ = atan2(f_x, sqrt(f_y²+f_z²))``).
:func:`estimate_euler` is the paper's Euler-angle form, the small-angle
reference.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import numpy as np

from workbench.models import filters
from workbench.simulation import discretize
from workbench.validate import choice, finite_array, nonnegative, positive

__all__ = [
    "Level1Config",
    "Level1Result",
    "estimate",
    "estimate_euler",
    "config_from_scenario",
    "down_from_specific_force",
    "down_from_roll_pitch",
    "roll_pitch",
    "rotate",
    "calibration_characteristic",
    "ENGINES",
]

ENGINES = ("fast", "reference")

#: Specific force with a squared norm below this (m²/s⁴) leaves the AV undefined.
ZERO_F2 = 1e-12

#: Below this squared rotation angle (rad²) Rodrigues' coefficients use their series.
SERIES_A2 = 1e-3


@dataclass(frozen=True)
class Level1Config:
    """Options of the level-1 estimator.

    Attributes
    ----------
    filter : str
        Registered compensation filter F(p) (``workbench.models.filters.names()``).
    T : float
        Its time constant (s).
    gv_correction : bool
        True: correction loop (corrected GV); False: open-loop paper form.
    calibration : bool
        In-flight gyro calibration on/off.
    calibration_tau : float
        Time constant ``τ`` (s) of the calibration low-pass.
    turn_threshold : float or None
        Yaw-rate threshold (rad/s) above which the AV is disconnected; None: never.
    accel_gate : float or None
        Acceleration-disturbance gate (m/s²): the AV is disconnected while
        ``| |f| − gravity | > accel_gate``; None: never.
    angle_gate : float or None
        Angle gate (rad, in (0, π)): the AV is disconnected while the angle
        between the AV and the a-priori estimate exceeds it; None: never.
    gate_timeout : float or None
        Longest continuous disconnection by the gates (s); after it the AV is
        reconnected until the gate condition clears (recovery from a wrong
        estimate, which the angle gate alone would lock out); None: no limit.
    gate_tau : float or None
        Time constant (s) of the rotation-compensated low-pass of ``f`` the
        gate tests look at (vibration averages out, gravity and sustained
        accelerations do not); None: the raw ``f``.
    gravity : float
        Magnitude of gravity (m/s²) the accelerometer gate compares ``|f̄|`` with.
    turn_tau : float or None
        Time constant (s) of the low-pass of the yaw rate the turn test looks
        at (turbulence averages out, a sustained turn does not); None: the raw
        rate (every sample tested on its own).
    turn_release : float or None
        Yaw rate (rad/s, at most ``turn_threshold``) below which a detected
        turn ends (hysteresis); None: ``turn_threshold``.
    turn_rollback : float
        At the onset of a turn the estimator state is restored to the one
        this many seconds earlier (at most back to the last disconnection) and
        propagated on the gyros alone: the AV's pull during the roll-in before
        detection is undone (s, 0: off).
    calibration_holdoff : float
        The calibration stays frozen for this long after every reconnection of
        the AV, while the loop pulls the estimate back to it (s, 0: off).
    turn_gyros_only : bool or None
        In a turn the (calibrated) gyros alone propagate the estimate: the held
        integrating correction ``u_I`` is not applied.  None (default): only when
        the calibration is on (then the calibration is the bias estimate);
        True without calibration is the *uncalibrated* GV of the paper: raw
        gyros in turns, no bias knowledge at all.
    """

    filter: str = "paper3"
    T: float = 1.0
    gv_correction: bool = True
    calibration: bool = False
    calibration_tau: float = 20.0
    turn_threshold: float | None = None
    accel_gate: float | None = None
    angle_gate: float | None = None
    gate_timeout: float | None = None
    gate_tau: float | None = None
    gravity: float = 9.80665
    turn_tau: float | None = None
    turn_release: float | None = None
    turn_rollback: float = 0.0
    calibration_holdoff: float = 0.0
    turn_gyros_only: bool | None = None

    def validated(self) -> "Level1Config":
        """Return a checked copy (``ValueError`` naming the bad field)."""
        filters.get(self.filter)
        T = positive("T", self.T)
        tau = positive("calibration_tau", self.calibration_tau)
        thr = self.turn_threshold
        if thr is not None:
            thr = positive("turn_threshold", thr)
        gates = {}
        for name in ("accel_gate", "angle_gate", "gate_timeout", "gate_tau"):
            v = getattr(self, name)
            gates[name] = None if v is None else positive(name, v)
        if gates["angle_gate"] is not None and not gates["angle_gate"] < np.pi:
            raise ValueError(f"angle_gate must be below pi rad, got {self.angle_gate!r}")
        gates["gravity"] = positive("gravity", self.gravity)
        if self.turn_tau is not None:
            gates["turn_tau"] = positive("turn_tau", self.turn_tau)
        rel = self.turn_release
        if rel is not None:
            rel = positive("turn_release", rel)
            if thr is not None and rel > thr:
                raise ValueError(f"turn_release must not exceed turn_threshold={thr!r} rad/s, "
                                 f"got {self.turn_release!r}")
        gates["turn_release"] = rel
        gates["turn_rollback"] = nonnegative("turn_rollback", self.turn_rollback)
        gates["calibration_holdoff"] = nonnegative("calibration_holdoff",
                                                   self.calibration_holdoff)
        for name in ("gv_correction", "calibration"):
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {v!r}")
        gonly = self.turn_gyros_only
        if gonly is not None and not isinstance(gonly, (bool, np.bool_)):
            raise ValueError(f"turn_gyros_only must be True, False or None, got {gonly!r}")
        gates["turn_gyros_only"] = bool(self.calibration if gonly is None else gonly)
        cfg = replace(self, T=T, calibration_tau=tau, turn_threshold=thr, **gates)
        if cfg.calibration:
            roots = np.roots(calibration_characteristic(cfg.filter, T, tau))
            if np.any(roots.real >= 0):
                raise ValueError(
                    f"calibration_tau={tau!r} s makes the calibrated loop with {cfg.filter!r} "
                    f"at T={T!r} s unstable (roots of tau*p*D+N: {np.round(roots, 4).tolist()}); "
                    f"increase calibration_tau")
        return cfg


def calibration_characteristic(name: str, T: float, tau: float) -> np.ndarray:
    """Characteristic polynomial ``τ p D(p) + N(p)`` of the calibrated scheme.

    Returns
    -------
    ndarray
        Coefficients in descending powers of ``p``; the scheme with in-flight
        calibration of time constant ``τ`` (s) converges iff all roots have
        negative real parts.
    """
    num, den = filters.coefficients(name, positive("T", T))
    c = np.concatenate([tau * den, [0.0]])
    c[c.size - num.size:] += num
    return c


@dataclass(frozen=True)
class Level1Result:
    """Output of the level-1 estimator (``...`` = leading Monte Carlo axes).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time (s).
    down : ndarray, shape (..., n, 3)
        Estimated unit vector along gravity in the sensor axes.
    gyro_bias : ndarray, shape (..., n, 3)
        Gyro-bias estimate (rad/s): the calibration state with calibration,
        else the initial bias minus the loop's integrator ``u_I`` (zero where
        neither is active).
    turning : ndarray of bool, shape (..., n)
        True where the AV was disconnected by the yaw-rate test (turn: the
        low-passed rate with hysteresis).
    gv_down : ndarray, shape (..., n, 3), or None
        GV alone: the raw (uncalibrated) gyro integrated from the initial
        vertical (None with ``diagnostics=False``).
    av_down : ndarray, shape (..., n, 3), or None
        AV alone: ``-f/|f|`` (after ``accel_correction``).
    config : Level1Config
        The options used.
    """

    t: np.ndarray
    down: np.ndarray
    gyro_bias: np.ndarray
    turning: np.ndarray
    gv_down: np.ndarray | None
    av_down: np.ndarray | None
    config: Level1Config = field(repr=False)
    gated: np.ndarray | None = None
    """Bool, shape (..., n): True where the acceleration/angle gate disconnected
    the AV (all False without gates; None from :func:`estimate_euler`).  The AV
    was connected where ``~(turning | gated)``."""

    @functools.cached_property
    def _rp(self):
        return roll_pitch(self.down)

    @property
    def roll(self) -> np.ndarray:
        """Estimated roll φ (rad), shape (..., n)."""
        return self._rp[0]

    @property
    def pitch(self) -> np.ndarray:
        """Estimated pitch θ (rad), shape (..., n)."""
        return self._rp[1]

    def _diag(self, name: str) -> np.ndarray:
        v = getattr(self, name)
        if v is None:
            raise ValueError(f"{name} was not computed: run the estimator with diagnostics=True")
        return v

    @property
    def gv_roll(self) -> np.ndarray:
        """Roll of the GV alone (rad), shape (..., n)."""
        return roll_pitch(self._diag("gv_down"))[0]

    @property
    def gv_pitch(self) -> np.ndarray:
        """Pitch of the GV alone (rad), shape (..., n)."""
        return roll_pitch(self._diag("gv_down"))[1]

    @property
    def av_roll(self) -> np.ndarray:
        """Roll of the AV alone (rad), ``atan2(-f_y, -f_z)``, shape (..., n)."""
        return roll_pitch(self._diag("av_down"))[0]

    @property
    def av_pitch(self) -> np.ndarray:
        """Pitch of the AV alone (rad), ``atan2(f_x, sqrt(f_y²+f_z²))``, shape (..., n)."""
        return roll_pitch(self._diag("av_down"))[1]


# --- small pure helpers ---------------------------------------------------

def roll_pitch(down: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (rad) of a down vector in FRD axes.

    ``φ = atan2(d_y, d_z)``, ``θ = atan2(-d_x, sqrt(d_y² + d_z²))``;
    ``down`` shape (..., 3) → two arrays of shape (...).
    """
    d = np.asarray(down, dtype=float)
    return (np.arctan2(d[..., 1], d[..., 2]),
            np.arctan2(-d[..., 0], np.hypot(d[..., 1], d[..., 2])))


def down_from_roll_pitch(roll, pitch) -> np.ndarray:
    """``d = (-sin θ, sin φ cos θ, cos φ cos θ)``, shape (..., 3)."""
    roll = np.asarray(roll, dtype=float)
    pitch = np.asarray(pitch, dtype=float)
    cp = np.cos(pitch)
    return np.stack([-np.sin(pitch), np.sin(roll) * cp, np.cos(roll) * cp], axis=-1)


def down_from_specific_force(f: np.ndarray) -> np.ndarray:
    """AV: ``d_AV = -f/|f|`` for specific force ``f`` (m/s²), shape (..., 3)."""
    f = np.asarray(f, dtype=float)
    return -f / np.linalg.norm(f, axis=-1, keepdims=True)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _rodrigues_coefficients(a2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``sin(a)/a`` and ``(1 - cos a)/a²`` of ``a = sqrt(a2)`` (series for small a)."""
    a2 = np.asarray(a2, dtype=float)
    small = a2 < SERIES_A2
    a = np.sqrt(np.where(small, 1.0, a2))
    sa = np.where(small, 1.0 - a2 / 6.0 * (1.0 - a2 / 20.0 * (1.0 - a2 / 42.0)), np.sin(a) / a)
    ca = np.where(small, 0.5 - a2 / 24.0 * (1.0 - a2 / 30.0 * (1.0 - a2 / 56.0)),
                  (1.0 - np.cos(a)) / np.where(small, 1.0, a2))
    return sa, ca


def rotate(d: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Effect on a world-fixed vector's body components of a body rotation ``delta``.

    .. math:: d' = \\exp(-[\\Delta\\times])\\,d
              = d - \\frac{\\sin a}{a}\\,\\Delta\\times d
                  + \\frac{1-\\cos a}{a^2}\\,\\Delta\\times(\\Delta\\times d),
              \\quad a = |\\Delta| ,

    the exact solution of ``ḋ = d × ω`` for a constant ``ω = Δ/Δt``.
    ``d``, ``delta`` shape (..., 3) (rad).
    """
    sa, ca = _rodrigues_coefficients(_dot(delta, delta))
    c1 = _cross(delta, d)
    c2 = _cross(delta, c1)
    return d - sa[..., None] * c1 + ca[..., None] * c2


def _normalize(v: np.ndarray) -> np.ndarray:
    """Renormalise a vector of norm ``1 + O(eps)``: ``v (3 - |v|²)/2`` (a Newton
    step for ``1/|v|``; rotations preserve the norm, this only removes rounding drift)."""
    return v * (1.5 - 0.5 * _dot(v, v))[..., None]


def _rotation_vector(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation vector ``angle·unit(a × b)`` of the shortest rotation taking unit ``a`` to ``b``.

    ``exp([ρ×]) a = b``.  Zero where ``a × b = 0`` (parallel or antiparallel).
    """
    c = _cross(a, b)
    s = np.sqrt(_dot(c, c))
    ang = np.arctan2(s, _dot(a, b))
    scale = np.where(s > 0.0, ang / np.where(s > 0.0, s, 1.0), 0.0)
    return c * scale[..., None]


# --- the per-sample filters (DF2T per component; chain of trapezoid integrators) ---

def _df2t_step(b: np.ndarray, a: np.ndarray, z: np.ndarray, x: np.ndarray) -> np.ndarray:
    """One transposed-direct-form-II step; ``z`` shape (L-1, R, 3) updated in place."""
    y = b[0] * x + (z[0] if z.shape[0] else 0.0)
    L = b.size
    for i in range(L - 1):
        z[i] = b[i + 1] * x - a[i + 1] * y + (z[i + 1] if i + 1 < L - 1 else 0.0)
    return y


def _sos_step(sos: np.ndarray, z: np.ndarray, x: np.ndarray) -> np.ndarray:
    """One step of second-order sections (DF2T each); ``z`` shape (2·n_sections, R, c)
    updated in place (rows 2s, 2s+1 belong to section s)."""
    for i in range(sos.shape[0]):
        b0, b1, b2, _, a1, a2 = sos[i]
        y = b0 * x + z[2 * i]
        z[2 * i] = b1 * x - a1 * y + z[2 * i + 1]
        z[2 * i + 1] = b2 * x - a2 * y
        x = y
    return x


def _chain_free(k: np.ndarray, I: np.ndarray, e_prev: np.ndarray, h: float) -> np.ndarray:
    """Output of the integrator chain for a zero input (the state's contribution)."""
    out = np.zeros_like(e_prev)
    x_prev = e_prev
    x_new = np.zeros_like(e_prev)
    for j in range(k.size):
        Ij = I[j] + h * (x_prev + x_new)
        out = out + k[j] * Ij
        x_prev, x_new = I[j], Ij
    return out


def _chain_step(k: np.ndarray, I: np.ndarray, e_prev: np.ndarray, e: np.ndarray,
                h: float) -> np.ndarray:
    """Advance the chain with input ``e`` (``I`` updated in place); return ``Σ k_j I_j``."""
    out = np.zeros_like(e)
    x_prev = e_prev
    x_new = e
    for j in range(k.size):
        old = I[j].copy()
        I[j] = old + h * (x_prev + x_new)
        out = out + k[j] * I[j]
        x_prev, x_new = old, I[j]
    return out


def _chain_value(k: np.ndarray, I: np.ndarray) -> np.ndarray:
    out = np.zeros(I.shape[1:])
    for j in range(k.size):
        out = out + k[j] * I[j]
    return out


# --- input checks and the plan shared by both engines ------------------------

@dataclass(frozen=True)
class _Plan:
    config: Level1Config
    dt: float
    lead: tuple
    gyro: np.ndarray      # (R, n, 3)
    f: np.ndarray         # (R, n, 3) specific force after the external correction
    d0: np.ndarray        # (R, 3)
    b0: np.ndarray        # (R, 3)
    corr: discretize.DiscreteCorrection | None
    comp: np.ndarray | None  # F_d as second-order sections (n_sections, 6), open loop only
    av_invalid: np.ndarray | None = None  # (R, n) bool: samples whose AV must not be used


def _finite(name: str, value) -> np.ndarray:
    """``finite_array`` with a fast path: a finite sum implies finite elements."""
    a = np.asarray(value, dtype=float)
    if a.size and np.isfinite(a.sum()):
        return a
    return finite_array(name, a)


def _uniform_dt(t: np.ndarray, rtol: float) -> float:
    """Mean sample interval of a strictly increasing, uniform time vector (s)."""
    if t.ndim != 1:
        raise ValueError(f"t must have 1 dimension(s), got shape {t.shape}")
    if t.size < 2:
        raise ValueError(f"t must have at least 2 samples, got {t.size}")
    from workbench.simulation._level1_fast import time_check

    code, i, dt = time_check(np.ascontiguousarray(t, dtype=float), float(rtol))  # one pass each
    if code == 1:
        raise ValueError(f"t must be strictly increasing; sample {i + 1} ({t[i + 1]!r} s) "
                         f"does not follow sample {i} ({t[i]!r} s)")
    if code == 2:
        raise ValueError(
            f"t must be uniformly sampled (within {rtol:g} of dt={dt:.6g} s); interval "
            f"{i}->{i + 1} is {t[i + 1] - t[i]:.6g} s (resample or split the recording)")
    return float(dt)


def _check_av(t: np.ndarray, bad: np.ndarray) -> None:
    """Raise if the (corrected) specific force vanished.

    ``bad`` holds the first such sample of each run, or -1.
    """
    if np.any(bad >= 0):
        i = int(bad[bad >= 0].min())
        raise ValueError(f"accel (after accel_correction) has zero norm at sample {i} "
                         f"(t={t[i]:.6g} s): the accelerometer vertical is undefined")


def _broadcast(name: str, value, shape: tuple) -> np.ndarray:
    a = finite_array(name, value)
    try:
        return np.broadcast_to(a, shape)
    except ValueError:
        raise ValueError(f"{name} with shape {a.shape} does not broadcast to {shape}") from None


def _plan(t, gyro, accel, config: Level1Config, accel_correction, initial_down,
          initial_bias, time_rtol: float, av_invalid=None) -> tuple[np.ndarray, _Plan]:
    cfg = config.validated()
    t = _finite("t", t)
    dt = _uniform_dt(t, positive("time_rtol", time_rtol))
    n = t.size
    gyro = _finite("gyro", gyro)
    accel = _finite("accel", accel)
    for name, a in (("gyro", gyro), ("accel", accel)):
        if a.ndim < 2 or a.shape[-2:] != (n, 3):
            raise ValueError(f"{name} must have shape (..., n, 3) with n = len(t) = {n}, "
                             f"got {a.shape}")
    if gyro.shape != accel.shape:
        raise ValueError(f"gyro and accel must have the same shape, got {gyro.shape} and "
                         f"{accel.shape}")
    lead = gyro.shape[:-2]
    f = accel
    if accel_correction is not None:
        f = accel - _broadcast("accel_correction", accel_correction, accel.shape)
    R = int(np.prod(lead)) if lead else 1
    G = np.ascontiguousarray(gyro.reshape(R, n, 3))
    Fz = np.ascontiguousarray(f.reshape(R, n, 3))
    if initial_down is None:
        _check_av(t, np.where(np.einsum("ri,ri->r", Fz[:, 0], Fz[:, 0]) < ZERO_F2, 0, -1))
        d0 = down_from_specific_force(Fz[:, 0, :])
    else:
        d0 = _broadcast("initial_down", initial_down, lead + (3,)).reshape(R, 3)
        nd = np.linalg.norm(d0, axis=-1)
        if np.any(nd < 1e-12):
            raise ValueError("initial_down must be a non-zero vector")
        d0 = d0 / nd[:, None]
    if initial_bias is None:
        b0 = np.zeros((R, 3))
    else:
        b0 = np.array(_broadcast("initial_bias", initial_bias, lead + (3,)).reshape(R, 3))
    corr = discretize.correction(cfg.filter, cfg.T, dt) if cfg.gv_correction else None
    # the open-loop filter runs as second-order sections: the expanded (b, a) form loses
    # F_d(1) = 1 when T/dt >= ~2e4 (poles too close to z = 1)
    comp = None if cfg.gv_correction else discretize.compensation_sos(cfg.filter, cfg.T, dt)
    bad = None
    if av_invalid is not None:
        m = np.asarray(av_invalid)
        if m.dtype != bool:
            raise ValueError(f"av_invalid must be a boolean array, got dtype {m.dtype}")
        try:
            bad = np.ascontiguousarray(np.broadcast_to(m, lead + (n,)).reshape(R, n))
        except ValueError:
            raise ValueError(f"av_invalid must broadcast to {lead + (n,)}, got shape {m.shape}") \
                from None
    return t, _Plan(cfg, dt, lead, G, Fz, np.ascontiguousarray(d0), np.ascontiguousarray(b0),
                    corr, comp, bad)


def config_from_scenario(scenario: dict, **overrides) -> Level1Config:
    """Level-1 options from a loaded scenario (``[level1]``, ``[level1.calibration]``,
    ``[level1.turns]``, ``[level1.gate]``), with keyword overrides.

    ``[level1.turns]``: ``enabled``, ``yaw_rate_threshold_dps``, ``lowpass_s``
    (``turn_tau``), ``release_dps`` (``turn_release``), ``rollback_s``
    (``turn_rollback``); ``[level1.calibration]``: ``enabled``, ``tau``,
    ``holdoff_s`` (``calibration_holdoff``).
    ``[level1.gate]``: ``enabled``, ``accel_gate_mps2``, ``angle_gate_deg``,
    ``timeout_s``, ``gate_tau`` (s) (each optional; absent = off), ``gravity_mps2``.
    """
    l1 = scenario.get("level1", {})
    cal = l1.get("calibration", {})
    turns = l1.get("turns", {})
    gate = l1.get("gate", {})
    thr = None
    gkw = {}
    if turns.get("enabled", False):
        thr = float(np.deg2rad(turns["yaw_rate_threshold_dps"]))
        if "lowpass_s" in turns:
            gkw["turn_tau"] = float(turns["lowpass_s"])
        if "release_dps" in turns:
            gkw["turn_release"] = float(np.deg2rad(turns["release_dps"]))
        if "rollback_s" in turns:
            gkw["turn_rollback"] = float(turns["rollback_s"])
    if "holdoff_s" in cal:
        gkw["calibration_holdoff"] = float(cal["holdoff_s"])
    if gate.get("enabled", False):
        if "accel_gate_mps2" in gate:
            gkw["accel_gate"] = float(gate["accel_gate_mps2"])
        if "angle_gate_deg" in gate:
            gkw["angle_gate"] = float(np.deg2rad(gate["angle_gate_deg"]))
        if "timeout_s" in gate:
            gkw["gate_timeout"] = float(gate["timeout_s"])
        if "gate_tau" in gate:
            gkw["gate_tau"] = float(gate["gate_tau"])
        if "gravity_mps2" in gate:
            gkw["gravity"] = float(gate["gravity_mps2"])
    kw = dict(filter=l1.get("filter", "paper3"), T=float(l1.get("T", 1.0)),
              gv_correction=bool(l1.get("gv_correction", True)),
              calibration=bool(cal.get("enabled", False)),
              calibration_tau=float(cal.get("tau", 20.0)), turn_threshold=thr, **gkw)
    kw.update(overrides)
    return Level1Config(**kw).validated()


# --- the estimator --------------------------------------------------------

def estimate(t, gyro, accel, config: Level1Config | None = None, *,
             accel_correction=None, initial_down=None, initial_bias=None,
             engine: str = "fast", time_rtol: float = 1e-3, diagnostics: bool = True,
             av_invalid=None, **options) -> Level1Result:
    """Run the level-1 estimator (any orientation) on gyro and accelerometer data.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times (s), uniform within ``time_rtol`` of the mean interval.
    gyro : array_like, shape (..., n, 3)
        Angular rate (rad/s) in the sensor axes; leading axes are Monte Carlo runs.
    accel : array_like, shape (..., n, 3)
        Specific force (m/s²) in the same axes (≈ (0, 0, -g) level at rest, FRD).
    config : Level1Config, optional
        Options; keyword ``options`` (``filter=``, ``T=``, ``gv_correction=``,
        ``calibration=``, ``calibration_tau=``, ``turn_threshold=``,
        ``accel_gate=``, ``angle_gate=``, ``gate_timeout=``, ``gate_tau=``,
        ``gravity=``, ``turn_tau=``, ``turn_release=``, ``turn_rollback=``,
        ``calibration_holdoff=``) override it.
    accel_correction : array_like, broadcastable to accel, optional
        External acceleration estimate (m/s², sensor axes) subtracted from
        ``accel`` before forming the AV.
    initial_down : array_like, shape (3,) or (..., 3), optional
        Initial vertical; default the AV at the first sample.
    initial_bias : array_like, shape (3,) or (..., 3), optional
        Initial gyro-bias estimate (rad/s); default zero.
    engine : {"fast", "reference"}
        Compiled core or this module's per-sample loop (same recursion).
    time_rtol : float
        Allowed relative deviation of any sample interval from the mean.
    diagnostics : bool
        Also return the GV-alone and AV-alone vertical (``gv_down``,
        ``av_down``; None when False, which saves time in long runs).
    av_invalid : array_like of bool, broadcastable to (..., n), optional
        Samples whose accelerometer vertical must not be used (e.g. a clipped
        accelerometer): the AV is cut there exactly as by the gate (states held,
        calibration frozen), without timeout.

    Returns
    -------
    Level1Result
        See the module docstring for the equations.

    Raises
    ------
    ValueError
        Naming the bad input: non-finite or mis-shaped arrays, non-uniform
        time, ``T <= 0``, unknown filter or engine, unstable calibration.
    """
    choice("engine", engine, ENGINES)
    cfg = replace(config or Level1Config(), **options) if options else (config or Level1Config())
    t, plan = _plan(t, gyro, accel, cfg, accel_correction, initial_down, initial_bias, time_rtol,
                    av_invalid)
    if engine == "fast":
        from workbench.simulation import _level1_fast
        down, bias, turn, gv, av, bad, gated = _level1_fast.run(plan, diagnostics)
        _check_av(t, bad)
    else:
        f2 = np.einsum("rni,rni->rn", plan.f, plan.f)
        small = f2 < ZERO_F2
        _check_av(t, np.where(small.any(axis=1), np.argmax(small, axis=1), -1))
        down, bias, turn, gv, gated = _run_reference(plan)
        av = down_from_specific_force(plan.f) if diagnostics else None
        gv = gv if diagnostics else None
    n = t.size
    shp = plan.lead + (n, 3)
    return Level1Result(t=t, down=down.reshape(shp), gyro_bias=bias.reshape(shp),
                        turning=turn.reshape(plan.lead + (n,)),
                        gv_down=None if gv is None else gv.reshape(shp),
                        av_down=None if av is None else av.reshape(shp), config=plan.config,
                        gated=gated.reshape(plan.lead + (n,)))


def _run_reference(plan: _Plan):
    """The recursion of the module docstring, one sample at a time, all runs at once."""
    cfg, dt = plan.config, plan.dt
    G, Fz = plan.gyro, plan.f
    R, n, _ = G.shape
    h = 0.5 * dt
    dav = down_from_specific_force(Fz)
    thr = cfg.turn_threshold
    thr_off = thr if cfg.turn_release is None else cfg.turn_release
    beta = 1.0 if cfg.turn_tau is None else -np.expm1(-dt / cfg.turn_tau)
    nrb = int(round(cfg.turn_rollback / dt)) if thr is not None else 0
    nhold = int(round(cfg.calibration_holdoff / dt))
    cal = cfg.calibration
    avbad = plan.av_invalid
    gonly = bool(cfg.turn_gyros_only)
    kcal = dt / cfg.calibration_tau

    down = np.empty((R, n, 3))
    bias = np.empty((R, n, 3))
    gv = np.empty((R, n, 3))
    turn = np.zeros((R, n), dtype=bool)

    st = {"d": plan.d0.copy(), "b": plan.b0.copy()}     # estimator state (rolled back)
    dg = plan.d0.copy()             # GV alone (raw gyro)
    if cfg.gv_correction:
        C = plan.corr
        st["I"] = np.zeros((C.k.size, R, 3))      # integrator-chain outputs
        st["e_prev"] = np.zeros((R, 3))           # last error fed to the chain
        st["z0"] = np.zeros((C.b0.size - 1, R, 3))  # C0_d states
        st["u"] = np.zeros((R, 3))                # last correction rate applied
        st["uI"] = np.zeros((R, 3))               # its integrating part
    else:
        Fd = plan.comp
        st["zF"] = np.zeros((2 * Fd.shape[0], R, 3))
        st["y"] = np.zeros((R, 3))
        st["dc"] = plan.d0.copy()                 # calibrated free GV

    def held_rate(s, turning):
        """Correction rate applied while disconnected: 0 in a turn on the gyros alone, else u_I."""
        return np.where((gonly & turning)[:, None], 0.0, s["uI"])

    def free_step(s, w, idx):
        """One disconnected (turn) step of run ``idx`` on the interval-mean gyro rate ``w``."""
        wc = w - s["b"][idx]
        if cfg.gv_correction:
            ud = np.zeros(3) if gonly else s["uI"][idx]
            s["d"][idx] = _normalize(rotate(s["d"][idx], dt * wc + 2.0 * h * ud))
            s["u"][idx] = ud
        else:
            s["dc"][idx] = _normalize(rotate(s["dc"][idx], dt * wc))
            s["d"][idx] = _normalize(rotate(s["dc"][idx], -s["y"][idx]))

    ring = None
    if nrb > 0:                                   # states after the last nrb + 1 samples
        ring = {key: np.empty((nrb + 1,) + v.shape) for key, v in st.items()}
        for key, v in st.items():
            ring[key][0] = v
    streak = np.zeros(R, dtype=np.int64)          # consecutive connected samples (k >= 1)
    trusted = np.full(R, nhold, dtype=np.int64)   # consecutive samples with a trusted AV

    down[:, 0], gv[:, 0], bias[:, 0] = st["d"], dg, st["b"]
    rbar = _dot(G[:, 0] - st["b"], st["d"])       # turn test signal (low-passed yaw rate)
    turning = np.zeros(R, dtype=bool) if thr is None else np.abs(rbar) > thr
    turn[:, 0] = turning
    gated = np.zeros((R, n), dtype=bool)
    agate, egate = cfg.accel_gate, cfg.angle_gate
    gating = agate is not None or egate is not None
    cos_gate = None if egate is None else np.cos(egate)
    nmax = None if cfg.gate_timeout is None else max(1, int(round(cfg.gate_timeout / dt)))
    alpha = 1.0 if cfg.gate_tau is None else -np.expm1(-dt / cfg.gate_tau)
    fbar = Fz[:, 0].copy()                       # gate signal (rotation-compensated low-pass)
    count = np.zeros(R, dtype=np.int64)          # consecutive samples with the gate condition

    for k in range(1, n):
        d, b = st["d"], st["b"]
        wbar = 0.5 * (G[:, k - 1] + G[:, k])
        dg = _normalize(rotate(dg, dt * wbar))
        wc = wbar - b
        onset = np.zeros(R, dtype=bool)
        if thr is not None:
            rk = _dot(wc, d)
            rbar = rk if beta == 1.0 else (1.0 - beta) * rbar + beta * rk
            now = np.where(turning, np.abs(rbar) > thr_off, np.abs(rbar) > thr)
            onset = now & ~turning
            turning = now
        turn_on = ~turning
        cond = np.zeros(R, dtype=bool)
        if gating:
            if alpha < 1.0:
                fbar = (1.0 - alpha) * rotate(fbar, dt * wc) + alpha * Fz[:, k]
            else:
                fbar = Fz[:, k]
            fn = np.sqrt(_dot(fbar, fbar))
            if agate is not None:
                cond |= np.abs(fn - cfg.gravity) > agate
            if cos_gate is not None:
                if cfg.gv_correction:
                    prior = rotate(d, dt * wc + h * st["u"])
                else:
                    prior = rotate(_normalize(rotate(st["dc"], dt * wc)), -st["y"])
                cond |= -_dot(fbar, prior) < cos_gate * fn
        cut = cond if nmax is None else cond & (count < nmax)
        count = np.where(cond, count + 1, 0)
        if avbad is not None:                    # flagged samples (e.g. clipping): always cut
            cut = cut | avbad[:, k]
            cond = cond | avbad[:, k]
        on = turn_on & ~cut
        ok = turn_on & ~cond                     # AV trusted (calibration frozen otherwise)
        trusted = np.where(ok, trusted + 1, 0)
        upd = ok & (trusted > nhold)             # ... and for nhold samples after reconnection
        gated[:, k] = cut
        if ring is not None:
            # turn onset: restore the state before the roll-in, re-run it on the gyros alone
            for r in np.flatnonzero(onset & (streak > 0)):
                M = int(min(nrb, streak[r]))
                slot = (k - 1 - M) % (nrb + 1)
                for key in st:
                    st[key][..., r, :] = ring[key][slot][..., r, :]
                for j in range(k - M, k):
                    free_step(st, 0.5 * (G[r, j - 1] + G[r, j]), r)
            d, b = st["d"], st["b"]
            wc = wbar - b
        m = on[:, None]
        if cfg.gv_correction:
            u, uI, I, z0, e_prev = st["u"], st["uI"], st["I"], st["z0"], st["e_prev"]
            ud = held_rate(st, turning)
            # connected: the loop step;  disconnected: gyro + held correction ud
            known = dt * wc + h * np.where(m, u, 2.0 * ud)
            dm = rotate(d, known)
            em = _cross(dav[:, k], dm)
            s = (z0[0] if z0.shape[0] else 0.0) + _chain_free(C.k, I, e_prev, h)
            s_perp = s - _dot(s, dm)[:, None] * dm
            e = (em - h * s_perp) / (1.0 + C.feedthrough * h)
            I_new = I.copy()
            z0_new = z0.copy()
            uI_new = _chain_step(C.k, I_new, e_prev, e, h)
            u_new = uI_new + _df2t_step(C.b0, C.a0, z0_new, e)
            rate_diff = -0.5 * (u + u_new)             # ω_g - b̂ - ω̂ = -ū
            st["I"] = np.where(m[None], I_new, I)
            st["z0"] = np.where(m[None], z0_new, z0)
            st["e_prev"] = np.where(m, e, e_prev)
            st["uI"] = np.where(m, uI_new, uI)
            st["u"] = np.where(m, u_new, ud)
            d = _normalize(np.where(m, rotate(d, known + h * st["u"]), dm))
        else:
            zF, y = st["zF"], st["y"]
            dc = _normalize(rotate(st["dc"], dt * wc))
            delta = _rotation_vector(dc, dav[:, k])     # x_GV - x_AV
            zF_new = zF.copy()
            y_new = _sos_step(Fd, zF_new, delta)
            rate_diff = (y_new - y) / dt                # GV rate - rate of the estimate
            st["zF"] = np.where(m[None], zF_new, zF)
            st["y"] = np.where(m, y_new, y)
            st["dc"] = dc
            d = _normalize(rotate(dc, -st["y"]))
        if cal:
            # (calibrated gyro rate) - (rate of the estimate), projected on the tilt plane
            rd = rate_diff - _dot(rate_diff, d)[:, None] * d
            b = np.where(upd[:, None], b + kcal * rd, b)
        st["d"], st["b"] = d, b
        if ring is not None:
            for key, v in st.items():
                ring[key][k % (nrb + 1)] = v
        streak = np.where(on, streak + 1, 0)
        down[:, k] = d
        gv[:, k] = dg
        bias[:, k] = b - st["uI"] if cfg.gv_correction and not cal else b
        turn[:, k] = turning
    return down, bias, turn, gv, gated


# --- the paper's Euler-angle form (small-angle reference) --------------------

def _euler_rates(phi, theta, w):
    """``φ̇ = p + tanθ (q sinφ + r cosφ)``, ``θ̇ = q cosφ - r sinφ``; w shape (R, 3)."""
    sf, cf = np.sin(phi), np.cos(phi)
    tq = np.tan(theta)
    return (w[:, 0] + tq * (w[:, 1] * sf + w[:, 2] * cf),
            w[:, 1] * cf - w[:, 2] * sf)


def _heun(phi, theta, w, dt):
    f1 = _euler_rates(phi, theta, w)
    p2, t2 = phi + dt * f1[0], theta + dt * f1[1]
    f2 = _euler_rates(p2, t2, w)
    return phi + 0.5 * dt * (f1[0] + f2[0]), theta + 0.5 * dt * (f1[1] + f2[1])


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def estimate_euler(t, gyro, accel, config: Level1Config | None = None, *,
                   accel_correction=None, initial_bias=None, time_rtol: float = 1e-3,
                   pitch_limit: float = np.deg2rad(85.0), **options) -> Level1Result:
    """The paper's Euler-angle form: ``x̂ = x_GV - F_d (x_GV - x_AV)`` on (φ, θ).

    GV: ``φ̇ = ω_x + tanθ (ω_y sinφ + ω_z cosφ)``, ``θ̇ = ω_y cosφ - ω_z sinφ``
    (calibrated gyro, Heun steps with the interval-mean rate); AV:
    ``φ = atan2(-f_y, -f_z)``, ``θ = atan2(f_x, sqrt(f_y²+f_z²))``; ``F_d``
    the Tustin image of F; the GV runs free (open-loop form, ``gv_correction``
    is ignored).  Calibration: the paper's ``ω̂_x ≈ dφ̂/dt``,
    ``ω̂_y ≈ dθ̂/dt cos φ̂`` linearise the exact inverse used here,
    ``Δω_y = Δθ̇/cos φ̂``, ``Δω_x = Δφ̇ - sin φ̂ tan θ̂ Δω_y`` (yaw-axis bias
    unobservable, kept): ``b̂ ← b̂ + (1/τ) M⁻¹(φ̂, θ̂) Δy`` where ``Δy`` is the
    step of the GV-minus-estimate difference.  Turn disconnection on the raw
    yaw rate (no low-pass, hysteresis, rollback or hold-off: those and the
    gates are in :func:`estimate` only).

    Raises
    ------
    ValueError
        Besides the input checks of :func:`estimate`, if the GV or the estimate
        reaches ``|θ| > pitch_limit`` (the Euler kinematics are singular at ±90°;
        use :func:`estimate` there), naming the sample.
    """
    cfg = replace(config or Level1Config(), **options) if options else (config or Level1Config())
    cfg = replace(cfg, gv_correction=False)
    for name in ("accel_gate", "angle_gate"):
        if getattr(cfg, name) is not None:
            raise ValueError(f"{name}={getattr(cfg, name)!r}: the gates are implemented in "
                             f"level1.estimate only, not in the Euler form (set it to None)")
    for name, off in (("turn_tau", None), ("turn_release", None), ("turn_rollback", 0.0),
                      ("calibration_holdoff", 0.0)):
        if getattr(cfg, name) != off:
            raise ValueError(f"{name}={getattr(cfg, name)!r}: implemented in level1.estimate "
                             f"only, not in the Euler form (set it to {off!r})")
    t, plan = _plan(t, gyro, accel, cfg, accel_correction, None, initial_bias, time_rtol)
    cfg, dt = plan.config, plan.dt
    G, Fz = plan.gyro, plan.f
    R, n, _ = G.shape
    Fd = plan.comp
    thr = cfg.turn_threshold
    lim = positive("pitch_limit", pitch_limit)
    av_phi = np.arctan2(-Fz[..., 1], -Fz[..., 2])
    av_th = np.arctan2(Fz[..., 0], np.hypot(Fz[..., 1], Fz[..., 2]))

    phi = np.empty((R, n))
    th = np.empty((R, n))
    gphi = np.empty((R, n))
    gth = np.empty((R, n))
    bias = np.empty((R, n, 3))
    turn = np.zeros((R, n), dtype=bool)
    b = plan.b0.copy()
    xg = [av_phi[:, 0].copy(), av_th[:, 0].copy()]     # calibrated GV
    xr = [av_phi[:, 0].copy(), av_th[:, 0].copy()]     # raw GV
    zF = np.zeros((2 * Fd.shape[0], R, 2))
    y = np.zeros((R, 2))
    phi[:, 0], th[:, 0] = xg
    gphi[:, 0], gth[:, 0] = xr
    bias[:, 0] = b

    def guard(theta, what, k):
        bad = np.abs(theta) > lim
        if np.any(bad):
            raise ValueError(
                f"Euler form: {what} pitch {np.rad2deg(theta[bad][0]):.2f} deg at sample {k} "
                f"(t={t[k]:.6g} s) exceeds pitch_limit={np.rad2deg(lim):.1f} deg; the Euler "
                f"kinematics are singular at +-90 deg, use level1.estimate (vector form)")

    if thr is not None:
        d = down_from_roll_pitch(phi[:, 0], th[:, 0])
        turn[:, 0] = np.abs(_dot(G[:, 0] - b, d)) > thr
    for k in range(1, n):
        wbar = 0.5 * (G[:, k - 1] + G[:, k])
        wc = wbar - b
        xr = list(_heun(xr[0], xr[1], wbar, dt))
        xg = list(_heun(xg[0], xg[1], wc, dt))
        guard(xg[1], "GV", k)
        if thr is None:
            on = np.ones(R, dtype=bool)
        else:
            d = down_from_roll_pitch(phi[:, k - 1], th[:, k - 1])
            on = np.abs(_dot(wc, d)) <= thr
        m = on[:, None]
        delta = np.stack([_wrap(xg[0] - av_phi[:, k]), xg[1] - av_th[:, k]], axis=-1)
        zF_new = zF.copy()
        y_new = _sos_step(Fd, zF_new, delta)
        dy = np.where(m, y_new - y, 0.0)
        zF = np.where(m[None], zF_new, zF)
        y = np.where(m, y_new, y)
        phi[:, k] = _wrap(xg[0] - y[:, 0])
        th[:, k] = xg[1] - y[:, 1]
        guard(th[:, k], "estimated", k)
        if cfg.calibration:
            dq = dy[:, 1] / np.cos(phi[:, k])
            dp = dy[:, 0] - np.sin(phi[:, k]) * np.tan(th[:, k]) * dq
            b = b.copy()
            b[:, 0] += dp / cfg.calibration_tau
            b[:, 1] += dq / cfg.calibration_tau
        gphi[:, k], gth[:, k] = xr
        bias[:, k] = b
        turn[:, k] = ~on
    lead = plan.lead
    shp = lead + (n, 3)
    return Level1Result(t=t, down=down_from_roll_pitch(phi, th).reshape(shp),
                        gyro_bias=bias.reshape(shp), turning=turn.reshape(lead + (n,)),
                        gv_down=down_from_roll_pitch(gphi, gth).reshape(shp),
                        av_down=down_from_specific_force(Fz).reshape(shp), config=cfg)
