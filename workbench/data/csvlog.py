"""CSV reader for anyone's own logs, in one documented schema.

Schema
------
Optional ``# key: value`` metadata lines, then one header line of column names,
then one row per IMU sample, comma separated.  Every column name carries its
unit.  Required columns (any order)::

    time_s, gyro_x_rad_s, gyro_y_rad_s, gyro_z_rad_s,
    accel_x_m_s2, accel_y_m_s2, accel_z_m_s2

``accel_*`` is the specific force (what an accelerometer measures): at rest it
points *up* with norm ~9.81 m/s^2 (FRD at rest: ``accel_z_m_s2 ~ -9.81``).

Optional columns (empty cells allowed where marked *):

================================================  =========================================
``ref_qw_ned, ref_qx_ned, ref_qy_ned, ref_qz_ned``  * reference quaternion sensor -> NED, w first
``ref_qw_enu, ref_qx_enu, ref_qy_enu, ref_qz_enu``  * the same, sensor -> ENU
``ref_roll_rad, ref_pitch_rad, ref_yaw_rad``        * reference 3-2-1 Euler angles, FRD -> NED
``ref_down_x, ref_down_y, ref_down_z``              * reference gravity direction in sensor axes
``score``                                           0/1: sample counts in the error statistics
``accel_clipped, gyro_clipped``                     0/1: sensor saturated at this sample
``gnss_lat_rad, gnss_lon_rad, gnss_h_m``            * GNSS fix (rows without a fix left empty)
``gnss_n_m, gnss_e_m, gnss_d_m``                    * GNSS position, local NED
``gnss_vn_m_s, gnss_ve_m_s, gnss_vd_m_s``           * GNSS velocity NED
``gnss_std_n_m, gnss_std_e_m, gnss_std_d_m``        * one-sigma position error the receiver states
``gnss_std_vn_m_s, gnss_std_ve_m_s, gnss_std_vd_m_s``  * one-sigma velocity error it states
================================================  =========================================

Metadata keys: ``sensor_frame`` (``FRD`` marks body FRD axes; any other text is
kept as the description), ``name``, ``reference_source``, ``time_origin_s`` (the
log's own time stamp of ``time_s = 0``).

:func:`write_csv` writes any :class:`Recording` in this schema (with or without its
reference), every number to 17 significant digits so that reading it back gives the
same bits.

Units
-----
A header that declares another unit for a known quantity (``gyro_x_deg_s``,
``accel_x_g``, ``time_ms``, ``ref_roll_deg``, ...) is **rejected** with a message
naming the column, the declared and the required unit -- unless the caller asks
for ``convert_units=True``, in which case the known conversions (deg -> rad,
g -> 9.80665 m/s^2, ms/us/ns -> s) are applied and each one is recorded as a
``converted_units`` issue.  Unknown columns are ignored and listed in an
``ignored_columns`` issue (with the closest schema name when one is close).
"""

from __future__ import annotations

import difflib
import io
import math
import re
import warnings
from pathlib import Path

import numpy as np

from workbench.data.recording import (
    ReaderIssue, Recording, Reference, Track, clean_imu, down_from_quaternion, geodetic_to_ned,
)
from workbench.core.geometry import down_from_roll_pitch, euler_to_quat
from workbench.core.processes import reraise_interrupt
from workbench.core.constants import G0

__all__ = ["read_csv", "write_csv", "REQUIRED_COLUMNS", "OPTIONAL_COLUMNS", "STANDARD_GRAVITY"]

STANDARD_GRAVITY = G0
REQUIRED_COLUMNS = ("time_s", "gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s",
                    "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2")
