"""ArduPilot DataFlash reader: IMU, the autopilot's own attitude reference, GNSS, flight phases.

The log is decoded by :mod:`workbench.data.dataflash` from its own ``FMT``
records (no message list is hard-coded), so recent logs (ArduPilot 4.x:
``TimeUS``, one ``IMU`` type with instance field ``I``, ``XKF1``/``XKQ`` with a
core field ``C``) and older ones (Copter 3.3-3.6: ``TimeMS``, separate
``IMU``/``IMU2``/``IMU3`` types, ``EKF1``, ``NKF1``..``NKF10``, ``XKF1``..
``XKF10`` with the second core in ``XKF6``, ``XKQ1``/``XKQ2``) read the same way.

Messages used
-------------
``IMU`` (required)
    ``GyrX..Z`` (rad/s), ``AccX..Z`` (m/s^2, specific force: ``AccZ ~ -9.8`` at
    rest), the autopilot board's axes after ``AHRS_ORIENTATION``, FRD.  Instance
    ``imu`` (default: the IMU of the primary EKF core, from ``EK3_PRIMARY`` and
    ``EK3_IMU_MASK`` or their ``EK2_`` counterparts -- core k runs on the k-th
    set bit of the mask --, else 0).
``XKF1`` -> ``NKF1`` -> ``EKF1`` -> ``ATT`` (reference, the first present)
    Named ``ekf3``, ``ekf2``, ``ekf1``, ``dcm``.  Roll/Pitch/Yaw (deg) are the
    *vehicle's* attitude; ``XKQ``/``NKQ`` (Q1..Q4 = w, x, y, z, body to NED)
    the *board's* (the IMU's frame).  The IMU-frame estimates are scored in the
    IMU's frame: with the quaternion when it is logged, else with the vehicle
    attitude rotated back by the board trim ``AHRS_TRIM_X``/``_Y`` (``PARM``):
    ``C_board = C_vehicle R(trim)``, ``R(trim) = R_y(trim_y) R_x(trim_x)``.
    ``PN, PE, PD`` (m) and ``VN, VE, VD`` (m/s) form the reference trajectory,
    NED about the EKF origin (``ORGN`` type 0).  Where ``ATT.AEKF`` says the EKF
    was not the active AHRS the reference is invalid (NaN, not scored).
``GPS`` / ``GPA`` (instance 0)
    Fixes with ``Status >= 3`` only; ``Lat``/``Lng`` (deg), ``Alt`` (m MSL),
    velocity NED from ``Spd``, ``GCrs`` (deg) and ``VZ`` (m/s down); one-sigma
    ``HAcc``, ``VAcc``, ``SAcc`` from ``GPA``.  The boot time stamp is
    ``TimeUS`` (or ``T`` ms in old logs); the GPS week time (``GMS``, old
    ``TimeMS``) is kept apart in ``metadata['ardupilot']['gps_week_ms']``.
``VIBE``
    ``Clip`` (cumulative count per IMU): the IMU samples over which the count
    rises are flagged ``accel_clipped``; ``VibeX..Z`` (m/s^2) are reported.
``ARM``, ``EV``
    Arming (``ArmState`` 1, event 10) and disarming (``ArmState`` 0, event 11).
    A log whose first event is a disarm was armed from its start.

``STAT``
    ``isFlying``: ArduPlane's own flying estimate (a probability filter: on the
    shared log it switches on 1.7 s after the hand launch).

Scoring window
--------------
``score`` is true while flying (``STAT.isFlying`` and armed; ``score_phase=
'armed'``: while armed) and before the impact (the first IMU sample with
``|f| >= IMPACT_SPECIFIC_FORCE``, after which the vehicle is wrecked); the
reference must also be valid (see above).  Without ``STAT`` the armed time is
scored as flight; without ``ARM``/``EV`` records the vehicle is taken as armed
throughout (issues say so).

Times are seconds since the first sample of the chosen IMU; its boot time stamp
(s) is ``metadata['time_origin_s']``.  Gaps are reported, never filled.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.data.dataflash import DataFlash, read_dataflash
from workbench.data.recording import (
    ReaderIssue, Recording, Reference, Track, clean_time, down_from_quaternion,
    geodetic_to_ned, implausible_rows, nan_rows,
)
from workbench.core.constants import G0

__all__ = ["read_ardupilot", "REFERENCE_ORDER", "IMPACT_SPECIFIC_FORCE", "board_from_vehicle"]

#: Reference sources in the order tried: name, Euler message(s) by core, quaternion message(s)
#: by core, parameter prefix, ``ATT.AEKF`` value when this EKF is the active AHRS.
REFERENCE_ORDER = (
    ("ekf3", ("XKF1", "XKF6"), ("XKQ", "XKQ1", "XKQ2"), "EK3", 3),
    ("ekf2", ("NKF1", "NKF6"), ("NKQ", "NKQ1", "NKQ2"), "EK2", 2),
    ("ekf1", ("EKF1",), (), None, 1),
    ("dcm", ("ATT",), (), None, None),
)
#: A specific force this large (m/s^2, 8 g) is an impact, not flight (hand launches
#: reach 2-5 g); the samples from it on are not scored.
IMPACT_SPECIFIC_FORCE = 8.0 * G0
_EV_ARMED, _EV_DISARMED = 10, 11


def _time_s(cols: dict, gps: bool = False) -> np.ndarray | None:
    """Boot time (s) of a message's records: ``TimeUS``, else ``TimeMS`` (``T`` for GPS)."""
    if "TimeUS" in cols:
        return cols["TimeUS"] * 1e-6
    if gps:
        # old GPS: TimeMS is the GPS week time, T the boot time (ms)
        if "T" in cols:
            return cols["T"] * 1e-3
        return None if ("Week" in cols or "GWk" in cols) else \
            (cols["TimeMS"] * 1e-3 if "TimeMS" in cols else None)
    if "TimeMS" in cols:
        return cols["TimeMS"] * 1e-3
    return None


