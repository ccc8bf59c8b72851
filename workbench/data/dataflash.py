"""ArduPilot DataFlash (``.bin``) records decoded with numpy from the log's own ``FMT`` records.

A binary DataFlash log is a sequence of records ``A3 95 <type> <payload>``.  The
payload layout of every type is declared in the log itself by ``FMT`` records
(type 128: ``Type`` B, ``Length`` B, ``Name`` char[4], ``Format`` char[16],
``Columns`` char[64], 89 bytes in all), so no message list is hard-coded here:
logs of Copter 3.3 (``TimeMS``, ``IMU``/``IMU2``/``IMU3``, ``EKF1``) decode the
same way as ArduPlane 4.6 (``TimeUS``, ``IMU`` with an instance field ``I``).

The record walk is one pass in Python (each record's length comes from its
``FMT``); each message type is then decoded in one vectorised step by viewing
its concatenated payloads as a numpy structured array.  The format characters
and their scale factors are those of ArduPilot's ``AP_Logger/LogStructure.h``
(and of ``pymavlink.DFReader.FORMAT_TO_STRUCT``, which the tests compare them
with): ``c``/``C``/``e``/``E`` are hundredths, ``L`` is 1e-7 deg.

Faults are reported, never hidden: bytes that are not a record (garbage, a
record of a type no ``FMT`` declared) are skipped up to the next ``A3 95`` and
counted; an ``FMT`` that cannot be right (unknown format character, length not
matching the format, columns not matching the format) is refused and its records
skipped; a record cut by the end of the file is a ``truncated`` issue.  Every
array allocated is bounded by the file size.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench.data.recording import ReaderIssue

__all__ = ["FORMAT_CHARS", "MessageFormat", "DataFlash", "parse_dataflash", "read_dataflash",
           "is_dataflash", "is_text_dataflash", "HEAD", "FMT_TYPE", "FMT_LENGTH"]

#: Record header bytes.
HEAD = b"\xa3\x95"
#: Type id and record length of ``FMT``.
FMT_TYPE, FMT_LENGTH = 0x80, 89
#: Format character -> (numpy dtype, divisor or None).  ``n``/``N``/``Z`` are
#: NUL-padded strings, ``a`` is int16[32], ``g`` a half float.
FORMAT_CHARS = {
    "a": ("<i2", None, 32), "b": ("<i1", None, 1), "B": ("<u1", None, 1),
    "g": ("<f2", None, 1), "h": ("<i2", None, 1), "H": ("<u2", None, 1),
    "i": ("<i4", None, 1), "I": ("<u4", None, 1), "f": ("<f4", None, 1),
    "d": ("<f8", None, 1), "n": ("S4", None, 1), "N": ("S16", None, 1),
    "Z": ("S64", None, 1), "c": ("<i2", 100.0, 1), "C": ("<u2", 100.0, 1),
    "e": ("<i4", 100.0, 1), "E": ("<u4", 100.0, 1), "L": ("<i4", 1e7, 1),
    "M": ("<u1", None, 1), "q": ("<i8", None, 1), "Q": ("<u8", None, 1),
}
_FMT_DTYPE = np.dtype([("Type", "u1"), ("Length", "u1"), ("Name", "S4"), ("Format", "S16"),
                       ("Columns", "S64")])


@dataclass(frozen=True)
class MessageFormat:
    """One message type as declared by an ``FMT`` record.

    Attributes
    ----------
    type : int
        Record type id (0-255).
    name : str
        Message name (``IMU``, ``XKF1``, ...).
    length : int
        Record length in bytes, header included.
    format : str
        Format characters, one per column (see :data:`FORMAT_CHARS`).
    columns : tuple of str
        Column names.
    """

    type: int
    name: str
    length: int
    format: str
    columns: tuple

    @property
    def dtype(self) -> np.dtype:
        """Packed little-endian structured dtype of the payload."""
        return np.dtype([(c, FORMAT_CHARS[f][0], (FORMAT_CHARS[f][2],))
                         if FORMAT_CHARS[f][2] > 1 else (c, FORMAT_CHARS[f][0])
                         for c, f in zip(self.columns, self.format, strict=True)])


def _decode_fmt(body: bytes) -> tuple[MessageFormat | None, str]:
    """An ``FMT`` payload -> (format, '') or (None, why it is refused)."""
    r = np.frombuffer(body, dtype=_FMT_DTYPE, count=1)[0]
    try:
        name = r["Name"].rstrip(b"\0").decode("ascii")
        fmt = r["Format"].rstrip(b"\0").decode("ascii")
        cols = tuple(c.strip() for c in r["Columns"].rstrip(b"\0").decode("ascii").split(","))
    except UnicodeDecodeError:
        return None, f"type {int(r['Type'])}: non-ASCII name, format or columns"
    t, length = int(r["Type"]), int(r["Length"])
    label = f"{name or '?'} (type {t})"
    if not name or not name.isprintable() or " " in name:
        return None, f"type {t}: bad name {name!r}"
    bad = sorted(set(fmt) - set(FORMAT_CHARS))
    if not fmt or bad:
        return None, f"{label}: unknown format character(s) {''.join(bad)!r}" if bad else \
            f"{label}: empty format"
    if fmt and len(cols) != len(fmt) or len(set(cols)) != len(cols) or not all(cols):
        return None, f"{label}: {len(cols)} column name(s) for {len(fmt)} format characters " \
                     f"(or empty/duplicate names)"
    mf = MessageFormat(t, name, length, fmt, cols)
    if 3 + mf.dtype.itemsize != length:
        return None, f"{label}: length {length} but format {fmt!r} needs {3 + mf.dtype.itemsize}"
    return mf, ""


@dataclass(eq=False)
class DataFlash:
    """A parsed DataFlash log: formats, record offsets and what was wrong.

    Attributes
    ----------
    path : str
        File read.
    size : int
        File size (bytes).
    formats : dict
        Message name -> :class:`MessageFormat`.
    offsets : dict
        Message name -> ndarray of int64, byte offset of each record.
    issues : list of ReaderIssue
        Skipped bytes, refused ``FMT`` records, truncation.
    """

    path: str
    data: bytes
    formats: dict
    offsets: dict
    issues: list = field(default_factory=list)
    _cache: dict = field(default_factory=dict)

    @property
    def size(self) -> int:
        return len(self.data)

    def __contains__(self, name: str) -> bool:
        return name in self.offsets and self.offsets[name].size > 0

    def count(self, name: str) -> int:
        """Number of records of ``name`` (0 if absent)."""
        return int(self.offsets[name].size) if name in self.offsets else 0

    def columns(self, name: str) -> tuple:
        """Column names of ``name`` (empty if absent)."""
        return self.formats[name].columns if name in self.formats else ()

    def read(self, name: str) -> dict:
        """Every column of ``name`` as an array, scaled (``c``, ``e``, ``L``, ...), strings decoded.

        Numeric columns are float64 (integers are exact below 2^53), string
        columns object arrays of str.  Empty dict if the message is absent.
        """
        if name in self._cache:
            return self._cache[name]
        if name not in self:
            return {}
        mf = self.formats[name]
        plen = mf.length - 3
        raw = b"".join(self.data[o + 3:o + 3 + plen] for o in self.offsets[name].tolist())
        rec = np.frombuffer(raw, dtype=mf.dtype)
        out = {}
        for col, ch in zip(mf.columns, mf.format, strict=True):
            v = rec[col]
            if ch in "nNZ":
                out[col] = np.array([s.rstrip(b"\0").decode("ascii", "replace") for s in v],
                                    dtype=object)
                continue
            with np.errstate(invalid="ignore", over="ignore"):
                v = v.astype(float)
            div = FORMAT_CHARS[ch][1]
            out[col] = v / div if div else v
        self._cache[name] = out
        return out


def _skip(data: bytes, ofs: int) -> int:
    """Offset of the next record header after ``ofs`` (``len(data)`` if none)."""
    nxt = data.find(HEAD, ofs + 1)
    return len(data) if nxt < 0 else nxt


def _walk(data: bytes) -> tuple[dict, dict, dict, list]:
    """One pass over the records: ``(formats by type, offsets by (type, version), stats, bad)``."""
    lengths = {FMT_TYPE: FMT_LENGTH}
    formats: dict[int, list[MessageFormat]] = {}
    offsets: dict[tuple, list] = {}
    stats = {"garbage": 0, "unknown": Counter(), "truncated": None}
    bad: list[str] = []
    size, ofs = len(data), 0
    while ofs + 3 <= size:
        if data[ofs] != 0xA3 or data[ofs + 1] != 0x95:
            nxt = _skip(data, ofs)
            stats["garbage"] += nxt - ofs
            ofs = nxt
            continue
        t = data[ofs + 2]
        length = lengths.get(t)
        if length is None:
            stats["unknown"][t] += 1
            nxt = _skip(data, ofs)
            stats["garbage"] += nxt - ofs
            ofs = nxt
            continue
        if ofs + length > size:
            stats["truncated"] = (ofs, size - ofs, t)
            break
        if t == FMT_TYPE:
            mf, why = _decode_fmt(data[ofs + 3:ofs + FMT_LENGTH])
            if mf is None or (mf.type == FMT_TYPE and mf.length != FMT_LENGTH):
                bad.append(why or "FMT redefines FMT itself with another length")
            elif mf.type != FMT_TYPE:
                versions = formats.setdefault(mf.type, [])
                if not versions or versions[-1] != mf:
                    versions.append(mf)
                lengths[mf.type] = mf.length
        offsets.setdefault((t, len(formats.get(t, ())) - 1), []).append(ofs)
        ofs += length
    if 0 < size - ofs < 3 and stats["truncated"] is None:
        stats["truncated"] = (ofs, size - ofs, None)
    return formats, offsets, stats, bad


def _issues(stats: dict, bad: list, formats: dict, size: int) -> list[ReaderIssue]:
    issues = []
    if bad:
        issues.append(ReaderIssue(
            "bad_fmt", "file", f"{len(bad)} FMT record(s) refused: " + "; ".join(bad[:4]) +
            ("; ..." if len(bad) > 4 else ""),
            "their message types are not decoded (records skipped)", len(bad)))
    if stats["garbage"]:
        unk = stats["unknown"]
        said = ""
        if unk:
            said = f"; {sum(unk.values())} record header(s) of undeclared type(s) " + \
                ", ".join(str(k) for k, _ in unk.most_common(5))
        issues.append(ReaderIssue(
            "corrupt", "file", f"{stats['garbage']} of {size} bytes are not records of a "
            f"declared type{said}", "skipped to the next record header", stats["garbage"]))
    if stats["truncated"] is not None:
        ofs, left, t = stats["truncated"]
        what = "" if t is None else f" (a record of type {t})"
        issues.append(ReaderIssue(
            "truncated", "file", f"the file ends inside a record: the last {left} of {size} "
            f"bytes{what} are incomplete (log cut at power-off or download?)",
            "read the complete records before the cut", 0))
    return issues


def parse_dataflash(data: bytes, path: str = "<bytes>") -> DataFlash:
    """Index the records of a binary DataFlash log held in memory.

    Parameters
    ----------
    data : bytes
        The whole file.
    path : str
        Name used in messages.

    Returns
    -------
    DataFlash
        Formats by message name, record offsets and the issues found.  A type
        redefined with another layout keeps the layout with the most records;
        the others are reported as dropped.

    Raises
    ------
    ValueError
        If the data does not start with a DataFlash record header.
    """
    if not is_dataflash(data[:3]):
        raise ValueError(f"{path}: not a binary DataFlash log (no 'A3 95' record header with an "
                         f"FMT record at the start)")
    formats, offsets, stats, bad = _walk(data)
    issues = _issues(stats, bad, formats, len(data))
    by_name: dict[str, MessageFormat] = {}
    offs_by_name: dict[str, np.ndarray] = {}
    for t, versions in formats.items():
        counts = [len(offsets.get((t, v), ())) for v in range(len(versions))]
        v = int(np.argmax(counts))
        mf = versions[v]
        if len(versions) > 1 and sum(counts) > counts[v]:
            issues.append(ReaderIssue(
                "fmt_redefined", "file", f"message type {t} declared with {len(versions)} "
                f"different layouts ({', '.join(m.name for m in versions)})",
                f"kept the {counts[v]} record(s) of layout {mf.name} {mf.format!r}, dropped "
                f"{sum(counts) - counts[v]}", sum(counts) - counts[v]))
        if mf.name in by_name and counts[v] <= offs_by_name[mf.name].size:
            continue        # two type ids with one name: keep the one with more records
        by_name[mf.name] = mf
        offs_by_name[mf.name] = np.asarray(offsets.get((t, v), ()), dtype=np.int64)
    return DataFlash(path=path, data=data, formats=by_name, offsets=offs_by_name, issues=issues)


def is_dataflash(head: bytes) -> bool:
    """True if ``head`` starts with the header of a binary DataFlash ``FMT`` record."""
    return head[:3] == HEAD + bytes([FMT_TYPE])


def is_text_dataflash(head: bytes) -> bool:
    """True if ``head`` looks like the text (``.log``) DataFlash format (``FMT, ...`` lines)."""
    return head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"FMT,")


def read_dataflash(path: str | Path, max_bytes: int = 2 ** 31) -> DataFlash:
    """Read and index a binary DataFlash file (see :func:`parse_dataflash`).

    A text (``.log``) file is converted by :func:`text_to_binary` first (a
    ``converted_format`` issue says so).  Raises ``ValueError`` for a missing,
    unreadable, empty or oversized file.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise ValueError(f"{path}: {size} bytes is more than the {max_bytes} this reader "
                             f"accepts")
        data = path.read_bytes()
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e})") from None
    if not data:
        raise ValueError(f"{path}: empty file")
    if is_text_dataflash(data[:64]):
        df = parse_dataflash(text_to_binary(path), str(path))
        df.issues.insert(0, ReaderIssue(
            "converted_format", "file", "text DataFlash log", "converted to binary records "
            "with pymavlink's DFReader_text (as 'mavlogdump.py -o out.bin' does)", 0))
        return df
    return parse_dataflash(data, str(path))


