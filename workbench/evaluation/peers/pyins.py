"""python-ins (``pyins``) as a peer at both levels: a full INS/GNSS extended Kalman filter.

:func:`run_pyins` feeds a :class:`~workbench.data.Recording` to
``pyins.filters.run_feedback_filter`` (a feedback EKF: 9 navigation error states,
plus gyro and accelerometer bias states) with the recording's GNSS position and
NED velocity — the same fixes level 2 uses — and returns its attitude (down
vector in the sensor axes, as every other peer), its position and velocity at the
GNSS epochs in the recording's NED frame, and its bias estimates.

Conventions (checked by the tests on a static segment and a synthetic rotation):

* pyins's body frame is the sensor frame, navigation NED, attitude
  ``C_nb = R_z(ψ) R_y(θ) R_x(φ)`` (``mat_from_rph``, degrees); gyro in rad/s,
  accelerometer specific force in m/s² (``−g`` along body ``z`` at rest, FRD level).
  So ``down_b = C_nbᵀ (0, 0, 1)`` for any sensor axes.
* Noise figures are root-PSDs ``N`` (rad/s/√Hz, m/s²/√Hz); the two-sided
  intensity is ``S = N²``.  Bias standard deviations are random constants.
* Time: every pyins series is a pandas object indexed by the *same* clock; the
  filter starts at ``initial_pva.name``, which must be the first IMU time
  stamp (the increments start one sample later).  GNSS epochs before it are
  dropped; the index must be float seconds and increasing, otherwise pyins fails
  deep inside pandas — :func:`run_pyins` checks this first and says what is wrong.

Initial state (:attr:`PyinsResult.initialisation`), from what the aircraft has
(``start="aircraft"``, the default): ``"gnss+static alignment"`` — position and
velocity of the GNSS at the first IMU sample, roll/pitch levelled from the mean
specific force over an initial rest, heading from the GNSS course of the first fix
faster than 2 m/s (10° standard deviation; 0 with 180° when there is none);
``"gnss+in-motion alignment"`` — no initial rest: roll/pitch from the first 0.5 s of
specific force (10° standard deviation, as the closed deck's alignment: an acceleration
tilts it), the same heading.  The sensor model is the
log's own (:func:`workbench.data.sensor_model.sensor_model`).  ``start="reference"``
is the diagnostic ``pyins_oracle``: the recording's reference position, velocity and
attitude at the first IMU sample and the file's own error model where it has one
(a simulator's truth) — the upper anchor, never a verdict.
"""

from __future__ import annotations

import time as _time
import warnings
from dataclasses import dataclass, field

import numpy as np

from workbench.data.recording import Recording, geodetic_to_ned, static_mask
from workbench.data.sensor_model import file_sensor_model, sensor_model
from workbench.core.validate import positive
from workbench.core.geometry import down_from_roll_pitch as down_from_euler

__all__ = ["PYINS_MISSING", "PyinsResult", "pyins_available", "run_pyins", "START_MODES"]

#: Initial states of :func:`run_pyins`.
START_MODES = ("aircraft", "reference")

#: The note given when the package is absent.
PYINS_MISSING = "not installed (pip install .[peers])"
def pyins_available() -> str | None:
    """None if ``pyins`` imports, else :data:`PYINS_MISSING`."""
    try:
        import pyins  # noqa: F401
    except Exception:  # ImportError, or a broken install
        return PYINS_MISSING
    return None


@dataclass
class PyinsResult:
    """What python-ins estimated on one recording (SI units, sensor axes, NED).

    Attributes
    ----------
    down : ndarray, shape (n, 3)
        Unit vector along gravity in the sensor axes at ``rec.time``.
    gnss_time : ndarray, shape (m,)
        The GNSS epochs (s) at which ``position_ned``, ``velocity_ned`` are given.
    position_ned, velocity_ned : ndarray, shape (m, 3)
        Filter position (m, the recording's NED origin) and velocity (m/s).
    bias_time : ndarray, shape (k,)
    gyro_bias, accel_bias : ndarray, shape (k, 3)
        Bias estimates (rad/s, m/s², sensor axes) at ``bias_time``.
    initialisation : str
        ``"reference"``, ``"gnss+static alignment"`` or ``"gnss+in-motion alignment"``.
    sensor_model : dict
        Noise and bias figures given to the filter and where they came from.
    run_s : float
        Wall time of the filter (s), numba compilation excluded (done before).
    """

    down: np.ndarray
    gnss_time: np.ndarray
    position_ned: np.ndarray
    velocity_ned: np.ndarray
    bias_time: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    initialisation: str
    sensor_model: dict = field(default_factory=dict)
    run_s: float = float("nan")


