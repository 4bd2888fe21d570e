"""Task types against independent references: Pinocchio, hand-written control laws,
brute-force distances with finite differences; singular split; bad task tables."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg
import scipy.optimize

from analyzer.errors import CaseError
from analyzer.model import RobotModel
from analyzer.model.spatial import rpy_matrix
from analyzer.tasks import TASK_TYPES, task_from_table
from analyzer.tasks.obstacle_distance import closest_parameters
from analyzer.tasks.orientation import matrix_rpy
from analyzer.tasks.singular_split import manipulability, sign_consistent_qr, split_singular

ROOT = Path(__file__).resolve().parents[1]
PANDA = ROOT / "robots" / "panda.urdf"
PLANAR = ROOT / "robots" / "planar3.urdf"
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
RNG = np.random.default_rng(7)
LEVELS = ("velocity", "acceleration")
KP, KD, LAMBDA = 49.0, 9.0, 3.0  # gains used in the tables below (1/s², 1/s, 1/s)


# ------------------------------------------------------------------------------ helpers


@pytest.fixture(scope="module")
def panda():
    return RobotModel.from_urdf(PANDA)


@pytest.fixture(scope="module")
def planar():
    return RobotModel.from_urdf(PLANAR)


@dataclass
class Numeric:
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    value: np.ndarray
    target: np.ndarray
    error: np.ndarray
    signal: float | None


class Evaluator:
    """A task's expressions compiled once into a Function of (q, dq, t) -> Numeric."""

    def __init__(self, task, model, level: str):
        self.task = task
        q, dq = ca.SX.sym("q", model.nq), ca.SX.sym("dq", model.nq)
        p = ca.SX.sym("p", task.n_params)
        ex = task.expressions(model, q, dq, p, level)
        self.has_signal = ex.signal is not None
        outs = [ex.A, ex.lower, ex.upper, ex.value, ex.target, ex.error]
        outs.append(ex.signal if self.has_signal else ca.SX(0))
        self.f = ca.Function("task", [q, dq, p], [ca.densify(o) for o in outs])
        self.nq = model.nq

    def x0(self, q0: np.ndarray) -> np.ndarray:
        """The task value at the initial state, as the runner computes it (p = 0)."""
        return np.array(self.f(q0, np.zeros(self.nq), np.zeros(self.task.n_params))[3]).ravel()

    def __call__(self, q, dq, t: float = 0.0, x0: np.ndarray | None = None) -> Numeric:
        x0 = self.x0(q) if x0 is None else x0
        p = self.task.parameters(t, x0)
        assert p.shape == (self.task.n_params,)
        out = [np.array(o) for o in self.f(q, dq, p)]
        A = out[0].reshape(-1, self.nq)
        vecs = [o.ravel() for o in out[1:6]]
        assert A.shape == (self.task.rows, self.nq)
        assert all(v.shape == (self.task.rows,) for v in vecs[:2])
        assert all(v.shape == (self.task.dim,) for v in vecs[2:])
        return Numeric(A, *vecs, float(out[6].item()) if self.has_signal else None)


def make(model, level: str, **table):
    table.setdefault("name", "t")
    return task_from_table(table, "tasks[0]", None, model, level)


def gains(level: str) -> dict:
    return {"gain": LAMBDA} if level == "velocity" else {"kp": KP, "kd": KD}


def random_state(model) -> tuple[np.ndarray, np.ndarray]:
    q = model.lower + RNG.uniform(0.1, 0.9, model.nq) * (model.upper - model.lower)
    return q, RNG.normal(0.0, 1.0, model.nq)


class PinFrames:
    """Pinocchio reference: placement, LWA Jacobian and J̇q̇ (classical acceleration, ddq = 0)."""

    def __init__(self, urdf: Path):
        self.model = pin.buildModelFromUrdf(str(urdf))
        self.data = self.model.createData()

    def add_point(self, name: str, parent_frame: str, offset) -> None:
        parent = self.model.frames[self.model.getFrameId(parent_frame)]
        placement = parent.placement * pin.SE3(np.eye(3), np.asarray(offset, dtype=float))
        frame = pin.Frame(name, parent.parentJoint, placement, pin.FrameType.OP_FRAME)
        self.model.addFrame(frame)
        self.data = self.model.createData()

    def __call__(self, frame: str, q, dq):
        fid = self.model.getFrameId(frame)
        pin.forwardKinematics(self.model, self.data, q, dq, np.zeros_like(dq))
        pin.updateFramePlacements(self.model, self.data)
        J = pin.computeFrameJacobian(self.model, self.data, q, fid, LWA)
        acc = pin.getFrameClassicalAcceleration(self.model, self.data, fid, LWA)
        oMf = self.data.oMf[fid]
        return oMf.translation.copy(), oMf.rotation.copy(), J.copy(), acc.vector.copy()


@pytest.fixture(scope="module")
def pin_panda():
    return PinFrames(PANDA)


def hand_law(level, error, v_ref, a_ref, velocity, drift):
    """The documented control laws, written out again from the papers."""
    if level == "velocity":
        return v_ref + LAMBDA * error  # Lee 2012 eq. (27) + feed-forward
    return a_ref + KD * (v_ref - velocity) + KP * error - drift


def cubic(a, b, t, start, duration):
    """Hand-written cubic move a -> b: (x, ẋ, ẍ)."""
    s = (t - start) / duration
    h, h1, h2 = 3 * s**2 - 2 * s**3, 6 * s - 6 * s**2, 6 - 12 * s
    return a + (b - a) * h, (b - a) * h1 / duration, (b - a) * h2 / duration**2


# ---------------------------------------------------------------- frame tasks vs Pinocchio


