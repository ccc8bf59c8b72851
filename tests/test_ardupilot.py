"""ArduPilot DataFlash reader: the shared log (units, frames, trim, time base, phases) and
small synthetic logs written from FMT records (layouts of 4.x, Copter 3.3 and 3.5, instance
and reference selection, bad input).

Tolerances
----------
* Synthetic logs store the attitude in centidegrees (``c`` columns): 0.005 deg
  quantisation, so reference and accelerometer vertical agree to 0.01 deg.
* The shared log at rest (455-459 s, after the crash): local gravity 9.78 m/s^2
  at 5.6 deg latitude, and an accelerometer bias of up to 0.15 m/s^2 (0.9 deg)
  is within the reference budget of a consumer IMU after a 30 g impact; the
  trim is 7.07 deg, so a trim error shows as a 6-8 deg disagreement.
"""

from __future__ import annotations

import json
import os
import struct

import _dataflash as D
import numpy as np
import pytest

from workbench.evaluation import metrics
from workbench.data import detect_kind, read_recording
from workbench.data.ardupilot import IMPACT_SPECIFIC_FORCE, board_from_vehicle, read_ardupilot
from workbench.data.dataflash import FORMAT_CHARS, parse_dataflash, read_dataflash
from workbench.shell.cli import main

TRIM_Y = -0.1234          # AHRS_TRIM_Y of the shared log (rad)


@pytest.fixture(scope="module")
def sample(data_dir):
    return read_ardupilot(data_dir / "ardupilot" / "sample.bin")


def _write(tmp_path, data: bytes, name="log.bin"):
    p = tmp_path / name
    p.write_bytes(data)
    return p


def _codes(rec):
    return {i.code for i in rec.issues}


def _incl_deg(a, b):
    return np.degrees(metrics.inclination_error(a, b))


# ------------------------------------------------------------------------------ shared log

def test_sample_units_frames_at_rest(sample):
    """At rest (455-459 s): |f| ~ g, gyros ~ 0, and the AV agrees with XKQ (the board
    attitude) and with XKF1 after the trim, not with XKF1 as logged."""
    t = sample.time + sample.time_origin_s
    rest = (t > 455.0) & (t < 459.0)
    assert rest.sum() > 1000
    fn = np.linalg.norm(sample.accel[rest], axis=1)
    assert abs(fn.mean() - 9.78) < 0.1
    assert np.abs(sample.gyro[rest]).max() < 0.02
    assert sample.reference.source == "ekf3"
    e_q = _incl_deg(sample.accel_down[rest], sample.reference_down_imu[rest])
    assert np.nanmean(e_q) < 1.0
    df = read_dataflash(sample.path)
    x = df.read("XKF1")
    tx = x["TimeUS"] * 1e-6
    mx = (tx > 455.0) & (tx < 459.0)
    r, p, y = (np.radians(x[k][mx]) for k in ("Roll", "Pitch", "Yaw"))
    trim = sample.metadata["ardupilot"]["trim_rad"]
    assert trim[1] == pytest.approx(TRIM_Y, abs=1e-3)
    av = np.mean(sample.accel_down[rest], axis=0)
    d_trim = board_from_vehicle(r, p, y, *trim)[:, 2, :].mean(axis=0)
    d_raw = board_from_vehicle(r, p, y, 0.0, 0.0)[:, 2, :].mean(axis=0)
    assert _incl_deg(av, d_trim) < 1.0
    assert 6.0 < _incl_deg(av, d_raw) < 8.0
    # the trimmed XKF1 is XKQ to the centidegree logging of XKF1, over the whole log
    e = _incl_deg(board_from_vehicle(np.radians(x["Roll"]), np.radians(x["Pitch"]),
                                     np.radians(x["Yaw"]), *trim)[:, 2, :],
                  sample.reference.down)
    assert np.nanmedian(e) < 0.05


