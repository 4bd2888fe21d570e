"""The symbolic robot model: CasADi SX kinematics and dynamics of a fixed- or floating-base tree.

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

Floating base (``from_urdf(path, floating=True)``, Pinocchio's ``JointModelFreeFlyer``): the
root link is a free body. ``q = [x, y, z, qx, qy, qz, qw, joints]`` (its origin in m, its
orientation as a quaternion), ``dq = [v; w; joint rates]`` with ``[v; w]`` the base twist in
the BASE frame (LOCAL), so ``nq = 7 + n`` and ``nv = 6 + n``. The free flyer enters the
recursions as the root body of the tree: its placement ``(R(quat), p)`` heads every world
placement, its twist (motion subspace = identity) heads the velocity pass, gravity enters
as its acceleration ``R^T (-g)``, and its 6 rows of the RNEA and CRBA are the force and
composite inertia collected at the root. ``integrate``/``difference`` are SE(3)'s
(:mod:`analyzer.model.lie`). With ``floating=False`` every expression is the fixed-base one.

Size: the recursive passes (placements, Jacobians, J̇v, RNEA, CRBA, centre of mass) written
once for the fixed and the floating base; split, each pass would be repeated per base.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np

import analyzer.model.spatial as sp
from analyzer.errors import ModelError, did_you_mean
from analyzer.model.lie import se3_difference, se3_integrate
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
    """Symbolic model of a fixed- or floating-base robot read from a URDF.

    Attributes:
        name: the URDF robot name.
        path: the URDF file.
        floating: whether the root link is a free flyer (see the module docstring).
        nq: length of q: the number n of moving joints, plus 7 with a floating base.
        nv: length of dq: n, plus 6 with a floating base (``nv == nq`` for a fixed base).
        joint_names: the n moving joints in Pinocchio's order, i.e. the order of the
            joint coordinates in q (after the 7 base coordinates of a floating base).
        lower, upper: (n,) position limits (rad or m; +-inf for continuous joints).
        velocity_limit: (n,) rad/s or m/s.
        effort_limit: (n,) N m or N.
        mass: total mass in kg (Pinocchio's ``computeTotalMass``: with a fixed base, the
            links welded to the root link are not counted).
        link_names: every URDF link, depth-first from the root (Pinocchio's frame order).
        frame_names: every frame that :meth:`frame_pose` and friends accept (the links).
        leaf_frame_names: the frames without child joints (end effectors, tool and
            point frames), in the order of ``frame_names``.
        visuals: visual geometry of every link, in URDF order.
    """

    def __init__(self, robot: UrdfRobot, tree: KinematicTree, floating: bool = False) -> None:
        """Build the model of an already parsed tree (use :meth:`from_urdf`)."""
        self.name = robot.name
        self.path = Path(robot.path)
        self.floating = floating
        self._tree = tree
        joints = tree.joints
        self._qo, self._vo = (7, 6) if floating else (0, 0)  # where the joints start in q, dq
        self.nq = len(joints) + self._qo
        self.nv = len(joints) + self._vo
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
        self._dq = ca.SX.sym("dq", self.nv)
        self._S = [sp.constant(j.subspace) for j in joints]
        # inertia (6x6), mass (kg) and centre of mass (m) of every body carrying dynamics,
        # keyed by joint index; the root link's body (WORLD) only with a floating base
        inertias = {i: j.inertia for i, j in enumerate(joints)}
        if floating:
            inertias[WORLD] = tree.base_inertia
        self._inertias = inertias
        self._bodies = {k: sp.mass_and_com(inertia) for k, inertia in inertias.items()}
        self.mass = float(sum(m for m, _ in self._bodies.values()))
        self._base: sp.Placement | None = (
            (sp.quaternion_matrix(self._q[3:7]), self._q[:3]) if floating else None
        )
        self._local = [self._joint_placement(i) for i in range(len(joints))]
        self._world: list[sp.Placement] = []
        for i, joint in enumerate(joints):
            above = self._placement(joint.parent)
            liMi = self._local[i]
            self._world.append(liMi if above is None else sp.compose(above, liMi))

    @classmethod
    def from_urdf(cls, path: str | Path, floating: bool = False) -> RobotModel:
        """Read a URDF and build its symbolic model.

        Args:
            path: URDF file of a kinematic tree (see :mod:`analyzer.model.urdf`).
            floating: make the root link a free flyer (legged robots, humanoids); the
                default welds it to the world.

        Raises:
            ModelError: the file is missing or invalid (the message names the element).
        """
        robot = parse_urdf(path)
        return cls(robot, build_tree(robot), floating=floating)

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
        """``f(q) -> (6, nv)`` Jacobian of ``frame``, rows ``[linear; angular]``.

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
        ``forwardKinematics(q, dq, 0)``); with a floating base q̈ = 0 means a constant
        LOCAL base twist (dq constant along the path ``q ⊕ dq t``).
        """
        f = self._frame(frame)
        return self._cached(
            ("jdot_qdot", frame),
            lambda: self._function(
                f"{frame}_jdot_qdot", [self._q, self._dq], [self._jdot_qdot(f)], "Jdot_dq"
            ),
        )

    def mass_matrix(self) -> ca.Function:
        """``f(q) -> (nv, nv)`` joint-space inertia matrix M(q) (CRBA)."""
        return self._cached(
            ("mass_matrix",),
            lambda: self._function("mass_matrix", [self._q], [self._crba()], "M"),
        )

    def bias_forces(self) -> ca.Function:
        """``f(q, dq) -> (nv,)`` h(q, dq) = C(q, dq) dq + g(q) (= RNEA with q̈ = 0)."""
        return self._cached(
            ("bias_forces",),
            lambda: self._function(
                "bias_forces", [self._q, self._dq], [self._rnea(self._dq, gravity=True)], "h"
            ),
        )

    def gravity(self) -> ca.Function:
        """``f(q) -> (nv,)`` generalized gravity g(q) (N m or N; gravity -9.81 m/s^2 z)."""
        zero = ca.SX.zeros(self.nv)  # dq = 0 (and q̈ = 0) in the RNEA
        return self._cached(
            ("gravity",),
            lambda: self._function("gravity", [self._q], [self._rnea(zero, gravity=True)], "g"),
        )

    def com(self) -> ca.Function:
        """``f(q) -> (3,)`` centre of mass in the world frame, m (Pinocchio's ``centerOfMass``)."""
        return self._cached(
            ("com",),
            lambda: self._function("com", [self._q], [self._com()[0]], "com"),
        )

    def com_jacobian(self) -> ca.Function:
        """``f(q) -> (3, nv)`` Jacobian of :meth:`com` (world axes; ``jacobianCenterOfMass``)."""
        return self._cached(
            ("com_jacobian",),
            lambda: self._function("com_jacobian", [self._q], [self._com_jacobian()], "J"),
        )

    def integrate(self) -> ca.Function:
        """``f(q, dq, dt) -> (nq,)`` the configuration ``q ⊕ dq dt`` (dt in s).

        Joints add ``dq dt``; a floating base follows the SE(3) exponential of its LOCAL
        twist (``pin.integrate(model, q, dq * dt)``, the quaternion of unit norm).
        """
        return self._cached(("integrate",), self._integrate)

    def difference(self) -> ca.Function:
        """``f(q0, q1) -> (nv,)`` the velocity over unit time from q0 to q1 (``pin.difference``).

        ``integrate()(q0, difference()(q0, q1), 1) == q1``; joints give ``q1 - q0``.
        """
        return self._cached(("difference",), self._difference)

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
        self,
        name: str,
        inputs: list[ca.SX],
        outputs: list[ca.SX],
        out: str,
        names: tuple[str, ...] = ("q", "dq", "dt"),
    ) -> ca.Function:
        """A named CasADi Function with input names ``names`` and one output.

        A floating-base model's names carry ``floating`` (``solo_floating_com``), so the
        fixed and floating models of one robot can share a generated library.
        """
        kind = "_floating" if self.floating else ""
        ident = _function_name(f"{self.name}{kind}_{name}")
        return ca.Function(ident, inputs, outputs, list(names[: len(inputs)]), [out])

    def _joint_placement(self, i: int) -> sp.Placement:
        """``liMi(q_i)``: joint ``i``'s frame in its parent's frame (placement x motion)."""
        joint = self._tree.joints[i]
        R0 = sp.constant(joint.placement[:3, :3])
        p0 = sp.constant(joint.placement[:3, 3])
        qi = self._q[self._qo + i]
        if joint.kind == "revolute":
            return ca.mtimes(R0, sp.axis_rotation(joint.axis, qi)), p0
        return R0, p0 + ca.mtimes(R0, sp.constant(joint.axis)) * qi

    def _integrate(self) -> ca.Function:
        """The Function of :meth:`integrate`."""
        dt = ca.SX.sym("dt")
        nu = self._dq * dt
        n, m = self._qo, self._vo
        moved = self._q[n:] + nu[m:]
        out = ca.vertcat(se3_integrate(self._q[:n], nu[:m]), moved) if self.floating else moved
        return self._function("integrate", [self._q, self._dq, dt], [out], "q_next")

    def _difference(self) -> ca.Function:
        """The Function of :meth:`difference`."""
        q1 = ca.SX.sym("q1", self.nq)
        q0, n = self._q, self._qo
        moved = q1[n:] - q0[n:]
        out = ca.vertcat(se3_difference(q0[:n], q1[:n]), moved) if self.floating else moved
        return self._function("difference", [q0, q1], [out], "dq", names=("q0", "q1"))

    def _placement(self, body: int) -> sp.Placement | None:
        """World placement of a body: a joint's, or the root link's (None: fixed base)."""
        return self._base if body == WORLD else self._world[body]

    def _oMf(self, frame: TreeFrame) -> sp.Placement:
        """World placement of a frame."""
        kMf = (sp.constant(frame.placement[:3, :3]), sp.constant(frame.placement[:3, 3]))
        above = self._placement(frame.joint)
        return kMf if above is None else sp.compose(above, kMf)

    def _columns(self, body: int) -> list[tuple[int, sp.Placement, ca.SX]]:
        """``(column of dq, world placement, motion subspace)`` of every coordinate moving
        ``body``: the free flyer's six (unit subspaces at the root link) first."""
        base = (
            [(k, self._base, sp.constant(np.eye(6)[k])) for k in range(6)]
            if self._base is not None
            else []
        )
        joints = [(self._vo + j, self._world[j], self._S[j]) for j in self._tree.support(body)]
        return base + joints

    @staticmethod
    def _column(placement: sp.Placement, S: ca.SX, point: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Velocity (m/s) of the world ``point`` and angular velocity (rad/s) for a unit
        rate of the subspace ``S`` at ``placement``, world axes."""
        R_j, p_j = placement
        w = ca.mtimes(R_j, S[3:])
        return ca.mtimes(R_j, S[:3]) + sp.cross(w, point - p_j), w

    def _jacobian(self, frame: TreeFrame) -> ca.SX:
        """LOCAL_WORLD_ALIGNED frame Jacobian; column j = S_j moved to the frame origin."""
        _, p_f = self._oMf(frame)
        J = ca.SX(6, self.nv)
        for col, placement, S in self._columns(frame.joint):
            J[:3, col], J[3:, col] = self._column(placement, S, p_f)
        return J

    def _com(self) -> tuple[ca.SX, dict[int, ca.SX]]:
        """World centre of mass (m) and ``m_i c_i`` (kg m, world) of every massive body."""
        if self.mass <= 0.0:
            raise ModelError(self.path, "<inertial> <mass>", "a robot of positive mass (CoM)")
        moments = {}
        for body, (m, c) in self._bodies.items():
            if m > 0.0:
                R, p = self._placement(body)
                moments[body] = m * (ca.mtimes(R, sp.constant(c)) + p)
        return sum(moments.values(), ca.SX.zeros(3)) / self.mass, moments

    def _com_jacobian(self) -> ca.SX:
        """CoM Jacobian: column j is the velocity of the CoM of the bodies j moves,
        weighted by their share of the mass (columns of the free flyer: all bodies)."""
        _, moments = self._com()
        joints = self._tree.joints
        mass = {body: m for body, (m, _) in self._bodies.items()}
        moment = {body: moments.get(body, ca.SX.zeros(3)) for body in mass}
        for i in reversed(range(len(joints))):  # subtree sums, children before parents
            parent = joints[i].parent
            if parent in mass:
                mass[parent] += mass[i]
                moment[parent] = moment[parent] + moment[i]
        J = ca.SX(3, self.nv)
        for body in mass:
            if mass[body] == 0.0:
                continue
            com = moment[body] / mass[body]
            columns = self._columns(body)
            top = columns[:6] if body == WORLD else columns[-1:]  # the coordinates of body
            for col, placement, S in top:
                J[:, col] = self._column(placement, S, com)[0] * (mass[body] / self.mass)
        return J

    def _motions(self, dq: ca.SX, gravity: bool) -> tuple[dict[int, ca.SX], dict[int, ca.SX]]:
        """Forward pass with q̈ = 0: spatial velocity and acceleration of every body frame.

        Featherstone 2008 Table 5.1 (first loop): ``v_i = iXλ v_λ + S_i dq_i`` and
        ``a_i = iXλ a_λ + v_i x (S_i dq_i)``. With ``gravity`` the world frame accelerates
        by ``-g`` so that gravity enters as an inertial force. Keyed by joint index; WORLD
        is the root link (at rest with a fixed base; with a floating base its twist is
        ``dq[:6]`` and its acceleration ``R^T (-g)``, in its own frame).
        """
        zero = ca.SX.zeros(6)
        if self._base is None:
            base_acc = sp.constant(np.concatenate([-GRAVITY, np.zeros(3)])) if gravity else zero
            v, a = {WORLD: zero}, {WORLD: base_acc}
        else:
            lifted = ca.mtimes(self._base[0].T, sp.constant(-GRAVITY))
            v = {WORLD: dq[:6]}
            a = {WORLD: ca.vertcat(lifted, ca.SX.zeros(3)) if gravity else zero}
        for i, joint in enumerate(self._tree.joints):
            vJ = self._S[i] * dq[self._vo + i]
            v[i] = sp.act_inv_motion(self._local[i], v[joint.parent]) + vJ
            a[i] = sp.act_inv_motion(self._local[i], a[joint.parent]) + sp.cross_motion(v[i], vJ)
        return v, a

    def _jdot_qdot(self, frame: TreeFrame) -> ca.SX:
        """Classical acceleration of the frame origin with q̈ = 0, world-aligned axes.

        Spatial to classical: ``a_lin = a_spatial_lin + w x v_lin`` at the frame origin.
        """
        if frame.joint == WORLD and self._base is None:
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
        A floating base's 6 rows are the force collected at the root link (S = identity).
        """
        v, a = self._motions(dq, gravity)
        joints = self._tree.joints
        f = {}
        for body, raw in self._inertias.items():
            inertia = sp.constant(raw)
            f[body] = ca.mtimes(inertia, a[body]) + sp.cross_force(
                v[body], ca.mtimes(inertia, v[body])
            )
        tau = [ca.SX(0)] * len(joints)
        for i in reversed(range(len(joints))):
            tau[i] = ca.dot(self._S[i], f[i])
            parent = joints[i].parent
            if parent in f:
                f[parent] = f[parent] + sp.act_force(self._local[i], f[i])
        return ca.vertcat(f[WORLD], *tau) if self._base is not None else ca.vertcat(*tau)

    def _crba(self) -> ca.SX:
        """Mass matrix by the composite rigid body algorithm (Featherstone 2008 Table 6.2).

        ``Ic_λ += λX*_i Ic_i iX_λ``; ``F = Ic_i S_i``; ``M_ii = S_i^T F``; then F is moved
        up the support of i, ``M_ij = M_ji = S_j^T F`` for every ancestor j. A floating
        base: F moved to the root link is its 6 rows (S = identity), and its 6x6 block the
        composite inertia of the whole robot.
        """
        joints = self._tree.joints
        Ic = {body: sp.constant(raw) for body, raw in self._inertias.items()}
        M = ca.SX(self.nv, self.nv)
        o = self._vo
        for i in reversed(range(len(joints))):
            F = ca.mtimes(Ic[i], self._S[i])
            M[o + i, o + i] = ca.dot(self._S[i], F)
            j = i
            while joints[j].parent != WORLD:
                F = sp.act_force(self._local[j], F)
                j = joints[j].parent
                M[o + i, o + j] = M[o + j, o + i] = ca.dot(self._S[j], F)
            if self._base is not None:
                F = sp.act_force(self._local[j], F)
                M[:6, o + i] = F
                M[o + i, :6] = F.T
            parent = joints[i].parent
            if parent in Ic:
                X = sp.force_transform(self._local[i])
                Ic[parent] = Ic[parent] + ca.mtimes(ca.mtimes(X, Ic[i]), X.T)
        if self._base is not None:
            M[:6, :6] = Ic[WORLD]
        return M
