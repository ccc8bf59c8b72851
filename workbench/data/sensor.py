"""What a recording's truth says about its IMU: on recordings with a full truth, the
realised constant biases and the accelerometer-levelled start.

Diagnostics of the truth (error budgets, the ``*_oracle`` starts): no estimator scored
against that truth is given them.  The sensor model the estimators are given comes from
the log's own samples (:mod:`workbench.data.sensor_model`).
"""

from __future__ import annotations

import numpy as np

from workbench.core.constants import G0
from workbench.data.recording import Recording

__all__ = ["realised_biases", "levelled_down"]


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
