"""Declarations of the keys of task tables: the one source of the readers and the docs.

Every task type declares its keys once as a tuple of :class:`TaskKey` (``Task.keys``),
next to the :data:`COMMON_KEYS` of every task. The readers take names, defaults and
number constraints from these declarations (:meth:`TaskKey.number`,
:meth:`TaskKey.string`, :func:`check_task_keys`), and the task reference
(``analyzer tasks``, the README table, :mod:`analyzer.tasks.key_table`) is rendered from
them, so the documentation cannot drift from the parser.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from analyzer.case_table import REQUIRED, CaseTable
from analyzer.errors import closest_names
from analyzer.tasks.state_activation import ACTIVATION_KINDS, TASK_PROVIDED

LEVELS = ("velocity", "acceleration", "torque")
"""The control levels, in the order of the reference's ``levels`` column."""
ACCELERATION_LEVELS = ("acceleration", "torque")  # the levels with a second-order law

DEFAULT_GAIN = 10.0  # λ, 1/s (velocity level)
DEFAULT_KP = 100.0  # k_p, 1/s² (acceleration/torque levels); k_d defaults to 2 sqrt(k_p)

NUMBER_CHECKS = ("", "positive", "nonnegative")


@dataclass(frozen=True)
class TaskKey:
    """One key of a task table: what it must be, its default, unit and levels.

    Attributes:
        name: the key in the ``[[tasks]]`` table.
        type: what the value must be, as the reference and the errors say it
            (e.g. ``"list of 3 numbers, \\"initial\\" or a target table"``).
        default: the value the reader uses when the key is absent, :data:`REQUIRED`, or
            None when absence has a meaning given by ``default_doc``.
        default_doc: the default as the reference prints it, when it is not a plain
            value (derived from the URDF or another key, or what absence means).
        unit: unit of the value (``m``, ``rad``, ``1/s``; ``""`` for none).
        levels: control levels at which the key has an effect.
        meaning: one line for the reference.
        check: number constraint, one of :data:`NUMBER_CHECKS` (``""``: any finite).
        choices: allowed strings of a string key (empty: any non-empty string).
    """

    name: str
    type: str
    default: Any = REQUIRED
    default_doc: str = ""
    unit: str = ""
    levels: tuple[str, ...] = LEVELS
    meaning: str = ""
    check: str = ""
    choices: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.check not in NUMBER_CHECKS:
            raise ValueError(f"TaskKey {self.name!r}: check must be one of {NUMBER_CHECKS}")
        if not set(self.levels) <= set(LEVELS) or not self.levels:
            raise ValueError(f"TaskKey {self.name!r}: levels must be a subset of {LEVELS}")

    @property
    def required(self) -> bool:
        """True when the table must give the key."""
        return self.default is REQUIRED

    @property
    def default_text(self) -> str:
        """The default as printed in the reference (``required`` for a required key)."""
        if self.default_doc:
            return self.default_doc
        if self.required:
            return "required"
        if isinstance(self.default, str):
            return f'"{self.default}"'
        return "none" if self.default is None else f"{self.default:g}"

    def number(self, table: CaseTable, default: Any = None) -> float:
        """The key read as a float with its declared constraint.

        Args:
            table: the task table.
            default: the value when the key is absent, for a key whose default is derived
                (``default_doc``); None uses the declared ``default``.

        Raises:
            CaseError: not a finite number, violates the constraint, or missing while
                required.
        """
        fallback = self.default if default is None else default
        if fallback is None:  # a derived default the caller must compute
            raise TypeError(f"TaskKey {self.name!r}: pass the derived default ({self.default_doc})")
        return table.number(
            self.name,
            fallback,
            positive=self.check == "positive",
            nonnegative=self.check == "nonnegative",
        )

    def string(self, table: CaseTable) -> str:
        """The key read as a string (one of ``choices`` when declared)."""
        return table.string(self.name, self.choices or None, default=self.default)


