"""The free flyer's Lie group: SE(3) integration and difference on ``[p; quaternion]``.

A free-flyer configuration is ``[x, y, z, qx, qy, qz, qw]`` (m, unit quaternion, the
order of Pinocchio's q) and its velocity a twist ``[v; w]`` in the BODY frame (LOCAL, m/s
and rad/s). As Pinocchio's ``integrate`` and ``difference`` (Lie group SE(3)):

* :func:`se3_integrate` is ``M exp6(nu)``: a constant twist moves the body along a screw;
* :func:`se3_difference` is ``log6(M0^-1 M1)``, so ``integrate(q0, difference(q0, q1)) =
  q1`` (the rotation angle of the logarithm lies in [0, pi]).

Symbolic (CasADi SX), written on quaternions so that no branch of a rotation-matrix
logarithm is needed. The coefficients of the exponential and of its inverse Jacobian are
0/0 at zero angle: below :data:`SMALL_ANGLE` their Taylor series are used (an
``if_else``: the generated C has no division by zero on either branch's result).
"""

from __future__ import annotations

import casadi as ca

from analyzer.model.spatial import cross, quaternion_matrix

SMALL_ANGLE = 1e-3
"""Rotation angle (rad) below which the series replace the closed forms.

The series are kept to the theta^4 term: their error is below 1e-19 there, and above it
the closed forms lose at most ~1e-10 relative to cancellation, on a term of order
theta^2 (so ~1e-16 absolute).
"""


def _small(theta2: ca.SX, series: ca.SX, exact: ca.SX) -> ca.SX:
    """``series`` when ``theta2`` (rad^2) is below ``SMALL_ANGLE^2``, else ``exact``."""
    return ca.if_else(theta2 < SMALL_ANGLE**2, series, exact)


def quaternion_product(a: ca.SX, b: ca.SX) -> ca.SX:
    """Hamilton product ``a b`` of quaternions ``(x, y, z, w)``."""
    va, wa, vb, wb = a[:3], a[3], b[:3], b[3]
    return ca.vertcat(wa * vb + wb * va + cross(va, vb), wa * wb - ca.dot(va, vb))


def se3_integrate(q: ca.SX, nu: ca.SX) -> ca.SX:
    """``q ⊕ nu``: the free-flyer configuration ``q`` (7,) moved by the LOCAL twist ``nu`` (6,).

    The position is ``p + R V(w) v`` and the quaternion ``quat ⊗ exp(w)``, with the sign
    Pinocchio picks (the result's dot product with ``quat`` non-negative), normalised to
    unit norm (Pinocchio normalises to first order; the two agree to rounding for a unit
    ``quat``).

    Args:
        q: ``[x, y, z, qx, qy, qz, qw]`` (m, quaternion).
        nu: ``[v; w]`` displacement twist in the body frame (m, rad), i.e. velocity x dt.
    """
    quat, v, w = q[3:7], nu[:3], nu[3:]
    theta2 = ca.dot(w, w)
    theta = ca.sqrt(theta2)
    # sin(theta/2)/theta, (1 - cos theta)/theta^2 = 2 (sin(theta/2)/theta)^2, (theta - sin)/theta^3
    half = _small(theta2, 0.5 - theta2 / 48 + theta2**2 / 3840, ca.sin(theta / 2) / theta)
    c1 = 2 * half**2
    c2 = _small(theta2, 1 / 6 - theta2 / 120 + theta2**2 / 5040, (theta - ca.sin(theta)) / theta**3)
    wxv = cross(w, v)
    step = v + c1 * wxv + c2 * cross(w, wxv)  # V(w) v, m
    rotated = quaternion_product(quat, ca.vertcat(half * w, ca.cos(theta / 2)))
    rotated = ca.if_else(ca.dot(rotated, quat) < 0, -rotated, rotated)
    position = q[:3] + ca.mtimes(quaternion_matrix(quat), step)
    return ca.vertcat(position, rotated / ca.norm_2(rotated))


def se3_difference(q0: ca.SX, q1: ca.SX) -> ca.SX:
    """``q1 ⊖ q0``: the LOCAL twist (6,) ``log6(M0^-1 M1)`` between two configurations (7,).

    The relative quaternion ``conj(quat0) ⊗ quat1`` is taken on its non-negative scalar
    side, so the angle ``theta = 2 atan2(|u|, w)`` lies in [0, pi] (as Pinocchio's log3);
    the translation goes through ``V(w)^-1 = I - [w]/2 + c [w]^2`` with ``c = (1 -
    (theta/2) cot(theta/2)) / theta^2``.
    """
    conj0 = ca.vertcat(-q0[3:6], q0[6])
    rel = quaternion_product(conj0, q1[3:7])
    rel = ca.if_else(rel[3] < 0, -rel, rel)
    u, c = rel[:3], rel[3]
    s2 = ca.dot(u, u)
    s = ca.sqrt(s2)
    x2 = s2 / c**2  # tan^2(theta/2): the series of atan(x)/x below SMALL_ANGLE
    ratio = _small(x2, 2 / c * (1 - x2 / 3 + x2**2 / 5), 2 * ca.atan2(s, c) / s)  # theta / |u|
    w = ratio * u  # rad
    theta2 = ca.dot(w, w)
    coef = _small(
        theta2,
        1 / 12 + theta2 / 720 + theta2**2 / 30240,
        (1 - ca.sqrt(theta2) / 2 * c / s) / theta2,
    )
    t = ca.mtimes(quaternion_matrix(q0[3:7]).T, q1[:3] - q0[:3])  # m, in frame 0
    wxt = cross(w, t)
    return ca.vertcat(t - wxt / 2 + coef * cross(w, wxt), w)
