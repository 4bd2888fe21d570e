"""The shipped robots (robots/*.urdf): Pinocchio loads them, and they are the robots the
sources describe (planar geometry, Franka's published DH table and limits)."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from analyzer.model import RobotModel
from analyzer.model.urdf import parse_urdf

ROBOTS = sorted((Path(__file__).resolve().parents[1] / "robots").glob("*.urdf"))
N_CONFIGS = 30


def num(x) -> np.ndarray:
    return np.array(ca.DM(x))


def random_q(model: RobotModel, seed: int) -> np.ndarray:
    """N_CONFIGS configurations inside the joint limits, one per row."""
    return np.random.default_rng(seed).uniform(model.lower, model.upper, (N_CONFIGS, model.nq))


def test_both_robots_are_shipped():
    assert {p.name for p in ROBOTS} >= {"planar3.urdf", "panda.urdf"}


@pytest.mark.parametrize("path", ROBOTS, ids=[p.stem for p in ROBOTS])
def test_pinocchio_loads_shipped_robot(path):
    pm = pin.buildModelFromUrdf(str(path))
    model = RobotModel.from_urdf(path)
    assert pm.nq == pm.nv == model.nq  # no continuous joints in the shipped robots
    assert model.joint_names == tuple(pm.names[1:])
    for frame in model.frame_names:
        assert pm.existFrame(frame), frame


@pytest.mark.parametrize("path", ROBOTS, ids=[p.stem for p in ROBOTS])
def test_shipped_robot_is_drawable_without_meshes(path):
    model = RobotModel.from_urdf(path)
    assert {v.link for v in model.visuals} == set(model.link_names)
    for v in model.visuals:
        assert v.geometry in ("box", "cylinder", "sphere") and v.mesh is None
        assert all(s > 0.0 for s in v.size) and all(0.0 <= c <= 1.0 for c in v.rgba)


@pytest.mark.parametrize("path", ROBOTS, ids=[p.stem for p in ROBOTS])
def test_shipped_inertias_are_physical(path):
    """Every link inertia: m > 0, positive definite, triangle inequality; M(q) > 0."""
    for link in parse_urdf(path).links:
        if link.inertial is None:
            continue
        assert link.inertial.mass > 0.0, link.name
        e = np.linalg.eigvalsh(link.inertial.inertia)
        assert e[0] > 0.0 and e[0] + e[1] >= e[2], link.name
    model = RobotModel.from_urdf(path)
    for q in random_q(model, seed=4):
        assert np.linalg.eigvalsh(num(model.mass_matrix()(q)))[0] > 0.0


# --------------------------------------------------------------------------------------
# planar3: Lee 2012's 3-DoF planar arm, l1 = l2 = l3 = 0.5 m
# --------------------------------------------------------------------------------------


def test_planar3_geometry_and_limits():
    model = RobotModel.from_urdf(ROBOTS[[p.name for p in ROBOTS].index("planar3.urdf")])
    assert model.joint_names == ("joint1", "joint2", "joint3")
    assert {"base", "link1", "link2", "link3", "link2_tip", "ee"} <= set(model.frame_names)
    np.testing.assert_array_equal(model.lower, [-3.14] * 3)
    np.testing.assert_array_equal(model.upper, [3.14] * 3)
    np.testing.assert_array_equal(model.velocity_limit, [5.0] * 3)
    np.testing.assert_array_equal(model.effort_limit, [50.0] * 3)
    for q in random_q(model, seed=5):
        angles = np.cumsum(q)
        # plain planar forward kinematics, link length 0.5 m
        points = np.cumsum(0.5 * np.column_stack([np.cos(angles), np.sin(angles)]), axis=0)
        for frame, point, angle in (
            ("link2_tip", points[1], angles[1]),
            ("ee", points[2], angles[2]),
        ):
            T = num(model.frame_pose(frame)(q))
            np.testing.assert_allclose(T[:3, 3], [*point, 0.0], atol=1e-12)
            np.testing.assert_allclose(T[:2, 0], [np.cos(angle), np.sin(angle)], atol=1e-12)
        # gravity along -z is parallel to every joint axis
        np.testing.assert_allclose(num(model.gravity()(q)).ravel(), 0.0, atol=1e-12)
    for link in parse_urdf(model.path).links:
        if link.name in ("link1", "link2", "link3"):
            assert link.inertial.mass == 1.0
            np.testing.assert_allclose(link.inertial.com, [0.25, 0.0, 0.0])


# --------------------------------------------------------------------------------------
# panda: Franka's published Craig DH table, datasheet limits, tool and point frames
# --------------------------------------------------------------------------------------

# Franka documentation, Craig convention: (a, d, alpha) per joint, then the flange.
PANDA_DH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
]
PANDA_FLANGE_D = 0.107


def craig(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    """Craig's modified DH transform RotX(alpha) TransX(a) RotZ(theta) TransZ(d)."""
    ca_, sa = np.cos(alpha), np.sin(alpha)
    ct, st = np.cos(theta), np.sin(theta)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca_, ct * ca_, -sa, -d * sa],
            [st * sa, ct * sa, ca_, d * ca_],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


