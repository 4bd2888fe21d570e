"""``analyzer reproduce``: run every paper case and write ``results/REPORT.md``.

The report is a pure function of the ``metrics.json`` files it names
(:func:`build_report`), so a test can check that the committed ``REPORT.md`` is exactly
what those files give.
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
from analyzer.claims import Verdict, failing, judge_all, kim_qp_count
from analyzer.errors import ReproductionInterrupted, RunInterrupted
from analyzer.fileio import atomic_write_text
from analyzer.schedule import TIME_TOLERANCE
from analyzer.workers import DONE, NOT_RUN, STOPPED, batch_stop, run_stoppable

PAPERS = {
    "Lee 2012": "Lee, Mansard, Park 2012 — intermediate desired values (IDV), velocity level",
    "Kim 2019": "Kim et al. 2019 — continuous task transitions in HQP cascades",
}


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
    wall time does.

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
    """The result of a finished job's future (a cancelled one did not run)."""
    if future.cancelled():
        return {"status": NOT_RUN, "label": _label(job[0].name, job[4])}
    return future.result()


def write_report(out_root: Path, names: Sequence[str], summary: Mapping[str, Any]) -> Path:
    """Write ``reproduce.json`` (``summary``) and ``REPORT.md`` of the runs ``names``.

    Both files are replaced atomically (:func:`analyzer.fileio.atomic_write_text`): a
    reader, or a reproduction stopped half-way, sees the old report or the new one.

    Returns:
        The path of ``REPORT.md``.
    """
    atomic_write_text(out_root / "reproduce.json", json.dumps(summary, indent=2) + "\n")
    report = out_root / "REPORT.md"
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
    (:func:`analyzer.workers.batch_stop`).
    """
    stop = batch_stop(outcomes, signum)
    return None if stop is None else ReproductionInterrupted(*stop)


def add_refinement(
    metrics_file: Path, coarse: Mapping[str, Any], fine: Mapping[str, Any], dt: float
) -> dict[str, Any]:
    """Add ``continuity.refinement`` to a case's ``metrics.json`` and measure its
    metrics-only claims again (the continuity order is one of them).

    Args:
        metrics_file: the ``metrics.json`` of the run at dt (rewritten).
        coarse, fine: ``t`` (s) and ``command`` arrays of the runs at dt and dt/2.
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
    metrics["paper_claims"] = remeasure_claims(metrics.get("paper_claims", []), metrics)
    atomic_write_text(metrics_file, json.dumps(metrics, indent=2, sort_keys=True) + "\n")
    return metrics


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if value is None:
        return "–"
    return str(value)


def _paper_of(source: str) -> str:
    return next((key for key in PAPERS if source.startswith(key)), "Other")


KIM_TIMING_MS = {"with": 0.37, "without": 0.23}
"""Kim 2019 Sec. V-B: mean controller time per step during the swap scenario (0.37 ±
0.13 ms) and of the plain 3-task HQP (0.23 ± 0.14 ms); C++ qpOASES, i7 4.2 GHz."""

JUMP_RATIO_NOTE = (
    "The jump ratio (largest jump inside the event windows over the 99th percentile of "
    "the jumps outside) is kept as a secondary number: it divides by how much the "
    "command moves between events, so a smooth transition of a command that sits still "
    "between events scores ≫ 1 (and a case without events has none). The continuity "
    "order does not depend on the rest of the run: about 1 when the largest jump in "
    "the window halves with dt (continuous), about 0 when it stays (a jump)."
)


def load_metrics(out_root: Path, names: Sequence[str]) -> dict[str, dict[str, Any]]:
    """The ``metrics.json`` of each run name under ``out_root``."""
    return {n: json.loads((Path(out_root) / n / "metrics.json").read_text()) for n in names}


def verdicts(metrics: Mapping[str, Mapping[str, Any]]) -> dict[str, list[Verdict]]:
    """The verdict of every claim of every run (:func:`analyzer.claims.judge_all`)."""
    return judge_all({n: m.get("paper_claims", []) for n, m in metrics.items()})


def claim_failures(metrics: Mapping[str, Mapping[str, Any]], refined: bool = True) -> list[str]:
    """``case: claim (criterion)`` of every claim that fails (:func:`analyzer.claims.failing`;
    ``refined`` False: the runs at dt/2 were not made)."""
    out = []
    for name, vs in verdicts(metrics).items():
        for claim, v in zip(metrics[name].get("paper_claims", []), vs, strict=True):
            if failing(claim, v, refined):
                out.append(f"{name}: {claim['claim']} ({v.criterion}: {v.text})")
    return out