def _params(df: DataFlash) -> dict:
    p = df.read("PARM")
    if not p or "Name" not in p or "Value" not in p:
        return {}
    return {str(k): float(v) for k, v in zip(p["Name"], p["Value"], strict=True) if np.isfinite(v)}


def _instance_rows(df: DataFlash, names: tuple, field_name: str, k: int) -> tuple[dict, str]:
    """Records of instance ``k``: rows of ``names[0]`` with ``field_name == k`` if the
    field exists, else the whole type ``names[k]`` (old split types).  ``({}, '')`` if none."""
    first = names[0]
    if first in df and field_name in df.columns(first):
        c = df.read(first)
        m = c[field_name] == k
        rows = {key: v[m] for key, v in c.items()} if m.any() else {}
        return rows, f"{first}[{field_name}={k}]"
    if k < len(names) and names[k] in df:
        return df.read(names[k]), names[k]
    return {}, ""


def _imu_instances(df: DataFlash) -> list[int]:
    if "IMU" in df and "I" in df.columns("IMU"):
        return sorted(int(i) for i in np.unique(df.read("IMU")["I"]))
    return [k for k, n in enumerate(("IMU", "IMU2", "IMU3")) if n in df]


def _core_imu(params: dict, prefix: str) -> tuple[int, int, str] | None:
    """(primary core, its IMU, explanation) from ``<prefix>_PRIMARY`` and ``_IMU_MASK``."""
    mask = params.get(f"{prefix}_IMU_MASK")
    if mask is None:
        return None
    mask = int(mask)
    core = max(int(params.get(f"{prefix}_PRIMARY", 0)), 0)
    bits = [b for b in range(8) if mask >> b & 1]
    if not bits:
        return None
    core = min(core, len(bits) - 1)
    return core, bits[core], (f"{prefix}_IMU_MASK={mask}, {prefix}_PRIMARY="
                              f"{int(params.get(f'{prefix}_PRIMARY', 0))}: primary core {core} "
                              f"runs on IMU {bits[core]}")


