"""Contacts in the torque-level HQP (analyzer.controllers.hqp.contacts) on synthetic numbers.

References are independent of the controller: the dynamics identity, scipy solving the
same hierarchy level by level, closed-form forces of a symmetric stance and of a friction
cone that binds, and a linear program over the generators of a rectangle's contact
wrench cone.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import null_space
from scipy.optimize import linprog, minimize

from analyzer.controllers.base import ContactRows, StepInput, TaskRows
from analyzer.controllers.hqp import HQPController
from analyzer.controllers.hqp.contacts import force_rows, tangents

G = 9.81  # m/s²


def _controller(nv: int, *, floating: bool = True, **options) -> HQPController:
    return HQPController(nq=nv, level="torque", transition="abrupt", floating=floating, **options)


def _input(old, new, beta, tasks, contacts, M, h) -> StepInput:
    """A torque-level step input at rest (q = dq = 0) from ``old`` to ``new`` at ``beta``."""
    return StepInput(
        t=0.0,
        q=np.zeros(M.shape[0]),
        dq=np.zeros(M.shape[0]),
        tasks=tasks,
        old=old,
        new=new,
        beta=beta,
        mass_matrix=M,
        bias=h,
        contacts=contacts,
    )


def _step(ctrl, stack, tasks, contacts, M, h) -> object:
    return ctrl.step(_input(stack, stack, 1.0, tasks, contacts, M, h))


def _point(name, J, desired, mu=0.5, f_min=0.0, f_max=np.inf) -> ContactRows:
    return ContactRows(name, "point", J, desired, mu, np.array([0.0, 0.0, 1.0]), f_min, f_max)


# --------------------------------------------------------------------------- random stances


def _stance(seed: int):
    """Random SPD M, contacts with random full-rank J, a feasible contact level (built
    around a known v̇0 and forces inside the cone) and a conflicting acceleration task."""
    rng = np.random.default_rng(seed)
    n = 2 + seed % 3
    nv = 6 + n
    k = 2
    B = rng.normal(size=(nv, nv))
    M = B @ B.T + nv * np.eye(nv)
    Js = [rng.normal(size=(3, nv)) for _ in range(k)]
    vdot0 = rng.normal(size=nv)
    f0 = [np.array([*rng.uniform(-0.2, 0.2, 2), 1.0]) * rng.uniform(5, 20) for _ in range(k)]
    J = np.vstack(Js)
    h = rng.normal(size=nv)
    h[:6] = -M[:6] @ vdot0 + J[:, :6].T @ np.concatenate(f0)  # rows 0..5 hold at (v̇0, f0)
    contacts = {f"c{i}": _point(f"c{i}", Js[i], Js[i] @ vdot0, mu=0.4) for i in range(k)}
    A = rng.normal(size=(4, nv))
    b = A @ vdot0 + 30.0 * rng.normal(size=4)  # far from the contact level's reach
    return M, h, contacts, TaskRows("acc", A, b, b, True)


def _scipy_level(M, h, contacts, task, eps):
    """The task level (last, damped) of the hierarchy, by SLSQP: min ‖A v̇ − b‖² +
    eps (‖M v̇ + h − Jᵀ f‖² + ‖f‖²) s.t. the contact level written out directly (the
    equalities eliminated by a null-space basis, exact gradients)."""
    nv = M.shape[0]
    names = list(contacts)
    J = np.vstack([contacts[c].jacobian for c in names])
    nf = J.shape[0]
    # the objective as ‖R x − r‖² with x = [v̇; f]
    R = np.vstack(
        [
            np.hstack([task.A, np.zeros((task.dim, nf))]),
            np.sqrt(eps) * np.hstack([M, -J.T]),
            np.sqrt(eps) * np.hstack([np.zeros((nf, nv)), np.eye(nf)]),
        ]
    )
    r = np.concatenate([task.lower, -np.sqrt(eps) * h, np.zeros(nf)])
    # equalities E x = d: the unactuated dynamics rows and the motion constraints
    E = np.vstack(
        [np.hstack([M[:6], -J[:, :6].T])]
        + [np.hstack([contacts[c].jacobian, np.zeros((3, nf))]) for c in names]
    )
    d = np.concatenate([-h[:6], *(contacts[c].desired for c in names)])
    x_p = np.linalg.lstsq(E, d, rcond=None)[0]
    Z = null_space(E)
    # pyramid and normal force: C x >= 0
    C = np.zeros((5 * len(names), nv + nf))
    for i, c in enumerate(names):
        mu, k = contacts[c].friction / np.sqrt(2.0), nv + 3 * i  # the inscribed pyramid
        for j, (col, sign) in enumerate([(0, -1), (0, 1), (1, -1), (1, 1)]):
            C[5 * i + j, k + col], C[5 * i + j, k + 2] = sign, mu
        C[5 * i + 4, k + 2] = 1.0
    Rz, rz = R @ Z, r - R @ x_p
    scale = 1.0 / max(1.0, rz @ rz)
    res = minimize(
        lambda y: scale * np.sum((Rz @ y - rz) ** 2),
        np.zeros(Z.shape[1]),
        jac=lambda y: 2.0 * scale * Rz.T @ (Rz @ y - rz),
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": lambda y: C @ (x_p + Z @ y), "jac": lambda y: C @ Z}],
        options={"ftol": 1e-13, "maxiter": 1000},
    )
    return res, x_p + Z @ res.x


@pytest.mark.parametrize("mode", ["fused", "reference"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_stance_matches_scipy_and_dynamics(seed, mode):
    M, h, contacts, task = _stance(seed)
    nv = M.shape[0]
    eps = 1e-3
    ctrl = _controller(nv, regularization=eps, mode=mode)
    stack = (("c0", "c1"), ("acc",))
    res = _step(ctrl, stack, {"acc": task}, contacts, M, h)
    assert res.found, res.status
    vd = res.command
    f = np.concatenate([res.forces["c0"], res.forces["c1"]])
    J = np.vstack([contacts["c0"].jacobian, contacts["c1"].jacobian])
    # unactuated dynamics rows, motion constraints, pyramid and force bounds; the
    # tolerance 1e-9 is relative to the largest term of the rows (measured with qpOASES:
    # 4e-9 to 2e-8 absolute for terms of 30 to 400, at most 3e-10 relative)
    scale = max(1.0, *(np.abs(t).max() for t in (M @ vd, J.T @ f, h)))
    assert np.abs((M @ vd + h - J.T @ f)[:6]).max() < 1e-9 * scale
    for name, c in contacts.items():
        assert np.abs(c.jacobian @ vd - c.desired).max() < 1e-9 * scale
        fx, fy, fz = res.forces[name]
        mu_p = c.friction / np.sqrt(2.0)
        assert fz >= -1e-9
        assert abs(fx) <= mu_p * fz + 1e-9 and abs(fy) <= mu_p * fz + 1e-9
        assert np.hypot(fx, fy) <= c.friction * fz + 1e-9  # inside the Coulomb cone
    # τ reproduces the dynamics: M v̇ + h − Sᵀ τ − Jᵀ f = 0
    S_tau = np.concatenate([np.zeros(6), res.torque])
    assert res.torque.shape == (nv - 6,)
    assert np.abs(M @ vd + h - S_tau - J.T @ f).max() < 1e-9 * scale
    # the lower level is optimal: scipy on the same hierarchy
    ref, x_ref = _scipy_level(M, h, contacts, task, eps)
    assert ref.success, ref.message
    x = np.concatenate([vd, f])
    assert np.abs(x - x_ref).max() < 1e-6 * max(1.0, np.abs(x_ref).max())
    # level commands: one per nominal level, the contact level's solution first
    assert len(res.level_commands) == 2
    assert np.allclose(res.level_commands[1], vd)


def test_the_friction_cone_binds_in_the_random_stances():
    """The conflicting task pushes at least one pyramid face to its bound (otherwise the
    test above would not exercise the inequalities)."""
    bound = 0
    for seed in range(3):
        M, h, contacts, task = _stance(seed)
        res = _step(
            _controller(M.shape[0]), (("c0", "c1"), ("acc",)), {"acc": task}, contacts, M, h
        )
        for name, c in contacts.items():
            fx, fy, fz = res.forces[name]
            mu_p = c.friction / np.sqrt(2.0)
            bound += min(mu_p * fz - abs(fx), mu_p * fz - abs(fy), fz) < 1e-7
    assert bound > 0


# --------------------------------------------------------------------------- closed forms


def _skew(r):
    return np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])


def _rigid_body(mass=12.0, inertia=(0.3, 0.5, 0.6)):
    """A single rigid body, base frame at its centre of mass, at rest: M = diag(m I, I_c),
    h = the gravity rows [0, 0, m g, 0, 0, 0] (= rnea(q, 0, 0))."""
    M = np.diag([mass] * 3 + list(inertia))
    h = np.array([0.0, 0.0, mass * G, 0.0, 0.0, 0.0])
    return M, h


def _foot(r):
    """Linear Jacobian of a point rigidly attached at r from the centre of mass
    (world-aligned): v_p = v + ω × r."""
    return np.hstack([np.eye(3), -_skew(np.asarray(r, float))])


@pytest.mark.parametrize("eps, tangential", [(1e-3, 1e-8), (1e-6, 1e-6)])
def test_symmetric_stance_carries_m_g_over_four(eps, tangential):
    """Four feet placed symmetrically about the centre of mass: each carries m g / 4.
    The normal forces are fixed by the dynamics; the internal tangential forces only by
    the damping ε ‖f‖², so they are resolved to about tangential · m g (measured with
    qpOASES: 1e-5 N at ε = 1e-6, 1e-8 N at ε = 1e-3)."""
    mass = 12.0
    M, h = _rigid_body(mass)
    feet = {
        f"foot{i}": (sx * 0.2, sy * 0.15, -0.3)
        for i, (sx, sy) in enumerate([(1, 1), (1, -1), (-1, 1), (-1, -1)])
    }
    contacts = {n: _point(n, _foot(r), np.zeros(3), mu=0.7) for n, r in feet.items()}
    hold = TaskRows("hold", np.eye(6), np.zeros(6), np.zeros(6), True)
    stack = (tuple(feet), ("hold",))
    res = _step(_controller(6, regularization=eps), stack, {"hold": hold}, contacts, M, h)
    assert res.found, res.status
    assert res.torque.shape == (0,)
    weight = mass * G
    for name in feet:
        fx, fy, fz = res.forces[name]
        assert fz == pytest.approx(weight / 4, abs=1e-8 * weight)
        assert max(abs(fx), abs(fy)) < tangential * weight
    assert np.abs(res.command).max() < 1e-7


def test_friction_cone_limits_a_tangential_push():
    """A body on a Cartesian leg (3 actuated prismatic joints between the centre of mass
    and a point foot): the push asks a_x = 10 m/s² with the height held above it, so
    f_n = m g and the foot can give at most μ_p f_n along a tangent, μ_p = μ / √2 the
    inscribed pyramid: a_x = μ_p g, f_x = μ_p m g."""
    mass, mu, leg = 10.0, 0.3, 0.5
    M = np.diag([mass] * 3 + [0.2, 0.2, 0.2] + [leg] * 3)
    h = np.concatenate([[0.0, 0.0, mass * G], np.zeros(3), [0.0, 0.0, leg * G]])
    J = np.hstack([np.eye(3), np.zeros((3, 3)), np.eye(3)])  # foot = base + q_leg
    contacts = {"foot": _point("foot", J, np.zeros(3), mu=mu)}
    rows = np.eye(9)
    tasks = {
        "height": TaskRows("height", rows[[2, 3, 4, 5]], np.zeros(4), np.zeros(4), True),
        "push": TaskRows("push", rows[[0]], np.array([10.0]), np.array([10.0]), True),
    }
    stack = (("foot",), ("height",), ("push",))
    res = _step(_controller(9), stack, tasks, contacts, M, h)
    assert res.found, res.status
    fx, _, fz = res.forces["foot"]
    assert fz == pytest.approx(mass * G, abs=1e-7)
    mu_p = mu / np.sqrt(2.0)
    assert fx == pytest.approx(mu_p * fz, abs=1e-7)  # the closed-form bound μ_p f_n
    assert res.command[0] == pytest.approx(mu_p * G, abs=1e-7)


def test_fixed_base_with_a_contact_returns_every_torque():
    """unactuated = 0: no dynamics rows, τ = M v̇ + h − Jᵀ f has nv entries."""
    rng = np.random.default_rng(5)
    nv = 4
    B = rng.normal(size=(nv, nv))
    M, h = B @ B.T + np.eye(nv), rng.normal(size=nv)
    J = rng.normal(size=(3, nv))
    contacts = {"tip": _point("tip", J, np.zeros(3), mu=0.5, f_min=2.0)}
    task = TaskRows("q", np.eye(nv), np.ones(nv), np.ones(nv), True)
    res = _step(_controller(nv, floating=False), (("tip",), ("q",)), {"q": task}, contacts, M, h)
    assert res.found, res.status
    assert np.abs(J @ res.command).max() < 1e-9
    assert res.forces["tip"][2] >= 2.0 - 1e-9
    assert np.allclose(res.torque, M @ res.command + h - J.T @ res.forces["tip"], atol=1e-12)


# --------------------------------------------------------------------------- surface cone


def test_surface_rows_are_the_cone_of_the_four_corner_pyramids():
    """The 17 rows of a surface contact (pyramid, normal bound f_n >= 0, centre of
    pressure, yaw) against the cone spanned by the 16 pyramid edges of its corners,
    for a tilted normal: every generator combination satisfies them, and every sampled
    wrench that satisfies them is a combination (linear program)."""
    rng = np.random.default_rng(3)
    normal = np.array([0.2, -0.1, 1.0]) / np.linalg.norm([0.2, -0.1, 1.0])
    mu, lx, ly = 0.6, 0.22, 0.1
    c = ContactRows("sole", "surface", np.zeros((6, 6)), np.zeros(6), mu, normal, size=(lx, ly))
    F, lower, upper = force_rows(c)
    assert F.shape == (17, 6)
    n = F[4, :3]  # the normal-force row
    assert np.allclose(n, normal)
    # the rectangle's sides follow the module's tangents (its documented convention);
    # the generators are built from them and the corner positions, independently of the rows
    m1, m2 = tangents(normal)
    assert abs(m1 @ n) < 1e-12 and abs(m2 @ n) < 1e-12 and abs(m1 @ m2) < 1e-12
    gens = []
    for sx in (1, -1):
        for sy in (1, -1):
            corner = 0.5 * (sx * lx * m1 + sy * ly * m2)
            for ex in (1, -1):
                for ey in (1, -1):
                    f = n + mu / np.sqrt(2.0) * (ex * m1 + ey * m2)  # inscribed pyramid
                    gens.append(np.concatenate([f, np.cross(corner, f)]))
    cone = np.array(gens).T

    def inside(w):
        return bool(np.all(F @ w <= upper + 1e-9) and np.all(F @ w >= lower - 1e-9))

    for _ in range(300):
        a = rng.exponential(size=16) * (rng.random(16) < 0.3)
        assert inside(cone @ a)
    checked = 0
    for _ in range(3000):
        w = cone @ rng.exponential(size=16) + rng.normal(size=6) * [3, 3, 3, 0.5, 0.5, 0.5]
        if inside(w):
            checked += 1
            lp = linprog(np.zeros(16), A_eq=cone, b_eq=w, bounds=[(0, None)] * 16)
            assert lp.status == 0, w
    assert checked > 100
    assert not inside(np.concatenate([5 * n, 10 * n]))  # a yaw torque beyond μ_p (X + Y) f_n


@pytest.mark.parametrize("kind", ["point", "surface"])
def test_every_admitted_force_is_inside_the_coulomb_cone(kind):
    """The rows of a contact (tilted normal) admit only forces with μ n·f − ‖f_t‖ >= 0
    (the inscribed pyramid), and admit forces on the pyramid's faces, where ‖f_t‖ is
    μ/√2 n·f along a tangent."""
    rng = np.random.default_rng(11)
    normal = np.array([0.3, 0.1, 1.0]) / np.linalg.norm([0.3, 0.1, 1.0])
    mu = 0.7
    size = (0.2, 0.1) if kind == "surface" else None
    c = ContactRows("c", kind, np.zeros((6, 6)), np.zeros(6), mu, normal, size=size)
    F, lower, upper = force_rows(c)
    admitted = 0
    for _ in range(4000):
        w = rng.normal(size=F.shape[1]) * 0.3
        w[:3] += normal  # around the normal direction
        w[3:] *= 0.05  # torques of the size the rectangle can carry (N m)
        if np.all(F @ w <= upper + 1e-12) and np.all(F @ w >= lower - 1e-12):
            admitted += 1
            fn = normal @ w[:3]
            assert mu * fn - np.linalg.norm(w[:3] - fn * normal) >= -1e-12
    assert admitted > 50
    t1, _ = tangents(normal)
    on_face = normal + mu / np.sqrt(2.0) * t1
    w = on_face if kind == "point" else np.concatenate([on_face, np.zeros(3)])
    assert np.all(F @ w <= upper + 1e-12) and np.all(F @ w >= lower - 1e-12)


# --------------------------------------------------------------------------- events


def test_hqp_events_that_insert_or_remove_a_contact_are_supported():
    """Contact changes have their construction (tests/test_hqp_contact_transitions.py);
    the task part of an event is checked on the lifted stacks."""
    contacts = frozenset({"lf", "rf"})
    old, new = (("lf", "rf"), ("com",)), (("lf",), ("com",))
    for transition in ("hqp", "force_ramp", "abrupt"):
        assert HQPController.unsupported_event(old, new, transition, contacts=contacts) is None
        assert HQPController.unsupported_event(new, old, transition, contacts=contacts) is None
    # a contact that only changes level is lifted to the contact level: nothing moves
    moved = (("com",), ("lf", "rf"))
    assert HQPController.unsupported_event(old, moved, "hqp", contacts=contacts) is None


def test_floating_base_needs_the_torque_level():
    with pytest.raises(ValueError, match="floating"):
        HQPController(nq=8, level="acceleration", transition="abrupt", floating=True)


# --------------------------------------------------------------------------- the task


def test_contact_task_rows_reach_the_controller_through_the_task_model():
    """A ``contact`` table on the planar arm (fixed base): its rows are the frame's linear
    Jacobian and −kd J dq − J̇ dq, the task model marks it, and its ContactRows carry them
    unscaled with the table's friction data."""
    from pathlib import Path

    import casadi as ca

    from analyzer.errors import CaseError
    from analyzer.model import RobotModel
    from analyzer.tasks import task_from_table
    from analyzer.tasks.model import build_task_model, contact_rows

    model = RobotModel.from_urdf(Path(__file__).parents[1] / "robots" / "planar3.urdf")
    table = {"name": "tip", "type": "contact", "frame": "ee", "friction": 0.8, "kd": 3.0}
    task = task_from_table(table, "tasks[0]", None, model, "torque")
    assert (task.dim, task.gains.kp, task.gains.kd, task.f_max) == (3, 0.0, 3.0, None)
    task_model, _ = build_task_model("torque", model, {"tip": task}, codegen=False)
    assert task_model.layout["tip"].contact
    q, dq = np.array([0.3, -0.5, 0.9]), np.array([0.2, 0.1, -0.4])
    out = task_model.evaluate(q, dq, task.parameters(0.0, np.zeros(3)))
    rows = contact_rows(task_model, out.A, out.lower)["tip"]
    J = np.array(ca.DM(model.frame_jacobian("ee")(q)))[:3]
    drift = np.array(ca.DM(model.frame_jdot_qdot("ee")(q, dq))).ravel()[:3]
    assert np.allclose(rows.jacobian, J, atol=1e-12)
    assert np.allclose(rows.desired, -3.0 * J @ dq - drift, atol=1e-12)
    assert (rows.friction, rows.kind, rows.f_max) == (0.8, "point", np.inf)
    for bad, key in (
        ({**table, "kind": "surface"}, "size"),
        ({**table, "weight": 2.0}, "weight"),
        ({**table, "f_min": 5.0, "f_max": 1.0}, "f_max"),
    ):
        with pytest.raises(CaseError, match=key):
            task_from_table(bad, "tasks[0]", None, model, "torque")
    with pytest.raises(CaseError, match="torque"):
        task_from_table(table, "tasks[0]", None, model, "acceleration")