@pytest.mark.parametrize("level", LEVELS)
@pytest.mark.parametrize("axes", ["xyz", "xz"])
def test_frame_position_matches_pinocchio_and_the_law(panda, pin_panda, level, axes):
    a, b = np.array([0.3, 0.1, 0.5]), np.array([0.4, -0.1, 0.6])
    sel = ["xyz".index(c) for c in axes]
    target = {"type": "line", "from": a[sel].tolist(), "to": b[sel].tolist(), "duration": 2.0}
    task = make(
        panda, level, type="frame_position", frame="ee", axes=axes, target=target, **gains(level)
    )
    ev = Evaluator(task, panda, level)
    x_d, v_d, a_d = cubic(a[sel], b[sel], 0.7, 0.0, 2.0)
    for _ in range(5):
        q, dq = random_state(panda)
        pos, _, J, acc = pin_panda("ee", q, dq)
        out = ev(q, dq, t=0.7)
        np.testing.assert_allclose(out.A, J[sel], atol=1e-10)
        np.testing.assert_allclose(out.value, pos[sel], atol=1e-10)
        expected = hand_law(level, x_d - pos[sel], v_d, a_d, J[sel] @ dq, acc[sel])
        np.testing.assert_allclose(out.lower, expected, atol=1e-9)
        np.testing.assert_allclose(out.upper, expected, atol=1e-9)
        np.testing.assert_allclose(out.error, x_d - pos[sel], atol=1e-10)


def test_planar_position_with_xy_axes(planar):
    pin_planar = PinFrames(PLANAR)
    task = make(planar, "velocity", type="frame_position", frame="ee", axes="xy", target=[1.0, 0.5])
    ev = Evaluator(task, planar, "velocity")
    q, dq = random_state(planar)
    pos, _, J, _ = pin_planar("ee", q, dq)
    out = ev(q, dq)
    np.testing.assert_allclose(out.A, J[:2], atol=1e-10)
    np.testing.assert_allclose(out.lower, 10.0 * (np.array([1.0, 0.5]) - pos[:2]), atol=1e-9)


def rotation_error_reference(R, R_d):
    """sin(θ) k and θ k of R_d Rᵀ = exp(θ k) from Pinocchio's log3."""
    w = pin.log3(R_d @ R.T)
    theta = np.linalg.norm(w)
    return (math.sin(theta) / theta) * w if theta > 0 else w, w


@pytest.mark.parametrize("level", LEVELS)
def test_frame_orientation_matches_pinocchio_and_the_law(panda, pin_panda, level):
    rpy = [2.9, 0.2, -0.4]
    R_d = pin.rpy.rpyToMatrix(np.array(rpy))
    task = make(panda, level, type="frame_orientation", frame="ee", rpy=rpy, **gains(level))
    ev = Evaluator(task, panda, level)
    for _ in range(5):
        q, dq = random_state(panda)
        _, R, J, acc = pin_panda("ee", q, dq)
        out = ev(q, dq)
        sin_axis, _ = rotation_error_reference(R, R_d)
        np.testing.assert_allclose(out.A, J[3:], atol=1e-10)
        np.testing.assert_allclose(out.error, sin_axis, atol=1e-9)
        np.testing.assert_allclose(pin.rpy.rpyToMatrix(out.value), R, atol=1e-9)
        np.testing.assert_allclose(out.target, rpy)
        expected = hand_law(level, sin_axis, 0.0, 0.0, J[3:] @ dq, acc[3:])
        np.testing.assert_allclose(out.lower, expected, atol=1e-8)


def test_orientation_error_is_the_rotation_vector_to_first_order(panda, pin_panda):
    q, dq = random_state(panda)
    _, R, _, _ = pin_panda("ee", q, dq)
    for theta in (1e-1, 1e-2, 1e-3):
        axis = RNG.normal(size=3)
        axis /= np.linalg.norm(axis)
        R_d = pin.exp3(theta * axis) @ R
        rpy = pin.rpy.matrixToRpy(R_d).tolist()
        out = Evaluator(
            make(panda, "velocity", type="frame_orientation", frame="ee", rpy=rpy),
            panda,
            "velocity",
        )(q, dq)
        assert np.linalg.norm(out.error - theta * axis) <= theta**3  # sin θ - θ = O(θ³)
        assert np.linalg.norm(out.error - theta * axis) >= theta**3 / 12  # and not better


@pytest.mark.parametrize("level", LEVELS)
def test_initial_targets_give_zero_error_at_the_initial_state(panda, level):
    q0, _ = random_state(panda)
    for table in (
        {"type": "frame_pose", "frame": "ee", "target": "initial"},
        {"type": "frame_orientation", "frame": "panda_link5"},
        {"type": "posture"},
        {"type": "joint_position", "joints": [1, "panda_joint6"], "target": "initial"},
    ):
        ev = Evaluator(make(panda, level, **table, **gains(level)), panda, level)
        out = ev(q0, np.zeros(panda.nq), t=3.0)
        np.testing.assert_allclose(out.error, 0.0, atol=1e-12)
        np.testing.assert_allclose(out.lower, 0.0, atol=1e-9)  # at rest, J̇q̇ = 0


def test_initial_orientation_at_gimbal_lock_is_held_exactly():
    R = pin.rpy.rpyToMatrix(np.array([0.3, math.pi / 2, -0.8]))
    back = np.array(ca.DM(rpy_matrix(ca.DM(np.array(ca.DM(matrix_rpy(ca.DM(R))))))))
    np.testing.assert_allclose(back, R, atol=1e-12)
    for _ in range(20):
        R = pin.exp3(RNG.normal(size=3))
        rpy = np.array(ca.DM(matrix_rpy(ca.DM(R)))).ravel()
        np.testing.assert_allclose(pin.rpy.rpyToMatrix(rpy), R, atol=1e-12)


