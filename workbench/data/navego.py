"""NaveGo ``.mat`` reader (``scipy.io.loadmat``): IMU struct, plus ``gnss.mat``/``ref.mat``.

The IMU file holds one struct of the ``imu1`` form (fields ``t`` (s), ``fb``
(n, 3) body specific force m/s^2 -- at rest ``fb_z ~ -9.81`` in FRD -- and
``wb`` (n, 3) rad/s), whatever its variable name.  Its error parameters
(``arw``, ``vrw``, ``gb_sta``, ``ab_sta``, ``gb_dyn``, ``ab_dyn``, ``*_corr``,
``*_psd``, ``g_std``, ``a_std``, ...) go to ``metadata['sensor_errors']``.

From the same folder, when present:

``gnss.mat`` (struct ``gnss``)
    ``t``, ``lat``, ``lon`` (rad), ``h`` (m), ``vel`` (NED m/s), ``stdm`` (m),
    ``stdv`` (m/s) -> ``Recording.gnss``.
``ref.mat`` (struct ``ref``)
    ``t``, ``roll``, ``pitch``, ``yaw`` (rad), ``vel``, ``lat``, ``lon``, ``h``,
    ``DCMnb_m`` (each row the body->NED matrix, row-major) -> reference ``truth``,
    ``down = (-sin(pitch), sin(roll) cos(pitch), cos(roll) cos(pitch))``.

NED positions are exact tangent-plane coordinates about the first reference
(else GNSS) point.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from workbench.data.recording import (
    ReaderIssue, Recording, Reference, Track, clean_imu, clean_time, geodetic_to_ned, nan_rows,
)
from workbench.core.geometry import down_from_roll_pitch, euler_to_quat
from workbench.core.processes import reraise_interrupt

__all__ = ["read_navego"]

_IMU_FIELDS = ("t", "fb", "wb")
_ERROR_FIELDS = ("arw", "vrw", "arrw", "vrrw", "gb_sta", "ab_sta", "gb_dyn", "ab_dyn", "gb_corr",
                 "ab_corr", "gb_psd", "ab_psd", "g_std", "a_std", "m_std", "ini_align",
                 "ini_align_err", "freq")


_MI_SIZE = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 9: 8, 12: 8, 13: 8, 16: 1, 17: 2, 18: 4}
_MI_MATRIX, _MI_COMPRESSED = 14, 15


class _Corrupt(Exception):
    pass


def _tag(buf: bytes, pos: int, end: int, e: str) -> tuple[int, int, int, int]:
    """(type, nbytes, data start, next element) of the MAT v5 element at ``pos``."""
    if pos + 8 > end:
        raise _Corrupt(f"element tag at byte {pos} runs past its container")
    first, second = struct.unpack_from(e + "II", buf, pos)
    if first >> 16:                                   # small data element
        typ, nb = first & 0xFFFF, first >> 16
        if nb > 4:
            raise _Corrupt(f"small element at byte {pos} claims {nb} bytes")
        return typ, nb, pos + 4, pos + 8
    nb = second
    nxt = pos + 8 + nb + (-nb % 8)
    if pos + 8 + nb > end:
        raise _Corrupt(f"element at byte {pos} claims {nb} bytes, past its container")
    return first, nb, pos + 8, min(nxt, end)


def _check_matrix(buf: bytes, pos: int, end: int, e: str, depth: int = 0) -> None:
    """Check an miMATRIX's sub-elements (flags, dims, name, data) are self-consistent."""
    if depth > 32:
        raise _Corrupt("MAT arrays nested deeper than 32 levels")
    cls, cplx, dims, count, q = _matrix_header(buf, pos, end, e)
    if cls in (2, 3):                             # struct, object
        count, q = _struct_fields(buf, q, end, e, cls, count)
        cls = 1
    if cls == 1:                                  # cell (or struct fields)
        for _ in range(count):
            t, nb, p, nxt = _tag(buf, q, end, e)
            if t != _MI_MATRIX:
                raise _Corrupt(f"element at byte {q} should be an array")
            if nb:
                _check_matrix(buf, p, p + nb, e, depth + 1)
            q = nxt
        return
    if cls == 5:                                  # sparse: ir, jc, pr (, pi): sizes vary
        return
    for _ in range(2 if cplx else 1):             # char and numeric: real (and imag) part
        t, nb, p, q = _tag(buf, q, end, e)
        size = _MI_SIZE.get(t)
        if size is None or nb != count * size:
            raise _Corrupt(f"data at byte {p} has {nb} bytes for {dims} elements of type {t}")


