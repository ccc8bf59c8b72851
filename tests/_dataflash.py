"""A tiny ArduPilot DataFlash writer for tests: FMT records first, then data records.

Each message is declared by an ``FMT`` record (type 128: Type B, Length B, Name
char[4], Format char[16], Columns char[64]) and its records are packed with the
struct codes of ArduPilot's ``LogStructure.h``.  Scaled columns (``c``, ``C``,
``e``, ``E``: hundredths; ``L``: 1e-7 deg) take their *scaled* value here and are
rounded to the stored integer.
"""

from __future__ import annotations

import struct

import numpy as np

G = 9.80665
_STRUCT = {"a": "64s", "b": "b", "B": "B", "g": "e", "h": "h", "H": "H", "i": "i", "I": "I",
           "f": "f", "d": "d", "n": "4s", "N": "16s", "Z": "64s", "c": "h", "C": "H", "e": "i",
           "E": "I", "L": "i", "M": "B", "q": "q", "Q": "Q"}
_SCALE = {"c": 100.0, "C": 100.0, "e": 100.0, "E": 100.0, "L": 1e7}
HEAD = b"\xa3\x95"


class Writer:
    """Collects FMT declarations and records; ``bytes()`` gives the log."""

    def __init__(self):
        self.parts: list[bytes] = [self._fmt(128, "FMT", "BBnNZ",
                                             "Type,Length,Name,Format,Columns", 89)]
        self.types: dict[str, tuple[int, str, list]] = {}
        self.next_id = 1

    @staticmethod
    def _fmt(type_id: int, name: str, fmt: str, columns: str, length: int) -> bytes:
        return HEAD + bytes([128]) + struct.pack("<BB4s16s64s", type_id, length, name.encode(),
                                                 fmt.encode(), columns.encode())

    def declare(self, name: str, fmt: str, columns: str, length: int | None = None,
                type_id: int | None = None) -> int:
        """Write the FMT record of ``name``; ``length`` may be forced (bad FMT tests)."""
        tid = self.next_id if type_id is None else type_id
        self.next_id = max(self.next_id, tid + 1)
        size = 3 + struct.calcsize("<" + "".join(_STRUCT.get(c, "B") for c in fmt))
        self.parts.append(self._fmt(tid, name, fmt, columns, size if length is None else length))
        self.types[name] = (tid, fmt, columns.split(","))
        return tid

    def record(self, name: str, **values) -> None:
        tid, fmt, cols = self.types[name]
        packed = []
        for c, ch in zip(cols, fmt, strict=True):
            v = values.get(c, 0)
            if ch in _SCALE:
                v = int(round(v * _SCALE[ch]))
            elif ch in "nNZa":
                v = v.encode() if isinstance(v, str) else bytes(v)
            elif ch in "bBhHiIMqQ":
                v = int(v)
            packed.append(v)
        self.parts.append(HEAD + bytes([tid]) +
                          struct.pack("<" + "".join(_STRUCT[c] for c in fmt), *packed))

    def raw(self, b: bytes) -> None:
        self.parts.append(b)

    def __bytes__(self) -> bytes:
        return b"".join(self.parts)


