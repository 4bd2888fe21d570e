"""Stack helpers: normalisation, restriction, levels and schedule activations."""

from __future__ import annotations

import pytest

from analyzer.stack import as_stack, level_of, restrict, schedule_activation, stack_tasks


def test_as_stack_and_tasks():
    s = as_stack([["a", "b"], ["c"]])
    assert s == (("a", "b"), ("c",))
    assert stack_tasks(s) == ("a", "b", "c")
    assert level_of(s) == {"a": 0, "b": 0, "c": 1}


def test_restrict_drops_empty_levels():
    s = as_stack([["a"], ["b", "c"], ["d"]])
    assert restrict(s, {"a", "d"}) == (("a",), ("d",))
    assert restrict(s, {"c"}) == (("c",),)


@pytest.mark.parametrize(
    ("name", "expected"), [("a", 1.0), ("new", 0.3), ("gone", 0.7), ("none", 0.0)]
)
def test_schedule_activation(name, expected):
    old, new = as_stack([["a"], ["gone"]]), as_stack([["new"], ["a"]])
    assert schedule_activation(name, old, new, 0.3) == pytest.approx(expected)
    assert 0.0 <= schedule_activation(name, old, new, 1.5) <= 1.0


def test_cached_on_stacks_memoises_and_accepts_lists():
    from analyzer.stack import cached_on_stacks

    calls = []

    @cached_on_stacks
    def first_task(stack):
        calls.append(stack)
        if not stack:
            raise ValueError("empty stack")
        return stack[0][0]

    assert first_task((("a", "b"), ("c",))) == "a"
    assert first_task((("a", "b"), ("c",))) == "a"
    assert first_task([["a", "b"], ["c"]]) == "a"  # lists: normalised, same cache entry
    assert len(calls) == 1
    for _ in range(2):  # an exception is raised again, not cached
        with pytest.raises(ValueError, match="empty"):
            first_task(())
    assert len(calls) == 3
