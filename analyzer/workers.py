"""Process pools of the analyzer (``analyzer reproduce``, ``analyzer sweep``).

CasADi is not fork-safe once its plugins are loaded, so every pool uses the ``spawn``
context (:func:`spawn_pool`).

A pool made with ``stoppable=True`` stops cleanly on SIGINT and SIGTERM: its workers
turn both signals into stop requests for their whole life
(:func:`analyzer.simulation.signals.stop_requests`), so a run in progress finishes its
step and writes its log, and a job function that checks the requests before it starts
returns at once. :func:`submit_all` starts the workers with both signals blocked (the
mask is inherited through ``spawn``): a signal that arrives while a worker is still
importing waits until its handlers are in, instead of killing it (a broken pool) or
raising ``KeyboardInterrupt`` in it. :func:`forward_signal` sends a signal that reached
the main process only (``kill PID``) on to the workers.

:func:`run_stoppable` is the whole pattern for a batch of runs (``analyzer reproduce``
and ``analyzer sweep``): a stoppable pool, handed a call whenever a worker is free and
polled every :data:`POLL_S`; on the first stop request the signal is forwarded and the
calls not handed over are cancelled. Each job reports :data:`DONE`, :data:`STOPPED`,
:data:`NOT_RUN` or :data:`KILLED`, and :func:`batch_stop` tells from those outcomes
whether (and by which signal) the batch was stopped.

A SIGINT after the first stop request (Ctrl-C twice, as in Dask or pytest) ends the batch
at once: :func:`run_stoppable` kills the workers (SIGKILL) and yields their jobs
killed (:func:`killed_by`, :data:`KILLED`), and :func:`mark_killed` words the batch's
interruption for that (exit 128 + SIGINT). A killed run's ``run.mcap`` ends at its last
whole chunk, without index or ``metrics.json``: ``analyzer recover`` writes an indexed
copy (:mod:`analyzer.log.recover`).

Every worker dies with the process that started it (:func:`die_with_parent`, the pool
initializer), so a hard kill of ``analyzer reproduce`` or ``analyzer sweep`` (SIGKILL,
a batch system's time limit) leaves no worker behind; the ``multiprocessing`` resource
tracker then ends on its own (its pipe closes with the last worker). Measured before:
such workers stayed, idle on a queue no one writes, and ignored SIGTERM (a stoppable
worker records it). On Linux the kernel kills a worker when the *thread* that started it
ends (``PR_SET_PDEATHSIG``): a pool must be fed from a thread that outlives it (the main
thread, here).
"""

from __future__ import annotations

import concurrent.futures
import concurrent.futures.process
import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from multiprocessing.process import BaseProcess
from typing import Any

from analyzer.errors import STOP_SIGNALS, AnalyzerError, BatchInterrupted

DONE, STOPPED, NOT_RUN, KILLED = "done", "stopped", "not run", "killed"
"""The outcome ``status`` of a job of a batch: finished, stopped by a signal, not started,
killed with its worker by an immediate stop (:func:`run_stoppable`)."""
POLL_S = 0.2
"""Seconds between two looks at the stop requests while a pool's jobs run."""
_HAVE_SIGMASK = hasattr(signal, "pthread_sigmask")  # POSIX
_WORKER_LIFE = contextlib.ExitStack()  # a stoppable worker's stop_requests block, never closed
_PR_SET_PDEATHSIG = 1  # prctl option, <linux/prctl.h>
PARENT_WATCH_S = 0.5
"""Seconds between two looks at the parent process id where ``prctl`` is unavailable."""
ORPHAN_EXIT = 128 + 9
"""Exit status of a worker that ends because its parent died (as if SIGKILLed: 9)."""


class WorkerKilled(AnalyzerError):  # noqa: N818 (an outcome, not a failure)
    """The exception of a job whose worker :func:`run_stoppable` killed (immediate stop).

    Attributes:
        signum: the signal that asked for the immediate stop (SIGINT).
    """

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(
            f"worker killed at once by a second {signal.Signals(signum).name}: its run.mcap "
            "ends at its last whole chunk, without metrics.json (analyzer recover)"
        )