def _ekf_prefix(df: DataFlash, params: dict) -> str | None:
    for _name, euler, _, prefix, _ in REFERENCE_ORDER:
        if prefix and any(e in df for e in euler):
            return prefix
    return None


def _choose_imu(df: DataFlash, params: dict, imu: int | None) -> tuple[int, str]:
    have = _imu_instances(df)
    if not have:
        present = ", ".join(sorted(n for n in df.offsets if n in df)[:30])
        raise ValueError(f"{df.path}: no IMU records (message types present: {present or 'none'})")
    if imu is not None:
        if int(imu) not in have:
            raise ValueError(f"{df.path}: IMU instance {imu} not in the log (instances "
                             f"{', '.join(map(str, have))})")
        return int(imu), "chosen by the caller (imu=)"
    prefix = _ekf_prefix(df, params)
    ci = _core_imu(params, prefix) if prefix else None
    if ci is not None and ci[1] in have:
        return ci[1], ci[2]
    return have[0], "no EKF IMU mask in the parameters: the first IMU instance"


# ------------------------------------------------------------------------------ frames

def _dcm(roll, pitch, yaw) -> np.ndarray:
    """``C_nb = R_z(yaw) R_y(pitch) R_x(roll)``, shape (k, 3, 3)."""
    from workbench.core.geometry import euler_to_dcm

    return euler_to_dcm(np.stack([roll, pitch, yaw], axis=-1))


def board_from_vehicle(roll, pitch, yaw, trim_x: float, trim_y: float) -> np.ndarray:
    """Board (IMU) attitude ``C_board = C_vehicle R(trim)`` from the vehicle's Euler angles.

    ArduPilot's AHRS reports the vehicle body, the board turned by the trim:
    ``C_vehicle = C_board R(trim)^T`` with ``R(trim) = R_y(trim_y) R_x(trim_x)``
    (``from_euler(trim_x, trim_y, 0)``).  Angles in rad, shape (k,); returns
    ``C_board``, shape (k, 3, 3).
    """
    r_trim = _dcm(np.array([trim_x]), np.array([trim_y]), np.array([0.0]))[0]
    return _dcm(roll, pitch, yaw) @ r_trim


def _euler_of(c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.arctan2(c[:, 2, 1], c[:, 2, 2]), -np.arcsin(np.clip(c[:, 2, 0], -1, 1)),
            np.arctan2(c[:, 1, 0], c[:, 0, 0]))


def _euler_of_quaternion(q: np.ndarray):
    w, x, y, z = q.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - x * z), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


# ------------------------------------------------------------------------------ reference

def _origin(df: DataFlash) -> tuple | None:
    o = df.read("ORGN")
    if not o or not {"Lat", "Lng", "Alt"} <= set(o):
        return None
    m = o["Type"] == 0 if "Type" in o else np.ones(o["Lat"].size, bool)
    m &= (o["Lat"] != 0) | (o["Lng"] != 0)
    if not m.any():
        return None
    i = int(np.argmax(m))
    return (float(np.radians(o["Lat"][i])), float(np.radians(o["Lng"][i])), float(o["Alt"][i]))


def _aekf_invalid(df: DataFlash, t_ref_boot: np.ndarray, aekf: int | None) -> np.ndarray:
    """True where the last ``ATT`` record says another AHRS than this EKF was active."""
    att = df.read("ATT")
    bad = np.zeros(t_ref_boot.size, bool)
    if aekf is None or not att or "AEKF" not in att:
        return bad
    ta = _time_s(att)
    if ta is None or ta.size == 0:
        return bad
    j = np.searchsorted(ta, t_ref_boot, side="right") - 1
    ok = j >= 0
    bad[ok] = att["AEKF"][j[ok]] != aekf
    return bad


