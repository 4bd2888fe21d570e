"""Command line: ``analyzer run | reproduce | report | list | codegen | sweep``.

Errors the user can fix (a bad case, a bad URDF) print one line ``analyzer: error: ...``
and exit with status 2, without a traceback and without writing a partial result folder.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from analyzer.errors import AnalyzerError

DEFAULT_OUT = Path("results")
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

    rep = sub.add_parser("reproduce", help="run every paper case and write REPORT.md")
    rep.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output root (results/)")
    rep.add_argument("--cases", nargs="*", default=None, help="only these cases")
    rep.add_argument(
        "--jobs", type=int, default=None, help="worker processes (default: the number of cores)"
    )
    _common_run_flags(rep)

    report = sub.add_parser("report", help="recompute metrics from MCAP logs")
    report.add_argument("mcaps", nargs="+", type=Path, help="run.mcap files")
    report.add_argument("--json", action="store_true", help="print the metrics as JSON")

    sub.add_parser("list", help="list the shipped cases")

    sw = sub.add_parser(
        "sweep",
        help="run a case over a grid of values (process pool or Dask cluster)",
        description="Run every combination of a grid of case values. Exit 0: every row ok; "
        "1: some row is an error; 2: a bad sweep (nothing is run).",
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

    cg = sub.add_parser(
        "codegen",
        help="export C code of a robot model (ROBOT or URDF) or of a case's controller step",
        add_help=False,
    )
    cg.add_argument("args", nargs=argparse.REMAINDER)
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
    args = _parser().parse_args(argv)
    try:
        return _dispatch(args)
    except AnalyzerError as exc:
        print(f"analyzer: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. --out is a file, a folder is not writable
        print(f"analyzer: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "analyzer: interrupted (logs written so far are finished and readable)", file=sys.stderr
        )
        return 130


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "list":
        return _cmd_list()
    if args.command == "run":
        return _cmd_run(args.cases, args)
    if args.command == "reproduce":
        from analyzer.reproduce import reproduce

        reproduce(
            args.out,
            cases=args.cases,
            codegen=not args.no_codegen,
            figures=not args.no_figures,
            progress=not args.quiet,
            jobs=args.jobs,
        )
        return 0
    if args.command == "report":
        return _cmd_report(args.mcaps, as_json=args.json)
    if args.command == "sweep":
        return _cmd_sweep(args)
    if args.command == "codegen":
        from analyzer.codegen import codegen_main

        return codegen_main(list(args.args))
    raise AssertionError(args.command)


def _cmd_list() -> int:
    from analyzer.case import list_cases, load_case

    for path in list_cases():
        try:
            case = load_case(path)
            print(f"{case.name:<34} {case.level:<12} {case.controller:<18} {case.description}")
        except AnalyzerError as exc:
            print(f"{path.stem:<34} INVALID: {exc}")
    return 0


def _cmd_run(names: Sequence[str], args: argparse.Namespace) -> int:
    from analyzer.case import check_unique_names, load_case
    from analyzer.report import format_metrics_summary
    from analyzer.simulation import prepare, run_prepared

    # validate every case (and build its compiled functions) before running any
    cases = [load_case(n) for n in names]
    check_unique_names(cases)
    setups = [prepare(c, codegen=not args.no_codegen) for c in cases]
    for setup in setups:
        res = run_prepared(setup, args.out, progress=not args.quiet, figures=not args.no_figures)
        print(
            f"{setup.case.name}: {res.steps} steps in {res.wall_time_s:.1f} s "
            f"({res.steps_per_s:.0f} steps/s), {res.failed_steps} failed -> {res.out_dir}"
        )
        print(format_metrics_summary(dict(res.metrics or {})))
    return 0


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
    if result.interrupted:
        print(
            f"analyzer: interrupted: {len(result.rows)} finished rows in "
            f"{result.sweep_dir / 'sweep.csv'} (--resume runs the rest)",
            file=sys.stderr,
        )
        return result.exit_code
    if not args.quiet:
        errors = [r for r in result.rows if r.get("status") != "ok"]
        print(
            f"{spec.name}: {result.ran} runs in {result.wall_time_s:.1f} s"
            f" ({result.kept} kept), {len(errors)} errors -> {result.sweep_dir}"
        )
        for r in errors:
            print(f"  {r['run']}: {r['error']}")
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
            raise AnalyzerError(f"{path}: expected at least one complete logged step, found none")
        name = str(run.case.get("name", path.parent.name))
        metrics[name if name not in metrics else str(path)] = run_metrics(run)
    if as_json:
        print(json.dumps(metrics, indent=2, sort_keys=True))
    elif len(metrics) == 1:
        print(format_metrics_summary(next(iter(metrics.values()))))
    else:
        print(compare_table(metrics))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
