"""Checks of a recording's streams: GNSS latency, reference clock offset and IMU mounting.

Three questions are asked of a :class:`~workbench.data.recording.Recording` before any
estimator runs on it:

* **GNSS delay** (:func:`identify_gnss_delay`): by how much do the GNSS fixes lag the
  IMU?  Found from the IMU and the GNSS alone (no reference attitude), by fitting the
  lag that makes the GNSS course increments agree best with the IMU's heading rate
  (gyro and a zero-phase complementary vertical).
* **Reference alignment** (:func:`identify_reference_alignment`): is the reference
  attitude on the IMU's clock, and does it describe the IMU's axes?  Found by
  cross-correlating the gyro rates with the body rates of the reference quaternions
  over a lag grid, jointly with the constant rotation between the two frames
  (Wahba's problem at each lag).
* :func:`check_streams` runs both and words what is wrong as warnings with numbers.

Conventions (one for both delays)
---------------------------------
A delay ``d > 0`` (s) means that a sample stamped ``t`` describes the vehicle at
``t - d``: the stream is late.  :func:`apply_gnss_delay` removes it (stamps ``t - d``).
The mounting rotation ``R`` maps IMU-frame vectors to the reference's body frame,
``v_ref = R v_imu``; roll/pitch/yaw are its 3-2-1 (z-y-x) Euler angles (rad).
The GNSS delay's SD is a delete-one-segment jackknife over contiguous segments of
the recording; the reference's SDs are sandwich (autocorrelation-consistent) estimates
of the linearised fits.  Both grow honestly where the motion gives little to fit.
Everything is SI (s, rad, rad/s, m/s).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy import signal
from scipy.spatial.transform import Rotation

from workbench.data.recording import Recording
from workbench.core.geometry import wrap_angle

__all__ = [
    "DelayEstimate",
    "ReferenceAlignment",
    "StreamReport",
    "identify_gnss_delay",
    "apply_gnss_delay",
    "identify_reference_alignment",
    "check_streams",
    "vertical_rate",
    "horizontal_gyro_bias",
    "gnss_course_increments",
]

#: A-priori gyro noise density (rad/s/√Hz, two-sided S = N²) when neither the caller nor
#: the recording gives one: MPU-6050 datasheet, 0.005 deg/s/√Hz.
DEFAULT_GYRO_NOISE = float(np.deg2rad(0.005))
#: A-priori relative gyro scale-factor SD (MPU-6050 datasheet sensitivity tolerance ±3 %).
DEFAULT_GYRO_SCALE = 0.03
#: A mounting rotation above this angle (rad) is reported (and more than 3 SD).
MAX_ROTATION_RAD = float(np.deg2rad(2.0))
#: A reference delay above this many IMU sample periods is reported (and more than 3 SD).
MAX_REFERENCE_DELAY_SAMPLES = 2.0
#: A gyro-vs-reference rate residual above this multiple of the gyro noise is reported.
MAX_RESIDUAL_RATIO = 10.0
#: More than this fraction of grid samples dropped as gross outliers is reported.
MAX_TRIM_FRACTION = 0.01
#: Least fraction of the course-increment variance (bias term removed) the IMU's turn must
#: explain for a GNSS delay to count as identified.
MIN_GNSS_R2 = 0.3


# ---------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class DelayEstimate:
    """The GNSS delay relative to the IMU, with its uncertainty.

    Attributes
    ----------
    delay_s : float
        ``d`` (s): a fix stamped ``t`` describes the vehicle at ``t - d``.  NaN when it
        could not be estimated.
    sd_s : float
        Standard deviation of ``delay_s`` (s): delete-one-segment jackknife,
        :math:`\\sigma^2 = \\frac{K-1}{K}\\sum_k (d_{(-k)} - \\bar d)^2`.
    significant : bool
        ``|d| > 3 sd``, ``|d| >`` one tenth of the GNSS period, the fit explains at least
        :data:`MIN_GNSS_R2` of the course increments, and the best lag is inside the grid.
    method : str
        How it was found.
    r2 : float
        Fraction of the course-increment variance explained at the best lag.
    n_used : int
        Course increments used.
    gnss_period_s : float
        Median GNSS fix period (s).
    lags_s, cost : ndarray, shape (L,)
        The lag grid (s) and the weighted residual sum of squares at each lag (rad²·(m/s)²),
        for plotting the fit.
    notes : list of str
        What limited the estimate.
    """

    delay_s: float
    sd_s: float
    significant: bool
    method: str
    r2: float = float("nan")
    n_used: int = 0
    gnss_period_s: float = float("nan")
    lags_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cost: np.ndarray = field(default_factory=lambda: np.zeros(0))
    notes: list = field(default_factory=list)

    @property
    def applied(self) -> bool:
        """Whether a replay should apply the delay (:func:`apply_gnss_delay`): ``significant``."""
        return self.significant

    @property
    def correction_s(self) -> float:
        """The delay to apply (s): ``delay_s`` when significant, else 0."""
        return float(self.delay_s) if self.significant else 0.0

    def to_dict(self) -> dict:
        """The scalar fields and notes (SI), for JSON."""
        return {"delay_s": _num(self.delay_s), "sd_s": _num(self.sd_s),
                "significant": bool(self.significant), "applied": bool(self.applied),
                "method": self.method, "r2": _num(self.r2), "n_used": int(self.n_used),
                "gnss_period_s": _num(self.gnss_period_s), "notes": list(self.notes)}


@dataclass(frozen=True, eq=False)
class ReferenceAlignment:
    """The reference attitude's clock offset and the IMU-to-reference rotation.

    Attributes
    ----------
    reference_delay_s : float
        ``d`` (s): a reference sample stamped ``t`` describes the vehicle at ``t - d``
        (a reference clock that starts 4.7 s after the IMU's gives +4.7 s).
    reference_delay_sd_s : float
        Standard deviation of ``reference_delay_s`` (s): sandwich (autocorrelation-
        consistent) estimate of the linearised fit.
    rotation : scipy.spatial.transform.Rotation
        ``R`` with ``v_ref = R v_imu`` (IMU axes to the reference's body axes).
    roll, pitch, yaw : float
        3-2-1 Euler angles of ``R`` (rad).
    rotation_sd_rad : ndarray, shape (3,)
        SD of the small rotation error of ``R`` about the reference's x, y, z axes (rad),
        sandwich estimate.
    angle_rad : float
        Rotation angle of ``R`` (rad).
    gyro_bias : ndarray, shape (3,)
        Constant gyro offset the fit absorbed, IMU axes (rad/s):
        :math:`\\omega_{ref} = R(\\omega_{gyro} - b)`.
    residual_rms : float
        RMS of :math:`\\omega_{ref} - R(\\omega_{gyro} - b)` per axis on the grid (rad/s).
    allowed_rms : float
        What the gyro model allows per axis on the grid (rad/s):
        :math:`\\sqrt{\\sigma_T^2 + (k\\,\\omega_{rms})^2}`, ``σ_T`` the white noise
        averaged over a grid interval (about :math:`N/\\sqrt{\\Delta t}`, N the noise density,
        two-sided PSD S = N²; :func:`_mean_noise`), ``k`` the scale-factor SD and
        ``ω_rms`` the reference rate's RMS per axis.  The reference's own noise is not in it.
    correlation : float
        Normalised Wahba score at the best lag,
        :math:`\\sum_i s_i / \\sqrt{E_{ref} E_{gyro}}` in [-1, 1] (1: identical up to ``R``).
    grid_rate_hz : float
        Rate of the common grid the rates were compared on (Hz).
    imu_period_s : float
        Median IMU sample period (s).
    n_used : int
        Grid samples where both rates were available (at the best lag) and used.
    n_trimmed : int
        Grid samples dropped as gross outliers before the second pass.
    notes : list of str
    """

    reference_delay_s: float
    reference_delay_sd_s: float
    rotation: Rotation
    roll: float
    pitch: float
    yaw: float
    rotation_sd_rad: np.ndarray
    angle_rad: float
    gyro_bias: np.ndarray
    residual_rms: float
    allowed_rms: float
    correlation: float
    grid_rate_hz: float
    imu_period_s: float
    n_used: int
    n_trimmed: int = 0
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """Fields in SI (rotation as a w-first quaternion), for JSON."""
        q = self.rotation.as_quat()
        return {"reference_delay_s": _num(self.reference_delay_s),
                "reference_delay_sd_s": _num(self.reference_delay_sd_s),
                "rotation_quaternion_wxyz": [float(q[3]), float(q[0]), float(q[1]), float(q[2])],
                "roll": _num(self.roll), "pitch": _num(self.pitch), "yaw": _num(self.yaw),
                "rotation_sd_rad": [_num(v) for v in self.rotation_sd_rad],
                "angle_rad": _num(self.angle_rad),
                "gyro_bias": [_num(v) for v in self.gyro_bias],
                "residual_rms": _num(self.residual_rms),
                "allowed_rms": _num(self.allowed_rms),
                "correlation": _num(self.correlation), "grid_rate_hz": _num(self.grid_rate_hz),
                "imu_period_s": _num(self.imu_period_s), "n_used": int(self.n_used),
                "n_trimmed": int(self.n_trimmed),
                "notes": list(self.notes)}


@dataclass(frozen=True, eq=False)
class StreamReport:
    """What :func:`check_streams` found.

    Attributes
    ----------
    gnss_delay : DelayEstimate or None
        None when the recording has no GNSS velocity or position.
    reference : ReferenceAlignment or None
        None when the recording has no reference attitude.
    warnings : list of str
        One sentence per problem, naming it and its number.
    """

    gnss_delay: DelayEstimate | None
    reference: ReferenceAlignment | None
    warnings: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"gnss_delay": None if self.gnss_delay is None else self.gnss_delay.to_dict(),
                "reference": None if self.reference is None else self.reference.to_dict(),
                "warnings": list(self.warnings)}


def _num(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


# ---------------------------------------------------------------------------------------
# Small pure helpers
# ---------------------------------------------------------------------------------------
def _median_period(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if t.size > 1 else float("nan")


def _parabola(y_m: float, y_0: float, y_p: float) -> float:
    """Offset (in grid steps, within ±0.5) of the extremum of the parabola through 3 points."""
    den = y_m - 2.0 * y_0 + y_p
    if not np.isfinite(den) or den == 0.0:
        return 0.0
    return float(np.clip(0.5 * (y_m - y_p) / den, -0.5, 0.5))


def _jackknife_sd(values: np.ndarray) -> float:
    """Delete-one jackknife SD: sqrt((K-1)/K Σ (v_k - mean)²) of the K leave-one-out values."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    k = v.size
    if k < 2:
        return float("nan")
    return float(np.sqrt((k - 1) / k * np.sum((v - v.mean(axis=0)) ** 2, axis=0)))


def _accel_vertical(accel: np.ndarray, rate_hz: float, cutoff_hz: float, norm: bool = False):
    """Zero-phase low-passed accelerometer vertical ``-LP(f)/|LP(f)|``, shape (n, 3)
    (and ``|LP(f)|`` (m/s², shape (n,)) when ``norm``)."""
    n = accel.shape[0]
    wn = cutoff_hz / (0.5 * rate_hz)
    if n > 30 and 0.0 < wn < 1.0:
        sos = signal.butter(2, wn, output="sos")
        f = signal.sosfiltfilt(sos, accel, axis=0,
                               padlen=min(n - 1, int(3 * rate_hz / cutoff_hz)))
    else:
        f = np.broadcast_to(accel.mean(axis=0), accel.shape)
    fn = np.linalg.norm(f, axis=1)
    d = -f / fn[:, None]
    return (d, fn) if norm else d


def horizontal_gyro_bias(t: np.ndarray, dtheta: np.ndarray, d_acc: np.ndarray,
                         weight: np.ndarray | None = None, ridge: float = 1e-6) -> np.ndarray:
    """Gyro bias seen by the accelerometer vertical, by batch least squares.

    Between successive samples of the decimated series the vertical obeys
    ``ḋ = d × (ω − b)``, so

    .. math:: d_{k+1} - d_k - d_k \\times \\Delta\\theta_k = -[\\,d_k\\Delta t_k]_\\times\\, b

    is solved for ``b`` over all (weighted) steps.  Only the component across the mean
    vertical ``u`` is sought: the one along it is held near zero by a ridge
    ``tr(AᵀA) u uᵀ`` (it hardly moves a near-level vertical, and is observable only
    through the banks in which the accelerometer vertical is wrong); in
    :func:`vertical_rate` it only adds a constant, which the delay fit absorbs.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Times of the decimated series (s).
    dtheta : ndarray, shape (N-1, 3)
        Gyro angle increments between them (rad).
    d_acc : ndarray, shape (N, 3)
        Low-passed accelerometer vertical (unit).
    weight : ndarray, shape (N-1,), optional
        Weight of each step (e.g. 0 where the specific force is not gravity alone).
    ridge : float
        Tikhonov weight relative to the normal matrix's trace.

    Returns
    -------
    ndarray, shape (3,)
        ``b`` (rad/s).
    """
    dt = np.diff(t)[:, None]
    d = d_acc[:-1]
    y = d_acc[1:] - d - np.cross(d, dtheta)
    dd = d * dt
    # -[D]x b = b x D = -D x b ; the matrix of  b -> -(D x b)
    a = np.zeros((dd.shape[0], 3, 3))
    a[:, 0, 1], a[:, 0, 2] = dd[:, 2], -dd[:, 1]
    a[:, 1, 0], a[:, 1, 2] = -dd[:, 2], dd[:, 0]
    a[:, 2, 0], a[:, 2, 1] = dd[:, 1], -dd[:, 0]
    if weight is not None:
        a = a * np.sqrt(weight)[:, None, None]
        y = y * np.sqrt(weight)[:, None]
    a = a.reshape(-1, 3)
    ata = a.T @ a
    u = d_acc.mean(axis=0)
    u /= np.linalg.norm(u)
    ata += np.trace(ata) * (ridge * np.eye(3) + np.outer(u, u))
    return np.linalg.solve(ata, a.T @ y.reshape(-1))


def vertical_rate(time: np.ndarray, gyro: np.ndarray, accel: np.ndarray, rate_hz: float,
                  tau_s: float = 10.0, step_hz: float = 50.0, frd: bool = True) -> np.ndarray:
    """The IMU's heading rate (FRD axes) or turn rate about the vertical, from the IMU alone.

    .. math:: \\dot\\psi = \\frac{q\\sin\\phi + r\\cos\\phi}{\\cos\\theta}
              = \\frac{\\omega_y \\hat d_y + \\omega_z \\hat d_z}{\\hat d_y^2 + \\hat d_z^2}
              \\ (\\text{FRD}),\\qquad
              r_v = \\omega \\cdot \\hat d\\ (\\text{other axes}),

    with ``ω`` the bias-corrected gyro rate (``ω - b̂``), ``d̂_y = sinφ cosθ``,
    ``d̂_z = cosφ cosθ`` (``cos²θ`` floored at 0.25).  The two differ by
    :math:`\\dot\\phi\\sin\\theta` (:math:`r_v = \\dot\\psi - \\dot\\phi\\sin\\theta`), which in
    a climbing turn acts like a lag of ``(V/g) sin θ``: the heading rate is the one the
    course rate follows.

    ``d̂`` is a zero-phase complementary vertical: the gyro propagates the vertical,
    ``d_{k+1} = \\exp(-[\\Delta\\theta_k\\times])\\,d_k`` (``Δθ`` the bias-corrected
    angle increment, at ``step_hz``), and each step pulls it towards the accelerometer
    vertical by ``Δt/τ``; the forward and the backward runs are averaged, which cancels
    the correction's phase lag (it would bias a delay).  The horizontal gyro bias
    ``b̂`` comes first from :func:`horizontal_gyro_bias`.  Unlike the accelerometer
    vertical alone, it keeps the bank of a coordinated turn (where the accelerometer
    sees none).  Both rates (rad/s) are positive for a turn to the right (FRD, NED:
    heading increasing).

    Parameters
    ----------
    time : ndarray, shape (n,)
        Sample times (s).
    gyro, accel : ndarray, shape (n, 3)
        Angular rate (rad/s) and specific force (m/s²) in the sensor axes.
    rate_hz : float
        Sample rate (Hz).
    tau_s : float
        Time constant of the accelerometer correction (s).
    step_hz : float
        Rate at which the vertical is propagated (Hz, at most ``rate_hz``).
    frd : bool
        Whether the axes are body FRD (x forward): then the Euler heading rate.

    Returns
    -------
    ndarray, shape (n,)
    """
    t = np.asarray(time, dtype=float)
    gyro = np.asarray(gyro, dtype=float)
    accel = np.asarray(accel, dtype=float)
    theta = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (gyro[1:] + gyro[:-1]) *
                                                       np.diff(t)[:, None], axis=0)])
    stride = max(1, int(round(rate_hz / step_hz)))
    idx = np.unique(np.r_[np.arange(0, t.size, stride), t.size - 1])
    td = t[idx]
    d_slow, f_slow = _accel_vertical(accel, rate_hz, 0.2, norm=True)
    d_slow, f_slow = d_slow[idx], f_slow[idx]
    d_acc = _accel_vertical(accel, rate_hz, min(2.0, 0.4 * rate_hz))[idx]
    dth = np.diff(theta[idx], axis=0)
    # steps where the specific force is gravity alone (within 2 %): no turn, no push
    g0 = float(np.median(f_slow))
    quiet = np.abs(f_slow - g0) < 0.02 * g0
    b = horizontal_gyro_bias(td, dth, d_slow, (quiet[1:] & quiet[:-1]).astype(float))
    dth = dth - b * np.diff(td)[:, None]
    rot = Rotation.from_rotvec(dth).as_matrix()
    gain = np.minimum(np.diff(td) / tau_s, 1.0)
    fwd = _propagate(rot, d_acc, gain, forward=True)
    bwd = _propagate(rot, d_acc, gain, forward=False)
    d = fwd + bwd
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dn = np.stack([np.interp(t, td, d[:, c]) for c in range(3)], axis=1)
    dn /= np.linalg.norm(dn, axis=1, keepdims=True)
    w = gyro - b
    if not frd:
        return np.einsum("ij,ij->i", w, dn)
    cos2 = np.maximum(dn[:, 1] ** 2 + dn[:, 2] ** 2, 0.25)
    return (w[:, 1] * dn[:, 1] + w[:, 2] * dn[:, 2]) / cos2


