"""Replay of real recordings: CLI keys and sane values, export, errors, tuning, double deck."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest

from workbench.evaluation import metrics, replay
from workbench.data import read_recording
from workbench.data.recording import Recording, Reference, Track
from workbench.core.geometry import down_from_roll_pitch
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
    t = replay.tune_level1(recs, gyro_delay=replay.BROAD_GYRO_DELAY_S)
    c = replay.BROAD_CONFIG
    assert t["T"] == c.T and t["calibration_tau"] == c.calibration_tau

    def deg(x):
        return None if x is None else pytest.approx(np.rad2deg(x))

    assert t["turn_threshold_dps"] == deg(c.turn_threshold)
    assert t["accel_gate"] == c.accel_gate and t["gate_tau"] == c.gate_tau
    assert t["angle_gate_deg"] == deg(c.angle_gate) and c.gate_timeout is None
    # the paper's scheme without the gate, tuned the same way, is not better on training
    nogate = replay.tune_level1(recs, {"accel_gate": (None,), "angle_gate_deg": (None,)},
                                gyro_delay=replay.BROAD_GYRO_DELAY_S)
    assert t["cost_deg"] <= nogate["cost_deg"]


def _broad(data_dir, training: bool):
    return [read_recording(p) for p in sorted((data_dir / "broad").glob("*.hdf5"))
            if (p.name[:2] in replay.BROAD_TRAINING) == training]


def test_broad_gyro_latency_is_identified_on_training_trials(data_dir):
    """The shipped latency is the identification's result on 02 and 07 at the shipped
    settings (a fixed point: those settings were tuned with it), the cost has a
    minimum there on the grid, and removing it matters (the cost without is more
    than twice as large: an error ω·τ about the rotation axis at up to 1400 deg/s)."""
    r = replay.identify_gyro_delay(_broad(data_dir, True), replay.BROAD_CONFIG)
    assert r["delay_s"] == pytest.approx(replay.BROAD_GYRO_DELAY_S, rel=1e-9)
    c = r["costs_deg"]
    k = r["delay_samples"]
    assert c[k] < c[k - 0.25] and c[k] < c[k + 0.25] and c[0.0] > 2.0 * c[k]


def test_broad_gyro_latency_helps_on_the_held_out_trials(data_dir):
    """Identified on the training trials only, the latency lowers the default
    estimator's inclination RMS on the translation trials and on their mean over all
    test trials; the start-up rest is still found on every test trial (it is tested
    on the gyro as measured, before the extrapolation raises the per-sample noise)."""
    cfg = replay.BROAD_CONFIG
    with_, without = [], []
    for r in _broad(data_dir, False):
        d1, b1 = replay.run_inertial(r, cfg, True, replay.BROAD_GYRO_DELAY_S)
        d0, b0 = replay.run_inertial(r, cfg, True)
        assert b1 is not None and b1 == b0
        with_.append(metrics.inclination_rms(d1, r.reference_down_imu, r.scored_mask))
        without.append(metrics.inclination_rms(d0, r.reference_down_imu, r.scored_mask))
    assert len(with_) == 4
    assert with_[0] < without[0] and with_[1] < without[1]     # trials 10 and 15
    assert np.mean(with_) < 0.9 * np.mean(without)


def test_replay_reports_vqf_on_the_compensated_gyro(data_dir):
    """With a latency removed, vqf_aligned is VQF on the same advanced gyro as the
    estimators; vqf keeps the raw samples."""
    from workbench.core import geometry
    from workbench.evaluation.peers.attitude import run_peer

    rec = read_recording(data_dir / BROAD10).slice(8000, 11000)
    res = replay.replay(rec, estimators=["av"], peers=("vqf",), level2=False)
    assert res.tuning.gyro_delay == replay.BROAD_GYRO_DELAY_S
    aligned = dataclasses.replace(rec, gyro=geometry.advance_samples(
        rec.time, rec.gyro, replay.BROAD_GYRO_DELAY_S))
    np.testing.assert_array_equal(res.down["peer:vqf_aligned"], run_peer("vqf", aligned))
    np.testing.assert_array_equal(res.down["peer:vqf"], run_peer("vqf", rec))
    assert res.to_dict()["tuning"]["gyro_delay_s"] == replay.BROAD_GYRO_DELAY_S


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
    # the heading is the estimator's own (here the known 0); no reference is read
    corr = replay.double_deck_correction(rec, rec.reference_down_imu, yaw=np.zeros(rec.n))
    later = rec.time > 10.0
    d = -(rec.accel - corr) / np.linalg.norm(rec.accel - corr, axis=1, keepdims=True)
    assert np.rad2deg(metrics.inclination_error(d, rec.reference_down_imu)[later]).max() < 1e-4
    assert np.rad2deg(metrics.inclination_error(rec.accel_down, rec.reference_down_imu)).min() > 3


def test_course_heading_is_the_heading_of_a_vehicle_moving_along_its_x_axis():
    # yaw 0.3 rad, accelerating along the body x axis: the course is the heading
    psi = 0.3
    rec = _synthetic(accel_n=(0.5 * np.cos(psi), 0.5 * np.sin(psi), 0.0))
    yaw, valid = replay.course_heading(rec)
    fast = rec.time > 5.0          # 2 m/s (COURSE_MIN_SPEED) is passed at t = 4 s
    np.testing.assert_allclose(yaw[fast & valid], psi, atol=1e-12)
    assert not valid[rec.time < 3.0].any()
    with pytest.raises(ValueError, match="faster than"):
        replay.course_heading(_synthetic(n=200))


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


# ------------------------------------------------------------------ estimator objects, bad GNSS

def _with_gnss(rec, time, pos=None, vel=None):
    import dataclasses
    m = len(time)
    pos = np.zeros((m, 3)) if pos is None else pos
    vel = np.zeros((m, 3)) if vel is None else vel
    return dataclasses.replace(rec, gnss=Track(time=np.asarray(time, float), position_ned=pos,
                                               velocity_ned=vel))


@pytest.mark.parametrize("time, vel, why", [
    ([1.0], None, "1 fix"),
    ([0.0, 2.0, 1.0], None, "not in strictly increasing time order"),
    ([0.0, 1.0, 2.0], np.array([[0, 0, 0], [np.nan, 0, 0], [0, 0, 0]], float), "NaN"),
])
def test_unusable_gnss_runs_level1_only_and_says_why(time, vel, why):
    rec = _with_gnss(_synthetic(n=1000), time, vel=vel)
    assert any(why in p for p in replay.gnss_problems(rec))
    res = replay.replay(rec, peers=(), outages_s=())
    d = res.to_dict()
    assert "level2" not in d and "double_deck" not in d["estimators"]
    assert any("GNSS unusable" in n and why in n for n in d["notes"])
    assert any(n.startswith("double_deck not run") for n in d["notes"])


def test_unusable_gnss_with_strict_exits_2(monkeypatch, capsys):
    import workbench.data as data
    rec = _with_gnss(_synthetic(n=1000), [0.0, 2.0, 1.0])
    monkeypatch.setattr(data, "read_recording", lambda path, kind="auto": rec)
    code, out, err = _cli(capsys, "any.csv", "--strict", "--peers", "none")
    assert code == 2 and "unusable GNSS" in err and len(err.strip().splitlines()) == 1
    code, out, err = _cli(capsys, "any.csv", "--peers", "none", "--json")
    assert code == 0 and "level 1 only" in " ".join(json.loads(out)["notes"])


def test_no_gnss_says_level1_only(data_dir):
    rec = read_recording(data_dir / BROAD10).slice(8000, 11000)
    res = replay.replay(rec, estimators=["av"], peers=())
    assert "no GNSS in the recording: level 1 only" in res.notes


def test_replay_accepts_estimator_objects_and_refuses_others():
    rec = _synthetic(n=1000)
    mine = replay.BodyFrameEstimator("my_paper3_T", calibration=False)
    res = replay.replay(rec, estimators=[mine, "av"], peers=(), level2=False)
    assert list(res.estimators) == ["my_paper3_T", "av"]
    np.testing.assert_allclose(res.down["my_paper3_T"], replay.replay(
        rec, estimators=["paper3"], peers=(), level2=False).down["paper3"])
    with pytest.raises(ValueError, match="name or an Estimator"):
        replay.replay(rec, estimators=[3.0], peers=())


def test_tuning_provenance_is_structured(data_dir):
    rec = read_recording(data_dir / BROAD10).slice(8000, 11000)
    t = replay.Tuning.for_recording(rec)
    assert t.method == "tune_level1" and t.tuned_on == ("broad/02", "broad/07")
    assert t.config is replay.BROAD_CONFIG and not t.is_training_data
    d = replay.replay(rec, estimators=["av"], peers=()).to_dict()
    assert d["tuning"]["method"] == "tune_level1" and d["tuning"]["tuned_on"] == list(t.tuned_on)
    assert not any(k.startswith("_") for k in d.get("level2", {}))


def test_default_estimator_is_best_any_orientation_form_on_training_trials(data_dir):
    """The default is chosen on BROAD 02 and 07 only: the any-orientation form of least
    RMS-over-trials inclination error (the body-frame paper3_cal is worse there)."""
    est = replay.ESTIMATOR_OBJECTS[replay.DEFAULT_ESTIMATOR]
    assert est.any_orientation
    recs = [read_recording(p) for p in sorted((data_dir / "broad").glob("*.hdf5"))
            if p.name[:2] in replay.BROAD_TRAINING]
    names = ["paper3_inertial", "paper3_inertial_cal", "paper3_cal"]
    cost = {n: 0.0 for n in names}
    for r in recs:
        res = replay.replay(r, estimators=names, peers=(), level2=False, budget=False)
        for n in names:
            cost[n] += res.estimators[n]["rms_inclination_deg"] ** 2
    best = min((n for n in names if replay.ESTIMATOR_OBJECTS[n].any_orientation), key=cost.get)
    assert best == replay.DEFAULT_ESTIMATOR and cost[best] < cost["paper3_cal"]


def test_navego_closed_double_deck_bias_estimates_within_bounds(data_dir):
    """Bounds against the file's realised biases (from the truth), after the whole flight
    (six 180° turns): gyro 0.05 deg/s on every axis (across gravity always observable,
    about gravity in turns; measured 0.010-0.014); accelerometer 3 mg vertical (always
    observable; measured 1.3) and 8 mg horizontal (observable only as the heading
    changes; measured 2.5 forward, 4.3 lateral).  With the biases found the tilt over
    the last fifth of the flight is below 0.6 deg (measured 0.35; the accelerometer
    vertical alone is off by the biases, 2.9 deg)."""
    rec = read_recording(data_dir / "navego" / "imu1.mat")
    res = replay.replay(rec, estimators=["double_deck"], peers=(), outages_s=(), budget=False)
    b = replay.bias_estimates(res)
    dd, truth = b["double_deck"], b["truth"]
    assert np.all(np.abs(np.subtract(dd["gyro_bias_dps"], truth["gyro_bias_dps"])) < 0.05)
    e = np.abs(np.subtract(dd["accel_bias_mg"], truth["accel_bias_mg"]))
    assert e[2] < 3.0 and e[0] < 8.0 and e[1] < 8.0
    err = res.error_deg("double_deck")
    assert np.sqrt(np.mean(err[int(0.8 * err.size):] ** 2)) < 0.6
    assert res.level2_noise["attitude_from"] == "double_deck"
    # no rest is taken from the first seconds: the vehicle accelerates from t = 0
    assert res.outputs["double_deck"].info["initial_gyro_bias_dps"] is None


def test_data_dir_defaults_to_the_shared_folder_beside_the_project(monkeypatch, data_dir):
    """Without $WORKBENCH_DATA the recordings are ``../shared/data`` from the project root."""
    from pathlib import Path

    monkeypatch.delenv("WORKBENCH_DATA", raising=False)
    root = Path(__file__).resolve().parents[1]
    expected = (root.parent / "shared" / "data").resolve()
    if expected.is_dir():
        assert replay.data_dir() == expected
    else:      # the suite reads the recordings from elsewhere: the message names the folder
        with pytest.raises(ValueError, match="shared/data"):
            replay.data_dir()


def test_level2_is_designed_from_the_noise_identified_in_the_innovations(data_dir):
    """On NaveGo the S_a fitted to Z2's third differences is used (not the scenario's),
    the fitted white part agrees with the GNSS file's stated velocity sigma (within
    15 %; measured 7.5 %), the model fits the lags (relative residual below 25 %;
    measured 13 %), and the KF designed from it beats GNSS alone in velocity after
    the first 10 % (measured 0.046 against 0.073 m/s; with the scenario's S_a 0.107)."""
    rec = read_recording(data_dir / "navego" / "imu1.mat")
    res = replay.replay(rec, estimators=["double_deck"], peers=(), outages_s=(), budget=False)
    n = res.level2_noise
    assert n["S_a_source"] == "identified from Z2" and n["S_a"] == n["identified"]["S_a"]
    assert n["S_a"] > 10 * n["S_a_scenario"]
    assert n["identified"]["sigma_v_mps"] == pytest.approx(n["sigma_v_mps"], rel=0.15)
    assert n["identified"]["rms_relative_residual"] < 0.25
    s = replay.settled_scores(res, ["double_deck", "gnss_alone"])
    assert s["double_deck"]["level2"]["kf_full"]["velocity_rms_mps"] < \
        s["gnss_alone"]["velocity_rms_mps"]


def test_level2_falls_back_to_the_scenario_when_s_a_cannot_be_identified():
    from workbench.evaluation.replay.levels import identify_from_innovations

    t = np.cumsum(np.r_[0.0, np.full(99, 0.2)])
    t[50:] += 0.05                                   # one irregular epoch
    fit, why = identify_from_innovations(t, np.zeros((2, 100)))
    assert fit is None and "uniformly" in why
    fit, why = identify_from_innovations(0.2 * np.arange(20), np.zeros((2, 20)))
    assert fit is None and "at least 40" in why


def test_replay_mc_tuned_is_the_cascade_optimum_for_the_recordings_noise(data_dir):
    """``mc_tuned`` is designed from the same noise as the KFs: its normalised cost J at
    that noise is at most the scenario cascade's, and no better than 2 (J = 2 only for
    the full KF itself, which the cascade's structure cannot reach)."""
    from workbench.analysis.tuning import cascade_cost
    from workbench.models.errormodels import Level2Noise
    from workbench.evaluation.replay.levels import level2_estimators
    from workbench.scenario import load_scenario

    rec = read_recording(data_dir / "navego" / "imu1.mat")
    ests, noise = level2_estimators(rec)
    assert set(ests) == {"kf_full", "kf_reduced", "mc", "mc_tuned"}
    n = Level2Noise(S_a=noise["S_a"], R_x=noise["R_x"], R_v=noise["R_v"])
    l2 = load_scenario()["level2"]
    tuned = noise["mc_tuned_time_constants_s"]
    J_tuned = cascade_cost((tuned["T"], tuned["T2"], tuned["T1"]), n)
    J_sc = cascade_cost((l2["T_accel"], l2["T_velocity"], l2["T_position"]), n)
    assert 2.0 < J_tuned <= J_sc
    for f in (0.8, 1.25):        # a local minimum: every time constant scaled either way
        for k in ("T", "T2", "T1"):
            Ts = {**tuned, k: tuned[k] * f}
            assert cascade_cost((Ts["T"], Ts["T2"], Ts["T1"]), n) >= J_tuned * (1 - 1e-6)


def test_table_and_plot_of_a_replay():
    """``.table()``: one row per estimator and peer, SI scores equal to the document's
    degrees and to the settled-span score; default and best peer marked; ``.plot()`` a
    Figure."""
    import matplotlib.figure
    import matplotlib.pyplot as plt
    import pandas as pd

    from workbench.evaluation.peers import attitude as peerlib

    rec = _synthetic(n=3000)
    peers = [p for p in replay.FAST_PEERS if p in peerlib.ALL_PEERS][:2]
    res = replay.replay(rec, estimators=["paper3", "av", "paper3_cal"], peers=peers,
                        level2=False)
    t = res.table()
    doc = res.to_dict()
    assert isinstance(t, pd.DataFrame)
    assert list(t.index) == [*res.estimators, *(f"peer:{p}" for p in res.peers)]
    assert t["is_default"].sum() == 1 and t.loc[res.default_estimator, "is_default"]
    for n in res.estimators:
        assert t.loc[n, "source"] == "estimator"
        assert float(np.rad2deg(t.loc[n, "rms_inclination_rad_whole_run"])) == \
            doc["estimators"][n]["rms_inclination_deg"]
        settled = res.settled_scores([n])[n]["tilt_rms_rad"]
        assert t.loc[n, "rms_inclination_rad_settled"] == settled
    for p in res.peers:
        assert float(np.rad2deg(t.loc[f"peer:{p}", "rms_inclination_rad_whole_run"])) == \
            doc["peers"][p]["rms_inclination_deg"]
    if res.peers:
        best = min(res.peers, key=lambda p: res.peers[p]["rms_inclination_deg"])
        assert t.loc[f"peer:{best}", "is_best_peer"] and t["is_best_peer"].sum() == 1
    else:
        assert not t["is_best_peer"].any()
    fig = res.plot()
    try:
        assert isinstance(fig, matplotlib.figure.Figure) and len(fig.axes) == 2
    finally:
        plt.close(fig)
