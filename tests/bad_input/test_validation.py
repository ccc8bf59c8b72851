"""Every user-reachable input is checked.

Bad CLI options, scenario TOML files and recordings each give exit code 2,
exactly one line on stderr naming the field and the value, no traceback and
nothing on stdout.  A representative subset runs the real console script in a
subprocess (the exit code and streams a user sees); the rest calls
:func:`workbench.shell.cli.main` in-process.

Recordings with *repairable* defects (unsorted, duplicate or gapped time
stamps, NaN/inf samples) are not refused: the reader repairs them and the
replay reports each repair in its ``issues`` (tested below); a recording that
cannot be read correctly (a unit the schema does not use, no valid rows) is
refused with exit 2.  ``replay --strict`` refuses the repairable ones too:
exit 2 and one line naming the defect.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import _synth as S
from workbench.shell.cli import main

SHORT_FLIGHT = S.SHORT_FLIGHT


def _check_refusal(code, out, err, *needles):
    assert code == 2, (code, err)
    assert out == "", out
    lines = err.strip("\n").splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "error" in lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])


def refused_inproc(capsys, argv, *needles):
    try:
        code = main(argv)
    except SystemExit as e:  # argparse usage errors
        code = e.code
    cap = capsys.readouterr()
    _check_refusal(code, cap.out, cap.err, *needles)


def refused_subprocess(argv, *needles):
    p = subprocess.run([sys.executable, "-m", "workbench.shell.cli", *argv], capture_output=True,
                       text=True, timeout=120)
    _check_refusal(p.returncode, p.stdout, p.stderr, *needles)


# ------------------------------------------------------------------ CLI options, subprocess
SUBPROCESS_CASES = [
    (["analyze", "--T", "0"], ("T", "0")),
    (["analyze", "--T", "nan", "--json"], ("T", "nan")),
    (["riccati", "--sa", "-1", "--rx", "1"], ("S_a", "-1")),
    (["riccati", "--sa", "1", "--rx", "1", "--rv", "inf"], ("R_v", "inf")),
    (["simulate", "level1", "--runs", "0"], ("--runs", "0")),
    (["simulate", "level2", "--seed", "-1", "--json"], ("--seed", "-1")),
    (["simulate", "level3"], ("level", "level3")),
    (["replay", "x.ulg", "--kind", "ulgo"], ("kind", "ulgo", "ulog")),
    (["report", "--runs", "0"], ("--runs", "0")),
    (["compare", "--scenario", "/nonexistent/scenario.toml"], ("scenario", "/nonexistent")),
]


@pytest.mark.parametrize("argv,needles", SUBPROCESS_CASES, ids=[" ".join(a) for a, _ in
                                                                  SUBPROCESS_CASES])
def test_cli_option_refused_by_console_script(argv, needles):
    refused_subprocess(argv, *needles)


# ------------------------------------------------------------------ CLI options, in-process
INPROC_CASES = [
    (["analyze", "--T", "-1"], ("T", "-1")),
    (["analyze", "--T", "inf"], ("T", "inf")),
    (["analyze", "--T", "abc"], ("--T", "abc")),
    (["riccati", "--sa", "0", "--rx", "1"], ("S_a", "0")),
    (["riccati", "--sa", "nan", "--rx", "1"], ("S_a", "nan")),
    (["riccati", "--sa", "1", "--rx", "0"], ("R_x", "0")),
    (["riccati", "--sa", "1", "--rx=-inf"], ("R_x", "-inf")),
    (["riccati", "--sa", "1", "--rx", "1", "--rv", "0"], ("R_v", "0")),
    (["riccati", "--sa", "1", "--rx", "1", "--rv", "-2"], ("R_v", "-2")),
    (["riccati", "--rx", "1"], ("--sa",)),
    (["simulate", "level1", "--runs", "-3"], ("--runs", "-3")),
    (["simulate", "level1", "--seed", "-1"], ("--seed", "-1")),
    (["simulate", "level2", "--runs", "0"], ("--runs", "0")),
    (["simulate", "level1", "--runs", "two"], ("--runs", "two")),
    (["report", "--seed", "-1"], ("--seed", "-1")),
    (["report", "--format", "docx"], ("--format", "docx")),
    (["frobnicate"], ("frobnicate",)),
]


@pytest.mark.parametrize("argv,needles", INPROC_CASES, ids=[" ".join(a) for a, _ in INPROC_CASES])
def test_cli_option_refused(capsys, argv, needles):
    refused_inproc(capsys, argv, *needles)


@pytest.fixture(scope="module")
def static_csv(tmp_path_factory):
    t, g, a, d = S.static_recording(noise=0.01)
    return S.write_csv(tmp_path_factory.mktemp("rec") / "static.csv", t, g, a, down=d)


@pytest.mark.parametrize("opt,value,needles", [
    ("--estimator", "paper4", ("estimator", "paper4", "paper3")),
    ("--peers", "vqff", ("peer", "vqff", "vqf")),
    ("--kind", "hdf", ("kind", "hdf")),
])
def test_unknown_estimator_peer_kind_refused(capsys, static_csv, opt, value, needles):
    refused_inproc(capsys, ["replay", str(static_csv), opt, value, "--json"], *needles)


def test_missing_recording_refused(capsys, tmp_path):
    refused_inproc(capsys, ["replay", str(tmp_path / "none.csv")], "none.csv", "not found")


def test_report_out_refused_when_a_file(capsys, tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    refused_inproc(capsys, ["report", "--out", str(f), "--runs", "1"], "--out", str(f))


# ------------------------------------------------------------------ scenario files
SCENARIOS = {
    "unknown_key": ("[imu.gyro]\nnoise_densty_dps_rthz = 0.01\n",
                    ("imu.gyro.noise_densty_dps_rthz", "did you mean",
                     "imu.gyro.noise_density_dps_rthz")),
    "unknown_table": ("[gps]\nrate_hz = 5.0\n", ("'gps'",)),
    "wrong_type": ('[imu]\nrate_hz = "fast"\n', ("imu.rate_hz", "fast")),
    "table_expected": ("imu = 3\n", ("imu", "3")),
    "negative_rate": ("[imu]\nrate_hz = -200.0\n", ("imu.rate_hz", "-200")),
    "zero_gnss_rate": ("[gnss]\nrate_hz = 0.0\n", ("gnss.rate_hz", "0")),
    "nan_noise": ("[imu.gyro]\nnoise_density_dps_rthz = nan\n",
                  ("imu.gyro.noise_density_dps_rthz", "nan")),
    "inf_T": ("[level1]\nT = inf\n", ("level1.T", "inf")),
    "zero_T": ("[level1]\nT = 0.0\n", ("level1.T", "0")),
    "negative_psd": ("[level2]\naccel_error_psd = -1e-4\n", ("level2.accel_error_psd", "-0.0001")),
    "negative_density": ("[imu.accel]\nnoise_density_ug_rthz = -400.0\n",
                         ("imu.accel.noise_density_ug_rthz", "-400")),
    "negative_tau": ("[level1.calibration]\ntau = -1.0\n", ("level1.calibration.tau", "-1")),
    "zero_corr_time": ("[imu.gyro]\nbias_correlation_time_s = 0.0\n",
                       ("imu.gyro.bias_correlation_time_s", "0")),
    "negative_sigma": ("[gnss]\nposition_sigma_m = -2.5\n", ("gnss.position_sigma_m", "-2.5")),
    "zero_chunk": ("[montecarlo]\nchunk_runs = 0\n", ("montecarlo.chunk_runs", "0")),
    "nan_in_list": ("[flight.turbulence]\nband_hz = [0.1, nan]\n",
                    ("flight.turbulence.band_hz[1]", "nan")),
    "nan_in_segment": ('[flight]\nsegments = [{ label = "a", duration_s = nan }]\n',
                       ("flight.segments[0].duration_s", "nan")),
    "bad_choice": ('[level1]\nbias_model = "gaus"\n', ("bias_model", "gaus")),
    "not_toml": ("[imu\nrate_hz = 1\n", ("not valid TOML",)),
}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_bad_scenario_refused_by_compare(capsys, tmp_path, name):
    text, needles = SCENARIOS[name]
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    refused_inproc(capsys, ["compare", "--scenario", str(f), "--json"], *needles)


@pytest.mark.parametrize("name", ["negative_tau", "nan_in_segment", "zero_corr_time"])
def test_bad_scenario_refused_by_simulate_before_any_run(tmp_path, name):
    text, needles = SCENARIOS[name]
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    refused_subprocess(["simulate", "level1", "--runs", "1", "--scenario", str(f), "--json"],
                       *needles)


def test_bad_scenario_refused_by_report(capsys, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SCENARIOS["nan_noise"][0])
    refused_inproc(capsys, ["report", "--out", str(tmp_path / "r"), "--scenario", str(f)],
                   "imu.gyro.noise_density_dps_rthz", "nan")
    assert not (tmp_path / "r").exists()


def test_valid_scenario_values_at_the_bounds_accepted(tmp_path):
    """Zero switches a noise source off: accepted; the check is not over-strict."""
    from workbench.scenario import load_scenario
    f = tmp_path / "ok.toml"
    f.write_text("[imu.gyro]\nturn_on_bias_dps = 0.0\nscale_factor_ppm = 0\n"
                 "[gnss]\nlatency_s = 0.0\n" + SHORT_FLIGHT)
    sc = load_scenario(f)
    assert sc["imu"]["gyro"]["turn_on_bias_dps"] == 0.0
    assert isinstance(sc["imu"]["gyro"]["scale_factor_ppm"], float)


# ------------------------------------------------------------------ recordings
UNITS = {
    "gyro_deg_s": (["time_s", "gyro_x_deg_s", "gyro_y_rad_s", "gyro_z_rad_s", "accel_x_m_s2",
                    "accel_y_m_s2", "accel_z_m_s2"], ("gyro_x_deg_s", "deg/s", "rad/s")),
    "accel_g": (["time_s", "gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s", "accel_x_g",
                 "accel_y_m_s2", "accel_z_m_s2"], ("accel_x_g", "m/s^2")),
    "time_ms": (["time_ms", "gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s", "accel_x_m_s2",
                 "accel_y_m_s2", "accel_z_m_s2"], ("time_ms", "ms")),
    "unknown_unit": (["time_s", "gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_furlong",
                      "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2"], ("gyro_z_furlong",
                                                                         "furlong")),
}


@pytest.mark.parametrize("name", sorted(UNITS))
def test_csv_header_with_mismatched_units_refused(capsys, tmp_path, name):
    head, needles = UNITS[name]
    t, g, a, _ = S.static_recording(duration_s=2.0)
    f = S.write_csv(tmp_path / f"{name}.csv", t, g, a, header=head)
    refused_inproc(capsys, ["replay", str(f), "--peers", "none", "--json"], *needles)


def test_csv_mismatched_units_refused_by_console_script(tmp_path):
    head, needles = UNITS["gyro_deg_s"]
    t, g, a, _ = S.static_recording(duration_s=2.0)
    f = S.write_csv(tmp_path / "u.csv", t, g, a, header=head)
    refused_subprocess(["replay", str(f), "--json"], *needles)


def test_csv_without_valid_rows_refused(capsys, tmp_path):
    t, g, a, d = S.static_recording(duration_s=2.0)
    a[:, 1] = np.nan
    f = S.write_csv(tmp_path / "nan.csv", t, g, a, down=d)
    refused_inproc(capsys, ["replay", str(f), "--json"], "nan.csv", "fewer than 2 rows")


def _defective(kind):
    t, g, a, d = S.static_recording(noise=0.01)
    if kind == "unsorted":
        t = t.copy()
        t[100], t[101] = t[101], t[100]
    elif kind == "duplicate":
        t = t.copy()
        t[101] = t[100]
    elif kind == "gap":
        keep = np.ones(t.size, bool)
        keep[500:800] = False
        t, g, a, d = t[keep], g[keep], a[keep], d[keep]
    elif kind == "nan":
        a = a.copy()
        a[50, 1] = np.nan
    elif kind == "inf":
        g = g.copy()
        g[60, 2] = np.inf
    return t, g, a, d


REPAIRS = {"unsorted": ("non_monotonic_time", "sorted"), "duplicate": ("duplicate_time", "dropped"),
           "gap": ("time_gap", "3.01 s"), "nan": ("nan_rows", "dropped"),
           "inf": ("nan_rows", "dropped")}


@pytest.mark.parametrize("kind", sorted(REPAIRS))
def test_repairable_recording_defect_is_reported_by_replay(capsys, tmp_path, kind):
    """Exit 0, and the JSON ``issues`` say what the reader did; the score stays right."""
    t, g, a, d = _defective(kind)
    f = S.write_csv(tmp_path / f"{kind}.csv", t, g, a, down=d)
    assert main(["replay", str(f), "--peers", "none", "--no-level2", "--estimator", "paper3",
                 "--json"]) == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    code, word = REPAIRS[kind]
    from workbench.data import read_recording
    rec = read_recording(f)
    assert code in {i.code for i in rec.issues}
    assert any(word in s for s in doc["issues"]), doc["issues"]
    # the repaired recording is still scored correctly: a level sensor at rest with
    # 0.01 m/s^2 accelerometer noise, T = 1 s: the error is ~0.01/9.81/sqrt(4 T fs) rad
    assert doc["estimators"]["paper3"]["rms_inclination_deg"] < 0.05


@pytest.mark.parametrize("kind", sorted(REPAIRS))
def test_strict_replay_refuses_a_repaired_recording(capsys, tmp_path, kind):
    """``--strict``: the same defects are exit 2, one line naming the defect's code."""
    t, g, a, d = _defective(kind)
    f = S.write_csv(tmp_path / f"{kind}.csv", t, g, a, down=d)
    code, _ = REPAIRS[kind]
    refused_inproc(capsys, ["replay", str(f), "--strict", "--peers", "none", "--no-level2",
                            "--json"], f"{kind}.csv", "--strict", code)


def test_strict_replay_accepts_a_clean_recording_and_ignores_reference_gaps(capsys, tmp_path,
                                                                          data_dir):
    """A clean CSV passes ``--strict``; so does BROAD, whose only issues are optical-truth
    gaps (they restrict the scoring, not the estimators' input)."""
    t, g, a, d = _defective("none")
    f = S.write_csv(tmp_path / "clean.csv", t, g, a, down=d)
    assert main(["replay", str(f), "--strict", "--peers", "none", "--no-level2",
                 "--estimator", "paper3", "--json"]) == 0
    capsys.readouterr()
    from workbench.data import read_recording
    rec = read_recording(data_dir / "broad" / "02_undisturbed_slow_rotation_B.hdf5")
    assert {i.code for i in rec.issues} == {"reference_gap"} and rec.repairs() == []
