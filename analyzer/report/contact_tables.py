"""The contact-transition sections of REPORT.md (issue 23): per case of each family of
runs that differ only by their contact transition (:mod:`.contacts`), the force and
torque jumps, their step refinement orders, the margins, and the QPs per step.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from analyzer.report.cells import NONE, fmt, section, span, transition_timing_cells
from analyzer.report.contacts import contact_events, contact_figure_path, moved_contacts

CONTACTS_HEADER = (
    "case",
    "method",
    "moved contact",
    "max force jump in the windows [N]",
    "max τ jump in the windows [N m]",
    "force order (min–max)",
    "τ order (min–max)",
    "friction margin min [N]",
    "support margin min [m]",
    "dynamics residual max [N, N m]",
    "figure",
)


def order_range(entries: Sequence[Mapping[str, Any]] | None) -> str:
    """``min–max`` of the ``order`` of refinement entries (one number when they agree);
    :data:`NONE` without an entry with an order (not refined, or no window)."""
    orders = [e["order"] for e in entries or () if e.get("order") is not None]
    return span(min(orders), max(orders), fmt) if orders else NONE


def _per_contact(moved: Sequence[str], cell: Any) -> str:
    """``cell(c)`` of the one moved contact, or ``c: cell(c)`` of each, ``; ``-joined."""
    if len(moved) == 1:
        return cell(moved[0])
    return "; ".join(f"{c}: {cell(c)}" for c in moved) or NONE


def _lowest_friction_margin(contacts: Mapping[str, Mapping[str, Any]]) -> str:
    margins = [
        (c["friction_margin_min"], name)
        for name, c in contacts.items()
        if c.get("friction_margin_min") is not None
    ]
    if not margins:
        return NONE
    margin, name = min(margins)
    return f"{fmt(margin)} ({name})"


def contact_row(name: str, m: Mapping[str, Any], figure: str) -> list[str]:
    """The "Contact transitions" row of the run ``name`` (its metrics ``m``; ``figure``:
    the family figure's link target)."""
    moved = moved_contacts(m)
    contacts = m["contacts"]["contacts"]
    cont = m["continuity"]
    ref = cont.get("refinement") or {}
    tau_jumps = [e["max_jump"] for e in cont.get("events", []) if e.get("max_jump") is not None]
    return [
        name,
        m["case"]["transition"],
        ", ".join(moved) or NONE,
        _per_contact(moved, lambda c: fmt(contacts[c]["max_force_jump"]["inside"])),
        fmt(max(tau_jumps) if tau_jumps else None),
        _per_contact(moved, lambda c: order_range((ref.get("contacts") or {}).get(c))),
        order_range(ref.get("events")) if ref else NONE,
        _lowest_friction_margin(contacts),
        fmt(m["contacts"].get("support_margin_min")),
        fmt(m["contacts"].get("dynamics_residual_max")),
        f"[figure]({figure})",
    ]


def contacts_section(families: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> list[str]:
    intro = (
        "Runs that differ only by their contact transition (`abrupt`: the contact's force "
        "appears or vanishes in one step; `force_ramp`: TSID's ramp of the upper bound of "
        "a removed contact's normal force; `hqp`: Kim 2019's eq. (11) on the contact, "
        "`analyzer/controllers/hqp/contact_transitions.py`), grouped by the case name "
        "without its transition (`analyzer/report/contacts.py`). The moved contact is the "
        "one a schedule event inserts or removes. Jumps are the largest per-step "
        "‖x_k − x_{k−1}‖∞ inside the event windows of the run (`contacts.<c>.max_force_jump."
        "inside`, world axes; τ: `continuity.events`, actuated torques); the orders are "
        "those of the step refinement over every window (force: `continuity.refinement."
        "contacts`; τ: `continuity.refinement.events`; "
        f"{NONE}: not refined). The friction margin μ n·f − ‖f_t‖ is the lowest of every "
        "contact over its active steps (the contact named), the support margin the CoM's "
        "distance to the support polygon's boundary (> 0 inside), the dynamics residual "
        "‖M v̇ + h − Sᵀ τ − Σ Jᵀ f‖∞. Figures: the normal forces of each family, one panel "
        "per contact event."
    )
    rows = [
        contact_row(name, m, contact_figure_path(stem))
        for stem, runs in families.items()
        for name, m in runs.items()
    ]
    return section("Contact transitions", [intro], CONTACTS_HEADER, rows)


CONTACT_TIMING_HEADER = (
    "case",
    "method",
    "contact events",
    "QPs/step in contact transitions",
    "QPs/step over the run",
    "steps in transition",
    "median in transition [ms]",
    "median without [ms]",
    "ratio",
)


def _qp_range(lows: Sequence[Any], highs: Sequence[Any]) -> str:
    """``min(lows)–max(highs)`` of the counts that are not None (one number when they
    agree), :data:`NONE` without any."""
    lows, highs = [x for x in lows if x is not None], [x for x in highs if x is not None]
    return span(min(lows), max(highs)) if lows else NONE


def contact_timing_row(name: str, m: Mapping[str, Any]) -> list[str]:
    """The QP and step-time row of the run ``name`` (its metrics ``m``)."""
    events = contact_events(m)
    tim = m["timing"]
    return [
        name,
        m["case"]["transition"],
        ", ".join(f"{e['kind']} at {e['t']:g} s" for e in events) or NONE,
        _qp_range([e["qp_count_min"] for e in events], [e["qp_count_max"] for e in events]),
        _qp_range([tim.get("qp_count_min")], [tim.get("qp_count_max")]),
        *transition_timing_cells(tim),
    ]


def contact_timing_section(
    families: Mapping[str, Mapping[str, Mapping[str, Any]]],
) -> list[str]:
    intro = (
        "The QPs per step logged while a schedule event that inserts or removes a contact "
        "is in progress (`schedule_events`), beside the range over every step of the run "
        "(`timing.qp_count_min/max`: `metrics.json` holds no count of the steps outside "
        "the events); the step "
        "times as in the table of Kim 2019 above (`timing.transition`: the steps of every "
        "event, contact and task phases, over the other steps of the same run)."
    )
    rows = [contact_timing_row(name, m) for runs in families.values() for name, m in runs.items()]
    title = "QPs and step time with a contact transition in progress"
    return section(title, [intro], CONTACT_TIMING_HEADER, rows)
