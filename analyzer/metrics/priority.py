"""Priority violation: how much lower levels disturb a task that should not be disturbed.

For a task i at step k, ``residual_k = ‖A_i u_k − b_i‖`` is the error of the executed
command on the task's rows and ``truncated_residual_k`` the same for the command of the
cascade truncated at the task's level (levels 0..i only), both logged by the runner.

    violation_k = residual_k − truncated_residual_k

is 0 for a strict hierarchy (the lower levels act in the null space of the higher ones)
and > 0 when lower levels degrade the task. It is evaluated only where the task's level
is *fully active*: the task is in the stack (level >= 0), its activation is 1 (within
:data:`~analyzer.metrics.common.ACTIVATION_TOL`), no schedule event is in progress
(``t`` outside every ``[t_event, t_event + duration]``), and both residuals are finite
(controllers without truncated commands log null, which reads back as NaN).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from analyzer.metrics.common import ACTIVATION_TOL, in_interval, json_float
from analyzer.schedule import Event


def schedule_in_progress(t: np.ndarray, events: Iterable[Event]) -> np.ndarray:
    """(K,) mask of the steps during a schedule event (``[t_event, t_event + duration]``)."""
    t = np.asarray(t, dtype=float)
    mask = np.zeros(t.shape, dtype=bool)
    for ev in events:
        mask |= in_interval(t, ev.t, ev.t + ev.duration)
    return mask


def unavailable_reason(
    level: np.ndarray, activation: np.ndarray, in_event: np.ndarray, violation: np.ndarray
) -> str:
    """Why a task has no step where its priority violation can be measured.

    The conditions of the module docstring are checked in order, and the first one that
    no step meets is named: in the stack, fully active (with the largest activation
    reached in the stack), outside schedule events, both residuals logged.

    Args:
        level: (K,) level of the task (-1 = not in the stack).
        activation: (K,) activation in [0, 1].
        in_event: (K,) mask of the steps during a schedule event.
        violation: (K,) ``residual − truncated_residual`` (NaN where not logged).
    """
    in_stack = np.asarray(level) >= 0
    if not in_stack.any():
        return "never in the stack"
    act = np.asarray(activation, dtype=float)[in_stack]
    if not np.isfinite(act).any():
        return "no activation logged"
    full = in_stack & (np.asarray(activation, dtype=float) >= 1.0 - ACTIVATION_TOL)
    if not full.any():
        return f"never fully active (max activation {np.nanmax(act):.3g})"
    if not (full & ~in_event).any():
        return "fully active only during schedule events"
    return "no truncated-cascade residual logged (the controller does not compute one)"


def priority_violation(tasks: Mapping[str, Any], in_event: np.ndarray) -> dict[str, dict[str, Any]]:
    """Per task ``{max, mean, steps}`` of ``residual − truncated_residual`` where fully active.

    Args:
        tasks: task name -> :class:`analyzer.log.TaskSeries`.
        in_event: (K,) mask of the steps during a schedule event.

    Returns:
        ``max``/``mean`` are None when the task has no fully active step with both
        residuals, and the entry then has a ``reason`` (:func:`unavailable_reason`, e.g.
        ``"never fully active (max activation 0.048)"``); ``steps`` counts the steps used.
    """
    out = {}
    for name, s in tasks.items():
        v = np.asarray(s.residual, dtype=float) - np.asarray(s.truncated_residual, dtype=float)
        active = np.asarray(s.activation, dtype=float) >= 1.0 - ACTIVATION_TOL
        mask = (np.asarray(s.level) >= 0) & active & ~in_event & np.isfinite(v)
        entry: dict[str, Any] = {
            "max": json_float(v[mask].max()) if mask.any() else None,
            "mean": json_float(v[mask].mean()) if mask.any() else None,
            "steps": int(mask.sum()),
        }
        if not mask.any():
            entry["reason"] = unavailable_reason(s.level, s.activation, in_event, v)
        out[name] = entry
    return out
