"""Stacks of tasks: the nominal priority order, as data.

A stack is a tuple of levels from the highest priority (index 0) to the lowest; a level
is a tuple of task names of equal priority. Stacks are plain hashable tuples so they can
key caches of solvers built once per stack shape.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Sequence
from typing import Any, TypeVar

import numpy as np

Level = tuple[str, ...]
Stack = tuple[Level, ...]


def as_stack(levels: Sequence[Sequence[str]]) -> Stack:
    """Normalise a nested sequence of task names into a :data:`Stack`."""
    return tuple(tuple(level) for level in levels)


R = TypeVar("R")


def cached_on_stacks(fn: Callable[..., R]) -> Callable[..., R]:
    """Memoise a pure function of stacks (the run loop asks the same few pairs every step).

    Stacks given as lists (not hashable) are normalised with :func:`as_stack` first;
    exceptions are not cached (raised again on every call).
    """
    cached = functools.lru_cache(maxsize=1024)(fn)

    @functools.wraps(fn)
    def wrapper(*stacks: Any) -> R:
        try:
            return cached(*stacks)
        except TypeError:  # unhashable: nested lists
            return cached(*(as_stack(s) for s in stacks))

    return wrapper


def stack_tasks(stack: Stack) -> tuple[str, ...]:
    """Task names of a stack, from the highest level down."""
    return tuple(name for level in stack for name in level)


def level_of(stack: Sequence[Sequence[str]]) -> dict[str, int]:
    """Map each task name to its level index (0 = highest) in ``stack``."""
    return {name: i for i, level in enumerate(stack) for name in level}


def restrict(stack: Stack, names: Iterable[str]) -> Stack:
    """``stack`` with only the tasks in ``names`` (empty levels dropped)."""
    keep = names if isinstance(names, set | frozenset) else set(names)
    levels = (tuple(n for n in level if n in keep) for level in stack)
    return tuple(level for level in levels if level)


def stack_text(stack: Sequence[Sequence[str]]) -> str:
    """The one notation of a stack in messages, events and reports: levels from the highest
    priority, ``<`` between levels, a level of several tasks in parentheses
    (``ee < (posture, jl)``), ``(empty)`` for no task."""
    return (
        " < ".join(lv[0] if len(lv) == 1 else "(" + ", ".join(lv) + ")" for lv in stack)
        or "(empty)"
    )


def task_membership(old: Stack, new: Stack, name: str) -> tuple[int, bool, bool]:
    """Task ``name``'s level during a step from ``old`` to ``new`` (its level in ``new``
    first, else in ``old``, else -1), and whether it is in ``new`` and in ``old``."""
    ln, lo = level_of(new), level_of(old)
    return ln.get(name, lo.get(name, -1)), name in ln, name in lo


def schedule_activation(name: str, old: Stack, new: Stack, beta: float) -> float:
    """Activation of task ``name`` from the schedule alone.

    ``beta`` (clamped to [0, 1]) for a task only in ``new`` (inserted), ``1 - beta`` for a
    task only in ``old`` (removed), 1 for a task in both, 0 for a task in neither.
    """
    return float(schedule_weight(name in stack_tasks(old), name in stack_tasks(new), beta))


def schedule_weight(in_old: Any, in_new: Any, beta: float) -> Any:
    """:func:`schedule_activation` from stack membership: bools, or bool arrays (one entry
    per task, elementwise)."""
    b = min(max(float(beta), 0.0), 1.0)
    return np.where(in_new, np.where(in_old, 1.0, b), np.where(in_old, 1.0 - b, 0.0))
