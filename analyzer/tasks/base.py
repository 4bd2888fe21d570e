"""The Task contract, the control laws, and the helpers every task type shares.

A task is a frozen dataclass built from one ``[[tasks]]`` table. It builds symbolic
CasADi expressions of ``lower <= A u <= upper`` on the command ``u`` (``u = dq`` at the
velocity level, ``u = ddq`` at the acceleration and torque levels) from the symbols
``q``, ``dq`` and its parameter vector ``p`` (``n_params`` numbers per step, filled by
``parameters(t, x0)`` from its reference trajectory).

Control laws of equality tasks (:func:`tracking_law`), with ``x`` the task value,
``J`` its Jacobian, ``(x_d, ẋ_d, ẍ_d)`` the reference:

* velocity level (Lee 2012 eq. (27), plus the reference's feed-forward):
  ``J dq = ẋ_d + λ (x_d - x)``; case key ``gain`` = λ (1/s, default 10).
* acceleration / torque level: ``J ddq = ẍ_d + k_d (ẋ_d - J dq) + k_p (x_d - x) - J̇ dq``;
  keys ``kp`` (1/s², default 100, or ``gain`` when ``kp`` is absent) and ``kd``
  (1/s, default ``2 sqrt(kp)``, critical damping of the error dynamics
  ``ë + k_d ė + k_p e = 0``). The drift ``J̇ dq`` is subtracted here: Kim 2019 writes
  ``J q̇`` in eq. (7)–(17) where the task acceleration ``ẍ = J q̈ + J̇ q̇`` requires
  ``J̇ q̇``; we read it as a typo.

Common keys of every task table: ``name`` (required), ``type`` (required), ``weight``
(> 0, default 1.0, the task's weight within its level), ``activation`` (a state-driven
activation, see :mod:`analyzer.tasks.state_activation`) and the gains above; every key is
declared in :mod:`analyzer.tasks.keys` (``analyzer tasks`` prints them). When the gains of
an acceleration/torque task are filled in by defaults, the task records it in ``notes``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from analyzer.case_table import CaseTable
from analyzer.errors import CaseError, did_you_mean
from analyzer.targets import ALWAYS, Span, Target
from analyzer.tasks.keys import (
    COMMON_KEYS,
    DEFAULT_GAIN,
    DEFAULT_KP,
    GAIN,
    KD,
    KP,
    LEVELS,
    NAME,
    WEIGHT,
    TaskKey,
    activation_key,
)
from analyzer.tasks.state_activation import Activation, Singular


@dataclass(frozen=True)
class TaskExpressions:
    """Symbolic rows of one task: ``lower <= A u <= upper``.

    Attributes:
        A: (m, nv) Jacobian on the command u (nv = nq on a fixed base).
        lower, upper: (m, 1) bounds (``upper`` may be ``casadi.inf``).
        value: (dim, 1) current task value x (for logging).
        target: (dim, 1) current desired value x_d (for logging).
        error: (dim, 1) x_d - x (orientation: the error vector of the control law).
        signal: scalar driving the state-dependent activation, or None.
    """

    A: ca.SX
    lower: ca.SX
    upper: ca.SX
    value: ca.SX
    target: ca.SX
    error: ca.SX
    signal: ca.SX | None = None


_STACKED = ("A", "lower", "upper", "value", "target", "error")


def stack_expressions(parts: Sequence[TaskExpressions]) -> TaskExpressions:
    """Rows and values of several parts of one task stacked in order (no signal)."""
    return TaskExpressions(*(ca.vertcat(*(getattr(p, n) for p in parts)) for n in _STACKED))


@dataclass(frozen=True)
class Gains:
    """Feedback gains of a task.

    Attributes:
        gain: λ in 1/s, used at the velocity level.
        kp: k_p in 1/s², used at the acceleration/torque levels.
        kd: k_d in 1/s, used at the acceleration/torque levels.
        notes: what the defaults filled in at the acceleration/torque levels, e.g.
            ``"kp = gain = 5 1/s², kd defaults to 2*sqrt(kp) = 4.47 1/s"`` (not compared).
    """

    gain: float = DEFAULT_GAIN
    kp: float = DEFAULT_KP
    kd: float = 2.0 * math.sqrt(DEFAULT_KP)
    notes: tuple[str, ...] = field(default=(), compare=False)

    @classmethod
    def from_table(cls, table: CaseTable, level: str) -> Gains:
        """Gains from ``gain``/``kp``/``kd``; ``kp``/``kd`` are refused at the velocity level.

        Raises:
            CaseError: non-positive gain, or ``kp``/``kd`` given at the velocity level
                (where they would be silently ignored).
        """
        for key in (KP, KD):
            if level not in key.levels and table.has(key.name):
                raise table.error(
                    key.name, "no kp/kd at the velocity level (use gain, 1/s)", table.get(key.name)
                )
        gain = GAIN.number(table)
        kp = KP.number(table, gain if table.has(GAIN.name) else DEFAULT_KP)
        kd = KD.number(table, 2.0 * math.sqrt(kp))  # critical damping of ë + kd ė + kp e = 0
        notes = []
        if level in KP.levels and not table.has(KP.name):
            source = "gain" if table.has(GAIN.name) else "the default"
            notes.append(f"kp = {source} = {kp:.3g} 1/s²")
        if level in KD.levels and not table.has(KD.name):
            notes.append(f"kd defaults to 2*sqrt(kp) = {kd:.3g} 1/s")
        return cls(gain, kp, kd, (", ".join(notes),) if notes else ())


def check_level(level: str, table: CaseTable | None = None) -> None:
    """Raise CaseError (key ``level``) unless ``level`` is one of :data:`LEVELS`."""
    if level not in LEVELS:
        file = None if table is None else table.file
        raise CaseError(file, "level", f"one of {list(LEVELS)}", level)


def tracking_law(
    level: str,
    gains: Gains,
    error: ca.SX,
    velocity_ref: ca.SX | float,
    acceleration_ref: ca.SX | float,
    velocity: ca.SX,
    drift: ca.SX | float | None,
) -> ca.SX:
    """Desired ``A u`` of a task at ``level`` (see the module docstring).

    Args:
        level: velocity | acceleration | torque.
        gains: the task's gains.
        error: x_d - x.
        velocity_ref: ẋ_d (feed-forward).
        acceleration_ref: ẍ_d (feed-forward, acceleration/torque only).
        velocity: the current task velocity J dq (acceleration/torque only).
        drift: J̇ dq (acceleration/torque only; None at the velocity level).
    """
    check_level(level)
    if level == "velocity":
        return velocity_ref + gains.gain * error  # Lee 2012 eq. (27) + feed-forward
    # ẍ_d + k_d (ẋ_d - J q̇) + k_p e - J̇ q̇  (Kim 2019 eq. (7)-(8), J̇ q̇ for the typo J q̇)
    return acceleration_ref + gains.kd * (velocity_ref - velocity) + gains.kp * error - drift


def tracking_expressions(
    value: ca.SX,
    A: ca.SX,
    drift: ca.SX | None,
    p: ca.SX,
    dq: ca.SX,
    level: str,
    gains: Gains,
) -> TaskExpressions:
    """Equality rows tracking the reference packed in ``p = [x_d; ẋ_d; ẍ_d]``."""
    dim = value.shape[0]
    x_d, v_d, a_d = p[:dim], p[dim : 2 * dim], p[2 * dim : 3 * dim]
    error = x_d - value
    b = tracking_law(level, gains, error, v_d, a_d, A @ dq, drift)
    return TaskExpressions(A, b, b, value, x_d, error)


def reference_parameters(target: Target, t: float, x0: np.ndarray) -> np.ndarray:
    """``p = [x_d; ẋ_d; ẍ_d]`` of a target at time ``t`` (the layout of tracking_expressions)."""
    return np.concatenate(target.reference(t, np.asarray(x0, dtype=float)))


def manipulability_expression(A: ca.SX) -> ca.SX:
    """``sqrt(det(A Aᵀ))`` (Kim 2019 Sec. IV-B), clipped at 0 against rounding."""
    return ca.sqrt(ca.fmax(ca.det(A @ A.T), 0.0))


def with_manipulability_signal(
    ex: TaskExpressions, activation: Activation | None
) -> TaskExpressions:
    """Frame tasks: the signal is the manipulability of their rows when they declare an
    activation (only ``manipulability`` is allowed for them), else None (no extra work)."""
    if activation is None:
        return ex
    return replace(ex, signal=manipulability_expression(ex.A))


@dataclass(frozen=True)
class FrameKinematics:
    """Pose, Jacobian and drift of one frame as SX expressions of (q, dq).

    Attributes:
        position: (3, 1) origin in world coordinates (m).
        rotation: (3, 3) frame-to-world rotation.
        jacobian: (6, nv) [linear; angular], LOCAL_WORLD_ALIGNED.
        drift: (6, 1) J̇ dq in the same convention, or None at the velocity level.
    """

    position: ca.SX
    rotation: ca.SX
    jacobian: ca.SX
    drift: ca.SX | None

    @classmethod
    def of(cls, model: Any, frame: str, q: ca.SX, dq: ca.SX, level: str) -> FrameKinematics:
        """Evaluate the model's frame Functions on the symbols (drift only off velocity)."""
        pose = model.frame_pose(frame)(q)
        drift = None if level == "velocity" else model.frame_jdot_qdot(frame)(q, dq)
        return cls(pose[:3, 3], pose[:3, :3], model.frame_jacobian(frame)(q), drift)


