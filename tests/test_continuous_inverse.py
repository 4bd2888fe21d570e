"""Tests of the continuous-inverse controller (analyzer/controllers/continuous_inverse.py).

References written here: eq. (I.7) of Lee 2012 for two tasks; the Mansard–Khatib subset
sum evaluated by brute force over *all* subsets with ``numpy.linalg.pinv`` inside the
prioritized recursion; the null-space-basis cascade of ``test_null_space``; and the IDV
recursion of ``test_idv`` (Appendix I equivalence).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from test_idv import paper_idv, smooth, task_names
from test_null_space import NQ, make_input, max_command_step, random_tasks, reference

from analyzer.controllers.base import TaskRows
from analyzer.controllers.continuous_inverse import ContinuousInverseController
from analyzer.controllers.idv import IDVController


def pinv(A: np.ndarray) -> np.ndarray:
    return np.linalg.pinv(A, rcond=1e-10)


def controller(transition="continuous_inverse", **options) -> ContinuousInverseController:
    return ContinuousInverseController(nq=NQ, level="velocity", transition=transition, **options)


def run(tasks, stack, h):
    res = controller().step(make_input(tasks, stack, activation=h))
    assert res.found and res.status == "ok"
    return res


def command(tasks, stack, h) -> np.ndarray:
    return run(tasks, stack, h).command


def brute_force_inverse(A, sizes, h) -> np.ndarray:
    """sum over every subset P (zero weights included) of w_P A_P^+ placed in P's columns."""
    offsets = np.cumsum([0, *sizes])
    out = np.zeros((A.shape[1], A.shape[0]))
    for bits in itertools.product([0, 1], repeat=len(sizes)):
        w = np.prod([hi if b else 1.0 - hi for hi, b in zip(h, bits, strict=True)])
        rows = [r for i, b in enumerate(bits) if b for r in range(offsets[i], offsets[i + 1])]
        if rows:
            out[:, rows] += w * pinv(A[rows])
    return out


def reference_ci(tasks, stack, h) -> np.ndarray:
    """The documented recursion with the brute-force continuous inverse at each level."""
    q, N = np.zeros(NQ), np.eye(NQ)
    for level in stack:
        J = np.vstack([tasks[n].A for n in level])
        x = np.concatenate([tasks[n].lower for n in level])
        A = J @ N
        inv = brute_force_inverse(A, [tasks[n].dim for n in level], [h[n] for n in level])
        q = q + inv @ (x - J @ q)
        N = N - inv @ A
    return q


def operator(J1, J2, h1, h2) -> np.ndarray:
    """The controller's J^{⊕H} for two equal-priority tasks, column by column."""
    m1, m2 = J1.shape[0], J2.shape[0]
    cols = []
    for j in range(m1 + m2):
        x = np.eye(m1 + m2)[j]
        tasks = {
            "a": TaskRows("a", J1, x[:m1], x[:m1], True),
            "b": TaskRows("b", J2, x[m1:], x[m1:], True),
        }
        cols.append(command(tasks, (("a", "b"),), {"a": h1, "b": h2}))
    return np.column_stack(cols)


@pytest.mark.parametrize(("h1", "h2"), [(0.3, 0.8), (1.0, 0.4), (0.0, 0.6), (0.5, 1.0)])
def test_two_task_operator_matches_eq_I7(h1, h2):
    rng = np.random.default_rng(60)
    J1, J2 = rng.standard_normal((2, NQ)), rng.standard_normal((3, NQ))  # full row rank
    J = np.vstack([J1, J2])
    A1 = np.block([[np.eye(2), np.zeros((2, 3))], [J2 @ pinv(J1), np.zeros((3, 3))]])
    A2 = np.block([[np.zeros((2, 2)), J1 @ pinv(J2)], [np.zeros((3, 2)), np.eye(3)]])
    A12 = np.block([[np.zeros((2, 2)), J1 @ pinv(J2)], [J2 @ pinv(J1), np.zeros((3, 3))]])
    expected = pinv(J) @ (h1 * A1 + h2 * A2 - h1 * h2 * A12)  # eq. (I.7)
    got = operator(J1, J2, h1, h2)
    np.testing.assert_allclose(got, expected, atol=1e-10)
    np.testing.assert_allclose(got, brute_force_inverse(J, [2, 3], [h1, h2]), atol=1e-10)
    if h1 == 1.0:  # eq. (I.3)
        first = np.hstack([pinv(J1), np.zeros((NQ, 3))])
        np.testing.assert_allclose(expected, first + h2 * (pinv(J) - first), atol=1e-10)


@pytest.mark.parametrize(
    "dims",
    [
        {"a": 2, "b": 3},
        {"a": 2, "b": 2, "c": 2},
        {"a": 3, "b": 2, "c": 4},  # conflict
        {"a": 2, "b": 2, "c": 1, "d": 3},  # conflict
    ],
)
def test_single_level_equals_idv_appendix_i(dims):
    rng = np.random.default_rng(61 + len(dims))
    stack = (tuple(dims),)
    idv = IDVController(nq=NQ, level="velocity", transition="idv")
    for _ in range(5):
        tasks = random_tasks(rng, dims)
        h = dict(zip(dims, rng.uniform(size=len(dims)), strict=True))
        got = command(tasks, stack, h)
        from_idv = idv.step(make_input(tasks, stack, activation=h)).command
        np.testing.assert_allclose(got, from_idv, atol=1e-9)
        np.testing.assert_allclose(got, paper_idv(tasks, stack, h, dims), atol=1e-9)


