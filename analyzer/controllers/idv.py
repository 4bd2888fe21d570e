"""Intermediate desired values for continuous task transitions (Lee 2012 Sec. III–IV)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from analyzer.controllers.base import StepInput, StepResult
from analyzer.controllers.pinv import (
    CascadeResult,
    PinvController,
    PinvOptions,
    StackProblem,
    cascade,
    failed_result,
    new_level_positions,
    reorder_reason,
    step_result,
)
from analyzer.stack import Stack, stack_tasks


@dataclass(frozen=True)
class IDVSolution:
    """Result of :func:`idv_solve`.

    Attributes:
        final: the cascade of the whole stack on the intermediate desired values (its
            ``level_commands`` are per level of the stack it was given).
        cascades: number of prioritized cascades solved (sub-problems with rows).
        solves: number of SVD-based pseudo-inverses over all cascades.
    """

    final: CascadeResult
    cascades: int
    solves: int


def idv_solve(problem: StackProblem, nq: int, options: PinvOptions) -> IDVSolution:
    """The IDV command of a stack with activations, generalised to n levels.

    Definition (Lee 2012 eq. (7)–(12) for one level, eq. (17)–(26) with priorities). For a
    set R of tasks, ``Q(R)`` is the prioritized cascade (eq. (23)–(25)) over the stack
    restricted to R, driven by the intermediate desired values::

        x_i^i = h_i x_i + (1 - h_i) J_i Q(R \\ {i})        # eq. (10), (12), (22), (26)
        Q(∅)  = 0

    and the command is ``Q(all tasks)``. **Decision** for several tasks in one level with
    priorities: ``Q(R \\ {i})`` ("the solution of the tasks except i, with their
    activations and given priorities", eq. (26)) is the IDV solution of the *whole* stack
    without task i, its level-mates included; a level is then stacked as usual (eq. (4)).
    With one level this is eq. (12); with one task per level it is eq. (26).

    Shortcuts (both exact):

    * ``h_i = 1``: ``x_i^i = x_i``, so ``Q(R \\ {i})`` is never needed and task i is never
      removed from a sub-problem.
    * ``h_i = 0``, only when ``damping == 0``: task i is dropped, ``Q(R) = Q(R \\ {i})``.
      *Proof.* By induction on |R|, every other task's intermediate value in R equals its
      value in R \\ {i} (their sub-problems contain i with h_i = 0 and are smaller). Let
      ``q0 = Q(R \\ {i})``; task i's target is ``J_i q0``. The undamped cascade returns the
      minimum-norm lexicographic least-squares solution. q0 is lexicographically optimal
      for R \\ {i} and makes task i's residual exactly 0, so at every level the optimal
      value over R equals the one over R \\ {i} and the optimal sets of R are those of
      R \\ {i} intersected with ``{q : J_i q = J_i q0}``. q0, the minimum-norm element of
      the larger final set, lies in the smaller one, hence it is also its minimum-norm
      element: ``Q(R) = q0``. (With λ > 0 the damped cascade is not lexicographic and the
      identity fails, so h = 0 tasks are then kept and recursed like partial ones.) The
      identity holds up to the singular-value cutoff ``rcond``.

    **Identity** (found while testing; it makes Lee's Appendix I equivalence hold with
    priorities too): with damping 0, ``Q`` is affine in each ``h_i`` separately (``x_i^i``
    is affine in h_i, ``Q(R \\ {i})`` does not depend on h_i, and the cascade is linear in
    the targets; induction on |R|), and at the vertices h ∈ {0, 1}^n it is the classical
    cascade of the tasks with h = 1 (the two shortcuts above). A multi-affine function is
    the multilinear interpolation of its vertex values, so
    ``Q = sum_P prod_{i in P} h_i prod_{i not in P} (1 - h_i) dq_prio(P)``: the blend of
    the classical solutions over activation patterns (eq. (I.7) with J_P^+ replaced by the
    prioritized inverse). Consequently, with a single partially active task, IDV is exactly
    the linear blend of the solutions without and with it (a lone insertion/removal gives
    the same command as the ``linear`` controller). ``tests/test_idv.py`` checks the identity
    against a brute-force blend; the implementation keeps the paper's intermediate values.

    **Cost.** The sub-problems are ``F ∪ A`` for ``A ⊆ P`` (F: tasks with h = 1, P: the
    partially active ones — plus the h = 0 ones when λ > 0), memoised by ``A``; so
    ``2^p`` cascades for ``p = |P|`` (``2^p - 1`` if F is empty: Q(∅) costs nothing), each of
    at most L pseudo-inverses (L levels), i.e. ``O(2^p L)`` SVDs instead of the ``O(p!)``
    of the paper's unmemoised enumeration (Kim 2019 Sec. I-A).

    Args:
        problem: the stack, Jacobians, desired velocities and activations.
        nq: number of joints.
        options: damping and cutoff.

    Returns:
        The final cascade (command and per-level cumulative commands) and the counters.
    """
    names = stack_tasks(problem.stack)
    h = problem.h
    full = frozenset(n for n in names if h[n] >= 1.0)
    dropped = frozenset(n for n in names if h[n] <= 0.0 and options.damping == 0.0)
    partial = frozenset(names) - full - dropped
    memo: dict[frozenset[str], CascadeResult] = {}

    def solve(active: frozenset[str]) -> CascadeResult:
        if active not in memo:
            targets = {n: problem.xdot[n] for n in full}
            for n in active:
                others = solve(active - {n}).command
                targets[n] = h[n] * problem.xdot[n] + (1.0 - h[n]) * (problem.J[n] @ others)
            memo[active] = cascade(problem.levels(full | active, targets), nq, options)
        return memo[active]

    final = solve(partial)
    cascades = sum(1 for key in memo if full or key)
    return IDVSolution(final, cascades, sum(r.solves for r in memo.values()))


class IDVController(PinvController):
    """Lee 2012 intermediate desired value (IDV) controller, n levels, several tasks a level.

    Each step runs the stack of the event (``inp.new`` outside events, the union stack of
    :func:`~analyzer.controllers.pinv.union_stack` during an insertion/removal) with the
    activations ``h_i = schedule × state`` (:func:`~analyzer.controllers.pinv.activations`)
    through :func:`idv_solve`. h = 0 gives exactly the solution without the task and h = 1
    exactly the classical prioritized solution (with damping 0), so the command is
    continuous in the activations (Lee 2012 Appendix II).

    Swaps and reorders of tasks present in both stacks are not supported
    (:meth:`unsupported_event`).

    Options: ``damping`` λ (default 0) and ``rcond``. With λ > 0 the h = 0 shortcut is not
    exact and is not used, so inactive tasks then cost sub-problems too.

    StepResult: ``qp_count`` = number of prioritized pseudo-inverse cascades solved
    (sub-problems); ``extras["pinv_solves"]`` = SVD-based pseudo-inverses over all of them;
    ``level_commands`` = the final cascade truncated after the union level holding each
    level of ``inp.new``.
    """

    name: ClassVar[str] = "idv"
    transitions: ClassVar[frozenset[str]] = frozenset({"idv"})

    @classmethod
    def unsupported_event(cls, old: Stack, new: Stack, transition: str) -> str | None:
        """The reason for a swap/reorder of kept tasks; None for insertions/removals."""
        return reorder_reason(old, new)

    def step(self, inp: StepInput) -> StepResult:
        """One command from the intermediate desired values of the event's stack."""
        stack, problem = self.event_problem(inp)
        try:
            sol = idv_solve(problem, self.nq, self.options)
        except np.linalg.LinAlgError as exc:
            return failed_result(self.nq, exc)
        positions = new_level_positions(inp.new, stack)
        return step_result(
            sol.final.command,
            [sol.final.level_commands[i] for i in positions],
            qp_count=sol.cascades,
            extras={"pinv_solves": sol.solves},
        )
