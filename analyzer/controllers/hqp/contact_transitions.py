"""Contact transitions of the torque-level HQP: ``abrupt``, ``force_ramp`` and ``hqp``.

A schedule event that inserts or removes a contact task (alone: the schedule runs the
other tasks' changes of the same entry as a second phase, :mod:`analyzer.schedule`) is
solved with the contact level of :mod:`.contacts`, the moved contacts' rows changed as
below. β is the event's progress after its profile (0 at the start, 1 at the end); a
contact's *activation* ``a`` is β for an inserted contact and 1 − β for a removed one.

``abrupt``: the contact's force variables and motion constraint are in the QP from the
event's first step on (insertion) or gone from it (removal): the force appears or
vanishes in one step.

``force_ramp`` (the baseline, TSID's construction: in stack-of-tasks/tsid,
``InverseDynamicsFormulationAccForce::removeRigidContact(name, transition_duration)``,
``src/formulations/inverse-dynamics-formulation-acc-force.cpp``, records the contact's
normal force at the call and interpolates the contact's maximum normal force linearly in
time from it down to (about) the minimum normal force over the duration, then deletes the
contact; ``addRigidContact`` takes no duration). Here, during a removal the contact keeps
its motion constraint and its force variables, and the upper bound of its normal force is

    n·f <= (1 − β) f_n(t_event) + β f_min,                          (TSID ramp)

f_n(t_event) the normal force solved at the step before the event (the controller keeps
the last solved forces). At the event's end the contact leaves the stack with its last
≈ f_min, a jump of ≈ f_min. TSID's ramp is linear in time: the shipped ``force_ramp``
cases set ``profile = "linear"``; with another profile the ramp follows it. Insertion is
abrupt, as in TSID; the task changes of a ``force_ramp`` case are abrupt too (the baseline
makes only the contact removal gradual; the task phase of an entry switches at its start).

``hqp`` (ours, Kim 2019's eq. (11) applied to a contact). Let x_old and x_new be the plain
cascades' solutions of the event's old and new stacks at the step (two reference cascades,
Kim's q*_{12i} / q*_{21i} of eq. (11) with nothing scaled: a contact is either in a stack
or not), and for a moved contact c let x_in be the reference that holds c (x_new for an
insertion, x_old for a removal) and x_out the one without it. The final cascade holds
old ∪ new with c's rows

    J_c v̇ = a (a_des − J̇_c v) + (1 − a) J_c v̇_out                   (motion, eq. (11))
    a f_min <= n·f_c <= a max(n·f_c,in, f_min)                        (normal force)
    friction pyramid, centre of pressure, yaw torque: as in :mod:`.contacts`.

Eq. (11) blends a task's bounds [l, u] with the other stack's value A x*: here the motion
rows are an equality (l = u = a_des − J̇ v) blended with J v̇_out, and the normal row's
bounds [f_min, f_max] with the force of x_out, which is 0. A contact's f_max is usually
+∞, which cannot be blended, so the upper bound u is replaced by the force the contact
carries in x_in, ``n·f_c,in <= f_max``: any upper bound between that force and f_max
leaves x_in optimal at a = 1 (it satisfies the bound), and this one goes to 0 with a.
The pyramid, centre-of-pressure and yaw rows are homogeneous (bounds 0 or ±∞), so eq.
(11) leaves them as they are; with n·f_c <= 0 they force the whole force (wrench) to 0,
the cone being pointed.

Endpoints (exact, the endpoint lemma of :mod:`.transitions`). At a = 1 every row of c is
the plain row except the extra bound n·f_c <= n·f_c,in, which x_in meets: each level of
the final cascade sees a subset of x_in's cascade's feasible set that contains x_in, so
x_in is optimal level by level, and unique at the damped last level. At a = 0 the normal
bounds are 0 <= n·f_c <= 0, so f_c = 0 (pointed cone) and the dynamics rows are x_out's;
the motion rows pin J_c v̇ to x_out's; x_out (with f_c = 0) meets both, and the damping
ε (‖M v̇ + h − Jᵀ f‖² + ‖f‖²) of the last level is x_out's with f_c = 0: the solution is
x_out. Between the ends the contact level is feasible whenever both references' are: the
convex combination (1 − β) x_old + β x_new meets every row (the motion and force rows of c
by construction, the others are met by both). For an event that inserts some contacts
and removes others, each moved contact uses its own a and the same references: at β = 0
the inserted ones are pinned to x_old with zero force and the removed ones are full
(bounded by their force in x_old), so the solution is x_old; β = 1 likewise gives x_new.

Cost: the two references and the final cascade, each with the contact level and every
task level: 3 (1 + levels) QPs per step of a contact transition, against 1 + levels.

Kim's eq. (17) (swap) has no contact counterpart: a contact is not ordered, it sits in
the contact level above every task (:func:`.contacts.lifted`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from analyzer.controllers.base import ContactRows, StepInput
from analyzer.stack import restrict, stack_tasks

ABRUPT, FORCE_RAMP, HQP = "abrupt", "force_ramp", "hqp"
CONTACT_TRANSITIONS = (ABRUPT, FORCE_RAMP, HQP)


@dataclass(frozen=True)
class ContactEvent:
    """The contacts a step's event inserts and removes (stack order)."""

    inserted: tuple[str, ...]
    removed: tuple[str, ...]

    def __bool__(self) -> bool:
        return bool(self.inserted or self.removed)

    def activation(self, name: str, beta: float, transition: str) -> float:
        """Contact ``name``'s activation at progress β: β (inserted) or 1 − β (removed)
        for ``hqp``; 1 − β for a removed contact under ``force_ramp`` (the fraction of
        its normal force's ramp still left) and 1 for an inserted one; 1 otherwise."""
        if transition == HQP and name in self.inserted:
            return float(beta)
        if transition in (HQP, FORCE_RAMP) and name in self.removed:
            return 1.0 - float(beta)
        return 1.0


