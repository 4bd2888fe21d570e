"""Torque-level runs with contact tasks (issue 22): the shipped ``solo12_stand`` case end
to end (forces, whole-body dynamics, feet, log, metrics), a fixed-base contact run, the
fallback of a failed contact step, the refusals that remain, and the shipped
``solo12_lift_foot_abrupt`` (a contact removed and put back while its foot swings) and
``g1_single_support_abrupt`` (surface contacts, single support).

References: Pinocchio (``pin.rnea`` for M v̇ + h, LOCAL_WORLD_ALIGNED frame Jacobians,
``pin.computeCentroidalMomentumTimeVariation``: Σ f + m g = dḣ_G.linear and
Σ (p_i − c) × f_i = dḣ_G.angular), the robot's total mass, and hand-computed friction
margins. v̇ of a step is recomputed from the logged velocities: the plant's semi-implicit
Euler gives v_{k+1} = v_k + v̇_k dt exactly.
"""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import analyzer
from analyzer.case import parse_case
from analyzer.errors import CaseError
from analyzer.log.schemas import OPTIONAL_TOPICS
from analyzer.model.paths import resolve_robot
from analyzer.simulation import prepare, run_prepared
from analyzer.simulation.contact_columns import dynamics_residual, friction_margin
from analyzer.simulation.fallback import BRAKE_RATE, contact_fallback

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "cases" / "solo12_stand.toml"
FEET = {"contact_fl": "FL_FOOT", "contact_fr": "FR_FOOT", "contact_hl": "HL_FOOT"}
FEET["contact_hr"] = "HR_FOOT"
STEPS = 1001


@pytest.fixture(scope="module")
def pin_solo():
    path = resolve_robot("example-robot-data:solo12", None)
    model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    return model, model.createData()


@pytest.fixture(scope="module")
def stand(tmp_path_factory):
    """The shipped stand shortened to 1 s (it lasts 5 s)."""
    out = tmp_path_factory.mktemp("stand")
    case = parse_case(_stand_raw(duration=1.0), CASE)
    return analyzer.run(case, out, figures=False), out / "solo12_stand" / "run.mcap"


def frame_drift(qs, model, data, frames) -> float:
    """The largest distance (m, ∞-norm) of the ``frames`` from their position at ``qs[0]``
    over the configurations ``qs``, by Pinocchio."""
    positions = []
    for qk in qs:
        pin.framesForwardKinematics(model, data, qk)
        positions.append([data.oMf[model.getFrameId(f)].translation.copy() for f in frames])
    positions = np.array(positions)
    return float(np.abs(positions - positions[0]).max())


def accelerations(run) -> np.ndarray:
    """(K - 1, nv) v̇ of each step but the last, from the logged velocities."""
    return np.diff(run.dq, axis=0) / run.data.case["dt"]


def rnea_residual(
    run, k: int, dv: np.ndarray, model, data, feet: dict[str, str] = FEET
) -> tuple[np.ndarray, np.ndarray]:
    """(M v̇ + h, M v̇ + h − Sᵀτ − Σ Jᵀ [f; τ_c]) of step k by ``pin.rnea`` and the contact
    frames' LOCAL_WORLD_ALIGNED Jacobians (``feet``: contact name -> frame), from the logged
    q, dq, τ, forces and (surface contacts) torques about the frame origins."""
    q, v = run.q[k], run.dq[k]
    rnea = pin.rnea(model, data, q, v, dv).copy()
    r = rnea.copy()
    r[6:] -= run.command[k]
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    for name, frame in feet.items():
        J = pin.getFrameJacobian(model, data, model.getFrameId(frame), pin.LOCAL_WORLD_ALIGNED)
        c = run.contacts[name]
        r -= J[:3].T @ c.force[k]
        if c.torque is not None:
            r -= J[3:].T @ c.torque[k]
    return rnea, r


