"""The continuous inverse of Mansard–Khatib 2008 (Lee 2012 Appendix I)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from analyzer.controllers.base import StepInput, StepResult
from analyzer.controllers.pinv import (
    CascadeLevel,
    LevelInverse,
    PinvController,
    PinvOptions,
    cascade,
    failed_result,
    new_level_positions,
    pinv_pair,
    reorder_reason,
    step_result,
    subset_weights,
)
from analyzer.stack import Stack


def continuous_inverse(
    A: np.ndarray,
    sizes: Sequence[int],
    h: Sequence[float],
    options: PinvOptions,
    scale: float | None = None,
) -> LevelInverse:
    """``A^{⊕H} = sum_P (prod_{i in P} h_i prod_{i not in P} (1 - h_i)) A_P^+``.

    Lee 2012 eq. (I.6)–(I.7) / Mansard–Khatib 2008: ``A_P^+`` is the pseudo-inverse of the
    rows of the tasks in P, placed in the columns of those tasks (zeros elsewhere). Only the
    ``2^p`` subsets with a non-zero weight are formed (p = number of tasks with
    ``0 < h < 1``, :func:`~analyzer.controllers.pinv.subset_weights`), so h = 0 gives
    exactly the inverse without the task and h = 1 for every task exactly ``A^+``.

    Args:
        A: (sum sizes, n) stacked rows of the tasks.
        sizes: number of rows of each task, in order.
        h: activation of each task in [0, 1].
        options: damping (every ``A_P^+`` is damped in ``damped``) and cutoff.
        scale: cutoff reference shared by every subset (None: each subset's own largest
            singular value).

    Returns:
        The damped and exact continuous inverses (n, sum sizes) and the SVD count.
    """
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    rows_of = [np.arange(offsets[i], offsets[i + 1]) for i in range(len(sizes))]
    damped = np.zeros((A.shape[1], A.shape[0]))
    exact = np.zeros_like(damped)
    solves = 0
    for subset, weight in subset_weights(dict(enumerate(h))):
        if not subset:
            continue
        rows = np.concatenate([rows_of[i] for i in sorted(subset)])
        d, e = pinv_pair(A[rows], options.damping, options.rcond, scale)
        damped[:, rows] += weight * d
        exact[:, rows] += weight * e
        solves += 1
    return LevelInverse(damped, exact, solves)


def continuous_level_inverse(
    A: np.ndarray, level: CascadeLevel, options: PinvOptions, scale: float
) -> LevelInverse:
    """:func:`continuous_inverse` as the ``level_inverse`` of the cascade."""
    return continuous_inverse(A, level.sizes, level.h, options, scale)


class ContinuousInverseController(PinvController):
    """Prioritized IK with the continuous inverse ``(J_k N_{k-1})^{⊕H_k}`` at every level.

    One level: ``dq = J^{⊕H} x`` (Lee 2012 eq. (I.7)), equal to the IDV of equal-priority
    tasks (Appendix I).

    Several levels — **our decision** (Lee 2012 only says the continuous inverse is
    "limited" for hierarchies): the recursion of :func:`~analyzer.controllers.pinv.cascade`
    with each level's pseudo-inverse replaced by its continuous inverse, in the correction
    and in the projector::

        dq_k = dq_{k-1} + (J_k N_{k-1})^{⊕H_k} (x_k - J_k dq_{k-1})
        N_k  = N_{k-1} - (J_k N_{k-1})^{⊕H_k} (J_k N_{k-1})

    With ``h_i = 0`` task i vanishes from both (its columns of the inverse are 0), so the
    command is exactly the solution without it; with every h = 1 it is the classical
    cascade. It is continuous in the activations as long as every projected level keeps
    its rank during the transition. **Limitation** (kept on purpose, it is the behaviour
    this method has): while an upper task is partially active, ``N_{k-1}`` is not a
    projector and has full rank; a lower level that lacks DoF once the upper task is fully
    active then has a smallest singular value proportional to ``1 - h``, and the
    correction grows like ``1 / (1 - h)`` as ``h -> 1`` before dropping back at h = 1
    (tested in ``tests/test_continuous_inverse.py``). IDV has no such singularity: with
    damping 0 it is the blend of fixed-pattern cascades (see
    :func:`analyzer.controllers.idv.idv_solve`). The two coincide for one level.

    Transitions ``continuous_inverse`` and ``idv`` (same behaviour): schedule events run the
    union stack with ``h = schedule × state``; swaps/reorders are not supported.

    Options: ``damping`` λ (damped subset inverses in the correction, undamped ones in the
    projector) and ``rcond`` (relative to the level's unprojected rows).

    StepResult: ``qp_count`` = number of cascades (1, or 0 for an empty stack);
    ``extras["pinv_solves"]`` = SVD-based pseudo-inverses, ``sum_k 2^{p_k}`` for ``p_k``
    partially active tasks in level k; ``level_commands`` = the cascade truncated after the
    union level holding each level of ``inp.new``.
    """

    name: ClassVar[str] = "continuous_inverse"
    transitions: ClassVar[frozenset[str]] = frozenset({"continuous_inverse", "idv"})

    @classmethod
    def unsupported_event(cls, old: Stack, new: Stack, transition: str) -> str | None:
        """The reason for a swap/reorder of kept tasks; None for insertions/removals."""
        return reorder_reason(old, new)

    def step(self, inp: StepInput) -> StepResult:
        """One command: the continuous-inverse cascade over the event's stack."""
        stack, problem = self.event_problem(inp)
        included = [n for n, value in problem.h.items() if value > 0.0]
        try:
            res = cascade(problem.levels(included), self.nq, self.options, continuous_level_inverse)
        except np.linalg.LinAlgError as exc:
            return failed_result(self.nq, exc)
        positions = new_level_positions(inp.new, stack)
        return step_result(
            res.command,
            [res.level_commands[i] for i in positions],
            qp_count=1 if included else 0,
            extras={"pinv_solves": res.solves},
        )
