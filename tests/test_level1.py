"""Level-1 estimator (reference and API): truth, statistics, equivalences, turns, bad input."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.signal
from scipy.spatial.transform import Rotation

from workbench.analysis import designs, exact
from workbench.models import filters
from workbench.models.errormodels import noise_model
from workbench.scenario import default_scenario
from workbench.models import discretize
from workbench.estimators import level1

G = 9.80665
#: Every level-1 filter, kf2 designed from the default scenario's noise.
FILTERS = list(designs.level1_filters(noise_model(default_scenario()).level1).values())
ORIENTATIONS = {
    "level": [0.0, 0.0, 1.0],
    "upside_down": [0.0, 0.0, -1.0],         # tilt 180 deg
    "pitch_up_90": [-1.0, 0.0, 0.0],          # nose straight up
    "pitch_down_90": [1.0, 0.0, 0.0],
    "oblique": [0.48, -0.6, -0.64],
}


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def constant_rate_truth(d0, w, t):
    """Exact down vector for a constant body rate: d(t) = exp(-[w t x]) d0 (scipy Rotation)."""
    return Rotation.from_rotvec(-np.outer(t, w)).apply(_unit(d0))


def tilt_error(d_ref, d_est):
    """Small-angle tilt error vector d_ref x d_est (rad), shape (..., 3)."""
    return np.cross(d_ref, d_est)


def euler_truth(t, A, yaw_rate=0.1):
    """Small-angle Euler trajectory phi = A sin, theta = A sin, psi' const; body rates, down."""
    w1, w2 = 2 * np.pi * 0.3, 2 * np.pi * 0.17
    phi, th = A * np.sin(w1 * t), A * np.sin(w2 * t + 1.0)
    dphi, dth = A * w1 * np.cos(w1 * t), A * w2 * np.cos(w2 * t + 1.0)
    dpsi = yaw_rate
    p = dphi - dpsi * np.sin(th)
    q = dth * np.cos(phi) + dpsi * np.sin(phi) * np.cos(th)
    r = -dth * np.sin(phi) + dpsi * np.cos(phi) * np.cos(th)
    return np.stack([p, q, r], -1), level1.down_from_roll_pitch(phi, th)


# --- error-free sensors -------------------------------------------------------

@pytest.mark.parametrize("where", list(ORIENTATIONS))
@pytest.mark.parametrize("w", [[0.3, -0.2, 0.5], [3.0, 1.0, -2.0]])
def test_error_free_constant_rate_reproduces_truth(where, w):
    dt, n = 0.005, 1200
    t = np.arange(n) * dt
    d = constant_rate_truth(ORIENTATIONS[where], w, t)
    gyro = np.tile(w, (n, 1))
    accel = -G * d
    for name in FILTERS:
        for gvc in (True, False):
            for cal in (False, True):
                r = level1.estimate(t, gyro, accel, filter=name, T=0.5, gv_correction=gvc,
                                    calibration=cal, calibration_tau=5.0)
                assert np.max(np.abs(r.down - d)) < 1e-10, (name, gvc, cal)
                assert np.max(np.abs(r.gyro_bias)) < 1e-10
                assert np.max(np.abs(r.gv_down - d)) < 1e-10


def test_error_free_sine_motion_within_trapezoid_bound():
    """Fixed-axis sine rotation: the only error is the trapezoid rule's, dt^3 A Ω^3/12 per step.

    The GV accumulates it (<= n steps' worth); the loop forgets errors older than ~T, so
    the estimate stays below about (T/dt) steps' worth (times a margin of 2 for |1-F| > 1)."""
    dt, n, A, Om = 0.005, 4000, 0.8, 2 * np.pi * 0.5
    t = np.arange(n) * dt
    axis = _unit([0.3, -0.5, 0.8])
    alpha = A * np.sin(Om * t)
    gyro = (A * Om * np.cos(Om * t))[:, None] * axis
    d0 = _unit([0.2, 0.3, -0.9])
    d = Rotation.from_rotvec(-alpha[:, None] * axis).apply(d0)
    local = dt**3 * A * Om**3 / 12
    Tv = 0.5
    for name in ("aperiodic", "paper3", "astatic3"):
        r = level1.estimate(t, gyro, -G * d, filter=name, T=Tv)
        assert np.max(np.abs(r.gv_down - d)) <= n * local
        assert np.max(np.abs(r.down - d)) <= 2 * (Tv / dt) * local


# --- statistics at any orientation ------------------------------------------------

@pytest.mark.parametrize("where", ["upside_down", "pitch_up_90", "oblique"])
@pytest.mark.parametrize("gvc", [True, False])
def test_static_tilt_noise_matches_filtered_av_noise(where, gvc):
    """Static, accel white noise sigma_f: each tilt component has var (sigma_f/g)^2 sum h_k^2."""
    dt, n, R, Tv, sig = 0.01, 1001, 64, 0.3, 0.2
    t = np.arange(n) * dt
    d = _unit(ORIENTATIONS[where])
    rng = np.random.default_rng(7)
    accel = -G * d + sig * rng.standard_normal((R, n, 3))
    gyro = np.zeros((R, n, 3))
    r = level1.estimate(t, gyro, accel, filter="paper3", T=Tv, gv_correction=gvc,
                        initial_down=d)
    F = discretize.compensation("paper3", Tv, dt)
    h = scipy.signal.lfilter(F.b, F.a, np.r_[1.0, np.zeros(2000)])
    var = (sig / G) ** 2 * np.sum(h**2)
    idx = [400, 600, 800, 1000]                       # > 10 correlation times apart
    e = tilt_error(d, r.down[:, idx, :])              # (R, 4, 3), ⊥ d
    # two tangent components per sample
    u1 = _unit(np.cross(d, [0.3, 0.7, 0.1]))
    u2 = np.cross(d, u1)
    x = np.concatenate([e @ u1, e @ u2]).ravel()
    N = x.size
    assert abs(x.mean()) < 4 * np.sqrt(var / N)
    assert np.var(x) / var == pytest.approx(1.0, abs=4 * np.sqrt(2 / N))
    assert np.max(np.abs(e @ d)) < 1e-12                # error is a tilt


