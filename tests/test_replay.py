"""Replay of real recordings: CLI keys and sane values, export, errors, tuning, double deck."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from workbench import metrics, replay
from workbench.data import read_recording
from workbench.data.recording import Recording, Reference, Track
from workbench.geometry import down_from_roll_pitch
from workbench.shell.cli import main

BROAD10 = "broad/10_undisturbed_slow_translation_A.hdf5"
PX4 = "px4/sample.ulg"


def _cli(capsys, *argv):
    code = main(["replay", *map(str, argv)])
    out = capsys.readouterr()
    return code, out.out, out.err


def _av_rms_deg(path) -> float:
    rec = read_recording(path)
    return float(np.rad2deg(metrics.inclination_rms(-rec.accel / np.linalg.norm(
        rec.accel, axis=1, keepdims=True), rec.reference_down_imu, rec.scored_mask)))


@pytest.mark.parametrize("rel, kind, rate, ref", [(BROAD10, "broad", 285.714, "optical"),
                                                  (PX4, "ulog", 250.0, "ekf2")])
def test_replay_json_keys_and_values(capsys, data_dir, rel, kind, rate, ref):
    code, out, err = _cli(capsys, data_dir / rel, "--json", "--peers", "vqf")
    assert code == 0, err
    d = json.loads(out)
    for k in ("kind", "duration_s", "rate_hz", "reference", "estimators", "peers"):
        assert k in d
    assert d["kind"] == kind and d["reference"] == ref
    assert d["rate_hz"] == pytest.approx(rate, rel=1e-4)
    rec = read_recording(data_dir / rel)
    assert d["duration_s"] == pytest.approx(rec.time[-1] + 1 / rec.rate_hz, rel=1e-6)
    for name in ("paper3_cal", "paper3_cal_nogate", "paper3", "aperiodic", "astatic3", "kf2",
                 "av"):
        assert np.isfinite(d["estimators"][name]["rms_inclination_deg"])
    assert "vqf" in d["peers"]
    av = _av_rms_deg(data_dir / rel)          # the raw AV, computed here, not by replay
    assert d["estimators"]["av"]["rms_inclination_deg"] == pytest.approx(av, rel=1e-9)
    assert d["estimators"]["paper3_cal"]["rms_inclination_deg"] < 0.5 * av
    assert "level2" not in d                  # neither file has GNSS
    assert d["tuning"]["source"]


def test_broad_test_trial_is_not_training_data(capsys, data_dir):
    code, out, _ = _cli(capsys, data_dir / BROAD10, "--json", "--peers", "none",
                        "--estimator", "paper3_cal")
    d = json.loads(out)
    assert code == 0 and list(d["estimators"]) == ["paper3_cal"] and d["peers"] == {}
    assert d["tuning"]["is_training_data"] is False
    assert d["tuning"]["tuned_on"] == ["broad/02", "broad/07"]


def test_export_columns(capsys, data_dir, tmp_path):
    out_csv = tmp_path / "sub" / "px4.csv"
    code, out, err = _cli(capsys, data_dir / PX4, "--peers", "none", "--export", out_csv)
    assert code == 0, err
    with open(out_csv) as f:
        rows = list(csv.reader(f))
    assert rows[0][:4] == ["time_s", "down_x", "down_y", "down_z"]
    rec = read_recording(data_dir / PX4)
    assert len(rows) == rec.n + 1
    a = np.array([[float(x) if x else np.nan for x in r] for r in rows[1:]])
    np.testing.assert_allclose(a[:, 0], rec.time, atol=1e-8)
    np.testing.assert_allclose(np.linalg.norm(a[:, 1:4], axis=1), 1.0, atol=1e-7)
    i = rows[0].index("inclination_error_deg")
    err_deg = np.rad2deg(metrics.inclination_error(a[:, 1:4], rec.reference_down_imu))
    np.testing.assert_allclose(a[:, i], err_deg, atol=1e-5, equal_nan=True)
    assert not list(tmp_path.glob("sub/.*.tmp"))


def test_export_unknown_estimator_is_exit_2(capsys, data_dir, tmp_path):
    code, out, err = _cli(capsys, data_dir / PX4, "--estimator", "paper33",
                          "--export", tmp_path / "x.csv")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "paper3" in err


@pytest.mark.parametrize("content", [b"not a recording at all\n", b"ULog\x01\x12\x35garbage"])
def test_bad_file_exit_2_one_line(capsys, tmp_path, content):
    p = tmp_path / "bad.ulg"
    p.write_bytes(content)
    code, out, err = _cli(capsys, p, "--json")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "bad.ulg" in err


def test_missing_file_exit_2(capsys, tmp_path):
    code, _, err = _cli(capsys, tmp_path / "nope.hdf5")
    assert code == 2 and "not found" in err


def test_data_dir_env(monkeypatch, tmp_path):
    monkeypatch.setenv("WORKBENCH_DATA", str(tmp_path))
    assert replay.data_dir() == tmp_path.resolve()
    monkeypatch.setenv("WORKBENCH_DATA", str(tmp_path / "missing"))
    with pytest.raises(ValueError, match="WORKBENCH_DATA"):
        replay.data_dir()


def test_recordings_in_skips_navego_companions(data_dir):
    names = [p.name for p in replay.recordings_in(data_dir)]
    assert "imu1.mat" in names and "gnss.mat" not in names and "ref.mat" not in names
    assert "sample.ulg" in names and sum(n.endswith(".hdf5") for n in names) == 6


def test_broad_settings_are_the_tuning_result_on_training_trials(data_dir):
    recs = [read_recording(p) for p in sorted((data_dir / "broad").glob("*.hdf5"))
            if p.name[:2] in replay.BROAD_TRAINING]
    assert len(recs) == 2
    t = replay.tune_level1(recs)
    c = replay.BROAD_CONFIG
    assert t["T"] == c.T and t["calibration_tau"] == c.calibration_tau
    deg = (lambda x: None if x is None else pytest.approx(np.rad2deg(x)))
    assert t["turn_threshold_dps"] == deg(c.turn_threshold)
    assert t["accel_gate"] == c.accel_gate and t["gate_tau"] == c.gate_tau
    assert t["angle_gate_deg"] == deg(c.angle_gate) and c.gate_timeout is None
    # the paper's scheme without the gate, tuned the same way, is not better on training
    nogate = replay.tune_level1(recs, {"accel_gate": (None,), "angle_gate_deg": (None,)})
    assert t["cost_deg"] <= nogate["cost_deg"]


def _synthetic(n=4000, rate=100.0, accel_n=(0.5, -0.3, 0.0)):
    """Level sensor, yaw 0, constant NED acceleration: GNSS velocity v = a t at 5 Hz."""
    t = np.arange(n) / rate
    a = np.asarray(accel_n)
    tg = np.arange(0.0, t[-1], 0.2)
    gnss = Track(time=tg, velocity_ned=np.outer(tg, a), position_ned=np.outer(0.5 * tg ** 2, a))
    z = np.zeros(n)
    ref = Reference("truth", t, down_from_roll_pitch(z, z), roll=z, pitch=z, yaw=z)
    f = np.tile(a - [0.0, 0.0, 9.80665], (n, 1))
    return Recording("syn", "csv", t, np.zeros((n, 3)), f, rate, "FRD", frd=True, gnss=gnss,
                     reference=ref)


def test_gnss_acceleration_recovers_constant_acceleration():
    rec = _synthetic()
    a = replay.gnss_acceleration_ned(rec)
    # p F(p) on the ramp v = a t: a·F(0) = a after the transient (T = 0.5 s)
    np.testing.assert_allclose(a[rec.time > 10.0], np.tile([0.5, -0.3, 0.0], (
        int((rec.time > 10.0).sum()), 1)), atol=1e-6)


def test_double_deck_restores_the_vertical():
    rec = _synthetic()
    corr = replay.double_deck_correction(rec, rec.reference_down_imu)
    later = rec.time > 10.0
    d = -(rec.accel - corr) / np.linalg.norm(rec.accel - corr, axis=1, keepdims=True)
    assert np.rad2deg(metrics.inclination_error(d, rec.reference_down_imu)[later]).max() < 1e-4
    assert np.rad2deg(metrics.inclination_error(rec.accel_down, rec.reference_down_imu)).min() > 3


def test_body_from_ned_gravity_is_down_vector():
    rng = np.random.default_rng(3)
    r, p, y = rng.uniform(-1, 1, (3, 50))
    v = replay.body_from_ned(np.tile([0.0, 0.0, 1.0], (50, 1)), r, p, y)
    np.testing.assert_allclose(v, down_from_roll_pitch(r, p), atol=1e-12)


def test_navego_level2_and_double_deck(data_dir):
    rec = read_recording(data_dir / "navego" / "imu1.mat")
    res = replay.replay(rec, peers=(), outages_s=(30.0,))
    d = res.to_dict()
    g = d["level2"]["gnss_alone"]["rms_horizontal_m"]
    assert 5.0 < g < 9.0                           # the file's GNSS: ~7 m RMS (README/issue)
    for name in ("kf_full", "kf_reduced", "mc"):
        assert d["level2"][name]["rms_horizontal_m"] < g
    assert "30s" in d["level2_outages"]
    av = d["estimators"]["av"]["rms_inclination_deg"]
    assert 9.0 < av < 14.0                        # the issue: AV ~11 deg RMS
    assert d["estimators"]["paper3_cal"]["rms_inclination_deg"] < 0.6 * av
    assert d["estimators"]["paper3_cal_dd"]["rms_inclination_deg"] < \
        d["estimators"]["paper3_cal"]["rms_inclination_deg"]
    b = d["error_budget"]
    assert 40 < np.mean(b["accel_bias_mg"]) < 60 and 2 < np.mean(b["gyro_bias_dps"]) < 4
    assert b["without_accel_bias_deg"] < d["estimators"]["paper3_cal"]["rms_inclination_deg"]
