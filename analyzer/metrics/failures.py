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
