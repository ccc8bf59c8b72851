"""Level 1 and level 2 on a recording: the engines on the recording's samples, the
double deck's acceleration correction, strapdown and the level-2 estimators against GNSS,
and the tuning of the level-1 settings on training recordings."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING

import numpy as np
import scipy.signal

from workbench.core import geometry
from workbench.evaluation import metrics
from workbench.data.recording import Recording
from workbench.estimators import level1
from workbench.estimators.level1 import Level1Config
from workbench.core.validate import positive
from workbench.scenario import Scenario, as_scenario
from workbench.evaluation.replay.settings import (
    DD_FILTER,
    DD_T,
    GYRO_DELAY_GRID,
    REF_START_TOL_S,
    TUNING_GRID,
)

if TYPE_CHECKING:
    from workbench.analysis.noise_id import Level2NoiseFit

# ------------------------------------------------------------------------------ level 1

def uniform_imu(rec: Recording) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """(t, gyro, accel, idx): the IMU on a uniform grid; ``idx`` maps samples to the grid.

    ``idx`` is None when the recording is already uniform (within 1e-3 of the mean step).
    """
    t = rec.time
    d = np.diff(t)
    dt = (t[-1] - t[0]) / (t.size - 1)
    if np.all(np.abs(d - dt) <= 1e-3 * dt):
        return t, rec.gyro, rec.accel, None
    step = 1.0 / rec.rate_hz
    m = int(np.floor((t[-1] - t[0]) / step + 1e-9)) + 1
    tu = t[0] + step * np.arange(m)
    g = np.stack([np.interp(tu, t, rec.gyro[:, i]) for i in range(3)], axis=-1)
    a = np.stack([np.interp(tu, t, rec.accel[:, i]) for i in range(3)], axis=-1)
    idx = np.clip(np.rint((t - t[0]) / step).astype(int), 0, m - 1)
    return tu, g, a, idx


def run_level1(rec: Recording, config: Level1Config, accel_correction: np.ndarray | None = None,
               gyro_offset: np.ndarray | None = None, accel_offset: np.ndarray | None = None,
               gyro_delay: float = 0.0) -> level1.Level1Result:
    """Level 1 on a recording; outputs at the recording's samples.

    Parameters
    ----------
    rec : Recording
    config : Level1Config
    accel_correction : ndarray, shape (n, 3), optional
        External acceleration estimate (m/s², sensor axes) subtracted from the
        specific force before the AV is formed (the double-deck coupling).
    gyro_offset, accel_offset : ndarray, shape (3,), optional
        Constant biases (rad/s, m/s²) subtracted from the sensors (error budget).
    gyro_delay : float
        Latency of the gyro behind the accelerometer (s), removed by causal
        extrapolation (:func:`workbench.core.geometry.advance_samples`) on the uniform grid.

    Returns
    -------
    Level1Result
        ``down``, ``gyro_bias`` shape (n, 3), ``turning`` shape (n,), at ``rec.time``.
    """
    tu, g, a, idx = uniform_imu(rec)
    g = geometry.advance_samples(tu, g, gyro_delay) if gyro_delay else g
    if gyro_offset is not None:
        g = g - np.asarray(gyro_offset, float)
    if accel_offset is not None:
        a = a - np.asarray(accel_offset, float)
    corr = accel_correction
    if corr is not None and idx is not None:
        corr = np.stack([np.interp(tu, rec.time, corr[:, i]) for i in range(3)], axis=-1)
    # clipped accelerometer samples (reader flags) never reach the compensation: the AV is
    # cut there as by the gate; on a resampled grid a grid point is cut if its nearest
    # recorded sample is flagged
    clipped = np.asarray(rec.accel_clipped, bool)
    av_invalid = None
    if clipped.any():
        av_invalid = clipped if idx is None else clipped[
            np.clip(np.searchsorted(rec.time, tu), 0, rec.time.size - 1)]
    res = level1.estimate(tu, g, a, config, accel_correction=corr, diagnostics=False,
                          av_invalid=av_invalid)
    if idx is None:
        return res
    return dataclasses.replace(res, t=rec.time, down=res.down[idx], gyro_bias=res.gyro_bias[idx],
                               turning=res.turning[idx], gated=res.gated[idx])


#: Rest detection for the start-up gyro bias of ``paper3_inertial``: rate below
#: ``gyro_tol`` (rad/s) over 1 s windows; the specific-force test is loose (BROAD's
#: accelerometer noise spans ±0.25 m/s² at rest).
REST_GYRO_TOL, REST_ACCEL_TOL = 0.02, 1.0
#: GNSS speed (m/s) below which the closed double deck may take an IMU rest as rest.
REST_GNSS_SPEED = 0.3


def run_inertial(rec: Recording, config: Level1Config, scheme: bool = False,
                 gyro_delay: float = 0.0) -> tuple[np.ndarray, list | None]:
    """``paper3_inertial`` (or, with ``scheme``, ``paper3_inertial_cal``) on a recording.

    Returns the down vector (n, 3) at ``rec.time`` and the start-up gyro bias removed
    (deg/s; None if the recording does not start at rest).  ``config`` gives F, T and,
    for the scheme, the turn threshold and the calibration time constant; the gyro is
    advanced by ``gyro_delay`` (s) after the rest is found on the samples as measured.
    """
    d, b, _ = inertial_outputs(rec, config, scheme, gyro_delay)
    return d, b


# ------------------------------------------------------------------------------ double deck

def gnss_acceleration_ned(rec: Recording, filter_name: str = DD_FILTER, T: float = DD_T,
                          gnss=None) -> np.ndarray:
    """Level 2's acceleration estimate ``â_n = p·F(p)·V_GNSS`` at the IMU samples (m/s², NED).

    ``p·F(p)`` (proper: F has relative degree ≥ 1) is discretised by Tustin at
    the median GNSS period and run from the steady state of the first fix; the
    output is held between fixes (causal) and set to zero where the last fix is
    more than two GNSS periods old (outages).  Shape (n, 3).
    """
    from workbench.models import filters

    g = rec.gnss if gnss is None else gnss
    if g is None or g.velocity_ned is None:
        raise ValueError(f"{rec.name}: no GNSS velocity for the double-deck correction")
    T = positive("T", T)
    num, den = filters.coefficients(filter_name, T)
    dt_g = float(np.median(np.diff(g.time)))
    b, a = scipy.signal.bilinear(np.polymul(num, [1.0, 0.0]), den, fs=1.0 / dt_g)
    zi = scipy.signal.lfilter_zi(b, a)
    v = g.velocity_ned
    acc = np.stack([scipy.signal.lfilter(b, a, v[:, i], zi=zi * v[0, i])[0] for i in range(3)],
                   axis=-1)
    j = np.searchsorted(g.time, rec.time, side="right") - 1
    out = acc[np.clip(j, 0, None)]
    stale = (j < 0) | (rec.time - g.time[np.clip(j, 0, None)] > 2.0 * dt_g)
    out[stale] = 0.0
    return out


#: GNSS ground speed (m/s) above which the course is taken as the heading.
COURSE_MIN_SPEED = 2.0


def course_heading(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """The GNSS course ``χ = atan2(v_E, v_N)`` at the IMU samples, and where it holds.

    The heading of a vehicle that moves along its x axis (fixed wing in coordinated
    flight, car): the course of the fixes faster than :data:`COURSE_MIN_SPEED`,
    interpolated (unwrapped) between them and held before the first and after the
    last.  Returns ``(yaw (n,) rad, valid (n,) bool)``; ``valid`` is False where the
    nearest fix is slower.  Raises ``ValueError`` when no fix is fast enough.
    """
    g = rec.gnss
    if g is None or g.velocity_ned is None:
        raise ValueError(f"{rec.name}: no GNSS velocity for a course heading")
    v = g.velocity_ned
    fast = np.hypot(v[:, 0], v[:, 1]) > COURSE_MIN_SPEED
    if not fast.any():
        raise ValueError(f"{rec.name}: no GNSS fix faster than {COURSE_MIN_SPEED:g} m/s "
                         f"gives a course")
    chi = np.unwrap(np.arctan2(v[fast, 1], v[fast, 0]))
    yaw = np.interp(rec.time, g.time[fast], chi)
    j = np.clip(np.searchsorted(g.time, rec.time), 0, g.time.size - 1)
    return yaw, fast[j]


def heading_for_level2(rec: Recording, yaw: np.ndarray | None) -> tuple[np.ndarray, str]:
    """The heading (rad, shape (n,)) level 2 rotates with, and its source.

    ``yaw`` (an estimator's own heading, e.g. the closed double deck's) when given,
    else the GNSS course (:func:`course_heading`); when the vehicle never moves fast
    enough for a course, 0 (a vehicle at rest, whose horizontal specific force is
    nearly zero, is hardly affected).  Never the reference.
    """
    if yaw is not None:
        y = np.asarray(yaw, float)
        if y.shape != rec.time.shape or not np.all(np.isfinite(y)):
            raise ValueError(f"yaw must be finite with shape {rec.time.shape}, got {y.shape}")
        return y, "the estimator's own heading"
    try:
        return course_heading(rec)[0], "the GNSS course"
    except ValueError as e:
        return np.zeros(rec.time.shape), f"unknown ({e}): 0 assumed"


def body_from_ned(v_ned: np.ndarray, roll: np.ndarray, pitch: np.ndarray,
                  yaw: np.ndarray) -> np.ndarray:
    """``v_b = C_nbᵀ v_n`` with ``C_nb = R_z(ψ) R_y(θ) R_x(φ)``; shapes (n, 3) and (n,)."""
    from workbench.core.geometry import euler_to_dcm

    C = euler_to_dcm(np.stack([roll, pitch, yaw], axis=-1))
    return np.einsum("nji,nj->ni", C, v_ned)


def double_deck_correction(rec: Recording, down: np.ndarray, gnss=None,
                           yaw: np.ndarray | None = None) -> np.ndarray:
    """``â_b`` (m/s², sensor FRD, shape (n, 3)) from GNSS velocity and the attitude ``down``
    with the heading ``yaw`` (rad, shape (n,); default the GNSS course,
    :func:`heading_for_level2`)."""
    roll, pitch = geometry.roll_pitch_from_down(down)
    return body_from_ned(gnss_acceleration_ned(rec, gnss=gnss), roll, pitch,
                         heading_for_level2(rec, yaw)[0])


# ------------------------------------------------------------------------------ level 2

def interp_rows(t_new, t, x):
    return np.stack([np.interp(t_new, t, x[:, i]) for i in range(x.shape[1])], axis=-1)


def level2_estimators(rec: Recording, scenario: Scenario | Mapping | None = None,
                      identified: "Level2NoiseFit | None" = None) -> tuple[dict, dict]:
    """Continuous level-2 estimators (kf_full, kf_reduced, mc, mc_tuned) for this recording.

    Noise: ``S_a`` identified from the recording's own innovations when ``identified``
    (a :class:`workbench.analysis.noise_id.Level2NoiseFit`) is given, else the
    scenario's (``level2.accel_error_psd``); ``R_x = σ_x²/f``, ``R_v = σ_v²/f`` from
    the recording's GNSS horizontal one-sigma errors at the GNSS rate ``f`` (discrete
    σ at rate f ⇔ two-sided S = σ²/f).  The KF gains come from that noise's Riccati
    equation and the reduced gains are optimised for it; ``mc`` is the cascade at the
    scenario's time constants (the paper's design) and ``mc_tuned`` the cascade tuned
    to the same noise as the KFs.
    """
    from workbench.analysis import riccati
    from workbench.analysis.level2 import reduced_gains_optimal
    from workbench.models.errormodels import Level2Noise
    from workbench.models import level2

    sc = as_scenario(scenario)
    l2 = sc.level2
    g = rec.gnss
    f = 1.0 / float(np.median(np.diff(g.time)))
    sx = g.horizontal_sigma("position") or float(sc.gnss.position_sigma_m)
    sv = g.horizontal_sigma("velocity") or float(sc.gnss.velocity_sigma_mps)
    S_a = float(l2.accel_error_psd) if identified is None else identified.S_a
    noise = Level2Noise(S_a=S_a, R_x=sx ** 2 / f, R_v=sv ** 2 / f)
    K = riccati.level2_kalman(noise.S_a, noise.R_x, noise.R_v).K
    red = reduced_gains_optimal(noise)
    cascade = level2.CascadeSettings.from_scenario(sc)
    Ts = _cascade_for(noise.S_a, noise.R_x, noise.R_v, *cascade.as_tuple())
    return {
        "kf_full": level2.kalman_estimator(K, "kf_full"),
        "kf_reduced": level2.kalman_estimator(
            riccati.reduced_gain_matrix(red["K1"], red["K2"], red["K3"]), "kf_reduced"),
        "mc": level2.cascade_estimator(*cascade.as_tuple(), name="mc"),
        "mc_tuned": level2.cascade_estimator(*Ts, name="mc_tuned"),
    }, {"S_a": noise.S_a, "R_x": noise.R_x, "R_v": noise.R_v, "sigma_x_m": sx,
        "sigma_v_mps": sv, "gnss_rate_hz": f,
        "S_a_source": "scenario" if identified is None else "identified from Z2",
        "S_a_scenario": float(l2.accel_error_psd),
        "identified": None if identified is None else identified.to_dict(),
        "mc_tuned_time_constants_s": dict(zip(("T", "T2", "T1"), Ts, strict=True))}


def identify_from_innovations(tg: np.ndarray, z2: np.ndarray,
                              ) -> tuple["Level2NoiseFit | None", str | None]:
    """``S_a`` (and ``σ_v``) of this recording from ``Z2`` at the GNSS epochs, or the
    reason it cannot be identified (a uniform GNSS rate within 1 % is needed).

    Returns ``(fit or None, reason or None)``; ``z2`` shape (axes, m) in m/s.
    """
    from workbench.analysis.noise_id import identify_level2_noise

    d = np.diff(tg)
    dtg = float(np.median(d))
    if d.size < 2 or np.abs(d - dtg).max() > 0.01 * dtg:
        return None, "GNSS epochs not uniformly spaced: S_a from the scenario"
    try:
        return identify_level2_noise(z2, dtg), None
    except ValueError as e:
        return None, f"S_a from the scenario ({e})"


@functools.lru_cache(maxsize=16)
def _cascade_for(S_a: float, R_x: float, R_v: float, T: float, T2: float, T1: float,
                 ) -> tuple[float, float, float]:
    """The cascade's ``(T, T2, T1)`` tuned to this noise (normalised cost ``J`` of
    :func:`workbench.analysis.tuning.tune_cascade`, started from the scenario's), so that
    ``mc_tuned`` is designed from the same noise as ``kf_full`` and ``kf_reduced``; cached
    because :func:`level2_replay` runs once per outage and per scored estimator."""
    from workbench.analysis.level2_compare import TUNE_OPTIONS
    from workbench.analysis.tuning import tune_cascade
    from workbench.models.errormodels import Level2Noise

    t = tune_cascade(Level2Noise(S_a=S_a, R_x=R_x, R_v=R_v), start=(T, T2, T1),
                     options=TUNE_OPTIONS)
    return t.T, t.T2, t.T1


@dataclasses.dataclass
class Level2Run:
    """Level 2 on one recording: every estimator's corrected navigation and its scores.

    Attributes
    ----------
    gnss_time : ndarray, shape (m,)
        GNSS epochs inside the IMU record (s).
    valid : ndarray of bool, shape (m,)
        Fixes used (False: blanked by an outage).
    z : ndarray, shape (2, m, 2)
        ``[Z1, Z2] = [X_INS − X_GNSS, V_INS − V_GNSS]`` (m, m/s) per horizontal axis
        (north, east) at the epochs.
    ins_time : ndarray, shape (k,)
        The strapdown's (uniform) time grid (s).
    ins_position, ins_velocity : ndarray, shape (k, 3)
        The uncorrected INS (m from the GNSS origin, m/s; NED).
    states : dict
        Estimator -> ``[ΔX̂, ΔV̂, Δâ]`` at the epochs, shape (2, m, 3).
    position, velocity : dict
        Estimator -> corrected ``X_INS − ΔX̂``, ``V_INS − ΔV̂`` at the epochs, (m, 3).
    scores : dict or None
        :func:`level2_replay`'s scores against the reference track (None without one).
    noise : dict
        The noise intensities used and their sources, ``ins_start``, ``heading``.
    """

    gnss_time: np.ndarray
    valid: np.ndarray
    z: np.ndarray
    ins_time: np.ndarray
    ins_position: np.ndarray
    ins_velocity: np.ndarray
    states: dict
    position: dict
    velocity: dict
    scores: dict | None
    noise: dict

    def solution_at(self, name: str, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Estimator ``name``'s corrected horizontal solution at times ``t`` (s), causal.

        Between epochs the error estimate is propagated by its own model,
        ``ΔX(t) = ΔX̂_j + ΔV̂_j τ + Δâ_j τ²/2``, ``ΔV(t) = ΔV̂_j + Δâ_j τ``
        (``τ = t − t_j``, ``t_j`` the last epoch), and removed from the INS there.
        NaN before the first epoch.  Returns NED position (m) and velocity (m/s),
        shape (len(t), 3); the vertical is the INS's (uncorrected).
        """
        t = np.asarray(t, float)
        q = self.states[name]
        j = np.searchsorted(self.gnss_time, t, side="right") - 1
        ok = j >= 0
        jj = np.clip(j, 0, None)
        tau = (t - self.gnss_time[jj])[None, :]
        qx, qv, qa = q[:, jj, 0], q[:, jj, 1], q[:, jj, 2]
        dx = qx + qv * tau + 0.5 * qa * tau ** 2
        dv = qv + qa * tau
        x = interp_rows(t, self.ins_time, self.ins_position)
        v = interp_rows(t, self.ins_time, self.ins_velocity)
        x[:, :2] -= dx.T
        v[:, :2] -= dv.T
        x[~ok] = np.nan
        v[~ok] = np.nan
        return x, v


