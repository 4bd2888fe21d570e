"""Metrics of a logged run: pure functions of the arrays of :class:`analyzer.log.RunData`.

Add a metric by writing a function in one of the modules and a line in
:func:`compute_metrics`. Every value is JSON-serialisable (non-finite numbers -> None).
"""

from __future__ import annotations

from typing import Any

from analyzer.metrics.contacts import contact_metrics
from analyzer.metrics.continuity import (
    MARGIN_S,
    EventWindow,
    command_jumps,
    continuity_metrics,
    event_windows,
    schedule_events,
)
from analyzer.metrics.failures import failed_steps, qp_retries
from analyzer.metrics.priority import priority_violation, schedule_in_progress
from analyzer.metrics.refinement import continuity_order, refinement_orders
from analyzer.metrics.support import support_margin
from analyzer.metrics.timing import schedule_qp_counts, timing_metrics, transition_timing
from analyzer.metrics.violation import violated_levels, violation_metrics


def compute_metrics(run: Any) -> dict[str, Any]:
    """Every metric of a run (see each module for the definitions).

    Args:
        run: an :class:`analyzer.log.RunData`.

    Returns:
        ``name, control_level, steps, duration_s, failed_steps, qp_retries,
        violated_levels`` (steps where a level's fully active task missed its bounds:
        not a failure, see :mod:`.violation`), ``continuity,
        priority_violation, timing`` (with ``timing.transition``: step time with a
        transition in progress over without) and ``schedule_events`` (stacks and QP
        counts of each schedule event). ``continuity.refinement`` (the step refinement
        order) needs a second run at dt/2 and is added by ``analyzer reproduce``.
    """
    t = run.t
    windows = event_windows(run)
    events = schedule_events(run.case, run.path)
    in_event = schedule_in_progress(t, events)
    timing = timing_metrics(run.step_time_s, run.qp_count, getattr(run, "first_call", None))
    timing["transition"] = transition_timing(t, run.step_time_s, windows)
    metrics = {
        "name": run.name,
        "control_level": run.control_level,
        "steps": int(run.steps),
        "duration_s": float(t[-1] - t[0]) if run.steps else 0.0,
        "failed_steps": failed_steps(t, run.found),
        "qp_retries": qp_retries(t, getattr(run, "qp_retries", None), run.found),
        "violated_levels": violation_metrics(t, run.tasks),
        "continuity": continuity_metrics(t, run.command, run.qp_count, windows),
        "priority_violation": priority_violation(run.tasks, in_event),
        "timing": timing,
        "schedule_events": schedule_qp_counts(t, run.qp_count, events),
    }
    contacts = contact_metrics(run, windows)
    if contacts is not None:  # runs with contact tasks only
        metrics["contacts"] = contacts
    return metrics


__all__ = [
    "MARGIN_S",
    "EventWindow",
    "command_jumps",
    "compute_metrics",
    "contact_metrics",
    "continuity_metrics",
    "continuity_order",
    "event_windows",
    "failed_steps",
    "priority_violation",
    "qp_retries",
    "refinement_orders",
    "schedule_events",
    "schedule_qp_counts",
    "support_margin",
    "timing_metrics",
    "transition_timing",
    "violated_levels",
    "violation_metrics",
]
