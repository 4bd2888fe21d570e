"""Command line: ``analyzer run | reproduce | report | recover | list | tasks | codegen | sweep``.

Errors the user can fix (a bad case, a bad URDF) print one line ``analyzer: error: ...``
and exit with status 2, without a traceback and without writing a partial result folder.
``analyzer reproduce`` exits with status 1 when a paper claim does not hold (after
writing the report), so CI keeps the reproduction honest. ``analyzer run`` exits with
status 1 when a run diverged (one line names the reason; the log holds every step before
it, :mod:`analyzer.simulation.envelope`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from analyzer.errors import AnalyzerError, RunInterrupted
from analyzer.fileio import os_error_message

if TYPE_CHECKING:
    from analyzer.log import RunData
    from analyzer.log.live import LiveView

DEFAULT_OUT = Path("results")
LIST_HEADER = ("name", "level", "controller", "transition", "steps", "description")
"""Columns of ``analyzer list``."""
DEFAULT_SWEEP_OUT = DEFAULT_OUT / "sweeps"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="analyzer",
        description="Continuous task transitions in prioritized robot control: run cases, "
        "log MCAP for Foxglove, measure continuity, priority violation and cost.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run one or more cases")
    run.add_argument("cases", nargs="+", help="case file paths or names in cases/")
    run.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output root (results/)")
    _common_run_flags(run)
    run.add_argument(
        "--live",
        action="store_true",
        help="serve the run to Foxglove over WebSocket while it runs (waits for a client)",
    )
    run.add_argument("--port", type=int, default=8765, help="--live: WebSocket port (8765)")
    run.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="--live: simulated s per wall s (1 = real time, 0 = as fast as possible)",
    )

    rep = sub.add_parser("reproduce", help="run every paper case and write REPORT.md")
    rep.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output root (results/)")
    rep.add_argument("--cases", nargs="*", default=None, help="only these cases")
    rep.add_argument(
        "--jobs", type=int, default=None, help="worker processes (default: the number of cores)"
    )
    rep.add_argument(
        "--no-refine",
        action="store_true",
        help="skip the runs at dt/2 (no continuity order: its claims are not measured)",
    )
    _common_run_flags(rep)

    report = sub.add_parser("report", help="recompute metrics from MCAP logs")
    report.add_argument("mcaps", nargs="+", type=Path, help="run.mcap files")
    report.add_argument("--json", action="store_true", help="print the metrics as JSON")

    rec = sub.add_parser(
        "recover", help="rewrite a truncated run.mcap (killed run) as an indexed MCAP"
    )
    rec.add_argument("source", type=Path, help="the truncated MCAP file")
    rec.add_argument("target", type=Path, help="the indexed MCAP file to write")

    sub.add_parser("list", help="list the shipped cases")

    sw = sub.add_parser(
        "sweep",
        help="run a case over a grid of values (process pool or Dask cluster)",
        description="Run every combination of a grid of case values. Exit 0: every row ok; "
        "1: some row is an error; 2: a bad sweep (nothing is run); 130 / 143: stopped by "
        "SIGINT / SIGTERM (the runs in progress finish their step, --resume runs the rest).",
    )
    sw.add_argument(
        "case_or_sweep",
        metavar="CASE_OR_SWEEP_FILE",
        help="a case (name or path) or a sweep file (sweeps/)",
    )
    sw.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="swept dotted key (dt, tasks.<task>.gain, schedule.1.duration, ...) and its "
        "values (TOML literals, bare words are strings); adds to or overrides the file's grid",
    )
    sw.add_argument(
        "--out", type=Path, default=DEFAULT_SWEEP_OUT, metavar="DIR", help="output root"
    )
    engine = sw.add_mutually_exclusive_group()
    engine.add_argument(
        "--jobs", type=int, default=None, metavar="N", help="pool workers (default: cores)"
    )
    engine.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler tcp://HOST:PORT"
    )
    sw.add_argument("--resume", action="store_true", help="run only missing or failed rows")
    sw.add_argument("--no-logs", action="store_true", help="keep metrics.json, not run.mcap")
    sw.add_argument("--quiet", action="store_true", help="no progress bar, no summary")

    tasks = sub.add_parser(
        "tasks", help="task reference: every task type with its keys, defaults, units, levels"
    )
    tasks.add_argument(
        "--markdown", action="store_true", help="print the README's Markdown table instead"
    )

    # `analyzer codegen ...` is handed to codegen_main's own parser by main() before this
    # parser runs (so that `analyzer codegen --help` is that parser's help); this entry
    # only lists it in `analyzer --help`.
    sub.add_parser(
        "codegen",
        help="export C code of a robot model (ROBOT or URDF) or of a case's controller step",
        add_help=False,
    )
    return p


def _common_run_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--no-codegen",
        action="store_true",
        help="use interpreted CasADi Functions instead of generated, compiled C",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``analyzer`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["codegen"]:  # its own parser: `codegen -h` prints that help, exit 0
        args = argparse.Namespace(command="codegen", args=argv[1:])
    else:
        args = _parser().parse_args(argv)
    try:
        return _dispatch(args)
    except RunInterrupted as exc:
        return _stopped(exc)
    except AnalyzerError as exc:
        print(f"analyzer: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. --out is a file, a folder is not writable, a full disk
        print(f"analyzer: error: {os_error_message(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "analyzer: interrupted (logs written so far are finished and readable)", file=sys.stderr
        )
        return 130


def _stopped(stop: RunInterrupted) -> int:
    """Print the one line of a run (or batch of runs) a signal stopped; its exit code."""
    print(f"analyzer: {stop}; {stop.outcome}", file=sys.stderr)
    return stop.exit_code


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "list":
        return _cmd_list()
    if args.command == "tasks":
        from analyzer.tasks.key_table import render_markdown, render_text

        print(render_markdown() if args.markdown else render_text(), end="")
        return 0
    if args.command == "run":
        return _cmd_run(args.cases, args)
    if args.command == "reproduce":
        from analyzer.reproduce import reproduce

        result = reproduce(
            args.out,
            cases=args.cases,
            codegen=not args.no_codegen,
            figures=not args.no_figures,
            progress=not args.quiet,
            jobs=args.jobs,
            refine=not args.no_refine,
        )
        for failure in result.failures:
            print(f"analyzer: claim does not hold: {failure}", file=sys.stderr)
        return 1 if result.failures else 0
    if args.command == "report":
        return _cmd_report(args.mcaps, as_json=args.json)
    if args.command == "recover":
        return _cmd_recover(args.source, args.target)
    if args.command == "sweep":
        return _cmd_sweep(args)
    if args.command == "codegen":
        from analyzer.export import codegen_main

        return codegen_main(list(args.args))
    raise AssertionError(args.command)


def _cmd_list() -> int:
    from analyzer.case import list_cases, load_case
    from analyzer.report.tables import text_table

    rows = []
    for path in list_cases():
        try:
            c = load_case(path)
            rows.append([c.name, c.level, c.controller, c.transition, str(c.steps), c.description])
        except AnalyzerError as exc:
            rows.append([path.stem, "-", "-", "-", "-", f"INVALID: {exc}"])
    print(text_table(LIST_HEADER, rows), end="")
    return 0


def _cmd_run(names: Sequence[str], args: argparse.Namespace) -> int:
    from analyzer.case import check_unique_names, load_case
    from analyzer.report import format_metrics_summary
    from analyzer.simulation import prepare, run_prepared

    # validate every case (and build its compiled functions) before running any
    cases = [load_case(n) for n in names]
    check_unique_names(cases)
    setups = [prepare(c, codegen=not args.no_codegen) for c in cases]
    from analyzer.tasks import task_notes

    for setup in setups:
        for note in task_notes(setup.tasks):
            print(f"{setup.case.name}: {note}", file=sys.stderr)
    diverged = 0
    for setup in setups:
        folder = Path(args.out) / setup.case.name
        if (folder / "run.mcap").exists() or (folder / "metrics.json").exists():
            print(f"{setup.case.name}: replacing the previous run in {folder}", file=sys.stderr)
        res = run_prepared(
            setup,
            args.out,
            progress=not args.quiet,
            figures=not args.no_figures,
            live=_live_view(args),
        )
        if res.diverged:  # one line, no metrics of a meaningless tail; exit 1 at the end
            diverged += 1
            print(
                f"{setup.case.name}: DIVERGED after {res.steps} steps: {res.divergence}; "
                f"{res.failed_steps} failed steps; log up to there -> {res.out_dir}",
                file=sys.stderr,
            )
            continue
        print(
            f"{setup.case.name}: {res.steps} steps in {res.wall_time_s:.1f} s "
            f"({res.steps_per_s:.0f} steps/s), {res.failed_steps} failed -> {res.out_dir}"
        )
        print(format_metrics_summary(dict(res.metrics or {})))
    return 1 if diverged else 0


def _live_view(args: argparse.Namespace) -> LiveView | None:
    """The live view of ``analyzer run --live`` (None without ``--live``)."""
    from analyzer.log.live import LiveView

    return LiveView(port=args.port, speed=args.speed) if args.live else None


def _cmd_sweep(args: argparse.Namespace) -> int:
    from analyzer.errors import CaseError
    from analyzer.sweep import load_spec, parse_set, run_sweep

    if args.jobs is not None and args.jobs < 1:
        raise CaseError(None, "--jobs", "a number of workers >= 1", args.jobs)
    spec = load_spec(args.case_or_sweep, [parse_set(s) for s in args.sets])
    result = run_sweep(
        spec,
        args.out,
        jobs=args.jobs,
        scheduler=args.scheduler,
        resume=args.resume,
        logs=not args.no_logs,
        progress=not args.quiet,
    )
    if result.stop is not None:
        return _stopped(result.stop)
    if not args.quiet:
        errors = [r for r in result.rows if r.get("status") != "ok"]  # any status but ok
        print(
            f"{spec.name}: {result.ran} runs in {result.wall_time_s:.1f} s"
            f" ({result.kept} kept), {len(errors)} errors -> {result.sweep_dir}"
        )
        for r in errors:
            print(f"  {r['run']}: {r['status']}: {r['error']}")
    return result.exit_code


def _cmd_report(mcaps: Sequence[Path], *, as_json: bool) -> int:
    from analyzer.log import read_run
    from analyzer.report import compare_table, format_metrics_summary
    from analyzer.simulation import run_metrics

    metrics = {}
    for path in mcaps:
        if not path.is_file():
            raise AnalyzerError(f"{path}: expected an existing run.mcap file")
        run = read_run(path)
        if run.steps == 0:
            cut = "" if run.complete else " (the file is truncated before its first whole chunk)"
            raise AnalyzerError(
                f"{path}: expected at least one complete logged step, found none{cut}"
            )
        if not run.complete:
            print(truncation_warning(run), file=sys.stderr)
        name = str(run.case.get("name", path.parent.name))
        metrics[name if name not in metrics else str(path)] = run_metrics(run)
    if as_json:
        print(json.dumps(metrics, indent=2, sort_keys=True))
    elif len(metrics) == 1:
        print(format_metrics_summary(next(iter(metrics.values()))))
    else:
        print(compare_table(metrics))
    return 0


def truncation_warning(run: RunData) -> str:
    """The one-line warning of ``analyzer report`` on a log without summary or index."""
    return (
        f"analyzer: warning: {run.path} is truncated (no summary or index: the run was "
        f"killed): {run.steps} complete steps recovered, up to t = {run.t[-1]:.6g} s; "
        f"'analyzer recover {run.path} OUT.mcap' writes an indexed copy"
    )


def _cmd_recover(source: Path, target: Path) -> int:
    from analyzer.log import read_run
    from analyzer.log.recover import recover

    rec = recover(source, target)
    steps = read_run(rec.target).steps
    state = "complete" if rec.complete else f"truncated, reading stopped at {rec.stopped}"
    print(
        f"{rec.target}: {rec.message_count} messages ({steps} complete steps), "
        f"{len(rec.metadata)} metadata, {len(rec.attachments)} attachments "
        f"recovered from {rec.source} ({state})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
