"""One compiled control step per stack shape: task model and HQP cascade in ONE Function.

The controller's fused path (:class:`~analyzer.controllers.hqp.cascade.CompiledPlan`)
evaluates one MX Function of the step's numbers (task rows already evaluated and packed in
Python) per plan. This module puts the case's task model (q, dq, p -> rows, M, h) and that
plan into one CasADi Function per plan (a *step shape*: the cascades of a nominal stack,
or of one transition with its set of QPs), which is what a case run calls for the HQP
controller by default (:class:`StepRunner`, controller option ``mode = "step"``):

    step(q, dq, p, weights) -> (u, command, node_u, node_slack, output_slack,
                                value, target, error, signal[, residuals])

``u`` is dq (velocity level) or ddq (acceleration/torque), ``command`` is u or the torque
τ = M u + h; ``weights`` are the plan's weights in ``Plan.weights`` order (β, then one
activation per partial state-driven task); ``residuals`` (the run's step Functions,
``StepFunction(..., residuals=True)``): every task's residual for the command, each QP's
solution and the free command (:func:`task_residuals`). Called through the buffer API it costs one
call per step; with qrqp or DAQP it is also generated to C
(:func:`analyzer.export.export_step_package`, ``analyzer codegen CASE``), model evaluation
included.

What is not inside the Function, and why:

* the choice of the plan (which tasks are present, partial, in transition) and the weight
  values: they depend on the schedule and on state-driven activations, which are scalar
  decisions made once per step in Python (or, in the exported C, read from the schedule
  table written by Python);
* solver statuses: a CasADi ``conic`` call has no status output. The exported C keeps
  ``error_on_fail = false`` and outputs every QP's solution and slack to check; the run
  (:class:`StepRunner`) sets ``error_on_fail = true``, so a failed QP stops the evaluation
  with an error, and only then reads the conic statistics to name the QP (reading them
  every step costs ≈ 5 µs per QP, results/BENCH.md);
* the split of a task by its singular directions (Kim 2019 eq. (20)-(22): a
  column-pivoted QR with a sign rule, :mod:`analyzer.tasks.singular_split`), computed in
  numpy from the task Function's rows: a run's step Function of such a case takes the
  sub-tasks' rows as one more input, ``split`` (:class:`SplitInput`); the exported C
  and the open loop refuse these cases.

:func:`step_input` builds the :class:`StepInput` the run loop would build at a chosen
state, from the same compiled task Function and row assembly, for tests and benches.
"""

from __future__ import annotations

import io
import math
import os
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from analyzer.controllers.base import PlanQuery, StepInput, StepResult, TaskRows
from analyzer.errors import AnalyzerError
from analyzer.simulation.evaluator import CompiledEvaluator
from analyzer.simulation.setup import (
    Setup,
    SplitTask,
    build_task_function,
    expand_stack,
    scaled_rows,
    split_task,
    sub_tasks,
    task_parameters,
    task_rows,
)
from analyzer.stack import Stack

STEP_INPUTS: tuple[str, ...] = ("q", "dq", "p", "weights")
STEP_OUTPUTS: tuple[str, ...] = (
    "u",
    "command",
    "node_u",
    "node_slack",
    "output_slack",
    "value",
    "target",
    "error",
    "signal",
)


# --------------------------------------------------------------------------- step inputs


def step_input(
    setup: Setup,
    t: float,
    q: np.ndarray,
    dq: np.ndarray,
    *,
    stacks: tuple[Stack, Stack, float] | None = None,
) -> StepInput:
    """The step input of the run loop at time ``t`` (s) and state ``(q, dq)``.

    Args:
        setup: a prepared case (:func:`analyzer.simulation.prepare`).
        t: time in s (targets and, unless ``stacks`` is given, the schedule state).
        q, dq: joint positions and velocities.
        stacks: ``(old, new, beta)`` to use instead of the schedule's state at ``t``
            (nominal stacks; split tasks are expanded as in the run loop).

    Returns:
        The input, with copies of every array (safe to keep).
    """
    q, dq = np.asarray(q, float), np.asarray(dq, float)
    out = setup.task_eval(q, dq, task_parameters(setup, t))
    rows, activation = task_rows(setup, out[0], out[1], out[2], out[6])
    if stacks is None:
        state = setup.schedule.state(t)
        stacks = (state.old, state.new, state.beta)
    old, new, beta = stacks
    dynamic = setup.case.level != "velocity"
    return StepInput(
        t=float(t),
        q=q.copy(),
        dq=dq.copy(),
        tasks=rows,
        old=expand_stack(old, setup.split),
        new=expand_stack(new, setup.split),
        beta=float(beta),
        activation=activation,
        mass_matrix=out[7].copy() if dynamic else None,
        bias=out[8].copy() if dynamic else None,
    )


