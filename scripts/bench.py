"""Benchmark of the control step, the Lee 2012 controllers and the whole reproduction.

One command regenerates ``results/BENCH.md`` and prints it::

    python scripts/bench.py [--steps N] [--out results/BENCH.md] [--quick]

Every row is measured in the same run. Per-call times are ``perf_counter_ns`` around one
call (Python rows) or ``clock_gettime`` inside the generated example program (C-loop
rows); each row reports the median, p90 and p99 over at least ``--steps`` calls after a
warm-up. Python rows of one table are interleaved in rounds (every path runs a slice of
the scenario, then the next path), so drifts of the shared machine hit them alike.

All rows of a scenario see the same inputs: the case's schedule walked open-loop at
2 kHz with the state held at q0 (:func:`analyzer.simulation.step.open_loop`), targets moving on
ellipses/lines so every QP differs from the previous one (qpOASES cannot simply reuse its
last active set), β moving from 0 to 1 through every transition window.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import math
import os
import pstats
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DT = 0.0005  # control period of every bench case, s (2 kHz)
HEAD = 100  # control steps before the first measured window
PAPER_MS = {"with a transition": (0.37, 0.13), "without": (0.23, 0.14)}  # Kim 2019
REFERENCE_CALLS = 1000  # timed calls per window of the slow per-QP reference path
PANDA_Q0 = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]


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
    """One line of a result table.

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


# --------------------------------------------------------------------------- cases


def _gains(level: str, kp: float, kd: float, gain: float = 5.0) -> dict[str, float]:
    return {"gain": gain} if level == "velocity" else {"kp": kp, "kd": kd}


def panda_case(level: str, window: int) -> dict[str, Any]:
    """The 7-DoF bench case: EE pose, one joint and the posture, in 3 levels.

    T2 = EE pose (6 rows, target on an ellipse in x-y), T3 = joint 1 (1 row, moving
    target), T1 = posture (7 rows, always last, in conflict). Every non-final level is
    satisfiable (6 + 1 rows on 7 joints), which qrqp and DAQP need (dependent fixed rows
    stop them, see analyzer/controllers/hqp/solvers.py). Windows of ``window`` steps:
    insertion of T3 between T2 and T1, then the plain 3-level cascade, then the swap of
    the first two levels (T2 <-> T3).
    """
    w = window * DT
    t0 = HEAD * DT
    return {
        "name": f"bench_panda_{level}",
        "description": "bench: 7-DoF insertion, plain 3-level cascade, swap of levels 1-2",
        "robot": "robots/panda.urdf",
        "level": level,
        "controller": "hqp",
        "transition": "hqp",
        "duration": t0 + 3 * w,
        "dt": DT,
        "initial": {"q": PANDA_Q0},
        "controller_options": {"solver": "qpoases"},
        "tasks": [
            {"name": "T1", "type": "posture", "target": "initial", **_gains(level, 25.0, 10.0)},
            {
                "name": "T2",
                "type": "frame_pose",
                "frame": "ee",
                "orientation": "initial",
                "target": {
                    "type": "ellipse",
                    "center": "initial",
                    "radii": [0.05, 0.05],
                    "plane": "xy",
                    "period": 2.0,
                },
                **_gains(level, 100.0, 20.0),
            },
            {
                "name": "T3",
                "type": "joint_position",
                "joints": ["panda_joint1"],
                "target": {"type": "relative", "offset": [0.3], "duration": 3 * w + t0},
                **_gains(level, 25.0, 10.0),
            },
        ],
        "schedule": [
            {"t": 0.0, "stack": [["T2"], ["T1"]]},
            {"t": t0, "duration": w, "stack": [["T2"], ["T3"], ["T1"]]},
            {"t": t0 + 2 * w, "duration": w, "stack": [["T3"], ["T2"], ["T1"]]},
        ],
    }


PANDA_WINDOWS = {"insertion in progress": 0, "plain cascade": 1, "swap in progress": 2}


