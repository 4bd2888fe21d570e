"""The middle (0 < β < 1) of every kind of HQP transition against independent references.

Each reference below writes Kim 2019's construction out by hand for one event and solves
it with :mod:`cascade_reference` (numpy null-space recursion for equality stacks, one scipy
problem per level with inequalities); no project code enters a reference. Notation: a block
``(task, sigma, offset)`` has the bounds ``sigma · [l, u] + A · offset`` on the finite
entries (Kim eq. (11): β (x_d − J q̇) + (1 − β) J q*), and the project's single progress β
stands for the paper's β (insertion), 1 − β (removal) and (β1, β2) = (1 − β, β)
(replacement eq. (13)–(15), swap eq. (17)). References ``u12`` / ``u21`` are the paper's
q*_{12i} / q*_{21i}: the old order with the leaving task scaled by 1 − β and the new order
with the arriving task scaled by β. The damping ε ‖u − t‖² of the last level (the project's
regularisation, README) targets t = (1 − β) u12 + β u21 where the last level of a stack
is pinned at an endpoint (transitions.py, E2 (b)), else 0.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from cascade_reference import nullspace_cascade, scipy_cascade

from analyzer.controllers.base import StepInput, TaskRows
from analyzer.controllers.hqp import HQPController
from analyzer.controllers.hqp.plan import Coef

NQ = 4
BETAS = (0.2, 0.5, 0.8)
EPS_EQUALITY = 1e-6  # the controller's default damping
EPS_SCIPY = 1e-3  # as test_hqp_solvers: a curvature SLSQP resolves well

Block = tuple[str, float, np.ndarray | None]
Solve = Callable[[list[list[Block]], np.ndarray | None], np.ndarray]


def equality_tasks(seed: int) -> dict[str, TaskRows]:
    """a (3 rows), c (2), e (2) equality tasks in 4 DoF: a conflicts with c and with e."""
    rng = np.random.default_rng(200 + seed)
    out = {}
    for name, m in (("a", 3), ("c", 2), ("e", 2)):
        b = rng.standard_normal(m)
        out[name] = TaskRows(name, rng.standard_normal((m, NQ)), b, b.copy(), True)
    return out


def mixed_tasks(seed: int) -> dict[str, TaskRows]:
    """Equality a (3 rows) and c (2), narrow bilateral inequalities b (2) and d (3), and a
    one-sided o (1 row, bound above its free value) in 4 DoF."""
    rng = np.random.default_rng(300 + seed)
    tasks = equality_tasks(seed)
    for name, m, half in (("b", 2, 0.05), ("d", 3, 0.2)):
        centre = rng.standard_normal(m)
        A = rng.standard_normal((m, NQ))
        tasks[name] = TaskRows(name, A, centre - half, centre + half, False)
    tasks["o"] = TaskRows("o", rng.standard_normal((1, NQ)), 4.0 + rng.random(1), [np.inf], False)
    return {k: tasks[k] for k in ("a", "b", "c", "d", "o")}


def rows(task: TaskRows, sigma: float, offset: np.ndarray | None) -> tuple:
    """(A, lower, upper) of a block: sigma · bounds + A · offset on the finite entries."""
    A = np.asarray(task.A, float)
    shift = np.zeros(A.shape[0]) if offset is None else A @ offset
    lo, up = np.asarray(task.lower, float), np.asarray(task.upper, float)
    lo = np.where(np.isfinite(lo), sigma * lo + shift, lo)
    up = np.where(np.isfinite(up), sigma * up + shift, up)
    return A, lo, up


def equality_solver(tasks: dict[str, TaskRows]) -> Solve:
    def solve(levels: list[list[Block]], target: np.ndarray | None = None) -> np.ndarray:
        blocks = [[rows(tasks[t], s, off)[:2] for t, s, off in level] for level in levels]
        return nullspace_cascade(blocks, NQ, EPS_EQUALITY, target)

    return solve


def scipy_solver(tasks: dict[str, TaskRows]) -> Solve:
    def solve(levels: list[list[Block]], target: np.ndarray | None = None) -> np.ndarray:
        blocks = [[rows(tasks[t], s, off) for t, s, off in level] for level in levels]
        return scipy_cascade(blocks, NQ, EPS_SCIPY, target)

    return solve


def full(*names: str) -> list[list[Block]]:
    """One full level per task."""
    return [[(t, 1.0, None)] for t in names]


# --------------------------------------------------------------------------- the constructions


def insertion(top: str, below: tuple[str, ...]) -> Callable[[Solve, float], np.ndarray]:
    """Kim eq. (11): ``top`` inserted above ``below``, offset by the old stack's solution."""

    def construct(solve: Solve, beta: float) -> np.ndarray:
        u_old = solve(full(*below))
        return solve([[(top, beta, (1 - beta) * u_old)], *full(*below)])

    return construct