# --------------------------------------------------------------------------- plans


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
    return HQPController(nq=setup.model.nq, level=case.level, transition=case.transition, **options)


def plan_of(controller: Any, inp: StepInput) -> tuple[Any, np.ndarray]:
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


# --------------------------------------------------------------------------- step function


def symbolic_task_function(setup: Setup) -> ca.Function:
    """The case's task Function as SX (not the compiled library the run loop calls)."""
    evaluator, _, _ = build_task_function(setup.case, setup.model, setup.tasks, False)
    return evaluator.function


@dataclass(frozen=True)
class StepLayout:
    """Sizes of the inputs and outputs of a step Function (for C headers and tables).

    Attributes:
        nq: joints.
        n_params: task parameters p.
        weights: names of the weights, in input order.
        nodes: number of QPs (``node_u`` holds nq numbers per QP).
        tasks: tasks of the plan, in the order of its rows.
    """

    nq: int
    n_params: int
    weights: tuple[str, ...]
    nodes: int
    tasks: tuple[str, ...]


@dataclass(frozen=True)
class SplitInput:
    """The ``split`` input of a run's step Function: the rows of every split sub-task.

    Per sub-task (``n.ns`` then ``n.s`` of every split task ``n``, in case order): its
    rows A (column-major), lower and upper, packed one after the other. The rows are
    those the controller's paths get (:func:`analyzer.simulation.setup.task_rows`): the
    split of the task's rows scaled by sqrt(weight), so they enter the plan unscaled.

    Attributes:
        subs: (sub-task, task, rows, offset) of each sub-task.
        size: length of the input.
        nq: joints (columns of A).
    """

    subs: tuple[tuple[str, str, int, int], ...]
    size: int
    nq: int

    @classmethod
    def of(cls, setup: Setup) -> SplitInput:
        """The layout of the split tasks of ``setup``'s case (empty without any)."""
        from analyzer.tasks.singular_split import split_sizes

        nq, offset, subs = setup.model.nq, 0, []
        for lay in setup.layouts:
            if lay.name in setup.split:
                sizes = split_sizes(lay.rows.stop - lay.rows.start)
                for sub, rows in zip(sub_tasks(lay.name), sizes, strict=True):
                    subs.append((sub, lay.name, rows, offset))
                    offset += rows * (nq + 2)
        return cls(tuple(subs), offset, nq)

    def vector(self, rows: Mapping[str, TaskRows]) -> np.ndarray:
        """The input holding the sub-tasks' ``rows`` (by sub-task name)."""
        out = np.zeros(self.size)
        for sub, _, n_rows, offset in self.subs:
            r, n = rows[sub], n_rows * self.nq
            out[offset : offset + n] = r.A.ravel(order="F")
            out[offset + n : offset + n + n_rows] = r.lower
            out[offset + n + n_rows : offset + n + 2 * n_rows] = r.upper
        return out

    def pack(self, setup: Setup, A, lo, up) -> tuple[np.ndarray, dict[str, SplitTask]]:
        """The input at a step from the task Function's rows, and each task's split."""
        splits = {
            task: split_task(setup, scaled_rows(setup, task, A, lo, up))
            for task in dict.fromkeys(task for _, task, _, _ in self.subs)
        }
        rows = {r.name: r for split in splits.values() for r in (split.ns, split.s)}
        return self.vector(rows), splits

    def rows(self, x: ca.MX, sub: str) -> tuple[ca.MX, ca.MX, ca.MX]:
        """(A, lower, upper) of sub-task ``sub`` in the input ``x``."""
        _, _, rows, offset = next(s for s in self.subs if s[0] == sub)
        n = rows * self.nq
        A = ca.reshape(x[offset : offset + n], rows, self.nq)
        return A, x[offset + n : offset + n + rows], x[offset + n + rows : offset + n + 2 * rows]


