"""Rigid-body and spatial-vector algebra, numeric (numpy) and symbolic (CasADi SX).

Conventions (the same as Pinocchio's, so results compare one to one):

* A placement ``aMb`` is a pair ``(R, p)``: the rotation (3x3) and the position (3,) of
  frame ``b`` expressed in frame ``a``; a point ``x_b`` maps to ``x_a = R x_b + p``.
* A motion (twist, acceleration) is a 6-vector ``[v; w]``: linear part first (m/s), then
  angular (rad/s), both expressed in the frame it belongs to, ``v`` at that frame's origin.
* A force (wrench) is a 6-vector ``[f; n]``: force (N), then moment (N m) about the origin.
* A spatial inertia is the 6x6 matrix mapping a motion to the momentum (Featherstone,
  "Rigid Body Dynamics Algorithms", 2008, eq. (2.63) in the linear-first ordering).

The symbolic helpers take ``casadi.SX`` (or numbers) and are written entry-wise so that
structural zeros of constant axes and placements simplify away; this keeps the 7-DoF
expressions small.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

Placement = tuple[ca.SX, ca.SX]
"""A symbolic placement ``(R 3x3, p 3x1)``."""


def skew(v: ca.SX | ca.DM | np.ndarray) -> ca.SX | ca.DM:
    """The 3x3 matrix ``[v]x`` with ``[v]x w = v x w`` (SX for SX input, else DM)."""
    return ca.vertcat(
        ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0)
    )


def rpy_matrix(rpy: Any) -> Any:
    """URDF roll-pitch-yaw to a rotation matrix: ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (fixed
    axes x, then y, then z: the URDF ``origin rpy`` and Pinocchio's ``rpyToMatrix``).

    One formula for numbers and symbols: a numpy (3,) array (URDF parsing) gives a (3, 3)
    numpy array; CasADi SX/MX/DM (task targets) give the same type.

    Args:
        rpy: roll, pitch, yaw in rad.
    """
    symbolic = isinstance(rpy, ca.SX | ca.MX | ca.DM)
    cos, sin = (ca.cos, ca.sin) if symbolic else (np.cos, np.sin)
    r, p, y = rpy[0], rpy[1], rpy[2]
    cr, sr, cp, sp, cy, sy = cos(r), sin(r), cos(p), sin(p), cos(y), sin(y)
    rows = (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )
    if symbolic:
        return ca.vertcat(*(ca.horzcat(*row) for row in rows))
    return np.array(rows, dtype=float)


def homogeneous(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The 4x4 homogeneous matrix of the placement ``(R, p)`` (numeric)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def spatial_inertia(mass: float, com: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """The 6x6 spatial inertia of a body about the origin of the frame it is expressed in.

    Args:
        mass: mass in kg.
        com: (3,) centre of mass in m.
        inertia: (3, 3) rotational inertia about the centre of mass in kg m^2.

    Returns:
        (6, 6) matrix ``[[m 1, -m [c]x], [m [c]x, I_c - m [c]x [c]x]]`` (Featherstone
        2008 eq. (2.63), linear-first ordering).
    """
    C = np.array(skew(np.asarray(com, dtype=float)))
    top = np.hstack([mass * np.eye(3), -mass * C])
    bottom = np.hstack([mass * C, inertia - mass * C @ C])
    return np.vstack([top, bottom])


def inertia_in_parent(inertia: np.ndarray, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """A numeric spatial inertia of frame ``b`` expressed in frame ``a`` (``aMb = (R, p)``).

    ``I_a = X I_b X^T`` with ``X`` the force transform of ``aMb``.
    """
    X = np.array(force_transform((ca.DM(R), ca.DM(p))))
    return X @ inertia @ X.T


# ---------------------------------------------------------------------------------------
# Symbolic helpers (casadi.SX in, casadi.SX out).
# ---------------------------------------------------------------------------------------


def constant(a: np.ndarray) -> ca.SX:
    """A numeric array as an SX constant whose zero entries are structural zeros."""
    return ca.SX(ca.sparsify(ca.DM(np.asarray(a, dtype=float))))


def axis_rotation(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rotation by ``angle`` (rad) about the unit ``axis`` (Rodrigues' formula).

    Written as ``a a^T + cos(angle) (I - a a^T) + sin(angle) [a]x`` so that an axis
    aligned with a coordinate axis gives exactly the elementary rotation (ones and
    structural zeros stay exact).
    """
    a = np.asarray(axis, dtype=float)
    P = np.outer(a, a)
    return constant(P) + ca.cos(angle) * constant(np.eye(3) - P) + ca.sin(angle) * constant(skew(a))


def compose(a: Placement, b: Placement) -> Placement:
    """``aMc = aMb bMc`` for ``a = aMb`` and ``b = bMc``."""
    Ra, pa = a
    Rb, pb = b
    return ca.mtimes(Ra, Rb), pa + ca.mtimes(Ra, pb)


def pose_matrix(M: Placement) -> ca.SX:
    """The 4x4 homogeneous matrix of a symbolic placement."""
    R, p = M
    return ca.vertcat(ca.horzcat(R, p), ca.SX([[0.0, 0.0, 0.0, 1.0]]))


def cross(a: ca.SX, b: ca.SX) -> ca.SX:
    """3-vector cross product written entry-wise (keeps structural zeros)."""
    return ca.vertcat(
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def act_inv_motion(M: Placement, m: ca.SX) -> ca.SX:
    """Motion ``m`` of frame ``a`` expressed in frame ``b`` (``M = aMb``)."""
    R, p = M
    v, w = m[:3], m[3:]
    return ca.vertcat(ca.mtimes(R.T, v - cross(p, w)), ca.mtimes(R.T, w))


def act_force(M: Placement, f: ca.SX) -> ca.SX:
    """Force ``f`` of frame ``b`` expressed in frame ``a`` (``M = aMb``)."""
    R, p = M
    lin = ca.mtimes(R, f[:3])
    return ca.vertcat(lin, ca.mtimes(R, f[3:]) + cross(p, lin))


def cross_motion(v: ca.SX, m: ca.SX) -> ca.SX:
    """Spatial motion cross product ``v x m`` (Featherstone 2008 eq. (2.31))."""
    return ca.vertcat(cross(v[3:], m[:3]) + cross(v[:3], m[3:]), cross(v[3:], m[3:]))


def cross_force(v: ca.SX, f: ca.SX) -> ca.SX:
    """Spatial force cross product ``v x* f`` (Featherstone 2008 eq. (2.32))."""
    return ca.vertcat(cross(v[3:], f[:3]), cross(v[3:], f[3:]) + cross(v[:3], f[:3]))


def force_transform(M: Placement) -> ca.SX:
    """The 6x6 matrix ``[[R, 0], [[p]x R, R]]`` mapping a force of frame ``b`` to frame ``a``.

    ``M = aMb = (R, p)``, SX or DM. A spatial inertia moves as ``I_a = X I_b X^T``.
    """
    R, p = M
    zero = ca.DM(3, 3)
    return ca.vertcat(ca.horzcat(R, zero), ca.horzcat(ca.mtimes(skew(p), R), R))


def quaternion_matrix(quat: ca.SX) -> ca.SX:
    """Rotation matrix of a quaternion ``(x, y, z, w)`` (Pinocchio's order in q).

    Written entry-wise as Eigen's ``Quaternion::toRotationMatrix`` (what Pinocchio's free
    flyer uses), so a quaternion off the unit sphere gives the same matrix as there.
    """
    x, y, z, w = quat[0], quat[1], quat[2], quat[3]
    tx, ty, tz = 2 * x, 2 * y, 2 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    return ca.vertcat(
        ca.horzcat(1 - (tyy + tzz), txy - twz, txz + twy),
        ca.horzcat(txy + twz, 1 - (txx + tzz), tyz - twx),
        ca.horzcat(txz - twy, tyz + twx, 1 - (txx + tyy)),
    )


def mass_and_com(inertia: np.ndarray) -> tuple[float, np.ndarray]:
    """Mass (kg) and centre of mass (3,) in m of a numeric spatial inertia.

    The inverse of :func:`spatial_inertia`'s first column block: ``m = I[0, 0]`` and
    ``m [c]x = I[3:, :3]``; a massless body has its centre of mass at the origin.
    """
    mass = float(inertia[0, 0])
    if mass == 0.0:
        return 0.0, np.zeros(3)
    C = inertia[3:, :3] / mass
    return mass, np.array([C[2, 1], C[0, 2], C[1, 0]])
