"""The paper's compensation formula evaluated in a gyro-propagated (quasi-inertial) frame.

The paper writes the level-1 estimate as ``x̂ = x_GV − F(p)(x_GV − x_AV)`` for
small angles of a nearly level vehicle, where body axes and level axes almost
coincide.  For a sensor that turns through large angles (the BROAD trials, a
hand-held or vibrating device) the linear filter ``F(p)`` must act on vector
components in a frame that does *not* turn with the sensor, or the filter mixes
components as the body rotates (a disturbance at ω appears at ω ± Ω, and the
filter state points the wrong way after a fast rotation).

Frame ``I`` is the sensor frame at the first sample, propagated by the gyros:
``q_k`` (sensor → I) from :func:`workbench.simulation.kinematics.integrate_body_rates`
(coning-corrected, O(dt²)).  In ``I`` the gyro vertical is *constant* — that is
what integrating the gyros means — so with gravity vectors (m/s², pointing down)

.. math::

    x_{GV} = -f_I(t_0), \\qquad x_{AV}(t) = -f_I(t) = -q_k\\, f_b(t)\\, q_k^*,

    \\hat x_I = x_{GV} - F(p)\\,\\bigl(x_{GV} - x_{AV}\\bigr),
    \\qquad \\hat d_b = q_k^*\\, \\frac{\\hat x_I}{|\\hat x_I|}\\, q_k ,

the paper's formula verbatim, per component, with ``F`` discretised by Tustin
(:func:`workbench.simulation.discretize.compensation_sos`: second-order sections,
no loss of DC gain for long ``T``).  Gravity *vectors* are filtered,
not unit vectors: the mean of the specific force over a window is gravity plus
``Δv/Δt`` of the translation, which vanishes for back-and-forth motion, while
the mean of unit vectors does not.

Gyro drift rotates ``I`` slowly against the world, so the true vertical in ``I``
drifts; for a constant rate about a fixed axis that is a ramp in each small-angle
component, which filter (1) rejects in steady state (``1 − F`` has a double zero
at ``p = 0``).  A constant gyro bias known from an initial rest (``gyro_bias``)
is removed first.  There is no turn disconnection and no in-flight calibration in
this form; the linearised transfer function from AV error to estimate is ``F(p)``,
as in the paper's scheme (tested for a non-rotating sensor, where the two forms
coincide exactly).
"""

from __future__ import annotations

import numpy as np
import scipy.signal

from workbench.simulation import discretize
from workbench.simulation.kinematics import integrate_body_rates, quat_to_dcm
from workbench.validate import finite_array, positive

__all__ = ["estimate_inertial", "initial_rest_bias"]


def estimate_inertial(t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, *,
                      filter: str = "paper3", T: float = 1.0,
                      gyro_bias: np.ndarray | None = None) -> np.ndarray:
    """Down vector in the sensor axes from the paper's formula in frame ``I``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniformly spaced sample times (s).
    gyro : ndarray, shape (n, 3)
        Angular rate in the sensor axes (rad/s).
    accel : ndarray, shape (n, 3)
        Specific force in the sensor axes (m/s²).
    filter : str
        Registered compensation filter ``F(p)`` (:mod:`workbench.models.filters`).
    T : float
        Its time constant (s).
    gyro_bias : ndarray, shape (3,), optional
        Constant gyro bias subtracted first (rad/s), e.g. :func:`initial_rest_bias`.

    Returns
    -------
    ndarray, shape (n, 3)
        Unit vector along gravity (down) in the sensor axes.
    """
    t = finite_array("t", t, ndim=1)
    n = t.size
    g = finite_array("gyro", gyro, ndim=2, shape_tail=(3,))
    f = finite_array("accel", accel, ndim=2, shape_tail=(3,))
    if g.shape[0] != n or f.shape[0] != n or n < 2:
        raise ValueError(f"t {t.shape}, gyro {g.shape} and accel {f.shape} must have the same "
                         f"number (>= 2) of samples")
    d = np.diff(t)
    dt = float((t[-1] - t[0]) / (n - 1))
    if not np.all(d > 0) or np.abs(d - dt).max() > 1e-3 * dt:
        raise ValueError("t must be uniformly spaced and increasing")
    positive("T", T)
    if gyro_bias is not None:
        g = g - finite_array("gyro_bias", gyro_bias, ndim=1, shape_tail=(3,))
    if np.any(np.einsum("ij,ij->i", f, f) < 1e-12):
        raise ValueError("accel is (numerically) zero on some samples: no accelerometer vertical")
    C = quat_to_dcm(integrate_body_rates(np.array([1.0, 0.0, 0.0, 0.0]), g, dt))  # sensor -> I
    x_av = -np.einsum("nij,nj->ni", C, f)
    x_gv = x_av[0]
    sos = discretize.compensation_sos(filter, T, dt)
    x = x_gv - scipy.signal.sosfilt(sos, x_gv - x_av, axis=0)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return np.einsum("nji,nj->ni", C, x)


def initial_rest_bias(gyro: np.ndarray, rest: np.ndarray, rate_hz: float,
                      within_s: float = 30.0, min_s: float = 2.0) -> np.ndarray | None:
    """Mean gyro rate over the rest samples of the first ``within_s`` seconds.

    The start-up calibration any IMU user does before moving; causal (it uses
    only samples before the motion starts).  Returns None when there are fewer
    than ``min_s`` seconds of rest there.
    """
    g = finite_array("gyro", gyro, ndim=2, shape_tail=(3,))
    rest = np.asarray(rest, dtype=bool)
    if rest.shape != (g.shape[0],):
        raise ValueError(f"rest must have shape ({g.shape[0]},), got {rest.shape}")
    k = min(g.shape[0], int(round(positive("within_s", within_s) * positive("rate_hz", rate_hz))))
    m = rest[:k]
    if m.sum() < min_s * rate_hz:
        return None
    return g[:k][m].mean(axis=0)
