"""``frame_orientation``: the orientation of a frame, held constant.

Keys: ``frame`` (required), ``orientation = "initial"`` (default: the orientation at the
initial state) or ``rpy = [r, p, y]`` (rad, URDF fixed-axis X-Y-Z), ``singular``,
``activation`` (only ``manipulability``).

value = roll-pitch-yaw of the frame (rad, for logging), target = the desired rpy,
error = ``e_o = 1/2 Σ r_i × r_d,i`` (:func:`analyzer.tasks.orientation.orientation_error`,
world coordinates, = the rotation vector of ``R_d Rᵀ`` to first order), rows = the
angular rows of the frame Jacobian. Law (the target is constant, ω_d = ω̇_d = 0):
velocity ``J_ω dq = λ e_o``; acceleration/torque
``J_ω ddq = -k_d J_ω dq + k_p e_o - J̇_ω dq``. Decision: ``ė_o`` is only ``-ω`` to first
order (Siciliano's ``L`` matrix is dropped); the law converges for the small and moderate
errors these cases use.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from analyzer.case_table import CaseTable
from analyzer.model.spatial import rpy_matrix
from analyzer.targets import ALWAYS, Span
from analyzer.tasks.base import (
    FrameKinematics,
    Gains,
    Task,
    TaskExpressions,
    common_fields,
    frame_name,
    tracking_law,
    with_manipulability_signal,
)
from analyzer.tasks.keys import ORIENTATION, RPY, SINGULAR, frame_key
from analyzer.tasks.orientation import matrix_rpy, orientation_error
from analyzer.tasks.state_activation import parse_activation, parse_singular

ORIENTATION_KEYS = (ORIENTATION, RPY)


def orientation_part(
    kin: FrameKinematics, p: ca.SX, dq: ca.SX, level: str, gains: Gains
) -> TaskExpressions:
    """Rows holding the frame's rotation at ``rpy_matrix(p[:3])``."""
    R_d = rpy_matrix(p[:3])
    error = orientation_error(kin.rotation, R_d)
    A = kin.jacobian[3:, :]
    drift = None if kin.drift is None else kin.drift[3:]
    b = tracking_law(level, gains, error, 0.0, 0.0, A @ dq, drift)
    return TaskExpressions(A, b, b, matrix_rpy(kin.rotation), p[:3], error)


def parse_orientation(table: CaseTable) -> tuple[float, float, float] | None:
    """``rpy = [r, p, y]`` (rad) or ``orientation = "initial"`` (None, the default)."""
    if table.has(RPY.name) and table.has(ORIENTATION.name):
        raise table.error(
            RPY.name, 'either rpy or orientation = "initial", not both', table.get(RPY.name)
        )
    if table.has(RPY.name):
        r, p, y = table.vector(RPY.name, 3)
        return float(r), float(p), float(y)
    ORIENTATION.string(table)
    return None


def orientation_parameters(rpy: tuple[float, float, float] | None, x0: np.ndarray) -> np.ndarray:
    """p of the orientation part: the desired rpy (rad), ``x0`` (initial rpy) if None."""
    return np.array(x0 if rpy is None else rpy, dtype=float)


@dataclass(frozen=True, kw_only=True)
class FrameOrientation(Task):
    """Orientation of ``frame``, held at ``rpy`` (or at the initial orientation)."""

    frame: str
    rpy: tuple[float, float, float] | None = None

    keys = (frame_key(), *ORIENTATION_KEYS, SINGULAR)
    activation_kinds = frozenset({"manipulability"})

    @property
    def dim(self) -> int:
        """3 (rpy / e_o)."""
        return 3

    @property
    def n_params(self) -> int:
        """The desired rpy."""
        return 3

    def expressions(self, model: Any, q: ca.SX, dq: ca.SX, p: ca.SX, level: str) -> TaskExpressions:
        """Angular rows, law on ``e_o``."""
        kin = FrameKinematics.of(model, self.frame, q, dq, level)
        ex = orientation_part(kin, p, dq, level, self.gains)
        return with_manipulability_signal(ex, self.activation)

    def parameters(self, t: float, x0: np.ndarray) -> np.ndarray:
        """The desired rpy (constant)."""
        return orientation_parameters(self.rpy, x0)

    def steady_span(self, t: float) -> Span:
        """Constant: the desired rpy does not depend on time."""
        return ALWAYS

    @classmethod
    def from_table(cls, table: CaseTable, model: Any, level: str) -> FrameOrientation:
        """Parse a ``frame_orientation`` table."""
        return cls(
            **common_fields(table, level),
            frame=frame_name(table, "frame", model),
            rpy=parse_orientation(table),
            activation=parse_activation(table, cls.activation_kinds),
            singular=parse_singular(table),
        )
