"""Flight profiles and their exact truth (flat-Earth local NED).

Frame and Earth model
---------------------
Flat, non-rotating Earth: the navigation frame is a local NED frame fixed at
the take-off point (``position = [north, east, down]`` m, altitude ``h = -down``),
constant gravity ``g_ned = [0, 0, +g]`` with ``g = 9.80665 m/s²``.  Earth rate,
transport rate and the curvature of the Earth are neglected, which is fine over
the few kilometres and minutes of a small-UAV mission (Earth rate 15 °/h is
below the MEMS gyro noise; the curvature over 10 km tilts the vertical by 0.09°).

Profile
-------
A mission is a list of segments; each sets targets for airspeed ``V``,
flight-path angle ``gamma`` (climb), wind-axis bank ``mu`` and angle of attack
``alpha``, reached from the previous values by the septic smoothstep

.. math:: S(x) = 35x^4 - 84x^5 + 70x^6 - 20x^7, \\quad x = (t - t_k)/\\tau_k \\in [0, 1],

which is C³ (its first three derivatives vanish at both ends), so every
variable, its rate and its acceleration are continuous.  The turn is
coordinated (no lateral specific force):

.. math:: \\dot\\chi = \\frac{\\tan\\mu}{V}\\Big(g + \\frac{V\\dot\\gamma}{\\cos\\gamma}\\Big)
          \\quad(\\text{level flight: } \\tan\\mu = V\\dot\\chi/g),

and the heading ``chi`` is its integral (cumulative Simpson).  The body axes
are the wind axes ``C_nw = R_z(chi) R_y(gamma) R_x(mu)`` pitched up by ``alpha``
(no sideslip): ``C_nb = C_nw R_y(alpha)``.  Velocity ``v = V C_nw e_x``; the
acceleration ``a = dv/dt`` and the body rates are exact derivatives of the smooth
profile; position is the cumulative Simpson integral of ``v``.  The truth of an
ideal IMU is then

.. math:: \\omega_b = R_y(\\alpha)^T E(\\mu,\\gamma)[\\dot\\mu,\\dot\\gamma,\\dot\\chi]^T
                      + [0, \\dot\\alpha, 0]^T,\\qquad
          f_b = C_{nb}^T (a_{ned} - g_{ned}),

so at rest ``f_b = [0, 0, -g]``.

Turbulence (optional, seeded)
-----------------------------
Small random perturbations added on top of the deterministic profile: an
attitude perturbation ``delta`` (3-2-1 angles, ``C_nb <- C_nb R(delta)``,
``omega_b <- R(delta)^T omega_b + E(delta) d(delta)/dt``) and a translational
acceleration ``delta_a`` (NED) with its exactly integrated ``delta_v``,
``delta_p``.  Each of the six channels is a random-phase multisine
``sum_k A_k sin(2 pi f_k t + phi_k)`` whose ``K`` frequencies are log-spaced over
a band (jittered), with ``A_k^2 ∝ delta f_k / (1 + (f_k/f_c)^2)`` normalised to the
configured RMS; derivatives are analytic.  It is faded in and out by a smooth
envelope (per-segment ``turbulence`` flag) and is drawn from the ``turbulence``
random stream only (see :mod:`workbench.simulation`), so it is the same for
every run and every estimator given the seed.

Note for the AV: a translational perturbation is real motion and tilts the
accelerometer vertical by about ``|delta_a_horizontal| / g``; a pure attitude
perturbation does not.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import cumulative_simpson

from workbench.simulation import SeedLike, generator
from workbench.core import geometry as kin
from workbench.core.validate import finite, nonnegative, positive
from workbench.core.constants import G0
from workbench.scenario import Scenario, Section, as_scenario

__all__ = [
    "GRAVITY",
    "G_NED",
    "Segment",
    "Turbulence",
    "FlightProfile",
    "Truth",
    "profile_from_scenario",
    "generate_flight",
    "flight_from_scenario",
    "smoothstep7",
    "turbulence_components",
]

#: Standard gravity (m/s²) and the gravity vector in NED (down positive).
GRAVITY = G0
G_NED = np.array([0.0, 0.0, GRAVITY])

_DEG = math.pi / 180.0

_SEGMENT_KEYS = ("label", "duration_s", "speed_mps", "climb_deg", "bank_deg", "alpha_deg",
                 "transition_s", "stationary", "turbulence")


@dataclass(frozen=True)
class Segment:
    """One leg of a mission.  Targets left ``None`` keep the previous value.

    Attributes
    ----------
    label : str
        Name (several segments may share one; see :meth:`Truth.mask`).
    duration : float
        Length (s).
    speed : float or None
        Target airspeed = ground speed (no wind) (m/s).
    climb : float or None
        Target flight-path angle ``gamma`` (rad, positive up).
    bank : float or None
        Target wind-axis bank ``mu`` (rad, positive right wing down = right turn).
    alpha : float or None
        Target angle of attack (rad); pitch = gamma + alpha in wings-level flight.
    transition : float or None
        Time to reach the targets (s), at most ``duration``; ``None`` = the profile default.
    stationary : bool
        Marks the stationary part used by the frequency-separation check: straight,
        level, constant speed, nothing changes but the turbulence.
    turbulence : bool or None
        Turbulence on/off from this segment on (``None`` keeps the previous state).
    """

    label: str
    duration: float
    speed: float | None = None
    climb: float | None = None
    bank: float | None = None
    alpha: float | None = None
    transition: float | None = None
    stationary: bool = False
    turbulence: bool | None = None


@dataclass(frozen=True)
class Turbulence:
    """Random-phase multisine perturbations (see the module docstring).

    Attributes
    ----------
    enabled : bool
        Master switch (``generate_flight(..., turbulence=False)`` also disables it).
    attitude_sigma : float
        RMS of each of the three attitude perturbation angles (rad).
    accel_sigma : float
        RMS of each NED component of the translational acceleration (m/s²).
    band : tuple of float
        ``(f_low, f_high)`` frequency band of the multisines (Hz).
    corner : float
        Corner frequency ``f_c`` of the spectrum shape ``1 / (1 + (f/f_c)^2)`` (Hz).
    components : int
        Number of sinusoids per channel.
    """

    enabled: bool = True
    attitude_sigma: float = 0.5 * _DEG
    accel_sigma: float = 0.05
    band: tuple[float, float] = (0.1, 5.0)
    corner: float = 1.0
    components: int = 16


@dataclass(frozen=True)
class FlightProfile:
    """A mission: segments, initial state and turbulence settings (SI units)."""

    segments: tuple[Segment, ...]
    initial_speed: float = 0.0
    initial_heading: float = 0.0
    initial_altitude: float = 0.0
    transition: float = 5.0
    turning_threshold: float = 1.0 * _DEG
    turbulence: Turbulence = field(default_factory=Turbulence)

    @property
    def duration(self) -> float:
        """Total length of the mission (s)."""
        return float(sum(s.duration for s in self.segments))


@dataclass(frozen=True)
class Truth:
    """Exact truth of a flight at the IMU rate.

    Attributes
    ----------
    time : ndarray, shape (n,)
        ``k / rate_hz`` (s).
    attitude : ndarray, shape (n, 3)
        Roll, pitch, yaw 3-2-1 (rad); yaw wrapped to (-pi, pi].
    dcm : ndarray, shape (n, 3, 3)
        ``C_nb`` body FRD to NED.
    quaternion : ndarray, shape (n, 4)
        ``q_nb`` scalar first, sign-continuous in time.
    body_rate : ndarray, shape (n, 3)
        Angular rate of body w.r.t. NED in body axes FRD (rad/s) = ideal gyro.
    specific_force : ndarray, shape (n, 3)
        ``C_nb^T (a - g_ned)`` in body FRD (m/s²) = ideal accelerometer.
    euler_rate : ndarray, shape (n, 3)
        ``d(roll, pitch, yaw)/dt`` (rad/s).
    position, velocity, acceleration : ndarray, shape (n, 3)
        NED (m, m/s, m/s²).
    speed : ndarray, shape (n,)
        Nominal airspeed ``V`` (m/s).
    stationary : ndarray of bool, shape (n,)
        Samples of the segments marked stationary.
    turning : ndarray of bool, shape (n,)
        Samples where the nominal bank exceeds ``turning_threshold``.
    segment_id : ndarray of int, shape (n,)
        Index of the segment of each sample.
    segment_labels : tuple of str
    segment_bounds : ndarray, shape (K, 2)
        Start and end time of each segment (s).
    rate_hz : float
        Sample rate.
    turbulent : bool
        Whether turbulence was added.
    """

    time: np.ndarray
    attitude: np.ndarray
    dcm: np.ndarray
    quaternion: np.ndarray
    body_rate: np.ndarray
    specific_force: np.ndarray
    euler_rate: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    speed: np.ndarray
    stationary: np.ndarray
    turning: np.ndarray
    segment_id: np.ndarray
    segment_labels: tuple[str, ...]
    segment_bounds: np.ndarray
    rate_hz: float
    turbulent: bool

    @property
    def dt(self) -> float:
        """Sample interval ``1 / rate_hz`` (s)."""
        return 1.0 / self.rate_hz

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.time.size)

    def mask(self, label: str) -> np.ndarray:
        """Boolean mask (n,) of the samples in the segments labelled ``label``."""
        ids = [i for i, lab in enumerate(self.segment_labels) if lab == label]
        if not ids:
            from workbench.core.validate import choice
            choice("segment label", label, sorted(set(self.segment_labels)))
        return np.isin(self.segment_id, ids)


# ---------------------------------------------------------------- smooth schedule
def smoothstep7(x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Septic smoothstep and its first two derivatives, clipped to [0, 1].

    .. math::

        S = x^4(35 - 84x + 70x^2 - 20x^3),\\; S' = 140x^3(1-x)^3,\\;
        S'' = 420x^2(1-x)^2(1-2x)

    for ``0 <= x <= 1``; ``S = 0`` below and ``1`` above, derivatives zero outside.

    Parameters
    ----------
    x : array_like
        Normalised time.

    Returns
    -------
    S, dS/dx, d²S/dx² : ndarray, shape of ``x``
    """
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    y = 1.0 - x
    s = x**4 * (35.0 - 84.0 * x + 70.0 * x**2 - 20.0 * x**3)
    d1 = 140.0 * x**3 * y**3
    d2 = 420.0 * x**2 * y**2 * (1.0 - 2.0 * x)
    return s, d1, d2


