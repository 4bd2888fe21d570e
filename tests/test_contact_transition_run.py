"""Closed-loop runs of the contact transitions (issue 23) on the shipped cases: the
``solo12_lift_foot_{hqp,force_ramp,abrupt}`` removal of the HR contact at 2 s (shortened
to the removal phase), the ``hqp`` touch-down at 4 s (the full case) and the
``g1_hand_support_hqp`` insertion of a hand contact at 1.8 s (shortened).

Properties: the endpoints (a removed contact's force exactly 0 from β = 1 on, an inserted
one's from exactly 0 at β = 0), the logged activation against the profile, the continuity
of every contact force (a per-step change bounded by the profile's steepest slope, halved
at dt/2 under ``hqp``; the jump of ``force_ramp`` at the deletion that does not shrink;
the one-step jump of ``abrupt``), and the ``/scene`` force arrows of a removal.

References: the cubic and linear profiles of :mod:`analyzer.activation` evaluated at the
logged times, Pinocchio (``pin.rnea`` for M v̇ + h − Sᵀτ − Σ Jᵀ f through
:func:`test_contact_run.rnea_residual`, and ``pin.computeCentroidalMomentumTimeVariation``
for Σ f + m g = m c̈), the robot's total mass and hand-computed friction margins.

Run times (2 cores): each Solo12 removal run at dt ≈ 7-15 s, at dt/2 ≈ 15-25 s, the full
6 s ``hqp`` case ≈ 35 s, the shortened G1 case ≈ 35 s: every test but the ``abrupt``
one-step jump (≈ 6 s) is marked slow.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from test_contact_run import FEET, accelerations, rnea_residual
from test_contact_run import pin_solo as pin_solo  # the fixture, shared

import analyzer
from analyzer.activation import PROFILES
from analyzer.case import Case, parse_case
from analyzer.model.paths import resolve_robot

ROOT = Path(__file__).resolve().parents[1]
DT = 0.001  # s, the Solo12 cases' step
REMOVAL, TOUCH_DOWN, PHASE = 2.0, 4.0, 0.5  # s: the HR contact's events and their phase
SHORT = 2.55  # s: the removal phase (2.0-2.5 s) and a few steps of the foot task's phase
F_MIN = 1.0  # N, the Solo12 contacts' f_min
CUBIC_SLOPE = 1.5  # the cubic profile's largest dβ/ds (at s = 1/2)
EPS = 1e-9  # s, a step's time against an event time


def shortened(name: str, duration: float, dt: float | None = None) -> Case:
    """The shipped case ``name`` ending at ``duration`` (the schedule entries from then on
    dropped), at step ``dt`` (None: the case's)."""
    path = ROOT / "cases" / f"{name}.toml"
    raw = tomllib.loads(path.read_text())
    raw.update(duration=duration, **({} if dt is None else {"dt": dt}))
    raw["schedule"] = [e for e in raw["schedule"] if e["t"] < duration]
    return parse_case(raw, path)


def window(t: np.ndarray, start: float, end: float) -> np.ndarray:
    """(K,) the steps whose time is in [start, end]."""
    return (t > start - EPS) & (t < end + EPS)


def force_steps(force: np.ndarray) -> np.ndarray:
    """(K,) the largest component of f_k − f_{k−1} (N); 0 at k = 0."""
    return np.concatenate([[0.0], np.abs(np.diff(force, axis=0)).max(axis=1)])


def largest_force_step(run, name: str, start: float, end: float) -> float:
    """The largest per-step change of contact ``name``'s force over the steps in
    [start, end] (N)."""
    return float(force_steps(run.contacts[name].force)[window(run.t, start, end)].max())


def largest_torque_step(run, start: float, end: float) -> float:
    """The largest per-step change of the actuated τ over the steps in [start, end] (N m)."""
    steps = np.concatenate([[0.0], np.abs(np.diff(run.command, axis=0)).max(axis=1)])
    return float(steps[window(run.t, start, end)].max())


def check_whole_body_dynamics(
    run, steps, model, data, frames: dict[str, str], rel: float, centroidal_rel: float
) -> None:
    """At each step of ``steps``: M v̇ + h − Sᵀτ − Σ Jᵀ f by ``pin.rnea`` within ``rel``
    of the largest generalized force, Σ f + m g = dḣ_G.linear (= m c̈, Pinocchio) within
    ``centroidal_rel`` of the weight; every active contact's friction margin ≥ −1e-8 N."""
    mass = pin.computeTotalMass(model)
    weight = mass * np.linalg.norm(model.gravity.linear)
    a = accelerations(run)
    total = sum(run.contacts[name].force for name in frames)
    for k in steps:
        rnea, r = rnea_residual(run, k, a[k], model, data, frames)
        assert np.abs(r).max() <= rel * np.abs(rnea).max(), (k, np.abs(r).max())
        pin.computeCentroidalMomentumTimeVariation(model, data, run.q[k], run.dq[k], a[k])
        gap = total[k] + mass * model.gravity.linear - data.dhg.linear
        assert np.abs(gap).max() <= centroidal_rel * weight, (k, gap)
    for name in frames:
        c = run.contacts[name]
        assert c.friction_margin[c.active].min() >= -1e-8, name


def short_run(name: str, dt: float = DT, duration: float = SHORT, out: Path | None = None):
    return analyzer.run(shortened(name, duration, dt), out, figures=False)


@pytest.fixture(scope="module")
def hqp(tmp_path_factory):
    """``solo12_lift_foot_hqp`` to 2.55 s at dt, logged (the ``/scene`` arrows)."""
    return short_run("solo12_lift_foot_hqp", out=tmp_path_factory.mktemp("hqp"))


@pytest.fixture(scope="module")
def hqp_half():
    return short_run("solo12_lift_foot_hqp", DT / 2)


@pytest.fixture(scope="module")
def ramp():
    return short_run("solo12_lift_foot_force_ramp")


@pytest.fixture(scope="module")
def ramp_half():
    return short_run("solo12_lift_foot_force_ramp", DT / 2)


@pytest.fixture(scope="module")
def abrupt():
    return short_run("solo12_lift_foot_abrupt", duration=REMOVAL + 0.05)


@pytest.fixture(scope="module")
def hqp_full():
    """The shipped ``solo12_lift_foot_hqp`` (6 s, 6001 steps)."""
    return analyzer.run(ROOT / "cases" / "solo12_lift_foot_hqp.toml")


@pytest.mark.slow
def test_hqp_removal_activation_and_endpoint(hqp):
    """The HR activation is 1 − β, β = cubic((t − 2) / 0.5), over [2, 2.5] (1 before);
    the contact is active before 2.5 s and out from then on, its force exactly 0 from the
    first step where β = 1 (2.5 s) and not before (it still carries weight until then)."""
    run = hqp
    t, hr = run.t, run.contacts["contact_hr"]
    assert run.solver.found.all()
    beta = PROFILES["cubic"](np.clip((t - REMOVAL) / PHASE, 0.0, 1.0))
    inside = window(t, REMOVAL, REMOVAL + PHASE)
    np.testing.assert_allclose(hr.activation[inside], 1.0 - beta[inside], rtol=0, atol=1e-12)
    assert (hr.activation[t < REMOVAL - EPS] == 1.0).all()
    out = beta == 1.0
    assert t[out][0] == pytest.approx(REMOVAL + PHASE, abs=EPS)
    assert not hr.active[out].any() and hr.active[~out].all()
    assert np.abs(hr.force[out]).max() <= 1e-8
    assert (hr.force[~out, 2] > 0.0).all()  # the normal force (the ground's normal is z)
    assert hr.force[round(REMOVAL / DT) - 1, 2] > 4.0  # N, before the removal


@pytest.mark.slow
def test_hqp_removal_forces_are_continuous_and_refine(hqp, hqp_half):
    """Over [2, 2.5] every contact force changes per step by at most 1.1 × the HR force
    before the event times the cubic's steepest slope per step (1.5 dt / 0.5 s), and half
    as much at dt/2: the step-refinement order of each is ≥ 0.8."""
    before = hqp.contacts["contact_hr"].force[round(REMOVAL / DT) - 1, 2]
    orders = {}
    for name in FEET:
        jump = largest_force_step(hqp, name, REMOVAL, REMOVAL + PHASE)
        half = largest_force_step(hqp_half, name, REMOVAL, REMOVAL + PHASE)
        assert jump <= 1.1 * CUBIC_SLOPE * before * DT / PHASE, (name, jump)
        orders[name] = np.log2(jump / half)
    assert min(orders.values()) >= 0.8, orders


@pytest.mark.slow
def test_hqp_removal_dynamics_centroidal_and_friction(hqp, pin_solo):
    """At every step of the run: the dynamics residual by ``pin.rnea`` ≤ 1e-9 of the
    generalized forces, Σ f = m (c̈ − g) to 1e-8 of the weight, friction margins ≥ −1e-8 N."""
    model, data = pin_solo
    check_whole_body_dynamics(hqp, range(len(hqp.t) - 1), model, data, FEET, 1e-9, 1e-8)


@pytest.mark.slow
def test_hqp_removal_scene_arrow_shrinks_then_is_deleted(hqp):
    """On ``/scene`` the HR arrow is drawn in every update before 2.5 s with length
    |f| × FORCE_ARROW_SCALE (f from ``/analyzer/contacts``), strictly decreasing over the
    removal to < 1 % of its length at 2 s; the update at 2.5 s deletes it (once) and no
    later update draws it."""
    from log_helpers import decoded_messages

    from analyzer.log.foxglove import FORCE_ARROW_SCALE

    path = hqp.out_dir / "run.mcap"
    msgs = decoded_messages(path, ["/scene", "/analyzer/contacts"])
    forces = {ns: m for topic, ns, m in msgs if topic == "/analyzer/contacts"}
    updates = [(ns, m) for topic, ns, m in msgs[1:] if topic == "/scene"]  # after the robot
    arrow_id, end_ns = "contact_force/contact_hr", round((REMOVAL + PHASE) * 1e9)
    lengths, deleted = [], []
    for ns, m in updates:
        arrows = {e["id"]: e for e in m.get("entities", [])}
        deleted += [(ns, d["id"]) for d in m.get("deletions", []) if d["id"] == arrow_id]
        if ns >= end_ns:
            assert arrow_id not in arrows, ns
            continue
        (a,) = arrows[arrow_id]["arrows"]
        (c,) = [c for c in forces[ns]["contacts"] if c["name"] == "contact_hr"]
        length = a.get("shaft_length", 0.0) + a.get("head_length", 0.0)
        assert abs(length - np.linalg.norm(c["force"]) * FORCE_ARROW_SCALE) < 1e-9
        if ns >= round(REMOVAL * 1e9):
            lengths.append(length)
    assert deleted == [(end_ns, arrow_id)]
    assert len(lengths) == 50 and (np.diff(lengths) < 0).all()  # 100 Hz over 0.5 s
    assert lengths[-1] < 0.01 * lengths[0] and lengths[0] > 4.0 * FORCE_ARROW_SCALE


@pytest.mark.slow
def test_force_ramp_bound_floor_and_deletion_jump(ramp, ramp_half):
    """TSID's ramp: while the HR contact is active in [2, 2.5) its normal force is at most
    (1 − β) f_n(2⁻) + β f_min (β linear, f_n(2⁻) the force of the step before the event)
    and at least f_min; it is deleted at 2.5 s with about f_min left, so the force jumps
    by 0.8-1.3 N there, and by as much at dt/2 (order ≈ 0: the jump does not shrink)."""
    jumps = []
    for run, dt in ((ramp, DT), (ramp_half, DT / 2)):
        t, hr = run.t, run.contacts["contact_hr"]
        assert run.solver.found.all()
        k0, end = round(REMOVAL / dt), round((REMOVAL + PHASE) / dt)
        beta = PROFILES["linear"]((t - REMOVAL) / PHASE)
        bound = (1.0 - beta) * hr.force[k0 - 1, 2] + beta * F_MIN
        ramped = window(t, REMOVAL, REMOVAL + PHASE) & hr.active
        assert (hr.force[ramped, 2] <= bound[ramped] + 1e-7).all()
        assert (hr.force[hr.active, 2] >= F_MIN - 1e-7).all()
        assert hr.active[:end].all() and not hr.active[end:].any()
        assert np.abs(hr.force[end:]).max() == 0.0
        jump = largest_force_step(run, "contact_hr", REMOVAL + PHASE, REMOVAL + PHASE)
        assert jump == pytest.approx(np.abs(hr.force[end - 1]).max(), rel=1e-12)
        assert 0.8 <= jump <= 1.3, jump
        jumps.append(jump)
    assert abs(np.log2(jumps[0] / jumps[1])) < 0.1, jumps


def test_abrupt_removal_jumps_in_one_step(abrupt):
    """The HR force goes from > 4 N to exactly 0 in the step at 2 s (jump ≥ 4 N)."""
    t, hr = abrupt.t, abrupt.contacts["contact_hr"]
    k = round(REMOVAL / DT)
    assert hr.active[:k].all() and not hr.active[k:].any()
    assert np.abs(hr.force[k:]).max() == 0.0
    assert largest_force_step(abrupt, "contact_hr", REMOVAL, REMOVAL) >= 4.0
    assert t[k] == pytest.approx(REMOVAL, abs=EPS)


@pytest.mark.slow
def test_abrupt_torque_jump_dwarfs_the_hqp_one(abrupt, hqp):
    """The largest per-step change of τ in the removal's window: ``abrupt`` ≥ 50 ×
    ``hqp`` (both at dt; the abrupt one at the 2 s step)."""
    jump = largest_torque_step(abrupt, REMOVAL, REMOVAL + PHASE)
    smooth = largest_torque_step(hqp, REMOVAL, REMOVAL + PHASE)
    assert jump >= 50 * smooth, (jump, smooth)


@pytest.mark.slow
def test_hqp_touch_down_from_zero_force(hqp_full, pin_solo):
    """The full case's touch-down: the HR contact back at 4 s with activation β =
    cubic((t − 4) / 0.5), its force exactly 0 (≤ 1e-8 N) at 4 s, its normal force
    non-decreasing over [4, 4.5] with per-step changes within 1.1 × the cubic's steepest
    slope, back to the stance force of before the removal (1e-3 relative) at 4.5 s; the
    dynamics by ``pin.rnea``, Σ f = m (c̈ − g) and the friction margins hold in the window."""
    run = hqp_full
    model, data = pin_solo
    t, hr = run.t, run.contacts["contact_hr"]
    assert run.solver.found.all() and len(t) == 6001
    k0, end = round(TOUCH_DOWN / DT), round((TOUCH_DOWN + PHASE) / DT)
    out = window(t, REMOVAL + PHASE, TOUCH_DOWN - DT)
    assert not hr.active[out].any() and hr.active[k0:].all()
    beta = PROFILES["cubic"](np.clip((t - TOUCH_DOWN) / PHASE, 0.0, 1.0))
    np.testing.assert_allclose(hr.activation[k0:], beta[k0:], rtol=0, atol=1e-12)
    assert np.abs(hr.force[k0]).max() <= 1e-8
    fz = hr.force[k0 : end + 1, 2]
    assert (np.diff(fz) >= -1e-9).all()
    stance = hr.force[round(REMOVAL / DT) - 1, 2]
    assert fz[-1] == pytest.approx(stance, rel=1e-3)
    jump = largest_force_step(run, "contact_hr", TOUCH_DOWN, TOUCH_DOWN + PHASE)
    assert jump <= 1.1 * CUBIC_SLOPE * stance * DT / PHASE, jump
    check_whole_body_dynamics(run, range(k0, end + 1), model, data, FEET, 1e-9, 1e-8)


G1_CONTACTS = {
    "contact_left": "left_ankle_roll_link",
    "contact_right": "right_ankle_roll_link",
    "contact_hand": "right_rubber_hand",
}
HAND_IN, G1_DT = 1.8, 0.002  # s


@pytest.mark.slow
def test_g1_hand_contact_inserted_from_zero_force():
    """``g1_hand_support_hqp`` to 2.4 s: the hand contact's activation is β =
    cubic((t − 1.8) / 0.5); its force starts at exactly 0 (≤ 1e-8 N) at 1.8 s and changes
    per step by at most 1.1 × its final normal force times the cubic's steepest slope per
    step; once inserted (2.3 s) the soles carry > 50 N less than before 1.8 s; the dynamics
    residual by ``pin.rnea`` ≤ 1e-8 of the generalized forces at every step (the G1
    tolerance), Σ f = m (c̈ − g) to 1e-8 of the weight, the friction margins ≥ −1e-8 N."""
    model = pin.buildModelFromUrdf(
        str(resolve_robot("example-robot-data:g1", None)), pin.JointModelFreeFlyer()
    )
    data = model.createData()
    run = analyzer.run(shortened("g1_hand_support_hqp", 2.4), figures=False)
    t, hand = run.t, run.contacts["contact_hand"]
    assert run.solver.found.all()
    k0, end = round(HAND_IN / G1_DT), round((HAND_IN + PHASE) / G1_DT)
    assert not hand.active[:k0].any() and hand.active[k0:].all()
    beta = PROFILES["cubic"](np.clip((t - HAND_IN) / PHASE, 0.0, 1.0))
    np.testing.assert_allclose(hand.activation[k0:], beta[k0:], rtol=0, atol=1e-12)
    assert np.abs(hand.force[k0]).max() <= 1e-8 and np.abs(hand.torque[k0]).max() <= 1e-8
    final = hand.force[end, 2]
    jump = largest_force_step(run, "contact_hand", HAND_IN, HAND_IN + PHASE)
    assert jump <= 1.1 * CUBIC_SLOPE * final * G1_DT / PHASE, (jump, final)
    feet = run.contacts["contact_left"].force[:, 2] + run.contacts["contact_right"].force[:, 2]
    assert feet[k0 - 1] - feet[end] > 50.0, (feet[k0 - 1], feet[end])
    check_whole_body_dynamics(run, range(len(t) - 1), model, data, G1_CONTACTS, 1e-8, 1e-8)