# --- gyro bias ----------------------------------------------------------------

def _slowest_time_constant(name, T, tau, cal):
    poly = (level1.calibration_characteristic(name, T, tau) if cal
            else filters.coefficients(name, T)[1])
    return 1.0 / np.min(np.abs(np.roots(poly).real))


def _res(name, k, Tv):
    r = exact.residual(name, k, Tv if filters.resolve(name).parametric else None)
    return r.value if r.bounded else np.inf


@pytest.mark.parametrize("name", FILTERS, ids=lambda s: s.name)
@pytest.mark.parametrize("gvc", [True, False])
@pytest.mark.parametrize("cal", [False, True])
def test_constant_bias_noise_free(name, gvc, cal):
    """Constant gyro bias b, static tilt, no noise.

    * loop form with an integrator (astatism >= 2) or with calibration: the bias estimate
      converges to b⊥ (the tilt-plane part; the heading part is unobservable) and the tilt
      error to zero;
    * loop form, astatism 1, no calibration: tilt error -> the ramp residual c_1/D(0)·b⊥;
    * open-loop form: the free GV cones about b, d_GV(t) = exp(-[b t×]) d, so besides the
      ramp term (residual c_1/D(0)) its second and third derivatives a_2 = |b×(b×d)|,
      a_3 = |b×(b×(b×d))| leave the residuals of a parabola and a cubic;
      with calibration the GV settles y_∞ = τ b⊥ away from the AV and the bias estimate
      is b⊥ referred to the GV's vertical: |b̂ - b⊥| <= 2 τ |b·d| |b⊥|.
    """
    Tv, tau, dt = 0.5, 4.0, 0.01
    t_end = 30 * _slowest_time_constant(name, Tv, tau, cal)
    t = np.arange(int(t_end / dt) + 1) * dt
    n = t.size
    d = _unit([0.3, -0.2, 0.93])
    b = np.array([0.004, -0.006, 0.005])
    bperp = b - (b @ d) * d
    r = level1.estimate(t, np.tile(b, (n, 1)), np.tile(-G * d, (n, 1)), filter=name, T=Tv,
                        gv_correction=gvc, calibration=cal, calibration_tau=tau)
    order = exact.astatism_order(name)
    tilt = np.max(np.abs(tilt_error(d, r.down[-1])))
    a2 = np.linalg.norm(np.cross(b, np.cross(b, d)))
    a3 = np.linalg.norm(np.cross(b, np.cross(b, np.cross(b, d))))
    eps = _res(name, 1, Tv) * bperp if order == 1 else np.zeros(3)
    if gvc and (cal or order >= 2):
        # tilt-plane part exact; the unobservable part along d picks up at most |b| times
        # the largest tilt error of the transient (the increments are ⊥ d̂(t), not ⊥ d)
        err = r.gyro_bias[-1] - bperp
        np.testing.assert_allclose(err - (err @ d) * d, 0.0, atol=1e-6 * np.abs(b).max())
        tilt_max = np.max(np.linalg.norm(tilt_error(d, r.down), axis=-1))
        assert abs(err @ d) <= 2 * np.linalg.norm(b) * tilt_max
        assert tilt < 1e-8
    elif gvc:
        assert np.all(r.gyro_bias == 0.0)
        assert np.max(np.abs(r.down[-1] - level1.rotate(d, eps))) < 3 * np.dot(eps, eps)
    elif cal:
        assert tilt < 1e-8
        assert np.max(np.abs(r.gyro_bias[-1] - bperp)) <= 2 * tau * abs(b @ d) * \
            np.linalg.norm(bperp)
    else:
        assert np.all(r.gyro_bias == 0.0)
        if order == 1:
            bound = 3 * np.dot(eps, eps) + 2 * _res(name, 1, Tv) * a2 * t_end
        else:
            bound = 2 * (_res(name, 2, Tv) * a2 + (_res(name, 3, Tv) * a3 if order == 3 else 0))
        assert np.max(np.abs(r.down[-1] - level1.rotate(d, eps))) < bound


def test_bias_estimate_statistics_match_closed_form():
    """aperiodic + calibration, level, gyro and accel white noise.

    Linearised: β = b - b̂ obeys β (Tτp² + τp + 1) = p ξ_AV - n_g (C = 1/T), so
    Var β = S_a/(2 τ² T) + S_g/(2 τ) with S = σ² dt (two-sided PSD of a sampled white noise).
    """
    dt, Tv, tau, R = 0.01, 1.0, 10.0, 128
    sig_g, sig_f = 0.005, 0.1
    t = np.arange(int(250 / dt) + 1) * dt
    n = t.size
    d = np.array([0.0, 0.0, 1.0])
    b = np.array([0.01, -0.02, 0.03])
    rng = np.random.default_rng(3)
    gyro = b + sig_g * rng.standard_normal((R, n, 3))
    accel = -G * d + sig_f * rng.standard_normal((R, n, 3))
    r = level1.estimate(t, gyro, accel, filter="aperiodic", T=Tv, calibration=True,
                        calibration_tau=tau, diagnostics=False)
    S_a, S_g = (sig_f / G) ** 2 * dt, sig_g**2 * dt
    var = S_a / (2 * tau**2 * Tv) + S_g / (2 * tau)
    beta = (b - r.gyro_bias[:, [-1, -1 - int(60 / dt)], :])[..., :2].ravel()  # x, y; 60 s apart
    N = beta.size
    assert abs(beta.mean()) < 4 * np.sqrt(var / N)
    assert np.var(beta) / var == pytest.approx(1.0, abs=4 * np.sqrt(2 / N))
    # heading-axis component is unobservable at level: kept near its initial value 0
    assert np.max(np.abs(r.gyro_bias[:, -1, 2])) < 0.1 * b[2]


