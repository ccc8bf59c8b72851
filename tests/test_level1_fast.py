"""The numba core equals the reference recursion (max abs difference <= 1e-9 rad)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from workbench.analysis import designs
from workbench.models.errormodels import noise_model
from workbench.scenario import default_scenario
from workbench.estimators import level1

G = 9.80665
#: Every level-1 filter, kf2 designed from the default scenario's noise.
FILTERS = list(designs.level1_filters(noise_model(default_scenario()).level1).values())
TOL = 1e-9


@pytest.fixture(scope="module")
def motion():
    """Two noisy runs through large attitudes, fast and slow rates, yaw rate crossing 0.6 rad/s."""
    dt, n = 0.005, 800
    t = np.arange(n) * dt
    rng = np.random.default_rng(2024)
    w = np.stack([1.5 * np.sin(2 * np.pi * 0.7 * t),                # up to 0.0075 rad/step
                  8.0 * np.sin(2 * np.pi * 0.25 * t) ** 3,          # trig branch of Rodrigues
                  0.6 + 0.5 * np.sin(2 * np.pi * 0.5 * t)], -1)     # turns on and off
    # truth down vector by exact small steps, then sensors with bias, noise, disturbance
    d = np.empty((n, 3))
    d[0] = [0.2, -0.3, 0.93]
    d[0] /= np.linalg.norm(d[0])
    for k in range(1, n):
        d[k] = level1.rotate(d[k - 1], 0.5 * dt * (w[k - 1] + w[k]))
    gyro = w + np.array([0.02, -0.03, 0.01]) + 0.01 * rng.standard_normal((2, n, 3))
    accel = -G * d + 0.3 * rng.standard_normal((2, n, 3))
    accel[..., 0] += 1.5 * np.sin(2 * np.pi * 1.1 * t)            # linear acceleration
    return t, gyro, accel


@pytest.mark.parametrize("name", FILTERS, ids=lambda s: s.name)
@pytest.mark.parametrize("gvc", [True, False])
@pytest.mark.parametrize("cal", [False, True])
@pytest.mark.parametrize("thr", [None, 0.6])
def test_fast_equals_reference(motion, name, gvc, cal, thr):
    t, gyro, accel = motion
    kw = dict(filter=name, T=0.4, gv_correction=gvc, calibration=cal, calibration_tau=3.0,
              turn_threshold=thr)
    fast = level1.estimate(t, gyro, accel, engine="fast", **kw)
    ref = level1.estimate(t, gyro, accel, engine="reference", **kw)
    assert np.max(np.abs(fast.down - ref.down)) <= TOL
    assert np.max(np.abs(fast.gyro_bias - ref.gyro_bias)) <= TOL
    np.testing.assert_array_equal(fast.turning, ref.turning)
    assert np.max(np.abs(fast.gv_down - ref.gv_down)) <= TOL
    assert np.max(np.abs(fast.av_down - ref.av_down)) <= 1e-15
    if thr is not None:
        assert 0.05 < ref.turning.mean() < 0.95                 # both regimes exercised
    if cal:
        assert np.max(np.abs(ref.gyro_bias)) > 1e-3             # calibration did something


@pytest.mark.parametrize("gate", [dict(accel_gate=0.5), dict(angle_gate=0.1),
                                  dict(accel_gate=0.5, gate_tau=0.1),
                                  dict(angle_gate=0.05, accel_gate=1.0, gate_tau=0.05,
                                       gate_timeout=0.2)])
@pytest.mark.parametrize("gvc", [True, False])
@pytest.mark.parametrize("thr", [None, 0.6])
def test_fast_equals_reference_with_gates(motion, gate, gvc, thr):
    t, gyro, accel = motion
    kw = dict(filter="paper3", T=0.4, gv_correction=gvc, calibration=True, calibration_tau=3.0,
              turn_threshold=thr, **gate)
    fast = level1.estimate(t, gyro, accel, engine="fast", **kw)
    ref = level1.estimate(t, gyro, accel, engine="reference", **kw)
    assert np.max(np.abs(fast.down - ref.down)) <= TOL
    assert np.max(np.abs(fast.gyro_bias - ref.gyro_bias)) <= TOL
    np.testing.assert_array_equal(fast.gated, ref.gated)
    np.testing.assert_array_equal(fast.turning, ref.turning)
    assert 0.05 < ref.gated.mean() < 0.95                       # both regimes exercised
    if "gate_timeout" in gate:                                  # the timeout reconnected
        c = ref.gated.astype(int)
        assert not np.all(c[1:] >= c[:-1])


def test_fast_with_external_correction_and_initial_state(motion):
    t, gyro, accel = motion
    corr = 0.5 * np.ones_like(accel)
    kw = dict(filter="paper3", T=0.4, calibration=True, calibration_tau=3.0,
              accel_correction=corr, initial_bias=[0.01, 0.0, -0.01],
              initial_down=[0.0, 0.0, 1.0])
    fast = level1.estimate(t, gyro, accel, engine="fast", **kw)
    ref = level1.estimate(t, gyro, accel, engine="reference", **kw)
    assert np.max(np.abs(fast.down - ref.down)) <= TOL
    assert np.max(np.abs(fast.gyro_bias - ref.gyro_bias)) <= TOL


def test_parallel_runs_equal_serial(motion):
    """R > 1 uses the prange kernel, R = 1 the serial one: identical per-run numbers."""
    t, gyro, accel = motion
    both = level1.estimate(t, gyro, accel, calibration=True, turn_threshold=0.6)
    for r in range(2):
        one = level1.estimate(t, gyro[r], accel[r], calibration=True, turn_threshold=0.6)
        np.testing.assert_array_equal(one.down, both.down[r])
        np.testing.assert_array_equal(one.gyro_bias, both.gyro_bias[r])


def test_diagnostics_off_skips_gv_and_av(motion):
    t, gyro, accel = motion
    r = level1.estimate(t, gyro, accel, diagnostics=False)
    assert r.gv_down is None and r.av_down is None
    full = level1.estimate(t, gyro, accel)
    np.testing.assert_array_equal(r.down, full.down)
    with pytest.raises(ValueError, match="diagnostics=True"):
        _ = r.gv_roll


@pytest.mark.parametrize("name", ["paper3", "astatic3", "butter2"])
@pytest.mark.parametrize("gvc", [True, False])
@pytest.mark.parametrize("cal", [False, True])
@pytest.mark.parametrize("gate", [{}, dict(angle_gate=0.05, accel_gate=1.0, gate_timeout=0.2)])
def test_fast_equals_reference_turn_options(motion, name, gvc, cal, gate):
    """Low-passed turn test with hysteresis, rollback at the onsets, calibration hold-off."""
    t, gyro, accel = motion
    kw = dict(filter=name, T=0.4, gv_correction=gvc, calibration=cal, calibration_tau=3.0,
              turn_threshold=0.6, turn_tau=0.1, turn_release=0.4, calibration_holdoff=0.2,
              **gate)
    fast = level1.estimate(t, gyro, accel, engine="fast", turn_rollback=0.3, **kw)
    ref = level1.estimate(t, gyro, accel, engine="reference", turn_rollback=0.3, **kw)
    assert np.max(np.abs(fast.down - ref.down)) <= TOL
    assert np.max(np.abs(fast.gyro_bias - ref.gyro_bias)) <= TOL
    np.testing.assert_array_equal(fast.turning, ref.turning)
    np.testing.assert_array_equal(fast.gated, ref.gated)
    assert np.sum(np.diff(ref.turning.astype(int), axis=-1) == 1) >= 2   # several onsets
    no_rb = level1.estimate(t, gyro, accel, engine="reference", **kw)
    assert np.max(np.abs(no_rb.down - ref.down)) > 1e-6                  # rollback acted


@pytest.mark.parametrize("gonly", [True, False])
@pytest.mark.parametrize("cal", [False, True])
def test_fast_equals_reference_turn_gyros_only(motion, gonly, cal):
    """Turns on the gyros alone (u_I not applied) or with the held u_I, either engine."""
    t, gyro, accel = motion
    kw = dict(filter="paper3", T=0.4, calibration=cal, calibration_tau=3.0, turn_threshold=0.6,
              turn_tau=0.1, turn_release=0.4, turn_rollback=0.3, turn_gyros_only=gonly)
    fast = level1.estimate(t, gyro, accel, engine="fast", **kw)
    ref = level1.estimate(t, gyro, accel, engine="reference", **kw)
    assert np.max(np.abs(fast.down - ref.down)) <= TOL
    assert np.max(np.abs(fast.gyro_bias - ref.gyro_bias)) <= TOL
    other = level1.estimate(t, gyro, accel, engine="reference",
                            **{**kw, "turn_gyros_only": not gonly})
    assert np.max(np.abs(other.down - ref.down)) > 1e-9  # the option acts in the turns


def test_turn_gyros_only_defaults_to_the_calibration_flag():
    assert level1.Level1Config(calibration=True).validated().turn_gyros_only is True
    assert level1.Level1Config(calibration=False).validated().turn_gyros_only is False
    with pytest.raises(ValueError, match="turn_gyros_only"):
        level1.Level1Config(turn_gyros_only="yes").validated()


@pytest.mark.parametrize("cal", [False, True])
def test_av_invalid_samples_are_cut_like_a_gate(motion, cal):
    """Flagged samples (e.g. a clipped accelerometer) never reach the compensation."""
    t, gyro, accel = motion
    bad = np.zeros(t.size, bool)
    bad[t.size // 3: t.size // 2] = True
    kw = dict(filter="paper3", T=0.4, calibration=cal, calibration_tau=3.0)
    fast = level1.estimate(t, gyro, accel, engine="fast", av_invalid=bad, **kw)
    ref = level1.estimate(t, gyro, accel, engine="reference", av_invalid=bad, **kw)
    assert np.max(np.abs(fast.down - ref.down)) <= TOL
    np.testing.assert_array_equal(fast.gated[..., bad], True)
    np.testing.assert_array_equal(ref.gated[..., bad], True)
    # garbage accelerometer readings on the flagged samples change nothing
    junk = accel.copy()
    junk[..., bad, :] = [50.0, -30.0, 20.0]
    again = level1.estimate(t, gyro, junk, engine="fast", av_invalid=bad, **kw)
    np.testing.assert_array_equal(again.down, fast.down)
    with pytest.raises(ValueError, match="av_invalid"):
        level1.estimate(t, gyro, accel, av_invalid=bad[:10], **kw)


def test_compiled_parameters_are_built_once_without_sentinels():
    """Level1Params: switches as bools, values in closed form, shared by both engines."""
    from workbench.estimators.level1.plan import compile_params

    dt = 0.005
    off = compile_params(level1.Level1Config().validated(), dt)
    assert not (off.turn or off.accel_gate or off.angle_gate or off.timeout)
    assert off.turn_beta == 1.0 and off.gate_alpha == 1.0 and off.rollback == 0
    assert off.loop and off.sos.shape == (0, 6) and off.k.size >= 1     # paper3: one integrator
    cfg = level1.Level1Config(calibration=True, calibration_tau=20.0, turn_threshold=0.1,
                              turn_tau=0.5, turn_rollback=1.0, calibration_holdoff=0.3,
                              accel_gate=1.5, angle_gate=0.2, gate_timeout=0.0001,
                              gate_tau=0.25).validated()
    p = compile_params(cfg, dt)
    assert p.turn and p.turn_on == 0.1 and p.turn_off == 0.1        # release defaults to r_on
    assert p.turn_beta == pytest.approx(1.0 - np.exp(-dt / 0.5), rel=1e-15)
    assert p.gate_alpha == pytest.approx(1.0 - np.exp(-dt / 0.25), rel=1e-15)
    assert (p.rollback, p.holdoff, p.timeout_samples) == (200, 60, 1)  # timeout at least 1
    assert p.kcal == pytest.approx(dt / 20.0, rel=1e-15) and p.gyros_only
    assert p.cos_angle == pytest.approx(np.cos(0.2), rel=1e-15) and p.accel_limit == 1.5
    open_loop = compile_params(replace(cfg, gv_correction=False).validated(), dt)
    assert not open_loop.loop and open_loop.k.size == 0 and open_loop.sos.shape[1] == 6
    # F_d(1) = 1 for the sections the open-loop form runs
    import scipy.signal
    _, h = scipy.signal.sosfreqz(open_loop.sos, worN=[0.0])
    assert abs(h[0] - 1.0) < 1e-12