@pytest.mark.parametrize("level", LEVELS)
def test_frame_pose_stacks_position_over_orientation(panda, pin_panda, level):
    rpy = [3.0, -0.1, 0.5]
    task = make(
        panda,
        level,
        type="frame_pose",
        frame="link5_point",
        target=[0.2, 0.1, 0.7],
        rpy=rpy,
        **gains(level),
    )
    ev = Evaluator(task, panda, level)
    q, dq = random_state(panda)
    pos, R, J, acc = pin_panda("link5_point", q, dq)
    out = ev(q, dq)
    sin_axis, _ = rotation_error_reference(R, pin.rpy.rpyToMatrix(np.array(rpy)))
    np.testing.assert_allclose(out.A, J, atol=1e-10)
    error = np.concatenate([np.array([0.2, 0.1, 0.7]) - pos, sin_axis])
    np.testing.assert_allclose(out.error, error, atol=1e-9)
    expected = hand_law(level, error, np.zeros(6), np.zeros(6), J @ dq, acc)
    np.testing.assert_allclose(out.lower, expected, atol=1e-8)


# ------------------------------------------------------------------------- joint tasks


@pytest.mark.parametrize("level", LEVELS)
def test_joint_position_and_posture_laws(panda, level):
    q0, _ = random_state(panda)
    q, dq = random_state(panda)
    offset = np.array([0.3, -0.2])
    rel = {"type": "relative", "offset": offset.tolist(), "start": 0.5, "duration": 1.0}
    task = make(
        panda, level, type="joint_position", joints=["panda_joint1", 3], target=rel, **gains(level)
    )
    ev = Evaluator(task, panda, level)
    x0 = ev.x0(q0)
    np.testing.assert_allclose(x0, q0[[0, 3]])
    x_d, v_d, a_d = cubic(x0, x0 + offset, 0.9, 0.5, 1.0)
    out = ev(q, dq, t=0.9, x0=x0)
    np.testing.assert_allclose(out.A, np.eye(7)[[0, 3]])
    np.testing.assert_allclose(
        out.lower, hand_law(level, x_d - q[[0, 3]], v_d, a_d, dq[[0, 3]], 0.0), atol=1e-10
    )

    target = RNG.uniform(-1, 1, 7)
    post = Evaluator(
        make(panda, level, type="posture", target=target.tolist(), **gains(level)), panda, level
    )
    out = post(q, dq)
    np.testing.assert_allclose(out.A, np.eye(7))
    np.testing.assert_allclose(
        out.upper, hand_law(level, target - q, 0.0, 0.0, dq, 0.0), atol=1e-10
    )


JL = {"type": "joint_limit", "joint": "panda_joint2", "lower": -1.0, "upper": 1.2, "buffer": 0.2}


@pytest.mark.parametrize("level", LEVELS)
def test_joint_limit_inequality_bounds_at_the_breakpoints(panda, level):
    """The papers' position-only activation (lookahead 0): branches switch on q alone."""
    extra = {} if level == "velocity" else {"lookahead": 0.0}
    task = make(
        panda, level, **JL, acceleration_limit=7.0, velocity_limit=1.5, **extra, **gains(level)
    )
    ev = Evaluator(task, panda, level)
    assert not task.equality
    limit = 1.5 if level == "velocity" else 7.0
    q, dq = random_state(panda)
    eps = 1e-6
    low, high = -0.8, 1.0  # lower + buffer, upper - buffer
    for qj, inside_low, inside_high in [
        (low - eps, True, False),
        (low + eps, False, False),
        (high - eps, False, False),
        (high + eps, False, True),
        (-1.3, True, False),  # beyond the limit
    ]:
        q[1] = qj
        out = ev(q, dq)
        np.testing.assert_allclose(out.A, np.eye(7)[[1]])
        push_low = hand_law(level, low - qj, 0.0, 0.0, dq[1], 0.0)  # Kim 2019 eq. (19)
        push_high = hand_law(level, high - qj, 0.0, 0.0, dq[1], 0.0)
        # past a border the push back into the range wins over the opposite bound
        lower = push_low if inside_low else min(-limit, push_high) if inside_high else -limit
        upper = push_high if inside_high else max(limit, push_low) if inside_low else limit
        assert out.lower[0] == pytest.approx(lower, abs=1e-12)
        assert out.upper[0] == pytest.approx(upper, abs=1e-12)
        assert out.lower[0] <= out.upper[0]
        assert out.signal == qj
        assert out.target[0] == pytest.approx(min(max(qj, low), high))


@pytest.mark.parametrize("level", ["acceleration", "torque"])
def test_joint_limit_lookahead_signal_switches_the_branches(panda, level):
    """signal = q + lookahead q̇ (default 1/kd); the eq. (19) branches follow the signal."""
    task = make(panda, level, **JL, acceleration_limit=7.0, **gains(level))
    assert task.lookahead == pytest.approx(1.0 / KD)
    ev = Evaluator(task, panda, level)
    q, dq = random_state(panda)
    high = 1.0
    q[1] = high - 0.05  # inside the range by position ...
    for vj in (-1.0, 0.0, 1.0):
        dq[1] = vj
        out = ev(q, dq)
        signal = q[1] + vj / KD
        assert float(out.signal) == pytest.approx(signal, abs=1e-12)
        push_high = hand_law(level, high - q[1], 0.0, 0.0, vj, 0.0)
        if signal > high:  # ... but past the border by the signal: the push is on
            assert out.upper[0] == pytest.approx(push_high, abs=1e-12)
            assert out.lower[0] == pytest.approx(min(-7.0, push_high), abs=1e-12)
        else:
            assert out.upper[0] == pytest.approx(7.0, abs=1e-12)
            assert out.lower[0] == pytest.approx(-7.0, abs=1e-12)


