"""The level-1 error predicted over the whole mission: mean along the truth plus covariance.

For one tilt axis the estimator's error obeys, linearised, a discrete linear
time-varying system — the recursion of :mod:`workbench.estimators.level1` as it
runs (Tustin integrator chain ``Σ k_j/p^j`` and ``C0_d`` of
:func:`workbench.models.discretize.correction`, trapezoid GV and correction
integration, the calibration ``b̂_k = b̂_{k-1} − (Δt/τ) ū_k``, the states held
while the AV is cut in a turn, the rollback at a turn onset, the calibration
hold-off) — with the state

``x = [e, b̂, u, u_I, e_prev, I_1..I_m, z0_1..z0_{L-1}, d_g, b_g0, n_g(k-1), d_a, b_a0]``

(``e`` the tilt error, rad; ``d_g`` the gyro drift, ``b_g0`` the turn-on gyro bias,
``n_g(k-1)`` the previous gyro white sample, rad/s; ``d_a``, ``b_a0`` the
accelerometer drift and turn-on bias over g, rad).  Per sample ``k``

``x_k = Φ_{s_k} x_{k-1} + Γ_{s_k} w_k``,  ``w_k = [n_g, w_g, n_a, w_a, a_k]``

with the mode ``s_k`` (connected and calibrating / connected, calibration held /
AV cut) switched exactly as the engine switches it (its own turn flags of the
error-free run), white per-sample noises of the simulated IMU (gyro
``σ = N_g √f``, i.e. ``S_g = N_g²``; accelerometer ``σ = N_a √f`` over ``g``;
Gauss–Markov drives ``σ²(1 − φ²)``), and ``a_k`` the deterministic
accelerometer-vertical disturbance along the truth (horizontal specific force
over g: coordinated turns, accelerations, turbulence).

* Covariance: ``P_k = Φ_{s_k} P_{k-1} Φ_{s_k}ᵀ + Γ_{s_k} W Γ_{s_k}ᵀ`` from the
  covariance of the initial state (the estimate starts on the first AV sample).
  At a turn onset with a rollback of ``M`` samples, ``P`` restarts from
  ``P_{k-1-M}`` propagated by ``M`` cut steps — exact, since the rolled-back
  state is that state propagated on the same gyro noise.
* Mean: the deterministic error ``m_k``.  By default the engine's own recursion on
  error-free sensors along the truth (:func:`workbench.simulation.sensors.ImuParams.ideal`),
  which keeps the three-dimensional kinematics of the turns (``mean="engine"``);
  ``mean="linear"`` drives the linear system above with ``a_k`` instead (exact
  only while the errors stay small and the axes decoupled: on the default mission
  it misses the pitch transient a slow loop such as ``kf2`` carries out of the
  banked turns, where the yaw rate acts on a wrong vertical, by an order of magnitude).
* Scale factors (per-run constants, ``N(0, σ_s²)`` per axis of each triad): their
  variance is added from the engine's own first-order sensitivity (:func:`ideal_run`).
* Per-run constants: the turn-on gyro and accelerometer biases (states ``b_g0``,
  ``b_a0``, in ``P_k`` from their initial variances) and the scale factors are one
  draw per run.  The variance they add, ``P_k`` propagated from their initial
  covariance alone with no drive (the system is linear, the parts independent) plus
  the scale-factor variance, is kept apart (``const_roll``, ``const_pitch``): a
  Monte Carlo of R runs holds only R samples of it, which bounds its effective
  number of independent samples (:meth:`MissionPrediction.constant_share`).

The predicted mean square over the samples scored is
``mean_k (m_k² + P_k[0, 0])``.  Not modelled: the acceleration/angle gates and the
open-loop (no GV correction) form (:func:`not_predicted_reason`; the caller
reports them as not predicted).  The per-axis covariance ignores the rotation of
the tilt error relative to the body while the heading turns, so inside turns
(and the seconds after them) it over-states σ of the calibrated scheme (gyro and
bias-estimate errors integrated on a turning heading partly cancel); on straight
flight it is exact to first order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from workbench.estimators import level1 as l1
from workbench.simulation.sensors import GRAVITY, ImuParams, SensorErrors

__all__ = ["MissionPrediction", "predict_level1", "predict_av", "ideal_run", "mode_sequence",
           "step_matrices", "constant_initial_covariance", "not_predicted_reason", "band_figure"]

#: Modes of one step: AV connected and the calibration updated / connected, held / AV cut.
CONNECTED_UPDATE, CONNECTED, CUT = 0, 1, 2


@dataclass(frozen=True)
class MissionPrediction:
    """Predicted mean and variance of one estimator's roll and pitch error (rad, rad²).

    Attributes
    ----------
    mean_roll, mean_pitch : ndarray, shape (n,)
        Deterministic error ``m_k`` (rad).
    var_roll, var_pitch : ndarray, shape (n,)
        Error variance ``P_k`` (rad²).
    mean_source : str
        ``"engine"`` or ``"linear"`` (module docstring).
    """

    mean_roll: np.ndarray
    mean_pitch: np.ndarray
    var_roll: np.ndarray
    var_pitch: np.ndarray
    mean_source: str
    scale_roll: np.ndarray | None = None
    scale_pitch: np.ndarray | None = None
    const_roll: np.ndarray | None = None
    const_pitch: np.ndarray | None = None

    def constant_share(self, mask: np.ndarray) -> tuple[float, float]:
        """Share of the predicted mean square (roll, pitch) over ``mask`` due to the
        per-run constants (turn-on biases and scale factors, ``const_*``; the scale
        factors alone when ``const_*`` is not given): one sample per run, it bounds the
        Monte Carlo N_eff by ``R/c²``."""
        m = np.asarray(mask, bool)
        out = []
        for mean, var, sc in ((self.mean_roll, self.var_roll,
                               self.scale_roll if self.const_roll is None else self.const_roll),
                              (self.mean_pitch, self.var_pitch,
                               self.scale_pitch if self.const_pitch is None
                               else self.const_pitch)):
            ms = np.mean(mean[m] ** 2 + var[m])
            out.append(0.0 if sc is None or ms <= 0 else float(np.mean(sc[m]) / ms))
        return out[0], out[1]

    def rms(self, mask: np.ndarray) -> tuple[float, float]:
        """Predicted RMS (rad) of roll and pitch over the samples ``mask``:
        ``√ mean_k∈mask (m_k² + P_k)``."""
        m = np.asarray(mask, bool)
        return (float(np.sqrt(np.mean(self.mean_roll[m] ** 2 + self.var_roll[m]))),
                float(np.sqrt(np.mean(self.mean_pitch[m] ** 2 + self.var_pitch[m]))))


def not_predicted_reason(cfg: l1.Level1Config) -> str | None:
    """Why a configuration is outside the linear mission model, or None."""
    if not cfg.gv_correction:
        return "open-loop form (no GV correction) not modelled"
    if cfg.accel_gate is not None or cfg.angle_gate is not None:
        return "acceleration/angle gates switch on the noisy signal: not modelled"
    return None


# --------------------------------------------------------------------------- the linear step

def _layout(p: l1.Level1Params) -> dict:
    m, L = p.k.size, p.cb.size
    idx = {"e": 0, "b": 1, "u": 2, "uI": 3, "ep": 4}
    i = 5
    idx["I"] = list(range(i, i + m))
    i += m
    idx["z0"] = list(range(i, i + L - 1))
    i += L - 1
    for name in ("gd", "g0", "np", "ad", "a0"):
        idx[name] = i
        i += 1
    idx["dim"] = i
    return idx


#: Inputs of one step: gyro white, gyro drift drive, accelerometer white (rad), its drift
#: drive (rad), deterministic AV disturbance (rad).
INPUTS = ("n_g", "w_g", "n_a", "w_a", "a_det")


def _step(p: l1.Level1Params, ix: dict, phi_g: float, phi_a: float, x: np.ndarray,
          w: np.ndarray, mode: int) -> np.ndarray:
    """One linearised engine step on columns ``x`` (dim, c) and inputs ``w`` (5, c)."""
    h, dt = 0.5 * p.dt, p.dt
    y = x.copy()
    gd = phi_g * x[ix["gd"]] + w[1]
    eps = 0.5 * (x[ix["gd"]] + gd) + x[ix["g0"]] + 0.5 * (x[ix["np"]] + w[0])
    ad = phi_a * x[ix["ad"]] + w[3]
    av = w[4] + ad + x[ix["a0"]] + w[2]
    y[ix["gd"]], y[ix["np"]], y[ix["ad"]] = gd, w[0], ad
    wc = eps - x[ix["b"]]
    e, u = x[ix["e"]], x[ix["u"]]
    if mode == CUT:
        ud = 0.0 * u if p.gyros_only else x[ix["uI"]]
        y[ix["e"]] = e + dt * wc + dt * ud
        y[ix["u"]] = ud
        return y
    e_minus = e + dt * wc + h * u
    em = av - e_minus
    chain = [x[i] for i in ix["I"]]
    z0 = [x[i] for i in ix["z0"]]
    ep = x[ix["ep"]]
    # free response of C_d (zero input), then the loop solved for the error fed to C
    s = z0[0] if z0 else 0.0 * e
    xp, xn = ep, 0.0 * e
    for j, kj in enumerate(p.k):
        Ij = chain[j] + h * (xp + xn)
        s = s + kj * Ij
        xp, xn = chain[j], Ij
    ee = (em - h * s) / (1.0 + p.c0 * h)
    # chain step with input ee
    uI = 0.0 * e
    xp, xn = ep, ee
    for j, kj in enumerate(p.k):
        new = chain[j] + h * (xp + xn)
        uI = uI + kj * new
        y[ix["I"][j]] = new
        xp, xn = chain[j], new
    # C0_d (DF2T)
    b, a = p.cb, p.ca
    out = b[0] * ee + (z0[0] if z0 else 0.0)
    for i in range(len(z0)):
        y[ix["z0"][i]] = b[i + 1] * ee - a[i + 1] * out + (z0[i + 1] if i + 1 < len(z0) else 0.0)
    u_new = uI + out
    y[ix["e"]] = e_minus + h * u_new
    y[ix["ep"]], y[ix["uI"]], y[ix["u"]] = ee, uI, u_new
    if p.calibration and mode == CONNECTED_UPDATE:
        y[ix["b"]] = x[ix["b"]] - p.kcal * 0.5 * (u + u_new)
    return y


def _drift(e: SensorErrors, axis: int, dt: float) -> tuple[float, float, float]:
    """(φ, drive variance, initial variance) of one axis' drift per sample."""
    sig = float(np.broadcast_to(np.asarray(e.drift_sigma, float), (3,))[axis])
    if e.drift_model == "gauss_markov" and sig > 0 and np.isfinite(e.drift_tau):
        phi = float(np.exp(-dt / e.drift_tau))
        return phi, sig**2 * (1 - phi**2), sig**2
    if e.drift_model == "random_walk":
        K = float(e.rw_density[axis])
        return 1.0, K**2 * dt, 0.0
    return 1.0, 0.0, 0.0


