"""C export of the turn disconnection (low-pass, hysteresis) and the acceleration gate.

The compiled code against ``estimate_inertial_scheme`` with the features on: over the
default mission (turns) with the scenario's gate enabled, and on synthetic profiles that
cross every branch (hysteresis, gate, timeout); the generated comment says what was
exported and whether the scenario enables the gate.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from workbench.tools.export import generate_c, inertial_design, level2_designs
from workbench.tools.export.check import check_export, compile_export, run_harness
from workbench.tools.export.codegen import write_files
from workbench.tools.export.design import design_from_config
from workbench.scenario import load_scenario
from workbench.estimators.level1 import Level1Config
from workbench.estimators.level1.inertial import estimate_inertial_scheme

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")

G = 9.80665
TARGET = {"double": 1e-9, "float": 1e-4}


def _scenario(turns=True, gate=True):
    return load_scenario().overlay({"level1": {"turns": {"enabled": turns},
                                               "gate": {"enabled": gate}}})


def _angle(a, b):
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))


@pytest.mark.parametrize("turns", [True, False], ids=["turns+gate", "gate"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_check_with_turns_and_gate_over_the_mission(precision, turns):
    """600 s default mission with the scenario's gate enabled (and its turns or not)."""
    sc = _scenario(turns=turns, gate=True)
    l1 = inertial_design(sc)
    assert l1.gated and (l1.turn_tau is not None) == turns
    mc, kf = level2_designs(sc)
    r = check_export(l1, mc, kf, precision, sc, duration_s=600.0)
    assert r.samples == 120000                       # the whole mission at 200 Hz
    assert r.max_angle_diff_rad <= TARGET[precision]
    # the features were exercised: the engine cuts the AV on the flight
    from workbench.tools.export.check import simulated_imu
    t, g, a = simulated_imu(sc, l1.rate_hz, 1, 600.0)
    cut = estimate_inertial_scheme(t, g, a, **l1.engine_kwargs())[2]
    assert 0.02 < cut.mean() < 0.5


def _design(**kw):
    base = dict(filter="paper3", T=1.0, calibration=True, calibration_tau=20.0)
    cfg = Level1Config(**(base | kw)).validated()
    sc = load_scenario()
    prov = inertial_design(sc).provenance
    return design_from_config(cfg, "paper3_inertial_cal", 200.0, prov), level2_designs(sc)


def _profile(rng):
    """Level start; yaw 20 deg/s, then 7 (between release and threshold), then 1; then a
    constant 5 m/s^2 acceleration for 15 s (longer than the 10 s timeout), noise on top."""
    dt = 0.005
    seg = lambda s, v: np.full(int(round(s / dt)), v)  # noqa: E731
    yaw = np.deg2rad(np.concatenate([seg(5, 0.0), seg(5, 20.0), seg(5, 7.0), seg(5, 1.0),
                                     seg(25, 0.0)]))
    ax = np.concatenate([seg(20, 0.0), seg(15, 5.0), seg(10, 0.0)])
    n = yaw.size
    gyro = np.column_stack([np.zeros(n), np.zeros(n), yaw]) + rng.normal(0, 1e-3, (n, 3))
    f = np.column_stack([ax, np.zeros(n), np.full(n, -G)]) + rng.normal(0, 0.05, (n, 3))
    return np.arange(n) * dt, gyro, f


@pytest.mark.parametrize("precision", ["double", "float"])
def test_c_matches_the_engine_through_every_branch(precision, tmp_path):
    l1, (mc, kf) = _design(turn_threshold=np.deg2rad(10.0), turn_release=np.deg2rad(5.0),
                           turn_tau=0.2, accel_gate=1.0, angle_gate=np.deg2rad(20.0),
                           gate_timeout=10.0, gate_tau=0.05)
    t, g, f = _profile(np.random.default_rng(7))
    down, _, cut = estimate_inertial_scheme(t, g, f, **l1.engine_kwargs())
    exe = compile_export(generate_c(l1, mc, kf, precision), tmp_path, precision)
    h = run_harness(exe, g, f)
    err = _angle(h.down, down)
    assert err.max() <= {"double": 0.0, "float": TARGET["float"]}[precision]
    # the profile crosses the branches: turn with hysteresis (10 s), gate cut ended by the
    # timeout (10 s of the 15 s acceleration)
    k = np.arange(t.size)
    assert cut[(k > 1100) & (k < 3000)].all() and not cut[(k > 3200) & (k < 4000)].any()
    assert cut[(k > 4100) & (k < 5900)].all() and not cut[(k > 6100) & (k < 7000)].any()


def test_generated_comment_says_what_is_exported(tmp_path):
    sc = load_scenario()
    mc, kf = level2_designs(sc)
    c = generate_c(inertial_design(sc), mc, kf, "double")["workbench_filters.c"]
    assert "[level1.turns] enabled, [level1.gate] disabled (gate not exported" in c
    assert "#define WB_L1_GATE 0" in c and "acceleration gate: off" in c
    assert "#define WB_L1_TURN_LOWPASS 1" in c and "tau 0.5 s" in c
    assert "rollback_s = 2.0" in c and "holdoff_s = 10.0" in c          # named as not exported
    rel = np.deg2rad(sc["level1"]["turns"]["release_dps"])
    assert f"#define WB_L1_TURN_RELEASE WB_C({float(rel)!r})" in c
    on = _scenario(gate=True)
    d = inertial_design(on)
    c = generate_c(d, *level2_designs(on), "float")["workbench_filters.c"]
    assert "[level1.gate] enabled" in c and "#define WB_L1_GATE 1" in c
    assert f"#define WB_L1_GATE_MAX {int(round(10.0 * 200.0))}" in c
    assert repr(float(np.float32(np.cos(np.deg2rad(20.0))))) + "f" in c
    plain = generate_c(inertial_design(on, "paper3_inertial"), *level2_designs(on), "double")
    assert "#define WB_L1_GATE 0" in plain["workbench_filters.c"]
    assert "#define WB_L1_TURNS 0" in plain["workbench_filters.c"]


def test_float_export_with_gate_has_no_hidden_double_arithmetic(tmp_path):
    on = _scenario(gate=True)
    write_files(generate_c(inertial_design(on), *level2_designs(on), "float"), tmp_path)
    p = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic",
                        "-Wdouble-promotion", "-Wconversion", "-Wshadow", "-c",
                        str(tmp_path / "workbench_filters.c"), "-o", str(tmp_path / "f.o")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr


def test_cli_json_lists_the_exported_level1_features(tmp_path, capsys):
    from workbench.shell.cli import main

    sc = tmp_path / "gate.toml"
    sc.write_text("[level1.gate]\nenabled = true\n[level1.turns]\nrelease_dps = 3.0\n")
    rc = main(["export", "--target", "c", "--out", str(tmp_path / "out"), "--scenario",
               str(sc), "--json"])
    assert rc == 0
    import json
    f = json.loads(capsys.readouterr().out)["level1_features"]
    assert f["turns"] == {"threshold_dps": pytest.approx(5.0), "release_dps": pytest.approx(3.0),
                          "lowpass_s": 0.5}
    assert f["gate"]["angle_gate_deg"] == pytest.approx(20.0)
    assert f["gate"]["timeout_s"] == 10.0 and f["calibration_tau_s"] == 20.0
    text = (tmp_path / "out" / "workbench_filters.c").read_text()
    assert "#define WB_L1_GATE 1" in text and "[level1.gate] enabled" in text
