"""The symbolic robot model: CasADi SX kinematics and dynamics of a fixed-base tree.

Every quantity is built with recursive rigid-body algorithms on SX (Featherstone, "Rigid
Body Dynamics Algorithms", 2008; the same algorithms and conventions as Pinocchio):

* forward kinematics by composing joint placements from the root;
* frame Jacobians column by column from the motion subspaces of the supporting joints;
* J̇q̇ from the forward velocity/acceleration pass with q̈ = 0 (classical acceleration);
* bias forces and gravity with the recursive Newton-Euler algorithm (RNEA, Featherstone
  Table 5.1), the mass matrix with the composite rigid body algorithm (CRBA, Table 6.2).

No symbolic Lagrangian expansion is done, so the 7-DoF expressions stay small.

Coordinates: ``q[i]`` is the angle (rad) or displacement (m) of ``joint_names[i]``. A URDF
continuous joint is one angle here; Pinocchio represents it by ``(cos q, sin q)`` (two
entries of its configuration vector), so for a model with continuous joints ``nq`` equals
Pinocchio's ``nv``, not its ``nq``.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np

import analyzer.model.spatial as sp
from analyzer.errors import ModelError, did_you_mean
from analyzer.model.tree import WORLD, KinematicTree, TreeFrame, build_tree
from analyzer.model.urdf import UrdfRobot, parse_urdf
from analyzer.model.visual import Visual

GRAVITY = np.array([0.0, 0.0, -9.81])
"""Gravity acceleration in the world frame, m/s^2 (Pinocchio's default)."""


def _function_name(text: str) -> str:
    """A valid CasADi Function name made from ``text``.

    CasADi accepts ASCII letters, digits and single ``_``, starting with a letter: other
    characters become ``_``, runs of ``_`` collapse, leading ``_`` go, and a name that does
    not start with a letter gets the prefix ``f_``.
    """
    name = re.sub(r"_+", "_", re.sub(r"\W", "_", text, flags=re.ASCII)).strip("_")
    return name if name[:1].isalpha() and name[:1].isascii() else f"f_{name}"


def _readonly(values: list[float]) -> np.ndarray:
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


class RobotModel:
    """Symbolic model of a fixed-base robot read from a URDF.

    Attributes:
        name: the URDF robot name.
        path: the URDF file.
        nq: number of moving joints (length of q and dq).
        joint_names: moving joints in Pinocchio's order, i.e. the order of q.
        lower, upper: (nq,) position limits (rad or m; +-inf for continuous joints).
        velocity_limit: (nq,) rad/s or m/s.
        effort_limit: (nq,) N m or N.
        link_names: every URDF link, depth-first from the root (Pinocchio's frame order).
        frame_names: every frame that :meth:`frame_pose` and friends accept (the links).
        leaf_frame_names: the frames without child joints (end effectors, tool and
            point frames), in the order of ``frame_names``.
        visuals: visual geometry of every link, in URDF order.
    """

    def __init__(self, robot: UrdfRobot, tree: KinematicTree) -> None:
        """Build the model of an already parsed tree (use :meth:`from_urdf`)."""
        self.name = robot.name
        self.path = Path(robot.path)
        self._tree = tree
        joints = tree.joints
        self.nq = len(joints)
        self.joint_names = tuple(j.name for j in joints)
        self.lower = _readonly([j.lower for j in joints])
        self.upper = _readonly([j.upper for j in joints])
        self.velocity_limit = _readonly([j.velocity for j in joints])
        self.effort_limit = _readonly([j.effort for j in joints])
        self.link_names = tuple(f.name for f in tree.frames)
        self.frame_names = self.link_names
        leaves = {link.name for link in robot.links if not robot.child_joints(link.name)}
        self.leaf_frame_names = tuple(f for f in self.frame_names if f in leaves)
        self.visuals: tuple[Visual, ...] = tuple(v for link in robot.links for v in link.visuals)
        self._frames = {f.name: f for f in tree.frames}
        self._cache: dict[tuple[str, ...], ca.Function] = {}
        self._q = ca.SX.sym("q", self.nq)
        self._dq = ca.SX.sym("dq", self.nq)
        self._S = [sp.constant(j.subspace) for j in joints]
        self._local = [self._joint_placement(i) for i in range(self.nq)]
        self._world: list[sp.Placement] = []
        for i, joint in enumerate(joints):
            parent = joint.parent
            liMi = self._local[i]
            self._world.append(liMi if parent == WORLD else sp.compose(self._world[parent], liMi))

    @classmethod
    def from_urdf(cls, path: str | Path) -> RobotModel:
        """Read a URDF and build its symbolic model.

        Args:
            path: URDF file of a fixed-base tree (see :mod:`analyzer.model.urdf`).

        Raises:
            ModelError: the file is missing or invalid (the message names the element).
        """
        robot = parse_urdf(path)
        return cls(robot, build_tree(robot))

    # ----------------------------------------------------------------------------------
    # Public CasADi Functions (cached per instance).
    # ----------------------------------------------------------------------------------

    def frame_pose(self, frame: str) -> ca.Function:
        """``f(q) -> (4, 4)`` world placement of ``frame`` (homogeneous matrix, m)."""
        f = self._frame(frame)
        return self._cached(
            ("pose", frame),
            lambda: self._function(f"{frame}_pose", [self._q], [sp.pose_matrix(self._oMf(f))], "T"),
        )

    def frame_jacobian(self, frame: str) -> ca.Function:
        """``f(q) -> (6, nq)`` Jacobian of ``frame``, rows ``[linear; angular]``.

        LOCAL_WORLD_ALIGNED: the linear rows give the velocity of the frame origin (m/s),
        the angular rows its angular velocity (rad/s), both in world axes.
        """
        f = self._frame(frame)
        return self._cached(
            ("jacobian", frame),
            lambda: self._function(f"{frame}_jacobian", [self._q], [self._jacobian(f)], "J"),
        )

    def frame_jdot_qdot(self, frame: str) -> ca.Function:
        """``f(q, dq) -> (6,)`` the drift J̇q̇ of :meth:`frame_jacobian` (m/s^2, rad/s^2).

        Equals the classical acceleration of the frame with q̈ = 0 in LOCAL_WORLD_ALIGNED
        axes (Pinocchio's ``getFrameClassicalAcceleration`` after
        ``forwardKinematics(q, dq, 0)``).
        """
        f = self._frame(frame)
        return self._cached(
            ("jdot_qdot", frame),
            lambda: self._function(
                f"{frame}_jdot_qdot", [self._q, self._dq], [self._jdot_qdot(f)], "Jdot_dq"
            ),
        )

    def mass_matrix(self) -> ca.Function:
        """``f(q) -> (nq, nq)`` joint-space inertia matrix M(q) (CRBA)."""
        return self._cached(
            ("mass_matrix",),
            lambda: self._function("mass_matrix", [self._q], [self._crba()], "M"),
        )

    def bias_forces(self) -> ca.Function:
        """``f(q, dq) -> (nq,)`` h(q, dq) = C(q, dq) dq + g(q) (= RNEA with q̈ = 0)."""
        return self._cached(
            ("bias_forces",),
            lambda: self._function(
                "bias_forces", [self._q, self._dq], [self._rnea(self._dq, gravity=True)], "h"
            ),
        )

    def gravity(self) -> ca.Function:
        """``f(q) -> (nq,)`` generalized gravity g(q) (N m or N; gravity -9.81 m/s^2 z)."""
        zero = ca.SX.zeros(self.nq)  # dq = 0 (and q̈ = 0) in the RNEA
        return self._cached(
            ("gravity",),
            lambda: self._function("gravity", [self._q], [self._rnea(zero, gravity=True)], "g"),
        )

    # ----------------------------------------------------------------------------------
    # Construction helpers.
    # ----------------------------------------------------------------------------------

    def frame_hint(self, name: str) -> str:
        """What an unknown frame ``name`` should have been, for error messages.

        The closest frame names (difflib) first, then the leaf frames (where end effectors
        and tools are), then every frame, never truncated: ``"a frame of robot 'panda'
        (did you mean 'ee'? leaf frames: 'link3_point', 'ee'; all frames: ...)"``.
        """
        hint = did_you_mean(name, self.frame_names)
        leaves = ", ".join(repr(n) for n in self.leaf_frame_names)
        every = ", ".join(repr(n) for n in self.frame_names)
        head = f"{hint} " if hint else ""
        return f"a frame of robot {self.name!r} ({head}leaf frames: {leaves}; all frames: {every})"

    def _frame(self, name: str) -> TreeFrame:
        """The frame called ``name`` or a ModelError naming the closest and the leaf frames."""
        try:
            return self._frames[name]
        except KeyError:
            raise ModelError(self.path, f"frame {name!r}", self.frame_hint(name)) from None

    def _cached(self, key: tuple[str, ...], build: Callable[[], ca.Function]) -> ca.Function:
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]

    def _function(
        self, name: str, inputs: list[ca.SX], outputs: list[ca.SX], out: str
    ) -> ca.Function:
        """A named CasADi Function with input names ``q``/``dq`` and one output."""
        names = ["q", "dq"][: len(inputs)]
        ident = _function_name(f"{self.name}_{name}")
        return ca.Function(ident, inputs, outputs, names, [out])

    def _joint_placement(self, i: int) -> sp.Placement:
        """``liMi(q_i)``: joint ``i``'s frame in its parent's frame (placement x motion)."""
        joint = self._tree.joints[i]
        R0 = sp.constant(joint.placement[:3, :3])
        p0 = sp.constant(joint.placement[:3, 3])
        qi = self._q[i]
        if joint.kind == "revolute":
            return ca.mtimes(R0, sp.axis_rotation(joint.axis, qi)), p0
        return R0, p0 + ca.mtimes(R0, sp.constant(joint.axis)) * qi

    def _oMf(self, frame: TreeFrame) -> sp.Placement:
        """World placement of a frame."""
        kMf = (sp.constant(frame.placement[:3, :3]), sp.constant(frame.placement[:3, 3]))
        return kMf if frame.joint == WORLD else sp.compose(self._world[frame.joint], kMf)

    def _jacobian(self, frame: TreeFrame) -> ca.SX:
        """LOCAL_WORLD_ALIGNED frame Jacobian; column j = S_j moved to the frame origin."""
        _, p_f = self._oMf(frame)
        J = ca.SX(6, self.nq)
        for j in self._tree.support(frame.joint):
            R_j, p_j = self._world[j]
            S = self._S[j]
            w = ca.mtimes(R_j, S[3:])
            J[:3, j] = ca.mtimes(R_j, S[:3]) + sp.cross(w, p_f - p_j)
            J[3:, j] = w
        return J

    def _motions(self, dq: ca.SX, gravity: bool) -> tuple[list[ca.SX], list[ca.SX]]:
        """Forward pass with q̈ = 0: spatial velocity and acceleration of every joint frame.

        Featherstone 2008 Table 5.1 (first loop): ``v_i = iXλ v_λ + S_i dq_i`` and
        ``a_i = iXλ a_λ + v_i x (S_i dq_i)``. With ``gravity`` the world (base) frame
        accelerates by ``-g`` so that gravity enters as an inertial force.
        """
        zero = ca.SX.zeros(6)
        base_acc = sp.constant(np.concatenate([-GRAVITY, np.zeros(3)])) if gravity else zero
        v: list[ca.SX] = []
        a: list[ca.SX] = []
        for i, joint in enumerate(self._tree.joints):
            v_parent, a_parent = (
                (zero, base_acc)
                if joint.parent == WORLD
                else (
                    v[joint.parent],
                    a[joint.parent],
                )
            )
            vJ = self._S[i] * dq[i]
            v.append(sp.act_inv_motion(self._local[i], v_parent) + vJ)
            a.append(sp.act_inv_motion(self._local[i], a_parent) + sp.cross_motion(v[i], vJ))
        return v, a

    def _jdot_qdot(self, frame: TreeFrame) -> ca.SX:
        """Classical acceleration of the frame origin with q̈ = 0, world-aligned axes.

        Spatial to classical: ``a_lin = a_spatial_lin + w x v_lin`` at the frame origin.
        """
        if frame.joint == WORLD:
            return ca.SX.zeros(6)
        v, a = self._motions(self._dq, gravity=False)
        kMf = (sp.constant(frame.placement[:3, :3]), sp.constant(frame.placement[:3, 3]))
        v_f = sp.act_inv_motion(kMf, v[frame.joint])
        a_f = sp.act_inv_motion(kMf, a[frame.joint])
        lin = a_f[:3] + sp.cross(v_f[3:], v_f[:3])
        R, _ = self._oMf(frame)
        return ca.vertcat(ca.mtimes(R, lin), ca.mtimes(R, a_f[3:]))

    def _rnea(self, dq: ca.SX, gravity: bool) -> ca.SX:
        """Joint forces for q̈ = 0 (Featherstone 2008 Table 5.1, RNEA).

        ``f_i = I_i a_i + v_i x* I_i v_i``; ``tau_i = S_i^T f_i``; ``f_λ += λX*_i f_i``.
        """
        v, a = self._motions(dq, gravity)
        joints = self._tree.joints
        f = []
        for i, joint in enumerate(joints):
            inertia = sp.constant(joint.inertia)
            f.append(ca.mtimes(inertia, a[i]) + sp.cross_force(v[i], ca.mtimes(inertia, v[i])))
        tau = [ca.SX(0)] * self.nq
        for i in reversed(range(self.nq)):
            tau[i] = ca.dot(self._S[i], f[i])
            parent = joints[i].parent
            if parent != WORLD:
                f[parent] = f[parent] + sp.act_force(self._local[i], f[i])
        return ca.vertcat(*tau)

    def _crba(self) -> ca.SX:
        """Mass matrix by the composite rigid body algorithm (Featherstone 2008 Table 6.2).

        ``Ic_λ += λX*_i Ic_i iX_λ``; ``F = Ic_i S_i``; ``M_ii = S_i^T F``; then F is moved
        up the support of i, ``M_ij = M_ji = S_j^T F`` for every ancestor j.
        """
        joints = self._tree.joints
        Ic = [sp.constant(j.inertia) for j in joints]
        M = ca.SX(self.nq, self.nq)
        for i in reversed(range(self.nq)):
            F = ca.mtimes(Ic[i], self._S[i])
            M[i, i] = ca.dot(self._S[i], F)
            j = i
            while joints[j].parent != WORLD:
                F = sp.act_force(self._local[j], F)
                j = joints[j].parent
                M[i, j] = M[j, i] = ca.dot(self._S[j], F)
            parent = joints[i].parent
            if parent != WORLD:
                X = sp.force_transform(self._local[i])
                Ic[parent] = Ic[parent] + ca.mtimes(ca.mtimes(X, Ic[i]), X.T)
        return M
