"""REPORT.md is exactly what the metrics.json files it names give."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from analyzer.reproduce import build_report, write_report

RESULTS = Path(__file__).resolve().parents[1] / "results"


def named_sources(report: str) -> list[str]:
    return re.findall(r"^- `([^`]+)/metrics\.json`$", report, flags=re.M)


@pytest.mark.skipif(not (RESULTS / "REPORT.md").is_file(), reason="no committed report yet")
def test_committed_report_is_regenerated_exactly():
    report = (RESULTS / "REPORT.md").read_text()
    names = named_sources(report)
    assert names, "the report names its metrics files"
    assert build_report(RESULTS, names) == report


def test_report_quotes_claims_and_metrics(tmp_path):
    m = {
        "steps": 11,
        "failed_steps": {"count": 1, "t": [0.5]},
        "continuity": {"jump_ratio": 42.0, "max_command_jump": 1.5},
        "priority_violation": {"ee": {"max": 1e-9, "mean": 1e-10}},
        "timing": {"median_s": 2e-5, "p99_s": 5e-5, "qp_count_min": 2, "qp_count_max": 6},
        "case": {
            "name": "x",
            "controller": "hqp",
            "transition": "hqp",
            "level": "torque",
            "paper_source": "Kim 2019 Fig. 7",
        },
        "paper_claims": [
            {"claim": "max joint", "paper": "9.1 deg", "measured": 8.25, "unit": "deg"}
        ],
    }
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "metrics.json").write_text(json.dumps(m))
    text = build_report(tmp_path, ["x"])
    assert "## Kim et al. 2019" in text
    assert "| x | max joint (Kim 2019 Fig. 7) | 9.1 deg | 8.25 deg |" in text
    assert "| 42 | 1.5 | 1e-09 | 20 | 50 | 2–6 |" in text
    assert named_sources(text) == ["x"]


def test_write_report_replaces_both_files_atomically(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "metrics.json").write_text(
        json.dumps(
            {
                "steps": 1,
                "failed_steps": {"count": 0},
                "continuity": {},
                "timing": {"median_s": 1e-6, "p99_s": 1e-6, "qp_count_min": 0, "qp_count_max": 0},
                "case": {
                    "name": "x",
                    "controller": "idv",
                    "transition": "idv",
                    "level": "velocity",
                },
            }
        )
    )
    (tmp_path / "REPORT.md").write_text("old report")
    summary = {"cases": ["x"], "jobs": 1, "wall_time_s": 2.0, "steps": 1, "steps_per_s": 0.5}
    report = write_report(tmp_path, ["x"], summary)
    assert report == tmp_path / "REPORT.md"
    assert json.loads((tmp_path / "reproduce.json").read_text()) == summary
    assert report.read_text() == build_report(tmp_path, ["x"])
    assert "Whole run: 1 control steps in 2.0 s" in report.read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["REPORT.md", "reproduce.json", "x"]
    with pytest.raises(FileNotFoundError):  # a missing metrics.json: the old report stays
        write_report(tmp_path, ["x", "missing"], summary)
    assert report.read_text() == build_report(tmp_path, ["x"])