def insertion_between(
    above: tuple[str, ...], task: str, below: tuple[str, ...]
) -> Callable[[Solve, float], np.ndarray]:
    """Kim eq. (11) below the top: ``task`` inserted between ``above`` and ``below``."""

    def construct(solve: Solve, beta: float) -> np.ndarray:
        u_old = solve(full(*above, *below))
        return solve([*full(*above), [(task, beta, (1 - beta) * u_old)], *full(*below)])

    return construct


def removal(
    above: tuple[str, ...], task: str, below: tuple[str, ...]
) -> Callable[[Solve, float], np.ndarray]:
    """Kim eq. (11) with β decreasing: ``task`` removed, offset by the new stack's solution."""

    def construct(solve: Solve, beta: float) -> np.ndarray:
        u_new = solve(full(*above, *below))
        return solve([*full(*above), [(task, 1 - beta, beta * u_new)], *full(*below)])

    return construct


def replacement(
    above: tuple[str, ...], old: str, new: str, below: tuple[str, ...]
) -> Callable[[Solve, float], np.ndarray]:
    """Kim eq. (13)–(15): ``old`` (β1 = 1 − β) above ``new`` (β2 = β), each offset by the
    other stack's β-scaled solution; both references keep the level below."""

    def construct(solve: Solve, beta: float) -> np.ndarray:
        u_1 = solve([*full(*above), [(old, 1 - beta, None)], *full(*below)])  # eq. (14)
        u_2 = solve([*full(*above), [(new, beta, None)], *full(*below)])  # eq. (15)
        return solve(
            [
                *full(*above),
                [(old, 1 - beta, beta * u_2)],
                [(new, beta, (1 - beta) * u_1)],
                *full(*below),
            ]
        )

    return construct


def swap(first: str, second: str, below: tuple[str, ...] = ()) -> Callable:
    """Kim eq. (17): old order ``first`` ≺ ``second`` kept in C, targets blended towards the
    other order's β-scaled reference; ``below`` levels unchanged."""

    def construct(solve: Solve, beta: float) -> np.ndarray:
        u12 = solve([[(first, 1 - beta, None)], *full(second, *below)])
        u21 = solve([[(second, beta, None)], *full(first, *below)])
        levels = [
            [(first, 1 - beta, beta * u21)],
            [(second, beta, (1 - beta) * u12)],
            *full(*below),
        ]
        return solve(levels, None if below else (1 - beta) * u12 + beta * u21)

    return construct


def new_order_swap(first: str, second: str, below: tuple[str, ...]) -> Callable:
    """The ``swap = "new_order"`` construction: eq. (17)'s blocks in the new level order."""

    def construct(solve: Solve, beta: float) -> np.ndarray:
        u12 = solve([[(first, 1 - beta, None)], *full(second, *below)])
        u21 = solve([[(second, beta, None)], *full(first, *below)])
        levels = [
            [(second, beta, (1 - beta) * u12)],
            [(first, 1 - beta, beta * u21)],
            *full(*below),
        ]
        return solve(levels)

    return construct


