"""Tests of analyzer.claims: quantities on hand-made runs, criteria, verdicts, re-measured
claims, Kim's QP counts."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from analyzer.case import list_cases, parse_case
from analyzer.claims import (
    QUANTITIES,
    border_crossings,
    check_claims,
    continuity_order,
    criterion_text,
    failing,
    judge,
    judge_all,
    kim_qp_count,
    measure_claims,
    remeasure_claims,
)
from analyzer.errors import CaseError
from analyzer.log import RunData, TaskSeries
from analyzer.log.contacts import ContactSeries

ROOT = Path(__file__).resolve().parents[1]


def claim(measured, criterion, quantity="min_task_value", args=None, unit="cm"):
    return {
        "claim": "c",
        "quantity": quantity,
        "args": {"task": "obstacle", "scale": 100.0} if args is None else args,
        "unit": unit,
        "criterion": criterion,
        "measured": measured,
        "error": "",
    }


def test_criterion_written_out_and_judged():
    c = claim(18.1, {"op": ">", "value": 15.0, "why": "d_ref"})
    assert criterion_text(c) == "min obstacle > 15 cm (d_ref)"
    v = judge(c)
    assert v.holds is True and v.text == "holds"
    low = judge(claim(14.9, {"op": ">", "value": 15.0}))
    assert low.holds is False and low.text == "does not hold"
    assert judge(claim(15.0, {"op": ">=", "value": 15.0})).holds is True
    assert judge(claim(15.0, {"op": "<", "value": 15.0})).holds is False


def test_unmeasured_claims_are_not_judged_and_fail():
    c = claim(None, {"op": ">=", "value": 0.8}) | {"error": "KeyError: continuity.refinement"}
    v = judge(c)
    assert v.holds is None and "refinement" in v.text
    assert failing(c, v)
    free = claim(3.0, {})
    assert judge(free).holds is None and not failing(free, judge(free))


def test_cross_case_criterion_uses_the_same_claim_of_the_other_case():
    args = {"joint": 0}
    crit = {"op": ">", "case": "abrupt"}
    claims = {
        "hqp": [claim(5.76, crit, "max_abs_joint_deg", args, "deg")],
        "abrupt": [
            claim(9.0, {}, "max_abs_joint_deg", {"joint": 1}, "deg"),  # other args: not it
            claim(5.07, {}, "max_abs_joint_deg", args, "deg"),
        ],
    }
    (v,) = judge_all(claims)["hqp"]
    assert v.holds is True
    assert v.criterion == "max |q1| > abrupt's (5.07 deg)"
    (missing,) = judge_all({"hqp": claims["hqp"]})["hqp"]
    assert missing.holds is None and "abrupt not in this report" in missing.reason


def test_continuity_order_quantity_and_remeasure():
    metrics = {"continuity": {"refinement": {"events": [{"order": 0.98}, {"order": None}]}}}
    metrics["continuity"]["refinement"]["events"].append({"order": 1.02})
    assert continuity_order(None, metrics, "min") == 0.98
    assert continuity_order(None, metrics, "max") == 1.02
    with pytest.raises(KeyError, match="refinement"):
        continuity_order(None, {"continuity": {}})
    before = [
        claim(None, {"op": ">=", "value": 0.8}, "continuity_order", {"stat": "min"}, ""),
        claim(18.1, {"op": ">", "value": 15.0}),
    ]
    after = remeasure_claims(before, metrics)
    assert after[0]["measured"] == 0.98 and after[0]["error"] == ""
    assert after[0]["criterion"] == {"op": ">=", "value": 0.8}
    assert after[1] == before[1]


def test_kim_qp_counts_match_the_papers_worked_examples():
    # Kim 2019 Sec. III: "four" QPs for eq. (13) (replace T1 by T2 with two tasks) and
    # "six" for eq. (17) (swap of two tasks)
    assert kim_qp_count("replacement", [["T1"], ["T3"]], [["T2"], ["T3"]])[1] == 4
    assert kim_qp_count("swap", [["T1"], ["T2"]], [["T2"], ["T1"]])[1] == 6
    formula, value = kim_qp_count("swap", [["a"], ["b"], ["c"]], [["b"], ["a"], ["c"]])
    assert value == 3 * 3 - 2 * 1 + 2 and formula.startswith("3n − 2k + 2, n = 3, k = 1")
    assert kim_qp_count("swap", [["a"], ["b"], ["c"]], [["a"], ["c"], ["b"]])[1] == 9 - 4 + 2
    assert kim_qp_count("swap", [["a"], ["b"], ["c"]], [["c"], ["b"], ["a"]])[1] is None
    assert kim_qp_count("insertion", [["a"]], [["a"], ["b"]]) == (
        "not stated (insertion, eq. (11))",
        None,
    )


def load_raw(name: str) -> tuple[dict, Path]:
    path = ROOT / "cases" / f"{name}.toml"
    return tomllib.loads(path.read_text()), path


@pytest.mark.parametrize(
    ("criterion", "key"),
    [
        ({"op": "~", "value": 1.0}, "paper.claims[0].criterion.op"),
        ({"op": ">"}, "paper.claims[0].criterion"),
        ({"op": ">", "value": 1.0, "case": "x"}, "paper.claims[0].criterion"),
        ({"op": ">", "value": "big"}, "paper.claims[0].criterion.value"),
        ({"op": ">", "value": 1.0, "margin": 2}, "paper.claims[0].criterion"),
    ],
)
def test_bad_criterion_names_the_key(criterion, key):
    raw, path = load_raw("planar_insertion_idv")
    raw["paper"]["claims"][0]["criterion"] = criterion
    with pytest.raises(CaseError) as info:
        check_claims(parse_case(raw, path), {"ee": None, "link2": None}, 3)
    assert info.value.key == key and str(path) in str(info.value)


def test_every_shipped_claim_has_a_criterion():
    for path in list_cases():
        raw = tomllib.loads(path.read_text())
        for i, c in enumerate(raw.get("paper", {}).get("claims", [])):
            assert "criterion" in c, f"{path.name}: paper.claims[{i}] has no criterion"


def test_claims_that_need_the_refinement_are_not_failed_without_it():
    from analyzer.claims import Verdict, failing

    claim = {
        "quantity": "continuity_order",
        "criterion": {"op": ">=", "value": 0.8},
        "measured": None,
    }
    unjudged = Verdict("continuity order ≥ 0.8", None, "no run at dt/2")
    assert failing(claim, unjudged) and not failing(claim, unjudged, refined=False)
    other = {**claim, "quantity": "metric"}
    assert failing(other, unjudged, refined=False)


# --- every quantity on a hand-made run -------------------------------------------------
# Five steps, three joints. Each column is chosen so that a plausible slip gives another
# number: the largest |q0| is a negative sample, the tasks' columns have different minima,
# the largest |u| of joint 2 is below the largest |u| of all joints.

RAD = 180.0 / math.pi  # deg per rad, written out (not np.degrees)

HAND_Q = np.array(
    [
        [0.1, 1.0, -2.0],
        [-0.5, 1.2, -1.0],
        [0.3, 0.9, 0.0],
        [0.2, 1.1, 0.5],
        [0.0, 1.0, 0.4],
    ]
)  # rad
HAND_DQ = np.array(
    [
        [0.0, 0.0, 0.0],
        [0.1, 0.4, 0.0],
        [0.0, -0.9, 0.0],
        [0.0, 0.2, 0.0],
        [0.0, 0.0, 0.0],
    ]
)  # rad/s
HAND_U = np.array(
    [
        [0.1, 0.0, 0.1],
        [-3.0, 0.0, -2.5],
        [0.2, 0.0, 1.0],
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.3],
    ]
)  # rad/s
OBSTACLE = np.array(
    [
        [0.30, 0.05, 0.70],
        [0.25, 0.02, 0.60],
        [0.18, 0.04, 0.65],
        [0.22, 0.03, 0.90],
        [0.27, 0.01, 0.80],
    ]
)  # m
OUTER = np.array([[0.0, 0.0], [0.5, 0.5], [0.8, 1.5], [0.9, 1.9], [1.0, 2.0]])  # m
INNER_TARGET = np.array([[1.0, 1.0], [2.0, 2.0], [3.0, 4.0], [3.5, 5.0], [4.0, 6.0]])  # m
# last target - last outer point = (3, 4), |.| = 5: with radius 0.5 the closest point of
# the circle is (1, 2) + 0.1 (3, 4) = (1.3, 2.4); the inner task ends at (1.6, 2.0),
# (0.3, -0.4) from it: 0.5 m
INNER_VALUE = np.array([[0.0, 0.0], [1.0, 1.0], [1.3, 2.4], [1.5, 2.2], [1.6, 2.0]])  # m
LIMIT_ACTIVATION = np.array([0.0, 0.3, 1.0, 0.0, 0.5])  # on at k = 1, off at 3, on at 4
HAND_METRICS = {
    "continuity": {
        "jump_ratio": 1.7,
        "refinement": {
            "events": [{"order": 0.9}, {"order": None}, {"order": 0.4}],
            "contacts": {
                "foot": [{"order": 1.0}, {"order": None}, {"order": 0.2}],
                "hand": [{"order": 0.7}, {"order": 0.95}, {"order": None}],
            },
        },
    }
}
# two contacts over the 5 steps: the foot carries 10, 10.5, 9, 10, 10 N (active), the hand
# 0 (inactive, ignored) then 4 and 8 N (active at k = 3, 4)
FOOT_FZ = np.array([10.0, 10.5, 9.0, 10.0, 10.0])
HAND_FZ = np.array([0.0, 0.0, 0.0, 4.0, 8.0])


def contact_series_of(fz, active) -> ContactSeries:
    n = len(fz)
    force = np.zeros((n, 3))
    force[:, 2] = fz
    return ContactSeries(
        force=force,
        torque=None,
        active=np.asarray(active, dtype=bool),
        activation=np.asarray(active, dtype=float),
        friction_margin=np.zeros(n),
        position=np.zeros((n, 3)),
    )


def task_series(value, target=None, activation=None) -> TaskSeries:
    value = np.asarray(value, dtype=float)
    n = value.shape[0]
    return TaskSeries(
        level=np.zeros(n, dtype=int),
        activation=np.ones(n) if activation is None else np.asarray(activation, dtype=float),
        value=value,
        target=np.zeros_like(value) if target is None else np.asarray(target, dtype=float),
        error=np.zeros_like(value),
        error_norm=np.zeros(n),
        residual=np.zeros(n),
        truncated_residual=np.zeros(n),
    )


def hand_run(case: dict | None = None, **tasks: TaskSeries) -> RunData:
    n = HAND_Q.shape[0]
    default = {
        "obstacle": task_series(OBSTACLE),
        "outer": task_series(OUTER),
        "inner": task_series(INNER_VALUE, INNER_TARGET),
        "limit": task_series(np.zeros((n, 1)), activation=LIMIT_ACTIVATION),
    }
    return RunData(
        path=Path("hand/run.mcap"),
        t=np.arange(n) * 0.01,
        q=HAND_Q,
        dq=HAND_DQ,
        command=HAND_U,
        step_time_s=np.full(n, 1e-4),
        qp_count=np.ones(n, dtype=int),
        found=np.ones(n, dtype=bool),
        status=["ok"] * n,
        tasks=default | tasks,
        stacks=[(("obstacle",),)] * n,
        events=[],
        case={"name": "hand"} if case is None else case,
        environment={},
        control_level="velocity",
        contacts={
            "foot": contact_series_of(FOOT_FZ, [True] * 5),
            "hand": contact_series_of(HAND_FZ, [False, False, False, True, True]),
        },
    )


HAND_VALUES = [
    ("max_abs_joint_deg", {"joint": 0}, 0.5 * RAD),  # |-0.5| > max q0 = 0.3
    ("max_abs_joint_deg", {"joint": 2}, 2.0 * RAD),  # |-2.0| > max q2 = 0.5
    ("joint_range_deg", {"joint": 0}, [-0.5 * RAD, 0.3 * RAD]),
    ("joint_range_deg", {"joint": 1}, [0.9 * RAD, 1.2 * RAD]),
    ("min_joint", {"joint": 0}, -0.5),
    ("min_joint", {"joint": 1}, 0.9),
    ("min_task_value", {"task": "obstacle"}, 0.18),  # column 0 by default
    ("min_task_value", {"task": "obstacle", "index": 2}, 0.60),
    ("min_task_value", {"task": "obstacle", "index": 0, "scale": 100.0}, 18.0),
    ("min_task_value", {"task": "obstacle", "index": 1, "scale": 100.0}, 1.0),
    ("final_task_value", {"task": "obstacle"}, [0.27, 0.01, 0.80]),
    ("final_task_value", {"task": "inner"}, [1.6, 2.0]),
    ("closest_reachable_error", {"outer": "outer", "inner": "inner", "radius": 0.5}, 0.5),
    # radius 2.5: closest point (1, 2) + 0.5 (3, 4) = (2.5, 4.0), from (1.6, 2.0):
    # (0.9, 2.0), |.| = sqrt(0.81 + 4)
    ("closest_reachable_error", {"outer": "outer", "inner": "inner", "radius": 2.5}, 4.81**0.5),
    ("border_crossings", {"task": "limit"}, 3),
    ("max_abs_command", {}, 3.0),  # joint 0, negative
    ("max_abs_command", {"joint": 2}, 2.5),  # |-2.5| > max u2 = 1.0
    ("max_abs_command", {"joint": 1}, 0.0),
    ("max_abs_joint_velocity", {"joint": 1}, 0.9),  # |-0.9| > max dq1 = 0.4
    ("max_abs_joint_velocity", {"joint": 0}, 0.1),
    ("metric", {"path": "continuity.jump_ratio"}, 1.7),
    ("continuity_order", {}, 0.4),  # min over the events with an order
    ("continuity_order", {"stat": "max"}, 0.9),
    ("contact_continuity_order", {}, 0.2),  # min over both contacts' windows
    ("contact_continuity_order", {"contact": "hand", "stat": "max"}, 0.95),
    ("contact_continuity_order", {"contact": "foot", "stat": "max"}, 1.0),
    ("contact_normal_force_error", {"value": 10.0}, 6.0),  # the hand's 4 N, active
    ("contact_normal_force_error", {"value": 6.0}, 4.5),  # the foot's 10.5 N
    ("metric", {"path": "continuity.refinement.events.2.order"}, 0.4),  # a list index
]


@pytest.mark.parametrize(("quantity", "args", "expected"), HAND_VALUES)
def test_quantity_on_a_hand_made_run(quantity, args, expected):
    measured = QUANTITIES[quantity](hand_run(), HAND_METRICS, **args)
    assert measured == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert type(measured) is type(expected)  # plain Python numbers / lists: JSON as they are


def test_every_quantity_has_a_hand_made_value():
    assert {q for q, _, _ in HAND_VALUES} == set(QUANTITIES)


@pytest.mark.parametrize(
    ("activation", "crossings"),
    [
        ([0.0, 0.0, 0.3, 1.0, 0.0, 0.0, 0.5, 0.0, 0.0], 4),  # two rises, two falls
        ([1.0, 1.0, 0.0, 0.0, 1.0], 2),  # starts on: a fall, then a rise
        ([1.0, 0.0, 1.0, 0.0, 1.0, 0.0], 5),
        ([0.0, 1e-12, 0.0], 2),  # any activation > 0 is on
        ([0.2, 0.5, 1.0, 0.7], 0),  # moving but never at 0
        ([0.0, 0.0, 0.0], 0),
        ([0.7], 0),
    ],
)
def test_border_crossings_count_rises_and_falls(activation, crossings):
    a = np.asarray(activation)
    run = hand_run(limit=task_series(np.zeros((a.size, 1)), activation=a))
    assert border_crossings(run, {}, "limit") == crossings


def test_unknown_task_names_the_task_and_the_tasks_of_the_run():
    with pytest.raises(KeyError, match="'nowhere' not in the run"):
        QUANTITIES["min_task_value"](hand_run(), {}, task="nowhere")


def test_measure_claims_reports_every_claim_with_its_value_or_error():
    claims = [
        {
            "claim": "max angle of joint 1",
            "quantity": "max_abs_joint_deg",
            "args": {"joint": 0},
            "paper": "9.1°",
            "unit": "deg",
            "criterion": {"op": "<", "value": 30.0},
        },
        {"quantity": "min_task_value", "args": {"task": "obstacle", "index": 2, "scale": 100.0}},
        {"quantity": "min_task_value", "args": {"task": "gone"}},  # KeyError: kept, not dropped
        {"quantity": "min_joint", "args": {"joint": 7}},  # IndexError on this log
        {"quantity": "metric", "args": {"path": "continuity.jump_ratio"}},
    ]
    run = hand_run(case={"name": "hand", "paper": {"claims": claims}})
    first, second, missing, out_of_range, ratio = measure_claims(run, HAND_METRICS)
    assert first == {
        "claim": "max angle of joint 1",
        "quantity": "max_abs_joint_deg",
        "args": {"joint": 0},
        "paper": "9.1°",
        "unit": "deg",
        "criterion": {"op": "<", "value": 30.0},
        "measured": pytest.approx(0.5 * RAD, rel=1e-12),
        "error": "",
    }
    assert judge(first).holds is True  # 28.6 deg < 30 deg
    assert second["claim"] == "min_task_value" and second["paper"] == second["unit"] == ""
    assert second["measured"] == pytest.approx(60.0) and second["criterion"] == {}
    assert missing["measured"] is None and missing["error"].startswith("KeyError: ")
    assert "'gone'" in missing["error"]
    assert out_of_range["measured"] is None and out_of_range["error"].startswith("IndexError")
    assert ratio["measured"] == 1.7 and ratio["error"] == ""
    assert measure_claims(hand_run(), HAND_METRICS) == []  # a case without [paper]
