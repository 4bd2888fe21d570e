"""Kim's state-driven insertions hold wherever the abrupt one does (analyzer.robustness),
and the rules that make it so: consistent bounds, a cascade that cannot fail on them, the
state-driven events folded into the activation."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from analyzer.controllers.base import PlanQuery
from analyzer.controllers.hqp.controller import fold_state_event
from analyzer.robustness import LimitScenario, judge, limit_grid, obstacle_grid
from analyzer.tasks.base import consistent_bounds


@pytest.mark.parametrize(
    "scenario",
    [
        # the issue's measurements: elbow with soft gains, joint 1 at its lower limit, elbow stiff
        LimitScenario(joint=3, side="upper", kp=100.0),
        LimitScenario(joint=0, side="lower", kp=100.0),
        LimitScenario(joint=3, side="upper", kp=400.0, kd=40.0),
    ],
    ids=["elbow_soft", "joint1_lower", "elbow_stiff"],
)
def test_the_issue_scenarios_hold(scenario):
    verdict = judge(scenario)
    assert verdict.applies, verdict  # the abrupt insertion keeps the joint inside
    assert verdict.holds, verdict.problems
    assert verdict.hqp.failed_steps == 0 and verdict.hqp.extreme <= 0.0


@pytest.mark.slow
def test_a_seeded_grid_holds():
    """Robots, joints, sides, margins, buffers, gains, levels and events drawn at random,
    and the obstacle task: the HQP transition breaks no property where the abrupt holds."""
    verdicts = [judge(s) for s in [*limit_grid(7, 10), *obstacle_grid(7, 3)]]
    broken = [(v.scenario, v.problems) for v in verdicts if not v.holds]
    assert not broken, broken
    claimed = [v for v in verdicts if v.applies]
    assert len(claimed) >= 8, "the grid must judge something"  # not vacuous
    levels = {v.scenario.level for v in claimed}
    assert levels == {"velocity", "acceleration", "torque"}


def test_the_judge_catches_a_joint_past_its_limit():
    """The check can fail: the papers' position-only activation (lookahead = 0) with soft
    gains lets the HQP insertion through the limit where the abrupt one stops the joint."""
    case = LimitScenario(joint=3, side="upper", kp=100.0).case("hqp")
    raw = {**case.raw, "tasks": [dict(t) for t in case.raw["tasks"]]}
    raw["tasks"][0]["lookahead"] = 0.0
    from analyzer.case import parse_case
    from analyzer.simulation import prepare, run_prepared

    run = run_prepared(prepare(parse_case(raw), codegen=False), None, progress=False).run
    _, upper = LimitScenario(joint=3, side="upper").limits
    assert run.q[:, 3].max() > upper + 1e-3


def test_consistent_bounds_keeps_ordered_rows_and_meets_crossed_ones_in_the_middle():
    lo = ca.DM([-1.0, 2.0, -ca.inf, 0.5, -3.0])
    up = ca.DM([1.0, 1.0, ca.inf, 0.5, ca.inf])
    new_lo, new_up = consistent_bounds(lo, up)
    assert np.array_equal(np.array(new_lo).ravel(), [-1.0, 1.5, -np.inf, 0.5, -3.0])
    assert np.array_equal(np.array(new_up).ravel(), [1.0, 1.5, np.inf, 0.5, np.inf])


@pytest.mark.parametrize("level", ["velocity", "acceleration", "torque"])
@pytest.mark.parametrize("side", ["upper", "lower"])
def test_joint_limit_bounds_never_cross_and_the_push_wins(level, side):
    from analyzer.model import RobotModel
    from analyzer.simulation import prepare

    scenario = LimitScenario(robot="planar3", joint=1, side=side, level=level, kp=400.0)
    setup = prepare(scenario.case("hqp"), codegen=False)
    task = setup.tasks["jl"]
    model = RobotModel.from_urdf(setup.case.robot)
    q, dq = ca.SX.sym("q", model.nq), ca.SX.sym("dq", model.nq)
    ex = task.expressions(model, q, dq, ca.SX.sym("p", 0), level)
    f = ca.Function("b", [q, dq], [ex.lower, ex.upper])
    lower, upper = scenario.limits
    sign = 1.0 if side == "upper" else -1.0
    border = upper - task.buffer if side == "upper" else lower + task.buffer
    rng = np.random.default_rng(3)
    crossed = 0
    for _ in range(400):
        qj = border + sign * rng.uniform(-0.05, 0.3)
        vj = sign * rng.uniform(-1.0, 8.0)
        x, v = np.zeros(model.nq), np.zeros(model.nq)
        x[1], v[1] = qj, vj
        lo, up = (float(b) for b in f(x, v))
        assert lo <= up
        signal = qj if level == "velocity" else qj + task.lookahead * vj
        if sign * (signal - border) > 0:  # past the border: the push is the bound that binds
            gain = task.gains.gain if level == "velocity" else task.gains.kp
            push = gain * (border - qj) - (0.0 if level == "velocity" else task.gains.kd * vj)
            assert (up if side == "upper" else lo) == pytest.approx(push, rel=1e-12, abs=1e-12)
            limit = task.velocity_limit if level == "velocity" else task.acceleration_limit
            crossed += sign * push < -limit
    assert crossed > 10  # the grid reached the states where eq. (19) crosses


def test_a_state_driven_removal_is_folded_into_the_activation():
    old, new = (("jl",), ("ee",)), (("ee",),)
    shapes = {}
    q = fold_state_event(PlanQuery(old, new, 0.25, {"jl": 0.4}, shapes))
    assert (q.old, q.new, q.beta) == (old, old, 1.0)
    assert q.activation["jl"] == pytest.approx(0.4 * 0.75)
    q = fold_state_event(PlanQuery(new, old, 0.25, {"jl": 0.4}, shapes))  # insertion
    assert (q.old, q.new) == (old, old) and q.activation["jl"] == pytest.approx(0.1)
    # a reorder of kept tasks, or a task without a state activation, is not folded
    reorder = PlanQuery((("a",), ("jl",), ("b",)), (("b",), ("a",)), 0.5, {"jl": 1.0}, shapes)
    assert fold_state_event(reorder) is reorder
    plain = PlanQuery(old, new, 0.5, {}, shapes)
    assert fold_state_event(plain) is plain