def _schedule(t: np.ndarray, starts: np.ndarray, taus: np.ndarray, values: np.ndarray,
              initial: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``u(t) = u0 + sum_k (u_k - u_{k-1}) S((t - t_k)/tau_k)`` with its two derivatives."""
    u = np.full_like(t, initial)
    du = np.zeros_like(t)
    ddu = np.zeros_like(t)
    prev = initial
    for t0, tau, v in zip(starts, taus, values, strict=True):
        step = v - prev
        prev = v
        if step == 0.0:
            continue
        lo, hi = np.searchsorted(t, [t0, t0 + tau])
        s, d1, d2 = smoothstep7((t[lo:hi] - t0) / tau)
        u[lo:hi] += step * s
        u[hi:] += step
        du[lo:hi] += step * d1 / tau
        ddu[lo:hi] += step * d2 / tau**2
    return u, du, ddu


# ---------------------------------------------------------------- scenario parsing
def _segment_from_table(i: int, tab: Mapping) -> Segment:
    where = f"flight.segments[{i}]"
    if not isinstance(tab, Mapping):
        raise ValueError(f"{where} must be a table, got {tab!r}")
    for k in tab:
        if k not in _SEGMENT_KEYS:
            close = difflib.get_close_matches(k, _SEGMENT_KEYS, n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"unknown key {where}.{k}{hint}")
    if "duration_s" not in tab:
        raise ValueError(f"{where}.duration_s is required")

    def ang(key):
        return None if key not in tab else finite(f"{where}.{key}", tab[key]) * _DEG

    def flag(key, default):
        v = tab.get(key, default)
        if v is not None and not isinstance(v, bool):
            raise ValueError(f"{where}.{key} must be true or false, got {v!r}")
        return v

    label = tab.get("label", f"segment{i}")
    if not isinstance(label, str) or not label:
        raise ValueError(f"{where}.label must be a non-empty string, got {label!r}")
    return Segment(
        label=label,
        duration=positive(f"{where}.duration_s", tab["duration_s"]),
        speed=(None if "speed_mps" not in tab
               else nonnegative(f"{where}.speed_mps", tab["speed_mps"])),
        climb=ang("climb_deg"),
        bank=ang("bank_deg"),
        alpha=ang("alpha_deg"),
        transition=None if "transition_s" not in tab
        else positive(f"{where}.transition_s", tab["transition_s"]),
        stationary=flag("stationary", False),
        turbulence=flag("turbulence", None),
    )


def profile_from_scenario(scenario: Scenario | Section | Mapping) -> FlightProfile:
    """Build the :class:`FlightProfile` of a scenario's ``[flight]`` table (degrees → rad).

    Parameters
    ----------
    scenario : Scenario or Section
        A loaded scenario (:func:`workbench.scenario.load_scenario`; a full dict is
        validated by :func:`workbench.scenario.as_scenario`) or its ``flight`` table
        (``scenario.flight``).

    Raises
    ------
    ValueError
        For a missing or invalid key, naming it.
    """
    if isinstance(scenario, Scenario):
        fl = scenario.flight
    elif isinstance(scenario, Section):
        fl = scenario
    else:
        fl = as_scenario(scenario).flight
    if "segments" not in fl:
        raise ValueError("scenario has no [flight] table with segments")
    segs = fl.segments
    if not isinstance(segs, (list, tuple)) or not segs:
        raise ValueError("flight.segments must be a non-empty list of tables")
    tb = fl.turbulence
    band = tb.band_hz
    if not (isinstance(band, (list, tuple)) and len(band) == 2):
        raise ValueError(f"flight.turbulence.band_hz must be [low, high], got {list(band)!r}")
    lo = positive("flight.turbulence.band_hz[0]", band[0])
    hi = positive("flight.turbulence.band_hz[1]", band[1])
    if hi <= lo:
        raise ValueError(f"flight.turbulence.band_hz must be increasing, got {list(band)!r}")
    comps = tb.components
    if not isinstance(comps, int) or isinstance(comps, bool) or comps < 1:
        raise ValueError(f"flight.turbulence.components must be a positive integer, got {comps!r}")
    enabled = tb.enabled
    if not isinstance(enabled, bool):
        raise ValueError(f"flight.turbulence.enabled must be true or false, got {enabled!r}")
    turb = Turbulence(
        enabled=enabled,
        attitude_sigma=nonnegative("flight.turbulence.attitude_sigma_deg",
                                   tb.attitude_sigma_deg) * _DEG,
        accel_sigma=nonnegative("flight.turbulence.accel_sigma_mps2", tb.accel_sigma_mps2),
        band=(lo, hi),
        corner=positive("flight.turbulence.corner_hz", tb.corner_hz),
        components=comps,
    )
    return FlightProfile(
        segments=tuple(_segment_from_table(i, s) for i, s in enumerate(segs)),
        initial_speed=nonnegative("flight.initial_speed_mps", fl.initial_speed_mps),
        initial_heading=finite("flight.initial_heading_deg", fl.initial_heading_deg) * _DEG,
        initial_altitude=finite("flight.initial_altitude_m", fl.initial_altitude_m),
        transition=positive("flight.transition_s", fl.transition_s),
        turning_threshold=nonnegative("flight.turning_threshold_deg",
                                      fl.turning_threshold_deg) * _DEG,
        turbulence=turb,
    )


# ---------------------------------------------------------------- turbulence
def _multisine_params(turb: Turbulence, rng: np.random.Generator):
    """Frequencies (6, K) rad/s, amplitudes (6, K), phases (6, K) of the six channels.

    Channels 0-2: attitude angles (amplitude in rad), 3-5: NED acceleration (m/s²).
    """
    K = turb.components
    edges = np.geomspace(turb.band[0], turb.band[1], K + 1)
    u = rng.random((6, K))
    f = edges[:-1] * (edges[1:] / edges[:-1]) ** u           # log-uniform within each bin
    phase = rng.uniform(0.0, 2 * np.pi, (6, K))
    w = np.diff(edges) / (1.0 + (f / turb.corner) ** 2)      # A_k² ∝ Δf_k S(f_k)
    amp = np.sqrt(2.0 * w / w.sum(axis=1, keepdims=True))     # sum A²/2 = 1
    sig = np.array([turb.attitude_sigma] * 3 + [turb.accel_sigma] * 3)[:, None]
    return 2 * np.pi * f, amp * sig, phase


def turbulence_components(profile: FlightProfile, seed: SeedLike) -> dict:
    """The turbulence's sinusoids, for analytic predictions of its effect (a line spectrum).

    Where the envelope is 1 (inside turbulent segments) channel ``c`` is
    ``sum_k amplitude[c, k] sin(2 pi freq_hz[c, k] t + phase[c, k])``.

    Parameters
    ----------
    profile : FlightProfile
    seed : int, SeedSequence or Generator
        The root seed given to :func:`generate_flight`.

    Returns
    -------
    dict
        ``channels`` (6 names: ``roll``, ``pitch``, ``yaw`` perturbation angles in rad,
        ``accel_n``, ``accel_e``, ``accel_d`` in m/s²), ``freq_hz`` (6, K),
        ``amplitude`` (6, K), ``phase`` (6, K) rad.  The mean square of a channel is
        ``sum_k amplitude²/2`` (= its configured sigma²).
    """
    om, amp, ph = _multisine_params(profile.turbulence, generator(seed, "turbulence"))
    return {"channels": ("roll", "pitch", "yaw", "accel_n", "accel_e", "accel_d"),
            "freq_hz": om / (2 * np.pi), "amplitude": amp, "phase": ph}


def _multisine(n: int, dt: float, om: np.ndarray, amp: np.ndarray, ph: np.ndarray):
    """Multisine sums of each channel ``c`` at ``t_k = k dt``, each of shape (n, c).

    Returns ``sum_k A sin(.)``, ``sum_k A om cos(.)``, ``-sum_k A/om cos(.)``,
    ``-sum_k A/om² sin(.)`` with ``(.) = om_k t + ph_k``: a signal, its derivative,
    and the first and second integrals (zero mean) of the signal.  The phasors
    ``exp(i(om t + ph))`` are formed as products of block-start and in-block
    phasors (``exp(i om (bB + j) dt) = exp(i om bB dt) exp(i om j dt)``), which needs
    ``O((n/B + B) K)`` trigonometric evaluations instead of ``O(n K)``.
    """
    B = max(1, int(math.isqrt(n)))
    nb = -(-n // B)
    jb = np.arange(nb) * (B * dt)
    jj = np.arange(B) * dt
    out = np.empty((4, n, om.shape[0]))
    for c in range(om.shape[0]):          # one channel at a time keeps memory at (n, K)
        z = (np.exp(1j * (np.outer(jb, om[c]) + ph[c]))[:, None, :]
             * np.exp(1j * np.outer(jj, om[c]))[None, :, :]).reshape(nb * B, -1)[:n]
        coef = np.stack([amp[c], amp[c] * om[c], amp[c] / om[c], amp[c] / om[c] ** 2], -1)
        r = z @ coef
        out[0, :, c] = r[:, 0].imag
        out[1, :, c] = r[:, 1].real
        out[2, :, c] = -r[:, 2].real
        out[3, :, c] = -r[:, 3].imag
    return out[0], out[1], out[2], out[3]


# ---------------------------------------------------------------- generation
def generate_flight(profile: FlightProfile, rate_hz: float, *, turbulence: bool = True,
                    seed: SeedLike | None = None) -> Truth:
    """Truth of a mission at ``rate_hz`` (flat-Earth local NED; see the module docstring).

    Parameters
    ----------
    profile : FlightProfile
        The mission.
    rate_hz : float
        Sample rate of the truth = IMU rate (Hz); ``n = round(duration * rate_hz)``
        samples at ``t_k = k / rate_hz``.
    turbulence : bool
        Add the profile's turbulence (if its ``enabled``); ``False`` gives the
        deterministic profile.
    seed : int, SeedSequence or Generator, optional
        Root seed; the turbulence uses the ``turbulence`` stream.  Required when
        turbulence is added.

    Returns
    -------
    Truth

    Raises
    ------
    ValueError
        For an inconsistent profile (bank at zero speed, a "stationary" segment in
        which something changes, pitch beyond ±80°) or a missing seed.
    """
    rate = positive("rate_hz", rate_hz)
    if not profile.segments:
        raise ValueError("a flight profile needs at least one segment")
    n = int(round(profile.duration * rate))
    if n < 3:
        raise ValueError(f"flight of {profile.duration!r} s at {rate!r} Hz has fewer than "
                         f"3 samples")
    dt = 1.0 / rate
    t = np.arange(n) * dt
    add_turb = bool(turbulence and profile.turbulence.enabled
                    and (profile.turbulence.attitude_sigma > 0
                         or profile.turbulence.accel_sigma > 0))
    if add_turb and seed is None:
        raise ValueError("seed is required to generate turbulence (or pass turbulence=False)")

    # --- targets with "hold previous" resolved
    K = len(profile.segments)
    starts = np.concatenate([[0.0], np.cumsum([s.duration for s in profile.segments])[:-1]])
    ends = starts + np.array([s.duration for s in profile.segments])
    taus = np.array([min(s.transition or profile.transition, s.duration) for s in profile.segments])
    init = {"speed": profile.initial_speed, "climb": 0.0, "bank": 0.0, "alpha": 0.0,
            "turbulence": 0.0}
    vals = {k: np.empty(K) for k in init}
    cur = dict(init)
    for i, s in enumerate(profile.segments):
        before = dict(cur)
        for k in ("speed", "climb", "bank", "alpha"):
            v = getattr(s, k)
            if v is not None:
                cur[k] = float(v)
        if s.turbulence is not None:
            cur["turbulence"] = 1.0 if s.turbulence else 0.0
        for k in cur:
            vals[k][i] = cur[k]
        if s.stationary:
            changed = [k for k in cur if cur[k] != before[k]]
            if changed or cur["bank"] != 0.0 or cur["climb"] != 0.0:
                raise ValueError(
                    f"flight segment {i} ({s.label!r}) is marked stationary but is not straight, "
                    f"level and unchanged (changes: {changed or 'none'}, bank {cur['bank']!r}, "
                    f"climb {cur['climb']!r}); put the changes in a preceding segment")
        if abs(cur["bank"]) >= 80 * _DEG:
            raise ValueError(f"flight segment {i} ({s.label!r}) bank must be within ±80°")
        if abs(cur["climb"] + cur["alpha"]) >= 80 * _DEG:
            raise ValueError(f"flight segment {i} ({s.label!r}) pitch (climb + alpha) must be "
                             f"within ±80°")
        if cur["bank"] != 0.0 and min(cur["speed"], before["speed"]) < 1.0:
            raise ValueError(f"flight segment {i} ({s.label!r}) banks at a speed below 1 m/s: "
                             f"a coordinated turn needs airspeed")

    V, dV, _ = _schedule(t, starts, taus, vals["speed"], init["speed"])
    gam, dgam, _ = _schedule(t, starts, taus, vals["climb"], 0.0)
    mu, dmu, _ = _schedule(t, starts, taus, vals["bank"], 0.0)
    alp, dalp, _ = _schedule(t, starts, taus, vals["alpha"], 0.0)

    # --- coordinated heading rate and heading
    cg, sg = np.cos(gam), np.sin(gam)
    Vsafe = np.where(V > 0, V, 1.0)
    dchi = np.where(V > 0, np.tan(mu) * (GRAVITY + V * dgam / cg) / Vsafe, 0.0)
    chi = profile.initial_heading + cumulative_simpson(dchi, dx=dt, initial=0.0)
    cc, sc = np.cos(chi), np.sin(chi)

    # --- translational kinematics (exact derivative of v = V x_w)
    xw = np.stack([cg * cc, cg * sc, -sg], -1)
    dx_dgam = np.stack([-sg * cc, -sg * sc, -cg], -1)
    dx_dchi = np.stack([-cg * sc, cg * cc, np.zeros_like(cg)], -1)
    vel = V[:, None] * xw
    acc = dV[:, None] * xw + V[:, None] * (dgam[:, None] * dx_dgam + dchi[:, None] * dx_dchi)
    pos = cumulative_simpson(vel, dx=dt, axis=0, initial=0.0)
    pos[:, 2] -= profile.initial_altitude

    # --- rotational kinematics
    wind = np.stack([mu, gam, chi], -1)
    Ra = kin.rot_y(alp)
    C = kin.euler_to_dcm(wind) @ Ra
    om_w = kin.euler_rates_to_body_rates(wind, np.stack([dmu, dgam, dchi], -1))
    om = np.einsum("nji,nj->ni", Ra, om_w)
    om[:, 1] += dalp

    if add_turb:
        e, de, dde = _schedule(t, starts, taus, vals["turbulence"], 0.0)
        om_k, amp, ph = _multisine_params(profile.turbulence, generator(seed, "turbulence"))
        s, ds, i1, i2 = _multisine(n, dt, om_k, amp, ph)
        # attitude channels 0-2: delta = e s
        d_att = e[:, None] * s[:, :3]
        d_att_rate = de[:, None] * s[:, :3] + e[:, None] * ds[:, :3]
        Rd = kin.euler_to_dcm(d_att)
        C = C @ Rd
        om = np.einsum("nji,nj->ni", Rd, om) + kin.euler_rates_to_body_rates(d_att, d_att_rate)
        # acceleration channels 3-5: a_s = sum A sin, v_s its integral, p_s the double integral
        a_s, v_s, p_s = s[:, 3:], i1[:, 3:], i2[:, 3:]
        vel = vel + de[:, None] * p_s + e[:, None] * v_s
        acc = acc + (dde[:, None] * p_s + 2 * de[:, None] * v_s + e[:, None] * a_s)
        pos = pos + e[:, None] * p_s

    att = kin.dcm_to_euler(C)
    q = kin.dcm_to_quat(C)
    flips = np.concatenate([[1.0], np.sign(np.sum(q[1:] * q[:-1], axis=-1))])
    flips[flips == 0] = 1.0
    q = q * np.cumprod(flips)[:, None]
    f_b = np.einsum("nji,nj->ni", C, acc - G_NED)
    seg_id = np.minimum(np.searchsorted(ends, t, side="right"), K - 1)
    stat_ids = [i for i, s in enumerate(profile.segments) if s.stationary]
    return Truth(
        time=t, attitude=att, dcm=C, quaternion=q, body_rate=om, specific_force=f_b,
        euler_rate=kin.body_rates_to_euler_rates(att, om),
        position=pos, velocity=vel, acceleration=acc, speed=V,
        stationary=np.isin(seg_id, stat_ids),
        turning=np.abs(mu) > profile.turning_threshold,
        segment_id=seg_id,
        segment_labels=tuple(s.label for s in profile.segments),
        segment_bounds=np.stack([starts, ends], -1),
        rate_hz=rate, turbulent=add_turb,
    )


def flight_from_scenario(scenario: Scenario | Mapping, seed: SeedLike | None = None, *,
                         turbulence: bool = True) -> Truth:
    """Truth of a scenario's mission at its IMU rate (``imu.rate_hz``).

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario (a dict is validated by :func:`workbench.scenario.as_scenario`).
    seed : int, SeedSequence or Generator, optional
        Root seed (needed when the scenario's turbulence is on and ``turbulence``).
    turbulence : bool
        ``False`` gives the deterministic profile.
    """
    scenario = as_scenario(scenario)
    rate = positive("imu.rate_hz", scenario.imu.rate_hz)
    return generate_flight(profile_from_scenario(scenario), rate, turbulence=turbulence, seed=seed)
