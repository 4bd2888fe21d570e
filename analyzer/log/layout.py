"""Foxglove layouts: the static one shipped in the package and a run's own.

The static layout (``analyzer/data/layout.json``, :data:`STATIC_LAYOUT`) shows what every
run logs (3D view, command, activations, task errors, step time, events, raw tasks). A
run with contacts gets its own layout, ``layout.json`` next to its ``run.mcap``
(:func:`write_run_layout`): the static one plus a plot of each contact's normal force,
whose series name the case's contacts, so it cannot be static. A contact's series is the
message path ``/analyzer/contacts.contacts[:]{name=="<name>"}.force[2]`` (Foxglove's
filter of an array's elements by a field's value, then the z component of the force,
world axes, N: the normal force of a contact on flat ground).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from analyzer.fileio import atomic_write_text
from analyzer.log.schemas import OPTIONAL_TOPICS

STATIC_LAYOUT = Path(__file__).resolve().parents[1] / "data" / "layout.json"
"""The layout shipped in the package (every run's topics)."""

CONTACT_FORCE_PANEL = "Plot!contact_forces"
"""Panel id of the contact normal-force plot of a run's layout."""

RUN_LAYOUT = "layout.json"
"""File name of a run's own layout, in its run folder."""


def static_layout() -> dict[str, Any]:
    """The shipped layout (a fresh dict)."""
    return json.loads(STATIC_LAYOUT.read_text())


def normal_force_path(name: str) -> str:
    """The message path of contact ``name``'s force z component (N, world axes); the name
    in single quotes when it holds a double quote (Foxglove's strings have no escapes)."""
    quote = "'" if '"' in name else '"'
    topic = OPTIONAL_TOPICS["contacts"].topic
    return f"{topic}.contacts[:]{{name=={quote}{name}{quote}}}.force[2]"


def contact_force_panel(names: Sequence[str]) -> dict[str, Any]:
    """A Plot panel's configuration: one series per contact, its normal force (N)."""
    return {
        "foxglovePanelTitle": "Contact normal force (f_z, world, N)",
        "paths": [
            {
                "value": normal_force_path(name),
                "enabled": True,
                "timestampMethod": "receiveTime",
                "label": name,
            }
            for name in names
        ],
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "showPlotValuesInLegend": False,
        "isSynced": True,
        "xAxisVal": "timestamp",
        "sidebarDimension": 240,
    }


def run_layout(contact_names: Sequence[str]) -> dict[str, Any]:
    """The static layout plus, for a run with contacts, the normal-force plot below the
    plots of the right column (a run without contacts: the static layout)."""
    layout = static_layout()
    if not contact_names:
        return layout
    layout["configById"][CONTACT_FORCE_PANEL] = contact_force_panel(contact_names)
    right = layout["layout"]["second"]
    layout["layout"]["second"] = {
        "direction": "column",
        "splitPercentage": 75,
        "first": right,
        "second": CONTACT_FORCE_PANEL,
    }
    return layout


def write_run_layout(out_dir: Path, contact_names: Sequence[str]) -> Path | None:
    """Write ``out_dir/layout.json`` (:func:`run_layout`) for a run with contacts and
    return its path; None (nothing written) without contacts."""
    if not contact_names:
        return None
    path = Path(out_dir) / RUN_LAYOUT
    atomic_write_text(path, json.dumps(run_layout(contact_names), indent=1) + "\n")
    return path
