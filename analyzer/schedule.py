"""Schedule of stacks -> transition events, derived by comparing consecutive stacks.

Users write successive stacks; this module finds what changed (insertion, removal,
replacement, swap, reorder, or several at once) so nobody writes transition bookkeeping.
During an event the controllers receive the old and new stacks and the progress
``beta = profile((t - t_event) / duration)`` (0 -> old stack, 1 -> new stack).

Contact phases (issue 23). With a continuous contact transition
(:data:`CONTACT_PHASED`), a schedule entry that changes contacts *and* other tasks is two
events, each over the entry's ``duration``: first the contact change alone (the other
tasks as in the old stack), then the rest of the change (:func:`contact_phase`). So a foot
lift is one entry: the contact is removed (its force brought to zero), then the swing
foot's task is inserted; a touch-down the reverse: the contact inserted (from zero force)
while the foot's task still holds the foot, then the task removed. Why contacts first in
both directions: the swing task and the contact act on the same frame, and the contact,
the higher priority, must be absent before the task may move the foot and present before
the task lets it go. Both events carry the entry's index; the second starts at
``t + duration`` and the entry keeps the schedule busy until ``t + 2 duration``.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from analyzer.activation import PROFILES, progress
from analyzer.case import ScheduleEntry
from analyzer.stack import Stack, as_stack, restrict, stack_tasks

TIME_TOLERANCE = 1e-9
"""s: an event at t starts at the step k whose k * dt is within this of t (float steps)."""

CONTACT_PHASED = ("hqp", "force_ramp")
"""Transitions whose entries that change contacts and tasks run in two phases."""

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


def phased_contacts(transition: Any, tasks: Any) -> frozenset[str]:
    """The contact tasks of a case whose changes are phased (module docstring): the names
    of its ``type = "contact"`` task tables when ``transition`` is in
    :data:`CONTACT_PHASED`, else empty.

    Args:
        transition: the case's ``transition`` key.
        tasks: the case's raw task tables (``[[tasks]]``; non-tables are ignored).
    """
    if transition not in CONTACT_PHASED or not isinstance(tasks, Iterable):
        return frozenset()
    return frozenset(
        str(t.get("name"))
        for t in tasks
        if isinstance(t, Mapping) and t.get("type") == "contact" and "name" in t
    )


def contact_phase(old: Stack, new: Stack, contacts: Iterable[str]) -> Stack | None:
    """The stack between the two phases of ``old -> new`` (module docstring): ``old`` with
    its removed contacts taken out and the inserted ones added to the level of its first
    contact (or a new top level); None when the change does not move both a contact and
    another task (one event then).
    """
    contacts = frozenset(contacts)
    in_old = {t for level in old for t in level if t in contacts}
    in_new = {t for level in new for t in level if t in contacts}
    if in_old == in_new:
        return None
    others = frozenset(stack_tasks(old) + stack_tasks(new)) - contacts
    if restrict(old, others) == restrict(new, others):
        return None
    inserted = [t for t in stack_tasks(new) if t in in_new - in_old]
    mid = [[t for t in level if t not in in_old - in_new] for level in old]
    home = next((i for i, level in enumerate(mid) if set(level) & contacts), None)
    if home is None:
        mid.insert(0, inserted)
    else:
        mid[home] += inserted
    return as_stack([level for level in mid if level])


def derive_events(
    entries: Sequence[ScheduleEntry], contacts: Iterable[str] = frozenset()
) -> tuple[Event, ...]:
    """Every change of stack in a schedule (entries whose stack does not change are
    skipped); with ``contacts`` (:func:`phased_contacts`) an entry of non-zero duration
    that changes contacts and tasks gives two events (module docstring)."""
    contacts = frozenset(contacts)
    events = []
    for i in range(1, len(entries)):
        old, e = entries[i - 1].stack, entries[i]
        mid = contact_phase(old, e.stack, contacts) if contacts and e.duration > 0 else None
        phases = [(e.t, old, e.stack)]
        if mid is not None:
            phases = [(e.t, old, mid), (e.t + e.duration, mid, e.stack)]
        for t, a, b in phases:
            kind, inserted, removed = classify_event(a, b)
            if kind != "none":
                events.append(Event(i, t, e.duration, a, b, e.profile, kind, inserted, removed))
    return tuple(events)


class Schedule:
    """Stack state as a function of time, from the validated schedule entries."""

    def __init__(
        self, entries: Sequence[ScheduleEntry], contacts: Iterable[str] = frozenset()
    ) -> None:
        """``contacts``: the phased contact tasks (:func:`phased_contacts`)."""
        self.entries = tuple(entries)
        self.events = derive_events(self.entries, contacts)
        self._times = [e.t for e in self.entries]

    def state(self, t: float) -> StackState:
        """Nominal stacks and progress at time ``t`` (s)."""
        i = bisect.bisect_right(self._times, t + TIME_TOLERANCE) - 1
        entry = self.entries[max(i, 0)]
        started = [e for e in self.events if e.index == i and e.t <= t + TIME_TOLERANCE]
        event = started[-1] if started else None  # the phase in progress (or the last one)
        if event is None or t + TIME_TOLERANCE >= event.end:
            return StackState(entry.stack, entry.stack, 1.0, None)
        beta = float(PROFILES[event.profile](progress(t, event.t, event.duration)))
        if beta >= 1.0:
            return StackState(event.new, event.new, 1.0, None)
        return StackState(event.old, event.new, beta, event)
