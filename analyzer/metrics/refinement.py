"""Continuity by step refinement: the order of the largest command jump in dt.

A command that is continuous in time through a transition changes by O(dt) per step, so
the largest per-step jump inside an event window halves when the control period dt
halves; a command that jumps keeps its jump whatever dt. With the same case simulated at
dt and at dt/2 (:func:`analyzer.reproduce.refined_case`), for each event window

    J(h) = max over the steps k inside the window of ‖u_k − u_{k−1}‖∞   (command unit)
    continuity.order = log2(J(dt) / J(dt/2))

is about 1 for a continuous command (the jump is proportional to dt), about 0 for a
discontinuous one (the jump does not shrink), in between for a command whose jump shrinks
more slowly than dt (e.g. chattering whose amplitude depends on dt).

Both runs are measured on the windows of the run at dt, widened by :data:`LEAD_S` before
the event start: a state-driven event (an activation crossing a buffer border) happens at
slightly different times in the two runs (the trajectories differ by O(dt)), and the lead
keeps the refined run's jump inside the window even when it comes a few steps earlier.

Degenerate windows give ``order = None`` with a ``reason``: no finite jump in one of the
runs, or both largest jumps below :data:`JUMP_FLOOR` (the command sits still: there is no
jump to refine), or J(dt/2) = 0 < J(dt) (the order would be infinite).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from analyzer.metrics.common import TIME_TOL, finite, json_float
from analyzer.metrics.continuity import EventWindow, command_jumps

LEAD_S = 0.05  # s, the windows start this much before the event for both runs
JUMP_FLOOR = 1e-12  # command unit: both jumps below this = nothing to refine


def window_jump(t: np.ndarray, u: np.ndarray, start: float, end: float) -> float | None:
    """Largest finite jump ``‖u_k − u_{k−1}‖∞`` whose step ``[t_{k−1}, t_k]`` overlaps
    ``[start, end]`` (s); None when there is none.

    Args:
        t: (K,) step times in s.
        u: (K, nq) command (or (K,) for one joint).
        start: window start in s.
        end: window end in s.
    """
    t = np.asarray(t, dtype=float)
    jumps = command_jumps(u)
    mask = (t[1:] >= start - TIME_TOL) & (t[:-1] <= end + TIME_TOL)
    inside = finite(jumps[mask])
    return float(inside.max()) if inside.size else None


def continuity_order(j_coarse: float | None, j_fine: float | None) -> tuple[Any, Any]:
    """(``log2(j_coarse / j_fine)``, reason when None) from the largest jumps at dt and dt/2.

    Args:
        j_coarse: J(dt), the largest jump of the run at dt (command unit).
        j_fine: J(dt/2), the largest jump of the run at dt/2 (same window).
    """
    if j_coarse is None or j_fine is None:
        return None, "no finite jump in the window"
    if max(j_coarse, j_fine) < JUMP_FLOOR:
        return None, f"command constant in the window (jumps < {JUMP_FLOOR:g})"
    if j_fine == 0.0:
        return None, "no jump at dt/2 (order infinite)"
    if j_coarse == 0.0:
        return None, "no jump at dt (order -infinite)"
    return json_float(math.log2(j_coarse / j_fine)), None


def refinement_orders(
    t_coarse: np.ndarray,
    u_coarse: np.ndarray,
    t_fine: np.ndarray,
    u_fine: np.ndarray,
    windows: Sequence[EventWindow],
    lead: float = LEAD_S,
) -> list[dict[str, Any]]:
    """``continuity.order`` of every event window from the runs at dt and dt/2.

    Args:
        t_coarse, u_coarse: step times (s) and command of the run at dt.
        t_fine, u_fine: the same of the run at dt/2.
        windows: event windows of the run at dt (:func:`analyzer.metrics.event_windows`).
        lead: s by which each window starts before its event (see the module docstring).

    Returns:
        One dict per window: ``t, window_end, kind, jump_dt, jump_dt2, order, reason``.
    """
    out = []
    for w in windows:
        start = w.t - lead
        j_c = window_jump(t_coarse, u_coarse, start, w.window_end)
        j_f = window_jump(t_fine, u_fine, start, w.window_end)
        order, reason = continuity_order(j_c, j_f)
        out.append(
            {
                "t": json_float(w.t),
                "window_end": json_float(w.window_end),
                "kind": w.kind,
                "jump_dt": json_float(j_c),
                "jump_dt2": json_float(j_f),
                "order": order,
                "reason": reason,
            }
        )
    return out


def windows_from_events(events: Sequence[dict[str, Any]]) -> list[EventWindow]:
    """The :class:`EventWindow` of each ``continuity.events`` entry of a metrics dict."""
    return [
        EventWindow(
            float(e["t"]),
            float(e["t"]) + float(e["duration"]),
            float(e["window_end"]),
            str(e["kind"]),
            str(e["label"]),
            not set(str(e["kind"]).split("+")) <= {"activation", "deactivation"},
        )
        for e in events
    ]