# --- equivalences ---------------------------------------------------------------

@pytest.mark.parametrize("name", FILTERS, ids=lambda s: s.name)
def test_planar_roll_equals_scalar_scheme(name):
    """Roll about x only (rotations commute): the open-loop form is exactly
    x̂ = x_GV - F_d (x_GV - x_AV); the loop form differs by O(e^3) (sin e vs e)."""
    dt, n, Tv = 0.005, 3000, 0.4
    t = np.arange(n) * dt
    rng = np.random.default_rng(11)
    phi = 0.6 * np.sin(2 * np.pi * 0.4 * t)
    p = 0.6 * 2 * np.pi * 0.4 * np.cos(2 * np.pi * 0.4 * t) + 0.02 + 0.01 * rng.standard_normal(n)
    gyro = np.stack([p, 0 * p, 0 * p], -1)
    noise = 0.1 * rng.standard_normal(n)
    accel = -G * level1.down_from_roll_pitch(phi, 0 * phi)
    accel[:, 1] += noise
    x_av = np.arctan2(-accel[:, 1], -accel[:, 2])
    x_gv = x_av[0] + np.r_[0.0, np.cumsum(0.5 * (p[1:] + p[:-1]) * dt)]
    F = discretize.compensation(name, Tv, dt)
    x_hat = x_gv - scipy.signal.lfilter(F.b, F.a, x_gv - x_av)
    off = level1.estimate(t, gyro, accel, filter=name, T=Tv, gv_correction=False)
    on = level1.estimate(t, gyro, accel, filter=name, T=Tv, gv_correction=True)
    assert np.max(np.abs(np.unwrap(off.roll) - x_hat)) < 1e-10
    e_max = np.max(np.abs(x_av - x_hat))
    assert np.max(np.abs(np.unwrap(on.roll) - x_hat)) < e_max**3


@pytest.mark.parametrize("cal", [False, True])
def test_small_angle_equivalence_vector_euler_and_forms(cal):
    """Vector loop form, vector open-loop form and the Euler form agree to second order.

    Every small quantity scales with A: attitude, GV error (bias ∝ A), AV error (disturbing
    acceleration ∝ A g) and the yaw rate (ψ' = 5A rad/s).  The neglected terms are products
    of two of them -- angle², and ψ' T × error (the loop form's C and the open-loop form's
    F act on body-axis components that turn with the heading, differently) -- so the
    differences are <= 2 (A² + ψ' T A) and shrink at least 4-fold when A halves.
    (The bias outputs are not compared: the loop's includes its integrator, -u_I, which
    follows the AV error at first order; the open-loop forms report the calibration only.)
    """
    dt, n, Tv = 0.01, 3000, 0.5
    t = np.arange(n) * dt
    diffs = []
    for A in (0.02, 0.04):
        w, d = euler_truth(t, A, yaw_rate=5 * A)
        gyro = w + A * np.array([0.2, -0.1, 0.15])           # bias ∝ A (rad/s)
        accel = -G * d
        accel[:, 1] += A * G * np.sin(2 * np.pi * 1.3 * t)    # AV disturbance ∝ A
        accel[:, 0] += A * G * 0.5 * np.cos(2 * np.pi * 2.1 * t)
        kw = dict(filter="paper3", T=Tv, calibration=cal, calibration_tau=3.0)
        eu = level1.estimate_euler(t, gyro, accel, **kw)
        on = level1.estimate(t, gyro, accel, gv_correction=True, **kw)
        off = level1.estimate(t, gyro, accel, gv_correction=False, **kw)
        ang = lambda r: np.stack([r.roll, r.pitch])  # noqa: E731
        dd = [np.max(np.abs(ang(on) - ang(eu))), np.max(np.abs(ang(off) - ang(eu))),
              np.max(np.abs(ang(on) - ang(off)))]
        tol = 2 * (A**2 + 5 * A * Tv * A)
        assert max(dd) < tol, (A, dd, tol)
        err = np.max(np.abs(ang(on) - np.stack(level1.roll_pitch(d))))
        assert err > 0.1 * A                                   # the problem is not trivial
        diffs.append(dd)
    for a, b in zip(*diffs, strict=True):
        assert b / a > 3.0                                     # order >= 2 in A
# --- turns and the external acceleration ---------------------------------------

def _turn_case(bias=(0.0, 0.0, 0.0)):
    dt, n = 0.01, 1000
    t = np.arange(n) * dt
    inturn = (t >= 3.0) & (t < 6.0)
    gyro = np.zeros((n, 3))
    gyro[inturn, 2] = 0.5
    gyro += np.asarray(bias)
    d = np.array([0.0, 0.0, 1.0])
    a_lat = np.zeros((n, 3))
    a_lat[inturn, 1] = 2.0                                    # centripetal acceleration, body y
    accel = -G * d + a_lat
    return t, gyro, accel, a_lat, d, inturn


