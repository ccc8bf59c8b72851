"""What a recording says about its IMU: the sensor model the estimators are given (noise
densities and bias SDs, from the recording or a priori) and, on recordings with a full truth,
the realised constant biases and the accelerometer-levelled start.

Shared by the replay and the peer libraries (python-ins is given the same figures).
"""

from __future__ import annotations

import numpy as np

from workbench.core.constants import G0
from workbench.data.recording import Recording

__all__ = ["DEFAULT_SENSOR", "sensor_model", "realised_biases", "levelled_down"]


#: A-priori sensor model when the recording has none (MPU-6050 datasheet, data README):
#: gyro noise density 0.005 deg/s/√Hz, accelerometer 400 µg/√Hz; bias standard
#: deviations 0.5 deg/s (residual after a static calibration) and 50 mg.
DEFAULT_SENSOR = {"gyro_noise": np.deg2rad(0.005), "accel_noise": 400e-6 * G0,
                  "gyro_bias_sd": np.deg2rad(0.5), "accel_bias_sd": 0.05 * G0}


def sensor_model(rec) -> dict:
    """Noise densities N (two-sided S = N²) and bias SDs of a recording's IMU, with their source.

    What python-ins and the closed double deck's in-motion alignment are given.

    NaveGo recordings carry their simulation's error model (``arw``, ``vrw`` in
    rad/s/√Hz and m/s²/√Hz; ``gb_sta``, ``ab_sta``); others get :data:`DEFAULT_SENSOR`.
    """
    err = rec.metadata.get("sensor_errors") or {}
    if all(k in err for k in ("arw", "vrw", "gb_sta", "ab_sta")):
        m = {"gyro_noise": float(np.max(err["arw"])), "accel_noise": float(np.max(err["vrw"])),
             "gyro_bias_sd": float(np.max(err["gb_sta"])),
             "accel_bias_sd": float(np.max(err["ab_sta"]))}
        return {**m, "source": "the recording's sensor error model (arw, vrw, gb_sta, ab_sta)"}
    return {**{k: float(v) for k, v in DEFAULT_SENSOR.items()},
            "source": "a priori MPU-6050 datasheet figures"}


def realised_biases(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """Constant gyro and accelerometer biases of a recording with a full truth (NaveGo).

    True body rate from consecutive reference quaternions,
    ``ω_k = rotvec(q_kᵀ ⊗ q_{k+1})/Δt`` (at mid-interval), true specific force
    ``f = C_nbᵀ(a_n − g_n)`` with ``a_n`` the central difference of the reference
    NED velocity; biases = mean of measured minus true (rad/s, m/s²), shape (3,) each.
    """
    from workbench.core import geometry as kin

    ref = rec.reference
    if ref is None or ref.quaternion is None or ref.track is None or \
            ref.track.velocity_ned is None or not np.array_equal(ref.time, rec.time):
        raise ValueError(f"{rec.name}: realised biases need a truth quaternion and velocity "
                         f"at the IMU samples")
    q = ref.quaternion
    dq = kin.quat_multiply(kin.quat_conjugate(q[:-1]), q[1:])
    dt = np.diff(rec.time)[:, None]
    w_true = kin.quat_to_rotvec(dq) / dt
    w_meas = 0.5 * (rec.gyro[:-1] + rec.gyro[1:])
    bg = np.mean(w_meas - w_true, axis=0)
    v = ref.track.velocity_ned
    a_n = np.gradient(v, rec.time, axis=0)
    a_n[:, 2] -= G0
    C = kin.quat_to_dcm(q)
    f_true = np.einsum("nji,nj->ni", C, a_n)
    ba = np.mean((rec.accel - f_true)[1:-1], axis=0)
    return bg, ba


def levelled_down(rec: Recording) -> np.ndarray:
    """The down a static levelling of the accelerometer gives at the first sample.

    ``d = (g d_ref − b_a)/|g d_ref − b_a|`` (sensor axes, shape (3,)), ``d_ref`` the
    reference down at the first IMU sample, ``b_a`` the realised accelerometer bias
    (:func:`realised_biases`: recordings with a full truth only): the initial tilt of
    a real flight, which carries the accelerometer bias.
    """

    d = G0 * rec.reference_down_imu[0] - realised_biases(rec)[1]
    return d / np.linalg.norm(d)
