"""A simulated multicopter flight with GNSS, as a :class:`~workbench.data.recording.Recording`
with its truth.

The shared recordings have no multicopter with GNSS; this module makes one, seeded,
with the kinematics of a thrust-vectoring vehicle, a MEMS IMU (MPU-6050 class, raw
turn-on biases, motor vibration) and a u-blox M8 class receiver.

Frame and Earth model
---------------------
Flat, non-rotating Earth about the take-off point (local NED, ``g_n = [0, 0, g]``,
``g`` = 9.80665 m/s², as :mod:`workbench.simulation.flight`); the geodetic
coordinates of the recording are that NED position mapped onto WGS-84 about a
take-off point (:func:`workbench.data.geodesy.ned_to_geodetic`).  The recording's
NED origin is the first GNSS fix (what an aircraft has); the tangent planes at the
take-off point and at that fix differ by ~1e-6 rad, far below every error here.

Flight
------
Rest on the ground with the motors off (``ground_s``), motors armed and spun up at
idle (``spinup_s``), a vertical take-off to ``altitude_m``, a hover, then legs until
the landing: each leg is a hover hold (``hover_s``; with probability ``yaw_turn_prob``
a yaw turn to the next leg's bearing at ``yaw_rate_dps`` inside it) followed by a
rest-to-rest translation to a waypoint ``leg_m`` away (within ``area_radius_m`` of
the take-off point, a height change of up to ``climb_m``) at a peak speed drawn in
``speed_mps``, its duration lengthened until the peak acceleration stays within
``max_accel_mps2``.  Every move follows the septic smoothstep

.. math:: S(x) = 35x^4 - 84x^5 + 70x^6 - 20x^7,\\quad \\max S' = 35/16,\\quad
          \\max|S''| = 16.8/\\sqrt5,

C³ at its ends, so position, velocity, acceleration and jerk are continuous.  On
top, while airborne (faded in and out over ``fade_s`` at take-off and touch-down), a
position-hold controller's motion: random-phase multisines of acceleration RMS
``wobble_deg`` (as a tilt, ``g tan``) in ``wobble_hz`` (1–3 Hz: the attitude loop)
and ``wander_accel_mps2`` in ``wander_hz`` (0.05–0.3 Hz: the position loop against
wind, faded over ``wander_fade_s`` since its position amplitude is up to a metre),
horizontal, both written as positions with analytic derivatives.

Attitude from the thrust
------------------------
A multicopter's thrust is along its body ``−z`` axis; with the linear rotor drag
``d_n = −k v_h`` (``k`` = ``rotor_drag_per_s``, horizontal NED velocity; blade
flapping and induced drag, Leishman, Macdonald, Martin & Mahony, IEEE Robotics &
Automation Magazine 21(1), 2014) the thrust acceleration is

.. math:: T_n = a_n - g_n - d_n,\\qquad z_b = -T_n/|T_n| ,

and the yaw ``ψ`` is commanded.  In 3-2-1 angles ``u = R_z(ψ)^T z_b =
(\\cos φ \\sin θ, -\\sin φ, \\cos φ \\cos θ)``, so ``φ = \\arcsin(-u_y)``,
``θ = \\operatorname{atan2}(u_x, u_z)``; the Euler rates follow analytically from
``\\dot z_b = -(I - z_b z_b^T)\\dot T_n/|T_n|`` (``\\dot T_n = j_n + k a_h``) and
``ψ̇``, and the body rates from :func:`workbench.core.geometry.euler_rates_to_body_rates`.
The truth specific force is ``f_b = C_{nb}^T (a_n - g_n)``: with ``k = 0`` it is
along ``z_b`` only (the accelerometer alone never sees the tilt); in any case the
accelerometer vertical ``−f/|f|`` is off the true vertical by about ``|a_h|/g``.

Sensors
-------
IMU: :func:`workbench.simulation.sensors.simulate_imu` with the shipped scenario's
MPU-6050 figures (noise, bias instability, scale factor), but the turn-on biases
of an *uncalibrated* sensor, drawn here per axis with a uniform magnitude in
``gyro_bias_dps`` / ``accel_bias_mg`` and a random sign (the scenario's turn-on σ
is set to 0), plus motor vibration: ``motors`` motors, each with its hover
blade-pass frequency drawn in ``blade_pass_hz`` and its harmonics
``vibration_harmonics`` (relative amplitudes), frequency ``f_m·r(t)`` with the rotor
speed ratio ``r = sqrt(|T_n|/g)`` airborne (idle ``idle_ratio`` on the ground, a
smooth throttle-up before take-off and down after touch-down, 0 motors off),
amplitude ∝ ``r²`` (an imbalance force), random per-axis weights scaled to the
per-axis RMS ``vibration_accel_rms_mps2`` / ``vibration_gyro_rms_dps`` at hover.
**Aliasing**: the continuous tones are evaluated at the IMU sample instants (point
sampling, no anti-alias filter), so a tone at ``f`` appears at
``|f − kf_s|``; the hover frequencies are redrawn until every harmonic's alias lies
at least ``min_alias_hz`` from 0 Hz (an alias near DC is a slowly varying bias that
a real badly filtered IMU can have; ``min_alias_hz = 0`` allows it).  The vibration
is a measurement disturbance: its displacement (µm) is not part of the truth.

GNSS: :func:`workbench.simulation.gnss.simulate_gnss` with the shipped scenario's
u-blox M8 figures (white 0.6 m + Gauss–Markov 2 m, τ = 180 s; 0.05 m/s; 5 Hz) and
``vertical_scale`` 1.5 (a typical VDOP/HDOP ratio); the track states
``position_std = (σ, σ, 1.5σ)``, ``σ = sqrt(0.6² + 2²)`` m, and ``velocity_std =
(0.05, 0.05, 0.075)`` m/s, constant, as a receiver's hAcc/vAcc/sAcc would.  The
intensities follow the package convention ``R = σ²/f`` (two-sided PSD).

Random streams
--------------
One seed fixes every number (:mod:`workbench.simulation`): the flight draws from
``generator(seed, "turbulence", 100 + i)`` (waypoints, position-hold motion), the
turn-on biases and the vibration from ``generator(seed, "imu", 0, 100 + i)``, the
IMU noise from ``stream(seed, "imu", 0, c)`` and the GNSS from
``stream(seed, "gnss", 0, c)``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace

import numpy as np
from scipy.integrate import cumulative_trapezoid

from workbench.core import geometry as kin
from workbench.data.geodesy import ned_to_geodetic
from workbench.data.recording import Recording, Reference, Track, geodetic_to_ned
from workbench.scenario import Scenario, as_scenario
from workbench.simulation import SeedLike, generator
from workbench.simulation.gnss import GnssParams, gnss_params_from_scenario, simulate_gnss
from workbench.simulation.sensors import (
    GRAVITY,
    ImuParams,
    imu_params_from_scenario,
    simulate_imu,
)
from workbench.core.validate import nonnegative, positive

__all__ = ["MulticopterProfile", "MulticopterTruth", "multicopter_truth",
           "multicopter_sensors", "simulate_multicopter", "default_imu_params",
           "default_gnss_params", "smoothstep7_derivatives", "SMOOTHSTEP_MAX_D1",
           "SMOOTHSTEP_MAX_D2"]

#: ``max S'`` and ``max |S''|`` of the septic smoothstep on [0, 1].
SMOOTHSTEP_MAX_D1 = 35.0 / 16.0
SMOOTHSTEP_MAX_D2 = 16.8 / math.sqrt(5.0)
_DEG = math.pi / 180.0
_G_NED = np.array([0.0, 0.0, GRAVITY])


@dataclass(frozen=True)
class MulticopterProfile:
    """How the simulated multicopter flies and vibrates (SI unless the name says).

    Ranges ``(lo, hi)`` are drawn uniformly from the seed.  See the module docstring.
    """

    ground_s: float = 10.0                       # rest, motors off
    spinup_s: float = 3.0                        # armed, idle, on the ground
    altitude_m: tuple = (10.0, 20.0)             # take-off height
    climb_speed_mps: float = 2.5                 # peak vertical speed of take-off/landing
    hover_s: tuple = (5.0, 15.0)                 # hold before each leg
    leg_m: tuple = (10.0, 50.0)                  # horizontal distance between waypoints
    climb_m: float = 3.0                         # largest height change of a leg
    area_radius_m: float = 80.0                  # waypoints within this of the take-off point
    speed_mps: tuple = (1.0, 5.0)                # peak speed of a leg
    max_accel_mps2: float = 1.0                  # peak acceleration of a leg
    yaw_turn_prob: float = 0.7                   # chance of a yaw turn before a leg
    yaw_rate_dps: tuple = (10.0, 30.0)           # peak yaw rate of a turn
    fade_s: float = 3.0                          # fade of the attitude-loop wobble
    wander_fade_s: float = 10.0                  # fade of the position-loop wander
    wobble_deg: float = 0.7                      # RMS tilt per horizontal axis, attitude loop
    wobble_hz: tuple = (1.0, 3.0)
    wander_accel_mps2: float = 0.15              # RMS acceleration per horizontal axis
    wander_hz: tuple = (0.05, 0.3)
    components: int = 6                          # sinusoids per axis of each multisine
    rotor_drag_per_s: float = 0.3                # k of d_n = -k v_h
    end_rest_s: float = 5.0                      # motors off after landing
    # vibration
    motors: int = 4
    blade_pass_hz: tuple = (80.0, 150.0)         # hover blade-pass frequency of a motor
    vibration_harmonics: tuple = (1.0, 0.5, 0.25)
    vibration_accel_rms_mps2: tuple = (1.5, 1.5, 2.5)
    vibration_gyro_rms_dps: tuple = (0.3, 0.3, 0.2)
    idle_ratio: float = 0.5                      # rotor speed / hover speed at idle
    min_alias_hz: float = 8.0
    # uncalibrated turn-on biases
    gyro_bias_dps: tuple = (0.5, 3.0)
    accel_bias_mg: tuple = (20.0, 50.0)
    # geodetic take-off point (rad, rad, m)
    takeoff: tuple = (math.radians(47.3977), math.radians(8.5456), 488.0)

    def __post_init__(self):
        for k in ("ground_s", "spinup_s", "climb_m", "fade_s", "wander_fade_s", "wobble_deg",
                  "wander_accel_mps2", "rotor_drag_per_s", "end_rest_s", "min_alias_hz",
                  "yaw_turn_prob"):
            nonnegative(k, getattr(self, k))
        for k in ("climb_speed_mps", "max_accel_mps2", "area_radius_m", "idle_ratio"):
            positive(k, getattr(self, k))
        for k in ("altitude_m", "hover_s", "leg_m", "speed_mps", "yaw_rate_dps", "wobble_hz",
                  "wander_hz", "blade_pass_hz", "gyro_bias_dps", "accel_bias_mg"):
            lo, hi = getattr(self, k)
            if not (0 <= lo <= hi) or (k not in ("gyro_bias_dps", "accel_bias_mg",
                                                 "hover_s") and lo <= 0):
                raise ValueError(f"{k} must be a range (lo, hi) with 0 < lo <= hi, "
                                 f"got {(lo, hi)!r}")
        if self.yaw_turn_prob > 1:
            raise ValueError(f"yaw_turn_prob must be in [0, 1], got {self.yaw_turn_prob!r}")
        if self.leg_m[1] >= 2 * self.area_radius_m:
            raise ValueError(f"leg_m {self.leg_m!r} does not fit in area_radius_m "
                             f"{self.area_radius_m!r}")
        if int(self.motors) < 1 or int(self.components) < 1:
            raise ValueError("motors and components must be positive integers")


@dataclass(frozen=True)
class MulticopterTruth:
    """Exact truth of a simulated multicopter flight at the IMU rate (flat Earth, NED about
    the take-off point).

    Attributes
    ----------
    time : ndarray, shape (n,)
        ``k / rate_hz`` (s).
    position, velocity, acceleration, jerk : ndarray, shape (n, 3)
        NED (m, m/s, m/s², m/s³).
    euler : ndarray, shape (n, 3)
        Roll, pitch, yaw 3-2-1 (rad), yaw wrapped to (−π, π].
    quaternion : ndarray, shape (n, 4)
        ``q_nb`` (scalar first, sign-continuous).
    euler_rate : ndarray, shape (n, 3)
        d(roll, pitch, yaw)/dt (rad/s).
    body_rate : ndarray, shape (n, 3)
        Body rate FRD w.r.t. NED (rad/s) = ideal gyro.
    specific_force : ndarray, shape (n, 3)
        ``C_nbᵀ (a_n − g_n)`` FRD (m/s²) = ideal accelerometer.
    thrust : ndarray, shape (n, 3)
        Thrust acceleration ``T_n = a_n − g_n − d_n`` (NED, m/s²).
    rotor_ratio : ndarray, shape (n,)
        Rotor speed / hover rotor speed (0 motors off).
    airborne : ndarray of bool, shape (n,)
    phase : ndarray of int, shape (n,)
        0 ground, 1 take-off/landing, 2 hover hold, 3 yaw turn (in a hold), 4 translation.
    waypoints : ndarray, shape (k, 3)
        NED of the knots of the nominal path (m).
    rate_hz : float
    """

    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    euler: np.ndarray
    quaternion: np.ndarray
    euler_rate: np.ndarray
    body_rate: np.ndarray
    specific_force: np.ndarray
    thrust: np.ndarray
    rotor_ratio: np.ndarray
    airborne: np.ndarray
    phase: np.ndarray
    waypoints: np.ndarray
    rate_hz: float

    @property
    def dcm(self) -> np.ndarray:
        """``C_nb`` body FRD to NED, shape (n, 3, 3)."""
        return kin.euler_to_dcm(self.euler)

    @property
    def down(self) -> np.ndarray:
        """Gravity direction in body axes ``C_nbᵀ e_3``, shape (n, 3)."""
        return kin.down_from_roll_pitch(self.euler[:, 0], self.euler[:, 1])

    @property
    def tilt(self) -> np.ndarray:
        """Angle between body z and the vertical (rad), shape (n,):
        ``atan2(sqrt(d_x² + d_y²), d_z)`` of the down vector ``d``."""
        d = self.down
        return np.arctan2(np.hypot(d[:, 0], d[:, 1]), d[:, 2])


# ------------------------------------------------------------------------ smooth paths

def smoothstep7_derivatives(x: np.ndarray) -> tuple[np.ndarray, ...]:
    """``S(x) = 35x⁴ − 84x⁵ + 70x⁶ − 20x⁷`` and its first three derivatives, ``x`` clipped
    to [0, 1] (the derivatives are 0 outside)."""
    x = np.asarray(x, float)
    inside = (x > 0) & (x < 1)
    x = np.clip(x, 0.0, 1.0)
    s = x**4 * (35 - 84 * x + 70 * x**2 - 20 * x**3)
    d1 = 140 * x**3 * (1 - x) ** 3
    d2 = 420 * x**2 * (1 - x) ** 2 * (1 - 2 * x)
    d3 = 840 * x * (1 - x) * (1 - 5 * x + 5 * x**2)
    return s, np.where(inside, d1, 0.0), np.where(inside, d2, 0.0), np.where(inside, d3, 0.0)


def _path(t: np.ndarray, knot_t: np.ndarray, knot_v: np.ndarray) -> list[np.ndarray]:
    """Rest-to-rest smoothstep between consecutive knots: value and 3 derivatives at ``t``.

    ``knot_t`` (k,) increasing, ``knot_v`` (k, m); before/after: the first/last value.
    """
    j = np.clip(np.searchsorted(knot_t, t, side="right") - 1, 0, knot_t.size - 2)
    t0, tau = knot_t[j], knot_t[j + 1] - knot_t[j]
    dv = knot_v[j + 1] - knot_v[j]
    s, d1, d2, d3 = smoothstep7_derivatives((t - t0) / tau)
    out = [knot_v[j] + dv * s[:, None]]
    for k, d in enumerate((d1, d2, d3), 1):
        out.append(dv * (d / tau**k)[:, None])
    return out


def _multisine(rng, t, rms, band, K):
    """Random-phase sum of ``K`` sinusoids per axis of acceleration RMS ``rms`` (m/s²) in
    ``band`` (Hz), written as position: ``p = −Σ A/ω² sin(ωt+φ)``; returns p and its 3
    derivatives, each (n, 2) (north, east)."""
    f = rng.uniform(band[0], band[1], (K, 2))
    ph = rng.uniform(0, 2 * np.pi, (K, 2))
    A = rms * math.sqrt(2.0 / K)                 # equal amplitudes, RMS of the sum = rms
    w = 2 * np.pi * f
    arg = w[None] * t[:, None, None] + ph[None]
    s, c = np.sin(arg), np.cos(arg)
    B = -A / w**2
    return [np.sum(B * s, 1), np.sum(B * w * c, 1), np.sum(-B * w**2 * s, 1),
            np.sum(-B * w**3 * c, 1)]


_BINOM = ((1,), (1, 1), (1, 2, 1), (1, 3, 3, 1))


def _envelope(t: np.ndarray, t_on: float, t_off: float, fade: float) -> list[np.ndarray]:
    """``E(t) = S((t − t_on)/fade)·S((t_off − t)/fade)`` and its first three derivatives
    (a step at ``t_on`` and ``t_off`` when ``fade = 0``)."""
    if fade <= 0:
        return [((t >= t_on) & (t <= t_off)).astype(float)] + [np.zeros_like(t)] * 3
    a = smoothstep7_derivatives((t - t_on) / fade)
    b = smoothstep7_derivatives((t_off - t) / fade)
    u = [a[k] / fade**k for k in range(4)]
    d = [b[k] * (-1.0 / fade) ** k for k in range(4)]       # the argument runs backwards
    return [sum(c * u[i] * d[k - i] for i, c in enumerate(_BINOM[k])) for k in range(4)]


def _leg_duration(dist: float, speed: float, a_max: float) -> float:
    """Rest-to-rest smoothstep duration with peak speed ≤ ``speed`` and acceleration ≤ ``a_max``."""
    if dist <= 0:
        return 0.0
    return max(SMOOTHSTEP_MAX_D1 * dist / speed, math.sqrt(SMOOTHSTEP_MAX_D2 * dist / a_max))


def _schedule(rng, duration: float, p: MulticopterProfile):
    """Knots of the nominal path and of the yaw, the take-off and touch-down times, and
    the phase intervals."""
    t_to = p.ground_s + p.spinup_s
    h = rng.uniform(*p.altitude_m)
    tau_up = _leg_duration(h, p.climb_speed_mps, p.max_accel_mps2)
    psi = rng.uniform(-np.pi, np.pi)
    pk_t, pk_v = [0.0, t_to], [np.zeros(3), np.zeros(3)]
    yk_t, yk_v = [0.0], [psi]
    phases = [(0.0, t_to, 0)]
    t = t_to + tau_up
    pos = np.array([0.0, 0.0, -h])
    pk_t.append(t)
    pk_v.append(pos.copy())
    phases.append((t_to, t, 1))

    def landing_time(z):
        return _leg_duration(-z, p.climb_speed_mps, p.max_accel_mps2) + p.end_rest_s + 1.0

    if t + landing_time(pos[2]) > duration:
        raise ValueError(f"duration_s {duration!r} is too short for the take-off and landing "
                         f"(need more than {t + landing_time(pos[2]):.1f} s)")
    while True:
        hold = rng.uniform(*p.hover_s)
        # next waypoint: leg_m away, inside the area
        for _ in range(200):
            dist = rng.uniform(*p.leg_m)
            brg = rng.uniform(-np.pi, np.pi)
            tgt = pos[:2] + dist * np.array([np.cos(brg), np.sin(brg)])
            if np.hypot(*tgt) <= p.area_radius_m:
                break
        else:                                     # pragma: no cover - the area always has room
            brg = math.atan2(-pos[1], -pos[0])
            tgt = pos[:2] + dist * np.array([np.cos(brg), np.sin(brg)])
        dz = rng.uniform(-p.climb_m, p.climb_m)
        new = np.array([tgt[0], tgt[1], min(pos[2] + dz, -2.0)])
        speed = rng.uniform(*p.speed_mps)
        tau = _leg_duration(float(np.linalg.norm(new - pos)), speed, p.max_accel_mps2)
        turn = rng.uniform() < p.yaw_turn_prob
        rate = rng.uniform(*p.yaw_rate_dps) * _DEG
        dpsi = float(kin.wrap_angle(brg - yk_v[-1])) if turn else 0.0
        turn = turn and abs(dpsi) > _DEG
        tau_psi = SMOOTHSTEP_MAX_D1 * abs(dpsi) / rate if turn else 0.0
        hold = max(hold, tau_psi + 2.0 if turn else 1.0)
        if t + hold + tau + landing_time(new[2]) > duration:
            break
        if turn:
            ts = t + 0.5 * (hold - tau_psi)
            yk_t += [ts, ts + tau_psi]
            yk_v += [yk_v[-1], yk_v[-1] + dpsi]
            phases += [(t, ts, 2), (ts, ts + tau_psi, 3), (ts + tau_psi, t + hold, 2)]
        else:
            phases.append((t, t + hold, 2))
        t += hold
        pk_t.append(t)
        pk_v.append(pos.copy())
        t += tau
        pk_t.append(t)
        pk_v.append(new.copy())
        phases.append((t - tau, t, 4))
        pos = new
    tau_dn = _leg_duration(-pos[2], p.climb_speed_mps, p.max_accel_mps2)
    t_land = duration - p.end_rest_s - 1.0
    if t_land - tau_dn > t:
        phases.append((t, t_land - tau_dn, 2))
        pk_t.append(t_land - tau_dn)
        pk_v.append(pos.copy())
    phases.append((t_land - tau_dn, t_land, 1))
    pk_t.append(t_land)
    pk_v.append(np.array([pos[0], pos[1], 0.0]))
    phases.append((t_land, duration + 1.0, 0))
    pk_t.append(duration + 1.0)
    pk_v.append(pk_v[-1].copy())
    yk_t.append(duration + 1.0)
    yk_v.append(yk_v[-1])
    return (np.array(pk_t), np.array(pk_v), np.array(yk_t), np.array(yk_v)[:, None],
            t_to, t_land, phases)


def _one_root(seed: SeedLike) -> SeedLike:
    """A Generator becomes one SeedSequence (one draw), so that every stream of one
    simulation derives from the same root; ints and SeedSequences pass unchanged."""
    if isinstance(seed, np.random.Generator):
        return np.random.SeedSequence(int(seed.integers(0, 2**63)))
    return seed


def multicopter_truth(seed: SeedLike, duration_s: float = 300.0, rate_hz: float = 200.0,
                      profile: MulticopterProfile | None = None) -> MulticopterTruth:
    """The exact truth of a seeded multicopter flight (model in the module docstring).

    Parameters
    ----------
    seed : int, SeedSequence or Generator
        Root seed; the flight uses the streams ``generator(seed, "turbulence", 100 + i)``.
    duration_s : float
        Length (s); the samples are ``k / rate_hz`` for ``k·dt < duration_s``.
    rate_hz : float
        IMU rate (Hz).
    profile : MulticopterProfile, optional

    Returns
    -------
    MulticopterTruth
    """
    p = profile or MulticopterProfile()
    seed = _one_root(seed)
    duration_s, rate_hz = positive("duration_s", duration_s), positive("rate_hz", rate_hz)
    n = int(math.ceil(duration_s * rate_hz - 1e-9))
    t = np.arange(n) / rate_hz
    pk_t, pk_v, yk_t, yk_v, t_to, t_land, phases = _schedule(
        generator(seed, "turbulence", 100), duration_s, p)
    P = _path(t, pk_t, pk_v)
    Y = _path(t, yk_t, yk_v)
    # position-hold motion, faded in after take-off starts and out before touch-down
    rng = generator(seed, "turbulence", 101)
    wob = _multisine(rng, t, GRAVITY * math.tan(p.wobble_deg * _DEG), p.wobble_hz, p.components)
    wan = _multisine(rng, t, p.wander_accel_mps2, p.wander_hz, p.components)
    for m, fade in ((wob, p.fade_s), (wan, p.wander_fade_s)):
        E = _envelope(t, t_to, t_land, fade)
        for k in range(4):                        # (E m)^(k) = Σ C(k,i) E^(i) m^(k-i)
            P[k][:, :2] += sum(c * E[i][:, None] * m[k - i] for i, c in enumerate(_BINOM[k]))
    pos, vel, acc, jerk = P
    psi, dpsi = Y[0][:, 0], Y[1][:, 0]
    # thrust direction -> roll, pitch; analytic rates
    k_d = p.rotor_drag_per_s
    vh = vel * np.array([1.0, 1.0, 0.0])
    ah = acc * np.array([1.0, 1.0, 0.0])
    T = acc - _G_NED + k_d * vh
    Td = jerk + k_d * ah
    Tn = np.linalg.norm(T, axis=1, keepdims=True)
    z = -T / Tn
    # ż = -(I - z zᵀ) Ṫ / |T|
    zd = -(Td - z * np.sum(z * Td, axis=1, keepdims=True)) / Tn
    c, s = np.cos(psi), np.sin(psi)
    ux = c * z[:, 0] + s * z[:, 1]
    uy = -s * z[:, 0] + c * z[:, 1]
    uz = z[:, 2]
    uxd = c * zd[:, 0] + s * zd[:, 1] + dpsi * (-s * z[:, 0] + c * z[:, 1])
    uyd = -s * zd[:, 0] + c * zd[:, 1] + dpsi * (-c * z[:, 0] - s * z[:, 1])
    uzd = zd[:, 2]
    rxz = np.hypot(ux, uz)
    phi = np.arctan2(-uy, rxz)
    theta = np.arctan2(ux, uz)
    dphi = -uyd / rxz
    dtheta = (uz * uxd - ux * uzd) / rxz**2
    euler = np.stack([phi, theta, psi], -1)
    omega = kin.euler_rates_to_body_rates(euler, np.stack([dphi, dtheta, dpsi], -1))
    q = kin.euler_to_quat(euler)
    flip = np.concatenate([[False], np.sum(q[1:] * q[:-1], 1) < 0])
    q = q * np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)[:, None]
    C = kin.euler_to_dcm(euler)
    f_b = np.einsum("nji,nj->ni", C, acc - _G_NED)
    # rotor speed ratio: idle on the ground once armed, throttle up over the last second
    # before take-off, down over the second after touch-down
    ratio_air = np.sqrt(Tn[:, 0] / GRAVITY)
    thr_up = smoothstep7_derivatives((t - (t_to - 1.0)) / 1.0)[0]
    thr_dn = smoothstep7_derivatives(((t_land + 1.0) - t) / 1.0)[0]
    blend = np.where(t < t_land, thr_up, thr_dn)
    armed = (t >= p.ground_s) & (t < t_land + 1.0)
    ratio = np.where(armed, p.idle_ratio + (ratio_air - p.idle_ratio) * blend, 0.0)
    phase = np.zeros(n, int)
    for a, b, k in phases:
        phase[(t >= a) & (t < b)] = k
    airborne = (t > t_to) & (t < t_land)
    return MulticopterTruth(
        time=t, position=pos, velocity=vel, acceleration=acc, jerk=jerk,
        euler=np.stack([phi, theta, kin.wrap_angle(psi)], -1), quaternion=q,
        euler_rate=np.stack([dphi, dtheta, dpsi], -1), body_rate=omega, specific_force=f_b,
        thrust=T, rotor_ratio=ratio, airborne=airborne, phase=phase, waypoints=pk_v,
        rate_hz=rate_hz)


# ------------------------------------------------------------------------------ sensors

def default_imu_params(scenario: Scenario | Mapping | None = None) -> ImuParams:
    """The scenario's IMU (default: the shipped MPU-6050) without its turn-on σ (the raw
    turn-on biases are drawn by :func:`multicopter_sensors`)."""
    imu = imu_params_from_scenario(as_scenario(scenario))
    return ImuParams(replace(imu.gyro, turn_on_sigma=0.0), replace(imu.accel, turn_on_sigma=0.0))


def default_gnss_params(scenario: Scenario | Mapping | None = None,
                        vertical_scale: float = 1.5) -> GnssParams:
    """The scenario's receiver (default: the shipped u-blox M8 class) with a vertical
    error ``vertical_scale`` times the horizontal."""
    return replace(gnss_params_from_scenario(as_scenario(scenario)),
                   vertical_scale=vertical_scale)


def _alias(f: np.ndarray, fs: float) -> np.ndarray:
    """Apparent frequency of a tone ``f`` point-sampled at ``fs``: ``|f − fs·round(f/fs)|``."""
    return np.abs(f - fs * np.round(f / fs))


def _vibration(rng, truth: MulticopterTruth, p: MulticopterProfile):
    """Vibration of the accelerometer (m/s²) and gyro (rad/s) at the IMU samples, (n, 3)
    each, and the hover blade-pass frequencies (motors,)."""
    fs = truth.rate_hz
    H = np.asarray(p.vibration_harmonics, float)
    M = int(p.motors)
    harm = np.arange(1, H.size + 1)
    for _ in range(1000):
        f0 = rng.uniform(*p.blade_pass_hz, M)
        if np.all(_alias(f0[:, None] * harm[None], fs) >= p.min_alias_hz):
            break
    else:
        raise ValueError(f"no blade-pass frequencies in {p.blade_pass_hz} Hz keep every "
                         f"harmonic's alias at {fs:g} Hz {p.min_alias_hz:g} Hz from 0")
    ph0 = rng.uniform(0, 2 * np.pi, (M, H.size, 2, 3))
    w = rng.uniform(0.5, 1.0, (M, H.size, 2, 3)) * H[None, :, None, None]
    # RMS of a sum of tones of amplitudes a: sqrt(Σa²/2)
    target = np.stack([np.asarray(p.vibration_accel_rms_mps2, float),
                       np.deg2rad(np.asarray(p.vibration_gyro_rms_dps, float))])
    amp = w * (target / np.sqrt(np.sum(w**2, axis=(0, 1)) / 2.0))[None, None]
    r = truth.rotor_ratio
    turns = cumulative_trapezoid(r, truth.time, initial=0.0)          # ∫ r dt (s)
    out = np.zeros((2, truth.time.size, 3))
    for m in range(M):
        for h in range(H.size):
            arg = 2 * np.pi * f0[m] * harm[h] * turns
            for j in range(2):
                out[j] += (r**2)[:, None] * amp[m, h, j][None] * np.sin(arg[:, None] +
                                                                        ph0[m, h, j][None])
    return out[0], out[1], f0


def multicopter_sensors(truth: MulticopterTruth, seed: SeedLike,
                        profile: MulticopterProfile | None = None,
                        imu: ImuParams | None = None, gnss: GnssParams | None = None) -> dict:
    """IMU (with raw turn-on biases and vibration) and GNSS of a multicopter truth.

    Returns
    -------
    dict
        ``gyro``, ``accel`` (n, 3) rad/s, m/s²; ``gyro_bias``, ``accel_bias`` (3,) the
        drawn turn-on biases; ``vib_gyro``, ``vib_accel`` (n, 3) the vibration added;
        ``blade_pass_hz`` (motors,); ``imu`` (ImuOutput), ``gnss`` (GnssOutput);
        ``imu_params``, ``gnss_params``.
    """
    p = profile or MulticopterProfile()
    seed = _one_root(seed)
    imu = imu or default_imu_params()
    gnss = gnss or default_gnss_params()
    out = simulate_imu(truth, imu, seed, runs=1)
    rng = generator(seed, "imu", 0, 100)
    mag_g = rng.uniform(*p.gyro_bias_dps, 3) * _DEG
    mag_a = rng.uniform(*p.accel_bias_mg, 3) * 1e-3 * GRAVITY
    sg = np.where(rng.uniform(size=3) < 0.5, -1.0, 1.0)
    sa = np.where(rng.uniform(size=3) < 0.5, -1.0, 1.0)
    bg, ba = mag_g * sg, mag_a * sa
    va, vg, f0 = _vibration(generator(seed, "imu", 0, 101), truth, p)
    g = simulate_gnss(truth, gnss, seed, runs=1)
    return {"gyro": out.gyro[0] + bg + vg, "accel": out.accel[0] + ba + va,
            "gyro_bias": bg, "accel_bias": ba, "vib_gyro": vg, "vib_accel": va,
            "blade_pass_hz": f0, "imu": out, "gnss": g, "imu_params": imu, "gnss_params": gnss}


def simulate_multicopter(seed: SeedLike, duration_s: float = 300.0, rate_hz: float = 200.0,
                         profile: MulticopterProfile | None = None, *,
                         imu: ImuParams | None = None, gnss: GnssParams | None = None,
                         name: str = "multicopter_sim") -> Recording:
    """A seeded multicopter flight with GNSS, as a recording with its truth.

    Parameters
    ----------
    seed : int, SeedSequence or Generator
        One seed fixes every number (streams in the module docstring).
    duration_s : float
        Length (s), at least the take-off, a hover and the landing (~60 s).
    rate_hz : float
        IMU rate (Hz); the GNSS rate is the receiver's (5 Hz).
    profile : MulticopterProfile, optional
        The flight, vibration and turn-on biases (defaults in the class).
    imu : ImuParams, optional
        IMU statistics (default :func:`default_imu_params`: MPU-6050, turn-on σ 0).
    gnss : GnssParams, optional
        Receiver statistics (default :func:`default_gnss_params`: u-blox M8 class).
    name : str

    Returns
    -------
    Recording
        ``kind="simulation"``, body FRD; ``gyro`` (n, 3) rad/s, ``accel`` (n, 3) m/s²;
        ``gnss``: Track at the receiver rate (valid fixes only: none in an outage or
        before the latency has passed) with ``position_ned`` (m, about the first fix),
        ``velocity_ned`` (m/s), ``lat``, ``lon`` (rad), ``h`` (m), constant
        ``position_std``, ``velocity_std`` (3,) (m, m/s), ``origin`` the first fix;
        ``reference``: source ``truth``, ``quaternion`` (``q_nb``, NED), roll, pitch,
        yaw (rad), ``down``, and a ``track`` at the IMU samples (position about the same
        origin, velocity, lat/lon/h).  ``metadata["simulation"]``: the profile, the
        drawn turn-on biases (rad/s, m/s²), the blade-pass frequencies (Hz), the
        receiver σ; no estimator reads it.
    """
    p = profile or MulticopterProfile()
    seed = _one_root(seed)
    truth = multicopter_truth(seed, duration_s, rate_hz, p)
    s = multicopter_sensors(truth, seed, p, imu, gnss)
    g, gp = s["gnss"], s["gnss_params"]
    to = p.takeoff
    ok = g.valid                                  # a receiver reports no fix in an outage
    if not ok.any():
        raise ValueError("the receiver gave no valid fix (outages or latency cover the flight)")
    pos_fix = g.pos[0, ok]
    lat, lon, h = ned_to_geodetic(pos_fix, to)
    origin = (float(lat[0]), float(lon[0]), float(h[0]))
    sig_p = math.hypot(gp.position_sigma, gp.gm_position_sigma)
    sig_v = math.hypot(gp.velocity_sigma, gp.gm_velocity_sigma)
    vs = np.array([1.0, 1.0, gp.vertical_scale])
    track = Track(time=g.time[ok], position_ned=geodetic_to_ned(lat, lon, h, origin),
                  velocity_ned=g.vel[0, ok], lat=lat, lon=lon, h=h, position_std=sig_p * vs,
                  velocity_std=sig_v * vs, origin=origin)
    tl, tn, th = ned_to_geodetic(truth.position, to)
    ref_track = Track(time=truth.time, position_ned=geodetic_to_ned(tl, tn, th, origin),
                      velocity_ned=truth.velocity, lat=tl, lon=tn, h=th, origin=origin)
    e = truth.euler
    ref = Reference(source="truth", time=truth.time, down=truth.down,
                    quaternion=truth.quaternion, earth_frame="NED", roll=e[:, 0],
                    pitch=e[:, 1], yaw=e[:, 2], track=ref_track)
    meta = {"simulation": {
        "model": "workbench.data.multicopter",
        "seed": int(seed) if isinstance(seed, (int, np.integer)) else None,
        "profile": asdict(p), "gyro_turn_on_bias_rad_s": s["gyro_bias"].tolist(),
        "accel_turn_on_bias_m_s2": s["accel_bias"].tolist(),
        "blade_pass_hz": s["blade_pass_hz"].tolist(), "gnss_position_sigma_m": sig_p,
        "gnss_velocity_sigma_mps": sig_v, "takeoff": list(to)}}
    return Recording(name=name, kind="simulation", time=truth.time, gyro=s["gyro"],
                     accel=s["accel"], rate_hz=rate_hz,
                     sensor_frame="simulated multicopter body FRD (x forward, y right, z down)",
                     frd=True, gnss=track, reference=ref, metadata=meta)