@pytest.mark.parametrize("level", LEVELS)
def test_joint_limit_equality_form_pushes_to_the_nearest_buffer_border(panda, level):
    task = make(panda, level, **JL, form="equality", **gains(level))
    assert task.equality
    ev = Evaluator(task, panda, level)
    q, dq = random_state(panda)
    for qj, border in [(-0.9, -0.8), (0.09, -0.8), (0.11, 1.0), (1.1, 1.0)]:  # midpoint 0.1
        q[1] = qj
        out = ev(q, dq)
        expected = hand_law(level, border - qj, 0.0, 0.0, dq[1], 0.0)
        assert out.lower[0] == pytest.approx(expected, abs=1e-12)
        assert out.upper[0] == pytest.approx(expected, abs=1e-12)
        assert out.target[0] == border


def test_joint_limit_activation_uses_the_task_limits(panda):
    task = make(panda, "velocity", **JL, activation={"type": "joint_limit_buffer"})
    # Lee 2012 eq. (34)-(35) with lower = -1, upper = 1.2, β = the task's buffer 0.2
    assert task.activation_value(1.2) == 1.0
    assert task.activation_value(1.5) == 1.0
    assert task.activation_value(0.1) == 0.0
    assert task.activation_value(1.1) == pytest.approx(0.5)
    assert task.activation_value(-0.9) == pytest.approx(0.5)
    other = make(panda, "velocity", **JL, activation={"type": "joint_limit_buffer", "buffer": 0.1})
    assert other.activation_value(1.0) == 0.0
    assert make(panda, "velocity", **JL).activation_value(1.19) == 1.0  # no table: always on


def test_joint_limit_defaults_come_from_the_urdf(panda):
    task = make(panda, "acceleration", type="joint_limit", joint=3)
    assert (task.lower, task.upper) == (panda.lower[3], panda.upper[3])
    assert task.velocity_limit == panda.velocity_limit[3]


# ---------------------------------------------------------------------- obstacle distance


def segment_points(a, b, n):
    s = np.linspace(0.0, 1.0, n)[:, None]
    return a + s * (b - a)


def brute_distance(robot: tuple, obstacle: tuple, radius: float) -> tuple[float, float, np.ndarray]:
    """Dense sampling of both primitives, then a bounded local refinement.

    Returns (distance to the surface, robot parameter s, unit direction obstacle -> robot).
    """
    ra, rb = robot
    oa, ob = obstacle
    rpts = segment_points(ra, rb, 201) if rb is not None else ra[None]
    opts = segment_points(oa, ob, 201) if ob is not None else oa[None]
    dist = np.linalg.norm(rpts[:, None] - opts[None], axis=2)
    i, j = np.unravel_index(np.argmin(dist), dist.shape)
    n_r, n_o = len(rpts), len(opts)

    def point(a, b, s):
        return a if b is None else a + s * (b - a)

    def f(x):
        return np.linalg.norm(point(ra, rb, x[0]) - point(oa, ob, x[1]))

    x_start = np.array([i / max(n_r - 1, 1), j / max(n_o - 1, 1)])
    res = scipy.optimize.minimize(
        f,
        x_start,
        bounds=[(0, 1), (0, 1)],
        method="L-BFGS-B",
        options={"ftol": 1e-15, "gtol": 1e-12},
    )
    best = res.x if res.fun <= dist[i, j] else x_start
    diff = point(ra, rb, best[0]) - point(oa, ob, best[1])
    return f(best) - radius, best[0], diff / np.linalg.norm(diff)


def none_or_dm(x):
    return None if x is None else ca.DM(x)


def test_closest_points_of_random_segments_vs_brute_force():
    def point(a, b, s):
        return a if b is None else a + float(s) * (b - a)

    for k in range(60):
        a0, a1, b0, b1 = (RNG.normal(size=3) for _ in range(4))
        if k % 6 == 0:  # (nearly) parallel segments
            b1 = b0 + (a1 - a0) * RNG.uniform(-2, 2) + 1e-13 * RNG.normal(size=3)
        ends = [(a1, b1), (None, b1), (a1, None)][k % 3]
        s, t = closest_parameters(ca.DM(a0), none_or_dm(ends[0]), ca.DM(b0), none_or_dm(ends[1]))
        d = np.linalg.norm(point(a0, ends[0], s) - point(b0, ends[1], t))
        assert d == pytest.approx(brute_distance((a0, ends[0]), (b0, ends[1]), 0.0)[0], abs=1e-9)


OBSTACLES = {
    "sphere": {"center": [0.35, 0.25, 0.45], "radius": 0.05},
    "capsule": {"center": [0.35, 0.25, 0.2], "center_end": [0.3, 0.35, 0.9], "radius": 0.04},
}


@pytest.mark.parametrize("obstacle", sorted(OBSTACLES))
@pytest.mark.parametrize("robot", ["point", "segment"])
def test_obstacle_distance_and_jacobian_vs_brute_force(panda, pin_panda, robot, obstacle):
    spec = OBSTACLES[obstacle]
    prim = (
        {"frame": "link3_point", "frame_end": "panda_link4"}
        if robot == "segment"
        else {"frame": "panda_link4"}
    )
    task = make(
        panda,
        "velocity",
        type="obstacle_distance",
        **prim,
        **spec,
        d_ref=0.1,
        buffer=0.03,
        gain=LAMBDA,
    )
    ev = Evaluator(task, panda, "velocity")
    obs = (np.array(spec["center"]), np.array(spec["center_end"]) if "center_end" in spec else None)

    def reference(q):
        a = pin_panda(prim["frame"], q, np.zeros(7))[0]
        b = pin_panda(prim["frame_end"], q, np.zeros(7))[0] if "frame_end" in prim else None
        return brute_distance((a, b), obs, spec["radius"])[0]

    h = 1e-6
    for _ in range(4):
        q, dq = random_state(panda)
        out = ev(q, dq)
        d = reference(q)
        assert out.value[0] == pytest.approx(d, abs=1e-9)
        assert out.signal == pytest.approx(d, abs=1e-9)
        grad = np.array(
            [(reference(q + h * e) - reference(q - h * e)) / (2 * h) for e in np.eye(7)]
        )
        np.testing.assert_allclose(out.A[0], grad, atol=2e-6)
        assert out.lower[0] == pytest.approx(LAMBDA * (0.13 - d), abs=1e-8)
        assert out.upper[0] == math.inf
        assert out.target[0] == pytest.approx(0.13)