def level2_replay(rec: Recording, down: np.ndarray, outage_windows: Iterable = (),
                  scenario: Scenario | Mapping | None = None, accel_bias: np.ndarray | None = None,
                  score_after_s: float | None = None, ins_start: str | None = None,
                  yaw: np.ndarray | None = None) -> tuple[dict, dict]:
    """Level 2's scores and noise on a recording (:func:`level2_run`); ``({}, noise)``
    without a reference track."""
    r = level2_run(rec, down, outage_windows, scenario, accel_bias, score_after_s,
                   ins_start, yaw)
    return (r.scores or {}), r.noise


def level2_run(rec: Recording, down: np.ndarray, outage_windows: Iterable = (),
               scenario: Scenario | Mapping | None = None, accel_bias: np.ndarray | None = None,
               score_after_s: float | None = None, ins_start: str | None = None,
               yaw: np.ndarray | None = None) -> Level2Run:
    """Level 2 on a recording with GNSS, from the aircraft's own data.

    Strapdown (:func:`workbench.simulation.strapdown.strapdown_ned`) with roll and
    pitch from ``down`` (level 1) and the heading ``yaw`` (rad, shape (n,): the
    attitude estimator's own, e.g. the closed double deck's; default the GNSS course,
    :func:`heading_for_level2`), started (``ins_start``, default ``"gnss"``) from the
    GNSS fixes interpolated at the first IMU sample (the steady-state filters then
    carry the fix's error, σ_x per axis, for about ``1/K_x``), or — a diagnostic fed
    with the truth, ``"reference"`` — from the reference track there;
    ``Z1 = X_INS − X_GNSS`` and ``Z2 = V_INS − V_GNSS`` (north, east) at the GNSS
    epochs.  Where the recording has a reference track, each estimator's corrected
    position ``X_INS − ΔX̂`` and velocity ``V_INS − ΔV̂`` are scored against it at
    every epoch (outages included).  GNSS fixes inside ``outage_windows`` (s) are
    blanked (:meth:`Recording.with_gnss_outages`): the estimators coast there.

    ``accel_bias`` (m/s², sensor axes, shape (n, 3)), when given, is removed from the
    specific force before the strapdown (the closed double deck's estimate).
    ``score_after_s`` (s), when given, restricts the scores, and the epochs the design
    noise is identified from, to epochs from then on.

    Returns
    -------
    Level2Run
        ``scores`` (with a reference track): ``{name: {rms_horizontal_m,
        rms_velocity_mps, max_horizontal_m}}`` plus ``gnss_alone`` (the fixes' own
        errors over the fixes kept), ``ins_alone`` and, with outages,
        ``outage_end_error_m`` per estimator.  ``noise``: the level-2 noise
        intensities (:func:`level2_estimators`), ``S_a`` identified from this ``Z2``
        over the scored epochs (:func:`identify_from_innovations`) when it can be,
        else the scenario's (``S_a_note`` says why); ``ins_start``; ``heading``.
    """
    from workbench.models import level2
    from workbench.simulation.strapdown import strapdown_ned

    g = rec.gnss
    if g is None or g.position_ned is None or g.velocity_ned is None:
        raise ValueError(f"{rec.name}: level 2 needs GNSS position and velocity")
    blank = rec.with_gnss_outages(outage_windows) if tuple(outage_windows) else rec
    valid = np.isin(g.time, blank.gnss.time)
    tr = None if rec.reference is None else rec.reference.track
    if tr is not None and (tr.position_ned is None or tr.velocity_ned is None):
        tr = None
    keep = (g.time >= rec.time[0]) & (g.time <= rec.time[-1])
    tg = g.time[keep]
    valid = valid[keep]
    xg, vg = g.position_ned[keep], g.velocity_ned[keep]
    roll, pitch = geometry.roll_pitch_from_down(down)
    yaw, heading = heading_for_level2(rec, yaw)
    tu, _, a, idx = uniform_imu(rec)
    att = np.stack([roll, pitch, yaw], -1)
    if idx is not None:   # gapped/jittered IMU: strapdown on the level-1 grid (as level 1 runs)
        att = interp_rows(tu, rec.time, np.unwrap(att, axis=0))
    dt = float((tu[-1] - tu[0]) / (tu.size - 1))
    ins_start = "gnss" if ins_start is None else ins_start
    if ins_start == "reference":   # diagnostic: where python-ins's oracle starts
        if tr is None or tr.time[0] > rec.time[0] + REF_START_TOL_S:
            raise ValueError(f"{rec.name}: a reference INS start needs a reference track "
                             f"at the first sample")
        r0 = interp_rows([rec.time[0]], tr.time, tr.position_ned)[0]
        v0 = interp_rows([rec.time[0]], tr.time, tr.velocity_ned)[0]
    elif ins_start == "gnss":
        r0 = interp_rows([rec.time[0]], tg, xg)[0]
        v0 = interp_rows([rec.time[0]], tg, vg)[0]
    else:
        raise ValueError(f"ins_start must be 'gnss', 'reference' or None, got {ins_start!r}")
    if accel_bias is not None:   # the level-1 accelerometer-bias estimate, removed first
        a = a - (accel_bias if idx is None else interp_rows(tu, rec.time, accel_bias))
    r_ins, v_ins = strapdown_ned(dt, a, att, r0, v0)
    xi, vi = interp_rows(tg, tu, r_ins), interp_rows(tg, tu, v_ins)
    # per horizontal axis: z[axis, epoch, (Z1, Z2)]
    z = np.stack([np.stack([xi[:, i] - xg[:, i], vi[:, i] - vg[:, i]], -1) for i in (0, 1)])
    late = np.ones(tg.size, bool) if score_after_s is None else tg >= score_after_s
    # the level-2 design noise from this recording's own innovations over the epochs
    # scored (every such fix, also those an outage blanks: the design is the
    # recording's, the outage tests it); with ``score_after_s`` the start-up (the
    # level-1 attitude before its alignment) is not the regime the filters run in
    fit, why = identify_from_innovations(tg[late], z[:, late, 1])
    ests, noise = level2_estimators(rec, scenario, fit)
    if why is not None:
        noise["S_a_note"] = why
    noise["ins_start"] = ins_start
    noise["heading"] = heading
    dtg = float(np.median(np.diff(tg)))
    states, pos, vel = {}, {}, {}
    for name, est in ests.items():
        q = level2.run_estimator(level2.discretize(est, dtg), z, valid)   # (2, m, 3)
        xh, vh = xi.copy(), vi.copy()
        xh[:, :2] -= q[:, :, 0].T
        vh[:, :2] -= q[:, :, 1].T
        states[name], pos[name], vel[name] = q, xh, vh
    scores = None
    if tr is not None:
        x_ref = interp_rows(tg, tr.time, tr.position_ned)
        v_ref = interp_rows(tg, tr.time, tr.velocity_ned)

        def score(xh, vh, mask=None):
            return track_scores(xh, vh, x_ref, v_ref, late if mask is None else mask & late)

        scores = {}
        ends = [float(w[1]) for w in outage_windows]
        for name in ests:
            xh, vh = pos[name], vel[name]
            scores[name] = score(xh, vh)
            if ends:
                ex = np.linalg.norm(xh[:, :2] - x_ref[:, :2], axis=1)
                scores[name]["outage_end_error_m"] = [float(ex[np.searchsorted(tg, e) - 1])
                                                      for e in ends]
                scores[name]["rms_in_outages_m"] = metrics.rms(ex, ~valid)
        scores["gnss_alone"] = score(xg, vg, valid)
        scores["ins_alone"] = score(xi, vi)
    return Level2Run(tg, valid, z, tu, r_ins, v_ins, states, pos, vel, scores, noise)