def test_sample_time_base_gaps_and_gnss(sample):
    md = sample.metadata
    assert md["time_origin_s"] == pytest.approx(417.564048, abs=1e-6)
    assert sample.time[0] == 0.0
    assert sample.rate_hz == pytest.approx(299.0, abs=1.0)
    assert sample.time[-1] + sample.time_origin_s == pytest.approx(459.06, abs=0.01)
    gaps = [i for i in sample.issues if i.code == "time_gap" and i.series == "imu"]
    assert len(gaps) == 1 and gaps[0].count == 2
    d = np.diff(sample.time)
    big = np.flatnonzero(d > 0.05)
    t_gap = sample.time[big] + sample.time_origin_s
    assert np.all((t_gap > 430.6) & (t_gap < 431.1))
    assert d[big].max() == pytest.approx(0.22, abs=0.01)
    # never filled: every sample is a logged IMU[I=0] record
    df = read_dataflash(sample.path)
    assert sample.n == int(np.sum(df.read("IMU")["I"] == 0))
    assert sample.gnss.time.size == 158                       # Status 3 in 158 of 160
    assert "invalid_fix" in _codes(sample)
    tg = sample.gnss.time + sample.time_origin_s
    assert not np.any((tg > 444.5) & (tg < 454.1))            # GNSS lost 444.4-454.2 s
    assert md["ardupilot"]["gps_week_ms"][0] > 1e8            # GMS kept apart from boot time


def test_sample_instances_clipping_phases(sample, data_dir):
    md = sample.metadata["ardupilot"]
    assert md["imu_instances"] == [0, 1, 2]
    assert md["imu_instance"] == 0 and "EK3_IMU_MASK=1" in md["imu_choice"]
    r2 = read_ardupilot(data_dir / "ardupilot" / "sample.bin", imu=2)
    assert r2.metadata["ardupilot"]["imu_instance"] == 2
    assert not np.array_equal(r2.accel[:100], sample.accel[:100])
    assert md["vibration"]["clip_count"] == 102
    assert r2.metadata["ardupilot"]["vibration"]["clip_count"] == 69
    tc = sample.time[sample.accel_clipped] + sample.time_origin_s
    assert tc.size > 0 and np.all((tc > 444.0) & (tc < 445.0))
    ph = md["phases"]
    assert ph["armed_s"][0][0] == 0.0
    assert ph["armed_s"][0][1] + sample.time_origin_s == pytest.approx(444.0588, abs=1e-3)
    assert 444.3 <= ph["impact_s"] + sample.time_origin_s <= 444.5
    t = sample.time + sample.time_origin_s
    # scored while flying (STAT.isFlying from 440.96 s) and armed (disarmed at 444.06 s)
    assert ph["flying_s"][0][0] + sample.time_origin_s == pytest.approx(440.96, abs=0.01)
    flying = (t > 440.97) & (t < 444.05)
    assert sample.score[flying].all() and not sample.score[~flying & ((t < 440.95) |
                                                                      (t > 444.06))].any()
    assert np.linalg.norm(sample.accel[t < 444.3], axis=1).max() < IMPACT_SPECIFIC_FORCE
    armed = read_ardupilot(sample.path, score_phase="armed")
    assert armed.score[t < 444.0].all() and not armed.score[t > 444.06].any()


def test_numpy_decoding_equals_pymavlink(data_dir, monkeypatch):
    """The FMT-driven numpy decoding gives pymavlink's values (scaled columns included)."""
    # pymavlink's import sets MAVLINK_DIALECT (to "all") when unset: restored after the test
    monkeypatch.setenv("MAVLINK_DIALECT", os.environ.get("MAVLINK_DIALECT", "all"))
    DFReader = pytest.importorskip("pymavlink.DFReader")
    for ch, (dt, div, count) in FORMAT_CHARS.items():
        s, mult, _ = DFReader.FORMAT_TO_STRUCT[ch]
        assert np.dtype(dt).itemsize * count == struct.calcsize("<" + s), ch
        assert (div is None) == (mult is None) and (div is None or div * mult == pytest.approx(1))
    path = data_dir / "ardupilot" / "sample.bin"
    df = read_dataflash(path)
    r = DFReader.DFReader_binary(str(path))
    want = {"IMU": [], "XKF1": [], "GPS": []}
    while len(want["IMU"]) < 600 or len(want["XKF1"]) < 50 or len(want["GPS"]) < 10:
        m = r.recv_match(type=list(want))
        if m is None:
            break
        want[m.get_type()].append(m.to_dict())
    for name, rows in want.items():
        cols = df.read(name)
        for c in rows[0]:
            if c == "mavpackettype":
                continue
            ref = np.array([row[c] for row in rows], dtype=float)
            np.testing.assert_allclose(cols[c][:ref.size], ref, rtol=1e-12, atol=0, err_msg=c)
    assert df.count("IMU") == 37056 and not df.issues