@pytest.mark.parametrize("gvc", [True, False])
def test_turn_disconnection_ignores_av_during_turn(gvc):
    t, gyro, accel, a_lat, d, inturn = _turn_case()
    on = level1.estimate(t, gyro, accel, filter="paper3", T=0.5, gv_correction=gvc,
                         turn_threshold=0.2)
    flag = np.zeros_like(inturn)
    flag[np.flatnonzero(inturn)[0]:np.flatnonzero(inturn)[-1] + 2] = True
    np.testing.assert_array_equal(on.turning, flag)
    assert np.max(np.abs(on.down - d)) < 1e-12
    off = level1.estimate(t, gyro, accel, filter="paper3", T=0.5, gv_correction=gvc)
    assert not off.turning.any()
    assert np.max(np.abs(tilt_error(d, off.down))) > 0.05
    # the level-2 acceleration estimate removes the disturbance instead
    corr = level1.estimate(t, gyro, accel, filter="paper3", T=0.5, gv_correction=gvc,
                           accel_correction=a_lat)
    assert np.max(np.abs(corr.down - d)) < 1e-12


@pytest.mark.parametrize("gvc", [True, False])
def test_turn_holds_bias_and_filter_states(gvc):
    t, gyro, accel, a_lat, d, inturn = _turn_case(bias=(0.01, -0.01, 0.0))
    r = level1.estimate(t, gyro, accel, filter="paper3", T=0.5, gv_correction=gvc,
                        calibration=True, calibration_tau=2.0, turn_threshold=0.2)
    k = np.flatnonzero(r.turning)
    assert k.size > 250
    held = r.gyro_bias[k[0] - 1]
    np.testing.assert_array_equal(r.gyro_bias[k], np.broadcast_to(held, (k.size, 3)))
    assert np.linalg.norm(held[:2]) > 0.005                   # calibration had converged partly
    if gvc:
        # the estimate runs on the gyro minus the held bias estimate, nothing else
        ref = r.down[k[0] - 1]
        dt = t[1] - t[0]
        for i in k:
            ref = level1.rotate(ref, dt * (0.5 * (gyro[i - 1] + gyro[i]) - held))
            assert np.max(np.abs(r.down[i] - ref)) < 1e-12


def _rollin_case(bias=(0.0, 0.0, 0.0)):
    """Level, static sensor (truth d = (0,0,1)); a coordinated-turn-like AV error:
    the AV tilts by atan(2/G) ≈ 11.5° from t = 2 s (roll-in, centripetal acceleration
    along body y) while the yaw rate about d (body z) only starts at t = 3 s; the turn
    lasts until t = 6 s and the AV error until 6.5 s (roll-out)."""
    dt, n = 0.01, 1200
    t = np.arange(n) * dt
    d = np.array([0.0, 0.0, 1.0])
    gyro = np.zeros((n, 3)) + np.asarray(bias, float)
    gyro[(t >= 3.0) & (t < 6.0), 2] += 0.5
    accel = np.tile(-G * d, (n, 1))
    accel[(t >= 2.0) & (t < 6.5), 1] += 2.0
    return t, gyro, accel, d


def _held_propagation(d_start, gyro, b_applied, k0, k1, dt):
    """Hand recursion of a disconnected stretch: d_k = rotate(d_{k-1}, dt (ω̄_k - b)),
    k = k0 .. k1 - 1, starting from d_start = d_{k0-1}; returns the list of d_k."""
    out, ref = [], d_start
    for i in range(k0, k1):
        ref = level1.rotate(ref, dt * (0.5 * (gyro[i - 1] + gyro[i]) - b_applied))
        out.append(ref)
    return np.array(out)


@pytest.mark.parametrize("engine", list(level1.ENGINES))
def test_turn_with_contaminated_integrator_does_not_drift(engine):
    """The roll-in's AV error charges the loop integrator u_I before the yaw rate trips.

    Without calibration u_I is the loop's bias estimate and is held in the turn: the
    estimate turns at ω - b̂ with the reported b̂ = -u_I (hand recursion), so the tilt
    error grows by |u_I| per second.  With calibration the GV runs on the calibrated
    gyros alone (b̂_c, τ = 20 s: charged ~10 times less than u_I): the tilt error stays
    at its value at detection to within |b̂_c| × duration."""
    t, gyro, accel, d = _rollin_case()
    dt = t[1] - t[0]
    kw = dict(filter="paper3", T=0.5, turn_threshold=0.2, engine=engine)
    res = {}
    for cal in (False, True):
        r = level1.estimate(t, gyro, accel, calibration=cal, calibration_tau=20.0, **kw)
        k = np.flatnonzero(r.turning)
        assert t[k[0]] == pytest.approx(3.0) and t[k[-1]] == pytest.approx(6.0)
        held = r.gyro_bias[k[0]]
        np.testing.assert_array_equal(r.gyro_bias[k], np.broadcast_to(held, (k.size, 3)))
        ref = _held_propagation(r.down[k[0] - 1], gyro, held, k[0], k[-1] + 1, dt)
        assert np.max(np.abs(r.down[k] - ref)) < 1e-12
        err = np.linalg.norm(tilt_error(d, r.down[k]), axis=-1)
        res[cal] = (held, err, k.size * dt)
    held, err, dur = res[False]
    assert np.linalg.norm(held[:2]) > 0.02                     # u_I contaminated: > 1 deg/s
    assert err[-1] - err[0] > 0.5 * np.linalg.norm(held[:2]) * dur   # ... and integrated
    held, err, dur = res[True]
    assert np.max(np.abs(err - err[0])) <= np.linalg.norm(held[:2]) * dur + 1e-12
    assert np.max(np.abs(err - err[0])) < 0.15 * (res[False][1][-1] - res[False][1][0])