def _primary_core(params: dict, prefix: str | None) -> int:
    if prefix is None:
        return 0
    ci = _core_imu(params, prefix)
    return ci[0] if ci else max(int(params.get(f"{prefix}_PRIMARY", 0)), 0)


def _find_reference(df: DataFlash, params: dict, issues: list):
    """First source of :data:`REFERENCE_ORDER` with Roll/Pitch/Yaw and a time stamp.

    The primary core's records; if that core is not logged, core 0's (an issue says so).
    """
    for source, euler, quat, prefix, aekf in REFERENCE_ORDER:
        core = _primary_core(params, prefix)
        rows, label = _instance_rows(df, euler, "C", core)
        if not rows and core != 0:
            rows, label = _instance_rows(df, euler, "C", 0)
            if rows:
                issues.append(ReaderIssue(
                    "missing_core", "reference", f"{source.upper()} primary core {core} not "
                    f"logged", f"core 0 used ({label})", 0))
                core = 0
        if not rows or not {"Roll", "Pitch", "Yaw"} <= set(rows) or _time_s(rows) is None:
            continue
        qrows, qlabel = {}, ""
        if quat:
            qrows, qlabel = _instance_rows(df, quat if quat[0] in df else quat[1:], "C", core)
            if not qrows or not {"Q1", "Q2", "Q3", "Q4"} <= set(qrows) or \
                    _time_s(qrows) is None:
                qrows, qlabel = {}, ""
        return source, rows, label, qrows, qlabel, aekf, core
    return None


def _reference(df: DataFlash, params: dict, t0: float, origin, issues: list):
    found = _find_reference(df, params, issues)
    info: dict = {}
    if found is None:
        issues.append(ReaderIssue(
            "missing_topic", "reference", "no XKF1, NKF1, EKF1 or ATT records with Roll, Pitch "
            "and Yaw", "no reference attitude: nothing can be scored", 0))
        return None, info
    source, rows, label, qrows, qlabel, aekf, core = found
    trim = (params.get("AHRS_TRIM_X", 0.0), params.get("AHRS_TRIM_Y", 0.0))
    te = _time_s(rows)
    ie, iss = clean_time(te - t0, "reference")
    issues += iss
    te_b = te[ie]
    r, p, y = (np.radians(rows[k][ie]) for k in ("Roll", "Pitch", "Yaw"))
    if qrows:
        tq = _time_s(qrows)
        iq, iss = clean_time(tq - t0, "reference", report_gaps=False)
        issues += iss
        t_b = tq[iq]
        q = np.stack([qrows[k][iq] for k in ("Q1", "Q2", "Q3", "Q4")], axis=1)
        norm = np.linalg.norm(q, axis=1)
        off = ~np.isfinite(norm) | (np.abs(norm - 1.0) > 1e-2)
        if off.any():
            issues.append(ReaderIssue("reference_norm", "reference", f"{int(off.sum())} "
                                      f"{qlabel} quaternion(s) not unit or NaN",
                                      "set to NaN (not scored)", int(off.sum())))
            q[off] = np.nan
        down = down_from_quaternion(q, "NED")
        br, bp, by = _euler_of_quaternion(q / norm[:, None])
        attitude = f"{qlabel} (board attitude, the IMU frame: no trim needed)"
    else:
        t_b = te_b
        c = board_from_vehicle(r, p, y, *trim)
        down = c[:, 2, :].copy()
        br, bp, by = _euler_of(c)
        q = None
        attitude = (f"{label} Roll/Pitch/Yaw (vehicle attitude) turned into the board frame by "
                    f"AHRS_TRIM_X = {trim[0]:.4g} rad, AHRS_TRIM_Y = {trim[1]:.4g} rad")
    bad = _aekf_invalid(df, t_b, aekf)
    if bad.any():
        tb = t_b[bad] - t0
        issues.append(ReaderIssue(
            "invalid_reference", "reference", f"{source.upper()} not the active AHRS "
            f"(ATT.AEKF != {aekf}) on {int(bad.sum())} reference sample(s), "
            f"{tb[0]:.2f}-{tb[-1]:.2f} s", "set to NaN (not scored)", int(bad.sum())))
        down[bad] = np.nan
    track = None
    if {"PN", "PE", "PD", "VN", "VE", "VD"} <= set(rows):
        if origin is None:
            issues.append(ReaderIssue(
                "missing_origin", "reference", f"{label} positions are relative to an EKF "
                "origin the log does not give (no ORGN record)",
                "no reference trajectory (level 2 not run)", 0))
        else:
            track = Track(time=te_b - t0, origin=origin,
                          position_ned=np.stack([rows[k][ie] for k in ("PN", "PE", "PD")], 1),
                          velocity_ned=np.stack([rows[k][ie] for k in ("VN", "VE", "VD")], 1))
    ref = Reference(source=source, time=t_b - t0, down=down, quaternion=q,
                    earth_frame="NED" if q is not None else None, roll=br, pitch=bp,
                    yaw=np.unwrap(by), track=track)
    info = {"reference": source, "reference_attitude": attitude, "reference_euler": label,
            "ekf_core": core, "trim_rad": [float(trim[0]), float(trim[1])]}
    return ref, info


