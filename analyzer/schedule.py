"""Schedule of stacks -> transition events, derived by comparing consecutive stacks.

Users write successive stacks; this module finds what changed (insertion, removal,
replacement, swap, reorder, or several at once) so nobody writes transition bookkeeping.
During an event the controllers receive the old and new stacks and the progress
``beta = profile((t - t_event) / duration)`` (0 -> old stack, 1 -> new stack).
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass

from analyzer.activation import PROFILES, progress
from analyzer.case import ScheduleEntry
from analyzer.stack import Stack, restrict, stack_tasks

TIME_TOLERANCE = 1e-9
"""s: an event at t starts at the step k whose k * dt is within this of t (float steps)."""

EVENT_KINDS = ("insertion", "removal", "replacement", "swap", "reorder", "compound")


@dataclass(frozen=True)
class Event:
    """One change of stack.

    Attributes:
        index: position of the schedule entry that starts it.
        t: start time in s.
        duration: transition time in s (0 = abrupt).
        old, new: the stacks before and after.
        profile: name of the time profile (see :data:`analyzer.activation.PROFILES`).
        kind: one of :data:`EVENT_KINDS`.
        inserted, removed: task names added / taken away.
    """

    index: int
    t: float
    duration: float
    old: Stack
    new: Stack
    profile: str
    kind: str
    inserted: tuple[str, ...]
    removed: tuple[str, ...]

    @property
    def end(self) -> float:
        """Time at which the new stack is fully active."""
        return self.t + self.duration


@dataclass(frozen=True)
class StackState:
    """The nominal stacks and the transition progress at one instant."""

    old: Stack
    new: Stack
    beta: float
    event: Event | None


def classify_event(old: Stack, new: Stack) -> tuple[str, tuple[str, ...], tuple[str, ...]]:
    """Kind of the change ``old -> new`` and the inserted/removed task names.

    - ``insertion`` / ``removal``: tasks only added / only taken away, the others keep
      their relative order;
    - ``replacement``: one task taken away and one added at the same level index, the
      others unchanged (Kim 2019 eq. (13)–(16));
    - ``swap``: the same tasks, two levels exchanged (consecutive or not; Kim eq. (17));
    - ``reorder``: the same tasks in another order that is not a single swap;
    - ``compound``: anything else (several kinds at once).
    """
    old_names, new_names = set(stack_tasks(old)), set(stack_tasks(new))
    inserted = tuple(n for n in stack_tasks(new) if n not in old_names)
    removed = tuple(n for n in stack_tasks(old) if n not in new_names)
    common = old_names & new_names
    same_order = _levels(restrict(old, common)) == _levels(restrict(new, common))
    if not inserted and not removed:
        if same_order:  # equal priority: the order of names inside a level is irrelevant
            return "none", (), ()
        if len(old) == len(new):
            o, n = _levels(old), _levels(new)
            diff = [i for i, (a, b) in enumerate(zip(o, n, strict=True)) if a != b]
            if len(diff) == 2 and o[diff[0]] == n[diff[1]] and o[diff[1]] == n[diff[0]]:
                return "swap", (), ()
        return "reorder", (), ()
    if same_order and not removed:
        return "insertion", inserted, removed
    if same_order and not inserted:
        return "removal", inserted, removed
    if len(inserted) == 1 and len(removed) == 1 and len(old) == len(new):
        swapped = tuple(
            tuple(inserted[0] if n == removed[0] else n for n in level) for level in old
        )
        if swapped == new:
            return "replacement", inserted, removed
    return "compound", inserted, removed


def _levels(stack: Stack) -> tuple[frozenset[str], ...]:
    return tuple(frozenset(level) for level in stack)


def derive_events(entries: Sequence[ScheduleEntry]) -> tuple[Event, ...]:
    """Every change of stack in a schedule (entries whose stack does not change are skipped)."""
    events = []
    for i in range(1, len(entries)):
        old, e = entries[i - 1].stack, entries[i]
        kind, inserted, removed = classify_event(old, e.stack)
        if kind == "none":
            continue
        events.append(Event(i, e.t, e.duration, old, e.stack, e.profile, kind, inserted, removed))
    return tuple(events)


class Schedule:
    """Stack state as a function of time, from the validated schedule entries."""

    def __init__(self, entries: Sequence[ScheduleEntry]) -> None:
        self.entries = tuple(entries)
        self.events = derive_events(self.entries)
        self._times = [e.t for e in self.entries]

    def state(self, t: float) -> StackState:
        """Nominal stacks and progress at time ``t`` (s)."""
        i = bisect.bisect_right(self._times, t + TIME_TOLERANCE) - 1
        entry = self.entries[max(i, 0)]
        event = next((e for e in self.events if e.index == i), None)
        if event is None or t + TIME_TOLERANCE >= event.end:
            return StackState(entry.stack, entry.stack, 1.0, None)
        beta = float(PROFILES[event.profile](progress(t, event.t, event.duration)))
        if beta >= 1.0:
            return StackState(entry.stack, entry.stack, 1.0, None)
        return StackState(event.old, event.new, beta, event)
