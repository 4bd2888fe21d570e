"""Numeric kinematic tree in Pinocchio's joint order, built from a parsed URDF.

Fixed joints are folded away: every link becomes a frame rigidly attached to the nearest
moving joint above it (or to the root link), and its mass properties are added to that
joint's body, as Pinocchio does. The links rigidly attached to the root link make the base
body (:attr:`KinematicTree.base_inertia`): a fixed-base model ignores it (they are welded
to the world, as in Pinocchio), a floating-base model carries it on its free-flyer joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analyzer.model.spatial import inertia_in_parent, spatial_inertia
from analyzer.model.urdf import UrdfJoint, UrdfRobot

WORLD = -1
"""Index of the world (the root link's frame) as a parent joint."""


@dataclass(frozen=True)
class TreeJoint:
    """A moving joint (one coordinate of q) and the rigid body it carries.

    Attributes:
        name: URDF joint name.
        kind: ``'revolute'`` (also for URDF continuous joints) or ``'prismatic'``.
        parent: index of the parent moving joint, or :data:`WORLD`.
        placement: (4, 4) joint frame at q = 0 in the parent joint frame (or world).
        axis: (3,) unit axis in the joint frame.
        inertia: (6, 6) spatial inertia of every link rigidly attached to this joint,
            about the joint frame origin, in joint frame axes.
        lower, upper, velocity, effort: limits (rad, rad/s, N m or m, m/s, N).
    """

    name: str
    kind: str
    parent: int
    placement: np.ndarray
    axis: np.ndarray
    inertia: np.ndarray
    lower: float
    upper: float
    velocity: float
    effort: float

    @property
    def subspace(self) -> np.ndarray:
        """(6,) motion subspace S in the joint frame, ``[v; w]`` per unit joint velocity."""
        zero = np.zeros(3)
        if self.kind == "revolute":
            return np.concatenate([zero, self.axis])
        return np.concatenate([self.axis, zero])


@dataclass(frozen=True)
class TreeFrame:
    """A link frame: the moving joint it is rigidly attached to and its placement there."""

    name: str
    joint: int
    placement: np.ndarray


@dataclass(frozen=True)
class KinematicTree:
    """Moving joints in Pinocchio's order (parents before children) and all link frames.

    Attributes:
        joints: the moving joints; ``joints[i]`` is coordinate ``q[i]`` (of a fixed base).
        frames: one frame per link, in the same depth-first order.
        base_inertia: (6, 6) spatial inertia of every link rigidly attached to the root
            link, about the root link's origin, in its axes (the free flyer's body).
    """

    joints: tuple[TreeJoint, ...]
    frames: tuple[TreeFrame, ...]
    base_inertia: np.ndarray

    def support(self, joint: int) -> tuple[int, ...]:
        """Indices of the moving joints from the root down to ``joint`` (empty for world)."""
        chain = []
        while joint != WORLD:
            chain.append(joint)
            joint = self.joints[joint].parent
        return tuple(reversed(chain))


def build_tree(robot: UrdfRobot) -> KinematicTree:
    """Fold a parsed URDF into a :class:`KinematicTree`.

    The order is a depth-first traversal from the root link that visits the child joints
    of each link sorted by joint name (urdfdom's, hence Pinocchio's, order; see
    :meth:`UrdfRobot.child_joints`).

    Args:
        robot: a checked URDF tree.

    Returns:
        The tree; joint ``i`` is the ``i``-th coordinate of q.
    """
    moving: list[dict] = []
    frames: list[TreeFrame] = []
    base = np.zeros((6, 6))
    # (joint into the link or None for the root, its parent moving joint, parent link's
    # placement in that joint's frame); a moving joint gets its index when visited.
    todo: list[tuple[UrdfJoint | None, int, np.ndarray]] = [(None, WORLD, np.eye(4))]
    while todo:
        incoming, joint, T = todo.pop()
        if incoming is None:
            name = robot.root
        elif incoming.type == "fixed":
            name, T = incoming.child, T @ incoming.origin
        else:
            name = incoming.child
            moving.append(_moving_joint(incoming, joint, T @ incoming.origin))
            joint, T = len(moving) - 1, np.eye(4)
        frames.append(TreeFrame(name=name, joint=joint, placement=T))
        inertial = robot.link(name).inertial
        if inertial is not None:
            body = spatial_inertia(inertial.mass, inertial.com, inertial.inertia)
            inertia = moving[joint]["inertia"] if joint != WORLD else base
            inertia += inertia_in_parent(body, T[:3, :3], T[:3, 3])
        todo.extend((j, joint, T) for j in reversed(robot.child_joints(name)))
    return KinematicTree(
        joints=tuple(TreeJoint(**fields) for fields in moving),
        frames=tuple(frames),
        base_inertia=base,
    )


def _moving_joint(joint: UrdfJoint, parent: int, placement: np.ndarray) -> dict:
    """Fields of a :class:`TreeJoint` (inertia still to be accumulated)."""
    return dict(
        name=joint.name,
        kind="prismatic" if joint.type == "prismatic" else "revolute",
        parent=parent,
        placement=placement,
        axis=joint.axis,
        inertia=np.zeros((6, 6)),
        lower=joint.lower,
        upper=joint.upper,
        velocity=joint.velocity,
        effort=joint.effort,
    )
