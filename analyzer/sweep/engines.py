"""Where the runs of a sweep execute: one worker function, a process pool or a Dask cluster.

:func:`run_one` is the whole work of one row: it runs the case with the combination's values
applied through :func:`analyzer.simulation.prepare` and
:func:`~analyzer.simulation.run_prepared` (imported in :func:`run_loop` only, so the run
loop can move) into ``<sweep dir>/runs/<run id>/`` and reads back the
run's ``metrics.json``. It never raises for a failing run: the row gets ``status = error``
(a run that finished has the status of :func:`~analyzer.sweep.table.run_status`).

Engines yield one outcome per run as runs end (:func:`run_one`: ``status``
:data:`~analyzer.workers.DONE`, :data:`~analyzer.workers.STOPPED`,
:data:`~analyzer.workers.NOT_RUN` or, from a pool only, :data:`~analyzer.workers.KILLED`;
``label`` the run id, ``row`` the table row or None).
Each takes the caller's stop requests (:func:`analyzer.simulation.signals.stop_requests`):

* :func:`sequential_outcomes`: in this process (``--jobs 1``); a signal stops the run in
  progress after its step (it shares the caller's requests) and no other starts;
* :func:`pool_outcomes`: a stoppable ``spawn`` process pool
  (:func:`analyzer.workers.run_stoppable`; CasADi is not fork-safe once its plugins are
  loaded): the same in every worker, the signal forwarded when it reached the main only;
  a second SIGINT kills the workers (:data:`~analyzer.workers.KILLED`: an ``error`` row,
  the run's ``run.mcap`` cut at its last whole chunk, for ``analyzer recover``); the
  workers die with the sweep (a SIGKILL of it leaves none);
* :func:`dask_outcomes`: ``distributed.Client(address)``; workers must see the sweep folder
  (shared file system) and have the project installed. A worker that dies loses only its
  run: Dask reschedules it (``distributed.scheduler.allowed-failures``), then reports
  ``KilledWorker``, which becomes an ``error`` row. On a stop request the futures not
  finished are cancelled (:data:`~analyzer.workers.NOT_RUN`); Dask does not interrupt a run
  a worker has already started (it ends there, its result is dropped), and a signal to a
  Dask worker is Dask's to handle. The worker processes of a ``LocalCluster`` the caller
  made end on their own when the caller is SIGKILLed (``distributed`` exits a worker
  whose parent's pipe closes: measured, all gone within 2 s).
"""

from __future__ import annotations

import concurrent.futures
import json
import shutil
import tempfile
import time
import uuid
from collections.abc import Callable, Generator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analyzer.case import Case
from analyzer.errors import RunInterrupted
from analyzer.fileio import atomic_write_text
from analyzer.sweep.derived import derived_columns
from analyzer.sweep.table import flatten, run_status
from analyzer.workers import DONE, KILLED, NOT_RUN, POLL_S, STOPPED, killed_by, run_stoppable

RUNS_FOLDER = "runs"


@dataclass(frozen=True)
class RunJob:
    """One run of a sweep, as sent to a worker (picklable).

    Attributes:
        run: the run id (folder ``runs/<run>``).
        values: the swept key -> value of this run (copied into the row).
        case: the case with the values applied (validated).
        sweep_dir: absolute sweep folder (must be reachable from the worker).
        logs: keep ``run.mcap`` (False: ``--no-logs``, only ``metrics.json`` is kept).
        codegen: use generated C (the shared compile cache).
    """

    run: str
    values: dict[str, Any]
    case: Case
    sweep_dir: str
    logs: bool = True
    codegen: bool = True

    @property
    def run_dir(self) -> str:
        """The run's folder relative to the sweep folder (what ``run_prepared`` writes into)."""
        return f"{RUNS_FOLDER}/{self.run}/{self.case.name}"


def run_loop() -> tuple[Callable[..., Any], Callable[..., Any]]:
    """The one place the sweep imports the run loop: ``(prepare, run_prepared)``.

    ``prepare(case, codegen=...)`` validates a case against its model and controller and
    compiles its Functions (the cache); ``run_prepared(setup, out_root, progress=,
    figures=)`` writes ``out_root/<case name>/run.mcap`` and ``metrics.json``.
    """
    from analyzer.simulation import prepare, run_prepared

    return prepare, run_prepared


