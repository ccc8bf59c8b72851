"""Compile the exported C, run it and the Python engines on the same inputs, compare.

:func:`check_export` writes the export and a generated harness into a temporary
folder, compiles them with the system C compiler (``cc -std=c99 -Wall -Wextra
-Werror -O2``) and runs the harness on

* level 1: a seeded simulated flight of the scenario at the export rate (the
  mission's truth, :func:`workbench.simulation.flight.generate_flight`, through
  the IMU model, :func:`workbench.simulation.sensors.simulate_imu`), or the IMU of
  a recording resampled as ``replay`` does, with the start-up rest gyro bias
  written into ``wb_level1_t.bias`` after ``wb_level1_init`` (the same bias the
  engine is given);
* level 2: a seeded realisation of the design error model ``ΔẊ = ΔV, ΔV̇ = Δa,
  Δȧ = ξ`` sampled exactly at the GNSS rate, with white GNSS noise of the
  scenario's one-sigma errors and one outage (so coasting is exercised).

The Python engines are :func:`~workbench.estimators.level1.inertial.estimate_inertial_scheme`
(or ``estimate_inertial``), with every option the design holds (calibration, turn
low-pass and hysteresis, acceleration gate: the simulated flight's turns exercise the
first two, a scenario with ``[level1.gate] enabled = true`` the gate), and
:func:`~workbench.models.level2.run_estimator`.  On a recording the design is
``replay``'s configuration for it, which uses the raw turn threshold and no gate.
Reported: the largest angle between the C and Python down vectors (rad,
``atan2(|a × b|, a·b)``), the largest absolute difference of the level-2
estimates (m, m/s, m/s² mixed), and the time per sample of the C step (in the
harness, after a warm-up pass) beside the Python engine's compiled core (one
call over the same samples after a warm-up call, divided by the sample count).
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.scenario import Scenario, as_scenario
from workbench.tools.export.codegen import generate_c
from workbench.tools.export.design import InertialDesign, Level2Design

__all__ = ["CheckResult", "HarnessOutput", "find_compiler", "CFLAGS", "check_export",
           "simulated_imu", "level2_inputs", "CHECK_FLIGHT_S", "compile_export", "run_harness"]

#: Flags every export must compile with.
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")
#: Default length of the simulated check flight (s).
CHECK_FLIGHT_S = 600.0


@dataclass(frozen=True)
class CheckResult:
    """Outcome of :func:`check_export` (SI units).

    Attributes
    ----------
    compiler : str
        The compiler's first ``--version`` line.
    precision : str
    source : str
        What level 1 ran on (``simulated flight, 600 s, seed 1`` or the recording path).
    samples : int
        Level-1 samples compared.
    max_angle_diff_rad : float
        Largest angle between the C and Python down vectors (rad).
    ns_per_sample_c, ns_per_sample_python : float
        Time per level-1 sample of the C step and of the Python engine's compiled core (ns).
    level2_epochs : int
    level2_max_abs_diff : float
        Largest |C − Python| over the cascade's and the KF's [ΔX̂, ΔV̂, Δâ].
    level2_max_abs_diff_by_estimator : dict
        ``{"mc": .., "kf_full": ..}``.
    level2_max_abs_value : float
        Largest |Python estimate| (the scale of the differences).
    """

    compiler: str
    precision: str
    source: str
    samples: int
    max_angle_diff_rad: float
    ns_per_sample_c: float
    ns_per_sample_python: float
    level2_epochs: int
    level2_max_abs_diff: float
    level2_max_abs_diff_by_estimator: dict
    level2_max_abs_value: float


def find_compiler() -> str:
    """Path of the system C compiler (``$CC``, else ``cc``); ``ValueError`` if there is none."""
    cc = os.environ.get("CC") or "cc"
    path = shutil.which(cc)
    if path is None:
        raise ValueError(f"no C compiler found ({cc!r} is not on PATH); --check needs one")
    return path


_HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "workbench_filters.h"

/* harness L1IN L1OUT L2IN L2OUT: inputs and outputs as raw little-endian doubles.
 * L1IN: n, bias[3], then n x (gyro[3], accel[3]); L1OUT: n x (down[3], bias[3]), ns/sample.
 * L2IN: m, then m x (z1, z2, fix); L2OUT: m x (mc[3], kf[3]). */
static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static double *read_all(const char *path, long *count)
{
    FILE *fp = fopen(path, "rb");
    double head;
    double *buf;
    long n;
    if (fp == NULL || fread(&head, sizeof head, 1, fp) != 1) {
        exit(3);
    }
    n = (long)head;
    *count = n;
    buf = (double *)malloc(sizeof(double) * (size_t)(n * 6 + 3));
    if (buf == NULL) {
        exit(4);
    }
    if (fread(buf, sizeof(double), (size_t)(n * 6 + 3), fp) == 0) {
        exit(5);
    }
    fclose(fp);
    return buf;
}

static void run_level1(const double *in, long n, double *out)
{
    wb_level1_t s;
    long k;
    int j;
    wb_level1_init(&s);
    for (j = 0; j < 3; j++) {
        s.bias[j] = (wb_real)in[j];
    }
    for (k = 0; k < n; k++) {
        wb_real g[3], a[3], d[3];
        for (j = 0; j < 3; j++) {
            g[j] = (wb_real)in[3 + 6 * k + j];
            a[j] = (wb_real)in[3 + 6 * k + 3 + j];
        }
        wb_level1_step(&s, g, a, d);
        for (j = 0; j < 3; j++) {
            out[6 * k + j] = (double)d[j];
            out[6 * k + 3 + j] = (double)s.bias[j];
        }
    }
}

int main(int argc, char **argv)
{
    long n, m, k;
    int j, rep, reps = 0;
    double *in, *out, t0, t1 = 0.0;
    FILE *fp;
    if (argc != 5) {
        return 2;
    }
    in = read_all(argv[1], &n);
    out = (double *)malloc(sizeof(double) * (size_t)(6 * n + 1));
    if (out == NULL) {
        return 4;
    }
    run_level1(in, n, out);                /* warm-up pass, also the compared output */
    t0 = now_s();
    for (rep = 0; rep < 1000 && (reps == 0 || t1 - t0 < 0.3); rep++) {
        run_level1(in, n, out);
        reps++;
        t1 = now_s();
    }
    out[6 * n] = 1e9 * (t1 - t0) / ((double)reps * (double)n);
    fp = fopen(argv[2], "wb");
    if (fp == NULL || fwrite(out, sizeof(double), (size_t)(6 * n + 1), fp) != (size_t)(6 * n + 1)) {
        return 6;
    }
    fclose(fp);
    free(in);
    free(out);

    in = read_all(argv[3], &m);
    out = (double *)malloc(sizeof(double) * (size_t)(6 * m + 1));
    if (out == NULL) {
        return 4;
    }
    {
        wb_level2_t s2;
        wb_level2_kf_t kf;
        wb_level2_init(&s2);
        wb_level2_kf_init(&kf);
        for (k = 0; k < m; k++) {
            wb_real e[3], f[3];
            wb_real z1 = (wb_real)in[3 * k], z2 = (wb_real)in[3 * k + 1];
            int fix = in[3 * k + 2] != 0.0;
            wb_level2_step(&s2, z1, z2, fix, e);
            wb_level2_kf_step(&kf, z1, z2, fix, f);
            for (j = 0; j < 3; j++) {
                out[6 * k + j] = (double)e[j];
                out[6 * k + 3 + j] = (double)f[j];
            }
        }
    }
    fp = fopen(argv[4], "wb");
    if (fp == NULL || fwrite(out, sizeof(double), (size_t)(6 * m), fp) != (size_t)(6 * m)) {
        return 6;
    }
    fclose(fp);
    free(in);
    free(out);
    return 0;
}
"""


