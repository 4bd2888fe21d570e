"""``contact``: a frame in rigid contact (torque level; TSID's acceleration-force form).

Keys: ``frame`` (required), ``kind`` (``"point"``, 3 force components, or ``"surface"``,
a wrench of 6), ``friction`` (μ, default 0.5), ``normal`` (world, default [0, 0, 1],
normalised), ``f_min`` / ``f_max`` (bounds of the normal force n·f, N; default 0 and
none), ``size`` ([lx, ly] m, surface only, required there), ``kp`` (1/s², default 0) and
``kd`` (1/s, default ``2 sqrt(kp)``, so 0 with the default kp). No ``weight``, ``gain``
or ``activation``: a contact is a hard constraint, not a weighted task.

A contact in the stack is a contact: the torque-level HQP lifts it out of its level into
the contact level above every task, with its force variables and its friction and force
rows (:mod:`analyzer.controllers.hqp.contacts`), for as long as it is in the stack; its
level in the stack does not matter. Its rows (:meth:`Contact.expressions`) are the motion
constraint ``J v̇ = a_des − J̇ v`` with

    a_des = −k_d J v + k_p e,    e = x_anchor − x   (point: position, surface: position and
                                                     orientation error, analyzer.tasks.orientation)

and J the frame's Jacobian (point: the 3 linear rows, surface: all 6, LOCAL_WORLD_ALIGNED).
Decision on the gains: the defaults k_p = 0, k_d = 0 ask for a zero contact acceleration
(TSID with zero gains): the contact does not drift in acceleration, but a velocity error
(integration drift) is not corrected; ``kd > 0`` damps the contact velocity and
``kp > 0`` pulls the frame back to its anchor. The anchor is the frame's pose at the
initial state (the task's value x0; value = position, and roll-pitch-yaw for a surface),
right for a contact held from t = 0; a contact made later needs its anchor at the time it
is made, which the run loop does not provide yet (keep kp = 0 for those).

The rest of the contact (μ, normal, force bounds, size) reaches the controller as
:class:`~analyzer.controllers.base.ContactRows` built by :meth:`Contact.contact_rows` from
the rows of the task Function (:func:`analyzer.tasks.model.contact_rows`; the task model's
layouts mark contact tasks, ``TaskLayout.contact``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from analyzer.case_table import CaseTable
from analyzer.controllers.base import ContactRows
from analyzer.model.spatial import rpy_matrix
from analyzer.targets import ALWAYS, Span
from analyzer.tasks.base import FrameKinematics, Gains, Task, TaskExpressions, frame_name
from analyzer.tasks.keys import NAME, TYPE, TaskKey, activation_key, frame_key
from analyzer.tasks.orientation import matrix_rpy, orientation_error

POINT, SURFACE = "point", "surface"
TORQUE = ("torque",)

KIND = TaskKey(
    "kind",
    'string "point" or "surface"',
    POINT,
    levels=TORQUE,
    meaning="point: a 3D force; surface: a wrench on a rectangle (size)",
    choices=(POINT, SURFACE),
)
FRICTION = TaskKey(
    "friction", "number > 0", 0.5, levels=TORQUE, check="positive", meaning="μ (pyramid)"
)
NORMAL = TaskKey(
    "normal",
    "list of 3 numbers",
    default=None,
    default_doc="[0, 0, 1]",
    levels=TORQUE,
    meaning="contact normal in the world (normalised)",
)
F_MIN = TaskKey(
    "f_min",
    "number >= 0",
    0.0,
    unit="N",
    levels=TORQUE,
    check="nonnegative",
    meaning="lower bound of the normal force",
)
F_MAX = TaskKey(
    "f_max",
    "number > f_min",
    default=None,
    default_doc="none (unbounded)",
    unit="N",
    levels=TORQUE,
    meaning="upper bound of the normal force",
)
SIZE = TaskKey(
    "size",
    "list of 2 numbers > 0",
    default=None,
    default_doc="required for a surface",
    unit="m",
    levels=TORQUE,
    meaning="[lx, ly] of a surface contact's rectangle (sides along the tangents)",
)
CONTACT_KP = TaskKey(
    "kp",
    "number >= 0",
    0.0,
    unit="1/s²",
    levels=TORQUE,
    check="nonnegative",
    meaning="pull of the contact frame back to its initial pose",
)
CONTACT_KD = TaskKey(
    "kd",
    "number >= 0",
    default=None,
    default_doc="2*sqrt(kp)",
    unit="1/s",
    levels=TORQUE,
    check="nonnegative",
    meaning="damping of the contact velocity",
)


@dataclass(frozen=True, kw_only=True)
class Contact(Task):
    """A frame in contact, torque level (takes no weight or gain; its own kp, kd).

    Motion-constraint rows and, through :meth:`contact_rows`, the data of its force
    variables (module docstring)."""

    frame: str
    kind: str = POINT
    friction: float = 0.5
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    f_min: float = 0.0
    f_max: float | None = None
    size: tuple[float, float] | None = None

    keys = (frame_key(), KIND, FRICTION, NORMAL, F_MIN, F_MAX, SIZE, CONTACT_KP, CONTACT_KD)
    contact: ClassVar[bool] = True

    @classmethod
    def table_keys(cls) -> tuple[TaskKey, ...]:
        """``name``, ``type``, ``activation`` (not allowed) and the contact's own keys:
        no ``weight`` or ``gain``, and its own ``kp``/``kd`` defaults."""
        return (NAME, TYPE, activation_key(()), *cls.keys)

    @property
    def dim(self) -> int:
        """3 (point) or 6 (surface)."""
        return 3 if self.kind == POINT else 6

    @property
    def n_params(self) -> int:
        """The anchor: the value at the initial state."""
        return self.dim

    def expressions(self, model: Any, q: ca.SX, dq: ca.SX, p: ca.SX, level: str) -> TaskExpressions:
        """The motion constraint ``J v̇ = −k_d J v + k_p e − J̇ v`` (module docstring)."""
        kin = FrameKinematics.of(model, self.frame, q, dq, level)
        rows = slice(0, self.dim)
        J, drift = kin.jacobian[rows, :], kin.drift[rows]
        if self.kind == POINT:
            value, error = kin.position, p[:3] - kin.position
        else:
            value = ca.vertcat(kin.position, matrix_rpy(kin.rotation))
            rotation_error = orientation_error(kin.rotation, rpy_matrix(p[3:6]))
            error = ca.vertcat(p[:3] - kin.position, rotation_error)
        b = -self.gains.kd * (J @ dq) + self.gains.kp * error - drift
        return TaskExpressions(J, b, b, value, p[: self.dim], error)

    def parameters(self, t: float, x0: np.ndarray) -> np.ndarray:
        """The anchor x0 (constant)."""
        return np.asarray(x0, float).copy()

    def steady_span(self, t: float) -> Span | None:
        """The anchor never changes."""
        return ALWAYS

    def contact_rows(self, A: np.ndarray, b: np.ndarray) -> ContactRows:
        """The controller's view of this contact from its evaluated rows (A = J, b =
        a_des − J̇ v, unscaled)."""
        return ContactRows(
            name=self.name,
            kind=self.kind,
            jacobian=np.array(A, float),
            desired=np.array(b, float).ravel(),
            friction=self.friction,
            normal=np.array(self.normal, float),
            f_min=self.f_min,
            f_max=math.inf if self.f_max is None else self.f_max,
            size=self.size,
        )

    @classmethod
    def from_table(cls, table: CaseTable, model: Any, level: str) -> Contact:
        """Parse a ``contact`` table.

        Raises:
            CaseError: not the torque level, a zero normal, ``f_max <= f_min``, ``size``
                missing for a surface (or given for a point) or not positive.
        """
        if level not in TORQUE:
            raise table.error("type", "a contact at the torque level only", level)
        kind = KIND.string(table)
        normal = table.vector("normal", 3, np.array([0.0, 0.0, 1.0]))
        norm = float(np.linalg.norm(normal))
        if not norm > 0.0:
            raise table.error("normal", "a non-zero vector", list(normal))
        f_min = F_MIN.number(table)
        f_max = table.number("f_max") if table.has("f_max") else None
        if f_max is not None and not f_max > f_min:
            raise table.error("f_max", f"a number > f_min = {f_min:g}", f_max)
        size = None
        if kind == SURFACE:
            raw = table.vector("size", 2)
            if not np.all(raw > 0.0):
                raise table.error("size", "a list of 2 numbers > 0", list(raw))
            size = (float(raw[0]), float(raw[1]))
        elif table.has("size"):
            raise table.error("size", 'no size for kind = "point"', table.get("size"))
        kp = CONTACT_KP.number(table)
        kd = CONTACT_KD.number(table, 2.0 * math.sqrt(kp))
        return cls(
            name=NAME.string(table),
            gains=Gains(kp=kp, kd=kd),
            frame=frame_name(table, "frame", model),
            kind=kind,
            friction=FRICTION.number(table),
            normal=tuple(float(x) for x in normal / norm),
            f_min=f_min,
            f_max=f_max,
            size=size,
        )