def error_row(job: RunJob, message: str) -> dict[str, Any]:
    """The row of a run that raised, was stopped by a signal, or whose worker died."""
    return {
        "run": job.run,
        **job.values,
        "status": "error",
        "error": message,
        "run_dir": job.run_dir,
    }


def outcome(
    job: RunJob, status: str, row: Mapping[str, Any] | None = None, **extra: Any
) -> dict[str, Any]:
    """The outcome of ``job`` (see the module docstring); ``extra``: ``signum``, ``t_stop``."""
    return {"status": status, "label": job.run, "row": None if row is None else dict(row), **extra}


def run_one(job: RunJob) -> dict[str, Any]:
    """Run one combination; its outcome, with its row (``status`` of
    :func:`~analyzer.sweep.table.run_status`, or error; metrics flattened) unless it did
    not start.

    The run folder ``<sweep dir>/runs/<run>/<case name>/`` holds ``run.mcap`` and
    ``metrics.json`` exactly as ``analyzer run`` writes them (no figures); with
    ``logs=False`` the run goes to a temporary folder and only ``metrics.json`` is kept.
    A SIGINT or SIGTERM caught before the run starts (the stop requests of the caller or
    of the pool worker, :func:`analyzer.simulation.signals.stop_requests`) skips it
    (:data:`NOT_RUN`, nothing written); one caught during the run stops it after the
    current step (:data:`STOPPED`: its files are written with ``"complete": false`` and
    its row is an error naming the signal and the time).
    """
    from analyzer.simulation.signals import stop_requests

    prepare, _ = run_loop()
    with stop_requests() as stop:
        try:
            setup = None if stop else prepare(job.case, codegen=job.codegen)
            if setup is None or stop:  # caught before the run, or while it was set up
                return outcome(job, NOT_RUN, signum=stop[0])
            metrics_text, tracking = _execute(job, setup)
        except RunInterrupted as exc:
            steps = int(getattr(exc.result, "steps", 0))
            row = error_row(job, f"{exc}; steps logged: {steps} (metrics.json complete: false)")
            return outcome(job, STOPPED, row, signum=exc.signum, t_stop=exc.t)
        except Exception as exc:  # a failing run is a row, not a crash of the sweep
            return outcome(job, DONE, error_row(job, f"{type(exc).__name__}: {exc}"))
    metrics = json.loads(metrics_text)
    status, error = run_status(metrics)
    row = {
        "run": job.run,
        **job.values,
        "status": status,
        "error": error,
        "run_dir": job.run_dir,
        **flatten(metrics),
        **derived_columns(metrics, tracking),
    }
    return outcome(job, DONE, row)


def _execute(job: RunJob, setup: Any) -> tuple[str, dict[str, dict[str, Any]]]:
    """Run ``job`` (prepared: ``setup``) into its folder; its ``metrics.json`` text and
    tracking errors.

    Raises:
        RunInterrupted: a signal stopped the run; its ``metrics.json`` is in its folder.
    """
    from analyzer.log import read_run
    from analyzer.metrics.tracking import tracking_error

    _, run_prepared = run_loop()
    root = Path(job.sweep_dir)
    final = root / job.run_dir
    if job.logs:
        shutil.rmtree(final, ignore_errors=True)  # an unfinished earlier attempt
        result = run_prepared(setup, final.parent, progress=False, figures=False)
        tracking = tracking_error(read_run(result.mcap).tasks)
        return (result.out_dir / "metrics.json").read_text(), tracking
    with tempfile.TemporaryDirectory(dir=root, prefix=".tmp-run-") as tmp:
        try:
            result = run_prepared(setup, Path(tmp), progress=False, figures=False)
            tracking = tracking_error(read_run(result.mcap).tasks)
        finally:  # a finished or stopped run (not one that raised before its metrics)
            _keep_metrics(Path(tmp) / job.case.name / "metrics.json", final)
    return (final / "metrics.json").read_text(), tracking