_QUAT = {fr: tuple(f"ref_q{c}_{fr.lower()}" for c in "wxyz") for fr in ("NED", "ENU")}
_EULER = ("ref_roll_rad", "ref_pitch_rad", "ref_yaw_rad")
_DOWN = ("ref_down_x", "ref_down_y", "ref_down_z")
_GEO = ("gnss_lat_rad", "gnss_lon_rad", "gnss_h_m")
_GPOS = ("gnss_n_m", "gnss_e_m", "gnss_d_m")
_GVEL = ("gnss_vn_m_s", "gnss_ve_m_s", "gnss_vd_m_s")
_GSTD = ("gnss_std_n_m", "gnss_std_e_m", "gnss_std_d_m")
_GVSTD = ("gnss_std_vn_m_s", "gnss_std_ve_m_s", "gnss_std_vd_m_s")
OPTIONAL_COLUMNS = (*_QUAT["NED"], *_QUAT["ENU"], *_EULER, *_DOWN, "score", "accel_clipped",
                    "gyro_clipped", *_GEO, *_GPOS, *_GVEL, *_GSTD, *_GVSTD)
_ALL = REQUIRED_COLUMNS + OPTIONAL_COLUMNS

# (regex on a column name, canonical unit suffix, {other unit suffix: factor to SI})
_UNIT_RULES = (
    (re.compile(r"^(time)_(\w+)$"), "s", {"ms": 1e-3, "us": 1e-6, "ns": 1e-9}),
    (re.compile(r"^(gyro_[xyz])_(\w+)$"), "rad_s",
     {"deg_s": math.pi / 180, "dps": math.pi / 180, "rpm": 2 * math.pi / 60}),
    (re.compile(r"^(accel_[xyz])_(\w+)$"), "m_s2",
     {"g": STANDARD_GRAVITY, "mg": 1e-3 * STANDARD_GRAVITY}),
    (re.compile(r"^(ref_(?:roll|pitch|yaw))_(\w+)$"), "rad", {"deg": math.pi / 180}),
    (re.compile(r"^(gnss_(?:lat|lon))_(\w+)$"), "rad", {"deg": math.pi / 180}),
    (re.compile(r"^(gnss_v[ned])_(\w+)$"), "m_s", {"km_h": 1 / 3.6}),
)
_UNIT_NAMES = {"s": "s", "ms": "ms", "us": "us", "ns": "ns", "rad_s": "rad/s", "deg_s": "deg/s",
               "dps": "deg/s", "rpm": "rev/min", "m_s2": "m/s^2", "g": "g", "mg": "mg",
               "rad": "rad", "deg": "deg", "m_s": "m/s", "km_h": "km/h"}


def _header_units(path, cols: list[str], convert: bool, issues: list) -> tuple[list[str], dict]:
    """Map each column to its schema name; return (names, {index: SI factor})."""
    names, factors = [], {}
    for i, c in enumerate(cols):
        out = c
        if c not in _ALL:
            for rx, canon, other in _UNIT_RULES:
                mt = rx.match(c)
                if mt and mt.group(2) != canon and mt.group(2) in other:
                    target = f"{mt.group(1)}_{canon}"
                    unit, req = _UNIT_NAMES[mt.group(2)], _UNIT_NAMES[canon]
                    if not convert:
                        raise ValueError(
                            f"{path}: column {c!r} declares {unit}; the schema requires {req} "
                            f"({target!r}): convert the column, or read with "
                            f"convert_units=True to convert explicitly")
                    factors[i] = other[mt.group(2)]
                    issues.append(ReaderIssue("converted_units", "file",
                                              f"column {c!r} in {unit}",
                                              f"converted to {req} as {target!r} "
                                              f"(x {other[mt.group(2)]:.10g})", 0))
                    out = target
                    break
                if mt and mt.group(2) != canon and f"{mt.group(1)}_{canon}" in _ALL:
                    raise ValueError(f"{path}: column {c!r} declares an unknown unit "
                                     f"{mt.group(2)!r}; the schema requires "
                                     f"{_UNIT_NAMES[canon]} ({mt.group(1)}_{canon!s})")
        names.append(out)
    return names, factors