def test_sample_auto_kind(data_dir):
    assert detect_kind(data_dir / "ardupilot" / "sample.bin") == "ardupilot"


# ------------------------------------------------------------------------------ synthetic logs

def test_modern_layout_time_base_and_gap(tmp_path):
    data = D.static_log(rate_hz=100.0, duration_s=3.0, gap=(1.0, 1.15), t0_s=200.0)
    rec = read_recording(_write(tmp_path, data))
    assert rec.kind == "ardupilot" and rec.time_origin_s == pytest.approx(200.0)
    assert rec.n == 300 - 15                                  # 15 records not logged
    d = np.diff(rec.time)
    assert d.max() == pytest.approx(0.16, abs=1e-6)           # kept, not filled
    gap = [i for i in rec.issues if i.code == "time_gap" and i.series == "imu"]
    assert len(gap) == 1 and gap[0].count == 1
    np.testing.assert_allclose(np.linalg.norm(rec.accel, axis=1), D.G, rtol=1e-6)
    assert np.nanmax(_incl_deg(rec.accel_down, rec.reference_down_imu)) < 0.01


def test_copter33_layout_timems_split_imus_ekf1(tmp_path):
    data = D.static_log(D.COPTER33, messages=("IMU", "EKF1", "ATT"), imus=2, t0_s=50.0,
                        trim=(0.0, 0.05))
    p = _write(tmp_path, data)
    rec = read_ardupilot(p)
    assert rec.reference.source == "ekf1"
    assert rec.time_origin_s == pytest.approx(50.0)
    assert rec.rate_hz == pytest.approx(50.0, rel=1e-6)
    assert np.nanmax(_incl_deg(rec.accel_down, rec.reference_down_imu)) < 0.01
    assert rec.gyro[0, 0] == pytest.approx(0.01)
    r1 = read_ardupilot(p, imu=1)
    assert r1.gyro[0, 0] == pytest.approx(0.02) and r1.metadata["ardupilot"]["imu_message"] \
        == "IMU2"
    with pytest.raises(ValueError, match="IMU instance 2 not in the log"):
        read_ardupilot(p, imu=2)


def test_instance_from_primary_core(tmp_path):
    """EK3_IMU_MASK = 6 (IMUs 1 and 2), EK3_PRIMARY = 1: the primary core runs on IMU 2."""
    data = D.static_log(params={"EK3_IMU_MASK": 6, "EK3_PRIMARY": 1})
    rec = read_ardupilot(_write(tmp_path, data))
    md = rec.metadata["ardupilot"]
    assert md["imu_instance"] == 2 and "primary core 1 runs on IMU 2" in md["imu_choice"]
    assert rec.gyro[0, 0] == pytest.approx(0.03)
    rec0 = read_ardupilot(_write(tmp_path, D.static_log(), "b.bin"))
    assert rec0.metadata["ardupilot"]["imu_instance"] == 0
    assert "first IMU instance" in rec0.metadata["ardupilot"]["imu_choice"]