def test_stand_no_failure_feet_fixed_command_width(stand, pin_solo):
    run, _ = stand
    model, data = pin_solo
    assert run.solver.found.all() and run.q.shape == (STEPS, 19)
    assert run.command.shape == (STEPS, 12)  # the actuated joints' τ, not nv
    assert frame_drift(run.q[::10], model, data, FEET.values()) < 1e-6


def test_stand_forces_carry_the_weight(stand, pin_solo):
    """Σ f = m g and the centroidal identities of Pinocchio at every step; each foot
    carries a quarter of the weight (the stance is symmetric up to the CoM's offset)."""
    run, _ = stand
    model, data = pin_solo
    mass = pin.computeTotalMass(model)
    weight = mass * 9.81
    forces = np.stack([run.contacts[name].force for name in FEET], axis=1)  # (K, 4, 3)
    total = forces.sum(axis=1)
    np.testing.assert_allclose(total, np.tile([0.0, 0.0, weight], (STEPS, 1)), atol=1e-6)
    np.testing.assert_allclose(forces[:, :, 2], weight / 4, atol=1e-5)  # 6.131 N
    a = accelerations(run)
    for k in range(0, STEPS - 1, 50):
        q, v = run.q[k], run.dq[k]
        pin.computeCentroidalMomentumTimeVariation(model, data, q, v, a[k])
        pin.framesForwardKinematics(model, data, q)
        c = pin.centerOfMass(model, data, q)
        feet = [data.oMf[model.getFrameId(f)].translation for f in FEET.values()]
        np.testing.assert_allclose(
            total[k] + mass * model.gravity.linear, data.dhg.linear, atol=1e-6
        )
        moment = sum(np.cross(p - c, f) for p, f in zip(feet, forces[k], strict=True))
        np.testing.assert_allclose(moment, data.dhg.angular, atol=1e-6)
    for name in FEET:
        c = run.contacts[name]
        assert c.active.all() and (c.activation == 1.0).all() and c.torque is None
        assert np.all(c.friction_margin > 0.0)  # strictly inside the cone


def test_stand_dynamics_residual_with_rnea(stand, pin_solo):
    """M v̇ + h − Sᵀτ − Σ Jᵀ f recomputed by Pinocchio from the logged q, dq, τ, f: at most
    1e-9 of the largest generalized force (qpOASES's accuracy on the cold first step),
    and the logged residual (the loop's model functions) agrees with it."""
    run, _ = stand
    model, data = pin_solo
    a = accelerations(run)
    worst = np.zeros(STEPS - 1)
    for k in range(STEPS - 1):
        rnea, r = rnea_residual(run, k, a[k], model, data)
        worst[k] = np.abs(r).max()
        assert worst[k] <= 1e-9 * np.abs(rnea).max(), k
    np.testing.assert_allclose(run.data.dynamics_residual[:-1], worst, rtol=0, atol=1e-11)
    assert run.metrics["contacts"]["dynamics_residual_max"] == pytest.approx(
        run.data.dynamics_residual.max(), rel=0, abs=0
    )


