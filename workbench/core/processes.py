"""Worker processes shared by the sweep and the report: spawned, and deaf to Ctrl-C.

A ``spawn`` context is used because numba's OpenMP runtime is not fork-safe.
Workers ignore SIGINT: Ctrl-C is the parent's to handle (it stops the workers and
exits 130); otherwise every worker would print its own KeyboardInterrupt traceback.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import signal

__all__ = ["caused_by_interrupt", "ignore_sigint", "reraise_interrupt", "spawn_pool"]


def ignore_sigint() -> None:
    """Process initializer: ignore SIGINT."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def spawn_pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """A process pool of ``workers`` spawned processes that ignore SIGINT."""
    return concurrent.futures.ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
        initializer=ignore_sigint)


def caused_by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is, or was caused by, a Ctrl-C.

    A SIGINT that arrives while a compiled function (numba, h5py, a C extension)
    is returning surfaces as ``SystemError: ... returned a result with an exception
    set`` whose ``__cause__`` is the ``KeyboardInterrupt``; it must still be treated
    as an interruption (exit 130), not as an internal error or bad input.
    """
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def reraise_interrupt(exc: BaseException) -> None:
    """Raise ``KeyboardInterrupt`` if ``exc`` was caused by one; else return."""
    if caused_by_interrupt(exc):
        raise KeyboardInterrupt from exc
