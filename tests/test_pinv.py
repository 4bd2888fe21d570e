"""Tests of the shared pseudo-inverse, cascade and stack helpers (analyzer/controllers/pinv.py)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from test_null_space import NQ, make_input, random_tasks, reference

from analyzer.controllers.base import TaskRows
from analyzer.controllers.pinv import (
    CascadeLevel,
    PinvOptions,
    activations,
    cascade,
    damped_pinv,
    new_level_positions,
    pinv_pair,
    reorder_reason,
    schedule_activation,
    setup,
    stack_problem,
    step_result,
    subset_weights,
    union_stack,
)
from analyzer.schedule import restrict
from analyzer.stack import stack_tasks

# ---------------------------------------------------------------------- pseudo-inverses


@pytest.mark.parametrize("shape", [(2, 7), (7, 3), (5, 5)])
def test_undamped_pinv_is_moore_penrose(shape):
    A = np.random.default_rng(0).standard_normal(shape)
    np.testing.assert_allclose(damped_pinv(A), np.linalg.pinv(A), atol=1e-12)


def test_undamped_pinv_of_rank_deficient_matrix():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((4, 2)) @ rng.standard_normal((2, 6))  # rank 2
    P = damped_pinv(A)
    # Penrose conditions
    np.testing.assert_allclose(A @ P @ A, A, atol=1e-12)
    np.testing.assert_allclose(P @ A @ P, P, atol=1e-12)
    np.testing.assert_allclose((A @ P).T, A @ P, atol=1e-12)
    np.testing.assert_allclose((P @ A).T, P @ A, atol=1e-12)


def test_cutoff_drops_singular_values_below_rcond_times_scale():
    rng = np.random.default_rng(2)
    U, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    V, _ = np.linalg.qr(rng.standard_normal((6, 6)))
    s = np.array([2.0, 1.0, 1e-12])
    A = U @ np.diag(s) @ V[:3]
    truncated = U[:, :2] @ np.diag(s[:2]) @ V[:2]
    np.testing.assert_allclose(damped_pinv(A), np.linalg.pinv(truncated), atol=1e-10)
    # with a smaller cutoff the small direction is inverted (1e12 magnitude)
    assert np.abs(damped_pinv(A, rcond=1e-14)).max() > 1e11
    # the reference scale can make the whole matrix negligible
    np.testing.assert_array_equal(damped_pinv(A, scale=1e11), np.zeros((6, 3)))


@pytest.mark.parametrize("shape", [(3, 7), (7, 3)])
def test_damped_pinv_equals_regularised_formula(shape):
    A = np.random.default_rng(3).standard_normal(shape)
    lam = 0.4
    expected = A.T @ np.linalg.inv(A @ A.T + lam**2 * np.eye(shape[0]))
    np.testing.assert_allclose(damped_pinv(A, damping=lam), expected, atol=1e-12)


def test_pinv_pair_returns_damped_and_exact_from_one_svd():
    A = np.random.default_rng(4).standard_normal((3, 7))
    damped, exact = pinv_pair(A, 0.2, 1e-10)
    np.testing.assert_allclose(exact, np.linalg.pinv(A), atol=1e-12)
    np.testing.assert_allclose(damped, A.T @ np.linalg.inv(A @ A.T + 0.04 * np.eye(3)))
    same = pinv_pair(A, 0.0, 1e-10)
    assert same[0] is same[1]


def test_pinv_of_empty_matrix_is_empty():
    assert damped_pinv(np.zeros((0, 4))).shape == (4, 0)


# ---------------------------------------------------------------------- cascade


def level(tasks, names):
    return CascadeLevel(
        tuple(names),
        np.vstack([tasks[n].A for n in names]),
        np.concatenate([tasks[n].lower for n in names]),
        tuple(tasks[n].dim for n in names),
        tuple(1.0 for _ in names),
    )


def test_cascade_matches_reference_and_skips_empty_levels():
    rng = np.random.default_rng(5)
    tasks = random_tasks(rng, {"a": 3, "b": 2, "c": 4})
    stack = (("a",), ("b", "c"))
    res = cascade([level(tasks, ["a"]), None, level(tasks, ["b", "c"])], NQ, PinvOptions())
    np.testing.assert_allclose(res.command, reference(tasks, stack), atol=1e-9)
    assert len(res.level_commands) == 3
    np.testing.assert_array_equal(res.level_commands[0], res.level_commands[1])
    assert res.solves == 2


def test_cascade_damped_projector_stays_exact():
    # With damping the top level is not tracked exactly, but the lower level still acts in
    # the exact null space of the top level: J_a (dq_2 - dq_1) = 0.
    rng = np.random.default_rng(6)
    tasks = random_tasks(rng, {"a": 3, "b": 3})
    res = cascade([level(tasks, ["a"]), level(tasks, ["b"])], NQ, PinvOptions(damping=0.5))
    delta = res.level_commands[1] - res.level_commands[0]
    np.testing.assert_allclose(tasks["a"].A @ delta, 0.0, atol=1e-12)


# ---------------------------------------------------------------------- stacks


def same_levels(a, b):
    return [frozenset(x) for x in a] == [frozenset(x) for x in b]


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ((("a",), ("b",)), (("c",), ("a",), ("b",)), (("c",), ("a",), ("b",))),
        ((("a",), ("b",)), (("a",), ("c",), ("b",)), (("a",), ("c",), ("b",))),
        ((("a",), ("b",)), (("a", "c"), ("b",)), (("a", "c"), ("b",))),
        ((("a", "r"), ("b",)), (("a",), ("b",)), (("a", "r"), ("b",))),
        ((("a",), ("r",), ("b",)), (("a",), ("b",)), (("a",), ("r",), ("b",))),
        # replacement in the same slot: the removed level comes first
        ((("a",), ("r",), ("b",)), (("a",), ("c",), ("b",)), (("a",), ("r",), ("c",), ("b",))),
        # nothing in common
        ((("r",),), (("c",),), (("r",), ("c",))),
        # several at once
        (
            (("r1",), ("a",), ("b", "r2")),
            (("a", "c1"), ("c2",), ("b",), ("c3",)),
            (("r1",), ("a", "c1"), ("c2",), ("b", "r2"), ("c3",)),
        ),
    ],
)
def test_union_stack(old, new, expected):
    assert reorder_reason(old, new) is None
    union = union_stack(old, new)
    assert union == expected
    # property: the union restricted to either stack's tasks is that stack
    assert same_levels(restrict(union, set(stack_tasks(old))), old)
    assert same_levels(restrict(union, set(stack_tasks(new))), new)
    # each level of new lies in one level of the union
    for k, pos in enumerate(new_level_positions(new, union)):
        assert set(new[k]) <= set(union[pos])


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ((("a",), ("b",)), (("b",), ("a",))),  # swap
        ((("a",), ("b",), ("c",)), (("c",), ("a",), ("b",))),  # reorder
        ((("a",), ("b",)), (("a", "b"),)),  # merge of two levels
        ((("a",), ("b",)), (("c",), ("b",), ("a",))),  # insertion + swap
    ],
)
def test_reorders_are_rejected(old, new):
    reason = reorder_reason(old, new)
    assert reason is not None and "swap/reorder" in reason
    with pytest.raises(ValueError, match="swap/reorder"):
        union_stack(old, new)


def test_schedule_activation_and_product_with_state():
    old, new = (("a",), ("r",)), (("a",), ("c",))
    assert schedule_activation("a", old, new, 0.3) == 1.0
    assert schedule_activation("c", old, new, 0.3) == 0.3
    assert schedule_activation("r", old, new, 0.3) == pytest.approx(0.7)
    assert schedule_activation("c", old, new, 1.7) == 1.0  # clamped
    assert schedule_activation("z", old, new, 0.3) == 0.0  # in neither stack
    inp = make_input({}, old, new, 0.3, activation={"c": 0.5, "a": 1.2})
    h = activations(inp, union_stack(old, new))
    assert h == pytest.approx({"a": 1.0, "r": 0.7, "c": 0.15})


@pytest.mark.parametrize("h", [[0.3], [0.2, 0.7, 0.5], [1.0, 0.4, 0.0, 0.6], [0.0, 1.0]])
def test_subset_weights_match_brute_force(h):
    values = dict(enumerate(h))
    got = {subset: w for subset, w in subset_weights(values)}
    for bits in itertools.product([0, 1], repeat=len(h)):
        subset = frozenset(i for i, b in enumerate(bits) if b)
        w = np.prod([h[i] if b else 1.0 - h[i] for i, b in enumerate(bits)])
        assert got.get(subset, 0.0) == pytest.approx(w, abs=1e-15)
    assert sum(got.values()) == pytest.approx(1.0)
    partial = sum(0.0 < x < 1.0 for x in h)
    assert len(got) == 2**partial


# ---------------------------------------------------------------------- plumbing


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"nq": 0}, "nq"),
        ({"level": "torque"}, "torque"),
        ({"transition": "linear"}, "linear"),
        ({"options": {"gain": 2}}, "gain"),
        ({"options": {"damping": "big"}}, "damping"),
        ({"options": {"damping": True}}, "damping"),
        ({"options": {"rcond": 0.0}}, "rcond"),
    ],
)
def test_setup_rejects_bad_arguments(kwargs, word):
    args = {
        "nq": NQ,
        "level": "velocity",
        "transition": "idv",
        "transitions": {"idv"},
        "options": {},
    } | kwargs
    with pytest.raises(ValueError, match=word):
        setup("ctrl", **args)


def test_setup_parses_options():
    opts = setup(
        "ctrl",
        nq=3,
        level="velocity",
        transition="idv",
        transitions={"idv"},
        options={"damping": 0.1, "rcond": 1e-8},
    )
    assert opts == PinvOptions(damping=0.1, rcond=1e-8)


def test_stack_problem_validates_tasks():
    ok = TaskRows("ok", np.ones((1, NQ)), np.zeros(1), np.zeros(1), True)
    bad_shape = TaskRows("wide", np.ones((1, NQ + 1)), np.zeros(1), np.zeros(1), True)
    ineq = TaskRows("box", np.ones((1, NQ)), np.zeros(1), np.ones(1), False)
    for tasks, name in [
        ({"ok": ok}, "missing"),
        ({"wide": bad_shape}, "wide"),
        ({"box": ineq}, "box"),
    ]:
        stack = ((name,),)
        with pytest.raises(ValueError, match=f"'{name}'"):
            stack_problem(make_input(tasks, stack), stack, {name: 1.0}, NQ, "ctrl")


def test_step_result_flags_non_finite_commands():
    assert step_result(np.zeros(2), [], 1, {}).found
    bad = step_result(np.array([0.0, np.inf]), [], 1, {})
    assert not bad.found and bad.status != "ok"
