"""Time-domain simulation: flight truth, sensor models, Monte Carlo statistics.

Modules
-------
flight
    Smooth flight profiles (flat-Earth local NED) and their exact truth.
sensors
    MEMS IMU error model (turn-on bias, drift, white noise, scale factor).
gnss
    GNSS position/velocity fixes (white + Gauss-Markov noise, latency, outages).
stats
    RMS over masks, envelopes, percentiles, Monte Carlo tolerances.

Random streams
--------------
One integer seed fixes every random number.  Each consumer derives its own
independent :class:`numpy.random.SeedSequence` from the root seed by a fixed
spawn key, so adding a GNSS outage or changing the drift model never changes
the IMU white noise, and a chunk of runs is identical to the same runs of a
one-shot Monte Carlo::

    spawn key (stream, run, component)     feeds
    (0,)                                   turbulence of the flight (one per mission)
    (1, run, c)                            IMU, run ``run``, component c (see sensors.COMPONENTS)
    (2, run, c)                            GNSS, run ``run``, component c (see gnss.COMPONENTS)
    (3, run, ...)                          reserved for estimators (e.g. random initial errors)

``stream(seed, "imu", run, c)`` equals ``SeedSequence(seed).spawn(...)``-style
children built directly from the key, so run ``r`` never depends on how many
runs are generated together.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence

import numpy as np

__all__ = ["STREAMS", "SeedLike", "stream", "generator", "run_ids", "chunks"]

#: Stream index of each consumer in the spawn key (documented above).
STREAMS = {"turbulence": 0, "imu": 1, "gnss": 2, "estimator": 3}

SeedLike = int | np.random.SeedSequence | np.random.Generator


def _root(seed: SeedLike) -> np.random.SeedSequence:
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, np.random.Generator):
        # one draw from the caller's generator becomes the root entropy (reproducible
        # for a given generator state; pass an int to make chunks reproducible)
        return np.random.SeedSequence(int(seed.integers(0, 2**63)))
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be a non-negative integer, a SeedSequence or a Generator, "
                         f"got {seed!r}")
    if seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return np.random.SeedSequence(int(seed))


def stream(seed: SeedLike, name: str, *key: int) -> np.random.SeedSequence:
    """Independent seed sequence of consumer ``name`` with sub-key ``key``.

    Parameters
    ----------
    seed : int, SeedSequence or Generator
        The root seed of the whole simulation (a Generator contributes one draw).
    name : str
        One of :data:`STREAMS`.
    *key : int
        Further spawn-key entries, e.g. ``(run, component)``.

    Returns
    -------
    numpy.random.SeedSequence
        ``SeedSequence(root.entropy, spawn_key=root.spawn_key + (STREAMS[name], *key))``.
    """
    if name not in STREAMS:
        from workbench.core.validate import choice
        choice("random stream", name, STREAMS)
    root = _root(seed)
    return np.random.SeedSequence(root.entropy,
                                  spawn_key=tuple(root.spawn_key) + (STREAMS[name],)
                                  + tuple(int(k) for k in key))


def generator(seed: SeedLike, name: str, *key: int) -> np.random.Generator:
    """``numpy.random.Generator(PCG64(stream(seed, name, *key)))``."""
    return np.random.Generator(np.random.PCG64(stream(seed, name, *key)))


def run_ids(runs: int | Sequence[int] | range) -> np.ndarray:
    """Run indices: ``runs`` itself if it is a sequence, else ``range(runs)``.

    Raises ``ValueError`` for a non-positive count, negative or repeated indices.
    """
    if isinstance(runs, (bool, np.bool_)):
        raise ValueError(f"runs must be a positive integer or a sequence of run indices, "
                         f"got {runs!r}")
    if isinstance(runs, (int, np.integer)):
        if runs < 1:
            raise ValueError(f"runs must be a positive integer, got {runs!r}")
        return np.arange(int(runs))
    ids = np.asarray(list(runs) if not isinstance(runs, np.ndarray) else runs)
    if ids.ndim != 1 or ids.size == 0 or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"runs must be a positive integer or a non-empty sequence of integer run "
                         f"indices, got {runs!r}")
    if np.any(ids < 0) or np.unique(ids).size != ids.size:
        raise ValueError(f"run indices must be distinct and non-negative, got {runs!r}")
    return ids.astype(int)


def chunks(runs: int | Iterable[int], size: int) -> Iterator[np.ndarray]:
    """Split the run indices into consecutive chunks of at most ``size`` runs.

    Feeding each chunk as ``runs=`` to the sensor models gives exactly the
    numbers of a one-shot run, with bounded memory.
    """
    if not isinstance(size, (int, np.integer)) or size < 1:
        raise ValueError(f"chunk size must be a positive integer, got {size!r}")
    ids = run_ids(runs if isinstance(runs, (int, np.integer)) else list(runs))
    for i in range(0, ids.size, size):
        yield ids[i:i + size]