def _axis(v, axis: int) -> float:
    return float(np.broadcast_to(np.asarray(v, float), (3,))[axis])


def step_matrices(p: l1.Level1Params, imu: ImuParams, gyro_axis: int, accel_axis: int):
    """``Φ`` (3, dim, dim), ``Γ`` (3, dim, 5) per mode, the input variances (5,) and
    the initial covariance (dim, dim) of one tilt axis (module docstring).

    ``gyro_axis``/``accel_axis``: the body axes whose gyro and accelerometer errors
    drive this tilt axis (roll: gyro x, accelerometer y; pitch: gyro y, accelerometer x).
    """
    ix = _layout(p)
    dim = ix["dim"]
    f = 1.0 / p.dt
    phi_g, qg, pg = _drift(imu.gyro, gyro_axis, p.dt)
    phi_a, qa, pa = _drift(imu.accel, accel_axis, p.dt)
    sg = _axis(imu.gyro.noise_density, gyro_axis) ** 2 * f
    sa = _axis(imu.accel.noise_density, accel_axis) ** 2 * f / GRAVITY**2
    g0 = _axis(imu.gyro.turn_on_sigma, gyro_axis) ** 2
    a0 = _axis(imu.accel.turn_on_sigma, accel_axis) ** 2 / GRAVITY**2
    W = np.array([sg, qg, sa, qa / GRAVITY**2, 0.0])
    Phi = np.empty((3, dim, dim))
    Gam = np.empty((3, dim, len(INPUTS)))
    for mode in (CONNECTED_UPDATE, CONNECTED, CUT):
        Phi[mode] = _step(p, ix, phi_g, phi_a, np.eye(dim), np.zeros((5, dim)), mode)
        Gam[mode] = _step(p, ix, phi_g, phi_a, np.zeros((dim, 5)), np.eye(5), mode)
    P0 = np.zeros((dim, dim))
    for name, v in (("gd", pg), ("g0", g0), ("np", sg), ("ad", pa / GRAVITY**2), ("a0", a0)):
        P0[ix[name], ix[name]] = v
    # the estimate starts on the first AV sample: e_0 = d_a + b_a0 + n_a(0)
    P0[0, 0] = pa / GRAVITY**2 + a0 + sa
    P0[0, ix["ad"]] = P0[ix["ad"], 0] = pa / GRAVITY**2
    P0[0, ix["a0"]] = P0[ix["a0"], 0] = a0
    return Phi, Gam, W, P0


