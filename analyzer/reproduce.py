"""``analyzer reproduce``: run every paper case and write ``results/REPORT.md``.

The report is a pure function of the ``metrics.json`` files it names
(:func:`build_report`), so a test can check that the committed ``REPORT.md`` is exactly
what those files give.
"""

from __future__ import annotations

import concurrent.futures
import json
import multiprocessing
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from analyzer.case import check_unique_names, list_cases, load_case
from analyzer.fileio import atomic_write_text

PAPERS = {
    "Lee 2012": "Lee, Mansard, Park 2012 — intermediate desired values (IDV), velocity level",
    "Kim 2019": "Kim et al. 2019 — continuous task transitions in HQP cascades",
}


def reproduce(
    out_root: Path,
    *,
    cases: Sequence[str] | None = None,
    codegen: bool = True,
    figures: bool = True,
    progress: bool = True,
    jobs: int | None = None,
) -> Path:
    """Run the cases (default: every case in ``cases/``) and write ``REPORT.md``.

    Every case is validated (and its compiled functions built) before any runs; then the
    cases run in ``jobs`` worker processes (default: the number of cores, at most 2 on
    this project's machines), longest first. Each case is independent and deterministic,
    so the results do not depend on ``jobs``; only the wall time does.

    Returns:
        The path of the written report.
    """
    from analyzer.simulation import prepare

    paths = list(dict.fromkeys(load_case(c).file for c in cases)) if cases else list_cases()
    loaded = [load_case(p) for p in paths]
    check_unique_names(loaded)
    for case in loaded:
        prepare(case, codegen=codegen)  # fail before writing anything; warms the C cache
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(loaded)))
    order = sorted(range(len(loaded)), key=lambda i: -loaded[i].steps)
    args = [(str(loaded[i].file), str(out_root), codegen, figures) for i in order]
    t0 = time.perf_counter()
    done: list[dict[str, Any]] = []
    if jobs == 1:
        for a in args:
            done.append(_run_one(*a, progress=progress))
            print(done[-1]["line"], flush=True)
    else:
        ctx = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(jobs, mp_context=ctx) as pool:
            futures = [pool.submit(_run_one, *a) for a in args]
            for f in concurrent.futures.as_completed(futures):
                done.append(f.result())
                print(done[-1]["line"], flush=True)
    wall = time.perf_counter() - t0
    names = [c.name for c in loaded]
    total_steps = sum(d["steps"] for d in done)
    summary = {
        "cases": names,
        "jobs": jobs,
        "wall_time_s": wall,
        "steps": total_steps,
        "steps_per_s": total_steps / wall if wall > 0 else None,
    }
    report = write_report(Path(out_root), names, summary)
    print(
        f"reproduce: {len(names)} cases, {total_steps} steps in {wall:.1f} s "
        f"({jobs} processes) -> {report}"
    )
    return report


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


def _run_one(
    case_file: str, out_root: str, codegen: bool, figures: bool, progress: bool = False
) -> dict[str, Any]:
    """Run one case (in a worker process); returns a summary line and the step count."""
    from analyzer.simulation import run_case

    res = run_case(
        load_case(case_file), Path(out_root), codegen=codegen, progress=progress, figures=figures
    )
    line = (
        f"{res.name:<34} {res.steps:>6} steps {res.wall_time_s:6.1f} s "
        f"({res.steps_per_s:5.0f} steps/s) failed {res.failed_steps}"
    )
    return {"line": line, "steps": res.steps}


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


def build_report(out_root: Path, names: Sequence[str]) -> str:
    """The Markdown report of the runs ``names`` from their ``metrics.json`` files only."""
    metrics: dict[str, Mapping[str, Any]] = {}
    for name in names:
        metrics[name] = json.loads((out_root / name / "metrics.json").read_text())
    summary_path = out_root / "reproduce.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    lines = [
        "# Reproduction report",
        "",
        "Generated by `analyzer reproduce` (see README) from the `metrics.json` files listed",
        "at the end; `tests/test_reproduce.py` checks that this file is exactly what they give.",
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
            "logs and figures included).",
            "",
        ]
    for paper, title in [*PAPERS.items(), ("Other", "Other cases")]:
        rows = [
            (n, m)
            for n, m in metrics.items()
            if _paper_of(m.get("case", {}).get("paper_source", "")) == paper
        ]
        if not rows:
            continue
        lines += [
            f"## {title}",
            "",
            "| case | claim | paper | measured | figure |",
            "|---|---|---|---|---|",
        ]
        for name, m in rows:
            src = m["case"].get("paper_source", "")
            claims = m.get("paper_claims", [])
            fig = f"[figure]({name}/command.png)"
            if not claims:
                lines.append(f"| {name} | {src} | | | {fig} |")
            for c in claims:
                unit = f" {c['unit']}" if c.get("unit") else ""
                lines.append(
                    f"| {name} | {c['claim']} ({src}) | {c['paper']} | "
                    f"{_fmt(c['measured'])}{unit} | {fig} |"
                )
        lines.append("")
    lines += [
        "## All runs",
        "",
        "| case | controller | transition | level | steps | failed | jump ratio | "
        "max jump | max priority violation | median step µs | p99 step µs | QPs/step |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in metrics.items():
        c, cont, tim = m["case"], m["continuity"], m["timing"]
        pv = [
            v["max"] for v in m.get("priority_violation", {}).values() if v.get("max") is not None
        ]
        lines.append(
            f"| {name} | {c['controller']} | {c['transition']} | {c['level']} | {m['steps']} | "
            f"{m['failed_steps']['count']} | {_fmt(cont.get('jump_ratio'))} | "
            f"{_fmt(cont.get('max_command_jump'))} | {_fmt(max(pv) if pv else None)} | "
            f"{_fmt(1e6 * tim['median_s'])} | {_fmt(1e6 * tim['p99_s'])} | "
            f"{tim['qp_count_min']}–{tim['qp_count_max']} |"
        )
    lines += ["", "Sources:", ""] + [f"- `{n}/metrics.json`" for n in metrics] + [""]
    return "\n".join(lines)