# ------------------------------------------------------------------------------ GNSS

def _gnss(df: DataFlash, t0: float, origin, issues: list) -> tuple[Track | None, dict]:
    g, label = _instance_rows(df, ("GPS", "GPS2"), "I", 0)
    info: dict = {}
    need = {"Status", "Lat", "Lng", "Alt", "Spd", "GCrs", "VZ"}
    if not g:
        return None, info
    tb = _time_s(g, gps=True)
    if tb is None or not need <= set(g):
        issues.append(ReaderIssue("missing_field", "gnss", f"{label} lacks a boot time stamp or "
                                  f"one of {', '.join(sorted(need))}", "GNSS not used", 0))
        return None, info
    week_ms = g.get("GMS", g.get("TimeMS") if "TimeUS" not in g else None)
    fix = g["Status"] >= 3
    if not fix.all():
        nb = int((~fix).sum())
        issues.append(ReaderIssue("invalid_fix", "gnss", f"{nb} of {fix.size} {label} record(s) "
                                  "without a 3-D fix (Status < 3)", "dropped", nb))
    lat, lon, h = np.radians(g["Lat"]), np.radians(g["Lng"]), g["Alt"]
    crs = np.radians(g["GCrs"])
    vel = np.stack([g["Spd"] * np.cos(crs), g["Spd"] * np.sin(crs), g["VZ"]], axis=1)
    good, iss = nan_rows("gnss", lat, lon, h, vel)
    issues += iss
    keep = np.flatnonzero(fix & good)
    idx, iss = clean_time(tb[keep] - t0, "gnss")
    issues += iss
    sel = keep[idx]
    if sel.size == 0:
        issues.append(ReaderIssue("invalid_fix", "gnss", "no usable GNSS fix", "no GNSS", 0))
        return None, info
    pos_std = vel_std = None
    a, _ = _instance_rows(df, ("GPA", "GPA2"), "I", 0)
    ta = _time_s(a) if a else None
    if ta is not None and ta.size and {"HAcc", "VAcc", "SAcc"} <= set(a):
        j = np.clip(np.searchsorted(ta, tb[sel]), 0, ta.size - 1)
        close = np.abs(ta[j] - tb[sel]) < 0.05
        if close.all() and np.all(a["HAcc"][j] > 0):
            pos_std = np.stack([a["HAcc"][j], a["HAcc"][j], a["VAcc"][j]], 1)
            vel_std = np.repeat(a["SAcc"][j][:, None], 3, 1)
    if origin is None:
        origin = (lat[sel][0], lon[sel][0], h[sel][0])
    info["gps_week_ms"] = None if week_ms is None else [float(week_ms[sel][0]),
                                                        float(week_ms[sel][-1])]
    return Track(time=tb[sel] - t0, lat=lat[sel], lon=lon[sel], h=h[sel], velocity_ned=vel[sel],
                 position_ned=geodetic_to_ned(lat[sel], lon[sel], h[sel], origin),
                 position_std=pos_std, velocity_std=vel_std, origin=tuple(origin)), info


