"""Flat-Earth NED strapdown (:mod:`workbench.simulation.strapdown`).

Closed forms and identities: the truth's specific force and attitude give back the
truth's trajectory (to the trapezoidal rule's error), a roll error δφ at rest
gives the lateral acceleration ``g·sin δφ`` (the path by which level-1 errors reach
level 2), and the compiled kernel equals the vectorised formula it replaced.
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.scenario import load_scenario
from workbench.simulation.flight import flight_from_scenario
from workbench.core.geometry import euler_to_dcm
from workbench.core.constants import G0
from workbench.simulation.strapdown import strapdown_ned


def _vectorised(dt, accel, euler, r0, v0, g=G0):
    """The (runs, n, 3, 3)-DCM numpy form: v = v0 + cumsum(trapezoid(C f + g))."""
    a_n = np.einsum("...ij,...j->...i", euler_to_dcm(euler), accel)
    a_n[..., 2] += g
    v = np.empty_like(a_n)
    v[..., 0, :] = 0.0
    v[..., 1:, :] = np.cumsum(0.5 * dt * (a_n[..., 1:, :] + a_n[..., :-1, :]), axis=-2)
    v += np.asarray(v0, dtype=float)[..., None, :]
    r = np.empty_like(v)
    r[..., 0, :] = 0.0
    r[..., 1:, :] = np.cumsum(0.5 * dt * (v[..., 1:, :] + v[..., :-1, :]), axis=-2)
    r += np.asarray(r0, dtype=float)[..., None, :]
    return r, v


@pytest.fixture(scope="module")
def truth():
    return flight_from_scenario(load_scenario(None), seed=3, turbulence=False)


def test_truth_in_gives_the_truth_trajectory_back(truth):
    """Ideal sensors and attitude: the only error is the trapezoidal rule's, O(dt²)."""
    r, v = strapdown_ned(truth.dt, truth.specific_force, truth.attitude,
                         truth.position[0], truth.velocity[0])
    span = np.ptp(truth.position, axis=0).max()
    assert np.abs(v - truth.velocity).max() < 0.05          # m/s over a 600 s mission
    assert np.abs(r - truth.position).max() < 1e-3 * span   # < 0.1 % of the flown span
    # halving the step shrinks the error about fourfold would need a second truth; the
    # first seconds, level and unaccelerated, are exact to rounding instead:
    k = int(5.0 / truth.dt)
    assert np.abs(v[:k] - truth.velocity[:k]).max() < 1e-9


def test_roll_error_at_rest_gives_g_sin_droll_east(truth):
    """At rest, level, f_b = [0, 0, -g]; a roll estimate δφ rotates it into
    C_nb f + g = [0, g sin δφ, g (1 - cos δφ)]: east position ½ g sin δφ t²."""
    n, dt, d = 2001, 0.005, np.radians(0.5)
    f = np.tile([0.0, 0.0, -G0], (n, 1))
    euler = np.tile([d, 0.0, 0.0], (n, 1))
    r, v = strapdown_ned(dt, f, euler, np.zeros(3), np.zeros(3))
    t = np.arange(n) * dt
    np.testing.assert_allclose(v[:, 1], G0 * np.sin(d) * t, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r[:, 1], 0.5 * G0 * np.sin(d) * t**2, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(v[:, 2], G0 * (1 - np.cos(d)) * t, rtol=1e-9, atol=1e-15)
    assert np.abs(v[:, 0]).max() < 1e-15


def test_kernel_equals_the_vectorised_form_for_any_batch_shape():
    rng = np.random.default_rng(7)
    dt = 0.005
    accel = rng.standard_normal((2, 3, 500, 3)) + [0.0, 0.0, -G0]
    euler = rng.uniform(-np.pi, np.pi, (2, 3, 500, 3))        # any attitude, yaw included
    r0, v0 = rng.standard_normal((2, 3, 3)), 20 * rng.standard_normal((3,))
    r, v = strapdown_ned(dt, accel, euler, r0, v0)
    rr, vv = _vectorised(dt, accel, euler, r0, v0)
    assert r.shape == v.shape == accel.shape
    np.testing.assert_allclose(v, vv, rtol=0, atol=1e-11)
    np.testing.assert_allclose(r, rr, rtol=0, atol=1e-11)
    # one run alone equals the same run in the batch
    r1, v1 = strapdown_ned(dt, accel[1, 2], euler[1, 2], r0[1, 2], v0)
    assert np.array_equal(r1, r[1, 2]) and np.array_equal(v1, v[1, 2])
    # initial states broadcast over one shared measurement series
    r4, v4 = strapdown_ned(dt, accel[0, 0], euler[0, 0], np.zeros(3), v0 + np.arange(4)[:, None])
    assert r4.shape == (4, 500, 3)
    np.testing.assert_allclose(v4[3] - v4[0], 3.0, rtol=0, atol=1e-9)


@pytest.mark.parametrize("kw, needle", [
    ({"dt": 0.0}, "dt"),
    ({"accel": np.full((10, 3), np.nan)}, "accel"),
    ({"euler": np.zeros((9, 3))}, "shapes do not match"),
    ({"accel": np.zeros((10, 2))}, "accel"),
    ({"r0": np.zeros(2)}, "shapes do not match"),
    ({"v0": np.zeros((4, 2))}, "shapes do not match"),
])
def test_bad_input_is_a_value_error_naming_it(kw, needle):
    args = {"dt": 0.01, "accel": np.zeros((10, 3)), "euler": np.zeros((10, 3)),
            "r0": np.zeros(3), "v0": np.zeros(3)} | kw
    with pytest.raises(ValueError, match=needle):
        strapdown_ned(**args)
