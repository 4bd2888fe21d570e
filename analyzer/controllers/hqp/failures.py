"""What an HQP step that could not be solved reports: the status text of a failed QP and
the failed result of a stack change without a construction (shared by the controller's
fused path and its compiled step)."""

from __future__ import annotations

import numpy as np

from analyzer.controllers.base import StepResult
from analyzer.controllers.hqp.cascade import QPNode
from analyzer.controllers.hqp.solvers import QPStatus
from analyzer.controllers.hqp.transitions import UnsupportedTransitionError


def qp_failure(solver: str, node: QPNode, status: QPStatus) -> str:
    """The step status of a failed QP: ``"<plugin>: <status> at level k (cascade 'name')"``."""
    return f"{solver}: {status.status} at level {node.level} (cascade {node.cascade!r})"


def unsupported_result(nq: int, error: UnsupportedTransitionError) -> StepResult:
    """The failed step of a stack change that has no construction (no QP solved)."""
    return StepResult(np.full(nq, np.nan), False, f"hqp: unsupported: {error}", 0)