class StepFunction:
    """ONE CasADi Function of a plan: task model, row scaling and every QP of the step.

    ``function(q, dq, p, weights)`` returns :data:`STEP_OUTPUTS` (module docstring). The
    task rows are scaled by ``sqrt(weight)`` of their task, as the run loop does
    (:func:`analyzer.simulation.setup.task_rows`), and handed to the plan's fused cascade in
    the plan's task order; at the velocity level the cascade's mass/bias inputs are zeros
    (unused). ``node_u`` stacks every QP's solution u in solve order (QP k at entries
    ``k nq ... (k + 1) nq - 1``).

    Args:
        setup: the prepared case.
        compiled: a fused :class:`~analyzer.controllers.hqp.cascade.CompiledPlan`.
        name: the CasADi/C name of the Function.
        tasks: the SX task Function (default :func:`symbolic_task_function`; pass it to
            share one among several plans).
        residuals: also output ``residuals`` (n_tasks, nodes + 2): every task's residual
            for the command, the solution of each QP in solve order and the free command
            (no level solved: u = 0, or τ = 0 at the torque level), :func:`task_residuals`;
            with ``split``, the sub-tasks' rows follow the tasks' (:attr:`SplitInput.subs`
            order).
        split: the case splits tasks by their singular directions: take the sub-tasks'
            rows as the last input, ``split`` (:class:`SplitInput`).

    Raises:
        AnalyzerError: the plan is not fused, or the case splits tasks by singular
            directions (computed in numpy) and ``split`` is False.
    """

    def __init__(
        self,
        setup: Setup,
        compiled: Any,
        name: str,
        tasks: ca.Function | None = None,
        *,
        residuals: bool = False,
        split: bool = False,
    ) -> None:
        if compiled.mode != "fused":
            raise AnalyzerError(f"step {name!r}: expected a fused plan, got mode {compiled.mode!r}")
        if setup.split and not split:
            raise AnalyzerError(
                f"{setup.case.file}: tasks {sorted(setup.split)}: expected tasks without a "
                "singular split (the split is computed in numpy, outside CasADi)"
            )
        self.compiled = compiled
        nq = setup.model.nq
        task_fn = tasks if tasks is not None else symbolic_task_function(setup)
        n_params = task_fn.size1_in(2)
        weights = tuple(compiled.plan.weights)
        self.layout = StepLayout(nq, n_params, weights, len(compiled.nodes), compiled.tasks)
        q, dq = ca.MX.sym("q", nq), ca.MX.sym("dq", nq)
        p, w = ca.MX.sym("p", n_params), ca.MX.sym("weights", len(weights))
        inputs, input_names = [q, dq, p, w], list(STEP_INPUTS)
        out = task_fn(q, dq, p)
        A, lo, up = out[0], out[1], out[2]
        where = {lay.name: lay.rows for lay in setup.layouts}
        layout = SplitInput.of(setup) if split else SplitInput((), 0, nq)
        x_split = ca.MX.sym("split", layout.size)
        if split:
            inputs.append(x_split)
            input_names.append("split")

        def selected(tasks: Sequence[str]) -> tuple[ca.MX, ca.MX, ca.MX]:
            """The rows of ``tasks`` (of the task Function) in order, each scaled by
            sqrt(weight) (task_rows): one selection (and one product) per matrix."""
            index = [i for t in tasks for i in range(A.shape[0])[where[t]]]
            scale = np.concatenate(
                [
                    np.full(len(range(A.shape[0])[where[t]]), math.sqrt(setup.tasks[t].weight))
                    for t in tasks
                ]
                or [np.zeros(0)]
            )

            def stacked(x: ca.MX) -> ca.MX:
                rows = x[index, :]
                if np.all(scale == 1.0):
                    return rows
                return rows * ca.repmat(ca.DM(scale), 1, x.shape[1])

            return stacked(A), stacked(lo), stacked(up)

        subs = {sub for sub, *_ in layout.subs}
        if not subs.intersection(compiled.tasks):
            A_plan, lo_plan, up_plan = selected(compiled.tasks)
        else:  # sub-tasks' rows from the split input, the others' as above
            parts = [
                layout.rows(x_split, t) if t in subs else selected([t]) for t in compiled.tasks
            ]
            A_plan, lo_plan, up_plan = (ca.vertcat(*(r[i] for r in parts)) for i in range(3))
        if setup.case.level == "velocity":
            M, h = ca.MX.zeros(nq, nq), ca.MX.zeros(nq)
        else:
            M, h = out[7], out[8]
        u, node_u, node_slack, output_slack = compiled.function(
            ca.vec(A_plan), lo_plan, up_plan, w, ca.vec(M), h
        )
        command = ca.mtimes(M, u) + h if setup.case.level == "torque" else u
        outputs = [u, command, node_u, node_slack, output_slack, *out[3:7]]
        names = list(STEP_OUTPUTS)
        if residuals:
            torque = setup.case.level == "torque"
            free = ca.solve(M, -h) if torque else ca.MX.zeros(nq)
            commands = ca.horzcat(u, ca.reshape(node_u, nq, len(compiled.nodes)), free)
            residual = task_residuals(setup, A, lo, up, commands)
            if layout.subs:
                scales = [setup.row_specs[task][1] for _, task, _, _ in layout.subs]
                sub_rows = [layout.rows(x_split, sub) for sub, *_ in layout.subs]
                residual = ca.vertcat(residual, box_residuals(sub_rows, scales, commands))
            outputs.append(ca.densify(residual))  # read as a dense buffer (an empty
            names.append("residuals")  # sub-task, of a one-row split task, is all zeros)
        self.function = ca.Function(name, inputs, outputs, input_names, names)


