"""``obstacle_distance``: keep a point or a segment of the robot away from an obstacle.

Kim 2019 eq. (23)–(24). Robot primitive: a point (``frame``, with an optional ``offset``
[x, y, z] in m in that frame) or a segment between the origins of ``frame`` and
``frame_end``. Obstacle: a sphere (``center`` [x, y, z] m, ``radius`` m) or a capsule
(``center``, ``center_end``, ``radius``). Other keys: ``d_ref`` (threshold, m, default
0.15), ``buffer`` (α_c, m, default 0.05; both Kim 2019 Sec. V-B), the gains, and
``activation`` (only ``distance``; its d_ref/buffer default to this task's).

d = distance from the robot primitive to the obstacle surface (m): the distance between
the closest points of the two primitives minus the radius. One row
``A = u_cᵀ J_p`` (eq. (23)), with ``p`` the closest robot point, ``J_p`` the translational
Jacobian of the material point at that place (``(1 - s) J_a + s J_b`` on a segment at
parameter s) and ``u_c`` the unit vector from the obstacle's closest point to ``p``.
Lower bound only (upper = +inf):

* acceleration/torque (eq. (24)): ``k_p ((d_ref + α_c) - d) - k_d ḋ - u_cᵀ J̇_p q̇`` with
  ``ḋ = A q̇``; decision: like the paper, the term ``u̇_cᵀ ṗ`` of ``d̈`` (the rotation of
  the direction, and the sliding of the closest point) is neglected.
* velocity: ``λ ((d_ref + α_c) - d)``.

Differentiability: the closest-point parameters are clamped to [0, 1], so d is
continuously differentiable almost everywhere; A is the exact gradient of d (the
derivative through the minimising parameters vanishes where they are interior, and they
are constant where clamped). d is not differentiable where the closest points are not
unique (parallel segments: an arbitrary closest pair is chosen, continuous in q; a point
on the capsule axis) or coincide (penetration of the axis, u_c is then 0).
value = [d], target = [d_ref + α_c], error = target - value, signal = d.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from analyzer.case_table import CaseTable
from analyzer.tasks.base import (
    FrameKinematics,
    Task,
    TaskExpressions,
    common_fields,
    frame_name,
    tracking_law,
)
from analyzer.tasks.keys import TaskKey, frame_key
from analyzer.tasks.state_activation import parse_activation

DEFAULT_D_REF = 0.15  # m, Kim 2019 Sec. V-B
DEFAULT_BUFFER = 0.05  # m, Kim 2019 Sec. V-B

FRAME = frame_key(meaning="robot point (its origin), or the segment's first end")
FRAME_END = frame_key(
    "frame_end",
    meaning="second end of a robot segment",
    default=None,
    default_doc="none (a point)",
)
OFFSET = TaskKey(
    "offset",
    "list of 3 numbers",
    default=None,
    default_doc="[0, 0, 0]",
    unit="m",
    meaning="point in the frame (not with frame_end)",
)
CENTER = TaskKey("center", "list of 3 numbers", unit="m", meaning="sphere centre, or capsule end")
CENTER_END = TaskKey(
    "center_end",
    "list of 3 numbers",
    default=None,
    default_doc="none (a sphere)",
    unit="m",
    meaning="second end of a capsule axis",
)
RADIUS = TaskKey("radius", "number >= 0", unit="m", check="nonnegative", meaning="obstacle radius")
D_REF = TaskKey(
    "d_ref",
    "number >= 0",
    DEFAULT_D_REF,
    unit="m",
    check="nonnegative",
    meaning="distance threshold d_ref (Kim 2019 eq. (24))",
)
BUFFER = TaskKey(
    "buffer",
    "number > 0",
    DEFAULT_BUFFER,
    unit="m",
    check="positive",
    meaning="α_c: the lower bound pushes d towards d_ref + α_c",
)
_TINY = 1e-12


def _clamp01(x: ca.SX) -> ca.SX:
    return ca.fmin(ca.fmax(x, 0.0), 1.0)


def _project(point: ca.SX, a: ca.SX, b: ca.SX) -> ca.SX:
    """Parameter in [0, 1] of the point of segment a-b closest to ``point``."""
    d = b - a
    return _clamp01(ca.dot(point - a, d) / ca.fmax(ca.dot(d, d), _TINY))


def closest_parameters(
    a0: ca.SX, a1: ca.SX | None, b0: ca.SX, b1: ca.SX | None
) -> tuple[ca.SX | float, ca.SX | float]:
    """Parameters (s, t) of the closest points ``a0 + s (a1 - a0)`` and ``b0 + t (b1 - b0)``.

    A ``None`` end makes that primitive a point (parameter 0). For two segments: the
    unconstrained minimiser s0 (0 when parallel), clamped, then ``t`` = projection of the
    point at s0 onto segment b, then ``s`` = projection of the point at t onto segment a;
    for the convex problem this reaches the global minimum (the minimiser's coordinate
    optimality, as in Ericson, *Real-Time Collision Detection*, 5.1.9).
    """
    if a1 is None and b1 is None:
        return 0.0, 0.0
    if a1 is None:
        return 0.0, _project(a0, b0, b1)
    if b1 is None:
        return _project(b0, a0, a1), 0.0
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    aa, e, b = ca.dot(d1, d1), ca.dot(d2, d2), ca.dot(d1, d2)
    c, f = ca.dot(d1, r), ca.dot(d2, r)
    denom = aa * e - b * b  # >= 0, 0 when parallel
    parallel = denom <= 1e-12 * aa * e
    s0 = ca.if_else(parallel, 0.0, _clamp01((b * f - c * e) / ca.fmax(denom, _TINY)))
    t = _project(a0 + s0 * d1, b0, b1)
    return _project(b0 + t * d2, a0, a1), t


@dataclass(frozen=True)
class _Point:
    """A robot point: position (3,), translational Jacobian (3, nq), drift (3,) or None."""

    position: ca.SX
    jacobian: ca.SX
    drift: ca.SX | None


def _frame_point(kin: FrameKinematics, offset: tuple[float, ...], dq: ca.SX) -> _Point:
    """The material point ``o + R offset`` of a frame (offset in the frame, m).

    v = v_o + ω × r and, classical, a = a_o + ω̇ × r + ω × (ω × r) with r = R offset.
    """
    r = kin.rotation @ ca.DM(np.asarray(offset, dtype=float))
    J_v, J_w = kin.jacobian[:3, :], kin.jacobian[3:, :]
    jacobian = J_v - ca.skew(r) @ J_w
    drift = None
    if kin.drift is not None:
        w = J_w @ dq
        drift = kin.drift[:3] + ca.cross(kin.drift[3:], r) + ca.cross(w, ca.cross(w, r))
    return _Point(kin.position + r, jacobian, drift)


def _blend(a: _Point, b: _Point, s: ca.SX) -> _Point:
    """The material point at parameter s of the segment a-b: every term interpolates."""
    drift = None if a.drift is None else (1 - s) * a.drift + s * b.drift
    return _Point(
        (1 - s) * a.position + s * b.position, (1 - s) * a.jacobian + s * b.jacobian, drift
    )


@dataclass(frozen=True, kw_only=True)
class ObstacleDistance(Task):
    """Distance of a robot point/segment to a sphere/capsule, kept >= d_ref + buffer."""

    frame: str
    frame_end: str | None = None
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    center: tuple[float, float, float]
    center_end: tuple[float, float, float] | None = None
    radius: float
    d_ref: float = DEFAULT_D_REF
    buffer: float = DEFAULT_BUFFER

    keys = (FRAME, FRAME_END, OFFSET, CENTER, CENTER_END, RADIUS, D_REF, BUFFER)
    activation_kinds = frozenset({"distance"})
    equality = False

    @property
    def dim(self) -> int:
        """1 (the distance)."""
        return 1

    def expressions(self, model: Any, q: ca.SX, dq: ca.SX, p: ca.SX, level: str) -> TaskExpressions:
        """One row ``u_cᵀ J_p u >= law((d_ref + α_c) - d)``."""
        start = _frame_point(FrameKinematics.of(model, self.frame, q, dq, level), self.offset, dq)
        end = None
        if self.frame_end is not None:
            kin = FrameKinematics.of(model, self.frame_end, q, dq, level)
            end = _frame_point(kin, (0.0, 0.0, 0.0), dq)
        c0 = ca.DM(self.center)
        c1 = None if self.center_end is None else ca.DM(self.center_end)
        s, t = closest_parameters(start.position, None if end is None else end.position, c0, c1)
        point = start if end is None else _blend(start, end, s)
        obstacle = c0 if c1 is None else c0 + t * (c1 - c0)
        diff = point.position - obstacle
        dist = ca.norm_2(diff)
        u = diff / ca.fmax(dist, _TINY)
        d = dist - self.radius
        A = u.T @ point.jacobian  # Kim 2019 eq. (23)
        drift = None if point.drift is None else ca.dot(u, point.drift)
        goal = self.d_ref + self.buffer
        lower = tracking_law(level, self.gains, goal - d, 0.0, 0.0, A @ dq, drift)  # eq. (24)
        return TaskExpressions(A, lower, ca.SX(ca.inf), d, ca.SX(goal), goal - d, signal=d)

    def obstacle_geometry(self) -> dict[str, Any]:
        """The obstacle for drawing: name, kind (sphere | capsule), center(s), radius (m)."""
        geometry: dict[str, Any] = {
            "name": self.name,
            "kind": "sphere" if self.center_end is None else "capsule",
            "center": list(self.center),
            "radius": self.radius,
        }
        if self.center_end is not None:
            geometry["center_end"] = list(self.center_end)
        return geometry

    @classmethod
    def from_table(cls, table: CaseTable, model: Any, level: str) -> ObstacleDistance:
        """Parse an ``obstacle_distance`` table."""
        has_end = table.has(FRAME_END.name)
        frame_end = frame_name(table, FRAME_END.name, model) if has_end else None
        if frame_end is not None and table.has(OFFSET.name):
            raise table.error(
                OFFSET.name, "no offset on a segment (frame and frame_end)", table.get(OFFSET.name)
            )
        center = _xyz(table, CENTER.name)
        center_end = _xyz(table, CENTER_END.name) if table.has(CENTER_END.name) else None
        if center_end is not None and np.allclose(center, center_end):
            raise table.error(
                CENTER_END.name, "a point different from center (a capsule axis)", list(center_end)
            )
        d_ref = D_REF.number(table)
        buffer = BUFFER.number(table)
        offset = _xyz(table, OFFSET.name) if table.has(OFFSET.name) else (0.0, 0.0, 0.0)
        return cls(
            **common_fields(table, level),
            frame=frame_name(table, FRAME.name, model),
            frame_end=frame_end,
            offset=offset,
            center=center,
            center_end=center_end,
            radius=RADIUS.number(table),
            d_ref=d_ref,
            buffer=buffer,
            activation=parse_activation(
                table, cls.activation_kinds, {"d_ref": d_ref, "buffer": buffer}
            ),
        )


def _xyz(table: CaseTable, key: str) -> tuple[float, float, float]:
    x, y, z = table.vector(key, 3)
    return float(x), float(y), float(z)
