"""Readers of real recordings, all returning one :class:`Recording` type.

``read_recording(path, kind="auto")`` dispatches on ``kind`` (``ulog``,
``broad``, ``navego``, ``csv``, ``ardupilot``) or, for ``auto``, on the file suffix and then the
file's magic bytes.  Every reader keeps the sensor's own axes, converts the
reference to the gravity direction in those axes, and reports (never hides) time
gaps, duplicate or non-monotonic time stamps, NaN rows and clipping in
``Recording.issues``, saying what it did about each.  Unreadable, truncated or
incomplete files raise ``ValueError`` naming the file and the problem.
"""

from __future__ import annotations

from pathlib import Path

from workbench.data.recording import (
    KINDS, ReaderIssue, Recording, Reference, Track, down_from_quaternion,
)
from workbench.core.validate import choice

__all__ = ["read_recording", "detect_kind", "Recording", "Reference", "Track", "ReaderIssue",
           "KINDS", "down_from_quaternion"]

_SUFFIX = {".ulg": "ulog", ".ulog": "ulog", ".hdf5": "broad", ".h5": "broad", ".mat": "navego",
           ".csv": "csv"}


def detect_kind(path: str | Path) -> str:
    """Kind of a recording from its suffix, else from its first bytes.

    Raises ``ValueError`` if neither identifies it.
    """
    path = Path(path)
    kind = _SUFFIX.get(path.suffix.lower())
    if kind:
        return kind
    try:
        with open(path, "rb") as f:
            head = f.read(128)
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e})") from None
    if head.startswith(b"ULog"):
        return "ulog"
    if head.startswith(b"\x89HDF\r\n\x1a\n"):
        return "broad"
    if head.startswith(b"MATLAB"):
        return "navego"
    if head.startswith(b"\xa3\x95\x80") or head.lstrip().startswith(b"FMT,"):
        return "ardupilot"   # binary DataFlash (an FMT record first) or its text form
    if b"time_s" in head:
        return "csv"
    raise ValueError(f"{path}: cannot tell the recording kind from suffix {path.suffix!r} or "
                     f"content; pass kind= one of {', '.join(KINDS)}")


def read_recording(path: str | Path, kind: str = "auto", **options) -> Recording:
    """Read a PX4 ULog, BROAD HDF5, NaveGo MAT, schema CSV or ArduPilot DataFlash file.

    Parameters
    ----------
    path : str or Path
        The recording.
    kind : {'auto', 'ulog', 'broad', 'navego', 'csv', 'ardupilot'}
        Reader to use; ``auto`` detects it (see :func:`detect_kind`).
    **options
        Passed to the reader (``allow_truncated`` for ULog, ``convert_units`` for
        CSV, ``gnss``/``ref`` for NaveGo, ``imu`` (instance) for ArduPilot).

    Raises
    ------
    ValueError
        Unknown kind (with the closest suggestion), missing or unreadable file.
    """
    kind = choice("recording kind", kind, ("auto", *KINDS))
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    if kind == "auto":
        kind = detect_kind(path)
    if kind == "ulog":
        from workbench.data.ulog import read_ulog as reader
    elif kind == "broad":
        from workbench.data.broad import read_broad as reader
    elif kind == "navego":
        from workbench.data.navego import read_navego as reader
    elif kind == "ardupilot":
        from workbench.data.ardupilot import read_ardupilot as reader
    else:
        from workbench.data.csvlog import read_csv as reader
    try:
        return reader(path, **options)
    except TypeError as e:
        raise ValueError(f"{path}: bad reader option for kind {kind!r} ({e})") from None