def test_obstacle_acceleration_bound_with_an_offset_point(panda):
    pins = PinFrames(PANDA)
    offset = [0.02, -0.03, 0.08]
    pins.add_point("probe", "panda_link6", offset)
    spec = OBSTACLES["sphere"]
    task = make(
        panda,
        "acceleration",
        type="obstacle_distance",
        frame="panda_link6",
        offset=offset,
        **spec,
        kp=KP,
        kd=KD,
    )
    ev = Evaluator(task, panda, "acceleration")
    center = np.array(spec["center"])
    for _ in range(4):
        q, dq = random_state(panda)
        p, _, J, acc = pins("probe", q, dq)
        out = ev(q, dq)
        u = (p - center) / np.linalg.norm(p - center)
        d = np.linalg.norm(p - center) - spec["radius"]
        np.testing.assert_allclose(out.A[0], u @ J[:3], atol=1e-10)
        # Kim 2019 eq. (24) with the drift u_cᵀ J̇_p q̇ subtracted
        expected = KP * (0.15 + 0.05 - d) - KD * (u @ J[:3] @ dq) - u @ acc[:3]
        assert out.lower[0] == pytest.approx(expected, abs=1e-8)


def test_obstacle_segment_acceleration_drift_interpolates_the_ends(panda, pin_panda):
    spec = OBSTACLES["capsule"]
    task = make(
        panda,
        "acceleration",
        type="obstacle_distance",
        frame="link3_point",
        frame_end="panda_link4",
        **spec,
        kp=KP,
        kd=KD,
    )
    ev = Evaluator(task, panda, "acceleration")
    obs = (np.array(spec["center"]), np.array(spec["center_end"]))
    q, dq = random_state(panda)
    a, _, Ja, acc_a = pin_panda("link3_point", q, dq)
    b, _, Jb, acc_b = pin_panda("panda_link4", q, dq)
    d, s, u = brute_distance((a, b), obs, spec["radius"])
    J = (1 - s) * Ja[:3] + s * Jb[:3]
    drift = u @ ((1 - s) * acc_a[:3] + s * acc_b[:3])
    out = ev(q, dq)
    assert out.lower[0] == pytest.approx(KP * (0.2 - d) - KD * (u @ J @ dq) - drift, abs=1e-6)


def test_obstacle_geometry_and_distance_activation(panda):
    task = make(
        panda,
        "velocity",
        type="obstacle_distance",
        frame="ee",
        **OBSTACLES["capsule"],
        activation={"type": "distance"},
    )
    geometry = task.obstacle_geometry()
    assert geometry["kind"] == "capsule"
    assert geometry["center"] == OBSTACLES["capsule"]["center"]
    assert geometry["center_end"] == OBSTACLES["capsule"]["center_end"]
    assert geometry["radius"] == 0.04
    # Kim 2019 Sec. IV-C: 1 below d_ref, 0 beyond d_ref + α_c (task defaults 0.15, 0.05)
    assert task.activation_value(0.1) == 1.0
    assert task.activation_value(0.25) == 0.0
    assert task.activation_value(0.175) == pytest.approx(0.5)


# ------------------------------------------------------------------------- singular split


def near_singular(m: int, n: int, sigma_min: float) -> np.ndarray:
    U, _ = np.linalg.qr(RNG.normal(size=(m, m)))
    V, _ = np.linalg.qr(RNG.normal(size=(n, n)))
    sigma = np.concatenate([RNG.uniform(0.5, 2.0, m - 1), [sigma_min]])
    return U @ np.diag(sigma) @ V[:m]


@pytest.mark.parametrize("m", [2, 3, 6])
def test_split_singular_properties(m):
    for _ in range(5):
        A = near_singular(m, 7, 1e-4)
        b = RNG.normal(size=m)
        (A_ns, lo_ns, up_ns), (A_s, lo_s, up_s) = split_singular(A, b, b)
        assert A_ns.shape == (m - 1, 7) and A_s.shape == (1, 7)
        stacked = np.vstack([A_ns, A_s])
        # stacked = Qᵀ A with Q orthonormal: same Gram matrix, same row space
        np.testing.assert_allclose(stacked @ stacked.T, (stacked @ stacked.T).T)
        np.testing.assert_allclose(
            np.linalg.svd(stacked, compute_uv=False), np.linalg.svd(A, compute_uv=False), atol=1e-12
        )
        Q = np.linalg.lstsq(stacked.T, A.T, rcond=None)[0].T  # A = Q stacked
        np.testing.assert_allclose(Q.T @ Q, np.eye(m), atol=1e-9)
        np.testing.assert_allclose(Q @ stacked, A, atol=1e-12)
        # equality bounds: the projection is exact (A u = b iff both sub-tasks hold)
        np.testing.assert_allclose(np.concatenate([lo_ns, lo_s]), Q.T @ b, atol=1e-9)
        np.testing.assert_allclose(np.concatenate([up_ns, up_s]), Q.T @ b, atol=1e-9)
        # the singular direction carries the small singular value
        norm_s = np.linalg.norm(A_s)
        assert 1e-4 - 1e-12 <= norm_s <= 1e-4 * 10 * math.sqrt(7)
        assert norm_s < np.linalg.norm(A_ns, axis=1).min()