def read_csv(path: str | Path, convert_units: bool = False) -> Recording:
    """Read a CSV log in the schema documented in this module.

    Parameters
    ----------
    path : str or Path
        The ``.csv`` file.
    convert_units : bool
        Convert columns declared in other known units (deg/s, g, ms, deg, ...)
        instead of rejecting them; each conversion is recorded as an issue.

    Returns
    -------
    Recording
        ``kind='csv'``; reference ``csv`` (or the ``reference_source`` metadata)
        when reference columns are present.

    Raises
    ------
    ValueError
        Missing file, missing/duplicated required columns, a unit that is not the
        schema's (unless converted), non-numeric content, too few valid rows.
    """
    path = Path(path)
    text = _read_text(path)
    lines = text.splitlines()
    meta, k = _metadata(lines)
    if k >= len(lines):
        raise ValueError(f"{path}: no header line (expected columns "
                         f"{', '.join(REQUIRED_COLUMNS)})")
    issues: list[ReaderIssue] = []
    cols = [c.strip() for c in lines[k].split(",")]
    names, factors = _header_units(path, cols, convert_units, issues)
    _check_header(path, cols, names, issues)
    data = _data_rows(path, text, lines[k + 1:], len(names), issues)
    for i, f in factors.items():
        data[:, i] *= f
    col = {c: data[:, i] for i, c in enumerate(names)}

    t = col["time_s"]
    gyro = np.stack([col[c] for c in REQUIRED_COLUMNS[1:4]], axis=1)
    accel = np.stack([col[c] for c in REQUIRED_COLUMNS[4:7]], axis=1)
    sel, iss = clean_imu(path, t, gyro, accel)
    issues += iss
    t0 = t[sel][0]
    time = t[sel] - t0
    rate = 1.0 / float(np.median(np.diff(time)))

    score = _flag(path, col, sel, "score")
    aclip = _flag(path, col, sel, "accel_clipped")
    gclip = _flag(path, col, sel, "gyro_clipped")
    for m, nm in ((aclip, "accel_clipped"), (gclip, "gyro_clipped")):
        if m is not None and m.any():
            issues.append(ReaderIssue("clipping", "imu", f"{int(m.sum())} sample(s) flagged by "
                                      f"'{nm}'", "kept and flagged in the clipping mask",
                                      int(m.sum())))

    frame_txt = meta.get("sensor_frame", "unspecified sensor axes (CSV)")
    frd = frame_txt.strip().upper() == "FRD"
    reference = _csv_reference(path, col, sel, time, frd, meta, issues)
    gnss = _csv_gnss(col, sel, time, issues)
    return Recording(
        name=meta.get("name", path.stem), kind="csv", path=str(path), time=time,
        gyro=gyro[sel], accel=accel[sel], rate_hz=rate,
        sensor_frame="body FRD (x forward, y right, z down)" if frd else frame_txt, frd=frd,
        gnss=gnss, reference=reference, score=score, accel_clipped=aclip, gyro_clipped=gclip,
        issues=tuple(issues), metadata={"time_origin_s": _time_origin(path, meta, t0),
                                        "csv_metadata": meta})


def _time_origin(path, meta: dict, t0: float) -> float:
    """The log's own time stamp of ``time_s = 0``: ``t0`` plus the ``time_origin_s``
    metadata when given."""
    if "time_origin_s" not in meta:
        return float(t0)
    try:
        return float(meta["time_origin_s"]) + float(t0)
    except ValueError:
        raise ValueError(f"{path}: metadata time_origin_s is not a number: "
                         f"{meta['time_origin_s']!r}") from None


def _read_text(path: Path) -> str:
    """The whole file as UTF-8 text; ValueError when missing or unreadable."""
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read as UTF-8 text ({type(e).__name__}: {e})") from None