@pytest.mark.parametrize("engine", list(level1.ENGINES))
@pytest.mark.parametrize("gvc", [True, False])
@pytest.mark.parametrize("cal", [False, True])
def test_rollback_undoes_the_roll_in(engine, gvc, cal):
    """Rollback Δ_r = 1.5 s > the 1 s the AV was wrong before detection: at the onset
    sample k the state is the one after sample k-1-M (M = 150), re-run on the gyros
    alone -- here the truth exactly (no gyro error), while without rollback the roll-in
    left a tilt error; the outputs before k are unchanged."""
    t, gyro, accel, d = _rollin_case()
    dt = t[1] - t[0]
    kw = dict(filter="paper3", T=0.5, gv_correction=gvc, calibration=cal,
              calibration_tau=2.0, turn_threshold=0.2, engine=engine)
    plain = level1.estimate(t, gyro, accel, **kw)
    rb = level1.estimate(t, gyro, accel, turn_rollback=1.5, **kw)
    k = np.flatnonzero(rb.turning)
    k0, M = k[0], 150
    np.testing.assert_array_equal(plain.turning, rb.turning)
    np.testing.assert_array_equal(rb.down[:k0], plain.down[:k0])
    assert np.max(np.abs(tilt_error(d, plain.down[k0]))) > 0.02
    b = rb.gyro_bias[k0 - 1 - M]
    ref = _held_propagation(rb.down[k0 - 1 - M], gyro, b, k0 - M, k[-1] + 1, dt)
    assert np.max(np.abs(rb.down[k0 - M:k[-1] + 1][M:] - ref[M:])) < 1e-12
    assert np.max(np.abs(rb.down[k] - d)) < 1e-12
    np.testing.assert_array_equal(rb.gyro_bias[k], np.broadcast_to(b, (k.size, 3)))
    # never back into an earlier disconnection: a rollback longer than the connected
    # stretch before a second turn stops at the end of the first
    gyro2 = gyro.copy()
    gyro2[(t >= 7.0) & (t < 8.0), 2] += 0.5
    rb2 = level1.estimate(t, gyro2, accel, turn_rollback=5.0, **kw)
    k2 = np.flatnonzero(rb2.turning & (t >= 7.0))[0]
    last = np.flatnonzero(rb2.turning & (t < 7.0))[-1]       # end of the first turn
    ref2 = _held_propagation(rb2.down[last], gyro2, rb2.gyro_bias[last], last + 1, k2 + 1, dt)
    assert np.max(np.abs(rb2.down[k2] - ref2[-1])) < 1e-12


@pytest.mark.parametrize("engine", list(level1.ENGINES))
@pytest.mark.parametrize("gvc", [True, False])
def test_calibration_frozen_across_disconnection_and_holdoff(engine, gvc):
    """Gyro bias (0.01, -0.01, 0) rad/s, calibration converging before the turn.  The
    calibration state is constant from the turn onset until N_h = 100 samples after the
    reconnection (hold-off 1 s) and moves again on the next sample; without hold-off it
    moves right at reconnection."""
    t, gyro, accel, a_lat, d, inturn = _turn_case(bias=(0.01, -0.01, 0.0))
    kw = dict(filter="paper3", T=0.5, gv_correction=gvc, calibration=True,
              calibration_tau=2.0, turn_threshold=0.2, engine=engine)
    r = level1.estimate(t, gyro, accel, calibration_holdoff=1.0, **kw)
    k = np.flatnonzero(r.turning)
    on_again = k[-1] + 1                                      # first connected sample
    frozen = slice(k[0], on_again + 100)
    held = r.gyro_bias[k[0] - 1]
    np.testing.assert_array_equal(r.gyro_bias[frozen],
                                  np.broadcast_to(held, (on_again + 100 - k[0], 3)))
    assert np.all(r.gyro_bias[on_again + 100, :2] != held[:2])
    assert np.all(r.gyro_bias[k[0] - 1, :2] != r.gyro_bias[k[0] - 2, :2])   # moving before
    free = level1.estimate(t, gyro, accel, **kw)
    assert np.all(free.gyro_bias[on_again, :2] != free.gyro_bias[on_again - 1, :2])
    np.testing.assert_array_equal(free.down[:on_again], r.down[:on_again])
    # no hold-off at the start: the calibration moves from the first sample
    assert np.all(r.gyro_bias[1, :2] != 0.0)


@pytest.mark.parametrize("engine", list(level1.ENGINES))
def test_turn_test_lowpass_and_hysteresis(engine):
    """Turn flags equal the hand recursion r̄_k = (1-β) r̄_{k-1} + β r_k (β = 1 - e^{-Δt/τ_t}),
    s_k = |r̄_k| > (r_off if s_{k-1} else r_on), for a level sensor whose yaw rate
    (= the gyro's z rate, d̂ stays (0,0,1)) is a turn plus 'turbulence' that chatters the
    raw test across the threshold."""
    dt, n = 0.01, 1500
    t = np.arange(n) * dt
    d = np.array([0.0, 0.0, 1.0])
    wz = 0.25 * np.clip((t - 3.0) / 2.0, 0.0, 1.0) * (t < 10.0) + 0.12 * np.sin(2 * np.pi * 3 * t)
    gyro = np.zeros((n, 3))
    gyro[:, 2] = wz
    accel = np.tile(-G * d, (n, 1))
    r_on, r_off, tau = 0.1, 0.05, 0.5
    raw = level1.estimate(t, gyro, accel, turn_threshold=r_on, engine=engine)
    assert np.sum(np.diff(raw.turning.astype(int)) == 1) > 10     # chatter
    r = level1.estimate(t, gyro, accel, turn_threshold=r_on, turn_tau=tau, turn_release=r_off,
                        engine=engine)
    beta = -np.expm1(-dt / tau)
    rbar, s = wz[0], abs(wz[0]) > r_on
    flags = [s]
    for k in range(1, n):
        rbar = (1 - beta) * rbar + beta * 0.5 * (wz[k - 1] + wz[k])
        s = abs(rbar) > (r_off if s else r_on)
        flags.append(s)
    np.testing.assert_array_equal(r.turning, flags)
    assert np.sum(np.diff(r.turning.astype(int)) == 1) == 1      # one turn
    assert np.max(np.abs(r.down - d)) < 1e-12


