"""Setup of a run: case -> model, tasks, controller, schedule and compiled task evaluation.

:func:`prepare` validates everything that needs the model (tasks, frames, controller
options, schedule events the controller cannot run) and builds the compiled task
evaluation; it writes nothing, so a bad case fails before any result folder exists.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from analyzer.case import Case
from analyzer.controllers import CONTROLLERS, TaskRows, controller_class
from analyzer.errors import CaseError, ModelError
from analyzer.schedule import Schedule
from analyzer.simulation.evaluator import CompiledEvaluator, compile_for_run
from analyzer.stack import Stack
from analyzer.tasks.base import consistent_bounds


@dataclass(frozen=True)
class TaskLayout:
    """Where one task's numbers sit in the outputs of the compiled task Function."""

    name: str
    rows: slice
    dims: slice
    signal: int | None
    equality: bool


@dataclass
class Setup:
    """Everything a run needs, built and validated by :func:`prepare`."""

    case: Case
    model: Any
    tasks: dict[str, Any]
    controller: Any
    schedule: Schedule
    task_eval: CompiledEvaluator
    layouts: tuple[TaskLayout, ...]
    link_poses: Callable[[np.ndarray], Mapping[str, np.ndarray]]
    dynamics: CompiledEvaluator | None
    x0: dict[str, np.ndarray]
    split: dict[str, Any] = field(default_factory=dict)

    @functools.cached_property
    def row_specs(self) -> dict[str, tuple[TaskLayout, float]]:
        """Per task (case order): its layout and sqrt(weight) (the scale of its rows)."""
        return {lay.name: (lay, math.sqrt(self.tasks[lay.name].weight)) for lay in self.layouts}


def prepare(case: Case, *, codegen: bool = True) -> Setup:
    """Build the model, tasks, controller and compiled evaluation of a case.

    Raises:
        CaseError: anything in the case that does not fit the model or the controller.
    """
    from analyzer.model import RobotModel
    from analyzer.tasks import task_from_table

    try:
        model = RobotModel.from_urdf(case.robot)
    except ModelError as exc:
        raise CaseError(case.file, "robot", f"a valid URDF ({exc})", str(case.robot)) from None
    if len(case.initial_q) != model.nq:
        raise case.error(
            "initial.q", f"{model.nq} numbers (joints {model.joint_names})", list(case.initial_q)
        )
    q0 = np.array(case.initial_q)
    if np.any(q0 < model.lower - 1e-12) or np.any(q0 > model.upper + 1e-12):
        raise case.error(
            "initial.q", "a configuration within the URDF joint limits", list(case.initial_q)
        )

    tasks = {}
    for i, table in enumerate(case.tasks):
        task = task_from_table(table, f"tasks[{i}]", case.file, model, case.level)
        tasks[task.name] = task

    if case.controller not in CONTROLLERS:
        raise case.error("controller", f"one of {sorted(CONTROLLERS)}", case.controller)
    cls = controller_class(case.controller)
    if case.level not in cls.levels:
        raise case.error(
            "level", f"one of {sorted(cls.levels)} for controller {case.controller!r}", case.level
        )
    if case.transition not in cls.transitions:
        raise case.error(
            "transition",
            f"one of {sorted(cls.transitions)} for controller {case.controller!r}",
            case.transition,
        )
    try:
        controller = cls(
            nq=model.nq,
            level=case.level,
            transition=case.transition,
            **dict(case.controller_options),
        )
    except (TypeError, ValueError) as exc:
        raise case.error(
            "controller_options",
            f"options accepted by {case.controller!r} ({exc})",
            dict(case.controller_options),
        ) from None
    if getattr(cls, "equality_only", False):
        for i, table in enumerate(case.tasks):
            if not tasks[table["name"]].equality:
                raise case.error(
                    f"tasks[{i}].type",
                    f"an equality task (controller {case.controller!r} takes equality tasks only)",
                    table.get("type"),
                )
    schedule = Schedule(case.schedule)
    for ev in schedule.events:
        reason = cls.unsupported_event(ev.old, ev.new, case.transition)
        if reason:
            raise case.error(
                f"schedule[{ev.index}].stack",
                f"a stack change that {case.controller!r} can run ({reason})",
                [list(level) for level in ev.new],
            )

    from analyzer.claims import check_claims

    check_claims(case, tasks, model.nq)
    task_eval, layouts, dynamics = build_task_function(case, model, tasks, codegen)
    link_poses = build_link_poses(case, model, codegen)
    dq0 = np.zeros(model.nq) if case.initial_dq is None else np.array(case.initial_dq)
    p0 = np.concatenate([np.zeros(t.n_params) for t in tasks.values()] or [np.zeros(0)])
    _, _, _, values, _, _, _ = task_eval(q0, dq0, p0)[:7]
    x0 = {lay.name: np.array(values[lay.dims]) for lay in layouts}
    split = {n: t.singular for n, t in tasks.items() if getattr(t, "singular", None)}
    return Setup(
        case,
        model,
        tasks,
        controller,
        schedule,
        task_eval,
        layouts,
        link_poses,
        dynamics,
        x0,
        split,
    )