def compiler_version(cc: str) -> str:
    try:
        p = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise ValueError(f"C compiler {cc} does not run: {exc}") from None
    first = (p.stdout or p.stderr).strip().splitlines()
    return first[0] if first else cc


def compile_export(files: dict[str, str], folder: str | Path, precision: str,
                   cc: str | None = None) -> Path:
    """Write ``files`` and the check harness into ``folder`` and compile them.

    Flags :data:`CFLAGS` (``-DWB_FLOAT32`` for float).  Returns the harness executable;
    ``RuntimeError`` with the compiler's messages if the export does not compile.
    """
    folder = Path(folder)
    cc = find_compiler() if cc is None else cc
    for name, text in files.items():
        (folder / name).write_text(text, encoding="ascii")
    (folder / "harness.c").write_text(_HARNESS, encoding="ascii")
    exe = folder / "harness"
    cmd = [cc, *CFLAGS, *(["-DWB_FLOAT32"] if precision == "float" else []),
           "-o", str(exe), "harness.c", "workbench_filters.c", "-lm"]
    p = subprocess.run(cmd, cwd=folder, capture_output=True, text=True, timeout=120)
    if p.returncode != 0:
        raise RuntimeError(f"the export does not compile ({' '.join(cmd)}):\n{p.stderr}")
    return exe


