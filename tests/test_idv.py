"""Tests of the intermediate desired value controller (analyzer/controllers/idv.py).

References written here: the paper's recursion (Lee 2012 eq. (12), (26)) evaluated
literally, without memoisation or shortcuts, on the null-space-basis cascade of
``test_null_space``; and the explicit formulas eq. (10), (21)–(22), (23)–(26), (II.2) with
``numpy.linalg.pinv``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from test_null_space import (
    NQ,
    make_input,
    max_command_step,
    random_tasks,
    reference,
    reference_cascade,
)

from analyzer.controllers.base import TaskRows
from analyzer.controllers.idv import IDVController
from analyzer.controllers.null_space import NullSpaceController


def pinv(A: np.ndarray) -> np.ndarray:
    """Moore–Penrose inverse; the cutoff drops round-off singular values of rank-deficient
    projected Jacobians such as J_3 N_1 N_2|1 when the stack has too few DoF."""
    return np.linalg.pinv(A, rcond=1e-10)


EYE = np.eye(NQ)


def controller(**options) -> IDVController:
    return IDVController(nq=NQ, level="velocity", transition="idv", **options)


def command(tasks, stack, h, **options) -> np.ndarray:
    res = controller(**options).step(make_input(tasks, stack, activation=h))
    assert res.found and res.status == "ok"
    return res.command


def paper_idv(tasks, stack, h, R, solve=reference_cascade, counter=None) -> np.ndarray:
    """Lee 2012 eq. (12)/(26) literally: x_i^i = h_i x_i + (1 - h_i) J_i q_{R - i}."""
    R = frozenset(R)
    if not R:
        return np.zeros(NQ)
    if counter is not None:
        counter.append(R)
    target = {
        i: h[i] * tasks[i].lower
        + (1.0 - h[i]) * tasks[i].A @ paper_idv(tasks, stack, h, R - {i}, solve, counter)
        for i in R
    }
    levels = []
    for level in stack:
        names = [n for n in level if n in R]
        if names:
            levels.append(
                (np.vstack([tasks[n].A for n in names]), np.concatenate([target[n] for n in names]))
            )
    return solve(levels)


def two_task_prioritized(J1, x1, h1, J2, x2, h2):
    """Lee 2012 eq. (21)–(22): task 1 above task 2."""
    x1i = h1 * x1 + (1 - h1) * J1 @ pinv(J2) @ (h2 * x2)
    x2i = h2 * x2 + (1 - h2) * J2 @ pinv(J1) @ (h1 * x1)
    N1 = EYE - pinv(J1) @ J1
    return pinv(J1) @ x1i + N1 @ pinv(J2 @ N1) @ (x2i - J2 @ pinv(J1) @ x1i)


STACKS = [
    ({"a": 2, "b": 2}, (("a", "b"),)),
    ({"a": 2, "b": 2, "c": 2}, (("a", "b", "c"),)),
    ({"a": 2, "b": 3, "c": 1, "d": 3}, (("a", "b", "c", "d"),)),  # 9 rows: conflict
    ({"a": 2, "b": 3}, (("a",), ("b",))),
    ({"a": 3, "b": 3, "c": 3}, (("a",), ("b",), ("c",))),  # conflict
    ({"a": 2, "b": 2, "c": 1, "d": 4}, (("a",), ("b",), ("c",), ("d",))),  # conflict
    ({"a": 2, "b": 2, "c": 2, "d": 3}, (("a", "b"), ("c",), ("d",))),  # mixed, conflict
]


def task_names(stack):
    return [n for level in stack for n in level]


@pytest.mark.parametrize(("dims", "stack"), STACKS)
def test_matches_paper_recursion_without_shortcuts(dims, stack):
    rng = np.random.default_rng(11 + len(dims))
    names = task_names(stack)
    for trial in range(4):
        tasks = random_tasks(rng, dims)
        h = dict(zip(names, rng.uniform(0.05, 0.95, len(names)), strict=True))
        if trial >= 2:  # exact 0 and 1 activations exercise both shortcuts
            h[names[0]], h[names[-1]] = 1.0, 0.0
        expected = paper_idv(tasks, stack, h, names)
        np.testing.assert_allclose(command(tasks, stack, h), expected, atol=1e-9)


def vertex_blend(tasks, stack, h) -> np.ndarray:
    """sum over every subset P of prod h prod (1 - h) times the prioritized solution of P."""
    names = task_names(stack)
    total = np.zeros(NQ)
    for bits in itertools.product([0, 1], repeat=len(names)):
        w = np.prod([h[n] if b else 1.0 - h[n] for n, b in zip(names, bits, strict=True)])
        subset = [n for n, b in zip(names, bits, strict=True) if b]
        total += w * reference(tasks, stack, subset)
    return total


@pytest.mark.parametrize(("dims", "stack"), STACKS)
def test_equals_blend_of_solutions_over_activation_patterns(dims, stack):
    # the multi-affine identity of idv_solve's docstring
    rng = np.random.default_rng(17 + len(dims))
    names = task_names(stack)
    for _ in range(3):
        tasks = random_tasks(rng, dims)
        h = dict(zip(names, rng.uniform(size=len(names)), strict=True))
        np.testing.assert_allclose(
            command(tasks, stack, h), vertex_blend(tasks, stack, h), atol=1e-9
        )


@pytest.mark.parametrize(("dims", "stack"), STACKS)
def test_zero_activation_gives_the_solution_without_the_task(dims, stack):
    rng = np.random.default_rng(21 + len(dims))
    tasks = random_tasks(rng, dims)
    names = task_names(stack)
    for i in names:
        others = [n for n in names if n != i]
        # the other tasks fully active: the plain prioritized solution without task i
        h = {n: 1.0 for n in others} | {i: 0.0}
        np.testing.assert_allclose(
            command(tasks, stack, h), reference(tasks, stack, others), atol=1e-10
        )
        # the other tasks partially active: the IDV formula of the stack without task i
        h = dict(zip(others, rng.uniform(0.1, 0.9, len(others)), strict=True)) | {i: 0.0}
        np.testing.assert_allclose(
            command(tasks, stack, h), paper_idv(tasks, stack, h, others), atol=1e-10
        )


@pytest.mark.parametrize(("dims", "stack"), STACKS)
def test_full_activation_gives_the_plain_prioritized_solution(dims, stack):
    tasks = random_tasks(np.random.default_rng(31 + len(dims)), dims)
    h = {n: 1.0 for n in task_names(stack)}
    got = command(tasks, stack, h)
    plain = NullSpaceController(nq=NQ, level="velocity", transition="abrupt")
    np.testing.assert_allclose(got, plain.step(make_input(tasks, stack)).command, atol=1e-10)
    np.testing.assert_allclose(got, reference(tasks, stack), atol=1e-10)


@pytest.mark.parametrize("dims", [{"a": 2, "b": 3}, {"a": 3, "b": 6}])
def test_two_prioritized_tasks_match_eq_21_22(dims):
    rng = np.random.default_rng(41)
    for _ in range(5):
        tasks = random_tasks(rng, dims)
        h1, h2 = rng.uniform(size=2)
        (J1, x1), (J2, x2) = ((tasks[n].A, tasks[n].lower) for n in ("a", "b"))
        expected = two_task_prioritized(J1, x1, h1, J2, x2, h2)
        got = command(tasks, (("a",), ("b",)), {"a": h1, "b": h2})
        np.testing.assert_allclose(got, expected, atol=1e-9)


@pytest.mark.parametrize("dims", [{"a": 2, "b": 2}, {"a": 4, "b": 5}])
def test_two_equal_priority_tasks_match_eq_7_and_10(dims):
    rng = np.random.default_rng(42)
    tasks = random_tasks(rng, dims)
    (J1, x1), (J2, x2) = ((tasks[n].A, tasks[n].lower) for n in ("a", "b"))
    J = np.vstack([J1, J2])
    for h1, h2 in [(0.3, 0.8), (1.0, 0.4), (0.6, 0.0)]:
        xi = np.concatenate(
            [
                h1 * x1 + (1 - h1) * J1 @ pinv(J2) @ (h2 * x2),  # eq. (10)
                h2 * x2 + (1 - h2) * J2 @ pinv(J1) @ (h1 * x1),
            ]
        )
        got = command(tasks, (("a", "b"),), {"a": h1, "b": h2})
        np.testing.assert_allclose(got, pinv(J) @ xi, atol=1e-9)  # eq. (9)


def three_task_prioritized(J, x, h):
    """Lee 2012 eq. (23)–(26): tasks a > b > c, pairs from eq. (21)–(22)."""

    def pair(m, n):  # q_{h_m, h_n, prio}, m above n
        return two_task_prioritized(J[m], x[m], h[m], J[n], x[n], h[n])

    x1i = h["a"] * x["a"] + (1 - h["a"]) * J["a"] @ pair("b", "c")  # eq. (26)
    x2i = h["b"] * x["b"] + (1 - h["b"]) * J["b"] @ pair("a", "c")
    x3i = h["c"] * x["c"] + (1 - h["c"]) * J["c"] @ pair("a", "b")
    N1 = EYE - pinv(J["a"]) @ J["a"]
    N21 = EYE - pinv(J["b"] @ N1) @ J["b"] @ N1  # eq. (25)
    q1 = pinv(J["a"]) @ x1i  # eq. (24)
    q2 = N1 @ pinv(J["b"] @ N1) @ (x2i - J["b"] @ q1)
    q3 = N1 @ N21 @ pinv(J["c"] @ N1 @ N21) @ (x3i - J["c"] @ (q1 + q2))
    return q1 + q2 + q3  # eq. (23)


@pytest.mark.parametrize("dims", [{"a": 2, "b": 2, "c": 2}, {"a": 3, "b": 3, "c": 3}])
def test_three_prioritized_tasks_match_eq_23_26(dims):
    rng = np.random.default_rng(43)
    for _ in range(4):
        tasks = random_tasks(rng, dims)
        J = {n: tasks[n].A for n in "abc"}
        x = {n: tasks[n].lower for n in "abc"}
        h = dict(zip("abc", rng.uniform(size=3), strict=True))
        got = command(tasks, (("a",), ("b",), ("c",)), h)
        np.testing.assert_allclose(got, three_task_prioritized(J, x, h), atol=1e-9)


@pytest.mark.parametrize("dims", [{"a": 1, "b": 6}, {"a": 2, "b": 3}])
def test_appendix_ii_eq_ii2(dims):
    # Lee 2012 (17)–(18): h2 = 1, the high-priority task 1 inserted with h1.
    rng = np.random.default_rng(44)
    tasks = random_tasks(rng, dims)
    (J1, x1), (J2, x2) = ((tasks[n].A, tasks[n].lower) for n in ("a", "b"))
    N1 = EYE - pinv(J1) @ J1
    M = pinv(J1) - N1 @ pinv(J2 @ N1) @ J2 @ pinv(J1)
    for h1 in (0.0, 0.25, 0.7, 1.0):
        expected = pinv(J2) @ x2 + h1 * M @ (x1 - J1 @ pinv(J2) @ x2)  # eq. (II.2)
        got = command(tasks, (("a",), ("b",)), {"a": h1})
        np.testing.assert_allclose(got, expected, atol=1e-9)
    np.testing.assert_allclose(command(tasks, (("a",), ("b",)), {"a": 0.0}), pinv(J2) @ x2)


@pytest.mark.parametrize(
    ("old", "new", "union"),
    [
        ((("b",),), (("a",), ("b",)), (("a",), ("b",))),  # insertion above
        ((("a",), ("b",)), (("a",), ("c",), ("b",)), (("a",), ("c",), ("b",))),
        ((("a",), ("r",), ("b",)), (("a",), ("b",)), (("a",), ("r",), ("b",))),  # removal
        ((("a", "r"),), (("a", "c"),), (("a", "r", "c"),)),  # several at once, one level
    ],
)
def test_schedule_events(old, new, union):
    rng = np.random.default_rng(45)
    tasks = random_tasks(rng, {"a": 2, "b": 3, "c": 2, "r": 2})
    ctrl = controller()
    assert IDVController.unsupported_event(old, new, "idv") is None
    at0 = ctrl.step(make_input(tasks, old, new, 0.0))
    at1 = ctrl.step(make_input(tasks, old, new, 1.0))
    np.testing.assert_allclose(at0.command, reference(tasks, old), atol=1e-10)
    np.testing.assert_allclose(at1.command, reference(tasks, new), atol=1e-10)
    beta = 0.35
    old_names, new_names = set(task_names(old)), set(task_names(new))
    h = {
        n: 1.0 if n in old_names and n in new_names else beta if n in new_names else 1 - beta
        for n in task_names(union)
    }
    mid = ctrl.step(make_input(tasks, old, new, beta))
    np.testing.assert_allclose(mid.command, paper_idv(tasks, union, h, h), atol=1e-9)
    assert len(mid.level_commands) == len(new)


def test_level_commands_truncate_the_final_cascade():
    rng = np.random.default_rng(46)
    tasks = random_tasks(rng, {"a": 2, "b": 3, "c": 4})
    stack = (("a",), ("b",), ("c",))
    h = {"a": 0.4, "b": 0.7, "c": 0.5}
    res = controller().step(make_input(tasks, stack, activation=h))
    # rebuild the intermediate values with the paper recursion, then truncate the cascade
    names = task_names(stack)
    target = {
        i: h[i] * tasks[i].lower
        + (1 - h[i]) * tasks[i].A @ paper_idv(tasks, stack, h, [n for n in names if n != i])
        for i in names
    }
    for k in range(len(stack)):
        levels = [(tasks[n].A, target[n]) for (n,) in stack[: k + 1]]
        np.testing.assert_allclose(res.level_commands[k], reference_cascade(levels), atol=1e-9)


@pytest.mark.parametrize("p", [1, 2, 3, 4, 5, 6])
def test_pinv_solves_grow_like_two_to_the_p(p):
    rng = np.random.default_rng(47)
    names = [f"t{i}" for i in range(p)]
    tasks = random_tasks(rng, dict.fromkeys(names, 1))
    res = controller().step(
        make_input(tasks, (tuple(names),), activation=dict.fromkeys(names, 0.5))
    )
    # sub-problems: every non-empty subset of the partially active tasks, one level each
    assert res.qp_count == 2**p - 1
    assert res.extras["pinv_solves"] == 2**p - 1
    # the literal recursion solves at least p! cascades (one per ordering of removals)
    calls: list = []
    paper_idv(tasks, (tuple(names),), dict.fromkeys(names, 0.5), names, counter=calls)
    assert len(calls) >= math.factorial(p)
    if p >= 4:
        assert res.qp_count < math.factorial(p)


def test_pinv_solves_with_full_tasks_and_several_levels():
    rng = np.random.default_rng(48)
    stack = (("f1",), ("p1", "p2"), ("p3",), ("f2",))
    tasks = random_tasks(rng, {"f1": 2, "p1": 1, "p2": 1, "p3": 1, "f2": 1})
    h = {"f1": 1.0, "p1": 0.3, "p2": 0.6, "p3": 0.5, "f2": 1.0}
    res = controller().step(make_input(tasks, stack, activation=h))
    partial = ["p1", "p2", "p3"]
    assert res.qp_count == 2 ** len(partial)
    expected_svds = 0
    for r in range(len(partial) + 1):
        for subset in itertools.combinations(partial, r):
            present = {"f1", "f2", *subset}
            expected_svds += sum(1 for level in stack if present & set(level))
    assert res.extras["pinv_solves"] == expected_svds


def test_damping_keeps_zero_activation_tasks_in_the_recursion():
    lam = 0.2

    def damped_cascade(levels):  # Chiaverini: damped correction, exact projector
        q, N = np.zeros(NQ), np.eye(NQ)
        for J, x in levels:
            JN = J @ N
            q = q + JN.T @ np.linalg.solve(JN @ JN.T + lam**2 * np.eye(len(x)), x - J @ q)
            N = N - pinv(JN) @ JN
        return q

    rng = np.random.default_rng(49)
    tasks = random_tasks(rng, {"a": 2, "b": 3, "c": 3})
    stack = (("a",), ("b",), ("c",))
    h = {"a": 0.0, "b": 0.6, "c": 1.0}
    res = controller(damping=lam).step(make_input(tasks, stack, activation=h))
    expected = paper_idv(tasks, stack, h, h, solve=damped_cascade)
    np.testing.assert_allclose(res.command, expected, atol=1e-10)
    assert res.qp_count == 4  # a and b both recursed: 2^2 sub-problems


def smooth(s):
    s = np.clip(s, 0.0, 1.0)
    return 3 * s**2 - 2 * s**3


def test_continuity_idv_versus_abrupt_null_space():
    # Lee 2012 Appendix II: with h continuous in time the IDV command is continuous
    # (steps shrink like dh as the grid is refined), the abrupt insertion jumps.
    rng = np.random.default_rng(50)
    tasks = random_tasks(rng, {"limit": 2, "ee": 6})  # conflict: 8 rows on 7 joints
    stack = (("limit",), ("ee",))
    idv = controller()
    abrupt = NullSpaceController(nq=NQ, level="velocity", transition="abrupt")
    jump = np.linalg.norm(reference(tasks, stack) - reference(tasks, stack, ["ee"]))
    assert jump > 0.1
    steps = {}
    for n in (50, 100, 200):
        ts = np.linspace(-0.2, 1.2, n + 1)
        state = [make_input(tasks, stack, activation={"limit": smooth(t)}) for t in ts]
        schedule = [make_input(tasks, (("ee",),), stack, smooth(t)) for t in ts]
        steps[n] = (max_command_step(idv, state), max_command_step(idv, schedule))
        np.testing.assert_allclose(max_command_step(abrupt, state), jump, rtol=1e-9)
    for a, b in zip(steps[50], steps[100], strict=True):
        assert 1.6 < a / b < 2.4
    for a, b in zip(steps[100], steps[200], strict=True):
        assert 1.6 < a / b < 2.4
    assert max(steps[200]) < 0.05 * jump


def test_swaps_are_unsupported_and_inequality_rejected():
    reason = IDVController.unsupported_event((("a",), ("b",)), (("b",), ("a",)), "idv")
    assert reason is not None and "swap" in reason
    with pytest.raises(ValueError, match="linear"):
        IDVController(nq=NQ, level="velocity", transition="linear")
    with pytest.raises(ValueError, match="torque"):
        IDVController(nq=NQ, level="torque", transition="idv")
    box = TaskRows("box", np.ones((1, NQ)), np.zeros(1), np.ones(1), False)
    with pytest.raises(ValueError, match="'box'"):
        controller().step(make_input({"box": box}, (("box",),)))