def track_scores(xh, vh, x_ref, v_ref, mask=None) -> dict:
    """Horizontal position/velocity RMS (m, m/s) and max (m) against the reference."""
    ex = np.linalg.norm(xh[:, :2] - x_ref[:, :2], axis=1)
    ev = np.linalg.norm(vh[:, :2] - v_ref[:, :2], axis=1)
    m = np.ones(ex.size, bool) if mask is None else mask
    return {"rms_horizontal_m": metrics.rms(ex, m), "rms_velocity_mps": metrics.rms(ev, m),
            "max_horizontal_m": float(np.max(ex[m]))}


def gnss_problems(rec: Recording) -> list[str]:
    """Why the recording's GNSS cannot feed level 2 (empty: it can, or there is none).

    Fewer than 2 fixes, time stamps not strictly increasing, NaN/inf in time,
    position or velocity.
    """
    g = rec.gnss
    if g is None:
        return []
    out = []
    t = np.asarray(g.time, float)
    if t.size < 2:
        out.append(f"GNSS has {t.size} fix(es); level 2 needs at least 2")
    if not np.all(np.isfinite(t)):
        out.append("GNSS time stamps contain NaN/inf")
    elif t.size >= 2 and not np.all(np.diff(t) > 0):
        out.append("GNSS fixes are not in strictly increasing time order")
    for nm in ("position_ned", "velocity_ned"):
        x = getattr(g, nm)
        if x is not None and not np.all(np.isfinite(x)):
            out.append(f"GNSS {nm} contains NaN/inf")
    return out