def _propagate(rot: np.ndarray, d_acc: np.ndarray, gain: np.ndarray, forward: bool
               ) -> np.ndarray:
    """One pass of the complementary vertical (see :func:`vertical_rate`), shape (N, 3).

    Forward: ``d_{k+1} = R_k^T d_k``; backward: ``d_k = R_k d_{k+1}``; each followed by
    ``d += g_k (d_acc - d)`` and a renormalisation.
    """
    n = d_acc.shape[0]
    out = np.empty((n, 3))
    r = rot.tolist()
    a = d_acc.tolist()
    g = gain.tolist()
    steps = range(n - 1) if forward else range(n - 2, -1, -1)
    k0 = 0 if forward else n - 1
    x, y, z = a[k0]
    out[k0] = (x, y, z)
    for k in steps:
        m = r[k]
        if forward:
            x, y, z = (m[0][0] * x + m[1][0] * y + m[2][0] * z,
                       m[0][1] * x + m[1][1] * y + m[2][1] * z,
                       m[0][2] * x + m[1][2] * y + m[2][2] * z)
            j = k + 1
        else:
            x, y, z = (m[0][0] * x + m[0][1] * y + m[0][2] * z,
                       m[1][0] * x + m[1][1] * y + m[1][2] * z,
                       m[2][0] * x + m[2][1] * y + m[2][2] * z)
            j = k
        gk, aj = g[k], a[j]
        x += gk * (aj[0] - x)
        y += gk * (aj[1] - y)
        z += gk * (aj[2] - z)
        s = (x * x + y * y + z * z) ** -0.5
        x, y, z = x * s, y * s, z * s
        out[j] = (x, y, z)
    return out


