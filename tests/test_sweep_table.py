"""The sweep table and report helpers on hand-made rows (no runs)."""

from __future__ import annotations

import csv
import io
import json

import pytest

from analyzer.sweep.derived import derived_columns
from analyzer.sweep.report import geometric, lines, loglog_slope, numeric_keys, spans_decade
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
