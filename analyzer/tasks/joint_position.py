"""``joint_position``: a subset of the joints tracks a target.

Keys: ``joints`` (required: names or 0-based indices, e.g. ``["panda_joint1",
"panda_joint4"]``), ``target`` (required: a list of that length, ``"initial"`` or a target
table, e.g. relative). value = q of those joints (rad or m), rows = the matching rows of
the identity, drift 0; law: :func:`analyzer.tasks.base.tracking_law`. Joints are the
actuated ones (``model.joint_names``): on a floating base their columns sit after the 6
of the base twist, their values after the 7 of the base pose
(:func:`analyzer.tasks.base.joint_coordinates`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from analyzer.case_table import REQUIRED, CaseTable
from analyzer.targets import Target, target_from_value
from analyzer.tasks.base import (
    Task,
    TaskExpressions,
    common_fields,
    joint_coordinates,
    joint_index,
    reference_parameters,
    tracking_expressions,
)
from analyzer.tasks.keys import TaskKey, target_type
from analyzer.tasks.state_activation import parse_activation

JOINTS = TaskKey(
    "joints",
    "list of joint names or 0-based indices",
    meaning="the joints tracked, each at most once",
)
TARGET = TaskKey(
    "target", target_type("len(joints)"), unit="rad or m", meaning="reference of the joints"
)


def joint_target(table: CaseTable, dim: int, default: Any = REQUIRED) -> Target:
    """The ``target`` of a joint task of dimension ``dim`` (required unless ``default``)."""
    return target_from_value(table.get("target", default), table.key("target"), table.file, dim)


@dataclass(frozen=True, kw_only=True)
class JointPosition(Task):
    """Positions of the joints ``joints`` (indices into ``model.joint_names``)."""

    joints: tuple[int, ...]
    target: Target

    keys = (JOINTS, TARGET)

    @property
    def dim(self) -> int:
        """Number of joints."""
        return len(self.joints)

    @property
    def n_params(self) -> int:
        """[x_d; ẋ_d; ẍ_d]."""
        return 3 * self.dim

    def expressions(self, model: Any, q: ca.SX, dq: ca.SX, p: ca.SX, level: str) -> TaskExpressions:
        """Rows e_jᵀ u = law(q_d - q_j)."""
        value, _, A = joint_coordinates(model, q, dq, self.joints)
        zero = ca.SX.zeros(len(self.joints))
        return tracking_expressions(value, A, zero, p, dq, level, self.gains)

    def parameters(self, t: float, x0: np.ndarray) -> np.ndarray:
        """The target's (x_d, ẋ_d, ẍ_d) at ``t``."""
        return reference_parameters(self.target, t, x0)

    @classmethod
    def from_table(cls, table: CaseTable, model: Any, level: str) -> JointPosition:
        """Parse a ``joint_position`` table."""
        raw = table.get(JOINTS.name)
        if not isinstance(raw, list) or not raw:
            raise table.error(JOINTS.name, f"a non-empty {JOINTS.type}", raw)
        joints = tuple(joint_index(table, JOINTS.name, j, model) for j in raw)
        if len(set(joints)) != len(joints):
            raise table.error(JOINTS.name, "each joint at most once", raw)
        return cls(
            **common_fields(table, level),
            joints=joints,
            target=joint_target(table, len(joints)),
            activation=parse_activation(table, cls.activation_kinds),
        )
