"""The initial state of a case on its robot model: ``[initial]``'s layers resolved.

The case reader (:mod:`analyzer.case`, with :func:`read_initial`) keeps the ``[initial]``
table's parts (``posture``, ``q``, ``base_position``, ``base_rpy``, ``dq``); their lengths and the
posture need the model, so :func:`initial_state` resolves them when the case is prepared
(:func:`analyzer.simulation.prepare`), before anything is written.

Rules. Fixed base: ``q`` gives the nq joint values (or
``posture = "<name>"``, a reference posture of the robot's SRDF,
:func:`analyzer.model.srdf.posture_configuration`, with ``q`` beside it overriding it).
Floating base (``base = "floating"``): q = base position (m), base quaternion
``qx qy qz qw`` (unit norm to 1e-9: an error, never normalised), then the n joints; the
table gives it in layers, each overriding the one before (a decision: an explicit number
always wins over the posture, the more specific key over the whole vector):

1. ``posture``: the SRDF posture (base pose and joints);
2. ``q``: nq numbers (the whole configuration), or n numbers (the joints alone);
3. ``base_position`` (3 numbers, m) and ``base_rpy`` (3 numbers, rad, roll-pitch-yaw
   about the fixed x, y, z axes: R = Rz(yaw) Ry(pitch) Rx(roll)).

Without a posture the layers must give every part (``q`` of nq numbers, or
``base_position`` + ``base_rpy`` + ``q`` of n joint values). ``dq`` (optional, zeros)
has nv numbers (base linear and angular velocity in the base frame, then the joint
rates).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from analyzer.errors import ModelError

QUATERNION_TOLERANCE = 1e-9
"""Largest | |quat| - 1 | of a floating base's initial quaternion (not normalised)."""


class InitialTable(NamedTuple):
    """The ``[initial]`` table as read (lengths that need the model not yet checked)."""

    q: tuple[float, ...]
    dq: tuple[float, ...] | None
    posture: str | None
    base_position: tuple[float, ...] | None
    base_rpy: tuple[float, ...] | None


def read_initial(initial: Any, base: str) -> InitialTable:
    """Read the ``[initial]`` table (a :class:`~analyzer.case_table.CaseTable`) of a case
    with ``base`` (``fixed`` | ``floating``).

    Raises:
        CaseError: an unknown key, a base pose on a fixed base, no configuration at all,
            a value that is not a vector (of 3 for the base pose; of len(q) for a fixed
            base's ``dq``, as before the floating base).
    """
    initial.check_keys({"q", "dq", "posture", "base_position", "base_rpy"})
    posture = initial.string("posture") if initial.has("posture") else None
    if base == "fixed":
        for key in ("base_position", "base_rpy"):
            if initial.has(key):
                raise initial.error(key, 'no base pose on a fixed base (base = "floating")', key)
    if posture is None and not initial.has("q"):
        raise initial.error("q", "the initial configuration (or posture = an SRDF posture)")
    q = tuple(initial.vector("q")) if initial.has("q") else ()
    plain_fixed = base == "fixed" and posture is None  # the numbers of before: checked here
    dq = initial.vector("dq", len(q) if plain_fixed else None, default=None)
    base_position, base_rpy = (
        tuple(initial.vector(key, 3)) if initial.has(key) else None
        for key in ("base_position", "base_rpy")
    )
    return InitialTable(q, None if dq is None else tuple(dq), posture, base_position, base_rpy)


def rpy_quaternion(rpy: Any) -> np.ndarray:
    """The unit quaternion ``(qx, qy, qz, qw)`` of roll-pitch-yaw angles (rad),
    R = Rz(yaw) Ry(pitch) Rx(roll) (URDF's convention, Pinocchio's ``rpyToMatrix``)."""
    r, p, y = (0.5 * float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def initial_state(case: Any, model: Any) -> tuple[np.ndarray, np.ndarray]:
    """The initial ``(q, dq)`` of ``case`` on its model (module docstring).

    Args:
        case: a parsed case.
        model: its :class:`~analyzer.model.RobotModel` (floating when ``case.floating``).

    Returns:
        q (nq numbers) and dq (nv numbers: zeros unless ``initial.dq`` gives them).

    Raises:
        CaseError: a missing part, a wrong length (naming what q holds), a quaternion not
            of unit norm, no such posture, or a ``dq`` of the wrong length.
    """
    from analyzer.model.srdf import posture_configuration

    joints = tuple(model.joint_names)
    n, nq, nv = len(joints), model.nq, int(getattr(model, "nv", model.nq))
    given = np.array(case.initial_q, dtype=float)
    if case.floating:
        whole = f"{nq} numbers (base pose x y z qx qy qz qw, then joints {list(joints)})"
        expected = f"{whole} or base_position + base_rpy + {n} joint values"
    else:
        expected = f"{nq} numbers (joints {joints})"
    q: np.ndarray | None = None
    if case.initial_posture is not None:
        try:
            q = posture_configuration(
                case.robot, case.initial_posture, joints, floating=case.floating
            )
        except ModelError as exc:
            raise case.error(
                "initial.posture", f"a posture of the robot's SRDF ({exc})", case.initial_posture
            ) from None
        _check_quaternion(case, "initial.posture", q)
    parts = {"position": q is not None, "orientation": q is not None, "joints": q is not None}
    if q is None:
        q = np.zeros(nq)
        if case.floating:
            q[6] = 1.0
    offset = nq - n
    if given.size == nq:
        _check_quaternion(case, "initial.q", given)
        q = given.copy()
        parts = dict.fromkeys(parts, True)
    elif case.floating and given.size == n:
        q[offset:] = given
        parts["joints"] = True
    elif given.size or case.initial_posture is None:
        raise case.error("initial.q", expected, list(case.initial_q))
    if case.initial_base_position is not None:
        q[:3] = case.initial_base_position
        parts["position"] = True
    if case.initial_base_rpy is not None:
        q[3:7] = rpy_quaternion(case.initial_base_rpy)
        parts["orientation"] = True
    if not case.floating:
        parts["position"] = parts["orientation"] = True
    missing = [k for k, done in parts.items() if not done]
    if missing:
        key = {"position": "base_position", "orientation": "base_rpy", "joints": "q"}[missing[0]]
        raise case.error(f"initial.{key}", f"{expected} (the {missing[0]} part is missing)")
    dq = np.zeros(nv)
    if case.initial_dq is not None:
        if len(case.initial_dq) != nv:
            what = "base linear and angular velocity in the base frame, then joint rates"
            described = f"{nv} numbers ({what})" if case.floating else f"{nv} numbers"
            raise case.error("initial.dq", described, list(case.initial_dq))
        dq = np.array(case.initial_dq, dtype=float)
    return q, dq


def _check_quaternion(case: Any, key: str, q: np.ndarray) -> None:
    """A CaseError unless the base quaternion q[3:7] of a floating case has unit norm."""
    if not case.floating:
        return
    norm = float(np.linalg.norm(q[3:7]))
    if not abs(norm - 1.0) <= QUATERNION_TOLERANCE:
        raise case.error(
            key,
            f"a base quaternion qx qy qz qw (q[3:7]) of unit norm (to {QUATERNION_TOLERANCE:g}; "
            f"its norm is {norm:.12g}, not normalised silently)",
            [float(x) for x in q[3:7]],
        )
