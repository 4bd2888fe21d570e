"""Symbolic model (analyzer.model) against Pinocchio, finite differences and bad URDFs."""

from __future__ import annotations

import time
from dataclasses import FrozenInstanceError
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from analyzer.errors import ModelError
from analyzer.model import RobotModel, Visual

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
URDFS = {
    "planar3": ROOT / "robots" / "planar3.urdf",
    "panda": ROOT / "robots" / "panda.urdf",
    "gripper_arm": DATA / "gripper_arm.urdf",
    "branching_tree": DATA / "branching_tree.urdf",
}
N_CONFIGS = 30
TOL = 1e-9


@pytest.fixture(scope="module", params=list(URDFS), ids=list(URDFS))
def pair(request):
    """(our model, Pinocchio model) for one URDF."""
    path = URDFS[request.param]
    return RobotModel.from_urdf(path), pin.buildModelFromUrdf(str(path))


def pin_config(pm: pin.Model, q: np.ndarray) -> np.ndarray:
    """Pinocchio configuration of our q: a continuous joint is (cos q, sin q) there."""
    out: list[float] = []
    for joint, qi in zip(pm.joints[1:], q, strict=True):
        out += [np.cos(qi), np.sin(qi)] if joint.nq == 2 else [qi]
    return np.array(out)


def samples(model: RobotModel, seed: int = 0):
    """N_CONFIGS random (q, dq); q within finite limits, else within +-pi."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.lower), model.lower, -np.pi)
    hi = np.where(np.isfinite(model.upper), model.upper, np.pi)
    for _ in range(N_CONFIGS):
        yield rng.uniform(lo, hi), rng.uniform(-2.0, 2.0, model.nq)


def num(x) -> np.ndarray:
    return np.array(ca.DM(x))


# --------------------------------------------------------------------------------------
# Against Pinocchio
# --------------------------------------------------------------------------------------


def test_names_and_limits_match_pinocchio(pair):
    model, pm = pair
    assert model.joint_names == tuple(pm.names[1:])
    assert model.nq == pm.nv
    for i, joint in enumerate(pm.joints[1:]):
        assert model.velocity_limit[i] == pytest.approx(pm.velocityLimit[joint.idx_v])
        assert model.effort_limit[i] == pytest.approx(pm.effortLimit[joint.idx_v])
        if joint.nq == 1:
            assert model.lower[i] == pytest.approx(pm.lowerPositionLimit[joint.idx_q])
            assert model.upper[i] == pytest.approx(pm.upperPositionLimit[joint.idx_q])
        else:  # continuous joint
            assert model.lower[i] == -np.inf and model.upper[i] == np.inf
    for frame in model.frame_names:
        assert pm.existFrame(frame), frame
    body_frames = {f.name for f in pm.frames if f.type == pin.FrameType.BODY}
    assert set(model.link_names) == body_frames


def test_kinematics_match_pinocchio(pair):
    model, pm = pair
    data = pm.createData()
    fns = {
        f: (model.frame_pose(f), model.frame_jacobian(f), model.frame_jdot_qdot(f))
        for f in model.frame_names
    }
    zero = np.zeros(pm.nv)
    for q, dq in samples(model):
        qp = pin_config(pm, q)
        pin.forwardKinematics(pm, data, qp, dq, zero)
        pin.updateFramePlacements(pm, data)
        pin.computeJointJacobians(pm, data, qp)
        for frame, (pose, jac, drift) in fns.items():
            fid = pm.getFrameId(frame)
            np.testing.assert_allclose(num(pose(q)), data.oMf[fid].homogeneous, atol=TOL)
            J_pin = pin.getFrameJacobian(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(num(jac(q)), J_pin, atol=TOL)
            a_pin = pin.getFrameClassicalAcceleration(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(num(drift(q, dq)).ravel(), a_pin.vector, atol=TOL)


def test_dynamics_match_pinocchio(pair):
    model, pm = pair
    data = pm.createData()
    M_fn, h_fn, g_fn = model.mass_matrix(), model.bias_forces(), model.gravity()
    for q, dq in samples(model, seed=1):
        qp = pin_config(pm, q)
        M_pin = np.triu(pin.crba(pm, data, qp))
        M_pin = M_pin + np.triu(M_pin, 1).T
        np.testing.assert_allclose(num(M_fn(q)), M_pin, atol=TOL)
        h_pin = pin.rnea(pm, data, qp, dq, np.zeros(pm.nv))
        np.testing.assert_allclose(num(h_fn(q, dq)).ravel(), h_pin, atol=TOL)
        g_pin = pin.computeGeneralizedGravity(pm, data, qp)
        np.testing.assert_allclose(num(g_fn(q)).ravel(), g_pin, atol=TOL)


# --------------------------------------------------------------------------------------
# Against finite differences of our own frame_pose
# --------------------------------------------------------------------------------------


def fd_twist(pose: ca.Function, q: np.ndarray, dq: np.ndarray, h: float) -> np.ndarray:
    """[v; w] of the frame along q(t) = q + t dq by central differences of the pose.

    v from the position; w = vee(skew part of dR/dt R^T).
    """
    Tp, Tm, T0 = num(pose(q + h * dq)), num(pose(q - h * dq)), num(pose(q))
    v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
    W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T0[:3, :3].T
    S = 0.5 * (W - W.T)
    return np.concatenate([v, [S[2, 1], S[0, 2], S[1, 0]]])


def test_jacobian_matches_finite_differences(pair):
    model, _ = pair
    eye = np.eye(model.nq)
    for q, _dq in list(samples(model, seed=2))[:5]:
        for frame in model.frame_names:
            pose, jac = model.frame_pose(frame), model.frame_jacobian(frame)
            J_fd = np.column_stack([fd_twist(pose, q, e, 1e-6) for e in eye])
            np.testing.assert_allclose(num(jac(q)), J_fd, atol=1e-7)


def test_jdot_qdot_matches_finite_differences(pair):
    """J̇q̇ = d/dt [v; w] along q(t) = q + t dq (q̈ = 0), nested central differences."""
    model, _ = pair
    h = 1e-4
    for q, dq in list(samples(model, seed=3))[:5]:
        for frame in model.frame_names:
            pose = model.frame_pose(frame)
            acc = (fd_twist(pose, q + h * dq, dq, h) - fd_twist(pose, q - h * dq, dq, h)) / (2 * h)
            drift = num(model.frame_jdot_qdot(frame)(q, dq)).ravel()
            np.testing.assert_allclose(drift, acc, atol=1e-6)


# --------------------------------------------------------------------------------------
# Structure, symbols, caching, parsing details
# --------------------------------------------------------------------------------------


def test_joint_order_is_depth_first_by_joint_name():
    """Pinocchio's order (urdfdom sorts the children of a link by joint name)."""
    tree = RobotModel.from_urdf(URDFS["branching_tree"])
    expected = ("d_joint", "b_joint", "z_joint", "e_joint", "k_joint", "m_joint", "c_joint")
    assert tree.joint_names == expected
    assert tree.joint_names == tuple(pin.buildModelFromUrdf(str(URDFS["branching_tree"])).names[1:])
    arm = RobotModel.from_urdf(URDFS["gripper_arm"])  # right finger is written first
    assert arm.joint_names[-2:] == ("left_finger_joint", "right_finger_joint")