# ------------------------------------------------------------------------------ tuning

def tune_level1(recs: list[Recording], grid: dict | None = None,
                gyro_delay: float = 0.0) -> dict:
    """Choose ``T``, ``τ``, the yaw-rate threshold and the gates of ``paper3_cal`` on
    ``recs`` (training set), their gyro advanced by ``gyro_delay`` (s, as :func:`run_level1`).

    Cost: the RMS over the recordings of each one's inclination RMS (rad).  Grid
    :data:`TUNING_GRID` (all combinations; ``gate_tau`` only with a gate on);
    settings whose calibrated loop is unstable are skipped; the first setting of
    least cost wins (strict ``<``), so with None first ties go to the simpler one.

    Returns
    -------
    dict
        ``T``, ``calibration_tau``, ``turn_threshold_dps``, ``accel_gate``,
        ``angle_gate_deg``, ``gate_tau`` (None = off), the training ``cost_deg``
        and ``tuned_on`` (recording names).
    """
    import itertools

    grid = {**TUNING_GRID, **(grid or {})}
    keys = ("T", "calibration_tau", "turn_threshold_dps", "accel_gate", "angle_gate_deg",
            "gate_tau")
    best = None
    for T, tau, thr, ag, eg, gt in itertools.product(*(grid[k] for k in keys)):
        if gt is not None and ag is None and eg is None:
            continue
        cfg = Level1Config(filter="paper3", T=T, calibration=True, calibration_tau=tau,
                           turn_threshold=None if thr is None else float(np.deg2rad(thr)),
                           accel_gate=ag, gate_tau=gt,
                           angle_gate=None if eg is None else float(np.deg2rad(eg)))
        try:
            cfg = cfg.validated()
        except ValueError:
            continue
        c = [metrics.inclination_rms(run_level1(r, cfg, gyro_delay=gyro_delay).down,
                                     r.reference_down_imu,
                                     r.scored_mask) for r in recs]
        cost = float(np.sqrt(np.mean(np.square(c))))
        if best is None or cost < best[0]:
            best = (cost, T, tau, thr, ag, eg, gt)
    return {**dict(zip(keys, best[1:], strict=True)), "cost_deg": float(np.rad2deg(best[0])),
            "tuned_on": [r.name for r in recs]}



