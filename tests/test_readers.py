"""Readers of real recordings: shapes, units, rates, known values, and bad input.

Tolerances
----------
* Noise terms are 3 sigma of a mean over N samples, sigma measured on the segment.
* Calibration terms are stated where used: a consumer MEMS accelerometer's
  sensitivity tolerance is +-3 % (MPU-6000/6050 family datasheet), local gravity
  lies in 9.78..9.84 m/s^2; BROAD's IMU is factory calibrated (we allow 1 %
  scale error and a 0.5 deg optical-to-IMU alignment / bias budget).
"""

from __future__ import annotations

import csv
import shutil

import h5py
import numpy as np
import pytest

from workbench.core import geometry
from workbench.evaluation import metrics
from workbench.data import detect_kind, read_recording
from workbench.data.csvlog import REQUIRED_COLUMNS
from workbench.data.recording import clean_time, static_mask

BROAD_RATE = 2000.0 / 7.0  # 285.714 Hz, the files' sampling_rate attribute
BROAD_FILES = ("02_undisturbed_slow_rotation_B", "07_undisturbed_fast_rotation_B",
               "10_undisturbed_slow_translation_A", "15_undisturbed_fast_translation_A",
               "24_disturbed_tapping_A", "27_disturbed_phone_vibration_B")


@pytest.fixture(scope="module")
def broad(data_dir):
    return {n: read_recording(data_dir / "broad" / f"{n}.hdf5") for n in BROAD_FILES}


@pytest.fixture(scope="module")
def px4(data_dir):
    return read_recording(data_dir / "px4" / "sample.ulg")


@pytest.fixture(scope="module")
def navego(data_dir):
    return read_recording(data_dir / "navego" / "imu1.mat")


def _rest_before_movement(rec):
    """BROAD: the samples before the first 'movement' sample (the sensor lies still)."""
    return slice(0, int(np.argmax(rec.score)) - int(rec.rate_hz))


def _angle_of_means(a, b):
    return float(metrics.inclination_error(a.mean(axis=0), np.nanmean(b, axis=0)))


# ---------------------------------------------------------------------------------------
# BROAD
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", BROAD_FILES)
def test_broad_shapes_rate_and_reference(broad, data_dir, name):
    rec = broad[name]
    with h5py.File(data_dir / "broad" / f"{name}.hdf5", "r") as f:
        n = f["imu_acc"].shape[0]
        move = f["movement"][()]
        nan_q = np.isnan(f["opt_quat"][()]).any(axis=1)
    assert rec.kind == "broad" and not rec.frd
    assert rec.gyro.shape == rec.accel.shape == (n, 3) and rec.time.shape == (n,)
    assert rec.rate_hz == pytest.approx(BROAD_RATE, rel=1e-12)
    assert np.allclose(np.diff(rec.time), 1.0 / BROAD_RATE, rtol=1e-9)
    assert rec.score.sum() == move.sum()
    # scored = movement and reference present
    assert rec.scored_mask.sum() == np.sum(move & ~nan_q)
    d = rec.reference_down_imu
    ok = np.isfinite(d).all(axis=1)
    assert np.array_equal(ok, ~nan_q)
    assert np.allclose(np.linalg.norm(d[ok], axis=1), 1.0, atol=1e-12)
    if nan_q.any():  # the NaN gaps are reported, with the count
        iss = [i for i in rec.issues if i.code == "reference_gap"]
        assert len(iss) == 1 and iss[0].count == nan_q.sum() and "not scored" in iss[0].action


@pytest.mark.parametrize("name", BROAD_FILES)
def test_broad_at_rest(broad, name):
    """At rest: |f| ~ g; the accelerometer vertical matches the optical vertical."""
    rec = broad[name]
    sl = _rest_before_movement(rec)
    nrm = np.linalg.norm(rec.accel[sl], axis=1)
    noise = 3 * nrm.std() / np.sqrt(nrm.size)
    # 1 % scale budget + local-gravity range around 9.81
    assert abs(nrm.mean() - 9.81) < noise + 0.01 * 9.81 + 0.03
    # the sensor lies flat with its z axis up: specific force along +z
    assert rec.accel[sl, 2].mean() > 9.5
    ang = _angle_of_means(rec.accel_down[sl], rec.reference_down_imu[sl])
    sig = np.arcsin(rec.accel_down[sl].std(axis=0).max())
    assert np.degrees(ang) < np.degrees(3 * sig / np.sqrt(nrm.size)) + 0.5


