"""Tests of the classical prioritized IK controller (analyzer/controllers/null_space.py).

The reference is written here and shares no code with the controller: the cascade of
least-squares problems solved with explicit orthonormal null-space bases
(``scipy.linalg.null_space``) and ``numpy.linalg.lstsq``. The helpers of this module are
also imported by the tests of the other Lee 2012 controllers.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np
import pytest
import scipy.linalg

from analyzer.controllers.base import StepInput, TaskRows
from analyzer.controllers.null_space import NullSpaceController

NQ = 7


# ---------------------------------------------------------------------- shared helpers


def random_tasks(rng: np.random.Generator, dims: Mapping[str, int], nq: int = NQ) -> dict:
    """Equality tasks with Gaussian Jacobians and desired velocities."""
    out = {}
    for name, m in dims.items():
        x = rng.standard_normal(m)
        out[name] = TaskRows(name, rng.standard_normal((m, nq)), x, x.copy(), True)
    return out


def make_input(tasks, old, new=None, beta=1.0, activation=None, nq: int = NQ) -> StepInput:
    """A StepInput at t = 0 with the given stacks, progress and state activations."""
    return StepInput(
        t=0.0,
        q=np.zeros(nq),
        dq=np.zeros(nq),
        tasks=tasks,
        old=old,
        new=old if new is None else new,
        beta=beta,
        activation={} if activation is None else dict(activation),
    )


def stack_levels(tasks, stack, include: Iterable[str] | None = None) -> list:
    """[(J_k, x_k)] of the non-empty levels of ``stack`` restricted to ``include``."""
    keep = None if include is None else set(include)
    levels = []
    for level in stack:
        names = [n for n in level if keep is None or n in keep]
        if names:
            J = np.vstack([tasks[n].A for n in names])
            x = np.concatenate([tasks[n].lower for n in names])
            levels.append((J, x))
    return levels


def reference_cascade(levels: Sequence, nq: int = NQ) -> np.ndarray:
    """Minimum-norm lexicographic least squares by explicit null-space bases."""
    q = np.zeros(nq)
    Z = np.eye(nq)
    for J, x in levels:
        if Z.shape[1] == 0:
            break
        A = J @ Z
        z = np.linalg.lstsq(A, x - J @ q, rcond=None)[0]
        q = q + Z @ z
        Z = Z @ scipy.linalg.null_space(A)
    return q


def reference(tasks, stack, include=None, nq: int = NQ) -> np.ndarray:
    """The reference solution of ``stack`` restricted to ``include``."""
    return reference_cascade(stack_levels(tasks, stack, include), nq)


def max_command_step(controller, inputs: Sequence[StepInput]) -> float:
    """Largest change of the command between consecutive inputs (rad/s)."""
    cmds = np.array([controller.step(inp).command for inp in inputs])
    return float(np.max(np.linalg.norm(np.diff(cmds, axis=0), axis=1)))


def controller(**options) -> NullSpaceController:
    return NullSpaceController(nq=NQ, level="velocity", transition="abrupt", **options)


# ---------------------------------------------------------------------- tests

STACKS = [
    # (task dims, stack): enough DoF (sum m <= 7) and conflicting (sum m > 7)
    ({"a": 2, "b": 3}, (("a",), ("b",))),
    ({"a": 3, "b": 3, "c": 1}, (("a",), ("b",), ("c",))),
    ({"a": 2, "b": 2, "c": 3}, (("a", "b"), ("c",))),
    ({"a": 3, "b": 3, "c": 3}, (("a",), ("b",), ("c",))),  # conflict: 9 rows
    ({"a": 4, "b": 2, "c": 3, "d": 2}, (("a",), ("b", "c"), ("d",))),  # conflict: 11 rows
    ({"a": 2, "b": 6}, (("a",), ("b",))),  # conflict
    ({"a": 3, "b": 2, "c": 2}, (("a", "b", "c"),)),  # one level, full rank
    ({"a": 4, "b": 2, "c": 3}, (("a", "b", "c"),)),  # one level, least squares
]


@pytest.mark.parametrize(("dims", "stack"), STACKS)
def test_matches_null_space_basis_reference(dims, stack):
    rng = np.random.default_rng(len(dims) * 10 + len(stack))
    for _ in range(5):
        tasks = random_tasks(rng, dims)
        res = controller().step(make_input(tasks, stack))
        assert res.found and res.status == "ok" and res.qp_count == 1
        np.testing.assert_allclose(res.command, reference(tasks, stack), atol=1e-9)
        # level_commands: the cascade truncated after each level
        assert len(res.level_commands) == len(stack)
        for k in range(len(stack)):
            np.testing.assert_allclose(
                res.level_commands[k], reference(tasks, stack[: k + 1]), atol=1e-9
            )


def test_higher_level_is_not_disturbed_by_a_conflicting_lower_level():
    rng = np.random.default_rng(3)
    tasks = random_tasks(rng, {"a": 3, "b": 6})
    res = controller().step(make_input(tasks, (("a",), ("b",))))
    np.testing.assert_allclose(tasks["a"].A @ res.command, tasks["a"].lower, atol=1e-10)
    # the lower task is only partly achieved: its residual is the least-squares one in the
    # null space of a (checked by the reference above), and not zero
    assert np.linalg.norm(tasks["b"].A @ res.command - tasks["b"].lower) > 1e-3


def test_redundant_level_in_the_row_space_of_higher_levels_adds_nothing():
    # J_b = M J_a: J_b N_a is pure round-off; it must be cut, not inverted.
    rng = np.random.default_rng(4)
    tasks = random_tasks(rng, {"a": 3})
    Jb = rng.standard_normal((2, 3)) @ tasks["a"].A
    xb = rng.standard_normal(2)
    tasks["b"] = TaskRows("b", Jb, xb, xb, True)
    res = controller().step(make_input(tasks, (("a",), ("b",))))
    np.testing.assert_allclose(res.command, np.linalg.pinv(tasks["a"].A) @ tasks["a"].lower)


def test_state_driven_task_enters_fully_as_soon_as_its_activation_is_positive():
    rng = np.random.default_rng(5)
    tasks = random_tasks(rng, {"limit": 1, "ee": 6})
    stack = (("limit",), ("ee",))
    ctrl = controller()
    off = ctrl.step(make_input(tasks, stack, activation={"limit": 0.0})).command
    on = ctrl.step(make_input(tasks, stack, activation={"limit": 1e-6})).command
    np.testing.assert_allclose(off, reference(tasks, stack, {"ee"}), atol=1e-10)
    np.testing.assert_allclose(on, reference(tasks, stack), atol=1e-10)
    assert np.linalg.norm(on - off) > 1e-2  # the abrupt jump of Lee 2012 eq. (33)


def test_schedule_event_uses_the_new_stack_from_the_event_on():
    rng = np.random.default_rng(6)
    tasks = random_tasks(rng, {"a": 2, "b": 3, "c": 2})
    old, new = (("a",), ("b",)), (("c",), ("b",), ("a",))  # insertion + reorder
    assert NullSpaceController.unsupported_event(old, new, "abrupt") is None
    for beta in (0.0, 0.4, 1.0):
        res = controller().step(make_input(tasks, old, new, beta))
        np.testing.assert_allclose(res.command, reference(tasks, new), atol=1e-9)


def test_damping_gives_the_damped_least_squares_inverse():
    rng = np.random.default_rng(7)
    tasks = random_tasks(rng, {"a": 4})
    J, x = tasks["a"].A, tasks["a"].lower
    lam = 0.3
    expected = J.T @ np.linalg.solve(J @ J.T + lam**2 * np.eye(4), x)
    res = controller(damping=lam).step(make_input(tasks, (("a",),)))
    np.testing.assert_allclose(res.command, expected, atol=1e-12)


def test_empty_stack_gives_zero_command():
    res = controller().step(make_input({}, ()))
    assert res.found and res.qp_count == 0
    np.testing.assert_array_equal(res.command, np.zeros(NQ))


def test_non_finite_rows_are_reported_not_raised():
    J = np.full((2, NQ), np.nan)
    x = np.zeros(2)
    res = controller().step(make_input({"a": TaskRows("a", J, x, x, True)}, (("a",),)))
    assert not res.found


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"level": "acceleration"}, "acceleration"),
        ({"transition": "idv"}, "idv"),
        ({"gain": 1.0}, "gain"),
        ({"damping": -1.0}, "damping"),
    ],
)
def test_constructor_rejects_bad_arguments(kwargs, word):
    args = {"nq": NQ, "level": "velocity", "transition": "abrupt"} | kwargs
    with pytest.raises(ValueError, match=word):
        NullSpaceController(**args)


def test_inequality_task_is_rejected_by_name():
    J = np.ones((1, NQ))
    tasks = {"box": TaskRows("box", J, np.zeros(1), np.ones(1), False)}
    with pytest.raises(ValueError, match="'box'"):
        controller().step(make_input(tasks, (("box",),)))