def squared_violation(A: ca.MX, lo: ca.MX, up: ca.MX, commands: ca.MX) -> ca.MX:
    """Square of the distance of each row of ``A u`` to [lo, up], for each column u of
    ``commands`` (:func:`analyzer.simulation.record.box_violation` in CasADi)."""
    from analyzer.simulation.record import box_violation

    n = commands.shape[1]
    violation = box_violation(
        ca.mtimes(A, commands), ca.repmat(lo, 1, n), ca.repmat(up, 1, n), maximum=ca.fmax
    )
    return violation * violation


def task_residuals(setup: Setup, A: ca.MX, lo: ca.MX, up: ca.MX, commands: ca.MX) -> ca.MX:
    """Residual of every task of the case (rows of ``setup.layouts``) for each column of
    ``commands`` (nq, n): the Euclidean distance of its rows ``A u`` to the box [lo, up]
    (unscaled rows: task units), shape (n_tasks, n).

    The formula of the run's numpy residuals (:func:`analyzer.simulation.record.
    box_violation`), in CasADi's arithmetic: equal to rounding (≈ 1e-16 absolute), not bit
    for bit. Each task sums its own rows, so an infinite violation of one task (an
    infinite bound) stays its own, as in numpy; ``fmax`` would drop a NaN where numpy
    keeps it, but the step never gets NaN rows (the task Function's ``unusable`` count)
    and its commands are checked finite before the residuals are used.
    """
    squares = squared_violation(A, lo, up, commands)
    return ca.sqrt(ca.vertcat(*(ca.sum1(squares[lay.rows, :]) for lay in setup.layouts)))


def box_residuals(
    rows: Sequence[tuple[ca.MX, ca.MX, ca.MX]], scales: Sequence[float], commands: ca.MX
) -> ca.MX:
    """Residual of each task of ``rows`` ((A, lower, upper), rows scaled by ``scales``)
    for each column of ``commands``, in task units, shape (len(rows), n) (the split
    sub-tasks' residuals, as :func:`task_residuals`)."""
    return ca.vertcat(
        *(
            ca.sqrt(ca.sum1(squared_violation(A, lo, up, commands))) / scale
            for (A, lo, up), scale in zip(rows, scales, strict=True)
        )
    )


def step_evaluator(step: StepFunction, *, codegen: bool = False) -> CompiledEvaluator:
    """A buffer-API evaluator of ``step.function`` (compiled to C first if ``codegen``).

    Raises:
        SolverError: ``codegen`` with a plugin that cannot be generated (qpOASES).
    """
    return step_evaluators([step], codegen=codegen)[0]


