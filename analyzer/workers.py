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

:func:`run_stoppable` is the whole pattern for a batch of runs (``analyzer reproduce``
and ``analyzer sweep``): a stoppable pool, polled every :data:`POLL_S`; on the first stop
request the signal is forwarded and the queued calls are cancelled. Each job reports
:data:`DONE`, :data:`STOPPED` or :data:`NOT_RUN`, and :func:`batch_stop` tells from those
outcomes whether (and by which signal) the batch was stopped.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import signal
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from multiprocessing.process import BaseProcess
from typing import Any

from analyzer.errors import STOP_SIGNALS

DONE, STOPPED, NOT_RUN = "done", "stopped", "not run"
"""The outcome ``status`` of a job of a batch: finished, stopped by a signal, not started."""
POLL_S = 0.2
"""Seconds between two looks at the stop requests while a pool's jobs run."""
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


def run_stoppable(
    fn: Callable[..., Any],
    arguments: Sequence[Sequence[Any]],
    workers: int,
    stop: Sequence[int],
) -> Iterator[tuple[Sequence[Any], concurrent.futures.Future]]:
    """Run ``fn(*a)`` for every ``a`` of ``arguments`` on a stoppable pool of ``workers``
    (:func:`spawn_pool`); yield ``(a, future)`` as each call ends.

    ``stop`` is the caller's :func:`analyzer.simulation.loop.stop_requests` list, looked at
    every :data:`POLL_S` s. On its first request the signal is forwarded to the workers
    (it may have reached this process only) and the queued calls are cancelled: their
    futures are yielded cancelled, and the calls in progress end on their own stop (``fn``
    should look at its worker's stop requests before it starts and return at once). A
    consumer that stops iterating early stops the workers the same way (with SIGTERM).
    The generator returns once every worker has ended.
    """
    with spawn_pool(workers, stoppable=True) as pool:
        futures = dict(zip(submit_all(pool, fn, arguments), arguments, strict=True))
        pending, stopping = set(futures), False
        try:
            while pending:
                finished, pending = concurrent.futures.wait(
                    pending, timeout=POLL_S, return_when=concurrent.futures.FIRST_COMPLETED
                )
                for future in finished:
                    yield futures[future], future
                if stop and not stopping:
                    stopping = True
                    _stop_pool(pool, pending, stop[0])
        finally:
            if pending and not stopping:  # the consumer left early (an error, close())
                _stop_pool(pool, pending, signal.SIGTERM)


def _stop_pool(
    pool: concurrent.futures.ProcessPoolExecutor,
    pending: Iterable[concurrent.futures.Future],
    signum: int,
) -> None:
    """Forward ``signum`` to the workers of ``pool`` and cancel the queued futures."""
    forward_signal(pool, signum)
    for future in pending:
        future.cancel()  # the queued ones; a running one goes on to its stop


def batch_stop(
    outcomes: Iterable[Mapping[str, Any]], signum: int | None
) -> tuple[int, dict[str, float], list[str]] | None:
    """How a batch whose jobs had ``outcomes`` was stopped, or None when every job
    finished and no signal (``signum``, the one this process caught) came.

    Each outcome has ``status`` and ``label``; a stopped one ``t_stop`` (s); one a
    worker stopped or skipped names its ``signum``. A job stopped or skipped without a
    signal to this process (one sent to a worker only) stops the batch too, with that
    worker's signal.

    Returns:
        ``(signal, label of each stopped job -> t_stop, labels of the jobs not run)``.
    """
    unfinished = [o for o in outcomes if o["status"] != DONE]
    if signum is None and not unfinished:
        return None
    stopped = {o["label"]: o["t_stop"] for o in unfinished if o["status"] == STOPPED}
    if signum is None:
        signum = next(o["signum"] for o in unfinished if o.get("signum") is not None)
    not_run = [o["label"] for o in unfinished if o["status"] == NOT_RUN]
    return int(signum), stopped, not_run
