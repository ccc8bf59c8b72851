"""Byte-level and structured mutations (pure functions of the intact bytes and a seed).

Every function takes the intact file's bytes, its :class:`~readers.Layout` and a
``numpy`` Generator and returns the damaged bytes, or None when the layout has
nothing for it to act on (the planner then does not choose it).
"""

from __future__ import annotations

import struct

import numpy as np

#: Values written into length and count fields: 0, the maximum, "negative".
_INT_VALUES = {"<H": (0, 0xFFFF, 0x8000, 1), "<I": (0, 0xFFFFFFFF, 0x80000000, 1),
               "<i": (0, 2**31 - 1, -1, -2**31), "<h": (0, 2**15 - 1, -1, -2**15),
               "<B": (0, 0xFF, 0x80, 1)}
_TEXT_COUNTS = (b"0", b"65535", b"65536", b"-1", b"4294967295", b"99999999999999999999", b"")
_FLOATS = (np.nan, np.inf, -np.inf, 1e308, -1e308, 5e-324)


def _pick(rng, seq):
    return seq[int(rng.integers(len(seq)))]


def bitflip(data, layout, rng):
    buf = bytearray(data)
    for k in rng.integers(0, 8 * len(buf), int(rng.integers(1, 17))):
        buf[k // 8] ^= 1 << int(k % 8)
    return bytes(buf)


def byterun(data, layout, rng):
    buf = bytearray(data)
    n = int(rng.integers(1, 257))
    i = int(rng.integers(0, len(buf)))
    fill = _pick(rng, (b"\x00", b"\xff", None, b"\x7f"))
    run = rng.integers(0, 256, n, dtype=np.uint8).tobytes() if fill is None else fill * n
    buf[i:i + n] = run[:len(buf) - i]
    return bytes(buf)


def cut(data, layout, rng):
    """Remove a block of up to 4 kB (a lost SD-card sector, a spliced file)."""
    i = int(rng.integers(0, len(data)))
    return data[:i] + data[i + int(rng.integers(1, 4097)):]


def truncate_mid(data, layout, rng):
    return data[:int(rng.integers(0, len(data)))]


def truncate_at(data, layout, k: int):
    """Cut at the start of record ``k`` (or at fraction ``k/20`` without records)."""
    if layout.records:
        return data[:layout.records[k][0]]
    return data[:len(data) * k // 20]


def n_boundaries(layout) -> int:
    return len(layout.records) if layout.records else 20


def _set_int(buf: bytearray, off: int, fmt: str, rng) -> None:
    struct.pack_into(fmt, buf, off, _pick(rng, _INT_VALUES[fmt]))


def length(data, layout, rng):
    if not layout.lengths:
        return None
    buf = bytearray(data)
    off, fmt = _pick(rng, layout.lengths)
    _set_int(buf, off, fmt, rng)
    return bytes(buf)


def count(data, layout, rng):
    if not layout.counts:
        return None
    off, fmt = _pick(rng, layout.counts)
    if fmt != "text":
        buf = bytearray(data)
        _set_int(buf, off, fmt, rng)
        return bytes(buf)
    end = data.index(b"]", off)                   # "[N]" in a text format definition
    new = _pick(rng, _TEXT_COUNTS)
    out = bytearray(data[:off] + new + data[end:])
    delta = len(new) - (end - off)
    for a, b in layout.records:                   # keep the enclosing message's length
        if a <= off < b and (a, "<H") in layout.lengths:
            size, = struct.unpack_from("<H", out, a)
            struct.pack_into("<H", out, a, max(0, min(0xFFFF, size + delta)))
            break
    return bytes(out)


def number(data, layout, rng):
    if not layout.numbers:
        return None
    buf = bytearray(data)
    for _ in range(int(rng.integers(1, 9))):
        off, fmt = _pick(rng, layout.numbers)
        dt = "<f4" if fmt == "<f" else "<f8"
        buf[off:off + np.dtype(dt).itemsize] = np.array(_pick(rng, _FLOATS), dt).tobytes()
    return bytes(buf)


def duplicate(data, layout, rng):
    if not layout.records:
        return None
    a, b = _pick(rng, layout.records)
    return data[:b] + data[a:b] + data[b:]


def reorder(data, layout, rng):
    """Swap two non-overlapping records (adjacent ones half of the time)."""
    recs = layout.records
    if len(recs) < 2:
        return None
    i = int(rng.integers(len(recs) - 1))
    j = i + 1 if rng.random() < 0.5 else int(rng.integers(i + 1, len(recs)))
    (a1, b1), (a2, b2) = recs[i], recs[j]
    if b1 > a2:                                    # nested (MAT): move record i to the end
        return data[:a1] + data[b1:] + data[a1:b1]
    return data[:a1] + data[a2:b2] + data[b1:a2] + data[a1:b1] + data[b2:]


#: Mutations that need only the bytes, the layout and a Generator.
GENERIC = {"bitflip": bitflip, "byterun": byterun, "cut": cut, "truncate_mid": truncate_mid,
           "length": length, "count": count, "number": number, "duplicate": duplicate,
           "reorder": reorder}


def applicable(layout) -> list[str]:
    """Names of the generic mutations that have something to act on in ``layout``."""
    need = {"length": layout.lengths, "count": layout.counts, "number": layout.numbers,
            "duplicate": layout.records, "reorder": layout.records[1:]}
    return [k for k in GENERIC if k not in need or need[k]]