def test_second_core_xkf6_xkq2(tmp_path):
    """Copter 3.5 layout: core 1 logged as XKF6/XKQ2; EK3_PRIMARY = 1 reads it."""
    other = (0.25, 0.1, -0.4)
    kw = dict(layout=D.COPTER35, messages=("IMU", "XKF1", "XKQ1", "ATT"), cores=2,
              core_attitude=other)
    p1 = _write(tmp_path, D.static_log(params={"EK3_PRIMARY": 1, "EK3_IMU_MASK": 3}, **kw))
    rec = read_ardupilot(p1)
    d1 = D.euler_dcm(*other)[2, :]
    assert rec.metadata["ardupilot"]["reference_attitude"].startswith("XKQ2")
    d1 = np.broadcast_to(d1, rec.reference.down.shape)
    assert np.nanmax(_incl_deg(rec.reference.down, d1)) < 1e-4
    assert rec.metadata["ardupilot"]["imu_instance"] == 1
    p0 = _write(tmp_path, D.static_log(params={"EK3_PRIMARY": 0, "EK3_IMU_MASK": 3}, **kw),
                "c0.bin")
    rec0 = read_ardupilot(p0)
    assert rec0.metadata["ardupilot"]["reference_attitude"].startswith("XKQ1")
    assert np.nanmax(_incl_deg(rec0.accel_down, rec0.reference_down_imu)) < 1e-3
    # without the quaternions the Euler messages of the same core are used
    kw["messages"] = ("IMU", "XKF1", "ATT")
    rec_e = read_ardupilot(_write(tmp_path, D.static_log(
        params={"EK3_PRIMARY": 1, "EK3_IMU_MASK": 3}, **kw), "e.bin"))
    assert rec_e.metadata["ardupilot"]["reference_euler"] == "XKF6"
    assert np.nanmax(_incl_deg(rec_e.reference.down, d1[:rec_e.reference.down.shape[0]])) < 0.01


@pytest.mark.parametrize("messages, source", [
    (("IMU", "XKF1", "NKF1", "ATT"), "ekf3"),
    (("IMU", "NKF1", "ATT"), "ekf2"),
    (("IMU", "ATT"), "dcm"),
])
def test_reference_order_modern(tmp_path, messages, source):
    rec = read_ardupilot(_write(tmp_path, D.static_log(messages=messages, trim=(0.03, -0.1))))
    assert rec.reference.source == source
    # vehicle attitudes (XKF1/NKF1/ATT) turned back by the trim: the IMU frame
    assert np.nanmax(_incl_deg(rec.accel_down, rec.reference_down_imu)) < 0.01


def test_reference_order_old(tmp_path):
    both = D.COPTER33 | {"NKF1": ("IccCffffffccc", D.COPTER33["EKF1"][1])}
    rec = read_ardupilot(_write(tmp_path, D.static_log(both, messages=("IMU", "EKF1", "NKF1",
                                                                        "ATT"), imus=1)))
    assert rec.reference.source == "ekf2"


def test_trim_matters(tmp_path):
    """XKF1 alone with a 7 deg trim: the reader's board reference agrees with the AV; the
    untrimmed vehicle attitude would be off by the trim."""
    rec = read_ardupilot(_write(tmp_path, D.static_log(messages=("IMU", "XKF1"),
                                                       trim=(0.0, TRIM_Y))))
    assert np.nanmax(_incl_deg(rec.accel_down, rec.reference_down_imu)) < 0.01
    r, p = np.radians(rec.reference.roll), rec.reference.pitch
    assert r.size and np.allclose(p, -0.05, atol=1e-3)        # the board pitch of static_log


