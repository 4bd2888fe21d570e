"""REPORT.md's contact-transition tables (on synthetic metrics dicts) and the family
figure (on a shortened real run of the Solo12 foot lift)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from analyzer.case import parse_case
from analyzer.log import read_run
from analyzer.report.cells import NONE
from analyzer.report.contact_figures import (
    CONTACT_LEGEND_WIDTH,
    CONTACT_PANEL_WIDTH,
    contact_event_windows,
    moved_in_run,
)
from analyzer.report.contact_tables import contact_row, contact_timing_row, order_range
from analyzer.report.contacts import (
    contact_events,
    contact_families,
    contact_figure_path,
    family_stem,
    moved_contacts,
    write_contact_figures,
)
from analyzer.report.figures import DPI, FIGSIZE
from analyzer.report.reproduction import build_report

ROOT = Path(__file__).resolve().parents[1]

FOUR_FEET = [["c_a", "c_b", "c_c"], ["com"], ["posture"]]
THREE_FEET = [["c_a", "c_c"], ["com"], ["posture"]]
LIFTED = [["c_a", "c_c"], ["com"], ["lift"], ["posture"]]


def schedule_event(t: float, kind: str, old, new, qp: tuple[int, int]) -> dict:
    return {
        "t": t,
        "duration": 0.5,
        "kind": kind,
        "old": old,
        "new": new,
        "qp_count_min": qp[0],
        "qp_count_max": qp[1],
    }


def refinement_entry(t: float, order: float | None) -> dict:
    return {
        "t": t,
        "window_end": t + 0.7,
        "kind": "removal",
        "jump_dt": 1.0,
        "jump_dt2": 0.5,
        "order": order,
        "reason": None if order is not None else "no jump in the window",
    }


def contact(friction: float, jump: float) -> dict:
    return {"friction_margin_min": friction, "max_force_jump": {"inside": jump, "outside": 0.01}}


def synthetic(name: str, transition: str, *, robot: str = "solo12.urdf", refined=True) -> dict:
    """The metrics of a foot lift: c_b removed at 1 s (QPs 5-9), the lift task inserted
    at 1.5 s (20 QPs: not a contact event), c_b back at 3 s (QPs 6-12)."""
    m = {
        "name": name,
        "steps": 4001,
        "failed_steps": {"count": 0, "t": []},
        "case": {
            "name": name,
            "controller": "hqp",
            "transition": transition,
            "level": "torque",
            "robot": robot,
            "paper_source": "",
        },
        "continuity": {
            "jump_ratio": 3.0,
            "max_command_jump": 9.0,  # outside the windows: not the table's τ jump
            "events": [
                {"t": 1.0, "kind": "removal+insertion", "max_jump": 0.3, "window_end": 2.2},
                {"t": 3.0, "kind": "insertion", "max_jump": 0.5, "window_end": 3.7},
            ],
        },
        "timing": {
            "median_s": 1e-4,
            "p99_s": 2e-4,
            "qp_count_min": 3,
            "qp_count_max": 20,
            "transition": {
                "median_in_s": 2e-4,
                "median_out_s": 1e-4,
                "ratio": 2.0,
                "steps_in": 1500,
                "reason": None,
            },
        },
        "schedule_events": [
            schedule_event(1.0, "removal", FOUR_FEET, THREE_FEET, (5, 9)),
            schedule_event(1.5, "insertion", THREE_FEET, LIFTED, (4, 20)),
            schedule_event(3.0, "insertion", THREE_FEET, FOUR_FEET, (6, 12)),
        ],
        "contacts": {
            "dynamics_residual_max": 8e-9,
            "support_margin_min": 0.03,
            "contacts": {
                "c_a": contact(2.0, 0.1),
                "c_b": contact(-1e-9, 4.7),
                "c_c": contact(0.5, 0.2),
            },
        },
    }
    if refined:
        m["continuity"]["refinement"] = {
            "dt": 0.001,
            "dt_refined": 0.0005,
            "lead_s": 0.05,
            "events": [refinement_entry(1.0, 0.9), refinement_entry(3.0, 1.0)],
            "contacts": {
                "c_a": [refinement_entry(1.0, 0.2), refinement_entry(3.0, 0.3)],
                "c_b": [refinement_entry(1.0, 0.99), refinement_entry(3.0, None)],
                "c_c": [refinement_entry(1.0, 0.4), refinement_entry(3.0, 0.5)],
            },
        }
    return m


def test_families_are_the_runs_that_differ_only_by_their_transition():
    no_contacts = synthetic("z_abrupt", "abrupt")
    del no_contacts["contacts"]
    metrics = {
        "x_hqp": synthetic("x_hqp", "hqp"),
        "y_hqp": synthetic("y_hqp", "hqp"),  # alone: nothing to compare
        "x_abrupt": synthetic("x_abrupt", "abrupt"),
        "x_force_ramp": synthetic("x_force_ramp", "force_ramp", robot="g1.urdf"),
        "z_abrupt": no_contacts,
        "z_hqp": synthetic("z_hqp", "hqp"),
        "w": synthetic("w", "hqp"),  # no transition suffix
        "v_abrupt": synthetic("v_abrupt", "hqp"),  # the suffix is not its transition
        "v_hqp": synthetic("v_hqp", "hqp"),
    }
    families = contact_families(metrics)
    assert {stem: list(runs) for stem, runs in families.items()} == {
        "x": ["x_abrupt", "x_hqp"]  # in the order abrupt, force_ramp, hqp
    }
    assert family_stem("x_force_ramp", metrics["x_force_ramp"]) == "x"
    assert family_stem("w", metrics["w"]) is None
    assert family_stem("z_abrupt", no_contacts) is None
    metrics["x_force_ramp"]["case"]["robot"] = "solo12.urdf"
    assert list(contact_families(metrics)["x"]) == ["x_abrupt", "x_force_ramp", "x_hqp"]


def test_moved_contacts_are_those_a_schedule_event_inserts_or_removes():
    m = synthetic("x_hqp", "hqp")
    assert moved_contacts(m) == ("c_b",)
    assert [e["t"] for e in contact_events(m)] == [1.0, 3.0]  # not the lift's insertion
    m["schedule_events"][0]["new"] = [["c_c"], ["com"], ["posture"]]  # c_a removed too
    assert moved_contacts(m) == ("c_a", "c_b")


def test_order_range_skips_missing_orders():
    assert order_range(None) == NONE
    assert order_range([refinement_entry(1.0, None)]) == NONE
    assert order_range([refinement_entry(1.0, 0.5)]) == "0.5"
    entries = [refinement_entry(1.0, 1.0), refinement_entry(2.0, None), refinement_entry(3.0, 0.25)]
    assert order_range(entries) == "0.25–1"


def test_contact_row_quotes_the_moved_contact():
    m = synthetic("x_hqp", "hqp")
    row = contact_row("x_hqp", m, contact_figure_path("x"))
    assert row == [
        "x_hqp",
        "hqp",
        "c_b",
        "4.7",  # c_b's largest force jump inside the windows
        "0.5",  # the largest τ jump over the windows, not the run's 9.0
        "0.99",  # c_b's orders; the window without an order is skipped
        "0.9–1",
        "-1e-09 (c_b)",  # the lowest margin of every contact
        "0.03",
        "8e-09",
        "[figure](contact_transitions/x.png)",
    ]
    del m["continuity"]["refinement"]
    row = contact_row("x_hqp", m, contact_figure_path("x"))
    assert row[5] == row[6] == NONE  # not refined


def test_contact_row_of_several_moved_contacts_names_each():
    m = synthetic("x_hqp", "hqp")
    m["schedule_events"][0]["new"] = [["c_c"], ["com"], ["posture"]]
    row = contact_row("x_hqp", m, "f.png")
    assert row[2] == "c_a, c_b"
    assert row[3] == "c_a: 0.1; c_b: 4.7"
    assert row[5] == "c_a: 0.2–0.3; c_b: 0.99"


def test_contact_timing_row_counts_the_qps_of_the_contact_events():
    row = contact_timing_row("x_hqp", synthetic("x_hqp", "hqp"))
    assert row == [
        "x_hqp",
        "hqp",
        "removal at 1 s, insertion at 3 s",
        "5–12",  # the lift's insertion (up to 20 QPs) is no contact event
        "3–20",
        1500,
        "0.200",
        "0.100",
        "2",
    ]


def write_metrics(root: Path, metrics: dict[str, dict]) -> None:
    for name, m in metrics.items():
        (root / name).mkdir()
        (root / name / "metrics.json").write_text(json.dumps(m))


def test_report_has_the_contact_tables_only_with_a_family(tmp_path):
    pair = {n: synthetic(n, n.removeprefix("x_")) for n in ("x_hqp", "x_abrupt")}
    write_metrics(tmp_path, pair)
    report = build_report(tmp_path, ["x_hqp", "x_abrupt"])
    assert "## Contact transitions" in report
    assert "## QPs and step time with a contact transition in progress" in report
    section = report[report.index("## Contact transitions") :]
    rows = [line for line in section.splitlines() if line.startswith("| x_")]
    assert [r.split(" | ")[0] for r in rows[:2]] == ["| x_abrupt", "| x_hqp"]
    assert "[figure](contact_transitions/x.png)" in rows[0]
    alone = build_report(tmp_path, ["x_hqp"])
    assert "Contact transitions" not in alone and "contact transition in progress" not in alone


def shortened_lift(transition: str):
    """cases/solo12_lift_foot_<transition>.toml cut to 2.6 s (the HR contact's removal at
    2 s only) at dt = 2 ms."""
    path = ROOT / "cases" / f"solo12_lift_foot_{transition}.toml"
    raw = tomllib.loads(path.read_text())
    raw.update(duration=2.6, dt=0.002)
    raw["schedule"] = [e for e in raw["schedule"] if e["t"] < 2.6]
    return parse_case(raw, path)


@pytest.fixture(scope="module")
def lift_runs(tmp_path_factory):
    """The abrupt and hqp foot lifts, shortened, logged under one results folder."""
    from analyzer.simulation import run_case

    root = tmp_path_factory.mktemp("lift")
    metrics = {}
    for transition in ("abrupt", "hqp"):
        case = shortened_lift(transition)
        run_case(case, root, progress=False, figures=False)
        metrics[case.name] = json.loads((root / case.name / "metrics.json").read_text())
    return root, metrics


@pytest.mark.slow
def test_family_figure_of_a_real_foot_lift(lift_runs):
    root, metrics = lift_runs
    assert list(contact_families(metrics)) == ["solo12_lift_foot"]
    runs = {n.rsplit("_", 1)[1]: read_run(root / n / "run.mcap") for n in metrics}
    for run in runs.values():
        assert moved_in_run(run) == ("contact_hr",)
    hqp = runs["hqp"].contacts["contact_hr"]
    t = runs["hqp"].t
    ramp = (t > 2.0 + 1e-9) & (t < 2.5 - 1e-9)
    assert np.all(np.diff(hqp.activation[ramp]) < 0), "the hqp removal is gradual"
    (window,) = contact_event_windows(runs)  # both runs' windows at 2 s, merged
    assert window.t == pytest.approx(2.0) and window.window_end >= 2.5
    (path,) = write_contact_figures(root, metrics)
    assert path == root / contact_figure_path("solo12_lift_foot")
    height, width = imread(path).shape[:2]
    assert width == pytest.approx((CONTACT_PANEL_WIDTH + CONTACT_LEGEND_WIDTH) * DPI, abs=2)
    assert height == pytest.approx(FIGSIZE[1] * DPI, abs=2)
