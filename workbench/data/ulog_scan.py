"""Pre-scan of a ULog file's message chain: what pyulog may be trusted with.

pyulog reads every message header ``(uint16 size, uint8 type)`` and believes it:
after a damaged header it resynchronises byte by byte, and payload bytes that
happen to look like a data message become samples (garbage time stamps and
values).  This adapter walks the chain itself before pyulog sees the file and
accepts a message only if

* its type is one of the ULog message types (definitions section: ``B F I M P Q``;
  data section additionally ``A R D L C S O``);
* it fits inside the file (a length running past the end of the file is a cut);
* a format (``F``) parses, names only known field types or formats defined
  before it (no cycle), with array sizes >= 1, and flattens to at most 65535
  bytes -- the largest payload a message can carry (``uint16`` size);
* a subscription (``A``) names a defined format;
* a data message (``D``) names a subscription and its length equals the format's
  size plus 2 (message id), less at most the format's trailing padding (which
  ULog does not write).

After a rejected message the scan looks for the next offset where
``RESYNC_CHAIN`` consecutive messages are accepted and resumes there; the bytes
in between are dropped.  pyulog then parses a rebuilt stream holding only the
accepted messages (:func:`rebuild`), so every allocation it makes is bounded by
the file's size and no length field it reads is untrusted.

Reference: ULog file format, https://docs.px4.io/main/en/dev_log/ulog_file_format.html
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

__all__ = ["UlogScan", "scan_ulog", "rebuild", "MAGIC", "RESYNC_CHAIN"]

MAGIC = b"ULog\x01\x12\x35"
#: Consecutive accepted messages needed to trust a resynchronisation point.
RESYNC_CHAIN = 4
_MAX_PAYLOAD = 0xFFFF
_BASIC = {"int8_t": 1, "uint8_t": 1, "bool": 1, "char": 1, "int16_t": 2, "uint16_t": 2,
          "int32_t": 4, "uint32_t": 4, "float": 4, "int64_t": 8, "uint64_t": 8, "double": 8}
_DEFINITION_TYPES = frozenset(b"BFIMPQ")
_DATA_TYPES = frozenset(b"ABCDFILMOPQRS")   # B only first; F/Q tolerated in the data section


@dataclass
class UlogScan:
    """What the pre-scan accepted.

    Attributes
    ----------
    size : int
        File size (bytes).
    messages : list of (int, int)
        ``(offset, end)`` byte ranges of the accepted messages, in file order.
    dropped : list of (int, int, str)
        ``(start, end, reason)`` byte ranges not passed to pyulog.
    cut : int or None
        Offset of a last message whose declared length runs past the end of the
        file (a truncated file), else None.
    data_start : int
        Offset of the first message after the definitions section.
    """

    size: int
    messages: list = field(default_factory=list)
    dropped: list = field(default_factory=list)
    cut: int | None = None
    data_start: int = 16

    @property
    def dropped_bytes(self) -> int:
        """Bytes rejected as corrupt (a truncated tail not included)."""
        return sum(b - a for a, b, _ in self.dropped)


class _Formats:
    """Format definitions and subscriptions seen so far, with flattened sizes.

    A format may name formats defined after it, so sizes are resolved when a
    subscription needs them (depth-first, a cycle or an unknown type is invalid).
    """

    def __init__(self):
        self.fields: dict[str, list[tuple[str, int, str]]] = {}
        self.size: dict[str, tuple[int, int]] = {}   # name -> (full size, trailing padding)
        self.subs: dict[int, str] = {}

    def parse_format(self, payload: bytes) -> str | None:
        """Register an ``F`` payload; return a reason string if it is invalid."""
        try:
            text = payload.decode("ascii")
        except UnicodeDecodeError:
            return "format definition is not ASCII"
        name, sep, body = text.partition(":")
        if not sep or not name or not name.isprintable() or " " in name:
            return "format definition without a valid name"
        items = []
        for item in (x for x in body.split(";") if x):
            parts = item.split(" ")
            if len(parts) != 2 or not parts[1] or not parts[0]:
                return f"format {name!r}: malformed field {item[:40]!r}"
            typ, fname = parts
            count = 1
            if "[" in typ:
                typ, _, rest = typ.partition("[")
                if not rest.endswith("]") or not rest[:-1].isdigit():
                    return f"format {name!r}: malformed array size in {item[:40]!r}"
                count = int(rest[:-1])
                if count < 1 or count > _MAX_PAYLOAD:
                    return f"format {name!r}: array size {count} out of range"
            items.append((typ, count, fname))
        if not items:
            return f"format {name!r} has no fields"
        self.fields[name] = items
        self.size.clear()                  # a redefinition may change nested sizes
        return None

    def flat_size(self, name: str, stack: tuple = ()) -> tuple[int, int] | str:
        """``(size, trailing padding)`` in bytes of a format, or the reason it is invalid."""
        if name in self.size:
            return self.size[name]
        if name not in self.fields:
            return f"undefined format {name[:40]!r}"
        if name in stack:
            return f"format {name!r} contains itself"
        total = pad = 0
        for typ, count, fname in self.fields[name]:
            if typ in _BASIC:
                unit = _BASIC[typ]
            else:
                sub = self.flat_size(typ, (*stack, name))
                if isinstance(sub, str):
                    return f"format {name!r}: {sub}"
                unit = sub[0]
            total += count * unit
            if total > _MAX_PAYLOAD:
                return f"format {name!r}: flattened size over {_MAX_PAYLOAD} bytes"
            pad = pad + count * unit if fname.startswith("_padding") else 0
        self.size[name] = (total, pad)
        return self.size[name]

    def check(self, typ: int, payload: bytes, commit: bool) -> str | None:
        """Reason a message is invalid, or None; ``commit`` registers F/A messages."""
        if typ == ord("F"):
            if not commit:
                return None if b":" in payload else "format definition without ':'"
            return self.parse_format(payload)
        if typ == ord("A"):
            return self._subscription(payload, commit)
        if typ in _KEY_VALUE:
            return _key_value(payload, _KEY_VALUE[typ])
        if typ in _FIXED and len(payload) != _FIXED[typ]:
            return f"{chr(typ)!r} message of {len(payload)} bytes, expected {_FIXED[typ]}"
        if typ == ord("S") and payload != _SYNC:
            return "sync message without the sync bytes"
        if typ in (ord("L"), ord("C")):
            head = 9 if typ == ord("L") else 11
            if len(payload) < head or payload[0] not in b"01234567":
                return "logged-string message with a bad header"
        if typ == ord("D"):
            return self._data(payload)
        return None

    def _subscription(self, payload: bytes, commit: bool) -> str | None:
        if len(payload) < 4:
            return "subscription shorter than 4 bytes"
        msg_id, = struct.unpack_from("<H", payload, 1)
        name = payload[3:].decode("ascii", "replace")
        sz = self.flat_size(name)
        if isinstance(sz, str):
            return f"subscription: {sz}"
        if commit:
            self.subs[msg_id] = name
        return None

    def _data(self, payload: bytes) -> str | None:
        if len(payload) < 2:
            return "data message shorter than its id"
        msg_id, = struct.unpack_from("<H", payload, 0)
        name = self.subs.get(msg_id)
        if name is None:
            return f"data message for unknown subscription id {msg_id}"
        sz = self.flat_size(name)
        if isinstance(sz, str):
            return f"data message: {sz}"
        full, pad = sz
        if not full - pad + 2 <= len(payload) <= full + 2:
            return (f"data message of {len(payload)} bytes for {name!r}, whose format "
                    f"holds {full - pad + 2}-{full + 2}")
        return None


_SYNC = bytes([0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12])
_FIXED = {ord("B"): 40, ord("O"): 2, ord("R"): 2}
#: Bytes before the key length in info (I), multi-info (M), parameter (P), default (Q).
_KEY_VALUE = {ord("I"): 0, ord("P"): 0, ord("M"): 1, ord("Q"): 1}


def _key_value(payload: bytes, skip: int) -> str | None:
    """Reason an info/parameter payload ``[skip bytes] key_len key value`` is invalid."""
    if len(payload) < skip + 1:
        return "key/value message too short"
    klen = payload[skip]
    key = payload[skip + 1:skip + 1 + klen]
    value_len = len(payload) - skip - 1 - klen
    if klen == 0 or len(key) < klen or value_len < 0:
        return f"key length {klen} does not fit the message"
    try:
        typ, name = key.decode("ascii").split(" ")
    except ValueError:
        return "key is not ASCII 'type name'"
    count = 1
    if "[" in typ:
        typ, _, rest = typ.partition("[")
        if not rest.endswith("]") or not rest[:-1].isdigit():
            return f"key {key[:40]!r}: malformed array size"
        count = int(rest[:-1])
    if typ not in _BASIC or not name:
        return f"key {key[:40]!r}: unknown type"
    if value_len != count * _BASIC[typ]:
        return f"key {key[:40]!r}: value of {value_len} bytes, type holds {count * _BASIC[typ]}"
    return None


def _header(data: bytes, pos: int) -> tuple[int, int]:
    return struct.unpack_from("<HB", data, pos)


def _chain_ok(data: bytes, pos: int, fm: _Formats, allowed: frozenset) -> bool:
    """True if ``RESYNC_CHAIN`` messages from ``pos`` are accepted (or end at EOF)."""
    n = len(data)
    for _ in range(RESYNC_CHAIN):
        if pos == n:
            return True
        if pos + 3 > n:
            return False
        size, typ = _header(data, pos)
        end = pos + 3 + size
        if typ not in allowed or end > n or fm.check(typ, data[pos + 3:end], False):
            return False
        pos = end
    return True


def scan_ulog(data: bytes) -> UlogScan:
    """Walk the message chain of a ULog file held in ``data``.

    Returns
    -------
    UlogScan

    Raises
    ------
    ValueError
        If the file does not start with the ULog magic bytes.  A rejected message
        is not an error here: it is listed in ``dropped`` (a damaged format then
        makes its topic's data messages rejected too).
    """
    n = len(data)
    if n < 16 or data[:7] != MAGIC:
        raise ValueError("not a ULog file (bad or missing header magic)")
    scan = UlogScan(size=n)
    fm = _Formats()
    pos, in_defs = 16, True
    while pos < n:
        if pos + 3 > n:
            scan.cut = pos
            break
        size, typ = _header(data, pos)
        end = pos + 3 + size
        if typ not in _DATA_TYPES:
            reason = f"unknown message type 0x{typ:02x}"
        elif end > n:
            if _resync(data, pos + 1, fm) == n:   # nothing valid after it: a cut file
                scan.cut = pos
                break
            reason = f"message length {size} runs past the end of the file"
        elif typ == ord("B") and pos != 16:
            reason = "flag-bits message after the first message"
        else:
            # formats are registered in the definitions section only, as pyulog does
            reason = fm.check(typ, data[pos + 3:end], in_defs or typ != ord("F"))
        if reason is None:
            if in_defs and typ not in _DEFINITION_TYPES:
                # the definitions end at the first accepted data-section message (a
                # damaged type byte does not end them: its message is rejected)
                in_defs = False
                scan.data_start = pos
            scan.messages.append((pos, end))
            pos = end
            continue
        nxt = _resync(data, pos + 1, fm)
        scan.dropped.append((pos, nxt, reason))
        pos = nxt
    return scan


def _resync(data: bytes, start: int, fm: _Formats) -> int:
    """First offset >= ``start`` where a chain of accepted messages begins, else EOF."""
    n = len(data)
    for q in range(start, n - 2):
        if data[q + 2] in _DATA_TYPES and _chain_ok(data, q, fm, _DATA_TYPES):
            return q
    return n


def rebuild(data: bytes, scan: UlogScan) -> bytes:
    """The file header and the accepted messages, concatenated (what pyulog parses).

    A flag-bits message (``B``) is rewritten without appended-data offsets and
    incompatibility flags: the accepted messages are already in one chain.
    """
    out = [data[:16]]
    for a, b in scan.messages:
        if data[a + 2] == ord("B") and b - a >= 3 + 40:
            body = bytearray(data[a + 3:b])
            body[8:40] = bytes(32)       # incompat flags and the three appended offsets
            out.append(data[a:a + 3] + bytes(body))
        else:
            out.append(data[a:b])
    return b"".join(out)
