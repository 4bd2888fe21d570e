"""``posture``: every joint tracks a target (Kim 2019's "maintain the initial posture").

Keys: ``target`` (a list of one number per actuated joint, ``"initial"`` — the default —
or a target table). Same rows and law as
:class:`~analyzer.tasks.joint_position.JointPosition` over all actuated joints (a floating
base's pose is not part of the posture).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from analyzer.case_table import CaseTable
from analyzer.tasks.base import common_fields
from analyzer.tasks.joint_position import JointPosition, joint_target
from analyzer.tasks.keys import TaskKey, target_type
from analyzer.tasks.state_activation import parse_activation

TARGET = TaskKey(
    "target",
    target_type("len(joint_names)"),
    "initial",
    unit="rad or m",
    meaning="reference of every joint",
)


@dataclass(frozen=True, kw_only=True)
class Posture(JointPosition):
    """All actuated joints, in the model's order."""

    keys = (TARGET,)

    @classmethod
    def from_table(cls, table: CaseTable, model: Any, level: str) -> Posture:
        """Parse a ``posture`` table."""
        return cls(
            **common_fields(table, level),
            joints=tuple(range(len(model.joint_names))),
            target=joint_target(table, len(model.joint_names), default=TARGET.default),
            activation=parse_activation(table, cls.activation_kinds),
        )
