"""What a cached result depends on, hashed: a recording's bytes, the workbench's source and
the versions of the libraries that compute it.

Shared by the fleet's per-file cache (:mod:`workbench.tools.fleet`) and the report's
(``workbench.shell.report.cache``), so that both invalidate on exactly the same changes.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import platform
from functools import lru_cache
from pathlib import Path

__all__ = ["VERSIONED", "sha_file", "recording_hashes", "code_fingerprint", "versions"]

#: Distributions whose version enters a cache key (the numerical stack, the readers and
#: every peer library a replay or an identification may run).
VERSIONED = ("numpy", "scipy", "numba", "control", "pyulog", "h5py", "vqf", "ahrs",
             "imufusion", "filterpy", "allantools", "python-ins")
#: The NaveGo files the ``.mat`` reader opens beside the IMU file.
NAVEGO_COMPANIONS = ("gnss.mat", "ref.mat")


def sha_file(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def recording_hashes(path: str | Path) -> dict[str, str]:
    """SHA-256 of a recording and of the companions its reader also opens
    (``{"file": ..., "gnss.mat": ..., "ref.mat": ...}`` beside a NaveGo ``.mat``)."""
    path = Path(path)
    out = {"file": sha_file(path)}
    if path.suffix.lower() == ".mat":
        for comp in NAVEGO_COMPANIONS:
            if (path.parent / comp).is_file() and path.name != comp:
                out[comp] = sha_file(path.parent / comp)
    return out


@lru_cache(maxsize=2)
def code_fingerprint(with_shell: bool = False) -> str:
    """SHA-256 of the workbench's source: every ``.py`` and ``.toml`` of the package,
    ``shell/`` (the CLI and the report) only with ``with_shell``."""
    import workbench

    package = Path(workbench.__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(package.rglob("*")):
        rel = p.relative_to(package)
        if p.suffix in (".py", ".toml") and (with_shell or rel.parts[0] != "shell") \
                and p.is_file():
            h.update(str(rel).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


@lru_cache(maxsize=1)
def _versions() -> tuple[tuple[str, str], ...]:
    out = [("python", platform.python_version()), ("machine", platform.machine())]
    for d in VERSIONED:
        try:
            out.append((d, importlib.metadata.version(d)))
        except importlib.metadata.PackageNotFoundError:
            out.append((d, "absent"))
    return tuple(out)


def versions() -> dict[str, str]:
    """Python's and the machine's, and each :data:`VERSIONED` distribution's (or
    ``"absent"``)."""
    return dict(_versions())
