"""``SWEEP.md`` and the figures of a sweep, from its rows only.

For each swept key whose values are numbers (at least two distinct), one PNG
``<key>.png`` with one panel per main metric (:data:`analyzer.sweep.derived.MAIN_METRICS`)
that has a number in some row (:func:`shown_metrics`: a sweep without contacts has no
contact force panel) against that key, one line per combination of the other (varying)
keys. An axis is logarithmic when its positive values span a decade or more; the x axis
also when the swept values are a geometric progression (``dt`` halved twice), so a power
law is a line. Each line of a panel has its own colour, hollow marker and dash
(:func:`line_style`), and a panel whose lines draw the same curve (:func:`coinciding`)
says so above it (``idv = hqp = linear (lines coincide)``): methods that give the same
numbers do not hide one another.

``SWEEP.md`` holds the table (swept keys, status, the shown main metrics; every column is
in ``sweep.csv``), the figures and, per line of the largest in-window jump, its log-log
slope (least squares of log jump on log key). On a ``dt`` sweep the slope is about 1 for
a continuous transition (the jump per step shrinks with the period) and about 0 for an
abrupt one. With contacts, the same slopes of the largest contact force jump
(:data:`SLOPE_METRICS`): against a transition duration about −1 for a continuous
transition (the force changes by O(dt / duration) per step) and 0 for a jump that does
not shrink with the duration.
"""

from __future__ import annotations

import itertools
import math
import re
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from analyzer.report.figures import DPI, LINE_STYLES, save_figure
from analyzer.report.markdown import table
from analyzer.report.tables import format_number
from analyzer.sweep.derived import MAIN_METRICS
from analyzer.sweep.spec import SweepSpec, describe, split_key
from analyzer.sweep.table import STATUSES

SLOPE_METRIC = "sweep.window_max_jump"
SLOPE_METRICS: tuple[tuple[str, str], ...] = (
    (
        SLOPE_METRIC,
        "s = 1 on a dt sweep for a continuous transition, 0 for an abrupt one",
    ),
    (
        "sweep.contact_force_jump_max",
        "s = −1 on a duration sweep for a continuous transition, 0 for a jump that does "
        "not shrink with the duration",
    ),
)
"""The metrics whose log-log slope against each figure's key ``SWEEP.md`` lists (those
shown, :func:`shown_metrics`): (column, reading of the slope)."""
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
"""Marker of each line of a panel (hollow, so markers at the same point all show)."""
COINCIDE_TOL = 0.01
"""Two lines coincide when every y differs by at most this fraction of the panel's y span
(of log10 y on a log axis): about two pixels of a 2.6-inch panel at 120 dpi."""


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


def shown_metrics(rows: Sequence[Mapping[str, Any]]) -> tuple[tuple[str, str], ...]:
    """The main metrics (:data:`MAIN_METRICS`) with a finite number in at least one row;
    all of them when none has one (every panel then says "no values")."""
    shown = tuple(
        (m, label) for m, label in MAIN_METRICS if any(_number(r.get(m)) is not None for r in rows)
    )
    return shown or MAIN_METRICS