def step_evaluators(
    steps: Sequence[StepFunction], *, codegen: bool = False, flags: tuple[str, ...] | None = None
) -> list[CompiledEvaluator]:
    """Buffer-API evaluators of several step Functions, compiled into ONE library if ``codegen``.

    Args:
        steps: step Functions with distinct names.
        codegen: generate C, compile it (one gcc call, cached) and load it back.
        flags: gcc flags (default :data:`analyzer.codegen.DEFAULT_FLAGS`).

    Raises:
        SolverError: ``codegen`` with a plugin that cannot be generated (qpOASES).
    """
    from analyzer.codegen import DEFAULT_FLAGS, compile_functions

    functions = [s.function for s in steps]
    if codegen:
        compiled = compile_functions(functions, "steps", flags=flags or DEFAULT_FLAGS)
        functions = [compiled[f.name()] for f in functions]
    return [CompiledEvaluator(f) for f in functions]


# --------------------------------------------------------------------------- run loop


class StepRunner:
    """The controller call of a case run for the HQP controller: ONE Function per step.

    For every plan the run meets (built lazily, then cached per stack shape), a
    :class:`StepFunction` of the case's compiled task model and the fused plan (with its
    residuals) is evaluated through the buffer API: ``runner.solve(query, q, dq, p)``
    copies q, dq, the task parameters p and the plan weights in, evaluates, and returns
    the :class:`~analyzer.controllers.base.StepResult` of ``HQPController.step`` (same
    plan, same solver, same command) except that ``level_commands`` is empty and
    ``task_residuals`` holds every task's residual for the command and each level of the
    new stack instead. The run loop still evaluates the task Function itself (values for
    the log, the state-driven activations that select the plan, M and h, the count of
    unusable numbers), so the model is evaluated twice per step.

    Failures: the conics are built with ``error_on_fail = true``, so a failed QP stops the
    evaluation with an error that names its conic (``hqp_qp<k>``); only then is that
    conic's status read. Building a new plan's step Function, or an evaluation error
    that names no QP, fails the step with the error's text. CasADi prints the failing
    conic's inputs on stderr: during the evaluation ``sys.stderr`` and file descriptor 2
    go to temporary buffers; what a failed evaluation wrote is dropped (the step's status
    says what failed), anything else is passed on to stderr by :meth:`close`.

    A case that splits tasks by their singular directions: the split is computed in
    numpy each step (:meth:`split`) and handed to the step Function as its ``split``
    input (:class:`SplitInput`); the step's residuals then also hold the sub-tasks'.

    Args:
        setup: a prepared HQP case (:meth:`applies`).
    """

    def __init__(self, setup: Setup) -> None:
        import tempfile

        options = dict(setup.case.controller_options)
        solver_options = {**dict(options.get("solver_options", {})), "error_on_fail": True}
        self.controller = hqp_controller(setup, mode="fused", solver_options=solver_options)
        self.setup = setup
        self.nq = setup.model.nq
        self._tasks = setup.task_eval.function
        self.split_input = SplitInput.of(setup)
        self._steps: dict[Any, tuple[CompiledEvaluator, dict[str, Any]]] = {}
        self._columns: dict[tuple[Any, Stack], list[int]] = {}
        self._built = 0
        self._quiet_text = io.StringIO()  # CasADi's messages, written through sys.stderr
        self._quiet = tempfile.TemporaryFile()  # noqa: SIM115 (closed by close()); native fd 2
        try:
            self._stderr = os.dup(2)
        except OSError:
            self._quiet.close()
            raise

    @staticmethod
    def applies(setup: Setup) -> bool:
        """True for an HQP case in mode ``step``."""
        mode = getattr(setup.controller, "mode", None)
        return setup.case.controller == "hqp" and mode == "step"

    @property
    def plans_built(self) -> int:
        """Step Functions built so far (one per plan met, and one per cold retry)."""
        return self._built

    def __enter__(self) -> StepRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Restore stderr, pass on what was printed there outside failures, free the files."""
        if self._quiet.closed:
            return
        os.dup2(self._stderr, 2)
        if sys.stderr is self._quiet_text:
            sys.stderr = sys.__stderr__
        self._quiet.seek(0)
        text = (self._quiet.read().decode(errors="replace") + self._quiet_text.getvalue()).strip()
        self._quiet.close()
        os.close(self._stderr)
        if text:
            print(text, file=sys.stderr)

    def _entry(self, compiled: Any) -> tuple[CompiledEvaluator, dict[str, Any]]:
        """The evaluator and the (shared, read-only) extras of ``compiled``'s step."""
        if compiled not in self._steps:
            name = f"run_step_{self._built}"
            split = bool(self.setup.split)
            tasks = self._tasks
            step = StepFunction(self.setup, compiled, name, tasks, residuals=True, split=split)
            extras = {
                "solver": self.controller.solver,
                "mode": "step",
                "qp_cascades": tuple(n.cascade for n in compiled.nodes),
                "qp_levels": tuple(n.level for n in compiled.nodes),
            }
            self._steps[compiled] = (CompiledEvaluator(step.function), extras)
            self._built += 1
        return self._steps[compiled]

    def __call__(self, inp: StepInput, p: np.ndarray) -> StepResult:
        """One control step at ``inp`` (its q, dq, stacks, β, activations, and the split
        sub-tasks' rows) and parameters p (:meth:`solve`)."""
        split = self.split_input.vector(inp.tasks) if self.split_input.subs else None
        return self.solve(inp, inp.q, inp.dq, p, split)

    def split(self, A: np.ndarray, lo: np.ndarray, up: np.ndarray):
        """The ``split`` input of a step from the task Function's rows, and each split
        task's :class:`~analyzer.simulation.setup.SplitTask` (:meth:`SplitInput.pack`)."""
        return self.split_input.pack(self.setup, A, lo, up)

    def solve(
        self,
        query: StepInput | PlanQuery,
        q: np.ndarray,
        dq: np.ndarray,
        p: np.ndarray,
        split: np.ndarray | None = None,
    ) -> StepResult:
        """One control step at state (q, dq) with task parameters p: the plan of ``query``
        (its stacks, β, activations and row shapes: a :class:`PlanQuery` is enough, the
        rows' numbers are evaluated inside the step Function), solved by its step Function.
        ``split``: the sub-tasks' rows of a case with singular splits (:meth:`split`).

        A failed evaluation is repeated once with the plan's cold copy
        (:meth:`~analyzer.controllers.hqp.controller.HQPController.retry_cold`), whose step
        Function then replaces the failed one. A step Function that cannot be built
        (``qp_count`` 0) is not retried: building is deterministic.
        """
        compiled, weights = self.controller.plan(query)
        if isinstance(compiled, Exception):
            from analyzer.controllers.hqp.controller import unsupported_result

            return unsupported_result(self.nq, compiled)
        args = (q, dq, p, weights) if split is None else (q, dq, p, weights, split)
        result = self._solve(compiled, query.new, args)
        if result.found or not result.qp_count:
            return result
        fresh = self.controller.retry_cold(compiled)
        if fresh is None:
            return result
        del self._steps[compiled]
        self._columns = {key: c for key, c in self._columns.items() if key[0] is not compiled}
        retried = self._solve(fresh, query.new, args)
        extras = {**retried.extras, "hot_start_status": result.status}
        return replace(retried, extras=extras, retries=1)

    def _solve(self, compiled: Any, new: Stack, args: tuple) -> StepResult:
        """Evaluate ``compiled``'s step Function (built on first use) on ``args`` (q, dq, p,
        weights); a failure's text goes to the status."""
        try:
            evaluator, extras = self._entry(compiled)
        except (RuntimeError, AnalyzerError) as exc:
            status = f"hqp: building the step Function: {_last(exc)}"
            return StepResult(np.full(self.nq, np.nan), False, status, 0)
        nodes = len(compiled.nodes)
        stderr = sys.stderr
        marks = (self._quiet.tell(), self._quiet_text.tell())
        try:
            sys.stderr = self._quiet_text
            os.dup2(self._quiet.fileno(), 2)
            out = evaluator(*args)
        except RuntimeError as exc:
            for buffer, mark in zip((self._quiet, self._quiet_text), marks, strict=True):
                buffer.seek(mark)  # drop the failing conic's dump, keep the rest
                buffer.truncate()
            status = self._failure(compiled, exc)
            return StepResult(np.full(self.nq, np.nan), False, status, nodes)
        finally:
            os.dup2(self._stderr, 2)
            sys.stderr = stderr
        u = out[0].copy()
        if not np.isfinite(u).all():
            return StepResult(u, False, f"{self.controller.solver}: non-finite command", nodes)
        residuals = out[len(STEP_OUTPUTS)][:, self._residual_columns(compiled, new)]
        return StepResult(u, True, "ok", nodes, (), extras, task_residuals=residuals)

    def _residual_columns(self, compiled: Any, new: Stack) -> list[int]:
        """Columns of the step's residual output for the command and each level of ``new``:
        0, then 1 + the QP of the level, or the last column (the free command) before any
        level is solved (:meth:`HQPController.level_nodes`)."""
        key = (compiled, new)
        if key not in self._columns:
            free = 1 + len(compiled.nodes)
            nodes = self.controller.level_nodes(compiled, new)
            self._columns[key] = [0] + [free if n is None else 1 + n for n in nodes]
        return self._columns[key]

    def _failure(self, compiled: Any, exc: RuntimeError) -> str:
        """The status of the QP named in the evaluation error, else the error's last line."""
        from analyzer.controllers.hqp.controller import qp_failure
        from analyzer.controllers.hqp.solvers import read_status, stats_memory

        named = re.findall(r"for 'hqp_qp(\d+)'", str(exc))
        if named and int(named[-1]) < len(compiled.nodes):
            node = compiled.nodes[int(named[-1])]
            conic = compiled.conics[node.index]
            memory = stats_memory(conic)
            if memory is not None:
                return qp_failure(self.controller.solver, node, read_status(conic, memory))
        return f"{self.controller.solver}: {_last(exc)}"