# ------------------------------------------------------------------------------ vibration, phases

def _clipping(df: DataFlash, k: int, t_boot: np.ndarray, issues: list):
    """``accel_clipped`` from VIBE ``Clip`` increments, and the vibration levels."""
    if "IMU" in df.columns("VIBE"):
        v, label = _instance_rows(df, ("VIBE",), "IMU", k)
    else:                               # old layout: one record for all IMUs, Clip0..Clip2
        v, label = df.read("VIBE"), "VIBE"
    clip_col = "Clip" if "Clip" in v else f"Clip{k}"
    tv = _time_s(v) if v else None
    if tv is None or tv.size == 0:
        return None, {}
    info = {"vibration_source": label}
    for ax in ("VibeX", "VibeY", "VibeZ"):
        if ax in v:
            info[f"{ax}_median_mps2"] = float(np.median(v[ax]))
            info[f"{ax}_max_mps2"] = float(np.max(v[ax]))
    if clip_col not in v:
        return None, info
    c = v[clip_col]
    info["clip_count"] = float(c[-1] - c[0])
    rise = np.flatnonzero(np.diff(c) > 0) + 1
    mask = np.zeros(t_boot.size, bool)
    for i in rise:
        mask |= (t_boot > tv[i - 1]) & (t_boot <= tv[i])
    if mask.any():
        vib = ", ".join(f"{a[-1]} max {info[f'Vibe{a[-1]}_max_mps2']:.3g}" for a in
                        ("VibeX", "VibeY", "VibeZ") if f"{a}_max_mps2" in info)
        issues.append(ReaderIssue(
            "clipping", "imu", f"{label} Clip count rose by {int(c[-1] - c[0])} over "
            f"{int(mask.sum())} IMU sample(s) (accelerometer beyond its range); vibration "
            f"m/s^2: {vib}", "kept and flagged in accel_clipped (the AV is cut there)",
            int(mask.sum())))
    return mask, info


def _arm_events(df: DataFlash) -> list[tuple[float, bool]]:
    ev = []
    a = df.read("ARM")
    if a and "ArmState" in a and _time_s(a) is not None:
        ev += [(float(t), bool(s)) for t, s in zip(_time_s(a), a["ArmState"], strict=True)]
    e = df.read("EV")
    if e and "Id" in e and _time_s(e) is not None:
        ev += [(float(t), i == _EV_ARMED) for t, i in zip(_time_s(e), e["Id"], strict=True)
               if i in (_EV_ARMED, _EV_DISARMED)]
    return sorted(ev)


def _windows(t: np.ndarray, on: np.ndarray, t_end: float) -> list[tuple[float, float]]:
    """(start, end) times (s) of the runs of ``on`` (a state sampled at times ``t``)."""
    out, start = [], None
    for ti, v in zip(t, on, strict=True):
        if v and start is None:
            start = ti
        elif not v and start is not None:
            out.append((start, ti))
            start = None
    if start is not None:
        out.append((start, t_end))
    return out


def _armed(df: DataFlash, t_boot: np.ndarray, issues: list):
    ev = _arm_events(df)
    armed = np.zeros(t_boot.size, bool)
    if not ev:
        issues.append(ReaderIssue("no_arming_state", "imu", "no ARM/EV records: arming state "
                                  "unknown", "taken as armed throughout", 0))
        return np.ones(t_boot.size, bool), [(t_boot[0], t_boot[-1])]
    # a log whose first event is a disarm was armed from its start
    t = np.array([min(t_boot[0], ev[0][0])] + [e[0] for e in ev])
    on = np.array([not ev[0][1]] + [e[1] for e in ev])
    windows = _windows(t, on, t_boot[-1])
    for a, b in windows:
        armed |= (t_boot >= a) & (t_boot <= b)
    return armed, windows


