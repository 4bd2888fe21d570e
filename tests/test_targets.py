"""Reference trajectories: endpoint values, derivatives vs finite differences, closure."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analyzer.activation import PROFILES
from analyzer.errors import CaseError
from analyzer.targets import Constant, target_from_value

X0 = np.array([0.4, -0.2, 0.6])
H = 1e-5  # s, finite-difference step


def fd_derivatives(target, t: float, x0: np.ndarray = X0) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of x (-> ẋ) and of ẋ (-> ẍ) at time t."""
    x_plus, xd_plus, _ = target.reference(t + H, x0)
    x_minus, xd_minus, _ = target.reference(t - H, x0)
    return (x_plus - x_minus) / (2 * H), (xd_plus - xd_minus) / (2 * H)


def parse(value, dim: int = 3):
    return target_from_value(value, "tasks[0].target", "case.toml", dim)


def test_constant_and_initial_hold_their_value():
    x, xd, xdd = parse([1.0, 2.0, 3.0]).reference(5.0, X0)
    np.testing.assert_allclose(x, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(np.concatenate([xd, xdd]), 0.0)
    x, xd, _ = parse("initial").reference(5.0, X0)
    np.testing.assert_allclose(x, X0)
    assert parse({"type": "constant", "value": [0.0, 1.0, 2.0]}) == Constant((0.0, 1.0, 2.0))


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_relative_reaches_the_offset_with_consistent_derivatives(profile):
    offset = np.array([0.1, 0.0, -0.05])
    target = parse(
        {
            "type": "relative",
            "offset": offset.tolist(),
            "start": 1.0,
            "duration": 2.0,
            "profile": profile,
        }
    )
    x_start = target.reference(1.0, X0)[0]
    x_end = target.reference(3.0, X0)[0]
    np.testing.assert_allclose(x_start, X0, atol=1e-12)
    np.testing.assert_allclose(x_end, X0 + offset, atol=1e-12)
    np.testing.assert_allclose(target.reference(0.0, X0)[0], X0, atol=1e-12)  # before start
    np.testing.assert_allclose(target.reference(9.0, X0)[0], X0 + offset, atol=1e-12)
    for t in (1.3, 2.0, 2.6):
        _, xd, xdd = target.reference(t, X0)
        fd_xd, fd_xdd = fd_derivatives(target, t)
        np.testing.assert_allclose(xd, fd_xd, atol=1e-8)
        np.testing.assert_allclose(xdd, fd_xdd, atol=1e-5)
        # the move is along the offset only
        assert abs(np.cross(xd, offset)).max() < 1e-12


def test_cubic_line_matches_the_hand_formula():
    a, b = np.array([0.0, 1.0]), np.array([1.0, -1.0])
    target = parse(
        {"type": "line", "from": a.tolist(), "to": b.tolist(), "start": 0.5, "duration": 2.0},
        dim=2,
    )
    s = (1.2 - 0.5) / 2.0
    x, xd, xdd = target.reference(1.2, np.zeros(2))
    np.testing.assert_allclose(x, a + (b - a) * (3 * s**2 - 2 * s**3))
    np.testing.assert_allclose(xd, (b - a) * (6 * s - 6 * s**2) / 2.0)
    np.testing.assert_allclose(xdd, (b - a) * (6 - 12 * s) / 4.0)


def test_line_from_x0_with_offset_and_abrupt_step():
    target = parse({"type": "line", "offset": [0.0, 0.2, 0.0], "duration": 1.0})
    np.testing.assert_allclose(target.reference(0.0, X0)[0], X0)
    np.testing.assert_allclose(target.reference(1.0, X0)[0], X0 + np.array([0.0, 0.2, 0.0]))
    step = parse({"type": "relative", "offset": [0.0, 0.0, 0.3], "start": 2.0})
    np.testing.assert_allclose(step.reference(1.999, X0)[0], X0)
    x, xd, xdd = step.reference(2.0, X0)
    np.testing.assert_allclose(x, X0 + np.array([0.0, 0.0, 0.3]))
    np.testing.assert_allclose(np.concatenate([xd, xdd]), 0.0)


def ellipse(**extra):
    table = {"type": "ellipse", "radii": [0.1, 0.05], "plane": "xz", "period": 4.0, "start": 1.0}
    return parse({**table, **extra})


def test_ellipse_closes_and_its_derivatives_match_finite_differences():
    target = ellipse(center=[0.5, 0.0, 0.4], phase=0.3)
    x0, xd0, xdd0 = target.reference(1.0, X0)
    x1, xd1, xdd1 = target.reference(5.0, X0)
    np.testing.assert_allclose(x1, x0, atol=1e-12)
    np.testing.assert_allclose(xd1, xd0, atol=1e-12)
    np.testing.assert_allclose(xdd1, xdd0, atol=1e-12)
    for t in (1.4, 2.9, 4.2):
        x, xd, xdd = target.reference(t, X0)
        rel = x - [0.5, 0.0, 0.4]
        assert rel[1] == 0.0  # the y component stays at the center's
        assert math.isclose((rel[0] / 0.1) ** 2 + (rel[2] / 0.05) ** 2, 1.0, rel_tol=1e-12)
        fd_xd, fd_xdd = fd_derivatives(target, t)
        np.testing.assert_allclose(xd, fd_xd, atol=1e-8)
        np.testing.assert_allclose(xdd, fd_xdd, atol=1e-6)
    # before the start the target holds the point at the phase, at rest
    x_before, xd_before, _ = target.reference(0.0, X0)
    np.testing.assert_allclose(x_before, x0)
    np.testing.assert_allclose(xd_before, 0.0)


def test_ellipse_center_modes():
    # no center: the ellipse starts at x0
    np.testing.assert_allclose(ellipse(phase=1.0).reference(1.0, X0)[0], X0, atol=1e-12)
    # center = "initial": x0 is the center, so the mean over a period is x0
    target = ellipse(center="initial")
    mean = np.mean([target.reference(1.0 + 4.0 * k / 64, X0)[0] for k in range(64)], axis=0)
    np.testing.assert_allclose(mean, X0, atol=1e-12)


@pytest.mark.parametrize(
    ("value", "key", "words"),
    [
        ([1.0, 2.0], "tasks[0].target", "3 numbers"),
        ("up", "tasks[0].target", "initial"),
        ({"type": "spiral"}, "tasks[0].target.type", "ellipse"),
        ({"type": "constant", "value": [1, 2, 3], "speed": 1}, "tasks[0].target.speed", "unknown"),
        (
            {"type": "line", "to": [0, 0, 0], "offset": [0, 0, 0]},
            "tasks[0].target.to",
            "exactly one",
        ),
        (
            {"type": "relative", "offset": [0, 0, 0], "duration": -1},
            "tasks[0].target.duration",
            ">= 0",
        ),
        (
            {"type": "relative", "offset": [0, 0, 0], "profile": "jerk"},
            "tasks[0].target.profile",
            "cubic",
        ),
        (
            {"type": "ellipse", "radii": [1, 1], "plane": "xx", "period": 1},
            "tasks[0].target.plane",
            "letters",
        ),
        ({"type": "ellipse", "radii": [1, 1], "period": 0}, "tasks[0].target.period", "positive"),
        ({"type": "ellipse", "radii": [1], "period": 1}, "tasks[0].target.radii", "2 numbers"),
        ({"type": "ellipse", "radii": [1, 1]}, "tasks[0].target.period", "missing"),
        (
            {"type": "ellipse", "radii": [1, 1], "period": 1, "center": "x"},
            "tasks[0].target.center",
            "initial",
        ),
        ({"type": "relative", "offset": [0, True, 0]}, "tasks[0].target.offset", "3 numbers"),
    ],
)
def test_bad_targets_name_the_key(value, key, words):
    with pytest.raises(CaseError) as info:
        parse(value)
    message = str(info.value)
    assert message.startswith("case.toml: ")
    assert key in message
    assert words in message


STEADY_TARGETS = [
    [1.0, 2.0, 3.0],
    "initial",
    {"type": "relative", "offset": [0.1, 0.0, -0.05], "start": 0.3, "duration": 0.7},
    {"type": "relative", "offset": [0.1, 0.2, 0.3], "start": 0.4, "duration": 0.0},
    {"type": "line", "to": [0.0, 0.1, 0.2], "start": 0.1, "duration": 0.3, "profile": "tanh"},
    {"type": "ellipse", "radii": [0.2, 0.1], "plane": "xy", "period": 2.0, "start": 0.5},
]


@pytest.mark.parametrize("value", STEADY_TARGETS, ids=lambda v: str(v)[:40])
def test_steady_span_holds_the_same_bits_and_ends_where_the_reference_moves(value):
    """Every time inside a target's steady span gives the reference at t bit for bit; a
    time just outside a (bounded) span gives another reference."""
    target = parse(value)
    rng = np.random.default_rng(0)
    times = np.concatenate([np.arange(0.0, 2.0, 1e-3), rng.uniform(-1.0, 3.0, 200)])
    spans = 0
    for t in times:
        span = target.steady_span(float(t))
        if span is None:
            continue
        spans += 1
        lo, hi = span
        assert lo <= t <= hi
        here = np.concatenate(target.reference(float(t), X0))
        inside = rng.uniform(max(lo, -5.0), min(hi, 5.0), 5)
        for s in (*inside, *(x for x in (lo, hi) if math.isfinite(x))):
            assert np.array_equal(np.concatenate(target.reference(float(s), X0)), here)
    assert spans > 0
    moving = [float(t) for t in times if target.steady_span(float(t)) is None]
    for t in moving[:50]:  # the reference moves there: a nearby time differs
        a = np.concatenate(target.reference(t, X0))
        b = np.concatenate(target.reference(t + 1e-3, X0))
        c = np.concatenate(target.reference(t - 1e-3, X0))
        assert not (np.array_equal(a, b) and np.array_equal(a, c))


def test_task_steady_span_defaults_never_freeze_a_task_by_mistake():
    """No parameters: constant; a ``target``: the target's span; other parameters: None
    (evaluated every step) unless the type says otherwise (frame_orientation's rpy)."""
    from types import SimpleNamespace

    from analyzer.targets import ALWAYS
    from analyzer.tasks.base import Task
    from analyzer.tasks.frame_orientation import FrameOrientation

    moving = parse({"type": "relative", "offset": [0.1, 0.0, 0.0], "start": 0.0, "duration": 1.0})
    assert Task.steady_span(SimpleNamespace(n_params=0), 0.5) == ALWAYS
    assert Task.steady_span(SimpleNamespace(n_params=3), 0.5) is None
    assert Task.steady_span(SimpleNamespace(n_params=9, target=moving), 0.5) is None
    assert Task.steady_span(SimpleNamespace(n_params=9, target=moving), 2.0) == (2.0, math.inf)
    assert FrameOrientation.steady_span(SimpleNamespace(n_params=3), 0.5) == ALWAYS
