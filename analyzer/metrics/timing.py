"""Timing of the controller steps (wall time per step and QPs per step)."""

from __future__ import annotations

from typing import Any

import numpy as np

from analyzer.metrics.common import finite, json_float


def timing_metrics(step_time_s: np.ndarray, qp_count: np.ndarray) -> dict[str, Any]:
    """Statistics of the step times (s) over the steps with a finite time.

    Percentiles use numpy's default linear interpolation; ``std_s`` is the population
    standard deviation (ddof = 0). Every entry is None when there is no step.

    Returns:
        ``median_s, p90_s, p99_s, max_s, mean_s, std_s`` (s) and ``qp_count_min/max``.
    """
    x = finite(step_time_s)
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
    stats["qp_count_min"] = int(qp.min()) if qp.size else None
    stats["qp_count_max"] = int(qp.max()) if qp.size else None
    return stats
