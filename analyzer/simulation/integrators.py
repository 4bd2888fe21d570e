"""Integrators of the closed loop: one control period with the command held (zero-order hold).

Fixed base: vector-space updates (``q + dq dt``). Floating base (``setup.integrate``, the
model's compiled ``integrate()``): the configuration moves on the Lie group, ``q ⊕ v dt``
(SE(3) exponential of the base's LOCAL twist, joints added), the velocity in the tangent
space: velocity level ``q ← q ⊕ u dt``; acceleration level, semi-implicit Euler
``v ← v + v̇ dt, q ← q ⊕ v dt`` (``euler``: ``q ← q ⊕ v dt`` with the old v). ``rk4`` is
refused on a floating base (:func:`analyzer.simulation.setup.check_floating_level`).

Torque level with contact tasks (fixed or floating base; ``setup.contacts``): the plant
follows the controller's v̇ (``u``, nv numbers) as at the acceleration level, NOT a
forward dynamics of the logged τ. A decision: the QP's (v̇, τ, f) satisfies the whole
dynamics ``M v̇ + h = Sᵀ τ + Σ J_iᵀ f_i`` (its contact level, to the solver's accuracy:
the run logs the residual, ``/analyzer/contacts``), so integrating v̇ is integrating
that dynamics with the contacts perfectly rigid (the feet accelerate as the contact rows
ask, no compliance, no impact, no slip unless the QP's forces leave the friction cone,
which its rows forbid). ``rk4`` is refused with contacts
(:func:`analyzer.simulation.setup.prepare`). Without contact tasks a fixed-base torque
run integrates the forward dynamics ``v̇ = M⁻¹ (τ − h)`` of the logged τ.

The fixed-base update is written once (:func:`next_state`, :func:`forward_dynamics`) for
numpy arrays and CasADi symbols: :class:`FixedBasePlant` is that update as the compiled
HQP step evaluates it inside its own Function (``bind(task_model, plant=)``, issue 24),
which the loop then uses instead of :func:`integrate` (equal to rounding: CasADi's
``solve`` and product are not numpy's LAPACK/BLAS calls). :func:`fused_plant` says
where no plant is fused (floating base, contacts, ``rk4`` at the torque level).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np


def integrate(setup: Any, q, dq, u, cmd, dt, dynamics=None):
    """Advance the state one period (zero-order hold of the command).

    ``dynamics``: M(q) and h(q, dq) at this state when the caller has them (the task
    Function evaluates the same expressions), else ``setup.dynamics`` evaluates them.
    """
    case = setup.case
    group = getattr(setup, "integrate", None)
    if group is not None:
        return integrate_floating(group, case, q, dq, u, dt)
    velocity = case.level == "velocity"
    if velocity:
        u = np.array(u, dtype=float)  # the new dq, not a view of the command
    rigid = case.level == "torque" and bool(getattr(setup, "contacts", ()))
    if case.level == "torque" and case.integrator == "rk4" and not rigid:
        return rk4_torque(setup, q, dq, cmd, dt)
    if case.level == "torque" and not rigid:
        M, h = setup.dynamics(q, dq) if dynamics is None else dynamics
        u = forward_dynamics(M, h, cmd)  # with the symbolic M, h
    return next_state(case.integrator, velocity, q, dq, u, dt)


def next_state(integrator: str, velocity: bool, q, dq, u, dt: float):
    """``(q⁺, dq⁺)`` of a fixed base after one period of ``u`` held (dq at the velocity
    level, v̇ otherwise), on numpy arrays or CasADi symbols alike: the same operations in
    the same order (the compiled step's fused update, :class:`FixedBasePlant`)."""
    if velocity:
        return q + dt * u, u
    if integrator == "euler":
        return q + dt * dq, dq + dt * u
    if integrator == "rk4":  # exact for a constant acceleration
        return q + dt * dq + 0.5 * dt * dt * u, dq + dt * u
    dq_next = dq + dt * u  # semi-implicit (symplectic) Euler
    return q + dt * dq_next, dq_next


def forward_dynamics(M, h, tau):
    """``v̇ = M⁻¹ (τ − h)``: numpy's LU solve on arrays, CasADi's ``solve`` on symbols."""
    if isinstance(M, ca.MX | ca.SX):
        return ca.solve(M, tau - h)
    return np.linalg.solve(M, tau - h)


@dataclass(frozen=True)
class FixedBasePlant:
    """The loop's update of a fixed base (:func:`integrate`) as a function of symbols,
    which a compiled step evaluates inside its own Function (``bind(..., plant=)``):
    ``plant(q, dq, u, command, M, h) -> (q⁺, dq⁺)``; at the torque level the plant
    follows ``v̇ = M⁻¹ (τ − h)`` of the command τ, as :func:`integrate` does.

    Attributes:
        level: ``"velocity"``, ``"acceleration"`` or ``"torque"``.
        integrator: the case's integrator (``rk4`` only below the torque level).
        dt: the control period, s.
    """

    level: str
    integrator: str
    dt: float

    def __call__(self, q, dq, u, command, M, h):
        if self.level == "torque":
            u = forward_dynamics(M, h, command)
        return next_state(self.integrator, self.level == "velocity", q, dq, u, self.dt)


def fused_plant(case: Any, floating: bool, contacts: bool) -> FixedBasePlant | None:
    """The plant a compiled step may fuse for ``case``, or None where the loop keeps its
    numpy update: a floating base (SE(3), ``setup.integrate``), contact tasks (the plant
    follows v̇, the contact path is numpy) and ``rk4`` at the torque level (it needs M
    and h at intermediate states)."""
    if floating or contacts or (case.level == "torque" and case.integrator == "rk4"):
        return None
    return FixedBasePlant(case.level, case.integrator, case.dt)


def integrate_floating(group: Any, case: Any, q, dq, u, dt):
    """One period on a floating base (module docstring); ``group(q, v, dt) -> q ⊕ v dt``;
    at the acceleration and torque (contacts) levels ``u`` is v̇."""
    if case.level == "velocity":
        (q_next,) = group(q, u, dt)
        return q_next.copy(), u.copy()
    if case.level not in ("acceleration", "torque") or case.integrator == "rk4":  # refused
        raise ValueError(
            f"floating base: no {case.integrator} integrator at the {case.level} level"
        )
    dq_next = dq + dt * u
    (q_next,) = group(q, dq if case.integrator == "euler" else dq_next, dt)
    return q_next.copy(), dq_next


def rk4_torque(setup: Any, q, dq, tau, dt):
    def f(qq, vv):
        M, h = setup.dynamics(qq, vv)
        return vv, forward_dynamics(M, h, tau)

    k1q, k1v = f(q, dq)
    k2q, k2v = f(q + 0.5 * dt * k1q, dq + 0.5 * dt * k1v)
    k3q, k3v = f(q + 0.5 * dt * k2q, dq + 0.5 * dt * k2v)
    k4q, k4v = f(q + dt * k3q, dq + dt * k3v)
    return (
        q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q),
        dq + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v),
    )
