"""Where the runs of a sweep execute: one worker function, a process pool or a Dask cluster.

:func:`run_one` is the whole work of one row: it runs the case with the combination's values
applied through :func:`analyzer.simulation.run_case` (imported in :func:`run_loop`
only, so the run loop can move) into ``<sweep dir>/runs/<run id>/`` and reads back the
run's ``metrics.json``. It never raises for a failing run: the row gets ``status = error``.

Engines yield rows as runs finish:

* :func:`pool_rows`: ``concurrent.futures.ProcessPoolExecutor`` with the ``spawn`` context
  (:func:`analyzer.workers.spawn_pool`; CasADi is not fork-safe once its plugins are loaded);
* :func:`dask_rows`: ``distributed.Client(address)``; workers must see the sweep folder
  (shared file system) and have the project installed. A worker that dies loses only its
  run: Dask reschedules it (``distributed.scheduler.allowed-failures``), then reports
  ``KilledWorker``, which becomes an ``error`` row.
"""

from __future__ import annotations

import concurrent.futures
import json
import shutil
import tempfile
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analyzer.case import Case
from analyzer.sweep.derived import derived_columns
from analyzer.sweep.table import flatten
from analyzer.workers import spawn_pool, worker_processes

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
        """The run's folder relative to the sweep folder (what ``run_case`` writes into)."""
        return f"{RUNS_FOLDER}/{self.run}/{self.case.name}"


def run_loop() -> tuple[Callable[..., Any], Callable[..., Any]]:
    """The one place the sweep imports the run loop: ``(prepare, run_case)``.

    ``prepare(case, codegen=...)`` validates a case against its model and controller and
    compiles its Functions (the cache); ``run_case(case, out_root, codegen=, progress=,
    figures=)`` writes ``out_root/<case name>/run.mcap`` and ``metrics.json``.
    """
    from analyzer.simulation import prepare, run_case

    return prepare, run_case


def error_row(job: RunJob, message: str) -> dict[str, Any]:
    """The row of a run that raised (or whose worker died)."""
    return {
        "run": job.run,
        **job.values,
        "status": "error",
        "error": message,
        "run_dir": job.run_dir,
    }


def run_one(job: RunJob) -> dict[str, Any]:
    """Run one combination and return its row (``status`` ok or error, metrics flattened).

    The run folder ``<sweep dir>/runs/<run>/<case name>/`` holds ``run.mcap`` and
    ``metrics.json`` exactly as ``analyzer run`` writes them (no figures); with
    ``logs=False`` the run goes to a temporary folder and only ``metrics.json`` is kept.
    """
    from analyzer.log import read_run
    from analyzer.metrics.tracking import tracking_error

    _, run_case = run_loop()
    root = Path(job.sweep_dir)
    final = root / job.run_dir
    try:
        if job.logs:
            shutil.rmtree(final, ignore_errors=True)  # an unfinished earlier attempt
            result = run_case(
                job.case, final.parent, codegen=job.codegen, progress=False, figures=False
            )
            tracking = tracking_error(read_run(result.mcap).tasks)
            metrics_text = (result.out_dir / "metrics.json").read_text()
        else:
            with tempfile.TemporaryDirectory(dir=root, prefix=".tmp-run-") as tmp:
                result = run_case(
                    job.case, Path(tmp), codegen=job.codegen, progress=False, figures=False
                )
                tracking = tracking_error(read_run(result.mcap).tasks)
                metrics_text = (result.out_dir / "metrics.json").read_text()
            final.mkdir(parents=True, exist_ok=True)
            (final / "metrics.json").write_text(metrics_text)
    except Exception as exc:  # a failing run is a row, not a crash of the sweep
        return error_row(job, f"{type(exc).__name__}: {exc}")
    metrics = json.loads(metrics_text)
    return {
        "run": job.run,
        **job.values,
        "status": "ok",
        "error": "",
        "run_dir": job.run_dir,
        **flatten(metrics),
        **derived_columns(metrics, tracking),
    }


def sequential_rows(jobs: Sequence[RunJob]) -> Iterator[dict[str, Any]]:
    """Run the jobs one after the other in this process (benchmarks, ``--jobs 1``)."""
    for job in jobs:
        yield run_one(job)


def pool_rows(jobs: Sequence[RunJob], workers: int) -> Iterator[dict[str, Any]]:
    """Run the jobs on a spawn-context process pool of ``workers``; yield rows as they finish.

    Closing the generator (an interrupt) cancels the queued runs and terminates the workers.
    """
    pool = spawn_pool(workers)
    futures = {pool.submit(run_one, job): job for job in jobs}
    done = False
    try:
        for fut in concurrent.futures.as_completed(futures):
            try:
                yield fut.result()
            except concurrent.futures.process.BrokenProcessPool as exc:
                yield error_row(futures[fut], f"worker process died: {exc}")
        done = True
    finally:
        if done:
            pool.shutdown(wait=True)
        else:
            _terminate(pool)


def _terminate(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """Cancel queued runs and end the pool's worker processes (started by this sweep)."""
    processes = worker_processes(pool)
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        p.terminate()
    for p in processes:
        p.join(timeout=5)


def dask_rows(jobs: Sequence[RunJob], address: Any) -> Iterator[dict[str, Any]]:
    """Run the jobs on a Dask distributed cluster; yield rows as they finish.

    Args:
        jobs: the runs.
        address: a scheduler address (``tcp://HOST:PORT``) or a cluster object
            (``LocalCluster``, a dask-jobqueue cluster) accepted by ``distributed.Client``.
    """
    from distributed import Client, as_completed

    with Client(address) as client:  # as_completed looks the client up as the default
        token = uuid.uuid4().hex[:8]  # a fresh key per sweep: never reuse another's result
        futures = client.map(run_one, jobs, key=[f"analyzer-run-{j.run}-{token}" for j in jobs])
        by_key = {f.key: job for f, job in zip(futures, jobs, strict=True)}
        try:
            for fut in as_completed(futures):
                try:
                    yield fut.result()
                except Exception as exc:  # KilledWorker, lost worker, ...
                    yield error_row(by_key[fut.key], f"{type(exc).__name__}: {exc}")
        finally:
            client.cancel([f for f in futures if not f.done()])


def wait_for_workers(address: str, n: int, timeout_s: float = 60.0) -> None:
    """Block until the Dask scheduler at ``address`` has ``n`` workers (tests, scripts)."""
    from distributed import Client

    with Client(address, set_as_default=False, timeout=timeout_s) as client:
        client.wait_for_workers(n, timeout=timeout_s)