def _flying(df: DataFlash, t_boot: np.ndarray):
    """``STAT.isFlying`` (ArduPlane's own flying estimate) at the IMU samples, or None."""
    s = df.read("STAT")
    ts = _time_s(s) if s else None
    if ts is None or ts.size == 0 or "isFlying" not in s:
        return None, []
    j = np.searchsorted(ts, t_boot, side="right") - 1
    fly = np.zeros(t_boot.size, bool)
    fly[j >= 0] = s["isFlying"][j[j >= 0]] > 0
    return fly, _windows(ts, s["isFlying"] > 0, t_boot[-1])


def _phases(df: DataFlash, t_boot: np.ndarray, accel: np.ndarray, t0: float, issues: list,
            score_phase: str = "flying"):
    """``score`` mask (flying -- or armed -- and before the impact) and the phase times (s)."""
    armed, windows = _armed(df, t_boot, issues)
    fly, fly_windows = _flying(df, t_boot)
    if score_phase == "flying" and fly is None:
        issues.append(ReaderIssue("no_flying_state", "imu", "no STAT.isFlying records",
                                  "the armed time is scored as flight", 0))
    phase = armed & fly if score_phase == "flying" and fly is not None else armed
    big = np.flatnonzero(np.linalg.norm(accel, axis=1) >= IMPACT_SPECIFIC_FORCE)
    impact = None if big.size == 0 else float(t_boot[big[0]])
    score = phase if impact is None else phase & (t_boot < impact)
    if impact is not None:
        issues.append(ReaderIssue(
            "impact", "imu", f"|specific force| >= {IMPACT_SPECIFIC_FORCE:.4g} m/s^2 (impact) "
            f"from {impact - t0:.3f} s ({big.size} sample(s))",
            "samples from the impact on are not scored", int(t_boot.size - big[0])))
    what = "flying (STAT.isFlying) and armed" if score_phase == "flying" and fly is not None \
        else "armed"
    info = {"armed_s": [[float(a - t0), float(b - t0)] for a, b in windows],
            "flying_s": [[float(a - t0), float(b - t0)] for a, b in fly_windows],
            "impact_s": None if impact is None else impact - t0,
            "scored_s": ([float(t_boot[score][0] - t0), float(t_boot[score][-1] - t0)]
                         if score.any() else None),
            "scoring": f"{what}, before the impact, reference valid (EKF the active AHRS)"}
    return score, info


def _firmware(df: DataFlash) -> str | None:
    v = df.read("VER")
    if v and "FWS" in v and v["FWS"].size:
        return str(v["FWS"][0])
    m = df.read("MSG")
    for s in (m.get("Message", ()) if m else ()):
        if s.startswith(("ArduPlane", "ArduCopter", "APM:", "ArduRover", "ArduSub", "Rover")):
            return s
    return None


# ------------------------------------------------------------------------------ reader

def _imu(df: DataFlash, k: int, issues: list):
    rows, label = _instance_rows(df, ("IMU", "IMU2", "IMU3"), "I", k)
    need = ("GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ")
    tb = _time_s(rows) if rows else None
    if tb is None or not set(need) <= set(rows):
        raise ValueError(f"{df.path}: {label or 'IMU'} lacks TimeUS/TimeMS or one of "
                         f"{', '.join(need)}")
    gyro = np.stack([rows[c] for c in need[:3]], 1)
    accel = np.stack([rows[c] for c in need[3:]], 1)
    good, iss = nan_rows("imu", tb, gyro, accel)
    issues += iss
    sane, iss = implausible_rows(gyro, accel)
    issues += iss
    good &= sane
    if good.sum() < 2:
        raise ValueError(f"{df.path}: fewer than 2 valid {label} samples")
    idx, iss = clean_time(tb[good] - tb[good].min(), "imu")
    issues += iss
    sel = np.flatnonzero(good)[idx]
    if sel.size < 2:
        raise ValueError(f"{df.path}: fewer than 2 valid {label} samples")
    return tb[sel], gyro[sel], accel[sel], label