def test_split_singular_inequality_bounds_are_a_relaxation():
    A = near_singular(4, 7, 1e-3)
    lower, upper = -RNG.uniform(0.1, 1.0, 4), RNG.uniform(0.1, 1.0, 4)
    lower[1] = -math.inf
    (A_ns, lo_ns, up_ns), (A_s, lo_s, up_s) = split_singular(A, lower, upper)
    lo, up = np.concatenate([lo_ns, lo_s]), np.concatenate([up_ns, up_s])
    assert not np.any(np.isnan(lo)) and not np.any(np.isnan(up))
    assert np.all(lo <= up)
    Q = np.linalg.lstsq(np.vstack([A_ns, A_s]).T, A.T, rcond=None)[0].T
    finite_lower = np.where(np.isinf(lower), -10.0, lower)
    for _ in range(500):
        y = RNG.uniform(finite_lower, upper)  # any y in the box ...
        z = Q.T @ y  # ... maps into the split bounds
        assert np.all(z >= lo - 1e-12) and np.all(z <= up + 1e-12)


def test_sign_consistent_qr_is_a_pivoted_qr_with_positive_leading_components():
    A = RNG.normal(size=(4, 7))
    Q, perm = sign_consistent_qr(A)
    np.testing.assert_allclose(Q.T @ Q, np.eye(4), atol=1e-12)
    R = Q.T @ A[:, perm]
    np.testing.assert_allclose(np.tril(R, -1), 0.0, atol=1e-12)  # upper trapezoidal
    assert np.all(np.diff(np.abs(np.diag(R))) <= 1e-12)  # pivots by decreasing magnitude
    assert np.all(Q[np.argmax(np.abs(Q), axis=0), range(4)] > 0)


def test_split_singular_is_sign_consistent_under_small_perturbations():
    # Householder QR flips a column of Q when the first entry of its pivot column
    # changes sign; the largest-component sign convention must hide that flip
    A = RNG.normal(size=(3, 7))
    lead = np.argmax(np.linalg.norm(A, axis=0))
    A[:, lead] *= 3.0  # the first pivot
    splits = []
    for first_entry in (1e-9, -1e-9):
        B = A.copy()
        B[0, lead] = first_entry
        splits.append(split_singular(B, np.zeros(3), np.zeros(3)))
    for (a_rows, _, _), (b_rows, _, _) in zip(*splits, strict=True):
        np.testing.assert_allclose(a_rows, b_rows, atol=1e-8)
    for _ in range(20):
        A = near_singular(3, 7, 1e-2)
        (A_ns, _, _), (A_s, _, _) = split_singular(A, np.zeros(3), np.zeros(3))
        B = A + 1e-8 * RNG.normal(size=A.shape)
        (B_ns, _, _), (B_s, _, _) = split_singular(B, np.zeros(3), np.zeros(3))
        np.testing.assert_allclose(B_ns, A_ns, atol=1e-6)
        np.testing.assert_allclose(B_s, A_s, atol=1e-6)


@pytest.mark.parametrize("shape", [(6, 7), (3, 7), (1, 7), (3, 3), (5, 3)])
def test_pivoted_qr_is_scipys_bit_for_bit(shape):
    """The direct LAPACK calls give scipy.linalg.qr(pivoting=True)'s Q and P exactly, for
    wide, square and tall rows, near-singular and with repeated columns."""
    from analyzer.tasks.singular_split import pivoted_qr

    rng = np.random.default_rng(shape[0] * 10 + shape[1])
    for i in range(60):
        A = rng.standard_normal(shape)
        if i % 3 == 0:
            A[-1] = 1e-3 * A[0] + 1e-9 * A[-1]  # nearly dependent rows
        if i % 4 == 0 and shape[1] > 2:
            A[:, 1] = A[:, 2]  # equal columns: a tie for the pivot
        Q_ref, _, perm_ref = scipy.linalg.qr(A, pivoting=True)
        Q, perm = pivoted_qr(A)
        np.testing.assert_array_equal(Q, Q_ref)
        np.testing.assert_array_equal(perm, perm_ref)
    with pytest.raises(ValueError, match="infs or NaNs"):
        pivoted_qr(np.full(shape, np.nan))


def test_manipulability_is_the_product_of_singular_values():
    A = RNG.normal(size=(3, 7))
    assert manipulability(A) == pytest.approx(np.prod(np.linalg.svd(A, compute_uv=False)))
    assert manipulability(np.ones((2, 7))) == pytest.approx(0.0, abs=1e-6)


def test_singular_and_manipulability_activation_tables(panda):
    task = make(
        panda,
        "velocity",
        type="frame_position",
        frame="ee",
        target="initial",
        singular={"w_min": 0.01, "w_max": 0.05},
        activation={"type": "manipulability", "w_min": 0.02, "w_max": 0.04},
    )
    assert (task.singular.w_min, task.singular.w_max) == (0.01, 0.05)
    q, dq = random_state(panda)
    out = Evaluator(task, panda, "velocity")(q, dq)
    assert out.signal == pytest.approx(manipulability(out.A), rel=1e-9)
    assert task.activation_value(0.05) == 1.0
    assert task.activation_value(0.01) == 0.0


# --------------------------------------------------------------------------- bad tables

FP = {"name": "ee", "type": "frame_position", "frame": "ee", "target": [0.3, 0.0, 0.5]}