def test_no_reference_replays_unscored(tmp_path, capsys):
    p = _write(tmp_path, D.static_log(messages=("IMU",)))
    rec = read_ardupilot(p)
    assert rec.reference is None and "missing_topic" in _codes(rec)
    assert main(["replay", str(p), "--peers", "none", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["reference"] is None and d["scored"] is False
    assert d["default_estimator"] == "paper3_inertial_cal" and "no GNSS" in d["default_reason"]


def test_no_imu(tmp_path):
    with pytest.raises(ValueError, match="no IMU records"):
        read_ardupilot(_write(tmp_path, D.static_log(messages=("XKF1", "ATT"))))


def test_truncated_file(tmp_path, capsys):
    data = D.static_log()
    rec = read_ardupilot(_write(tmp_path, data[:-7]))
    assert "truncated" in _codes(rec)
    full = read_ardupilot(_write(tmp_path, data, "full.bin"))
    assert rec.n in (full.n, full.n - 1) and "truncated" not in _codes(full)
    # --strict refuses it (a repair), in one line
    p = _write(tmp_path, data[:-7], "cut.bin")
    assert main(["replay", str(p), "--peers", "none", "--strict"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "truncated" in err


def test_bad_fmt_and_unknown_types(tmp_path):
    w = D.Writer()
    w.declare("IMU", *D.MODERN["IMU"])
    w.declare("XKF1", *D.MODERN["XKF1"], length=20)            # length does not match format
    w.declare("BAD", "QX", "TimeUS,Foo")                       # unknown format character
    for i in range(20):
        w.record("IMU", TimeUS=1_000_000 + 20_000 * i, I=0, AccZ=-D.G)
        w.raw(b"\xa3\x95\xee" + bytes(10))                     # a type no FMT declared
    rec = read_ardupilot(_write(tmp_path, bytes(w)))
    codes = _codes(rec)
    assert {"bad_fmt", "corrupt", "missing_topic"} <= codes
    msg = next(i.message for i in rec.issues if i.code == "bad_fmt")
    assert "XKF1" in msg and "'X'" in msg
    assert rec.n == 20


def test_bad_fmt_for_imu_is_no_imu(tmp_path):
    w = D.Writer()
    w.declare("IMU", "QBffffffX", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,Z")
    with pytest.raises(ValueError, match="no IMU records"):
        read_ardupilot(_write(tmp_path, bytes(w)))


@pytest.mark.parametrize("data, match", [
    (b"", "empty file"),
    (b"hello world, not a log" * 10, "not a binary DataFlash log"),
    (b"\xa3\x95\x80" + bytes(40), "no IMU records"),
])
def test_not_a_log(tmp_path, data, match):
    with pytest.raises(ValueError, match=match):
        read_ardupilot(_write(tmp_path, data))


def test_text_log_is_converted(tmp_path):
    pytest.importorskip("pymavlink")
    df = parse_dataflash(D.static_log(duration_s=1.0))
    lines = []
    for name, mf in sorted(df.formats.items(), key=lambda kv: kv[1].type):
        lines.append(f"FMT, {mf.type}, {mf.length}, {name}, {mf.format}, {','.join(mf.columns)}")
    for name, mf in df.formats.items():
        cols = df.read(name)
        for i in range(df.count(name)):
            lines.append(", ".join([name] + [
                str(cols[c][i]) if ch in "nNZ" else str(int(cols[c][i])) if ch in "bBhHiIMqQ"
                else repr(float(cols[c][i])) for c, ch in zip(mf.columns, mf.format, strict=True)]))
    p = tmp_path / "old.log"
    p.write_text("FMT, 128, 89, FMT, BBnNZ, Type,Length,Name,Format,Columns\n" +
                 "\n".join(lines) + "\n")
    rec = read_recording(p)
    assert rec.kind == "ardupilot" and rec.n == 50 and "converted_format" in _codes(rec)
    assert np.nanmax(_incl_deg(rec.accel_down, rec.reference_down_imu)) < 0.01


def test_random_corruption_never_crashes(tmp_path):
    """Seeded byte flips and cuts: a Recording or a ValueError, nothing else."""
    base = D.static_log(duration_s=1.0, gps=True, vibe_clip_at=0.5, arm_events=[(0.8, 0)])
    rng = np.random.default_rng(7)
    outcomes = set()
    for k in range(40):
        b = np.frombuffer(base, np.uint8).copy()
        pos = rng.integers(0, b.size, size=int(rng.integers(1, 30)))
        b[pos] = rng.integers(0, 256, size=pos.size)
        if k % 3 == 0:
            b = b[:int(rng.integers(1, b.size))]
        p = _write(tmp_path, b.tobytes(), f"f{k}.bin")
        try:
            read_ardupilot(p)
            outcomes.add("ok")
        except ValueError as e:
            assert str(e) and "\n" not in str(e)
            outcomes.add("refused")
    assert "ok" in outcomes


def test_replay_json_keys(tmp_path, capsys):
    p = _write(tmp_path, D.static_log(duration_s=6.0, t0_s=321.0, gps=True,
                                      arm_events=[(5.5, 0)]))
    assert main(["replay", str(p), "--json", "--peers", "none", "--estimator", "av"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["kind"] == "ardupilot" and d["reference"] == "ekf3"
    assert d["time_origin_s"] == pytest.approx(321.0)
    assert d["ardupilot"]["phases"]["armed_s"][0][1] == pytest.approx(5.5, abs=1e-6)
    assert d["scored_samples"] == 276         # armed 0-5.5 s at 50 Hz (no STAT: armed = flying)
    assert any("no STAT.isFlying" in i for i in d["issues"])
    assert d["estimators"]["av"]["rms_inclination_deg"] < 0.01
    assert "level2" in d


def test_shared_log_is_a_replayable_recording(data_dir):
    from workbench.evaluation.replay import recordings_in

    assert "sample.bin" in [p.name for p in recordings_in(data_dir)]


@pytest.mark.parametrize("layout, messages", [
    (D.MODERN, ("IMU", "XKF1", "XKQ", "ATT")),
    (D.COPTER35, ("IMU", "XKF1", "XKQ1", "ATT")),
])
def test_vibe_clip_increments_flag_samples(tmp_path, layout, messages):
    """Clip rises between the VIBE records at 1.96 s (0) and 2.00 s (5; 25 Hz): the 50 Hz
    IMU samples after the first and up to the second (1.98, 2.00 s) are flagged, no other."""
    p = _write(tmp_path, D.static_log(layout, messages=messages, vibe_clip_at=2.0))
    rec = read_ardupilot(p, imu=1)
    flagged = rec.time[rec.accel_clipped]
    np.testing.assert_allclose(flagged, [1.98, 2.0], atol=1e-9)
    assert rec.metadata["ardupilot"]["vibration"]["clip_count"] == 5
    assert "clipping" in _codes(rec)


def test_time_origin_in_replay_json_for_every_reader(data_dir, sample):
    """``time_origin_s``: the recording's own stamp of ``time = 0`` (PX4: boot time of the
    first IMU sample; BROAD: sample index / rate, so 0)."""
    from workbench.evaluation.replay import ReplayResult

    px4 = read_recording(data_dir / "px4" / "sample.ulg")
    assert px4.time_origin_s == pytest.approx(px4.metadata["time_origin_us"] * 1e-6)
    assert px4.time_origin_s > 0
    broad = read_recording(data_dir / "broad" / "02_undisturbed_slow_rotation_B.hdf5")
    assert broad.time_origin_s == 0.0
    for rec in (px4, broad, sample):
        d = ReplayResult(rec).to_dict()
        assert d["time_origin_s"] == rec.time_origin_s
        assert rec.summary()["time_origin_s"] == rec.time_origin_s
    assert ReplayResult(sample).to_dict()["kind"] == "ardupilot"


def test_arming_windows(tmp_path):
    """Disarmed at the start, armed 1-2 s, disarmed, armed again from 3 s to the end."""
    rec = read_ardupilot(_write(tmp_path, D.static_log(
        arm_events=[(1.0, 1), (2.0, 0), (3.0, 1)])))
    assert rec.metadata["ardupilot"]["phases"]["armed_s"] == [
        [pytest.approx(1.0), pytest.approx(2.0)], [pytest.approx(3.0), pytest.approx(3.98)]]
    t = rec.time
    np.testing.assert_array_equal(rec.score, ((t >= 1.0 - 1e-9) & (t <= 2.0 + 1e-9)) |
                                  (t >= 3.0 - 1e-9))
    with pytest.raises(ValueError, match="score_phase"):
        read_ardupilot(_write(tmp_path, D.static_log(), "x.bin"), score_phase="landed")


def test_primary_core_not_logged_falls_back_to_core_0(tmp_path):
    rec = read_ardupilot(_write(tmp_path, D.static_log(
        params={"EK3_PRIMARY": 1, "EK3_IMU_MASK": 3})))
    assert rec.metadata["ardupilot"]["ekf_core"] == 0 and "missing_core" in _codes(rec)
    assert rec.metadata["ardupilot"]["reference_attitude"].startswith("XKQ[C=0]")
    assert np.nanmax(_incl_deg(rec.accel_down, rec.reference_down_imu)) < 1e-3


def test_text_typed_numeric_column_is_refused(tmp_path):
    """An FMT that is self-consistent but declares the time stamp as text."""
    w = D.Writer()
    w.declare("IMU", "NBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    for i in range(5):
        w.record("IMU", TimeUS=str(i), I=0, AccZ=-D.G)
    with pytest.raises(ValueError, match="malformed DataFlash log"):
        read_ardupilot(_write(tmp_path, bytes(w)))