def _keep_metrics(source: Path, folder: Path) -> None:
    """Copy ``source`` (a ``metrics.json``) into ``folder`` when it exists."""
    if source.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(folder / "metrics.json", source.read_text())


def sequential_outcomes(jobs: Sequence[RunJob]) -> Generator[dict[str, Any], None, None]:
    """Run the jobs one after the other in this process (benchmarks, ``--jobs 1``).

    Inside the caller's :func:`~analyzer.simulation.signals.stop_requests` block,
    :func:`run_one` shares its requests: a signal stops the run in progress after its
    step and every later job is not run.
    """
    for job in jobs:
        yield run_one(job)


def pool_outcomes(
    jobs: Sequence[RunJob], workers: int, stop: Sequence[int] = ()
) -> Generator[dict[str, Any], None, None]:
    """Run the jobs on a stoppable spawn-context pool of ``workers``; yield outcomes as runs end.

    On the first stop request in ``stop`` the signal is forwarded to the workers and the
    queued runs are cancelled (:func:`analyzer.workers.run_stoppable`); closing the
    generator early does the same with SIGTERM. It returns once every worker has ended.
    """
    for (job,), future in run_stoppable(run_one, [(j,) for j in jobs], workers, stop):
        yield _pool_outcome(job, future)


def _pool_outcome(job: RunJob, future: concurrent.futures.Future) -> dict[str, Any]:
    """The outcome of a pool job whose future is done (cancelled: not started; its worker
    killed by an immediate stop: :data:`KILLED`, an error row)."""
    if future.cancelled():
        return outcome(job, NOT_RUN)
    signum = killed_by(future)
    if signum is not None:
        return outcome(job, KILLED, error_row(job, str(future.exception())), signum=signum)
    try:
        return future.result()
    except concurrent.futures.process.BrokenProcessPool as exc:
        return outcome(job, DONE, error_row(job, f"worker process died: {exc}"))


def dask_outcomes(
    jobs: Sequence[RunJob], address: Any, stop: Sequence[int] = ()
) -> Generator[dict[str, Any], None, None]:
    """Run the jobs on a Dask distributed cluster; yield outcomes as runs end.

    Args:
        jobs: the runs.
        address: a scheduler address (``tcp://HOST:PORT``) or a cluster object
            (``LocalCluster``, a dask-jobqueue cluster) accepted by ``distributed.Client``.
        stop: the caller's stop requests, looked at every :data:`~analyzer.workers.POLL_S`
            s; on the first one every future not finished is cancelled and yielded
            :data:`NOT_RUN` (a run a worker already started is not interrupted by Dask).
    """
    from distributed import Client

    with Client(address) as client:
        token = uuid.uuid4().hex[:8]  # a fresh key per sweep: never reuse another's result
        futures = client.map(run_one, jobs, key=[f"analyzer-run-{j.run}-{token}" for j in jobs])
        pending = dict(zip(futures, jobs, strict=True))
        try:
            while pending:
                finished = [f for f in pending if f.done()]
                for fut in finished:
                    yield _dask_outcome(pending.pop(fut), fut)
                if stop:
                    client.cancel(list(pending))
                    for fut in list(pending):
                        yield outcome(pending.pop(fut), NOT_RUN)
                elif not finished:
                    time.sleep(POLL_S)
        finally:
            if pending:  # the consumer left early
                client.cancel(list(pending))


def _dask_outcome(job: RunJob, future: Any) -> dict[str, Any]:
    """The outcome of a finished Dask future (an exception of its own: an error row)."""
    try:
        return future.result()
    except Exception as exc:  # KilledWorker, lost worker, ...
        return outcome(job, DONE, error_row(job, f"{type(exc).__name__}: {exc}"))


def wait_for_workers(address: str, n: int, timeout_s: float = 60.0) -> None:
    """Block until the Dask scheduler at ``address`` has ``n`` workers (tests, scripts)."""
    from distributed import Client

    with Client(address, set_as_default=False, timeout=timeout_s) as client:
        client.wait_for_workers(n, timeout=timeout_s)