def gnss_course_increments(time: np.ndarray, velocity_ned: np.ndarray, half_window: int,
                           min_speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                      np.ndarray]:
    """Course increments of the GNSS velocity over ``2 m`` fixes.

    .. math:: \\Delta\\chi_k = \\mathrm{wrap}(\\chi_{k+m} - \\chi_{k-m}),\\qquad
              \\chi = \\operatorname{atan2}(v_E, v_N)

    kept where the horizontal speed is above ``min_speed`` at both ends and the span
    holds no gap (at most 1.5 × 2m median periods).

    Parameters
    ----------
    time : ndarray, shape (m,)
        Fix times (s).
    velocity_ned : ndarray, shape (m, 3)
        GNSS velocity north/east/down (m/s).
    half_window : int
        ``m`` (fixes).
    min_speed : float
        Horizontal speed below which the course is not used (m/s).

    Returns
    -------
    t0, t1 : ndarray, shape (k,)
        Start and end time of each increment (s).
    dchi : ndarray, shape (k,)
        Course increment (rad).
    weight : ndarray, shape (k,)
        ``V²`` (m²/s²), the inverse of the course variance up to the velocity noise
        (:math:`\\sigma_\\chi \\approx \\sigma_v / V`).
    """
    m = int(half_window)
    v = np.asarray(velocity_ned, dtype=float)
    t = np.asarray(time, dtype=float)
    if t.size < 2 * m + 1:
        z = np.zeros(0)
        return z, z, z, z
    speed = np.hypot(v[:, 0], v[:, 1])
    chi = np.arctan2(v[:, 1], v[:, 0])
    i0, i1 = np.arange(0, t.size - 2 * m), np.arange(2 * m, t.size)
    per = _median_period(t)
    ok = (np.minimum(speed[i0], speed[i1]) > min_speed) & \
        ((t[i1] - t[i0]) <= 1.5 * 2 * m * per) & np.isfinite(chi[i0] + chi[i1])
    i0, i1 = i0[ok], i1[ok]
    dchi = wrap_angle(chi[i1] - chi[i0])
    w = (0.5 * (speed[i0] + speed[i1])) ** 2
    return t[i0], t[i1], dchi, w


