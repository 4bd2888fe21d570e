"""Contact transitions of the torque-level HQP (analyzer.controllers.hqp.contact_transitions).

References are not the construction: the plain cascades of the two endpoint stacks
(solved by the same controller without a transition, whose contact level is tested
against scipy in tests/test_hqp_contacts.py), the dynamics identity, and the geometry of
the friction cone. Properties: both endpoints exact to 1e-8 for insertions, removals and
an exchange of contacts, the removed contact's force exactly 0 at the end, continuity in
β (the largest change between grid points halves when the grid step halves), the TSID
ramp's bound, and the schedule's two phases.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_hqp_contacts import G, _foot, _input, _point, _rigid_body, _stance

from analyzer.case import ScheduleEntry
from analyzer.controllers.base import TaskRows
from analyzer.controllers.hqp import HQPController
from analyzer.controllers.hqp.contact_transitions import ContactEvent, contact_event
from analyzer.schedule import Schedule, contact_phase, derive_events, phased_contacts


def _controller(nv: int, transition: str) -> HQPController:
    """The damping ε = 1e-3: the internal (tangential) forces of redundant contacts are
    fixed by ε ‖f‖² alone, resolved to ≈ 1e-8 N at this ε, 1e-6 N at the default 1e-6
    (tests/test_hqp_contacts.py, the symmetric stance)."""
    return HQPController(
        nq=nv, level="torque", transition=transition, floating=True, regularization=1e-3
    )


def _quadruped():
    """A rigid body on four point feet (half-width 0.2 m x 0.15 m, 0.25 m below the centre
    of mass), a CoM-height task and a task that pushes the body forward and rolls it."""
    M, h = _rigid_body(12.0)
    feet = {
        f"c{i}": _point(f"c{i}", _foot([sx * 0.2, sy * 0.15, -0.25]), np.zeros(3), mu=0.6)
        for i, (sx, sy) in enumerate([(1, 1), (1, -1), (-1, 1), (-1, -1)])
    }
    rows = np.eye(6)
    tasks = {
        "height": TaskRows("height", rows[[2]], np.zeros(1), np.zeros(1), True),
        "push": TaskRows("push", rows[[0, 3]], np.array([0.4, 0.3]), np.array([0.4, 0.3]), True),
    }
    return M, h, feet, tasks


def _solve(ctrl, old, new, beta, tasks, contacts, M, h):
    res = ctrl.step(_input(old, new, beta, tasks, contacts, M, h))
    assert res.found, res.status
    return res


def _x(res, names) -> np.ndarray:
    """[v̇; the forces of ``names``] (zeros for a contact the result does not hold)."""
    return np.concatenate([res.command, *(res.forces.get(c, np.zeros(3)) for c in names)])


FOUR = (("c0", "c1", "c2", "c3"), ("height",), ("push",))
THREE = (("c0", "c1", "c2"), ("height",), ("push",))
SWAPPED = (("c0", "c1", "c3"), ("height",), ("push",))


def _at(ctrl, old, new, beta, tasks, contacts, M, h):
    """The construction at β, including β = 1 (where a step input is no longer in
    transition: the blended step is called with the event given)."""
    inp = _input(old, new, beta, tasks, contacts, M, h)
    event = contact_event(replace(inp, beta=0.0))
    assert event
    return ctrl._blended_step(inp, event)


@pytest.mark.parametrize(
    "old, new",
    [(FOUR, THREE), (THREE, FOUR), (THREE, SWAPPED)],
    ids=["removal", "insertion", "exchange"],
)
def test_hqp_contact_transition_endpoints_are_the_plain_stacks(old, new):
    M, h, feet, tasks = _quadruped()
    names = sorted(feet)
    ctrl = _controller(6, "hqp")
    plain_old = _solve(_controller(6, "hqp"), old, old, 1.0, tasks, feet, M, h)
    plain_new = _solve(_controller(6, "hqp"), new, new, 1.0, tasks, feet, M, h)
    scale = max(1.0, np.abs(_x(plain_old, names)).max())
    for beta, ref in ((0.0, plain_old), (1.0, plain_new)):
        res = _at(ctrl, old, new, beta, tasks, feet, M, h)
        assert res.found, res.status
        assert np.abs(_x(res, names) - _x(ref, names)).max() < 1e-8 * scale, beta
    # the contact that is out at an endpoint carries exactly no force there
    gone = (set(old[0]) ^ set(new[0])) & (set(old[0]) - set(new[0]))
    for c in gone:
        f_end = _at(ctrl, old, new, 1.0, tasks, feet, M, h).forces[c]
        assert np.abs(f_end).max() < 1e-9 * scale
    # three cascades of three levels each (the references and the final one)
    mid = _at(ctrl, old, new, 0.5, tasks, feet, M, h)
    assert mid.qp_count == 9


def test_hqp_contact_removal_is_continuous_and_keeps_the_dynamics():
    """On refined β grids the largest change of the forces and of τ between grid points
    halves with the grid step (continuous, Lipschitz in β); every point meets the
    unactuated dynamics rows, the cone, and activation = 1 − β for the removed contact."""
    M, h, feet, tasks = _quadruped()
    names = sorted(feet)
    ctrl = _controller(6, "hqp")
    jumps = []
    for n in (40, 80, 160):
        xs = []
        for beta in np.linspace(0.0, 1.0, n + 1)[:-1]:
            res = _solve(ctrl, FOUR, THREE, beta, tasks, feet, M, h)
            f = np.concatenate([res.forces[c] for c in names])
            J = np.vstack([feet[c].jacobian for c in names])
            assert np.abs((M @ res.command + h - J.T @ f)[:6]).max() < 1e-9 * M.max() * G
            for c in names:
                fx, fy, fz = res.forces[c]
                assert np.hypot(fx, fy) <= 0.6 * fz + 1e-9
            assert res.contact_activation["c3"] == pytest.approx(1.0 - beta)
            assert res.contact_activation["c0"] == 1.0
            xs.append(np.concatenate([f, res.torque]))
        jumps.append(np.abs(np.diff(xs, axis=0)).max())
    ratios = np.array(jumps[:-1]) / np.array(jumps[1:])
    assert np.all(ratios > 1.7), (jumps, ratios)


@pytest.mark.parametrize("seed", range(3))
def test_random_stances_removal_endpoints(seed):
    """Random M, Jacobians and a conflicting task (tests/test_hqp_contacts.py): the same
    endpoint property with one of the two contacts removed."""
    M, h, contacts, task = _stance(seed)
    nv = M.shape[0]
    old, new = (("c0", "c1"), ("acc",)), (("c0",), ("acc",))
    tasks = {"acc": task}
    plain_old = _solve(_controller(nv, "hqp"), old, old, 1.0, tasks, contacts, M, h)
    plain_new = _solve(_controller(nv, "hqp"), new, new, 1.0, tasks, contacts, M, h)
    ctrl = _controller(nv, "hqp")
    names = ["c0", "c1"]
    for beta, ref in ((0.0, plain_old), (1.0, plain_new)):
        res = _at(ctrl, old, new, beta, tasks, contacts, M, h)
        scale = max(1.0, np.abs(_x(ref, names)).max())
        assert np.abs(_x(res, names) - _x(ref, names)).max() < 1e-8 * scale, beta
        assert res.torque.shape == (nv - 6,)
        assert np.abs(res.torque - ref.torque).max() < 1e-8 * max(1.0, np.abs(ref.torque).max())


def test_force_ramp_bounds_the_removed_normal_force():
    """TSID's ramp: the removed contact's normal force stays under (1 − β) f_n(start) +
    β f_min, from the force of the step before the event; it reaches f_min at the end of
    the ramp, and the inserted contact of an abrupt insertion is full from the start."""
    M, h, feet, tasks = _quadruped()
    feet = {c: replace(r, f_min=1.0) for c, r in feet.items()}
    ctrl = _controller(6, "force_ramp")
    start = _solve(ctrl, FOUR, FOUR, 1.0, tasks, feet, M, h).forces["c3"][2]
    assert start > 5.0
    for beta in np.linspace(0.0, 0.99, 12):
        res = _solve(ctrl, FOUR, THREE, beta, tasks, feet, M, h)
        fz = res.forces["c3"][2]
        assert fz <= (1.0 - beta) * start + beta * 1.0 + 1e-7  # qpOASES: 1e-9 relative
        assert fz >= 1.0 - 1e-8
        assert res.contact_activation["c3"] == pytest.approx(1.0 - beta)
        assert res.qp_count == 3  # one cascade: no reference
    assert fz == pytest.approx(1.0 * 0.99 + 0.01 * start, abs=1e-6)  # the bound binds
    after = _solve(ctrl, THREE, THREE, 1.0, tasks, feet, M, h)
    assert "c3" not in after.forces  # deleted with its last ≈ f_min
    ins = _solve(_controller(6, "force_ramp"), THREE, FOUR, 0.0, tasks, feet, M, h)
    full = _solve(_controller(6, "force_ramp"), FOUR, FOUR, 1.0, tasks, feet, M, h)
    assert np.allclose(ins.forces["c3"], full.forces["c3"], atol=1e-8)


def test_an_event_that_changes_contacts_and_tasks_at_once_is_a_failed_step():
    M, h, feet, tasks = _quadruped()
    res = _controller(6, "hqp").step(
        _input(FOUR, (("c0", "c1", "c2"), ("push",), ("height",)), 0.3, tasks, feet, M, h)
    )
    assert not res.found and "two events" in res.status


def test_contact_event_names_the_moved_contacts():
    M, h, feet, tasks = _quadruped()
    ev = contact_event(_input(THREE, SWAPPED, 0.5, tasks, feet, M, h))
    assert ev == ContactEvent(("c3",), ("c2",))
    assert not contact_event(_input(THREE, SWAPPED, 1.0, tasks, feet, M, h))
    assert ev.activation("c3", 0.25, "hqp") == 0.25
    assert ev.activation("c2", 0.25, "hqp") == 0.75
    assert ev.activation("c3", 0.25, "force_ramp") == 1.0
    assert ev.activation("c2", 0.25, "abrupt") == 1.0


# --------------------------------------------------------------------------- schedule


LIFT_OLD = (("fl", "fr", "hl", "hr"), ("com",), ("posture",))
LIFT_NEW = (("fl", "fr", "hl"), ("com",), ("swing",), ("posture",))


def test_an_entry_that_moves_a_contact_and_a_task_is_two_phases():
    mid = contact_phase(LIFT_OLD, LIFT_NEW, {"fl", "fr", "hl", "hr"})
    assert mid == (("fl", "fr", "hl"), ("com",), ("posture",))
    back = contact_phase(LIFT_NEW, LIFT_OLD, {"fl", "fr", "hl", "hr"})
    assert back == (("fl", "fr", "hl", "hr"), ("com",), ("swing",), ("posture",))
    # contacts alone or tasks alone: one event
    assert contact_phase(LIFT_OLD, (("fl", "fr", "hl"), ("com",), ("posture",)), {"hr"}) is None
    assert contact_phase(LIFT_OLD, LIFT_NEW, set()) is None
    entries = [
        ScheduleEntry(0.0, 0.0, LIFT_OLD, "cubic"),
        ScheduleEntry(2.0, 0.5, LIFT_NEW, "cubic"),
        ScheduleEntry(4.0, 0.5, LIFT_OLD, "cubic"),
    ]
    contacts = {"fl", "fr", "hl", "hr"}
    events = derive_events(entries, contacts)
    assert [(e.t, e.kind, e.inserted, e.removed) for e in events] == [
        (2.0, "removal", (), ("hr",)),
        (2.5, "insertion", ("swing",), ()),
        (4.0, "insertion", ("hr",), ()),
        (4.5, "removal", (), ("swing",)),
    ]
    assert {e.index for e in events[:2]} == {1}
    assert len(derive_events(entries)) == 2  # without phases (abrupt)
    schedule = Schedule(entries, contacts)
    s = schedule.state(2.25)
    assert (s.old, s.new, s.beta) == (LIFT_OLD, mid, 0.5)
    s = schedule.state(2.75)
    assert (s.old, s.new) == (mid, LIFT_NEW) and 0.0 < s.beta < 1.0
    assert schedule.state(3.0).new == LIFT_NEW and schedule.state(3.0).beta == 1.0


def test_phased_contacts_of_a_case():
    tasks = [{"name": "hr", "type": "contact"}, {"name": "com", "type": "com"}, "junk"]
    assert phased_contacts("hqp", tasks) == {"hr"}
    assert phased_contacts("force_ramp", tasks) == {"hr"}
    assert phased_contacts("abrupt", tasks) == frozenset()


@pytest.mark.parametrize("solver", ["daqp", "qrqp"])
def test_other_solvers_agree_with_qpoases_through_a_removal(solver):
    """The blended cascades solved by daqp and qrqp (the generable solvers) equal
    qpOASES's through a contact removal on a random stance (measured in the closed loop on
    solo12_lift_foot_hqp: daqp 3e-7 relative, qrqp 3e-8; osqp's ADMM fails there). Not on
    the rigid body of four feet: its 12 motion rows on 6 accelerations are linearly
    dependent, which daqp and qrqp refuse (qpOASES solves it)."""
    M, h, contacts, task = _stance(1)
    nv = M.shape[0]
    old, new = (("c0", "c1"), ("acc",)), (("c0",), ("acc",))
    names, tasks = ["c0", "c1"], {"acc": task}
    ref = _controller(nv, "hqp")
    other = HQPController(
        nq=nv, level="torque", transition="hqp", floating=True, regularization=1e-3, solver=solver
    )
    for beta in (0.0, 0.3, 0.7, 0.999):
        a = _solve(ref, old, new, beta, tasks, contacts, M, h)
        b = _solve(other, old, new, beta, tasks, contacts, M, h)
        scale = max(1.0, np.abs(_x(a, names)).max())
        assert np.abs(_x(a, names) - _x(b, names)).max() < 1e-6 * scale, beta
