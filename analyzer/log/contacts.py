"""The ``/analyzer/contacts`` topic read back: one :class:`ContactSeries` per contact task.

Written by runs with contact tasks only (:data:`analyzer.log.schemas.OPTIONAL_TOPICS`,
:mod:`analyzer.simulation.contact_columns`); ``null`` numbers read back as NaN, a step
without a message (a file cut inside a step) as NaN and inactive, and so do the
``position`` and ``com`` of a file written before they were logged.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True, eq=False)
class ContactSeries:
    """One contact task over the K logged steps (``/analyzer/contacts``).

    Attributes:
        force: (K, 3) force in world axes, N (zeros where inactive, NaN at a failed step).
        torque: (K, 3) a surface contact's torque about the frame origin, N m; None for
            a point contact.
        active: (K,) bool, in the step's stacks.
        activation: (K,) in [0, 1] (the contact transition's; 1 or 0 outside transitions).
        friction_margin: (K,) ``μ n·f − ‖f_t‖`` in N (NaN where inactive).
        position: (K, 3) the contact frame's origin in the world, m (active or not);
            None when not given (NaN when not logged).
    """

    force: np.ndarray
    torque: np.ndarray | None
    active: np.ndarray
    activation: np.ndarray
    friction_margin: np.ndarray
    position: np.ndarray | None = None


def _vectors(rows: Iterable[Any]) -> np.ndarray:
    """(K, 3) from lists of 3 numbers or None (None, or a missing list, -> NaN)."""
    return np.array(
        [[np.nan if x is None else x for x in (r or (None,) * 3)] for r in rows], dtype=float
    ).reshape(-1, 3)


def contact_series(steps: list[dict[str, Any]]) -> dict[str, ContactSeries]:
    """Per-contact arrays from the ``/analyzer/contacts`` message of each step (``{}``
    for a step without one), by contact name in message order."""
    by_step = [{c["name"]: c for c in m.get("contacts", [])} for m in steps]
    names = list(dict.fromkeys(n for s in by_step for n in s))
    out = {}
    for name in names:
        recs = [s.get(name, {}) for s in by_step]
        surface = any("torque" in r for r in recs)
        out[name] = ContactSeries(
            force=_vectors(r.get("force") for r in recs),
            torque=_vectors(r.get("torque") for r in recs) if surface else None,
            active=np.array([bool(r.get("active", False)) for r in recs], dtype=bool),
            activation=np.array([r.get("activation") for r in recs], dtype=float),
            friction_margin=np.array([r.get("friction_margin") for r in recs], dtype=float),
            position=_vectors(r.get("position") for r in recs),
        )
    return out


def com_series(steps: list[dict[str, Any]]) -> np.ndarray:
    """(K, 3) the centre of mass (world, m) from the ``/analyzer/contacts`` message of
    each step (NaN for a step without one or a message without ``com``)."""
    return _vectors(m.get("com") for m in steps)
