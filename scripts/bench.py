"""Benchmark of the control step, the Lee 2012 controllers and the whole reproduction.

One command regenerates ``results/BENCH.md`` and prints it::

    python scripts/bench.py [--steps N] [--out results/BENCH.md] [--quick]

It runs every table, in this order, then judges the goals of issue 6 on their numbers:

- ``bench_hqp.py``: the 7-DoF Panda step at the torque and velocity levels, every path
  (solvers, Python, generated C), beside Kim 2019, where the default path's time goes;
- ``bench_lee.py``: IDV, continuous inverse and the abrupt switch on the planar arm;
- ``bench_growth.py``: IDV and HQP step cost against the number of tasks n;
- ``bench_reproduce.py``: ``analyzer reproduce`` and the peak RSS of the longest case
  (skipped with ``--quick``).

Each of them also runs alone with the same options (it prints its section). What they
share (statistics, interleaved timing, case loading, options) is ``benchlib.py``. Every
row is measured in the same run; see ``benchlib`` for how a row is timed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import bench_growth
import bench_hqp
import bench_lee
import bench_reproduce
from benchlib import (
    ROOT,
    Row,
    Settings,
    emit,
    find,
    load_average,
    machine,
    parse_options,
    preamble,
    stdout_to_stderr,
    table,
)

GOAL_COLUMNS = ("goal", "measured", "target", "verdict", "what limits it")
GOAL_PATHS = (
    "qpOASES · run step",
    "qpOASES · controller.step",
    "qpOASES · one step Function",
    "qrqp · one step Function",
    "daqp · one step Function",
    "qrqp · generated C, C loop",
    "daqp · generated C, C loop",
)
"""The evaluation paths the ratio goal is checked on (diagnostic rows are not paths)."""


@dataclass(frozen=True)
class Results:
    """Every table of one run of the benchmark."""

    settings: Settings
    hqp: dict[str, bench_hqp.HQPTable]
    lee: list[Row]
    growth: bench_growth.Growth
    whole: bench_reproduce.WholeRuns | None


def collect(settings: Settings) -> Results:
    """Measure every table (the order of the report)."""
    return Results(
        settings,
        bench_hqp.collect(settings),
        bench_lee.collect(settings),
        bench_growth.collect(settings),
        bench_reproduce.collect(settings),
    )


def goals(results: Results) -> list[str]:
    """The goals of issue 6, measured here: met, or missed by how much and why."""
    torque = results.hqp["torque"]
    rows = torque.rows
    daqp_c = find(rows, "swap in progress", "daqp · generated C, C loop")
    default = find(rows, "swap in progress", "qpOASES · run step")
    solve = find(rows, "swap in progress", "qpOASES · its plan Function alone")
    model = find(rows, "swap in progress", "task model alone")
    measured = [
        (
            "ID swap, generated C (daqp), median",
            daqp_c.stats.median,
            15.0,
            "µs",
            f"{daqp_c.qps} QPs at {daqp_c.stats.median / daqp_c.qps:.1f} µs each, task model "
            f"included (≈ {model.stats.median:.1f} µs from Python)",
        ),
        (
            "ID swap, default qpOASES path, median",
            default.stats.median,
            60.0,
            "µs",
            f"{default.qps} QPs; their plan Function alone takes {solve.stats.median:.0f} µs, "
            f"of which qpOASES's own solver time "
            f"{torque.qpoases_solver_us['swap in progress']:.0f} µs (hot starts, "
            "no active-set change: the matrix update and factorisation); see the split above",
        ),
    ]
    for level, label in (("torque", "ID"), ("velocity", "IK")):
        level_rows = results.hqp[level].rows
        for r in level_rows:
            if r.ratio is None or r.scenario == "plain cascade":
                continue
            if not r.path.startswith(GOAL_PATHS):
                continue
            plain = find(level_rows, "plain cascade", r.path)
            per_qp = (r.stats.median / r.qps) / (plain.stats.median / plain.qps)
            why = f"QPs {r.qps} vs {plain.qps}; cost per QP × {per_qp:.2f}"
            measured.append((f"{label} {r.scenario} / plain, {r.path}", r.ratio, 1.3, "×", why))
    if results.whole is not None:
        measured.append(
            (
                "`analyzer reproduce` wall time",
                results.whole.reproduce["run"]["wall_s"],
                180.0,
                "s",
                "see the breakdown under 'Whole reproduction'",
            )
        )
    cells = []
    for name, value, target, unit, why in measured:
        verdict = "met" if value <= target else f"missed by {value / target:.2f}×"
        cells.append(
            (
                name,
                f"{value:.2f} {unit}",
                f"≤ {target:g} {unit}",
                verdict,
                why if value > target else "",
            )
        )
    fit = results.growth.fit
    cells.append(
        (
            "IDV cost grows sub-factorially with n",
            f"every task partial ∝ {fit.b_all:.2f}^n; one task inserting ∝ n^{fit.a_one:.2f}",
            f"slower than n! (∝ {fit.b_factorial:.2f}^n on the same n)",
            "met" if fit.b_all < fit.b_factorial else "missed",
            "",
        )
    )
    return table(GOAL_COLUMNS, cells).splitlines()


def render(results: Results, load_start: str) -> str:
    """The whole BENCH.md text."""
    settings = results.settings
    return "\n".join(
        [
            "# Benchmark: control step, Lee 2012 controllers, whole reproduction",
            "",
            *preamble("bench.py", settings, machine(), load_start),
            "How measured: per-call `perf_counter_ns` around one call in Python, after a "
            "warm-up; the Python rows of a table are interleaved in rounds; C-loop rows are the "
            "generated example program's own `clock_gettime` per call (`analyzer codegen "
            "CASE`, gcc `-O2`). All rows of a scenario see the same inputs: the schedule of the "
            "bench case walked open-loop at 2 kHz (state held at q0), targets moving, β going "
            f"0 → 1 through each transition window of {settings.window} steps. The "
            "step-Function rows include the task model (kinematics, dynamics, task rows) "
            "inside the Function, and so does the default 'run step' row (what `analyzer run` "
            "times per step); the controller.step and reference rows take already-evaluated "
            "task rows (add the 'task model alone' row).",
            "",
            *bench_hqp.render(results.hqp, settings),
            *bench_lee.render(results.lee, settings),
            *bench_growth.render(results.growth, settings),
            *bench_reproduce.render(results.whole, settings),
            "## Goals of issue 6",
            "",
            *goals(results),
            "",
        ]
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark, write ``--out`` and print it."""
    settings, out = parse_options(argv, __doc__.splitlines()[0], ROOT / "results" / "BENCH.md")
    load_start = load_average()
    with stdout_to_stderr():
        results = collect(settings)
    emit(render(results, load_start), out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
