"""The HQP controller's compiled step: task model and cascade in ONE Function per plan.

The controller's fused path (:class:`~analyzer.controllers.hqp.cascade.CompiledPlan`)
evaluates one MX Function of the step's numbers (task rows already evaluated and packed in
Python) per plan. This module puts the case's task model
(:class:`analyzer.tasks.model.TaskModel`: q, dq, p -> rows, M, h) and that plan into one
CasADi Function per plan (a *step shape*: the cascades of a nominal stack, or of one
transition with its set of QPs), which is what a case run calls for the HQP controller by
default (mode ``"step"``: :meth:`~analyzer.controllers.hqp.HQPController.bind` builds a
:class:`CompiledStep`, and ``controller.step`` runs it on an input that carries the task
parameters):

    step(q, dq, p, weights) -> (u, command, node_u, node_slack, output_slack,
                                value, target, error, signal[, residuals][, q_next, dq_next])

``u`` is dq (velocity level) or ddq (acceleration/torque), ``command`` is u or the torque
τ = M u + h; ``weights`` are the plan's weights in ``Plan.weights`` order (β, then one
activation per partial state-driven task); ``residuals`` (the run's step Functions,
``StepFunction(..., residuals=True)``): every task's residual for the command, each QP's
solution and the free command (:func:`task_residuals`); ``q_next, dq_next`` (a run's
step bound with a plant, :class:`~analyzer.simulation.integrators.FixedBasePlant`): the
state one period later under the command, the loop's integrator in the Function. Called
through the buffer API it costs one call per step; with qrqp or DAQP it is also generated
to C (:func:`analyzer.export.export_step_package`, ``analyzer codegen CASE``, from the
open-loop walk of :mod:`analyzer.simulation.open_loop`), model evaluation included.

What is not inside the Function, and why:

* the choice of the plan (which tasks are present, partial, in transition) and the weight
  values: they depend on the schedule and on state-driven activations, which are scalar
  decisions made once per step in Python (or, in the exported C, read from the schedule
  table written by Python);
* solver statuses: a CasADi ``conic`` call has no status output. The exported C keeps
  ``error_on_fail = false`` and outputs every QP's solution and slack to check; a run's
  step (:class:`CompiledStep`) has its own plans with ``error_on_fail = true``, so a
  failed QP stops the evaluation with an error, and only then reads the conic statistics
  to name the QP (reading them every step costs ≈ 5 µs per QP, results/BENCH.md);
* the split of a task by its singular directions (Kim 2019 eq. (20)-(22): a
  column-pivoted QR with a sign rule, :mod:`analyzer.tasks.singular_split`), computed in
  numpy from the task Function's rows by the run loop: a run's step Function of such a
  case takes the sub-tasks' rows as one more input, ``split`` (:class:`SplitInput`); the
  exported C and the open loop refuse these cases.

Size: the step Function and the run's caller of it (stderr capture, the cold retry, naming
the failed QP) change together: the caller reads the Function's outputs by position.
"""

from __future__ import annotations

import io
import os
import re
import sys
import weakref
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from analyzer.codegen import CompiledEvaluator
from analyzer.controllers.base import StepInput, StepResult, TaskRows
from analyzer.errors import AnalyzerError
from analyzer.stack import Stack
from analyzer.tasks.model import TaskModel, box_violation
from analyzer.tasks.singular_split import sub_tasks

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
NEXT_STATE: tuple[str, str] = ("q_next", "dq_next")
"""The outputs of a run's step Function with a plant (after ``residuals``)."""


