"""Level QPs of the HQP controller: strict priority, damping, execution paths, robustness."""

from __future__ import annotations

import numpy as np
import pytest

from analyzer.controllers.base import StepInput, TaskRows
from analyzer.controllers.hqp import HQPController
from analyzer.controllers.hqp.cascade import qp_nodes
from analyzer.controllers.hqp.transitions import build_plan


def _equality(name: str, A: np.ndarray, b: np.ndarray) -> TaskRows:
    return TaskRows(name, A, b, b.copy(), True)


def _random_equalities(rng, nq: int, dims: dict[str, int]) -> dict[str, TaskRows]:
    return {
        n: _equality(n, rng.standard_normal((m, nq)), rng.standard_normal(m))
        for n, m in dims.items()
    }


def _step(controller: HQPController, tasks, stack, old=None, beta=1.0, M=None, h=None):
    nq = controller.nq
    return controller.step(
        StepInput(0.0, np.zeros(nq), np.zeros(nq), tasks, old or stack, stack, beta, {}, M, h)
    )


def _pinv(M: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Pseudo-inverse with an absolute singular-value cut-off (a vanishing J N is zero)."""
    U, s, Vt = np.linalg.svd(M, full_matrices=False)
    keep = s > tol
    return (Vt[keep].T / s[keep]) @ U[:, keep].T


def _null_space_solution(tasks, stack, nq: int, eps: float) -> np.ndarray:
    """Kim 2019 eq. (3) generalised, u_k = u_{k-1} + (J_k N_{k-1})^+ (b_k - J_k u_{k-1}),
    with the last level damped: min ||J (u + B y) - b||^2 + eps ||u + B y||^2 over the
    orthonormal basis B of the remaining null space."""
    u, N = np.zeros(nq), np.eye(nq)
    for (name,) in stack[:-1]:
        J, b = tasks[name].A, tasks[name].lower
        JN_pinv = _pinv(J @ N)
        u = u + JN_pinv @ (b - J @ u)
        N = N - JN_pinv @ (J @ N)
    U, s, _ = np.linalg.svd(N)
    B = U[:, s > 0.5]  # N is an orthogonal projector: singular values 0 or 1
    J, b = tasks[stack[-1][0]].A, tasks[stack[-1][0]].lower
    JB = J @ B
    y = np.linalg.solve(JB.T @ JB + eps * np.eye(B.shape[1]), JB.T @ (b - J @ u) - eps * B.T @ u)
    return u + B @ y


def _residual(tasks, name: str, u: np.ndarray) -> float:
    return float(np.linalg.norm(tasks[name].A @ u - tasks[name].lower))


@pytest.mark.parametrize(
    ("nq", "dims"),
    [
        (7, {"t1": 2, "t2": 2, "t3": 2}),  # enough DoF for every level
        (6, {"t1": 2, "t2": 5, "t3": 2}),  # the middle level conflicts, the last has no DoF left
    ],
)
@pytest.mark.parametrize("seed", range(3))
def test_equality_cascade_is_strictly_prioritised(nq, dims, seed):
    rng = np.random.default_rng(seed)
    tasks = _random_equalities(rng, nq, dims)
    stack = tuple((n,) for n in dims)
    eps = 1e-8  # the truncated cascades damp their last level: residuals agree to O(eps)

    def make() -> HQPController:
        return HQPController(nq=nq, level="velocity", transition="hqp", regularization=eps)

    result = _step(make(), tasks, stack)
    assert result.found
    expected = _null_space_solution(tasks, stack, nq, eps)
    np.testing.assert_allclose(result.command, expected, atol=1e-6)
    for i, (name,) in enumerate(stack):
        truncated = _step(make(), tasks, stack[: i + 1]).command
        residual = _residual(tasks, name, truncated)
        assert abs(_residual(tasks, name, result.command) - residual) < 1e-7
        # the cumulative command after level i solves the truncated cascade's level i
        assert abs(_residual(tasks, name, result.level_commands[i]) - residual) < 1e-7
    np.testing.assert_allclose(result.level_commands[-1], result.command, atol=1e-12)


def test_damping_of_the_torque_level_acts_on_the_torque():
    rng = np.random.default_rng(4)
    nq, eps = 4, 1e-2
    J, b = rng.standard_normal((2, nq)), rng.standard_normal(2)
    R = rng.standard_normal((nq, nq))
    M, h = R @ R.T + nq * np.eye(nq), rng.standard_normal(nq)
    tasks = {"t": _equality("t", J, b)}
    controller = HQPController(nq=nq, level="torque", transition="hqp", regularization=eps)
    result = _step(controller, tasks, (("t",),), M=M, h=h)
    # argmin ||J u - b||^2 + eps ||M u + h||^2, normal equations written here
    expected = np.linalg.solve(J.T @ J + eps * M.T @ M, J.T @ b - eps * M.T @ h)
    np.testing.assert_allclose(result.command, expected, atol=1e-8)
    velocity = HQPController(nq=nq, level="acceleration", transition="hqp", regularization=eps)
    expected_acc = np.linalg.solve(J.T @ J + eps * np.eye(nq), J.T @ b)
    np.testing.assert_allclose(_step(velocity, tasks, (("t",),)).command, expected_acc, atol=1e-8)


def test_task_weights_weight_the_slacks_inside_one_level():
    rng = np.random.default_rng(5)
    nq, eps = 3, 1e-6
    tasks = _random_equalities(rng, nq, {"p": 2, "q": 2})
    controller = HQPController(
        nq=nq, level="velocity", transition="hqp", regularization=eps, task_weights={"q": 4.0}
    )
    result = _step(controller, tasks, (("p", "q"),))
    A = np.vstack([tasks["p"].A, 2.0 * tasks["q"].A])  # sqrt(4) on q's rows
    b = np.r_[tasks["p"].lower, 2.0 * tasks["q"].lower]
    expected = np.linalg.solve(A.T @ A + eps * np.eye(nq), A.T @ b)
    np.testing.assert_allclose(result.command, expected, atol=1e-8)


def _random_mixed(seed: int):
    rng = np.random.default_rng(seed)
    nq = int(rng.integers(4, 8))
    tasks = _random_equalities(rng, nq, {"a": 2, "c": 3})
    centre, half = rng.standard_normal(3), 0.4 * rng.random(3)
    tasks["b"] = TaskRows("b", rng.standard_normal((3, nq)), centre - half, centre + half, False)
    return nq, tasks


@pytest.mark.parametrize("solver", ["qpoases", "qrqp"])
@pytest.mark.parametrize("seed", range(3))
def test_fused_and_reference_paths_give_the_same_command(solver, seed):
    nq, tasks = _random_mixed(seed)
    old, new = (("a",), ("b",), ("c",)), (("b",), ("a",), ("c",))
    fused = HQPController(nq=nq, level="velocity", transition="hqp", solver=solver)
    reference = HQPController(
        nq=nq, level="velocity", transition="hqp", solver=solver, mode="reference"
    )
    for beta in (1.0, 0.0, 0.3, 0.8):
        a = _step(fused, tasks, new, old, beta)
        b = _step(reference, tasks, new, old, beta)
        assert a.found and b.found and a.qp_count == b.qp_count
        np.testing.assert_allclose(a.command, b.command, atol=1e-9)


def test_singular_jacobian_is_absorbed_by_the_slack():
    rng = np.random.default_rng(6)
    nq = 4
    r = rng.standard_normal(nq)
    tasks = {
        "twice": _equality("twice", np.vstack([r, r]), np.array([1.0, 3.0])),  # rank 1
        "rest": _equality("rest", rng.standard_normal((2, nq)), rng.standard_normal(2)),
    }
    stack = (("twice",), ("rest",))
    result = _step(HQPController(nq=nq, level="velocity", transition="hqp"), tasks, stack)
    assert result.found
    assert r @ result.command == pytest.approx(2.0, abs=1e-8)  # least squares of 1 and 3
    np.testing.assert_allclose(result.extras["slack"][:2], [-1.0, 1.0], atol=1e-8)
    expected = _null_space_solution(tasks, stack, nq, eps=1e-6)
    np.testing.assert_allclose(result.command, expected, atol=1e-6)


@pytest.mark.parametrize("solver", ["qpoases", "osqp", "proxqp"])
def test_infeasible_non_final_level_is_absorbed_by_the_slack(solver):
    rng = np.random.default_rng(7)
    nq = 4
    tasks = _random_equalities(rng, nq, {"many": 6, "late": 2})
    stack = (("many",), ("late",))
    result = _step(
        HQPController(nq=nq, level="velocity", transition="hqp", solver=solver), tasks, stack
    )
    assert result.found, result.status
    least_squares = np.linalg.lstsq(tasks["many"].A, tasks["many"].lower, rcond=None)[0]
    np.testing.assert_allclose(result.command, least_squares, atol=1e-6)
    assert np.linalg.norm(result.extras["slack"][:6]) > 0.1  # the conflict is in the slack


def test_empty_stack_gives_the_damping_minimiser():
    nq = 3
    R = np.random.default_rng(8).standard_normal((nq, nq))
    M, h = R @ R.T + np.eye(nq), np.arange(1.0, nq + 1.0)
    for level, expected in (("velocity", np.zeros(nq)), ("torque", -np.linalg.solve(M, h))):
        controller = HQPController(nq=nq, level=level, transition="hqp")
        result = _step(controller, {}, (), M=M, h=h)
        assert result.found and result.qp_count == 0
        np.testing.assert_allclose(result.command, expected, atol=1e-12)


def test_plain_cascade_solves_one_qp_per_level_and_shares_nothing_more():
    stack = (("a",), ("b", "c"), ("d",))
    nodes, chains = qp_nodes(build_plan(stack, stack, in_transition=False))
    assert len(nodes) == 3 and chains["final"] == (0, 1, 2)
    assert [n.final for n in nodes] == [False, False, True]


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"nonsense": 1}, "nonsense"),
        ({"regularization": 0.0}, "regularization"),
        ({"proximal": -1.0}, "proximal"),
        ({"mode": "fast"}, "mode"),
        ({"mode": "fused", "fused": False}, "disagree"),
        ({"solver_options": 3}, "solver_options"),
        ({"task_weights": {"a": -1.0}}, "task_weights.a"),
        ({"equality_slacks": "drop"}, "equality_slacks"),
    ],
)
def test_invalid_options_raise_value_errors_naming_them(options, match):
    with pytest.raises(ValueError, match=match):
        HQPController(nq=3, level="velocity", transition="hqp", **options)


def test_invalid_level_and_transition_are_rejected():
    with pytest.raises(ValueError, match="level"):
        HQPController(nq=3, level="jerk", transition="hqp")
    with pytest.raises(ValueError, match="transition"):
        HQPController(nq=3, level="velocity", transition="blend")


def test_torque_level_without_dynamics_is_rejected():
    tasks = {"t": _equality("t", np.eye(2), np.ones(2))}
    with pytest.raises(ValueError, match="mass_matrix"):
        _step(HQPController(nq=2, level="torque", transition="hqp"), tasks, (("t",),))


def test_daqp_least_squares_levels_match_the_slack_form_with_fewer_variables():
    """DAQP solves equality rows as a least-squares objective by default (solvers.py); same
    command as its slack-variable form (``equality_slacks = "keep"``) and as qpOASES's."""
    rng = np.random.default_rng(7)
    nq = 7
    tasks = _random_equalities(rng, nq, {"t1": 3, "t2": 2, "t3": 4})
    centre = rng.standard_normal(2)
    tasks["box"] = TaskRows("box", rng.standard_normal((2, nq)), centre - 0.1, centre + 0.1, False)
    old, new = (("t1",), ("box", "t2"), ("t3",)), (("box", "t2"), ("t1",), ("t3",))
    commands, sizes = {}, {}
    for solver, slacks in (("daqp", None), ("daqp", "keep"), ("qpoases", None)):
        options = {} if slacks is None else {"equality_slacks": slacks}
        controller = HQPController(
            nq=nq, level="velocity", transition="hqp", solver=solver, mode="reference", **options
        )
        result = _step(controller, tasks, new, old=old, beta=0.4)
        assert result.found, (solver, slacks, result.status)
        commands[solver, slacks] = result.command
        (compiled,) = controller._plans.values()
        sizes[solver, slacks] = sum(c.size1_in(0) for c in compiled.conics.values())
    np.testing.assert_allclose(commands["daqp", None], commands["qpoases", None], atol=1e-8)
    np.testing.assert_allclose(commands["daqp", None], commands["daqp", "keep"], atol=1e-6)
    assert sizes["daqp", None] < sizes["daqp", "keep"] == sizes["qpoases", None]