@pytest.mark.parametrize(
    ("table", "level", "key", "words"),
    [
        ({**FP, "colour": "red"}, "velocity", "tasks[2].colour", "unknown key"),
        ({k: v for k, v in FP.items() if k != "frame"}, "velocity", "tasks[2].frame", "missing"),
        ({k: v for k, v in FP.items() if k != "name"}, "velocity", "tasks[2].name", "missing"),
        ({**FP, "weight": "heavy"}, "velocity", "tasks[2].weight", "finite number"),
        ({**FP, "weight": -1.0}, "velocity", "tasks[2].weight", "positive"),
        ({**FP, "gain": 0.0}, "velocity", "tasks[2].gain", "positive"),
        ({**FP, "kp": 10.0}, "velocity", "tasks[2].kp", "velocity level"),
        ({**FP, "target": [0.3, 0.0]}, "velocity", "tasks[2].target", 'axes = "xy"'),
        ({**FP, "target": [0.3, 0.0], "axes": "xyz"}, "velocity", "tasks[2].target", "3 numbers"),
        ({**FP, "axes": "xw"}, "velocity", "tasks[2].axes", "xyz"),
        ({**FP, "type": "hover"}, "velocity", "tasks[2].type", "frame_position"),
        ({**FP, "frame": "tool0"}, "velocity", "tasks[2].frame", "leaf frames: "),
        (
            {"name": "j", "type": "joint_position", "joints": ["elbow"], "target": [0]},
            "velocity",
            "tasks[2].joints",
            "panda_joint1",
        ),
        (
            {"name": "j", "type": "joint_position", "joints": [9], "target": [0]},
            "velocity",
            "tasks[2].joints",
            "0..6",
        ),
        (
            {"name": "j", "type": "joint_position", "joints": [0, 1], "target": [0]},
            "velocity",
            "tasks[2].target",
            "2 numbers",
        ),
        (
            {"name": "j", "type": "posture", "target": [0] * 6},
            "velocity",
            "tasks[2].target",
            "7 numbers",
        ),
        (
            {"name": "j", "type": "joint_limit", "joint": "j9"},
            "velocity",
            "tasks[2].joint",
            "joint name",
        ),
        (
            {"name": "j", "type": "joint_limit", "joint": 1, "buffer": 2.0},
            "velocity",
            "tasks[2].buffer",
            "half",
        ),
        (
            {"name": "j", "type": "joint_limit", "joint": 1, "form": "soft"},
            "velocity",
            "tasks[2].form",
            "inequality",
        ),
        (
            {**JL, "name": "j", "activation": {"type": "distance"}},
            "velocity",
            "tasks[2].activation.type",
            "joint_limit_buffer",
        ),
        (
            {**JL, "name": "j", "activation": {"type": "joint_limit_buffer", "buffer": -0.1}},
            "velocity",
            "tasks[2].activation.buffer",
            "positive",
        ),
        (
            {**JL, "name": "j", "activation": {"type": "joint_limit_buffer", "buffer": 1.5}},
            "velocity",
            "tasks[2].activation.buffer",
            "half the joint range",
        ),
        (
            {**JL, "name": "j", "activation": {"type": "joint_limit_buffer", "lower": 0}},
            "velocity",
            "tasks[2].activation.lower",
            "unknown key",
        ),
        ({**JL, "name": "j", "activation": "on"}, "velocity", "tasks[2].activation", "a table"),
        (
            {**FP, "activation": {"type": "manipulability", "w_min": 0.1}},
            "velocity",
            "tasks[2].activation.w_max",
            "missing",
        ),
        (
            {**FP, "activation": {"type": "manipulability", "w_min": 0.1, "w_max": 0.1}},
            "velocity",
            "tasks[2].activation.w_max",
            "> w_min",
        ),
        ({**FP, "singular": {"w_min": 0.1}}, "velocity", "tasks[2].singular.w_max", "missing"),
        (
            {"name": "p", "type": "posture", "activation": {"type": "distance"}},
            "velocity",
            "tasks[2].activation",
            "no state signal",
        ),
        (
            {"name": "o", "type": "frame_orientation", "frame": "ee", "rpy": [0, 0]},
            "velocity",
            "tasks[2].rpy",
            "3 numbers",
        ),
        (
            {"name": "o", "type": "frame_orientation", "frame": "ee", "orientation": "final"},
            "velocity",
            "tasks[2].orientation",
            "initial",
        ),
        (
            {"name": "o", "type": "obstacle_distance", "frame": "ee", "center": [0, 0, 0]},
            "velocity",
            "tasks[2].radius",
            "missing",
        ),
        (
            {
                "name": "o",
                "type": "obstacle_distance",
                "frame": "ee",
                "frame_end": "panda_link6",
                "offset": [0, 0, 0],
                "center": [0, 0, 0],
                "radius": 0.1,
            },
            "velocity",
            "tasks[2].offset",
            "segment",
        ),
        (
            {
                "name": "o",
                "type": "obstacle_distance",
                "frame": "ee",
                "center": [0, 0, 0],
                "center_end": [0, 0, 0],
                "radius": 0.1,
            },
            "velocity",
            "tasks[2].center_end",
            "different",
        ),
        (FP, "jerk", "level", "velocity"),
    ],
)
def test_bad_task_tables_name_the_key(panda, table, level, key, words):
    with pytest.raises(CaseError) as info:
        task_from_table(table, "tasks[2]", Path("cases/x.toml"), panda, level)
    message = str(info.value)
    assert message.startswith("cases/x.toml: ")
    assert info.value.key == key
    assert words in message


MINIMAL = {
    "frame_position": {"frame": "ee", "target": "initial"},
    "frame_orientation": {"frame": "ee"},
    "frame_pose": {"frame": "ee", "target": "initial"},
    "posture": {},
    "joint_position": {"joints": [0], "target": "initial"},
    "joint_limit": {"joint": 0},
    "obstacle_distance": {"frame": "ee", "center": [0.5, 0, 0.5], "radius": 0.1},
    "contact": {"frame": "ee"},
    "com": {"target": "initial"},
}
"""The required keys of every registered type, written by hand (not from the declarations)."""


def test_every_registered_type_builds_from_a_minimal_table(panda):
    minimal = MINIMAL
    assert set(minimal) == set(TASK_TYPES)
    for kind, table in minimal.items():
        task = task_from_table(
            {"name": kind, "type": kind, **table}, "tasks[0]", None, panda, "torque"
        )
        assert isinstance(task, TASK_TYPES[kind])
        assert task.weight == 1.0 and task.activation is None
        # documented defaults (a contact's motion constraint: kp = 0, kd = 2 sqrt(kp))
        gains = (0.0, 0.0) if kind == "contact" else (100.0, 20.0)
        assert (task.gains.kp, task.gains.kd) == gains