# --------------------------------------------------------------------------- step function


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
    those the controller's paths get (:func:`analyzer.tasks.model.task_rows`): the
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
    def of(cls, task_model: TaskModel) -> SplitInput:
        """The layout of the split tasks of ``task_model`` (empty without any)."""
        from analyzer.tasks.singular_split import split_sizes

        nq, offset, subs = task_model.nv, 0, []
        for lay in task_model.layouts:
            if lay.name in task_model.split:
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
    (:func:`analyzer.tasks.model.task_rows`), and handed to the plan's fused cascade in
    the plan's task order; at the velocity level the cascade's mass/bias inputs are zeros
    (unused). ``node_u`` stacks every QP's solution u in solve order (QP k at entries
    ``k nq ... (k + 1) nq - 1``).

    Args:
        task_model: the case's task model.
        compiled: a fused :class:`~analyzer.controllers.hqp.cascade.CompiledPlan`.
        name: the CasADi/C name of the Function.
        tasks: the task Function to inline (default ``task_model.function``, the SX
            one; a run passes the compiled one it evaluates, ``task_model.evaluator``).
        residuals: also output ``residuals`` (n_tasks, nodes + 2): every task's residual
            for the command, the solution of each QP in solve order and the free command
            (no level solved: u = 0, or τ = 0 at the torque level), :func:`task_residuals`;
            with ``split``, the sub-tasks' rows follow the tasks' (:attr:`SplitInput.subs`
            order).
        split: the case splits tasks by their singular directions: take the sub-tasks'
            rows as the last input, ``split`` (:class:`SplitInput`).
        plant: the run's update of the state over one period (``(q, dq, u, command, M,
            h) -> (q⁺, dq⁺)`` on symbols, :class:`analyzer.simulation.integrators.
            FixedBasePlant`): also output ``q_next`` and ``dq_next``, the state the loop
            integrates to from this step's command, after the residuals; None: no
            such outputs (the loop integrates in numpy).

    Raises:
        AnalyzerError: the plan is not fused, or the case splits tasks by singular
            directions (computed in numpy) and ``split`` is False.
    """

    def __init__(
        self,
        task_model: TaskModel,
        compiled: Any,
        name: str,
        tasks: ca.Function | None = None,
        *,
        residuals: bool = False,
        split: bool = False,
        plant: Callable[..., tuple[ca.MX, ca.MX]] | None = None,
    ) -> None:
        if compiled.mode != "fused":
            raise AnalyzerError(f"step {name!r}: expected a fused plan, got mode {compiled.mode!r}")
        if task_model.split and not split:
            raise AnalyzerError(
                f"step {name!r}: tasks {sorted(task_model.split)}: expected tasks without a "
                "singular split (the split is computed in numpy, outside CasADi)"
            )
        self.compiled = compiled
        nq = task_model.nv  # the command's size (columns of A)
        task_fn = tasks if tasks is not None else task_model.function
        n_params = task_fn.size1_in(2)
        weights = tuple(compiled.plan.weights)
        self.layout = StepLayout(nq, n_params, weights, len(compiled.nodes), compiled.tasks)
        q, dq = ca.MX.sym("q", task_model.nq), ca.MX.sym("dq", nq)
        p, w = ca.MX.sym("p", n_params), ca.MX.sym("weights", len(weights))
        inputs, input_names = [q, dq, p, w], list(STEP_INPUTS)
        out = task_fn(q, dq, p)
        A, lo, up = out[0], out[1], out[2]
        where = {lay.name: lay.rows for lay in task_model.layouts}
        layout = SplitInput.of(task_model) if split else SplitInput((), 0, nq)
        x_split = ca.MX.sym("split", layout.size)
        if split:
            inputs.append(x_split)
            input_names.append("split")

        def selected(tasks: Sequence[str]) -> tuple[ca.MX, ca.MX, ca.MX]:
            """The rows of ``tasks`` (of the task Function) in order, each scaled by
            sqrt(weight) (task_rows): one selection (and one product) per matrix."""
            index = [i for t in tasks for i in range(A.shape[0])[where[t]]]
            scale = np.concatenate(
                [np.full(len(range(A.shape[0])[where[t]]), task_model.row_scales[t]) for t in tasks]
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
        if task_model.level == "velocity":
            M, h = ca.MX.zeros(nq, nq), ca.MX.zeros(nq)
        else:
            M, h = out[7], out[8]
        u, node_u, node_slack, output_slack = compiled.function(
            ca.vec(A_plan), lo_plan, up_plan, w, ca.vec(M), h
        )
        command = ca.mtimes(M, u) + h if task_model.level == "torque" else u
        outputs = [u, command, node_u, node_slack, output_slack, *out[3:7]]
        names = list(STEP_OUTPUTS)
        if residuals:
            torque = task_model.level == "torque"
            free = ca.solve(M, -h) if torque else ca.MX.zeros(nq)
            commands = ca.horzcat(u, ca.reshape(node_u, nq, len(compiled.nodes)), free)
            residual = task_residuals(task_model, A, lo, up, commands)
            if layout.subs:
                scales = [task_model.row_scales[task] for _, task, _, _ in layout.subs]
                sub_rows = [layout.rows(x_split, sub) for sub, *_ in layout.subs]
                residual = ca.vertcat(residual, box_residuals(sub_rows, scales, commands))
            outputs.append(ca.densify(residual))  # read as a dense buffer (an empty
            names.append("residuals")  # sub-task, of a one-row split task, is all zeros)
        if plant is not None:  # the loop's integrator on this step's command
            outputs.extend(ca.densify(x) for x in plant(q, dq, u, command, M, h))
            names.extend(NEXT_STATE)
        self.function = ca.Function(name, inputs, outputs, input_names, names)


def squared_violation(A: ca.MX, lo: ca.MX, up: ca.MX, commands: ca.MX) -> ca.MX:
    """Square of the distance of each row of ``A u`` to [lo, up], for each column u of
    ``commands`` (:func:`analyzer.tasks.model.box_violation` in CasADi)."""
    n = commands.shape[1]
    violation = box_violation(
        ca.mtimes(A, commands), ca.repmat(lo, 1, n), ca.repmat(up, 1, n), maximum=ca.fmax
    )
    return violation * violation


def task_residuals(task_model: TaskModel, A: ca.MX, lo: ca.MX, up: ca.MX, commands: ca.MX) -> ca.MX:
    """Residual of every task of the case (rows of ``task_model.layouts``) for each column of
    ``commands`` (nq, n): the Euclidean distance of its rows ``A u`` to the box [lo, up]
    (unscaled rows: task units), shape (n_tasks, n).

    The formula of the run's numpy residuals (:func:`analyzer.tasks.model.box_violation`),
    in CasADi's arithmetic: equal to rounding (≈ 1e-16 absolute), not bit for bit. Each
    task sums its own rows, so an infinite violation of one task (an infinite bound)
    stays its own, as in numpy; ``fmax`` would drop a NaN where numpy
    keeps it, but the step never gets NaN rows (the task Function's ``unusable`` count)
    and its commands are checked finite before the residuals are used.
    """
    squares = squared_violation(A, lo, up, commands)
    return ca.sqrt(ca.vertcat(*(ca.sum1(squares[lay.rows, :]) for lay in task_model.layouts)))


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


# --------------------------------------------------------------------------- a run's step


class CompiledStep:
    """A run's step for an HQP controller bound to a task model: ONE Function per plan.

    For every plan the run meets (built lazily, then cached per stack shape), a
    :class:`StepFunction` of the case's compiled task model and the fused plan (with its
    residuals) is evaluated through the buffer API: :meth:`solve` copies q, dq, the task
    parameters p and the plan weights in, evaluates, and returns the
    :class:`~analyzer.controllers.base.StepResult` of the fused ``HQPController.step``
    (same plan, same solver, same command) except that ``level_commands`` is empty and
    ``task_residuals`` holds every task's residual for the command and each level of the
    new stack instead. The run loop still evaluates the task Function itself (values for
    the log, the state-driven activations that select the plan, M and h, the count of
    unusable numbers), so the model is evaluated twice per step.

    Failures: the plans are those of ``plans``, a private fused controller of the same
    options whose conics are built with ``error_on_fail = true``, so a failed QP stops the
    evaluation with an error that names its conic (``hqp_qp<k>``); only then is that
    conic's status read. Building a new plan's step Function, or an evaluation error
    that names no QP, fails the step with the error's text. CasADi prints the failing
    conic's inputs on stderr: during the evaluation ``sys.stderr`` and file descriptor 2
    go to temporary buffers (opened on the first step, freed with this object); what a
    failed evaluation wrote is dropped (the step's status says what failed), what another
    one wrote is passed on to stderr after it.

    A case that splits tasks by their singular directions: the split is computed in
    numpy each step by the run loop and handed to the step Function as its ``split``
    input (:class:`SplitInput`, from the sub-tasks' :class:`TaskRows` of the step input);
    the step's residuals then also hold the sub-tasks'.

    Outputs the loop uses instead of its numpy arithmetic (issue 24), with a ``plant``:
    the result's ``next_state`` is the Function's (q⁺, dq⁺), the loop's integrator on
    the command, and at the torque level its ``torque`` the Function's τ = M u + h.
    Without a plant, or at a failed step, neither (the loop's numpy τ and integrator).

    Args:
        plans: the fused HQP controller whose plans the steps solve (``error_on_fail``).
        task_model: the case's task model; its compiled Function is inlined.
        plant: the run's state update to fuse (:class:`StepFunction`'s ``plant``), or None.
    """

    def __init__(self, plans: Any, task_model: TaskModel, plant: Any = None) -> None:
        self.plans = plans
        self.task_model = task_model
        self.plant = plant
        self.nq = task_model.nv  # the command's size
        self._tasks = task_model.evaluator.function
        self.split_input = SplitInput.of(task_model)
        self._steps: dict[Any, tuple[CompiledEvaluator, dict[str, Any]]] = {}
        self._columns: dict[tuple[Any, Stack], list[int]] = {}
        self._built = 0
        self._quiet: _Quiet | None = None

    @property
    def plans_built(self) -> int:
        """Step Functions built so far (one per plan met, and one per cold retry)."""
        return self._built

    def _entry(self, compiled: Any) -> tuple[CompiledEvaluator, dict[str, Any]]:
        """The evaluator and the (shared, read-only) extras of ``compiled``'s step."""
        if compiled not in self._steps:
            name = f"run_step_{self._built}"
            split = bool(self.task_model.split)
            tasks, plant = self._tasks, self.plant
            step = StepFunction(
                self.task_model, compiled, name, tasks, residuals=True, split=split, plant=plant
            )
            extras = {
                "solver": self.plans.solver,
                "mode": "step",
                "qp_cascades": tuple(n.cascade for n in compiled.nodes),
                "qp_levels": tuple(n.level for n in compiled.nodes),
            }
            self._steps[compiled] = (CompiledEvaluator(step.function), extras)
            self._built += 1
        return self._steps[compiled]

    def solve(self, inp: StepInput) -> StepResult:
        """One control step at ``inp``: its state (q, dq), task parameters
        (``inp.parameters``), the plan of its stacks, β, activations and row shapes (the
        rows' numbers are evaluated inside the step Function), and, for a case with
        singular splits, the sub-tasks' rows (``inp.tasks``).

        A failed evaluation is repeated once with the plan's cold copy
        (:meth:`~analyzer.controllers.hqp.controller.HQPController.retry_cold`), whose step
        Function then replaces the failed one. A step Function that cannot be built
        (``qp_count`` 0) is not retried: building is deterministic.
        """
        compiled, weights = self.plans.plan(inp)
        if isinstance(compiled, Exception):
            from analyzer.controllers.hqp.failures import unsupported_result

            return unsupported_result(self.nq, compiled)
        q, dq, p = inp.q, inp.dq, inp.parameters
        if self.split_input.subs:
            args = (q, dq, p, weights, self.split_input.vector(inp.tasks))
        else:
            args = (q, dq, p, weights)
        result = self._solve(compiled, inp.new, args)
        if result.found or not result.qp_count:
            return result
        fresh = self.plans.retry_cold(compiled)
        if fresh is None:
            return result
        del self._steps[compiled]
        self._columns = {key: c for key, c in self._columns.items() if key[0] is not compiled}
        retried = self._solve(fresh, inp.new, args)
        extras = {**retried.extras, "hot_start_status": result.status}
        return replace(retried, extras=extras, retries=1)

    def _solve(self, compiled: Any, new: Stack, args: tuple) -> StepResult:
        """Evaluate ``compiled``'s step Function (built on first use) on ``args`` (q, dq, p,
        weights[, split]); a failure's text goes to the status."""
        try:
            evaluator, extras = self._entry(compiled)
        except (RuntimeError, AnalyzerError) as exc:
            status = f"hqp: building the step Function: {_last(exc)}"
            return StepResult(np.full(self.nq, np.nan), False, status, 0)
        nodes = len(compiled.nodes)
        if self._quiet is None:
            self._quiet = _Quiet()
        try:
            with self._quiet.capture():
                out = evaluator(*args)
        except RuntimeError as exc:
            status = self._failure(compiled, exc)
            return StepResult(np.full(self.nq, np.nan), False, status, nodes)
        u = out[0].copy()
        if not np.isfinite(u).all():
            return StepResult(u, False, f"{self.plans.solver}: non-finite command", nodes)
        n = len(STEP_OUTPUTS)  # the outputs' order: StepFunction (residuals, then the state)
        residuals = out[n][:, self._residual_columns(compiled, new)]
        torque = after = None  # without a plant: the loop's numpy τ and integrator
        if self.plant is not None:
            after = (out[n + 1].copy(), out[n + 2].copy())
            torque = out[1].copy() if self.task_model.level == "torque" else None
        return StepResult(
            u,
            True,
            "ok",
            nodes,
            (),
            extras,
            task_residuals=residuals,
            torque=torque,
            next_state=after,
        )

    def _residual_columns(self, compiled: Any, new: Stack) -> list[int]:
        """Columns of the step's residual output for the command and each level of ``new``:
        0, then 1 + the QP of the level, or the last column (the free command) before any
        level is solved (:meth:`HQPController.level_nodes`)."""
        key = (compiled, new)
        if key not in self._columns:
            free = 1 + len(compiled.nodes)
            nodes = self.plans.level_nodes(compiled, new)
            self._columns[key] = [0] + [free if n is None else 1 + n for n in nodes]
        return self._columns[key]

    def _failure(self, compiled: Any, exc: RuntimeError) -> str:
        """The status of the QP named in the evaluation error, else the error's last line."""
        from analyzer.controllers.hqp.failures import qp_failure
        from analyzer.controllers.hqp.solvers import read_status, stats_memory

        solver = self.plans.solver
        named = re.findall(r"for 'hqp_qp(\d+)'", str(exc))
        if named and int(named[-1]) < len(compiled.nodes):
            node = compiled.nodes[int(named[-1])]
            conic = compiled.conics[node.index]
            memory = stats_memory(conic)
            if memory is not None:
                return qp_failure(solver, node, read_status(conic, memory))
        return f"{solver}: {_last(exc)}"


class _Quiet:
    """Temporary buffers for ``sys.stderr`` and file descriptor 2 during an evaluation
    (:class:`CompiledStep`); the files are freed when the object is collected."""

    def __init__(self) -> None:
        import tempfile

        self.text = io.StringIO()  # CasADi's messages, written through sys.stderr
        self.file = tempfile.TemporaryFile()  # noqa: SIM115 (closed by the finalizer); fd 2
        weakref.finalize(self, self.file.close)

    def capture(self) -> _Capture:
        """A context: stderr to the buffers; on an error, what was written is dropped,
        else passed on to stderr."""
        return _Capture(self)


class _Capture:
    """One capture of :class:`_Quiet` (its ``capture()``)."""

    def __init__(self, quiet: _Quiet) -> None:
        self.quiet = quiet

    def __enter__(self) -> None:
        quiet = self.quiet
        self.fd = os.dup(2)  # fd 2 as it is now (a caller may have redirected it since)
        self.stderr = sys.stderr
        self.marks = (quiet.file.tell(), quiet.text.tell())
        sys.stderr = quiet.text
        os.dup2(quiet.file.fileno(), 2)

    def __exit__(self, kind: object, *exc: object) -> None:
        quiet = self.quiet
        os.dup2(self.fd, 2)
        os.close(self.fd)
        sys.stderr = self.stderr
        written = (quiet.file.tell(), quiet.text.tell()) != self.marks
        if not written:
            return
        if kind is None:  # pass it on: what a successful evaluation printed
            quiet.file.seek(self.marks[0])
            native = quiet.file.read().decode(errors="replace")
            text = (native + quiet.text.getvalue()[self.marks[1] :]).strip()
            if text:
                print(text, file=sys.stderr)
        for buffer, mark in zip((quiet.file, quiet.text), self.marks, strict=True):
            buffer.seek(mark)  # drop the failing conic's dump (or what was passed on)
            buffer.truncate()


def _last(exc: BaseException) -> str:
    """The last line of an error message (CasADi's carry their call stack first)."""
    text = str(exc).strip()
    return text.splitlines()[-1] if text else type(exc).__name__