def _metadata(lines: list[str]) -> tuple[dict, int]:
    """Parse the leading ``# key: value`` / blank lines; return (metadata, header line index)."""
    meta, k = {}, 0
    while k < len(lines) and (lines[k].startswith("#") or not lines[k].strip()):
        line = lines[k].lstrip("#").strip()
        if ":" in line:
            key, val = line.split(":", 1)
            meta[key.strip().lower()] = val.strip()
        k += 1
    return meta, k


def _check_header(path, cols: list[str], names: list[str], issues: list) -> None:
    """Reject duplicated or missing required columns; record the ignored (unknown) ones."""
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise ValueError(f"{path}: duplicated column(s) {', '.join(dup)}")
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if missing:
        hints = []
        # names is cols mapped one to one by _header_units: same length
        spare = [c for c, nm in zip(cols, names, strict=True) if nm not in _ALL]
        for c in missing:
            close = difflib.get_close_matches(c, spare, n=1, cutoff=0.6)
            hints.append(f"{c}" + (f" (found {close[0]!r}?)" if close else ""))
        raise ValueError(f"{path}: header lacks required column(s) {', '.join(hints)}; "
                         f"required: {', '.join(REQUIRED_COLUMNS)}")
    unknown = [c for c in names if c not in _ALL]
    if unknown:
        desc = []
        for c in unknown:
            close = difflib.get_close_matches(c, _ALL, n=1, cutoff=0.75)
            desc.append(c + (f" (did you mean {close[0]!r}?)" if close else ""))
        issues.append(ReaderIssue("ignored_columns", "file",
                                  f"column(s) not in the schema: {', '.join(desc)}", "ignored",
                                  0))


def _data_rows(path, text: str, body_lines: list[str], ncol: int, issues: list) -> np.ndarray:
    """Parse the rows after the header into a (rows, ncol) float array.

    A last row without a final newline is dropped (``truncated`` issue); rows with a wrong
    number of fields are dropped (``malformed_rows`` issue).  ValueError when fewer than
    2 rows remain or the rows' width differs from the header's.
    """
    if body_lines and not text.endswith(("\n", "\r")):
        issues.append(ReaderIssue("truncated", "file", "the file does not end with a newline: "
                                  "its last row may be cut short", "last row dropped", 1))
        body_lines = body_lines[:-1]
    body = "\n".join(body_lines)
    try:
        with warnings.catch_warnings():  # malformed rows are counted and reported below
            warnings.simplefilter("ignore")
            data = np.genfromtxt(io.StringIO(body), delimiter=",", dtype=float,
                                 invalid_raise=False, ndmin=2) if body.strip() else np.empty((0, 0))
    except Exception as e:
        reraise_interrupt(e)
        raise ValueError(f"{path}: cannot parse the data rows ({type(e).__name__}: {e})") from None
    if data.size == 0 or data.shape[0] < 2:
        raise ValueError(f"{path}: fewer than 2 data rows")
    nrow_text = sum(1 for ln in body_lines if ln.strip())
    if data.shape[0] < nrow_text:
        lost = nrow_text - data.shape[0]
        issues.append(ReaderIssue("malformed_rows", "file", f"{lost} row(s) with a wrong number "
                                  f"of fields", "dropped", lost))
    if data.shape[1] != ncol:
        raise ValueError(f"{path}: rows have {data.shape[1]} fields, header has {ncol}")
    return data


def _flag(path, col: dict, sel: np.ndarray, name: str) -> np.ndarray | None:
    """The 0/1 column ``name`` on the kept samples as a bool mask (None when absent)."""
    if name not in col:
        return None
    v = col[name][sel]
    bad = ~np.isfinite(v) | ~np.isin(v, (0.0, 1.0))
    if bad.any():
        raise ValueError(f"{path}: column {name!r} must hold 0 or 1, found "
                         f"{col[name][sel][bad][0]!r}")
    return v.astype(bool)