@pytest.mark.parametrize(
    ("table", "key", "words"),
    [
        ({**FP, "frame": "panda_lnk8"}, "tasks[2].frame", "did you mean 'panda_link8'"),
        ({**FP, "frame": "EE"}, "tasks[2].frame", "did you mean 'ee'"),
        ({**FP, "type": "frame_positon"}, "tasks[2].type", "did you mean 'frame_position'"),
        ({**FP, "frme": "ee"}, "tasks[2].frme", "did you mean 'frame'"),
        (
            {"name": "j", "type": "joint_position", "joints": ["panda_jiont4"], "target": [0]},
            "tasks[2].joints",
            "did you mean 'panda_joint4'",
        ),
        (
            {"name": "j", "type": "joint_position", "joint": [0], "target": [0]},
            "tasks[2].joint",
            "did you mean 'joints'",
        ),
    ],
)
def test_misspelt_names_get_the_closest_matches(panda, table, key, words):
    with pytest.raises(CaseError) as info:
        task_from_table(table, "tasks[2]", Path("cases/x.toml"), panda, "velocity")
    assert info.value.key == key
    assert words in str(info.value)


def test_unknown_frame_lists_every_leaf_frame_not_a_truncated_list(panda):
    with pytest.raises(CaseError) as info:
        task_from_table({**FP, "frame": "tool0"}, "tasks[0]", None, panda, "velocity")
    message = str(info.value)
    for leaf in ("link3_point", "link5_point", "ee"):
        assert repr(leaf) in message
    assert "..." not in message


# --------------------------------------------------------------------- key declarations


def parse(panda, task_type: str, level: str = "torque", **keys):
    table = {"name": task_type, "type": task_type, **MINIMAL[task_type], **keys}
    return task_from_table(table, "tasks[0]", None, panda, level)


@pytest.mark.parametrize("kind", sorted(MINIMAL))
def test_declared_required_keys_are_the_ones_the_parser_requires(panda, kind):
    declared = {k.name for k in TASK_TYPES[kind].table_keys() if k.required}
    assert declared == {"name", "type", *MINIMAL[kind]}
    for name in MINIMAL[kind]:
        table = {"name": kind, "type": kind, **MINIMAL[kind]}
        del table[name]
        with pytest.raises(CaseError, match="missing") as info:
            task_from_table(table, "tasks[0]", None, panda, "torque")
        assert info.value.key == f"tasks[0].{name}"


@pytest.mark.parametrize("kind", sorted(MINIMAL))
def test_declared_number_constraints_are_enforced(panda, kind):
    checked = [k for k in TASK_TYPES[kind].table_keys() if k.check]
    assert checked, "every type has constrained numbers (weight at least)"
    for key in checked:
        bad = 0.0 if key.check == "positive" else -1.0
        with pytest.raises(CaseError) as info:
            parse(panda, kind, **{key.name: bad})
        assert info.value.key == f"tasks[0].{key.name}"


@pytest.mark.parametrize("kind", sorted(MINIMAL))
def test_only_declared_keys_are_accepted(panda, kind):
    names = {k.name for k in TASK_TYPES[kind].table_keys()}
    every = {k.name for cls in TASK_TYPES.values() for k in cls.table_keys()}
    for name in sorted(every - names):
        with pytest.raises(CaseError, match="unknown key") as info:
            parse(panda, kind, **{name: 1.0})
        assert info.value.key == f"tasks[0].{name}"


def test_declared_numeric_defaults_are_the_parsed_ones(panda):
    jl = parse(panda, "joint_limit")
    assert (jl.buffer, jl.acceleration_limit, jl.form) == (0.1, 10.0, "inequality")
    assert jl.velocity_limit == panda.velocity_limit[0]  # "URDF velocity limit"
    ob = parse(panda, "obstacle_distance")
    assert (ob.d_ref, ob.buffer, ob.offset) == (0.15, 0.05, (0.0, 0.0, 0.0))
    keys = {k.name: k for k in TASK_TYPES["obstacle_distance"].table_keys()}
    assert (keys["d_ref"].default, keys["buffer"].default) == (ob.d_ref, ob.buffer)
    assert keys["weight"].default == ob.weight and keys["gain"].default == ob.gains.gain


def test_unknown_key_hint_says_what_the_close_key_must_be(panda):
    with pytest.raises(CaseError) as info:
        task_from_table(
            {"name": "j", "type": "joint_position", "joint": [0], "target": [0]},
            "tasks[0]",
            None,
            panda,
            "velocity",
        )
    assert "did you mean 'joints' (list of joint names or 0-based indices)?" in str(info.value)


def test_bad_target_value_says_a_list_of_n_numbers(panda):
    with pytest.raises(CaseError, match="a list of 2 numbers") as info:
        parse(panda, "frame_position", "velocity", axes="xy", target=0.5)
    assert info.value.key == "tasks[0].target"


def test_default_gains_at_the_torque_level_are_noted(panda):
    from analyzer.tasks import task_notes

    ee = parse(panda, "frame_position", gain=5.0)
    assert (ee.gains.kp, ee.gains.kd) == (5.0, pytest.approx(4.4721, abs=1e-4))
    assert ee.notes == (
        "tasks.frame_position: kp = gain = 5 1/s², kd defaults to 2*sqrt(kp) = 4.47 1/s",
    )
    jl = parse(panda, "joint_limit", kp=400.0)
    assert jl.notes == ("tasks.joint_limit: kd defaults to 2*sqrt(kp) = 40 1/s",)
    quiet = parse(panda, "posture", kp=400.0, kd=30.0)
    assert quiet.notes == ()
    assert parse(panda, "posture", "velocity", gain=5.0).notes == ()  # λ only: nothing filled
    assert task_notes([ee, quiet, jl]) == ee.notes + jl.notes
    assert task_notes({"ee": ee}) == ee.notes
