"""Open-loop walks of a case's schedule: the state held at q0, dq0, every step's plan.

:func:`open_loop` looks up the HQP plan of every control step as the controller would
(:func:`plan_and_weights`) and builds one step Function per distinct plan
(:class:`~analyzer.controllers.hqp.compiled_step.StepFunction`, the SX task model
inlined); :func:`schedule_rows` encodes the walk as the table the exported C reads
(:func:`analyzer.export.export_step_package`), :func:`check_open_loop` compares every
plan's step Function with the fused controller before anything is written, and
:func:`evaluate_open_loop` / :func:`reference_commands` give the commands of the walk
(benches, tests).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from analyzer.controllers.base import StepInput
from analyzer.controllers.hqp.compiled_step import StepFunction, step_evaluator, step_evaluators
from analyzer.errors import AnalyzerError
from analyzer.simulation.setup import Setup, step_input, task_parameters
from analyzer.stack import stack_text


def hqp_controller(setup: Setup, **overrides: Any) -> Any:
    """A new HQP controller for the case of ``setup``, its options updated by ``overrides``.

    Raises:
        CaseError: the case's controller is not ``hqp``.
    """
    from analyzer.controllers.hqp import HQPController

    case = setup.case
    if case.controller != "hqp":
        raise case.error("controller", "'hqp' (a compiled step needs HQP plans)", case.controller)
    options = {**dict(case.controller_options), **overrides}
    return HQPController(nq=setup.model.nv, level=case.level, transition=case.transition, **options)


def plan_and_weights(controller: Any, inp: StepInput) -> tuple[Any, np.ndarray]:
    """The compiled plan the HQP ``controller`` solves for ``inp``, and its weight vector.

    The weights are those of ``HQPController.step``: β clipped to [0, 1], and the
    activation ``h`` of every partial state-driven task clipped to [0, 1], in
    ``plan.weights`` order.

    Raises:
        AnalyzerError: the controller has no construction for this step.
    """
    compiled, weights = controller.plan(inp)
    if isinstance(compiled, Exception):
        raise AnalyzerError(f"hqp: no compiled step for {inp.old} -> {inp.new}: {compiled}")
    return compiled, np.array(weights, dtype=float)


@dataclass(frozen=True)
class OpenLoop:
    """A case's schedule run open-loop (q, dq held at the initial state).

    Attributes:
        steps: step Functions, one per distinct plan met, in order of first use.
        labels: for each step Function, the stacks it solves (``old -> new`` during an
            event) and its partial activations, as text.
        plan: (n_steps,) index into ``steps`` of each control step.
        params: (n_steps, n_params) task parameters p of each step.
        weights: per step, the weight vector of its plan.
        q, dq: the held state.
        dt: control period in s.
        controller: the HQP controller whose plans the steps hold (fused mode).
    """

    steps: tuple[StepFunction, ...]
    labels: tuple[str, ...]
    plan: np.ndarray
    params: np.ndarray
    weights: tuple[np.ndarray, ...]
    q: np.ndarray
    dq: np.ndarray
    dt: float
    controller: Any = None

    @property
    def max_weights(self) -> int:
        """The largest weight vector of the plans (width of the weights in a table row)."""
        return max(len(s.layout.weights) for s in self.steps)


def _label(inp: StepInput, compiled: Any) -> str:
    """What a plan solves, e.g. ``(T2) < (T3) < (T1) -> (T3) < (T2) < (T1), weights beta``."""
    stacks = stack_text(inp.new)
    if inp.in_transition and len(compiled.plan.cascades) > 1:
        stacks = f"{stack_text(inp.old)} -> {stacks}"
    weights = ", ".join(compiled.plan.weights) or "none"
    return f"{stacks}; {len(compiled.nodes)} QPs; weights: {weights}"


def open_loop(
    setup: Setup, *, solver: str, steps: int | None = None, prefix: str = "step"
) -> OpenLoop:
    """Walk the schedule of ``setup`` at its control rate with the state held at q0, dq0.

    Every control step's plan is looked up as the controller would (:func:`plan_and_weights`), so
    the result holds every stack shape the schedule meets (for state-driven activations:
    the shapes met at the held state). Step Functions are named ``<prefix>_<i>``.

    Args:
        setup: a prepared HQP case.
        solver: conic plugin of the steps (``qrqp`` or ``daqp`` for C; any for Python).
        steps: number of control steps (default: the whole case, ``case.steps + 1``).
        prefix: C-identifier prefix of the step Function names.
    """
    controller = hqp_controller(setup, solver=solver, mode="fused")
    case = setup.case
    q, dq = setup.initial()
    n = case.steps + 1 if steps is None else int(steps)
    found: dict[int, int] = {}
    functions: list[StepFunction] = []
    labels: list[str] = []
    plan_index, params, weights = np.zeros(n, dtype=int), [], []
    for k in range(n):
        t = k * case.dt
        inp = step_input(setup, t, q, dq)
        compiled, w = plan_and_weights(controller, inp)
        if id(compiled) not in found:
            found[id(compiled)] = len(functions)
            functions.append(StepFunction(setup.task_model, compiled, f"{prefix}_{len(functions)}"))
            labels.append(_label(inp, compiled))
        plan_index[k] = found[id(compiled)]
        params.append(task_parameters(setup, t))
        weights.append(w)
    return OpenLoop(
        tuple(functions),
        tuple(labels),
        plan_index,
        np.array(params).reshape(n, -1),
        tuple(weights),
        q,
        dq,
        case.dt,
        controller,
    )


def schedule_rows(loop: OpenLoop) -> np.ndarray:
    """The open loop as run-length encoded table rows ``[count, plan, weights, p]``.

    The weights are padded with zeros to :attr:`OpenLoop.max_weights`; consecutive steps
    with equal plan, weights and p become one row with ``count`` > 1.
    """
    width = loop.max_weights
    rows: list[np.ndarray] = []
    for k, plan in enumerate(loop.plan):
        w = np.zeros(width)
        w[: loop.weights[k].size] = loop.weights[k]
        body = np.concatenate([[plan], w, loop.params[k]])
        if rows and np.array_equal(rows[-1][1:], body):
            rows[-1][0] += 1
        else:
            rows.append(np.concatenate([[1.0], body]))
    return np.array(rows).reshape(len(rows), 2 + width + loop.params.shape[1])


def evaluate_open_loop(
    loop: OpenLoop, *, codegen: bool = False, steps: Sequence[int] | None = None
) -> np.ndarray:
    """The command of the steps ``steps`` (default all) of ``loop``, (len(steps), nv)."""
    evaluators = step_evaluators(loop.steps, codegen=codegen)
    steps = range(len(loop.plan)) if steps is None else steps
    out = np.zeros((len(steps), loop.dq.size))  # the command: nv numbers
    for row, k in enumerate(steps):
        out[row] = evaluators[loop.plan[k]](loop.q, loop.dq, loop.params[k], loop.weights[k])[1]
    return out


def check_open_loop(setup: Setup, loop: OpenLoop, solver: str) -> None:
    """Solve every plan of ``loop`` at its first, middle and last step twice: through the
    controller that built it (fused path, every QP's status read) and through its step
    Function (what is exported), and compare the commands.

    The exported C keeps ``error_on_fail = false`` and cannot tell a failed QP from a
    solved one, so the check runs before anything is written.

    Raises:
        SolverError: a QP of a plan fails there, the command is not finite (qrqp and DAQP
            stop on the linearly dependent fixed rows of a conflicting non-final level, see
            :mod:`analyzer.controllers.hqp.solvers`), or the step Function disagrees with
            the controller, naming the plan, the step and the QP.
    """
    from analyzer.errors import SolverError

    for i, (step, label) in enumerate(zip(loop.steps, loop.labels, strict=True)):
        where = np.flatnonzero(loop.plan == i)
        evaluator = step_evaluator(step)
        for k in sorted({int(where[0]), int(where[where.size // 2]), int(where[-1])}):
            inp = step_input(setup, k * loop.dt, loop.q, loop.dq)
            if plan_and_weights(loop.controller, inp)[0] is not step.compiled:
                raise AnalyzerError(f"open loop: step {k} is not solved by plan {i} ({label})")
            result = loop.controller.step(inp)
            if not result.found:
                raise SolverError(solver, f"plan {i} ({label}) fails at step {k}: {result.status}")
            command = evaluator(loop.q, loop.dq, loop.params[k], loop.weights[k])[1]
            expected = result.command
            if setup.case.level == "torque":
                expected = inp.mass_matrix @ expected + inp.bias
            scale = max(1.0, float(np.abs(expected).max()))
            if not np.allclose(command, expected, rtol=0.0, atol=1e-8 * scale):
                raise SolverError(
                    solver,
                    f"plan {i} ({label}): the step Function's command differs from the "
                    f"controller's by {np.abs(command - expected).max():.1e} at step {k}",
                )


def reference_commands(setup: Setup, *, solver: str, times: Sequence[float]) -> np.ndarray:
    """Commands of the per-QP Python reference path at ``times``, state held at q0, dq0."""
    controller = hqp_controller(setup, solver=solver, mode="reference")
    case = setup.case
    q, dq = setup.initial()
    out = []
    for t in times:
        inp = step_input(setup, t, q, dq)
        res = controller.step(inp)
        u = np.asarray(res.command, float)
        out.append(inp.mass_matrix @ u + inp.bias if case.level == "torque" else u)
    return np.array(out)
