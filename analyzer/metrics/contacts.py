"""Contact metrics of a run with contact tasks (``/analyzer/contacts``).

``dynamics_residual_max``: the largest ``‖M v̇ + h − Sᵀ τ − Σ Jᵀ f‖∞`` over the solved
steps (N or N m; the loop computes it per step with the task Function's M, h and
Jacobians, :mod:`analyzer.simulation.contact_columns`); ``contacts.<name>``: per contact,
``friction_margin_min`` (the smallest ``μ n·f − ‖f_t‖`` over the steps where it is
active, N; ≥ 0 inside the friction cone), ``normal_force_min`` / ``normal_force_max``
(world z component, N) and ``active_steps``. None where no step gives a number.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from analyzer.metrics.common import json_float


def _extreme(values: np.ndarray, pick: Any) -> float | None:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return json_float(float(pick(v))) if v.size else None


def contact_metrics(run: Any) -> dict[str, Any] | None:
    """The contact metrics of ``run`` (an :class:`analyzer.log.RunData`), None without
    contacts (the key is then absent from ``metrics.json``)."""
    contacts = getattr(run, "contacts", None) or {}
    if not contacts:
        return None
    residual = getattr(run, "dynamics_residual", None)
    out: dict[str, Any] = {
        "dynamics_residual_max": None if residual is None else _extreme(residual, np.max),
        "contacts": {},
    }
    for name, c in contacts.items():
        fz = np.where(c.active, c.force[:, 2], np.nan)
        out["contacts"][name] = {
            "friction_margin_min": _extreme(c.friction_margin, np.min),
            "normal_force_min": _extreme(fz, np.min),
            "normal_force_max": _extreme(fz, np.max),
            "active_steps": int(np.count_nonzero(c.active)),
        }
    return out
