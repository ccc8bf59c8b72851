"""Worker processes shared by the sweep and the report: spawned, and deaf to Ctrl-C.

A ``spawn`` context is used because numba's OpenMP runtime is not fork-safe.
Workers ignore SIGINT: Ctrl-C is the parent's to handle (it stops the workers and
exits 130); otherwise every worker would print its own KeyboardInterrupt traceback.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import signal

__all__ = ["ignore_sigint", "spawn_pool"]


def ignore_sigint() -> None:
    """Process initializer: ignore SIGINT."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def spawn_pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """A process pool of ``workers`` spawned processes that ignore SIGINT."""
    return concurrent.futures.ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
        initializer=ignore_sigint)
