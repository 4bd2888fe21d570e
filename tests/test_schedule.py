"""Schedule: event kinds derived from consecutive stacks, and the progress over time."""

from __future__ import annotations

import pytest

from analyzer.activation import cubic_spline
from analyzer.case import ScheduleEntry
from analyzer.schedule import Schedule, classify_event


def s(*levels: str) -> tuple[tuple[str, ...], ...]:
    return tuple(tuple(level.split(",")) for level in levels)


@pytest.mark.parametrize(
    ("old", "new", "kind"),
    [
        (s("a"), s("a", "b"), "insertion"),
        (s("b"), s("a", "b"), "insertion"),
        (s("a", "c"), s("a", "b", "c"), "insertion"),
        (s("a", "b"), s("a"), "removal"),
        (s("a", "b"), s("a", "c"), "replacement"),
        (s("a", "b"), s("b", "a"), "swap"),
        (s("a", "c", "b"), s("b", "c", "a"), "swap"),
        (s("a", "b", "c"), s("a", "c", "b"), "swap"),
        (s("a", "c", "b"), s("b", "a", "c"), "reorder"),
        (s("a,b"), s("a", "b"), "reorder"),
        (s("a", "b"), s("c", "b", "d"), "compound"),
        (s("a"), s("a"), "none"),
        (s("a,b", "c"), s("b,a", "c"), "none"),
    ],
)
def test_classify_event(old, new, kind):
    assert classify_event(old, new)[0] == kind


def test_inserted_and_removed_names():
    kind, inserted, removed = classify_event(s("a", "b"), s("a", "c", "d"))
    assert kind == "compound" and inserted == ("c", "d") and removed == ("b",)


def test_state_over_time_follows_the_profile():
    entries = [
        ScheduleEntry(0.0, 0.0, s("a"), "cubic"),
        ScheduleEntry(1.0, 0.5, s("a", "b"), "cubic"),
        ScheduleEntry(3.0, 0.0, s("b"), "cubic"),
    ]
    sch = Schedule(entries)
    assert [e.kind for e in sch.events] == ["insertion", "removal"]
    st = sch.state(0.5)
    assert st.old == st.new == s("a") and st.beta == 1.0 and st.event is None
    st = sch.state(1.2)
    assert st.old == s("a") and st.new == s("a", "b")
    assert st.beta == pytest.approx(cubic_spline(0.4), abs=1e-12)
    assert sch.state(1.5).event is None and sch.state(1.5).new == s("a", "b")
    abrupt = sch.state(3.0)
    assert abrupt.old == abrupt.new == s("b") and abrupt.beta == 1.0