def _claims_section(title: str, rows: Mapping[str, Mapping[str, Any]], judged) -> list[str]:
    lines = [
        f"## {title}",
        "",
        "| case | claim | paper | criterion | measured | verdict | figure |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, m in rows.items():
        src = m["case"].get("paper_source", "")
        fig = f"[figure]({name}/command.png)"
        claims = m.get("paper_claims", [])
        if not claims:
            lines.append(f"| {name} | {src} | | | | | {fig} |")
        for c, v in zip(claims, judged[name], strict=True):
            unit = f" {c['unit']}" if c.get("unit") and c.get("measured") is not None else ""
            lines.append(
                f"| {name} | {c['claim']} ({src}) | {c['paper']} | {v.criterion or '–'} | "
                f"{_fmt(c['measured'])}{unit} | **{v.text}** | {fig} |"
            )
    return [*lines, ""]


def _refinement_section(metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    lines = [
        "## Continuity by step refinement",
        "",
        "Each case also ran at dt/2; per event window J(h) is the largest per-step command "
        "jump ‖u_k − u_{k−1}‖∞ inside the window (from "
        f"{_fmt(_lead(metrics))} s before the event to its end + margin) of the run at "
        "step h, and order = log2(J(dt) / J(dt/2)) (`analyzer/metrics/refinement.py`). "
        + JUMP_RATIO_NOTE,
        "",
        "| case | event | window [s] | J(dt) | J(dt/2) | order | jump ratio of the case |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, m in metrics.items():
        ref = m["continuity"].get("refinement")
        ratio = _fmt(m["continuity"].get("jump_ratio"))
        if ref is None:
            lines.append(f"| {name} | not refined | | | | | {ratio} |")
            continue
        if not ref["events"]:
            lines.append(f"| {name} | no event | | | | | {ratio} |")
        for e in ref["events"]:
            order = _fmt(e["order"]) if e["order"] is not None else f"– ({e['reason']})"
            lines.append(
                f"| {name} | {e['kind']} at {e['t']:g} s | {e['t']:g}–{e['window_end']:g} | "
                f"{_fmt(e['jump_dt'])} | {_fmt(e['jump_dt2'])} | {order} | {ratio} |"
            )
    return [*lines, ""]


def _lead(metrics: Mapping[str, Mapping[str, Any]]) -> Any:
    refs = [m["continuity"].get("refinement") for m in metrics.values()]
    return next((r["lead_s"] for r in refs if r), None)


def _timing_section(kim: Mapping[str, Mapping[str, Any]]) -> list[str]:
    w, wo = KIM_TIMING_MS["with"], KIM_TIMING_MS["without"]
    lines = [
        "## Step time with a transition in progress (Kim 2019 Sec. V-B)",
        "",
        f"Kim 2019 reports a mean of {w} ms per step during its swap scenario and {wo} ms "
        f"for the plain 3-task HQP (ratio {w / wo:.2f}; C++ qpOASES on an i7 at 4.2 GHz). "
        "Ours: the median controller time of the steps inside an event (schedule "
        "transition or activation in transit, without the window margin) over the median "
        "of the other steps of the SAME run (`timing.transition`). The absolute times "
        "are from a different machine and implementation (Python loop, generated C, the "
        "machine above): only the ratio compares.",
        "",
        "| case | steps in transition | median in transition [ms] | median without [ms] | "
        "ratio | paper ratio | paper [ms] (different machine) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, m in kim.items():
        tr = m["timing"].get("transition") or {}
        ratio = _fmt(tr.get("ratio")) if tr.get("ratio") is not None else f"– ({tr.get('reason')})"
        lines.append(
            f"| {name} | {tr.get('steps_in', '–')} | {_ms(tr.get('median_in_s'))} | "
            f"{_ms(tr.get('median_out_s'))} | {ratio} | {w / wo:.2f} | {w} / {wo} |"
        )
    return [*lines, ""]


def _ms(x: Any) -> str:
    return "–" if x is None else f"{1e3 * x:.3f}"


def _stack(stack: Sequence[Sequence[str]]) -> str:
    return " < ".join("+".join(level) for level in stack)


def _qp_section(metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    lines = [
        "## QPs per step during the transitions (Kim 2019 Sec. III)",
        "",
        "The paper's count for the event's stacks (n tasks, k the 1-based level; Ta < Tb: "
        "Ta has the higher priority) beside the largest count logged in `/analyzer/solver` "
        "while the transition is in progress (`schedule_events`, or the window of a "
        "state-driven activation). Our counts are lower for swaps of equality tasks: "
        "references stop after the swapped pair (`analyzer/controllers/hqp/transitions.py`).",
        "",
        "| case | event | stacks | paper's formula | paper | logged QPs/step |",
        "|---|---|---|---|---|---|",
    ]
    for name, m in metrics.items():
        if m["case"].get("controller") != "hqp" or m["case"].get("transition") != "hqp":
            continue
        for e in m.get("schedule_events", []):
            formula, value = kim_qp_count(e["kind"], e["old"], e["new"])
            lines.append(
                f"| {name} | {e['kind']} at {e['t']:g} s | {_stack(e['old'])} → "
                f"{_stack(e['new'])} | {formula} | {_fmt(value)} | {_fmt(e['qp_count_max'])} |"
            )
        for e in m["continuity"].get("events", []):
            kinds = set(e["kind"].split("+"))
            if kinds <= {"activation", "deactivation"}:
                formula, _ = kim_qp_count(e["kind"], [], [])
                lines.append(
                    f"| {name} | {e['kind']} at {e['t']:.4g} s | {e['label']} | "
                    f"{formula} | – | {_fmt(e['qp_count_max'])} |"
                )
    return [*lines, ""]


def build_report(out_root: Path, names: Sequence[str]) -> str:
    """The Markdown report of the runs ``names`` from their ``metrics.json`` files only."""
    metrics = load_metrics(out_root, names)
    judged = verdicts(metrics)
    summary_path = out_root / "reproduce.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    lines = [
        "# Reproduction report",
        "",
        "Generated by `analyzer reproduce` (see README) from the `metrics.json` files listed",
        "at the end; `tests/test_reproduce.py` checks that this file is exactly what they give.",
        "Each claim is judged by its criterion (declared with the claim in the case file); "
        "`analyzer reproduce` exits with status 1 when one does not hold.",
        "",
    ]
    env = next(iter(metrics.values()), {}).get("environment", {})
    if env:
        lines += [
            f"Machine: {env.get('cpu', '?')}, {env.get('cores', '?')} cores; "
            f"casadi {env.get('casadi', '?')}, Python {env.get('python', '?')}.",
            "",
        ]
    if summary:
        lines += [
            f"Whole run: {summary['steps']} control steps in "
            f"{summary['wall_time_s']:.1f} s ({summary['steps_per_s']:.0f} steps/s, "
            "logs and figures included"
            + (", runs at dt/2 included" if summary.get("refined") else "")
            + ").",
            "",
        ]
    failures = claim_failures(metrics)
    total = sum(len(m.get("paper_claims", [])) for m in metrics.values())
    holding = sum(v.holds is True for vs in judged.values() for v in vs)
    lines += [f"Verdicts: {holding} of {total} claims hold."]
    lines += ["", *[f"- does not hold: {f}" for f in failures], ""] if failures else [""]
    by_paper: dict[str, dict[str, Mapping[str, Any]]] = {}
    for n, m in metrics.items():
        by_paper.setdefault(_paper_of(m.get("case", {}).get("paper_source", "")), {})[n] = m
    for paper, title in [*PAPERS.items(), ("Other", "Other cases")]:
        if by_paper.get(paper):
            lines += _claims_section(title, by_paper[paper], judged)
    lines += _refinement_section(metrics)
    if by_paper.get("Kim 2019"):
        lines += _timing_section(by_paper["Kim 2019"])
    lines += _qp_section(metrics)
    lines += _all_runs_section(metrics)
    lines += ["", "Sources:", ""] + [f"- `{n}/metrics.json`" for n in metrics] + [""]
    return "\n".join(lines)


def _min_order(m: Mapping[str, Any]) -> Any:
    ref = m["continuity"].get("refinement") or {}
    orders = [e["order"] for e in ref.get("events", []) if e.get("order") is not None]
    return min(orders) if orders else None


def _all_runs_section(metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    lines = [
        "## All runs",
        "",
        "| case | controller | transition | level | steps | failed | min continuity order | "
        "jump ratio | max jump | max priority violation | median step µs | p99 step µs | "
        "QPs/step |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in metrics.items():
        c, cont, tim = m["case"], m["continuity"], m["timing"]
        pv = [
            v["max"] for v in m.get("priority_violation", {}).values() if v.get("max") is not None
        ]
        lines.append(
            f"| {name} | {c['controller']} | {c['transition']} | {c['level']} | {m['steps']} | "
            f"{m['failed_steps']['count']} | {_fmt(_min_order(m))} | "
            f"{_fmt(cont.get('jump_ratio'))} | "
            f"{_fmt(cont.get('max_command_jump'))} | {_fmt(max(pv) if pv else None)} | "
            f"{_fmt(1e6 * tim['median_s'])} | {_fmt(1e6 * tim['p99_s'])} | "
            f"{tim['qp_count_min']}–{tim['qp_count_max']} |"
        )
    return lines