def swap_first_and_last(a: str, middle: str, c: str) -> Callable:
    """a ≺ middle ≺ c into c ≺ middle ≺ a (Kim Fig. 10's T1 ≺ T3 ≺ T2 -> T2 ≺ T3 ≺ T1), old
    order kept: a and middle sink (leave), c rises (arrives)."""

    def construct(solve: Solve, beta: float) -> np.ndarray:
        u_old = solve([[(a, 1 - beta, None)], [(middle, 1 - beta, None)], *full(c)])
        u_new = solve([[(c, beta, None)], *full(middle, a)])
        levels = [
            [(a, 1 - beta, beta * u_new)],
            [(middle, 1 - beta, beta * u_new)],
            [(c, beta, (1 - beta) * u_old)],
        ]
        return solve(levels, (1 - beta) * u_old + beta * u_new)

    return construct


def cyclic(a: str, b: str, c: str) -> Callable:
    """a ≺ b ≺ c into b ≺ c ≺ a, old order kept: a sinks (leaves), b and c rise (arrive)."""

    def construct(solve: Solve, beta: float) -> np.ndarray:
        u_old = solve([[(a, 1 - beta, None)], *full(b, c)])
        u_new = solve([[(b, beta, None)], [(c, beta, None)], *full(a)])
        levels = [
            [(a, 1 - beta, beta * u_new)],
            [(b, beta, (1 - beta) * u_old)],
            [(c, beta, (1 - beta) * u_old)],
        ]
        return solve(levels, (1 - beta) * u_old + beta * u_new)

    return construct


EQUALITY_EVENTS = {  # name: (old stack, new stack, construction)
    "insertion_top": ((("c",), ("e",)), (("a",), ("c",), ("e",)), insertion("a", ("c", "e"))),
    "insertion_middle": (
        (("a",), ("e",)),
        (("a",), ("c",), ("e",)),
        insertion_between(("a",), "c", ("e",)),
    ),
    "removal_top": ((("a",), ("c",), ("e",)), (("c",), ("e",)), removal((), "a", ("c", "e"))),
    "replacement": ((("a",), ("e",)), (("c",), ("e",)), replacement((), "a", "c", ("e",))),
    "swap_two_tasks": ((("a",), ("c",)), (("c",), ("a",)), swap("a", "c")),
    "swap_above_a_level": (
        (("a",), ("c",), ("e",)),
        (("c",), ("a",), ("e",)),
        swap("a", "c", ("e",)),
    ),
    "swap_first_and_last": (
        (("a",), ("e",), ("c",)),
        (("c",), ("e",), ("a",)),
        swap_first_and_last("a", "e", "c"),
    ),
    "cyclic": ((("a",), ("c",), ("e",)), (("c",), ("e",), ("a",)), cyclic("a", "c", "e")),
}

MIXED_EVENTS = {
    "insertion_inequality": (
        (("a",), ("c",)),
        (("b",), ("a",), ("c",)),
        insertion("b", ("a", "c")),
    ),
    "insertion_one_sided": ((("a",), ("c",)), (("o",), ("a",), ("c",)), insertion("o", ("a", "c"))),
    "removal_inequality": (
        (("a",), ("b",), ("c",)),
        (("a",), ("c",)),
        removal(("a",), "b", ("c",)),
    ),
    "replacement_inequalities": (
        (("a",), ("b",), ("c",)),
        (("a",), ("d",), ("c",)),
        replacement(("a",), "b", "d", ("c",)),
    ),
    "swap_equality_inequality": (
        (("a",), ("b",), ("c",)),
        (("b",), ("a",), ("c",)),
        swap("a", "b", ("c",)),
    ),
    "swap_two_tasks_inequality": ((("a",), ("b",)), (("b",), ("a",)), swap("a", "b")),
}


# --------------------------------------------------------------------------- checks


def project_command(tasks, old, new, beta, **options) -> np.ndarray:
    controller = HQPController(nq=NQ, level="velocity", transition="hqp", **options)
    inp = StepInput(0.0, np.zeros(NQ), np.zeros(NQ), tasks, old, new, beta)
    result = controller.step(inp)
    assert result.found, result.status
    return result.command


