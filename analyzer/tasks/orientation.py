"""Rotation helpers on CasADi expressions: URDF roll-pitch-yaw and the orientation error.

All functions accept ``casadi.SX`` (or numbers via ``casadi.DM``) and return SX/DM; the
roll-pitch-yaw matrix itself is :func:`analyzer.model.spatial.rpy_matrix` (one formula for
numbers and symbols).
Angles are in rad; rotation matrices map frame coordinates to world coordinates.
"""

from __future__ import annotations

import casadi as ca


def matrix_rpy(R: ca.SX) -> ca.SX:
    """Roll-pitch-yaw of a rotation matrix, the inverse of ``rpy_matrix`` (model.spatial).

    Decision (gimbal lock): the yaw is ``atan2(R21, R11)``; roll and pitch are read from
    ``Rz(y)ᵀ R = Ry(p) Rx(r)``, which stays exact at pitch = ±π/2 (where the textbook
    ``roll = atan2(R32, R33)`` becomes atan2(0, 0)), so ``rpy_matrix(matrix_rpy(R)) == R``
    for every rotation. Angles are wrapped to (-π, π] (pitch to [-π/2, π/2]).
    """
    yaw = ca.atan2(R[1, 0], R[0, 0])
    cy, sy = ca.cos(yaw), ca.sin(yaw)
    pitch = ca.atan2(-R[2, 0], cy * R[0, 0] + sy * R[1, 0])
    roll = ca.atan2(sy * R[0, 2] - cy * R[1, 2], cy * R[1, 1] - sy * R[0, 1])
    return ca.vertcat(roll, pitch, yaw)


def orientation_error(R: ca.SX, R_d: ca.SX) -> ca.SX:
    """Orientation error ``e_o = 1/2 Σ_i r_i × r_d,i`` (Siciliano et al., *Robotics*, 3.7.3).

    ``r_i`` and ``r_d,i`` are the columns of the current and desired rotations (world
    coordinates). If ``R_d Rᵀ`` is a rotation of angle θ about the unit axis k (world
    coordinates), ``e_o = sin θ k``: it vanishes at the target, and equals the rotation
    vector θ k of ``R_d Rᵀ`` to first order (error O(θ³)); it needs no axis-angle
    extraction, so it is smooth everywhere (and vanishes again at θ = π, the known blind
    spot of this error).
    """
    return 0.5 * sum((ca.cross(R[:, i], R_d[:, i]) for i in range(3)), ca.SX.zeros(3, 1))
