"""Timing of the controller steps (wall time per step and QPs per step)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from analyzer.metrics.common import finite, in_interval, json_float
from analyzer.metrics.continuity import EventWindow
from analyzer.schedule import Event


def timing_metrics(
    step_time_s: np.ndarray, qp_count: np.ndarray, first_call: np.ndarray | None = None
) -> dict[str, Any]:
    """Statistics of the step times (s) over the steps with a finite time, first calls out.

    A first call (``first_call``: the controller built a plan in that step: CasADi
    Functions, solver memory; 10-20 ms against a median of about 0.1 ms) is a one-off
    cost, not a step of the running controller: it is left out of the statistics and
    reported as ``first_calls`` and ``first_call_max_s``. Percentiles use numpy's default
    linear interpolation; ``std_s`` is the population standard deviation (ddof = 0).
    Every entry is None when there is no step.

    Returns:
        ``median_s, p90_s, p99_s, max_s, mean_s, std_s`` (s), ``qp_count_min/max``,
        ``first_calls``, ``first_call_max_s``.
    """
    times = np.asarray(step_time_s, dtype=float)
    first = np.zeros(times.shape, bool) if first_call is None else np.asarray(first_call, bool)
    x = finite(times[~first])
    first_times = finite(times[first])
    qp = np.asarray(qp_count, dtype=int)
    stats: dict[str, Any] = dict.fromkeys(
        ("median_s", "p90_s", "p99_s", "max_s", "mean_s", "std_s")
    )
    if x.size:
        p50, p90, p99 = np.percentile(x, [50.0, 90.0, 99.0])
        stats.update(
            median_s=json_float(p50),
            p90_s=json_float(p90),
            p99_s=json_float(p99),
            max_s=json_float(x.max()),
            mean_s=json_float(x.mean()),
            std_s=json_float(x.std()),
        )
    stats["first_calls"] = int(first.sum()) if times.size else None
    stats["first_call_max_s"] = json_float(first_times.max()) if first_times.size else None
    stats["qp_count_min"] = int(qp.min()) if qp.size else None
    stats["qp_count_max"] = int(qp.max()) if qp.size else None
    return stats


MIN_TRANSITION_STEPS = 20  # fewer steps in transition: no ratio (a median of a handful)


def transition_timing(
    t: np.ndarray,
    step_time_s: np.ndarray,
    windows: Sequence[EventWindow],
    min_steps: int = MIN_TRANSITION_STEPS,
) -> dict[str, Any]:
    """Median step time with a transition in progress over without, in the same run.

    A step is *in transition* when its time lies in ``[w.t, w.end]`` of an event window
    (the event itself, without the window's margin: schedule transitions while β moves,
    state-driven activations while in transit); every other step is *without*. Kim 2019
    Sec. V-B reports the mean 0.37 ms during its swap scenario over 0.23 ms for the plain
    3-task HQP (ratio 1.6); we use medians, which the first steps' warm-up does not move.

    Returns:
        ``median_in_s, median_out_s`` (s), ``ratio`` (in / out), ``steps_in, steps_out``
        and ``reason`` (why ``ratio`` is None: fewer than ``min_steps`` steps in transition
        or none without).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(step_time_s, dtype=float)
    inside = np.zeros(t.shape, dtype=bool)
    for w in windows:
        inside |= in_interval(t, w.t, w.end)
    x_in, x_out = finite(x[inside]), finite(x[~inside])
    med_in = json_float(np.median(x_in)) if x_in.size else None
    med_out = json_float(np.median(x_out)) if x_out.size else None
    reason = None
    if x_in.size < min_steps:
        reason = f"{x_in.size} steps in transition (< {min_steps})"
    elif not x_out.size or not med_out:
        reason = "no step without a transition"
    return {
        "median_in_s": med_in,
        "median_out_s": med_out,
        "ratio": None if reason else json_float(med_in / med_out),
        "steps_in": int(x_in.size),
        "steps_out": int(x_out.size),
        "reason": reason,
    }


def schedule_qp_counts(
    t: np.ndarray, qp_count: np.ndarray, events: Sequence[Event]
) -> list[dict[str, Any]]:
    """Per schedule event: its stacks and the QPs per step logged while it is in progress.

    The steps in progress are those in ``[ev.t, ev.t + ev.duration]`` (the step at ``t``
    alone for an abrupt event). The stacks are lists of levels, highest first.

    Returns:
        One dict per event: ``t, duration, kind, old, new, qp_count_min, qp_count_max``.
    """
    qp = np.asarray(qp_count, dtype=int)
    out = []
    for ev in events:
        steps = in_interval(t, ev.t, ev.end)
        out.append(
            {
                "t": json_float(ev.t),
                "duration": json_float(ev.duration),
                "kind": ev.kind,
                "old": [sorted(level) for level in ev.old],
                "new": [sorted(level) for level in ev.new],
                "qp_count_min": int(qp[steps].min()) if steps.any() else None,
                "qp_count_max": int(qp[steps].max()) if steps.any() else None,
            }
        )
    return out
