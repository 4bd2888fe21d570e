"""``frame_pose``: position and orientation of a frame, 6 rows [position; orientation].

Keys: ``frame`` (required), ``target`` (required, 3-D position target as in
``frame_position``: a list, ``"initial"`` or a target table), ``orientation``/``rpy``
(constant orientation as in ``frame_orientation``), ``singular``, ``activation`` (only
``manipulability``). value = [position (m); rpy (rad)], error = [x_d - x; e_o].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from analyzer.case_table import CaseTable
from analyzer.targets import Target
from analyzer.tasks.base import (
    FrameKinematics,
    Task,
    TaskExpressions,
    common_fields,
    frame_name,
    reference_parameters,
    stack_expressions,
    with_manipulability_signal,
)
from analyzer.tasks.frame_orientation import (
    ORIENTATION_KEYS,
    orientation_parameters,
    orientation_part,
    parse_orientation,
)
from analyzer.tasks.frame_position import AXES, parse_position_target, position_part
from analyzer.tasks.keys import SINGULAR, TaskKey, frame_key, target_type
from analyzer.tasks.state_activation import parse_activation, parse_singular

_POSITION_PARAMS = 9  # [x_d; ẋ_d; ẍ_d] of the 3-D position
TARGET = TaskKey("target", target_type("3"), unit="m", meaning="reference of the frame origin")


@dataclass(frozen=True, kw_only=True)
class FramePose(Task):
    """Pose of ``frame``: tracked position, constant orientation."""

    frame: str
    target: Target
    rpy: tuple[float, float, float] | None = None

    keys = (frame_key(), TARGET, *ORIENTATION_KEYS, SINGULAR)
    activation_kinds = frozenset({"manipulability"})

    @property
    def dim(self) -> int:
        """6: [position; orientation]."""
        return 6

    @property
    def n_params(self) -> int:
        """[x_d; ẋ_d; ẍ_d] (9) then the desired rpy (3)."""
        return _POSITION_PARAMS + 3

    def expressions(self, model: Any, q: ca.SX, dq: ca.SX, p: ca.SX, level: str) -> TaskExpressions:
        """The frame_position rows (3-D) stacked over the frame_orientation rows."""
        kin = FrameKinematics.of(model, self.frame, q, dq, level)
        position = position_part(kin, AXES, p[:_POSITION_PARAMS], dq, level, self.gains)
        orientation = orientation_part(kin, p[_POSITION_PARAMS:], dq, level, self.gains)
        ex = stack_expressions((position, orientation))
        return with_manipulability_signal(ex, self.activation)

    def parameters(self, t: float, x0: np.ndarray) -> np.ndarray:
        """Position reference at ``t`` then the desired rpy; ``x0 = [position; rpy]``."""
        x0 = np.asarray(x0, dtype=float)
        return np.concatenate(
            [reference_parameters(self.target, t, x0[:3]), orientation_parameters(self.rpy, x0[3:])]
        )

    @classmethod
    def from_table(cls, table: CaseTable, model: Any, level: str) -> FramePose:
        """Parse a ``frame_pose`` table."""
        return cls(
            **common_fields(table, level),
            frame=frame_name(table, "frame", model),
            target=parse_position_target(table, 3, axes_hint=False),
            rpy=parse_orientation(table),
            activation=parse_activation(table, cls.activation_kinds),
            singular=parse_singular(table),
        )