def frame_name(table: CaseTable, key: str, model: Any) -> str:
    """Entry ``key`` of the table as a frame of the model.

    Raises:
        CaseError: unknown frame; the message names the closest frames and the leaf
            frames (:meth:`analyzer.model.RobotModel.frame_hint`).
    """
    name = table.string(key)
    if name not in model.frame_names:
        raise table.error(key, model.frame_hint(name), name)
    return name


def joint_coordinates(model: Any, q: ca.SX, dq: ca.SX, joints: Sequence[int]):
    """Positions, rates and command rows of the actuated joints ``joints`` (indices into
    ``model.joint_names``): ``(q_sel, dq_sel, A)`` with A the rows of the identity on u
    that pick their columns. On a floating base the joints sit after the base pose in q
    (offset 7) and after the base twist in dq and u (offset 6).
    """
    n = len(model.joint_names)
    qo, vo = q.shape[0] - n, dq.shape[0] - n
    cols = [vo + j for j in joints]
    return q[[qo + j for j in joints]], dq[cols], ca.SX.eye(dq.shape[0])[cols, :]


def joint_index(table: CaseTable, key: str, value: Any, model: Any) -> int:
    """A joint given by name or 0-based index, as its index among the actuated joints
    ``model.joint_names`` (its index in q on a fixed base).

    Raises:
        CaseError: unknown name or index out of range (the message lists the joints).
    """
    names = list(model.joint_names)
    if isinstance(value, str) and value in names:
        return names.index(value)
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < len(names):
        return value
    hint = did_you_mean(value, names) if isinstance(value, str) else ""
    expected = f"a joint name or index in 0..{len(names) - 1} of {names}"
    raise table.error(key, f"{expected}{f' ({hint})' if hint else ''}", value)