def simulated_imu(scenario: Scenario, rate_hz: float, seed: int = 1,
                  duration_s: float = CHECK_FLIGHT_S) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, gyro, accel) of one seeded simulated flight of the scenario at ``rate_hz``.

    The scenario's mission (cut to its first ``duration_s`` seconds, at most the
    mission) with its turbulence, through the scenario's IMU model (run 0).
    Shapes (n,), (n, 3) rad/s, (n, 3) m/s², body FRD.
    """
    from workbench.simulation.flight import generate_flight, profile_from_scenario
    from workbench.simulation.sensors import imu_params_from_scenario, simulate_imu

    truth = generate_flight(profile_from_scenario(scenario), rate_hz, seed=seed)
    imu = simulate_imu(truth, imu_params_from_scenario(scenario), seed, runs=1)
    n = min(imu.time.size, int(round(duration_s * rate_hz)) + 1)
    if n < 2:
        raise ValueError(f"duration_s {duration_s!r} gives fewer than 2 samples")
    return imu.time[:n], imu.gyro[0, :n], imu.accel[0, :n]


def level2_inputs(scenario: Scenario, rate_hz: float, seed: int = 1,
                  duration_s: float = CHECK_FLIGHT_S) -> tuple[np.ndarray, np.ndarray]:
    """Seeded ``[Z1, Z2]`` (m, m/s) and the fix flags of one channel at the GNSS rate.

    Truth: the design model sampled exactly
    (:func:`workbench.models.level2.design_model_discrete`, two-sided
    ``S_a`` = ``level2.accel_error_psd``); ``Z1 = ΔX − ζx``, ``Z2 = ΔV − ζv`` with
    white ζ of the scenario's one-sigma GNSS errors; no fix from 40 % to 50 % of the run.
    """
    from workbench.simulation import generator
    from workbench.models.level2 import design_model_discrete

    m = max(int(round(duration_s * rate_hz)) + 1, 10)
    dt = 1.0 / rate_hz
    Phi, Q = design_model_discrete(dt, float(scenario.level2.accel_error_psd))
    rng = generator(seed, "estimator", 17)
    w = rng.multivariate_normal(np.zeros(3), Q, size=m)
    x = np.zeros((m, 3))
    for k in range(1, m):
        x[k] = Phi @ x[k - 1] + w[k]
    sx = float(scenario.gnss.position_sigma_m)
    sv = float(scenario.gnss.velocity_sigma_mps)
    z = np.stack([x[:, 0] - sx * rng.standard_normal(m),
                  x[:, 1] - sv * rng.standard_normal(m)], axis=-1)
    valid = np.ones(m, dtype=bool)
    valid[int(0.4 * m):int(0.5 * m)] = False
    return z, valid


def _write(path: Path, arrays: list[np.ndarray], count: int) -> None:
    data = np.concatenate([np.array([float(count)])] + [np.ravel(a) for a in arrays])
    data.astype("<f8").tofile(path)


@dataclass(frozen=True)
class HarnessOutput:
    """What the compiled C returned: ``down``, ``bias`` (n, 3), ``ns_per_sample``,
    ``level2`` (m, 6): the cascade's then the KF's [ΔX̂, ΔV̂, Δâ]."""

    down: np.ndarray
    bias: np.ndarray
    ns_per_sample: float
    level2: np.ndarray


def run_harness(exe: str | Path, gyro, accel, bias=None, z=None, valid=None) -> HarnessOutput:
    """Run a harness from :func:`compile_export` on IMU samples (and level-2 inputs).

    Parameters
    ----------
    exe : path
        The harness; its folder receives the input and output files.
    gyro, accel : ndarray, shape (n, 3)
        rad/s and m/s², body FRD, one row per ``wb_level1_step``.
    bias : ndarray, shape (3,), optional
        Written into ``wb_level1_t.bias`` after ``wb_level1_init`` (rad/s).
    z, valid : ndarray, shape (m, 2) and (m,), optional
        ``[Z1, Z2]`` and the fix flags for ``wb_level2_step`` (default: two epochs of zeros).
    """
    exe = Path(exe)
    folder = exe.parent
    gyro = np.asarray(gyro, float)
    accel = np.asarray(accel, float)
    bias = np.zeros(3) if bias is None else np.asarray(bias, float)
    z = np.zeros((2, 2)) if z is None else np.asarray(z, float)
    valid = np.ones(z.shape[0], bool) if valid is None else np.asarray(valid, bool)
    n, m = gyro.shape[0], z.shape[0]
    _write(folder / "l1.in", [np.asarray(bias, float),
                              np.concatenate([gyro, accel], axis=1)], n)
    _write(folder / "l2.in", [np.concatenate([np.where(valid[:, None], z, 0.0),
                                              valid[:, None].astype(float)], axis=1)], m)
    p = subprocess.run([str(exe), "l1.in", "l1.out", "l2.in", "l2.out"], cwd=folder,
                       capture_output=True, text=True, timeout=600)
    if p.returncode != 0:
        raise RuntimeError(f"the check harness failed (exit {p.returncode}): {p.stderr}")
    o1 = np.fromfile(folder / "l1.out", dtype="<f8")
    o2 = np.fromfile(folder / "l2.out", dtype="<f8")
    rows = o1[:6 * n].reshape(n, 6)
    return HarnessOutput(rows[:, :3], rows[:, 3:], float(o1[6 * n]), o2.reshape(m, 6))


def _python_level1(design: InertialDesign, t, gyro, accel, bias) -> tuple[np.ndarray, float]:
    from workbench.estimators.level1.inertial import estimate_inertial, estimate_inertial_scheme

    if design.name == "paper3_inertial":
        def run():
            return estimate_inertial(t, gyro, accel, filter=design.filter, T=design.T,
                                     gyro_bias=bias)
    else:
        def run():
            return estimate_inertial_scheme(t, gyro, accel, gyro_bias=bias,
                                            **design.engine_kwargs())[0]
    run()                                   # warm-up (numba cache)
    t0 = time.perf_counter()
    d = run()
    return d, 1e9 * (time.perf_counter() - t0) / t.size


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))


def check_export(level1: InertialDesign, level2: Level2Design, level2_kf: Level2Design,
                 precision: str, scenario: Scenario | Mapping, *, seed: int = 1,
                 duration_s: float = CHECK_FLIGHT_S, recording: str | Path | None = None,
                 ) -> CheckResult:
    """Compile and run the export and the Python engines on the same inputs.

    Parameters
    ----------
    level1, level2, level2_kf, precision
        As :func:`workbench.tools.export.codegen.generate_c`.
    scenario : Scenario or dict
        For the simulated flight and the level-2 inputs (a dict is validated by
        :func:`workbench.scenario.as_scenario`).
    seed : int
        Root seed of the simulated flight and the level-2 inputs.
    duration_s : float
        Length of the simulated flight (s) and of the level-2 run.
    recording : path, optional
        Run level 1 on this recording instead, with the configuration ``replay`` uses
        for it (:func:`workbench.evaluation.replay.level1_configs`) at the recording's rate, so the
        compared down vectors are those of ``replay --export``.

    Raises
    ------
    ValueError
        No C compiler, bad arguments, unreadable recording.
    """
    from workbench.models.level2 import run_estimator

    scenario = as_scenario(scenario)
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s must be positive and finite, got {duration_s!r}")
    cc = find_compiler()
    version = compiler_version(cc)
    if recording is None:
        t, g, a = simulated_imu(scenario, level1.rate_hz, seed, duration_s)
        bias = np.zeros(3)
        source = f"simulated flight, {t[-1] - t[0]:.6g} s at {level1.rate_hz:g} Hz, seed {seed}"
    else:
        level1, t, g, a, bias = _recording_inputs(level1, scenario, recording)
        source = (f"{Path(recording).resolve()} ({level1.rate_hz:.6g} Hz, replay's "
                  f"configuration: T = {level1.T:g} s, tau = {level1.calibration_tau}, "
                  f"threshold = {level1.turn_threshold})")
    z, valid = level2_inputs(scenario, level2.rate_hz, seed, duration_s)
    with tempfile.TemporaryDirectory(prefix="wb_export_check_") as tmp:
        exe = compile_export(generate_c(level1, level2, level2_kf, precision), tmp, precision, cc)
        h = run_harness(exe, g, a, bias, z, valid)
        d_c, ns_c, l2_c = h.down, h.ns_per_sample, h.level2
    d_py, ns_py = _python_level1(level1, t, g, a, None if not np.any(bias) else bias)
    by, scale = {}, 0.0
    for i, des in enumerate((level2, level2_kf)):
        ref = run_estimator(des.discrete(), z, valid)
        by[des.name] = float(np.max(np.abs(l2_c[:, 3 * i:3 * i + 3] - ref)))
        scale = max(scale, float(np.max(np.abs(ref))))
    return CheckResult(
        compiler=version, precision=precision, source=source, samples=int(t.size),
        max_angle_diff_rad=float(np.max(_angle(d_c, d_py))), ns_per_sample_c=ns_c,
        ns_per_sample_python=ns_py, level2_epochs=int(z.shape[0]),
        level2_max_abs_diff=max(by.values()), level2_max_abs_diff_by_estimator=by,
        level2_max_abs_value=scale)


def _recording_inputs(level1: InertialDesign, scenario: Scenario, path):
    """(design at the recording's rate, t, gyro, accel, start-up bias) as ``replay`` runs it."""
    from workbench.data import read_recording
    from workbench.data.recording import static_mask
    from workbench.tools.export.design import design_from_config
    from workbench.core.geometry import advance_samples
    from workbench.evaluation.replay import REST_ACCEL_TOL, REST_GYRO_TOL, Tuning, level1_configs
    from workbench.estimators.level1.inertial import initial_rest_bias

    rec = read_recording(path)
    t = rec.time
    d = np.diff(t)
    dt = (t[-1] - t[0]) / (t.size - 1)
    if np.all(np.abs(d - dt) <= 1e-3 * dt):
        g, a = rec.gyro, rec.accel
        rate = 1.0 / dt
    else:                                  # replay's uniform grid at the nominal rate
        rate = rec.rate_hz
        m = int(np.floor((t[-1] - t[0]) * rate + 1e-9)) + 1
        tu = t[0] + np.arange(m) / rate
        g = np.stack([np.interp(tu, t, rec.gyro[:, i]) for i in range(3)], axis=-1)
        a = np.stack([np.interp(tu, t, rec.accel[:, i]) for i in range(3)], axis=-1)
        t = tu
    # replay's configuration for this recording (what `replay --export` writes), at its rate;
    # replay's paper3_inertial_cal takes F, T, calibration and the raw turn threshold only
    cfg = dataclasses.replace(level1_configs(rec)["paper3_cal"], turn_tau=None,
                              turn_release=None, accel_gate=None, angle_gate=None,
                              gate_timeout=None, gate_tau=None)
    level1 = design_from_config(cfg, level1.name, rate, level1.provenance,
                                notes=("configuration of replay for this recording",))
    rest = static_mask(g, a, rate, gyro_tol=REST_GYRO_TOL, accel_tol=REST_ACCEL_TOL)
    bias = initial_rest_bias(g, rest, rate)
    delay = Tuning.for_recording(rec).gyro_delay   # after the rest test, as replay does
    if delay:
        g = advance_samples(t, g, delay)
    return level1, t, g, a, np.zeros(3) if bias is None else bias
