"""The reference's clock offset and mounting rotation against the IMU (see the package
docstring of :mod:`workbench.evaluation.streams`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import signal
from scipy.spatial.transform import Rotation

from workbench.data.recording import Recording
from workbench.evaluation.streams.common import median_period, num, parabola

__all__ = ["ReferenceAlignment", "identify_reference_alignment", "DEFAULT_GYRO_NOISE",
           "DEFAULT_GYRO_SCALE"]

#: A-priori gyro noise density (rad/s/√Hz, two-sided S = N²) when neither the caller nor
#: the recording gives one: MPU-6050 datasheet, 0.005 deg/s/√Hz.
DEFAULT_GYRO_NOISE = float(np.deg2rad(0.005))
#: A-priori relative gyro scale-factor SD (MPU-6050 datasheet sensitivity tolerance ±3 %).
DEFAULT_GYRO_SCALE = 0.03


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
        return {"reference_delay_s": num(self.reference_delay_s),
                "reference_delay_sd_s": num(self.reference_delay_sd_s),
                "rotation_quaternion_wxyz": [float(q[3]), float(q[0]), float(q[1]), float(q[2])],
                "roll": num(self.roll), "pitch": num(self.pitch), "yaw": num(self.yaw),
                "rotation_sd_rad": [num(v) for v in self.rotation_sd_rad],
                "angle_rad": num(self.angle_rad),
                "gyro_bias": [num(v) for v in self.gyro_bias],
                "residual_rms": num(self.residual_rms),
                "allowed_rms": num(self.allowed_rms),
                "correlation": num(self.correlation), "grid_rate_hz": num(self.grid_rate_hz),
                "imu_period_s": num(self.imu_period_s), "n_used": int(self.n_used),
                "n_trimmed": int(self.n_trimmed),
                "notes": list(self.notes)}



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
    gap = np.diff(t_ref) > 3.0 * median_period(t_ref)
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
    valid &= (t[j] - t[j - 1]) <= 3.0 * median_period(t)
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
    imu_per = median_period(rec.time)
    fs = grid_rate_hz or min(1.0 / median_period(t_ref), 1.0 / imu_per, 100.0)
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
        off, edge = parabola(rho[k - 1], rho[k], rho[k + 1]), False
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