def _matrix_header(buf: bytes, pos: int, end: int, e: str) -> tuple[int, bool, tuple, int, int]:
    """Check an miMATRIX's array flags, dimensions and name.

    Returns (class, complex, dims, element count, offset of the next sub-element).
    """
    t, nb, p, q = _tag(buf, pos, end, e)          # array flags
    if t != 6 or nb != 8:
        raise _Corrupt(f"array flags at byte {pos} malformed")
    flags = struct.unpack_from(e + "I", buf, p)[0]
    cls, cplx = flags & 0xFF, bool(flags & 0x0800)
    t, nb, p, q = _tag(buf, q, end, e)            # dimensions
    if t != 5 or nb < 8 or nb % 4:
        raise _Corrupt(f"dimensions at byte {p} malformed")
    dims = struct.unpack_from(e + f"{nb // 4}i", buf, p)
    if min(dims) < 0:
        raise _Corrupt(f"negative dimension {dims} at byte {p}")
    count = int(np.prod(np.asarray(dims, dtype=np.int64)))
    t, nb, p, q = _tag(buf, q, end, e)            # name
    if t not in (1, 2):
        raise _Corrupt(f"array name at byte {p} malformed")
    return cls, cplx, dims, count, q


def _struct_fields(buf: bytes, q: int, end: int, e: str, cls: int, count: int) -> tuple[int, int]:
    """Check a struct's (cls 2) or object's (cls 3) field-name elements.

    Returns (number of field arrays that follow = count x fields, offset of the first one).
    """
    if cls == 3:
        _, _, _, q = _tag(buf, q, end, e)         # class name
    t, nb, p, q = _tag(buf, q, end, e)
    if t != 5 or nb != 4:
        raise _Corrupt(f"field-name length at byte {p} malformed")
    flen = struct.unpack_from(e + "i", buf, p)[0]
    t, nb, p, q = _tag(buf, q, end, e)
    if flen <= 0 or nb % flen:
        raise _Corrupt(f"field names at byte {p} malformed")
    return count * (nb // flen), q


def _check_structure(path: Path) -> None:
    """Walk a MAT v5 file's element tree before scipy parses it.

    A corrupt uncompressed file can crash ``scipy.io.loadmat`` (a segmentation
    fault, found by the readers' fuzz test): every element's size must fit in
    its container and match its dimensions.  Compressed elements are inflated
    here (zlib checks their Adler-32 checksum) and checked the same way.
    """
    buf = path.read_bytes()
    if len(buf) < 128:
        raise ValueError(f"{path}: not a MATLAB file (only {len(buf)} bytes)")
    if not buf.startswith(b"MATLAB 5.0"):
        return  # v4 / v7.3 (HDF5): scipy refuses them with a clear error
    e = {b"IM": "<", b"MI": ">"}.get(buf[126:128])
    if e is None:
        raise ValueError(f"{path}: corrupt MATLAB header (endian indicator {buf[126:128]!r})")
    pos = 128
    try:
        while pos < len(buf):
            t, nb, p, nxt = _tag(buf, pos, len(buf), e)
            if t == _MI_COMPRESSED:
                try:
                    el = zlib.decompress(buf[p:p + nb])
                except zlib.error as exc:
                    raise _Corrupt(f"compressed element at byte {pos}: {exc}") from None
                t2, nb2, p2, _ = _tag(el, 0, len(el), e)
                if t2 == _MI_MATRIX and nb2:
                    _check_matrix(el, p2, p2 + nb2, e)
            elif t == _MI_MATRIX and nb:
                _check_matrix(buf, p, p + nb, e)
            pos = nxt
    except (_Corrupt, struct.error) as exc:
        raise ValueError(f"{path}: corrupt MATLAB file ({exc})") from None


def _load(path: Path) -> dict:
    import scipy.io

    _check_structure(path)
    try:
        m = scipy.io.loadmat(str(path), squeeze_me=True, struct_as_record=False)
    except Exception as e:  # scipy raises ValueError/OSError/TypeError/zlib errors
        reraise_interrupt(e)
        raise ValueError(f"{path}: not a readable MATLAB file ({type(e).__name__}: {e})") from None
    return {k: v for k, v in m.items() if not k.startswith("__")}


def _structs_with(m: dict, fields: tuple) -> list[tuple[str, object]]:
    out = []
    for k, v in m.items():
        names = getattr(v, "_fieldnames", None)
        if names is not None and all(f in names for f in fields):
            out.append((k, v))
    return out


def _arr(path, sname, s, fname, shape_tail=()):
    try:
        a = np.asarray(getattr(s, fname), dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: {sname}.{fname} is not numeric") from None
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        raise ValueError(f"{path}: {sname}.{fname} has shape {a.shape}, expected "
                         f"(n{', ' + str(shape_tail[0]) if shape_tail else ''})")
    return a


def _read_gnss(path: Path, issues: list, origin) -> tuple[Track | None, tuple | None]:
    m = _load(path)
    cands = _structs_with(m, ("t", "lat", "lon", "h", "vel"))
    if not cands:
        raise ValueError(f"{path}: no struct with fields t, lat, lon, h, vel")
    name, g = cands[0]
    t = _arr(path, name, g, "t")
    lat, lon, h = (_arr(path, name, g, k) for k in ("lat", "lon", "h"))
    vel = _arr(path, name, g, "vel", (3,))
    if not (lat.size == lon.size == h.size == vel.shape[0] == t.size):
        raise ValueError(f"{path}: {name} fields t, lat, lon, h, vel differ in length")
    good, iss = nan_rows("gnss", t, lat, lon, h, vel)
    issues += iss
    idx, iss = clean_time(t[good], "gnss")
    issues += iss
    sel = np.flatnonzero(good)[idx]
    if origin is None:
        origin = (lat[sel][0], lon[sel][0], h[sel][0])
    std = lambda k: (np.asarray(getattr(g, k), dtype=float)  # noqa: E731
                     if k in g._fieldnames else None)
    return Track(time=t[sel], lat=lat[sel], lon=lon[sel], h=h[sel], velocity_ned=vel[sel],
                 position_ned=geodetic_to_ned(lat[sel], lon[sel], h[sel], origin),
                 position_std=std("stdm"), velocity_std=std("stdv"), origin=tuple(origin)), origin


def _read_ref(path: Path, issues: list, origin=None) -> tuple[Reference, tuple]:
    m = _load(path)
    cands = _structs_with(m, ("t", "roll", "pitch", "yaw"))
    if not cands:
        raise ValueError(f"{path}: no struct with fields t, roll, pitch, yaw")
    name, r = cands[0]
    t = _arr(path, name, r, "t")
    roll, pitch, yaw = (_arr(path, name, r, k) for k in ("roll", "pitch", "yaw"))
    if not (roll.size == pitch.size == yaw.size == t.size):
        raise ValueError(f"{path}: {name} fields t, roll, pitch, yaw differ in length")
    idx, iss = clean_time(t, "reference")
    issues += iss
    t, roll, pitch, yaw = t[idx], roll[idx], pitch[idx], yaw[idx]
    fin = np.isfinite(roll) & np.isfinite(pitch) & np.isfinite(yaw)
    if not fin.all():
        issues.append(ReaderIssue("reference_gap", "reference",
                                  f"{int((~fin).sum())} reference sample(s) with NaN angles",
                                  "kept as NaN: not scored", int((~fin).sum())))
    track = None
    names = r._fieldnames
    if all(k in names for k in ("lat", "lon", "h")):
        lat, lon, h = (_arr(path, name, r, k)[idx] for k in ("lat", "lon", "h"))
        if origin is None:
            origin = (lat[0], lon[0], h[0])
        vel = _arr(path, name, r, "vel", (3,))[idx] if "vel" in names else None
        track = Track(time=t, lat=lat, lon=lon, h=h, velocity_ned=vel,
                      position_ned=geodetic_to_ned(lat, lon, h, origin), origin=origin)
    ref = Reference(source="truth", time=t, down=down_from_roll_pitch(roll, pitch),
                    quaternion=euler_to_quat(np.stack([roll, pitch, yaw], -1)), earth_frame="NED",
                    roll=roll, pitch=pitch, yaw=yaw, track=track)
    return ref, origin


def read_navego(path: str | Path, gnss: str | Path | None = "auto",
                ref: str | Path | None = "auto") -> Recording:
    """Read a NaveGo IMU ``.mat`` (and ``gnss.mat``/``ref.mat`` beside it).

    Parameters
    ----------
    path : str or Path
        The IMU file: one struct with fields ``t``, ``fb``, ``wb``.
    gnss, ref : path, ``'auto'`` or None
        ``'auto'`` reads ``gnss.mat`` / ``ref.mat`` from the same folder when
        present; None skips them.

    Returns
    -------
    Recording
        ``kind='navego'``, body FRD, reference ``truth`` when ``ref.mat`` is found.

    Raises
    ------
    ValueError
        Unreadable/truncated file, no IMU struct, inconsistent field lengths.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    issues: list[ReaderIssue] = []
    m = _load(path)
    cands = _structs_with(m, _IMU_FIELDS)
    if not cands:
        other = [k for k, v in m.items() if getattr(v, "_fieldnames", None) is not None]
        hint = ""
        if _structs_with(m, ("lat", "lon", "vel")) or _structs_with(m, ("roll", "pitch")):
            hint = " (this looks like a GNSS or reference file: pass the IMU file, e.g. imu1.mat)"
        raise ValueError(f"{path}: no IMU struct with fields t, fb, wb (structs found: "
                         f"{', '.join(other) or 'none'}){hint}")
    sname, s = cands[0]
    if len(cands) > 1:
        issues.append(ReaderIssue("ambiguous_struct", "file", f"{len(cands)} IMU structs "
                                  f"({', '.join(k for k, _ in cands)})", f"used '{sname}'", 0))
    t = _arr(path, sname, s, "t")
    fb = _arr(path, sname, s, "fb", (3,))
    wb = _arr(path, sname, s, "wb", (3,))
    if not (t.size == fb.shape[0] == wb.shape[0]):
        raise ValueError(f"{path}: {sname}.t, .fb, .wb differ in length "
                         f"({t.size}, {fb.shape[0]}, {wb.shape[0]})")
    sel, iss = clean_imu(path, t, wb, fb)
    issues += iss
    t0 = t[sel][0]
    time = t[sel] - t0
    rate = 1.0 / float(np.median(np.diff(time)))
    errors = {k: np.asarray(getattr(s, k), dtype=float) for k in _ERROR_FIELDS
              if k in s._fieldnames}

    folder = path.parent
    # the local NED origin is the first GNSS fix (what the aircraft has); the reference's
    # track is expressed about the same origin
    track, origin = None, None
    gnss_path = folder / "gnss.mat" if gnss == "auto" else (Path(gnss) if gnss else None)
    if gnss_path is not None:
        if gnss_path.is_file():
            track, origin = _read_gnss(gnss_path, issues, None)
            track = Track(**{**track.__dict__, "time": track.time - t0})
        elif gnss != "auto":
            raise ValueError(f"{gnss_path}: file not found")
        else:
            issues.append(ReaderIssue("missing_file", "gnss", f"no {gnss_path.name} beside "
                                      f"{path.name}", "no GNSS", 0))
    reference = None
    ref_path = folder / "ref.mat" if ref == "auto" else (Path(ref) if ref else None)
    if ref_path is not None:
        if ref_path.is_file():
            reference, _ = _read_ref(ref_path, issues, origin)
            reference = _shift(reference, t0)
        elif ref != "auto":
            raise ValueError(f"{ref_path}: file not found")
        else:
            issues.append(ReaderIssue("missing_file", "reference", f"no {ref_path.name} beside "
                                      f"{path.name}", "no reference: nothing can be scored", 0))
    return Recording(
        name=path.stem, kind="navego", path=str(path), time=time, gyro=wb[sel], accel=fb[sel],
        rate_hz=rate, sensor_frame="NaveGo body FRD (x forward, y right, z down)", frd=True,
        gnss=track, reference=reference, issues=tuple(issues),
        metadata={"struct": sname, "time_origin_s": float(t0), "sensor_errors": errors})


def _shift(ref: Reference, t0: float) -> Reference:
    if t0 == 0.0:
        return ref
    kw = dict(ref.__dict__)
    kw["time"] = ref.time - t0
    if ref.track is not None:
        kw["track"] = Track(**{**ref.track.__dict__, "time": ref.track.time - t0})
    return Reference(**kw)
