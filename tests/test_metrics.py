"""Tests of analyzer.metrics on synthetic arrays with answers known in closed form."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from analyzer.errors import CaseError
from analyzer.log import RunData, TaskSeries
from analyzer.metrics import (
    MARGIN_S,
    command_jumps,
    compute_metrics,
    event_windows,
    failed_steps,
    timing_metrics,
)
from analyzer.metrics.continuity import jump_ratio

DT = 0.01  # s
K = 301  # steps: t = 0 .. 3 s


def times() -> np.ndarray:
    return np.arange(K) * DT


def series(activation, level=0, residual=None, truncated=None, dim=2) -> TaskSeries:
    n = len(activation)
    res = np.zeros(n) if residual is None else np.asarray(residual, dtype=float)
    return TaskSeries(
        level=np.full(n, level) if np.isscalar(level) else np.asarray(level),
        activation=np.asarray(activation, dtype=float),
        value=np.zeros((n, dim)),
        target=np.zeros((n, dim)),
        error=np.zeros((n, dim)),
        error_norm=np.zeros(n),
        residual=res,
        truncated_residual=res.copy() if truncated is None else np.asarray(truncated, float),
    )


def make_run(command, *, schedule=None, tasks=None, found=None, step_time=None, qp=None):
    t = times()[: len(command)]
    n = len(t)
    case = {"name": "synthetic"}
    if schedule is not None:
        case["schedule"] = schedule
    return RunData(
        path=Path("synthetic/run.mcap"),
        t=t,
        q=np.zeros((n, 2)),
        dq=np.zeros((n, 2)),
        command=np.asarray(command, dtype=float),
        step_time_s=np.full(n, 1e-4) if step_time is None else np.asarray(step_time, float),
        qp_count=np.ones(n, dtype=int) if qp is None else np.asarray(qp),
        found=np.ones(n, dtype=bool) if found is None else np.asarray(found),
        status=["ok"] * n,
        tasks={"ee": series(np.ones(n))} if tasks is None else tasks,
        stacks=[(("ee",),)] * n,
        events=[],
        case=case,
        environment={},
        control_level="velocity",
    )


def stack_change(t_event: float, duration: float) -> list[dict]:
    return [
        {"t": 0.0, "duration": 0.0, "stack": [["ee"]], "profile": "cubic"},
        {"t": t_event, "duration": duration, "stack": [["ee"], ["post"]], "profile": "cubic"},
    ]


def ramp(slope: float = 0.3) -> np.ndarray:
    """u(t) = slope * (t, -2 t): every jump equals 2 * slope * DT."""
    t = times()
    return np.column_stack([slope * t, -2.0 * slope * t])


def test_command_jumps_is_the_inf_norm_of_differences():
    u = np.array([[0.0, 0.0], [1.0, -3.0], [1.5, -3.0], [np.nan, 0.0], [0.0, 0.0]])
    j = command_jumps(u)
    np.testing.assert_allclose(j[:2], [3.0, 0.5])
    assert np.isnan(j[2]) and np.isnan(j[3])
    assert command_jumps(np.zeros((1, 3))).shape == (0,)


def test_step_of_known_height_and_time():
    u = np.zeros((K, 2))
    u[173:, 1] = -0.7  # a step of 0.7 at t = 1.73 s
    m = compute_metrics(make_run(u))["continuity"]
    assert m["max_command_jump"] == pytest.approx(0.7)
    assert m["max_command_jump_t"] == pytest.approx(1.73)
    assert m["jump_ratio"] is None and m["jump_ratio_reason"] == "no events"


def test_smooth_ramp_through_an_event_gives_ratio_one():
    run = make_run(ramp(), schedule=stack_change(1.0, 0.5))
    m = compute_metrics(run)
    c = m["continuity"]
    assert c["jump_ratio"] == pytest.approx(1.0, rel=1e-9)
    (ev,) = c["events"]
    assert ev["kind"] == "insertion"
    assert ev["t"] == pytest.approx(1.0) and ev["duration"] == pytest.approx(0.5)
    assert ev["window_end"] == pytest.approx(1.5 + MARGIN_S)
    assert ev["max_jump"] == pytest.approx(2 * 0.3 * DT)
    json.dumps(m, allow_nan=False)  # JSON-serialisable, no NaN/inf


def test_abrupt_step_inside_the_window_gives_large_ratio():
    u = ramp()
    h = 0.5
    u[120:, 0] += h  # abrupt jump at t = 1.2 s, inside [1.0, 1.0 + 0.2]
    c = compute_metrics(make_run(u, schedule=stack_change(1.0, 0.0)))["continuity"]
    base = 2 * 0.3 * DT  # every other jump (inf-norm dominated by the second component)
    expected = max(h + 0.3 * DT, base) / base
    assert c["jump_ratio"] == pytest.approx(expected, rel=1e-9)
    assert c["jump_ratio"] > 50
    assert c["events"][0]["max_jump_t"] == pytest.approx(1.2)
    assert c["max_command_jump"] == pytest.approx(h + 0.3 * DT)


def test_jump_outside_the_window_does_not_count_inside():
    u = ramp()
    u[250:, 0] += 1.0  # at t = 2.5 s, after the window [1.0, 1.2]
    c = compute_metrics(make_run(u, schedule=stack_change(1.0, 0.0)))["continuity"]
    assert c["events"][0]["max_jump"] == pytest.approx(2 * 0.3 * DT)
    assert c["max_command_jump_t"] == pytest.approx(2.5)
    assert c["jump_ratio"] == pytest.approx(1.0)  # one outlier is above the 99th percentile


def test_degenerate_ratios():
    const = np.ones((K, 2))
    c = compute_metrics(make_run(const, schedule=stack_change(1.0, 0.1)))["continuity"]
    assert c["jump_ratio"] == 1.0  # nothing jumps anywhere
    u = const.copy()
    u[110:] = 2.0
    c = compute_metrics(make_run(u, schedule=stack_change(1.0, 0.1)))["continuity"]
    assert c["jump_ratio"] is None and "constant" in c["jump_ratio_reason"]
    c = compute_metrics(make_run(ramp(), schedule=stack_change(0.0 + DT, 3.0)))["continuity"]
    assert c["jump_ratio"] is None and "outside" in c["jump_ratio_reason"]


def test_jump_ratio_divides_by_the_99th_percentile_of_uneven_outside_jumps():
    # 0, 1, 4, ..., 81 outside (shuffled, one failed step): the 99th percentile with linear
    # interpolation sits at rank 9 * 0.99 = 8.91 of the sorted ten, 64 + 0.91 (81 - 64)
    outside = np.array([49.0, 0.0, 81.0, 4.0, np.nan, 64.0, 1.0, 36.0, 9.0, 25.0, 16.0])
    p99 = 64.0 + 0.91 * 17.0
    ratio, reason = jump_ratio(np.array([3.0, 2.0 * p99, np.nan]), outside, True)
    assert ratio == pytest.approx(2.0, rel=1e-12) and reason is None
    # 101 outside jumps 0.01 .. 1.01: rank 100 * 0.99 = 99, the second largest, 1.00
    outside = 0.01 * np.random.default_rng(3).permutation(np.arange(1, 102))
    ratio, _ = jump_ratio(np.array([0.5, 2.0]), outside, True)
    assert ratio == pytest.approx(2.0 / 1.00, rel=1e-12)


def test_jump_ratio_of_a_run_with_a_few_large_jumps_outside():
    jumps = np.full(K - 1, 0.01)  # jumps[j] = |u_{j+1} - u_j|, dated t_{j+1}
    big = {10: 0.05, 30: 0.06, 200: 0.07, 250: 0.08, 299: 0.09}  # outside [1.0, 1.2]
    for j, height in big.items():
        jumps[j] = height
    jumps[110] = 0.5  # t = 1.11 s, inside
    signs = np.where(np.arange(K - 1) % 3 == 0, -1.0, 1.0)
    u = np.zeros((K, 2))
    u[1:, 0] = np.cumsum(signs * jumps)
    c = compute_metrics(make_run(u, schedule=stack_change(1.0, 0.0)))["continuity"]
    # inside: the jumps with t_k in [1.0, 1.2 + DT] (interval [t_{k-1}, t_k] overlaps the
    # window), k = 100..121: 22 of them; outside 278, sorted: 273 x 0.01, 0.05, ..., 0.09.
    # The 99th percentile sits at rank 277 * 0.99 = 274.23: 0.06 + 0.23 (0.07 - 0.06)
    p99 = 0.06 + 0.23 * 0.01
    assert c["jump_ratio"] == pytest.approx(0.5 / p99, rel=1e-9)
    assert c["events"][0]["max_jump"] == pytest.approx(0.5)
    assert c["max_command_jump_t"] == pytest.approx(1.11)


def test_activation_events_and_merging():
    t = times()
    a = np.clip((t - 2.0) / 0.5, 0.0, 1.0)  # leaves 0 after t = 2.0, reaches 1 at t = 2.5
    down = np.clip(1.0 - (t - 0.5) / 0.2, 0.0, 1.0)  # 1 -> 0 over [0.5, 0.7]
    tasks = {"ee": series(np.ones(K)), "limit": series(a), "avoid": series(down)}
    windows = event_windows(make_run(ramp(), tasks=tasks, schedule=stack_change(2.1, 0.0)))
    assert len(windows) == 2
    first, second = windows
    assert first.kind == "deactivation"
    assert first.t == pytest.approx(0.5 + DT) and first.end == pytest.approx(0.7)
    # the schedule event at 2.1 s overlaps the activation of 'limit': one merged window
    assert second.kind == "insertion" and second.schedule
    assert second.t == pytest.approx(2.0 + DT)
    assert second.end == pytest.approx(2.5)
    assert second.window_end == pytest.approx(2.5 + MARGIN_S)
    assert "limit" in second.label


def test_one_step_activation_is_an_event():
    a = np.zeros(K)
    a[150:] = 1.0
    (w,) = event_windows(make_run(ramp(), tasks={"x": series(a)}))
    assert w.kind == "activation" and w.t == pytest.approx(1.5) and w.duration == 0.0


def test_per_event_qp_counts():
    qp = np.ones(K, dtype=int)
    qp[100:125] = 3  # during the event window [1.0, 1.25]
    qp[126] = 1
    c = compute_metrics(make_run(ramp(), schedule=stack_change(1.0, 0.05), qp=qp))["continuity"]
    ev = c["events"][0]
    assert (ev["qp_count_min"], ev["qp_count_max"]) == (1, 3)


def test_priority_violation_zero_for_a_strict_hierarchy():
    res = np.linspace(0.0, 1.0, K)
    tasks = {"ee": series(np.ones(K), residual=res, truncated=res)}
    pv = compute_metrics(make_run(ramp(), tasks=tasks))["priority_violation"]
    assert pv["ee"] == {"max": 0.0, "mean": 0.0, "steps": K}


def test_priority_violation_only_where_fully_active():
    t = times()
    act = np.ones(K)
    act[:50] = 0.5  # partially active: excluded
    trunc = np.zeros(K)
    res = np.full(K, 0.2)  # violation 0.2 where fully active ...
    res[:50] = 9.0  # ... but 9 where partially active
    res[(t >= 1.0) & (t <= 1.3)] = 5.0  # and 5 during the schedule event (excluded)
    res[250:260] = 0.6  # a larger violation while fully active
    level = np.zeros(K, dtype=int)
    level[290:] = -1  # removed from the stack: excluded
    res[290:] = 7.0
    tasks = {"ee": series(act, level=level, residual=res, truncated=trunc)}
    run = make_run(ramp(), tasks=tasks, schedule=stack_change(1.0, 0.3))
    pv = compute_metrics(run)["priority_violation"]["ee"]
    used = (act == 1.0) & ~((t >= 1.0 - 1e-9) & (t <= 1.3 + 1e-9)) & (level >= 0)
    assert pv["steps"] == int(used.sum())
    assert pv["max"] == pytest.approx(0.6)
    assert pv["mean"] == pytest.approx((0.2 * (used.sum() - 10) + 0.6 * 10) / used.sum())


def test_priority_violation_without_truncated_residuals():
    tasks = {"ee": series(np.ones(K), residual=np.ones(K), truncated=np.full(K, np.nan))}
    pv = compute_metrics(make_run(ramp(), tasks=tasks))["priority_violation"]["ee"]
    assert pv["max"] is None and pv["mean"] is None and pv["steps"] == 0
    assert pv["reason"].startswith("no truncated-cascade residual logged")


def test_priority_violation_says_why_it_is_null():
    t = times()
    res = np.zeros(K)
    level = np.zeros(K, dtype=int)
    tasks = {
        "weak": series(0.048 * np.sin(np.pi * t / t[-1]), residual=res),  # peaks at 0.048
        "out": series(np.ones(K), level=-1, residual=res),
        "during": series(np.where((t >= 1.0) & (t <= 1.3), 1.0, 0.5), level=level, residual=res),
        "ok": series(np.ones(K), residual=res),
    }
    run = make_run(ramp(), tasks=tasks, schedule=stack_change(1.0, 0.3))
    pv = compute_metrics(run)["priority_violation"]
    assert pv["weak"]["reason"] == "never fully active (max activation 0.048)"
    assert pv["out"]["reason"] == "never in the stack"
    assert pv["during"]["reason"] == "fully active only during schedule events"
    in_event = (t >= 1.0 - 1e-9) & (t <= 1.3 + 1e-9)
    assert "reason" not in pv["ok"] and pv["ok"]["steps"] == K - int(in_event.sum())


def test_timing_statistics_of_uniform_integers():
    x = np.arange(1, 101) * 1e-6  # 1..100 µs, shuffled
    x = np.random.default_rng(0).permutation(x)
    qp = np.array([2, 5, 3] * 33 + [4])
    m = timing_metrics(x, qp)
    assert m["median_s"] == pytest.approx(50.5e-6)
    assert m["mean_s"] == pytest.approx(50.5e-6)
    assert m["max_s"] == pytest.approx(100e-6)
    assert m["p90_s"] == pytest.approx(90.1e-6)  # linear interpolation: 1 + 0.9 * 99
    assert m["p99_s"] == pytest.approx(99.01e-6)
    assert m["std_s"] == pytest.approx(math.sqrt((100**2 - 1) / 12) * 1e-6)
    assert (m["qp_count_min"], m["qp_count_max"]) == (2, 5)
    empty = timing_metrics(np.zeros(0), np.zeros(0, dtype=int))
    assert all(v is None for v in empty.values())


def test_failed_steps():
    found = np.ones(K, dtype=bool)
    found[[10, 200]] = False
    assert failed_steps(times(), found) == {
        "count": 2,
        "t": [pytest.approx(0.1), pytest.approx(2.0)],
    }
    u = ramp()
    u[10] = np.nan
    m = compute_metrics(make_run(u, found=found))
    assert m["failed_steps"]["count"] == 2
    assert m["continuity"]["max_command_jump"] == pytest.approx(2 * 0.3 * DT)  # NaN ignored


def test_bad_schedule_names_the_key():
    run = make_run(ramp(), schedule=[{"t": "soon", "stack": [["ee"]]}])
    with pytest.raises(CaseError, match=r"analyzer.case/schedule\[0\]"):
        compute_metrics(run)


def test_empty_run():
    run = make_run(np.zeros((0, 2)), tasks={})
    m = compute_metrics(run)
    assert m["steps"] == 0 and m["continuity"]["max_command_jump"] is None
    json.dumps(m, allow_nan=False)


def test_step_time_with_a_transition_over_without():
    step_time = np.full(K, 1e-4)
    step_time[100:151] = 3e-4  # t in [1.0, 1.5]: the event itself, not its margin
    step_time[0] = 5e-2  # a warm-up step moves a mean, not the median
    run = make_run(ramp(), schedule=stack_change(1.0, 0.5), step_time=step_time)
    tr = compute_metrics(run)["timing"]["transition"]
    assert (tr["steps_in"], tr["steps_out"]) == (51, K - 51)
    assert tr["median_in_s"] == pytest.approx(3e-4) and tr["median_out_s"] == pytest.approx(1e-4)
    assert tr["ratio"] == pytest.approx(3.0) and tr["reason"] is None
    short = compute_metrics(make_run(ramp(), schedule=stack_change(1.0, 0.05)))["timing"]
    assert short["transition"]["ratio"] is None  # 6 steps in transition
    assert "6 steps in transition" in short["transition"]["reason"]
    assert compute_metrics(make_run(ramp()))["timing"]["transition"]["steps_in"] == 0


def test_schedule_events_carry_stacks_and_qp_counts_in_progress():
    qp = np.ones(K, dtype=int)
    qp[100:106] = 3  # t in [1.0, 1.05], the transition
    qp[106:130] = 2  # after it, inside the margin: not in progress
    run = make_run(ramp(), schedule=stack_change(1.0, 0.05), qp=qp)
    (ev,) = compute_metrics(run)["schedule_events"]
    assert ev["kind"] == "insertion" and ev["old"] == [["ee"]] and ev["new"] == [["ee"], ["post"]]
    assert (ev["qp_count_min"], ev["qp_count_max"]) == (3, 3)
    (abrupt,) = compute_metrics(make_run(ramp(), schedule=stack_change(1.0, 0.0), qp=qp))[
        "schedule_events"
    ]
    assert (abrupt["qp_count_min"], abrupt["qp_count_max"]) == (3, 3)  # the step at t alone


def test_first_calls_are_kept_out_of_the_timing_statistics():
    from analyzer.metrics.timing import timing_metrics

    times = np.array([0.015, 1e-4, 2e-4, 0.012, 1e-4])
    first = np.array([True, False, False, True, False])
    stats = timing_metrics(times, np.zeros(5, int), first)
    assert stats["max_s"] == pytest.approx(2e-4) and stats["median_s"] == pytest.approx(1e-4)
    assert stats["first_calls"] == 2 and stats["first_call_max_s"] == pytest.approx(0.015)
    assert timing_metrics(times, np.zeros(5, int))["max_s"] == pytest.approx(0.015)


def test_violated_levels_count_fully_active_tasks_with_a_residual():
    from analyzer.metrics.violation import TOLERANCE, violated_levels

    levels = np.array([[0, 1, 1], [0, 1, 2], [0, -1, 1], [0, 1, 1]])
    act = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [1.0, 1.0, 0.5], [0.5, 1.0, 1.0]])
    res = np.array(
        [[0.0, 1e-3, 2e-3], [1e-3, 0.0, 1e-3], [1.0, 1.0, 1.0], [1.0, 0.5 * TOLERANCE, 0.0]]
    )
    # step 0: level 1 twice -> 1; step 1: levels 0 and 2 -> 2; step 2: a task out of the
    # stack and a partial one do not count -> 1 (level 0); step 3: partial / within tol -> 0
    assert violated_levels(levels, act, res).tolist() == [1, 2, 1, 0]


def test_max_force_jump_inside_and_outside_the_windows_by_hand():
    """A contact removed at 0.2 s (window [0.2, 0.25] s): the removal's 5.5 N jump is
    inside; 0.5 N at 0.1 s and 2 N (y component, ∞-norm) at 0.4 s are outside; the jump
    into the failed step's NaN force at 0.5 s is ignored."""
    from analyzer.metrics.contacts import max_force_jump
    from analyzer.metrics.continuity import EventWindow

    t = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    f = np.array([[0, 0, 5], [0, 0, 5.5], [0, 0, 0], [0, 0, 0], [1, -2, 0], [np.nan] * 3])
    window = EventWindow(0.2, 0.2, 0.25, "removal", "contact removed", True)
    got = max_force_jump(t, f, [window])
    assert got == {
        "inside": 5.5,
        "inside_t": 0.2,
        "outside": 2.0,
        "outside_t": 0.4,
        "events": [{"t": 0.2, "label": "contact removed", "max_jump": 5.5, "max_jump_t": 0.2}],
    }
    assert max_force_jump(t, f, [])["inside"] is None  # no window: nothing inside
    assert max_force_jump(t, f, [])["outside"] == 5.5
