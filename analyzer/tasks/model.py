"""The case's task model: every task stacked into ONE CasADi Function, and its rows.

:func:`build_task_model` turns a case's tasks into one SX Function

    task_eval(q, dq, p) -> (A, lower, upper, value, target, error, signal[, M, h], unusable)

(:class:`TaskOutputs` names its outputs at a step), compiled to C for a run, and a
:class:`TaskModel` that holds it with the layout of each task's numbers in its outputs
(:class:`TaskLayout`), the tasks split by their singular directions and the scale of each
task's rows. The model is what the run loop evaluates every step and what the HQP
controller's compiled step (:mod:`analyzer.controllers.hqp.compiled_step`) puts inside
its own Function: the controllers see it without importing :mod:`analyzer.simulation`.

Row assembly in numpy (:func:`task_rows`): a task's rows scaled by sqrt(weight), the
state-driven activations from the ``signal`` output, and the sub-tasks of a singular
split (:mod:`analyzer.tasks.singular_split`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from analyzer.codegen import CompiledEvaluator, maybe_compile
from analyzer.controllers.base import ContactRows, TaskRows
from analyzer.tasks.base import consistent_bounds
from analyzer.tasks.singular_split import SplitTask, split_task


def box_violation(r: Any, lower: Any, upper: Any, maximum: Any = np.maximum) -> Any:
    """Componentwise distance of ``r`` to the box [lower, upper] (0 inside): the rows of a
    task's residual, ``|box_violation(A u, lower, upper)|`` (the priority-violation
    metric's quantity). Numpy arrays, or CasADi expressions with ``maximum = ca.fmax``."""
    return maximum(lower - r, 0.0) + maximum(r - upper, 0.0)


@dataclass(frozen=True)
class TaskLayout:
    """Where one task's numbers sit in the outputs of the compiled task Function;
    ``contact`` marks a contact task (:func:`contact_rows`)."""

    name: str
    rows: slice
    dims: slice
    signal: int | None
    equality: bool
    contact: bool = False


class TaskOutputs(NamedTuple):
    """A named view of the outputs of the compiled task Function (:func:`build_task_model`)
    at one step: the reused output arrays of its evaluator, not copies.

    Attributes:
        A, lower, upper: every task's rows, stacked in case order (unscaled).
        value, target, error: every task's value, target and error.
        signal: the state-driven activations' signals.
        M, h: M(q) and h(q, dq) at the acceleration/torque levels, else None.
        unusable: how many numbers a solver must not get (:func:`unusable_count`).
    """

    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    value: np.ndarray
    target: np.ndarray
    error: np.ndarray
    signal: np.ndarray
    M: np.ndarray | None
    h: np.ndarray | None
    unusable: float

    @classmethod
    def of(cls, outputs: Sequence[np.ndarray]) -> TaskOutputs:
        """The view of the task Function's output list (with or without M and h)."""
        dynamic = len(outputs) == 10
        M, h = (outputs[7], outputs[8]) if dynamic else (None, None)
        return cls(*outputs[:7], M, h, float(outputs[-1][0]))

    @property
    def usable(self) -> bool:
        """No NaN/inf in the state and the rows (a solver may get them)."""
        return self.unusable == 0.0


@dataclass(frozen=True)
class TaskModel:
    """The case's task model (module docstring), built once by :func:`build_task_model`.

    Attributes:
        level: the control level (``velocity | acceleration | torque``; M and h are
            outputs at the last two).
        nq: length of q (joints, plus 7 base coordinates on a floating base).
        nv: length of dq and of the command u, the columns of A (``nq`` on a fixed base,
            ``nq - 1`` on a floating one).
        tasks: the case's tasks by name, in case order.
        layouts: where each task's numbers sit in the outputs, in case order.
        split: the tasks split by their singular directions, with their
            :class:`~analyzer.tasks.singular_split.SingularSplit` (empty without any).
        evaluator: the compiled task Function (generated C unless codegen is off),
            through the buffer API; its ``function`` is what a run evaluates.
        function: the same Function as SX (inlined by Functions built on it for C export).
        row_scales: per task, sqrt(weight): the scale of its rows (:func:`scaled_rows`).
    """

    level: str
    nq: int
    nv: int
    tasks: Mapping[str, Any]
    layouts: tuple[TaskLayout, ...]
    split: Mapping[str, Any]
    evaluator: CompiledEvaluator
    function: ca.Function
    row_scales: Mapping[str, float]

    def evaluate(self, q: np.ndarray, dq: np.ndarray, p: np.ndarray) -> TaskOutputs:
        """The compiled task Function at (q, dq) with task parameters p (reused arrays)."""
        return TaskOutputs.of(self.evaluator(q, dq, p))

    @functools.cached_property
    def layout(self) -> dict[str, TaskLayout]:
        """The layout of each task, by name."""
        return {lay.name: lay for lay in self.layouts}


