"""``analyzer sweep``: validate every combination, dispatch the runs, keep the table current.

Order of work (the contract of the command):

1. every combination is applied to the case and validated by the same reader as
   ``analyzer run`` (:meth:`Case.with_values`, then ``prepare``, which also compiles the
   generated C once per distinct Function into the shared cache, so workers only load
   it); a bad one raises :class:`CaseError` naming the key and the combination, before any
   folder exists;
2. with ``resume``, the rows of the earlier ``sweep.json`` with a finished status (``ok``,
   ``failed_steps``, ``diverged``: deterministic results) are kept
   and their runs are not touched; every other combination runs;
3. each row rewrites ``sweep.json`` and ``sweep.csv`` atomically, so a stop leaves a
   complete table of the rows that ran;
4. at the end, ``SWEEP.md`` and the figures (:mod:`analyzer.sweep.report`).

SIGINT and SIGTERM (to this process only or to its whole process group) stop the sweep
cleanly: the runs in progress finish their step, write their ``metrics.json``
(``"complete": false``) and ``run.mcap`` (unless ``logs`` is False) and become ``error``
rows naming the signal; the runs not started do not start and get no row (``--resume``
runs both kinds again); the table is written, ``SWEEP.md`` and the figures are not;
:attr:`SweepResult.stop` says what was stopped and not run
(:class:`~analyzer.errors.SweepInterrupted`, exit 128 + the signal). On a Dask cluster
the futures not finished are cancelled instead
(:func:`analyzer.sweep.engines.dask_outcomes`).

On a process pool a second SIGINT (Ctrl-C twice) ends the sweep at once: the workers are
killed, each run they had becomes an ``error`` row saying so (its ``run.mcap`` ends at its
last whole chunk, without ``metrics.json``: ``analyzer recover`` makes it indexed), and the
message says the stop was immediate (:func:`analyzer.workers.mark_killed`; exit 130).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analyzer.errors import CaseError, SweepInterrupted
from analyzer.sweep.engines import (
    RunJob,
    dask_outcomes,
    pool_outcomes,
    run_loop,
    sequential_outcomes,
)
from analyzer.sweep.spec import SweepSpec, apply, describe, expand, guilty_key
from analyzer.sweep.table import FINISHED, read_rows, write_table
from analyzer.workers import batch_stop, mark_killed

EXIT_OK, EXIT_ERRORS = 0, 1


@dataclass(frozen=True)
class SweepResult:
    """What a sweep did.

    Attributes:
        sweep_dir: the sweep folder.
        rows: the table, in grid order (the rows that ran only when stopped).
        ran: runs executed by this call (finished or stopped by a signal).
        kept: finished rows kept from an earlier call (``resume``).
        wall_time_s: time of the dispatch (validation excluded), s.
        stop: what a SIGINT or SIGTERM stopped and left not run (None: no signal).
    """

    sweep_dir: Path
    rows: tuple[Mapping[str, Any], ...]
    ran: int
    kept: int
    wall_time_s: float
    stop: SweepInterrupted | None = None

    @property
    def interrupted(self) -> bool:
        """A SIGINT or SIGTERM stopped the sweep."""
        return self.stop is not None

    @property
    def exit_code(self) -> int:
        """0 every row ok, 1 some row is an error, 128 + the signal when stopped (130
        SIGINT, 143 SIGTERM)."""
        if self.stop is not None:
            return self.stop.exit_code
        return EXIT_ERRORS if any(r.get("status") != "ok" for r in self.rows) else EXIT_OK


def sweep_jobs(
    spec: SweepSpec, sweep_dir: Path, *, logs: bool = True, codegen: bool = True
) -> list[RunJob]:
    """Every combination as a validated :class:`RunJob` (nothing is written but the C cache).

    Raises:
        CaseError: the first bad combination, naming the swept key (when the error is about
            one) and the whole combination.
    """
    prepare, _ = run_loop()
    jobs = []
    for combo in expand(spec):
        try:
            case = apply(spec, combo)
            prepare(case, codegen=codegen)
        except CaseError as exc:
            key = guilty_key(spec.case, combo.values, exc) or exc.key
            where = "" if key == exc.key else f"; case key {exc.key}"
            raise CaseError(
                spec.file or spec.case.file,
                key,
                f"{exc.expected} (combination {describe(combo.values)}{where})",
                exc.value,
            ) from None
        jobs.append(
            RunJob(combo.run, dict(combo.values), case, str(sweep_dir.resolve()), logs, codegen)
        )
    return jobs


def header(spec: SweepSpec) -> dict[str, Any]:
    """The ``sweep.json`` fields beside the rows."""
    return {
        "name": spec.name,
        "case": spec.case.name,
        "case_file": "" if spec.case.file is None else str(spec.case.file),
        "sweep_file": "" if spec.file is None else str(spec.file),
        "keys": list(spec.keys),
        "grid": {k: list(v) for k, v in spec.grid.items()},
    }


class _Progress:
    """One line on stderr: runs done / total and ETA (only on a terminal)."""

    def __init__(self, name: str, total: int, enabled: bool) -> None:
        self.name, self.total, self.done = name, total, 0
        self.enabled = enabled and total > 0 and sys.stderr.isatty()
        self.start = time.perf_counter()
        self._draw()

    def advance(self) -> None:
        self.done += 1
        self._draw()

    def _draw(self) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        eta = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        bar = "#" * (30 * self.done // self.total)
        sys.stderr.write(
            f"\r{self.name:<28} [{bar:<30}] {self.done}/{self.total} runs  ETA {eta:6.0f} s"
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\r" + " " * 90 + "\r")
            sys.stderr.flush()


def run_sweep(
    spec: SweepSpec,
    out_root: Path,
    *,
    jobs: int | None = None,
    scheduler: Any = None,
    resume: bool = False,
    logs: bool = True,
    progress: bool = True,
    codegen: bool = True,
    report: bool = True,
) -> SweepResult:
    """Run a sweep into ``out_root/<spec.name>/`` (see the module docstring).

    Args:
        spec: the sweep (:func:`analyzer.sweep.spec.load_spec`).
        out_root: parent of the sweep folder (``results/sweeps`` by default in the CLI).
        jobs: pool workers (default: the machine's cores; 1 runs in this process).
        scheduler: a Dask scheduler address or cluster object; replaces the pool.
        resume: keep the earlier table's finished rows and run only the others.
        logs: keep each run's ``run.mcap`` (``--no-logs``: False).
        progress: one progress bar for the sweep (on a terminal only).
        codegen: generated C (default) or interpreted CasADi Functions.
        report: write ``SWEEP.md`` and the figures at the end.

    Returns:
        The table and counts; a SIGINT or SIGTERM (see the module docstring) does not
        raise: :attr:`SweepResult.stop` names the signal and the runs stopped and not run.

    Raises:
        CaseError: a bad combination (nothing is run nor written).
    """
    from analyzer.simulation.signals import stop_requests

    sweep_dir = Path(out_root) / spec.name
    all_jobs = sweep_jobs(spec, sweep_dir, logs=logs, codegen=codegen)
    order = [j.run for j in all_jobs]
    previous = read_rows(sweep_dir) if resume else {}
    rows = {
        run: row
        for run, row in previous.items()
        if run in order and row.get("status") in FINISHED and (sweep_dir / row["run_dir"]).is_dir()
    }
    kept = len(rows)
    todo = [j for j in all_jobs if j.run not in rows]

    def table() -> tuple[Mapping[str, Any], ...]:
        return tuple(rows[r] for r in order if r in rows)

    write_table(sweep_dir, header(spec), spec.keys, table())
    bar = _Progress(spec.name, len(todo), progress)
    start, ran, outcomes = time.perf_counter(), 0, []
    with stop_requests() as stop:
        engine = _engine(todo, jobs, scheduler, stop)
        try:
            for outcome in engine:
                outcomes.append(outcome)
                if outcome["row"] is not None:
                    rows[outcome["label"]] = outcome["row"]
                    ran += 1
                    write_table(sweep_dir, header(spec), spec.keys, table())
                    bar.advance()
        finally:
            engine.close()
            bar.close()
            write_table(sweep_dir, header(spec), spec.keys, table())
    wall = time.perf_counter() - start
    outcomes.sort(key=lambda o: order.index(o["label"]))  # the message names them in grid order
    stopped = batch_stop(outcomes, stop[0] if stop else None)
    if stopped is not None:  # SWEEP.md and the figures are not rewritten from a partial set
        engine_name = "pool" if scheduler is None else "dask"
        info = SweepInterrupted(
            *stopped, table=sweep_dir / "sweep.csv", rows=len(table()), engine=engine_name
        )
        info = mark_killed(info, outcomes)
        return SweepResult(sweep_dir, table(), ran, kept, wall, info)
    if report:
        from analyzer.sweep.report import write_report

        write_report(sweep_dir, spec, table())
    return SweepResult(sweep_dir, table(), ran, kept, wall)


def _engine(
    todo: Sequence[RunJob], jobs: int | None, scheduler: Any, stop: Sequence[int]
) -> Generator[dict[str, Any], None, None]:
    """The outcomes of the runs ``todo`` on the engine chosen by ``jobs`` and ``scheduler``
    (see :func:`run_sweep`), stopped by the requests ``stop``."""
    if scheduler is not None:
        return dask_outcomes(todo, scheduler, stop)
    workers = jobs or os.cpu_count() or 1
    if workers == 1:
        return sequential_outcomes(todo)
    return pool_outcomes(todo, min(workers, max(1, len(todo))), stop)
