"""Kim 2019 continuous task transitions: exact endpoints, continuity, QP counts, activations."""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest

from analyzer.controllers.base import StepInput, TaskRows
from analyzer.controllers.hqp import HQPController
from analyzer.controllers.hqp.cascade import CompiledPlan, Settings, qp_nodes
from analyzer.controllers.hqp.plan import ZERO, Block, CascadeSpec, complement, weight
from analyzer.controllers.hqp.transitions import (
    BETA,
    NEW,
    OLD,
    activation_weight,
    build_plan,
    endpoint_violation,
    event_construction,
)
from analyzer.stack import Stack, level_of, stack_tasks

NQ = 4
EPS = 1e-6  # the controller's default damping

CASES: dict[str, tuple[Stack, Stack]] = {
    "insert_top": ((("b",), ("c",)), (("a",), ("b",), ("c",))),
    "insert_middle": ((("a",), ("c",)), (("a",), ("b",), ("c",))),
    "insert_bottom": ((("o",), ("c",)), (("o",), ("c",), ("b",))),
    "insert_one_sided": ((("a",), ("c",)), (("o",), ("a",), ("c",))),
    "removal": ((("a",), ("b",), ("c",)), (("a",), ("c",))),
    "removal_bottom": ((("o",), ("c",), ("b",)), (("o",), ("c",))),
    "replacement": ((("a",), ("b",), ("c",)), (("a",), ("d",), ("c",))),
    "replacement_two_tasks": ((("a",),), (("d",),)),
    "swap": ((("a",), ("b",), ("c",)), (("b",), ("a",), ("c",))),
    "swap_last_two": ((("a",), ("b",)), (("b",), ("a",))),
    "swap_1_3_of_3": ((("a",), ("b",), ("c",)), (("c",), ("b",), ("a",))),
    "cyclic_kim": ((("a",), ("c",), ("b",)), (("b",), ("c",), ("a",))),  # T1<T3<T2 -> T2<T3<T1
    "two_insertions": ((("b",),), (("a",), ("b",), ("c",))),
}


def random_tasks(seed: int) -> dict[str, TaskRows]:
    """Conflicting tasks in NQ = 4 DoF: equality a (3 rows) and c (2), narrow bilateral
    inequalities b (2) and d (3), one-sided o (1 row, bound above its free value)."""
    rng = np.random.default_rng(seed)

    def equality(name: str, m: int) -> TaskRows:
        b = rng.standard_normal(m)
        return TaskRows(name, rng.standard_normal((m, NQ)), b, b.copy(), True)

    def inequality(name: str, m: int, half: float) -> TaskRows:
        centre = rng.standard_normal(m)
        return TaskRows(name, rng.standard_normal((m, NQ)), centre - half, centre + half, False)

    one_sided = TaskRows(
        "o", rng.standard_normal((1, NQ)), 4.0 + rng.random(1), np.full(1, np.inf), False
    )
    return {
        "a": equality("a", 3),
        "b": inequality("b", 2, 0.05),
        "c": equality("c", 2),
        "d": inequality("d", 3, 0.2),
        "o": one_sided,
    }


