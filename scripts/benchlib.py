"""What the bench tables share: statistics, rows, timing, case loading, options, output.

The tables of ``results/BENCH.md`` are one script each (``bench_hqp.py``, ``bench_lee.py``,
``bench_growth.py``, ``bench_reproduce.py``); ``bench.py`` runs them all. Each table module
has ``collect(settings)`` (measure) and ``render(data, settings)`` (its Markdown lines), and
its ``main`` is :func:`table_main`.

How a Python row is timed (:func:`measure`): ``perf_counter_ns`` around one call; the
median, p90 and p99 (:func:`stats_of`) over at least ``--steps`` calls after a warm-up.
The Python rows of one table are interleaved in rounds (every path runs a slice of the
scenario, then the next path), so drifts of the shared machine hit them alike.

These helpers stay in ``scripts/`` rather than in the package: they serve the benches only
(in-memory bench cases resolved against the repository, interleaved ``perf_counter``
loops, cProfile text, the qpOASES banner sent to stderr), no command or API of
``analyzer`` calls them, and they import most of it (the simulation, the export, the log
writer) lazily, which would put an unused module at the top of the package's import graph.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from analyzer.report.markdown import table

ROOT = Path(__file__).resolve().parents[1]
DT = 0.0005  # control period of every bench case, s (2 kHz)
HEAD = 100  # control steps before the first measured window
PANDA_Q0 = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]  # rad
DEFAULT_STEPS = 10000  # timed calls per row (--steps)

T = TypeVar("T")
Call = Callable[[int], Any]
"""One evaluation of a path on control step k."""


# --------------------------------------------------------------------------- options


@dataclass(frozen=True)
class Settings:
    """The command-line options every table reads, and the sizes derived from them.

    Attributes:
        steps: timed calls per row (``--steps``).
        quick: smoke run (``--quick``): tiny windows, C at -O0, no reproduce / RSS runs.
    """

    steps: int = DEFAULT_STEPS
    quick: bool = False

    @property
    def window(self) -> int:
        """Control steps of one measured window."""
        return max(int(self.steps), 10)

    @property
    def rounds(self) -> int:
        """Slices a window is cut into for interleaving (:func:`measure`)."""
        return 2 if self.quick else 5

    @property
    def warmup(self) -> int:
        """Untimed steps of a window each path runs first."""
        return min(200, self.window // 5)

    @property
    def scan_steps(self) -> int:
        """Calls per point of the growth table."""
        return min(self.window, 200)


def parse_options(
    argv: Sequence[str] | None, description: str, out: Path | None
) -> tuple[Settings, Path | None]:
    """``--steps``, ``--quick`` and ``--out`` (default ``out``; None: print only)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="timed calls per row")
    where = "print only" if out is None else out.relative_to(ROOT)
    parser.add_argument(
        "--out", type=Path, default=out, help=f"Markdown file to write (default: {where})"
    )
    parser.add_argument(
        "--quick", action="store_true", help="smoke run: tiny windows, no reproduce / RSS runs"
    )
    args = parser.parse_args(argv)
    return Settings(args.steps, args.quick), args.out


# --------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class Stats:
    """Median, p90 and p99 of per-call times, in µs, over ``calls`` calls."""

    median: float
    p90: float
    p99: float
    calls: int


def stats_of(ns: Sequence[float]) -> Stats:
    """Statistics of per-call times given in ns."""
    us = np.asarray(ns, dtype=float) * 1e-3
    return Stats(float(np.median(us)), *map(float, np.percentile(us, [90, 99])), int(us.size))


@dataclass(frozen=True)
class Row:
    """One line of a step table.

    Attributes:
        scenario: what the step solves (plain cascade, insertion, swap, ...).
        path: how it is evaluated (solver, Python or C).
        qps: QPs (or pseudo-inverse cascades) per step; 0 when not applicable.
        stats: per-call statistics.
        ratio: median over the plain-cascade median of the same path (None: no plain row).
        note: anything worth saying next to the numbers.
    """

    scenario: str
    path: str
    qps: int
    stats: Stats
    ratio: float | None = None
    note: str = ""


def with_ratios(rows: Sequence[Row], plain: str) -> list[Row]:
    """Rows with ``ratio`` = median / median of the ``plain`` scenario of the same path."""
    base = {r.path: r.stats.median for r in rows if r.scenario == plain}
    return [
        replace(r, ratio=r.stats.median / base[r.path] if r.path in base else None) for r in rows
    ]


def find(rows: Sequence[Row], scenario: str, prefix: str) -> Row:
    """The row of ``scenario`` whose path starts with ``prefix``."""
    return next(r for r in rows if r.scenario == scenario and r.path.startswith(prefix))


# --------------------------------------------------------------------------- cases


def load(raw: Mapping[str, Any], *, codegen: bool = True) -> Any:
    """Prepared Setup of an in-memory case (relative robot paths from the repo root)."""
    from analyzer.case import parse_case
    from analyzer.simulation import prepare

    return prepare(parse_case(dict(raw), ROOT / "cases" / "bench.toml"), codegen=codegen)


def window_steps(index: int, window: int) -> range:
    """Control steps of measured window ``index`` (0-based)."""
    start = HEAD + index * window
    return range(start, start + window)


# --------------------------------------------------------------------------- timing