# ---------------------------------------------------------------------------------------
# PX4 ULog
# ---------------------------------------------------------------------------------------
def test_px4_shapes_rate_and_gaps(px4):
    assert px4.kind == "ulog" and px4.frd and px4.reference.source == "ekf2"
    assert px4.gyro.shape == px4.accel.shape == (17070, 3)
    assert px4.rate_hz == pytest.approx(250.0, rel=1e-3)
    assert px4.duration_s == pytest.approx(68.88, abs=0.01)
    assert px4.gnss is None  # no GNSS topic in this log
    gaps = [i for i in px4.issues if i.code == "time_gap" and i.series == "imu"]
    assert len(gaps) == 1 and gaps[0].count == 8 and "kept" in gaps[0].action
    # local position flags all false in this log: reported, set to NaN
    assert any(i.code == "invalid_reference" for i in px4.issues)
    assert np.isnan(px4.reference.track.position_ned[:, 0]).all()


def test_px4_at_rest(px4):
    rest = static_mask(px4.gyro, px4.accel, px4.rate_hz)
    assert rest.sum() > 10 * px4.rate_hz
    nrm = np.linalg.norm(px4.accel[rest], axis=1)
    noise = 3 * nrm.std() / np.sqrt(nrm.size)
    assert abs(nrm.mean() - 9.81) < noise + 0.03 * 9.81 + 0.03  # +-3 % sensitivity
    assert px4.accel[rest, 2].mean() < -9.0  # FRD: specific force up = -z
    ok = rest & px4.scored_mask
    ang = _angle_of_means(px4.accel_down[ok], px4.reference_down_imu[ok])
    assert np.degrees(ang) < 0.5


def test_px4_reference_is_body_to_ned(px4):
    """EKF2 q (FRD->NED): roll/pitch from our down vector equal those of q."""
    q = px4.reference.quaternion
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - x * z), -1, 1))
    r2, p2 = geometry.roll_pitch_from_down(px4.reference.down)
    assert np.allclose(geometry.wrap_angle(r2 - roll), 0, atol=1e-9)
    assert np.allclose(p2, pitch, atol=1e-9)


# ---------------------------------------------------------------------------------------
# NaveGo
# ---------------------------------------------------------------------------------------
def _somigliana(lat, h):
    s2 = np.sin(lat) ** 2
    return 9.7803253359 * (1 + 0.00193185265241 * s2) / np.sqrt(1 - 0.00669437999013 * s2) \
        - 3.086e-6 * h


def test_navego_shapes_rate_and_files(navego, data_dir):
    assert navego.kind == "navego" and navego.frd and navego.reference.source == "truth"
    assert navego.gyro.shape == (87450, 3)
    assert navego.rate_hz == pytest.approx(200.0, rel=1e-9)
    assert navego.duration_s == pytest.approx(437.25, abs=1e-6)
    g = navego.gnss
    assert g.time.size == 2187 and np.median(np.diff(g.time)) == pytest.approx(0.2)
    assert np.allclose(g.position_std, [5, 5, 10]) and g.velocity_std.shape == (3,)
    # GNSS and truth positions in the same NED frame: they agree within the GNSS noise
    tr = navego.reference.track
    diff = g.position_ned - np.stack([np.interp(g.time, tr.time, tr.position_ned[:, k])
                                      for k in range(3)], axis=1)
    assert np.all(np.abs(diff.mean(axis=0)) < 3 * np.array([5, 5, 10]) / np.sqrt(g.time.size)
                  + 1.0)
    assert np.sqrt(np.mean(diff[:, :2] ** 2)) == pytest.approx(5.0, rel=0.1)
    assert navego.metadata["sensor_errors"]["ab_sta"].shape == (3,)


def test_navego_reference_matches_dcm(navego, data_dir):
    """Third row of DCMnb_m (body->NED, row-major) is the down vector from roll/pitch."""
    import scipy.io
    ref = scipy.io.loadmat(data_dir / "navego" / "ref.mat", squeeze_me=True,
                           struct_as_record=False)["ref"]
    c_bn = np.asarray(ref.DCMnb_m).reshape(-1, 3, 3)
    assert np.allclose(c_bn[:, 2, :], navego.reference.down, atol=1e-12)


