"""The sweep table and report helpers on hand-made rows (no runs)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from analyzer.sweep import report
from analyzer.sweep.derived import MAIN_METRICS, derived_columns, moved_contacts
from analyzer.sweep.report import (
    geometric,
    lines,
    loglog_slope,
    numeric_keys,
    shown_metrics,
    spans_decade,
    write_report,
)
from analyzer.sweep.spec import load_spec
from analyzer.sweep.table import columns, csv_text, flatten, is_timing, read_rows, write_table


def test_flatten_keeps_scalars_only():
    m = {"a": 1, "b": {"c": 2.5, "d": {"e": "x"}, "lst": [1, 2]}, "n": None, "t": True}
    assert flatten(m) == {"a": 1, "b.c": 2.5, "b.d.e": "x", "n": None, "t": True}


def test_columns_and_csv_round_trip():
    rows = [
        {"run": "0000-a", "dt": 0.1, "status": "ok", "error": "", "run_dir": "runs/a", "z": 1.0},
        {"run": "0001-b", "dt": [1, 2], "status": "error", "error": "x, y", "run_dir": "runs/b"},
    ]
    assert columns(["dt"], rows) == ["run", "dt", "status", "error", "run_dir", "z"]
    table = list(csv.DictReader(io.StringIO(csv_text(["dt"], rows))))
    assert table[0] == {
        "run": "0000-a",
        "dt": "0.1",
        "status": "ok",
        "error": "",
        "run_dir": "runs/a",
        "z": "1.0",
    }
    assert json.loads(table[1]["dt"]) == [1, 2] and table[1]["error"] == "x, y"
    assert table[1]["z"] == ""


def test_write_table_is_atomic_and_read_back(tmp_path):
    rows = [{"run": "0000-a", "k": 1, "status": "ok", "error": "", "run_dir": "r"}]
    write_table(tmp_path, {"name": "s"}, ["k"], rows)
    assert read_rows(tmp_path) == {"0000-a": rows[0]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.csv", "sweep.json"]
    (tmp_path / "sweep.json").write_text("{half")
    assert read_rows(tmp_path) == {}
    assert read_rows(tmp_path / "none") == {}


def test_timing_columns():
    assert is_timing("timing.median_s") and is_timing("wall_time_s")
    assert is_timing("environment.cpu") and is_timing("sweep.median_step_time_s")
    assert not is_timing("continuity.jump_ratio") and not is_timing("steps")


def test_derived_columns():
    metrics = {
        "continuity": {"events": [{"max_jump": 0.5}, {"max_jump": 2.0}]},
        "priority_violation": {"a": {"max": 1e-3}, "b": {"max": None}},
        "timing": {"median_s": 1e-4},
    }
    tracking = {
        "a": {"rms": 1.0, "max": 2.0, "steps": 3},
        "b": {"rms": 3.0, "max": 4.0, "steps": 3},
    }
    d = derived_columns(metrics, tracking)
    assert d["sweep.window_max_jump"] == 2.0
    assert d["sweep.priority_violation_max"] == 1e-3
    assert d["sweep.tracking_rms_mean"] == 2.0 and d["sweep.tracking.b.max"] == 4.0
    assert derived_columns({}, {})["sweep.window_max_jump"] is None
    assert derived_columns(metrics, tracking)["sweep.contact_force_jump_max"] is None
    assert derived_columns(metrics, tracking)["sweep.moved_contact_force_jump"] is None


def contact(inside):
    return {"max_force_jump": {"inside": inside, "outside": 99.0, "events": []}}


def test_contact_force_jump_columns():
    """The largest in-window force jump over contacts, and over the moved ones (inserted or
    removed by a schedule event); the outside jumps (99 N) never count."""
    metrics = {
        "contacts": {
            "contacts": {"fl": contact(0.5), "hr": contact(0.2), "fr": contact(None)},
        },
        "schedule_events": [
            {"old": [["fl", "fr", "hr"], ["com"]], "new": [["fl", "fr"], ["com"], ["hold"]]},
        ],
    }
    assert moved_contacts(metrics) == {"hr"}  # "hold" is a task, not a contact
    d = derived_columns(metrics, {})
    assert d["sweep.contact_force_jump_max"] == 0.5
    assert d["sweep.moved_contact_force_jump"] == 0.2
    # the contact back in a later event, and another one inserted there
    metrics["schedule_events"].append(
        {"old": [["fl", "fr"], ["com"]], "new": [["fl", "fr", "hr", "hl"], ["com"]]}
    )
    metrics["contacts"]["contacts"]["hl"] = contact(3.0)
    assert moved_contacts(metrics) == {"hr", "hl"}
    assert derived_columns(metrics, {})["sweep.moved_contact_force_jump"] == 3.0
    still = {**metrics, "schedule_events": []}
    assert derived_columns(still, {})["sweep.moved_contact_force_jump"] is None
    assert derived_columns(still, {})["sweep.contact_force_jump_max"] == 3.0


FIVE = [
    "largest jump in event windows",
    "jump ratio (in windows / p99 outside)",
    "priority violation (max over tasks)",
    "tracking error (RMS, mean over tasks)",
    "median step time [s]",
]
"""The panels of a sweep figure before the contact columns (issue 23), in order."""


def report_rows(contact_jumps):
    rows = []
    for i, (d, jump) in enumerate(zip([0.1, 0.2, 0.4], contact_jumps, strict=True)):
        rows.append(
            {
                "run": f"000{i}-x",
                "schedule.1.duration": d,
                "status": "ok",
                "sweep.window_max_jump": 1.0 / d,
                "continuity.jump_ratio": 3.0,
                "sweep.priority_violation_max": 1e-9,
                "sweep.tracking_rms_mean": 0.1,
                "sweep.median_step_time_s": 1e-4,
                "sweep.contact_force_jump_max": jump,
                "failed_steps.count": 0,
            }
        )
    return rows


def drawn_panels(tmp_path, monkeypatch, rows):
    """The y labels of the figure panels and the SWEEP.md text of a report on ``rows``."""
    figures = []
    save = report.save_figure

    def keep(fig, path):
        figures.append(fig)
        return save(fig, path)

    monkeypatch.setattr(report, "save_figure", keep)
    spec = load_spec("planar_insertion_idv", [("schedule.1.duration", (0.1, 0.2, 0.4))])
    write_report(tmp_path, spec, rows)
    (fig,) = figures
    return [ax.get_ylabel() for ax in fig.axes], (tmp_path / "SWEEP.md").read_text()


def test_a_sweep_without_contacts_plots_the_panels_it_did(tmp_path, monkeypatch):
    panels, md = drawn_panels(tmp_path, monkeypatch, report_rows([None, None, None]))
    assert panels == FIVE
    assert "contact" not in md
    assert md.count("Log-log slope") == 1


def test_a_sweep_with_contacts_plots_the_force_jump(tmp_path, monkeypatch):
    panels, md = drawn_panels(tmp_path, monkeypatch, report_rows([2.0, None, 0.5]))
    assert panels == [*FIVE, "contact force jump in windows [N]"]
    (head,) = [line for line in md.splitlines() if line.startswith("| `run`")]
    assert head.endswith("`sweep.contact_force_jump_max` | `failed_steps.count` |")
    # the slopes: the command jump 1/d; the force 2 N at 0.1 s and 0.5 N at 0.4 s (a row
    # without a number draws no point)
    slopes = [line for line in md.splitlines() if line.startswith("| all |")]
    assert slopes == ["| all | -1.000 |", "| all | -1.000 |"]


def test_shown_metrics_keeps_the_order_and_every_panel_without_numbers():
    rows = report_rows([None, 1.0, None])
    assert [m for m, _ in shown_metrics(rows)] == [m for m, _ in MAIN_METRICS]
    no_numbers = [{"status": "error", "run": "0000-x"}]
    assert shown_metrics(no_numbers) == MAIN_METRICS  # every panel says "no values"
    nan = [{**r, "sweep.contact_force_jump_max": float("nan")} for r in rows]
    assert "sweep.contact_force_jump_max" not in dict(shown_metrics(nan))


COMMITTED = Path(__file__).resolve().parents[1] / "results" / "sweeps"


@pytest.mark.parametrize("name", sorted(p.parent.name for p in COMMITTED.glob("*/sweep.json")))
def test_committed_reports_are_rewritten_the_same(name, tmp_path):
    """Each committed SWEEP.md is what the report writes today from its sweep.json."""
    header = json.loads((COMMITTED / name / "sweep.json").read_text())
    spec = load_spec(Path(header["sweep_file"]).name)
    write_report(tmp_path, spec, header["rows"])
    assert (tmp_path / "SWEEP.md").read_text() == (COMMITTED / name / "SWEEP.md").read_text()


def test_slopes_and_log_axes():
    dts = [0.002, 0.001, 0.0005]
    assert loglog_slope(dts, [3.0 * x for x in dts]) == pytest.approx(1.0)
    assert loglog_slope(dts, [1.6, 1.6, 1.6]) == pytest.approx(0.0, abs=1e-12)
    assert loglog_slope(dts, [x**2 for x in dts]) == pytest.approx(2.0)
    assert loglog_slope([1.0], [1.0]) is None and loglog_slope([1.0, 2.0], [0.0, 1.0]) is None
    assert geometric([0.002, 0.001, 0.0005]) and not geometric([0.1, 0.2, 0.5])
    assert not geometric([0.001, 0.002]) and not geometric([0.0, 1.0, 2.0])
    assert spans_decade([0.05, 0.5]) and not spans_decade([0.1, 0.9]) and not spans_decade([0, 5])


def test_lines_group_by_the_other_keys():
    rows = [
        {"status": "ok", "dt": 0.002, "m": "a", "y": 2.0},
        {"status": "ok", "dt": 0.001, "m": "a", "y": 1.0},
        {"status": "ok", "dt": 0.001, "m": "b", "y": 5.0},
        {"status": "error", "dt": 0.002, "m": "b", "y": 9.0},
    ]
    rows = [{**r, "same": 1.0} for r in rows]  # a key with one value is not in the labels
    assert lines("dt", ["dt", "m", "same"], rows, "y") == {
        "m=a": ([0.001, 0.002], [1.0, 2.0]),
        "m=b": ([0.001], [5.0]),
    }
    assert numeric_keys(["dt", "m"], rows) == ["dt"]


def test_zipped_partners_label_no_line():
    rows = [
        {"status": "ok", "a": 1.0, "b": 1.0, "m": "x", "y": 1.0},
        {"status": "ok", "a": 2.0, "b": 2.0, "m": "x", "y": 2.0},
    ]
    assert lines("a", ["a", "b", "m"], rows, "y", partners=("a", "b")) == {
        "all": ([1.0, 2.0], [1.0, 2.0])
    }