def text_to_binary(path: str | Path) -> bytes:
    """The binary records of a text DataFlash log, through ``pymavlink.DFReader.DFReader_text``.

    Each message (``FMT`` included) is re-packed by pymavlink's ``get_msgbuf``;
    messages it cannot pack are dropped.  Raises ``ValueError`` if pymavlink is
    missing or cannot parse the file.
    """
    import contextlib
    import io

    from workbench.core.processes import reraise_interrupt

    hint = (f"convert it to binary with pymavlink, 'mavlogdump.py -o {Path(path).stem}.bin "
            f"{Path(path).name}', and read the .bin")
    try:
        from pymavlink import DFReader
    except ImportError:
        raise ValueError(f"{path}: a text DataFlash log needs pymavlink to be read (pip install "
                         f"'workbench[data]'), or {hint}") from None
    out = []
    chatter = io.StringIO()
    try:
        with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
            r = DFReader.DFReader_text(str(path))
            while (m := r.recv_msg()) is not None:
                b = m.get_msgbuf()
                if b:
                    out.append(b)
    except Exception as e:  # pymavlink raises many types on malformed text
        reraise_interrupt(e)
        raise ValueError(f"{path}: unreadable text DataFlash log ({type(e).__name__}: {e}); "
                         f"{hint}") from None
    data = b"".join(out)
    if not is_dataflash(data[:3]):
        raise ValueError(f"{path}: no FMT records in the text DataFlash log; {hint}")
    return data
