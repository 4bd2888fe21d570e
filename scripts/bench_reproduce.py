"""The whole-reproduction section of results/BENCH.md: wall time, logging share, peak RSS.

Run alone (``--out FILE`` also writes it; ``--quick`` skips both runs, as ``bench.py
--quick`` does)::

    python scripts/bench_reproduce.py [--quick] [--out FILE]

``analyzer reproduce`` (every shipped case, logs and figures on) into a temporary folder,
then ``analyzer run`` of the case with the most control steps, each the only child of a
fresh interpreter that reports its wall time and peak RSS (``ru_maxrss``).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchlib import Settings, table, table_main

TITLE = "Whole reproduction, memory, logging"
CASE_COLUMNS = ("case", "steps", "loop s", "controller s", "log s", "median controller µs")


@dataclass(frozen=True)
class WholeRuns:
    """What the section reports.

    Attributes:
        reproduce: ``run`` (wall_s, maxrss_kib of ``analyzer reproduce``), ``summary``
            (its reproduce.json) and ``cases`` (per case: steps, loop / log / controller
            s, median controller µs, from its metrics.json).
        rss: the longest case's ``case``, ``steps``, ``wall_s`` and ``maxrss_kib``.
    """

    reproduce: dict[str, Any]
    rss: dict[str, Any]


RSS_WRAPPER = (
    "import json, resource, subprocess, sys, time; t = time.perf_counter(); "
    "rc = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL).returncode; "
    "print(json.dumps({'rc': rc, 'wall_s': time.perf_counter() - t, "
    "'maxrss_kib': resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss}))"
)
"""Runs one command as the only child of a fresh interpreter and prints its peak RSS."""


def run_measured(command: Sequence[str]) -> dict[str, Any]:
    """Wall time, exit status and peak RSS (ru_maxrss of the only child) of ``command``."""
    done = subprocess.run(
        [sys.executable, "-c", RSS_WRAPPER, *command], capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def reproduce_info() -> dict[str, Any]:
    """``analyzer reproduce`` into a temporary folder: its summary, logging share, RSS."""
    with tempfile.TemporaryDirectory(prefix="bench-reproduce-") as tmp:
        run = run_measured(
            [sys.executable, "-m", "analyzer.cli", "reproduce", "--out", tmp, "--quiet"]
        )
        summary = json.loads((Path(tmp) / "reproduce.json").read_text())
        cases = []
        for name in summary["cases"]:
            metrics = json.loads((Path(tmp) / name / "metrics.json").read_text())
            cases.append(
                {
                    "name": name,
                    "steps": metrics["steps"],
                    "wall_time_s": metrics["wall_time_s"],
                    "log_time_s": metrics["log_time_s"],
                    "median_step_us": 1e6 * metrics["timing"]["median_s"],
                    "controller_s": metrics["timing"]["mean_s"] * metrics["steps"],
                }
            )
    return {"run": run, "summary": summary, "cases": cases}


def longest_case_rss() -> dict[str, Any]:
    """Peak RSS of ``analyzer run`` on the shipped case with the most control steps."""
    from analyzer.case import list_cases, load_case

    cases = [load_case(p) for p in list_cases()]
    longest = max(cases, key=lambda c: (c.steps, c.transition != "abrupt"))
    with tempfile.TemporaryDirectory(prefix="bench-rss-") as tmp:
        run = run_measured(
            [sys.executable, "-m", "analyzer.cli", "run", longest.name, "--out", tmp, "--quiet"]
        )
    return {"case": longest.name, "steps": longest.steps + 1, **run}


def collect(settings: Settings) -> WholeRuns | None:
    """Both runs, or None with ``--quick``."""
    if settings.quick:
        return None
    return WholeRuns(reproduce_info(), longest_case_rss())


def case_cells(cases: Sequence[Mapping[str, Any]]) -> list[tuple[object, ...]]:
    """The rows of the per-case table."""
    return [
        (
            c["name"],
            c["steps"],
            f"{c['wall_time_s']:.1f}",
            f"{c['controller_s']:.1f}",
            f"{c['log_time_s']:.1f}",
            f"{c['median_step_us']:.0f}",
        )
        for c in cases
    ]


def render(whole: WholeRuns | None, settings: Settings) -> list[str]:
    """The section: the reproduction's breakdown and table, the longest case's RSS."""
    lines = [f"## {TITLE}", ""]
    if whole is None:
        return [*lines, "`analyzer reproduce` and the peak-RSS run: skipped (`--quick`).", ""]
    s, run, cases = whole.reproduce["summary"], whole.reproduce["run"], whole.reproduce["cases"]
    log = sum(c["log_time_s"] for c in cases)
    loop = sum(c["wall_time_s"] for c in cases)
    ctrl = sum(c["controller_s"] for c in cases)
    jobs = int(s.get("jobs", 1))
    budget = jobs * s["wall_time_s"]  # process-seconds of the run
    rss = whole.rss
    return [
        *lines,
        f"`analyzer reproduce` (every case, 2 kHz, logs and figures on), in a subprocess: "
        f"{run['wall_s']:.1f} s wall including start-up and compilation; its own summary: "
        f"{s['steps']} control steps in {s['wall_time_s']:.1f} s ({s['steps_per_s']:.0f} "
        f"steps/s). Peak RSS {run['maxrss_kib'] / 1024:.0f} MiB.",
        "",
        f"Where the time goes (from each case's metrics.json, summed over the cases, which "
        f"run in {jobs} processes: {budget:.0f} process-seconds in {s['wall_time_s']:.0f} s): "
        f"run loops {loop:.0f} s — controller {ctrl:.0f} s (mean step time × steps), "
        f"logging {log:.0f} s (RunLogger.log_time_s: {100 * log / loop:.0f} % of the loops, "
        f"{1e6 * log / s['steps']:.0f} µs per step), the rest {loop - ctrl - log:.0f} s "
        "(task evaluation, StepInput packing, integration, schedule); the other "
        f"{budget - loop:.0f} process-seconds are start-up, preparing and compiling each "
        "case, reading each MCAP back for metrics, figures and REPORT.md, and a process "
        "idle while the other finishes.",
        "",
        *table(CASE_COLUMNS, case_cells(cases)).splitlines(),
        "",
        f"Peak RSS of the longest case (`analyzer run {rss['case']}`, {rss['steps']} steps, "
        f"alone in a subprocess): {rss['maxrss_kib'] / 1024:.0f} MiB "
        f"({rss['wall_s']:.1f} s wall).",
        "",
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """Run and print the whole-reproduction section (``--out``: write it too)."""
    return table_main(
        argv, script="bench_reproduce.py", title=TITLE, collect=collect, render=render
    )


if __name__ == "__main__":
    raise SystemExit(main())