def build_task_function(case: Case, model: Any, tasks: Mapping[str, Any], codegen: bool):
    """One SX Function (q, dq, p) -> (A, lower, upper, value, target, error, signal[, M, h],
    unusable) (``unusable``: :func:`unusable_count`).

    The generated Functions have fixed names (``task_eval``, ``dynamics``, ``link_poses``):
    the compiled-library cache is keyed by the generated C, so two cases (or two runs of
    one case with another duration) with the same expressions share one library.
    """
    nq = model.nq
    q, dq = ca.SX.sym("q", nq), ca.SX.sym("dq", nq)
    n_params = sum(t.n_params for t in tasks.values())
    p = ca.SX.sym("p", n_params)
    A, lo, up, val, tgt, err, sig = [], [], [], [], [], [], []
    layouts = []
    row = dim = off = 0
    for name, task in tasks.items():
        ex = task.expressions(model, q, dq, p[off : off + task.n_params], case.level)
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
            TaskLayout(name, slice(row, row + m), slice(dim, dim + d), signal, task.equality)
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
    if case.level != "velocity":
        outs += [model.mass_matrix()(q), model.bias_forces()(q, dq)]
        names += ["M", "h"]
        dyn = ca.Function(
            "dynamics",
            [q, dq],
            [model.mass_matrix()(q), model.bias_forces()(q, dq)],
            ["q", "dq"],
            ["M", "h"],
        )
        dynamics = CompiledEvaluator(compile_for_run(dyn, codegen))
    outs.append(unusable_count(q, dq, outs[0], outs[1], outs[2]))
    names.append("unusable")
    f = ca.Function(
        "task_eval",
        [q, dq, p],
        [ca.densify(o) for o in outs],
        ["q", "dq", "p"],
        names,
    )
    return CompiledEvaluator(compile_for_run(f, codegen)), tuple(layouts), dynamics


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


def build_link_poses(case: Case, model: Any, codegen: bool):
    q = ca.SX.sym("q", model.nq)
    links = list(model.link_names)
    f = ca.Function(
        "link_poses",
        [q],
        [ca.horzcat(*[model.frame_pose(n)(q) for n in links])],
        ["q"],
        ["poses"],
    )
    ev = CompiledEvaluator(compile_for_run(f, codegen))

    def link_poses(qk: np.ndarray) -> dict[str, np.ndarray]:
        (out,) = ev(qk)
        return {n: out[:, 4 * i : 4 * i + 4].copy() for i, n in enumerate(links)}

    return link_poses


def sub_tasks(name: str) -> tuple[str, str]:
    """The sub-tasks of a task ``name`` split by its singular directions: ``name.ns`` (the
    non-singular directions) and ``name.s`` (the singular one)."""
    return f"{name}.ns", f"{name}.s"


def expand_stack(stack: Stack, split: Mapping[str, Any]) -> Stack:
    """Replace each split task ``n`` by its sub-tasks ``n.ns`` and ``n.s`` in the same level."""
    if not split:
        return stack
    return tuple(
        tuple(x for n in level for x in (sub_tasks(n) if n in split else (n,))) for level in stack
    )


def state_activations(setup: Setup, sig: np.ndarray) -> dict[str, float]:
    """The state-driven activation of every task that declares one, from the task
    Function's ``signal`` output (split sub-tasks: :func:`task_rows`)."""
    activation: dict[str, float] = {}
    for lay in setup.layouts:
        task = setup.tasks[lay.name]
        if lay.signal is not None and task.activation is not None:
            activation[lay.name] = float(task.activation_value(float(sig[lay.signal])))
    return activation


