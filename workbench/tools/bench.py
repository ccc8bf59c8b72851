"""Throughput benchmarks: the estimators against a baseline measured in the same process.

Every speed is ``samples / best wall time`` over ``repeats`` timings
(``time.perf_counter``; the best is the least disturbed by other load), after
one untimed warm-up call (numba compilation, caches).  Ratios are against the
baseline measured in the same call, so they do not depend on the machine's
load as much as absolute numbers do.  By default (:func:`run_bench`,
``isolate=True``) the throughput runs in a fresh interpreter with one
BLAS/OpenMP/numba thread: ``sosfilt`` and every peer are single-threaded, so
the comparison is per core.

Level 1 (one sample = one 3-axis gyro + accelerometer sample at 200 Hz)
    ``level1.estimate`` with the paper's filter (1) in the correction-loop
    form, in-flight gyro calibration and turn disconnection on — the whole
    estimator; ``diagnostics=False`` (the GV-alone / AV-alone outputs are
    diagnostics, not the estimate).  Baseline: ``scipy.signal.sosfilt`` of the
    same filter (Tustin image of filter (1), order 3) over the same 3 axes,
    given its best layout (axis-contiguous ``(3, n)``).
Level-1 peers, same data
    ``vqf`` ``VQF.updateBatch`` (causal real-time batch, C++) on all samples;
    ``imufusion`` (C, per-sample Python loop) and ``ahrs`` Mahony/Madgwick
    (pure Python loops) on the first ``peer_slice`` samples only — they are
    too slow for 10⁶ samples; their speed per sample does not depend on the
    length.
Level-1 floor (``level1_floor``, :func:`bench_level1_floor`)
    The same data through ``sosfilt`` (order 3, 3 axes), the level-1 numba core,
    and the default any-orientation design (``paper3_inertial_cal``) both through
    its numba engine and as the exported C99 (``workbench export``, ``-O2``),
    timed in its harness: ns per sample and the throughput ratio to ``sosfilt``
    of each, i.e. what the same recursion reaches when compiled from C.
Level 2 (one sample = one GNSS epoch of ``[Z1, Z2]`` for both horizontal axes)
    ``level2.run_estimator`` (compiled engine) of the default scenario's
    ``kf_full``, ``kf_reduced`` and cascade ``mc``; ``level2_samples_per_s``
    is the slowest of them.  Baselines: the level-1 baseline above, and the
    *matched* one: ``sosfilt`` of the estimator's order (its state count,
    Butterworth coefficients; speed does not depend on them) over the same
    data (2 axes × 2 channels).  Peer: a per-sample ``filterpy``
    ``KalmanFilter`` loop (predict + update, both axes) on ``peer_slice``
    epochs.
Monte Carlo and report (``full`` mode only)
    The default Monte Carlo (``montecarlo.simulate_level1`` and
    ``simulate_level2`` of the shipped scenario, 100 runs × 600 s at 200 Hz)
    and ``workbench report`` with its defaults, each in a fresh subprocess:
    wall time and peak resident memory (``resource.getrusage``
    ``RUSAGE_CHILDREN.ru_maxrss``) of that subprocess.  The Monte Carlo is
    also run at a tenth of the runs to show how memory grows with run count.
"""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.signal

from workbench.models import discretize as l1d
from workbench.estimators import level1 as l1
from workbench.models import level2 as l2
from workbench.core.constants import G0

__all__ = ["MODES", "BenchMode", "level1_data", "level2_data", "best_time", "bench_level1",
           "bench_level2", "bench_level1_floor", "bench_montecarlo", "bench_report",
           "bench_flight", "run_bench"]

#: NaveGo samples of :func:`bench_flight` per mode (None: the whole recording).
FLIGHT_SAMPLES = {"full": None, "quick": 20000, "tiny": 1000}



