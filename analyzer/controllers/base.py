"""The one interface between the case runner and every controller.

Data flows one way: the runner evaluates every task of the case at the current state
into :class:`TaskRows`, packs them with the nominal stacks and activations into a
:class:`StepInput`, calls ``controller.step`` once, and integrates/logs the
:class:`StepResult`. Controllers never see the case file, the model or the log; a
controller with ``bind(task_model)`` (the HQP controller in mode ``"step"``) is given the
case's task model once (:class:`analyzer.tasks.model.TaskModel`), and then gets, with
``needs_rows`` false, the task parameters instead of the rows.

Convention for the command variable ``u``: ``u = dq`` (rad/s) at the velocity level and
``u = ddq`` (rad/s^2) at the acceleration and torque levels; at the torque level the
runner logs ``tau = M u + h`` (the controller may use ``mass_matrix``/``bias`` for
torque regularisation or torque limits).

Contacts (torque level, :mod:`analyzer.controllers.hqp.contacts`): a step may carry
:class:`ContactRows`, one per contact task of the case (``StepInput.contacts``). A
controller that handles them (the HQP controller) adds the contact forces f to its
decision variables, keeps ``u = v̇`` (the generalized acceleration, nv numbers: with a
floating base the base's 6 velocity coordinates first) as ``StepResult.command`` and
returns the actuator torques ``τ = M_a v̇ + h_a − J_aᵀ f`` and the forces in
``StepResult.torque`` and ``StepResult.forces``: the runner must log that τ, not M u + h.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from analyzer.stack import Stack


@dataclass(frozen=True)
class TaskRows:
    """One task evaluated at the current state, expressed on the command ``u``.

    The task asks ``lower <= A u <= upper`` (componentwise). An equality task has
    ``lower == upper`` (the desired task velocity at the velocity level, the desired task
    acceleration minus the drift J̇q̇ at the acceleration/torque level).

    Attributes:
        name: task name (unique in the case).
        A: (m, nq) task Jacobian on u.
        lower: (m,) lower bound.
        upper: (m,) upper bound.
        equality: True when the task is an equality task (lower == upper).
    """

    name: str
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    equality: bool

    @property
    def desired(self) -> np.ndarray:
        """The desired value of an equality task (``lower``); midpoint otherwise."""
        return self.lower if self.equality else 0.5 * (self.lower + self.upper)

    @property
    def dim(self) -> int:
        """Number of rows m."""
        return int(self.A.shape[0])


@dataclass(frozen=True)
class ContactRows:
    """One contact task evaluated at the current state (torque level).

    The contact's motion constraint is ``jacobian v̇ = desired`` (``desired = a_des − J̇ v``,
    :mod:`analyzer.tasks.contact`); its force (3 numbers for a point contact, the wrench
    ``[force; torque]`` about the frame origin, 6 numbers, for a surface contact; world
    axes, as the LOCAL_WORLD_ALIGNED Jacobian) enters the dynamics as ``jacobianᵀ f``.

    Attributes:
        name: the contact task's name.
        kind: ``"point"`` or ``"surface"``.
        jacobian: (3 | 6, nv) frame Jacobian, unscaled ([linear; angular] for a surface).
        desired: (3 | 6,) right side of the motion constraint (m/s², rad/s²).
        friction: μ of the friction pyramid.
        normal: (3,) unit contact normal (world), pointing out of the surface.
        f_min, f_max: bounds of the normal force n·f (N; ``f_max`` inf when unbounded).
        size: (lx, ly) sides of a surface contact's rectangle (m), along the tangents
            of :func:`analyzer.controllers.hqp.contacts.tangents`; None for a point.
    """

    name: str
    kind: str
    jacobian: np.ndarray
    desired: np.ndarray
    friction: float
    normal: np.ndarray
    f_min: float = 0.0
    f_max: float = float("inf")
    size: tuple[float, float] | None = None

    @property
    def dim(self) -> int:
        """Number of force variables and motion-constraint rows (3 or 6)."""
        return int(self.jacobian.shape[0])


class _Stacks:
    """What a step's stacks and activations say (shared by :class:`StepInput` and
    :class:`PlanQuery`, which hold ``old``, ``new``, ``beta`` and ``activation``)."""

    old: Stack
    new: Stack
    beta: float
    activation: Mapping[str, float]

    @property
    def in_transition(self) -> bool:
        """True while a schedule event is in progress (0 < beta < 1 or stacks differ)."""
        return self.old != self.new and self.beta < 1.0

    def activation_of(self, name: str) -> float:
        """State-driven activation of task ``name`` (1.0 if it declares none)."""
        return float(self.activation.get(name, 1.0))


@dataclass(frozen=True)
class TaskShape:
    """The shape of one task's rows: ``dim`` rows, ``equality`` or not (what the choice of
    an HQP plan depends on, besides stacks and activations)."""

    dim: int
    equality: bool


@dataclass(frozen=True)
class PlanQuery(_Stacks):
    """What the HQP controller needs to pick a step's plan, without the rows' numbers
    (:meth:`analyzer.controllers.hqp.HQPController.plan`). Attributes as
    :class:`StepInput`, with ``tasks`` the shapes."""

    old: Stack
    new: Stack
    beta: float
    activation: Mapping[str, float]
    tasks: Mapping[str, TaskShape]


@dataclass(frozen=True)
class StepInput(_Stacks):
    """Everything a controller needs for one control step.

    Attributes:
        t: simulated time in s.
        q, dq: joint positions (rad or m) and velocities, in the model's joint order.
        tasks: every task of the case evaluated at (q, dq, t), by name; with
            ``parameters``, the :class:`TaskShape` of the tasks whose rows the controller
            evaluates itself (only the split sub-tasks' rows, computed in numpy, are
            :class:`TaskRows`).
        old: nominal stack before the current schedule event (== new outside transitions).
        new: nominal stack after the current schedule event.
        beta: transition progress after the time profile, 0 -> ``old``, 1 -> ``new``.
        activation: state-driven activation in [0, 1] of each task that declares one
            (joint-limit buffer, distance, manipulability); tasks absent from the mapping
            are fully active (1.0).
        mass_matrix: M(q) (nq x nq) at the acceleration/torque levels, else None.
        bias: h(q, dq) = C dq + g (nq,) at the acceleration/torque levels, else None.
        parameters: the task parameters p of the case's task model at t, for a controller
            bound to that model (``bind``, ``needs_rows`` false: the HQP controller's
            compiled step evaluates the rows from q, dq, p inside its own Function); None
            when ``tasks`` holds every task's rows.
        contacts: the :class:`ContactRows` of every contact task of the case, by name
            (those in the stacks are the step's active contacts); empty without contacts.
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    tasks: Mapping[str, TaskRows | TaskShape]
    old: Stack
    new: Stack
    beta: float
    activation: Mapping[str, float] = field(default_factory=dict)
    mass_matrix: np.ndarray | None = None
    bias: np.ndarray | None = None
    parameters: np.ndarray | None = None
    contacts: Mapping[str, ContactRows] = field(default_factory=dict)


@dataclass(frozen=True)
class StepResult:
    """One controller step's output (modelled on qpsolvers' ``Solution``).

    Attributes:
        command: u (dq at the velocity level, ddq at acceleration/torque), shape (nq,).
        found: False when a solver failed or the result is not finite; the runner then
            flags the step and applies its documented fallback.
        status: the solver's status string (``"ok"`` for closed-form controllers).
        qp_count: number of QPs (or pseudo-inverse cascades) solved in this step.
        level_commands: for each level of ``StepInput.new`` (highest first), the command
            of the cascade truncated at that level (used for the priority-violation
            metric); empty when the controller cannot provide it.
        extras: anything else worth logging (per-level slacks, iteration counts, ...).
        retries: times the step was solved again from a cold start after a failed
            (hot-started) solve; ``found`` and ``status`` are those of the last attempt.
        task_residuals: when the step computed them itself (the compiled step of
            :mod:`analyzer.controllers.hqp.compiled_step`), the residuals of every task of
            the case, in the order of its task Function, shape (n_tasks, 1 + len(new)): column 0 for
            the command, column 1 + i for the cascade truncated at level i of
            ``StepInput.new`` (``level_commands`` may then be empty); None: the run
            computes them from ``command`` and ``level_commands``.
        torque: the actuator torques τ (one per actuated velocity coordinate; the command
            sent to the robot) when the step computed them: with contacts or a floating
            base, and the compiled HQP step bound with a plant at the torque level (M u + h
            inside its Function, with ``next_state``); None: the runner's ``M u + h``.
        forces: with contacts, each active contact's force (3) or wrench (6), world axes
            (N, N m), by name; empty otherwise.
        contact_activation: with contacts, each active contact's activation in [0, 1]
            (1 outside contact transitions, :mod:`analyzer.controllers.hqp.contact_transitions`),
            by name; empty otherwise.
        next_state: (q⁺, dq⁺), the state one period later under this step's command, when
            the step integrated it itself (the compiled HQP step bound with a plant,
            :class:`analyzer.simulation.integrators.FixedBasePlant`); None: the runner
            integrates (:mod:`analyzer.simulation.integrators`).
    """

    command: np.ndarray
    found: bool = True
    status: str = "ok"
    qp_count: int = 0
    level_commands: tuple[np.ndarray, ...] = ()
    extras: Mapping[str, Any] = field(default_factory=dict)
    retries: int = 0
    task_residuals: np.ndarray | None = None
    torque: np.ndarray | None = None
    forces: Mapping[str, np.ndarray] = field(default_factory=dict)
    contact_activation: Mapping[str, float] = field(default_factory=dict)
    next_state: tuple[np.ndarray, np.ndarray] | None = None


class Controller(Protocol):
    """What the runner calls. Implementations are plain classes, one per file.

    Constructed as ``cls(nq=..., level=..., transition=..., **options)`` where
    ``level`` is ``velocity | acceleration | torque``, ``transition`` the case's
    transition key, and ``options`` the case's ``[controller_options]`` table.
    Unknown options or unsupported levels/transitions raise ``ValueError`` with a
    message naming the option; the case loader turns it into a ``CaseError``.
    """

    levels: ClassVar[frozenset[str]]
    transitions: ClassVar[frozenset[str]]
    equality_only: ClassVar[bool]  # optional (default False): refuse inequality tasks at load

    @classmethod
    def unsupported_event(cls, old: Stack, new: Stack, transition: str) -> str | None:
        """Why the change of stack ``old -> new`` cannot be run, or None if it can.

        The case loader calls this for every schedule event before the run starts, so a
        swap given to a controller that only inserts/removes fails early with a CaseError.
        """
        ...

    def step(self, inp: StepInput) -> StepResult:
        """Compute one command from one step's input."""
        ...