def planar_case(controller: str, window: int) -> dict[str, Any]:
    """Lee 2012 Sec. V-A on the planar arm: link-2 task inserted below the EE task."""
    w = window * DT
    t0 = HEAD * DT
    return {
        "name": f"bench_planar_{controller}",
        "robot": "robots/planar3.urdf",
        "level": "velocity",
        "controller": controller,
        "transition": controller if controller != "null_space" else "abrupt",
        "duration": t0 + 2 * w,
        "dt": DT,
        "profile": "linear",
        "initial": {"q": [0.3, 0.6, 0.6]},
        "tasks": [
            {
                "name": "ee",
                "type": "frame_position",
                "frame": "ee",
                "axes": "xy",
                "target": {
                    "type": "ellipse",
                    "center": [0.3, 1.1],
                    "radii": [0.05, 0.05],
                    "plane": "xy",
                    "period": 2.0,
                },
                "gain": 5.0,
            },
            {
                "name": "link2",
                "type": "frame_position",
                "frame": "link2_tip",
                "axes": "xy",
                "target": [1.0, 0.2],
                "gain": 5.0,
            },
        ],
        "schedule": [
            {"t": 0.0, "stack": [["ee"]]},
            {"t": t0, "duration": w, "stack": [["ee"], ["link2"]]},
        ],
    }


PLANAR_WINDOWS = {"insertion in progress": 0, "plain cascade": 1}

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


Call = Callable[[int], Any]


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


# --------------------------------------------------------------------------- baseline


def nullspace_cascade(levels: Sequence[tuple[np.ndarray, np.ndarray]], nq: int) -> np.ndarray:
    """Lexicographic least squares by null-space projections, the textbook numpy cascade.

    ``u_k = u_{k-1} + (A_k N_{k-1})^+ (b_k - A_k u_{k-1})``, ``N_k = N_{k-1} -
    (A_k N_{k-1})^+ (A_k N_{k-1})`` (Siciliano–Slotine), equality tasks only. Singular values
    of ``A_k N_{k-1}`` below ``1e-10 ‖A_k‖`` are dropped: a level left without freedom is
    round-off, which a relative-to-itself cutoff (numpy's default) would invert.
    """
    u, N = np.zeros(nq), np.eye(nq)
    for A, b in levels:
        AN = A @ N
        U, sv, Vt = np.linalg.svd(AN, full_matrices=False)
        keep = sv > 1e-10 * np.linalg.norm(A, 2)
        pinv = (Vt[keep].T / sv[keep]) @ U[:, keep].T
        u = u + pinv @ (b - A @ u)
        N = N - pinv @ AN
    return u


def baseline_step(inp: Any, level: str) -> np.ndarray:
    """What a user would otherwise write: the numpy cascade of the new stack; during a
    transition the linear blend ``(1 - β) u_old + β u_new`` of the two cascades."""

    def solve(stack: Sequence[Sequence[str]]) -> np.ndarray:
        levels = [
            (
                np.vstack([inp.tasks[t].A for t in lv]),
                np.concatenate([inp.tasks[t].lower for t in lv]),
            )
            for lv in stack
        ]
        return nullspace_cascade(levels, inp.q.size)

    u = solve(inp.new)
    if inp.in_transition:
        u = (1.0 - inp.beta) * solve(inp.old) + inp.beta * u
    return inp.mass_matrix @ u + inp.bias if level == "torque" else u


# --------------------------------------------------------------------------- HQP tables


@dataclass
class HQPBench:
    """The inputs and evaluators of one 7-DoF bench case (one level)."""

    level: str
    setup: Any
    loops: dict[str, Any]
    inputs: list[Any]
    windows: dict[str, range]
    qps: dict[str, int] = field(default_factory=dict)
    slack_setup: Any = None  # the same case with equality_slacks = "keep" (DAQP diagnostic)


def hqp_bench(level: str, window: int, *, codegen: bool) -> HQPBench:
    """Prepare the Panda bench case at ``level`` and its open loops for every solver."""
    from analyzer.simulation.step import open_loop, step_input

    setup = load(panda_case(level, window), codegen=codegen)
    keep = panda_case(level, window)
    keep["controller_options"] = {**keep["controller_options"], "equality_slacks": "keep"}
    loops = {solver: open_loop(setup, solver=solver) for solver in ("qpoases", "qrqp", "daqp")}
    loop = loops["qpoases"]
    inputs = [step_input(setup, k * DT, loop.q, loop.dq) for k in range(len(loop.plan))]
    windows = {name: window_steps(i, window) for name, i in PANDA_WINDOWS.items()}
    bench = HQPBench(level, setup, loops, inputs, windows, slack_setup=load(keep, codegen=codegen))
    for name, steps in windows.items():
        plans = set(loop.plan[list(steps)].tolist())
        if len(plans) != 1:
            raise RuntimeError(f"{level} window {name!r} spans plans {sorted(plans)}")
        bench.qps[name] = loop.steps[plans.pop()].layout.nodes
    return bench


