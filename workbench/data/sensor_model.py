"""The IMU's sensor model from what the aircraft itself recorded.

What the closed double deck's in-motion alignment and python-ins are given: white-noise
densities ``N`` (two-sided PSD ``S = N²``, ``E[w(t)w(τ)] = S δ(t−τ)``; a discrete σ at
the IMU rate ``f`` is ``N = σ/√f``) and the prior standard deviations of the turn-on
biases.  Nothing here reads a file's own error-model fields (a simulator's truth, as
NaveGo's ``arw``/``gb_sta``): those feed only the ``*_oracle`` diagnostics, through
:func:`file_sensor_model`.

* **Noise densities** — from the log's own rest when it has one (at least
  :data:`REST_MIN_S` seconds: ``σ`` the per-axis standard deviation there), else from
  the whole log by robust second differences,
  ``σ = 1.4826 · MAD(x_{k+1} − 2x_k + x_{k−1}) / √6`` (white noise of variance σ² gives
  second differences of variance 6σ²; a smooth motion adds little at IMU rates, and
  vibration counts as noise, as it does to the filters).  The largest axis is kept,
  and never below the scenario's density: a logged signal may have been low-passed
  by the autopilot, which hides its white noise from both estimates.
* **Bias priors** — a gyro bias measured at an initial rest leaves the residual of a
  pre-flight calibration (the scenario's ``turn_on_bias``); without a rest nothing has
  calibrated the sensor and the prior is the MEMS data sheet's initial tolerance
  (:data:`RAW_GYRO_BIAS_SD`, :data:`RAW_ACCEL_BIAS_SD`).  The accelerometer bias
  cannot be told from the tilt at rest, so its prior is the tolerance always.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from workbench.core.constants import G0
from workbench.data.recording import Recording, static_mask
from workbench.scenario import Scenario, as_scenario

__all__ = ["REST_MIN_S", "RAW_GYRO_BIAS_SD", "RAW_ACCEL_BIAS_SD", "sensor_model",
           "file_sensor_model", "noise_from_second_differences"]

#: Shortest initial rest (s) whose samples give the noise densities.
REST_MIN_S = 5.0
#: Prior SD of an uncalibrated MEMS gyro's turn-on bias (rad/s): the MPU-6050 data
#: sheet's initial zero-rate tolerance, ±20 °/s, taken as 4σ (5 °/s).
RAW_GYRO_BIAS_SD = math.radians(5.0)
#: Prior SD of an uncalibrated MEMS accelerometer's bias (m/s²): the MPU-6050 data
#: sheet's zero-g tolerance, ±50 mg (x, y), taken as 1σ.
RAW_ACCEL_BIAS_SD = 0.05 * G0
#: The file fields of a simulator's error model (NaveGo) and what they give.
FILE_FIELDS = {"arw": "gyro_noise", "vrw": "accel_noise", "gb_sta": "gyro_bias_sd",
               "ab_sta": "accel_bias_sd"}


def noise_from_second_differences(x: np.ndarray) -> np.ndarray:
    """Per-axis white-noise σ of a sampled signal from its robust second differences.

    ``σ = 1.4826 · median|Δ²x − median Δ²x| / √6`` (shape (k,) for ``x`` of shape (n, k)):
    for white noise of variance σ², ``Δ²x_k = x_{k+1} − 2x_k + x_{k−1}`` has variance 6σ²;
    the median absolute deviation ignores the few samples of fast manoeuvres.
    """
    x = np.asarray(x, float)
    if x.ndim != 2 or x.shape[0] < 5:
        raise ValueError(f"need an (n >= 5, k) signal, got shape {x.shape}")
    d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return 1.4826 * mad / math.sqrt(6.0)


def _initial_rest(rec: Recording) -> np.ndarray | None:
    """Boolean mask of the initial rest (first sample at rest up to the first motion), or
    None when it is shorter than :data:`REST_MIN_S`."""
    rest = static_mask(rec.gyro, rec.accel, rec.rate_hz, gyro_tol=0.1, accel_tol=0.5)
    if rec.gnss is not None and rec.gnss.velocity_ned is not None and rec.gnss.time.size >= 2:
        speed = np.linalg.norm(rec.gnss.velocity_ned, axis=1)
        rest &= np.interp(rec.time, rec.gnss.time, speed) < 0.3
    if not rest[0]:
        return None
    k = int(np.argmin(rest)) if not rest.all() else rest.size
    if rec.time[k - 1] - rec.time[0] < REST_MIN_S:
        return None
    m = np.zeros(rest.size, bool)
    m[:k] = True
    return m


def sensor_model(rec: Recording, scenario: Scenario | Mapping | None = None) -> dict:
    """Noise densities and bias priors of ``rec``'s IMU from its own samples (no truth).

    Parameters
    ----------
    rec : Recording
    scenario : Scenario, optional
        Parsed scenario (a dict is validated into one): its IMU noise densities are
        the floor, its gyro
        ``turn_on_bias_dps`` the residual after a rest calibration (default: the
        shipped one, read at this call).

    Returns
    -------
    dict
        ``gyro_noise`` (rad/s/√Hz), ``accel_noise`` (m/s²/√Hz), ``gyro_bias_sd``
        (rad/s), ``accel_bias_sd`` (m/s²), ``source`` (one line), ``rest_s`` (length of
        the initial rest used, 0 if none).
    """
    imu = as_scenario(scenario).imu
    floor_g = math.radians(float(imu.gyro.noise_density_dps_rthz))
    floor_a = float(imu.accel.noise_density_ug_rthz) * 1e-6 * G0
    rest = _initial_rest(rec)
    f = float(rec.rate_hz)
    if rest is not None:
        sg = np.std(rec.gyro[rest], axis=0)
        sa = np.std(rec.accel[rest], axis=0)
        how = f"noise from the log's initial rest ({rec.time[rest][-1] - rec.time[0]:.1f} s)"
        gb = math.radians(float(imu.gyro.turn_on_bias_dps))
        bias_how = "gyro bias prior: the scenario's residual after a rest calibration"
    else:
        sg = noise_from_second_differences(rec.gyro)
        sa = noise_from_second_differences(rec.accel)
        how = "noise from the log's own second differences (no initial rest; vibration included)"
        gb = RAW_GYRO_BIAS_SD
        bias_how = "gyro bias prior: the MEMS data sheet's tolerance (no rest to calibrate)"
    ng, na = float(np.max(sg)) / math.sqrt(f), float(np.max(sa)) / math.sqrt(f)
    if ng < floor_g or na < floor_a:
        how += " (raised to the scenario's density where lower)"
    return {"gyro_noise": max(ng, floor_g), "accel_noise": max(na, floor_a),
            "gyro_bias_sd": gb, "accel_bias_sd": RAW_ACCEL_BIAS_SD,
            "source": f"{how}; {bias_how}; accelerometer bias prior: the data sheet's tolerance",
            "rest_s": 0.0 if rest is None else float(rec.time[rest][-1] - rec.time[0])}


def file_sensor_model(rec: Recording, notes: list | None = None) -> dict | None:
    """The error model a file carries in its own fields (a simulator's truth), or None.

    For diagnostics only (``*_oracle``).  A field that is negative is taken as its
    magnitude, one that is missing or not finite is ignored; each gets a note naming the
    file's field (appended to ``notes``).  Fields ignored fall back to
    :func:`sensor_model`.
    """
    err = rec.metadata.get("sensor_errors") or {}
    if not err:
        return None
    notes = [] if notes is None else notes
    base = sensor_model(rec)
    out = dict(base)
    used = []
    for fld, key in FILE_FIELDS.items():
        if fld not in err:
            notes.append(f"sensor model: the file has no '{fld}' field; {key} from the log")
            continue
        v = np.asarray(err[fld], float).ravel()
        if v.size == 0 or not np.all(np.isfinite(v)):
            notes.append(f"sensor model: the file's '{fld}' is not finite; ignored, {key} "
                         f"from the log")
            continue
        if np.any(v < 0):
            notes.append(f"sensor model: the file's '{fld}' has a negative entry; its "
                         f"magnitude is used")
        out[key] = float(np.max(np.abs(v)))
        used.append(fld)
    out["source"] = ("the file's own error model (" + ", ".join(used) + ")") if used else \
        base["source"]
    return out