def test_functions_are_cached_and_accept_symbols():
    model = RobotModel.from_urdf(URDFS["panda"])
    assert model.frame_jacobian("ee") is model.frame_jacobian("ee")
    assert model.mass_matrix() is model.mass_matrix()
    q0 = np.linspace(-1.0, 1.0, model.nq)
    dq0 = np.linspace(0.5, -0.5, model.nq)
    for sym in (ca.SX.sym, ca.MX.sym):
        q, dq = sym("q", model.nq), sym("dq", model.nq)
        expr = ca.mtimes(model.frame_jacobian("ee")(q), dq) + model.frame_jdot_qdot("ee")(q, dq)
        wrapped = ca.Function("wrapped", [q, dq], [expr, model.bias_forces()(q, dq)])
        a, h = wrapped(q0, dq0)
        expected = num(model.frame_jacobian("ee")(q0)) @ dq0
        expected += num(model.frame_jdot_qdot("ee")(q0, dq0)).ravel()
        np.testing.assert_allclose(num(a).ravel(), expected, atol=1e-12)
        np.testing.assert_allclose(num(h), num(model.bias_forces()(q0, dq0)), atol=1e-12)
    inlined = model.frame_pose("ee")(ca.SX.sym("x", model.nq))
    assert isinstance(inlined, ca.SX) and inlined.shape == (4, 4)


