"""PX4 ULog reader (``pyulog``): IMU, EKF2 attitude reference, GNSS, local position.

Topics read
-----------
``sensor_combined`` (required)
    ``gyro_rad[0..2]`` (rad/s) and ``accelerometer_m_s2[0..2]`` (m/s^2, specific
    force), body FRD, at ``timestamp`` (us since boot; the accelerometer sample
    is at ``timestamp + accelerometer_timestamp_relative``, reported if non-zero).
    ``accelerometer_clipping`` / ``gyro_clipping`` (per-axis bit masks, newer PX4)
    are honoured: any set bit flags the sample in ``accel_clipped`` /
    ``gyro_clipped`` and an issue is reported.
``vehicle_attitude`` (reference when present)
    ``q[0..3]``: w-first quaternion body FRD -> NED (PX4 EKF2's own estimate, a
    trusted estimator, not ground truth).  ``down = R(q)^T (0, 0, 1)``.
``vehicle_gps_position`` or ``sensor_gps`` (GNSS when present)
    ``lat``/``lon`` (1e-7 deg) or ``latitude_deg``/``longitude_deg``, ``alt`` (mm)
    or ``altitude_msl_m``, ``vel_n_m_s``/``vel_e_m_s``/``vel_d_m_s``, ``eph``/
    ``epv`` (m), ``s_variance_m_s`` (m/s); fixes with ``fix_type < 3`` dropped.
``vehicle_local_position`` (reference trajectory when present)
    ``x, y, z`` (NED m), ``vx, vy, vz`` (NED m/s); samples whose ``xy_valid`` /
    ``z_valid`` / ``v_xy_valid`` / ``v_z_valid`` flags are false become NaN.

Times are seconds since the first IMU sample (``metadata['time_origin_us']``).
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

from workbench.data.recording import (
    ReaderIssue, Recording, Reference, Track, clean_imu, clean_time, down_from_quaternion,
    geodetic_to_ned, nan_rows,
)
from workbench.data.ulog_scan import rebuild, scan_ulog
from workbench.core.processes import reraise_interrupt

__all__ = ["read_ulog", "ulog_integrity"]

_IMU_TOPIC = "sensor_combined"


def ulog_integrity(path: str | Path) -> tuple[int, int | None]:
    """Walk the ULog message chain; return ``(file_size, start_of_cut_message)``.

    The second value is the byte offset of a last message whose declared length
    runs past the end of the file (the file was cut mid-message), else ``None``.
    See :func:`workbench.data.ulog_scan.scan_ulog` for what is checked.

    Raises
    ------
    ValueError
        Not a ULog file, or a corrupt definitions section.
    """
    scan = scan_ulog(Path(path).read_bytes())
    return scan.size, scan.cut


def _topic(ulog, name: str):
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0:
            return d.data
    for d in ulog.data_list:
        if d.name == name:
            return d.data
    return None


def _vec(data: dict, fmt: str, n: int = 3) -> np.ndarray:
    return np.stack([np.asarray(data[fmt.format(i)], dtype=float) for i in range(n)], axis=1)


def _clip_mask(data: dict, field_name: str, series: str, issues: list) -> np.ndarray | None:
    if field_name not in data:
        return None
    m = np.asarray(data[field_name]).astype(np.int64) != 0
    if m.any():
        issues.append(ReaderIssue(
            "clipping", series, f"{int(m.sum())} sample(s) flagged by '{field_name}' "
            f"(sensor saturated on at least one axis)",
            "kept and flagged in the recording's clipping mask (estimators should not "
            "trust them)", int(m.sum())))
    return m


def _gnss_from_fields(g: dict, t0_us: float, issues: list, origin=None) -> Track | None:
    """GNSS track from a ``vehicle_gps_position``/``sensor_gps`` field dict."""
    t = (np.asarray(g["timestamp"], dtype=float) - t0_us) * 1e-6
    if "latitude_deg" in g:
        lat = np.radians(np.asarray(g["latitude_deg"], dtype=float))
        lon = np.radians(np.asarray(g["longitude_deg"], dtype=float))
    else:
        lat = np.radians(np.asarray(g["lat"], dtype=float) * 1e-7)
        lon = np.radians(np.asarray(g["lon"], dtype=float) * 1e-7)
    if "altitude_msl_m" in g:
        h = np.asarray(g["altitude_msl_m"], dtype=float)
    else:
        h = np.asarray(g["alt"], dtype=float) * 1e-3
    vel = np.stack([np.asarray(g[k], dtype=float) for k in ("vel_n_m_s", "vel_e_m_s", "vel_d_m_s")],
                   axis=1)
    keep = np.ones(t.size, dtype=bool)
    if "fix_type" in g:
        fix = np.asarray(g["fix_type"]) >= 3
        if not fix.all():
            nb = int((~fix).sum())
            issues.append(ReaderIssue("invalid_fix", "gnss", f"{nb} GNSS sample(s) without a 3-D "
                                      "fix (fix_type < 3)", "dropped", nb))
        keep &= fix
    good, iss = nan_rows("gnss", lat, lon, h, vel)
    issues += iss
    keep &= good
    idx, iss = clean_time(t[keep], "gnss")
    issues += iss
    sel = np.flatnonzero(keep)[idx]
    if sel.size == 0:
        issues.append(ReaderIssue("invalid_fix", "gnss", "no usable GNSS fix", "no GNSS", 0))
        return None
    pos_std = vel_std = None
    if "eph" in g and "epv" in g:
        eph, epv = np.asarray(g["eph"], float)[sel], np.asarray(g["epv"], float)[sel]
        pos_std = np.stack([eph, eph, epv], axis=1)
    if "s_variance_m_s" in g:
        s = np.asarray(g["s_variance_m_s"], float)[sel]
        vel_std = np.stack([s, s, s], axis=1)
    if origin is None:
        origin = (lat[sel][0], lon[sel][0], h[sel][0])
    return Track(time=t[sel], lat=lat[sel], lon=lon[sel], h=h[sel], velocity_ned=vel[sel],
                 position_ned=geodetic_to_ned(lat[sel], lon[sel], h[sel], origin),
                 position_std=pos_std, velocity_std=vel_std, origin=tuple(origin))


def _local_position(lp: dict, t0_us: float, issues: list) -> Track | None:
    t = (np.asarray(lp["timestamp"], dtype=float) - t0_us) * 1e-6
    pos = np.stack([np.asarray(lp[k], dtype=float) for k in ("x", "y", "z")], axis=1)
    vel = np.stack([np.asarray(lp[k], dtype=float) for k in ("vx", "vy", "vz")], axis=1)
    for arr, checks in ((pos, (((0, 1), "xy_valid"), ((2,), "z_valid"))),
                        (vel, (((0, 1), "v_xy_valid"), ((2,), "v_z_valid")))):
        for cols, flag in checks:
            if flag not in lp:
                continue
            bad = np.asarray(lp[flag]) == 0
            if bad.any():
                issues.append(ReaderIssue(
                    "invalid_reference", "reference",
                    f"vehicle_local_position: {int(bad.sum())} of "
                    f"{bad.size} sample(s) with {flag} false", "set to NaN", int(bad.sum())))
                for c in cols:
                    arr[bad, c] = np.nan
    idx, iss = clean_time(t, "reference", report_gaps=False)
    issues += iss
    origin = None
    if "ref_lat" in lp and np.any(np.asarray(lp["ref_lat"]) != 0):
        origin = (np.radians(float(lp["ref_lat"][-1])), np.radians(float(lp["ref_lon"][-1])),
                  float(lp["ref_alt"][-1]) if "ref_alt" in lp else 0.0)
    return Track(time=t[idx], position_ned=pos[idx], velocity_ned=vel[idx], origin=origin)


def _attitude(path: Path, att: dict | None, t0: float, track, issues: list) -> Reference | None:
    """EKF2 reference from ``vehicle_attitude`` (None, with an issue, if absent)."""
    if att is None:
        issues.append(ReaderIssue("missing_topic", "reference", "no 'vehicle_attitude' topic",
                                  "no reference attitude: nothing can be scored", 0))
        return None
    try:
        ta = (np.asarray(att["timestamp"], dtype=float) - t0) * 1e-6
        q = _vec(att, "q[{}]", 4)
    except KeyError as e:
        raise ValueError(f"{path}: topic 'vehicle_attitude' lacks field {e}") from None
    ia, iss = clean_time(ta, "reference")
    issues += iss
    ta, q = ta[ia], q[ia]
    norm = np.linalg.norm(q, axis=1)
    bad = ~np.isfinite(norm) | (np.abs(norm - 1.0) > 1e-2)
    if bad.any():
        issues.append(ReaderIssue("reference_norm", "reference",
                                  f"{int(bad.sum())} attitude quaternion(s) not unit or NaN",
                                  "set to NaN (not scored)", int(bad.sum())))
        q[bad] = np.nan
    return Reference(source="ekf2", time=ta, down=down_from_quaternion(q, "NED"),
                     quaternion=q, earth_frame="NED", track=track)


def _parse(path: Path, allow_truncated: bool, issues: list):
    """pyulog's parse of the messages the pre-scan accepted: ``(ulog, scan, chatter)``."""
    from pyulog import ULog

    try:
        data = path.read_bytes()
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e})") from None
    try:
        scan = scan_ulog(data)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    if scan.cut is not None:
        msg = (f"file ends mid-message: the last {scan.size - scan.cut} of {scan.size} bytes "
               f"are an incomplete message (truncated file?)")
        if not allow_truncated:
            raise ValueError(f"{path}: {msg}")
        issues.append(ReaderIssue("truncated", "file", msg,
                                  "read the complete messages before the cut", 0))
    chatter = io.StringIO()
    try:
        with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
            # pyulog prints its warnings: keep them off stdout; it parses only the
            # messages the pre-scan accepted, so no length field it reads is untrusted
            ulog = ULog(io.BytesIO(rebuild(data, scan)))
    except Exception as e:  # pyulog raises many types on corrupt input
        reraise_interrupt(e)
        raise ValueError(f"{path}: not a readable ULog file ({type(e).__name__}: {e})") from None
    return ulog, scan, chatter