def _group(path, col, group):
    present = [c in col for c in group]
    if any(present) and not all(present):
        raise ValueError(f"{path}: column group incomplete: has "
                         f"{', '.join(c for c in group if c in col)} but lacks "
                         f"{', '.join(c for c in group if c not in col)}")
    return all(present)


def _csv_reference(path, col, sel, time, frd, meta, issues):
    kinds = [g for g in (_QUAT["NED"], _QUAT["ENU"], _EULER, _DOWN) if _group(path, col, g)]
    if not kinds:
        return None
    if len(kinds) > 1:
        issues.append(ReaderIssue("ambiguous_reference", "reference",
                                  f"{len(kinds)} reference column groups",
                                  f"used {', '.join(kinds[0])}", 0))
    g = kinds[0]
    arr = np.stack([col[c][sel] for c in g], axis=1)
    q = roll = pitch = yaw = None
    frame = None
    if g in (_QUAT["NED"], _QUAT["ENU"]):
        frame = "NED" if g == _QUAT["NED"] else "ENU"
        q = arr
        down = down_from_quaternion(q, frame)
    elif g == _EULER:
        if not frd:
            raise ValueError(f"{path}: Euler reference columns need '# sensor_frame: FRD' "
                             f"(roll/pitch are defined for FRD body axes only)")
        roll, pitch, yaw = arr.T
        down = down_from_roll_pitch(roll, pitch)
        q, frame = euler_to_quat(np.stack([roll, pitch, yaw], -1)), "NED"
    else:
        down = arr / np.linalg.norm(arr, axis=1, keepdims=True)
    bad = ~np.all(np.isfinite(down), axis=1)
    if bad.any():
        issues.append(ReaderIssue("reference_gap", "reference",
                                  f"reference missing on {int(bad.sum())} sample(s)",
                                  "kept as NaN: not scored", int(bad.sum())))
        down[bad] = np.nan
    return Reference(source=meta.get("reference_source", "csv"), time=time, down=down,
                     quaternion=q, earth_frame=frame, roll=roll, pitch=pitch, yaw=yaw)


def _csv_gnss(col, sel, time, issues):
    has_geo, has_pos, has_vel = (all(c in col for c in g) for g in (_GEO, _GPOS, _GVEL))
    if not (has_geo or has_pos or has_vel):
        return None
    parts = []
    if has_geo:
        parts.append(np.stack([col[c][sel] for c in _GEO], 1))
    if has_pos:
        parts.append(np.stack([col[c][sel] for c in _GPOS], 1))
    if has_vel:
        parts.append(np.stack([col[c][sel] for c in _GVEL], 1))
    fix = np.all(np.isfinite(np.concatenate(parts, axis=1)), axis=1)
    if not fix.any():
        issues.append(ReaderIssue("invalid_fix", "gnss", "GNSS columns present but no complete "
                                  "fix", "no GNSS", 0))
        return None
    kw = {"time": time[fix]}
    if has_geo:
        lat, lon, h = (col[c][sel][fix] for c in _GEO)
        origin = (lat[0], lon[0], h[0])
        kw.update(lat=lat, lon=lon, h=h, origin=origin,
                  position_ned=geodetic_to_ned(lat, lon, h, origin))
    if has_pos:
        kw["position_ned"] = np.stack([col[c][sel][fix] for c in _GPOS], 1)
    if has_vel:
        kw["velocity_ned"] = np.stack([col[c][sel][fix] for c in _GVEL], 1)
    for key, names in (("position_std", _GSTD), ("velocity_std", _GVSTD)):
        if all(c in col for c in names):
            v = np.stack([col[c][sel][fix] for c in names], 1)
            # one figure for the whole log is kept as one row (as the readers of
            # receivers that state a constant accuracy do)
            kw[key] = v[0].copy() if np.all(v == v[0]) else v
    return Track(**kw)


def _fmt(x: np.ndarray) -> np.ndarray:
    """Numbers as text, 17 significant digits (exact round trip), '' for NaN."""
    out = np.char.mod("%.17g", np.asarray(x, float))
    out[~np.isfinite(x)] = ""
    return out


