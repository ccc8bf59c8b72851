"""The GNSS delay of a recording, from the IMU and the GNSS alone (see the package
docstring of :mod:`workbench.evaluation.streams`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy import signal
from scipy.spatial.transform import Rotation

from workbench.core.geometry import wrap_angle
from workbench.data.recording import Recording
from workbench.evaluation.streams.common import median_period, num, parabola

__all__ = ["DelayEstimate", "identify_gnss_delay", "apply_gnss_delay", "vertical_rate",
           "horizontal_gyro_bias", "gnss_course_increments", "MIN_GNSS_R2"]

#: Least fraction of the course-increment variance (bias term removed) the IMU's turn must
#: explain for a GNSS delay to count as identified.
MIN_GNSS_R2 = 0.3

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
        return {"delay_s": num(self.delay_s), "sd_s": num(self.sd_s),
                "significant": bool(self.significant), "applied": bool(self.applied),
                "method": self.method, "r2": num(self.r2), "n_used": int(self.n_used),
                "gnss_period_s": num(self.gnss_period_s), "notes": list(self.notes)}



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
    per = median_period(t)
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
        return float(lags[i] + step * parabola(cost[i - 1], cost[i], cost[i + 1])), i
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
    per = median_period(g.time)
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