def _geodetic_fixes(rec: Recording) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lat_deg, lon_deg, alt_m) of the GNSS fixes; from NED + origin if no geodetic fields."""
    g = rec.gnss
    if g.lat is not None and g.lon is not None and g.h is not None:
        return np.rad2deg(g.lat), np.rad2deg(g.lon), np.asarray(g.h, float)
    if g.position_ned is None:
        raise ValueError(f"{rec.name}: pyins needs GNSS positions")
    from pyins import transform

    lat0, lon0, h0 = (0.0, 0.0, 0.0) if g.origin is None else g.origin
    lla = transform.perturb_lla(np.array([np.rad2deg(lat0), np.rad2deg(lon0), h0]),
                                g.position_ned)
    return lla[:, 0], lla[:, 1], lla[:, 2]


def _check_time(rec: Recording) -> None:
    t = np.asarray(rec.time, float)
    if t.size < 2 or not np.all(np.diff(t) > 0):
        raise ValueError(f"{rec.name}: pyins needs strictly increasing IMU time stamps")
    g = rec.gnss
    if g is None or g.time.size < 2:
        raise ValueError(f"{rec.name}: pyins needs at least 2 GNSS fixes")
    if not np.all(np.diff(g.time) > 0):
        raise ValueError(f"{rec.name}: pyins needs strictly increasing GNSS time stamps")
    if not np.any((g.time > t[0]) & (g.time <= t[-1])):
        raise ValueError(f"{rec.name}: no GNSS fix after the first IMU time stamp "
                         f"({t[0]:.3f} s): pyins starts at the first IMU sample")


def _initial_pva(rec: Recording, lat, lon, alt, start: str = "aircraft"):
    """(pva Series named by the first IMU time, level_sd_deg, azimuth_sd_deg, how)."""
    import pandas as pd

    t0 = float(rec.time[0])
    g = rec.gnss
    ref = rec.reference
    cols = ["lat", "lon", "alt", "VN", "VE", "VD", "roll", "pitch", "heading"]
    if start == "reference":
        tr = None if ref is None else ref.track
        if ref is None or ref.roll is None or ref.yaw is None or tr is None \
                or tr.lat is None or tr.velocity_ned is None:
            raise ValueError(f"{rec.name}: a reference start needs the reference's attitude, "
                             f"geodetic position and velocity")

        def at(x, tt=ref.time):
            return float(np.interp(t0, tt, x))
        vals = [np.rad2deg(at(tr.lat, tr.time)), np.rad2deg(at(tr.lon, tr.time)), at(tr.h, tr.time),
                *(at(tr.velocity_ned[:, i], tr.time) for i in range(3)),
                np.rad2deg(at(ref.roll)), np.rad2deg(at(ref.pitch)),
                np.rad2deg(at(np.unwrap(ref.yaw)))]
        return pd.Series(vals, index=cols, name=t0), 1.0, 2.0, "reference"
    v = g.velocity_ned if g.velocity_ned is not None else np.zeros((g.time.size, 3))
    rest = static_mask(rec.gyro, rec.accel, rec.rate_hz)
    k = max(2, int(round(0.5 * rec.rate_hz)))
    static = rest[:k].all()
    if static:
        k = int(np.argmin(rest)) if not rest.all() else rest.size
    f = rec.accel[:k].mean(axis=0)
    roll = np.arctan2(-f[1], -f[2])
    pitch = np.arctan2(f[0], np.hypot(f[1], f[2]))
    fast = np.hypot(v[:, 0], v[:, 1]) > 2.0
    if fast.any():
        j = int(np.argmax(fast))
        head, az_sd = float(np.arctan2(v[j, 1], v[j, 0])), 10.0
    else:
        head, az_sd = 0.0, 180.0
    vals = [*(float(np.interp(t0, g.time, x)) for x in (lat, lon, alt)),
            *(float(np.interp(t0, g.time, v[:, i])) for i in range(3)),
            np.rad2deg(roll), np.rad2deg(pitch), np.rad2deg(head)]
    how = "gnss+static alignment" if static else "gnss+in-motion alignment"
    # level SDs as the closed deck's alignment is given: 2° after a rest, 10° otherwise
    # (an acceleration at the start tilts the specific force)
    return pd.Series(vals, index=cols, name=t0), 2.0 if static else 10.0, az_sd, how


def warm_up() -> float:
    """Integrate a few samples so pyins's numba kernels compile; returns the seconds taken.

    (pyins's filter itself refuses an empty measurement list, so the strapdown is used.)
    """
    import pandas as pd
    from pyins import strapdown

    t = np.arange(6) * 0.01
    imu = pd.DataFrame(np.tile([0.0, 0.0, 0.0, 0.0, 0.0, -9.8], (6, 1)), index=t,
                       columns=["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"])
    pva = pd.Series([0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0], name=0.0,
                    index=["lat", "lon", "alt", "VN", "VE", "VD", "roll", "pitch", "heading"])
    t0 = _time.perf_counter()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", module="pyins")
        strapdown.Integrator(pva).integrate(strapdown.compute_increments_from_imu(imu, "rate"))
    return _time.perf_counter() - t0


def _object_labels():
    """Context in which pandas keeps string labels as ``object`` (its pre-3.0 default).

    pandas 3 infers a ``str`` dtype for string labels.  pyins looks its columns up by
    name at every step (``iloc``, ``pd.concat``, column selection on one-row frames),
    and with ``str`` labels that bookkeeping dominates: on NaveGo ``imu1`` the filter
    took 70.9 s, with ``object`` labels 45.9 s, with bit-identical output.  Where the
    option is gone (pandas 4) this is a no-op.
    """
    import contextlib

    import pandas as pd

    stack = contextlib.ExitStack()
    stack.enter_context(warnings.catch_warnings())
    warnings.filterwarnings("ignore", message=".*infer_string.*")
    with contextlib.suppress(KeyError, pd.errors.OptionError):
        stack.enter_context(pd.option_context("future.infer_string", False))
    return stack


def _one_blas_thread():
    """Context limiting BLAS to one thread (threadpoolctl; a no-op without it)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def run_pyins(rec: Recording, gnss_valid: np.ndarray | None = None,
              time_step: float | None = None, start: str = "aircraft",
              notes: list | None = None) -> PyinsResult:
    """Run python-ins's feedback EKF on a recording with GNSS (see the module docstring).

    Parameters
    ----------
    rec : Recording
        Needs GNSS fixes (position; NED velocity when the recording has it).
    gnss_valid : ndarray of bool, shape (m,), optional
        Which GNSS fixes the filter may use (False: blanked, e.g. an outage).
    time_step : float, optional
        pyins's covariance-propagation step (s); default: the median GNSS interval
        (at most 1 s), one propagation per fix.  On NaveGo ``imu1`` (5 Hz fixes) 0.2 s
        against 0.1 s: tilt 0.10601° against 0.10603°, position and velocity RMS equal
        to 1e-5, final biases equal to 1e-6 relative, in 33.6 s instead of 44.2 s.
    start : {"aircraft", "reference"}
        The initial state and sensor model of the module docstring: the aircraft's
        own data, or (a diagnostic, ``pyins_oracle``) the reference and the file's
        error model.
    notes : list, optional
        Receives a note for each of the file's error-model fields that is negative,
        missing or not finite (``start="reference"``).

    Raises
    ------
    ValueError
        pyins missing, no or too few GNSS fixes, unordered time stamps, or pyins
        failing (its message is passed on with the step that failed).
    """
    if start not in START_MODES:
        raise ValueError(f"start must be one of {', '.join(START_MODES)}, got {start!r}")
    if pyins_available() is not None:
        raise ValueError(f"pyins: {PYINS_MISSING}")
    with _object_labels():
        return _run_pyins(rec, gnss_valid, time_step, start, notes)


def _time_step(rec: Recording, time_step: float | None) -> float:
    """The covariance-propagation step: given (checked), else the median GNSS interval."""
    if time_step is not None:
        return positive("time_step", time_step)
    return min(float(np.median(np.diff(rec.gnss.time))), 1.0)   # >= 2 increasing fixes


def _run_pyins(rec: Recording, gnss_valid, time_step: float, start: str,
               notes: list | None) -> PyinsResult:
    import pandas as pd
    from pyins import filters, inertial_sensor, measurements, strapdown

    _check_time(rec)
    time_step = _time_step(rec, time_step)
    warm_up()
    g = rec.gnss
    lat, lon, alt = _geodetic_fixes(rec)
    pva0, level_sd, az_sd, how = _initial_pva(rec, lat, lon, alt, start)
    t = np.asarray(rec.time, float)
    imu = pd.DataFrame(np.hstack([rec.gyro, rec.accel]), index=pd.Index(t, name="time"),
                       columns=["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"])
    inc = strapdown.compute_increments_from_imu(imu, "rate")
    use = (g.time > t[0]) & (g.time <= t[-1])
    if gnss_valid is not None:
        use &= np.asarray(gnss_valid, bool)
    tg = g.time[use]
    sx = g.horizontal_sigma("position") or 5.0
    sv = g.horizontal_sigma("velocity") or 0.1
    meas = [measurements.Position(pd.DataFrame({"lat": lat[use], "lon": lon[use],
                                                "alt": alt[use]}, index=tg), sx)]
    if g.velocity_ned is not None:
        meas.append(measurements.NedVelocity(pd.DataFrame(
            g.velocity_ned[use], index=tg, columns=["VN", "VE", "VD"]), sv))
    sm = (file_sensor_model(rec, notes) if start == "reference" else None) or sensor_model(rec)
    gm = inertial_sensor.EstimationModel(bias_sd=sm["gyro_bias_sd"], noise=sm["gyro_noise"])
    am = inertial_sensor.EstimationModel(bias_sd=sm["accel_bias_sd"], noise=sm["accel_noise"])
    t_start = _time.perf_counter()
    try:
        # one BLAS thread: pyins's matrices are 15x15, and a threaded BLAS doubles the CPU
        # time for the same wall time (NaveGo: 96 vs 53 CPU-s), which starves whatever runs
        # beside it (the report's other sections)
        with warnings.catch_warnings(), _one_blas_thread():
            warnings.filterwarnings("ignore", module="pyins")   # its pandas notices
            out = filters.run_feedback_filter(pva0, sx, sv, level_sd, az_sd, inc,
                                              gyro_model=gm, accel_model=am,
                                              measurements=meas, time_step=time_step)
    except (KeyError, IndexError, ValueError, TypeError, np.linalg.LinAlgError) as e:
        raise ValueError(f"{rec.name}: pyins failed ({type(e).__name__}: {e}); it needs "
                         f"float time stamps on one clock, the first IMU sample at the "
                         f"initial state's time ({t[0]:.3f} s) and fixes after it") from e
    run_s = _time.perf_counter() - t_start
    traj = out.trajectory
    tt = traj.index.to_numpy(float)
    rph = np.deg2rad(traj[["roll", "pitch"]].to_numpy(float))
    d = down_from_euler(np.interp(t, tt, rph[:, 0]), np.interp(t, tt, rph[:, 1]))
    origin = g.origin if g.origin is not None else (np.deg2rad(lat[0]), np.deg2rad(lon[0]),
                                                    alt[0])
    tgs = g.time[(g.time >= t[0]) & (g.time <= t[-1])]
    lla = np.stack([np.interp(tgs, tt, traj[c].to_numpy(float)) for c in ("lat", "lon", "alt")],
                   -1)
    pos = geodetic_to_ned(np.deg2rad(lla[:, 0]), np.deg2rad(lla[:, 1]), lla[:, 2], origin)
    vel = np.stack([np.interp(tgs, tt, traj[c].to_numpy(float)) for c in ("VN", "VE", "VD")],
                   -1)
    bias = {}
    for key, frame in (("gyro", out.gyro), ("accel", out.accel)):
        cols = [c for c in ("bias_x", "bias_y", "bias_z") if c in frame]
        bias[key] = frame[cols].to_numpy(float) if len(cols) == 3 else \
            np.full((len(frame.index), 3), np.nan)   # pyins kept no bias state
    return PyinsResult(
        down=d, gnss_time=tgs, position_ned=pos, velocity_ned=vel,
        bias_time=out.gyro.index.to_numpy(float),
        gyro_bias=bias["gyro"], accel_bias=bias["accel"],
        initialisation=how, sensor_model=sm, run_s=run_s)