def read_ulog(path: str | Path, allow_truncated: bool = False) -> Recording:
    """Read a PX4 ULog file into a :class:`Recording` (body FRD, reference EKF2).

    Parameters
    ----------
    path : str or Path
        The ``.ulg`` file.
    allow_truncated : bool
        A file cut mid-message raises ``ValueError`` unless this is true; then the
        complete messages before the cut are used and a ``truncated`` issue says
        how many bytes were lost.

    Returns
    -------
    Recording
        ``time`` (n,) s, ``gyro`` (n, 3) rad/s, ``accel`` (n, 3) m/s^2 specific
        force, FRD; reference ``ekf2`` (``vehicle_attitude``) and optional GNSS.

    Raises
    ------
    ValueError
        Missing/unreadable/truncated file, or no ``sensor_combined`` topic.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    issues: list[ReaderIssue] = []
    ulog, scan, chatter = _parse(path, allow_truncated, issues)
    size = scan.size
    corrupt_at = None
    if scan.dropped:
        corrupt_at = len(issues)
        issues.append(None)             # filled in below, with the duration recovered
    if getattr(ulog, "file_corruption", False):
        said = "; ".join(sorted({ln.strip() for ln in chatter.getvalue().splitlines()
                                 if ln.strip()})[:3])
        issues.append(ReaderIssue("corrupt", "file", "pyulog found corrupt message(s) and skipped "
                                  f"them ({said})" if said else "pyulog found corrupt message(s) "
                                  "and skipped them", "read the remaining messages", 0))
    sc = _topic(ulog, _IMU_TOPIC)
    if sc is None or len(sc.get("timestamp", ())) < 2:
        present = sorted({d.name for d in ulog.data_list})
        hint = (f"; corrupt from byte {scan.dropped[0][0]} of {size}: {scan.dropped[0][2]}"
                if scan.dropped else "")
        raise ValueError(f"{path}: required topic '{_IMU_TOPIC}' is missing (topics present: "
                         f"{', '.join(present) if present else 'none'}{hint})")
    try:
        ts = np.asarray(sc["timestamp"], dtype=float)
        gyro = _vec(sc, "gyro_rad[{}]")
        accel = _vec(sc, "accelerometer_m_s2[{}]")
    except KeyError as e:
        raise ValueError(f"{path}: topic '{_IMU_TOPIC}' lacks field {e}") from None
    accel_clip = _clip_mask(sc, "accelerometer_clipping", "imu", issues)
    gyro_clip = _clip_mask(sc, "gyro_clipping", "imu", issues)
    if "accelerometer_timestamp_relative" in sc:
        rel = np.asarray(sc["accelerometer_timestamp_relative"], dtype=float)
        rel = rel[np.abs(rel) < 2**31 - 1]  # PX4 marks "invalid" with INT32_MAX
        if rel.size and np.abs(rel).max() > 0:
            issues.append(ReaderIssue(
                "timestamp_offset", "imu", f"accelerometer samples offset from the gyro time stamp "
                f"by up to {np.abs(rel).max() * 1e-6:.3g} s", "ignored (samples paired by row)", 0))

    sel, iss = clean_imu(path, ts * 1e-6, gyro, accel)
    issues += iss
    t0 = ts[sel][0]
    time = (ts[sel] - t0) * 1e-6
    rate = 1.0 / float(np.median(np.diff(time)))
    if corrupt_at is not None:
        a, _, why = scan.dropped[0]
        issues[corrupt_at] = ReaderIssue(
            "corrupt", "file", f"{len(scan.dropped)} corrupt region(s) totalling "
            f"{scan.dropped_bytes} of {size} bytes, the first from byte {a} ({why})",
            f"skipped; {time[-1] - time[0]:.3g} s of IMU data recovered from the messages "
            f"whose type, length and format check out", len(scan.dropped))

    track = None
    lp = _topic(ulog, "vehicle_local_position")
    if lp is not None:
        try:
            track = _local_position(lp, t0, issues)
        except KeyError as e:
            issues.append(ReaderIssue("missing_field", "reference", f"vehicle_local_position lacks "
                                      f"field {e}", "local position not used", 0))
    reference = _attitude(path, _topic(ulog, "vehicle_attitude"), t0, track, issues)

    gnss = None
    for topic in ("vehicle_gps_position", "sensor_gps"):
        g = _topic(ulog, topic)
        if g is not None:
            try:
                origin = track.origin if track is not None else None
                gnss = _gnss_from_fields(g, t0, issues, origin)
            except KeyError as e:
                issues.append(ReaderIssue("missing_field", "gnss", f"'{topic}' lacks field {e}",
                                          "GNSS not used", 0))
            break

    def _sel(m):
        return None if m is None else m[sel]

    return Recording(
        name=path.stem, kind="ulog", path=str(path), time=time, gyro=gyro[sel], accel=accel[sel],
        rate_hz=rate, sensor_frame="PX4 body FRD (x forward, y right, z down)", frd=True,
        gnss=gnss, reference=reference, accel_clipped=_sel(accel_clip),
        gyro_clipped=_sel(gyro_clip), issues=tuple(issues),
        metadata={"time_origin_us": float(t0), "hardware": ulog.msg_info_dict.get("ver_hw")})