def test_navego_steady_flight_bias_is_body_fixed(navego):
    """In unaccelerated flight fb = -g d + b with one constant body-frame bias b.

    A sign or axis error in fb or in the reference would make f + g d depend on
    the attitude; with the right conventions its scatter is the accelerometer
    noise and |b_i| is within 3 ab_sta (turn-on bias drawn with std ab_sta).
    """
    ref = navego.reference
    dv = np.gradient(ref.track.velocity_ned, navego.time, axis=0)
    eul = np.stack([np.unwrap(ref.roll), np.unwrap(ref.pitch), np.unwrap(ref.yaw)], axis=1)
    rates = np.gradient(eul, navego.time, axis=0)
    steady = (np.linalg.norm(dv, axis=1) < 0.01) & (np.linalg.norm(rates, axis=1) < 1e-4)
    assert steady.sum() > 0.3 * navego.n
    g = _somigliana(ref.track.lat, ref.track.h)[steady, None]
    resid = navego.accel[steady] + g * ref.down[steady]
    b = resid.mean(axis=0)
    err = navego.metadata["sensor_errors"]
    a_std = err["a_std"]
    assert np.all(resid.std(axis=0) < 1.5 * a_std + err["ab_dyn"] * 3)
    assert np.all(np.abs(b) < 3 * err["ab_sta"])
    assert navego.accel[steady, 2].mean() < -9.0  # FRD at rest: fb_z ~ -g


# ---------------------------------------------------------------------------------------
# CSV schema
# ---------------------------------------------------------------------------------------
def _write_csv(path, rec, header=None, rows=None, meta=("# sensor_frame: FRD",),
               extra=None, newline=True):
    cols = list(header or (*REQUIRED_COLUMNS, "ref_down_x", "ref_down_y", "ref_down_z"))
    if rows is None:
        rows = np.column_stack([rec.time, rec.gyro, rec.accel, rec.reference_down_imu])
    with open(path, "w", newline="") as f:
        for m in meta:
            f.write(m + "\n")
        w = csv.writer(f, lineterminator="\n")
        w.writerow(cols + list(extra or []))
        for r in rows:
            w.writerow([repr(float(v)) if np.isfinite(v) else "" for v in r])
    if not newline:
        with open(path, "rb+") as f:
            f.seek(-1, 2)
            f.truncate()
    return path


def test_csv_round_trip(px4, tmp_path):
    rec = px4.slice(0, 500)
    p = _write_csv(tmp_path / "log.csv", rec)
    back = read_recording(p)
    assert back.kind == "csv" and back.frd
    assert np.array_equal(back.gyro, rec.gyro) and np.array_equal(back.accel, rec.accel)
    assert np.allclose(back.time, rec.time - rec.time[0], atol=1e-12)
    ok = np.isfinite(rec.reference_down_imu).all(axis=1)
    assert np.allclose(back.reference_down_imu[ok], rec.reference_down_imu[ok], atol=1e-12)
    assert back.rate_hz == pytest.approx(250.0, rel=1e-3)
    assert detect_kind(p) == "csv"


def test_csv_other_units_rejected_or_converted(px4, tmp_path):
    rec = px4.slice(0, 200)
    head = ["time_s", "gyro_x_deg_s", "gyro_y_deg_s", "gyro_z_deg_s",
            "accel_x_g", "accel_y_g", "accel_z_g"]
    rows = np.column_stack([rec.time, np.degrees(rec.gyro), rec.accel / 9.80665])
    p = _write_csv(tmp_path / "deg.csv", rec, header=head, rows=rows)
    with pytest.raises(ValueError, match=r"deg\.csv.*'gyro_x_deg_s' declares deg/s.*rad/s"):
        read_recording(p)
    back = read_recording(p, convert_units=True)
    assert np.allclose(back.gyro, rec.gyro, rtol=1e-12)
    assert np.allclose(back.accel, rec.accel, rtol=1e-12)
    conv = [i for i in back.issues if i.code == "converted_units"]
    assert len(conv) == 6


