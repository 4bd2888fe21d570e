"""Stacks of tasks: the nominal priority order, as data.

A stack is a tuple of levels from the highest priority (index 0) to the lowest; a level
is a tuple of task names of equal priority. Stacks are plain hashable tuples so they can
key caches of solvers built once per stack shape.
"""

from __future__ import annotations

from collections.abc import Sequence

Level = tuple[str, ...]
Stack = tuple[Level, ...]


def as_stack(levels: Sequence[Sequence[str]]) -> Stack:
    """Normalise a nested sequence of task names into a :data:`Stack`."""
    return tuple(tuple(level) for level in levels)


def stack_tasks(stack: Stack) -> tuple[str, ...]:
    """Task names of a stack, from the highest level down."""
    return tuple(name for level in stack for name in level)


def level_of(stack: Stack) -> dict[str, int]:
    """Map each task name to its level index (0 = highest) in ``stack``."""
    return {name: i for i, level in enumerate(stack) for name in level}
