"""PNG figures of one run (matplotlib, Agg, no pyplot global state).

Every time plot marks the event windows of :func:`analyzer.metrics.event_windows`: a
vertical line at each event start and a shaded band over the window (event + margin),
both in the legend. Curves are labelled with the joint names when the log records them
(:attr:`analyzer.log.RunData.joint_names`), and overlapping curves stay distinguishable:
each has its own colour and line style, and earlier curves are drawn wider, so a curve
hidden under a later one shows as a coloured rim. timing.png scales its y-axis to the
steady signal (:func:`timing_limit`) and marks the clipped steps (first calls).

Long runs: a time curve of more than :data:`MAX_DRAWN_POINTS` samples is drawn through its
per-bin envelope (:func:`envelope`: first, lowest, highest and last sample of each of
``MAX_DRAWN_POINTS / 4`` bins, more bins than the figure has pixel columns), which draws
the same picture — every peak and jump stays — at a fraction of matplotlib's cost. The
legend of a time plot sits right of its axes: the curves span the whole width, and
matplotlib's ``loc="best"`` search costs time in the number of samples (the figures of
a 56 001-step run took 6 s with the full curves and that search, 2.3 s now, measured).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from analyzer.metrics import MARGIN_S, EventWindow, event_windows

COMMAND_UNITS = {
    "velocity": r"$\dot q$ [rad/s]",
    "acceleration": r"$\ddot q$ [rad/s$^2$]",
    "torque": r"$\tau$ [N m]",
}
"""Axis label of the logged command by control level (see controllers.base)."""

FIGSIZE = (8.0, 4.5)  # inches
DPI = 120
LOG_SCALE_DECADES = 2.0  # error plots switch to a log scale beyond this range
EVENT_COLOR = "0.35"  # grey
LINE_STYLES = ("-", "--", "-.", ":")  # cycled with the 10 colours of the default cycle
WIDEST_LINE = 3.0  # points, the first curve of a plot; the last one is THINNEST_LINE
THINNEST_LINE = 1.0  # points
TIMING_PERCENTILE = 90.0  # timing.png: y-axis top = TIMING_HEADROOM x this percentile
TIMING_HEADROOM = 4.0  # covers the steady band (incl. steps with more QPs), not spikes
MAX_DRAWN_POINTS = 8000  # time curves longer than this are drawn through their envelope


def envelope(
    x: np.ndarray, y: np.ndarray, max_points: int = MAX_DRAWN_POINTS, *, log_y: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """The samples of the curve (x, y) that draw it at the figure's resolution.

    The samples are cut into ``max_points // 4`` bins of consecutive samples; each bin
    keeps its first, lowest, highest and last sample (in time order), so the drawn line
    passes through every extreme and joins the bins as the full curve does (M4
    decimation). A bin holding a non-finite value keeps all its samples, so gaps (NaN)
    are drawn where they are. Curves of at most ``max_points`` samples are returned as
    they are.

    The bins count samples, so the picture is the full curve's when the samples are
    evenly spaced in x (a run's time). Dashed lines may start their dashes at other
    places (a shorter drawn path), solid ones draw the same pixels.

    Args:
        x, y: (n,) abscissae (increasing, evenly spaced) and values.
        max_points: samples kept per curve, about: 4 per bin of ``max_points // 4`` bins
            (5 on log axes), plus the whole bins holding NaN/inf (>= 4).
        log_y: the curve is drawn on a log axis, where the lowest *positive* sample of a
            bin is its lowest drawn point: it is kept too.

    Raises:
        ValueError: ``max_points`` < 4.

    Returns:
        (x, y) at the kept samples, in their order.
    """
    if max_points < 4:
        raise ValueError(f"max_points: expected at least 4 (one bin), got {max_points}")
    x, y = np.asarray(x), np.asarray(y, dtype=float)
    n = y.size
    if n <= max_points:
        return x, y
    size = -(-n // (max_points // 4))  # samples per bin, the last bin may be shorter
    bins = -(-n // size)
    padded = np.concatenate([y, np.full(bins * size - n, y[-1])]).reshape(bins, size)
    finite = np.isfinite(padded).all(axis=1)
    safe = np.where(finite[:, None], padded, 0.0)
    starts = np.arange(bins) * size
    keep = [
        starts,
        starts + np.argmin(safe, axis=1),
        starts + np.argmax(safe, axis=1),
        np.minimum(starts + size - 1, n - 1),
    ]
    if log_y:
        keep.append(starts + np.argmin(np.where(safe > 0.0, safe, np.inf), axis=1))
    keep += [np.flatnonzero(np.repeat(~finite, size)[:n])]  # whole bins around NaN/inf
    index = np.unique(np.minimum(np.concatenate(keep), n - 1))  # padding -> the last sample
    return x[index], y[index]


def _figure(title: str, size: tuple[float, float] = FIGSIZE) -> tuple[Figure, Axes]:
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    return fig, ax


def save_figure(fig: Figure, path: Path) -> Path:
    fig.savefig(path, format="png")
    return path


def _mark_events(ax: Axes, windows: list[EventWindow]) -> None:
    """Vertical line at each event start, shaded band over each window (grey, so no
    curve of the default color cycle is confused with them); both are in the legend."""
    for i, w in enumerate(windows):
        band = f"event window (event + {MARGIN_S:g} s)" if i == 0 else None
        ax.axvspan(w.t, w.window_end, color=EVENT_COLOR, alpha=0.12, lw=0, label=band)
        ax.axvline(
            w.t, color=EVENT_COLOR, lw=1.0, ls=(0, (4, 2)), label="event start" if i == 0 else None
        )


def line_style(i: int, n: int) -> dict[str, Any]:
    """Matplotlib style of curve ``i`` of ``n``: colour Ci, a line style, a width.

    The style cycles through :data:`LINE_STYLES` and the width falls linearly from
    :data:`WIDEST_LINE` to :data:`THINNEST_LINE`, so two identical curves (two tasks both
    fully active) show as a thin line inside a wider one of another colour.
    """
    frac = i / (n - 1) if n > 1 else 1.0
    width = WIDEST_LINE + (THINNEST_LINE - WIDEST_LINE) * frac
    return {"color": f"C{i % 10}", "ls": LINE_STYLES[i % len(LINE_STYLES)], "lw": width}


def joint_labels(run: Any, n: int, symbol: str) -> list[str]:
    """Curve labels of the n joint columns: the joint names when the log has them, else
    ``symbol[i]`` (``q[0]``, ``u[0]``)."""
    names = tuple(getattr(run, "joint_names", ()) or ())
    if len(names) == n:
        return list(names)
    if names and n - len(names) == 6 and getattr(run, "floating", False):  # a base twist first
        return [f"base {c}" for c in ("vx", "vy", "vz", "wx", "wy", "wz")] + list(names)
    return [f"{symbol}[{i}]" for i in range(n)]


def _mark_failures(ax: Axes, run: Any) -> int:
    """Red ticks on the time axis at the failed steps; returns how many legend entries."""
    bad = ~np.asarray(run.found, dtype=bool)
    if not bad.any():
        return 0
    ax.plot(
        run.t[bad],
        np.zeros(int(bad.sum())),
        "|",
        color="red",
        ms=12,
        mew=1.5,
        transform=ax.get_xaxis_transform(),
        label="failed step",
    )
    return 1


def _legend(ax: Axes, n: int, *, outside: bool = False) -> None:
    """The legend of ``n`` entries: right of the axes (``outside``: time plots, whose
    curves span the whole width), else where it covers the fewest samples (``"best"``)."""
    if not n:
        return
    if outside:
        ax.legend(
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            borderaxespad=0.0,
            fontsize="small",
            ncol=1 + (n - 1) // 20,  # at most 20 entries a column: they fit the height
        )
    else:
        ax.legend(loc="best", fontsize="small", ncol=1 + n // 8)


def _time_plot(
    run: Any,
    windows: list[EventWindow],
    title: str,
    ylabel: str,
    curves: list[tuple[str, np.ndarray]],
    path: Path,
    *,
    log_y: bool = False,
    failures: bool = False,
) -> Path:
    fig, ax = _figure(f"{run.name}: {title}")
    for i, (label, y) in enumerate(curves):
        ax.plot(*envelope(run.t, y, log_y=log_y), label=label, **line_style(i, len(curves)))
    _mark_events(ax, windows)
    n_fail = _mark_failures(ax, run) if failures else 0
    if log_y:
        ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    _legend(ax, len(curves) + 2 * bool(windows) + n_fail, outside=True)
    return save_figure(fig, path)


def _wants_log(curves: list[tuple[str, np.ndarray]]) -> bool:
    """True when the positive values span more than :data:`LOG_SCALE_DECADES` decades."""
    values = np.concatenate([y[np.isfinite(y) & (y > 0)] for _, y in curves] or [np.zeros(0)])
    if values.size < 2:
        return False
    return bool(np.log10(values.max() / values.min()) > LOG_SCALE_DECADES)


def _joints(run: Any, windows: list[EventWindow], path: Path) -> Path:
    """The actuated joints' positions, and a floating base's position (m) beside them."""
    q = getattr(run, "joint_q", run.q)
    labels = joint_labels(run, q.shape[1], "q")
    curves = [(label, q[:, i]) for i, label in enumerate(labels)]
    base = getattr(run, "base_position", None)
    if base is not None:
        curves += [(f"base {axis} [m]", base[:, i]) for i, axis in enumerate("xyz")]
    return _time_plot(run, windows, "joint positions", "q [rad or m]", curves, path)


def _command(run: Any, windows: list[EventWindow], path: Path) -> Path:
    labels = joint_labels(run, run.command.shape[1], "u")
    curves = [(label, run.command[:, i]) for i, label in enumerate(labels)]
    ylabel = COMMAND_UNITS.get(run.control_level, "command")
    return _time_plot(run, windows, "command", ylabel, curves, path, failures=True)


def _activation(run: Any, windows: list[EventWindow], path: Path) -> Path:
    curves = [(name, s.activation) for name, s in run.tasks.items()]
    return _time_plot(run, windows, "task activation", "activation [-]", curves, path)


def _errors(run: Any, windows: list[EventWindow], path: Path) -> Path:
    curves = [(name, s.error_norm) for name, s in run.tasks.items()]
    ylabel = "‖error‖ [task units: m, rad]"
    log_y = _wants_log(curves)
    return _time_plot(run, windows, "task error norm", ylabel, curves, path, log_y=log_y)


def timing_limit(step_time_s: np.ndarray) -> float | None:
    """Top of timing.png's y-axis in s: :data:`TIMING_HEADROOM` x the
    :data:`TIMING_PERCENTILE` percentile of the finite step times, or None when no
    step exceeds it (nothing to clip) or there is no finite time.

    The one-off first call of each plan (solver set-up, 10-17 ms against a steady 150 µs)
    would otherwise set the axis and flatten the steady signal.
    """
    x = np.asarray(step_time_s, dtype=float)
    x = x[np.isfinite(x)]
    if not x.size:
        return None
    top = TIMING_HEADROOM * float(np.percentile(x, TIMING_PERCENTILE))
    return top if x.max() > top else None


def _timing(run: Any, windows: list[EventWindow], path: Path) -> Path:
    us = np.asarray(run.step_time_s, dtype=float) * 1e6
    limit = timing_limit(run.step_time_s)
    title = f"{run.name}: step time"
    if limit is not None:
        above = us > limit * 1e6
        title += (
            f"\n(y-axis clipped at {TIMING_HEADROOM:g} x p{TIMING_PERCENTILE:g} = "
            f"{limit * 1e6:.0f} µs; {int(above.sum())} steps above, max {np.nanmax(us):.0f} µs)"
        )
    fig, ax = _figure(title)
    ax.plot(*envelope(run.t, us), lw=0.8, color="tab:blue", label="step time")
    if limit is not None:
        ax.set_ylim(bottom=0.0, top=limit * 1e6)
        ax.plot(
            run.t[above],
            np.full(int(above.sum()), 0.97),
            "^",
            color="tab:red",
            ms=6,
            transform=ax.get_xaxis_transform(),
            label="above the axis (e.g. first calls)",
        )
    _mark_events(ax, windows)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("step time [µs]", color="tab:blue")
    qp_ax = ax.twinx()
    qp_t, qp_n = envelope(run.t, run.qp_count)
    qp_ax.step(qp_t, qp_n, where="post", color="tab:green", lw=1.0, label="QPs")
    qp_ax.set_ylabel("QPs per step [-]", color="tab:green")
    qp_ax.set_ylim(bottom=0, top=max(1, int(run.qp_count.max(initial=0))) + 1)
    handles, labels = ax.get_legend_handles_labels()
    qp_handles, qp_labels = qp_ax.get_legend_handles_labels()
    qp_ax.legend(handles + qp_handles, labels + qp_labels, loc="upper right", fontsize="small")
    return save_figure(fig, path)


def planar_tasks(run: Any, planar_frames: Mapping[str, str] | None) -> dict[str, str]:
    """Task name -> label of the 2-D tasks to draw in the plane.

    Args:
        planar_frames: task name -> label (e.g. the frame the task moves); None selects
            every task whose value has dimension 2, labelled by its name.

    Raises:
        ValueError: a named task is not in the run or does not have a 2-D value.
    """
    if planar_frames is None:
        return {n: n for n, s in run.tasks.items() if s.dim == 2}
    for name in planar_frames:
        if name not in run.tasks or run.tasks[name].dim != 2:
            raise ValueError(f"planar_frames: {name!r} is not a task with a 2-D value in the run")
    return dict(planar_frames)


def _planar(run: Any, windows: list[EventWindow], tasks: Mapping[str, str], path: Path) -> Path:
    fig, ax = _figure(f"{run.name}: paths in the plane", size=(6.0, 6.0))
    for name, label in tasks.items():
        s = run.tasks[name]
        (line,) = ax.plot(s.value[:, 0], s.value[:, 1], lw=1.5, label=f"{label} path")
        color = line.get_color()
        ax.plot(s.target[:, 0], s.target[:, 1], ls=":", color=color, label=f"{label} target")
        ax.plot(*s.value[0], "o", color=color, ms=5)
        ax.plot(*s.value[-1], "x", color=color, ms=7)
        for w in windows:  # where the task was when each event started
            k = int(np.searchsorted(run.t, w.t - 1e-9))
            if k < run.steps:
                ax.plot(*s.value[k], "d", color=EVENT_COLOR, ms=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    _legend(ax, 2 * len(tasks))
    return save_figure(fig, path)


def write_figures(
    run: Any, out_dir: Path, *, planar_frames: Mapping[str, str] | None = None
) -> list[Path]:
    """Write the PNG figures of a run into ``out_dir``.

    Figures: ``joints.png`` (q), ``command.png`` (with event and failed-step markers),
    ``activation.png``, ``task_errors.png`` (log scale when the norms span > 2 decades),
    ``timing.png`` (step time in µs and QPs per step) and, when the run has 2-D tasks,
    ``planar_paths.png`` (the value path of each, its target, the start (o), the end (x)
    and the value at each event start (diamonds)). A run without steps gets no figure.

    Args:
        run: an :class:`analyzer.log.RunData`.
        out_dir: folder (created if missing).
        planar_frames: see :func:`planar_tasks`.

    Returns:
        The written files.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if run.steps == 0:
        return []
    windows = event_windows(run)
    plots: list[tuple[str, Callable[[Any, list[EventWindow], Path], Path]]] = [
        ("joints.png", _joints),
        ("command.png", _command),
        ("activation.png", _activation),
        ("task_errors.png", _errors),
        ("timing.png", _timing),
    ]
    paths = [plot(run, windows, out_dir / name) for name, plot in plots]
    planar = planar_tasks(run, planar_frames)
    if planar:
        paths.append(_planar(run, windows, planar, out_dir / "planar_paths.png"))
    return paths