def step_call(loop: Any, evaluators: Sequence[Any]) -> Call:
    """Call of the composed step Function (model + every QP) of step k."""
    q, dq, params, weights, plan = loop.q, loop.dq, loop.params, loop.weights, loop.plan

    def call(k: int) -> Any:
        return evaluators[plan[k]](q, dq, params[k], weights[k])

    return call


class Prepacked:
    """A CasADi Function called through its buffer on inputs packed beforehand.

    ``call(k)`` points the buffer at step k's arrays (``set_arg`` with a memoryview, no
    copy) and evaluates: the cost of the Function alone.
    """

    def __init__(self, f: Any, inputs: Sequence[Sequence[np.ndarray]]) -> None:
        self.inputs = [[np.ascontiguousarray(a, dtype=float) for a in args] for args in inputs]
        self.outputs = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        self._buffer, self._evaluate = f.buffer()  # keep the buffer alive
        for i, out in enumerate(self.outputs):
            self._buffer.set_res(i, memoryview(out))

    def __call__(self, k: int) -> None:
        for i, a in enumerate(self.inputs[k]):
            self._buffer.set_arg(i, memoryview(a))
        self._evaluate()


def status_reader(compiled: Any) -> Callable[[], list[Any]]:
    """Reads every QP status of a plan the way ``CompiledPlan`` does after a fused solve
    (``read_status`` per conic, the statistics' memory slot found once)."""
    from analyzer.controllers.hqp.solvers import read_status, stats_memory

    conics = [compiled.conics[n.index] for n in compiled.nodes]
    memory: list[int] = []

    def read() -> list[Any]:
        if not memory:
            memory.append(stats_memory(conics[0]) or 0)
        return [read_status(c, memory[0]) for c in conics]

    return read


def plan_inputs(compiled: Any, inp: Any, weights: np.ndarray) -> list[np.ndarray]:
    """The numeric inputs of a fused plan Function (A, lower, upper, weights, mass, bias)."""
    nq = inp.q.size
    A = np.vstack([inp.tasks[t].A for t in compiled.tasks])
    lo = np.concatenate([inp.tasks[t].lower for t in compiled.tasks])
    up = np.concatenate([inp.tasks[t].upper for t in compiled.tasks])
    mass = np.zeros((nq, nq)) if inp.mass_matrix is None else inp.mass_matrix
    bias = np.zeros(nq) if inp.bias is None else inp.bias
    return [A.ravel(order="F"), lo, up, weights, mass.ravel(order="F"), bias]


def hqp_paths(bench: HQPBench, *, quick: bool) -> dict[str, Call]:
    """Every Python-side path of the bench, by row label (the table's path order)."""
    from analyzer.simulation.step import (
        StepFunction,
        StepRunner,
        hqp_controller,
        plan_of,
        step_evaluators,
    )

    inputs, setup = bench.inputs, bench.setup
    fused = hqp_controller(setup, solver="qpoases", mode="fused")
    reference = hqp_controller(setup, solver="qpoases", mode="reference")
    p_of = [task_params(setup, k) for k in range(len(inputs))]
    probe = hqp_controller(setup, solver="qpoases", mode="fused")
    plans = [plan_of(probe, inp) for inp in inputs]
    alone = {}
    for compiled, _ in plans:
        if id(compiled) not in alone:
            alone[id(compiled)] = (compiled, [])
    for k, (compiled, w) in enumerate(plans):
        alone[id(compiled)][1].append((k, plan_inputs(compiled, inputs[k], w)))
    prepacked: dict[int, tuple[Prepacked, int]] = {}
    for compiled, packed in alone.values():
        call = Prepacked(compiled.function, [args for _, args in packed])
        for i, (k, _) in enumerate(packed):
            prepacked[k] = (call, i)
    readers = {key: status_reader(compiled) for key, (compiled, _) in alone.items()}
    flags = ("-O0",) if quick else None
    runner = StepRunner(setup)  # closed when the process ends (bench only)
    # the run step's Function alone: the loop's plans with the compiled task model inside
    # (the loop's own step Functions hold the SX model, for C export)
    compiled_model_steps = [
        StepFunction(setup, s.compiled, f"bench_step_{i}", setup.task_eval.function)
        for i, s in enumerate(bench.loops["qpoases"].steps)
    ]
    paths: dict[str, Call] = {
        "qpOASES · run step (StepRunner: model + plan as one Function) — default": lambda k: runner(
            inputs[k], p_of[k]
        ),
        "qpOASES · controller.step (fused plan, buffer API)": lambda k: fused.step(inputs[k]),
        "qpOASES · its plan Function alone (inputs packed beforehand)": lambda k: prepacked[k][0](
            prepacked[k][1]
        ),
        "qpOASES · reading every QP's status (Function.stats, as the controller does)": (
            lambda k: readers[id(plans[k][0])]()
        ),
        "qpOASES · one step Function (compiled model + QPs), buffer API": step_call(
            bench.loops["qpoases"], step_evaluators(compiled_model_steps)
        ),
    }
    for solver in ("qrqp", "daqp"):
        loop = bench.loops[solver]
        evaluators = step_evaluators(loop.steps, codegen=True, flags=flags)
        paths[f"{solver} · one step Function, generated C via casadi.external"] = step_call(
            loop, evaluators
        )
    paths["qpOASES · per-QP Python reference path"] = lambda k: reference.step(inputs[k])
    paths["numpy null-space cascade (baseline; transition = blend of 2 cascades)"] = lambda k: (
        baseline_step(inputs[k], bench.level)
    )
    q, dq = bench.loops["qpoases"].q, bench.loops["qpoases"].dq
    paths["task model alone (compiled task Function, buffer API)"] = lambda k: setup.task_eval(
        q, dq, p_of[k]
    )
    return paths