NO_CONTACT_EVENT = ContactEvent((), ())
"""A step that moves no contact."""


def contact_event(inp: StepInput) -> ContactEvent:
    """The contacts inserted and removed by the step's event (empty outside events)."""
    if not inp.in_transition:
        return NO_CONTACT_EVENT
    old = [t for t in stack_tasks(inp.old) if t in inp.contacts]
    new = [t for t in stack_tasks(inp.new) if t in inp.contacts]
    return ContactEvent(
        tuple(t for t in new if t not in old), tuple(t for t in old if t not in new)
    )


def tasks_also_change(inp: StepInput) -> bool:
    """Whether the step's event changes tasks that are not contacts (the schedule splits
    such an entry into two phases, so only a step input built by hand has both)."""
    others = set(stack_tasks(inp.old) + stack_tasks(inp.new)) - set(inp.contacts)
    return restrict(inp.old, others) != restrict(inp.new, others)


def normal_force(rows: ContactRows, force: np.ndarray) -> float:
    """``n·f`` of a contact's force (the force part of a wrench), N."""
    return float(np.asarray(rows.normal, float) @ np.asarray(force, float)[:3])


def blended_rows(
    rows: ContactRows, a: float, acceleration_out: np.ndarray, force_in: np.ndarray
) -> ContactRows:
    """A moved contact's rows at activation ``a`` under ``hqp`` (module docstring).

    Args:
        rows: the contact's plain rows at the step.
        a: its activation in [0, 1].
        acceleration_out: v̇ of the reference without the contact (nv).
        force_in: its force (or wrench) in the reference that holds it.
    """
    a = float(a)
    accel = np.asarray(rows.jacobian, float) @ np.asarray(acceleration_out, float)
    upper = max(normal_force(rows, force_in), rows.f_min)
    return replace(
        rows,
        desired=a * np.asarray(rows.desired, float) + (1.0 - a) * accel,
        f_min=a * rows.f_min,
        f_max=a * upper,
    )


def ramped_rows(rows: ContactRows, beta: float, f_start: float) -> ContactRows:
    """A removed contact's rows at progress β under ``force_ramp`` (TSID ramp, module
    docstring): the normal force's upper bound from ``f_start`` (N) down to f_min."""
    upper = (1.0 - float(beta)) * float(f_start) + float(beta) * rows.f_min
    return replace(rows, f_max=min(max(upper, rows.f_min), rows.f_max))


def with_rows(inp: StepInput, rows: Mapping[str, ContactRows]) -> StepInput:
    """``inp`` with the ContactRows of ``rows`` replaced."""
    return replace(inp, contacts={**inp.contacts, **rows})


__all__ = [
    "ABRUPT",
    "CONTACT_TRANSITIONS",
    "FORCE_RAMP",
    "HQP",
    "NO_CONTACT_EVENT",
    "ContactEvent",
    "blended_rows",
    "contact_event",
    "normal_force",
    "ramped_rows",
    "tasks_also_change",
    "with_rows",
]
