"""Columns a sweep adds to each row, beside the run's own ``metrics.json`` (prefix ``sweep.``).

* ``sweep.window_max_jump``: the largest command jump ‖u_k − u_{k−1}‖∞ inside any event
  window (max over ``continuity.events[].max_jump``; command units: rad/s, rad/s², N m);
* ``sweep.priority_violation_max``: max over tasks of ``priority_violation.<task>.max``;
* ``sweep.tracking.<task>.rms`` / ``.max`` (:func:`analyzer.metrics.tracking.tracking_error`,
  from the run's log) and ``sweep.tracking_rms_mean``: the mean over tasks of the RMS;
* ``sweep.median_step_time_s``: ``timing.median_s`` (a timing column);
* ``sweep.contact_force_jump_max``: the largest contact force jump ‖f_k − f_{k−1}‖∞ inside
  the event windows, over contacts (max over ``contacts.contacts.<name>.max_force_jump.inside``,
  :mod:`analyzer.metrics.contacts`; N; None without contacts);
* ``sweep.moved_contact_force_jump``: the same over the *moved* contacts only, those a
  schedule event inserts or removes (a contact name in one of the ``old`` / ``new`` stacks
  of a ``schedule_events`` entry and not in the other; N; None when no contact moves).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from analyzer.report import contacts as report_contacts
from analyzer.sweep.table import flatten

MAIN_METRICS: tuple[tuple[str, str], ...] = (
    ("sweep.window_max_jump", "largest jump in event windows"),
    ("continuity.jump_ratio", "jump ratio (in windows / p99 outside)"),
    ("sweep.priority_violation_max", "priority violation (max over tasks)"),
    ("sweep.tracking_rms_mean", "tracking error (RMS, mean over tasks)"),
    ("sweep.median_step_time_s", "median step time [s]"),
    ("sweep.contact_force_jump_max", "contact force jump in windows [N]"),
)
"""The metrics plotted against each swept numeric key: (column, axis label); the report
draws those with a number in some row (a sweep without contacts has no contact panel)."""


def _max(values: list[Any]) -> float | None:
    numbers = [float(v) for v in values if isinstance(v, int | float) and not isinstance(v, bool)]
    return max(numbers) if numbers else None


def moved_contacts(metrics: Mapping[str, Any]) -> set[str]:
    """The contacts of ``metrics`` that a schedule event inserts or removes
    (:func:`analyzer.report.contacts.moved_contacts`, as a set)."""
    return set(report_contacts.moved_contacts(metrics))


def derived_columns(metrics: Mapping[str, Any], tracking: Mapping[str, Any]) -> dict[str, Any]:
    """The ``sweep.*`` columns of one run from its metrics and its tracking errors.

    Args:
        metrics: the run's ``metrics.json`` content.
        tracking: :func:`analyzer.metrics.tracking.tracking_error` of the run's log.
    """
    events = (metrics.get("continuity") or {}).get("events") or []
    violations = metrics.get("priority_violation") or {}
    rms = [v.get("rms") for v in tracking.values()]
    rms_numbers = [float(r) for r in rms if r is not None]
    contacts = (metrics.get("contacts") or {}).get("contacts") or {}
    force_jump = {n: (c.get("max_force_jump") or {}).get("inside") for n, c in contacts.items()}
    moved = moved_contacts(metrics)
    return {
        "sweep.window_max_jump": _max([e.get("max_jump") for e in events]),
        "sweep.priority_violation_max": _max([v.get("max") for v in violations.values()]),
        "sweep.tracking_rms_mean": sum(rms_numbers) / len(rms_numbers) if rms_numbers else None,
        "sweep.median_step_time_s": (metrics.get("timing") or {}).get("median_s"),
        "sweep.contact_force_jump_max": _max(list(force_jump.values())),
        "sweep.moved_contact_force_jump": _max([force_jump[n] for n in sorted(moved)]),
        **flatten(tracking, "sweep.tracking."),
    }