def constant_initial_covariance(p: l1.Level1Params, imu: ImuParams, gyro_axis: int,
                                accel_axis: int) -> np.ndarray:
    """The part of :func:`step_matrices`' initial covariance due to the turn-on biases.

    ``b_g0`` (rad²/s²) and ``b_a0`` over g (rad²), with ``e_0 ∋ b_a0``: propagated with
    no drive it is the variance the per-run turn-on biases add at every sample.
    """
    ix = _layout(p)
    g0 = _axis(imu.gyro.turn_on_sigma, gyro_axis) ** 2
    a0 = _axis(imu.accel.turn_on_sigma, accel_axis) ** 2 / GRAVITY**2
    P0 = np.zeros((ix["dim"], ix["dim"]))
    P0[ix["g0"], ix["g0"]] = g0
    P0[ix["a0"], ix["a0"]] = P0[0, 0] = P0[0, ix["a0"]] = P0[ix["a0"], 0] = a0
    return P0


def mode_sequence(p: l1.Level1Params, turning: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mode per sample and rollback length at each turn onset, from the turn flags.

    The engine's bookkeeping (``docs/level1.md``): the AV is cut while turning; the
    calibration updates after ``N_h`` consecutive connected samples (counter
    starting at ``N_h``); at an onset ``M = min(N_r, c_{k-1})`` with ``c`` the
    consecutive connected samples.  Returns ``(mode (n,) int64, back (n,) int64)``.
    """
    s = np.asarray(turning, bool)
    n = s.size
    mode = np.full(n, CONNECTED, dtype=np.int64)
    back = np.zeros(n, dtype=np.int64)
    trusted, streak = p.holdoff, 0
    for k in range(1, n):
        on = not s[k]
        trusted = trusted + 1 if on else 0
        if p.turn and p.rollback > 0 and s[k] and not s[k - 1] and streak > 0:
            back[k] = min(p.rollback, streak)
        mode[k] = (CONNECTED_UPDATE if (p.calibration and trusted > p.holdoff) else CONNECTED) \
            if on else CUT
        streak = streak + 1 if on else 0
    return mode, back


@numba.njit(cache=True)
def _lyapunov(Phi, Q, mode, back, P0, ring_size):  # pragma: no cover - compiled
    n = mode.size
    var = np.empty(n)
    P = P0.copy()
    d = P0.shape[0]
    ring = np.empty((ring_size, d, d))
    ring[0] = P
    var[0] = P[0, 0]
    for k in range(1, n):
        M = back[k]
        if M > 0:
            P = ring[(k - 1 - M) % ring_size].copy()
            for _ in range(M):
                P = Phi[CUT] @ P @ Phi[CUT].T + Q[CUT]
        s = mode[k]
        P = Phi[s] @ P @ Phi[s].T + Q[s]
        P = 0.5 * (P + P.T)
        ring[k % ring_size] = P
        var[k] = P[0, 0]
    return var


@numba.njit(cache=True)
def _linear_mean(Phi, Gam, mode, back, x0, a, ring_size):  # pragma: no cover - compiled
    n = mode.size
    out = np.empty(n)
    x = x0.copy()
    ring = np.empty((ring_size, x0.size))
    ring[0] = x
    out[0] = x[0]
    for k in range(1, n):
        M = back[k]
        if M > 0:
            x = ring[(k - 1 - M) % ring_size].copy()
            for j in range(k - M, k):
                x = Phi[CUT] @ x + Gam[CUT][:, 4] * a[j]
        s = mode[k]
        x = Phi[s] @ x + Gam[s][:, 4] * a[k]
        ring[k % ring_size] = x
        out[k] = x[0]
    return out


def _av_disturbance(truth) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch error (rad) of the error-free AV along the truth."""
    d = l1.down_from_specific_force(truth.specific_force)
    r, q = l1.roll_pitch(d)
    from workbench.core.geometry import wrap_angle

    return wrap_angle(r - truth.attitude[:, 0]), wrap_angle(q - truth.attitude[:, 1])


def predict_level1(truth, cfg: l1.Level1Config, imu: ImuParams, *, mean: str = "engine",
                   ) -> MissionPrediction:
    """Predicted roll and pitch error of a level-1 estimator over the whole flight.

    Parameters
    ----------
    truth : FlightTruth
        The flight (:mod:`workbench.simulation.flight`), sampled at the IMU rate.
    cfg : Level1Config
        The estimator (GV-correction loop form, no gates: see
        :func:`not_predicted_reason`).
    imu : ImuParams
        The IMU's error statistics (white noise, drifts, turn-on biases).
    mean : {"engine", "linear"}
        Source of the deterministic error (module docstring).

    Returns
    -------
    MissionPrediction
    """
    reason = not_predicted_reason(cfg)
    if reason is not None:
        raise ValueError(f"{reason}")
    if mean not in ("engine", "linear"):
        raise ValueError(f"mean must be 'engine' or 'linear', got {mean!r}")
    cfg = cfg.validated()
    ideal_errors, turning, scale_var = ideal_run(truth, cfg, imu)
    p = l1.compile_params(cfg, 1.0 / truth.rate_hz)
    mode, back = mode_sequence(p, turning)
    ring = p.rollback + 1
    adet = _av_disturbance(truth) if mean == "linear" else None
    means, vars_, consts = [], [], []
    for ax, (gax, aax) in enumerate(((0, 1), (1, 0))):
        Phi, Gam, W, P0 = step_matrices(p, imu, gax, aax)
        Q = np.einsum("mik,k,mjk->mij", Gam, W, Gam)
        vars_.append(_lyapunov(Phi, Q, mode, back, P0, ring) + scale_var[ax])
        consts.append(_lyapunov(Phi, np.zeros_like(Q), mode, back,
                                constant_initial_covariance(p, imu, gax, aax), ring)
                      + scale_var[ax])
        if mean == "linear":
            x0 = np.zeros(P0.shape[0])
            x0[0] = adet[ax][0]
            means.append(_linear_mean(Phi, Gam, mode, back, x0,
                                      np.ascontiguousarray(adet[ax]), ring))
        else:
            means.append(np.asarray(ideal_errors[ax], float))
    return MissionPrediction(means[0], means[1], vars_[0], vars_[1], mean,
                             scale_var[0], scale_var[1], consts[0], consts[1])


def predict_av(truth, imu: ImuParams) -> MissionPrediction:
    """The accelerometer vertical alone along the flight: mean = its error on the
    error-free specific force, variance = white noise, drift and turn-on bias over g²
    plus the scale factors' first-order effect (central differences at ``±σ_s``)."""
    from workbench.core.geometry import wrap_angle

    f = truth.specific_force
    mr, mp = _av_disturbance(truth)
    var, const = [], []
    for aax in (1, 0):
        _, _, pa = _drift(imu.accel, aax, 1.0 / truth.rate_hz)
        white = _axis(imu.accel.noise_density, aax) ** 2 * truth.rate_hz
        c = _axis(imu.accel.turn_on_sigma, aax) ** 2 / GRAVITY**2
        var.append(np.full(truth.n, (white + pa) / GRAVITY**2 + c))
        const.append(np.full(truth.n, c))
    sc = [np.zeros(truth.n), np.zeros(truth.n)]
    sig = np.broadcast_to(np.asarray(imu.accel.scale_factor_sigma, float), (3,))
    for i in np.flatnonzero(sig > 0):
        tilt = []
        for sgn in (1.0, -1.0):
            scale = np.ones(3)
            scale[i] += sgn * sig[i]
            tilt.append(l1.roll_pitch(l1.down_from_specific_force(f * scale)))
        for ax in (0, 1):
            sc[ax] += (0.5 * wrap_angle(tilt[0][ax] - tilt[1][ax])) ** 2
    return MissionPrediction(mr, mp, var[0] + sc[0], var[1] + sc[1], "engine", sc[0], sc[1],
                             const[0] + sc[0], const[1] + sc[1])


def ideal_run(truth, cfg: l1.Level1Config, imu: ImuParams | None = None):
    """The engine on error-free sensors along the truth.

    Returns ``((roll err, pitch err), turn flags, (scale var roll, scale var pitch))``:
    errors (rad, (n,)) and flags of the error-free run and the variance (rad², (n,))
    added by the per-run scale-factor errors of ``imu`` (zeros without ``imu``), from
    the engine's own sensitivity: central differences at ``±σ_s`` of each of the six
    scale factors, ``Var_k = Σ_i ((e_k(+σ_i) − e_k(−σ_i))/2)²`` (first order, with the
    three-dimensional kinematics of the turns).
    """
    from workbench.core.geometry import wrap_angle

    w, f = truth.body_rate, truth.specific_force
    gyro, accel = [w], [f]
    if imu is not None:
        for tri, base in ((imu.gyro, 0), (imu.accel, 1)):
            sig = np.broadcast_to(np.asarray(tri.scale_factor_sigma, float), (3,))
            for i in range(3):
                if sig[i] <= 0:
                    continue
                for sgn in (1.0, -1.0):
                    scale = np.ones(3)
                    scale[i] += sgn * sig[i]
                    gyro.append(w * scale if base == 0 else w)
                    accel.append(f * scale if base == 1 else f)
    res = l1.estimate(truth.time, np.stack(gyro), np.stack(accel), cfg, diagnostics=False)
    r, q = l1.roll_pitch(res.down)
    er = wrap_angle(r - truth.attitude[:, 0])
    ep = wrap_angle(q - truth.attitude[:, 1])
    var = [np.sum((0.5 * (e[1::2] - e[2::2])) ** 2, axis=0) for e in (er, ep)]
    # a perturbed run that detects a turn a few samples earlier or later jumps back
    # (rollback) at another sample: a difference of the jump, not a sensitivity; those
    # samples take the value interpolated from their neighbours
    odd = np.any(res.turning[1:] != res.turning[0], axis=0)
    if np.any(odd) and not np.all(odd):
        k = np.arange(truth.n)
        var = [np.interp(k, k[~odd], v[~odd]) for v in var]
    return (er[0], ep[0]), res.turning[0], (var[0], var[1])


def band_figure(time, mean, variance, errors, turning=None, label: str = "roll error (deg)",
                ax=None):
    """Predicted mean ± σ band over Monte Carlo error traces (a Matplotlib figure).

    Parameters
    ----------
    time : array_like, shape (n,)
        Sample times (s).
    mean, variance : array_like, shape (n,)
        Predicted mean error and variance (display units and their square).
    errors : dict
        Monte Carlo envelope with ``mean`` and ``std`` (n,) (display units), and
        optionally ``first`` (a run's error).
    turning : array_like of bool, optional
        Turn flags; shaded.
    ax : matplotlib Axes, optional
        Draw there (the figure returned is its figure); default a new figure.
    """
    from matplotlib.figure import Figure

    t = np.asarray(time, float)
    st = slice(None, None, max(1, t.size // 4000))
    m = np.asarray(mean, float)
    sd = np.sqrt(np.asarray(variance, float))
    if ax is None:
        fig = Figure(figsize=(8, 3.5), layout="constrained")
        ax = fig.subplots()
    fig = ax.figure
    if turning is not None and np.any(turning):
        ax.fill_between(t[st], 0, 1, where=np.asarray(turning, bool)[st],
                        transform=ax.get_xaxis_transform(), color="k", alpha=0.08,
                        label="turn")
    if errors.get("first") is not None:
        ax.plot(t[st], np.asarray(errors["first"])[st], color="0.6", lw=0.4, label="one run")
    ax.fill_between(t[st], (m - sd)[st], (m + sd)[st], color="tab:blue", alpha=0.3,
                    label="predicted mean ± σ")
    ax.plot(t[st], m[st], color="tab:blue", lw=0.8, label="predicted mean")
    mc_m, mc_s = np.asarray(errors["mean"]), np.asarray(errors["std"])
    ax.plot(t[st], mc_m[st], color="tab:red", lw=0.8, label="Monte Carlo mean")
    ax.plot(t[st], (mc_m + mc_s)[st], color="tab:red", lw=0.6, ls="--",
            label="Monte Carlo mean ± σ")
    ax.plot(t[st], (mc_m - mc_s)[st], color="tab:red", lw=0.6, ls="--")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(label)
    ax.legend(fontsize=7, loc="upper right")
    return fig