def inertial_outputs(rec: Recording, config: Level1Config, scheme: bool, gyro_delay: float = 0.0):
    """(down, start-up bias deg/s or None, turning or None) of the frame-I estimators."""
    from workbench.data.recording import static_mask
    from workbench.estimators.level1.inertial import (
        SchemeSettings,
        estimate_inertial,
        estimate_inertial_scheme,
        initial_rest_bias,
    )

    tu, g, a, idx = uniform_imu(rec)
    rest = static_mask(g, a, rec.rate_hz, gyro_tol=REST_GYRO_TOL, accel_tol=REST_ACCEL_TOL)
    bias = initial_rest_bias(g, rest, rec.rate_hz)
    if gyro_delay:   # after the rest test: extrapolation raises the per-sample noise
        g = geometry.advance_samples(tu, g, gyro_delay)
    turning = None
    if scheme:
        d, _, turning = estimate_inertial_scheme(
            tu, g, a, filter=config.filter, T=config.T, gyro_bias=bias,
            scheme=SchemeSettings(
                calibration_tau=config.calibration_tau if config.calibration else None,
                turn_threshold=config.turn_threshold))
    else:
        d = estimate_inertial(tu, g, a, filter=config.filter, T=config.T, gyro_bias=bias)
    pick = (lambda x: x) if idx is None else (lambda x: x[idx])
    return pick(d), (None if bias is None else [float(x) for x in np.rad2deg(bias)]), \
        None if turning is None else pick(turning)