def numeric_keys(keys: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The swept keys whose values are all numbers, with at least two distinct values."""
    out = []
    for k in keys:
        values = [_number(r.get(k)) for r in rows]
        if values and None not in values and len(set(values)) >= 2:
            out.append(k)
    return out


def spans_decade(values: Sequence[float]) -> bool:
    """True when the positive finite ``values`` span a factor of 10 or more."""
    pos = [v for v in values if v is not None and v > 0 and math.isfinite(v)]
    return len(pos) >= 2 and max(pos) / min(pos) >= 10.0 - 1e-9


def geometric(values: Sequence[float]) -> bool:
    """True for >= 3 distinct positive values in a constant ratio (a grid halved twice, ...)."""
    xs = sorted({v for v in values if v is not None})
    if len(xs) < 3 or xs[0] <= 0:
        return False
    ratios = [b / a for a, b in itertools.pairwise(xs)]
    return all(abs(r / ratios[0] - 1.0) < 1e-6 for r in ratios)


def lines(
    key: str,
    keys: Sequence[str],
    rows: Sequence[Mapping[str, Any]],
    metric: str,
    partners: Sequence[str] = (),
) -> dict[str, tuple[list[float], list[float]]]:
    """Label of the other keys' values -> (x, y) sorted by x, ok rows with a number only.

    ``partners``: keys zipped with ``key`` (they vary with it, so they label no line).
    """
    out: dict[str, tuple[list[float], list[float]]] = {}
    others = [k for k in keys if k != key and k not in partners]
    varying = [k for k in others if len({repr(r.get(k)) for r in rows}) > 1]
    for r in rows:
        y = _number(r.get(metric))
        if r.get("status") != "ok" or y is None:
            continue
        label = describe({k: r.get(k) for k in varying}) or "all"
        xs, ys = out.setdefault(label, ([], []))
        xs.append(float(r[key]))
        ys.append(y)
    for label, (xs, ys) in out.items():
        order = np.argsort(xs)
        out[label] = ([xs[i] for i in order], [ys[i] for i in order])
    return out


def loglog_slope(xs: Sequence[float], ys: Sequence[float]) -> float | None:
    """Least-squares slope of log y on log x (None with fewer than 2 positive points)."""
    pts = [(x, y) for x, y in zip(xs, ys, strict=True) if x > 0 and y > 0]
    if len(pts) < 2 or len({x for x, _ in pts}) < 2:
        return None
    lx, ly = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(lx, ly, 1)[0])


def file_stem(key: str) -> str:
    """A file name for a key (``schedule.1.duration`` -> ``schedule.1.duration``; ``*`` -> all)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", key.replace("*", "all"))


def line_style(index: int) -> dict[str, Any]:
    """Matplotlib style of a panel's ``index``-th line: its own hollow marker and dash
    (cycled), so lines drawn on top of each other stay visible."""
    return {
        "marker": MARKERS[index % len(MARKERS)],
        "ls": LINE_STYLES[index % len(LINE_STYLES)],
        "ms": 5,
        "mfc": "none",
    }


def coinciding(
    data: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    *,
    log: bool = False,
    tol: float = COINCIDE_TOL,
) -> list[tuple[str, ...]]:
    """The groups of lines of one panel that draw the same curve, in drawing order.

    Two lines coincide when they have the same x values and every y differs by at most
    ``tol`` times the y span of the whole panel (all lines; on a log axis, ``log``, the
    span and the differences are of log10 y, and a value <= 0, which is not drawn, only
    matches another such value). A line joins the first group whose first line it
    coincides with.

    Args:
        data: label -> (x, y) of each line (:func:`lines`).

    Returns:
        The groups of two or more labels; [] when no two lines coincide.
    """

    def drawn(ys: Sequence[float]) -> np.ndarray:
        y = np.asarray(ys, dtype=float)
        if not log:
            return y
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(y > 0, np.log10(np.where(y > 0, y, 1.0)), np.nan)

    curves = {name: (np.asarray(xs, dtype=float), drawn(ys)) for name, (xs, ys) in data.items()}
    finite = [v for _, y in curves.values() for v in y if np.isfinite(v)]
    span = max(finite) - min(finite) if finite else 0.0

    def same(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> bool:
        (xa, ya), (xb, yb) = a, b
        if xa.shape != xb.shape or not np.allclose(xa, xb, rtol=1e-12, atol=0.0):
            return False
        both_missing = np.isnan(ya) & np.isnan(yb)
        close = np.abs(ya - yb) <= tol * span
        return bool(np.all(both_missing | close))

    groups: list[list[str]] = []
    for name, curve in curves.items():
        group = next((g for g in groups if same(curves[g[0]], curve)), None)
        if group is None:
            groups.append([name])
        else:
            group.append(name)
    return [tuple(g) for g in groups if len(g) > 1]


def short_labels(labels: Sequence[str]) -> dict[str, str]:
    """Label -> its values alone (``controller=idv, transition=idv`` -> ``idv``; distinct
    values joined by ``/``), or the label itself when two labels would read the same."""
    short = {}
    for label in labels:
        values = [part.split("=", 1)[-1] for part in label.split(", ")]
        short[label] = "/".join(dict.fromkeys(values))
    return short if len(set(short.values())) == len(short) else {lb: lb for lb in labels}


def coincidence_note(groups: Sequence[Sequence[str]], names: Mapping[str, str]) -> str:
    """The panel note of :func:`coinciding`'s groups (one line each, lines named by
    ``names``: label -> name), ``""`` when no lines coincide."""
    return "\n".join(" = ".join(names[g] for g in group) + " (lines coincide)" for group in groups)


def key_figure(
    key: str,
    keys: Sequence[str],
    rows: Sequence[Mapping[str, Any]],
    path: Path,
    title: str,
    partners: Sequence[str] = (),
) -> Path:
    """The shown main metrics (:func:`shown_metrics`) against ``key`` (one panel each), one
    line per other combination."""
    metrics = shown_metrics(rows)
    n = len(metrics)
    fig = Figure(figsize=(11.0, 2.6 * math.ceil(n / 2) + 0.6), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    fig.suptitle(title)
    xs_all = [float(r[key]) for r in rows]
    for i, (metric, label) in enumerate(metrics):
        ax = fig.add_subplot(math.ceil(n / 2), 2, i + 1)
        ax.grid(True, alpha=0.3, which="both")
        data = lines(key, keys, rows, metric, partners)
        log_y = spans_decade([y for _, ys in data.values() for y in ys])
        for j, (name, (xs, ys)) in enumerate(data.items()):
            ax.plot(xs, ys, label=name, **line_style(j))
        ax.set_xlabel(key)
        ax.set_ylabel(label, fontsize=8)
        if spans_decade(xs_all) or geometric(xs_all):
            ax.set_xscale("log")
        if log_y:
            ax.set_yscale("log")
        if not data:
            ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)
        note = coincidence_note(coinciding(data, log=log_y), short_labels(list(data)))
        if note:
            ax.set_title(note, fontsize=7, loc="left")
        if i == 0 and 1 < len(data) <= 12:
            ax.legend(fontsize=7)
    return save_figure(fig, path)


def _table(keys: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> list[str]:
    metrics = [m for m, _ in shown_metrics(rows)]
    head = ["run", *keys, "status", *metrics, "failed_steps.count"]
    cells = []
    for r in rows:
        row = [str(r.get("run"))]
        row += [describe({k: r.get(k)}).split("=", 1)[1] for k in keys]
        status = str(r.get("status"))
        row.append(status if status == "ok" else f"{status}: {r.get('error', '')}")
        row += [format_number(r.get(m)) for m in [*metrics, "failed_steps.count"]]
        cells.append(row)
    return table([f"`{h}`" for h in head], cells).splitlines()


def _slope_table(
    key: str,
    keys: Sequence[str],
    rows: Sequence[Mapping[str, Any]],
    metric: str,
    reading: str,
    partners: Sequence[str],
) -> list[str]:
    """The ``SWEEP.md`` lines of the log-log slope of ``metric`` against ``key``, per line."""
    slopes = {
        name: loglog_slope(xs, ys)
        for name, (xs, ys) in lines(key, keys, rows, metric, partners).items()
    }
    return [
        f"Log-log slope s of `{metric}` against `{key}` (jump ∝ `{key}`^s: {reading}):",
        "",
        *table(
            ["line", "slope"], [[name, format_number(s, ".3f")] for name, s in slopes.items()]
        ).splitlines(),
    ]


def write_report(sweep_dir: Path, spec: SweepSpec, rows: Sequence[Mapping[str, Any]]) -> list[Path]:
    """Write the figures and ``SWEEP.md`` of a finished sweep; returns the files written."""
    keys = spec.keys
    counts = Counter(str(r.get("status")) for r in rows)
    tally = ", ".join(f"{counts.get(s, 0)} {s}" for s in STATUSES)
    written: list[Path] = []
    text = [
        f"# Sweep `{spec.name}`",
        "",
        f"Case `{spec.case.name}` ({spec.case.description or 'no description'}); "
        + (f"sweep file `{spec.file.name}`; " if spec.file else "")
        + f"{len(rows)} runs: {tally} (`status`: `analyzer.sweep.table.run_status`; "
        + "the figures draw the `ok` rows).",
        "",
        "Grid (Cartesian product; keys joined by commas vary together):",
        "",
        *[
            f"- `{k}` = {', '.join(describe({k: v}).split('=', 1)[1] for v in vs)}"
            for k, vs in spec.grid.items()
        ],
        "",
        "Every column (all scalars of each run's `metrics.json`) is in `sweep.csv` / "
        "`sweep.json`; the definitions of the `sweep.*` columns are in "
        "`analyzer/sweep/derived.py`.",
        "",
        "## Table",
        "",
        *_table(keys, rows),
    ]
    groups = [split_key(gk) for gk in spec.grid]
    plotted: set[str] = set()
    for key in numeric_keys(keys, rows):
        partners = next(g for g in groups if key in g)
        if plotted & set(partners):
            continue  # one figure per zipped group: its keys vary together
        plotted.add(key)
        path = key_figure(key, keys, rows, sweep_dir / f"{file_stem(key)}.png", spec.name, partners)
        written.append(path)
        text += ["", f"## Against `{key}`", "", f"![{key}]({path.name})", ""]
        shown = {m for m, _ in shown_metrics(rows)}
        slope_metrics = [(m, r) for m, r in SLOPE_METRICS if m == SLOPE_METRIC or m in shown]
        for i, (metric, reading) in enumerate(slope_metrics):
            text += [""] if i else []
            text += _slope_table(key, keys, rows, metric, reading, partners)
    md = sweep_dir / "SWEEP.md"
    md.write_text("\n".join(text) + "\n", encoding="utf-8")
    return [*written, md]