def measure(
    paths: Mapping[str, Call],
    windows: Mapping[str, range],
    *,
    rounds: int,
    warmup: int,
    strides: Mapping[str, int] | None = None,
) -> dict[tuple[str, str], np.ndarray]:
    """Per-call ns of every path on every window's steps, interleaved in ``rounds`` slices.

    Each path first runs ``warmup`` steps of the window untimed (it builds its plans and
    warms its caches), then the window is cut into ``rounds`` slices and every path times
    one slice before any path starts the next. A path with a stride s > 1 (a slow one)
    times every s-th step only.
    """
    strides = strides or {}
    out: dict[tuple[str, str], list[int]] = {}
    clock = time.perf_counter_ns
    for scenario, steps in windows.items():
        for call in paths.values():
            for k in steps[:warmup]:
                call(k)
        for chunk in np.array_split(np.asarray(steps), rounds):
            for path, call in paths.items():
                times = out.setdefault((path, scenario), [])
                for k in chunk[:: strides.get(path, 1)]:
                    start = clock()
                    call(int(k))
                    times.append(clock() - start)
    return {key: np.array(v) for key, v in out.items()}


def profile_top(call: Call, steps: range, lines: int = 8) -> str:
    """The ``lines`` functions with the largest own time over ``steps`` calls (cProfile)."""
    profiler = cProfile.Profile()
    profiler.enable()
    for k in steps:
        call(k)
    profiler.disable()
    text = io.StringIO()
    pstats.Stats(profiler, stream=text).sort_stats("tottime").print_stats(lines)
    body = text.getvalue().replace(str(ROOT) + "/", "").replace(sys.prefix + "/", "").splitlines()
    start = next(i for i, line in enumerate(body) if line.strip().startswith("ncalls"))
    return "\n".join(line.rstrip() for line in body[start : start + lines + 1])


def stdout_to_stderr() -> Any:
    """Send file descriptor 1 to stderr (qpOASES prints its banner on stdout from C++)."""
    from analyzer.simulation.native_output import redirected_fd

    return redirected_fd(1, 2)


def load_average() -> str:
    """The 1, 5 and 15 min load averages, as printed in the report."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def machine() -> dict[str, str]:
    """CPU, cores, load (now) and versions of this run."""
    from analyzer.log.writer import environment_info

    env = environment_info()
    env["load"] = load_average()
    return env


# --------------------------------------------------------------------------- report

STEP_COLUMNS = (
    "scenario",
    "path",
    "QPs",
    "median µs",
    "p90 µs",
    "p99 µs",
    "µs / QP",
    "× plain",
    "calls",
)
"""Columns of a step table (:func:`step_table`)."""


def fmt(x: float | None, digits: int = 1) -> str:
    """A time in µs: ``digits`` decimals below 1000, none above, ``–`` when missing."""
    if x is None or not np.isfinite(x):
        return "–"
    return f"{x:.{digits}f}" if x < 1000 else f"{x:.0f}"


def step_table(rows: Sequence[Row]) -> list[str]:
    """Markdown lines of a step table."""
    cells = []
    for r in rows:
        per_qp = r.stats.median / r.qps if r.qps else None
        ratio = "" if r.ratio is None or r.scenario == "plain cascade" else f"{r.ratio:.2f}"
        note = f" ({r.note})" if r.note else ""
        cells.append(
            (
                r.scenario,
                f"{r.path}{note}",
                r.qps or "",
                fmt(r.stats.median),
                fmt(r.stats.p90),
                fmt(r.stats.p99),
                fmt(per_qp, 2),
                ratio,
                r.stats.calls,
            )
        )
    return table(STEP_COLUMNS, cells).splitlines()


def preamble(script: str, settings: Settings, env: Mapping[str, str], load_start: str) -> list[str]:
    """How to regenerate the file and the machine it was measured on."""
    quick = " --quick" if settings.quick else ""
    return [
        f"Regenerate with `python scripts/{script}` (this file; "
        f"`--steps {settings.steps}`{quick}). Every number below comes from one run of that "
        "command.",
        "",
        f"Machine: {env['cpu']}, {env['cores']} cores (`os.cpu_count()`), {env['platform']}; "
        f"Python {env['python']}, casadi {env['casadi']}, numpy {env['numpy']}. Load average "
        f"at start {load_start}, at end {env['load']}. **The machine is a shared, noisy VM** "
        f"(other jobs run on the same {env['cores']} cores): read medians, and ratios "
        "measured side by side, rather than single numbers; p99 reflects scheduling noise.",
        "",
    ]


def emit(text: str, out: Path | None) -> None:
    """Write ``text`` to ``out`` (unless None) and print it."""
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
    print(text)


def table_main(
    argv: Sequence[str] | None,
    *,
    script: str,
    title: str,
    collect: Callable[[Settings], T],
    render: Callable[[T, Settings], list[str]],
) -> int:
    """Run one table alone: measure it, print it (and write ``--out`` when given)."""
    settings, out = parse_options(argv, f"{title} (one table of results/BENCH.md)", None)
    load_start = load_average()
    with stdout_to_stderr():
        data = collect(settings)
    lines = [f"# Benchmark: {title}", "", *preamble(script, settings, machine(), load_start)]
    emit("\n".join([*lines, *render(data, settings)]), out)
    return 0
