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


def priority_violation(tasks: Mapping[str, Any], in_event: np.ndarray) -> dict[str, dict[str, Any]]:
    """Per task ``{max, mean, steps}`` of ``residual − truncated_residual`` where fully active.

    Args:
        tasks: task name -> :class:`analyzer.log.TaskSeries`.
        in_event: (K,) mask of the steps during a schedule event.

    Returns:
        ``max``/``mean`` are None when the task has no fully active step with both
        residuals; ``steps`` counts the steps used.
    """
    out = {}
    for name, s in tasks.items():
        v = np.asarray(s.residual, dtype=float) - np.asarray(s.truncated_residual, dtype=float)
        active = np.asarray(s.activation, dtype=float) >= 1.0 - ACTIVATION_TOL
        mask = (np.asarray(s.level) >= 0) & active & ~in_event & np.isfinite(v)
        out[name] = {
            "max": json_float(v[mask].max()) if mask.any() else None,
            "mean": json_float(v[mask].mean()) if mask.any() else None,
            "steps": int(mask.sum()),
        }
    return out
