"""The HQP tables of results/BENCH.md: the 7-DoF Panda at the torque and velocity levels.

Run alone (prints the two tables, the comparison with Kim 2019 and the time split of the
default path; ``--out FILE`` also writes them)::

    python scripts/bench_hqp.py [--steps N] [--quick] [--out FILE]

Every path of :func:`bench_hqp_paths.hqp_paths` is timed side by side on the insertion,
plain and swap windows (:func:`benchlib.measure`; the slow per-QP reference path on every
``window / REFERENCE_CALLS``-th step), the generated C loops time themselves, and a
cProfile of the default path, qpOASES's own solver time and the agreement of every solver
with the per-QP reference path complete each level.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from bench_hqp_paths import HQPBench, baseline_step, c_loop_rows, hqp_bench, hqp_paths
from benchlib import (
    DT,
    Row,
    Settings,
    find,
    fmt,
    measure,
    profile_top,
    stats_of,
    step_table,
    table,
    table_main,
    with_ratios,
)

LEVELS = ("torque", "velocity")
SCENARIOS = ("plain cascade", "insertion in progress", "swap in progress")
PAPER_MS = {"with a transition": (0.37, 0.13), "without": (0.23, 0.14)}  # Kim 2019, ms
REFERENCE_CALLS = 1000  # timed calls per window of the slow per-QP reference path
TITLES = {
    "torque": "7-DoF Panda, torque level (ID), 3 levels",
    "velocity": "7-DoF Panda, velocity level (IK), 3 levels",
}


@dataclass(frozen=True)
class HQPTable:
    """What one level's table reports.

    Attributes:
        rows: every row, grouped by path (default first, then the C loops).
        profile: cProfile text of the default path on the swap window.
        qpoases_solver_us: qpOASES's own solver time per step, µs, per scenario.
        agreement: max |Δ command| to the per-QP reference, per scenario and path.
    """

    rows: list[Row]
    profile: str
    qpoases_solver_us: dict[str, float]
    agreement: dict[str, dict[str, float]]


# --------------------------------------------------------------------------- measure


def ordered(rows: Sequence[Row], paths: Sequence[str], scenarios: Sequence[str]) -> list[Row]:
    """Rows grouped by path (in ``paths`` order, unknown paths last), scenarios in order."""
    rank = {p: i for i, p in enumerate(paths)}
    where = {s: i for i, s in enumerate(scenarios)}
    return sorted(rows, key=lambda r: (rank.get(r.path, len(rank)), r.path, where[r.scenario]))


def hqp_table(bench: HQPBench, settings: Settings) -> HQPTable:
    """Every row of one level's table, a profile of the default path, the agreement."""
    quick = settings.quick
    paths = hqp_paths(bench, quick=quick)
    window = len(next(iter(bench.windows.values())))
    slow = {p: max(1, window // REFERENCE_CALLS) for p in paths if "reference" in p}
    times = measure(
        paths, bench.windows, rounds=settings.rounds, warmup=settings.warmup, strides=slow
    )
    rows = []
    for (path, scenario), ns in times.items():
        if path.startswith("numpy"):
            qps = 1 if scenario == "plain cascade" else 2  # cascades, not QPs
        else:
            qps = 0 if path.startswith("task model") else bench.qps[scenario]
        rows.append(Row(scenario, path, qps, stats_of(ns)))
    for solver in ("daqp", "qrqp"):
        rows += c_loop_rows(bench, solver, quick=quick)
    rows += c_loop_rows(
        bench,
        "daqp",
        quick=quick,
        setup=bench.slack_setup,
        variant=" (equality rows as slack variables)",
    )
    names = list(paths)
    names[1:1] = sorted({r.path for r in rows} - set(paths))  # C loops after the default
    rows = ordered(rows, names, ["plain cascade", "insertion in progress", "swap in progress"])
    default = names[0]
    swap = bench.windows["swap in progress"]
    rows = ordered(rows, names, SCENARIOS)
    default = names[0]
    swap = bench.windows["swap in progress"]
    profile = profile_top(paths[default], swap[: max(50, len(swap) // 10)])
    solver_us = qpoases_solver_time(bench)
    return HQPTable(with_ratios(rows, "plain cascade"), profile, solver_us, check_agreement(bench))


def qpoases_solver_time(bench: HQPBench) -> dict[str, float]:
    """Median over each window of qpOASES's own time per step (the conics' statistics
    ``t_wall_solver`` summed over the plan's QPs), in µs, on the fused controller path."""
    from analyzer.controllers.hqp.solvers import stats_memory
    from analyzer.simulation.open_loop import hqp_controller, plan_and_weights

    controller = hqp_controller(bench.setup, solver="qpoases", mode="fused")
    out = {}
    for name, steps in bench.windows.items():
        times = []
        for k in steps[:: max(1, len(steps) // 2000)]:
            controller.step(bench.inputs[k])
            compiled, _ = plan_and_weights(controller, bench.inputs[k])
            conics = [compiled.conics[n.index] for n in compiled.nodes]
            times.append(sum(c.stats(stats_memory(c))["t_wall_solver"] for c in conics))
        out[name] = 1e6 * float(np.median(times))
    return out


def check_agreement(bench: HQPBench) -> dict[str, dict[str, float]]:
    """Largest command difference of each path to the qpOASES reference path, per window."""
    from analyzer.simulation.open_loop import evaluate_open_loop, reference_commands

    out: dict[str, dict[str, float]] = {}
    for scenario in ("plain cascade", "swap in progress"):
        window = bench.windows[scenario]
        steps = list(window)[:: max(1, len(window) // 20)]
        ref = reference_commands(bench.setup, solver="qpoases", times=[k * DT for k in steps])
        diffs = {}
        for solver, loop in bench.loops.items():
            diffs[solver] = float(np.abs(evaluate_open_loop(loop, steps=steps) - ref).max())
        base = np.array([baseline_step(bench.inputs[k], bench.level) for k in steps])
        diffs["numpy baseline"] = float(np.abs(base - ref).max())
        out[scenario] = diffs
    return out


def collect(settings: Settings) -> dict[str, HQPTable]:
    """The table of each level (torque, then velocity)."""
    return {
        level: hqp_table(hqp_bench(level, settings.window, codegen=True), settings)
        for level in LEVELS
    }


# --------------------------------------------------------------------------- report


def level_section(level: str, hqp: HQPTable) -> list[str]:
    """The section of one level: what is measured, its table, the agreement."""
    return [
        f"## {TITLES[level]}",
        "",
        "Tasks: T2 EE pose (6 rows), T3 joint 1 (1 row), T1 posture (7 rows, always last). "
        "Plain = T2 < T3 < T1; insertion = T3 inserted between T2 and T1 "
        "(T2 < T1 → T2 < T3 < T1); swap = T2 < T3 < T1 → T3 < T2 < T1 (levels 1 ↔ 2: 7 QPs; "
        "Kim's count 3n − 2k + 2 = 9 for n = 3, k = 1 solves both references down to T1, "
        "which the construction uses only through the rows of the swapped equality tasks, "
        "so they stop after the swapped pair, analyzer/controllers/hqp/cascade.py "
        "solved_levels; the paper's 6 QPs are the 2-task swap). "
        "T2 and T3 are compatible (7 independent rows on 7 joints): qrqp and DAQP stop on "
        "the linearly dependent fixed rows a conflicting non-final level leaves "
        "(analyzer/controllers/hqp/solvers.py), so the bench keeps every non-final level "
        "satisfiable and the conflict in the last level (the posture). 'QPs' of the numpy "
        "baseline counts cascades; 'µs / QP' is the median over the QP count. DAQP takes "
        "equality rows as a least-squares objective by default; the 'daqp (equality rows "
        "as slack variables)' row exports the same schedule with the controller option "
        '`equality_slacks = "keep"` (analyzer/controllers/hqp/solvers.py).',
        "",
        *step_table(hqp.rows),
        "",
        "Agreement with the per-QP qpOASES reference path (max |Δ command| over 20 "
        "steps of the window, " + ("N m" if level == "torque" else "rad/s") + "):",
        "",
        *[
            f"- {scenario}: " + ", ".join(f"{k} {v:.1e}" for k, v in diffs.items())
            for scenario, diffs in hqp.agreement.items()
        ],
        "",
        "The solvers agree to their tolerances (the paths with the same solver to 1e-9, "
        "tests/test_step.py). The numpy baseline has no damping and, during transitions, "
        "blends two cascades instead of Kim's construction, so it differs by design; on "
        "the plain window it shows how close an undamped lexicographic solution is.",
        "",
    ]


def paper_lines(rows: Sequence[Row]) -> list[str]:
    """The torque-level swap and plain medians beside Kim 2019's mean ± std."""
    ours = {
        "ours, generated C (daqp), C loop": "daqp · generated C, C loop",
        "ours, default path (qpOASES, run step from Python, model included)": (
            "qpOASES · run step"
        ),
    }
    (mean_t, std_t), (mean_p, std_p) = PAPER_MS["with a transition"], PAPER_MS["without"]
    cells = [
        (
            "paper",
            f"{1e3 * mean_t:.0f} ± {1e3 * std_t:.0f} µs",
            f"{1e3 * mean_p:.0f} ± {1e3 * std_p:.0f} µs",
            f"{mean_t / mean_p:.1f}",
        ),
    ]
    for label, prefix in ours.items():
        swap, plain = find(rows, "swap in progress", prefix), find(rows, "plain cascade", prefix)
        cells.append(
            (
                label,
                f"{fmt(swap.stats.median)} µs",
                f"{fmt(plain.stats.median)} µs",
                f"{swap.stats.median / plain.stats.median:.2f}",
            )
        )
    swap_qps = find(rows, "swap in progress", "qpOASES · run step").qps
    return [
        "### Beside the paper (Kim 2019, C++ qpOASES, i7 4.2 GHz, 7-DoF torque level)",
        "",
        *table(("", *PAPER_MS, "ratio"), cells).splitlines(),
        "",
        "Medians (the paper gives mean ± std); the paper's transition is a 2-task swap (6 QPs), "
        f"ours a 3-level swap of levels 1 ↔ 2 ({swap_qps} QPs) with the model evaluation "
        "included.",
        "",
    ]


def split_lines(rows: Sequence[Row], solver_us: Mapping[str, float]) -> list[str]:
    """Where the default path's time goes, from its diagnostic rows (medians, µs)."""
    out = []
    for scenario in ("plain cascade", "swap in progress"):
        total = find(rows, scenario, "qpOASES · run step").stats.median
        one = find(rows, scenario, "qpOASES · one step Function").stats.median
        solve = find(rows, scenario, "qpOASES · its plan Function alone").stats.median
        fused = find(rows, scenario, "qpOASES · controller.step").stats.median
        status = find(rows, scenario, "qpOASES · reading every QP").stats.median
        rest = total - one
        out.append(
            f"- {scenario}: run step {total:.0f} µs = the one step Function {one:.0f} µs "
            f"({100 * one / total:.0f} %; its plan Function alone, the QPs and their "
            f"assembly, {solve:.0f} µs) + Python (plan lookup, copies, result) {rest:.0f} µs "
            f"({100 * rest / total:.0f} %). The fused controller.step path takes {fused:.0f} "
            f"µs, of which reading every QP's status {status:.0f} µs, which the run step "
            f"reads only after a failure. qpOASES's own solver time (conic statistics "
            f"t_wall_solver summed over the QPs) is {solver_us[scenario]:.0f} µs of the plan "
            "Function; the rest is CasADi's conic interface and the MX virtual machine."
        )
    return out


def render(hqp: Mapping[str, HQPTable], settings: Settings) -> list[str]:
    """Both level sections, the paper comparison and where the default path's time goes."""
    torque = hqp["torque"]
    return [
        *(line for level in LEVELS for line in level_section(level, hqp[level])),
        *paper_lines(torque.rows),
        "### Where the default path spends its time",
        "",
        "From the diagnostic rows of the torque table (medians, measured side by side):",
        "",
        *split_lines(torque.rows, torque.qpoases_solver_us),
        "",
        "cProfile of the run step on the swap window (own time; the step Function's C "
        "work is counted in `CompiledEvaluator.__call__`, which calls it):",
        "",
        "```",
        torque.profile,
        "```",
        "",
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """Measure and print the HQP tables (``--out``: write them too)."""
    return table_main(
        argv, script="bench_hqp.py", title="HQP step, 7-DoF Panda", collect=collect, render=render
    )


if __name__ == "__main__":
    raise SystemExit(main())
