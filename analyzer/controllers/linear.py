"""Linear blending of whole prioritized solutions (the baseline of Kim 2019 ref. [7])."""

from __future__ import annotations

from collections.abc import Iterable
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
    stack_problem,
    step_result,
    subset_weights,
)
from analyzer.stack import Stack, stack_tasks


@dataclass
class _Cascades:
    """Memo of the cascades of one step, keyed by (stack label, included tasks)."""

    problems: dict[str, StackProblem]
    nq: int
    options: PinvOptions
    done: dict[tuple[str, frozenset[str]], CascadeResult]

    def solve(self, label: str, included: Iterable[str]) -> CascadeResult:
        key = (label, frozenset(included))
        if key not in self.done:
            levels = self.problems[label].levels(key[1])
            self.done[key] = cascade(levels, self.nq, self.options)
        return self.done[key]


class LinearBlendController(PinvController):
    """``dq = (1 - beta) dq_old + beta dq_new`` with null-space solutions of both stacks.

    ``dq_old`` / ``dq_new`` are the classical prioritized solutions (see
    :class:`~analyzer.controllers.null_space.NullSpaceController`) of ``inp.old`` and
    ``inp.new``; since whole solutions are blended, every change of stack (insertion,
    removal, swap, reorder, several at once) is supported.

    State-driven activations: a task of a stack with activation ``0 < h < 1`` is blended
    between the stack without and with it, ``dq(S) = h dq(S) + (1 - h) dq(S \\ {task})``,
    recursively over all partially active tasks, i.e. the multilinear blend
    ``sum_{P ⊆ partial} prod_{i in P} h_i prod_{i not in P} (1 - h_i) dq(full ∪ P)``; tasks
    with ``h = 0`` are left out and tasks with ``h = 1`` kept (their other terms have weight
    exactly 0). **Cost**: ``2^p`` cascades per stack for ``p`` partially active tasks (each a
    prioritized pseudo-inverse cascade, memoised so a restricted stack is solved once), so
    at most ``2 · 2^p`` per step during a schedule event and ``2^p`` outside. With damping 0
    this blend equals IDV's command for the same activations (see the identity in
    :func:`analyzer.controllers.idv.idv_solve`); the two controllers differ when several
    tasks are inserted/removed by one event (IDV blends each task, this one the stacks).

    ``level_commands[k]`` (for level k of ``inp.new``) blends the two controllers truncated
    to the tasks of the new levels ``<= k``: the new cascade's own cumulative solution after
    level k, and the old stack restricted to those tasks (our decision; removed tasks belong
    to no new level and are not part of any truncation). The extra old-stack cascades are
    only solved while the old stack has a non-zero weight and are counted in
    ``extras["level_command_cascades"]``, not in ``qp_count``.

    StepResult: ``qp_count`` = number of distinct cascades solved for the command;
    ``extras["pinv_solves"]`` = SVD-based pseudo-inverses for the command.
    """

    name: ClassVar[str] = "linear"
    transitions: ClassVar[frozenset[str]] = frozenset({"linear"})

    def step(self, inp: StepInput) -> StepResult:
        """One command: the blend of the old- and new-stack solutions."""
        beta = min(max(float(inp.beta), 0.0), 1.0) if inp.old != inp.new else 1.0
        stacks = {"old": inp.old, "new": inp.new}
        weights = {"old": 1.0 - beta, "new": beta}
        problems = {
            label: stack_problem(inp, stack, self._state(inp, stack), self.nq, self.name)
            for label, stack in stacks.items()
        }
        memo = _Cascades(problems, self.nq, self.options, {})
        try:
            command, from_new = self._blend(memo, weights, inp.new)
            n_command = len(memo.done)
            solves = sum(r.solves for r in memo.done.values())
            level_commands = self._level_commands(memo, weights, inp.new, from_new)
        except np.linalg.LinAlgError as exc:
            return failed_result(self.nq, exc)
        return step_result(
            command,
            level_commands,
            qp_count=n_command,
            extras={
                "pinv_solves": solves,
                "level_command_cascades": len(memo.done) - n_command,
            },
        )

    @staticmethod
    def _state(inp: StepInput, stack: Stack) -> dict[str, float]:
        return {n: min(max(inp.activation_of(n), 0.0), 1.0) for n in stack_tasks(stack)}

    def _blend(
        self, memo: _Cascades, weights: dict[str, float], new: Stack
    ) -> tuple[np.ndarray, list[np.ndarray]]:
        """The blended command and the new-stack part of the level commands."""
        command = np.zeros(self.nq)
        new_levels = [np.zeros(self.nq) for _ in new]
        for label, weight in weights.items():
            if weight == 0.0:
                continue
            for included, w in subset_weights(memo.problems[label].h):
                res = memo.solve(label, included)
                command = command + weight * w * res.command
                if label == "new":
                    new_levels = [
                        a + weight * w * b
                        for a, b in zip(new_levels, res.level_commands, strict=True)
                    ]
        return command, new_levels

    def _level_commands(
        self, memo: _Cascades, weights: dict[str, float], new: Stack, from_new: list[np.ndarray]
    ) -> list[np.ndarray]:
        """Add the old stack truncated to the tasks of the new levels <= k."""
        if weights["old"] == 0.0:
            return from_new
        out = []
        upto: set[str] = set()
        for k, level in enumerate(new):
            upto |= set(level)
            part = from_new[k]
            for included, w in subset_weights(memo.problems["old"].h):
                part = part + weights["old"] * w * memo.solve("old", included & upto).command
            out.append(part)
        return out