def build_task_model(
    level: str, model: Any, tasks: Mapping[str, Any], codegen: bool
) -> tuple[TaskModel, CompiledEvaluator | None]:
    """The task model of ``tasks`` on ``model`` at ``level``, and the compiled dynamics
    (q, dq) -> (M, h) at the acceleration/torque levels (None at the velocity level).

    The task Function's last output ``unusable`` is :func:`unusable_count`. The generated
    Functions have fixed names (``task_eval``, ``dynamics``): the compiled-library cache
    is keyed by the generated C, so two cases (or two runs of one case with another
    duration) with the same expressions share one library.
    """
    nq, nv = model.nq, int(getattr(model, "nv", model.nq))
    q, dq = ca.SX.sym("q", nq), ca.SX.sym("dq", nv)
    n_params = sum(t.n_params for t in tasks.values())
    p = ca.SX.sym("p", n_params)
    A, lo, up, val, tgt, err, sig = [], [], [], [], [], [], []
    layouts = []
    row = dim = off = 0
    for name, task in tasks.items():
        ex = task.expressions(model, q, dq, p[off : off + task.n_params], level)
        off += task.n_params
        m, d = ex.A.shape[0], ex.value.shape[0]
        A.append(ex.A)
        # an inequality row's bounds never cross (tasks.base.consistent_bounds, the last resort)
        lower, upper = ex.lower, ex.upper
        if not task.equality:
            lower, upper = consistent_bounds(lower, upper)
        lo.append(lower)
        up.append(upper)
        val.append(ex.value)
        tgt.append(ex.target)
        err.append(ex.error)
        signal = None
        if ex.signal is not None:
            signal = len(sig)
            sig.append(ex.signal)
        layouts.append(
            TaskLayout(
                name,
                slice(row, row + m),
                slice(dim, dim + d),
                signal,
                task.equality,
                task.contact,
            )
        )
        row += m
        dim += d
    outs = [
        ca.vertcat(*A),
        ca.vertcat(*lo),
        ca.vertcat(*up),
        ca.vertcat(*val),
        ca.vertcat(*tgt),
        ca.vertcat(*err),
        ca.vertcat(*sig) if sig else ca.SX.zeros(1),
    ]
    names = ["A", "lower", "upper", "value", "target", "error", "signal"]
    dynamics = None
    if level != "velocity":
        outs += [model.mass_matrix()(q), model.bias_forces()(q, dq)]
        names += ["M", "h"]
        dyn = ca.Function(
            "dynamics",
            [q, dq],
            # dense for the buffer API (a branched tree's M has structural zeros)
            [ca.densify(model.mass_matrix()(q)), ca.densify(model.bias_forces()(q, dq))],
            ["q", "dq"],
            ["M", "h"],
        )
        dynamics = CompiledEvaluator(maybe_compile(dyn, codegen))
    outs.append(unusable_count(q, dq, outs[0], outs[1], outs[2]))
    names.append("unusable")
    f = ca.Function(
        "task_eval",
        [q, dq, p],
        [ca.densify(o) for o in outs],
        ["q", "dq", "p"],
        names,
    )
    task_model = TaskModel(
        level=level,
        nq=nq,
        nv=nv,
        tasks=dict(tasks),
        layouts=tuple(layouts),
        split={n: t.singular for n, t in tasks.items() if getattr(t, "singular", None)},
        evaluator=CompiledEvaluator(maybe_compile(f, codegen)),
        function=f,
        row_scales={lay.name: math.sqrt(tasks[lay.name].weight) for lay in layouts},
    )
    return task_model, dynamics


