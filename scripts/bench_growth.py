"""The growth table of results/BENCH.md: step cost against the number of tasks n.

Run alone (``--out FILE`` also writes it)::

    python scripts/bench_growth.py [--steps N] [--quick] [--out FILE]

n = 2 … 8 one-row tasks on the Panda, one level each, at the velocity level: IDV with
one task inserting and with every task partial (its worst case), and one HQP step
Function (qpOASES, buffer API, model included) on the plain cascade and the insertion
of the lowest task; ``min(--steps, 200)`` calls per point, then least-squares growth fits.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from benchlib import DT, PANDA_Q0, Settings, Stats, fmt, load, stats_of, table, table_main

NS = range(2, 9)  # numbers of tasks of the table
TITLE = "Growth with the number of tasks n (Panda, velocity level, one 1-row task per level)"
COLUMNS = (
    "n",
    "IDV one inserting µs",
    "cascades",
    "IDV all partial µs",
    "cascades",
    "HQP plain µs",
    "QPs",
    "HQP insertion µs",
    "QPs",
)


@dataclass(frozen=True)
class GrowthPoint:
    """The four step costs at one n, with the cascades / QPs each step solved."""

    n: int
    idv_one: Stats
    idv_one_cascades: int
    idv_all: Stats
    idv_all_cascades: int
    hqp_plain: Stats
    hqp_plain_qps: int
    hqp_insert: Stats
    hqp_insert_qps: int


@dataclass(frozen=True)
class GrowthFit:
    """Least-squares fits on the log medians: cost ∝ b^n (``b_*``) and ∝ n^a (``a_*``).

    ``b_factorial`` is the b of n! on the same n (the paper's IDV enumeration).
    """

    b_all: float
    a_all: float
    b_one: float
    a_one: float
    b_factorial: float


@dataclass(frozen=True)
class Growth:
    """The points of the table and their fits."""

    points: list[GrowthPoint]
    fit: GrowthFit


SCAN_TASKS = (
    ("ee", "x"),
    ("ee", "y"),
    ("ee", "z"),
    ("panda_link6", "x"),
    ("panda_link6", "z"),
    ("panda_link4", "x"),
    ("panda_link4", "y"),
    ("link3_point", "z"),
)


def scan_case(n: int, controller: str) -> dict[str, Any]:
    """n one-row tasks on the Panda, one level each, at the velocity level."""
    tasks = [
        {
            "name": f"x{i + 1}",
            "type": "frame_position",
            "frame": frame,
            "axes": axis,
            "target": {"type": "relative", "offset": [0.05], "duration": 1.0},
            "gain": 5.0,
        }
        for i, (frame, axis) in enumerate(SCAN_TASKS[:n])
    ]
    return {
        "name": f"bench_scan_{controller}_{n}",
        "robot": "robots/panda.urdf",
        "level": "velocity",
        "controller": controller,
        "transition": controller,
        "duration": 1.0,
        "dt": DT,
        "initial": {"q": PANDA_Q0},
        "tasks": tasks,
        "schedule": [{"t": 0.0, "stack": [[t["name"]] for t in tasks]}],
    }


def scan_rows(ns: Sequence[int], steps: int) -> list[GrowthPoint]:
    """IDV and HQP step cost with n one-row tasks in n levels (velocity level, Panda).

    IDV: (a) one task (the lowest) inserting, h = 0.5; (b) every task partial, h = 0.5 (the
    worst case: 2^n sub-problems). HQP: the plain n-level cascade and the insertion of the
    lowest task, one step Function (qpOASES, buffer API).
    """
    from analyzer.controllers import controller_class
    from analyzer.controllers.hqp.compiled_step import StepFunction, step_evaluator
    from analyzer.simulation.open_loop import hqp_controller, plan_and_weights
    from analyzer.simulation.setup import step_input, task_parameters
    from analyzer.stack import Stack

    out = []
    for n in ns:
        setup = load(scan_case(n, "hqp"), codegen=False)
        q, dq = np.array(setup.case.initial_q), np.zeros(7)
        full: Stack = tuple((f"x{i + 1}",) for i in range(n))
        times = np.linspace(0.0, 0.9, steps)
        one = [step_input(setup, t, q, dq, stacks=(full[:-1], full, 0.5)) for t in times]
        every = [
            replace(inp, activation={f"x{i + 1}": 0.5 for i in range(n)})
            for inp in (step_input(setup, t, q, dq, stacks=(full, full, 1.0)) for t in times)
        ]
        idv = controller_class("idv")(nq=7, level="velocity", transition="idv")
        hqp = hqp_controller(setup, solver="qpoases", mode="fused")
        row: dict[str, Any] = {"n": n}
        for key, inputs in (("idv_one", one), ("idv_all", every)):
            for inp in inputs[: max(2, steps // 10)]:
                idv.step(inp)
            ns_ = []
            for inp in inputs:
                start = time.perf_counter_ns()
                res = idv.step(inp)
                ns_.append(time.perf_counter_ns() - start)
            row[key] = stats_of(ns_)
            row[f"{key}_cascades"] = res.qp_count
        for key, stacks in (
            ("hqp_plain", (full, full, 1.0)),
            ("hqp_insert", (full[:-1], full, 0.5)),
        ):
            inp0 = step_input(setup, 0.0, q, dq, stacks=stacks)
            compiled, w = plan_and_weights(hqp, inp0)
            ev = step_evaluator(StepFunction(setup.task_model, compiled, f"scan_{key}"))
            params = [task_parameters(setup, t) for t in times]
            for p in params[: max(2, steps // 10)]:
                ev(q, dq, p, w)
            ns_ = []
            for p in params:
                start = time.perf_counter_ns()
                ev(q, dq, p, w)
                ns_.append(time.perf_counter_ns() - start)
            row[key] = stats_of(ns_)
            row[f"{key}_qps"] = len(compiled.nodes)
        out.append(GrowthPoint(**row))
    return out


def growth_exponent(ns: Sequence[int], medians: Sequence[float]) -> tuple[float, float]:
    """Least-squares fits ``cost ~ b^n`` (returns b) and ``cost ~ n^a`` (returns a)."""
    n, y = np.asarray(ns, float), np.log(np.asarray(medians, float))
    b = math.exp(np.polyfit(n, y, 1)[0])
    a = float(np.polyfit(np.log(n), y, 1)[0])
    return b, a


def fit_of(points: Sequence[GrowthPoint]) -> GrowthFit:
    """Growth of IDV's cost with n, and of n! on the same n."""
    ns = [p.n for p in points]
    b_all, a_all = growth_exponent(ns, [p.idv_all.median for p in points])
    b_one, a_one = growth_exponent(ns, [p.idv_one.median for p in points])
    b_factorial = growth_exponent(ns, [math.factorial(n) for n in ns])[0]
    return GrowthFit(b_all, a_all, b_one, a_one, b_factorial)


def collect(settings: Settings) -> Growth:
    """The points of n = 2 … 8 and their fits."""
    points = scan_rows(NS, settings.scan_steps)
    return Growth(points, fit_of(points))


def render(growth: Growth, settings: Settings) -> list[str]:
    """The section of the table and its fits."""
    cells = [
        (
            p.n,
            fmt(p.idv_one.median),
            p.idv_one_cascades,
            fmt(p.idv_all.median),
            p.idv_all_cascades,
            fmt(p.hqp_plain.median),
            p.hqp_plain_qps,
            fmt(p.hqp_insert.median),
            p.hqp_insert_qps,
        )
        for p in growth.points
    ]
    fit = growth.fit
    return [
        f"## {TITLE}",
        "",
        f"{settings.scan_steps} calls per point. IDV 'one inserting' = the lowest task at "
        "h = 0.5; 'all partial' = every task at h = 0.5 (worst case, 2^n sub-problems). HQP = "
        "one step Function (qpOASES, buffer API, model included).",
        "",
        *table(COLUMNS, cells).splitlines(),
        "",
        f"Fitted growth (least squares on log median): IDV all partial ∝ {fit.b_all:.2f}^n "
        f"(the memoised recursion solves 2^n sub-problems, the paper's enumeration n!); IDV one "
        f"inserting ∝ n^{fit.a_one:.2f}.",
        "",
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """Measure and print the growth table (``--out``: write it too)."""
    return table_main(argv, script="bench_growth.py", title=TITLE, collect=collect, render=render)


if __name__ == "__main__":
    raise SystemExit(main())
