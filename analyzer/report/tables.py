"""Text views of metrics: side-by-side Markdown table and the end-of-run summary.

Markdown tables are written by :func:`analyzer.report.markdown.table` (the one writer);
:func:`text_table` is the plain-text one of the terminal.

Both read the same row definitions (:data:`ROWS`), so a metric added there shows up in
both. Missing or None values print as ``-`` (e.g. a ratio without events).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from analyzer.report.markdown import table

MISSING = "-"


def text_table(header: Sequence[str], rows: Sequence[Sequence[str]], indent: str = "") -> str:
    """Plain-text table: left-aligned columns two spaces apart, a header and a rule.

    The last column is not padded (long descriptions run on without trailing blanks).
    """
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]

    def line(cells: Sequence[str]) -> str:
        padded = [f"{c!s:<{w}}" for c, w in zip(cells[:-1], widths[:-1], strict=True)]
        return (indent + "  ".join([*padded, str(cells[-1])])).rstrip()

    rule = ["-" * w for w in widths[:-1]] + ["-" * len(str(header[-1]))]
    return "\n".join([line(header), line(rule), *(line(r) for r in rows)]) + "\n"


def _get(m: Mapping[str, Any], *keys: str) -> Any:
    """``m[k0][k1]...`` or None when any level is missing."""
    for k in keys:
        if not isinstance(m, Mapping) or k not in m:
            return None
        m = m[k]
    return m


def format_number(x: Any, spec: str = ".4g", scale: float | None = None) -> str:
    if x is None:
        return MISSING
    if isinstance(x, bool | str):
        return str(x)
    return format(x if scale is None else x * scale, spec)


def worst_priority_violation(m: Mapping[str, Any]) -> tuple[str, float] | None:
    """(task, max violation) of the task with the largest ``priority_violation.max``."""
    pv = _get(m, "priority_violation") or {}
    values = [(name, v["max"]) for name, v in pv.items() if v.get("max") is not None]
    return max(values, key=lambda nv: nv[1]) if values else None


def _violation(m: Mapping[str, Any]) -> str:
    worst = worst_priority_violation(m)
    return MISSING if worst is None else f"{worst[1]:.3g} ({worst[0]})"


SOLVE_UNITS = {"hqp": "QPs"}
"""What a controller's ``qp_count`` counts, by controller; the pseudo-inverse family
(``idv``, ``continuous_inverse``, ``null_space``, ...) solves no QP: it counts cascades."""


def _solve_range(m: Mapping[str, Any]) -> str:
    """The range of ``qp_count`` with what it counts (QPs for HQP, pseudo-inverse cascades
    for the others; bare when the metrics do not name the controller)."""
    lo, hi = _get(m, "timing", "qp_count_min"), _get(m, "timing", "qp_count_max")
    if lo is None:
        return MISSING
    controller = _get(m, "case", "controller")
    unit = "" if not controller else SOLVE_UNITS.get(controller, "cascades")
    return f"{lo}-{hi} {unit}".rstrip()


def _ratio(m: Mapping[str, Any]) -> str:
    r = _get(m, "continuity", "jump_ratio")
    if r is None:
        reason = _get(m, "continuity", "jump_ratio_reason")
        return f"{MISSING} ({reason})" if reason else MISSING
    return f"{r:.3g}"


def _max_jump(m: Mapping[str, Any]) -> str:
    j, t = _get(m, "continuity", "max_command_jump"), _get(m, "continuity", "max_command_jump_t")
    return MISSING if j is None else f"{j:.4g} at {t:.4g} s"


def _retries(m: Mapping[str, Any]) -> str:
    count, recovered = _get(m, "qp_retries", "count"), _get(m, "qp_retries", "recovered")
    if not count:
        return format_number(count, "d")  # 0, or missing in metrics written before them
    return f"{count} ({recovered} recovered)"


def _events(m: Mapping[str, Any]) -> str:
    events = _get(m, "continuity", "events")
    if events is None:
        return MISSING
    kinds = ", ".join(e["kind"] for e in events)
    return f"{len(events)} ({kinds})" if events else "0"


ROWS: list[tuple[str, Callable[[Mapping[str, Any]], str]]] = [
    ("steps", lambda m: format_number(_get(m, "steps"), "d")),
    ("failed steps", lambda m: format_number(_get(m, "failed_steps", "count"), "d")),
    ("cold QP retries", _retries),
    ("events", _events),
    ("jump ratio", _ratio),
    ("max command jump", _max_jump),
    ("max priority violation", _violation),
    ("median step time [µs]", lambda m: format_number(_get(m, "timing", "median_s"), ".1f", 1e6)),
    ("p99 step time [µs]", lambda m: format_number(_get(m, "timing", "p99_s"), ".1f", 1e6)),
    ("solves per step", _solve_range),
]
"""(label, formatter of a metrics dict) of each row."""


def compare_table(metrics_by_name: Mapping[str, Mapping[str, Any]]) -> str:
    """A Markdown table with one column per run and one row per key metric.

    Args:
        metrics_by_name: run label -> metrics dict (:func:`analyzer.metrics.compute_metrics`).
    """
    names = list(metrics_by_name)
    rows = [[label, *(cell(metrics_by_name[n]) for n in names)] for label, cell in ROWS]
    return table(["metric", *names], rows)


def format_metrics_summary(metrics: Mapping[str, Any]) -> str:
    """Plain-text summary of one run's metrics (one ``label: value`` line per row)."""
    width = max(len(label) for label, _ in ROWS)
    head = _get(metrics, "name")
    lines = [f"{head}:"] if head else []
    lines += [f"  {label:<{width}}  {cell(metrics)}" for label, cell in ROWS]
    return "\n".join(lines) + "\n"
