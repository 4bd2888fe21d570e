"""Failed steps: where the controller did not find a finite command."""

from __future__ import annotations

from typing import Any

import numpy as np


def failed_steps(t: np.ndarray, found: np.ndarray) -> dict[str, Any]:
    """Count and times of the failed steps.

    A step failed when its ``found`` flag is False: the solver failed, the command was not
    finite, or the logger had to replace a non-finite value by null (the runner flags all
    three the same way).

    Args:
        t: (K,) step times in s.
        found: (K,) bool.

    Returns:
        ``{"count": int, "t": [s, ...]}``.
    """
    bad = ~np.asarray(found, dtype=bool)
    return {"count": int(bad.sum()), "t": [float(x) for x in np.asarray(t, dtype=float)[bad]]}


def qp_retries(t: np.ndarray, retries: np.ndarray | None, found: np.ndarray) -> dict[str, Any]:
    """Steps solved once more from a cold start after a failed (hot-started) solve.

    A retried step that then succeeded is not a failed step (:func:`failed_steps`); one
    that failed again is both.

    Args:
        t: (K,) step times in s.
        retries: (K,) cold retries per step; None (not logged) counts as none.
        found: (K,) bool, the outcome after the retries.

    Returns:
        ``{"count": retried steps, "recovered": those that then succeeded, "t": [s, ...]}``.
    """
    retried = np.zeros(np.shape(t), bool) if retries is None else np.asarray(retries) > 0
    return {
        "count": int(retried.sum()),
        "recovered": int((retried & np.asarray(found, dtype=bool)).sum()),
        "t": [float(x) for x in np.asarray(t, dtype=float)[retried]],
    }