def test_csv_wrong_header(px4, tmp_path):
    rec = px4.slice(0, 50)
    head = ["time_s", "gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s",
            "acc_x_m_s2", "accel_y_m_s2", "accel_z_m_s2"]
    rows = np.column_stack([rec.time, rec.gyro, rec.accel])
    p = _write_csv(tmp_path / "bad.csv", rec, header=head, rows=rows)
    with pytest.raises(ValueError, match=r"bad\.csv.*lacks required column.*accel_x_m_s2.*"
                                         r"acc_x_m_s2"):
        read_recording(p)
    p2 = tmp_path / "empty.csv"
    p2.write_text("# just a comment\n")
    with pytest.raises(ValueError, match="no header line"):
        read_recording(p2)


def test_csv_reports_duplicates_disorder_nan_gaps_and_clipping(px4, tmp_path):
    rec = px4.slice(1000, 1400)  # no gaps in this stretch
    rows = np.column_stack([rec.time, rec.gyro, rec.accel, np.zeros(rec.n), np.zeros(rec.n)])
    rows[10:15, 8] = 1                 # 5 clipped accel samples
    rows = np.insert(rows, 50, rows[50], axis=0)  # 1 duplicate time stamp
    rows[[100, 101]] = rows[[101, 100]]           # 1 backward step
    rows[200, 4] = np.nan                          # 1 NaN row
    rows = np.delete(rows, np.s_[300:320], axis=0)  # one 20-sample gap
    head = (*REQUIRED_COLUMNS, "gyro_clipped", "accel_clipped")
    p = _write_csv(tmp_path / "messy.csv", rec, header=head, rows=rows)
    back = read_recording(p)
    by = {i.code: i for i in back.issues}
    assert by["duplicate_time"].count == 1 and "dropped" in by["duplicate_time"].action
    assert by["non_monotonic_time"].count == 1 and "sorted" in by["non_monotonic_time"].action
    assert by["nan_rows"].count == 1 and by["nan_rows"].action == "dropped"
    # the 20-sample hole, and the one-sample hole left by the dropped NaN row
    assert by["time_gap"].count == 2 and "largest 0.084" in by["time_gap"].message
    assert by["clipping"].count == 5 and back.accel_clipped.sum() == 5
    assert back.n == rec.n - 1 - 20
    assert np.all(np.diff(back.time) > 0)


def test_csv_truncated_last_row(px4, tmp_path):
    rec = px4.slice(0, 100)
    p = _write_csv(tmp_path / "cut.csv", rec, newline=False)
    text = p.read_text()
    p.write_text(text[:-7])  # cut inside the last row's last number
    back = read_recording(p)
    assert back.n == 99
    assert any(i.code == "truncated" for i in back.issues)


# ---------------------------------------------------------------------------------------
# Corrupted inputs: clean ValueError naming the file and the problem
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("rel", ["px4/sample.ulg", "broad/24_disturbed_tapping_A.hdf5",
                                 "navego/imu1.mat"])
