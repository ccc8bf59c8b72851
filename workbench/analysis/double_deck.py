"""Tilt error covariance of the closed double deck in straight, unaccelerated flight.

The estimator is :func:`workbench.estimators.double_deck.engine.estimate_double_deck`: the
paper's level 1 ``x̂ = x_GV − F(x_GV − x_AV)`` run at the GNSS period ``Δt`` on
gravity vectors in the gyro-propagated frame ``I`` (``F`` the Tustin sections of
:func:`workbench.models.discretize.compensation_sos`), ``x_GV = g d₀`` constant
in ``I``, ``x_AV = R̂ ā_n − f̄_I`` with ``ā_n = (V_j − V_{j−1})/Δt`` and ``f̄_I`` the
trapezoidal mean over the interval of ``C_Ib (f_b − b̂_a)``; first-order channels
(``κ = 1 − e^{−Δt/τ}``) for the gyro bias, the accelerometer bias and heading.

Every function takes the deck's settings as one record, ``deck`` (filter, T and the
channels' time constants), by default :data:`workbench.models.double_deck.CLOSED_DECK`,
the record the replay runs as ``double_deck`` and the engine's own default: the analysis
describes the deck whose flight figures it explains.

Model
-----
Straight, level, unaccelerated flight; biases at their true values and the
estimator started from the true attitude, so every channel acts on noise only.
What the estimator adds outside this regime is not in the model: the in-motion
alignment of :mod:`workbench.estimators.double_deck.alignment` is a start-up (it sets the
initial biases and attitude; its own posterior covariance says how well), and the
stale-heading hold of the AV acts only when a horizontal acceleration (``w > 1/2``)
follows a long straight — in this model's flight ``w`` stays near 0.
Noise (``S`` two-sided PSDs; a discrete σ at rate ``f`` is ``S = σ²/f``):

* gyro angle random walk ``S_g`` (rad²/s);
* accelerometer white noise ``S_a`` ((m/s²)²/s), i.e. ``σ_a² = S_a f_imu`` per sample;
* GNSS velocity white noise ``σ_v`` (m/s) per fix and axis.

Everything is linearised in the small tilt.  Per horizontal axis of ``I``
(``y``: horizontal component of a unit vertical relative to ``d₀``, rad) the
quantities at fix ``j`` are

.. math::

    y_j &= y_{j-1} + Δt\\,δβ_{j-1} + w_j          && \\text{true vertical in } I,\\;
                                                   \\operatorname{Var} w = S_g Δt \\\\
    \\bar y_j &= \\tfrac12 (y_j + y_{j-1}) + μ_j  && \\text{its interval mean},\\;
                                                   \\operatorname{Var} μ = S_g Δt/12 \\\\
    x_{AV,j}/g &= \\bar y_j + (a_j − \\bar n_j + \\hat b_{j-1})/g, \\qquad
                 a_j = (ν_j − ν_{j−1})/Δt \\\\
    \\bar n_j &= s_j + (η_{j−1} + η_j)/(2M) && \\text{trapezoid of } M = f_{imu}Δt
                                               \\text{ samples},\\;
                                               \\operatorname{Var} s = σ_a^2(M−1)/M^2 \\\\
    \\hat y_j &= F(z)\\,x_{AV,j}/g, \\qquad e_j = \\hat y_j − y_j
                 && \\text{(}x_{GV} \\text{ has no horizontal part)}

``ν`` the velocity noise, ``η`` the accelerometer noise of the sample shared by two
intervals, ``s`` the mean of the other ``M − 1`` samples' noise.  The gyro angle
random walk ``W`` over the interval has the increment ``w = W(Δt)`` and the mean
``m = ∫W dt/Δt`` (``Var m = S_gΔt/3``, ``Cov(m, w) = S_gΔt/2``); ``μ = m − w/2`` is the
mean of its Brownian bridge, uncorrelated with ``w`` (hence independent).

The channels in straight flight (derivation)
--------------------------------------------
*Gyro bias across gravity.* ``I`` turns with the residual bias, ``ḋ_I = δb × d_I``;
on the horizontal axes of ``(e₁, e₂, d₀)`` this is ``ẏ₁ = δb₂``, ``ẏ₂ = −δb₁``, and the
channel ``b̂ += κ_g d̂ × Δd̂/Δt`` gives ``b̂₂ += κ_g Δŷ₁/Δt``: one scalar loop per
axis with ``δβ`` the bias component that moves it.  The update telescopes,
``δβ_j = δβ_0 − κ_g(ŷ_j − ŷ_0)/Δt``, and with the true start
(``δβ_0 = 0``, ``ŷ_0 = 0``) exactly ``Δt δβ_j = −κ_g ŷ_j``: a proportional feedback
of the estimated vertical on the frame's rate.  It makes ``y`` stationary
(time constant ``τ_g``) and changes the gyro part of the tilt; it is in the model.

*Gyro bias about gravity and heading.* Rotations about ``d`` leave ``d`` fixed
(``δb ∥ d ⇒ ḋ = 0``), and a heading error only rotates the isotropic horizontal
GNSS noise in ``R̂ ā_n``: no first-order effect on the tilt (neglected exactly).

*Accelerometer bias along gravity.* It and the vertical GNSS noise (``ā_D d̂``)
lie along ``d``; the normalisation ``d̂ = x̂/|x̂|`` removes them: zero to first order.

*Accelerometer bias across gravity.* ``b̂_h += κ_a w (x_s − x_AV)_h`` with the slow
mean ``x_s += κ_s(x_AV − x_s)`` and the heading weight ``w = |ā_h|²/(|ā_h|² + a_0²)``
of the GNSS acceleration (the form the kernel computes).  Without manoeuvres ``ā_h``
is noise, ``E|ā_h|² = 4σ_v²/Δt²``, so ``w`` is *not* zero: ``w̄ = 0.056`` for
``σ_v = 0.05 m/s``, ``Δt = 0.2 s``, ``a_0 = 2 m/s²``.  Statistically linearised
(:func:`heading_weight_statistics`), ``w_j a_j = K a_j + ε_j`` with
``K = E[w a_x²]/E[a_x²]`` and ``ε`` uncorrelated with every Gaussian driver
(``ε_j`` is odd in ``a_j``, and ``a_{j±1} + a_j/2`` is independent of ``a_j``), an
MA(1) sequence; ``w`` times the small remaining terms is replaced by ``w̄``.  The
channel's residual is a high-pass of ``x_AV`` (``x_s`` follows its mean), so nothing
restores ``b̂_h`` at zero frequency: ``ε`` drives it as a **random walk**, and the
tilt absorbs ``b̂_h/g`` (``F(1) = 1``).  The tilt error is then not stationary; its
variance grows asymptotically at ``tilt_variance_rate`` (the increment variance of
the marginal mode, projected by its left eigenvector).  The stationary result
(:func:`closed_deck_tilt_covariance`) is the ``w = 0`` part (exact for
``heading_accel = inf``); :func:`closed_deck_tilt_history` gives the mean square
from the true start with the heading weight included.

Frequency domain
----------------
With ``H = (1 + z⁻¹)/2`` (interval mean) and ``Δ = 1 − z⁻¹ + κ_g z⁻¹ F H``, the
``w = 0`` loop gives

.. math::

    e = \\frac{F(1 − z^{-1} + κ_g z^{-1})}{Δ}\\,v − \\frac{1 − F H}{Δ}\\,w,
    \\qquad v = μ + (a − \\bar n)/g ,

which for ``κ_g = 0`` is the complementary form ``e = F v − (1 − FH) y`` with the
GV error ``y = w/(1 − z⁻¹)`` a random walk: ``σ² = ∫ |F|² S_AV + |1 − FH|² S_GV df``
over ``|f| ≤ 1/(2Δt)`` (:func:`closed_deck_tilt_variance_frequency`).

Neglected: terms of second order in the tilt and noise (the products of ``w − w̄``
with the tilt, the slow mean and the accelerometer noise; ``vd·ŷ`` of the vertical
residual); the body's rotation in ``I`` (``C̄ ≈ 1``); the trapezoidal quadrature of
the gyro samples (angle error ``σ_g dt/2``, white); the half IMU step in which the
trapezoid mixes the old and the new accelerometer-bias estimate; GNSS gaps.
Included exactly: the hold of the estimate between fixes (the IMU samples of an
interval see ``ŷ_j`` against ``y_j + s δβ_j + W(s)``), the interval-mean lag ``H``,
the MA(1) of the differenced velocity and of the shared trapezoid sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.integrate
import scipy.linalg

from workbench.core.constants import G0
from workbench.core.validate import nonnegative, positive
from workbench.models.double_deck import CLOSED_DECK as _DD
from workbench.models.double_deck import DoubleDeckConfig
from workbench.models import discretize

__all__ = [
    "SOURCES",
    "HeadingWeightStatistics",
    "heading_weight_statistics",
    "ClosedDeckTiltCovariance",
    "closed_deck_tilt_covariance",
    "closed_deck_tilt_variance_frequency",
    "ClosedDeckTiltHistory",
    "closed_deck_tilt_history",
]

#: Noise sources of the closed-deck tilt budget.
SOURCES = ("gnss_velocity", "accel", "gyro")


def _is_inf(x) -> bool:
    return isinstance(x, (int, float)) and x == math.inf


@dataclass(frozen=True)
class HeadingWeightStatistics:
    """Statistical linearisation of ``w a`` in straight flight (per horizontal axis).

    ``a`` (m/s²) is the GNSS acceleration noise, isotropic Gaussian with variance
    ``s² = 2σ_v²/Δt²`` per axis; ``w = |a|²/(|a|² + a_0²)``;
    ``w_j a_{j,x} = K a_{j,x} + ε_j``.

    Attributes
    ----------
    mean : float
        ``w̄ = E[w]`` (dimensionless).
    gain : float
        ``K = E[w a_x²]/s²`` (dimensionless).
    eps_var : float
        ``γ₀ = E[ε_j²]`` ((m/s²)²).
    eps_lag1 : float
        ``γ₁ = E[ε_j ε_{j+1}]`` ((m/s²)²); ``ε`` is 1-dependent (MA(1)).
    accel_var : float
        ``s²`` ((m/s²)²).
    """

    mean: float
    gain: float
    eps_var: float
    eps_lag1: float
    accel_var: float


def heading_weight_statistics(sigma_v: float, dtg: float,
                              heading_accel: float) -> HeadingWeightStatistics:
    """Moments of the noise-driven heading weight ``w`` (see :class:`HeadingWeightStatistics`).

    With ``X = |a|²`` exponential of mean ``λ = 2s²``, ``u = 1 − w = c/(X + c)``,
    ``c = a_0²``:

    .. math::

        w̄ = 1 − E[u], \\quad K = E[wX]/λ, \\quad γ_0 = E[w^2 X]/2 − K^2 s^2,

    (1-D quadratures) and, with ``b = a_{j+1} = −a/2 + ρ`` (``ρ`` independent of ``a``),

    .. math::

        γ_1 = \\tfrac12 E[w(a)w(b)\\,a·b] + K^2 s^2/2, \\quad
        E[w(a)w(b)\\,a·b] = −s^2 + E[uX] + E[u(a)u(b)\\,a·b],

    where ``u = c∫_0^∞ e^{−t(X+c)}dt`` turns the last term into a Gaussian integral:
    ``E[e^{−t|a|²−τ|b|²} a·b] = −(3β³/4)/D²``, ``β = 4/(3s²)``,
    ``D = (β + 2t)(β + 2τ) − β²/4``, left as a 2-D quadrature over ``(t, τ)``.

    Parameters
    ----------
    sigma_v : float
        GNSS velocity noise per fix and axis (m/s).
    dtg : float
        GNSS period (s).
    heading_accel : float
        ``a_0`` (m/s²); ``inf`` gives ``w ≡ 0``.
    """
    sv = nonnegative("sigma_v", sigma_v)
    dt = positive("dtg", dtg)
    a0 = math.inf if _is_inf(heading_accel) else positive("heading_accel", heading_accel)
    s2 = 2.0 * sv**2 / dt**2
    if math.isinf(a0) or s2 == 0.0:
        return HeadingWeightStatistics(0.0, 0.0, 0.0, 0.0, s2)
    c = a0**2
    lam = 2.0 * s2

    def mom(f):  # E[f(X)], X ~ Exp(mean λ), on x = X/λ
        return scipy.integrate.quad(lambda x: f(lam * x) * math.exp(-x), 0.0, np.inf,
                                    epsabs=0.0, epsrel=1e-12, limit=200)[0]

    def w(X):
        return X / (X + c)

    wbar = mom(w)
    K = mom(lambda X: w(X) * X) / lam
    g0 = 0.5 * mom(lambda X: w(X) ** 2 * X) - K**2 * s2
    euX = mom(lambda X: c / (X + c) * X)
    beta = 4.0 / (3.0 * s2)

    def inner(p, q):  # t = -ln(p)/c, τ = -ln(q)/c: c² e^{-c(t+τ)} dt dτ = dp dq
        t, tau = -math.log(p) / c, -math.log(q) / c
        D = (beta + 2 * t) * (beta + 2 * tau) - beta**2 / 4
        return -0.75 * beta**3 / D**2

    euu = scipy.integrate.dblquad(lambda q, p: inner(p, q), 0.0, 1.0, 0.0, 1.0,
                                  epsabs=0.0, epsrel=1e-11)[0]
    g1 = 0.5 * (-s2 + euX + euu) + 0.5 * K**2 * s2
    return HeadingWeightStatistics(float(wbar), float(K), float(g0), float(g1), s2)


def _rate(name: str, tau: float, dt: float) -> float:
    """``κ = 1 − e^{−Δt/τ}``; ``τ = inf`` switches the channel off."""
    if _is_inf(tau):
        return 0.0
    return -math.expm1(-dt / positive(name, tau))


def _sos_ss(sos: np.ndarray):
    """State space of the SOS cascade as the kernel runs it (transposed direct form II)."""
    A = np.zeros((0, 0))
    B = np.zeros((0, 1))
    C = np.zeros((1, 0))
    D = np.ones((1, 1))
    for b0, b1, b2, _, a1, a2 in sos:
        As = np.array([[-a1, 1.0], [-a2, 0.0]])
        Bs = np.array([[b1 - a1 * b0], [b2 - a2 * b0]])
        n = A.shape[0]
        A = np.block([[A, np.zeros((n, 2))], [Bs @ C, As]])
        B = np.vstack([B, Bs @ D])
        C = np.hstack([b0 * C, [[1.0, 0.0]]])
        D = b0 * D
    return A, B[:, 0], C[0], float(D[0, 0])


@dataclass(frozen=True)
class _Setup:
    sos: np.ndarray
    dt: float
    M: int
    g: float
    kg: float
    ka: float
    ks: float
    Sg: float
    sa2: float       # σ_a² per IMU sample
    sv: float
    hw: HeadingWeightStatistics


def _setup(deck: DoubleDeckConfig, dtg, imu_rate_hz, gyro_psd, accel_psd, sigma_v,
           gravity) -> _Setup:
    if not isinstance(deck, DoubleDeckConfig):
        raise TypeError(f"deck must be a DoubleDeckConfig, got {type(deck).__name__}")
    dt = positive("dtg", dtg)
    f = positive("imu_rate_hz", imu_rate_hz)
    M = max(1, int(round(f * dt)))
    sos = np.asarray(discretize.compensation_sos(deck.filter, positive("T", deck.T), dt), float)
    sv = nonnegative("sigma_v", sigma_v)
    hw = heading_weight_statistics(sv, dt, deck.heading_accel)
    return _Setup(sos, dt, M, positive("gravity", gravity),
                  _rate("calibration_tau", deck.calibration_tau, dt),
                  _rate("accel_bias_tau", deck.accel_bias_tau, dt),
                  _rate("accel_mean_tau", deck.accel_mean_tau, dt),
                  nonnegative("gyro_psd", gyro_psd), nonnegative("accel_psd", accel_psd) * f,
                  sv, hw)


#: Driving sequences per fix: name, source.
_INPUTS = (("nu", "gnss_velocity"), ("eta", "accel"), ("s", "accel"), ("w", "gyro"),
           ("mu", "gyro"), ("u", "gnss_velocity"))


def _model(st: _Setup, heading: bool) -> dict:
    """The linearised loop per horizontal axis at the GNSS rate, in error coordinates.

    States (after the update at fix ``j``): ``z̃ = z_F + G_z g y`` (the SOS states
    relative to their steady value for the input ``g y``; ``G_z = (1 − A_F)⁻¹B_F``,
    ``C_F G_z + D_F = F(1) = 1``), ``e = ŷ − y``, ``ν_j``, ``η_j``; ``y`` when
    ``κ_g > 0`` (otherwise it feeds nothing); with ``heading``: ``x̃_s = x_s − g y``,
    ``b̂_h``, ``u_j`` (the MA(1) innovation of ``ε``).  With ``d = y_j − y_{j−1} =
    −κ_g(e + y) + w`` and ``x̃_AV = g(d/2 + μ) + a − n̄ + b̂``:

    ``z̃' = A_F z̃ − B_F x̃_AV + G_z g d``, ``e' = −(C_F z̃ − D_F x̃_AV)/g − d``,
    ``x̃_s' = (1 − κ_s)x̃_s + κ_s x̃_AV − g d``,
    ``b̂' = b̂ + κ_a(1 − κ_s)[w̄(x̃_s − g(d/2 + μ) − b̂ + n̄) − K a − ε]``.
    """
    AF, BF, CF, DF = _sos_ss(st.sos)
    nf = AF.shape[0]
    Gz = np.linalg.solve(np.eye(nf) - AF, BF)
    names = [f"z{i}" for i in range(nf)] + ["e", "nu", "eta"]
    if st.kg > 0:
        names.append("y")
    if heading:
        names += ["xs", "b", "u"]
    n = len(names)
    ix = {k: i for i, k in enumerate(names)}
    nin = len(_INPUTS)
    iw = {k: n + i for i, (k, _) in enumerate(_INPUTS)}

    def row():
        return np.zeros(n + nin)

    d = row()
    d[iw["w"]] = 1.0
    if st.kg > 0:
        d[ix["e"]] = d[ix["y"]] = -st.kg
    a = row()
    a[iw["nu"]], a[ix["nu"]] = 1.0 / st.dt, -1.0 / st.dt
    nbar = row()
    nbar[iw["s"]] = 1.0
    nbar[ix["eta"]] = nbar[iw["eta"]] = 0.5 / st.M
    half = 0.5 * st.g * d
    half[iw["mu"]] += st.g                       # g (d/2 + μ)
    xav = half + a - nbar
    if heading:
        xav[ix["b"]] += 1.0
    Phi = np.zeros((n, n + nin))
    zsl = slice(0, nf)
    Phi[zsl, zsl] = AF
    Phi[zsl] += -np.outer(BF, xav) + st.g * np.outer(Gz, d)
    er = -DF * xav                               # C_F z̃ − D_F x̃_AV
    er[zsl] += CF
    Phi[ix["e"]] = -er / st.g - d
    Phi[ix["nu"], iw["nu"]] = 1.0
    Phi[ix["eta"], iw["eta"]] = 1.0
    if st.kg > 0:
        Phi[ix["y"]] = d
        Phi[ix["y"], ix["y"]] += 1.0
    if heading:
        hw = st.hw
        Phi[ix["xs"]] = st.ks * xav - st.g * d
        Phi[ix["xs"], ix["xs"]] += 1.0 - st.ks
        r = -half + nbar
        r[ix["xs"]] += 1.0
        r[ix["b"]] -= 1.0
        sp_ = math.sqrt(max(hw.eps_var + 2 * hw.eps_lag1, 0.0))
        sm_ = math.sqrt(max(hw.eps_var - 2 * hw.eps_lag1, 0.0))
        eps = row()
        eps[iw["u"]], eps[ix["u"]] = 0.5 * (sp_ + sm_), 0.5 * (sp_ - sm_)
        Phi[ix["b"]] = st.ka * (1 - st.ks) * (hw.mean * r - hw.gain * a - eps)
        Phi[ix["b"], ix["b"]] += 1.0
        Phi[ix["u"], iw["u"]] = 1.0
    var = {"nu": st.sv**2, "eta": st.sa2, "s": st.sa2 * (st.M - 1) / st.M**2,
           "w": st.Sg * st.dt, "mu": st.Sg * st.dt / 12.0, "u": 1.0 if heading else 0.0}
    e = np.zeros(n)
    e[ix["e"]] = 1.0
    yhat = e.copy()                              # ŷ = e + y
    if st.kg > 0:
        yhat[ix["y"]] = 1.0
    sub = np.arange(st.M) / st.M * st.dt         # the IMU samples of the hold, s = i/f
    return {"A": Phi[:, :n], "B": Phi[:, n:], "var": np.array([var[k] for k, _ in _INPUTS]),
            "src": np.array([s for _, s in _INPUTS]), "e": e, "hold": st.kg / st.dt * yhat,
            "ix": ix, "s1": float(sub.mean()), "s2": float((sub**2).mean())}


def _hold(m: dict, P: np.ndarray, Sg: float) -> float:
    """Mean square over the IMU samples of a hold: ``E[(e_j + s (κ_g/Δt) ŷ_j − W(s))²]``."""
    e, h = m["e"], m["hold"]
    return float(e @ P @ e + 2 * m["s1"] * (e @ P @ h) + m["s2"] * (h @ P @ h) + Sg * m["s1"])


def _source_var(m: dict, source: str | None) -> np.ndarray:
    return m["var"] if source is None else np.where(m["src"] == source, m["var"], 0.0)


@dataclass(frozen=True)
class ClosedDeckTiltCovariance:
    """Steady-state tilt error of the closed double deck (``w = 0`` part), per horizontal axis.

    Attributes
    ----------
    variance : float
        Mean square (rad²) over the IMU samples (the estimate held between fixes).
    variance_at_fixes : float
        At the GNSS fixes (rad²).
    rms : float
        ``sqrt(variance)`` (rad) per axis; the inclination RMS is ``sqrt(2) rms``.
    gnss_velocity, accel, gyro : float
        Contributions to ``variance`` (rad²); they add up to it.
    autocorrelation : ndarray, shape (L,)
        Normalised autocorrelation of the tilt error at the fixes, lags ``0..L−1``
        (until it stays below ``1e-9``), e.g. for
        :func:`workbench.simulation.stats.n_eff_from_autocorrelation`.
    heading_weight : float
        ``w̄`` of the noise-driven heading weight (0 for ``heading_accel = inf``).
    tilt_variance_rate : float
        Asymptotic growth (rad²/s) of the per-axis tilt variance by the random walk of
        the horizontal accelerometer-bias estimate that ``w`` drives (0 when ``w ≡ 0``).
    accel_bias_diffusion : float
        Growth ((m/s²)²/s) of the variance of that estimate, per horizontal axis.
    dt : float
        GNSS period (s).
    """

    variance: float
    variance_at_fixes: float
    rms: float
    gnss_velocity: float
    accel: float
    gyro: float
    autocorrelation: np.ndarray
    heading_weight: float
    tilt_variance_rate: float
    accel_bias_diffusion: float
    dt: float


def closed_deck_tilt_covariance(dtg: float = 0.2, imu_rate_hz: float = 100.0, *,
                                gyro_psd: float, accel_psd: float, sigma_v: float,
                                gravity: float = G0, deck: DoubleDeckConfig = _DD,
                                ) -> ClosedDeckTiltCovariance:
    """Steady-state tilt error covariance of the closed double deck (module docstring).

    The loop with ``w = 0`` (stable) solves ``P = A P Aᵀ + B W Bᵀ``
    (:func:`scipy.linalg.solve_discrete_lyapunov`) per source; the hold adds
    ``2 s̄ e P h + s²̄ h P h + S_g s̄`` (``h = (κ_g/Δt) ŷ``, ``s`` the IMU sample times
    after the fix).  With a finite ``heading_accel`` the full loop has one marginal
    mode (``b̂_h``, eigenvalue 1, right/left eigenvectors ``r``, ``l``, ``lr = 1``);
    its projection ``l x`` is an exact random walk of increment variance
    ``q = l B W Bᵀ lᵀ``, so the tilt variance grows at ``(e r)² q/Δt`` (reported as 0
    when the full loop has no eigenvalue within 1e-9 of 1, e.g. with
    ``accel_bias_tau = inf``).

    Parameters
    ----------
    dtg : float
        GNSS period ``Δt`` (s).
    imu_rate_hz : float
        IMU rate (Hz); an interval holds ``M = round(f Δt)`` IMU steps.
    gyro_psd : float
        Gyro white-noise PSD ``S_g`` (rad²/s; ``σ_g²/f_imu`` for a discrete σ_g).
    accel_psd : float
        Accelerometer white-noise PSD ``S_a`` ((m/s²)²/s; ``σ_a²/f_imu``).
    sigma_v : float
        GNSS velocity noise per fix and axis (m/s), white.
    gravity : float
        ``g`` (m/s²).
    deck : DoubleDeckConfig
        The deck's settings, as
        :func:`~workbench.estimators.double_deck.engine.estimate_double_deck` takes them
        (:data:`~workbench.models.double_deck.CLOSED_DECK` by default): the compensation
        filter ``F(p)`` and its time constant ``T`` (s); the time constants (s) of the
        gyro-bias channel ``calibration_tau``, the accelerometer-bias channel
        ``accel_bias_tau`` and its slow mean ``accel_mean_tau`` (``inf`` switches a
        channel off); ``heading_accel``, ``a_0`` (m/s²) of the heading weight (``inf``:
        ``w ≡ 0``), e.g. ``CLOSED_DECK.with_(heading_accel=math.inf)``.  The heading
        gain and the stale-heading hold are not in the model.

    Returns
    -------
    ClosedDeckTiltCovariance

    Raises
    ------
    ValueError
        Non-positive periods, rates or time constants, negative noise, an unstable loop.
    """
    st = _setup(deck, dtg, imu_rate_hz, gyro_psd, accel_psd, sigma_v, gravity)
    m = _model(st, heading=False)
    A, B = m["A"], m["B"]
    if np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
        raise ValueError(f"the loop of {deck.filter!r} at T={deck.T!r} s, dtg={dtg!r} s is "
                         f"not stable")
    parts, fix = {}, 0.0
    Ptot = np.zeros_like(A)
    for s in SOURCES:
        P = scipy.linalg.solve_discrete_lyapunov(A, B @ np.diag(_source_var(m, s)) @ B.T)
        parts[s] = _hold(m, P, st.Sg if s == "gyro" else 0.0)
        fix += float(m["e"] @ P @ m["e"])
        Ptot += P
    e = m["e"]
    rho = [1.0]
    v0 = float(e @ Ptot @ e)
    x = Ptot @ e
    if v0 > 0:
        for _ in range(100000):
            x = A @ x
            rho.append(float(e @ x) / v0)
            if len(rho) > 10 and np.all(np.abs(rho[-10:]) < 1e-9):
                break
    rate = diffusion = 0.0
    if st.hw.mean > 0:
        mf = _model(st, heading=True)
        lam, L, R = scipy.linalg.eig(mf["A"], left=True, right=True)
        k = int(np.argmin(np.abs(lam - 1.0)))
        if abs(lam[k] - 1.0) < 1e-9:
            r, l_ = R[:, k].real, L[:, k].real
            r = r / (l_ @ r)
            q = float(l_ @ mf["B"] @ np.diag(mf["var"]) @ mf["B"].T @ l_)
            rate = float((mf["e"] @ r) ** 2 * q / st.dt)
            diffusion = float(r[mf["ix"]["b"]] ** 2 * q / st.dt)
    var = float(sum(parts.values()))
    return ClosedDeckTiltCovariance(var, fix, math.sqrt(var), parts["gnss_velocity"],
                                    parts["accel"], parts["gyro"], np.array(rho),
                                    st.hw.mean, rate, diffusion, st.dt)



def _freq_response(sos: np.ndarray, w: np.ndarray) -> np.ndarray:
    q = np.exp(-1j * w)
    F = np.ones_like(q)
    for b0, b1, b2, a0, a1, a2 in sos:
        F = F * (b0 + b1 * q + b2 * q**2) / (a0 + a1 * q + a2 * q**2)
    return F


def closed_deck_tilt_variance_frequency(dtg: float = 0.2, imu_rate_hz: float = 100.0, *,
                                        gyro_psd: float, accel_psd: float, sigma_v: float,
                                        gravity: float = G0, deck: DoubleDeckConfig = _DD,
                                        ) -> dict[str, float]:
    """The ``w = 0`` tilt variance per source from the transfer functions on the unit circle.

    .. math::

        σ^2 = \\frac1π\\int_0^π \\Big[\\,\\overline{|G_v + c\\,s\\,Ĝ_v|^2}\\,γ_v(ω)
              + \\overline{|G_w + c\\,s\\,Ĝ_w|^2}\\,S_gΔt\\Big]dω + S_g\\bar s

    (``= 2∫_0^{f_N} |G|² S df`` with ``S = Δt γ``), ``z = e^{iω}``, ``G_v =
    F(1 − z⁻¹ + κ_g z⁻¹)/Δ``, ``G_w = −(1 − FH)/Δ`` (to the tilt error at the fix),
    ``Ĝ_v = F(1 − z⁻¹)/Δ``, ``Ĝ_w = FH/Δ`` (to ``ŷ``), ``c = κ_g/Δt``, the bar the mean
    over the IMU samples ``s`` of the hold.  AV noise spectra (per fix, rad²):
    ``γ_ν = σ_v²|1 − z⁻¹|²/(g²Δt²)``, ``γ_n = σ_a²[(M − 1) + |1 + z⁻¹|²/4]/(g²M²)``,
    ``γ_μ = S_gΔt/12``.  Integrated by Gauss–Legendre quadrature on logarithmic
    sub-intervals of ``(0, π]``.

    Parameters
    ----------
    dtg : float
        GNSS period ``Δt`` (s).
    imu_rate_hz : float
        IMU rate (Hz); an interval holds ``M = round(f Δt)`` IMU steps.
    gyro_psd : float
        Gyro white-noise PSD ``S_g`` (rad²/s; ``σ_g²/f_imu`` for a discrete σ_g).
    accel_psd : float
        Accelerometer white-noise PSD ``S_a`` ((m/s²)²/s; ``σ_a²/f_imu``).
    sigma_v : float
        GNSS velocity noise per fix and axis (m/s), white.
    gravity : float
        ``g`` (m/s²).
    deck : DoubleDeckConfig
        The deck's settings (:data:`~workbench.models.double_deck.CLOSED_DECK` by default);
        this ``w = 0`` form reads its filter ``F(p)``, ``T`` (s) and the gyro-bias
        channel's ``calibration_tau`` (s, ``inf``: off).

    Returns
    -------
    dict
        ``gnss_velocity``, ``accel``, ``gyro`` (rad², hold-averaged as
        :attr:`ClosedDeckTiltCovariance.variance`), ``variance`` (their sum) and
        ``variance_at_fixes``.
    """
    st = _setup(deck.with_(accel_bias_tau=_DD.accel_bias_tau, accel_mean_tau=_DD.accel_mean_tau,
                           heading_accel=math.inf),
                dtg, imu_rate_hz, gyro_psd, accel_psd, sigma_v, gravity)
    g, M, dt, kg = st.g, st.M, st.dt, st.kg
    sub = np.arange(M) / M * dt
    s1, s2 = float(sub.mean()), float((sub**2).mean())
    c = kg / dt

    def tf(w):
        q = np.exp(-1j * w)
        F = _freq_response(st.sos, w)
        H = 0.5 * (1 + q)
        D = 1 - q + kg * q * F * H
        return q, (F * (1 - q + kg * q) / D, -(1 - F * H) / D, F * (1 - q) / D, F * H / D)

    def held(G, Gh):
        return np.abs(G) ** 2 + 2 * s1 * c * np.real(G * np.conj(Gh)) + s2 * c**2 * np.abs(Gh) ** 2

    def spectra(w):
        q, (Gv, Gw, Ghv, Ghw) = tf(w)
        gv = st.sv**2 * np.abs(1 - q) ** 2 / (g * dt) ** 2
        gn = st.sa2 * ((M - 1) + 0.25 * np.abs(1 + q) ** 2) / (g * M) ** 2
        gmu = st.Sg * dt / 12.0
        gw = st.Sg * dt
        hv = held(Gv, Ghv)
        av = np.abs(Gv) ** 2
        return {"gnss_velocity": (hv * gv, av * gv), "accel": (hv * gn, av * gn),
                "gyro": (hv * gmu + held(Gw, Ghw) * gw, av * gmu + np.abs(Gw) ** 2 * gw)}

    # Gauss-Legendre (64 nodes) on 72 logarithmic sub-intervals from 1e-9 to π, plus
    # [0, 1e-9]: the integrand is smooth on each, its features (1/τ_g, Δt/T) resolved
    edges = np.concatenate([[0.0], math.pi * np.logspace(-9, 0, 73)])
    x, wq = np.polynomial.legendre.leggauss(64)
    lo, hi = edges[:-1, None], edges[1:, None]
    nodes = (0.5 * (hi - lo) * x + 0.5 * (hi + lo)).ravel()
    weights = (0.5 * (hi - lo) * wq).ravel()
    sp_ = spectra(nodes)
    out = {}
    fix = 0.0
    for s in SOURCES:
        out[s] = float(weights @ sp_[s][0]) / math.pi + (st.Sg * s1 if s == "gyro" else 0.0)
        fix += float(weights @ sp_[s][1]) / math.pi
    out["variance"] = sum(out[s] for s in SOURCES)
    out["variance_at_fixes"] = fix
    return out


@dataclass(frozen=True)
class ClosedDeckTiltHistory:
    """Tilt error mean square from the true start, per horizontal axis, heading weight included.

    Attributes
    ----------
    time : ndarray, shape (m,)
        Fix times ``jΔt``, ``j = 1..m`` (s), the start at 0.
    variance : ndarray, shape (m,)
        Mean square (rad²) over the IMU samples from fix ``j`` to the next.
    variance_at_fixes : ndarray, shape (m,)
        At the fixes (rad²).
    accel_bias_variance : ndarray, shape (m,)
        Variance ((m/s²)²) of the horizontal accelerometer-bias estimate (true: 0).
    """

    time: np.ndarray
    variance: np.ndarray
    variance_at_fixes: np.ndarray
    accel_bias_variance: np.ndarray


def closed_deck_tilt_history(duration: float, dtg: float = 0.2, imu_rate_hz: float = 100.0, *,
                             gyro_psd: float, accel_psd: float, sigma_v: float,
                             gravity: float = G0,
                             deck: DoubleDeckConfig = _DD) -> ClosedDeckTiltHistory:
    """Mean-square tilt error at every fix of a straight flight started from the truth.

    The full linearised loop (with the statistically linearised heading weight and the
    horizontal accelerometer-bias channel, module docstring) from its true initial state
    (estimator errors 0; the stored ``ν_0``, ``η_0``, ``u_0`` at their variances) by
    the exact recursion ``P_j = A P_{j−1} Aᵀ + B W Bᵀ``; no steady state is needed, so the
    random walk of ``b̂_h`` is covered.

    Parameters
    ----------
    duration : float
        Flight time (s); ``floor(duration/Δt)`` fixes after the start.
    dtg : float
        GNSS period ``Δt`` (s).
    imu_rate_hz : float
        IMU rate (Hz); an interval holds ``M = round(f Δt)`` IMU steps.
    gyro_psd : float
        Gyro white-noise PSD ``S_g`` (rad²/s; ``σ_g²/f_imu`` for a discrete σ_g).
    accel_psd : float
        Accelerometer white-noise PSD ``S_a`` ((m/s²)²/s; ``σ_a²/f_imu``).
    sigma_v : float
        GNSS velocity noise per fix and axis (m/s), white.
    gravity : float
        ``g`` (m/s²).
    deck : DoubleDeckConfig
        The deck's settings, as
        :func:`~workbench.estimators.double_deck.engine.estimate_double_deck` takes them
        (:data:`~workbench.models.double_deck.CLOSED_DECK` by default): the compensation
        filter ``F(p)`` and its time constant ``T`` (s); the time constants (s) of the
        gyro-bias channel ``calibration_tau``, the accelerometer-bias channel
        ``accel_bias_tau`` and its slow mean ``accel_mean_tau`` (``inf`` switches a
        channel off); ``heading_accel``, ``a_0`` (m/s²) of the heading weight (``inf``:
        ``w ≡ 0``), e.g. ``CLOSED_DECK.with_(heading_accel=math.inf)``.  The heading
        gain and the stale-heading hold are not in the model.

    Returns
    -------
    ClosedDeckTiltHistory
    """
    st = _setup(deck, dtg, imu_rate_hz, gyro_psd, accel_psd, sigma_v, gravity)
    nsteps = int(positive("duration", duration) // st.dt)
    if nsteps < 1:
        raise ValueError(f"duration {duration!r} s is shorter than one GNSS period {st.dt} s")
    m = _model(st, heading=True)
    A, B, ix, e = m["A"], m["B"], m["ix"], m["e"]
    Q = B @ np.diag(m["var"]) @ B.T
    P = np.zeros_like(A)
    for k, v in (("nu", m["var"][0]), ("eta", m["var"][1]), ("u", m["var"][5])):
        P[ix[k], ix[k]] = v
    var, fix, bv = (np.empty(nsteps) for _ in range(3))
    for j in range(nsteps):
        P = A @ P @ A.T + Q
        var[j] = _hold(m, P, st.Sg)
        fix[j] = e @ P @ e
        bv[j] = P[ix["b"], ix["b"]]
    return ClosedDeckTiltHistory(st.dt * np.arange(1, nsteps + 1), var, fix, bv)