def spawn_pool(workers: int, *, stoppable: bool = False) -> concurrent.futures.ProcessPoolExecutor:
    """A ``spawn``-context process pool of ``workers`` (at least 1) whose workers die with
    this process (:func:`die_with_parent`).

    Args:
        workers: number of worker processes.
        stoppable: workers record SIGINT and SIGTERM as stop requests for their whole life
            (see the module docstring); False: the signals act as usual in them.
    """
    ctx = multiprocessing.get_context("spawn")
    return concurrent.futures.ProcessPoolExecutor(
        max(1, workers), mp_context=ctx, initializer=_init_worker, initargs=(os.getpid(), stoppable)
    )


def _init_worker(parent: int, stoppable: bool) -> None:
    """Pool initializer: die with the process ``parent``; with ``stoppable``, record the
    stop signals (:func:`_record_stop_signals`)."""
    die_with_parent(parent)
    if stoppable:
        _record_stop_signals()


def die_with_parent(parent: int) -> str:
    """End this process (at once, no cleanup) when the process ``parent`` ends.

    On Linux the kernel sends SIGKILL (``prctl(PR_SET_PDEATHSIG)``); elsewhere a daemon
    thread looks every :data:`PARENT_WATCH_S` s whether this process was re-parented and
    then calls ``os._exit(ORPHAN_EXIT)``. A parent that died before the request was made
    is caught by a look right after it.

    Args:
        parent: the process id of the parent (taken in the parent: by the time this runs
            ``os.getppid()`` may already be another process).

    Returns:
        How: ``"prctl"`` or ``"watch"``.
    """
    how = "prctl" if _kill_me_with_parent() else "watch"
    if how == "watch":
        threading.Thread(
            target=_watch_parent, args=(parent,), name="analyzer-parent-watch", daemon=True
        ).start()
    if os.getppid() != parent:  # it died before prctl: no signal will come
        os._exit(ORPHAN_EXIT)
    return how


def _kill_me_with_parent() -> bool:
    """Ask the Linux kernel for SIGKILL when the parent ends; False where it cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl  # libc, already loaded
    except (OSError, AttributeError):
        return False
    return prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0


def _watch_parent(parent: int) -> None:
    """Exit this process (``os._exit``) once its parent is no longer ``parent``."""
    while os.getppid() == parent:
        time.sleep(PARENT_WATCH_S)
    os._exit(ORPHAN_EXIT)


def _record_stop_signals() -> None:
    """SIGINT and SIGTERM become stop requests, then are unblocked."""
    from analyzer.simulation.signals import stop_requests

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

    A call is handed to the pool only when a worker is free for it, in the order of
    ``arguments`` (a pool queues one more call than it has workers, which could then not
    be cancelled). ``stop`` is the caller's :func:`analyzer.simulation.signals.stop_requests`
    list, looked at every :data:`POLL_S` s. On its first request the signal is forwarded
    to the workers (it may have reached this process only) and the calls not handed over
    are yielded with a cancelled future; the calls in progress end on their own stop
    (``fn`` should look at its worker's stop requests before it starts and return at
    once). A consumer that stops iterating early stops the workers the same way (with
    SIGTERM).

    A SIGINT after the first request (:func:`stops_at_once`) kills the workers: the futures
    of the calls in progress are yielded with a :class:`WorkerKilled` exception
    (:func:`killed_by`). The generator returns once every worker has ended.
    """
    waiting = list(arguments)  # not handed to the pool yet
    with spawn_pool(workers, stoppable=True) as pool:
        running: dict[concurrent.futures.Future, Sequence[Any]] = {}
        stopping = killed = False
        try:
            while waiting or running:
                if not stop:
                    free = waiting[: max(0, workers - len(running))]
                    del waiting[: len(free)]
                    running.update(zip(submit_all(pool, fn, free), free, strict=True))
                finished, _ = concurrent.futures.wait(
                    running, timeout=POLL_S, return_when=concurrent.futures.FIRST_COMPLETED
                )
                ended = [(running.pop(f), _as_killed(f) if killed else f) for f in finished]
                if stop and not stopping:
                    stopping = True
                    forward_signal(pool, stop[0])
                    ended += [(a, _cancelled()) for a in waiting]
                    waiting.clear()
                if running and not killed and stops_at_once(stop):
                    killed = True
                    for process in worker_processes(pool):
                        process.kill()  # SIGKILL (a worker already ended is skipped)
                yield from ended
        finally:
            if running and not stopping:  # the consumer left early (an error, close())
                forward_signal(pool, signal.SIGTERM)


