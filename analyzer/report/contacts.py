"""Families of contact-transition cases: what ``REPORT.md``'s contact tables and figures
compare.

A *contact family* is a set of at least two runs with contacts (a ``contacts`` entry in
their ``metrics.json``) that differ only by their contact transition: each run's
``case.transition`` is one of :data:`TRANSITIONS`, its name is the family's stem followed
by ``_<transition>`` (``solo12_lift_foot_hqp`` -> ``solo12_lift_foot``), and the robot, the
controller and the control level are the same. Nothing names the shipped cases: the
families come from the metrics alone (:func:`contact_families`).

A run's *moved contacts* are the contact tasks that a schedule event inserts or removes
(:func:`moved_contacts`, from ``schedule_events``), and its *contact events* the schedule
events that do (:func:`contact_events`). The figure of a family (:func:`contact_figure_path`
under the results folder) is drawn from the runs' logs by
:func:`analyzer.report.contact_figures.contact_transition_figure` (:func:`write_contact_figures`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

TRANSITIONS = ("abrupt", "force_ramp", "hqp")
"""The contact transitions a family compares, in the order of its rows and curves."""

CONTACT_FIGURE_DIR = "contact_transitions"
"""Folder of the family figures, under the results folder."""


def family_stem(name: str, metrics: Mapping[str, Any]) -> str | None:
    """The family stem of the run ``name``: its name without ``_<transition>``, or None
    when the run has no contacts, another transition, or a name without that suffix."""
    transition = metrics.get("case", {}).get("transition")
    if not metrics.get("contacts") or transition not in TRANSITIONS:
        return None
    suffix = f"_{transition}"
    return name[: -len(suffix)] if name.endswith(suffix) and len(name) > len(suffix) else None


def _family_key(name: str, metrics: Mapping[str, Any]) -> tuple[str, ...] | None:
    stem = family_stem(name, metrics)
    if stem is None:
        return None
    case = metrics["case"]
    return (stem, *(str(case.get(k)) for k in ("robot", "controller", "level")))


def contact_families(
    metrics: Mapping[str, Mapping[str, Any]],
) -> dict[str, dict[str, Mapping[str, Any]]]:
    """Family stem -> {run name: metrics} of every contact family of ``metrics``.

    The families are in the order of their first run in ``metrics``, their runs in the
    order of :data:`TRANSITIONS`; a group of one run is no family (nothing to compare).
    The stem names one family: the run names are unique, so of the groups sharing a
    stem (other robot, controller or level) at most one has two runs.
    """
    groups: dict[tuple[str, ...], dict[str, Mapping[str, Any]]] = {}
    for name, m in metrics.items():
        key = _family_key(name, m)
        if key is not None:
            groups.setdefault(key, {})[name] = m
    return {
        key[0]: dict(sorted(runs.items(), key=lambda nm: TRANSITIONS.index(_transition(nm[1]))))
        for key, runs in groups.items()
        if len(runs) > 1
    }


def _transition(metrics: Mapping[str, Any]) -> str:
    return str(metrics["case"]["transition"])


def _tasks(stack: Sequence[Sequence[str]]) -> set[str]:
    return {task for level in stack for task in level}


def contact_names(metrics: Mapping[str, Any]) -> tuple[str, ...]:
    """The contact tasks of a run (``contacts.contacts``), in the metrics' order."""
    return tuple((metrics.get("contacts") or {}).get("contacts", {}))


def contact_events(metrics: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The ``schedule_events`` that insert or remove a contact task."""
    names = set(contact_names(metrics))
    return [
        e
        for e in metrics.get("schedule_events", [])
        if _tasks(e["old"]) & names != _tasks(e["new"]) & names
    ]


def moved_contacts(metrics: Mapping[str, Any]) -> tuple[str, ...]:
    """The contact tasks a schedule event inserts or removes, in the metrics' order."""
    moved = set()
    for e in contact_events(metrics):
        moved |= _tasks(e["old"]) ^ _tasks(e["new"])
    return tuple(c for c in contact_names(metrics) if c in moved)


def contact_figure_path(stem: str) -> str:
    """The family figure's path relative to the results folder (a POSIX path, as in
    ``REPORT.md``'s links)."""
    return f"{CONTACT_FIGURE_DIR}/{stem}.png"


def write_contact_figures(out_root: Path, metrics: Mapping[str, Mapping[str, Any]]) -> list[Path]:
    """Draw the figure of every contact family of the runs ``metrics`` (run name ->
    metrics) from their logs ``out_root/<name>/run.mcap``, at
    ``out_root/``:func:`contact_figure_path`.

    Returns:
        The written files.
    """
    from analyzer.log import read_run
    from analyzer.report.contact_figures import contact_transition_figure

    out_root = Path(out_root)
    paths = []
    for stem, runs in contact_families(metrics).items():
        logs = {_transition(m): read_run(out_root / n / "run.mcap") for n, m in runs.items()}
        path = out_root / contact_figure_path(stem)
        path.parent.mkdir(parents=True, exist_ok=True)
        paths.append(contact_transition_figure(stem, logs, path))
    return paths