def task_params(setup: Any, k: int) -> np.ndarray:
    from analyzer.simulation.step import task_parameters

    return task_parameters(setup, k * DT)


def c_loop_rows(
    bench: HQPBench, solver: str, *, quick: bool, setup: Any = None, variant: str = ""
) -> list[Row]:
    """Rows from the generated example program's own clock_gettime timings.

    ``setup`` (default the bench case) and ``variant`` (a label after the solver name)
    select another formulation of the same schedule, whose plans come in the same order.
    """
    from analyzer.export import export_step_package

    loop = bench.loops[solver]
    with tempfile.TemporaryDirectory(prefix=f"bench-{solver}-") as tmp:
        folder = export_step_package(setup or bench.setup, Path(tmp) / "pkg", solver=solver)
        flags = ["CFLAGS=-std=c99 -O0 -Wall -Wextra -Werror -Wno-unused-parameter"] if quick else []
        subprocess.run(["make", "-s", *flags], cwd=folder, check=True, capture_output=True)
        done = subprocess.run(
            ["./example", "-q"], cwd=folder, check=True, capture_output=True, text=True
        )
    summary = {}
    for line in done.stdout.splitlines():
        if line.startswith("summary "):
            fields = line.split()[1:]
            entry = dict(zip(fields[::2], fields[1::2], strict=True))
            summary[int(entry["plan"])] = entry
    rows = []
    opt = "-O0 (--quick)" if quick else "-O2"
    for name, steps in bench.windows.items():
        plan = int(loop.plan[steps[0]])
        entry = summary[plan]
        ns = [float(entry[k]) for k in ("median_ns", "p90_ns", "p99_ns")]
        calls = int(np.sum(loop.plan == plan))
        note = f"{calls} calls of this plan in the schedule" if calls != len(steps) else ""
        rows.append(
            Row(
                name,
                f"{solver}{variant} · generated C, C loop (example main, {opt})",
                int(entry["qps"]),
                Stats(ns[0] * 1e-3, ns[1] * 1e-3, ns[2] * 1e-3, calls),
                note=note,
            )
        )
    return rows


def ordered(rows: Sequence[Row], paths: Sequence[str], scenarios: Sequence[str]) -> list[Row]:
    """Rows grouped by path (in ``paths`` order, unknown paths last), scenarios in order."""
    rank = {p: i for i, p in enumerate(paths)}
    where = {s: i for i, s in enumerate(scenarios)}
    return sorted(rows, key=lambda r: (rank.get(r.path, len(rank)), r.path, where[r.scenario]))