@dataclass(frozen=True, kw_only=True)
class Task:
    """Base of every task type (one subclass per file, registered in TASK_TYPES).

    Attributes:
        name: unique task name.
        gains: feedback gains.
        weight: weight within its level (> 0).
        activation: state-driven activation declared in the table, or None (always on).
        singular: singular-split request (frame tasks only), or None.
    """

    name: str
    gains: Gains = field(default_factory=Gains)
    weight: float = 1.0
    activation: Activation | None = None
    singular: Singular | None = None

    keys: ClassVar[tuple[TaskKey, ...]] = ()
    """Declared case keys of this task type beyond :data:`COMMON_KEYS` and ``activation``."""
    activation_kinds: ClassVar[frozenset[str]] = frozenset()
    """Activation kinds its signal can drive (empty: no signal, no activation table)."""
    equality: ClassVar[bool] = True
    """True when lower == upper (a property on types where it depends on the table)."""
    contact: ClassVar[bool] = False
    """True for a contact (:mod:`analyzer.tasks.contact`): the torque-level HQP lifts its
    rows into the contact level and gives it force variables."""

    @classmethod
    def table_keys(cls) -> tuple[TaskKey, ...]:
        """Every key a table of this type accepts: common, ``activation``, its own."""
        return (*COMMON_KEYS, activation_key(cls.activation_kinds), *cls.keys)

    @property
    def notes(self) -> tuple[str, ...]:
        """What defaults filled in, each ``"tasks.<name>: ..."`` (printed once per run)."""
        return tuple(f"tasks.{self.name}: {n}" for n in self.gains.notes)

    @property
    def dim(self) -> int:
        """Dimension of value/target/error."""
        raise NotImplementedError

    @property
    def rows(self) -> int:
        """Number of rows m of A (= dim unless a type says otherwise)."""
        return self.dim

    @property
    def n_params(self) -> int:
        """Length of the per-step parameter vector p."""
        return 0

    def expressions(self, model: Any, q: ca.SX, dq: ca.SX, p: ca.SX, level: str) -> TaskExpressions:
        """Symbolic rows, value, target, error and signal of the task."""
        raise NotImplementedError

    def parameters(self, t: float, x0: np.ndarray) -> np.ndarray:
        """Numbers for p at time ``t`` (s); ``x0`` is the task value at the initial state."""
        return np.zeros(0)

    def steady_span(self, t: float) -> Span | None:
        """The closed time interval around ``t`` (s) over which :meth:`parameters` gives the
        same numbers, or None (they change at ``t``): the run loop evaluates them again only
        outside it.

        Default: a task without parameters is constant; a task with a ``target`` field (a
        reference of :mod:`analyzer.targets`) is steady where its target is (its other
        parameters must not depend on time; a type where they do overrides this); any
        other task with parameters is evaluated at every step (None), so a new task type
        is never frozen by mistake.
        """
        if self.n_params == 0:
            return ALWAYS
        target = getattr(self, "target", None)
        return None if target is None else target.steady_span(t)

    def activation_value(self, signal: float) -> float:
        """State-driven activation in [0, 1] (1.0 when the task declares none)."""
        return 1.0 if self.activation is None else self.activation.value(signal)

    @classmethod
    def from_table(cls, table: CaseTable, model: Any, level: str) -> Task:
        """Build the task from its (key-checked) table."""
        raise NotImplementedError


def consistent_bounds(lower: Any, upper: Any) -> tuple[Any, Any]:
    """Bounds with ``lower <= upper`` row by row: a crossed row becomes the equality at its
    midpoint (the minimiser of the summed squared violations of both bounds); every other
    row is returned exactly as it is (numbers or CasADi expressions).

    The last resort the task Function applies to every inequality task's rows
    (:func:`analyzer.tasks.model.build_task_model`), so that no level QP can fail on
    its own bounds (:mod:`analyzer.controllers.hqp.cascade`, "Crossed bounds"). A task type
    whose bounds can cross states its own rule first (``joint_limit``); for it this changes
    nothing.
    """
    crossed = lower > upper
    mid = 0.5 * (lower + upper)
    return ca.if_else(crossed, mid, lower), ca.if_else(crossed, mid, upper)


def common_fields(table: CaseTable, level: str) -> dict[str, Any]:
    """``name``, ``gains`` and ``weight`` of a task table, as keyword arguments."""
    return {
        "name": NAME.string(table),
        "gains": Gains.from_table(table, level),
        "weight": WEIGHT.number(table),
    }