def _last(exc: BaseException) -> str:
    """The last line of an error message (CasADi's carry their call stack first)."""
    text = str(exc).strip()
    return text.splitlines()[-1] if text else type(exc).__name__


# --------------------------------------------------------------------------- open loop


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


def _stack_text(stack: Stack) -> str:
    return " < ".join("(" + ", ".join(level) + ")" for level in stack) or "(empty)"


def _label(inp: StepInput, compiled: Any) -> str:
    """What a plan solves, e.g. ``(T2) < (T3) < (T1) -> (T3) < (T2) < (T1), weights beta``."""
    stacks = _stack_text(inp.new)
    if inp.in_transition and len(compiled.plan.cascades) > 1:
        stacks = f"{_stack_text(inp.old)} -> {stacks}"
    weights = ", ".join(compiled.plan.weights) or "none"
    return f"{stacks}; {len(compiled.nodes)} QPs; weights: {weights}"


def open_loop(
    setup: Setup, *, solver: str, steps: int | None = None, prefix: str = "step"
) -> OpenLoop:
    """Walk the schedule of ``setup`` at its control rate with the state held at q0, dq0.

    Every control step's plan is looked up as the controller would (:func:`plan_of`), so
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
    q = np.array(case.initial_q, dtype=float)
    dq = np.zeros_like(q) if case.initial_dq is None else np.array(case.initial_dq, float)
    n = case.steps + 1 if steps is None else int(steps)
    tasks = symbolic_task_function(setup)
    found: dict[int, int] = {}
    functions: list[StepFunction] = []
    labels: list[str] = []
    plan_index, params, weights = np.zeros(n, dtype=int), [], []
    for k in range(n):
        t = k * case.dt
        inp = step_input(setup, t, q, dq)
        compiled, w = plan_of(controller, inp)
        if id(compiled) not in found:
            found[id(compiled)] = len(functions)
            functions.append(StepFunction(setup, compiled, f"{prefix}_{len(functions)}", tasks))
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
    """The command of the steps ``steps`` (default all) of ``loop``, (len(steps), nq)."""
    evaluators = step_evaluators(loop.steps, codegen=codegen)
    steps = range(len(loop.plan)) if steps is None else steps
    out = np.zeros((len(steps), loop.q.size))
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
            if plan_of(loop.controller, inp)[0] is not step.compiled:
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
    q = np.array(case.initial_q, dtype=float)
    dq = np.zeros_like(q) if case.initial_dq is None else np.array(case.initial_dq, float)
    out = []
    for t in times:
        inp = step_input(setup, t, q, dq)
        res = controller.step(inp)
        u = np.asarray(res.command, float)
        out.append(inp.mass_matrix @ u + inp.bias if case.level == "torque" else u)
    return np.array(out)
