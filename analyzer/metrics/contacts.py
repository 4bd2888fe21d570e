"""Contact metrics of a run with contact tasks (``/analyzer/contacts``).

``dynamics_residual_max``: the largest ``‖M v̇ + h − Sᵀ τ − Σ Jᵀ f‖∞`` over the solved
steps (N or N m; the loop computes it per step with the task Function's M, h and
Jacobians, :mod:`analyzer.simulation.contact_columns`); ``contacts.<name>``: per contact,
``friction_margin_min`` (the smallest ``μ n·f − ‖f_t‖`` over the steps where it is
active, N; ≥ 0 inside the friction cone), ``normal_force_min`` / ``normal_force_max``
(world z component, N), ``active_steps`` and ``max_force_jump``: the largest
``‖f_k − f_{k−1}‖∞`` (N, world axes) ``inside`` and ``outside`` the event windows, with
the times ``inside_t`` / ``outside_t`` of their step ``t_k``, and per window ``events``
(``t``, ``label``, ``max_jump``, ``max_jump_t``, in the order of ``continuity.events``)
(the command jumps' definitions of :mod:`analyzer.metrics.continuity`: a jump with a
failed step's NaN force is ignored; an inactive contact's force is 0, so its removal and
return are jumps);
``support_margin_min`` / ``support_margin_min_t``: the smallest signed distance of the
CoM's ground projection to the support polygon's boundary (m, > 0 inside) and its time,
the static criterion of :mod:`analyzer.metrics.support`. None where no step gives a number.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from analyzer.metrics.common import json_float
from analyzer.metrics.continuity import (
    EventWindow,
    argmax_jump,
    command_jumps,
    event_windows,
    inside_windows,
    jumps_in_window,
)
from analyzer.metrics.support import support_metrics


def _extreme(values: np.ndarray, pick: Any) -> float | None:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return json_float(float(pick(v))) if v.size else None


def max_force_jump(
    t: np.ndarray, force: np.ndarray, windows: Sequence[EventWindow]
) -> dict[str, Any]:
    """The largest force jump inside and outside ``windows`` (see the module definitions).

    Args:
        t: (K,) step times in s.
        force: (K, 3) a contact's logged force in N.
        windows: merged event windows (:func:`~analyzer.metrics.continuity.event_windows`).
    """
    jumps = command_jumps(force)
    inside = inside_windows(t, windows)
    top_in, t_in = argmax_jump(t, jumps, inside)
    top_out, t_out = argmax_jump(t, jumps, ~inside)
    events = []
    for w in windows:
        top, top_t = argmax_jump(t, jumps, jumps_in_window(t, w))
        events.append(
            {"t": json_float(w.t), "label": w.label, "max_jump": top, "max_jump_t": top_t}
        )
    return {
        "inside": top_in,
        "inside_t": t_in,
        "outside": top_out,
        "outside_t": t_out,
        "events": events,
    }


def contact_metrics(
    run: Any, windows: Sequence[EventWindow] | None = None
) -> dict[str, Any] | None:
    """The contact metrics of ``run`` (an :class:`analyzer.log.RunData`), None without
    contacts (the key is then absent from ``metrics.json``).

    Args:
        run: the run's data.
        windows: its merged event windows (computed from ``run`` when None).
    """
    contacts = getattr(run, "contacts", None) or {}
    if not contacts:
        return None
    if windows is None:
        windows = event_windows(run)
    residual = getattr(run, "dynamics_residual", None)
    out: dict[str, Any] = {
        "dynamics_residual_max": None if residual is None else _extreme(residual, np.max),
        **support_metrics(run),
        "contacts": {},
    }
    for name, c in contacts.items():
        fz = np.where(c.active, c.force[:, 2], np.nan)
        out["contacts"][name] = {
            "friction_margin_min": _extreme(c.friction_margin, np.min),
            "normal_force_min": _extreme(fz, np.min),
            "normal_force_max": _extreme(fz, np.max),
            "active_steps": int(np.count_nonzero(c.active)),
            "max_force_jump": max_force_jump(run.t, c.force, windows),
        }
    return out