# ---------------------------------------------------------------------------- layouts
#: ArduPilot 4.x: one IMU type with instance I, XKF1/XKQ with core C.
MODERN = {
    "IMU": ("QBffffffIIfBBHH", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz"),
    "XKF1": ("QBccCfffffffccce", "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ,OH"),
    "XKQ": ("QBffff", "TimeUS,C,Q1,Q2,Q3,Q4"),
    "NKF1": ("QBccCfffffffccce", "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ,OH"),
    "ATT": ("QffffffB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,AEKF"),
    "GPS": ("QBBIHBcLLeffffB", "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U"),
    "VIBE": ("QBfffI", "TimeUS,IMU,VibeX,VibeY,VibeZ,Clip"),
    "PARM": ("QNff", "TimeUS,Name,Value,Default"),
    "ARM": ("QBIBB", "TimeUS,ArmState,ArmChecks,Forced,Method"),
    "EV": ("QB", "TimeUS,Id"),
    "ORGN": ("QBLLe", "TimeUS,Type,Lat,Lng,Alt"),
}
#: Copter 3.3: TimeMS, IMU/IMU2 types, EKF1 (legacy EKF), ATT in centidegrees, GPS week time.
COPTER33 = {
    "IMU": ("IffffffIIf", "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,ErrG,ErrA,Temp"),
    "IMU2": ("IffffffIIf", "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,ErrG,ErrA,Temp"),
    "EKF1": ("IccCffffffccc", "TimeMS,Roll,Pitch,Yaw,VN,VE,VD,PN,PE,PD,GX,GY,GZ"),
    "ATT": ("IccccCCCC", "TimeMS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw"),
    "GPS": ("BIHBcLLeeEefI", "Status,TimeMS,Week,NSats,HDop,Lat,Lng,RelAlt,Alt,Spd,GCrs,VZ,T"),
    "PARM": ("INf", "TimeMS,Name,Value"),
}
#: Copter 3.5 with EKF3: TimeUS, IMU/IMU2/IMU3, XKF1 (core 0) and XKF6 (core 1), XKQ1/XKQ2.
COPTER35 = {
    "IMU": ("QffffffIIfBB", "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH"),
    "IMU2": ("QffffffIIfBB", "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH"),
    "IMU3": ("QffffffIIfBB", "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH"),
    "XKF1": ("QccCfffffffccc", "TimeUS,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ"),
    "XKF6": ("QccCfffffffccc", "TimeUS,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ"),
    "XKQ1": ("Qffff", "TimeUS,Q1,Q2,Q3,Q4"),
    "XKQ2": ("Qffff", "TimeUS,Q1,Q2,Q3,Q4"),
    "ATT": ("QccccCCCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw"),
    "PARM": ("QNf", "TimeUS,Name,Value"),
    "VIBE": ("QfffIII", "TimeUS,VibeX,VibeY,VibeZ,Clip0,Clip1,Clip2"),
}


def euler_dcm(roll, pitch, yaw) -> np.ndarray:
    """``C_nb = R_z(yaw) R_y(pitch) R_x(roll)`` (3, 3), rad."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    return np.array([[cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
                     [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
                     [-sp, sr * cp, cr * cp]])


def quat_of_dcm(c: np.ndarray) -> np.ndarray:
    """w-first quaternion of a rotation matrix (w > 0 branch; fine for small angles)."""
    w = 0.5 * np.sqrt(1.0 + np.trace(c))
    return np.array([w, (c[2, 1] - c[1, 2]) / (4 * w), (c[0, 2] - c[2, 0]) / (4 * w),
                     (c[1, 0] - c[0, 1]) / (4 * w)])


def euler_of_dcm(c: np.ndarray) -> tuple[float, float, float]:
    return (float(np.arctan2(c[2, 1], c[2, 2])), float(-np.arcsin(c[2, 0])),
            float(np.arctan2(c[1, 0], c[0, 0])))


def _declared(layout, messages, imus, cores, extras) -> list[str]:
    names = [m for m in messages if m in layout] + ["PARM"]
    if "IMU" in messages and "I" not in layout["IMU"][1].split(","):
        names += [n for n in ("IMU2", "IMU3")[:imus - 1] if n in layout]
    if cores > 1:
        names += [m[:3] + "6" for m in names if m in ("XKF1", "NKF1") and m[:3] + "6" in layout]
        names += [m[:-1] + "2" for m in names if m in ("XKQ1", "NKQ1") and m[:-1] + "2" in layout]
    names += [e for e, on in extras if on and e in layout]
    return list(dict.fromkeys(names))


def _has_c(layout, m) -> bool:
    return "C" in layout[m][1].split(",")


def _write_imus(w, layout, base, imus, f):
    for k in range(imus):
        vals = dict(base, GyrX=0.01 * (k + 1), GyrY=0.0, GyrZ=0.0, AccX=f[0], AccY=f[1],
                    AccZ=f[2])
        if "I" in layout["IMU"][1].split(","):
            w.record("IMU", I=k, **vals)
        else:
            w.record(("IMU", "IMU2", "IMU3")[k], **vals)


def _write_references(w, layout, base, att, r_trim, aekf):
    """Euler messages carry the vehicle attitude, quaternions the board's; core 1 goes to
    the C field or to the XKF6/XKQ2-style second-core types."""
    for core, c in att.items():
        r, pt, y = np.degrees(euler_of_dcm(c @ r_trim.T))
        q = quat_of_dcm(c)
        for m in ("XKF1", "NKF1", "EKF1", "ATT"):
            name = m if (core == 0 or (m in w.types and _has_c(layout, m))) else m[:3] + "6"
            if name in w.types and not (m == "ATT" and core):
                w.record(name, **base, C=core, Roll=r, Pitch=pt, Yaw=y % 360, AEKF=aekf)
        for m in ("XKQ", "NKQ", "XKQ1", "NKQ1"):
            name = m if (core == 0 or (m in w.types and _has_c(layout, m))) else m[:-1] + "2"
            if name in w.types:
                w.record(name, **base, C=core, Q1=q[0], Q2=q[1], Q3=q[2], Q4=q[3])


def static_log(layout: dict = MODERN, *, messages=("IMU", "XKF1", "XKQ", "ATT"),
               imus: int = 3, rate_hz: float = 50.0, duration_s: float = 4.0,
               board=(0.1, -0.05, 0.3), trim=(0.0, 0.0), params: dict | None = None,
               t0_s: float = 100.0, gap=None, cores: int = 1, core_attitude=None,
               gps: bool = False, vibe_clip_at=None, arm_events=()) -> bytes:
    """A static log: the board at Euler angles ``board`` (rad), gyros ``0.01 (k+1)`` rad/s
    on x (so the instance read can be told), accelerometers ``-g d`` exactly.

    ``trim`` (AHRS_TRIM_X, _Y): the Euler messages (XKF1, EKF1, ATT) carry the *vehicle*
    attitude ``C_board R(trim)^T``, the quaternions the board's.  ``gap`` = (start, end)
    seconds after ``t0_s`` without IMU records.  ``core_attitude``: board Euler angles
    of core 1 (the second core), to tell which core was read.  ``gps``: 5 Hz fixes at
    one point (the first without a fix) and an ORGN there; ``vibe_clip_at``: VIBE Clip
    rises from 0 to 5 at that time (s); ``arm_events``: ``(t_s, state)`` ARM records.
    """
    w = Writer()
    us = "TimeUS" in layout["IMU"][1]
    for n in _declared(layout, messages, imus, cores,
                       (("GPS", gps), ("ORGN", gps), ("VIBE", vibe_clip_at is not None),
                        ("ARM", bool(arm_events)))):
        w.declare(n, *layout[n])

    def stamp(t):
        return {"TimeUS": int(round(t * 1e6))} if us else {"TimeMS": int(round(t * 1e3))}

    p = {"AHRS_TRIM_X": trim[0], "AHRS_TRIM_Y": trim[1], **(params or {})}
    for k, v in p.items():
        w.record("PARM", **stamp(t0_s - 0.5), Name=k, Value=v)
    r_trim = euler_dcm(trim[0], trim[1], 0.0)
    att = {0: euler_dcm(*board)}
    if core_attitude is not None:
        att[1] = euler_dcm(*core_attitude)
    aekf = 3 if "XKF1" in messages else 2 if "NKF1" in messages else 0
    f = -G * att[0][2, :]                      # specific force at rest, board frame
    for i in range(int(round(duration_s * rate_hz))):
        t = t0_s + i / rate_hz
        if gap is not None and gap[0] <= t - t0_s < gap[1]:
            continue
        base = stamp(t)
        _write_imus(w, layout, base, imus if "IMU" in messages else 0, f)
        if i % max(int(rate_hz // 25), 1) == 0:          # references at 25 Hz
            _write_references(w, layout, base, att, r_trim, aekf)
        if gps and i % max(int(rate_hz // 5), 1) == 0:
            w.record("GPS", **base, I=0, Status=3 if i else 1, GMS=12345000 + i, GWk=2378,
                     NSats=12, Lat=5.5, Lng=95.3, Alt=14.0, Spd=0.0, GCrs=0.0, VZ=0.0)
        if vibe_clip_at is not None and i % 2 == 0:
            clip = 0 if t - t0_s < vibe_clip_at else 5
            if "IMU" in layout["VIBE"][1].split(","):
                for k in range(imus):
                    w.record("VIBE", **base, IMU=k, VibeX=0.1, VibeY=0.1, VibeZ=0.2, Clip=clip)
            else:   # old layout: one record, Clip0..Clip2 (only IMU 1 clips)
                w.record("VIBE", **base, VibeX=0.1, VibeY=0.1, VibeZ=0.2, Clip1=clip)
    if gps:
        w.record("ORGN", **stamp(t0_s), Type=0, Lat=5.5, Lng=95.3, Alt=14.0)
    for t, state in arm_events:
        w.record("ARM", **stamp(t0_s + t), ArmState=int(state))
    return bytes(w)