def task_rows(setup: Setup, A, lo, up, sig) -> tuple[dict[str, TaskRows], dict[str, float]]:
    """The rows of every task at a step and the state-driven activations; a task split by
    its singular directions (Kim 2019 eq. (20)-(22)) adds, just before it, the rows of its
    sub-tasks ``n.ns`` and ``n.s`` and the activation of ``n.s`` (:func:`split_task`).

    A task weight w within its level scales its rows by sqrt(w): the level then minimises
    sum_i w_i |slack_i|^2 while every row keeps its own feasible set. The rows are new
    arrays (the evaluator reuses its outputs).
    """
    activation = state_activations(setup, sig)
    rows: dict[str, TaskRows] = {}
    for name in setup.row_specs:
        r = scaled_rows(setup, name, A, lo, up)
        if name in setup.split:
            split = split_task(setup, r)
            rows[split.ns.name], rows[split.s.name] = split.ns, split.s
            activation[split.s.name] = split.activation
        rows[name] = r
    return rows, activation


def scaled_rows(setup: Setup, name: str, A, lo, up) -> TaskRows:
    """Task ``name``'s rows of the task Function's outputs, scaled by sqrt(weight)
    (new arrays)."""
    lay, sw = setup.row_specs[name]
    return TaskRows(name, sw * A[lay.rows], sw * lo[lay.rows], sw * up[lay.rows], lay.equality)


@dataclass(frozen=True)
class SplitTask:
    """A task split by its singular directions at one step (Kim 2019 Sec. IV-B).

    Attributes:
        ns, s: the rows of the sub-tasks ``n.ns`` (non-singular directions) and ``n.s``
            (the singular one), from the task's scaled rows.
        manipulability: ``sqrt(det(A Aᵀ))`` of the task's rows as the controller sees
            them (scaled by sqrt(weight)).
        activation: the activation of ``n.s`` from the manipulability.
    """

    ns: TaskRows
    s: TaskRows
    manipulability: float
    activation: float


def split_task(setup: Setup, rows: TaskRows) -> SplitTask:
    """The split of a task's (scaled) rows into its sub-tasks (Kim 2019 eq. (20)-(22),
    :func:`analyzer.tasks.singular_split.split_singular`) and the activation of the
    singular one (Kim 2019 Fig. 5(b))."""
    from analyzer.activation import manipulability_activation
    from analyzer.tasks.singular_split import manipulability, split_singular, split_sizes

    spec = setup.split[rows.name]
    m, n = rows.A.shape
    if not np.isfinite(rows.A).all():  # no QR: NaN sub-tasks, the step fails naming the task
        nan = [
            (np.full((k, n), np.nan), np.full(k, np.nan), np.full(k, np.nan))
            for k in split_sizes(m)
        ]
        (a_ns, l_ns, u_ns), (a_s, l_s, u_s) = nan
        w = math.nan
    else:
        (a_ns, l_ns, u_ns), (a_s, l_s, u_s) = split_singular(rows.A, rows.lower, rows.upper)
        w = manipulability(rows.A)
    ns, s = sub_tasks(rows.name)
    return SplitTask(
        TaskRows(ns, a_ns, l_ns, u_ns, rows.equality),
        TaskRows(s, a_s, l_s, u_s, rows.equality),
        w,
        float(manipulability_activation(w, spec.w_min, spec.w_max)),
    )


def task_parameters(setup: Setup, t: float) -> np.ndarray:
    """The parameter vector p of the case's task Function at time ``t`` (s)."""
    parts = [setup.tasks[lay.name].parameters(t, setup.x0[lay.name]) for lay in setup.layouts]
    return np.concatenate(parts) if parts else np.zeros(0)


class ParameterCache:
    """:func:`task_parameters` for a run: a task's part of p is evaluated again only when
    ``t`` leaves the span over which it is constant (``Task.steady_span``), so the targets
    of a run are evaluated on the steps where they move. Same numbers as
    :func:`task_parameters` at every ``t`` (in any order).
    """

    def __init__(self, setup: Setup) -> None:
        self._tasks = [(setup.tasks[lay.name], setup.x0[lay.name]) for lay in setup.layouts]
        ends = np.cumsum([0] + [task.n_params for task, _ in self._tasks])
        self._slices = [slice(int(a), int(b)) for a, b in itertools.pairwise(ends)]
        self._p = np.zeros(int(ends[-1]))
        self._spans: list[tuple[float, float] | None] = [None] * len(self._tasks)

    def __call__(self, t: float) -> np.ndarray:
        """p at time ``t`` (s), a new array."""
        for i, (task, x0) in enumerate(self._tasks):
            span = self._spans[i]
            if span is None or not span[0] <= t <= span[1]:
                self._p[self._slices[i]] = task.parameters(t, x0)
                self._spans[i] = task.steady_span(t)
        return self._p.copy()
