"""``com``: the position of the robot's centre of mass (all or some world axes).

Keys: ``target`` (required: a list, ``"initial"`` or a target table, see
:mod:`analyzer.targets`, as ``frame_position``'s), ``axes`` (a subset of ``"xyz"``,
default ``"xyz"``), the gains. value = the selected components of the CoM in the world
frame (m, :meth:`analyzer.model.RobotModel.com`); rows = the same rows of the CoM
Jacobian (:meth:`~analyzer.model.RobotModel.com_jacobian`, 3 x nv); law: see
:func:`analyzer.tasks.base.tracking_law`. Works on fixed and floating bases.

Drift (acceleration level): ``J̇_c v``, the CoM acceleration with a zero acceleration
command, written as the derivative of ``J_c(q(t)) v`` along the path ``q(t) = q ⊕ v t``
at t = 0 (symbolic, CasADi's forward derivative: on a fixed base ``∂(J_c v)/∂q · v``; on a
floating base the base moves along the SE(3) exponential of its LOCAL twist, the same
"constant LOCAL twist" convention as :meth:`~analyzer.model.RobotModel.frame_jdot_qdot`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca

from analyzer.case_table import CaseTable
from analyzer.targets import Target
from analyzer.tasks.base import (
    Task,
    TaskExpressions,
    common_fields,
    tracking_expressions,
)
from analyzer.tasks.frame_position import AXES, SelectedAxes, parse_axes, parse_position_target
from analyzer.tasks.keys import TaskKey, target_type
from analyzer.tasks.state_activation import parse_activation

AXES_KEY = TaskKey(
    "axes",
    'distinct letters of "xyz"',
    AXES,
    meaning="world axes of the centre of mass tracked",
)
TARGET = TaskKey(
    "target", target_type("len(axes)"), unit="m", meaning="reference of the centre of mass"
)


def com_drift(model: Any, q: ca.SX, dq: ca.SX) -> ca.SX:
    """``J̇_c(q, v) v`` (3,): d/dt [J_c(q ⊕ v t) v] at t = 0 (module docstring), m/s²."""
    t = ca.SX.sym("t")
    moved = model.integrate()(q, dq, t)
    velocity = ca.mtimes(model.com_jacobian()(moved), dq)
    return ca.substitute(ca.jacobian(velocity, t), t, ca.SX(0.0))


@dataclass(frozen=True, kw_only=True)
class CenterOfMass(SelectedAxes, Task):
    """Position of the centre of mass along ``axes`` (world coordinates, m)."""

    target: Target
    axes: str = AXES

    keys = (TARGET, AXES_KEY)

    def expressions(self, model: Any, q: ca.SX, dq: ca.SX, p: ca.SX, level: str) -> TaskExpressions:
        """Rows J_c,sel u = law(c_d - c_sel) (module docstring)."""
        sel = [AXES.index(c) for c in self.axes]
        com = model.com()(q)[sel]
        J = model.com_jacobian()(q)[sel, :]
        drift = None if level == "velocity" else com_drift(model, q, dq)[sel]
        return tracking_expressions(com, J, drift, p, dq, level, self.gains)

    @classmethod
    def from_table(cls, table: CaseTable, model: Any, level: str) -> CenterOfMass:
        """Parse a ``com`` table."""
        axes = parse_axes(table, AXES_KEY)
        return cls(
            **common_fields(table, level),
            target=parse_position_target(table, len(axes)),
            axes=axes,
            activation=parse_activation(table, cls.activation_kinds),
        )
