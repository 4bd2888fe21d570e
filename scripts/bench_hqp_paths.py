"""The Panda bench case of the HQP tables and every path evaluated on it.

:func:`hqp_bench` prepares the 7-DoF case at one level (insertion, plain 3-level cascade,
swap) and walks its schedule open-loop at 2 kHz with the state held at q0
(:func:`analyzer.simulation.open_loop.open_loop`), targets moving on ellipses/lines so every
QP differs from the previous one (qpOASES cannot simply reuse its last active set), β
moving from 0 to 1 through every transition window: all rows of a scenario see these
inputs. :func:`hqp_paths` builds the Python-side evaluators by row label,
:func:`c_loop_rows` times the generated example program (its own ``clock_gettime``), and
:func:`baseline_step` is the numpy null-space baseline. ``bench_hqp.py`` times them.
"""

from __future__ import annotations

import subprocess
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from benchlib import DT, HEAD, PANDA_Q0, Call, Row, Stats, load, window_steps

# --------------------------------------------------------------------------- case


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


# --------------------------------------------------------------------------- paths


@dataclass(frozen=True)
class HQPBench:
    """The inputs and evaluators of one 7-DoF bench case (one level).

    Attributes:
        level: ``torque`` or ``velocity``.
        setup: the prepared bench case.
        loops: its open-loop walk per solver (qpoases, qrqp, daqp).
        inputs: the controller's StepInput of every control step.
        windows: the control steps of each measured scenario.
        qps: QPs per step of each scenario's plan.
        slack_setup: the same case with ``equality_slacks = "keep"`` (DAQP diagnostic).
    """

    level: str
    setup: Any
    loops: dict[str, Any]
    inputs: list[Any]
    windows: dict[str, range]
    qps: dict[str, int]
    slack_setup: Any


def hqp_bench(level: str, window: int, *, codegen: bool) -> HQPBench:
    """Prepare the Panda bench case at ``level`` and its open loops for every solver."""
    from analyzer.simulation.open_loop import open_loop
    from analyzer.simulation.setup import step_input

    setup = load(panda_case(level, window), codegen=codegen)
    keep = panda_case(level, window)
    keep["controller_options"] = {**keep["controller_options"], "equality_slacks": "keep"}
    loops = {solver: open_loop(setup, solver=solver) for solver in ("qpoases", "qrqp", "daqp")}
    loop = loops["qpoases"]
    inputs = [step_input(setup, k * DT, loop.q, loop.dq) for k in range(len(loop.plan))]
    windows = {name: window_steps(i, window) for name, i in PANDA_WINDOWS.items()}
    slack_setup = load(keep, codegen=codegen)
    qps = {}
    for name, steps in windows.items():
        plans = set(loop.plan[list(steps)].tolist())
        if len(plans) != 1:
            raise RuntimeError(f"{level} window {name!r} spans plans {sorted(plans)}")
        qps[name] = loop.steps[plans.pop()].layout.nodes
    return HQPBench(level, setup, loops, inputs, windows, qps, slack_setup)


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
    from dataclasses import replace

    from analyzer.controllers.hqp.compiled_step import StepFunction, step_evaluators
    from analyzer.simulation.open_loop import hqp_controller, plan_and_weights

    inputs, setup = bench.inputs, bench.setup
    fused = hqp_controller(setup, solver="qpoases", mode="fused")
    reference = hqp_controller(setup, solver="qpoases", mode="reference")
    p_of = [task_params(setup, k) for k in range(len(inputs))]
    probe = hqp_controller(setup, solver="qpoases", mode="fused")
    plans = [plan_and_weights(probe, inp) for inp in inputs]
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
    run_step = setup.controller  # bound to the case's task model: the run's compiled step
    # the run step's Function alone: the loop's plans with the compiled task model inside
    # (the loop's own step Functions hold the SX model, for C export)
    compiled_model_steps = [
        StepFunction(setup.task_model, s.compiled, f"bench_step_{i}", setup.task_eval.function)
        for i, s in enumerate(bench.loops["qpoases"].steps)
    ]
    paths: dict[str, Call] = {
        "qpOASES · run step (StepRunner: model + plan as one Function) — default": lambda k: (
            run_step.step(replace(inputs[k], parameters=p_of[k]))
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
    """The task parameter vector of control step k (targets at t = k dt)."""
    from analyzer.simulation.setup import task_parameters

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
