"""Tests of analyzer.metrics.refinement on synthetic signals sampled at dt and dt/2."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analyzer.metrics.continuity import EventWindow
from analyzer.metrics.refinement import (
    JUMP_FLOOR,
    LEAD_S,
    continuity_order,
    refinement_orders,
    window_jump,
    windows_from_events,
)

DT = 0.01  # s
WINDOW = EventWindow(1.0, 1.5, 1.7, "insertion", "insertion at 1 s over 0.5 s", True)


def sampled(signal, dt: float, end: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(round(end / dt) + 1) * dt
    return t, np.column_stack([signal(t), 0.5 * signal(t)])


def ramp(t: np.ndarray) -> np.ndarray:
    """0 before 1 s, slope 2 (unit/s) from 1 s to 1.5 s, 1 after: continuous, kinked."""
    return np.clip(2.0 * (t - 1.0), 0.0, 1.0)


def jump(t: np.ndarray) -> np.ndarray:
    """A step of 1 at 1.2 s on top of a slow sine: discontinuous."""
    return np.where(t >= 1.2, 1.0, 0.0) + 0.1 * np.sin(t)


def orders(signal, dt: float = DT) -> dict:
    tc, uc = sampled(signal, dt)
    tf, uf = sampled(signal, dt / 2)
    (out,) = refinement_orders(tc, uc, tf, uf, [WINDOW])
    return out


def test_known_ramp_has_order_one():
    o = orders(ramp)
    # the largest step of the ramp is its slope times the step: 2 dt, then 2 dt/2
    assert o["jump_dt"] == pytest.approx(2 * DT, rel=1e-9)
    assert o["jump_dt2"] == pytest.approx(DT, rel=1e-9)
    assert o["order"] == pytest.approx(1.0, abs=1e-9)
    assert o["reason"] is None


def test_smooth_signal_has_order_one():
    assert orders(lambda t: np.sin(3.0 * t))["order"] == pytest.approx(1.0, abs=0.01)


def test_known_jump_has_order_zero():
    o = orders(jump)
    assert o["jump_dt"] == pytest.approx(1.0, abs=0.01)
    assert abs(o["order"]) < 0.01
    assert o["kind"] == "insertion" and o["t"] == 1.0 and o["window_end"] == 1.7


def test_jump_just_before_the_event_is_inside_the_lead():
    early = lambda t: np.where(t >= 1.0 - LEAD_S / 2, 1.0, 0.0)  # noqa: E731
    o = orders(early)
    assert o["jump_dt"] == 1.0 and abs(o["order"]) < 1e-12
    late = lambda t: np.where(t >= 1.0 - 2 * LEAD_S, 1.0, 0.0)  # noqa: E731
    assert orders(late)["reason"].startswith("command constant")


def test_window_jump_and_degenerate_orders():
    t = np.arange(5) * 1.0
    u = np.array([0.0, 1.0, 1.5, np.nan, 1.5])
    assert window_jump(t, u, 0.5, 1.5) == 1.0  # steps [0, 1] and [1, 2] overlap
    assert window_jump(t, u, 2.5, 3.5) is None  # only jumps with the NaN sample
    assert continuity_order(1.0, 0.5) == (1.0, None)
    assert continuity_order(1.0, 1.0) == (0.0, None)
    assert continuity_order(None, 1.0)[0] is None
    assert continuity_order(JUMP_FLOOR / 2, JUMP_FLOOR / 4)[1].startswith("command constant")
    assert continuity_order(1.0, 0.0) == (None, "no jump at dt/2 (order infinite)")
    assert continuity_order(0.0, 1.0)[0] is None


def test_windows_round_trip_through_the_metrics_events():
    events = [
        {"t": 1.0, "duration": 0.5, "window_end": 1.7, "kind": "insertion", "label": "x"},
        {"t": 2.0, "duration": 0.1, "window_end": 2.3, "kind": "activation", "label": "y"},
    ]
    w = windows_from_events(events)
    assert w[0] == WINDOW.__class__(1.0, 1.5, 1.7, "insertion", "x", True)
    assert w[1].schedule is False and math.isclose(w[1].end, 2.1)
