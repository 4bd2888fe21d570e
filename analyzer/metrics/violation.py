"""Violated levels: steps where a level of the stack could not meet its own bounds.

A failed step and a violated level are different things. A *failed* step is one where the
controller found no command (a solver failure; :mod:`.failures`). A level is *violated*
when the command was found but leaves one of the level's fully active tasks outside its
bounds: the level minimised its slack (Kim 2019 eq. (4), (8)) and the least slack is not
zero, because a higher level takes the freedom it needs or because the bounds cannot be
reached at all. For an equality task below a conflicting one this is what a priority means;
for an inequality task at the top it says its bounds asked for the impossible (for
example a joint limit whose braking the acceleration bound cannot give).

Only fully active tasks count (activation 1): a task whose activation is partial is meant
to be partly enforced, so its residual to its own bounds is not a violation.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

TOLERANCE = 1e-6
"""Residual (task units: m, rad, m/s, ...) above which a fully active task violates its
bounds; well above the solvers' tolerances (1e-9 to 1e-8), well below a meaningful error."""


def violating(
    levels: np.ndarray, activations: np.ndarray, residuals: np.ndarray, tol: float = TOLERANCE
) -> np.ndarray:
    """(K, T) True where a task in the stack, fully active, has a residual above ``tol``."""
    active = (np.asarray(levels) >= 0) & (np.asarray(activations) >= 1.0)
    return active & (np.asarray(residuals) > tol)


def violated_levels(
    levels: np.ndarray, activations: np.ndarray, residuals: np.ndarray, tol: float = TOLERANCE
) -> np.ndarray:
    """How many levels are violated at each step.

    Args:
        levels: (K, T) level of each task (-1: not in the stack), as in the record.
        activations: (K, T) applied activation of each task.
        residuals: (K, T) residual of each task at the command (NaN: not computed).
        tol: residual above which a fully active task violates its level.

    Returns:
        (K,) int: the number of distinct levels holding such a task.
    """
    levels = np.asarray(levels, dtype=int)
    if levels.size == 0:
        return np.zeros(levels.shape[0], dtype=int)
    bad = violating(levels, activations, residuals, tol)
    width = int(levels.max(initial=0)) + 1
    hit = np.zeros((levels.shape[0], width), dtype=bool)
    rows, cols = np.nonzero(bad)
    hit[rows, levels[rows, cols]] = True
    return hit.sum(axis=1)


def violation_metrics(t: np.ndarray, tasks: Mapping[str, Any]) -> dict[str, Any]:
    """Steps with a violated level, and per task the steps it violated its bounds in.

    Args:
        t: (K,) step times in s.
        tasks: the run's task series by name (``level``, ``activation``, ``residual``).

    Returns:
        ``{"steps": int, "max_levels": int, "tolerance": float, "by_task": {name: int}}``.
    """
    names = list(tasks)
    k = int(np.shape(t)[0])
    if not names:
        return {"steps": 0, "max_levels": 0, "tolerance": TOLERANCE, "by_task": {}}

    def column(key: str) -> np.ndarray:
        return np.column_stack([np.asarray(getattr(tasks[n], key))[:k] for n in names])

    levels, act, res = column("level"), column("activation"), column("residual")
    per_step = violated_levels(levels, act, res)
    bad = violating(levels, act, res)
    return {
        "steps": int((per_step > 0).sum()),
        "max_levels": int(per_step.max(initial=0)),
        "tolerance": TOLERANCE,
        "by_task": {n: int(bad[:, i].sum()) for i, n in enumerate(names)},
    }