def test_odd_names_still_give_valid_functions(tmp_path):
    """URDF names that are not valid CasADi Function names (digit first, '__', '-')."""
    path = tmp_path / "odd.urdf"
    path.write_text(
        '<robot name="3-dof arm"><link name="__base"/><link name="tool--0"/>'
        '<joint name="j" type="prismatic"><parent link="__base"/><child link="tool--0"/>'
        '<axis xyz="0 0 2"/><limit effort="1" velocity="1"/></joint></robot>'
    )
    model = RobotModel.from_urdf(path)
    T = num(model.frame_pose("tool--0")(0.25))
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, 0.25])  # axis normalised to z
    np.testing.assert_allclose(num(model.frame_jacobian("tool--0")(0.0))[:, 0], [0, 0, 1, 0, 0, 0])
    for fn in (model.frame_jdot_qdot("__base"), model.mass_matrix(), model.gravity()):
        assert fn.name()[0].isalpha() and "__" not in fn.name()


def test_unknown_frame_names_the_frame_and_known_frames():
    model = RobotModel.from_urdf(URDFS["planar3"])
    with pytest.raises(ModelError) as err:
        model.frame_jacobian("tool")
    message = str(err.value)
    assert "'tool'" in message and "'link1'" in message and "planar3.urdf" in message


def test_build_is_fast():
    for name, limit in (("planar3", 0.2), ("panda", 1.5)):
        best = np.inf
        for _ in range(3):
            start = time.perf_counter()
            RobotModel.from_urdf(URDFS[name])
            best = min(best, time.perf_counter() - start)
        assert best < limit, (name, best)