def test_stand_log_and_metrics_read_back(stand):
    from log_helpers import decoded_messages

    run, path = stand
    messages = decoded_messages(path, ["/analyzer/contacts"])
    assert len(messages) == STEPS
    schema = OPTIONAL_TOPICS["contacts"].schema
    for _, _, m in messages[:: STEPS // 10]:
        assert set(schema["required"]) <= set(m)
        assert [c["name"] for c in m["contacts"]] == list(FEET)
        for c in m["contacts"]:
            assert set(schema["properties"]["contacts"]["items"]["required"]) <= set(c)
            assert len(c["force"]) == 3 and "torque" not in c
    states = decoded_messages(path, ["/analyzer/state"])
    assert {len(m["command"]) for _, _, m in states} == {12}
    back = analyzer.read_run(path)
    for name in FEET:
        np.testing.assert_array_equal(back.contacts[name].force, run.contacts[name].force)
        np.testing.assert_array_equal(back.contacts[name].active, run.contacts[name].active)
    np.testing.assert_array_equal(back.data.dynamics_residual, run.data.dynamics_residual)
    assert back.metrics["contacts"] == run.metrics["contacts"]
    margins = [run.metrics["contacts"]["contacts"][n]["friction_margin_min"] for n in FEET]
    assert min(margins) > 0.0
    np.testing.assert_array_equal(back.data.joint_command, run.command)


def _segment_distance(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    s = np.clip((x - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return float(np.linalg.norm(x - (a + s * (b - a))))


def test_stand_positions_and_com_are_pinocchios(stand, pin_solo):
    """The logged contact positions and CoM are the frame placements and
    ``pin.centerOfMass`` at the logged q, and read back unchanged."""
    run, path = stand
    model, data = pin_solo
    assert run.com.shape == (STEPS, 3)
    for k in range(0, STEPS, 50):
        pin.framesForwardKinematics(model, data, run.q[k])
        np.testing.assert_allclose(run.com[k], pin.centerOfMass(model, data, run.q[k]), atol=1e-12)
        for name, frame in FEET.items():
            foot = data.oMf[model.getFrameId(frame)].translation
            np.testing.assert_allclose(run.contacts[name].position[k], foot, atol=1e-12)
    back = analyzer.read_run(path)
    np.testing.assert_array_equal(back.com, run.com)
    for name in FEET:
        np.testing.assert_array_equal(back.contacts[name].position, run.contacts[name].position)


def test_stand_support_margin_is_the_distance_to_the_nearest_foot_edge(stand, pin_solo):
    """Four point feet: the support polygon is the feet's rectangle (FL, FR, HR, HL
    around it); the margin is the distance from the CoM's xy (Pinocchio) to its nearest
    edge, the CoM inside (every edge's cross product positive)."""
    run, _ = stand
    model, data = pin_solo
    margin = run.support_margin
    assert margin.shape == (STEPS,) and np.isfinite(margin).all()
    order = ["FL_FOOT", "FR_FOOT", "HR_FOOT", "HL_FOOT"]
    for k in range(0, STEPS, 50):
        pin.framesForwardKinematics(model, data, run.q[k])
        c = pin.centerOfMass(model, data, run.q[k])[:2]
        feet = [data.oMf[model.getFrameId(f)].translation[:2] for f in order]
        edges = list(zip(feet, feet[1:] + feet[:1], strict=True))
        crosses = [np.cross(np.append(b - a, 0), np.append(c - a, 0))[2] for a, b in edges]
        assert max(crosses) < 0 or min(crosses) > 0  # inside (clockwise order here)
        expected = min(_segment_distance(c, a, b) for a, b in edges)
        assert margin[k] == pytest.approx(expected, abs=1e-9) and margin[k] > 0.1
    m = run.metrics["contacts"]
    assert m["support_margin_min"] == float(margin.min())
    assert m["support_margin_min_t"] == float(run.t[int(np.argmin(margin))])


TOKEN = re.compile(r"\.(\w+)|\[(-?\d+)\]|(\[:\])|\{(\w+)==(?:\"([^\"]*)\"|'([^']*)')\}")


def message_path(path: str, message: dict) -> list:
    """The values of a Foxglove message path (the subset the layouts use: fields,
    indices, ``[:]`` slices and ``{field=="value"}`` filters) in one decoded message.

    Raises:
        KeyError, IndexError: a field or index the message does not have.
    """
    topic = path.split(".")[0]
    rest, values, pos = path[len(topic) :], [message], 0
    while pos < len(rest):
        m = TOKEN.match(rest, pos)
        assert m, f"unsupported message path {path!r} at {rest[pos:]!r}"
        field, index, sliced, key = m.group(1), m.group(2), m.group(3), m.group(4)
        if field:
            values = [v[field] for v in values]
        elif index is not None:
            values = [v[int(index)] for v in values]
        elif sliced:
            values = [e for v in values for e in v]
        else:
            wanted = m.group(5) if m.group(5) is not None else m.group(6)
            values = [v for v in values if v[key] == wanted]
        pos = m.end()
    return values


def test_message_path_evaluator():
    msg = {"a": [{"n": "x", "f": [1, 2, 3]}, {"n": 'y"', "f": [4, 5, 6]}], "b": 7}
    assert message_path("/t.b", msg) == [7]
    assert message_path('/t.a[:]{n=="x"}.f[2]', msg) == [3]
    assert message_path("/t.a[:]{n=='y\"'}.f[0]", msg) == [4]
    assert message_path("/t.a[1].f[-1]", msg) == [6]
    with pytest.raises(KeyError):
        message_path("/t.c", msg)


def test_run_layout_plots_each_contact_normal_force(stand):
    """The run folder's layout.json: valid JSON, every panel in the tree, every topic it
    shows in the run's MCAP (the ``mcap`` reader), every plotted path a number in the
    messages, one series per contact equal to its logged normal force."""
    from log_helpers import decoded_messages

    from analyzer.log.layout import CONTACT_FORCE_PANEL

    run, path = stand
    layout = json.loads((path.parent / "layout.json").read_text())

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])
    messages = decoded_messages(path)
    by_topic: dict[str, list[dict]] = {}
    for topic, _, m in messages:
        by_topic.setdefault(topic, []).append(m)
    for cfg in layout["configById"].values():
        shown = [cfg.get("topicPath"), cfg.get("topicToRender"), *cfg.get("topics", {})]
        assert {t for t in shown if t} <= set(by_topic)
        for p in cfg.get("paths", []):
            topic = p["value"].split(".")[0]
            (value,) = message_path(p["value"], by_topic[topic][0])
            assert isinstance(value, float | int), p["value"]
    series = layout["configById"][CONTACT_FORCE_PANEL]["paths"]
    assert [s["label"] for s in series] == list(FEET)
    contacts = by_topic["/analyzer/contacts"]
    assert len(contacts) == STEPS
    for s in series:
        fz = [message_path(s["value"], m)[0] for m in contacts]
        np.testing.assert_array_equal(fz, run.contacts[s["label"]].force[:, 2])


def test_a_fixed_base_contact_run():
    """A contact on a fixed base (panda_link8 held at the torque level): it runs, the link
    stays, the dynamics rows hold (no unactuated rows: τ = M v̇ + h − Jᵀ f)."""
    case_file = ROOT / "cases" / "joint_limit_hqp.toml"
    raw = tomllib.loads(case_file.read_text())
    raw.update(name="panda_touch", duration=0.05)
    raw["tasks"].append({"name": "touch", "type": "contact", "frame": "panda_link8"})
    raw["schedule"] = raw["schedule"][:1]
    raw["schedule"][0]["stack"].insert(0, ["touch"])
    res = run_prepared(prepare(parse_case(raw, case_file)), None, progress=False, figures=False)
    run = res.run
    assert res.failed_steps == 0 and run.command.shape == (res.steps, 7)
    value = run.tasks["touch"].value
    assert np.abs(value - value[0]).max() < 1e-6
    assert np.nanmax(run.dynamics_residual) < 1e-8
    assert run.contacts["touch"].active.all()


def test_contact_fallback_brake_and_hold():
    rng = np.random.default_rng(3)
    B = rng.normal(size=(8, 8))
    M, h, dq = B @ B.T + 8 * np.eye(8), rng.normal(size=8), rng.normal(size=8)
    u, tau = contact_fallback("brake", dq, np.zeros(8), np.zeros(2), M, h, 2)
    np.testing.assert_allclose(u, -BRAKE_RATE * dq)
    np.testing.assert_allclose(tau, (M @ u + h)[6:])
    last_u, last_tau = rng.normal(size=8), rng.normal(size=2)
    u, tau = contact_fallback("hold", dq, last_u, last_tau, M, h, 2)
    np.testing.assert_array_equal(u, last_u)
    np.testing.assert_array_equal(tau, last_tau)


def test_friction_margin_and_residual_by_hand():
    assert friction_margin(np.array([3.0, 4.0, 20.0]), np.array([0.0, 0.0, 1.0]), 0.5) == 5.0
    n = np.array([0.0, 1.0, 0.0])  # a wall: the normal along y
    assert friction_margin(np.array([0.0, 10.0, -1.0]), n, 0.2) == pytest.approx(1.0)
    M, h = np.diag([2.0, 3.0, 4.0]), np.array([1.0, 1.0, 1.0])
    J, f = np.array([[1.0, 0.0, 1.0]]), np.array([2.0])
    dv, tau = np.array([1.0, 0.0, 0.5]), np.array([1.0, 1.0])
    # M dv + h = [3, 1, 3]; minus [0, 1, 1] and Jᵀ f = [2, 0, 2]: [1, 0, 0]
    assert dynamics_residual(M, h, dv, tau, [(J, f)]) == 1.0


def _stand_raw(**top) -> dict:
    raw = tomllib.loads(CASE.read_text())
    raw.update(top)
    return raw


def test_refusals_that_remain():
    raw = _stand_raw()
    raw["tasks"] = [t for t in raw["tasks"] if t["type"] != "contact"]
    raw["schedule"][0]["stack"] = [["com"], ["posture"]]
    with pytest.raises(CaseError) as err:  # no contact: the base rows cannot be met
        prepare(parse_case(raw, CASE), codegen=False)
    assert err.value.key == "level" and "no contact task" in err.value.expected
    with pytest.raises(CaseError) as err:  # rk4 on the group
        prepare(parse_case(_stand_raw(integrator="rk4"), CASE), codegen=False)
    assert err.value.key == "integrator"
    case_file = ROOT / "cases" / "joint_limit_hqp.toml"
    raw = tomllib.loads(case_file.read_text())
    raw.update(controller="null_space", transition="abrupt")
    raw["tasks"].append({"name": "touch", "type": "contact", "frame": "panda_link8"})
    raw["schedule"][0]["stack"].insert(0, ["touch"])
    with pytest.raises(CaseError) as err:  # the other controllers: velocity level only
        prepare(parse_case(raw, case_file), codegen=False)
    assert err.value.key == "level"


def test_a_failed_contact_step_brakes_and_logs_no_forces(pin_solo):
    """A failed step with contacts: v̇ = −k_b v drives the plant, the logged τ is the
    actuated rows of M v̇ + h (pin.rnea), the forces and the residual are NaN."""
    from analyzer.controllers import StepResult

    setup = prepare(parse_case(_stand_raw(name="stand_fail", duration=0.01), CASE))
    solve, calls = setup.controller.step, []

    def failing(inp):
        calls.append(inp.t)
        if len(calls) == 5:
            return StepResult(np.full(18, np.nan), found=False, status="injected")
        return solve(inp)

    setup.controller.step = failing
    res = run_prepared(setup, None, progress=False, figures=False)
    run, k = res.run, 4
    assert res.failed_steps == 1 and not run.found[k]
    model, data = pin_solo
    dv = np.diff(run.dq, axis=0)[k] / 0.001
    np.testing.assert_allclose(dv, -BRAKE_RATE * run.dq[k], atol=1e-9)
    tau = pin.rnea(model, data, run.q[k], run.dq[k], dv)[6:]
    np.testing.assert_allclose(run.command[k], tau, atol=1e-8)
    assert np.isnan(run.contacts["contact_fl"].force[k]).all()
    assert np.isnan(run.dynamics_residual[k]) and np.isfinite(run.dynamics_residual[k + 1])


@pytest.fixture(scope="module")
def short_stand(tmp_path_factory):
    """A 0.05 s solo12_stand run written to a run folder (run, run.mcap)."""
    raw = tomllib.loads(CASE.read_text())
    raw.update(duration=0.05)
    out = tmp_path_factory.mktemp("short_stand")
    res = run_prepared(prepare(parse_case(raw, CASE)), out, progress=False, figures=False)
    return analyzer.Run(res.run, {}), out / "solo12_stand" / "run.mcap"


def test_scene_draws_each_contact_force_as_an_arrow(short_stand, pin_solo):
    """Per /tf message, one arrow per foot on /scene: tail at the foot (Pinocchio), length
    |f| * FORCE_ARROW_SCALE, +x axis along f / |f| (f from /analyzer/contacts)."""
    from log_helpers import decoded_messages

    from analyzer.log.foxglove import FORCE_ARROW_SCALE

    run, path = short_stand
    model, data = pin_solo
    msgs = decoded_messages(path, ["/scene", "/tf", "/analyzer/contacts"])
    forces = {ns: m for topic, ns, m in msgs if topic == "/analyzer/contacts"}
    tf_times = [ns for topic, ns, _ in msgs if topic == "/tf"]
    updates = [(ns, m) for topic, ns, m in msgs[1:] if topic == "/scene"]  # after the robot
    assert [ns for ns, _ in updates] == tf_times and len(tf_times) >= 5
    steps = {round(t * 1e9): k for k, t in enumerate(run.t)}
    for ns, m in updates:
        arrows = {e["id"]: e for e in m["entities"]}
        assert set(arrows) == {f"contact_force/{name}" for name in FEET}
        pin.framesForwardKinematics(model, data, run.q[steps[ns]])
        by_name = {c["name"]: np.array(c["force"]) for c in forces[ns]["contacts"]}
        for name, frame in FEET.items():
            e = arrows[f"contact_force/{name}"]
            assert e["frame_id"] == "world"
            (a,) = e["arrows"]
            f = by_name[name]
            length = a["shaft_length"] + a["head_length"]
            assert abs(length - np.linalg.norm(f) * FORCE_ARROW_SCALE) < 1e-9
            p, o = a["pose"]["position"], a["pose"]["orientation"]
            quat = pin.Quaternion(
                o.get("w", 0.0), o.get("x", 0.0), o.get("y", 0.0), o.get("z", 0.0)
            )
            direction = quat.toRotationMatrix()[:, 0]
            np.testing.assert_allclose(direction, f / np.linalg.norm(f), atol=1e-9)
            foot = data.oMf[model.getFrameId(frame)].translation
            np.testing.assert_allclose([p["x"], p["y"], p["z"]], foot, atol=1e-9)


def test_force_update_deletes_the_arrows_of_removed_contacts():
    from foxglove.messages import SceneUpdate

    from analyzer.log.foxglove import FORCE_ARROW_SCALE, force_update
    from analyzer.log.reader import protobuf_class

    schema = SceneUpdate.get_schema()
    decode = protobuf_class(schema.name, schema.data).FromString
    u = decode(force_update(7, {"a": ((1.0, 2.0, 3.0), (0.0, 0.0, -20.0))}, ["b"]).encode())
    assert [d.id for d in u.deletions] == ["contact_force/b"]
    assert u.deletions[0].timestamp.nanos == 7
    (arrow,) = u.entities[0].arrows
    assert abs(arrow.shaft_length + arrow.head_length - 20.0 * FORCE_ARROW_SCALE) < 1e-12
    R = pin.Quaternion(
        arrow.pose.orientation.w,
        arrow.pose.orientation.x,
        arrow.pose.orientation.y,
        arrow.pose.orientation.z,
    ).toRotationMatrix()
    np.testing.assert_allclose(R[:, 0], [0.0, 0.0, -1.0], atol=1e-12)


def test_dataframe_has_the_contact_columns(short_stand):
    pytest.importorskip("pandas")
    run, _ = short_stand
    df = run.to_dataframe()
    for name in FEET:
        for i, a in enumerate("xyz"):
            np.testing.assert_array_equal(
                df[f"contact.{name}.f{a}"], run.contacts[name].force[:, i]
            )
        np.testing.assert_array_equal(
            df[f"contact.{name}.activation"], run.contacts[name].activation
        )
        assert f"contact.{name}.tx" not in df
        for i, a in enumerate("xyz"):
            np.testing.assert_array_equal(
                df[f"contact.{name}.p{a}"], run.contacts[name].position[:, i]
            )
    for i, a in enumerate("xyz"):
        np.testing.assert_array_equal(df[f"com.{a}"], run.com[:, i])


LIFT = ROOT / "cases" / "solo12_lift_foot_abrupt.toml"


@pytest.fixture(scope="module")
def lift():
    return analyzer.run(LIFT)


@pytest.mark.slow
def test_lift_foot_stance_swing_and_forces(lift, pin_solo):
    """The shipped ``solo12_lift_foot_abrupt`` (6001 steps, ~12 s): the HR contact removed
    over 2-4 s while its foot goes 3 cm up and back. The stance feet stay within 1e-6 m,
    HR lifts ≥ 2.9 cm and is back within 1e-5 m when its contact returns, its force is 0
    while removed and carries weight after; Σ f = m g where the CoM and the legs rest."""
    run = lift
    model, data = pin_solo
    t = run.t
    assert run.solver.found.all() and run.q.shape == (6001, 19)
    feet = []
    for qk in run.q:
        pin.framesForwardKinematics(model, data, qk)
        feet.append([data.oMf[model.getFrameId(f)].translation.copy() for f in FEET.values()])
    feet = np.array(feet)  # (K, 4, 3): FL, FR, HL, HR
    assert np.abs(feet[:, :3] - feet[0, :3]).max() < 1e-6
    rise = feet[:, 3, 2] - feet[0, 3, 2]
    assert rise.max() >= 0.029
    back = np.searchsorted(t, 4.0 - 1e-9)
    assert np.abs(feet[back, 3] - feet[0, 3]).max() < 1e-5
    hr = run.contacts["contact_hr"]
    removed = (t > 2.0 - 1e-9) & (t < 4.0 - 1e-9)  # the steps of 2.0 s to 3.999 s
    assert not hr.active[removed].any() and hr.active[~removed].all()
    assert np.all(hr.force[removed] == 0.0)
    assert np.all(hr.force[~removed & (t > 2.0), 2] > 0.0)
    weight = pin.computeTotalMass(model) * 9.81
    total = sum(run.contacts[name].force for name in FEET)
    rest = ((t >= 1.75) & (t < 2.0)) | (t >= 4.25)  # the CoM settled, the foot down
    np.testing.assert_allclose(total[rest], np.tile([0, 0, weight], (rest.sum(), 1)), atol=1e-6)


@pytest.mark.slow
def test_lift_foot_dynamics_residual_and_force_jumps(lift, pin_solo):
    """M v̇ + h − Sᵀτ − Σ Jᵀ f by ``pin.rnea`` within 1e-9 of the generalized forces every
    20 steps; the contacts' largest force jump is inside the event windows (the HR
    contact's removal at 2 s or its return at 4 s), ≥ 10 times the largest outside."""
    run = lift
    model, data = pin_solo
    a = accelerations(run)
    for k in range(0, len(a), 20):
        rnea, r = rnea_residual(run, k, a[k], model, data)
        assert np.abs(r).max() <= 1e-9 * np.abs(rnea).max(), k
    for name in FEET:
        jump = run.metrics["contacts"]["contacts"][name]["max_force_jump"]
        assert jump["inside_t"] in (pytest.approx(2.0), pytest.approx(4.0))
        assert jump["inside"] > 10 * jump["outside"]
    hr = run.contacts["contact_hr"].force
    at_events = max(np.abs(hr[k] - hr[k - 1]).max() for k in (2000, 4000))
    assert run.metrics["contacts"]["contacts"]["contact_hr"]["max_force_jump"]["inside"] == (
        pytest.approx(at_events, rel=1e-12)
    )


@pytest.mark.slow
def test_lift_foot_support_margin(lift):
    """Positive on three feet (the CoM moved 3 cm towards the FL-FR-HL triangle: about
    3 cm from its FR-HL edge) and smaller there than on four feet; the minimum of the run
    is in the 3-foot stance."""
    t, margin = lift.t, lift.support_margin
    three = (t > 2.0 - 1e-9) & (t < 4.0 - 1e-9)
    four = (t >= 1.0) & (t < 2.0 - 1e-9)  # the CoM settled, before the contact is removed
    assert np.isfinite(margin).all()
    assert margin[three].min() > 0.02 and margin[three].max() < margin[four].min()
    m = lift.metrics["contacts"]
    assert 2.0 - 1e-9 < m["support_margin_min_t"] < 4.0
    assert m["support_margin_min"] == pytest.approx(margin[three].min(), rel=0, abs=0)


@pytest.mark.slow
def test_g1_single_support():
    """The shipped ``g1_single_support_abrupt`` (2501 steps at 2 ms): two surface contacts,
    the CoM over the left sole, the right contact removed over 2.2-3.6 s while a
    frame_position task holds the foot. No failed step, both soles within 2e-6 m, the right
    force 0 while removed and carrying weight after, Σ f = m g once settled (t ≥ 4.3 s),
    the dynamics residual by ``pin.rnea`` within 1e-8 of the generalized forces."""
    model = pin.buildModelFromUrdf(
        str(resolve_robot("example-robot-data:g1", None)), pin.JointModelFreeFlyer()
    )
    data = model.createData()
    run = analyzer.run(ROOT / "cases" / "g1_single_support_abrupt.toml")
    t, soles = run.t, {"contact_left": "left_ankle_roll_link"}
    soles["contact_right"] = "right_ankle_roll_link"
    assert run.solver.found.all() and run.q.shape == (2501, 36)
    assert frame_drift(run.q[::10], model, data, soles.values()) < 2e-6
    right = run.contacts["contact_right"]
    removed = (t > 2.2 - 1e-9) & (t < 3.6 - 1e-9)
    assert not right.active[removed].any() and right.active[~removed].all()
    assert np.all(right.force[removed] == 0.0) and np.all(right.torque[removed] == 0.0)
    assert np.all(right.force[t > 3.6 - 1e-9, 2] > 0.0)
    total = run.contacts["contact_left"].force + right.force
    weight = pin.computeTotalMass(model) * 9.81  # 327.08 N
    np.testing.assert_allclose(
        total[t >= 4.3], np.tile([0, 0, weight], ((t >= 4.3).sum(), 1)), atol=1e-6
    )
    a = accelerations(run)
    for k in range(0, len(a), 20):
        rnea, r = rnea_residual(run, k, a[k], model, data, soles)
        assert np.abs(r).max() <= 1e-8 * np.abs(rnea).max(), k
    # the support margin over the left sole alone (0.1 m x 0.05 m, sides along x and y):
    # the CoM's distance to the rectangle's nearest side, from Pinocchio, inside it
    margin = run.support_margin
    for k in np.flatnonzero(removed)[::25]:
        pin.framesForwardKinematics(model, data, run.q[k])
        c = pin.centerOfMass(model, data, run.q[k])[:2]
        p = data.oMf[model.getFrameId("left_ankle_roll_link")].translation[:2]
        sides = np.array([0.05, 0.025]) - np.abs(c - p)
        assert sides.min() > 0.0
        assert margin[k] == pytest.approx(sides.min(), abs=1e-9)
    assert run.metrics["contacts"]["support_margin_min"] > 0.0
