"""The command applied at a failed step (``on_failure`` of a case).

A step fails when the controller finds no command (a solver failure, a QP error, a
non-finite input or output). The failure is flagged in the log and counted in the metrics;
the command applied instead is one of:

``"brake"`` (default)
    A command that cannot drive the robot, whatever the state:

    * velocity level: ``q̇ = 0`` (the joints stop);
    * acceleration and torque levels: zero task acceleration with joint damping,
      ``q̈ = −k_b q̇`` with ``k_b`` = :data:`BRAKE_RATE`, i.e. ``τ = h(q, q̇) − k_b M(q) q̇``
      at the torque level (a damping matrix ``D = k_b M`` scaled by the inertia, so every
      joint's speed decays at the same rate whatever the load it carries).

    Why it is bounded: with ``q̈ = −k_b q̇`` and the semi-implicit Euler integrator,
    ``q̇_{k+1} = (1 − k_b dt) q̇_k`` shrinks at every failed step (``0 < k_b dt < 1`` for
    any dt below 0.1 s) and ``q`` moves at most ``|q̇| / k_b`` further, in the direction
    it was moving. Holding the last torque instead keeps accelerating the arm while the
    state moves away from where that torque was computed: measured on a torque-level
    joint-limit insertion whose QPs failed, it drove the joint 3.8 rad past its limit.
    On a floating base the brake acts on all nv velocity coordinates (the base twist
    too: ``u`` has the shape of ``dq``).
``"hold"``
    The last good command is held (the behaviour before ``"brake"``): continuous in the
    command, but at the acceleration and torque levels it can drive the robot (see above).
``"stop"``
    The run ends at the failed step (the step is recorded with the ``"brake"`` command).

Torque level with contact tasks (:func:`contact_fallback`; the plant follows v̇, not τ):
``"brake"`` applies ``v̇ = −k_b v`` on all nv coordinates and logs
``τ = (M v̇ + h)_actuated``, the actuated rows, i.e. the braking torque the joints would
need with zero contact forces; the step has no solved forces (logged as null, and so is
its dynamics residual: :mod:`analyzer.simulation.contact_columns`). ``"hold"`` holds the
last good (v̇, τ) pair (before any good step v̇ = 0, τ = h_actuated).
"""

from __future__ import annotations

import numpy as np

BRAKE_RATE = 10.0
"""k_b of the ``"brake"`` fallback at the acceleration/torque levels, 1/s (the joint speeds
decay with a time constant of 0.1 s)."""


def fallback_command(
    policy: str,
    level: str,
    dq: np.ndarray,
    last_command: np.ndarray,
    M: np.ndarray | None,
    h: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """The controller output ``u`` and the logged command of a failed step.

    Args:
        policy: the case's ``on_failure`` (:data:`analyzer.case.FAILURE_POLICIES`).
        level: ``"velocity"``, ``"acceleration"`` or ``"torque"``.
        dq: the joint velocities of the step.
        last_command: the last good logged command (``"hold"``; τ at the torque level).
        M, h: mass matrix and bias forces of the step (torque level; None elsewhere).

    Returns:
        ``(u, command)``: u = q̇ (velocity) or q̈ (acceleration/torque), and the command
        as logged (τ = M u + h at the torque level, else u).
    """
    torque = level == "torque"
    if policy == "hold":
        command = np.array(last_command, dtype=float)
        u = np.linalg.solve(M, command - h) if torque else command
        return u, command
    u = np.zeros_like(dq) if level == "velocity" else -BRAKE_RATE * np.asarray(dq, dtype=float)
    return u, (M @ u + h if torque else u)


def contact_fallback(
    policy: str,
    dq: np.ndarray,
    last_u: np.ndarray,
    last_command: np.ndarray,
    M: np.ndarray,
    h: np.ndarray,
    actuated: int,
) -> tuple[np.ndarray, np.ndarray]:
    """``(v̇, τ)`` of a failed torque-level step with contacts (module docstring);
    ``actuated``: the number of actuated joints (the last rows of M, h)."""
    if policy == "hold":
        return np.array(last_u, dtype=float), np.array(last_command, dtype=float)
    u = -BRAKE_RATE * np.asarray(dq, dtype=float)
    return u, (M @ u + h)[len(u) - actuated :]