def hqp_table(bench: HQPBench, *, rounds: int, warmup: int, quick: bool) -> dict[str, Any]:
    """Every row of one level's table and a profile of the default path."""
    paths = hqp_paths(bench, quick=quick)
    window = len(next(iter(bench.windows.values())))
    slow = {p: max(1, window // REFERENCE_CALLS) for p in paths if "reference" in p}
    times = measure(paths, bench.windows, rounds=rounds, warmup=warmup, strides=slow)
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
    profile = profile_top(paths[default], swap[: max(50, len(swap) // 10)])
    return {
        "rows": with_ratios(rows, "plain cascade"),
        "profile": profile,
        "qpoases_solver_us": qpoases_solver_time(bench),
    }


def qpoases_solver_time(bench: HQPBench) -> dict[str, float]:
    """Median over each window of qpOASES's own time per step (the conics' statistics
    ``t_wall_solver`` summed over the plan's QPs), in µs, on the fused controller path."""
    from analyzer.controllers.hqp.solvers import stats_memory
    from analyzer.simulation.step import hqp_controller, plan_of

    controller = hqp_controller(bench.setup, solver="qpoases", mode="fused")
    out = {}
    for name, steps in bench.windows.items():
        times = []
        for k in steps[:: max(1, len(steps) // 2000)]:
            controller.step(bench.inputs[k])
            compiled, _ = plan_of(controller, bench.inputs[k])
            conics = [compiled.conics[n.index] for n in compiled.nodes]
            times.append(sum(c.stats(stats_memory(c))["t_wall_solver"] for c in conics))
        out[name] = 1e6 * float(np.median(times))
    return out


def check_agreement(bench: HQPBench) -> dict[str, dict[str, float]]:
    """Largest command difference of each path to the qpOASES reference path, per window."""
    from analyzer.simulation.step import evaluate_open_loop, reference_commands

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


# --------------------------------------------------------------------------- Lee tables


def lee_table(window: int, *, rounds: int, warmup: int) -> list[Row]:
    """IDV, continuous inverse and the abrupt null-space controller on the planar arm."""
    from analyzer.simulation.step import step_input

    paths: dict[str, Call] = {}
    qps: dict[str, Callable[[int], int]] = {}
    for controller, label in (
        ("idv", "IDV (Lee 2012), numpy"),
        ("continuous_inverse", "continuous inverse (Mansard 2008), numpy"),
        ("null_space", "null-space cascade, abrupt switch (no transition), numpy"),
    ):
        setup = load(planar_case(controller, window))
        q = np.array(setup.case.initial_q)
        inputs = [step_input(setup, k * DT, q, np.zeros(3)) for k in range(setup.case.steps + 1)]
        ctrl = setup.controller
        paths[label] = (lambda c, i: lambda k: c.step(i[k]))(ctrl, inputs)
        qps[label] = (lambda c, i: lambda k: c.step(i[k]).qp_count)(ctrl, inputs)
    windows = {name: window_steps(i, window) for name, i in PLANAR_WINDOWS.items()}
    times = measure(paths, windows, rounds=rounds, warmup=warmup)
    rows = [
        Row(scenario, path, qps[path](windows[scenario][len(windows[scenario]) // 2]), stats_of(ns))
        for (path, scenario), ns in times.items()
    ]
    rows.sort(key=lambda r: (r.scenario != "plain cascade", r.path))
    return with_ratios(rows, "plain cascade")


# --------------------------------------------------------------------------- growth with n


def scan_rows(ns: Sequence[int], steps: int) -> list[dict[str, Any]]:
    """IDV and HQP step cost with n one-row tasks in n levels (velocity level, Panda).

    IDV: (a) one task (the lowest) inserting, h = 0.5; (b) every task partial, h = 0.5 (the
    worst case: 2^n sub-problems). HQP: the plain n-level cascade and the insertion of the
    lowest task, one step Function (qpOASES, buffer API).
    """
    from analyzer.controllers import controller_class
    from analyzer.simulation.step import (
        StepFunction,
        hqp_controller,
        plan_of,
        step_evaluator,
        step_input,
        task_parameters,
    )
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
            compiled, w = plan_of(hqp, inp0)
            ev = step_evaluator(StepFunction(setup, compiled, f"scan_{key}"))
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
        out.append(row)
    return out


def growth_exponent(ns: Sequence[int], medians: Sequence[float]) -> tuple[float, float]:
    """Least-squares fits ``cost ~ b^n`` (returns b) and ``cost ~ n^a`` (returns a)."""
    n, y = np.asarray(ns, float), np.log(np.asarray(medians, float))
    b = math.exp(np.polyfit(n, y, 1)[0])
    a = float(np.polyfit(np.log(n), y, 1)[0])
    return b, a


# --------------------------------------------------------------------------- whole runs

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


def stdout_to_stderr() -> Any:
    """Send file descriptor 1 to stderr (qpOASES prints its banner on stdout from C++)."""
    from analyzer.simulation.loop import redirected_fd

    return redirected_fd(1, 2)


def machine() -> dict[str, str]:
    """CPU, cores, load and versions of this run."""
    from analyzer.log.writer import environment_info

    env = environment_info()
    env["load"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
    return env


# --------------------------------------------------------------------------- report


def _fmt(x: float | None, digits: int = 1) -> str:
    if x is None or not np.isfinite(x):
        return "–"
    return f"{x:.{digits}f}" if x < 1000 else f"{x:.0f}"


def table(rows: Sequence[Row]) -> list[str]:
    """Markdown lines of a step table."""
    out = [
        "| scenario | path | QPs | median µs | p90 µs | p99 µs | µs / QP | × plain | calls |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        per_qp = r.stats.median / r.qps if r.qps else None
        ratio = "" if r.ratio is None or r.scenario == "plain cascade" else f"{r.ratio:.2f}"
        note = f" ({r.note})" if r.note else ""
        out.append(
            f"| {r.scenario} | {r.path}{note} | {r.qps or ''} | {_fmt(r.stats.median)} | "
            f"{_fmt(r.stats.p90)} | {_fmt(r.stats.p99)} | {_fmt(per_qp, 2)} | {ratio} | "
            f"{r.stats.calls} |"
        )
    return out


def find(rows: Sequence[Row], scenario: str, prefix: str) -> Row:
    return next(r for r in rows if r.scenario == scenario and r.path.startswith(prefix))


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


def goals_section(
    hqp: Mapping[str, Mapping[str, Any]], scan: Sequence[Mapping[str, Any]], whole: Any
) -> tuple[list[str], dict[str, Any]]:
    """The goals of issue 6, measured here: met, or missed by how much and why."""
    rows = hqp["torque"]["rows"]
    daqp_c = find(rows, "swap in progress", "daqp · generated C, C loop")
    default = find(rows, "swap in progress", "qpOASES · run step")
    solve = find(rows, "swap in progress", "qpOASES · its plan Function alone")
    model = find(rows, "swap in progress", "task model alone")
    goals = [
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
            f"{hqp['torque']['qpoases_solver_us']['swap in progress']:.0f} µs (hot starts, "
            "no active-set change: the matrix update and factorisation); see the split above",
        ),
    ]
    for level, label in (("torque", "ID"), ("velocity", "IK")):
        level_rows = hqp[level]["rows"]
        for r in level_rows:
            if r.ratio is None or r.scenario == "plain cascade":
                continue
            if not r.path.startswith(GOAL_PATHS):
                continue
            plain = find(level_rows, "plain cascade", r.path)
            per_qp = (r.stats.median / r.qps) / (plain.stats.median / plain.qps)
            why = f"QPs {r.qps} vs {plain.qps}; cost per QP × {per_qp:.2f}"
            goals.append((f"{label} {r.scenario} / plain, {r.path}", r.ratio, 1.3, "×", why))
    if whole is not None:
        goals.append(
            (
                "`analyzer reproduce` wall time",
                whole["run"]["wall_s"],
                180.0,
                "s",
                "see the breakdown under 'Whole reproduction'",
            )
        )
    lines = ["| goal | measured | target | verdict | what limits it |", "|---|---|---|---|---|"]
    for name, value, target, unit, why in goals:
        verdict = "met" if value <= target else f"missed by {value / target:.2f}×"
        lines.append(
            f"| {name} | {value:.2f} {unit} | ≤ {target:g} {unit} | {verdict} | "
            f"{why if value > target else ''} |"
        )
    ns = [r["n"] for r in scan]
    b_all, a_all = growth_exponent(ns, [r["idv_all"].median for r in scan])
    b_one, a_one = growth_exponent(ns, [r["idv_one"].median for r in scan])
    fact = growth_exponent(ns, [math.factorial(n) for n in ns])[0]
    lines.append(
        f"| IDV cost grows sub-factorially with n | every task partial ∝ {b_all:.2f}^n; one "
        f"task inserting ∝ n^{a_one:.2f} | slower than n! (∝ {fact:.2f}^n on the same n) | "
        f"{'met' if b_all < fact else 'missed'} | |"
    )
    return lines, {"b_all": b_all, "a_all": a_all, "b_one": b_one, "a_one": a_one}


def render(results: Mapping[str, Any]) -> str:
    """The whole BENCH.md text."""
    env, args = results["machine"], results["args"]
    lines = [
        "# Benchmark: control step, Lee 2012 controllers, whole reproduction",
        "",
        "Regenerate with `python scripts/bench.py` (this file; "
        f"`--steps {args['steps']}`{' --quick' if args['quick'] else ''}). Every number below "
        "comes from one run of that command.",
        "",
        f"Machine: {env['cpu']}, {env['cores']} cores (`os.cpu_count()`), {env['platform']}; "
        f"Python {env['python']}, casadi {env['casadi']}, numpy {env['numpy']}. Load average "
        f"at start {results['load_start']}, at end {env['load']}. **The machine is a shared, "
        "noisy VM** (other jobs run on the same 2 cores): read medians, and ratios measured "
        "side by side, rather than single numbers; p99 reflects scheduling noise.",
        "",
        "How measured: per-call `perf_counter_ns` around one call in Python, after a warm-up; "
        "the Python rows of a table are interleaved in rounds; C-loop rows are the generated "
        "example program's own `clock_gettime` per call (`analyzer codegen CASE`, gcc `-O2`). "
        "All rows of a scenario see the same inputs: the schedule of the bench case walked "
        f"open-loop at 2 kHz (state held at q0), targets moving, β going 0 → 1 through each "
        f"transition window of {args['window']} steps. The step-Function rows include the task "
        "model (kinematics, dynamics, task rows) inside the Function, and so does the default "
        "'run step' row (what `analyzer run` times per step); the controller.step and "
        "reference rows take already-evaluated task rows (add the 'task model alone' row).",
        "",
    ]
    for level, title in (
        ("torque", "7-DoF Panda, torque level (ID), 3 levels"),
        ("velocity", "7-DoF Panda, velocity level (IK), 3 levels"),
    ):
        hqp = results["hqp"][level]
        lines += [
            f"## {title}",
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
            *table(hqp["rows"]),
            "",
            "Agreement with the per-QP qpOASES reference path (max |Δ command| over 20 "
            "steps of the window, " + ("N m" if level == "torque" else "rad/s") + "):",
            "",
            *[
                f"- {scenario}: " + ", ".join(f"{k} {v:.1e}" for k, v in diffs.items())
                for scenario, diffs in hqp["agreement"].items()
            ],
            "",
            "The solvers agree to their tolerances (the paths with the same solver to 1e-9, "
            "tests/test_step.py). The numpy baseline has no damping and, during transitions, "
            "blends two cascades instead of Kim's construction, so it differs by design; on "
            "the plain window it shows how close an undamped lexicographic solution is.",
            "",
        ]
    paper = results["hqp"]["torque"]["rows"]
    swap_c = find(paper, "swap in progress", "daqp · generated C, C loop")
    plain_c = find(paper, "plain cascade", "daqp · generated C, C loop")
    swap_d = find(paper, "swap in progress", "qpOASES · run step")
    plain_d = find(paper, "plain cascade", "qpOASES · run step")
    lines += [
        "### Beside the paper (Kim 2019, C++ qpOASES, i7 4.2 GHz, 7-DoF torque level)",
        "",
        "| | with a transition | without | ratio |",
        "|---|---|---|---|",
        "| paper | 370 ± 130 µs | 230 ± 140 µs | 1.6 |",
        f"| ours, generated C (daqp), C loop | {_fmt(swap_c.stats.median)} µs | "
        f"{_fmt(plain_c.stats.median)} µs | {swap_c.stats.median / plain_c.stats.median:.2f} |",
        f"| ours, default path (qpOASES, run step from Python, model included) | "
        f"{_fmt(swap_d.stats.median)} µs | {_fmt(plain_d.stats.median)} µs | "
        f"{swap_d.stats.median / plain_d.stats.median:.2f} |",
        "",
        "Medians (the paper gives mean ± std); the paper's transition is a 2-task swap (6 QPs), "
        f"ours a 3-level swap of levels 1 ↔ 2 ({swap_d.qps} QPs) with the model evaluation "
        "included.",
        "",
        "### Where the default path spends its time",
        "",
        "From the diagnostic rows of the torque table (medians, measured side by side):",
        "",
        *split_lines(paper, results["hqp"]["torque"]["qpoases_solver_us"]),
        "",
        "cProfile of the run step on the swap window (own time; the step Function's C "
        "work is counted in `CompiledEvaluator.__call__`, which calls it):",
        "",
        "```",
        results["hqp"]["torque"]["profile"],
        "```",
        "",
        "## Planar arm (Lee 2012 Sec. V-A): IDV and continuous inverse",
        "",
        "ee (2 rows) highest, link2 (2 rows) inserted below over the window; 3 joints. "
        "'QPs' = pseudo-inverse cascades solved.",
        "",
        *table(results["lee"]),
        "",
        "## Growth with the number of tasks n (Panda, velocity level, one 1-row task per level)",
        "",
        f"{results['scan_steps']} calls per point. IDV 'one inserting' = the lowest task at "
        "h = 0.5; 'all partial' = every task at h = 0.5 (worst case, 2^n sub-problems). HQP = "
        "one step Function (qpOASES, buffer API, model included).",
        "",
        "| n | IDV one inserting µs | cascades | IDV all partial µs | cascades | HQP plain µs | "
        "QPs | HQP insertion µs | QPs |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results["scan"]:
        lines.append(
            f"| {r['n']} | {_fmt(r['idv_one'].median)} | {r['idv_one_cascades']} | "
            f"{_fmt(r['idv_all'].median)} | {r['idv_all_cascades']} | "
            f"{_fmt(r['hqp_plain'].median)} | {r['hqp_plain_qps']} | "
            f"{_fmt(r['hqp_insert'].median)} | {r['hqp_insert_qps']} |"
        )
    fit = results["fit"]
    lines += [
        "",
        f"Fitted growth (least squares on log median): IDV all partial ∝ {fit['b_all']:.2f}^n "
        f"(the memoised recursion solves 2^n sub-problems, the paper's enumeration n!); IDV one "
        f"inserting ∝ n^{fit['a_one']:.2f}.",
        "",
    ]
    whole = results.get("reproduce")
    lines += ["## Whole reproduction, memory, logging", ""]
    if whole is None:
        lines += ["`analyzer reproduce` and the peak-RSS run: skipped (`--quick`).", ""]
    else:
        s, run = whole["summary"], whole["run"]
        log = sum(c["log_time_s"] for c in whole["cases"])
        loop = sum(c["wall_time_s"] for c in whole["cases"])
        ctrl = sum(c["controller_s"] for c in whole["cases"])
        jobs = int(s.get("jobs", 1))
        budget = jobs * s["wall_time_s"]  # process-seconds of the run
        lines += [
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
            "| case | steps | loop s | controller s | log s | median controller µs |",
            "|---|---|---|---|---|---|",
            *[
                f"| {c['name']} | {c['steps']} | {c['wall_time_s']:.1f} | "
                f"{c['controller_s']:.1f} | {c['log_time_s']:.1f} | {c['median_step_us']:.0f} |"
                for c in whole["cases"]
            ],
            "",
        ]
        rss = results["rss"]
        lines += [
            f"Peak RSS of the longest case (`analyzer run {rss['case']}`, {rss['steps']} steps, "
            f"alone in a subprocess): {rss['maxrss_kib'] / 1024:.0f} MiB "
            f"({rss['wall_s']:.1f} s wall).",
            "",
        ]
    lines += ["## Goals of issue 6", "", *results["goals"], ""]
    return "\n".join(lines)


# --------------------------------------------------------------------------- main


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark, write ``--out`` and print it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10000, help="timed calls per row")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "BENCH.md")
    parser.add_argument(
        "--quick", action="store_true", help="smoke run: tiny windows, no reproduce / RSS runs"
    )
    args = parser.parse_args(argv)
    window = max(int(args.steps), 10)
    rounds = 5 if not args.quick else 2
    warmup = min(200, window // 5)
    scan_steps = min(window, 200)
    load_start = " ".join(f"{x:.2f}" for x in os.getloadavg())
    results: dict[str, Any] = {
        "args": {"steps": args.steps, "quick": args.quick, "window": window},
        "load_start": load_start,
        "hqp": {},
        "scan_steps": scan_steps,
    }
    with stdout_to_stderr():
        for level in ("torque", "velocity"):
            bench = hqp_bench(level, window, codegen=True)
            info = hqp_table(bench, rounds=rounds, warmup=warmup, quick=args.quick)
            info["agreement"] = check_agreement(bench)
            results["hqp"][level] = info
        results["lee"] = lee_table(window, rounds=rounds, warmup=warmup)
        results["scan"] = scan_rows(range(2, 9), scan_steps)
        if not args.quick:
            results["reproduce"] = reproduce_info()
            results["rss"] = longest_case_rss()
    results["goals"], results["fit"] = goals_section(
        results["hqp"], results["scan"], results.get("reproduce")
    )
    results["machine"] = machine()
    text = render(results)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
