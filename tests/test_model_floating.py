"""Floating-base model (``RobotModel.from_urdf(path, floating=True)``) against Pinocchio.

References: Pinocchio's free flyer (``pin.buildModelFromUrdf(path, JointModelFreeFlyer())``)
at random states of Solo12, Go2 and G1 (example-robot-data), finite differences along the
Lie-group path for J̇v, and closed-form properties of SE(3) (round trips, unit norm).
The fixed-base model's own functions are checked against Pinocchio by tests/test_model.py;
here only what it gained (com, com_jacobian, integrate, difference, nv, mass).
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from analyzer.errors import ModelError
from analyzer.log.foxglove import resolve_mesh
from analyzer.model import RobotModel

ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-10  # model quantities against Pinocchio
LIE_TOL = 1e-12  # integrate / difference against Pinocchio
N_STATES = 3

# robot: (URDF in example-robot-data's robots folder, contact frames, a few other links)
ROBOTS = {
    "solo12": (
        "solo_description/robots/solo12.urdf",
        ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"),
        ("base_link", "FL_UPPER_LEG", "HR_LOWER_LEG"),
    ),
    "go2": (
        "go2_description/urdf/go2.urdf",
        ("FL_foot", "FR_foot", "RL_foot", "RR_foot"),
        ("base", "FL_thigh", "RR_calf"),
    ),
    "g1": (
        "g1_description/urdf/g1_29dof_rev_1_0.urdf",
        ("left_ankle_roll_link", "right_ankle_roll_link"),
        ("pelvis", "torso_link", "left_wrist_yaw_link", "right_rubber_hand"),
    ),
}


def robots_folder() -> Path:
    """example-robot-data's robots folder (the wheel ships no importable module)."""
    dist = importlib.metadata.distribution("example-robot-data")
    return Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))


def erd_urdf(relative: str) -> Path:
    return robots_folder() / relative


@pytest.fixture(scope="module", params=list(ROBOTS), ids=list(ROBOTS))
def robot(request):
    """(our floating model, Pinocchio's free-flyer model, frames to check) per robot."""
    relative, contacts, links = ROBOTS[request.param]
    path = erd_urdf(relative)
    model = RobotModel.from_urdf(path, floating=True)
    pm = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    return model, pm, contacts + links


def unit_quaternion(rng: np.random.Generator) -> np.ndarray:
    quat = rng.normal(size=4)
    return quat / np.linalg.norm(quat)


def random_q(model: RobotModel, rng: np.random.Generator) -> np.ndarray:
    """Random base pose (position within 1 m, unit quaternion) and joints in the limits."""
    joints = rng.uniform(model.lower, model.upper)
    return np.concatenate([rng.uniform(-1.0, 1.0, 3), unit_quaternion(rng), joints])


def states(model: RobotModel, seed: int = 0):
    """N_STATES random (q, v)."""
    rng = np.random.default_rng(seed)
    for _ in range(N_STATES):
        yield random_q(model, rng), rng.uniform(-2.0, 2.0, model.nv)


def num(x) -> np.ndarray:
    return np.array(ca.DM(x))


def vec(x) -> np.ndarray:
    return num(x).ravel()


# --------------------------------------------------------------------------------------
# Against Pinocchio's free flyer
# --------------------------------------------------------------------------------------


def test_dimensions_names_limits_and_mass(robot):
    model, pm, _ = robot
    assert model.floating is True
    assert (model.nq, model.nv) == (pm.nq, pm.nv)
    assert (model.nq, model.nv) == (7 + len(model.joint_names), 6 + len(model.joint_names))
    assert model.joint_names == tuple(pm.names[2:])  # universe, root_joint, joints
    np.testing.assert_array_equal(model.lower, pm.lowerPositionLimit[7:])
    np.testing.assert_array_equal(model.upper, pm.upperPositionLimit[7:])
    np.testing.assert_array_equal(model.velocity_limit, pm.velocityLimit[6:])
    np.testing.assert_array_equal(model.effort_limit, pm.effortLimit[6:])
    assert model.mass == pytest.approx(pin.computeTotalMass(pm), abs=1e-12)
    assert model.mass_matrix().size_in(0) == (model.nq, 1)
    assert model.bias_forces().size_in(1) == (model.nv, 1)