@dataclass(frozen=True)
class BenchMode:
    """Sizes of one benchmark mode.

    Attributes
    ----------
    samples : int
        Samples of the level-1 and level-2 throughput runs.
    peer_slice : int
        Samples given to the per-sample-loop peers (imufusion, ahrs, filterpy).
    repeats : int
        Timed repetitions (the best is kept).
    montecarlo_runs : int
        Runs of the default Monte Carlo (0: not measured).
    report : bool
        Measure ``workbench report``.
    """

    samples: int
    peer_slice: int
    repeats: int
    montecarlo_runs: int = 0
    report: bool = False


MODES = {
    "full": BenchMode(10**6, 10**4, 5, montecarlo_runs=100, report=True),
    "quick": BenchMode(10**6, 2000, 3),
    "tiny": BenchMode(4000, 200, 1),
}


def best_time(fn: Callable[[], object], repeats: int) -> float:
    """Best wall time (s) of ``repeats`` calls of ``fn`` after one untimed warm-up call."""
    fn()
    best = math.inf
    for _ in range(max(1, int(repeats))):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return max(best, 1e-9)


def level1_data(n: int, rate_hz: float = 200.0, seed: int = 0):
    """Synthetic 3-axis IMU data for the throughput runs (not a flight; speed only).

    A level sensor (FRD, specific force ≈ (0, 0, −g)) with gyro bias 0.01 rad/s,
    white noise (σ 0.02 rad/s, 0.3 m/s² per sample) and a 20 s coordinated-turn
    yaw rate of 0.2 rad/s every 100 s, so the turn disconnection switches.

    Returns
    -------
    t : ndarray, shape (n,)
        Time (s).
    gyro, accel : ndarray, shape (n, 3)
        rad/s and m/s².
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    gyro = 0.01 + 0.02 * rng.standard_normal((n, 3))
    gyro[:, 2] += np.where((t % 100.0) < 20.0, 0.2, 0.0)
    accel = np.array([0.0, 0.0, -G0]) + 0.3 * rng.standard_normal((n, 3))
    return t, gyro, accel


def level2_data(n: int, seed: int = 0) -> np.ndarray:
    """Synthetic ``[Z1, Z2]`` for both horizontal axes, shape (2, n, 2) (m, m/s): unit white
    noise (speed only)."""
    return np.random.default_rng(seed).standard_normal((2, n, 2))


def _rate(samples: int, seconds: float) -> float:
    return float(samples / seconds)


def _level1_config() -> l1.Level1Config:
    return l1.Level1Config(filter="paper3", T=1.0, gv_correction=True, calibration=True,
                           calibration_tau=20.0, turn_threshold=float(np.deg2rad(5.0))).validated()


def _peer_runners(dt: float) -> dict[str, tuple[Callable, bool]]:
    """name -> (callable(gyro, accel), runs on all samples?) for every importable peer."""
    out: dict[str, tuple[Callable, bool]] = {}
    try:
        from vqf import VQF

        out["vqf"] = (lambda g, a: VQF(dt).updateBatch(g, a), True)
    except ImportError:
        pass
    try:
        import imufusion

        def fusion(g, a):
            ahrs = imufusion.Ahrs()
            gd, ag = np.degrees(g), a / G0
            q = np.empty((g.shape[0], 4))
            upd, getq = ahrs.update_no_magnetometer, ahrs.get_quaternion
            for k in range(g.shape[0]):
                upd(gd[k], ag[k])
                q[k] = getq()
            return q

        out["imufusion"] = (fusion, False)
    except ImportError:
        pass
    try:
        from ahrs.filters import Madgwick, Mahony

        out["ahrs_mahony"] = (lambda g, a: Mahony(gyr=g, acc=a, frequency=1.0 / dt).Q, False)
        out["ahrs_madgwick"] = (lambda g, a: Madgwick(gyr=g, acc=a, frequency=1.0 / dt).Q, False)
    except ImportError:
        pass
    return out


def bench_level1(mode: BenchMode, seed: int = 0) -> dict:
    """Level-1 throughput, its sosfilt baseline and the peers (see the module docstring).

    Returns
    -------
    dict
        ``samples``, ``level1_samples_per_s``, ``baseline_sosfilt_samples_per_s``,
        ``level1_ratio_to_baseline``, ``baseline_filter_order``, ``peers``:
        {name: {``samples_per_s``, ``samples``, ``level1_speedup``}},
        ``fastest_peer``, ``level1_ratio_to_fastest_peer``.
    """
    n = int(mode.samples)
    t, gyro, accel = level1_data(n, seed=seed)
    cfg = _level1_config()
    dt = float(t[1] - t[0])
    warm = slice(0, min(n, 1000))
    l1.estimate(t[warm], gyro[warm], accel[warm], cfg, diagnostics=False)   # compile
    t_est = best_time(lambda: l1.estimate(t, gyro, accel, cfg, diagnostics=False), mode.repeats)
    F = l1d.compensation(cfg.filter, cfg.T, dt)
    sos = scipy.signal.tf2sos(F.b, F.a)
    x = np.ascontiguousarray(gyro.T)
    t_sos = best_time(lambda: scipy.signal.sosfilt(sos, x, axis=-1), mode.repeats)
    out = {"samples": n, "level1_samples_per_s": _rate(n, t_est),
           "baseline_sosfilt_samples_per_s": _rate(n, t_sos),
           "level1_ratio_to_baseline": t_sos / t_est,
           "baseline_filter_order": int(len(F.a) - 1), "peers": {}}
    g32, a32 = np.ascontiguousarray(gyro), np.ascontiguousarray(accel)
    for name, (fn, full) in _peer_runners(dt).items():
        m = n if full else min(n, int(mode.peer_slice))
        g, a = np.ascontiguousarray(g32[:m]), np.ascontiguousarray(a32[:m])
        reps = mode.repeats if full else 1
        tp = best_time(lambda fn=fn, g=g, a=a: fn(g, a), reps)
        rate = _rate(m, tp)
        out["peers"][name] = {"samples_per_s": rate, "samples": m,
                              "level1_speedup": out["level1_samples_per_s"] / rate}
    if out["peers"]:
        fastest = max(out["peers"], key=lambda k: out["peers"][k]["samples_per_s"])
        out["fastest_peer"] = fastest
        out["level1_ratio_to_fastest_peer"] = out["peers"][fastest]["level1_speedup"]
    return out


def bench_level1_floor(mode: BenchMode, seed: int = 0) -> dict:
    """The level-1 floor: ``sosfilt``, the numba engines and the exported C on the same data.

    The data of :func:`level1_data` (``mode.samples`` samples at 200 Hz) through

    * ``sosfilt``: order 3 (Tustin image of filter (1)), 3 axes, axis-contiguous;
    * ``c``: the C99 export of the default scenario's any-orientation estimator
      (``paper3_inertial_cal``: filter (1) in the gyro-propagated frame, in-flight
      calibration, turn disconnection), compiled with :data:`workbench.tools.export.check.CFLAGS`
      (``-O2``, double), timed inside the harness on one pass after a warm-up pass
      (:func:`workbench.tools.export.check.run_harness`), best of ``mode.repeats``;
    * ``numba_inertial``: the same design through its numba engine
      (``estimate_inertial_scheme``), best of ``mode.repeats`` after a warm-up call;
    * ``numba_level1``: ``level1.estimate`` as in :func:`bench_level1`.

    Each is one recursion per sample whose state update depends on the previous
    sample's, so its speed is set by the latency of that dependency chain
    (rotation of the estimate, renormalisation, the compensation filter's
    integrator chain, the calibration update), not by arithmetic throughput; the
    C and numba figures on the same recursion show what the language costs.

    Returns
    -------
    dict
        ``samples``, ``ns_per_sample``: {``sosfilt``, ``c``, ``numba_inertial``,
        ``numba_level1``}, ``ratio_to_sosfilt``: {name: sosfilt time / its time}
        (throughput ratio), ``c_compiler``; or ``{"note": ...}`` without a C compiler.
    """
    from workbench.tools.export import check as xcheck
    from workbench.tools.export.codegen import generate_c
    from workbench.tools.export.design import inertial_design, level2_designs
    from workbench.scenario import load_scenario
    from workbench.estimators.level1.inertial import estimate_inertial_scheme

    n = int(mode.samples)
    t, gyro, accel = level1_data(n, seed=seed)
    dt = float(t[1] - t[0])
    sc = load_scenario()
    des = inertial_design(sc, rate_hz=1.0 / dt)
    F = l1d.compensation("paper3", des.T, dt)
    sos = scipy.signal.tf2sos(F.b, F.a)
    x = np.ascontiguousarray(gyro.T)
    ns = {"sosfilt": 1e9 * best_time(lambda: scipy.signal.sosfilt(sos, x, axis=-1),
                                     mode.repeats) / n}
    cfg = _level1_config()
    ns["numba_level1"] = 1e9 * best_time(
        lambda: l1.estimate(t, gyro, accel, cfg, diagnostics=False), mode.repeats) / n
    kw = des.engine_kwargs()
    ns["numba_inertial"] = 1e9 * best_time(
        lambda: estimate_inertial_scheme(t, gyro, accel, **kw), mode.repeats) / n
    out = {"samples": n, "estimator": des.name, "ns_per_sample": ns}
    try:
        cc = xcheck.find_compiler()
        with tempfile.TemporaryDirectory(prefix="wb_bench_c_") as tmp:
            exe = xcheck.compile_export(generate_c(des, *level2_designs(sc), "double"), tmp,
                                        "double", cc)
            ns["c"] = min(xcheck.run_harness(exe, gyro, accel).ns_per_sample
                          for _ in range(max(1, mode.repeats)))
        out["c_compiler"] = xcheck.compiler_version(cc)
        out["c_flags"] = " ".join(xcheck.CFLAGS)
    except (ValueError, RuntimeError, OSError) as e:
        out["note"] = f"exported C not measured: {e}"
    out["ratio_to_sosfilt"] = {k: ns["sosfilt"] / v for k, v in ns.items() if k != "sosfilt"}
    return out


def _level2_estimators() -> dict[str, l2.Level2Estimator]:
    from workbench.scenario import load_scenario
    from workbench.simulation.montecarlo_level2 import level2_time_estimators

    ests = level2_time_estimators(load_scenario(), tuned=False)
    return {k: ests[k][0] for k in ("kf_full", "kf_reduced", "mc")}


def _filterpy_loop(z: np.ndarray, Phi: np.ndarray, Q: np.ndarray, R: np.ndarray):
    from filterpy.kalman import KalmanFilter

    out = np.empty(z.shape[:2] + (3,))
    for ax in range(z.shape[0]):
        kf = KalmanFilter(dim_x=3, dim_z=2)
        kf.F, kf.H, kf.Q, kf.R = Phi, l2.ERROR_MODEL_H.copy(), Q, R
        for k in range(z.shape[1]):
            kf.predict()
            kf.update(z[ax, k])
            out[ax, k] = kf.x[:, 0]
    return out


def bench_level2(mode: BenchMode, seed: int = 0, gnss_rate_hz: float = 5.0) -> dict:
    """Level-2 throughput of kf_full, kf_reduced and mc; baselines; the filterpy peer.

    Returns
    -------
    dict
        ``level2_samples_per_s`` (slowest estimator), ``level2``: {name:
        {``samples_per_s``, ``states``, ``matched_baseline_sosfilt_samples_per_s``,
        ``ratio_to_matched_baseline``}}, ``level2_ratio_to_matched_baseline``
        (worst), ``level2_fast_vs_loop_max_abs`` (max |fast − loop| over a slice,
        m and m/s), ``level2_peers``: {``filterpy``: {...}}.
    """
    n = int(mode.samples)
    dt = 1.0 / gnss_rate_hz
    z = level2_data(n, seed)
    res: dict = {"level2": {}}
    diff = 0.0
    zs = z[:, :min(n, 5000)]
    for name, est in _level2_estimators().items():
        disc = l2.discretize(est, dt)
        t_f = best_time(lambda disc=disc: l2.run_estimator(disc, z), mode.repeats)
        sos = scipy.signal.butter(est.n_states, 0.1, output="sos")
        chans = np.ascontiguousarray(np.moveaxis(z, -1, 1).reshape(4, n))
        t_b = best_time(lambda sos=sos, chans=chans: scipy.signal.sosfilt(sos, chans, axis=-1),
                        mode.repeats)
        res["level2"][name] = {"samples_per_s": _rate(n, t_f), "states": est.n_states,
                               "matched_baseline_sosfilt_samples_per_s": _rate(n, t_b),
                               "ratio_to_matched_baseline": t_b / t_f}
        fast = l2.run_estimator(disc, zs, engine="fast")
        loop = l2.run_estimator(disc, zs, engine="loop")
        diff = max(diff, float(np.max(np.abs(fast - loop))))
    worst = min(res["level2"], key=lambda k: res["level2"][k]["samples_per_s"])
    res["level2_samples_per_s"] = res["level2"][worst]["samples_per_s"]
    res["level2_slowest_estimator"] = worst
    res["level2_ratio_to_matched_baseline"] = min(
        v["ratio_to_matched_baseline"] for v in res["level2"].values())
    res["level2_fast_vs_loop_max_abs"] = diff
    res["level2_peers"] = {}
    try:
        import filterpy  # noqa: F401
    except ImportError:
        return res
    m = min(n, int(mode.peer_slice))
    Phi = scipy.linalg.expm(l2.ERROR_MODEL_A * dt)
    Q, R = 1e-4 * dt * np.eye(3), np.diag([2.5**2, 0.05**2])
    zp = z[:, :m]
    tp = best_time(lambda: _filterpy_loop(zp, Phi, Q, R), 1)
    res["level2_peers"]["filterpy"] = {"samples_per_s": _rate(m, tp), "samples": m,
                                       "level2_speedup": res["level2_samples_per_s"] / _rate(m, tp)}
    return res


#: Environment of the isolated throughput run.
SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                     "NUMBA_NUM_THREADS": "1"}


def _child(code: str, timeout: float, env: dict | None = None) -> dict:
    """Run ``code`` in a fresh interpreter; its last stdout line is JSON (the child
    reports its own peak RSS, ``ru_maxrss``).  Adds the wall time ``wall_s``."""
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=timeout, env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})})
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"benchmark subprocess failed ({p.returncode}): {p.stderr[-2000:]}")
    lines = [ln for ln in p.stdout.splitlines() if ln.strip()]
    out = json.loads(lines[-1]) if lines else {}
    out["wall_s"] = wall
    return out


_MC_CODE = """
import json, resource, time
from workbench.scenario import load_scenario
from workbench.simulation import montecarlo, montecarlo_level2
sc = load_scenario()
t0 = time.perf_counter(); montecarlo.simulate_level1(sc, {runs}, 1); t1 = time.perf_counter()
montecarlo_level2.simulate_level2(sc, {runs}, 1); t2 = time.perf_counter()
print(json.dumps({{"level1_s": t1 - t0, "level2_s": t2 - t1,
                   "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}}))
"""


def bench_montecarlo(runs: int = 100, timeout: float = 3600.0) -> dict:
    """Wall time (s) and peak memory (bytes) of the default Monte Carlo, both levels,
    ``runs`` runs, in a fresh subprocess (includes interpreter start and numba cache load)."""
    return _child(_MC_CODE.format(runs=int(runs)), timeout)


def bench_report(timeout: float = 3600.0) -> dict:
    """Wall time (s) and peak memory of ``workbench report`` with its defaults, cold and warm.

    Two fresh subprocesses writing to a temporary folder, with ``XDG_CACHE_HOME`` on a
    temporary cache: ``cold`` starts from the empty cache, ``warm`` uses what the cold
    run stored.  Returns ``{"cold": {wall_s, peak_rss_bytes}, "warm": {...}}``.
    """
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        code = ("import json, resource, sys\n"
                "from workbench.shell.cli import main\n"
                f"rc = main(['report', '--out', {tmp!r}])\n"
                "print(json.dumps({'rc': rc, 'peak_rss_bytes': "
                "resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))\n")
        env = {"XDG_CACHE_HOME": os.path.join(tmp, "cache")}
        for phase in ("cold", "warm"):
            r = _child(code, timeout, env)
            if r.get("rc") != 0:
                raise RuntimeError(f"workbench report ({phase}) exited with {r.get('rc')}")
            out[phase] = {"wall_s": r["wall_s"], "peak_rss_bytes": r["peak_rss_bytes"]}
    return out


def throughput(mode: str = "quick", seed: int = 0) -> dict:
    """Level-1 and level-2 throughput, baselines and peers of ``mode``, in this process."""
    m = MODES[mode]
    out = bench_level1(m, seed)
    out["level1_floor"] = bench_level1_floor(m, seed)
    out.update(bench_level2(m, seed))
    out["level2_ratio_to_baseline"] = out["level2_samples_per_s"] / \
        out["baseline_sosfilt_samples_per_s"]
    out["peers"].update(out.pop("level2_peers"))
    out["peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return out


def bench_flight(mode: str = "quick") -> dict:
    """The closed double deck against python-ins on the NaveGo flight, in this process.

    Both run on the first :data:`FLIGHT_SAMPLES` samples of ``navego/imu1.mat``
    (level 1 and the GNSS-aided bias channels for the double deck; the whole
    INS/GNSS EKF for pyins).  numba compilation is measured separately for both
    (``*_compile_s``: the first call on a few samples) and excluded from the rates.

    Returns
    -------
    dict
        ``samples``, ``double_deck_samples_per_s``, ``double_deck_compile_s``,
        ``pyins_samples_per_s``, ``pyins_compile_s``, ``speed_ratio`` (double deck /
        pyins); or ``{"note": ...}`` when the recording or pyins is missing.
    """
    import time

    from workbench.evaluation.peers import pyins as peers_pyins
    from workbench.evaluation import replay
    from workbench.data import read_recording

    try:
        path = replay.data_dir() / "navego" / "imu1.mat"
        rec = read_recording(path)
    except (ValueError, OSError) as e:
        return {"note": f"no NaveGo recording ({e})"}
    n = FLIGHT_SAMPLES[mode] or rec.n
    rec = rec.slice(0, min(n, rec.n))
    dd = replay.ESTIMATOR_OBJECTS["double_deck"]
    cfg = replay.Tuning.for_recording(rec).config
    t0 = time.perf_counter()
    dd.run(replay.Context(rec.slice(0, min(400, rec.n)), cfg))
    out = {"samples": rec.n, "double_deck_compile_s": time.perf_counter() - t0}
    t_dd = best_time(lambda: dd.run(replay.Context(rec, cfg)), 3)
    out["double_deck_samples_per_s"] = _rate(rec.n, t_dd)
    why = peers_pyins.pyins_available()
    if why is not None:
        out["note"] = f"pyins: {why}"
        return out
    out["pyins_compile_s"] = peers_pyins.warm_up()
    r = peers_pyins.run_pyins(rec)
    out["pyins_samples_per_s"] = _rate(rec.n, r.run_s)
    out["speed_ratio"] = out["double_deck_samples_per_s"] / out["pyins_samples_per_s"]
    return out


def run_bench(mode: str = "full", seed: int = 0,
              progress: Callable[[str], None] = lambda msg: None, isolate: bool = True) -> dict:
    """All benchmarks of ``mode`` (``full``, ``quick`` or ``tiny``, see :data:`MODES`).

    With ``isolate`` (default) the throughput runs in a fresh interpreter with
    one BLAS/OpenMP/numba thread: ``sosfilt`` and the peers are single-threaded,
    so this compares per-core speed (a threaded BLAS on a loaded 2-core machine
    is also slower, not faster, for these small products).

    Returns
    -------
    dict
        The keys of ``shared/CLI.md`` (``samples``, ``level1_samples_per_s``,
        ``level2_samples_per_s``, ``baseline_sosfilt_samples_per_s``, ``peers``)
        plus ratios, the level-2 detail, and in ``full`` mode ``montecarlo``
        and ``report`` (wall time, peak memory) and ``targets`` (the workbench's
        goals: value, goal, met).
    """
    from workbench.core.validate import choice

    choice("mode", mode, MODES)
    m = MODES[mode]
    progress(f"level 1 and level 2 on {m.samples} samples"
             + (" (subprocess, single-threaded BLAS)" if isolate else ""))
    if isolate:
        code = ("import json\nfrom workbench.tools.bench import throughput\n"
                f"print(json.dumps(throughput({mode!r}, {int(seed)})))\n")
        out = {"mode": mode, **_child(code, 3600.0, SINGLE_THREAD_ENV)}
        out.pop("wall_s")
    else:
        out = {"mode": mode, **throughput(mode, seed)}
    out["threads"] = "single (OPENBLAS/OMP/NUMBA = 1)" if isolate else "inherited"
    progress("flight: closed double deck vs python-ins on NaveGo")
    out["flight"] = bench_flight(mode)
    if m.montecarlo_runs:
        progress(f"default Monte Carlo, {m.montecarlo_runs} runs, both levels (subprocess)")
        mc = bench_montecarlo(m.montecarlo_runs)
        small = max(1, m.montecarlo_runs // 10)
        progress(f"default Monte Carlo, {small} runs (memory growth)")
        mc_small = bench_montecarlo(small)
        out["montecarlo"] = {"runs": m.montecarlo_runs, **mc,
                             "small": {"runs": small, **mc_small}}
    if m.report:
        progress("workbench report (subprocess)")
        out["report"] = bench_report()
    out["targets"] = targets(out)
    return out


def targets(r: dict) -> dict:
    """The workbench's speed goals against the measurements in ``r``: {goal: {value, goal, met}}."""
    t = {"level1_vs_sosfilt": {"value": r["level1_ratio_to_baseline"], "goal": ">= 1/3"},
         "level2_vs_matched_sosfilt": {"value": r["level2_ratio_to_matched_baseline"],
                                       "goal": ">= 1/2"}}
    t["level1_vs_sosfilt"]["met"] = r["level1_ratio_to_baseline"] >= 1 / 3
    t["level2_vs_matched_sosfilt"]["met"] = r["level2_ratio_to_matched_baseline"] >= 0.5
    if "level1_ratio_to_fastest_peer" in r:
        v = r["level1_ratio_to_fastest_peer"]
        t["level1_vs_fastest_peer"] = {"value": v, "goal": ">= 2", "met": v >= 2,
                                       "peer": r["fastest_peer"]}
    if "speed_ratio" in r.get("flight", {}):
        v = r["flight"]["speed_ratio"]
        t["flight_speed_vs_pyins"] = {"value": v, "goal": ">= 20", "met": v >= 20}
    if "montecarlo" in r:
        v = r["montecarlo"]["wall_s"]
        t["montecarlo_wall_s"] = {"value": v, "goal": "< 30", "met": v < 30}
        v = r["montecarlo"]["peak_rss_bytes"]
        t["montecarlo_peak_bytes"] = {"value": v, "goal": "< 2e9", "met": v < 2e9}
    if "report" in r:
        for phase, goal in (("cold", 90.0), ("warm", 30.0)):
            v = r["report"][phase]["wall_s"]
            t[f"report_{phase}_wall_s"] = {"value": v, "goal": f"< {goal:g}", "met": v < goal}
    return t
