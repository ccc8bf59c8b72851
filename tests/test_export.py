"""C export: compiled code against the Python engines, physics of the C alone, determinism."""

from __future__ import annotations

import json
import math
import shutil
import subprocess

import control
import numpy as np
import pytest
import scipy.signal

from workbench.tools.export import generate_c, inertial_design, level2_designs
from workbench.tools.export.check import check_export, compile_export, run_harness
from workbench.tools.export.codegen import delta_sections
from workbench.models import filters
from workbench.scenario import load_scenario

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")

G = 9.80665
TARGET = {"double": 1e-9, "float": 1e-4}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


@pytest.fixture(scope="module")
def designs(scenario):
    mc, kf = level2_designs(scenario)
    return {name: inertial_design(scenario, name) for name in
            ("paper3_inertial_cal", "paper3_inertial")}, mc, kf


@pytest.fixture(scope="module")
def harness(designs, tmp_path_factory):
    """Compiled harnesses, keyed (estimator, precision)."""
    l1s, mc, kf = designs
    out = {}
    for name, l1 in l1s.items():
        for prec in ("double", "float"):
            folder = tmp_path_factory.mktemp(f"{name}_{prec}")
            out[name, prec] = compile_export(generate_c(l1, mc, kf, prec), folder, prec)
    return out


# ------------------------------------------------------------------ the --check comparison

@pytest.mark.parametrize("precision, duration", [("double", 60.0), ("float", 600.0)])
def test_check_flight_meets_target(designs, scenario, precision, duration):
    """double on a short flight; float over the whole 600 s mission (its target's span)."""
    l1s, mc, kf = designs
    r = check_export(l1s["paper3_inertial_cal"], mc, kf, precision, scenario,
                     duration_s=duration)
    assert r.samples == min(int(duration * 200) + 1, 120000)
    assert r.max_angle_diff_rad <= TARGET[precision]
    # level 2: rounding of the increment form only (double) / of float32 (float), relative
    # to the size of the estimates
    rel = {"double": 1e-12, "float": 1e-5}[precision]
    assert r.level2_max_abs_diff <= rel * r.level2_max_abs_value
    assert r.ns_per_sample_c > 0 and r.ns_per_sample_python > 0


def test_check_on_a_recording(designs, scenario, data_dir):
    l1s, mc, kf = designs
    path = data_dir / "px4" / "sample.ulg"
    r = check_export(l1s["paper3_inertial_cal"], mc, kf, "double", scenario,
                     duration_s=10.0, recording=path)
    assert r.samples > 10000
    assert r.max_angle_diff_rad <= TARGET["double"]


def test_plain_form_matches_estimate_inertial(designs, scenario):
    l1s, mc, kf = designs
    r = check_export(l1s["paper3_inertial"], mc, kf, "double", scenario, duration_s=30.0)
    assert r.max_angle_diff_rad <= TARGET["double"]


