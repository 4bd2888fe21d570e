"""Tests of analyzer.claims: criteria, verdicts, re-measured claims, Kim's QP counts."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from analyzer.case import list_cases, parse_case
from analyzer.claims import (
    check_claims,
    continuity_order,
    criterion_text,
    failing,
    judge,
    judge_all,
    kim_qp_count,
    remeasure_claims,
)
from analyzer.errors import CaseError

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
