"""The contact-transition figure of a family of runs (issue 23): the normal forces of every
contact against time, one panel per contact event, one colour per run (the runs differ
only by their contact transition, :mod:`.contacts`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from analyzer.metrics import EventWindow, event_windows
from analyzer.metrics.common import TIME_TOL
from analyzer.metrics.continuity import merge_windows, schedule_events
from analyzer.report.figures import (
    DPI,
    EVENT_COLOR,
    FIGSIZE,
    LINE_STYLES,
    line_style,
    save_figure,
)

CONTACT_LEAD_S = 0.05  # s shown before each event of a contact-transition figure
CONTACT_PANEL_WIDTH = 3.6  # inches per event panel of a contact-transition figure
CONTACT_LEGEND_WIDTH = 2.5  # inches right of the panels for the legend
THIN_FORCE_LINE = 0.8  # points, the lines of the contacts that do not move


def moved_in_run(run: Any) -> tuple[str, ...]:
    """The contacts of ``run`` whose ``active`` flag or ``activation`` changes, in the
    log's order."""
    return tuple(
        name
        for name, c in run.contacts.items()
        if np.any(np.diff(np.asarray(c.active, dtype=float)))
        or np.any(np.diff(np.nan_to_num(np.asarray(c.activation, dtype=float))))
    )


def _change_times(run: Any, names: Sequence[str]) -> np.ndarray:
    """Times t_k (s) of the steps where a contact of ``names`` changes its ``active`` flag
    or its ``activation`` from step k − 1."""
    changed = np.zeros(max(run.steps - 1, 0), dtype=bool)
    for name in names:
        c = run.contacts[name]
        changed |= np.diff(np.asarray(c.active, dtype=float)) != 0
        changed |= np.diff(np.nan_to_num(np.asarray(c.activation, dtype=float))) != 0
    return np.asarray(run.t, dtype=float)[1:][changed]


def contact_event_windows(runs: Mapping[str, Any]) -> list[EventWindow]:
    """The event windows (:func:`analyzer.metrics.event_windows`) of the runs in which a
    moved contact (:func:`moved_in_run`) changes, merged over the runs (the same entry of
    the schedule makes windows of different lengths with different transitions)."""
    picked = []
    for run in runs.values():
        changes = _change_times(run, moved_in_run(run))
        picked += [
            w
            for w in event_windows(run)
            if np.any((changes >= w.t - TIME_TOL) & (changes <= w.window_end + TIME_TOL))
        ]
    return merge_windows(picked)


def contact_transition_figure(title: str, runs: Mapping[str, Any], path: Path) -> Path:
    """The normal forces (world z, N) of the contacts of ``runs`` against time, one panel
    per contact event (:func:`contact_event_windows`, from :data:`CONTACT_LEAD_S` before
    the event to the window's end), one colour per run.

    The moved contacts (:func:`moved_in_run`) are thick lines (:func:`line_style`), the
    other contacts thin dotted lines of the same colour; grey lines mark the starts of
    the runs' schedule events (both phases of a phased contact entry). Without a contact
    event the one panel shows the whole run.

    Args:
        title: the figure's title (the family's name).
        runs: label (the transition) -> :class:`analyzer.log.RunData` with contacts.
        path: the PNG file.
    """
    spans = [(w.t - CONTACT_LEAD_S, w.window_end) for w in contact_event_windows(runs)]
    if not spans:
        t = [np.asarray(r.t, dtype=float) for r in runs.values()]
        spans = [(min(x[0] for x in t), max(x[-1] for x in t))]
    moved = list(dict.fromkeys(c for run in runs.values() for c in moved_in_run(run)))
    size = (CONTACT_PANEL_WIDTH * len(spans) + CONTACT_LEGEND_WIDTH, FIGSIZE[1])
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    fig.suptitle(
        f"{title}: normal forces\n{', '.join(moved) or 'no moved contact'} thick, "
        "the other contacts thin"
    )
    axes = fig.subplots(1, len(spans), squeeze=False, sharey=True)[0]
    for ax, (start, end) in zip(axes, spans, strict=True):
        _contact_panel(ax, runs, moved, start, end)
    axes[0].set_ylabel("normal force $f_z$ (world) [N]")
    handles, labels = axes[0].get_legend_handles_labels()
    axes[-1].legend(handles, labels, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small")
    return save_figure(fig, path)


def _contact_panel(
    ax: Axes, runs: Mapping[str, Any], moved: Sequence[str], start: float, end: float
) -> None:
    """One panel of :func:`contact_transition_figure`: the runs over [start, end] (s)."""
    starts: set[float] = set()
    for i, (label, run) in enumerate(runs.items()):
        t = np.asarray(run.t, dtype=float)
        sel = (t >= start - TIME_TOL) & (t <= end + TIME_TOL)
        style = line_style(i, len(runs))
        for j, name in enumerate(c for c in moved if c in run.contacts):
            ls = LINE_STYLES[(i + j) % len(LINE_STYLES)]
            fz = run.contacts[name].force[sel, 2]
            ax.plot(t[sel], fz, **{**style, "ls": ls}, label=f"{label}: {name}")
        others = [c for name, c in run.contacts.items() if name not in moved]
        for j, c in enumerate(others):
            other = f"{label}: other contacts" if j == 0 else None
            ax.plot(
                t[sel],
                c.force[sel, 2],
                color=style["color"],
                lw=THIN_FORCE_LINE,
                ls=":",
                label=other,
            )
        starts |= {ev.t for ev in schedule_events(run.case, run.path) if start <= ev.t <= end}
    for k, t0 in enumerate(sorted(starts)):
        label = "schedule event start" if k == 0 else None
        ax.axvline(t0, color=EVENT_COLOR, lw=1.0, ls=(0, (4, 2)), label=label)
    ax.set_xlim(start, end)
    ax.set_title(f"{start + CONTACT_LEAD_S:g}–{end:g} s", fontsize="medium")
    ax.set_xlabel("t [s]")
    ax.grid(True, alpha=0.3)
