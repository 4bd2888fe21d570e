"""Setup of a run: case -> model, tasks, controller, schedule and the case's task model.

:func:`prepare` validates everything that needs the model (tasks, frames, controller
options, schedule events the controller cannot run), builds the task model
(:func:`analyzer.tasks.model.build_task_model`: the compiled task Function) and binds it
to a controller that compiles its own step on it (``bind``, the HQP controller in mode
``"step"``); it writes nothing, so a bad case fails before any result folder exists.
:func:`task_parameters` / :class:`ParameterCache` fill the task parameters p at a time,
:func:`step_input` builds the input the run loop hands a controller (tests, benches).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from analyzer.case import Case
from analyzer.codegen import CompiledEvaluator, maybe_compile
from analyzer.controllers import CONTROLLERS, StepInput, controller_class
from analyzer.errors import CaseError, ModelError
from analyzer.schedule import Schedule, phased_contacts
from analyzer.simulation.integrators import FixedBasePlant, fused_plant
from analyzer.stack import Stack
from analyzer.tasks.model import (
    TaskLayout,
    TaskModel,
    TaskOutputs,
    build_task_model,
    contact_rows,
    task_rows,
)
from analyzer.tasks.singular_split import expand_stack

if TYPE_CHECKING:
    from analyzer.controllers.base import Controller
    from analyzer.model import RobotModel
    from analyzer.tasks.base import Task


@dataclass
class Setup:
    """Everything a run needs, built and validated by :func:`prepare`.

    Attributes:
        case, model, tasks, controller, schedule: the case, its robot model, its tasks by
            name (case order), its controller (bound to ``task_model`` when it has
            ``bind``) and its schedule.
        task_model: the case's task model (:class:`analyzer.tasks.model.TaskModel`).
        link_poses: q -> the pose (4x4) of every link (log, scene).
        dynamics: the compiled (q, dq) -> (M, h) at the acceleration/torque levels.
        x0: every task's value at the initial state (relative targets start there).
        q0, dq0: the initial state (nq and nv numbers, :func:`analyzer.case.initial_state`).
        integrate: the compiled ``(q, v, dt) -> q ⊕ v dt`` of a floating base (the model's
            ``integrate()``, SE(3) for the base), None on a fixed base (q + v dt there).
        com: the compiled ``q -> c`` centre of mass (world, m; the model's ``com()``) of a
            case with contacts (logged in ``/analyzer/contacts``), else None.
        plant: the state update a bound controller fuses into its step
            (:func:`analyzer.simulation.integrators.fused_plant`; ``bind(task_model,
            plant=)``), None where the loop integrates in numpy only.
    """

    case: Case
    model: RobotModel
    tasks: dict[str, Task]
    controller: Controller
    schedule: Schedule
    task_model: TaskModel
    link_poses: Callable[[np.ndarray], Mapping[str, np.ndarray]]
    dynamics: CompiledEvaluator | None
    x0: dict[str, np.ndarray]
    q0: np.ndarray | None = None
    dq0: np.ndarray | None = None
    integrate: CompiledEvaluator | None = None
    com: CompiledEvaluator | None = None
    plant: FixedBasePlant | None = None

    def bind(self) -> None:
        """Bind the controller to the task model and the plant (a fresh compiled step:
        no plan or hot start carried over); nothing for a controller without ``bind``."""
        bind_controller(self.controller, self.task_model, self.plant)

    @property
    def layouts(self) -> tuple[TaskLayout, ...]:
        """The task model's layouts (where each task's numbers sit in its outputs)."""
        return self.task_model.layouts

    @property
    def split(self) -> Mapping[str, Any]:
        """The tasks the task model splits by their singular directions."""
        return self.task_model.split

    @property
    def contacts(self) -> tuple[str, ...]:
        """The case's contact tasks, in case order (empty without contacts)."""
        return tuple(lay.name for lay in self.task_model.layouts if lay.contact)

    @property
    def task_eval(self) -> CompiledEvaluator:
        """The compiled task Function's evaluator (of the task model)."""
        return self.task_model.evaluator

    def initial(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the initial state (q0: nq numbers, dq0: nv numbers)."""
        assert self.q0 is not None and self.dq0 is not None, "a Setup built by prepare()"
        return self.q0.copy(), self.dq0.copy()

    def evaluate_tasks(self, q: np.ndarray, dq: np.ndarray, p: np.ndarray) -> TaskOutputs:
        """The compiled task Function at (q, dq) with task parameters p (reused arrays)."""
        return self.task_model.evaluate(q, dq, p)


def check_phase_times(case: Case, schedule: Schedule) -> None:
    """Refuse a schedule whose events overlap once contact changes run in two phases
    (:mod:`analyzer.schedule`): an entry that changes a contact and a task over
    ``duration`` keeps the schedule busy for twice that.

    Raises:
        CaseError: an event starts before the previous one ends (names the entry's ``t``).
    """
    events = schedule.events
    for before, after in itertools.pairwise(events):
        if after.index != before.index and after.t + 1e-9 < before.end:
            raise case.error(
                f"schedule[{after.index}].t",
                f"a time >= {before.end:g} s: schedule[{before.index}] changes contacts and "
                "tasks, two phases of its duration each (the contact change, then the rest)",
                after.t,
            )


def prepare(case: Case, *, codegen: bool = True) -> Setup:
    """Build the model, tasks, controller and compiled evaluation of a case.

    Raises:
        CaseError: anything in the case that does not fit the model or the controller.
    """
    from analyzer.initial import initial_state
    from analyzer.model import RobotModel
    from analyzer.tasks import task_from_table

    check_floating_level(case)
    try:
        model = RobotModel.from_urdf(case.robot, floating=case.floating)
    except ModelError as exc:
        raise CaseError(case.file, "robot", f"a valid URDF ({exc})", str(case.robot)) from None
    q0, dq0 = initial_state(case, model)
    joints = q0[model.nq - len(model.joint_names) :]  # the actuated joints (after a base pose)
    if np.any(joints < model.lower - 1e-12) or np.any(joints > model.upper + 1e-12):
        raise case.error(
            "initial.q", "a configuration within the URDF joint limits", [float(x) for x in q0]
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
    contacts = frozenset(name for name, task in tasks.items() if task.contact)
    if contacts and not getattr(cls, "supports_contacts", False):
        raise case.error(
            "controller",
            f"a controller that handles contact tasks ({sorted(contacts)}): 'hqp'",
            case.controller,
        )
    # the torque level with contacts solves x = [v̇; f] with the base unactuated
    # (controllers.hqp.contacts): a floating model says so from the construction on
    floating = {"floating": True} if model.floating and case.level == "torque" else {}
    try:
        controller = cls(
            nq=model.nv,  # the command's size: one number per velocity coordinate
            level=case.level,
            transition=case.transition,
            **floating,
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
    if contacts and case.integrator == "rk4":  # the plant follows the QP's v̇ (loop)
        raise case.error(
            "integrator",
            "euler or semi_implicit_euler with contact tasks (the plant follows the "
            "controller's v̇, integrated once per period)",
            case.integrator,
        )
    schedule = Schedule(case.schedule, phased_contacts(case.transition, case.tasks))
    check_phase_times(case, schedule)
    for ev in schedule.events:
        kwargs = {"contacts": contacts} if contacts else {}
        reason = cls.unsupported_event(ev.old, ev.new, case.transition, **kwargs)
        if reason:
            raise case.error(
                f"schedule[{ev.index}].stack",
                f"a stack change that {case.controller!r} can run ({reason})",
                [list(level) for level in ev.new],
            )

    from analyzer.claims import check_claims

    check_claims(case, tasks, len(model.joint_names))
    task_model, dynamics = build_task_model(case.level, model, tasks, codegen)
    link_poses = build_link_poses(case, model, codegen)
    p0 = np.concatenate([np.zeros(t.n_params) for t in tasks.values()] or [np.zeros(0)])
    values = task_model.evaluate(q0, dq0, p0).value
    x0 = {lay.name: np.array(values[lay.dims]) for lay in task_model.layouts}
    plant = fused_plant(case, model.floating, bool(contacts))
    bind_controller(controller, task_model, plant)
    return Setup(
        case=case,
        model=model,
        tasks=tasks,
        controller=controller,
        schedule=schedule,
        task_model=task_model,
        link_poses=link_poses,
        dynamics=dynamics,
        x0=x0,
        q0=q0,
        dq0=dq0,
        integrate=(
            CompiledEvaluator(maybe_compile(model.integrate(), codegen)) if model.floating else None
        ),
        com=CompiledEvaluator(maybe_compile(model.com(), codegen)) if contacts else None,
        plant=plant,
    )


def bind_controller(controller: Any, task_model: TaskModel, plant: FixedBasePlant | None) -> None:
    """``controller.bind(task_model, plant=plant)`` for a controller that compiles its own
    step on the task model (has ``bind``), else nothing."""
    bind = getattr(controller, "bind", None)
    if bind is not None:
        bind(task_model, plant=plant)


def check_floating_level(case: Case) -> None:
    """The levels and integrators a floating base runs at, checked before the model is built.

    The torque level needs the contact forces: the 6 unactuated rows of the dynamics
    ``M v̇ + h = Sᵀ τ + Σ J_iᵀ f_i`` cannot be met by joint torques alone, so it runs on a
    floating base only when the case has a ``contact`` task (the HQP solves x = [v̇; f],
    :mod:`analyzer.controllers.hqp.contacts`; the plant follows its v̇,
    :mod:`analyzer.simulation.integrators`). ``rk4`` would need its stages on the group
    (q ⊕ k dt): refused, not approximated.

    Raises:
        CaseError: ``level = "torque"`` without a contact task, or ``integrator = "rk4"``,
            with ``base = "floating"``.
    """
    if not case.floating:
        return
    if case.level == "torque" and not any(t.get("type") == "contact" for t in case.tasks):
        raise case.error(
            "level",
            'velocity or acceleration with base = "floating" and no contact task (the '
            "torque level needs the contact forces of the unactuated base rows)",
            case.level,
        )
    if case.integrator == "rk4":
        raise case.error(
            "integrator",
            'euler or semi_implicit_euler with base = "floating" (rk4 is not implemented '
            "on the SE(3) group of the base)",
            case.integrator,
        )


def build_link_poses(
    case: Case, model: RobotModel, codegen: bool
) -> Callable[[np.ndarray], dict[str, np.ndarray]]:
    """q -> the world pose (4x4) of every link of ``model`` (``/tf``, the scene), compiled."""
    q = ca.SX.sym("q", model.nq)
    links = list(model.link_names)
    f = ca.Function(
        "link_poses",
        [q],
        [ca.densify(ca.horzcat(*[model.frame_pose(n)(q) for n in links]))],
        ["q"],
        ["poses"],
    )
    ev = CompiledEvaluator(maybe_compile(f, codegen))

    def link_poses(qk: np.ndarray) -> dict[str, np.ndarray]:
        (out,) = ev(qk)
        return {n: out[:, 4 * i : 4 * i + 4].copy() for i, n in enumerate(links)}

    return link_poses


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


def step_input(
    setup: Setup,
    t: float,
    q: np.ndarray,
    dq: np.ndarray,
    *,
    stacks: tuple[Stack, Stack, float] | None = None,
) -> StepInput:
    """The step input with rows (numpy) the run loop would build at time ``t`` (s) and
    state ``(q, dq)`` for a controller that needs rows (tests, benches).

    Args:
        setup: a prepared case (:func:`prepare`).
        t: time in s (targets and, unless ``stacks`` is given, the schedule state).
        q, dq: joint positions and velocities.
        stacks: ``(old, new, beta)`` to use instead of the schedule's state at ``t``
            (nominal stacks; split tasks are expanded as in the run loop).

    Returns:
        The input, with copies of every array (safe to keep).
    """
    q, dq = np.asarray(q, float), np.asarray(dq, float)
    out = setup.evaluate_tasks(q, dq, task_parameters(setup, t))
    rows, activation = task_rows(setup.task_model, out.A, out.lower, out.upper, out.signal)
    if stacks is None:
        state = setup.schedule.state(t)
        stacks = (state.old, state.new, state.beta)
    old, new, beta = stacks
    return StepInput(
        t=float(t),
        q=q.copy(),
        dq=dq.copy(),
        tasks=rows,
        old=expand_stack(old, setup.split),
        new=expand_stack(new, setup.split),
        beta=float(beta),
        activation=activation,
        mass_matrix=None if out.M is None else out.M.copy(),
        bias=None if out.h is None else out.h.copy(),
        contacts=contact_rows(setup.task_model, out.A, out.lower),
    )