def read_ardupilot(path: str | Path, imu: int | None = None,
                   score_phase: str = "flying") -> Recording:
    """Read an ArduPilot DataFlash ``.bin`` log into a :class:`Recording`.

    Parameters
    ----------
    path : str or Path
        The binary log (a text ``.log`` is refused with the conversion command).
    imu : int, optional
        IMU instance (0, 1, 2); default the primary EKF core's IMU, else 0.
    score_phase : {'flying', 'armed'}
        Samples scored: while flying (``STAT.isFlying``, where logged, and armed)
        or while armed -- both only before an impact.

    Returns
    -------
    Recording
        ``kind='ardupilot'``; ``time`` (n,) s since the first sample, ``gyro``
        (n, 3) rad/s, ``accel`` (n, 3) m/s^2 specific force, board FRD axes;
        reference ``ekf3``/``ekf2``/``ekf1``/``dcm`` as the down vector in the
        board (IMU) frame; GNSS (3-D fixes); ``accel_clipped`` from ``VIBE``;
        ``score`` = flying (or armed) and before an impact.  ``metadata['time_origin_s']``
        is the boot time (s) of ``time = 0``; ``metadata['ardupilot']`` holds the
        IMU choice, reference, trim, phases and vibration levels.

    Raises
    ------
    ValueError
        Missing, unreadable, text or non-DataFlash file; no IMU records; an IMU
        instance not in the log.  Corrupt, truncated or undeclared records and
        refused ``FMT`` definitions are skipped and listed in ``issues``.
    """
    path = Path(path)
    if score_phase not in ("flying", "armed"):
        raise ValueError(f"score_phase must be 'flying' or 'armed', got {score_phase!r}")
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    df = read_dataflash(path)
    try:
        return _recording(path, df, imu, score_phase)
    except (TypeError, KeyError, IndexError, ArithmeticError) as e:
        # a column of an unexpected type (e.g. a time stamp declared as text in FMT)
        raise ValueError(f"{path}: malformed DataFlash log, a message does not have the "
                         f"expected columns ({type(e).__name__}: {e})") from None


def _recording(path: Path, df: DataFlash, imu: int | None, score_phase: str) -> Recording:
    """The :class:`Recording` of an indexed log (see :func:`read_ardupilot`)."""
    issues: list[ReaderIssue] = list(df.issues)
    params = _params(df)
    k, why = _choose_imu(df, params, imu)
    tb, gyro, accel, label = _imu(df, k, issues)
    t0 = float(tb[0])
    origin = _origin(df)
    reference, rinfo = _reference(df, params, t0, origin, issues)
    gnss, ginfo = _gnss(df, t0, origin if reference is not None and reference.track is not None
                        else None, issues)
    clipped, vinfo = _clipping(df, k, tb, issues)
    score, pinfo = _phases(df, tb, accel, t0, issues, score_phase)
    time = tb - t0
    rate = 1.0 / float(np.median(np.diff(time)))
    meta = {"imu_instance": k, "imu_instances": _imu_instances(df), "imu_message": label,
            "imu_choice": why, "firmware": _firmware(df), **rinfo, **ginfo,
            "phases": pinfo, "vibration": vinfo}
    return Recording(
        name=path.stem, kind="ardupilot", path=str(path), time=time, gyro=gyro, accel=accel,
        rate_hz=rate, sensor_frame=f"ArduPilot board FRD axes after AHRS_ORIENTATION "
        f"({label}; x forward, y right, z down)", frd=True, gnss=gnss, reference=reference,
        score=score, accel_clipped=clipped, issues=tuple(issues),
        metadata={"time_origin_s": t0, "ardupilot": meta})
