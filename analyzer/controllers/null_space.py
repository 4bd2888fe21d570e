"""Classical prioritized inverse kinematics with abrupt task switching (Lee 2012 eq. (33))."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from analyzer.controllers.base import StepInput, StepResult
from analyzer.controllers.pinv import (
    PinvController,
    cascade,
    failed_result,
    stack_problem,
    step_result,
)
from analyzer.stack import stack_tasks


class NullSpaceController(PinvController):
    """Siciliano–Slotine recursion over the new stack (Lee 2012 eq. (14)–(16), (23)–(25)).

    ``dq_k = dq_{k-1} + (J_k N_{k-1})^+ (x_k - J_k dq_{k-1})``,
    ``N_k = N_{k-1} - (J_k N_{k-1})^+ (J_k N_{k-1})`` over the levels of ``inp.new``
    (several tasks of a level are stacked), with the damped pseudo-inverse of
    :func:`analyzer.controllers.pinv.cascade`.

    Transition ``abrupt``: a task is in the stack iff its activation is > 0. For schedule
    events that means the new stack from the event time on (``inp.old`` and ``beta`` are
    ignored); for state-driven activations (joint-limit buffer, distance, ...) a task is
    included *fully* as soon as its activation is > 0 — Lee's abrupt insertion at the
    activation border (eq. (33)), which makes the command jump and the robot chatter.

    Because the new stack is simply used from the event on, every change of stack
    (insertion, removal, swap, reorder) is supported.

    Options (``[controller_options]``): ``damping`` λ (default 0: exact pseudo-inverse) and
    ``rcond`` (default :data:`analyzer.controllers.pinv.RCOND`).

    StepResult: ``qp_count`` = number of pseudo-inverse cascades solved (1, or 0 for an
    empty stack); ``extras["pinv_solves"]`` = number of SVD-based pseudo-inverses.
    """

    name: ClassVar[str] = "null_space"
    transitions: ClassVar[frozenset[str]] = frozenset({"abrupt"})

    def step(self, inp: StepInput) -> StepResult:
        """One command: the cascade over the tasks of ``inp.new`` with activation > 0."""
        h = {name: inp.activation_of(name) for name in stack_tasks(inp.new)}
        problem = stack_problem(inp, inp.new, h, self.nq, self.name)
        included = [name for name, value in h.items() if value > 0.0]
        try:
            res = cascade(problem.levels(included), self.nq, self.options)
        except np.linalg.LinAlgError as exc:
            return failed_result(self.nq, exc)
        return step_result(
            res.command,
            res.level_commands,
            qp_count=1 if included else 0,
            extras={"pinv_solves": res.solves, "active_tasks": tuple(included)},
        )