def _imu_columns(rec: Recording) -> dict:
    cols: dict[str, np.ndarray] = {"time_s": rec.time}
    for i, c in enumerate("xyz"):
        cols[f"gyro_{c}_rad_s"] = rec.gyro[:, i]
    for i, c in enumerate("xyz"):
        cols[f"accel_{c}_m_s2"] = rec.accel[:, i]
    for nm, m in (("accel_clipped", rec.accel_clipped), ("gyro_clipped", rec.gyro_clipped)):
        if m is not None and np.any(m):
            cols[nm] = np.asarray(m, float)
    return cols


def _reference_columns(rec: Recording) -> dict:
    ref = rec.reference
    if ref.roll is not None and ref.pitch is not None and ref.yaw is not None:
        return {nm: np.interp(rec.time, ref.time, x)
                for nm, x in zip(_EULER, (ref.roll, ref.pitch, ref.yaw), strict=True)}
    return {nm: rec.reference_down_imu[:, i] for i, nm in enumerate(_DOWN)}


def _gnss_columns(rec: Recording) -> dict:
    g = rec.gnss
    row = np.searchsorted(rec.time, g.time)
    inside = (row < rec.n) & (g.time >= rec.time[0])
    if not np.array_equal(rec.time[np.clip(row, 0, rec.n - 1)][inside], g.time[inside]):
        raise ValueError(f"{rec.name}: GNSS fixes fall between IMU samples; the CSV schema "
                         f"puts each fix on the IMU row of its time stamp")
    row = row[inside]
    cols = {}

    def put(names, x):
        for i, nm in enumerate(names):
            c = np.full(rec.n, np.nan)
            c[row] = x[inside, i] if x.ndim == 2 else x[i]
            cols[nm] = c
    if g.lat is not None:
        put(_GEO, np.stack([g.lat, g.lon, g.h], 1))
    elif g.position_ned is not None:
        put(_GPOS, g.position_ned)
    if g.velocity_ned is not None:
        put(_GVEL, g.velocity_ned)
    for names, v in ((_GSTD, g.position_std), (_GVSTD, g.velocity_std)):
        if v is not None and np.size(v) in (3, 3 * g.time.size):
            put(names, np.asarray(v, float))
    return cols


def _write_text_atomic(path: Path, text: str) -> None:
    import os
    import tempfile

    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def write_csv(rec: Recording, path: str | Path, reference: bool = True) -> Path:
    """Write ``rec`` in this module's schema; :func:`read_csv` reads back the same bits.

    Parameters
    ----------
    rec : Recording
        Any reader's output.  GNSS fixes go on the IMU rows whose time stamps they
        carry (``ValueError`` when a fix falls between IMU samples: the schema has one
        time column).
    path : str or Path
        The ``.csv`` to write (atomically: a finished file or none).
    reference : bool
        Write the reference's attitude (``ref_roll/pitch/yaw_rad``, else ``ref_down_*``)
        when the recording has one; False writes what the aircraft alone recorded.

    Returns
    -------
    Path
    """
    path = Path(path)
    cols = _imu_columns(rec)
    with_ref = reference and rec.reference is not None
    if with_ref:
        cols.update(_reference_columns(rec))
    if rec.gnss is not None:
        cols.update(_gnss_columns(rec))
    head = ["# sensor_frame: " + ("FRD" if rec.frd else rec.sensor_frame),
            f"# name: {rec.name}", f"# time_origin_s: {rec.time_origin_s!r}"]
    if with_ref:
        head.append(f"# reference_source: {rec.reference.source}")
    body = np.column_stack([_fmt(v) for v in cols.values()])
    lines = head + [",".join(cols)] + [",".join(r) for r in body]
    _write_text_atomic(path, "\n".join(lines) + "\n")
    return path
