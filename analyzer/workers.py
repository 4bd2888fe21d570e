"""Process pools of the analyzer (``analyzer reproduce``, ``analyzer sweep``).

CasADi is not fork-safe once its plugins are loaded, so every pool uses the ``spawn``
context (:func:`spawn_pool`).

A pool made with ``stoppable=True`` stops cleanly on SIGINT and SIGTERM: its workers
turn both signals into stop requests for their whole life
(:func:`analyzer.simulation.loop.stop_requests`), so a run in progress finishes its
step and writes its log, and a job function that checks the requests before it starts
returns at once. :func:`submit_all` starts the workers with both signals blocked (the
mask is inherited through ``spawn``): a signal that arrives while a worker is still
importing waits until its handlers are in, instead of killing it (a broken pool) or
raising ``KeyboardInterrupt`` in it. :func:`forward_signal` sends a signal that reached
the main process only (``kill PID``) on to the workers.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import signal
from collections.abc import Callable, Iterable, Iterator, Sequence
from multiprocessing.process import BaseProcess
from typing import Any

from analyzer.errors import STOP_SIGNALS

_HAVE_SIGMASK = hasattr(signal, "pthread_sigmask")  # POSIX
_WORKER_LIFE = contextlib.ExitStack()  # a stoppable worker's stop_requests block, never closed


def spawn_pool(workers: int, *, stoppable: bool = False) -> concurrent.futures.ProcessPoolExecutor:
    """A ``spawn``-context process pool of ``workers`` (at least 1).

    Args:
        workers: number of worker processes.
        stoppable: workers record SIGINT and SIGTERM as stop requests for their whole life
            (see the module docstring); False: the signals act as usual in them.
    """
    ctx = multiprocessing.get_context("spawn")
    initializer = _record_stop_signals if stoppable else None
    return concurrent.futures.ProcessPoolExecutor(
        max(1, workers), mp_context=ctx, initializer=initializer
    )


def _record_stop_signals() -> None:
    """Pool initializer: SIGINT and SIGTERM become stop requests, then are unblocked."""
    from analyzer.simulation.loop import stop_requests

    _WORKER_LIFE.enter_context(stop_requests())
    if _HAVE_SIGMASK:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


@contextlib.contextmanager
def stop_signals_held() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM stay pending in this thread (delivered at its
    end) and are blocked in the processes it starts (until they unblock them)."""
    if not _HAVE_SIGMASK:
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def submit_all(
    pool: concurrent.futures.ProcessPoolExecutor,
    fn: Callable[..., Any],
    arguments: Iterable[Sequence[Any]],
) -> list[concurrent.futures.Future]:
    """``pool.submit(fn, *a)`` for every ``a``, with the stop signals held while the pool
    starts its workers (:func:`stop_signals_held`; a pool starts them on submission).

    Returns:
        The futures, in the order of ``arguments``.
    """
    with stop_signals_held():
        return [pool.submit(fn, *a) for a in arguments]


def worker_processes(pool: concurrent.futures.ProcessPoolExecutor) -> list[BaseProcess]:
    """The worker processes of ``pool`` (started by this process; empty once shut down)."""
    return list((getattr(pool, "_processes", None) or {}).values())


def forward_signal(pool: concurrent.futures.ProcessPoolExecutor, signum: int) -> list[int]:
    """Send ``signum`` to every live worker of ``pool``.

    Returns:
        The process ids signalled.
    """
    sent = []
    for process in worker_processes(pool):
        if process.pid is None or not process.is_alive():
            continue
        with contextlib.suppress(ProcessLookupError):  # ended since is_alive()
            os.kill(process.pid, signum)
            sent.append(process.pid)
    return sent
