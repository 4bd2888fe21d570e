"""Tests of the continuous-inverse controller (analyzer/controllers/continuous_inverse.py).

References written here: eq. (I.7) of Lee 2012 for two tasks, the subset sum of
Mansard–Khatib evaluated by brute force over *all* subsets with ``numpy.linalg.pinv`` or
the null-space-basis cascade of ``test_null_space``, and the paper's IDV recursion of
``test_idv`` (Appendix I equivalence).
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

pinv = np.linalg.pinv


def controller(transition="continuous_inverse", **options) -> ContinuousInverseController:
    return ContinuousInverseController(nq=NQ, level="velocity", transition=transition, **options)


def command(tasks, stack, h) -> np.ndarray:
    res = controller().step(make_input(tasks, stack, activation=h))
    assert res.found and res.status == "ok"
    return res.command


def brute_force(tasks, stack, h) -> np.ndarray:
    """sum over every subset P of prod h prod (1 - h) times the prioritized solution of P."""
    names = task_names(stack)
    total = np.zeros(NQ)
    for bits in itertools.product([0, 1], repeat=len(names)):
        w = np.prod([h[n] if b else 1.0 - h[n] for n, b in zip(names, bits, strict=True)])
        subset = [n for n, b in zip(names, bits, strict=True) if b]
        total += w * reference(tasks, stack, subset)
    return total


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
    Z12, Z21 = np.zeros((2, 3)), np.zeros((3, 2))
    A1 = np.block([[np.eye(2), Z12], [J2 @ pinv(J1), np.zeros((3, 3))]])
    A2 = np.block([[np.zeros((2, 2)), J1 @ pinv(J2)], [Z21, np.eye(3)]])
    A12 = np.block([[np.zeros((2, 2)), J1 @ pinv(J2)], [J2 @ pinv(J1), np.zeros((3, 3))]])
    expected = pinv(J) @ (h1 * A1 + h2 * A2 - h1 * h2 * A12)  # eq. (I.7)
    np.testing.assert_allclose(operator(J1, J2, h1, h2), expected, atol=1e-10)
    if h1 == 1.0:  # eq. (I.3)
        first = np.hstack([pinv(J1), np.zeros((NQ, 3))])
        np.testing.assert_allclose(expected, first + h2 * (pinv(J) - first), atol=1e-10)


@pytest.mark.parametrize(
    "dims",
    [
        {"a": 2, "b": 3},
        {"a": 2, "b": 2, "c": 2},
        {"a": 3, "b": 2, "c": 4},
        {"a": 2, "b": 2, "c": 1, "d": 3},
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
        np.testing.assert_allclose(
            got, idv.step(make_input(tasks, stack, activation=h)).command, atol=1e-9
        )
        np.testing.assert_allclose(got, paper_idv(tasks, stack, h, dims), atol=1e-9)


STACKS = [
    ({"a": 2, "b": 2, "c": 2}, (("a", "b", "c"),)),
    ({"a": 2, "b": 3}, (("a",), ("b",))),
    ({"a": 3, "b": 3, "c": 3}, (("a",), ("b",), ("c",))),  # conflict
    ({"a": 2, "b": 2, "c": 2, "d": 3}, (("a", "b"), ("c",), ("d",))),  # conflict
]


@pytest.mark.parametrize(("dims", "stack"), STACKS)
def test_matches_brute_force_subset_sum(dims, stack):
    rng = np.random.default_rng(62 + len(dims))
    names = task_names(stack)
    for trial in range(3):
        tasks = random_tasks(rng, dims)
        h = dict(zip(names, rng.uniform(0.05, 0.95, len(names)), strict=True))
        if trial == 2:
            h[names[0]], h[names[-1]] = 0.0, 1.0
        np.testing.assert_allclose(
            command(tasks, stack, h), brute_force(tasks, stack, h), atol=1e-9
        )


@pytest.mark.parametrize(("dims", "stack"), STACKS)
def test_endpoints(dims, stack):
    tasks = random_tasks(np.random.default_rng(63), dims)
    names = task_names(stack)
    np.testing.assert_allclose(
        command(tasks, stack, dict.fromkeys(names, 1.0)), reference(tasks, stack), atol=1e-10
    )
    for i in names:
        h = dict.fromkeys(names, 1.0) | {i: 0.0}
        others = [n for n in names if n != i]
        np.testing.assert_allclose(
            command(tasks, stack, h), reference(tasks, stack, others), atol=1e-10
        )


def test_differs_from_idv_across_levels_for_partial_activations():
    # Lee 2012: the two coincide for equal priority only.
    tasks = random_tasks(np.random.default_rng(64), {"a": 2, "b": 6})
    stack = (("a",), ("b",))
    idv = IDVController(nq=NQ, level="velocity", transition="idv")
    for h, same in [({"a": 1.0, "b": 1.0}, True), ({"a": 0.0}, True), ({"a": 0.5}, False)]:
        diff = np.linalg.norm(
            command(tasks, stack, h) - idv.step(make_input(tasks, stack, activation=h)).command
        )
        assert (diff < 1e-10) == same


def test_per_level_continuous_projector_would_be_singular():
    # The rejected design: N_1 = I - h J1^+ J1 with a lower level that has too few DoF
    # left. sigma_min(J2 N1) shrinks like (1 - h), so (J2 N1)^+ diverges as h -> 1.
    rng = np.random.default_rng(65)
    J1, J2 = rng.standard_normal((2, NQ)), rng.standard_normal((6, NQ))
    sigma = []
    for h in (0.9, 0.99, 0.999):
        N1 = np.eye(NQ) - h * pinv(J1) @ J1
        sigma.append(np.linalg.svd(J2 @ N1, compute_uv=False)[-1])
    np.testing.assert_allclose(np.array(sigma[:-1]) / np.array(sigma[1:]), 10.0, rtol=0.05)
    # the chosen design stays bounded on the same problem
    tasks = {
        "a": TaskRows("a", J1, np.ones(2), np.ones(2), True),
        "b": TaskRows("b", J2, np.ones(6), np.ones(6), True),
    }
    cmds = [command(tasks, (("a",), ("b",)), {"a": h}) for h in (0.9, 0.99, 0.999, 1.0)]
    assert max(np.linalg.norm(c - cmds[-1]) for c in cmds) < 2 * np.linalg.norm(cmds[-1])


def test_continuity_appendix_ii():
    rng = np.random.default_rng(66)
    tasks = random_tasks(rng, {"limit": 2, "ee": 6})
    stack = (("limit",), ("ee",))
    ctrl = controller()
    jump = np.linalg.norm(reference(tasks, stack) - reference(tasks, stack, ["ee"]))
    steps = []
    for n in (50, 100, 200):
        ts = np.linspace(-0.2, 1.2, n + 1)
        inputs = [make_input(tasks, stack, activation={"limit": smooth(t)}) for t in ts]
        inputs += [make_input(tasks, (("ee",),), stack, smooth(t)) for t in ts]
        steps.append(max_command_step(ctrl, inputs))
    assert 1.6 < steps[0] / steps[1] < 2.4 and 1.6 < steps[1] / steps[2] < 2.4
    assert steps[2] < 0.05 * jump


def test_several_insertions_at_once_blend_every_pattern():
    rng = np.random.default_rng(67)
    tasks = random_tasks(rng, {"a": 2, "c1": 2, "c2": 3})
    old, new = (("a",),), (("a", "c1"), ("c2",))
    beta = 0.3
    h = {"a": 1.0, "c1": beta, "c2": beta}
    res = controller("idv").step(make_input(tasks, old, new, beta))
    np.testing.assert_allclose(res.command, brute_force(tasks, new, h), atol=1e-10)
    assert res.qp_count == 4 and res.extras["pinv_solves"] == 1 + 2 + 1 + 2
    assert len(res.level_commands) == 2


def test_options_and_events():
    assert controller("idv").options.damping == 0.0
    with pytest.raises(ValueError, match="linear"):
        controller("linear")
    reason = ContinuousInverseController.unsupported_event(
        (("a",), ("b",)), (("b",), ("a",)), "idv"
    )
    assert reason is not None and "swap" in reason
    assert ContinuousInverseController.unsupported_event((("a",),), (("a",), ("b",)), "idv") is None
