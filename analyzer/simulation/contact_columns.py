"""The contact columns of a run's record: each contact's force, activity, friction
margin and position, the dynamics residual and the centre of mass of the step
(``/analyzer/contacts``).

Per step and contact (case order): ``force`` (world axes, N; a surface contact's wrench
adds the ``torque`` about the frame origin, N m), ``active`` (the controller's active
contacts, ``StepResult.contact_activation``; without it, in the step's stacks, old or
new), ``activation`` (in [0, 1]: the controller's, β or 1 − β through a contact
transition, else 1 when active, 0 when not) and the friction margin
``μ n·f − ‖f − (n·f) n‖`` (N; > 0 strictly inside the cone; NaN for an inactive contact).
A contact not in the stack carries no force (zeros).

The dynamics residual of the step is ``‖M v̇ + h − Sᵀ τ − Σ J_iᵀ f_i‖∞`` (N or N m) with
M, h and the Jacobians of the loop's task Function at the step's state, v̇ the
controller's command, τ the logged torque and f the logged forces: a whole-body number
(the QP's contact level holds these rows), not one per contact.

Each contact's ``position`` is its frame origin in the world (m) at the step's state, all
contacts, active or not: the first 3 numbers of the contact task's value (the task
columns of the step, stored before these). The ``com`` is the robot's centre of mass
(world, m) at that state, from the model's compiled ``com()`` (``Setup.com``).

A failed step (the fallback's v̇ and τ, :mod:`analyzer.simulation.fallback`) has no
solved forces: they and the residual are NaN (logged as null).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from analyzer.stack import Stack


def friction_margin(force: np.ndarray, normal: np.ndarray, friction: float) -> float:
    """``μ n·f − ‖f_t‖`` of a contact force (N; the force part of a wrench)."""
    f, n = np.asarray(force, float)[:3], np.asarray(normal, float)
    fn = float(n @ f)
    return friction * fn - float(np.linalg.norm(f - fn * n))


def dynamics_residual(
    M: np.ndarray,
    h: np.ndarray,
    dv: np.ndarray,
    tau: np.ndarray,
    contacts: Sequence[tuple[np.ndarray, np.ndarray]],
) -> float:
    """``‖M v̇ + h − Sᵀ τ − Σ J_iᵀ f_i‖∞`` with S = [0 I] (τ the last len(τ) rows) and
    ``contacts`` the (J_i, f_i) pairs."""
    r = M @ dv + h
    r[len(r) - len(tau) :] -= tau
    for J, f in contacts:
        r -= np.asarray(J, float).T @ np.asarray(f, float)
    return float(np.max(np.abs(r))) if len(r) else 0.0


def in_stacks(name: str, stacks: tuple[Stack, Stack]) -> bool:
    """Whether task ``name`` is in the old or the new stack."""
    return any(name in level for stack in stacks for level in stack)


class ContactColumns:
    """Stores each step's contact columns into a record (module docstring).

    Args:
        record: the run's :class:`~analyzer.simulation.record.RunRecord` (its contacts
            are the case's contact tasks, in case order).
    """

    def __init__(self, record: Any) -> None:
        self.record = record
        index = {n: i for i, n in enumerate(record.names)}
        # record columns of each contact task's value that hold its frame position
        self.position_cols = np.array(
            [record.dims[index[n]].start + np.arange(3) for n in record.contact_names], dtype=int
        ).reshape(-1, 3)

    def store(
        self,
        k: int,
        rows: Mapping[str, Any],
        forces: Mapping[str, np.ndarray] | None,
        stacks: tuple[Stack, Stack],
        M: np.ndarray,
        h: np.ndarray,
        dv: np.ndarray,
        tau: np.ndarray,
        com: np.ndarray | None = None,
        activation: Mapping[str, float] | None = None,
    ) -> None:
        """Row k: ``rows`` the step's ContactRows by name, ``forces`` the solved forces
        of the active contacts (None: a failed step), ``dv`` and ``tau`` the applied
        v̇ (nv) and τ (actuated joints), ``com`` the centre of mass at the step's state
        (m; None: not known, NaN), ``activation`` the controller's contact activations
        (``StepResult.contact_activation``; a contact it does not name: 1 when active, else
        0). The task columns of row k are stored already."""
        rec = self.record
        rec.contact_position[k] = rec.values[k, self.position_cols]
        rec.com[k] = np.nan if com is None else com
        applied = []
        for i, (name, d) in enumerate(zip(rec.contact_names, rec.contact_dims, strict=True)):
            active = name in activation if activation else in_stacks(name, stacks)
            rec.contact_active[k, i] = active
            given = (activation or {}).get(name)
            rec.contact_activation[k, i] = (1.0 if active else 0.0) if given is None else given
            if forces is None:
                rec.forces[k, d] = np.nan
                continue
            f = np.asarray(forces.get(name, np.zeros(d.stop - d.start)), float)
            rec.forces[k, d] = f
            if active:
                c = rows[name]
                rec.friction_margin[k, i] = friction_margin(f, c.normal, c.friction)
                applied.append((c.jacobian, f))
        rec.dynamics_residual[k] = (
            np.nan if forces is None else dynamics_residual(M, h, dv, tau, applied)
        )