def check_task_keys(table: CaseTable, keys: Iterable[TaskKey]) -> None:
    """Raise on the first (sorted) key of ``table`` that is not declared in ``keys``.

    The message lists the allowed keys and, for a misspelt key, the closest declared
    keys with what they must be (``did you mean 'joints' (list of joint names or
    0-based indices)?``).

    Raises:
        CaseError: naming the unknown key.
    """
    declared = {k.name: k for k in keys}
    allowed = sorted(declared)
    for name in sorted(table.data):
        if name in declared:
            continue
        near = [f"{m!r} ({declared[m].type})" for m in closest_names(name, allowed)]
        hint = f"; did you mean {' or '.join(near)}?" if near else ""
        raise table.error(name, f"one of the keys {allowed} (unknown key{hint})", name)


def _activation_form(kind: str) -> str:
    """``{type = "distance", d_ref, buffer}``: an activation table and its keys."""
    names = [n for n in ACTIVATION_KINDS[kind][1] if n not in TASK_PROVIDED]
    return "{" + ", ".join([f'type = "{kind}"', *names]) + "}"


def activation_key(kinds: Iterable[str]) -> TaskKey:
    """The ``activation`` key of a task type whose signal can drive ``kinds``."""
    kinds = sorted(kinds)
    if not kinds:
        return TaskKey(
            "activation",
            "not allowed (this type has no state signal)",
            default=None,
            default_doc="none (always active)",
            meaning="state-driven activation",
        )
    forms = " or ".join(_activation_form(k) for k in kinds)
    return TaskKey(
        "activation",
        f"table {forms}",
        default=None,
        default_doc="none (always active)",
        meaning="state-driven activation (analyzer.tasks.state_activation)",
    )


NAME = TaskKey("name", "non-empty string", meaning="unique task name, used in the stacks")
TYPE = TaskKey("type", "string, one of the task types", meaning="the task type (rows below)")
WEIGHT = TaskKey("weight", "number > 0", 1.0, check="positive", meaning="weight within its level")
GAIN = TaskKey(
    "gain",
    "number > 0",
    DEFAULT_GAIN,
    unit="1/s",
    check="positive",
    meaning="λ of the velocity law; at acceleration/torque the default of kp (in 1/s²)",
)
KP = TaskKey(
    "kp",
    "number > 0",
    default=None,
    default_doc=f"gain if given, else {DEFAULT_KP:g}",
    unit="1/s²",
    levels=ACCELERATION_LEVELS,
    check="positive",
    meaning="proportional gain of the second-order law (refused at velocity)",
)
KD = TaskKey(
    "kd",
    "number >= 0",
    default=None,
    default_doc="2*sqrt(kp)",
    unit="1/s",
    levels=ACCELERATION_LEVELS,
    check="nonnegative",
    meaning="damping gain, critical by default (refused at velocity)",
)
SINGULAR = TaskKey(
    "singular",
    "table {w_min, w_max}",
    default=None,
    default_doc="none (no split)",
    meaning="split into <name>.ns and <name>.s by manipulability (Kim 2019 Sec. IV-B)",
)
ORIENTATION = TaskKey(
    "orientation",
    'string "initial"',
    "initial",
    choices=("initial",),
    meaning="hold the orientation of the initial state (unless rpy is given)",
)
RPY = TaskKey(
    "rpy",
    "list of 3 numbers",
    default=None,
    default_doc="none (orientation)",
    unit="rad",
    meaning="constant roll-pitch-yaw target (URDF fixed axes X-Y-Z)",
)

COMMON_KEYS: tuple[TaskKey, ...] = (NAME, TYPE, WEIGHT, GAIN, KP, KD)
"""Keys of every task table (``activation`` is declared per type: :func:`activation_key`)."""


def target_type(length: str) -> str:
    """The declared type of a ``target`` key of ``length`` numbers."""
    return f'list of {length} numbers, "initial" or a target table (analyzer.targets)'


def frame_key(name: str = "frame", meaning: str = "the frame of the robot", **kw: Any) -> TaskKey:
    """A key naming a frame of the robot (checked against the model)."""
    return TaskKey(name, "frame name", meaning=meaning, **kw)
