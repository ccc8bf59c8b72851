"""On-disk cache of the report's per-recording replay results and sections.

A replay of one recording (every estimator and peer library) is a pure function
of the recording's bytes, the estimator configuration and code, and the versions
of the libraries that compute it.  Its :class:`~workbench.evaluation.replay.ReplayResult`
is pickled under a key hashing exactly those:

* SHA-256 of the file, and of the NaveGo companions (``gnss.mat``, ``ref.mat``)
  that the reader also opens;
* the replay arguments (estimator and peer names) and a SHA-256 of the
  workbench's library source (every ``.py`` and ``.toml`` outside ``shell/``):
  any change to an estimator, its tuning or a reader is a new key;
* the versions of Python, numpy, scipy, numba, control, pyulog, h5py and the
  peer libraries.

Every other report section is cached the same way (:func:`section_key`: the
report options, the scenario file, the whole package's source, the versions and
the recordings folder's listing).

The folder is ``platformdirs.user_cache_path("workbench") / "replay"`` (so
``XDG_CACHE_HOME`` moves it on Linux).  Writes are atomic (temporary file, then
rename); an unreadable entry is recomputed.  A cached result unpickles to the
same object as a fresh one, so the report's bytes do not depend on the cache.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from workbench.tools.content_key import (VERSIONED, code_fingerprint, recording_hashes,
                                        sha_file, versions)

__all__ = ["cache_dir", "replay_key", "section_key", "cached", "VERSIONED"]



def cache_dir() -> Path:
    """``<user cache>/workbench/replay`` (platformdirs; honours ``XDG_CACHE_HOME``)."""
    import platformdirs

    return Path(platformdirs.user_cache_path("workbench")) / "replay"




def replay_key(path: str | Path, config: dict) -> str:
    """The cache key of one recording's replay (hex SHA-256).

    Parameters
    ----------
    path : str or Path
        The recording.
    config : dict
        JSON-serialisable replay arguments (estimator and peer names, options).
    """
    material = {"files": recording_hashes(path), "config": config,
                "code": code_fingerprint(), "versions": versions()}
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()


def _data_listing() -> list:
    """(path, size, mtime) of every file of the shared recordings folder, if there is one."""
    from workbench.evaluation.replay import data_dir

    try:
        folder = data_dir()
    except ValueError:
        return []
    return [(str(p.relative_to(folder)), p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file()]


def section_key(ref: str, options: dict) -> str:
    """The cache key of one report section (hex SHA-256).

    A section is a function of the report options, the scenario file, the code
    (the whole package: the section's text is written in ``shell/``), the package
    versions and, for sections that read recordings, the recordings folder (its
    files' names, sizes and modification times).
    """
    scen = options.get("scenario")
    material = {"section": ref, "options": options, "code": code_fingerprint(with_shell=True),
                "scenario": sha_file(Path(scen)) if scen else None,
                "versions": versions(), "data": _data_listing()}
    return hashlib.sha256(json.dumps(material, sort_keys=True, default=str).encode()).hexdigest()


def cached(key: str, compute: Callable[[], Any], folder: Path | None = None) -> Any:
    """``compute()``, or its pickled result from an earlier call with the same key."""
    folder = cache_dir() if folder is None else Path(folder)
    entry = folder / f"{key}.pickle"
    try:
        with open(entry, "rb") as f:
            return pickle.load(f)
    except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError):
        pass                                   # absent or unreadable: recompute
    value = compute()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=".pickle")
        with os.fdopen(fd, "wb") as f:
            pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, entry)
    except OSError:
        pass                                   # a read-only cache folder is not an error
    return value
