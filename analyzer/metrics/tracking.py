"""Tracking error: how far each task is from its target while it is in the stack.

For a task at step k, ``e_k = ‖target_k − value_k‖`` (the logged ``error_norm``, in the
task's units: m, rad). Over the steps where the task is in the stack (level >= 0) with a
non-zero activation and a finite error:

    rms = sqrt(mean_k e_k²),   max = max_k e_k

A slower transition delays the inserted task, which shows here as a larger RMS error.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from analyzer.metrics.common import ACTIVATION_TOL, json_float


def tracking_error(tasks: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Per task ``{rms, max, steps}`` of the error norm while the task is active.

    Args:
        tasks: task name -> :class:`analyzer.log.TaskSeries`.

    Returns:
        ``rms``/``max`` are None when the task has no active step with a finite error.
    """
    out = {}
    for name, s in tasks.items():
        e = np.asarray(s.error_norm, dtype=float)
        active = np.asarray(s.activation, dtype=float) > ACTIVATION_TOL
        mask = (np.asarray(s.level) >= 0) & active & np.isfinite(e)
        out[name] = {
            "rms": json_float(np.sqrt(np.mean(e[mask] ** 2))) if mask.any() else None,
            "max": json_float(e[mask].max()) if mask.any() else None,
            "steps": int(mask.sum()),
        }
    return out
