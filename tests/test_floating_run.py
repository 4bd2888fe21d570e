"""Floating-base runs (issue 22, second part): case parsing of ``base`` and ``[initial]``,
the Lie-group integration step, the joint offsets of joint tasks, the ``com`` task, the
envelope, and the shipped ``solo12_base_ik`` case end to end (record and MCAP); the
torque level with contacts: tests/test_contact_run.py.

References: Pinocchio's free flyer (``pin.integrate``, ``pin.jacobianCenterOfMass``,
``pin.centerOfMass`` with a zero acceleration), finite differences of the CoM along the
group path ``q ⊕ v t``, the SRDF posture read by Pinocchio, and the case's own geometry
(the feet's start positions, the CoM's target).
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

import analyzer
from analyzer.case import load_case, parse_case
from analyzer.errors import CaseError
from analyzer.initial import initial_state, rpy_quaternion
from analyzer.model import RobotModel
from analyzer.model.paths import resolve_robot
from analyzer.simulation import prepare, run_prepared
from analyzer.simulation.envelope import Envelope
from analyzer.simulation.integrators import integrate_floating
from analyzer.tasks import task_from_table
from analyzer.tasks.com import com_drift

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "cases" / "solo12_base_ik.toml"
SOLO = "example-robot-data:solo12"
STANDING = [0.1, 0.8, -1.6, -0.1, 0.8, -1.6, 0.1, -0.8, 1.6, -0.1, -0.8, 1.6]
FEET = ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")


@pytest.fixture(scope="module")
def solo() -> RobotModel:
    return RobotModel.from_urdf(resolve_robot(SOLO, None), floating=True)


@pytest.fixture(scope="module")
def pin_solo():
    model = pin.buildModelFromUrdf(str(resolve_robot(SOLO, None)), pin.JointModelFreeFlyer())
    return model, model.createData()


def raw_case(initial: dict, **top) -> dict:
    """A minimal floating Solo12 case table with ``[initial] = initial``."""
    raw = {
        "name": "solo_parse",
        "robot": SOLO,
        "base": "floating",
        "level": "velocity",
        "controller": "hqp",
        "transition": "hqp",
        "duration": 0.01,
        "dt": 0.001,
        "initial": initial,
        "tasks": [{"name": "c", "type": "com", "target": "initial"}],
        "schedule": [{"t": 0.0, "stack": [["c"]]}],
    }
    raw.update(top)
    return raw


def state(solo, initial: dict, **top):
    return initial_state(parse_case(raw_case(initial, **top), Path("solo.toml")), solo)


def random_state(model, rng):
    q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    return q, rng.normal(size=model.nv)


# ----------------------------------------------------------------------------- parsing


def test_base_key_default_and_values():
    assert parse_case(raw_case({"q": [0.0] * 19}, base="fixed")).base == "fixed"
    raw = raw_case({"q": [0.0] * 12})
    del raw["base"]
    assert parse_case(raw).base == "fixed" and not parse_case(raw).floating
    with pytest.raises(CaseError) as err:
        parse_case(raw_case({"q": [0.0] * 19}, base="free"), Path("x.toml"))
    assert err.value.key == "base" and "fixed" in err.value.expected
    assert "floating" in err.value.expected and "x.toml" in str(err.value)


def test_initial_full_q(solo):
    q = [0.1, -0.2, 0.3, 0.0, 0.0, np.sin(0.2), np.cos(0.2), *STANDING]
    q0, dq0 = state(solo, {"q": q})
    np.testing.assert_array_equal(q0, q)
    np.testing.assert_array_equal(dq0, np.zeros(18))


def test_initial_base_position_rpy_and_joints(solo):
    rpy = [0.1, -0.2, 0.3]
    q0, _ = state(solo, {"base_position": [1.0, 2.0, 0.3], "base_rpy": rpy, "q": STANDING})
    np.testing.assert_array_equal(q0[:3], [1.0, 2.0, 0.3])
    np.testing.assert_array_equal(q0[7:], STANDING)
    R = pin.Quaternion(q0[6], *q0[3:6]).toRotationMatrix()  # (w, x, y, z)
    np.testing.assert_allclose(R, pin.rpy.rpyToMatrix(np.array(rpy)), atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(rpy_quaternion(rpy)), 1.0, atol=1e-15)


def test_initial_posture_and_overrides(solo, pin_solo):
    pmodel, _ = pin_solo
    q0, _ = state(solo, {"posture": "standing"})
    np.testing.assert_allclose(q0, [0, 0, 0.235, 0, 0, 0, 1, *STANDING], atol=0)
    joints = [0.0] * 12
    q1, _ = state(solo, {"posture": "standing", "q": joints, "base_position": [0, 0, 0.3]})
    np.testing.assert_array_equal(q1[:3], [0, 0, 0.3])
    np.testing.assert_array_equal(q1[3:7], [0, 0, 0, 1])
    np.testing.assert_array_equal(q1[7:], joints)
    q2, _ = state(solo, {"posture": "standing", "base_rpy": [0.0, 0.0, 0.5]})
    np.testing.assert_array_equal(q2[7:], STANDING)
    np.testing.assert_allclose(q2[3:7], [0, 0, np.sin(0.25), np.cos(0.25)], atol=1e-15)
    assert pmodel.nq == q0.size


@pytest.mark.parametrize(
    ("initial", "key", "words"),
    [
        ({"q": [0.0] * 18}, "initial.q", ["19 numbers", "qx qy qz qw", "12 joint values"]),
        ({"q": STANDING}, "initial.base_position", ["base_position + base_rpy"]),
        ({"q": STANDING, "base_position": [0, 0, 0.2]}, "initial.base_rpy", ["orientation"]),
        ({"q": [0, 0, 0.2, 0, 0, 0, 1.001, *STANDING]}, "initial.q", ["unit norm"]),
        ({"q": [0, 0, 0.2, 0, 0, 0, 1, *STANDING], "dq": [0.0] * 19}, "initial.dq", ["18"]),
        ({"posture": "sitting"}, "initial.posture", ["standing"]),
        ({"posture": "standing", "q": [0.0] * 5}, "initial.q", ["19 numbers"]),
    ],
)
def test_initial_errors(solo, initial, key, words):
    with pytest.raises(CaseError) as err:
        state(solo, initial)
    assert err.value.key == key
    assert err.value.file == "solo.toml"
    for word in words:
        assert word in str(err.value)


def test_quaternion_tolerance(solo):
    c = np.cos(0.1) * (1 + 5e-10)  # within 1e-9 of unit norm: kept as given
    q = [0, 0, 0.2, np.sin(0.1), 0, 0, c, *STANDING]
    np.testing.assert_array_equal(state(solo, {"q": q})[0], q)


def test_fixed_base_refuses_base_pose():
    raw = raw_case({"q": [0.0] * 12, "base_position": [0, 0, 1]}, base="fixed")
    with pytest.raises(CaseError) as err:
        parse_case(raw)
    assert err.value.key == "initial.base_position"


@pytest.mark.parametrize(
    ("top", "key", "word"),
    [({"level": "torque"}, "level", "contact"), ({"integrator": "rk4"}, "integrator", "rk4")],
)
def test_floating_refuses_torque_and_rk4(top, key, word):
    raw = raw_case({"posture": "standing"}, **top)
    if top.get("level") == "torque":
        raw["tasks"][0]["kp"] = 10.0
    with pytest.raises(CaseError) as err:
        prepare(parse_case(raw), codegen=False)
    assert err.value.key == key and word in err.value.expected


# ----------------------------------------------------------------------------- integration


def test_one_step_equals_pin_integrate(solo, pin_solo):
    pmodel, _ = pin_solo
    rng = np.random.default_rng(3)
    group = ca.Function(solo.integrate())
    dt = 0.01
    for level, integrator in (("velocity", "euler"), ("acceleration", "semi_implicit_euler")):
        case = dataclasses.replace(load_case(CASE), level=level, integrator=integrator)
        q, v = random_state(pmodel, rng)
        u = rng.normal(size=18)

        def ev(q_, v_, t_):
            return [np.asarray(group(q_, v_, t_)).ravel()]

        q1, v1 = integrate_floating(ev, case, q, v, u, dt)
        twist = u if level == "velocity" else v + dt * u
        np.testing.assert_allclose(q1, pin.integrate(pmodel, q, twist * dt), atol=1e-12)
        np.testing.assert_allclose(v1, twist, atol=1e-15)


def test_prepared_integrate_is_compiled_group(pin_solo):
    setup = prepare(load_case(CASE))
    pmodel, _ = pin_solo
    q, v = random_state(pmodel, np.random.default_rng(4))
    (q1,) = setup.integrate(q, v, 0.002)
    np.testing.assert_allclose(q1, pin.integrate(pmodel, q, 0.002 * v), atol=1e-12)


# ----------------------------------------------------------------------------- tasks


def task_expressions(model, table, level="velocity"):
    task = task_from_table(table, "tasks[0]", None, model, level)
    q, dq = ca.SX.sym("q", model.nq), ca.SX.sym("dq", model.nv)
    p = ca.SX.sym("p", task.n_params)
    ex = task.expressions(model, q, dq, p, level)
    f = ca.Function("f", [q, dq, p], [ex.A, ex.value, ex.lower])
    return task, f


def test_joint_tasks_index_actuated_joints(solo):
    rng = np.random.default_rng(5)
    q, v = rng.normal(size=19), rng.normal(size=18)
    table = {"name": "j", "type": "joint_position", "joints": ["FR_HFE", 7], "target": [0, 0]}
    _, f = task_expressions(solo, table)
    A, value, _ = (np.asarray(x) for x in f(q, v, np.zeros(6)))
    expected = np.zeros((2, 18))
    expected[0, 6 + 4], expected[1, 6 + 7] = 1.0, 1.0
    np.testing.assert_array_equal(A, expected)
    np.testing.assert_array_equal(value.ravel(), [q[7 + 4], q[7 + 7]])
    _, f = task_expressions(solo, {"name": "p", "type": "posture"})
    A, value, _ = (np.asarray(x) for x in f(q, v, np.zeros(36)))
    np.testing.assert_array_equal(A, np.hstack([np.zeros((12, 6)), np.eye(12)]))
    np.testing.assert_array_equal(value.ravel(), q[7:])
    limit, f = task_expressions(solo, {"name": "l", "type": "joint_limit", "joint": "HL_KFE"})
    A, value, _ = (np.asarray(x) for x in f(q, v, np.zeros(0)))
    assert A.shape == (1, 18) and A[0, 6 + 8] == 1.0 and A.sum() == 1.0
    assert value.item() == q[7 + 8] and limit.joint == 8


def test_frame_orientation_on_the_base(solo, pin_solo):
    pmodel, pdata = pin_solo
    q, v = random_state(pmodel, np.random.default_rng(6))
    table = {"name": "o", "type": "frame_orientation", "frame": "base_link"}
    _, f = task_expressions(solo, table)
    A, value, _ = (np.asarray(x) for x in f(q, v, np.zeros(3)))
    fid = pmodel.getFrameId("base_link")
    J = pin.computeFrameJacobian(pmodel, pdata, q, fid, pin.LOCAL_WORLD_ALIGNED)
    np.testing.assert_allclose(A, J[3:], atol=1e-12)
    R = pin.Quaternion(q[6], *q[3:6]).toRotationMatrix()
    np.testing.assert_allclose(value.ravel(), pin.rpy.matrixToRpy(R), atol=1e-12)


@pytest.mark.parametrize("floating", [True, False], ids=["floating", "fixed"])
def test_com_task_rows_and_drift(floating, pin_solo):
    path = resolve_robot(SOLO, None)
    model = RobotModel.from_urdf(path, floating=floating)
    pmodel = (
        pin_solo[0] if floating else pin.buildModelFromUrdf(str(path))
    )  # same joints, same order
    pdata = pmodel.createData()
    rng = np.random.default_rng(7)
    table = {"name": "c", "type": "com", "axes": "xz", "target": [0.0, 0.2], "kp": 4.0}
    task, f = task_expressions(model, table, "acceleration")
    assert task.dim == 2
    q, dq = ca.SX.sym("q", model.nq), ca.SX.sym("dq", model.nv)
    drift = ca.Function("d", [q, dq], [com_drift(model, q, dq)])
    for _ in range(3):
        qk, vk = random_state(pmodel, rng)
        A, value, lower = (np.asarray(x) for x in f(qk, vk, np.zeros(6)))
        Jc = pin.jacobianCenterOfMass(pmodel, pdata, qk)
        np.testing.assert_allclose(A, Jc[[0, 2]], atol=1e-12)
        np.testing.assert_allclose(value.ravel(), pdata.com[0][[0, 2]], atol=1e-12)
        d = np.asarray(drift(qk, vk)).ravel()
        pin.centerOfMass(pmodel, pdata, qk, vk, np.zeros(pmodel.nv))
        np.testing.assert_allclose(d, pdata.acom[0], atol=1e-10)
        h = 1e-4  # central second difference of com(q ⊕ v t) at t = 0

        def com_at(t, qk=qk, vk=vk):
            return pin.centerOfMass(pmodel, pdata, pin.integrate(pmodel, qk, t * vk))

        fd = (com_at(h) - 2 * com_at(0.0) + com_at(-h)) / h**2
        np.testing.assert_allclose(d, fd, atol=1e-5 * max(1.0, np.abs(d).max()))
        # law: kp (c_d - c) - kd J v - J̇ v (x_d = [0, 0.2], ẋ_d = ẍ_d = 0 with p = 0)
        kd = 2 * np.sqrt(4.0)
        expected = 4.0 * (0.0 - value.ravel()) - kd * (Jc[[0, 2]] @ vk) - d[[0, 2]]
        np.testing.assert_allclose(lower.ravel(), expected, atol=1e-10)


# ----------------------------------------------------------------------------- envelope


def test_envelope_on_a_floating_base(solo):
    env = Envelope.of(solo, 0.2, 10.0)
    q = np.array([0, 0, 0.235, 0, 0, 0, 1, *STANDING])
    v = np.zeros(18)
    assert env.violation(q, v) == ""
    far = q.copy()
    far[:3] = [1e6, -1e6, 1e5]
    fast = v.copy()
    fast[:6] = 1e6  # the base twist is free
    assert env.violation(far, fast) == ""
    bad = far.copy()
    bad[1] = np.nan
    assert "floating base" in env.violation(bad, v)
    out = q.copy()
    out[7 + 2] = solo.upper[2] + 0.3
    assert solo.joint_names[2] in env.violation(out, v)
    spin = v.copy()
    spin[6 + 5] = 11.0 * solo.velocity_limit[5]
    assert solo.joint_names[5] in env.violation(q, spin)
    nan_joint = v.copy()
    nan_joint[6 + 1] = np.inf
    assert solo.joint_names[1] in env.violation(q, nan_joint)


# ----------------------------------------------------------------------------- the case


@pytest.fixture(scope="module")
def solo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("solo")
    return analyzer.run(CASE, out, figures=True), out


def test_solo12_base_ik_feet_fixed_com_reached(solo_run, solo, pin_solo):
    run, _ = solo_run
    pmodel, pdata = pin_solo
    assert run.q.shape == (3001, 19) and run.dq.shape == (3001, 18)
    assert run.solver.found.all()
    q0 = run.q[0]
    start = {}
    pin.framesForwardKinematics(pmodel, pdata, q0)
    for foot in FEET:
        start[foot] = pdata.oMf[pmodel.getFrameId(foot)].translation.copy()
    worst = 0.0
    for qk in run.q[::10]:
        pin.framesForwardKinematics(pmodel, pdata, qk)
        for foot in FEET:
            moved = pdata.oMf[pmodel.getFrameId(foot)].translation - start[foot]
            worst = max(worst, float(np.linalg.norm(moved)))
    assert worst < 1e-6
    c0 = pin.centerOfMass(pmodel, pdata, q0).copy()
    t = run.t
    target = c0 + np.array([0.0, 0.03, 0.0])
    for k in np.flatnonzero((t >= 1.0) & (t <= 1.5))[::50]:
        np.testing.assert_allclose(pin.centerOfMass(pmodel, pdata, run.q[k]), target, atol=1e-4)
    np.testing.assert_allclose(pin.centerOfMass(pmodel, pdata, run.q[-1]), c0, atol=1e-4)
    assert abs(run.q[1250, 1] - q0[1]) > 0.02  # the base moved sideways with the CoM
    assert np.abs(run.tasks["base_orientation"].error[1:]).max() < 1e-6


def test_solo12_base_ik_log(solo_run):
    from log_helpers import decoded_messages

    run, out = solo_run
    path = out / "solo12_base_ik" / "run.mcap"
    back = analyzer.read_run(path)
    assert back.q.shape == (3001, 19) and back.dq.shape == (3001, 18)
    np.testing.assert_allclose(back.q, run.q, rtol=0, atol=0)
    np.testing.assert_allclose(back.dq, run.dq, rtol=0, atol=0)
    states = decoded_messages(path, ["/analyzer/state"])
    assert {len(m["q"]) for _, _, m in states} == {19}
    assert {len(m["dq"]) for _, _, m in states} == {18}
    tf = [m for _, _, m in decoded_messages(path, ["/tf"])]
    base = [
        tr["translation"].get("y", 0.0)
        for m in tf
        for tr in m["transforms"]
        if tr["parent_frame_id"] == "world" and tr["child_frame_id"] == "base_link"
    ]
    assert len(base) == len(tf) and max(base) > 0.03  # world -> base follows the base
    assert (out / "solo12_base_ik" / "joints.png").is_file()
    assert back.joint_q.shape == (3001, 12) and back.base_position.shape == (3001, 3)


def test_dataframe_names_the_base_and_the_joints(solo_run):
    run, _ = solo_run
    df = run.to_dataframe()
    joints = run.data.joint_names
    q_cols = [c for c in df.columns if c.startswith("q.")]
    assert q_cols[:7] == ["q.base_x", "q.base_y", "q.base_z"] + [f"q.base_q{a}" for a in "xyzw"]
    assert q_cols[7:] == [f"q.{j}" for j in joints]
    dq_cols = [c for c in df.columns if c.startswith("dq.")]
    assert len(dq_cols) == 18 and dq_cols[6:] == [f"dq.{j}" for j in joints]
    np.testing.assert_array_equal(df["q.base_z"].to_numpy(), run.q[:, 2])
    np.testing.assert_array_equal(df[f"dq.{joints[0]}"].to_numpy(), run.dq[:, 6])


def test_floating_base_at_the_acceleration_level_runs():
    """Semi-implicit Euler on the group with the floating model's (sparse) M densified."""
    raw = tomllib.loads(CASE.read_text())
    raw.update(name="solo12_acc", level="acceleration", duration=0.05)
    raw["schedule"] = raw["schedule"][:1]  # the first stack only, for 0.05 s
    for task in raw["tasks"]:
        task.pop("gain", None)  # acceleration-level gains (kp, kd) by default
    setup = prepare(parse_case(raw, CASE))
    res = run_prepared(setup, None, progress=False, figures=False)
    assert res.steps == 51 and res.failed_steps == 0
    q = res.run.q
    assert q.shape == (51, 19) and res.run.dq.shape == (51, 18)
    np.testing.assert_allclose(np.linalg.norm(q[:, 3:7], axis=1), 1.0, atol=1e-12)


def test_a_contact_task_needs_a_controller_that_handles_contacts():
    """Contacts run with the HQP controller (tests/test_contact_run.py); the others run
    at the velocity level only, so a contact case is refused by its level there."""
    case_file = ROOT / "cases" / "joint_limit_hqp.toml"
    raw = tomllib.loads(case_file.read_text())
    raw.update(controller="null_space", transition="abrupt")
    raw["tasks"].append({"name": "touch", "type": "contact", "frame": "panda_link8"})
    raw["schedule"][0]["stack"].insert(0, ["touch"])
    with pytest.raises(CaseError, match=r"level: expected one of \['velocity'\]"):
        prepare(parse_case(raw, case_file))