def test_truncated_files_raise(data_dir, tmp_path, rel):
    src = data_dir / rel
    dst = tmp_path / src.name
    dst.write_bytes(src.read_bytes()[: src.stat().st_size // 2 + 7])
    with pytest.raises(ValueError, match=str(dst.name)):
        read_recording(dst)


def test_truncated_ulog_partial_read_on_request(data_dir, tmp_path):
    src = data_dir / "px4" / "sample.ulg"
    dst = tmp_path / "cut.ulg"
    dst.write_bytes(src.read_bytes()[:2_000_000])
    rec = read_recording(dst, allow_truncated=True)
    assert any(i.code == "truncated" for i in rec.issues)
    assert 0 < rec.n < 17070


def test_garbage_files_raise(tmp_path):
    for name in ("x.ulg", "x.hdf5", "x.mat"):
        p = tmp_path / name
        p.write_bytes(b"\x00garbage" * 100)
        with pytest.raises(ValueError, match=name):
            read_recording(p)


def test_missing_ulog_topic(data_dir, tmp_path):
    from pyulog import ULog
    u = ULog(str(data_dir / "px4" / "sample.ulg"))
    u._data_list = [d for d in u.data_list if d.name != "sensor_combined"]
    out = tmp_path / "noimu.ulg"
    u.write_ulog(str(out))
    with pytest.raises(ValueError, match=r"noimu\.ulg.*'sensor_combined' is missing"):
        read_recording(out)


def test_missing_broad_dataset(tmp_path):
    p = tmp_path / "partial.hdf5"
    with h5py.File(p, "w") as f:
        f["imu_gyr"] = np.zeros((10, 3))
        f.attrs["sampling_rate"] = 100.0
    with pytest.raises(ValueError, match=r"partial\.hdf5.*imu_acc, opt_quat, movement missing"):
        read_recording(p)


def test_navego_wrong_struct(data_dir, tmp_path):
    shutil.copy(data_dir / "navego" / "gnss.mat", tmp_path / "gnss.mat")
    with pytest.raises(ValueError, match="GNSS or reference file"):
        read_recording(tmp_path / "gnss.mat")


def test_navego_without_companions(data_dir, tmp_path):
    shutil.copy(data_dir / "navego" / "imu1.mat", tmp_path / "imu1.mat")
    rec = read_recording(tmp_path / "imu1.mat")
    assert rec.reference is None and rec.gnss is None
    assert {i.code for i in rec.issues} == {"missing_file"}
    assert rec.scored_mask.sum() == 0


def test_unknown_kind_and_missing_file(tmp_path, data_dir):
    with pytest.raises(ValueError, match="did you mean 'ulog'"):
        read_recording(data_dir / "px4" / "sample.ulg", kind="ulg")
    with pytest.raises(ValueError, match="file not found"):
        read_recording(tmp_path / "nope.ulg")
    p = tmp_path / "data.bin"
    p.write_bytes(b"hello")
    with pytest.raises(ValueError, match="cannot tell the recording kind"):
        read_recording(p)


def test_clean_time_cases():
    t = np.array([0.0, 0.01, 0.02, 0.02, 0.015, 0.03, 0.2, 0.21])
    idx, issues = clean_time(t, "imu")
    assert np.all(np.diff(t[idx]) > 0)
    codes = {i.code: i.count for i in issues}
    assert codes == {"non_monotonic_time": 1, "duplicate_time": 1, "time_gap": 1}
    assert list(t[idx]) == [0.0, 0.01, 0.015, 0.02, 0.03, 0.2, 0.21]


def test_spliced_ulog_reports_corruption_quietly(data_dir, tmp_path, capsys):
    """A ULog with a chunk cut out of the middle: the pre-scan drops exactly the
    bytes from the end of the message spanning the cut to the first intact message
    after it, names that byte offset, and
    nothing is printed on stdout (which carries --json output)."""
    from workbench.data.ulog_scan import scan_ulog

    data = (data_dir / "px4" / "sample.ulg").read_bytes()
    cut_a, cut_b = 1_000_000, 1_000_123
    chain = scan_ulog(data).messages
    # the message spanning the cut keeps its header (its payload is undetectably damaged):
    # the chain breaks where it ends, and resumes at the first message intact after the cut
    before = min(b for _, b in chain if b > cut_a)
    after = min(a for a, _ in chain if a >= cut_b)
    p = tmp_path / "spliced.ulg"
    p.write_bytes(data[:cut_a] + data[cut_b:])
    rec = read_recording(p)
    (iss,) = [i for i in rec.issues if i.code == "corrupt"]
    assert f"from byte {before}" in iss.message
    assert f"totalling {after - (cut_b - cut_a) - before} of" in iss.message
    assert rec.n <= 17070 and "corrupt" in {i.code for i in rec.repairs()}
    assert capsys.readouterr().out == ""


def test_implausible_values_dropped_and_reported(px4, tmp_path):
    rec = px4.slice(1000, 1100)
    rows = np.column_stack([rec.time, rec.gyro, rec.accel])
    rows[40, 5] = 3.0e30  # a flipped exponent bit
    p = _write_csv(tmp_path / "spike.csv", rec, header=REQUIRED_COLUMNS, rows=rows)
    back = read_recording(p)
    iss = [i for i in back.issues if i.code == "implausible_rows"]
    assert len(iss) == 1 and iss[0].count == 1 and iss[0].action == "dropped"
    assert back.n == 99 and np.abs(back.accel).max() < 100


# ---------------------------------------------------------------------------------------
# Bounded readers: corrupt length fields and time stamps
# ---------------------------------------------------------------------------------------
def test_stray_time_stamps_are_peeled_and_the_span_bounded():
    """A flipped high bit makes one sample 10^9 s late: it is dropped (``stray_time``)
    and the rest keeps its gaps; the span then holds at most 10 n + 2^20 periods."""
    from workbench.data.recording import span_limit

    t = np.arange(5000) * 0.004
    t[1234] += 2.0 ** 32           # one corrupt stamp, sorted to the end
    t[10] -= 2.0 ** 30             # and one sorted to the start
    idx, issues = clean_time(t, "imu")
    codes = {i.code: i.count for i in issues}
    assert codes["stray_time"] == 2 and codes["non_monotonic_time"] == 2
    assert 1234 not in idx and 10 not in idx and idx.size == 4998
    span = t[idx[-1]] - t[idx[0]]
    assert span / 0.004 <= span_limit(idx.size)
    assert "time_gap" in codes        # the holes left by the two samples are kept, reported


def test_a_genuine_long_pause_is_kept():
    """Two halves of a log 600 s apart (each 100 s long): neither side is a stray."""
    t = np.concatenate([np.arange(25_000), 150_000 + np.arange(25_000)]) * 0.004
    idx, issues = clean_time(t, "imu")
    assert idx.size == t.size and {i.code for i in issues} == {"time_gap"}


def test_recording_refuses_an_unbounded_time_span():
    from workbench.data.recording import MAX_SPAN_SLACK, Recording

    n = 100
    t = np.arange(n) * 0.01
    t[-1] = (MAX_SPAN_SLACK + 20 * n) * 0.01
    with pytest.raises(ValueError, match="corrupt time stamps or rate"):
        Recording(name="x", kind="csv", time=t, gyro=np.zeros((n, 3)), accel=np.zeros((n, 3)),
                  rate_hz=100.0, sensor_frame="test")


def _flip_bytes(data: bytes, n: int, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    buf = np.frombuffer(data, dtype=np.uint8).copy()
    where = rng.choice(buf.size, n, replace=False)
    buf[where] ^= rng.integers(1, 256, n, dtype=np.uint8)
    return buf.tobytes()


def test_ulog_with_400_flipped_bytes_is_read_honestly_or_refused(data_dir, tmp_path, capsys):
    """400 random bytes flipped in the PX4 log (seed 3 once made replay allocate 29.7 PiB):
    the CLI ends in exit 0 with the corruption under ``issues`` (``--strict``: exit 2)."""
    from workbench.shell.cli import main

    p = tmp_path / "flipped.ulg"
    p.write_bytes(_flip_bytes((data_dir / "px4" / "sample.ulg").read_bytes(), 400, 3))
    rec = read_recording(p)
    codes = {i.code for i in rec.repairs()}
    assert {"corrupt", "stray_time"} <= codes
    assert rec.duration_s < 70.0                       # the flight is 68.9 s long
    assert main(["replay", str(p), "--peers", "none", "--no-level2", "--estimator",
                 "paper3_cal", "--json"]) == 0
    capsys.readouterr()
    assert main(["replay", str(p), "--peers", "none", "--no-level2", "--strict"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "flipped.ulg" in err[0] and "corrupt" in err[0]


@pytest.mark.parametrize("fmt, why", [
    (b"big:float[65535] a;float[65535] b;", "flattened size over 65535"),
    (b"neg:float[-1] a;", "malformed array size"),
    (b"zero:float[0] a;", "array size 0 out of range"),
])
def test_ulog_scan_rejects_formats_no_message_can_carry(fmt, why):
    """A format is a count field too: one that flattens beyond the 65535-byte payload of
    a message, or has a non-positive array size, is rejected (with the offset)."""
    import struct

    from workbench.data.ulog_scan import MAGIC, scan_ulog

    def message(kind, payload):
        return struct.pack("<HB", len(payload), ord(kind)) + payload

    f = message("F", fmt)
    a = message("A", b"\x00\x00\x00" + fmt.split(b":")[0])     # multi id 0, msg id 0
    scan = scan_ulog(MAGIC + bytes(9) + f + a)
    (start, end, reason), = scan.dropped
    assert why in reason
    # the bad definition is dropped where it is (formats resolve when subscribed to)
    assert start == (16 if why != "flattened size over 65535" else 16 + len(f))
    assert all(m[0] != 16 + len(f) for m in scan.messages)      # no subscription accepted
