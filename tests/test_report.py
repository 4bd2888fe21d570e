"""Tests of analyzer.report on a small synthetic run logged with RunLogger."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from log_helpers import write_step
from matplotlib.image import imread

from analyzer.log import RunLogger, read_run
from analyzer.metrics import compute_metrics
from analyzer.report import compare_table, format_metrics_summary, write_figures
from analyzer.report.figures import DPI, FIGSIZE
from analyzer.sweep.report import (
    COINCIDE_TOL,
    MARKERS,
    coincidence_note,
    coinciding,
    line_style,
    lines,
    short_labels,
    spans_decade,
)
from analyzer.sweep.spec import load_spec
from analyzer.sweep.table import read_rows

DT = 0.01  # s
STEPS = 201


def log_run(path: Path, *, jump: float, joint_names: list[str] | None = None) -> None:
    """A 2-D point task on a circle, a posture task inserted at t = 1 s over 0.3 s.

    ``jump`` is added to the command from t = 1.05 s on (0 = continuous transition).
    """
    case = {
        "name": path.parent.name,
        "level": "velocity",
        "schedule": [
            {"t": 0.0, "duration": 0.0, "stack": [["ee"]], "profile": "cubic"},
            {"t": 1.0, "duration": 0.3, "stack": [["ee"], ["posture"]], "profile": "cubic"},
        ],
    }
    if joint_names is not None:
        case["joint_names"] = joint_names
    with RunLogger(
        path,
        case=case,
        environment={"python": "test"},
        urdf_path=None,
        link_names=["base"],
        link_poses=lambda q: {"base": np.eye(4)},
        visuals=(),
    ) as log:
        log.event(1.0, "insertion")
        for k in range(STEPS):
            t = k * DT
            beta = float(np.clip((t - 1.0) / 0.3, 0.0, 1.0))
            p = np.array([math.cos(t), math.sin(t)])
            u = np.array([0.1 * t, -0.1 * t]) + (jump if t >= 1.05 else 0.0)
            if k == 150:
                u = np.array([math.nan, 0.0])
            err = 1e-3 * math.exp(-3 * t) + 1e-8
            tasks = [
                {
                    "name": "ee",
                    "level": 0,
                    "activation": 1.0,
                    "value": p,
                    "target": p + err,
                    "error": [err, err],
                    "error_norm": err * math.sqrt(2),
                    "residual": 0.1,
                    "truncated_residual": 0.1 if t < 1.5 else 0.05,
                },
                {
                    "name": "posture",
                    "level": 1 if t >= 1.0 else -1,
                    "activation": beta,
                    "value": [0.0, 0.0, 0.0],
                    "target": [0.0, 0.0, 0.0],
                    "error": [0.0, 0.0, 0.0],
                    "error_norm": 0.0,
                    "residual": 0.0,
                    "truncated_residual": None,
                },
            ]
            ok = write_step(
                log,
                t=t,
                q=[math.sin(t), math.cos(t)],
                dq=[0.0, 0.0],
                command=u,
                level="velocity",
                tasks=tasks,
                stack=[["ee"], ["posture"]] if t >= 1.0 else [["ee"]],
                step_time_s=2e-5 + 1e-6 * (k % 5),
                qp_count=2 if t >= 1.0 else 1,
                status="ok",
                found=k != 150,
            )
            if not ok:
                log.event(t, "non-finite command", level="WARNING", name="solver")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for name, jump in (("smooth", 0.0), ("abrupt", 0.5)):
        path = root / name / "run.mcap"
        log_run(path, jump=jump)
        run = read_run(path)
        out[name] = (run, compute_metrics(run))
    return out


def test_figures_are_written_and_non_empty(runs, tmp_path):
    run, _ = runs["abrupt"]
    paths = write_figures(run, tmp_path / "fig")
    names = {p.name for p in paths}
    assert names == {
        "joints.png",
        "command.png",
        "activation.png",
        "task_errors.png",
        "timing.png",
        "planar_paths.png",  # 'ee' has a 2-D value
    }
    for p in paths:
        assert p.is_file() and p.stat().st_size > 5000
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = imread(p)
        assert img.ndim == 3 and img.std() > 0.01  # a picture, not a blank canvas
        if p.name != "planar_paths.png":
            assert img.shape[:2] == (round(FIGSIZE[1] * DPI), round(FIGSIZE[0] * DPI))


def test_planar_frames_select_and_validate(runs, tmp_path):
    run, _ = runs["smooth"]
    paths = write_figures(run, tmp_path / "a", planar_frames={"ee": "tool"})
    assert "planar_paths.png" in {p.name for p in paths}
    with pytest.raises(ValueError, match="posture"):
        write_figures(run, tmp_path / "b", planar_frames={"posture": "x"})


def test_metrics_of_the_logged_runs(runs):
    smooth, abrupt = runs["smooth"][1], runs["abrupt"][1]
    for m in (smooth, abrupt):
        assert m["steps"] == STEPS and m["failed_steps"]["count"] == 1
        assert m["failed_steps"]["t"] == [pytest.approx(1.5)]
        (ev,) = m["continuity"]["events"]
        assert ev["kind"] == "insertion" and ev["t"] == pytest.approx(1.0)
        assert (ev["qp_count_min"], ev["qp_count_max"]) == (2, 2)
    # the ramp's jumps are 0.1 * DT everywhere except the abrupt run's step at 1.05 s
    assert smooth["continuity"]["jump_ratio"] == pytest.approx(1.0, rel=1e-6)
    assert abrupt["continuity"]["jump_ratio"] == pytest.approx((0.5 + 1e-3) / 1e-3, rel=1e-6)
    # violation 0 before 1.5 s and 0.05 after, on 'ee' (fully active outside [1.0, 1.3])
    assert abrupt["priority_violation"]["ee"]["max"] == pytest.approx(0.05)
    assert abrupt["priority_violation"]["posture"]["steps"] == 0  # no truncated residual


def test_compare_table(runs):
    metrics = {name: m for name, (_, m) in runs.items()}
    table = compare_table(metrics)
    lines = table.strip().splitlines()
    assert lines[0] == "| metric | smooth | abrupt |"
    assert all(line.count("|") == 4 for line in lines)
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:4]] for line in lines}
    assert rows["steps"] == [str(STEPS), str(STEPS)]
    assert rows["failed steps"] == ["1", "1"]
    ratio = metrics["abrupt"]["continuity"]["jump_ratio"]
    assert rows["jump ratio"][1] == f"{ratio:.3g}"
    assert rows["max priority violation"][1] == "0.05 (ee)"
    assert rows["solves per step"] == ["1-2", "1-2"]  # these metrics name no controller
    for controller, unit in [
        ("hqp", "QPs"),
        ("idv", "cascades"),
        ("continuous_inverse", "cascades"),
    ]:
        named = {**metrics["smooth"], "case": {"controller": controller}}
        line = next(ln for ln in compare_table({"x": named}).splitlines() if "solves" in ln)
        assert line.split("|")[2].strip() == f"1-2 {unit}"
    med = metrics["smooth"]["timing"]["median_s"] * 1e6
    assert rows["median step time [µs]"][0] == f"{med:.1f}"


def test_summary_and_missing_values(runs):
    _, m = runs["smooth"]
    text = format_metrics_summary(m)
    assert text.startswith("smooth:")
    assert f"{STEPS}" in text and "insertion" in text
    partial = {"name": "x", "continuity": {"jump_ratio": None, "jump_ratio_reason": "no events"}}
    text = format_metrics_summary(partial)
    assert "- (no events)" in text
    assert "steps" in text and "None" not in text


def legends_of(run, out: Path, monkeypatch) -> dict[str, list[str]]:
    """Legend texts of every figure of ``write_figures``, by file name."""
    from analyzer.report import figures

    seen: dict[str, list[str]] = {}
    save = figures.save_figure

    def spy(fig, path):
        texts = []
        for ax in fig.axes:
            legend = ax.get_legend()
            texts += [t.get_text() for t in legend.get_texts()] if legend else []
        seen[Path(path).name] = texts
        return save(fig, path)

    monkeypatch.setattr(figures, "save_figure", spy)
    figures.write_figures(run, out)
    return seen


def test_joint_names_label_the_joint_and_command_plots(tmp_path, monkeypatch):
    path = tmp_path / "named" / "run.mcap"
    log_run(path, jump=0.0, joint_names=["shoulder", "elbow"])
    run = read_run(path)
    assert run.joint_names == ("shoulder", "elbow")
    legends = legends_of(run, tmp_path / "fig", monkeypatch)
    for name in ("joints.png", "command.png"):
        assert legends[name][:2] == ["shoulder", "elbow"]
        assert "event window (event + 0.2 s)" in legends[name] and "event start" in legends[name]
    assert "event window (event + 0.2 s)" in legends["activation.png"]


def test_without_logged_joint_names_the_labels_are_indices(runs, tmp_path, monkeypatch):
    run, _ = runs["smooth"]
    assert run.joint_names == ()
    legends = legends_of(run, tmp_path / "fig", monkeypatch)
    assert legends["joints.png"][:2] == ["q[0]", "q[1]"]
    assert legends["command.png"][:2] == ["u[0]", "u[1]"]


def test_overlapping_curves_differ_in_style_and_width():
    from analyzer.report.figures import WIDEST_LINE, line_style

    styles = [line_style(i, 4) for i in range(4)]
    assert len({(s["color"], s["ls"]) for s in styles}) == 4
    widths = [s["lw"] for s in styles]
    assert widths[0] == WIDEST_LINE and widths == sorted(widths, reverse=True)
    assert widths[-1] < widths[0]  # the last curve drawn fits inside the first


def test_timing_axis_is_set_by_the_steady_signal():
    from analyzer.report.figures import timing_limit

    steady = np.full(1000, 150e-6)  # s
    steady[::10] = 200e-6  # p90 lies on the steady band
    spikes = steady.copy()
    spikes[[0, 500]] = 15e-3  # two first calls of 15 ms
    top = timing_limit(spikes)
    assert top == pytest.approx(4.0 * np.percentile(spikes, 90.0))
    assert 150e-6 < top < 15e-3
    assert timing_limit(steady) is None  # nothing to clip
    assert timing_limit(np.full(3, np.nan)) is None


def test_envelope_keeps_every_bin_extreme_and_the_gaps():
    from analyzer.report.figures import envelope

    rng = np.random.default_rng(3)
    n = 50_001
    x = np.arange(n) * 1e-3
    y = np.cumsum(rng.standard_normal(n))
    y[20_000:20_010] = np.nan  # a gap
    y[30_000] = 1e3  # a one-step spike
    xe, ye = envelope(x, y, 4000)
    assert xe.size < 4000 + 2 * 13  # 4 samples per bin, plus the bin(s) holding the gap
    assert np.all(np.diff(xe) > 0)  # samples of the curve, in time order, each once
    assert np.array_equal(ye, y[np.searchsorted(x, xe)], equal_nan=True)
    assert np.nanmax(ye) == 1e3 and np.nanmin(ye) == np.nanmin(y)
    assert np.isnan(ye).sum() == 10 and xe[0] == x[0] and xe[-1] == x[-1]
    size = -(-n // 1000)
    for b in range(0, n, size):  # every bin's extremes are drawn
        part = y[b : b + size]
        if np.isfinite(part).all():
            inside = ye[(xe >= x[b]) & (xe <= x[min(b + size, n) - 1])]
            assert inside.max() == part.max() and inside.min() == part.min()
    short = np.arange(10.0)
    assert all(a is short for a in envelope(short, short))  # short curves as they are


def test_envelope_keeps_the_lowest_positive_sample_for_log_axes():
    from analyzer.report.figures import envelope

    y = np.full(100_000, 1.0)
    y[5] = 0.0  # drawn at the bottom of a log axis
    y[7] = 1e-20  # the lowest drawn value on a log axis
    _, linear = envelope(np.arange(y.size), y, 4000)
    _, log = envelope(np.arange(y.size), y, 4000, log_y=True)
    assert 1e-20 not in linear and 0.0 in linear
    assert 1e-20 in log and 0.0 in log


def test_long_curves_draw_the_same_picture_through_their_envelope(tmp_path):
    """Rendered by matplotlib, a 60 000-sample curve and its envelope give the same image
    (a few antialiased pixels aside)."""
    from analyzer.report.figures import _figure, envelope, save_figure

    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 30.0, 60_000)
    y = np.sin(t) + 0.05 * np.cumsum(rng.standard_normal(t.size)) / 50
    y[41_000:41_003] += 2.0  # a short jump
    images = []
    for name, (tx, ty) in (("full", (t, y)), ("envelope", envelope(t, y))):
        fig, ax = _figure(name)
        ax.set_title("")
        ax.plot(tx, ty, lw=1.0, color="C0")
        images.append(imread(save_figure(fig, tmp_path / f"{name}.png")))
    diff = np.abs(images[0] - images[1]).max(axis=-1)
    assert diff.mean() < 2e-3 and (diff > 0.25).mean() < 2e-3


def test_an_outside_legend_of_many_curves_stays_in_the_figure(tmp_path):
    from analyzer.report.figures import _figure, _legend, envelope, save_figure

    for n in (9, 45):
        fig, ax = _figure("many")
        t = np.linspace(0.0, 1.0, 50)
        for i in range(n):
            ax.plot(t, i * t, label=f"task_{i}")
        _legend(ax, n, outside=True)
        save_figure(fig, tmp_path / f"{n}.png")
        box = ax.get_legend().get_window_extent()
        assert box.y0 >= 0.0 and box.x1 <= fig.bbox.width  # every entry is drawn
        assert box.x0 > ax.get_window_extent().x1  # beside the curves, not over them
    with pytest.raises(ValueError, match="max_points"):
        envelope(t, t, 3)


X = [0.05, 0.1, 0.2, 0.5, 1.0]


def test_coinciding_lines_within_a_fraction_of_the_panel_span():
    base = [10.0, 12.0, 15.0, 13.0, 20.0]  # span of the panel: 10 .. 30 below
    span = 30.0 - 10.0
    near = [y + 0.5 * COINCIDE_TOL * span for y in base]
    off = [y + 2.0 * COINCIDE_TOL * span for y in base]
    far = [30.0, 25.0, 20.0, 15.0, 10.0]
    data = {"a": (X, base), "b": (X, off), "c": (X, near), "d": (X, far), "e": (X, list(base))}
    assert coinciding(data) == [("a", "c", "e")]
    assert coinciding({"a": (X, base), "d": (X, far)}) == []
    assert coinciding({"a": (X, base), "shifted": ([x * 2 for x in X], base)}) == []
    assert coinciding({"a": (X, base), "short": (X[:4], base[:4])}) == []


def test_coinciding_on_a_log_axis_compares_log_values():
    # 1 % in value is 0.0043 in log10, far below 1 % of 3 decades (0.03): coincide
    a = [1e-3, 1e-2, 1e-1, 1.0, 1e0]
    b = [y * 1.01 for y in a]
    c = [y * 2.0 for y in a]  # 0.30 in log10: apart
    assert coinciding({"a": (X, a), "b": (X, b), "c": (X, c)}, log=True) == [("a", "b")]
    # a factor 2 on small values: apart on a log axis, within 1 % of a linear span of ~1
    small, doubled = [1e-3, 5e-3, 1.0], [2e-3, 1e-2, 1.0]
    assert coinciding({"a": (X[:3], small), "c": (X[:3], doubled)}) == [("a", "c")]
    assert coinciding({"a": (X[:3], small), "c": (X[:3], doubled)}, log=True) == []
    # a value <= 0 is not drawn on a log axis: it matches only another such value
    zero_a, zero_b = [1e-3, 0.0, 1e-1], [1e-3, 0.0, 1e-1]
    assert coinciding({"a": (X[:3], zero_a), "b": (X[:3], zero_b)}, log=True) == [("a", "b")]
    assert coinciding({"a": (X[:3], zero_a), "b": (X[:3], [1e-3, 1e-5, 1e-1])}, log=True) == []


def test_coincidence_note_and_line_styles():
    labels = ["controller=idv, transition=idv", "controller=hqp, transition=hqp", "dt=0.001"]
    names = short_labels(labels)
    assert list(names.values()) == ["idv", "hqp", "0.001"]
    ambiguous = ["a=1, b=2", "c=1, d=2"]  # both read "1/2": the labels stay
    assert short_labels(ambiguous) == {lb: lb for lb in ambiguous}
    note = coincidence_note([tuple(labels[:2])], names)
    assert note == "idv = hqp (lines coincide)"
    assert coincidence_note([], names) == ""
    styles = [line_style(i) for i in range(len(MARKERS))]
    assert len({s["marker"] for s in styles}) == len(MARKERS)
    assert len({(s["marker"], s["ls"]) for s in styles}) == len(MARKERS)
    assert all(s["mfc"] == "none" for s in styles)  # hollow: markers on one point all show


SWEEPS = Path(__file__).resolve().parents[1] / "results" / "sweeps"


@pytest.mark.skipif(
    not (SWEEPS / "planar_insertion_duration_method" / "sweep.json").is_file(),
    reason="no committed sweep",
)
def test_the_duration_method_sweep_draws_coinciding_methods():
    """The three methods of the committed sweep give the same largest in-window jump to
    3-4 digits (the lines coincide), but not the same step time."""
    root = Path(__file__).resolve().parents[1]
    spec = load_spec(root / "sweeps" / "planar_insertion_duration_method.toml")
    rows = list(read_rows(SWEEPS / spec.name).values())
    key = "schedule.1.duration"

    def groups(metric):
        data = lines(key, spec.keys, rows, metric, (key,))
        return coinciding(data, log=spans_decade([y for _, ys in data.values() for y in ys]))

    (group,) = groups("sweep.window_max_jump")
    assert sorted(short_labels(group).values()) == ["hqp", "idv", "linear"]
    assert groups("sweep.median_step_time_s") == []