def test_delta_sections_are_the_same_transfer_function(designs):
    sos = designs[0]["paper3_inertial_cal"].sos
    dl = delta_sections(sos)
    w = np.exp(1j * np.linspace(1e-4, np.pi, 200))
    for row, (n2, m1, m0, d1, d0) in zip(sos, dl, strict=True):
        z = w
        h = np.polyval(row[:3], z) / np.polyval(row[3:], z)
        v = z - 1
        hd = n2 + (m1 * v + m0) / (v * v + d1 * v + d0)
        np.testing.assert_allclose(hd, h, rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------ physics of the C alone

def _angle(d: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Angle (rad) between each row of d and ref, accurate for small angles."""
    return np.arctan2(np.linalg.norm(np.cross(d, ref), axis=1), d @ ref)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_rest_converges_to_level(harness, designs, precision):
    """At rest with f = (0, 0, -g) after a tilted first sample (power-on jolt), the default
    estimator (calibration on) converges to down = (0, 0, 1) with its closed-loop poles."""
    l1 = designs[0]["paper3_inertial_cal"]
    n = int(300 * l1.rate_hz)
    accel = np.tile([0.0, 0.0, -G], (n, 1))
    accel[0] = -G * np.array([0.0, np.sin(0.1), np.cos(0.1)])
    d = run_harness(harness["paper3_inertial_cal", precision], np.zeros((n, 3)), accel).down
    err = _angle(d, np.array([0.0, 0.0, 1.0]))
    assert err[0] == pytest.approx(0.1, rel=1e-5)
    assert err[int(l1.rate_hz)] > 0.3 * 0.1         # not instantaneous: the filter's dynamics
    assert err[-1] < {"double": 1e-6, "float": 1e-5}[precision]
    # after the fast modes, the error decays at the slowest root of tau p D(p) + N(p)
    num, den = filters.coefficients(l1.filter, l1.T)
    char = np.polyadd(np.polymul([l1.calibration_tau, 0.0], den), num)
    slowest = np.abs(np.roots(char).real).min()
    k1, k2 = int(20 * l1.rate_hz), int(100 * l1.rate_hz)
    rate = math.log(err[k1] / err[k2]) / (80.0)
    assert rate == pytest.approx(slowest, rel=0.03)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-6)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_static_tilt_converges_within_settling_time(harness, designs, precision):
    """Tilted by 10 deg about x with the GV started level: the filtered gravity vector is
    x_GV - s(t)(x_GV - x_AV), s the step response of F_d (exact for a non-rotating sensor);
    the tilt is reached within the 2 % settling time of F(p)."""
    l1 = designs[0]["paper3_inertial"]
    rate = l1.rate_hz
    n = int(40 * l1.T * rate)
    phi = np.deg2rad(10.0)
    d_true = np.array([0.0, np.sin(phi), np.cos(phi)])
    accel = np.tile(-G * d_true, (n, 1))
    accel[0] = [0.0, 0.0, -G]
    d = run_harness(harness["paper3_inertial", precision], np.zeros((n, 3)), accel).down
    s = scipy.signal.sosfilt(l1.sos, np.ones(n))
    x_gv = np.array([0.0, 0.0, G])
    x = x_gv - np.concatenate([[0.0], s[:-1]])[:, None] * (x_gv + accel[1])
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    np.testing.assert_allclose(d, x, atol={"double": 1e-11, "float": 1e-5}[precision])
    num, den = filters.coefficients(l1.filter, l1.T)
    tt = np.linspace(0.0, 40 * l1.T, 40001)
    _, step = control.step_response(control.tf(num, den), tt)
    t_settle = tt[np.nonzero(np.abs(step - 1) > 0.02)[0][-1] + 1]
    err = _angle(d, d_true)
    t = np.arange(n) / rate
    assert err[t >= t_settle].max() <= 0.02 * phi * 1.01
    assert err[int(t_settle / 3 * rate)] > 0.1 * phi


@pytest.mark.parametrize("precision", ["double", "float"])
def test_calibration_removes_constant_bias_in_predicted_time(harness, designs, precision):
    """Constant horizontal gyro bias at rest: the bias error decays as the impulse response
    of tau D/(tau p D + N) (b~' = -F(p) b~ / tau), 95 % gone at ln(20)/|slowest pole|."""
    l1 = designs[0]["paper3_inertial_cal"]
    rate, tau = l1.rate_hz, l1.calibration_tau
    b = np.array([np.deg2rad(0.5), np.deg2rad(-0.3), 0.0])
    n = int(250 * rate)
    h = run_harness(harness["paper3_inertial_cal", precision], np.tile(b, (n, 1)),
                    np.tile([0.0, 0.0, -G], (n, 1)))
    num, den = filters.coefficients(l1.filter, l1.T)
    char = np.polyadd(np.polymul([tau, 0.0], den), num)
    t = np.arange(n) / rate
    _, pred = scipy.signal.impulse((tau * np.asarray(den), char), T=t)
    rel = (b - h.bias)[:, :2] / b[:2]
    np.testing.assert_allclose(rel, np.column_stack([pred, pred]), atol=2e-3)
    t95 = math.log(20.0) / np.abs(np.roots(char).real).min()
    k = int(np.ceil(t95 * rate))
    assert np.abs(rel[k]).max() <= 0.05
    assert np.abs(rel[int(0.3 * t95 * rate)]).min() > 0.05
    assert np.abs(h.bias[:, 2]).max() < 1e-9        # along gravity: unobservable, untouched


# ------------------------------------------------------------------ determinism and CLI

def test_same_scenario_same_bytes(designs, scenario, tmp_path):
    l1s, mc, kf = designs
    a = generate_c(l1s["paper3_inertial_cal"], mc, kf, "double")
    again = level2_designs(load_scenario())
    b = generate_c(inertial_design(load_scenario(), "paper3_inertial_cal"), *again, "double")
    assert a == b
    sc = load_scenario().overlay({"level1": {"T": 2.0}})
    c = generate_c(inertial_design(sc), *level2_designs(sc), "double")
    assert c["workbench_filters.c"] != a["workbench_filters.c"]
    assert l1s["paper3_inertial_cal"].provenance.scenario_sha256 in a["workbench_filters.c"]
    f = generate_c(l1s["paper3_inertial_cal"], mc, kf, "float")
    assert "#define WB_FLOAT32" in f["workbench_filters.h"]
    # full precision: every double coefficient is written as its repr
    assert repr(float(l1s["paper3_inertial_cal"].sos[1, 4])) in a["workbench_filters.c"]
    assert repr(float(np.float32(l1s["paper3_inertial_cal"].sos[0, 0]))) + "f" in \
        f["workbench_filters.c"]


class _Done:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


@pytest.fixture
def cli(capsys):
    """Run ``workbench export ARGS`` in this process: (exit code, stdout, stderr)."""
    from workbench.shell.cli import main

    def run(*args):
        capsys.readouterr()
        try:
            rc = main(["export", *args])
        except SystemExit as exc:           # argparse usage errors
            rc = exc.code
        out = capsys.readouterr()
        return _Done(rc, out.out, out.err)
    return run


def test_cli_writes_deterministic_files(tmp_path, cli):
    for out in ("a", "b"):
        p = cli("--target", "c", "--out", str(tmp_path / out), "--json")
        assert p.returncode == 0, p.stderr
        r = json.loads(p.stdout)
        assert r["estimator"] == "paper3_inertial_cal" and len(r["files"]) == 2
    for name in ("workbench_filters.h", "workbench_filters.c"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_cli_check_json_layout(cli):
    p = cli("--target", "c", "--check", "--json", "--duration-s", "20", "--precision", "float")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["precision"] == "float" and r["compiler"]
    assert set(r["level1"]) >= {"max_angle_diff_rad", "ns_per_sample_c", "ns_per_sample_python"}
    assert r["level1"]["max_angle_diff_rad"] <= TARGET["float"]
    assert "max_abs_diff" in r["level2"]


@pytest.mark.parametrize("args, word", [
    (("--target", "rust", "--out", "X"), "--target"),
    (("--target", "c", "--out", "X", "--precision", "half"), "--precision"),
    (("--target", "c", "--out", "X", "--rate-hz", "0"), "--rate-hz"),
    (("--target", "c", "--out", "X", "--rate-hz", "nan"), "--rate-hz"),
    (("--target", "c", "--out", "X", "--gnss-rate-hz", "-5"), "--gnss-rate-hz"),
    (("--target", "c", "--out", "X", "--estimator", "paper3_cal"), "paper3_inertial_cal"),
    (("--target", "c"), "--out"),
])
def test_cli_bad_input_exit_2(tmp_path, cli, args, word):
    args = tuple(str(tmp_path / a) if a == "X" else a for a in args)
    p = cli(*args)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0]
    assert not (tmp_path / "X").exists()


def test_cli_no_compiler_exit_2(tmp_path, cli, monkeypatch):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    p = cli("--target", "c", "--check")
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert "no C compiler" in lines[-1] and "Traceback" not in p.stderr


def test_example_program_builds_and_runs(designs, tmp_path):
    """examples/c_export/minimal.c against a fresh export: -Werror clean, tilt recovered."""
    import re
    from pathlib import Path

    from workbench.tools.export.codegen import write_files

    l1s, mc, kf = designs
    write_files(generate_c(l1s["paper3_inertial_cal"], mc, kf, "double"), tmp_path)
    src = Path(__file__).resolve().parents[1] / "examples" / "c_export" / "minimal.c"
    exe = tmp_path / "minimal"
    p = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{tmp_path}",
                        str(src), str(tmp_path / "workbench_filters.c"), "-lm", "-o", str(exe)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60).stdout
    roll = float(re.search(r"roll (\S+) deg", out).group(1))
    assert roll == pytest.approx(10.0, abs=0.05)


def test_float_export_has_no_hidden_double_arithmetic(designs, tmp_path):
    """Single-precision FPUs: the float export compiles clean with -Wdouble-promotion,
    -Wconversion and -pedantic (no implicit double arithmetic or narrowing)."""
    from workbench.tools.export.codegen import write_files

    l1s, mc, kf = designs
    write_files(generate_c(l1s["paper3_inertial_cal"], mc, kf, "float"), tmp_path)
    p = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic",
                        "-Wdouble-promotion", "-Wconversion", "-Wshadow", "-c",
                        str(tmp_path / "workbench_filters.c"), "-o", str(tmp_path / "f.o")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr


def test_start_waits_for_a_specific_force(harness):
    """Zero specific force defines no vertical: the output stays (0, 0, 1) and the gyro
    vertical is taken from the first sample with one."""
    n = 50
    accel = np.tile(-G * np.array([np.sin(0.2), 0.0, np.cos(0.2)]), (n, 1))
    accel[:5] = 0.0
    d = run_harness(harness["paper3_inertial", "double"], np.zeros((n, 3)), accel).down
    np.testing.assert_array_equal(d[:5], np.tile([0.0, 0.0, 1.0], (5, 1)))
    np.testing.assert_allclose(d[5:], np.tile([np.sin(0.2), 0.0, np.cos(0.2)], (n - 5, 1)),
                               atol=1e-12)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_level2_tracks_a_velocity_error_ramp_and_coasts(harness, designs, precision):
    """Noise-free ramp ΔX = v t, ΔV = v: both estimators track it without steady-state
    error (astatism survives Tustin), and through an outage ΔX̂ coasts on ΔV̂ exactly."""
    mc = designs[1]
    m = int(200 * mc.rate_hz)
    t = np.arange(m) / mc.rate_hz
    v = 0.3
    z = np.column_stack([v * t, np.full(m, v)])
    valid = np.ones(m, bool)
    valid[int(150 * mc.rate_hz):int(160 * mc.rate_hz)] = False
    out = run_harness(harness["paper3_inertial_cal", precision], np.zeros((2, 3)),
                      np.tile([0.0, 0.0, -G], (2, 1)), z=z, valid=valid).level2
    # tolerances: decayed transients (slowest KF pole) in double; float32 rounding of
    # positions of 30-50 m (ulp 4e-6 m) accumulated over the run in float
    tx, tv = {"double": (1e-5, 1e-9), "float": (1e-3, 1e-6)}[precision]
    for est in (out[:, :3], out[:, 3:]):                    # cascade, KF
        settled = (t > 125) & (t < 150)
        np.testing.assert_allclose(est[settled, 0], v * t[settled], atol=tx)
        np.testing.assert_allclose(est[settled, 1], v, atol=tv)
        np.testing.assert_allclose(est[settled, 2], 0.0, atol=tv)
        gap = (t >= 150) & (t < 160)
        np.testing.assert_allclose(est[gap, 0], v * t[gap], atol=tx)