def identify_gyro_delay(recs: list[Recording], config: Level1Config,
                        grid: Iterable[float] = GYRO_DELAY_GRID) -> dict:
    """The gyro's latency behind the accelerometer and the reference, from ``recs``.

    For each candidate ``τ = c·dt`` (``c`` in ``grid``, sample periods; ``dt`` the
    median sample period of the recordings) the any-orientation level 1
    (``paper3_inertial_cal`` with ``config``'s F, T, τ_cal and threshold) runs on the
    gyro advanced by ``τ`` (:func:`run_inertial`); the cost is the RMS over the
    recordings of each one's inclination RMS against the reference, and the first
    candidate of least cost wins (strict ``<``: ties go to the smaller delay).
    A lag of the gyro makes the estimate lag the attitude by as much, an error of
    ``|ω|·τ`` about the rotation axis, so the fast-rotation trials pin it down.

    Returns
    -------
    dict
        ``delay_s``, ``delay_samples``, ``cost_deg`` (the winner's) and ``costs_deg``
        (candidate in sample periods -> cost, deg), ``tuned_on`` (names).
    """
    if not recs:
        raise ValueError("identify_gyro_delay needs at least one recording")
    dt = float(np.median(np.concatenate([np.diff(r.time) for r in recs])))
    costs = {}
    for c in grid:
        c = float(c)
        e = [metrics.inclination_rms(inertial_outputs(r, config, True, c * dt)[0],
                                     r.reference_down_imu, r.scored_mask) for r in recs]
        costs[c] = float(np.rad2deg(np.sqrt(np.mean(np.square(e)))))
    best = min(costs, key=costs.get)      # the first of least cost: the smaller delay
    return {"delay_s": best * dt, "delay_samples": best, "cost_deg": costs[best],
            "costs_deg": costs, "tuned_on": [r.name for r in recs]}
