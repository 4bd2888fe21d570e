"""Tests of the linear blending controller (analyzer/controllers/linear.py).

References: the null-space-basis cascade of ``test_null_space`` blended in the test, and
the brute-force blend over activation patterns of ``test_idv``.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_idv import vertex_blend
from test_null_space import NQ, make_input, random_tasks, reference

from analyzer.controllers.idv import IDVController
from analyzer.controllers.linear import LinearBlendController


def controller(**options) -> LinearBlendController:
    return LinearBlendController(nq=NQ, level="velocity", transition="linear", **options)


DIMS = {"a": 2, "b": 3, "c": 2, "d": 3}
EVENTS = [
    ((("a",), ("b",)), (("c",), ("a",), ("b",))),  # insertion
    ((("a",), ("c",), ("b",)), (("a",), ("b",))),  # removal
    ((("a",), ("b",)), (("b",), ("a",))),  # swap
    ((("a",), ("b",), ("c",)), (("c", "d"), ("a",))),  # compound, conflict
]


@pytest.mark.parametrize(("old", "new"), EVENTS)
def test_blends_the_old_and_new_solutions(old, new):
    assert LinearBlendController.unsupported_event(old, new, "linear") is None
    tasks = random_tasks(np.random.default_rng(70), DIMS)
    for beta in (0.0, 0.3, 0.8, 1.0):
        res = controller().step(make_input(tasks, old, new, beta))
        expected = (1 - beta) * reference(tasks, old) + beta * reference(tasks, new)
        np.testing.assert_allclose(res.command, expected, atol=1e-9)
        assert res.found and res.qp_count == (1 if beta in (0.0, 1.0) else 2)


def test_state_driven_tasks_blend_the_stack_without_and_with_them():
    tasks = random_tasks(np.random.default_rng(71), DIMS)
    stack = (("a",), ("b", "c"), ("d",))
    one = {"a": 0.4}
    res = controller().step(make_input(tasks, stack, activation=one))
    expected = 0.4 * reference(tasks, stack) + 0.6 * reference(tasks, stack, ["b", "c", "d"])
    np.testing.assert_allclose(res.command, expected, atol=1e-9)
    assert res.qp_count == 2
    several = {"a": 0.4, "c": 0.7, "d": 0.2, "b": 1.0}
    res = controller().step(make_input(tasks, stack, activation=several))
    np.testing.assert_allclose(res.command, vertex_blend(tasks, stack, several), atol=1e-9)
    assert res.qp_count == 2**3


def test_schedule_and_state_blends_combine():
    tasks = random_tasks(np.random.default_rng(72), DIMS)
    old, new = (("a",), ("b",)), (("c",), ("a",), ("b",))
    state = {"a": 0.5, "c": 0.25}
    res = controller().step(make_input(tasks, old, new, 0.6, activation=state))
    h_old = {"a": 0.5, "b": 1.0}
    h_new = {"a": 0.5, "b": 1.0, "c": 0.25}
    expected = 0.4 * vertex_blend(tasks, old, h_old) + 0.6 * vertex_blend(tasks, new, h_new)
    np.testing.assert_allclose(res.command, expected, atol=1e-9)
    # 2 activation patterns of the old stack + 4 of the new one (memoised per stack)
    assert res.qp_count == 6


def test_level_commands_blend_truncations():
    tasks = random_tasks(np.random.default_rng(73), DIMS)
    old, new = (("a",), ("b",), ("d",)), (("b",), ("c",), ("a",))
    beta = 0.3
    res = controller().step(make_input(tasks, old, new, beta))
    upto: list[str] = []
    for k, level in enumerate(new):
        upto += list(level)
        expected = (1 - beta) * reference(tasks, old, upto) + beta * reference(tasks, new[: k + 1])
        np.testing.assert_allclose(res.level_commands[k], expected, atol=1e-9)
    assert res.extras["level_command_cascades"] >= 1


def test_lone_insertion_equals_idv_and_simultaneous_ones_do_not():
    # the multi-affine identity of idv_solve: one partially active task -> linear blend
    tasks = random_tasks(np.random.default_rng(74), DIMS)
    idv = IDVController(nq=NQ, level="velocity", transition="idv")
    lone = ((("a",), ("b",)), (("a",), ("c",), ("b",)))
    two = ((("a",), ("b",)), (("a",), ("c",), ("b",), ("d",)))
    for (old, new), same in [(lone, True), (two, False)]:
        inp = make_input(tasks, old, new, 0.4)
        diff = np.linalg.norm(controller().step(inp).command - idv.step(inp).command)
        assert (diff < 1e-10) == same


def test_rejects_bad_arguments():
    with pytest.raises(ValueError, match="idv"):
        LinearBlendController(nq=NQ, level="velocity", transition="idv")
    with pytest.raises(ValueError, match="acceleration"):
        LinearBlendController(nq=NQ, level="acceleration", transition="linear")
    with pytest.raises(ValueError, match="weights"):
        controller(weights=1)