def test_gripper_arm_parsing_details():
    model = RobotModel.from_urdf(URDFS["gripper_arm"])
    assert model.name == "gripper_arm" and model.path == URDFS["gripper_arm"]
    i = model.joint_names.index("wrist_2_joint")  # continuous, with velocity/effort given
    assert model.lower[i] == -np.inf and model.upper[i] == np.inf
    assert model.velocity_limit[i] == 6.28 and model.effort_limit[i] == 28.0
    with pytest.raises(ValueError):
        model.lower[0] = 0.0  # read-only arrays
    meshes = [v for v in model.visuals if v.geometry == "mesh"]
    with pytest.raises(FrozenInstanceError):
        meshes[0].link = "other"  # frozen dataclass
    assert all(isinstance(v, Visual) and not Path(v.mesh).exists() for v in meshes)
    shoulder = next(v for v in meshes if v.link == "shoulder_link")
    assert shoulder.mesh == "package://acme_description/meshes/visual/shoulder.dae"
    assert shoulder.size == (0.001, 0.001, 0.001) and shoulder.rgba == (1.0, 0.4235, 0.0392, 1.0)
    camera = next(v for v in model.visuals if v.link == "camera_link")
    assert camera.geometry == "box" and camera.size == (0.02, 0.09, 0.025)
    assert camera.rgba == (0.1, 0.1, 0.1, 1.0)
    slider = next(v for v in model.visuals if v.link == "slider_link")
    assert slider.geometry == "cylinder" and slider.size == (0.04, 0.16)
    # rpy="0 1.5708 0": the cylinder axis (z) is turned onto the link x axis
    np.testing.assert_allclose(slider.origin[:3, 2], [1.0, 0.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(slider.origin[:3, 3], [0.08, 0.0, 0.0])


# --------------------------------------------------------------------------------------
# Bad URDFs: one test per error, each must name the file and the offending element
# --------------------------------------------------------------------------------------

LIMIT = '<limit lower="-1" upper="1" effort="1" velocity="1"/>'


def urdf(joints: str, links: str = "", extra_links: tuple[str, ...] = ()) -> str:
    """A small robot: links base, l1, l2 (+ extra) and the given joints."""
    names = ("base", "l1", "l2", *extra_links)
    body = "".join(f'<link name="{n}"/>' for n in names)
    return f'<robot name="bad">{body}{links}{joints}</robot>'


def joint(name: str, parent: str, child: str, kind: str = "revolute", inner: str = LIMIT) -> str:
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
        f'<child link="{child}"/>{inner}</joint>'
    )


GOOD = joint("j1", "base", "l1") + joint("j2", "l1", "l2")


def with_j1(inner: str = LIMIT, kind: str = "revolute") -> str:
    """The good robot with joint j1 changed."""
    return urdf(joint("j1", "base", "l1", kind, inner) + joint("j2", "l1", "l2"))


def with_l3(link_body: str) -> str:
    """The good robot plus a link l3 (fixed to l2) with the given content."""
    links = f'<link name="l3">{link_body}</link>'
    return urdf(GOOD + joint("j3", "l2", "l3", "fixed", ""), links=links)


INERTIA = '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>'

# case -> (URDF text, substrings the message must contain besides the file name)
BAD = {
    "invalid_xml": ("<robot name='x'><link name='a'></robot>", ("XML",)),
    "not_a_robot": ('<sdf version="1.6"><model name="x"/></sdf>', ("<sdf>", "<robot>")),
    "unknown_link": (
        urdf(joint("j1", "base", "l1") + joint("j2", "l1", "ghost")),
        ("joint 'j2'", "'ghost'"),
    ),
    "two_parents": (urdf(GOOD + joint("j3", "base", "l2")), ("link 'l2'", "'j2'", "'j3'")),
    "cycle": (
        urdf(GOOD + joint("j3", "c1", "c2") + joint("j4", "c2", "c1"), extra_links=("c1", "c2")),
        ("'j3'", "'j4'", "cycle"),
    ),
    "no_root": (urdf(GOOD + joint("j0", "l2", "base")), ("'j0'", "'j1'", "'j2'", "root")),
    "several_roots": (urdf(GOOD, extra_links=("stray",)), ("'base'", "'stray'", "root")),
    "floating": (with_j1("", "floating"), ("joint 'j1'", "'floating'")),
    "planar": (with_j1(kind="planar"), ("joint 'j1'", "'planar'")),
    "unknown_type": (with_j1(kind="hinge"), ("joint 'j1'", "'hinge'")),
    "mimic": (
        urdf(
            joint("j1", "base", "l1") + joint("j2", "l1", "l2", inner=LIMIT + '<mimic joint="j1"/>')
        ),
        ("joint 'j2'", "<mimic>"),
    ),
    "revolute_without_limit": (with_j1(""), ("joint 'j1'", "<limit>")),
    "prismatic_without_limit": (
        urdf(GOOD + joint("j3", "l2", "l3", "prismatic", ""), extra_links=("l3",)),
        ("joint 'j3'", "<limit>"),
    ),
    "limit_without_effort": (with_j1('<limit velocity="1"/>'), ("joint 'j1'", "effort")),
    "malformed_xyz": (with_j1(LIMIT + '<origin xyz="0 1"/>'), ("joint 'j1'", "xyz", "'0 1'")),
    "malformed_rpy": (with_j1(LIMIT + '<origin rpy="0 a 1"/>'), ("joint 'j1'", "rpy")),
    "zero_axis": (with_j1(LIMIT + '<axis xyz="0 0 0"/>'), ("joint 'j1'", "axis")),
    "inertial_without_mass": (with_l3(f"<inertial>{INERTIA}</inertial>"), ("link 'l3'", "<mass>")),
    "unknown_geometry": (
        with_l3('<visual><geometry><capsule radius="1" length="1"/></geometry></visual>'),
        ("link 'l3'", "<capsule>"),
    ),
    "duplicate_link": (urdf(GOOD, links='<link name="l1"/>'), ("link 'l1'", "unique")),
}


def test_good_base_of_the_bad_urdfs_loads(tmp_path):
    path = tmp_path / "good.urdf"
    path.write_text(with_l3(f'<inertial><mass value="1"/>{INERTIA}</inertial>'))
    model = RobotModel.from_urdf(path)
    assert model.joint_names == ("j1", "j2") and model.nq == 2


@pytest.mark.parametrize("case", list(BAD))
def test_bad_urdf_raises_model_error(case, tmp_path):
    text, expected = BAD[case]
    path = tmp_path / f"{case}.urdf"
    path.write_text(text)
    with pytest.raises(ModelError) as err:
        RobotModel.from_urdf(path)
    message = str(err.value)
    assert err.value.file == str(path) and message.startswith(f"{path}: ")
    for part in expected:
        assert part in message, (part, message)


def test_missing_file_raises_model_error(tmp_path):
    path = tmp_path / "nowhere.urdf"
    with pytest.raises(ModelError) as err:
        RobotModel.from_urdf(path)
    assert str(path) in str(err.value) and "file" in str(err.value)


def test_unknown_frame_names_the_closest_and_the_leaf_frames():
    model = RobotModel.from_urdf(ROOT / "robots" / "panda.urdf")
    assert model.leaf_frame_names == ("link3_point", "link5_point", "ee")
    with pytest.raises(ModelError) as info:
        model.frame_pose("panda_lnik8")
    message = str(info.value)
    assert "did you mean 'panda_link8'" in message
    assert "leaf frames: 'link3_point', 'link5_point', 'ee'" in message
    assert "all frames: 'panda_link0', 'panda_link1'" in message and "..." not in message


@pytest.mark.parametrize("robot", ["panda", "planar3"])
def test_leaf_frame_names_equal_the_codegen_default_frames(robot):
    from analyzer.c_package import leaf_frames

    model = RobotModel.from_urdf(ROOT / "robots" / f"{robot}.urdf")
    assert model.leaf_frame_names == leaf_frames(model)
