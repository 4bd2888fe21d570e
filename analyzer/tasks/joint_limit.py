"""``joint_limit``: keep one joint inside ``[lower + buffer, upper - buffer]``.

Keys: ``joint`` (required, name or 0-based index), ``lower``/``upper`` (rad; default the
URDF limits, required for a joint without finite limits), ``buffer`` (α, rad, default
0.1, ``0 < 2 buffer < upper - lower``), ``form`` (``"inequality"``, the default, or
``"equality"``), ``velocity_limit`` (rad/s, default the URDF's), ``acceleration_limit``
(rad/s², default 10), ``lookahead`` (s, acceleration/torque levels, default ``1/kd``), the
gains, and ``activation`` (only ``joint_limit_buffer``; its limits are this task's
``lower``/``upper`` and its buffer defaults to this task's).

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

Consistent bounds (a decision: the paper does not say what happens when the bounds cross).
Past the border, eq. (19)'s push ``k_p (q_up' − q) − k_d q̇`` can ask for more deceleration
than the opposite bound ``−acceleration_limit`` allows (a joint arriving fast with stiff
gains: lower > upper), and the level QP has no solution. The rule: **the push back into
the range wins**; the opposite bound gives way to it (``lower = min(−limit, push)`` past
``q_up'``, ``upper = max(limit, push)`` below ``q_lo'``; the same at the velocity level).
Reason: the push is the braking the state needs to stay inside the range, the acceleration
bound is only a default range of the free motion, so keeping the joint inside the limits
is worth more than the acceleration bound. Both bounds are unchanged wherever they do not
cross. (:func:`analyzer.controllers.hqp.cascade.consistent_bounds` is the engine's last
resort for rows of other tasks; with this rule it never acts on a joint-limit row.)

Activation signal (a decision): at the velocity level ``signal = q`` (rad), as in Lee 2012
and Kim 2019. At the acceleration and torque levels the joint has momentum, and a
position-only activation reaches 1 only at the limit itself: Kim's blended insertion
brakes partially inside the buffer and a joint that arrives with speed passes the limit
(measured: 0.0175 rad past it with kp = 100, where the abrupt insertion stays 0.03 rad
inside). There the signal is the joint angle looked ahead along its velocity,

    signal = q + τ q̇,    τ = ``lookahead`` (s, default 1/k_d),

so the activation is 1 before the joint can reach the limit. Why τ = 1/k_d keeps the
joint inside: with the full row past the border, ``q̈ <= k_p (q_up' − q) − k_d q̇`` gives
``d/dt (q + q̇/k_d) = q̈/k_d + q̇ <= (k_p/k_d) (q_up' − q) < 0``, so the signal cannot pass
``upper`` once it reaches it (where the activation is 1), and ``q <= signal`` while the
joint moves towards the limit (q̇ >= 0). ``lookahead = 0`` gives the papers' position-only
activation. The signal is the same for the abrupt insertion (fully active as soon as
h > 0), so both transitions see the same event.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca

from analyzer.case_table import CaseTable
from analyzer.tasks.base import (
    Task,
    TaskExpressions,
    common_fields,
    joint_coordinates,
    joint_index,
    tracking_law,
)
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
LOOKAHEAD = TaskKey(
    "lookahead",
    "number >= 0",
    default=None,
    default_doc="1/kd",
    unit="s",
    levels=ACCELERATION_LEVELS,
    check="nonnegative",
    meaning="the activation signal is q + lookahead * dq (0: the joint angle alone)",
)


@dataclass(frozen=True, kw_only=True)
class JointLimit(Task):
    """Joint-limit avoidance of joint ``joint`` (index into ``model.joint_names``)."""

    joint: int
    lower: float
    upper: float
    buffer: float = DEFAULT_BUFFER
    form: str = "inequality"
    velocity_limit: float
    acceleration_limit: float = DEFAULT_ACCELERATION_LIMIT
    lookahead: float = 0.0

    keys = (JOINT, LOWER, UPPER, BUFFER, FORM, VELOCITY_LIMIT, ACCELERATION_LIMIT, LOOKAHEAD)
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
        """One row e_jᵀ u with the bounds and the signal of the module docstring."""
        qj, vj, A = joint_coordinates(model, q, dq, [self.joint])
        signal = qj if level == "velocity" or self.lookahead == 0.0 else qj + self.lookahead * vj
        low, high = self.lower + self.buffer, self.upper - self.buffer

        def push(border: ca.SX | float) -> ca.SX:
            return tracking_law(level, self.gains, border - qj, 0.0, 0.0, vj, 0.0)

        if self.equality:
            border = ca.if_else(qj > 0.5 * (self.lower + self.upper), high, low)
            b = push(border)
            return TaskExpressions(A, b, b, qj, border, border - qj, signal=signal)
        limit = self.velocity_limit if level == "velocity" else self.acceleration_limit
        # Kim 2019 eq. (19); where the push and the opposite bound cross, the push wins
        # (module docstring, "Consistent bounds")
        # (the branches switch on the signal: its activation is 0 where the bounds jump)
        past_low, past_high = signal < low, signal > high
        upper = ca.if_else(past_high, push(high), limit)
        lower = ca.if_else(
            past_low, push(low), ca.if_else(past_high, ca.fmin(-limit, upper), -limit)
        )
        upper = ca.if_else(past_low, ca.fmax(limit, lower), upper)
        clamped = ca.fmin(ca.fmax(qj, low), high)
        return TaskExpressions(A, lower, upper, qj, clamped, clamped - qj, signal=signal)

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
        fields = common_fields(table, level)
        default_lookahead = 1.0 / fields["gains"].kd if fields["gains"].kd > 0 else 0.0
        return cls(
            **fields,
            joint=joint,
            lower=lower,
            upper=upper,
            buffer=buffer,
            form=FORM.string(table),
            velocity_limit=VELOCITY_LIMIT.number(table, float(model.velocity_limit[joint])),
            acceleration_limit=ACCELERATION_LIMIT.number(table),
            lookahead=LOOKAHEAD.number(table, default_lookahead),
            activation=parse_activation(
                table, cls.activation_kinds, {"lower": lower, "upper": upper, "buffer": buffer}
            ),
        )


def _limit(table: CaseTable, key: TaskKey, urdf_value: float) -> float:
    value = key.number(table, urdf_value)
    if not math.isfinite(value):
        raise table.error(key.name, "a finite limit in rad (the URDF joint has none)", None)
    return value