def _gnss_velocity(gnss) -> tuple[np.ndarray | None, str]:
    """GNSS velocity (m/s, NED) and its source: the fixes' own, else central differences."""
    t = gnss.time
    if gnss.velocity_ned is not None and np.isfinite(gnss.velocity_ned[:, :2]).any():
        return gnss.velocity_ned, "GNSS velocity"
    if gnss.position_ned is not None and t.size >= 3:
        return np.gradient(gnss.position_ned, t, axis=0), \
            "GNSS position differentiated (central differences)"
    return None, ""


# ---------------------------------------------------------------------------------------
# GNSS delay
# ---------------------------------------------------------------------------------------
def _ls_cost(st: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted residual and its bias-only baseline of ``y = s x + c z`` from sums.

    ``st[..., :]`` = (Sxx, Sxz, Szz, Sxy, Szy, Syy), weighted sums.  Returns
    ``(cost, base)``: the residual of the two-parameter fit and of ``y = c z`` alone.
    """
    sxx, sxz, szz, sxy, szy, syy = np.moveaxis(st, -1, 0)
    det = sxx * szz - sxz ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        fit = (szz * sxy ** 2 - 2.0 * sxz * sxy * szy + sxx * szy ** 2) / det
        base = syy - szy ** 2 / szz
    cost = np.where(det > 1e-12 * np.maximum(sxx * szz, 1e-300), syy - fit, np.nan)
    return cost, base


def _best_lag(cost: np.ndarray, lags: np.ndarray) -> tuple[float, int]:
    """Lag (s) minimising ``cost`` refined by a parabola, and the grid index (−1 if none)."""
    if not np.isfinite(cost).any():
        return float("nan"), -1
    i = int(np.nanargmin(cost))
    if 0 < i < lags.size - 1 and np.isfinite(cost[i - 1]) and np.isfinite(cost[i + 1]):
        step = lags[1] - lags[0]
        return float(lags[i] + step * _parabola(cost[i - 1], cost[i], cost[i + 1])), i
    return float(lags[i]), i


def identify_gnss_delay(rec: Recording, max_delay_s: float = 1.0, step_s: float = 0.005,
                        window_s: float = 1.0, min_speed: float = 3.0, segments: int = 10,
                        tau_s: float = 10.0) -> DelayEstimate | None:
    """The GNSS delay relative to the IMU, from the IMU and the GNSS only.

    The GNSS course increment over a window is compared with the IMU's heading change
    over the same window taken ``d`` earlier:

    .. math::

        \\Delta\\chi_k = s\\,[\\Psi(t_{k+m} - d) - \\Psi(t_{k-m} - d)]
                         + c\\,(t_{k+m} - t_{k-m}) + e_k, \\qquad
        \\Psi(t) = \\int_0^t \\dot\\psi\\,dt'

    (:func:`gnss_course_increments`; ``ψ̇`` the heading rate of :func:`vertical_rate`,
    from the gyro and a zero-phase complementary vertical; the scale ``s`` absorbs the
    turn geometry — sideslip, a residual error of the vertical in banks — and ``c`` the
    gyro bias and earth rate).  For every lag ``d`` of the grid
    the two parameters are fitted by weighted least squares (weights ``V²``), and the
    delay is the lag of least residual, refined by a parabola through the three best
    grid points.  Its SD is the delete-one jackknife over ``segments`` contiguous
    blocks of increments.  No reference attitude is used.

    Parameters
    ----------
    rec : Recording
        With ``gnss`` holding a velocity (or positions, then differentiated).
    max_delay_s : float
        Lags searched: ``[-max_delay_s, max_delay_s]`` (s).
    step_s : float
        Lag grid step (s).
    window_s : float
        Span of each course increment (s), rounded to an even number of fix periods.
    min_speed : float
        Least horizontal speed for a usable course (m/s).
    segments : int
        Jackknife blocks ``K``.
    tau_s : float
        Time constant of the complementary vertical's accelerometer correction (s).

    Returns
    -------
    DelayEstimate or None
        None when the recording has no GNSS velocity or position.  A NaN delay
        (``significant`` false, with a note) when too little could be used.

    Raises
    ------
    ValueError
        On a non-positive ``max_delay_s``, ``step_s``, ``window_s`` or fewer than 2 segments.
    """
    if not (max_delay_s > 0 and step_s > 0 and window_s > 0):
        raise ValueError(f"max_delay_s, step_s and window_s must be > 0, got {max_delay_s}, "
                         f"{step_s}, {window_s}")
    if segments < 2:
        raise ValueError(f"segments must be >= 2, got {segments}")
    g = rec.gnss
    if g is None or g.time.size < 3:
        return None
    vel, source = _gnss_velocity(g)
    if vel is None:
        return None
    per = _median_period(g.time)
    m = max(1, int(round(0.5 * window_s / per)))
    method = (f"least-squares lag of the course increments ({source}, {2 * m} fixes = "
              f"{2 * m * per:.3g} s) against the IMU's heading rate (complementary vertical)")
    notes: list[str] = []
    t0, t1, y, w = gnss_course_increments(g.time, vel, m, min_speed)
    lags = np.arange(-max_delay_s, max_delay_s + 0.5 * step_s, step_s)
    # keep increments whose shifted ends stay inside the IMU span for every lag
    inside = (t0 - lags[-1] >= rec.time[0]) & (t1 - lags[0] <= rec.time[-1])
    t0, t1, y, w = t0[inside], t1[inside], y[inside], w[inside]
    n = y.size
    empty = DelayEstimate(float("nan"), float("nan"), False, method, n_used=n,
                          gnss_period_s=per, notes=notes)
    if n < 4 * segments:
        notes.append(f"only {n} course increments with speed > {min_speed:g} m/s inside the "
                     f"IMU span (need {4 * segments}): delay not identified")
        return empty
    rv = vertical_rate(rec.time, rec.gyro, rec.accel, rec.rate_hz, tau_s, frd=rec.frd)
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (rv[1:] + rv[:-1]) * np.diff(rec.time))])
    # x[l, k] = Ψ(t1_k - d_l) - Ψ(t0_k - d_l)
    x = (np.interp((t1[None, :] - lags[:, None]).ravel(), rec.time, psi) -
         np.interp((t0[None, :] - lags[:, None]).ravel(), rec.time, psi)).reshape(lags.size, n)
    z = t1 - t0
    seg = np.minimum((np.arange(n) * segments) // n, segments - 1)
    st = np.empty((segments, lags.size, 6))       # weighted sums per segment and lag
    for k in range(segments):
        sel = seg == k
        xs, wk, zk, yk = x[:, sel], w[sel], z[sel], y[sel]
        st[k, :, 0] = (xs * xs) @ wk
        st[k, :, 1] = xs @ (wk * zk)
        st[k, :, 2] = np.sum(wk * zk * zk)
        st[k, :, 3] = xs @ (wk * yk)
        st[k, :, 4] = np.sum(wk * zk * yk)
        st[k, :, 5] = np.sum(wk * yk * yk)
    total = st.sum(axis=0)
    cost, base = _ls_cost(total)
    d, i = _best_lag(cost, lags)
    if i < 0:
        notes.append("the fit is singular at every lag (no turn in the data)")
        return empty
    r2 = float(1.0 - cost[i] / base[i]) if base[i] > 0 else float("nan")
    loo = np.array([_best_lag(_ls_cost(total - st[k])[0], lags)[0] for k in range(segments)])
    sd = _jackknife_sd(loo)
    edge = i in (0, lags.size - 1)
    if edge:
        notes.append(f"best lag at the edge of the grid (±{max_delay_s:g} s): widen max_delay_s")
    if not (r2 >= MIN_GNSS_R2):
        notes.append(f"little excitation: the IMU's turns explain {r2:.2f} of the course "
                     f"increments (< {MIN_GNSS_R2:g})")
    significant = bool(np.isfinite(sd) and abs(d) > 3.0 * sd and abs(d) > 0.1 * per
                       and r2 >= MIN_GNSS_R2 and not edge)
    return DelayEstimate(d, sd, significant, method, r2=r2, n_used=n, gnss_period_s=per,
                         lags_s=lags, cost=cost, notes=notes)


def apply_gnss_delay(rec: Recording, delay_s: float) -> Recording:
    """A copy of ``rec`` whose GNSS time stamps are moved back by ``delay_s``.

    .. math:: t'_k = t_k - d

    so that a fix describing the vehicle at ``t_k - d`` is stamped so.  A negative
    ``delay_s`` delays the GNSS (used to test :func:`identify_gnss_delay`).

    Parameters
    ----------
    rec : Recording
        With GNSS.
    delay_s : float
        ``d`` (s).

    Returns
    -------
    Recording
        ``dataclasses.replace(rec, gnss=...)``; IMU and reference untouched.

    Raises
    ------
    ValueError
        If the recording has no GNSS or the delay is not finite.
    """
    if rec.gnss is None:
        raise ValueError(f"{rec.name}: no GNSS to shift")
    if not np.isfinite(delay_s):
        raise ValueError(f"GNSS delay must be finite, got {delay_s!r}")
    gnss = dataclasses.replace(rec.gnss, time=rec.gnss.time - float(delay_s))
    return dataclasses.replace(rec, gnss=gnss)


# ---------------------------------------------------------------------------------------
# Reference alignment
# ---------------------------------------------------------------------------------------
def _reference_rotations(ref) -> tuple[np.ndarray, Rotation] | None:
    """Valid reference times and attitudes (sensor -> earth) as one Rotation."""
    if ref.quaternion is not None:
        q = ref.quaternion
        ok = np.all(np.isfinite(q), axis=1) & (np.linalg.norm(np.nan_to_num(q), axis=1) > 0.5)
        if ok.sum() < 3:
            return None
        return ref.time[ok], Rotation.from_quat(q[ok][:, [1, 2, 3, 0]])
    if ref.roll is not None and ref.pitch is not None and ref.yaw is not None:
        e = np.stack([ref.yaw, ref.pitch, ref.roll], axis=1)
        ok = np.all(np.isfinite(e), axis=1)
        if ok.sum() < 3:
            return None
        return ref.time[ok], Rotation.from_euler("ZYX", e[ok])
    return None


def _reference_increments(t_ref: np.ndarray, rot: Rotation) -> tuple[np.ndarray, np.ndarray]:
    """The reference's integrated body rate and its gap counter, at the reference times.

    .. math:: \\Theta_{ref}(t_k) = \\sum_{i<k} \\mathrm{rotvec}(R_i^{-1} R_{i+1}),\\qquad
              B(t_k) = \\#\\{i < k: t_{i+1} - t_i > 3\\,\\mathrm{median}\\}

    (the same small-increment sum as the gyro's trapezoid integral).  Returns
    ``Θ_ref`` (k, 3) in rad and ``B`` (k,).
    """
    inc = (rot[:-1].inv() * rot[1:]).as_rotvec()
    theta = np.concatenate([np.zeros((1, 3)), np.cumsum(inc, axis=0)])
    gap = np.diff(t_ref) > 3.0 * _median_period(t_ref)
    return theta, np.concatenate([[0.0], np.cumsum(gap)])


def _reference_rates(t_ref: np.ndarray, theta: np.ndarray, gaps: np.ndarray, grid: np.ndarray,
                     shift: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean reference body rate over each grid interval, the reference stamps moved by ``-shift``.

    .. math:: \\bar\\omega_{ref,j} = \\frac{\\Theta_{ref}(t_{j+1} + d) - \\Theta_{ref}(t_j + d)}
                                       {\\Delta t}

    with ``Θ_ref`` from :func:`_reference_increments` interpolated linearly.  Returns the
    rates (len(grid) - 1, 3) and their validity (inside the reference span, no gap).
    """
    tg = grid + shift
    th = np.stack([np.interp(tg, t_ref, theta[:, c]) for c in range(3)], axis=1)
    w = np.diff(th, axis=0) / np.diff(grid)[:, None]
    inside = (tg >= t_ref[0]) & (tg <= t_ref[-1])
    nogap = np.diff(np.interp(tg, t_ref, gaps)) == 0
    return w, inside[:-1] & inside[1:] & nogap


def _imu_rates(rec: Recording, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean gyro rate over each grid interval, from the trapezoid integral of the gyro.

    .. math:: \\bar\\omega_j = \\frac{\\Theta(t_{j+1}) - \\Theta(t_j)}{\\Delta t},\\qquad
              \\Theta(t) = \\int_0^t \\omega\\,dt'

    Invalid across IMU gaps (> 3 median periods), outside the IMU span, or at samples
    the reader flagged as clipped.
    """
    t = rec.time
    theta = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (rec.gyro[1:] + rec.gyro[:-1]) *
                                                       np.diff(t)[:, None], axis=0)])
    th = np.stack([np.interp(grid, t, theta[:, c]) for c in range(3)], axis=1)
    w = np.diff(th, axis=0) / np.diff(grid)[:, None]
    valid = (grid >= t[0]) & (grid <= t[-1])
    j = np.clip(np.searchsorted(t, grid, side="right"), 1, t.size - 1)
    valid &= (t[j] - t[j - 1]) <= 3.0 * _median_period(t)
    if rec.gyro_clipped is not None and rec.gyro_clipped.any():
        bad = np.interp(grid, t, rec.gyro_clipped.astype(float)) > 0
        valid &= ~bad
    return w, valid[:-1] & valid[1:]


def _wahba_scores(xr: np.ndarray, mr: np.ndarray, xi: np.ndarray, mi: np.ndarray,
                  max_lag: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised Wahba score of ``xr[j + L]`` against ``xi[j]`` for every lag ``|L| <= max_lag``.

    .. math:: H(L) = \\sum_j x_r[j+L]\\,x_i[j]^T,\\quad
              \\rho(L) = \\frac{\\sigma_1 + \\sigma_2 + \\operatorname{sign}(\\det UV^T)\\sigma_3}
                              {\\sqrt{E_r(L)\\,E_i(L)}}

    (``H = U Σ V^T``; the numerator is the best ``tr(R^T H)`` over rotations, so ρ is the
    correlation of the two vector series after the best rotation).  Inputs are zero
    where masked.  Returns lags (samples), ρ and the overlap counts.
    """
    n = xr.shape[0]
    lags = signal.correlation_lags(n, n)
    keep = np.abs(lags) <= max_lag
    lags = lags[keep]

    def corr(a, b):
        return signal.correlate(a, b, mode="full", method="fft")[keep]

    h = np.empty((lags.size, 3, 3))
    for a in range(3):
        for b in range(3):
            h[:, a, b] = corr(xr[:, a], xi[:, b])
    er = corr(np.sum(xr ** 2, axis=1), mi.astype(float))
    ei = corr(mr.astype(float), np.sum(xi ** 2, axis=1))
    cnt = np.rint(corr(mr.astype(float), mi.astype(float)))
    u, s, vt = np.linalg.svd(h)
    sign = np.sign(np.linalg.det(u @ vt))
    num = s[:, 0] + s[:, 1] + sign * s[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = num / np.sqrt(er * ei)
    return lags, rho, cnt


def _gyro_model(rec: Recording, sensor_model: dict | None) -> tuple[float, float, str]:
    """Gyro noise density N (rad/s/√Hz), relative scale-factor SD, and where they came from."""
    if sensor_model and "gyro_noise" in sensor_model:
        return (float(sensor_model["gyro_noise"]),
                float(sensor_model.get("gyro_scale", DEFAULT_GYRO_SCALE)),
                "the sensor model given")
    return DEFAULT_GYRO_NOISE, DEFAULT_GYRO_SCALE, \
        "a priori MPU-6050 datasheet figures (0.005 deg/s/√Hz, 3 % sensitivity)"


def identify_reference_alignment(rec: Recording, max_lag_s: float = 10.0,
                                 grid_rate_hz: float | None = None,
                                 sensor_model: dict | None = None, trim: float = 20.0
                                 ) -> ReferenceAlignment | None:
    """The reference's clock offset and the rotation from the IMU axes to its axes.

    Gyro and reference body rates are put on one uniform grid (the gyro averaged over
    each grid interval, the reference's summed rotation increments likewise,
    :func:`_reference_rates`), each minus its mean (which removes a constant gyro
    bias).  For every lag ``L`` the 3×3 cross-covariance ``H(L)`` is formed by FFT and
    Wahba's problem solved in closed form (:func:`_wahba_scores`); the reference delay
    is the lag of largest normalised score, refined by a parabola.  With the reference
    stamps moved back by that delay, the rotation is the Kabsch/Wahba solution

    .. math:: R = \\arg\\min_R \\sum_j \\lVert (\\omega_{ref,j} - \\bar\\omega_{ref})
                                      - R(\\omega_{gyro,j} - \\bar\\omega_{gyro})\\rVert^2

    (``scipy.spatial.transform.Rotation.align_vectors``), and the gyro offset
    ``b = ω̄_gyro − R^T ω̄_ref``.  Grid samples whose residual exceeds ``trim`` robust
    SDs (an impact, a reference glitch) are then dropped and the search and fit done
    once more.

    The SDs are sandwich (heteroscedasticity- and autocorrelation-consistent)
    estimates of the linearised fits, :math:`\\mathrm{Cov} = A^{-1} B A^{-1}` with
    ``A = Σ J_jᵀJ_j`` and ``B`` the Bartlett-weighted sum of the lagged products of the
    scores ``s_j = J_jᵀ e_j`` (:func:`_sandwich`): for the delay
    ``J_j = R\\,\\dot\\omega_{gyro,j}`` (the rate's time derivative, low-passed), for the
    rotation ``J_j = -[R(\\omega_{gyro,j} - b)]_\\times`` (small rotation about the
    reference axes).

    Parameters
    ----------
    rec : Recording
    max_lag_s : float
        Reference delays searched: ``[-max_lag_s, max_lag_s]`` (s), within a third of the
        span.
    grid_rate_hz : float, optional
        Rate of the comparison grid (Hz); default the smaller of the reference rate, the
        IMU rate and 100 Hz.
    sensor_model : dict, optional
        ``gyro_noise`` (rad/s/√Hz), ``gyro_scale`` (relative SD); default the
        recording's own error model, else the MPU-6050 datasheet figures.
    trim : float
        Residual norm, in robust per-axis SDs (median norm / 1.538), beyond which a grid
        sample is dropped before the second pass; ``inf`` keeps every sample.

    Returns
    -------
    ReferenceAlignment or None
        None without a reference attitude (quaternion or Euler angles), or when the
        reference and the IMU overlap too little.
    """
    if not (max_lag_s > 0 and trim > 0):
        raise ValueError(f"max_lag_s and trim must be > 0, got {max_lag_s}, {trim}")
    ref = rec.reference
    if ref is None:
        return None
    got = _reference_rotations(ref)
    if got is None:
        return None
    t_ref, rot = got
    notes: list[str] = []
    imu_per = _median_period(rec.time)
    fs = grid_rate_hz or min(1.0 / _median_period(t_ref), 1.0 / imu_per, 100.0)
    dt = 1.0 / fs
    lo, hi = min(rec.time[0], t_ref[0]), max(rec.time[-1], t_ref[-1])
    grid = lo + dt * np.arange(int(np.floor((hi - lo) / dt)) + 1)
    if grid.size < 20:
        return None
    xi, mi = _imu_rates(rec, grid)
    theta_ref, gaps = _reference_increments(t_ref, rot)
    xr, mr = _reference_rates(t_ref, theta_ref, gaps, grid, 0.0)
    max_lag = int(round(min(max_lag_s, (hi - lo) / 3.0) / dt))
    fit = _align_pass(grid, xi, mi, xr, mr, t_ref, theta_ref, gaps, max_lag, dt)
    if fit is None:
        return None
    res = fit["res_full"]
    norm = np.linalg.norm(res, axis=1)
    used = fit["both"]
    # robust per-axis SD: the median of a 3-D Gaussian residual's norm is 1.538 σ
    sigma = float(np.median(norm[used])) / 1.538
    out = used & (norm > trim * sigma)
    n_trim = 0
    if out.any() and np.isfinite(trim):
        # drop the outlying grid samples (both series, at the IMU index) and redo
        again = _align_pass(grid, xi, mi & ~out, xr, mr, t_ref, theta_ref, gaps, max_lag, dt)
        if again is not None:
            notes.append(f"{int(out.sum())} grid sample(s) with residual > {trim:g} robust SD "
                         f"dropped ({100.0 * out.sum() / used.sum():.1f} %), fit repeated")
            fit, n_trim = again, int(out.sum())
    if fit["edge"]:
        notes.append(f"best reference lag at the edge of the search (±{max_lag * dt:g} s)")
    rot_ir = fit["rotation"]
    yaw, pitch, roll = rot_ir.as_euler("ZYX")
    nd, ks, src = _gyro_model(rec, sensor_model)
    notes.append(f"gyro noise density {np.rad2deg(nd):.3g} deg/s/√Hz, scale-factor SD "
                 f"{ks:g} from {src}")
    w_rms = float(np.sqrt(np.mean(fit["a"] ** 2)))
    allowed = float(np.hypot(_mean_noise(nd, imu_per, dt), ks * w_rms))
    return ReferenceAlignment(
        reference_delay_s=fit["delay"], reference_delay_sd_s=fit["delay_sd"], rotation=rot_ir,
        roll=float(roll), pitch=float(pitch), yaw=float(yaw), rotation_sd_rad=fit["rot_sd"],
        angle_rad=float(rot_ir.magnitude()), gyro_bias=fit["bias"],
        residual_rms=fit["resid"], allowed_rms=allowed, correlation=fit["rho"],
        grid_rate_hz=fs, imu_period_s=imu_per, n_used=fit["n_used"], n_trimmed=n_trim,
        notes=notes)


def _align_pass(grid, xi, mi, xr, mr, t_ref, theta_ref, gaps, max_lag: int, dt: float
                ) -> dict | None:
    """One lag search and rotation fit of :func:`identify_reference_alignment`."""

    def centred(x, m):
        out = np.where(m[:, None], x, 0.0)
        if m.any():
            out = np.where(m[:, None], out - out[m].mean(axis=0), 0.0)
        return out

    lags, rho, cnt = _wahba_scores(centred(xr, mr), mr, centred(xi, mi), mi, max_lag)
    rho = np.where(cnt >= max(20, 0.2 * cnt.max()), rho, np.nan)
    if not np.isfinite(rho).any():
        return None
    k = int(np.nanargmax(rho))
    off, edge = 0.0, True
    if 0 < k < lags.size - 1 and np.isfinite(rho[k - 1]) and np.isfinite(rho[k + 1]):
        off, edge = _parabola(rho[k - 1], rho[k], rho[k + 1]), False
    delay = float((lags[k] + off) * dt)
    xs, ms = _reference_rates(t_ref, theta_ref, gaps, grid, delay)
    both = ms & mi
    n_used = int(both.sum())
    if n_used < 20:
        return None
    a, b = xs[both], xi[both]
    am, bm = a.mean(axis=0), b.mean(axis=0)
    rot_ir, _ = Rotation.align_vectors(a - am, b - bm)
    bias = bm - rot_ir.inv().apply(am)
    rb = np.zeros_like(xi)
    rb[both] = rot_ir.apply(b - bias)
    res_full = np.where(both[:, None], xs - rb, 0.0)
    # sandwich SDs: delay (J = R dω/dt, low-passed) and rotation (J = -[R ω]x)
    n = grid.size - 1
    kmax = max(int(4.0 * (n_used / 100.0) ** (2.0 / 9.0)), int(round(0.5 / dt)), 1)
    wdot = np.zeros_like(xi)
    filled = np.where(mi[:, None], xi - bias, 0.0)
    if n > 30:
        sos = signal.butter(2, 0.2, output="sos")     # corner at 0.1 of the grid rate
        filled = signal.sosfiltfilt(sos, filled, axis=0)
    wdot[1:-1] = (filled[2:] - filled[:-2]) / (2.0 * dt)
    g = np.where(both[:, None], rot_ir.apply(wdot), 0.0)
    var_d = _sandwich(g[:, None, :], res_full, kmax)
    jr = np.zeros((n, 3, 3))
    v = rb
    jr[:, 0, 1], jr[:, 0, 2] = v[:, 2], -v[:, 1]
    jr[:, 1, 0], jr[:, 1, 2] = -v[:, 2], v[:, 0]
    jr[:, 2, 0], jr[:, 2, 1] = v[:, 1], -v[:, 0]
    cov_r = _sandwich(jr, res_full, kmax)
    return {"delay": delay, "delay_sd": float(np.sqrt(var_d[0, 0])), "edge": edge,
            "rotation": rot_ir, "rot_sd": np.sqrt(np.diag(cov_r)), "bias": bias,
            "resid": float(np.sqrt(np.mean(res_full[both] ** 2))), "rho": float(rho[k]),
            "n_used": n_used, "both": both, "res_full": res_full, "a": a}


def _sandwich(jac: np.ndarray, res: np.ndarray, kmax: int) -> np.ndarray:
    """HAC covariance ``A⁻¹ B A⁻¹`` of a linearised least-squares fit.

    .. math:: A = \\sum_j J_j^T J_j,\\quad
              B = \\sum_{|k|\\le K} \\Big(1 - \\frac{|k|}{K+1}\\Big) \\sum_j s_j s_{j+k}^T,
              \\quad s_j = J_j^T e_j

    (Newey–West, Bartlett weights).  ``J`` shape (n, 3, p) (zero where unused), ``e``
    shape (n, 3) (zero where unused); returns (p, p).
    """
    a = np.einsum("nip,niq->pq", jac, jac)
    sc = np.einsum("nip,ni->np", jac, res)
    bm = sc.T @ sc
    for k in range(1, min(kmax, sc.shape[0] - 1) + 1):
        c = sc[:-k].T @ sc[k:]
        bm += (1.0 - k / (kmax + 1.0)) * (c + c.T)
    ainv = np.linalg.pinv(a)
    return ainv @ bm @ ainv


def _mean_noise(density: float, imu_period: float, grid_period: float) -> float:
    """SD (rad/s) of the gyro white noise averaged over a grid interval (:func:`_imu_rates`).

    The trapezoid mean over ``M = T/Δt`` samples, each of SD ``σ = N/\\sqrt{Δt}``
    (two-sided PSD ``S = N²``), has

    .. math:: \\sigma_T = \\sigma\\,\\frac{\\sqrt{M - 1/2}}{M}
              \\quad(\\to N/\\sqrt{T} \\text{ for } M \\gg 1).
    """
    m = max(grid_period / imu_period, 1.0)
    return float(density / np.sqrt(imu_period) * np.sqrt(m - 0.5) / m)


# ---------------------------------------------------------------------------------------
# Everything together
# ---------------------------------------------------------------------------------------
def check_streams(rec: Recording, sensor_model: dict | None = None) -> StreamReport:
    """GNSS delay and reference alignment of a recording, with warnings.

    Warnings are issued when

    * the GNSS delay is significant (:class:`DelayEstimate`);
    * the reference delay exceeds :data:`MAX_REFERENCE_DELAY_SAMPLES` IMU periods and
      3 SD;
    * the IMU-to-reference rotation exceeds :data:`MAX_ROTATION_RAD` and 3 SD (of its
      largest axis);
    * the rate residual after alignment exceeds :data:`MAX_RESIDUAL_RATIO` times what
      the gyro model allows (white noise and scale factor, ``allowed_rms``);
    * more than :data:`MAX_TRIM_FRACTION` of the grid samples had to be dropped as gross
      outliers (``n_trimmed``: an impact, reference glitches).

    Parameters
    ----------
    rec : Recording
    sensor_model : dict, optional
        ``gyro_noise`` (rad/s/√Hz, two-sided S = N²), ``gyro_scale`` (relative SD); see
        :func:`identify_reference_alignment`.

    Returns
    -------
    StreamReport
    """
    warn: list[str] = []
    gd = identify_gnss_delay(rec)
    if gd is not None and gd.significant:
        warn.append(f"GNSS delay {gd.delay_s * 1e3:.0f} ± {gd.sd_s * 1e3:.0f} ms "
                    f"(fixes describe the vehicle {gd.delay_s * 1e3:.0f} ms before their "
                    f"time stamps; GNSS period {gd.gnss_period_s * 1e3:.0f} ms)")
    ra = identify_reference_alignment(rec, sensor_model=sensor_model)
    if ra is not None:
        d, sd = ra.reference_delay_s, ra.reference_delay_sd_s
        if abs(d) > MAX_REFERENCE_DELAY_SAMPLES * ra.imu_period_s and \
                not (np.isfinite(sd) and abs(d) <= 3.0 * sd):
            warn.append(f"reference clock offset {d:.3f} ± {sd:.3f} s relative to the IMU "
                        f"({abs(d) / ra.imu_period_s:.0f} IMU samples; the reference "
                        f"describes the vehicle {d:.3f} s before its time stamps)")
        sdr = float(np.nanmax(ra.rotation_sd_rad)) if np.isfinite(ra.rotation_sd_rad).any() \
            else float("nan")
        if ra.angle_rad > MAX_ROTATION_RAD and not (np.isfinite(sdr) and ra.angle_rad <= 3 * sdr):
            warn.append(f"IMU axes rotated {np.rad2deg(ra.angle_rad):.1f} deg from the "
                        f"reference's (roll {np.rad2deg(ra.roll):.1f}, pitch "
                        f"{np.rad2deg(ra.pitch):.1f}, yaw {np.rad2deg(ra.yaw):.1f} deg)")
        if ra.residual_rms > MAX_RESIDUAL_RATIO * ra.allowed_rms:
            warn.append(f"gyro and reference rates differ by {np.rad2deg(ra.residual_rms):.3g} "
                        f"deg/s RMS after alignment, {ra.residual_rms / ra.allowed_rms:.0f}× "
                        f"what the gyro model allows ({np.rad2deg(ra.allowed_rms):.3g} deg/s "
                        f"at {ra.grid_rate_hz:.0f} Hz, noise and scale factor)")
        if ra.n_trimmed > MAX_TRIM_FRACTION * (ra.n_used + ra.n_trimmed):
            warn.append(f"{ra.n_trimmed} of {ra.n_used + ra.n_trimmed} grid samples "
                        f"({100.0 * ra.n_trimmed / (ra.n_used + ra.n_trimmed):.1f} %) where gyro "
                        f"and reference disagree grossly were left out of the alignment")
    return StreamReport(gnss_delay=gd, reference=ra, warnings=warn)
