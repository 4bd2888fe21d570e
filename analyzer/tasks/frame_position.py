"""``frame_position``: the position of a frame origin (all or some world axes).

Keys: ``frame`` (required), ``target`` (required: a list, ``"initial"`` or a target table,
see :mod:`analyzer.targets`), ``axes`` (a subset of ``"xyz"``, default ``"xyz"``; a planar
task sets ``axes = "xy"``), ``singular`` (see :mod:`analyzer.tasks.singular_split`),
``activation`` (only ``manipulability``). value = the selected components of the frame
origin (m); rows = the same rows of the translational Jacobian; law: see
:func:`analyzer.tasks.base.tracking_law`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from analyzer.case_table import CaseTable
from analyzer.targets import Target, target_from_value
from analyzer.tasks.base import (
    FrameKinematics,
    Gains,
    Task,
    TaskExpressions,
    common_fields,
    frame_name,
    reference_parameters,
    tracking_expressions,
    with_manipulability_signal,
)
from analyzer.tasks.keys import SINGULAR, TaskKey, frame_key, target_type
from analyzer.tasks.state_activation import parse_activation, parse_singular

AXES = "xyz"
AXES_KEY = TaskKey(
    "axes",
    'distinct letters of "xyz"',
    AXES,
    meaning='world axes of the frame origin tracked (a planar task sets "xy")',
)
TARGET = TaskKey("target", target_type("len(axes)"), unit="m", meaning="reference of the origin")


def position_part(
    kin: FrameKinematics, axes: str, p: ca.SX, dq: ca.SX, level: str, gains: Gains
) -> TaskExpressions:
    """Tracking rows of the frame origin's components ``axes`` (p = [x_d; ẋ_d; ẍ_d])."""
    sel = [AXES.index(c) for c in axes]
    drift = None if kin.drift is None else kin.drift[sel]
    return tracking_expressions(kin.position[sel], kin.jacobian[sel, :], drift, p, dq, level, gains)


def parse_position_target(table: CaseTable, dim: int, axes_hint: bool = True) -> Target:
    """The required ``target`` of a position task of dimension ``dim``.

    With ``axes_hint``, a 2-element list target without ``axes`` gets an error telling to
    set ``axes = "xy"`` (the default axes are "xyz", never guessed from the robot).
    """
    raw = table.get("target")
    if axes_hint and dim == 3 and not table.has("axes") and isinstance(raw, list) and len(raw) == 2:
        raise table.error("target", 'a list of 3 numbers (x, y, z), or set axes = "xy"', raw)
    return target_from_value(raw, table.key("target"), table.file, dim)


class SelectedAxes:
    """What a position task on a subset of the world axes shares (``frame_position``,
    ``com``): its ``axes`` (a string of x, y, z) and its ``target`` give the row count and
    the parameters [x_d; ẋ_d; ẍ_d] of the selected axes."""

    axes: str
    target: Target

    @property
    def dim(self) -> int:
        """Number of selected axes."""
        return len(self.axes)

    @property
    def n_params(self) -> int:
        """[x_d; ẋ_d; ẍ_d]."""
        return 3 * self.dim

    def parameters(self, t: float, x0: np.ndarray) -> np.ndarray:
        """The target's (x_d, ẋ_d, ẍ_d) at ``t``."""
        return reference_parameters(self.target, t, x0)


def parse_axes(table: CaseTable, key: TaskKey | None = None) -> str:
    """The ``axes`` key (``key``, this module's by default): distinct letters of x, y, z.

    Raises:
        CaseError: a repeated letter or another one.
    """
    key = AXES_KEY if key is None else key
    axes = key.string(table)
    if len(set(axes)) != len(axes) or not set(axes) <= set(AXES):
        raise table.error("axes", f'{key.type}, e.g. "xy"', axes)
    return axes


@dataclass(frozen=True, kw_only=True)
class FramePosition(SelectedAxes, Task):
    """Position of the origin of ``frame`` along ``axes`` (world coordinates, m)."""

    frame: str
    target: Target
    axes: str = AXES

    keys = (frame_key(), TARGET, AXES_KEY, SINGULAR)
    activation_kinds = frozenset({"manipulability"})

    def expressions(self, model: Any, q: ca.SX, dq: ca.SX, p: ca.SX, level: str) -> TaskExpressions:
        """Rows J_sel u = law(x_d - x_sel) (see the module docstring)."""
        kin = FrameKinematics.of(model, self.frame, q, dq, level)
        ex = position_part(kin, self.axes, p, dq, level, self.gains)
        return with_manipulability_signal(ex, self.activation)

    @classmethod
    def from_table(cls, table: CaseTable, model: Any, level: str) -> FramePosition:
        """Parse a ``frame_position`` table."""
        axes = parse_axes(table)
        return cls(
            **common_fields(table, level),
            frame=frame_name(table, "frame", model),
            target=parse_position_target(table, len(axes)),
            axes=axes,
            activation=parse_activation(table, cls.activation_kinds),
            singular=parse_singular(table),
        )
