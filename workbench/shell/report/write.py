"""Atomic output: every file is rendered in memory, written beside its target, then renamed.

A failure before the final renames leaves the previous report untouched and
no partial file behind.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["write_atomic"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(files: dict[Path, bytes]) -> list[Path]:
    """Write ``{path: bytes}`` so each target is either the old or the complete new file.

    All temporary files are written and fsynced first; only then are they
    renamed over their targets (``os.replace`` is atomic on POSIX).

    Raises
    ------
    ValueError
        If a target directory cannot be created or written (names the directory).
    """
    temps: list[tuple[str, Path]] = []
    try:
        for path, data in files.items():
            path = Path(path)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            except OSError as exc:
                raise ValueError(f"cannot write to {path.parent}: {exc.strerror}") from None
            temps.append((tmp, path))
            os.chmod(tmp, 0o666 & ~_umask())
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        for tmp, path in temps:
            os.replace(tmp, path)
        temps = []
        return [Path(p) for p in files]
    finally:
        for tmp, _ in temps:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