def test_turn_options_validation():
    t, gyro, accel, *_ = _turn_case()
    for kw, match in ((dict(turn_threshold=0.1, turn_release=0.2), "turn_release must not exceed"),
                      (dict(turn_tau=0.0), "turn_tau must be positive"),
                      (dict(turn_rollback=-1.0), "turn_rollback must be non-negative"),
                      (dict(calibration_holdoff=np.inf), "calibration_holdoff")):
        with pytest.raises(ValueError, match=match):
            level1.estimate(t, gyro, accel, **kw)
    for kw in (dict(turn_tau=0.5), dict(turn_rollback=1.0), dict(calibration_holdoff=1.0)):
        with pytest.raises(ValueError, match="not in the Euler form"):
            level1.estimate_euler(t, gyro, accel, **kw)


# --- the acceleration-disturbance gate -------------------------------------------

def _accel_case(a_body, bias=(0.0, 0.0, 0.0)):
    """Level, non-rotating sensor; specific force disturbed by ``a_body`` on [3, 6) s."""
    dt, n = 0.01, 1000
    t = np.arange(n) * dt
    hit = (t >= 3.0) & (t < 6.0)
    d = np.array([0.0, 0.0, 1.0])
    accel = np.tile(-G * d, (n, 1))
    accel[hit] += np.asarray(a_body, float)
    gyro = np.zeros((n, 3)) + np.asarray(bias)
    return t, gyro, accel, d, hit


@pytest.mark.parametrize("gvc", [True, False])
def test_accel_gate_cuts_av_where_norm_departs_from_g(gvc):
    # |f| - g = sqrt(2² + (G+2)²) - G ≈ 2.2 m/s² > 1 on the disturbed interval, 0 elsewhere
    t, gyro, accel, d, hit = _accel_case((2.0, 0.0, -2.0))
    r = level1.estimate(t, gyro, accel, filter="paper3", T=0.5, gv_correction=gvc,
                        accel_gate=1.0)
    np.testing.assert_array_equal(r.gated, hit)
    assert not r.turning.any()
    assert np.max(np.abs(r.down - d)) < 1e-12                 # states held: truth throughout
    off = level1.estimate(t, gyro, accel, filter="paper3", T=0.5, gv_correction=gvc)
    assert not off.gated.any() and np.max(np.abs(tilt_error(d, off.down))) > 0.05


@pytest.mark.parametrize("gvc", [True, False])
def test_angle_gate_catches_horizontal_acceleration(gvc):
    # horizontal 2 m/s²: |f| - g ≈ a²/(2g) = 0.2 m/s² (second order), AV tilt atan(2/G) = 11.5°
    t, gyro, accel, d, hit = _accel_case((2.0, 0.0, 0.0))
    mag = level1.estimate(t, gyro, accel, filter="paper3", T=0.5, gv_correction=gvc,
                          accel_gate=0.25)
    assert not mag.gated.any()
    ang = level1.estimate(t, gyro, accel, filter="paper3", T=0.5, gv_correction=gvc,
                          angle_gate=np.deg2rad(10.0))
    np.testing.assert_array_equal(ang.gated, hit)
    assert np.max(np.abs(ang.down - d)) < 1e-12


@pytest.mark.parametrize("gvc", [True, False])
def test_gate_holds_calibration_like_a_turn(gvc):
    """Gate cut: every state held.  Without calibration the estimate runs on the gyro
    minus the reported (held) bias b̂_0 - u_I (hand recursion); with calibration the
    reported calibration state is frozen and the applied rate b̂_c - u_I is a held
    constant: for a constant gyro rate d_i = R d_{i-1} with one rotation R, so every
    step has the same length |(R - I) R^{i-1} d| = |(R - I) d|."""
    t, gyro, accel, d, hit = _accel_case((0.0, 0.0, -3.0), bias=(0.01, -0.01, 0.0))
    for cal in (True, False):
        r = level1.estimate(t, gyro, accel, filter="paper3", T=0.5, gv_correction=gvc,
                            calibration=cal, calibration_tau=2.0, accel_gate=1.0)
        k = np.flatnonzero(r.gated)
        np.testing.assert_array_equal(r.gated, hit)
        held = r.gyro_bias[k[0] - 1]
        np.testing.assert_array_equal(r.gyro_bias[k], np.broadcast_to(held, (k.size, 3)))
        if cal or gvc:
            assert np.linalg.norm(held[:2]) > 0.005
        if gvc and not cal:
            ref = r.down[k[0] - 1]
            for i in k:
                ref = level1.rotate(ref, 0.01 * (0.5 * (gyro[i - 1] + gyro[i]) - held))
                assert np.max(np.abs(r.down[i] - ref)) < 1e-12
        if gvc and cal:
            step = np.linalg.norm(np.diff(r.down[k[0] - 1:k[-1] + 1], axis=0), axis=-1)
            assert step[0] > 1e-6
            assert np.max(np.abs(step - step[0])) < 1e-12