def test_kinematics_match_pinocchio(robot):
    model, pm, frames = robot
    data = pm.createData()
    for q, v in states(model):
        pin.forwardKinematics(pm, data, q, v, np.zeros(pm.nv))
        pin.updateFramePlacements(pm, data)
        pin.computeJointJacobians(pm, data, q)
        for frame in frames:
            fid = pm.getFrameId(frame)
            T = num(model.frame_pose(frame)(q))
            np.testing.assert_allclose(T, data.oMf[fid].homogeneous, rtol=0, atol=TOL)
            J = num(model.frame_jacobian(frame)(q))
            J_ref = pin.getFrameJacobian(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(J, J_ref, rtol=0, atol=TOL, err_msg=frame)
            acc = pin.getFrameClassicalAcceleration(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)
            got = vec(model.frame_jdot_qdot(frame)(q, v))
            np.testing.assert_allclose(got, acc.vector, rtol=0, atol=TOL, err_msg=frame)


def test_base_columns_of_the_jacobian_are_blkdiag_r(robot):
    """The root link's Jacobian: blkdiag(R, R) on the base columns, zero elsewhere."""
    model = robot[0]
    base = model.link_names[0]
    q, _ = next(states(model, seed=5))
    R = num(model.frame_pose(base)(q))[:3, :3]
    J = num(model.frame_jacobian(base)(q))
    want = np.zeros((6, model.nv))
    want[:3, :3], want[3:, 3:6] = R, R
    np.testing.assert_allclose(J, want, rtol=0, atol=1e-15)


def test_dynamics_match_pinocchio(robot):
    model, pm, _ = robot
    data = pm.createData()
    for q, v in states(model, seed=1):
        M = pin.crba(pm, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(num(model.mass_matrix()(q)), M, rtol=0, atol=TOL)
        h = pin.rnea(pm, data, q, v, np.zeros(pm.nv))
        np.testing.assert_allclose(vec(model.bias_forces()(q, v)), h, rtol=0, atol=TOL)
        g = pin.computeGeneralizedGravity(pm, data, q)
        np.testing.assert_allclose(vec(model.gravity()(q)), g, rtol=0, atol=TOL)


def test_com_and_its_jacobian_match_pinocchio(robot):
    model, pm, _ = robot
    data = pm.createData()
    for q, _ in states(model, seed=2):
        com = pin.centerOfMass(pm, data, q)
        np.testing.assert_allclose(vec(model.com()(q)), com, rtol=0, atol=TOL)
        J = pin.jacobianCenterOfMass(pm, data, q)
        np.testing.assert_allclose(num(model.com_jacobian()(q)), J, rtol=0, atol=TOL)


def test_gravity_is_the_weight_on_the_base(robot):
    """Independent of Pinocchio: the base's force rows of g are m g in base axes."""
    model, _, _ = robot
    q, _ = next(states(model, seed=6))
    R = num(model.frame_pose(model.link_names[0])(q))[:3, :3]
    g = vec(model.gravity()(q))
    np.testing.assert_allclose(g[:3], R.T @ np.array([0.0, 0.0, 9.81]) * model.mass, atol=1e-10)


# --------------------------------------------------------------------------------------
# J̇v along the Lie-group path (independent of Pinocchio)
# --------------------------------------------------------------------------------------


def test_jdot_qdot_is_the_derivative_of_j_v_along_the_path(robot):
    """d/dt [J(q ⊕ v t) v] at t = 0 (central difference, h = 1e-5 s) equals J̇v."""
    model, _, frames = robot
    step = model.integrate()
    h = 1e-5
    for q, v in states(model, seed=3):
        for frame in frames[:3]:
            jac = model.frame_jacobian(frame)
            after = num(jac(vec(step(q, v, h)))) @ v
            before = num(jac(vec(step(q, v, -h)))) @ v
            fd = (after - before) / (2 * h)
            got = vec(model.frame_jdot_qdot(frame)(q, v))
            np.testing.assert_allclose(got, fd, rtol=0, atol=1e-6 * max(1.0, abs(fd).max()))


def test_jacobian_is_the_derivative_of_the_pose_along_the_path(robot):
    """J v = d/dt of the frame origin (world) along q ⊕ v t (central difference)."""
    model, _, frames = robot
    step = model.integrate()
    h = 1e-6
    q, v = next(states(model, seed=4))
    for frame in frames[:3]:
        pose = model.frame_pose(frame)
        fd = (num(pose(vec(step(q, v, h))))[:3, 3] - num(pose(vec(step(q, v, -h))))[:3, 3]) / (
            2 * h
        )
        got = (num(model.frame_jacobian(frame)(q)) @ v)[:3]
        np.testing.assert_allclose(got, fd, rtol=0, atol=1e-7)


# --------------------------------------------------------------------------------------
# integrate / difference (SE(3) for the base)
# --------------------------------------------------------------------------------------


def twists(model: RobotModel, rng: np.random.Generator):
    """Velocities whose base rotation angle (x dt = 1) spans both branches and beyond pi."""
    for angle in (0.0, 1e-9, 1e-4, 9e-4, 1.1e-3, 0.3, 2.0, 3.5, 6.0):
        v = rng.uniform(-1.0, 1.0, model.nv)
        w = rng.normal(size=3)
        v[3:6] = angle * w / np.linalg.norm(w)
        yield v


def test_integrate_matches_pinocchio_and_keeps_a_unit_quaternion(robot):
    model, pm, _ = robot
    rng = np.random.default_rng(7)
    f = model.integrate()
    for v in twists(model, rng):
        q = random_q(model, rng)
        for dt in (1.0, 0.01):
            got = vec(f(q, v, dt))
            np.testing.assert_allclose(got, pin.integrate(pm, q, v * dt), rtol=0, atol=LIE_TOL)
            assert np.linalg.norm(got[3:7]) == pytest.approx(1.0, abs=1e-15)


def test_difference_matches_pinocchio_and_inverts_integrate(robot):
    model, pm, _ = robot
    rng = np.random.default_rng(8)
    diff, step = model.difference(), model.integrate()
    for v in twists(model, rng):
        q0 = random_q(model, rng)
        q1 = pin.integrate(pm, q0, v)
        got = vec(diff(q0, q1))
        np.testing.assert_allclose(got, pin.difference(pm, q0, q1), rtol=0, atol=LIE_TOL)
        np.testing.assert_allclose(vec(step(q0, got, 1.0)), q1, rtol=0, atol=LIE_TOL)
    for _ in range(N_STATES):  # two unrelated configurations
        q0, q1 = random_q(model, rng), random_q(model, rng)
        want = pin.difference(pm, q0, q1)
        np.testing.assert_allclose(vec(diff(q0, q1)), want, rtol=0, atol=LIE_TOL)
        flipped = q1.copy()
        flipped[3:7] *= -1.0  # the same orientation: the same difference
        np.testing.assert_allclose(vec(diff(q0, flipped)), want, rtol=0, atol=LIE_TOL)
    np.testing.assert_array_equal(vec(diff(q0, q0)), np.zeros(model.nv))


def test_functions_accept_symbols_and_are_named_floating(robot):
    model, _, frames = robot
    q = ca.SX.sym("q", model.nq)
    f = model.frame_pose(frames[0])
    assert isinstance(f(q), ca.SX)
    assert "floating" in f.name() and "floating" in model.com().name()
    assert model.integrate().name_in() == ["q", "dq", "dt"]
    assert model.difference().name_in() == ["q0", "q1"]


# --------------------------------------------------------------------------------------
# The fixed-base model's new functions
# --------------------------------------------------------------------------------------

FIXED = {"planar3": ROOT / "robots" / "planar3.urdf", "panda": ROOT / "robots" / "panda.urdf"}


@pytest.mark.parametrize("name", list(FIXED))
def test_fixed_base_com_integrate_difference(name):
    path = FIXED[name]
    model = RobotModel.from_urdf(path)
    pm = pin.buildModelFromUrdf(str(path))
    assert pm.nq == pm.nv == model.nq  # no continuous joints: q is Pinocchio's q
    data = pm.createData()
    assert model.floating is False and model.nv == model.nq
    assert model.mass == pytest.approx(pin.computeTotalMass(pm), abs=1e-12)
    rng = np.random.default_rng(9)
    for _ in range(N_STATES):
        q, q1 = rng.uniform(model.lower, model.upper, (2, model.nq))
        v = rng.uniform(-2.0, 2.0, model.nv)
        np.testing.assert_allclose(vec(model.com()(q)), pin.centerOfMass(pm, data, q), atol=TOL)
        J = pin.jacobianCenterOfMass(pm, data, q)
        np.testing.assert_allclose(num(model.com_jacobian()(q)), J, rtol=0, atol=TOL)
        np.testing.assert_array_equal(vec(model.integrate()(q, v, 0.01)), q + v * 0.01)
        np.testing.assert_array_equal(vec(model.difference()(q, q1)), q1 - q)


@pytest.mark.parametrize("name", list(FIXED))
def test_fixed_base_default_is_unchanged_by_the_flag(name):
    """``floating=False`` is the default and builds the very same expressions."""
    default, explicit = RobotModel.from_urdf(FIXED[name]), RobotModel.from_urdf(FIXED[name], False)
    frame = default.leaf_frame_names[-1]
    for a, b in (
        (default.mass_matrix(), explicit.mass_matrix()),
        (default.frame_jdot_qdot(frame), explicit.frame_jdot_qdot(frame)),
    ):
        assert a.serialize() == b.serialize()
    assert "floating" not in default.mass_matrix().name()


# --------------------------------------------------------------------------------------
# The URDF reader on example-robot-data
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(ROBOTS))
def test_every_mesh_resolves_next_to_the_urdf(name):
    """``package://example-robot-data/robots/...`` resolves in the wheel's share folder."""
    path = erd_urdf(ROBOTS[name][0])
    model = RobotModel.from_urdf(path)
    meshes = [v.mesh for v in model.visuals if v.mesh is not None]
    assert meshes and all(m.startswith("package://") for m in meshes)
    assert [m for m in meshes if resolve_mesh(m, path.parent) is None] == []


def test_talos_is_refused_on_its_first_mimic_joint():
    """The mirrored mesh scale (1, -1, 1) passes; the <mimic> joints stop the read."""
    with pytest.raises(ModelError, match=r"joint 'gripper_left_inner_double_joint' <mimic>"):
        RobotModel.from_urdf(erd_urdf("talos_data/robots/talos_reduced.urdf"), floating=True)


MIRRORED = """<robot name="mirror">
  <link name="base"><visual><geometry>{shape}</geometry></visual></link>
</robot>"""


def test_mirrored_mesh_scale_is_read_and_negative_box_refused(tmp_path):
    urdf = tmp_path / "mirror.urdf"
    urdf.write_text(MIRRORED.format(shape='<mesh filename="m.stl" scale="1 -1 1"/>'))
    (visual,) = RobotModel.from_urdf(urdf).visuals
    assert visual.size == (1.0, -1.0, 1.0)
    urdf.write_text(MIRRORED.format(shape='<box size="1 -1 1"/>'))
    with pytest.raises(ModelError, match="sizes >= 0"):
        RobotModel.from_urdf(urdf)
