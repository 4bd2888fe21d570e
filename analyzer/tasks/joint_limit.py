"""``joint_limit``: keep one joint inside ``[lower + buffer, upper - buffer]``.

Keys: ``joint`` (required, name or 0-based index), ``lower``/``upper`` (rad; default the
URDF limits, required for a joint without finite limits), ``buffer`` (α, rad, default
0.1, ``0 < 2 buffer < upper - lower``), ``form`` (``"inequality"``, the default, or
``"equality"``), ``velocity_limit`` (rad/s, default the URDF's), ``acceleration_limit``
(rad/s², default 10), the gains, and ``activation`` (only ``joint_limit_buffer``; its
limits are this task's ``lower``/``upper`` and its buffer defaults to this task's).

``form = "inequality"`` (Kim 2019 eq. (19)): a bilateral inequality on the joint's
acceleration (acceleration/torque levels), with ``q_lo' = lower + α``, ``q_up' = upper - α``:

    lower bound = k_p (q_lo' - q) - k_d q̇   if q < q_lo'   else -acceleration_limit
    upper bound = k_p (q_up' - q) - k_d q̇   if q > q_up'   else +acceleration_limit

and at the velocity level the analogue on the joint velocity, ``λ (q_lo' - q)`` if
``q < q_lo'`` else ``-velocity_limit`` (and symmetrically). Decision: the paper prints the
condition as "q_i < q_i + α_jl,i", which is always true; the underline of the lower limit
was lost, and the condition is ``q_i < q_lo,i + α``. The bounds jump at the breakpoints
q = q_lo', q_up' (from ±limit to -k_d q̇ or λ·0 = 0): the paper smooths the insertion with the
activation, not the bounds. value = [q], target = [q clamped to [q_lo', q_up']].

``form = "equality"`` (Lee 2012 Sec. V-B): an equality task pushing the joint back to the
border of the buffer it is closest to: target = ``q_up'`` if q is in the upper half of
the range else ``q_lo'``; velocity law ``q̇ = λ (target - q)`` (acceleration/torque:
``k_p (target - q) - k_d q̇``). Meant to be inserted by the ``joint_limit_buffer``
activation (Lee eq. (34)–(36)).

signal = q (rad) for both forms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca

from analyzer.case_table import CaseTable
from analyzer.tasks.base import Task, TaskExpressions, common_fields, joint_index, tracking_law
from analyzer.tasks.keys import ACCELERATION_LEVELS, TaskKey
from analyzer.tasks.state_activation import parse_activation

FORMS = ("inequality", "equality")
DEFAULT_BUFFER = 0.1  # α, rad
DEFAULT_ACCELERATION_LIMIT = 10.0  # default joint acceleration bound, rad/s²

JOINT = TaskKey("joint", "joint name or 0-based index", meaning="the limited joint")
LOWER = TaskKey(
    "lower", "number", None, "URDF lower limit", unit="rad", meaning="lower joint limit"
)
UPPER = TaskKey(
    "upper", "number", None, "URDF upper limit", unit="rad", meaning="upper joint limit"
)
BUFFER = TaskKey(
    "buffer",
    "number > 0, < half the range",
    DEFAULT_BUFFER,
    unit="rad",
    check="positive",
    meaning="α: the task acts inside [lower + α, upper - α]",
)
FORM = TaskKey(
    "form",
    f"one of {list(FORMS)}",
    "inequality",
    choices=FORMS,
    meaning="Kim 2019 eq. (19) bounds, or the Lee 2012 equality push to the border",
)
VELOCITY_LIMIT = TaskKey(
    "velocity_limit",
    "number > 0",
    default=None,
    default_doc="URDF velocity limit",
    unit="rad/s",
    levels=("velocity",),
    check="positive",
    meaning="velocity bound away from the buffer (inequality form)",
)
ACCELERATION_LIMIT = TaskKey(
    "acceleration_limit",
    "number > 0",
    DEFAULT_ACCELERATION_LIMIT,
    unit="rad/s²",
    levels=ACCELERATION_LEVELS,
    check="positive",
    meaning="acceleration bound away from the buffer (inequality form)",
)


@dataclass(frozen=True, kw_only=True)
class JointLimit(Task):
    """Joint-limit avoidance of joint ``joint`` (index into q)."""

    joint: int
    lower: float
    upper: float
    buffer: float = DEFAULT_BUFFER
    form: str = "inequality"
    velocity_limit: float
    acceleration_limit: float = DEFAULT_ACCELERATION_LIMIT

    keys = (JOINT, LOWER, UPPER, BUFFER, FORM, VELOCITY_LIMIT, ACCELERATION_LIMIT)
    activation_kinds = frozenset({"joint_limit_buffer"})

    @property
    def equality(self) -> bool:  # type: ignore[override]
        """True for the Lee 2012 equality form."""
        return self.form == "equality"

    @property
    def dim(self) -> int:
        """1."""
        return 1

    def expressions(self, model: Any, q: ca.SX, dq: ca.SX, p: ca.SX, level: str) -> TaskExpressions:
        """One row e_jᵀ u with the bounds of the module docstring."""
        qj, vj = q[self.joint], dq[self.joint]
        A = ca.SX.eye(q.shape[0])[self.joint, :]
        low, high = self.lower + self.buffer, self.upper - self.buffer

        def push(border: ca.SX | float) -> ca.SX:
            return tracking_law(level, self.gains, border - qj, 0.0, 0.0, vj, 0.0)

        if self.equality:
            border = ca.if_else(qj > 0.5 * (self.lower + self.upper), high, low)
            b = push(border)
            return TaskExpressions(A, b, b, qj, border, border - qj, signal=qj)
        limit = self.velocity_limit if level == "velocity" else self.acceleration_limit
        lower = ca.if_else(qj < low, push(low), -limit)  # Kim 2019 eq. (19)
        upper = ca.if_else(qj > high, push(high), limit)
        clamped = ca.fmin(ca.fmax(qj, low), high)
        return TaskExpressions(A, lower, upper, qj, clamped, clamped - qj, signal=qj)

    @classmethod
    def from_table(cls, table: CaseTable, model: Any, level: str) -> JointLimit:
        """Parse a ``joint_limit`` table."""
        joint = joint_index(table, JOINT.name, table.get(JOINT.name), model)
        lower = _limit(table, LOWER, float(model.lower[joint]))
        upper = _limit(table, UPPER, float(model.upper[joint]))
        if not upper > lower:
            raise table.error(UPPER.name, f"a limit > lower = {lower} rad", upper)
        buffer = BUFFER.number(table)
        if not 2.0 * buffer < upper - lower:
            raise table.error(
                BUFFER.name, f"a buffer < half the range ({0.5 * (upper - lower):g} rad)", buffer
            )
        return cls(
            **common_fields(table, level),
            joint=joint,
            lower=lower,
            upper=upper,
            buffer=buffer,
            form=FORM.string(table),
            velocity_limit=VELOCITY_LIMIT.number(table, float(model.velocity_limit[joint])),
            acceleration_limit=ACCELERATION_LIMIT.number(table),
            activation=parse_activation(
                table, cls.activation_kinds, {"lower": lower, "upper": upper, "buffer": buffer}
            ),
        )


def _limit(table: CaseTable, key: TaskKey, urdf_value: float) -> float:
    value = key.number(table, urdf_value)
    if not math.isfinite(value):
        raise table.error(key.name, "a finite limit in rad (the URDF joint has none)", None)
    return value