def dynamics(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A random SPD mass matrix and bias for the torque level."""
    rng = np.random.default_rng(100 + seed)
    R = rng.standard_normal((NQ, NQ))
    return R @ R.T + NQ * np.eye(NQ), rng.standard_normal(NQ)


def step(controller, tasks, old, new, beta, activation=None, M=None, h=None):
    inp = StepInput(0.0, np.zeros(NQ), np.zeros(NQ), tasks, old, new, beta, activation or {}, M, h)
    return controller.step(inp)


def plain(tasks, stack, level="velocity", M=None, h=None, activation=None) -> np.ndarray:
    """The command of ``stack`` solved alone (a fresh controller, no transition)."""
    result = step(
        HQPController(nq=NQ, level=level, transition="hqp"),
        tasks,
        stack,
        stack,
        1.0,
        activation,
        M,
        h,
    )
    assert result.found, result.status
    return result.command


def solve_plan(plan, tasks, weights, level="velocity", M=None, h=None, equality=None) -> np.ndarray:
    """Evaluate a plan at exact weights (e.g. β = 1, which the controller treats as 'done');
    ``equality`` as in :class:`CompiledPlan` (None: every reference solved in full)."""
    dims = {t: tasks[t].dim for t in plan.tasks}
    compiled = CompiledPlan(
        plan,
        dims,
        Settings(NQ, level == "torque", EPS, 1e-12),
        solver="qpoases",
        solver_options={},
        mode="reference",
        equality=equality,
    )
    result = compiled.solve(
        {t: tasks[t].A for t in plan.tasks},
        {t: tasks[t].lower for t in plan.tasks},
        {t: tasks[t].upper for t in plan.tasks},
        [weights[w] for w in plan.weights],
        M,
        h,
    )
    assert all(s.success for s in result.statuses)
    return result.command


# --------------------------------------------------------------------------- endpoints


REORDERS = ("cyclic_kim", "swap", "swap_1_3_of_3", "swap_last_two")
MODES = [(case, "paper") for case in sorted(CASES)] + [(c, "new_order") for c in REORDERS]


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("level", ["velocity", "torque"])
@pytest.mark.parametrize(("case", "swap"), MODES)
def test_transition_endpoints_reproduce_the_old_and_new_stacks(case, swap, level, seed):
    old, new = CASES[case]
    tasks = random_tasks(seed)
    M, h = dynamics(seed) if level == "torque" else (None, None)
    u_old, u_new = plain(tasks, old, level, M, h), plain(tasks, new, level, M, h)
    assert np.abs(u_new - u_old).max() > 1e-3  # a real conflict: abrupt switching would jump
    controller = HQPController(nq=NQ, level=level, transition="hqp", swap=swap)
    start = step(controller, tasks, old, new, 0.0, M=M, h=h)
    assert start.found, start.status
    np.testing.assert_allclose(start.command, u_old, atol=1e-8)
    plan = build_plan(old, new, in_transition=True, swap=swap)
    np.testing.assert_allclose(solve_plan(plan, tasks, {BETA: 1.0}, level, M, h), u_new, atol=1e-8)
    end = step(controller, tasks, old, new, 1.0 - 1e-12, M=M, h=h)  # hot-started, nearly done
    np.testing.assert_allclose(end.command, u_new, atol=1e-8)


def assert_continuous(command, lo: float = 0.0, hi: float = 1.0) -> float:
    """Check that ``command(x)`` changes by O(Δx) on [lo, hi]; return the largest change.

    An 8 times finer grid must have a much smaller largest change: a jump keeps it, kinks
    between active sets make the ratio worse than 1/8 near them, hence the margin.
    """

    def largest_change(n: int) -> float:
        values = [command(x) for x in np.linspace(lo, hi, n + 1)]
        return float(np.abs(np.diff(values, axis=0)).max())

    coarse, fine = largest_change(50), largest_change(400)
    assert fine <= 0.5 * coarse + 1e-9, (coarse, fine)
    return coarse


@pytest.mark.parametrize(("case", "swap"), MODES)
def test_transition_is_continuous_in_beta(case, swap):
    old, new = CASES[case]
    for seed in (0, 1):
        tasks = random_tasks(seed)
        controller = HQPController(nq=NQ, level="velocity", transition="hqp", swap=swap)
        coarse = assert_continuous(lambda b: step(controller, tasks, old, new, b).command)  # noqa: B023
        assert coarse < 0.5 * np.abs(plain(tasks, new) - plain(tasks, old)).max()


def test_abrupt_transition_switches_to_the_new_stack_at_once():
    old, new = CASES["swap"]
    tasks = random_tasks(0)
    controller = HQPController(nq=NQ, level="velocity", transition="abrupt")
    for beta in (0.0, 0.5):
        result = step(controller, tasks, old, new, beta)
        np.testing.assert_allclose(result.command, plain(tasks, new), atol=1e-9)


# --------------------------------------------------------------------------- QP counts


def _levels(n: int) -> Stack:
    return tuple((f"t{i}",) for i in range(1, n + 1))


def _count(old: Stack, new: Stack, swap: str = "paper") -> int:
    return len(qp_nodes(build_plan(old, new, in_transition=True, swap=swap))[0])


NK = [(n, k) for n in range(1, 6) for k in range(1, n + 1)]


@pytest.mark.parametrize(("n", "k"), NK)
def test_insertion_and_removal_counts(n, k):
    full = _levels(n)
    without = full[: k - 1] + full[k:]
    # inserting below a non-empty stack makes its last level arrive too (one more QP)
    expected = 2 * n - k if k < n or n == 1 else n + 1
    assert _count(without, full) == expected
    assert _count(full, without) == expected


@pytest.mark.parametrize(("n", "k"), NK)
def test_replacement_counts(n, k):
    old = _levels(n)
    new = (*old[: k - 1], ("r",), *old[k:])
    assert _count(old, new) == 3 * n - 2 * k + 3
    if k == n:  # paper: 2n' - k + 1 with n' = n + 1 tasks in eq. (16); "four" for two tasks
        assert _count(old, new) == 2 * (n + 1) - k + 1
    if n == k == 1:
        assert _count(old, new) == 4


@pytest.mark.parametrize("swap", ["paper", "new_order"])
@pytest.mark.parametrize(("n", "k"), [(n, k) for n in range(2, 6) for k in range(1, n)])
def test_swap_counts_match_the_paper(n, k, swap):
    old = _levels(n)
    new = (*old[: k - 1], old[k], old[k - 1], *old[k + 1 :])
    assert _count(old, new, swap) == 3 * n - 2 * k + 2  # Kim 2019 Sec. III-B; 6 for two tasks
    if n == 2:
        assert _count(old, new, swap) == 6


def _equality_count(old: Stack, new: Stack, swap: str = "paper") -> int:
    tasks = stack_tasks(old) + stack_tasks(new)
    plan = build_plan(old, new, in_transition=True, swap=swap)
    return len(qp_nodes(plan, dict.fromkeys(tasks, True))[0])


@pytest.mark.parametrize("swap", ["paper", "new_order"])
@pytest.mark.parametrize(("n", "k"), [(n, k) for n in range(2, 6) for k in range(1, n)])
def test_swap_of_equality_levels_solves_the_references_down_to_the_swapped_pair(n, k, swap):
    old = _levels(n)
    new = (*old[: k - 1], old[k], old[k - 1], *old[k + 1 :])
    assert _equality_count(old, new, swap) == n + 4
    # Kim's 3n - 2k + 2 solves both references in full; equal only for the last two levels
    assert (n + 4 == 3 * n - 2 * k + 2) == (k == n - 1)


@pytest.mark.parametrize(("n", "k"), NK)
def test_insertion_and_replacement_use_whole_references(n, k):
    full = _levels(n)
    without = full[: k - 1] + full[k:]
    replaced = (*full[: k - 1], ("r",), *full[k:])
    for old, new in ((without, full), (full, without), (full, replaced)):
        assert _equality_count(old, new) == _count(old, new)  # the offset task is not in R


def _all_equality(seed: int) -> dict[str, TaskRows]:
    """Three conflicting equality tasks in NQ = 4 DoF (3 + 2 + 2 rows)."""
    rng = np.random.default_rng(50 + seed)
    out = {}
    for name, m in (("a", 3), ("c", 2), ("e", 2)):
        b = rng.standard_normal(m)
        out[name] = TaskRows(name, rng.standard_normal((m, NQ)), b, b.copy(), True)
    return out


EQ_SWAP = ((("a",), ("c",), ("e",)), (("c",), ("a",), ("e",)))
CUT_CASES = {  # (old, new, partial state-driven tasks): (QPs cut, QPs full)
    "swap_equality": (*EQ_SWAP, (), (7, 9)),
    "swap_mixed": (*CASES["swap"], (), (8, 9)),  # b is an inequality: the old ref stays full
    "swap_with_partial_task": (*EQ_SWAP, ("e",), (11, 13)),
}


@pytest.mark.parametrize("level", ["velocity", "torque"])
@pytest.mark.parametrize("case", sorted(CUT_CASES))
def test_cut_references_give_the_command_of_the_full_construction(case, level):
    old, new, partial, counts = CUT_CASES[case]
    tasks = {**random_tasks(4), **_all_equality(4)}
    M, h = dynamics(4) if level == "torque" else (None, None)
    plan = build_plan(old, new, in_transition=True, partial=partial)
    equality = {t: tasks[t].equality for t in plan.tasks}
    assert (len(qp_nodes(plan, equality)[0]), len(qp_nodes(plan)[0])) == counts
    for beta, activation in ((0.0, 0.3), (0.2, 0.7), (0.5, 1.0), (0.9, 0.5), (1.0, 0.2)):
        w = {BETA: beta, **{activation_weight(t): activation for t in partial}}
        np.testing.assert_allclose(
            solve_plan(plan, tasks, w, level, M, h, equality),
            solve_plan(plan, tasks, w, level, M, h),
            atol=1e-8,
        )


def test_step_reports_the_number_of_conic_solves():
    tasks = random_tasks(0)
    old, new = CASES["swap_last_two"]
    controller = HQPController(nq=NQ, level="velocity", transition="hqp", mode="reference")
    result = step(controller, tasks, old, new, 0.5)
    assert result.qp_count == 6
    assert len(result.extras["qp_status"]) == 6
    assert all(s == "Successful return." for s in result.extras["qp_status"])


# --------------------------------------------------------------------------- construction


def test_paper_swap_of_the_last_two_levels_is_kim_eq_17_in_the_old_order():
    """Kim eq. (17): T1 (leaving) above T2 (arriving), both blended towards the other order's
    β-scaled reference; E2 (b) holds at both ends with the damping towards the reference."""
    old, new = CASES["swap_last_two"]
    final = build_plan(old, new, in_transition=True).cascade("final")
    expected = CascadeSpec(
        "final",
        (
            (Block("a", complement(BETA), ((weight(BETA), NEW),)),),
            (Block("b", weight(BETA), ((complement(BETA), OLD),)),),
        ),
        ((complement(BETA), OLD), (weight(BETA), NEW)),
    )
    assert final == expected
    assert endpoint_violation(final, old, {BETA: 0.0}, OLD) is None
    assert endpoint_violation(final, new, {BETA: 1.0}, NEW) is None
    # C's last level b is full at β = 1, the new stack's last level a pinned above it: with
    # the damping towards u*_new that is exact (E2 (b)); towards 0 it is not
    plain_damping = CascadeSpec("final", expected.levels)
    assert endpoint_violation(plain_damping, new, {BETA: 1.0}, NEW) is not None
    other = build_plan(old, new, in_transition=True, swap="new_order").cascade("final")
    assert [b.task for level in other.levels for b in level] == ["b", "a"]
    assert other.levels[-1][0].sigma == ZERO  # new_order pins the sinking last task throughout


def test_every_event_of_the_cases_is_supported():
    for old, new in CASES.values():
        for swap in ("paper", "new_order"):
            assert HQPController.unsupported_event(old, new, "hqp", swap) is None


def _ordered_partitions(tasks: tuple[str, ...]):
    """Every stack over exactly ``tasks`` (ordered set partitions)."""
    if not tasks:
        yield ()
        return
    n = len(tasks)
    for mask in range(1, 2**n):
        first = tuple(t for i, t in enumerate(tasks) if mask >> i & 1)
        rest = tuple(t for i, t in enumerate(tasks) if not mask >> i & 1)
        for tail in _ordered_partitions(rest):
            yield (first, *tail)


def _all_stacks(names: str) -> list[Stack]:
    return [
        stack
        for size in range(len(names) + 1)
        for subset in combinations(names, size)
        for stack in _ordered_partitions(subset)
    ]


def _reorders(old: Stack, new: Stack) -> bool:
    """True when two kept tasks change their relative priority (above / same / below)."""
    lo, ln = level_of(old), level_of(new)
    kept = [t for t in lo if t in ln]
    return any(np.sign(lo[x] - lo[y]) != np.sign(ln[x] - ln[y]) for x in kept for y in kept)


def _canonical(schedule) -> tuple:
    """The cascades with the blocks of each level in name order (the same QPs)."""
    return tuple(
        (c.name, tuple(tuple(sorted(level, key=lambda b: b.task)) for level in c.levels), c.target)
        for c in schedule.cascades
    )


def test_the_paper_construction_is_exact_at_both_ends_of_every_event_over_four_tasks():
    stacks = _all_stacks("abcd")
    assert len(stacks) == 150
    for old in stacks:
        for new in stacks:
            if old != new:  # raises UnsupportedTransitionError if E1/E2 fail at an endpoint
                event_construction(old, new, "paper")


def test_both_constructions_differ_only_on_reorders_over_three_tasks():
    stacks = _all_stacks("abc")
    differing = 0
    for old in stacks:
        for new in stacks:
            if old == new:
                continue
            paper = event_construction(old, new, "paper")
            other = event_construction(old, new, "new_order")
            if _reorders(old, new):
                differing += _canonical(paper) != _canonical(other)
            else:  # insertions, removals, replacements: eq. (11), (13) in both
                assert _canonical(paper) == _canonical(other), (old, new)
    assert differing > 0


def test_a_bad_swap_option_names_the_key_and_the_allowed_values():
    with pytest.raises(ValueError, match=r"'swap'.*\['new_order', 'paper'\].*'old_order'"):
        HQPController(nq=NQ, level="velocity", transition="hqp", swap="old_order")
    with pytest.raises(ValueError, match="'swap'"):
        build_plan(*CASES["swap"], in_transition=True, swap="paper_order")


# --------------------------------------------------------------------------- activations

STATE_CASES = {
    "top": ((("s",), ("a",), ("c",)), "s"),
    "middle": ((("a",), ("s",), ("c",)), "s"),
    "bottom": ((("a",), ("b",), ("s",)), "s"),
    "same_level": ((("a", "s"), ("c",)), "s"),
}


def _with_state_task(seed: int, one_sided: bool = False) -> dict[str, TaskRows]:
    tasks = random_tasks(seed)
    source = tasks["o"] if one_sided else tasks["b"]
    tasks["s"] = TaskRows("s", source.A, source.lower, source.upper, False)
    return tasks


def _drop(stack: Stack, task: str) -> Stack:
    levels = (tuple(t for t in level if t != task) for level in stack)
    return tuple(level for level in levels if level)


@pytest.mark.parametrize("one_sided", [False, True])
@pytest.mark.parametrize("case", sorted(STATE_CASES))
def test_state_driven_activation_is_an_insertion_relative_to_the_stack_without_it(case, one_sided):
    stack, task = STATE_CASES[case]
    tasks = _with_state_task(3, one_sided)
    u_without, u_with = plain(tasks, _drop(stack, task)), plain(tasks, stack)
    controller = HQPController(nq=NQ, level="velocity", transition="hqp")
    tiny = step(controller, tasks, stack, stack, 1.0, {task: 1e-300})
    absent = step(controller, tasks, stack, stack, 1.0, {task: 0.0})
    np.testing.assert_allclose(tiny.command, u_without, atol=1e-8)
    np.testing.assert_allclose(absent.command, u_without, atol=1e-12)
    plan = build_plan(stack, stack, in_transition=False, partial=[task])
    exact = solve_plan(plan, tasks, {activation_weight(task): 1.0})
    np.testing.assert_allclose(exact, u_with, atol=1e-8)
    full = step(controller, tasks, stack, stack, 1.0, {task: 1.0})
    np.testing.assert_allclose(full.command, u_with, atol=1e-12)
    assert_continuous(
        lambda h: step(controller, tasks, stack, stack, 1.0, {task: h}).command, 1e-9, 1 - 1e-9
    )
    n, k = len(stack), next(i for i, level in enumerate(stack, 1) if task in level)
    if len(stack[k - 1]) == 1:  # same counts as a scheduled insertion
        assert tiny.qp_count == (2 * n - k if k < n else n + 1)


def test_two_partial_activations_reduce_to_each_single_one():
    stack = (("s", "o"), ("a",), ("c",))
    tasks = _with_state_task(4)
    controller = HQPController(nq=NQ, level="velocity", transition="hqp")

    def command(hs: float, ho: float) -> np.ndarray:
        result = step(controller, tasks, stack, stack, 1.0, {"s": hs, "o": ho})
        assert result.found, result.status
        return result.command

    for h in (0.25, 0.7):
        np.testing.assert_allclose(command(1e-300, h), command(0.0, h), atol=1e-8)
        np.testing.assert_allclose(command(h, 1e-300), command(h, 0.0), atol=1e-8)
        np.testing.assert_allclose(command(1.0 - 1e-13, h), command(1.0, h), atol=1e-8)
        np.testing.assert_allclose(command(h, 1.0 - 1e-13), command(h, 1.0), atol=1e-8)


def test_activation_during_a_swap_stays_exact_at_both_of_its_limits():
    old, new = (("s",), ("a",), ("c",)), (("s",), ("c",), ("a",))
    tasks = _with_state_task(5)
    controller = HQPController(nq=NQ, level="velocity", transition="hqp")
    for beta in (0.0, 0.4, 0.9):

        def command(h, beta=beta):
            return step(controller, tasks, old, new, beta, {"s": h}).command

        np.testing.assert_allclose(command(1e-300), command(0.0), atol=1e-8)
        np.testing.assert_allclose(command(1.0 - 1e-13), command(1.0), atol=1e-8)
    for h in (0.3, 1.0):  # β endpoints with the activation applied in both stacks
        start = step(controller, tasks, old, new, 0.0, {"s": h}).command
        np.testing.assert_allclose(start, plain(tasks, old, activation={"s": h}), atol=1e-8)


def test_a_partial_task_that_the_event_moves_is_reported_unsupported():
    old, new = (("s",), ("a",), ("c",)), (("a",), ("s",), ("c",))
    result = step(
        HQPController(nq=NQ, level="velocity", transition="hqp"),
        _with_state_task(6),
        old,
        new,
        0.5,
        {"s": 0.5},
    )
    assert not result.found and "unsupported" in result.status and "'s'" in result.status