def test_gate_timeout_recovers_from_lock_out_with_calibration_frozen():
    """A 30° wrong start and a 10° angle gate lock the AV out for good; the timeout
    reconnects after N samples, the estimate converges, and the calibration state
    (open-loop form: the reported bias) stays frozen while the gate condition holds."""
    t, gyro, accel, d, _ = _accel_case((0.0, 0.0, 0.0))
    d0 = level1.down_from_roll_pitch(np.deg2rad(30.0), 0.0)
    kw = dict(filter="paper3", T=0.5, gv_correction=False, calibration=True,
              calibration_tau=2.0, angle_gate=np.deg2rad(10.0), initial_down=d0)
    locked = level1.estimate(t, gyro, accel, **kw)
    assert locked.gated[1:].all()
    assert np.max(np.abs(locked.down - d0)) < 1e-12
    r = level1.estimate(t, gyro, accel, gate_timeout=0.5, **kw)
    N = 50
    np.testing.assert_array_equal(r.gated[1:N + 1], True)
    assert not r.gated[N + 1] and not r.gated[-300:].any()
    err = tilt_error(d, r.down)
    assert np.max(np.abs(err[-100:])) < 0.01 < np.deg2rad(10.0) < np.abs(err[N + 1]).max()
    # the bias state moves only once the estimate is back within the gate
    inside = np.argmax(np.rad2deg(np.linalg.norm(err, axis=-1)) < 10.0)
    assert inside > N + 1
    np.testing.assert_array_equal(r.gyro_bias[:inside], 0.0)
    assert np.max(np.abs(r.gyro_bias[inside + 1:])) > 1e-4


def test_gate_signal_follows_rotation_and_averages_vibration():
    """Under pure rotation f̄ = f (rotation-compensated low-pass): no gate fires even
    with tight gates; a 50 Hz vibration fires the raw gate but not the filtered one."""
    dt, n = 0.005, 2000
    t = np.arange(n) * dt
    w = np.stack([3.0 * np.sin(2 * np.pi * 0.5 * t), 2.0 * np.cos(2 * np.pi * 0.3 * t),
                  1.0 + 0 * t], -1)
    d = np.empty((n, 3))
    d[0] = [0.3, 0.1, 0.95]
    d[0] /= np.linalg.norm(d[0])
    for k in range(1, n):
        d[k] = level1.rotate(d[k - 1], 0.5 * dt * (w[k - 1] + w[k]))
    accel = -G * d
    r = level1.estimate(t, w, accel, filter="paper3", T=0.5, accel_gate=1e-6,
                        angle_gate=1e-5, gate_tau=1.0)
    assert not r.gated.any()
    vib = accel.copy()
    vib[:, 2] += 3.0 * np.sin(2 * np.pi * 50.0 * t)
    raw = level1.estimate(t, w, vib, filter="paper3", T=0.5, accel_gate=1.0)
    assert raw.gated.mean() > 0.3
    lp = level1.estimate(t, w, vib, filter="paper3", T=0.5, accel_gate=1.0, gate_tau=0.2)
    assert not lp.gated.any()


def test_gate_validation_and_euler_form():
    t, gyro, accel, d, _ = _accel_case((0.0, 0.0, 0.0))
    for kw, match in ((dict(accel_gate=-1.0), "accel_gate must be positive"),
                      (dict(angle_gate=4.0), "angle_gate must be below pi"),
                      (dict(gate_timeout=0.0), "gate_timeout must be positive"),
                      (dict(gate_tau=np.nan), "gate_tau"),
                      (dict(gravity=0.0), "gravity must be positive")):
        with pytest.raises(ValueError, match=match):
            level1.estimate(t, gyro, accel, **kw)
    with pytest.raises(ValueError, match="accel_gate=1.0: the gates"):
        level1.estimate_euler(t, gyro, accel, accel_gate=1.0)
    assert level1.Level1Config().accel_gate is None                 # off by default


# --- shapes, conventions, checks ------------------------------------------------

def test_leading_axes_are_independent_runs():
    dt, n = 0.01, 500
    t = np.arange(n) * dt
    rng = np.random.default_rng(5)
    gyro = 0.01 * rng.standard_normal((2, 3, n, 3))
    accel = np.array([0.5, -1.0, -G]) + 0.1 * rng.standard_normal((2, 3, n, 3))
    r = level1.estimate(t, gyro, accel, calibration=True, turn_threshold=0.02)
    assert r.down.shape == (2, 3, n, 3) and r.roll.shape == (2, 3, n)
    assert r.turning.shape == (2, 3, n) and r.turning.dtype == bool
    one = level1.estimate(t, gyro[1, 2], accel[1, 2], calibration=True, turn_threshold=0.02)
    np.testing.assert_array_equal(one.down, r.down[1, 2])
    np.testing.assert_array_equal(one.gyro_bias, r.gyro_bias[1, 2])


def test_roll_pitch_conventions():
    rng = np.random.default_rng(0)
    f = rng.standard_normal((100, 3)) * 5
    roll, pitch = level1.roll_pitch(level1.down_from_specific_force(f))
    np.testing.assert_allclose(roll, np.arctan2(-f[:, 1], -f[:, 2]), atol=1e-14)
    np.testing.assert_allclose(pitch, np.arctan2(f[:, 0], np.hypot(f[:, 1], f[:, 2])), atol=1e-14)
    d = level1.down_from_roll_pitch(roll, pitch)
    np.testing.assert_allclose(d, level1.down_from_specific_force(f), atol=1e-14)
    # FRD: right wing down (roll > 0) puts gravity towards +y; nose up puts it towards -x
    assert level1.down_from_roll_pitch(0.1, 0.0)[1] > 0
    assert level1.down_from_roll_pitch(0.0, 0.1)[0] < 0