STACKS = [
    ({"a": 2, "b": 2, "c": 2}, (("a", "b", "c"),)),
    ({"a": 2, "b": 3}, (("a",), ("b",))),
    ({"a": 2, "b": 2, "c": 2}, (("a",), ("b",), ("c",))),
    ({"a": 3, "b": 3, "c": 3}, (("a",), ("b",), ("c",))),  # conflict
    ({"a": 2, "b": 2, "c": 2, "d": 3}, (("a", "b"), ("c",), ("d",))),  # conflict
]


@pytest.mark.parametrize(("dims", "stack"), STACKS)
def test_matches_brute_force_recursion(dims, stack):
    rng = np.random.default_rng(62 + len(dims))
    names = task_names(stack)
    for trial in range(3):
        tasks = random_tasks(rng, dims)
        h = dict(zip(names, rng.uniform(0.05, 0.95, len(names)), strict=True))
        if trial == 2:
            h[names[0]], h[names[-1]] = 0.0, 1.0
        np.testing.assert_allclose(
            command(tasks, stack, h), reference_ci(tasks, stack, h), atol=1e-9
        )


@pytest.mark.parametrize(("dims", "stack"), STACKS)
def test_endpoints(dims, stack):
    tasks = random_tasks(np.random.default_rng(63), dims)
    names = task_names(stack)
    full = dict.fromkeys(names, 1.0)
    np.testing.assert_allclose(command(tasks, stack, full), reference(tasks, stack), atol=1e-10)
    for i in names:
        others = [n for n in names if n != i]
        np.testing.assert_allclose(
            command(tasks, stack, full | {i: 0.0}), reference(tasks, stack, others), atol=1e-10
        )


def test_differs_from_idv_across_levels_for_partial_activations():
    # Lee 2012: the two coincide for equal priority only.
    tasks = random_tasks(np.random.default_rng(64), {"a": 2, "b": 3})
    stack = (("a",), ("b",))
    idv = IDVController(nq=NQ, level="velocity", transition="idv")
    for h, same in [({"a": 1.0}, True), ({"a": 0.0}, True), ({"a": 0.5}, False)]:
        from_idv = idv.step(make_input(tasks, stack, activation=h)).command
        assert (np.linalg.norm(command(tasks, stack, h) - from_idv) < 1e-10) == same


def test_limitation_lower_level_without_enough_dof_diverges_as_upper_h_tends_to_one():
    # Documented limitation: sigma_min(J2 N1) ~ (1 - h) when J2 conflicts with J1.
    rng = np.random.default_rng(65)
    tasks = random_tasks(rng, {"a": 2, "b": 6})  # 8 rows on 7 joints
    stack = (("a",), ("b",))
    norms = [np.linalg.norm(command(tasks, stack, {"a": h})) for h in (0.99, 0.999, 0.9999)]
    np.testing.assert_allclose(np.array(norms[1:]) / np.array(norms[:-1]), 10.0, rtol=0.05)
    at_one = command(tasks, stack, {"a": 1.0})
    np.testing.assert_allclose(at_one, reference(tasks, stack), atol=1e-10)
    assert norms[-1] > 100 * np.linalg.norm(at_one)


def test_continuity_appendix_ii_with_enough_dof():
    rng = np.random.default_rng(66)
    tasks = random_tasks(rng, {"limit": 2, "ee": 4})
    stack = (("limit",), ("ee",))
    ctrl = controller()
    jump = np.linalg.norm(reference(tasks, stack) - reference(tasks, stack, ["ee"]))
    assert jump > 0.1
    steps = []
    for n in (50, 100, 200):
        ts = np.linspace(-0.2, 1.2, n + 1)
        state = [make_input(tasks, stack, activation={"limit": smooth(t)}) for t in ts]
        schedule = [make_input(tasks, (("limit",),), stack, smooth(t)) for t in ts]
        steps.append((max_command_step(ctrl, state), max_command_step(ctrl, schedule)))
    for coarse, fine in itertools.pairwise(steps):
        for a, b in zip(coarse, fine, strict=True):
            assert 1.6 < a / b < 2.4
    assert max(steps[-1]) < 0.05 * jump


def test_several_insertions_at_once_and_counters():
    rng = np.random.default_rng(67)
    tasks = random_tasks(rng, {"a": 2, "c1": 2, "c2": 3})
    old, new = (("a",),), (("a", "c1"), ("c2",))
    beta = 0.3
    res = controller("idv").step(make_input(tasks, old, new, beta))
    h = {"a": 1.0, "c1": beta, "c2": beta}
    np.testing.assert_allclose(res.command, reference_ci(tasks, new, h), atol=1e-10)
    # level 0: a full, c1 partial -> 2 subsets; level 1: c2 partial alone -> 1 subset
    assert res.qp_count == 1 and res.extras["pinv_solves"] == 3
    assert len(res.level_commands) == 2
    np.testing.assert_allclose(res.level_commands[0], reference_ci(tasks, new[:1], h), atol=1e-10)


def test_options_and_events():
    assert controller("idv").options.damping == 0.0
    with pytest.raises(ValueError, match="linear"):
        controller("linear")
    swap = ((("a",), ("b",)), (("b",), ("a",)))
    reason = ContinuousInverseController.unsupported_event(*swap, "idv")
    assert reason is not None and "swap" in reason
    assert ContinuousInverseController.unsupported_event((("a",),), (("a",), ("b",)), "idv") is None
