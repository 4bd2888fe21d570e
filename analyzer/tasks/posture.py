"""``posture``: every joint tracks a target (Kim 2019's "maintain the initial posture").

Keys: ``target`` (a list of nq numbers, ``"initial"`` — the default — or a target table).
Same rows and law as :class:`~analyzer.tasks.joint_position.JointPosition` over all joints.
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
    "target", target_type("nq"), "initial", unit="rad or m", meaning="reference of every joint"
)


@dataclass(frozen=True, kw_only=True)
class Posture(JointPosition):
    """All joints, in the model's order."""

    keys = (TARGET,)

    @classmethod
    def from_table(cls, table: CaseTable, model: Any, level: str) -> Posture:
        """Parse a ``posture`` table."""
        return cls(
            **common_fields(table, level),
            joints=tuple(range(model.nq)),
            target=joint_target(table, model.nq, default=TARGET.default),
            activation=parse_activation(table, cls.activation_kinds),
        )