def unusable_count(q: ca.SX, dq: ca.SX, A: ca.SX, lower: ca.SX, upper: ca.SX) -> ca.SX:
    """How many numbers of a step's state and task rows a solver must not get: NaN or inf
    in q, dq or A, NaN in a bound (an infinite bound is a one-sided row); 0 when usable.

    ``|x| < inf`` and ``x <= inf`` are false for NaN (IEEE comparisons), so the count is
    exact in the generated C as in CasADi's virtual machine (``|x| >= 0`` would not do:
    CasADi simplifies it to 1). Structural zeros count as the zeros they are.
    """
    finite = [ca.vec(ca.fabs(ca.densify(x)) < np.inf) for x in (q, dq, A)]
    not_nan = [ca.vec(ca.densify(x) <= np.inf) for x in (lower, upper)]
    flags = ca.vertcat(*finite, *not_nan)
    return flags.numel() - ca.sum1(flags)


def state_activations(task_model: TaskModel, sig: np.ndarray) -> dict[str, float]:
    """The state-driven activation of every task that declares one, from the task
    Function's ``signal`` output (split sub-tasks: :func:`task_rows`)."""
    activation: dict[str, float] = {}
    for lay in task_model.layouts:
        task = task_model.tasks[lay.name]
        if lay.signal is not None and task.activation is not None:
            activation[lay.name] = float(task.activation_value(float(sig[lay.signal])))
    return activation


def scaled_rows(task_model: TaskModel, name: str, A, lo, up) -> TaskRows:
    """Task ``name``'s rows of the task Function's outputs, scaled by sqrt(weight)
    (new arrays)."""
    lay, sw = task_model.layout[name], task_model.row_scales[name]
    return TaskRows(name, sw * A[lay.rows], sw * lo[lay.rows], sw * up[lay.rows], lay.equality)


def singular_splits(task_model: TaskModel, A, lo, up) -> dict[str, SplitTask]:
    """The split of every task split by its singular directions (case order) at a step,
    from the task Function's rows (:func:`~analyzer.tasks.singular_split.split_task` of
    its scaled rows)."""
    return {
        name: split_task(scaled_rows(task_model, name, A, lo, up), spec)
        for name, spec in task_model.split.items()
    }


def contact_rows(task_model: TaskModel, A, lo) -> dict[str, ContactRows]:
    """The :class:`~analyzer.controllers.base.ContactRows` of every contact task at a
    step (``StepInput.contacts``), from the task Function's unscaled rows (A = J, lower =
    a_des − J̇ v) and each contact's own data (:meth:`analyzer.tasks.contact.Contact.
    contact_rows`); empty without contact tasks."""
    return {
        lay.name: task_model.tasks[lay.name].contact_rows(A[lay.rows], lo[lay.rows])
        for lay in task_model.layouts
        if lay.contact
    }


def task_rows(
    task_model: TaskModel, A, lo, up, sig
) -> tuple[dict[str, TaskRows], dict[str, float]]:
    """The rows of every task at a step and the state-driven activations; a task split by
    its singular directions (Kim 2019 eq. (20)-(22)) adds, just before it, the rows of its
    sub-tasks ``n.ns`` and ``n.s`` and the activation of ``n.s``
    (:func:`~analyzer.tasks.singular_split.split_task`).

    A task weight w within its level scales its rows by sqrt(w): the level then minimises
    sum_i w_i |slack_i|^2 while every row keeps its own feasible set. The rows are new
    arrays (the evaluator reuses its outputs).
    """
    activation = state_activations(task_model, sig)
    rows: dict[str, TaskRows] = {}
    for lay in task_model.layouts:
        r = scaled_rows(task_model, lay.name, A, lo, up)
        if lay.name in task_model.split:
            split = split_task(r, task_model.split[lay.name])
            rows[split.ns.name], rows[split.s.name] = split.ns, split.s
            activation[split.s.name] = split.activation
        rows[lay.name] = r
    return rows, activation