def _cancelled() -> concurrent.futures.Future:
    """A cancelled future: the one of a call never handed to the pool."""
    future: concurrent.futures.Future = concurrent.futures.Future()
    future.cancel()
    return future


def stops_at_once(stop: Sequence[int]) -> bool:
    """The stop requests ``stop`` ask for an immediate stop: a SIGINT came after the first
    request (Ctrl-C twice)."""
    return signal.SIGINT in stop[1:]


def _as_killed(future: concurrent.futures.Future) -> concurrent.futures.Future:
    """``future``, or a future holding :class:`WorkerKilled` when its worker was killed
    (the pool reports that as a broken pool)."""
    if future.cancelled() or not isinstance(
        future.exception(), concurrent.futures.process.BrokenProcessPool
    ):
        return future
    killed: concurrent.futures.Future = concurrent.futures.Future()
    killed.set_exception(WorkerKilled(signal.SIGINT))
    return killed


def killed_by(future: concurrent.futures.Future) -> int | None:
    """The signal of the immediate stop that killed the worker of the done ``future``
    (:func:`run_stoppable`), or None when it was not killed so."""
    if future.cancelled():
        return None
    exc = future.exception()
    return exc.signum if isinstance(exc, WorkerKilled) else None


def batch_stop(
    outcomes: Iterable[Mapping[str, Any]], signum: int | None
) -> tuple[int, dict[str, float], list[str]] | None:
    """How a batch whose jobs had ``outcomes`` was stopped, or None when every job
    finished and no signal (``signum``, the one this process caught) came.

    Each outcome has ``status`` and ``label``; a stopped one ``t_stop`` (s); one a
    worker stopped or skipped names its ``signum``. A job stopped or skipped without a
    signal to this process (one sent to a worker only) stops the batch too, with that
    worker's signal.

    A :data:`KILLED` job is in neither list (:func:`mark_killed` names it).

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


def mark_killed(stop: BatchInterrupted, outcomes: Iterable[Mapping[str, Any]]) -> BatchInterrupted:
    """``stop`` (the interruption of a batch, from :func:`batch_stop`), reworded when some
    of its ``outcomes`` are :data:`KILLED`: the message says the stop was immediate and
    names the runs killed, :attr:`~analyzer.errors.RunInterrupted.outcome` says what they
    left, the exit code is 128 + the signal of the immediate stop.

    Returns:
        ``stop`` itself (its type kept), with ``killed``: the labels of the killed jobs.
    """
    killed = [o for o in outcomes if o["status"] == KILLED]
    stop.killed = tuple(o["label"] for o in killed)
    if not killed:
        return stop
    stop.signum = int(killed[0]["signum"])
    name = signal.Signals(stop.signum).name
    stop.args = (
        f"{stop.command} stopped at once by a second {name}, workers killed: killed mid-run: "
        f"{', '.join(stop.killed)}; {stop.runs()}",
    )
    stop.outcome = (
        "the run.mcap of each killed run ends at its last whole chunk, without index or "
        "metrics.json ('analyzer recover RUN.mcap OUT.mcap' writes an indexed copy); "
        f"{stop.outcome}"
    )
    return stop