@pytest.fixture(scope="module")
def panda() -> RobotModel:
    return RobotModel.from_urdf(ROBOTS[[p.name for p in ROBOTS].index("panda.urdf")])


def test_panda_limits_are_the_datasheet_values(panda):
    assert panda.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    np.testing.assert_array_equal(
        panda.upper, [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
    )
    np.testing.assert_array_equal(
        panda.lower, [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
    )
    np.testing.assert_array_equal(panda.velocity_limit, [2.175] * 4 + [2.61] * 3)
    np.testing.assert_array_equal(panda.effort_limit, [87.0] * 4 + [12.0] * 3)


def test_panda_kinematics_follow_the_dh_table(panda):
    tool = np.eye(4)
    tool[:3, :3] = [
        [np.cos(-np.pi / 4), -np.sin(-np.pi / 4), 0],
        [np.sin(-np.pi / 4), np.cos(-np.pi / 4), 0],
        [0, 0, 1],
    ]
    tool[2, 3] = 0.1034
    for q in random_q(panda, seed=6):
        T = np.eye(4)
        for i, (a, d, alpha) in enumerate(PANDA_DH):
            T = T @ craig(a, d, alpha, q[i])
            np.testing.assert_allclose(
                num(panda.frame_pose(f"panda_link{i + 1}")(q)), T, atol=1e-12
            )
        T = T @ craig(0.0, PANDA_FLANGE_D, 0.0, 0.0)
        np.testing.assert_allclose(num(panda.frame_pose("panda_link8")(q)), T, atol=1e-12)
        np.testing.assert_allclose(num(panda.frame_pose("ee")(q)), T @ tool, atol=1e-12)


def test_panda_point_frames_are_on_the_arm_tube_axes(panda):
    """link3_point halfway shoulder -> joint 3 origin (joint 3 axis); link5_point halfway
    elbow foot of the joint 5 axis (a5 = -0.0825 along x of link 4) -> wrist."""

    def pose(frame, q):
        return num(panda.frame_pose(frame)(q))

    for q in random_q(panda, seed=7):
        upper_arm = 0.5 * (pose("panda_link2", q)[:3, 3] + pose("panda_link3", q)[:3, 3])
        elbow_foot = (pose("panda_link4", q) @ [PANDA_DH[4][0], 0.0, 0.0, 1.0])[:3]
        forearm = 0.5 * (elbow_foot + pose("panda_link5", q)[:3, 3])
        np.testing.assert_allclose(pose("link3_point", q)[:3, 3], upper_arm, atol=1e-12)
        np.testing.assert_allclose(pose("link5_point", q)[:3, 3], forearm, atol=1e-12)
