"""The fuzzer's readers: one :class:`ReaderSpec` entry per recording format.

An entry says how to make a *small* intact file from a shared recording (in a
temporary folder, never in the repository), where its records, length and count
fields and numeric fields are (so mutations can be structured), and optionally
format-aware ("semantic") mutations.  Adding a reader is one entry in
:data:`READERS`; the structure functions may return empty lists, and the
generic byte mutations (bit flips, byte runs, truncation) still apply.  The
DataFlash entry, for example, is
``ReaderSpec("ardupilot", ".bin", make_ardupilot, dataflash_layout)``:
``make_ardupilot`` writes the formats, parameters and main messages of
``ardupilot/sample.bin`` up to forty samples of each IMU, and ``dataflash_layout`` lists the
messages (header ``A3 95 type``, lengths from the ``FMT`` messages) as records.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: Samples kept in each small file (reads stay at a few milliseconds).
N_SMALL = 300


@dataclass(frozen=True)
class Layout:
    """Byte structure of an intact file.

    records : list of (start, end)
        Record byte spans, in file order (truncation at every boundary,
        duplication and reordering act on them).
    lengths : list of (offset, struct format)
        Length fields (set to 0, the maximum and "negative").
    counts : list of (offset, struct format)
        Count fields (array sizes, dimensions), mutated like lengths.
    numbers : list of (offset, struct format)
        Binary floating-point fields (set to NaN, inf, -inf, 1e308).
    """

    records: list = field(default_factory=list)
    lengths: list = field(default_factory=list)
    counts: list = field(default_factory=list)
    numbers: list = field(default_factory=list)


@dataclass(frozen=True)
class ReaderSpec:
    """One reader under fuzz.

    kind : str
        ``read_recording(path, kind=kind)``.
    suffix : str
        File name suffix of the small file.
    make : callable(data_dir, out_dir) -> Path
        Writes the small intact file (and any companion files) into ``out_dir``.
    layout : callable(bytes) -> Layout
        Structure of the intact file's bytes.
    semantic : dict name -> callable(src: Path, dst: Path, rng) -> None
        Format-aware mutations writing a damaged copy of ``src`` to ``dst``.
    """

    kind: str
    suffix: str
    make: Callable[[Path, Path], Path]
    layout: Callable[[bytes], Layout] = lambda data: Layout()
    semantic: dict = field(default_factory=dict)


# ------------------------------------------------------------------ ULog
_ULOG_KEEP = ("sensor_combined", "vehicle_attitude")
_ULOG_BASIC = {"int8_t": "b", "uint8_t": "B", "bool": "?", "char": "c", "int16_t": "h",
               "uint16_t": "H", "int32_t": "i", "uint32_t": "I", "float": "f", "int64_t": "q",
               "uint64_t": "Q", "double": "d"}


def _ulog_messages(data: bytes):
    pos = 16
    while pos + 3 <= len(data):
        size, typ = struct.unpack_from("<HB", data, pos)
        yield pos, pos + 3 + size, chr(typ)
        pos += 3 + size


def make_ulog(data_dir: Path, out: Path) -> Path:
    """Header, formats and info, the subscriptions of ``_ULOG_KEEP``, their first samples."""
    data = (data_dir / "px4" / "sample.ulg").read_bytes()
    parts, ids, n_imu = [data[:16]], set(), 0
    for a, b, t in _ulog_messages(data):
        if t in "FI":
            parts.append(data[a:b])
        elif t == "A" and data[a + 6:b].decode() in _ULOG_KEEP:
            ids.add(struct.unpack_from("<H", data, a + 4)[0])
            parts.append(data[a:b])
        elif t == "D" and struct.unpack_from("<H", data, a + 3)[0] in ids:
            parts.append(data[a:b])
            n_imu += b - a == 77          # sensor_combined messages are 74 + 3 bytes
            if n_imu >= N_SMALL:
                break
    p = out / "small.ulg"
    p.write_bytes(b"".join(parts))
    return p


def _ulog_format_offsets(fmt: str) -> list[tuple[int, str]] | None:
    """(offset, struct code) of float/double fields of a flat format, None if nested."""
    out, off = [], 0
    for item in (x for x in fmt.split(";") if x):
        typ, _ = item.split(" ")
        n = 1
        if "[" in typ:
            typ, rest = typ.split("[")
            n = int(rest[:-1])
        if typ not in _ULOG_BASIC:
            return None
        code = _ULOG_BASIC[typ]
        for k in range(n):
            if code in "fd":
                out.append((off + k * struct.calcsize(code), "<" + code))
        off += n * struct.calcsize(code)
    return out


def ulog_layout(data: bytes) -> Layout:
    fmts, subs = {}, {}
    rec, lengths, counts, numbers = [], [], [], []
    for a, b, t in _ulog_messages(data):
        rec.append((a, b))
        lengths.append((a, "<H"))
        if t == "F":
            name, body = data[a + 3:b].decode().split(":", 1)
            fmts[name] = _ulog_format_offsets(body)
            pos = data.find(b"[", a + 3, b)
            while pos != -1:                          # array sizes are count fields (text)
                counts.append((pos + 1, "text"))
                pos = data.find(b"[", pos + 1, b)
        elif t == "A":
            subs[struct.unpack_from("<H", data, a + 4)[0]] = data[a + 6:b].decode()
        elif t == "D":
            offs = fmts.get(subs.get(struct.unpack_from("<H", data, a + 3)[0]))
            if offs:
                numbers += [(a + 5 + o, c) for o, c in offs if a + 5 + o + 4 <= b]
    return Layout(rec, lengths, counts, numbers)


# ------------------------------------------------------------------ BROAD HDF5
def make_broad(data_dir: Path, out: Path) -> Path:
    import h5py

    src = data_dir / "broad" / "02_undisturbed_slow_rotation_B.hdf5"
    p = out / "small.hdf5"
    with h5py.File(src, "r") as fi, h5py.File(p, "w") as fo:
        for k, v in fi.attrs.items():
            fo.attrs[k] = v
        for k, ds in fi.items():
            a = ds[()]
            fo.create_dataset(k, data=a[:N_SMALL] if np.ndim(a) and len(a) > N_SMALL else a)
    return p


def _h5_copy(src: Path, dst: Path, edit) -> None:
    """Copy ``src`` to ``dst`` with ``edit(datasets: dict, attrs: dict)`` applied."""
    import h5py

    with h5py.File(src, "r") as fi:
        ds = {k: v[()] for k, v in fi.items()}
        attrs = dict(fi.attrs)
    edit(ds, attrs)
    with h5py.File(dst, "w") as fo:
        for k, v in attrs.items():
            fo.attrs[k] = v
        for k, v in ds.items():
            fo.create_dataset(k, data=v)


_H5_NUMERIC = ("imu_gyr", "imu_acc", "opt_quat")
_BAD_VALUES = (np.nan, np.inf, -np.inf, 1e308, -1e308)


def _pick(rng, seq):
    return seq[int(rng.integers(len(seq)))]


def h5_wrong_dtype(src, dst, rng):
    def edit(ds, attrs):
        k = _pick(rng, (*_H5_NUMERIC, "movement"))
        v = ds[k]
        choice = int(rng.integers(5))
        if choice == 0:
            ds[k] = np.array([b"x" * 8] * len(v))                     # strings
        elif choice == 1:
            ds[k] = v.astype(np.complex128) * 1j                      # complex
        elif choice == 2:
            ds[k] = np.asarray(v, dtype=np.int8)                       # integer, clipped
        elif choice == 3:
            ds[k] = np.zeros((len(v),), dtype=[("a", "f8"), ("b", "i4")])   # compound
        else:
            ds[k] = np.asarray(v, dtype=np.float16)                    # low precision
    _h5_copy(src, dst, edit)


def h5_bad_numbers(src, dst, rng):
    def edit(ds, attrs):
        k = _pick(rng, _H5_NUMERIC)
        v = np.array(ds[k], dtype=float)
        idx = rng.integers(0, v.size, int(rng.integers(1, 20)))
        v.flat[idx] = _pick(rng, _BAD_VALUES)
        ds[k] = v
    _h5_copy(src, dst, edit)


def h5_bad_counts(src, dst, rng):
    """Row counts 0, 1, mismatched, duplicated or reordered rows."""
    def edit(ds, attrs):
        k = _pick(rng, (*_H5_NUMERIC, "movement"))
        v = ds[k]
        choice = int(rng.integers(5))
        if choice == 0:
            ds[k] = v[:int(rng.integers(0, 3))]
        elif choice == 1:
            ds[k] = v[:int(rng.integers(3, len(v)))]
        elif choice == 2:
            i = int(rng.integers(len(v)))
            ds[k] = np.concatenate([v[:i + 1], v[i:]])
        elif choice == 3:
            ds[k] = v[rng.permutation(len(v))]
        else:
            ds[k] = v.reshape(-1) if v.ndim > 1 else v[:, None].repeat(2, 1)
    _h5_copy(src, dst, edit)


def h5_bad_attrs(src, dst, rng):
    def edit(ds, attrs):
        attrs["sampling_rate"] = _pick(rng, (0.0, -1.0, np.nan, np.inf, 1e308, 1e-308,
                                             np.float64(2**63), "fast", np.zeros(3),
                                             np.int64(-2**63)))
        if rng.random() < 0.3:
            del ds[_pick(rng, tuple(ds))]
    _h5_copy(src, dst, edit)


# ------------------------------------------------------------------ NaveGo MAT
def make_navego(data_dir: Path, out: Path) -> Path:
    import scipy.io

    m = scipy.io.loadmat(data_dir / "navego" / "imu1.mat", squeeze_me=True,
                         struct_as_record=False)
    s = m["imu1"]
    imu = {}
    for f in s._fieldnames:
        v = getattr(s, f)
        imu[f] = v[:N_SMALL] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] > 1000 else v
    d = out / "navego"
    d.mkdir(exist_ok=True)
    p = d / "imu1.mat"
    scipy.io.savemat(p, {"imu1": imu})
    return p


def _mat_elements(data: bytes, pos: int, end: int, out: list, depth: int = 0) -> None:
    """Walk MAT v5 data elements: (tag offset, end, type) into ``out``; recurse into matrices."""
    while pos + 8 <= end:
        typ, nbytes = struct.unpack_from("<II", data, pos)
        if typ >> 16:                          # small data element: packed in the tag
            out.append((pos, pos + 8, typ & 0xFFFF, True))
            pos += 8
            continue
        stop = pos + 8 + nbytes + (-nbytes % 8)
        out.append((pos, min(stop, end), typ, False))
        if typ == 14 and depth < 8:            # miMATRIX: flags, dims, name, data...
            _mat_elements(data, pos + 8, min(pos + 8 + nbytes, end), out, depth + 1)
        pos = stop


def mat_layout(data: bytes) -> Layout:
    els: list = []
    _mat_elements(data, 128, len(data), els)
    records = [(a, b) for a, b, _, _ in els]
    lengths = [(a + 4, "<I") for a, _, _, small in els if not small]
    counts, numbers = [], []
    for a, b, typ, small in els:
        if typ == 5 and not small:             # miINT32: the dimensions array of a matrix
            counts += [(o, "<i") for o in range(a + 8, b - 3, 4)][:4]
        if typ == 9 and not small:             # miDOUBLE values
            numbers += [(o, "<d") for o in range(a + 8, b - 7, 8)]
    return Layout(records, lengths, counts, numbers)


def _mat_edit(src: Path, dst: Path, edit) -> None:
    import scipy.io

    m = scipy.io.loadmat(src, squeeze_me=True, struct_as_record=False)
    s = m["imu1"]
    imu = {f: getattr(s, f) for f in s._fieldnames}
    edit(imu)
    scipy.io.savemat(dst, {"imu1": imu})


def mat_fields(src, dst, rng):
    """Missing or extra struct fields."""
    def edit(imu):
        if rng.random() < 0.5:
            del imu[_pick(rng, ("t", "fb", "wb", "t", "fb", "wb", "arw", "freq"))]
        else:
            imu[_pick(rng, ("extra", "t2", "fb_", "wb2"))] = rng.standard_normal(
                (int(rng.integers(0, 5)), 3))
        if rng.random() < 0.2:
            imu["nested"] = {"t": imu.get("t", 0.0), "wb": 1}
    _mat_edit(src, dst, edit)


def mat_wrong_types(src, dst, rng):
    def edit(imu):
        k = _pick(rng, ("t", "fb", "wb"))
        v = np.asarray(imu[k])
        imu[k] = _pick(rng, ("text", v.astype(np.complex128) * 1j, v.astype(np.int8),
                             v.T, v[:, None] if v.ndim == 1 else v[:, :2], {"a": 1},
                             np.zeros((0, 3)), v.reshape(-1)[:7]))
    _mat_edit(src, dst, edit)


def mat_bad_numbers(src, dst, rng):
    def edit(imu):
        k = _pick(rng, ("t", "fb", "wb"))
        v = np.array(imu[k], dtype=float)
        kind = int(rng.integers(3))
        if kind == 0:
            v.flat[rng.integers(0, v.size, int(rng.integers(1, 20)))] = _pick(rng, _BAD_VALUES)
        elif kind == 1 and k == "t":               # duplicated / reordered time stamps
            i = int(rng.integers(1, v.size))
            v[i] = v[i - 1] if rng.random() < 0.5 else v[int(rng.integers(v.size))]
        else:
            v = v[rng.permutation(v.shape[0])]
        imu[k] = v
    _mat_edit(src, dst, edit)


# ------------------------------------------------------------------ CSV
def make_csv(data_dir: Path, out: Path) -> Path:
    import scipy.io

    m = scipy.io.loadmat(data_dir / "navego" / "imu1.mat", squeeze_me=True,
                         struct_as_record=False)
    s = m["imu1"]
    t, fb, wb = s.t[:N_SMALL], s.fb[:N_SMALL], s.wb[:N_SMALL]
    lines = ["# sensor_frame: FRD", "time_s,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,"
             "accel_x_m_s2,accel_y_m_s2,accel_z_m_s2"]
    lines += [",".join(f"{x:.9g}" for x in (t[i], *wb[i], *fb[i])) for i in range(t.size)]
    p = out / "small.csv"
    p.write_text("\n".join(lines) + "\n")
    return p


def csv_layout(data: bytes) -> Layout:
    ends = [i + 1 for i, c in enumerate(data) if c == 10]
    starts = [0, *ends[:-1]]
    return Layout(records=list(zip(starts, ends, strict=True)))


def csv_bad_fields(src, dst, rng):
    lines = src.read_text().split("\n")
    for _ in range(int(rng.integers(1, 10))):
        i = int(rng.integers(2, len(lines) - 1))
        cells = lines[i].split(",")
        j = int(rng.integers(len(cells)))
        cells[j] = _pick(rng, ("nan", "inf", "-inf", "1e308", "-1e308", "", "x", "1e999",
                               "0x10", "1,2"))
        lines[i] = ",".join(cells)
    dst.write_text("\n".join(lines))


def csv_bad_header(src, dst, rng):
    lines = src.read_text().split("\n")
    cols = lines[1].split(",")
    choice = int(rng.integers(4))
    if choice == 0:
        del cols[int(rng.integers(len(cols)))]
    elif choice == 1:
        cols.append(_pick(rng, ("time_s", "gyro_x_rad_s", "score", "extra")))
    elif choice == 2:
        cols[int(rng.integers(len(cols)))] = _pick(rng, ("time_ms", "gyro_x_deg_s", "???"))
    else:
        lines.insert(2, lines[1])
    lines[1] = ",".join(cols)
    dst.write_text("\n".join(lines))


# ------------------------------------------------------------------ ArduPilot DataFlash
_DF_FMT, _DF_FMT_LEN = 0x80, 89
_DF_CODES = {"a": ("h", 32), "b": ("b", 1), "B": ("B", 1), "g": ("e", 1), "h": ("h", 1),
             "H": ("H", 1), "i": ("i", 1), "I": ("I", 1), "f": ("f", 1), "d": ("d", 1),
             "n": ("4s", 1), "N": ("16s", 1), "Z": ("64s", 1), "c": ("h", 1), "C": ("H", 1),
             "e": ("i", 1), "E": ("I", 1), "L": ("i", 1), "M": ("B", 1), "q": ("q", 1),
             "Q": ("Q", 1)}


def _df_messages(data: bytes):
    """(start, end, type, fmt-or-None) of each record of an intact DataFlash log."""
    lengths, formats, pos = {_DF_FMT: _DF_FMT_LEN}, {}, 0
    while pos + 3 <= len(data) and data[pos:pos + 2] == b"\xa3\x95":
        typ = data[pos + 2]
        if typ not in lengths:
            break
        end = pos + lengths[typ]
        if typ == _DF_FMT:
            t, n = data[pos + 3], data[pos + 4]
            lengths[t] = n
            formats[t] = data[pos + 9:pos + 25].rstrip(b"\0").decode("ascii", "replace")
        yield pos, end, typ, formats.get(typ)
        pos = end


#: Message types the small DataFlash file keeps (IMU, references, GNSS, phases, vibration).
_DF_KEEP = (b"IMU", b"XKF1", b"XKQ", b"ATT", b"GPS", b"GPA", b"VIBE", b"ARM", b"EV", b"STAT",
            b"ORGN")
#: Parameters it keeps (IMU choice and board trim).
_DF_PARAMS = (b"EK3_", b"EK2_", b"AHRS_TRIM")
#: IMU samples per instance in the small file (its records are few enough that the
#: fuzzer truncates it at every one of them).
_DF_IMU = 40


def make_ardupilot(data_dir: Path, out: Path) -> Path:
    """The ``FMT`` records, parameters and messages of :data:`_DF_KEEP` of the shared log
    from its start until :data:`_DF_IMU` samples of each of its three IMUs."""
    data = (data_dir / "ardupilot" / "sample.bin").read_bytes()
    names, fmts, body, n_imu = {}, {}, [], 0
    for a, b, typ, _ in _df_messages(data):
        if typ == _DF_FMT:
            names[data[a + 3]] = data[a + 5:a + 9].rstrip(b"\0")
            fmts[data[a + 3]] = data[a:b]
            continue
        name = names.get(typ)
        if name == b"PARM":
            # PARM: TimeUS Q, then Name N (16 bytes)
            if not data[a + 11:a + 27].startswith(_DF_PARAMS):
                continue
        elif name not in _DF_KEEP:
            continue
        n_imu += name == b"IMU"
        if n_imu > 3 * _DF_IMU:
            break
        body.append((typ, data[a:b]))
    used = {t for t, _ in body}
    head = [fmts[_DF_FMT]] + [f for t, f in fmts.items() if t in used and t != _DF_FMT]
    p = out / "small.bin"
    p.write_bytes(b"".join(head + [m for _, m in body]))
    return p


def dataflash_layout(data: bytes) -> Layout:
    """Records (every one; truncation takes an even sample of their boundaries), the
    ``FMT`` length bytes, the ``FMT`` type ids (DataFlash has no array counts: a type id
    is the field that says how many bytes the records after it take) and float fields."""
    records, lengths, counts, numbers = [], [], [], []
    for a, b, typ, fmt in _df_messages(data):
        records.append((a, b))
        if typ == _DF_FMT:
            lengths.append((a + 4, "<B"))
            counts.append((a + 3, "<B"))
        elif fmt:
            off = a + 3
            for ch in fmt:
                code, n = _DF_CODES.get(ch, (None, 0))
                if code is None:
                    break
                if code in "fd":
                    numbers.append((off, "<" + code))
                off += struct.calcsize("<" + code) * n
    return Layout(records=records, lengths=lengths, counts=counts, numbers=numbers[::7])


READERS: dict[str, ReaderSpec] = {
    "ardupilot": ReaderSpec("ardupilot", ".bin", make_ardupilot, dataflash_layout),
    "ulog": ReaderSpec("ulog", ".ulg", make_ulog, ulog_layout),
    "broad": ReaderSpec("broad", ".hdf5", make_broad, semantic={
        "wrong_dtype": h5_wrong_dtype, "bad_numbers": h5_bad_numbers,
        "bad_counts": h5_bad_counts, "bad_attrs": h5_bad_attrs}),
    "navego": ReaderSpec("navego", ".mat", make_navego, mat_layout, semantic={
        "fields": mat_fields, "wrong_types": mat_wrong_types, "bad_numbers": mat_bad_numbers}),
    "csv": ReaderSpec("csv", ".csv", make_csv, csv_layout, semantic={
        "bad_fields": csv_bad_fields, "bad_header": csv_bad_header}),
}
