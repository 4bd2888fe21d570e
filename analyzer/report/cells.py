"""The cells and sections of REPORT.md: how a value prints, and one titled table.

Shared by :mod:`.reproduction` (the report) and :mod:`.contact_tables` (its
contact-transition sections).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from analyzer.report.markdown import table

NONE = "–"
"""What a missing value prints as."""


def fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(fmt(v) for v in value) + "]"
    if value is None:
        return NONE
    return str(value)


def section(
    title: str, text: Sequence[str], header: Sequence[str], rows: list[list[Any]]
) -> list[str]:
    """``## title``, its paragraphs (``text``), the table and a blank line, as lines."""
    intro = [line for paragraph in text for line in (paragraph, "")]
    return [f"## {title}", "", *intro, *table(header, rows).splitlines(), ""]


def ms(x: Any) -> str:
    return NONE if x is None else f"{1e3 * x:.3f}"


def transition_timing_cells(timing: Mapping[str, Any]) -> list[Any]:
    """The cells of ``timing.transition`` (steps in transition, median step time in and
    out of transitions in ms, their ratio or the reason it has none), as the report's
    timing tables print them."""
    tr = timing.get("transition") or {}
    ratio = tr.get("ratio")
    return [
        tr.get("steps_in", NONE),
        ms(tr.get("median_in_s")),
        ms(tr.get("median_out_s")),
        fmt(ratio) if ratio is not None else f"{NONE} ({tr.get('reason')})",
    ]


def span(lo: Any, hi: Any, show: Any = str) -> str:
    """``lo–hi`` as ``show`` prints them, one number when both print the same."""
    a, b = show(lo), show(hi)
    return a if a == b else f"{a}–{b}"
