"""``analyzer reproduce``: run every paper case and write ``results/REPORT.md``.

This module runs the cases (at dt, and at dt/2 for the step refinement order) and writes
their ``metrics.json`` and ``reproduce.json``; the report is rendered by
:mod:`analyzer.report.reproduction`, a pure function of those files
(:func:`~analyzer.report.reproduction.build_report`), so a test can check that the
committed ``REPORT.md`` is exactly what they give.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analyzer.case import Case, check_unique_names, list_cases, load_case
from analyzer.errors import ReproductionInterrupted, RunInterrupted
from analyzer.fileio import atomic_write_text
from analyzer.report.contacts import write_contact_figures
from analyzer.report.reproduction import (
    REPORT_NAME,
    SUMMARY_NAME,
    build_report,
    claim_failures,
    load_metrics,
)
from analyzer.schedule import TIME_TOLERANCE
from analyzer.workers import (
    DONE,
    KILLED,
    NOT_RUN,
    STOPPED,
    batch_stop,
    killed_by,
    mark_killed,
    run_stoppable,
)


@dataclass(frozen=True)
class Reproduction:
    """What ``analyzer reproduce`` wrote and judged.

    Attributes:
        report: path of ``REPORT.md``.
        failures: ``case: claim`` of every claim that does not hold (or has a criterion
            and could not be measured); empty when every judged claim holds.
    """

    report: Path
    failures: tuple[str, ...]


def refined_case(case: Case) -> Case:
    """The case with its control period halved (dt/2), for the step refinement order.

    Raises:
        CaseError: a schedule time or transition end is not a multiple of dt/2 (the
            refined run would start the event at another step).
    """
    dt = case.dt / 2.0
    for i, e in enumerate(case.schedule):
        for key, value in (("t", e.t), ("duration", e.duration)):
            if abs(value / dt - round(value / dt)) * dt > TIME_TOLERANCE:
                raise case.error(f"schedule[{i}].{key}", f"a multiple of dt/2 = {dt:g} s", value)
    return dataclasses.replace(case, dt=dt, raw={**case.raw, "dt": dt})


def reproduce(
    out_root: Path,
    *,
    cases: Sequence[str] | None = None,
    codegen: bool = True,
    figures: bool = True,
    progress: bool = True,
    jobs: int | None = None,
    refine: bool = True,
) -> Reproduction:
    """Run the cases (default: every case in ``cases/``) and write ``REPORT.md``.

    Every case is validated (and its compiled functions built) before any runs; then the
    cases run in ``jobs`` worker processes (default: the number of cores, at most 2 on
    this project's machines), longest first. With ``refine`` each case also runs at dt/2
    (:func:`refined_case`, extra jobs of the same pool, logs in a temporary folder) and
    its ``metrics.json`` gets ``continuity.refinement`` (the order of every event window,
    :mod:`analyzer.metrics.refinement`) and its claims measured again. Each case is
    independent and deterministic, so the results do not depend on ``jobs``; only the
    wall time does. With ``figures``, each family of contact-transition runs also gets its
    figure (:func:`analyzer.report.contacts.write_contact_figures`, from the runs' logs).

    SIGINT and SIGTERM (to this process only or to its whole process group) stop it
    cleanly (:func:`_run_all`): every run in progress finishes its step and writes its log
    and ``metrics.json`` (``"complete": false``), the others do not start, and nothing
    else is written (the previous ``REPORT.md`` and ``reproduce.json`` stay).

    Returns:
        The report path and the claims that do not hold.

    Raises:
        ReproductionInterrupted: a signal stopped it; names the runs stopped and not run.
    """
    from analyzer.simulation import prepare

    paths = list(dict.fromkeys(load_case(c).file for c in cases)) if cases else list_cases()
    loaded = [load_case(p) for p in paths]
    check_unique_names(loaded)
    refined = [refined_case(c) for c in loaded] if refine else []
    for case in loaded:
        prepare(case, codegen=codegen)  # fail before writing anything; warms the C cache
    out_root = Path(out_root)
    out_root.mkdir(parents=True, exist_ok=True)
    jobs_list = [(c, str(out_root), figures, False) for c in loaded]
    jobs_list += [(c, "", False, True) for c in refined]  # in memory: no folder
    jobs_list.sort(key=lambda j: -j[0].steps)  # longest first
    args = [(c, root, codegen, fig, ref) for c, root, fig, ref in jobs_list]
    n_jobs = max(1, min(jobs or os.cpu_count() or 1, len(args)))
    t0 = time.perf_counter()
    done, signum = _run_all(args, n_jobs, progress)
    wall = time.perf_counter() - t0
    stop = interruption([done[_key(a)] for a in args], signum)
    if stop is not None:
        raise stop  # nothing more is written: REPORT.md and reproduce.json stay as they were
    names = [c.name for c in loaded]
    if refine:
        for case in loaded:
            add_refinement(
                out_root / case.name / "metrics.json",
                done[(case.name, False)],
                done[(case.name, True)],
                case.dt,
            )
    if figures:
        write_contact_figures(out_root, load_metrics(out_root, names))
    total_steps = sum(d["steps"] for d in done.values())
    summary = {
        "cases": names,
        "jobs": n_jobs,
        "refined": bool(refine),
        "wall_time_s": wall,
        "steps": total_steps,
        "steps_per_s": total_steps / wall if wall > 0 else None,
    }
    report = write_report(Path(out_root), names, summary)
    failures = claim_failures(load_metrics(out_root, names), refine)
    print(
        f"reproduce: {len(names)} cases{' (and at dt/2)' if refine else ''}, {total_steps} "
        f"steps in {wall:.1f} s ({n_jobs} processes) -> {report}; "
        + (f"{len(failures)} claims do not hold" if failures else "every judged claim holds")
    )
    return Reproduction(report, tuple(failures))


def _run_all(
    args: Sequence[tuple[Case, str, bool, bool, bool]], jobs: int, progress: bool
) -> tuple[dict[tuple[str, bool], dict[str, Any]], int | None]:
    """Run the jobs ``(case, out_root, codegen, figures, refined)`` (:func:`_run_one`), in
    this process (``jobs == 1``) or in a pool of ``jobs`` workers.

    SIGINT and SIGTERM stop the reproduction cleanly: the runs in progress finish their
    step and write their log and ``metrics.json`` (``"complete": false``), the jobs not
    started do not start. A signal that reached this process only is forwarded to the
    workers.

    Returns:
        The outcome of every job by ``(case name, refined)``, and the signal that stopped
        the reproduction (None when none came).
    """
    from analyzer.simulation.loop import stop_requests

    with stop_requests() as stop:
        if jobs == 1:
            done = {_key(a): _announce(_run_one(*a, progress=progress)) for a in args}
        else:
            done = _run_pooled(args, jobs, stop)
    return done, (stop[0] if stop else None)


def _key(job: Sequence[Any]) -> tuple[str, bool]:
    return (job[0].name, bool(job[4]))


def _announce(outcome: dict[str, Any]) -> dict[str, Any]:
    """Print the line of a job that ran (finished or stopped); returns ``outcome``."""
    if outcome["status"] != NOT_RUN:
        print(outcome["line"], flush=True)
    return outcome


def _run_pooled(
    args: Sequence[tuple[Case, str, bool, bool, bool]], jobs: int, stop: Sequence[int]
) -> dict[tuple[str, bool], dict[str, Any]]:
    """Run the jobs in a stoppable pool of ``jobs`` workers
    (:func:`analyzer.workers.run_stoppable`: on the first stop request the signal is
    forwarded to the workers and the jobs not started are cancelled)."""
    return {
        _key(job): _announce(_outcome(future, job))
        for job, future in run_stoppable(_run_one, args, jobs, stop)
    }


def _outcome(future: concurrent.futures.Future, job: Sequence[Any]) -> dict[str, Any]:
    """The result of a finished job's future (a cancelled one did not run; one whose
    worker a second SIGINT killed is :data:`KILLED`)."""
    label = _label(job[0].name, job[4])
    if future.cancelled():
        return {"status": NOT_RUN, "label": label}
    signum = killed_by(future)
    if signum is not None:
        return {"status": KILLED, "label": label, "signum": signum, "line": f"{label:<40} killed"}
    return future.result()


def write_report(out_root: Path, names: Sequence[str], summary: Mapping[str, Any]) -> Path:
    """Write ``reproduce.json`` (``summary``) and ``REPORT.md`` of the runs ``names``.

    Both files are replaced atomically (:func:`analyzer.fileio.atomic_write_text`): a
    reader, or a reproduction stopped half-way, sees the old report or the new one.

    Returns:
        The path of ``REPORT.md``.
    """
    atomic_write_text(out_root / SUMMARY_NAME, json.dumps(summary, indent=2) + "\n")
    report = out_root / REPORT_NAME
    atomic_write_text(report, build_report(out_root, names))
    return report


def _label(name: str, refined: bool) -> str:
    return f"{name} (dt/2)" if refined else name


def _run_one(
    case: Case,
    out_root: str,
    codegen: bool,
    figures: bool,
    refined: bool,
    progress: bool = False,
) -> dict[str, Any]:
    """Run one case (in a worker process, or in this one with ``--jobs 1``).

    A refined run (at dt/2) runs in memory: only its command enters the report. A SIGINT
    or SIGTERM caught before the run starts (:func:`analyzer.simulation.loop.
    stop_requests`, shared with the caller's or the worker's block) skips it; one caught
    during the run stops it after the current step (its log and ``metrics.json``, with
    ``"complete": false``, are written).

    Returns:
        ``status`` (:data:`DONE`, :data:`STOPPED` or :data:`NOT_RUN`) and ``label``; a run
        that ran also has its summary ``line`` and its ``steps``; a finished one the
        recorded times ``t`` (s) and ``command``; a stopped one ``signum`` and ``t_stop``
        (s, simulated time of its last step).
    """
    from analyzer.simulation import prepare, run_prepared
    from analyzer.simulation.loop import stop_requests

    label = _label(case.name, refined)
    out = None if refined else Path(out_root)
    with stop_requests() as stop:
        setup = None if stop else prepare(case, codegen=codegen)
        if setup is None or stop:
            return {"status": NOT_RUN, "label": label, "signum": stop[0]}
        try:
            res = run_prepared(setup, out, progress=progress, figures=figures and out is not None)
        except RunInterrupted as exc:
            return _stopped(label, exc)
    run = res.run
    line = (
        f"{label:<40} {res.steps:>6} steps {res.wall_time_s:6.1f} s "
        f"({res.steps_per_s:5.0f} steps/s) failed {res.failed_steps}"
    )
    return {
        "status": DONE,
        "label": label,
        "line": line,
        "steps": res.steps,
        "t": run.t,
        "command": run.command,
        "forces": {name: c.force for name, c in (getattr(run, "contacts", None) or {}).items()},
    }


def _stopped(label: str, stop: RunInterrupted) -> dict[str, Any]:
    """The outcome of a run a signal stopped (:class:`RunInterrupted` ``stop``)."""
    steps = int(getattr(stop.result, "steps", 0))
    return {
        "status": STOPPED,
        "label": label,
        "line": f"{label:<40} {steps:>6} steps, {stop}",
        "steps": steps,
        "signum": stop.signum,
        "t_stop": stop.t,
    }


def interruption(
    outcomes: Sequence[Mapping[str, Any]], signum: int | None
) -> ReproductionInterrupted | None:
    """The stop of a reproduction whose jobs had ``outcomes``, or None when every job
    finished and no signal (``signum``) came.

    A job stopped or skipped without a signal to this process (one sent to a worker
    only) stops the reproduction too, with that worker's signal
    (:func:`analyzer.workers.batch_stop`); jobs killed by a second SIGINT make it an
    immediate stop (:func:`analyzer.workers.mark_killed`).
    """
    stop = batch_stop(outcomes, signum)
    return None if stop is None else mark_killed(ReproductionInterrupted(*stop), outcomes)


def add_refinement(
    metrics_file: Path, coarse: Mapping[str, Any], fine: Mapping[str, Any], dt: float
) -> dict[str, Any]:
    """Add ``continuity.refinement`` to a case's ``metrics.json`` and measure its
    metrics-only claims again (the continuity order is one of them).

    Args:
        metrics_file: the ``metrics.json`` of the run at dt (rewritten).
        coarse, fine: ``t`` (s) and ``command`` arrays of the runs at dt and dt/2, and
            ``forces`` (each contact's (K, 3) force, N; optional): with contacts the
            refinement also gets ``contacts.<name>``, the same orders of each force.
        dt: control period of the run at dt (s).

    Returns:
        The updated metrics.
    """
    from analyzer.claims import remeasure_claims
    from analyzer.metrics.refinement import LEAD_S, refinement_orders, windows_from_events

    metrics = json.loads(metrics_file.read_text())
    windows = windows_from_events(metrics["continuity"]["events"])
    metrics["continuity"]["refinement"] = {
        "dt": dt,
        "dt_refined": dt / 2.0,
        "lead_s": LEAD_S,
        "events": refinement_orders(
            coarse["t"], coarse["command"], fine["t"], fine["command"], windows
        ),
    }
    forces = coarse.get("forces") or {}
    if forces:
        metrics["continuity"]["refinement"]["contacts"] = {
            name: refinement_orders(coarse["t"], f, fine["t"], fine["forces"][name], windows)
            for name, f in forces.items()
        }
    metrics["paper_claims"] = remeasure_claims(metrics.get("paper_claims", []), metrics)
    atomic_write_text(metrics_file, json.dumps(metrics, indent=2, sort_keys=True) + "\n")
    return metrics
