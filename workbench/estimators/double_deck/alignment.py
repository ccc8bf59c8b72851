"""In-motion alignment and calibration by velocity matching, over the first seconds.

Before the double deck's fixed-gain channels take over, one least-squares fit over
a window ``[t_0, t_0 + W]`` finds what a compensation channel can only learn slowly:
the gyro and accelerometer biases and the attitude at ``t_0``.  The model is the
strapdown velocity equation in a frame ``I`` that is the NED frame at ``t_0``,
propagated by the gyros (with the bias estimate and the Earth rate removed):

.. math::

    V_j = v_0 + C_{nI}\\int_{t_0}^{t_j} C_{Ib}(\\tau)\\,(f_b − b_a)\\,d\\tau
          + g_n (t_j − t_0) − \\int_{t_0}^{t_j} 2\\,ω_{ie}\\times v\\,d\\tau + ζ_j ,

``V_j`` the GNSS velocity at fix ``j`` (NED), ``C_{nI}`` the attitude at ``t_0``,
``C_{Ib}`` the gyro-propagated attitude (it depends on the gyro bias ``b_g``),
``g_n = (0, 0, g)``.  The unknowns ``x = (δα, b_g, b_a, v_0)`` (12) are solved by
Gauss–Newton with

* ``∂r_j/∂δα = −[(C_{nI} u_j)×]`` (``δα``: small rotation of ``C_{nI}`` in NED,
  ``u_j = ∫ C_{Ib}(f_b − b_a)dτ``),
* ``∂r_j/∂b_g = C_{nI} G_j``, ``G_j = ∫_{t_0}^{t_j} [f_I(τ)×]\\,Φ(τ)\\,dτ``,
  ``Φ(τ) = ∫_{t_0}^{τ} C_{Ib}\\,ds`` (a bias change ``δb`` turns ``C_{Ib}(τ)`` by
  ``−Φ(τ)δb``),
* ``∂r_j/∂b_a = −C_{nI} Φ(t_j)``, ``∂r_j/∂v_0 = I``,

over windows growing from a few seconds to ``W`` (a turn-on gyro bias of degrees
per second turns ``I`` by tens of degrees over ``W``; each stage starts from the
last, so every linearisation is small).  The residuals are not independent: the
gyro's angle random walk (density ``N_g``, two-sided ``S = N_g²``) tilts the
computed specific force, ``δv_j = −∫[f_n×]δθ dτ``, and the accelerometer's
velocity random walk ``N_a`` adds ``N_a² min(t_i, t_j)``; their covariance,

.. math::

    Σ = σ_v^2 I + N_a^2 \\min(t_i, t_j) ⊗ I_3
        + N_g^2 \\int_0^{\\min(t_i,t_j)} (K_i − K(s))(K_j − K(s))^T ds,
    \\qquad K(s) = [C_{nI}u(s)\\,\\times],

weights the fit (generalised least squares), with Gaussian priors on the attitude
(level and azimuth SDs) and on both biases (turn-on SDs).  The posterior covariance
``(JᵀΣ⁻¹J + P⁻¹)⁻¹`` says what the window made observable: in straight,
unaccelerated flight the horizontal accelerometer bias and the level are one
unknown (their split is the attitude prior's), and the bias of the gyro about
gravity is seen only through the heading under horizontal acceleration.  With no
heading known (``heading_search``), trial headings about the vertical are fitted
on a subset of the fixes and the least-cost one is refined: under horizontal
acceleration the wrong headings leave residuals of ``|a_h| δψ`` that the biases
cannot absorb.

Not modelled: transport rate (``v/R ≈ 3·10⁻⁶ rad/s`` at 20 m/s), scale factors,
lever arm, GNSS latency.  Inputs in SI: rad/s, m/s², s, m/s (NED).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import scipy.linalg

from workbench.core import geometry as kin

from workbench.core.constants import EARTH_RATE, G0
from workbench.core.kernels import coning_step, dcm
from workbench.core.validate import finite_array, positive
from workbench.models.double_deck import DEFAULT_ALIGNMENT, AlignmentSettings

__all__ = ["AlignmentResult", "AlignmentSettings", "DEFAULT_ALIGNMENT", "align_in_motion",
           "compile_kernels", "EARTH_RATE", "STATE_NAMES"]

#: Names of the 12 unknowns, in the order of :attr:`AlignmentResult.covariance`.
STATE_NAMES = ("attitude_n", "attitude_e", "attitude_d", "gyro_bias_x", "gyro_bias_y",
               "gyro_bias_z", "accel_bias_x", "accel_bias_y", "accel_bias_z",
               "velocity_n", "velocity_e", "velocity_d")
#: Windows (s) of the growing-window stages before the last (the full window).
STAGES_S = (5.0, 10.0, 20.0, 40.0, 80.0)
#: Fewest GNSS fixes in the window.
MIN_FIXES = 10


@dataclass(frozen=True)
class AlignmentResult:
    """Output of :func:`align_in_motion` (SI units, sensor axes, NED).

    Attributes
    ----------
    attitude_start, attitude_end : ndarray, shape (3, 3)
        ``C_nb`` (body → NED) at ``t[0]`` and at ``t[end_index]``.
    end_index : int
        IMU sample of the last GNSS fix in the window (the deck starts there).
    gyro_bias, accel_bias : ndarray, shape (3,)
        Bias estimates (rad/s, m/s²).
    velocity_start : ndarray, shape (3,)
        NED velocity at ``t[0]`` (m/s).
    covariance : ndarray, shape (12, 12)
        Posterior covariance of :data:`STATE_NAMES` (rad, rad/s, m/s², m/s).
    chi2 : float
        Weighted residual sum of squares per residual (≈ 1 when the noise model fits).
    fixes : int
        GNSS fixes used.
    window_s : float
        Length of the window (s).
    heading_searched : bool
        The heading came from the search (``heading_search > 0``), not from a prior.
    """

    attitude_start: np.ndarray
    attitude_end: np.ndarray
    end_index: int
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    velocity_start: np.ndarray
    covariance: np.ndarray
    chi2: float
    fixes: int
    window_s: float
    heading_searched: bool = False

    @property
    def sd(self) -> dict:
        """Posterior standard deviations by name (:data:`STATE_NAMES`), SI."""
        return dict(zip(STATE_NAMES, np.sqrt(np.diag(self.covariance)).tolist(), strict=True))


@numba.njit(cache=True)
def _integrals(G, F, t, tfix, bg, ba, wI):  # pragma: no cover - compiled
    """``u``, ``Φ``, ``G`` of the module docstring at the fix times ``tfix`` (increasing,
    inside ``(t[0], t[-1]]``) and ``C_Ib`` at the last IMU sample used.

    The gyro rate is ``G − b_g − C_Ibᵀ w_I`` (``w_I``: rate of NED in ``I``); trapezoid
    integrals, values at a fix interpolated back from the first sample at or after it.
    """
    m = tfix.shape[0]
    U = np.zeros((m, 3))
    S = np.zeros((m, 3, 3))
    GM = np.zeros((m, 3, 3))
    q = np.array([1.0, 0.0, 0.0, 0.0])
    C = np.eye(3)
    Cp = np.eye(3)
    u = np.zeros(3)
    Sc = np.zeros((3, 3))
    Sp = np.zeros((3, 3))
    Gc = np.zeros((3, 3))
    fprev = np.empty(3)
    fI = np.empty(3)
    for r in range(3):
        fprev[r] = F[0, r] - ba[r]
    j = 0
    k = 0
    n = t.shape[0]
    while j < m and k < n - 1:
        k += 1
        dt = t[k] - t[k - 1]
        ex = C[0, 0] * wI[0] + C[1, 0] * wI[1] + C[2, 0] * wI[2]
        ey = C[0, 1] * wI[0] + C[1, 1] * wI[1] + C[2, 1] * wI[2]
        ez = C[0, 2] * wI[0] + C[1, 2] * wI[1] + C[2, 2] * wI[2]
        w0x, w0y, w0z = G[k - 1, 0] - bg[0] - ex, G[k - 1, 1] - bg[1] - ey, G[k - 1, 2] - bg[2] - ez
        w1x, w1y, w1z = G[k, 0] - bg[0] - ex, G[k, 1] - bg[1] - ey, G[k, 2] - bg[2] - ez
        for r in range(3):
            for c in range(3):
                Cp[r, c] = C[r, c]
        coning_step(q, w0x, w0y, w0z, w1x, w1y, w1z, dt)
        dcm(q, C)
        for r in range(3):
            fr = C[r, 0] * (F[k, 0] - ba[0]) + C[r, 1] * (F[k, 1] - ba[1]) + \
                C[r, 2] * (F[k, 2] - ba[2])
            fI[r] = 0.5 * (fr + fprev[r])
            fprev[r] = fr
            u[r] += fI[r] * dt
        for r in range(3):
            for c in range(3):
                Sp[r, c] = Sc[r, c]
                Sc[r, c] += 0.5 * (C[r, c] + Cp[r, c]) * dt
                Sp[r, c] = 0.5 * (Sp[r, c] + Sc[r, c])      # Φ at mid-step
        for c in range(3):
            Gc[0, c] += (fI[1] * Sp[2, c] - fI[2] * Sp[1, c]) * dt
            Gc[1, c] += (fI[2] * Sp[0, c] - fI[0] * Sp[2, c]) * dt
            Gc[2, c] += (fI[0] * Sp[1, c] - fI[1] * Sp[0, c]) * dt
        while j < m and tfix[j] <= t[k]:
            b = t[k] - tfix[j]          # back from sample k to the fix (< one IMU period)
            for r in range(3):
                U[j, r] = u[r] - b * fI[r]
                for c in range(3):
                    S[j, r, c] = Sc[r, c] - b * C[r, c]
            for c in range(3):
                GM[j, 0, c] = Gc[0, c] - b * (fI[1] * Sc[2, c] - fI[2] * Sc[1, c])
                GM[j, 1, c] = Gc[1, c] - b * (fI[2] * Sc[0, c] - fI[0] * Sc[2, c])
                GM[j, 2, c] = Gc[2, c] - b * (fI[0] * Sc[1, c] - fI[1] * Sc[0, c])
            j += 1
    return U, S, GM, C, k


def compile_kernels() -> None:
    """Compile (or load from numba's cache) the integration kernel on a few samples."""
    t = np.arange(4) * 0.01
    z = np.zeros((4, 3))
    _integrals(z, z, t, t[1:3].copy(), np.zeros(3), np.zeros(3), np.zeros(3))


def _skew(v: np.ndarray) -> np.ndarray:
    """``[v×]`` for an array of vectors, shape (..., 3) → (..., 3, 3)."""
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def _rotation(a: np.ndarray) -> np.ndarray:
    """``exp([a×])``, shape (3,) → (3, 3) (:mod:`workbench.core.geometry`'s exponential map)."""
    return kin.quat_to_dcm(kin.rotvec_to_quat(a))


def _residual_covariance(tt, un, sigma_v, gyro_noise, accel_noise):
    """``Σ`` of the module docstring for fixes at ``tt`` (s after t_0), ``un = C_nI u``."""
    m = tt.size
    sig = sigma_v ** 2 * np.eye(3 * m) + accel_noise ** 2 * np.kron(
        np.minimum(tt[:, None], tt[None, :]), np.eye(3))
    if gyro_noise > 0:
        Kp = np.concatenate([np.zeros((1, 3)), un])
        Km = _skew(0.5 * (Kp[1:] + Kp[:-1]))           # K over interval l = [t_l, t_l+1]
        ds = np.diff(np.r_[0.0, tt])
        A = (_skew(un)[:, None] - Km[None, :]) * \
            (np.arange(m)[None, :] <= np.arange(m)[:, None])[..., None, None] * \
            np.sqrt(gyro_noise ** 2 * ds)[None, :, None, None]
        A = A.transpose(0, 2, 1, 3).reshape(3 * m, 3 * m)
        sig += A @ A.T
    return sig


def _validated(t, gyro, accel, gnss_time, gnss_velocity_ned, initial_attitude, window):
    """The inputs of :func:`align_in_motion` as checked float arrays (ValueError naming
    the problem otherwise)."""
    t = finite_array("t", t, ndim=1)
    g = finite_array("gyro", gyro, ndim=2, shape_tail=(3,))
    f = finite_array("accel", accel, ndim=2, shape_tail=(3,))
    if g.shape[0] != t.size or f.shape[0] != t.size or t.size < 2:
        raise ValueError(f"t {t.shape}, gyro {g.shape} and accel {f.shape} must have the same "
                         f"number (>= 2) of samples")
    if not np.all(np.diff(t) > 0):
        raise ValueError("t must be strictly increasing")
    tg = finite_array("gnss_time", gnss_time, ndim=1)
    vg = finite_array("gnss_velocity_ned", gnss_velocity_ned, ndim=2, shape_tail=(3,))
    if vg.shape[0] != tg.size or not np.all(np.diff(tg) > 0):
        raise ValueError("gnss_time must be strictly increasing with one velocity per fix")
    C0 = finite_array("initial_attitude", initial_attitude, ndim=2, shape_tail=(3,))
    if C0.shape != (3, 3) or abs(np.linalg.det(C0) - 1) > 1e-6 or \
            not np.allclose(C0 @ C0.T, np.eye(3), atol=1e-6):
        raise ValueError("initial_attitude must be a 3x3 rotation matrix")
    window = positive("window", window)
    if t[0] + window > t[-1]:
        raise ValueError(f"alignment window {window:g} s is longer than the recording "
                         f"({t[-1] - t[0]:.1f} s)")
    return t, g, f, tg, vg, C0, window


def align_in_motion(t: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                    gnss_time: np.ndarray, gnss_velocity_ned: np.ndarray,
                    initial_attitude: np.ndarray, *,
                    settings: AlignmentSettings = DEFAULT_ALIGNMENT,
                    latitude: float | None = None, gravity: float = G0,
                    gyro_bias: np.ndarray | None = None) -> AlignmentResult:
    """Velocity-matching alignment and bias calibration over ``[t[0], t[0] + window]``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Increasing IMU time (s).
    gyro, accel : ndarray, shape (n, 3)
        Angular rate (rad/s) and specific force (m/s²), sensor axes.
    gnss_time : ndarray, shape (m,)
        Increasing GNSS epochs (s); those in ``(t[0], t[0] + window]`` are used.
    gnss_velocity_ned : ndarray, shape (m, 3)
        GNSS velocity (m/s, NED).
    initial_attitude : ndarray, shape (3, 3)
        A-priori ``C_nb`` at ``t[0]`` (prior mean of the attitude).
    settings : AlignmentSettings
        The fit's settings (:class:`~workbench.models.double_deck.AlignmentSettings`,
        :data:`DEFAULT_ALIGNMENT` by default; change some with
        ``DEFAULT_ALIGNMENT.with_(window=50.0)``): the window ``W`` (s); the GNSS
        velocity noise ``velocity_sigma`` (m/s per fix and axis); the white-noise
        densities ``gyro_noise`` ``N_g`` (rad/s/√Hz) and ``accel_noise`` ``N_a``
        (m/s²/√Hz), two-sided PSD ``S = N²`` (0: not modelled); the prior SDs
        ``attitude_sd`` (rad, about north, east and down), ``gyro_bias_sd`` (rad/s,
        about ``gyro_bias``) and ``accel_bias_sd`` (m/s², about zero);
        ``max_iterations``, the Gauss–Newton iterations per stage at most; and
        ``heading_search``: 0, the heading of ``initial_attitude`` is the prior mean
        (``attitude_sd[2]``); N > 0, the heading is unknown — N trial headings, evenly
        spaced about NED down, are fitted on every 5th fix without an azimuth prior,
        and the least-cost one is refined on all fixes (azimuth prior 30° about it).
        Heading is observable only under horizontal acceleration in the window;
        without it the trials tie.
    latitude : float, optional
        Geodetic latitude (rad) for the Earth rate and Coriolis terms (None: omitted).
    gravity : float
        Gravity magnitude (m/s²).
    gyro_bias : ndarray, shape (3,), optional
        Prior mean of the gyro bias (rad/s), e.g. from an initial rest.

    Returns
    -------
    AlignmentResult

    Raises
    ------
    ValueError
        Non-finite or mis-shaped inputs, unordered time, a window longer than the
        recording or with fewer than :data:`MIN_FIXES` GNSS fixes, non-positive SDs
        (naming the setting).
    """
    if not isinstance(settings, AlignmentSettings):
        raise TypeError(f"settings must be an AlignmentSettings, got "
                        f"{type(settings).__name__}")
    window, velocity_sigma = settings.window, settings.velocity_sigma
    gyro_noise, accel_noise = settings.gyro_noise, settings.accel_noise
    attitude_sd = settings.attitude_sd
    gyro_bias_sd, accel_bias_sd = settings.gyro_bias_sd, settings.accel_bias_sd
    max_iterations, heading_search = settings.max_iterations, settings.heading_search
    t, g, f, tg, vg, C0, window = _validated(t, gyro, accel, gnss_time, gnss_velocity_ned,
                                             initial_attitude, window)
    sv = positive("velocity_sigma", velocity_sigma)
    att_sd = np.array([positive("attitude_sd", s) for s in attitude_sd], float)
    if att_sd.shape != (3,):
        raise ValueError("attitude_sd needs 3 values (north, east, down)")
    prior = np.r_[1 / att_sd ** 2, np.full(3, 1 / positive("gyro_bias_sd", gyro_bias_sd) ** 2),
                  np.full(3, 1 / positive("accel_bias_sd", accel_bias_sd) ** 2), np.zeros(3)]
    bg_prior = np.zeros(3) if gyro_bias is None else \
        finite_array("gyro_bias", gyro_bias, ndim=1, shape_tail=(3,))
    inside = (tg > t[0]) & (tg <= t[0] + window)
    if inside.sum() < MIN_FIXES:
        raise ValueError(f"alignment window {window:g} s holds {int(inside.sum())} GNSS fixes, "
                         f"need >= {MIN_FIXES}")
    wie = np.zeros(3) if latitude is None else \
        EARTH_RATE * np.array([math.cos(latitude), 0.0, -math.sin(latitude)])
    # Coriolis integral ∫ 2 ω_ie × v dτ from t_0, on the GNSS velocity (trapezoid)
    cv = np.cross(2 * wie, vg)
    cor = np.concatenate([np.zeros((1, 3)),
                          np.cumsum(0.5 * np.diff(tg)[:, None] * (cv[1:] + cv[:-1]), axis=0)])
    cor -= np.array([np.interp(t[0], tg, cor[:, i]) for i in range(3)])
    gn = np.array([0.0, 0.0, positive("gravity", gravity)])

    v_start = np.array([np.interp(t[0], tg, vg[:, i]) for i in range(3)])
    stages = [s for s in STAGES_S if s < window] + [window]

    def fit(CnI, bg, ba, v0, alpha, every=1):
        """Gauss–Newton over the growing stages from this start (fixes: every
        ``every``-th); ``alpha``: the start's rotation from the prior mean (NED), the
        attitude prior's residual."""
        alpha = np.array(alpha, float)
        for w in stages:
            sel = np.flatnonzero((tg > t[0]) & (tg <= t[0] + w))[every - 1::every]
            if sel.size < 3:
                continue
            tf, tt = tg[sel], tg[sel] - t[0]
            done = False
            for it in range(max_iterations + 1):
                U, S, GM, C_end, k_end = _integrals(g, f, t, tf, bg, ba, CnI.T @ wie)
                un = U @ CnI.T
                r = v0[None] + un + gn[None] * tt[:, None] - cor[sel] - vg[sel]
                J = np.concatenate([-_skew(un), np.einsum("ij,mjk->mik", CnI, GM),
                                    -np.einsum("ij,mjk->mik", CnI, S),
                                    np.broadcast_to(np.eye(3), (tt.size, 3, 3))], axis=2)
                if it == 0 or done:     # Σ once per stage, and for the final state
                    L = np.linalg.cholesky(_residual_covariance(tt, un, sv, gyro_noise,
                                                                accel_noise))
                Jw = scipy.linalg.solve_triangular(L, J.reshape(-1, 12), lower=True)
                rw = scipy.linalg.solve_triangular(L, r.reshape(-1), lower=True)
                H = Jw.T @ Jw + np.diag(prior)
                pr = np.r_[alpha, bg - bg_prior, ba, np.zeros(3)]
                if done or it == max_iterations:
                    break
                dx = -np.linalg.solve(H, Jw.T @ rw + prior * pr)
                CnI = _rotation(dx[:3]) @ CnI
                alpha = alpha + dx[:3]
                bg, ba, v0 = bg + dx[3:6], ba + dx[6:9], v0 + dx[9:]
                done = np.abs(dx[3:6]).max() < 1e-8 and np.abs(dx[6:9]).max() < 1e-6
        cost = float(rw @ rw + pr @ (prior * pr))
        return CnI, bg, ba, v0, alpha, H, rw, cost, C_end, k_end, tt.size

    if heading_search:
        # unknown heading: no azimuth prior; `heading_search` trial headings about NED
        # down, each fitted on every 5th fix; the least cost is refined on all fixes
        # with a 30° azimuth prior about the heading found
        prior[2] = 0.0
        best = None
        for k in range(int(heading_search)):
            psi = 2 * math.pi * k / int(heading_search)
            try:
                out = fit(_rotation(np.array([0.0, 0.0, psi])) @ C0, bg_prior.copy(),
                          np.zeros(3), v_start.copy(), np.zeros(3), every=5)
            except np.linalg.LinAlgError:
                continue
            if np.isfinite(out[7]) and (best is None or out[7] < best[7]):
                best = out
        if best is None:
            raise ValueError("heading search: no trial heading gave a finite fit")
        prior[2] = 1.0 / math.radians(30.0) ** 2
        res = fit(best[0], best[1], best[2], best[3], best[4] * [1.0, 1.0, 0.0])
    else:
        res = fit(C0.copy(), bg_prior.copy(), np.zeros(3), v_start.copy(), np.zeros(3))
    CnI, bg, ba, v0, _, H, rw, _, C_end, k_end, nfix = res
    return AlignmentResult(attitude_start=CnI, attitude_end=CnI @ C_end, end_index=int(k_end),
                           gyro_bias=bg, accel_bias=ba, velocity_start=v0,
                           covariance=np.linalg.inv(H), chi2=float(rw @ rw / rw.size),
                           fixes=int(nfix), window_s=float(window),
                           heading_searched=bool(heading_search))