def test_euler_form_guards_pitch_90():
    dt, n = 0.01, 400
    t = np.arange(n) * dt
    w = np.array([0.0, 0.5, 0.0])                            # pitch up at 0.5 rad/s
    d = constant_rate_truth([0.0, 0.0, 1.0], w, t)
    with pytest.raises(ValueError, match=r"sample \d+ .*exceeds pitch_limit"):
        level1.estimate_euler(t, np.tile(w, (n, 1)), -G * d)
    # the vector form passes through pitch 90 (t = pi s) without trouble
    r = level1.estimate(t, np.tile(w, (n, 1)), -G * d)
    assert np.max(np.abs(r.down - d)) < 1e-10


def test_short_time_constant_warns():
    t = np.arange(100) * 0.01
    with pytest.warns(RuntimeWarning, match="sample periods"):
        level1.estimate(t, np.zeros((100, 3)), np.tile([0, 0, -G], (100, 1)), T=0.02)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        level1.estimate(t, np.zeros((100, 3)), np.tile([0, 0, -G], (100, 1)), T=1.0)


@pytest.mark.parametrize("mutate, match", [
    (lambda a: a["gyro"].__setitem__((5, 1), np.nan), "gyro contains 1 non-finite"),
    (lambda a: a["accel"].__setitem__((7, 2), np.inf), "accel contains 1 non-finite"),
    (lambda a: a.__setitem__("gyro", a["gyro"][:, :2]), "gyro must have shape"),
    (lambda a: a.__setitem__("accel", a["accel"][:-1]), r"accel must have shape .*n = len\(t\)"),
    (lambda a: a.__setitem__("accel", np.stack([a["accel"]] * 2)), "same shape"),
    (lambda a: a["t"].__setitem__(50, a["t"][50] + 0.004), "uniformly sampled"),
    (lambda a: a["t"].__setitem__(50, a["t"][48]), "strictly increasing"),
    (lambda a: a.__setitem__("t", a["t"][:1]), "at least 2 samples|must have shape"),
    (lambda a: a["accel"].__setitem__(30, 0.0), "zero norm at sample 30"),
    (lambda a: a.__setitem__("T", 0.0), "T must be positive"),
    (lambda a: a.__setitem__("T", -1.0), "T must be positive"),
    (lambda a: a.__setitem__("filter", "paper4"), "unknown filter 'paper4'.*did you mean 'paper3'"),
    (lambda a: a.__setitem__("engine", "slow"), "unknown engine 'slow'"),
    (lambda a: a.__setitem__("turn_threshold", -0.1), "turn_threshold must be positive"),
    (lambda a: a.update(calibration=True, calibration_tau=0.2), "calibration_tau=0.2 .*unstable"),
    (lambda a: a.update(calibration=True, calibration_tau=0.0), "calibration_tau must be positive"),
    (lambda a: a.__setitem__("accel_correction", np.zeros((3, 3))), "accel_correction"),
    (lambda a: a.__setitem__("gv_correction", "yes"), "gv_correction must be True or False"),
])
@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_bad_input_raises_value_error_naming_it(mutate, match, engine):
    n = 100
    args = dict(t=np.arange(n) * 0.01, gyro=np.zeros((n, 3)),
                accel=np.tile([0.0, 0.0, -G], (n, 1)), filter="paper3", T=0.5, engine=engine)
    mutate(args)
    with pytest.raises(ValueError, match=match):
        level1.estimate(**args)


def test_config_from_scenario():
    from workbench.scenario import load_scenario

    cfg = level1.config_from_scenario(load_scenario())
    assert filters.resolve(cfg.filter).name in designs.level1_names() and cfg.T > 0
    assert cfg.calibration_tau > 0
    if cfg.turn_threshold is not None:
        assert cfg.turn_threshold < 1.0                       # rad/s, converted from deg/s
    assert level1.config_from_scenario(load_scenario(), T=2.0).T == 2.0
    sc = load_scenario().overlay(
        {"level1": {"T": 2.0, "gate": {"enabled": True, "accel_gate_mps2": 1.5,
                                       "angle_gate_deg": 20.0, "timeout_s": 5.0,
                                       "gate_tau": 0.07}}})
    g = level1.config_from_scenario(sc)
    assert g.accel_gate == 1.5 and g.angle_gate == pytest.approx(np.deg2rad(20.0))
    assert g.gate_timeout == 5.0 and g.gate_tau == 0.07 and g.T == 2.0
    sc = sc.overlay({"level1": {"gate": {"enabled": False}}})
    assert level1.config_from_scenario(sc).accel_gate is None
    assert level1.config_from_scenario(sc).gate_tau is None       # gate off: none of its keys
    sc = sc.overlay({"level1": {
        "turns": {"enabled": True, "yaw_rate_threshold_dps": 5.0, "lowpass_s": 0.5,
                  "release_dps": 2.5, "rollback_s": 2.0},
        "calibration": {"enabled": True, "tau": 20.0, "holdoff_s": 10.0}}})
    c = level1.config_from_scenario(sc)
    assert c.turn_threshold == pytest.approx(np.deg2rad(5.0)) and c.turn_tau == 0.5
    assert c.turn_release == pytest.approx(np.deg2rad(2.5)) and c.turn_rollback == 2.0
    assert c.calibration and c.calibration_holdoff == 10.0
    sc = sc.overlay({"level1": {"turns": {"enabled": False}}})
    c = level1.config_from_scenario(sc)
    assert c.turn_threshold is None and c.turn_rollback == 0.0 and c.turn_tau is None
