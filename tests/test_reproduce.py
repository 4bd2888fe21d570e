"""REPORT.md is exactly what the metrics.json files it names give; the verdicts; the
continuity order by step refinement on shortened paper cases."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from analyzer.case import parse_case
from analyzer.errors import CaseError
from analyzer.report.reproduction import build_report, claim_failures
from analyzer.reproduce import _run_one, add_refinement, refined_case, write_report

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
            {
                "claim": "max joint",
                "quantity": "max_abs_joint_deg",
                "args": {"joint": 0},
                "paper": "9.1 deg",
                "measured": 8.25,
                "unit": "deg",
                "criterion": {"op": "<=", "value": 10.0, "why": "limit"},
            },
            {
                "claim": "order",
                "quantity": "continuity_order",
                "args": {},
                "paper": "continuous",
                "measured": 0.5,
                "unit": "",
                "criterion": {"op": ">=", "value": 0.8},
            },
        ],
    }
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "metrics.json").write_text(json.dumps(m))
    text = build_report(tmp_path, ["x"])
    assert "## Kim et al. 2019" in text
    assert (
        "| x | max joint (Kim 2019 Fig. 7) | 9.1 deg | max \\|q1\\| ≤ 10 deg (limit) | 8.25 deg | "
        "**holds** |" in text
    )
    assert "| continuity order (min over events) ≥ 0.8 | 0.5 | **does not hold** |" in text
    assert "Verdicts: 1 of 2 claims hold." in text
    assert "- does not hold: x: order (continuity order (min over events) ≥ 0.8" in text
    assert claim_failures({"x": m}) == [
        "x: order (continuity order (min over events) ≥ 0.8: does not hold)"
    ]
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


ROOT = Path(__file__).resolve().parents[1]


def shortened(name: str, duration: float, dt: float):
    """A shipped case cut to ``duration`` s and run at ``dt`` s (events unchanged)."""
    path = ROOT / "cases" / f"{name}.toml"
    raw = tomllib.loads(path.read_text())
    raw.update(duration=duration, dt=dt)
    return parse_case(raw, path)


def test_refined_case_halves_dt_and_checks_the_schedule():
    case = shortened("planar_insertion_idv", 4.8, 0.005)
    fine = refined_case(case)
    assert fine.dt == 0.0025 and fine.steps == 2 * case.steps and fine.raw["dt"] == 0.0025
    assert fine.schedule == case.schedule and fine.name == case.name
    odd = shortened("planar_insertion_idv", 4.8, 0.003)  # 4.0 s is no multiple of 0.0015 s
    with pytest.raises(CaseError) as info:
        refined_case(odd)
    assert info.value.key == "schedule[1].t" and "dt/2" in str(info.value)


@pytest.fixture(scope="module")
def planar_orders(tmp_path_factory):
    """The three planar insertion cases cut to 4.8 s (the event at 4 s over 0.5 s, window
    to 4.7 s) at dt = 5 ms, run at dt and dt/2 as ``analyzer reproduce`` runs them."""
    root = tmp_path_factory.mktemp("planar")
    out = {}
    for variant in ("abrupt", "idv", "hqp"):
        case = shortened(f"planar_insertion_{variant}", 4.8, 0.005)
        coarse = _run_one(case, str(root), True, False, False)
        fine = _run_one(refined_case(case), str(root / "fine"), True, False, True)
        metrics_file = root / case.name / "metrics.json"
        out[variant] = (add_refinement(metrics_file, coarse, fine, 0.005), coarse, metrics_file)
    return out


def test_shortened_variants_exercise_the_event_window(planar_orders):
    for metrics, coarse, _ in planar_orders.values():
        (event,) = metrics["continuity"]["events"]
        assert (event["t"], event["window_end"]) == (4.0, pytest.approx(4.7))
        assert coarse["t"][-1] > event["window_end"], "the run covers the whole window"
        steps = np.count_nonzero((coarse["t"] >= 4.0) & (coarse["t"] <= 4.7))
        assert steps == 141  # every step of the window at 5 ms


def test_continuity_order_of_the_planar_insertions(planar_orders):
    order = {}
    for variant, (metrics, _, metrics_file) in planar_orders.items():
        assert json.loads(metrics_file.read_text()) == metrics, "stored in metrics.json"
        (ev,) = metrics["continuity"]["refinement"]["events"]
        order[variant] = ev["order"]
        claim = next(c for c in metrics["paper_claims"] if c["quantity"] == "continuity_order")
        assert claim["measured"] == ev["order"] and claim["error"] == ""
    assert order["abrupt"] < 0.3
    assert order["idv"] > 0.8 and order["hqp"] > 0.8