def assert_matches(event, events, tasks, solver, atol, **options) -> None:
    """The controller's command equals the hand-written construction at every β of BETAS."""
    old, new, construct = events[event]
    solve = solver(tasks)
    for beta in BETAS:
        expected = construct(solve, beta)
        got = project_command(tasks, old, new, beta, **options)
        np.testing.assert_allclose(got, expected, atol=atol, err_msg=f"{event} at beta={beta}")


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("event", sorted(EQUALITY_EVENTS))
def test_equality_transitions_match_a_nullspace_recursion_in_the_middle(event, seed):
    tasks = equality_tasks(seed)
    old, new, construct = EQUALITY_EVENTS[event]
    solve = equality_solver(tasks)
    u_old, u_new = solve(full(*(t for (t,) in old))), solve(full(*(t for (t,) in new)))
    assert np.abs(u_old - u_new).max() > 1e-2  # the tasks conflict: the middle matters
    middle = construct(solve, 0.5)
    # eq. (11) on equality stacks is the straight line between the stacks (targets affine in
    # β, the cascade linear in its targets); every other event bends away from it
    straight = np.abs(middle - 0.5 * (u_old + u_new)).max()
    assert (straight < 1e-9) if event.startswith(("insertion", "removal")) else straight > 1e-3
    assert_matches(event, EQUALITY_EVENTS, tasks, equality_solver, 1e-7)


@pytest.mark.parametrize("event", sorted(MIXED_EVENTS))
def test_transitions_with_inequalities_match_a_scipy_cascade_in_the_middle(event):
    tasks = mixed_tasks(0)
    assert_matches(event, MIXED_EVENTS, tasks, scipy_solver, 1e-6, regularization=EPS_SCIPY)


def test_the_new_order_option_matches_its_own_construction_and_misses_eq_17():
    tasks = equality_tasks(0)
    old, new, _ = EQUALITY_EVENTS["swap_above_a_level"]
    events = {"swap": (old, new, new_order_swap("a", "c", ("e",)))}
    assert_matches("swap", events, tasks, equality_solver, 1e-7, swap="new_order")
    solve = equality_solver(tasks)
    for event in ("swap_above_a_level", "swap_two_tasks"):
        old, new, paper = EQUALITY_EVENTS[event]
        misses = [
            np.abs(project_command(tasks, old, new, b, swap="new_order") - paper(solve, b)).max()
            for b in BETAS
        ]
        assert max(misses) > 1e-3, (event, misses)  # 1e4 times the matching tolerance


def _squared_blend(self: Coef, weights):
    """Coef.value with every weight factor w entering as w² (1 − w unchanged): wrong blend."""
    out = self.const
    for name, complemented in self.factors:
        w = weights[name]
        out = out * ((1.0 - w) if complemented else w * w)
    return out


@pytest.mark.parametrize("event", sorted(EQUALITY_EVENTS))
def test_a_squared_blend_weight_fails_the_equality_reference(event, monkeypatch):
    tasks = equality_tasks(0)
    assert_matches(event, EQUALITY_EVENTS, tasks, equality_solver, 1e-7)  # unmutated: passes
    monkeypatch.setattr(Coef, "value", _squared_blend)
    with pytest.raises(AssertionError, match="Not equal to tolerance"):
        assert_matches(event, EQUALITY_EVENTS, tasks, equality_solver, 1e-7)


def test_a_squared_blend_weight_fails_the_scipy_reference(monkeypatch):
    tasks = mixed_tasks(0)
    monkeypatch.setattr(Coef, "value", _squared_blend)
    with pytest.raises(AssertionError, match="Not equal to tolerance"):
        assert_matches(
            "swap_equality_inequality",
            MIXED_EVENTS,
            tasks,
            scipy_solver,
            1e-6,
            regularization=EPS_SCIPY,
        )
