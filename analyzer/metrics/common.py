"""Small helpers shared by the metric modules (JSON-safe numbers, tolerances)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

TIME_TOL = 1e-9  # s, tolerance of time comparisons (float sums of dt)
ACTIVATION_TOL = 1e-9  # tolerance of activation == 0 / == 1


def json_float(x: Any) -> float | None:
    """``float(x)``, or None when ``x`` is None or not finite (JSON has no NaN/inf)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def finite(x: np.ndarray) -> np.ndarray:
    """The finite entries of ``x`` (flattened)."""
    x = np.asarray(x, dtype=float).ravel()
    return x[np.isfinite(x)]


def in_interval(t: np.ndarray, start: float, end: float) -> np.ndarray:
    """Mask of the times in ``[start, end]`` (with :data:`TIME_TOL`)."""
    t = np.asarray(t, dtype=float)
    return (t >= start - TIME_TOL) & (t <= end + TIME_TOL)
