"""End-to-end runs on short cases, checked with the `mcap` reader (not our own reader)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest
from log_helpers import decoded_messages
from mcap.reader import make_reader

from analyzer.case import parse_case
from analyzer.controllers import CONTROLLERS, StepResult
from analyzer.errors import CaseError
from analyzer.log import read_run
from analyzer.simulation import prepare, run_case, simulate_logged

ROOT = Path(__file__).resolve().parents[1]


def short_case(name: str, duration: float = 0.3, **changes) -> object:
    raw = tomllib.loads((ROOT / "cases" / f"{name}.toml").read_text())
    raw["duration"] = duration
    for e in raw["schedule"]:
        if e["t"] > 0:
            e["t"] = min(e["t"], duration / 3)
            e["duration"] = min(e.get("duration", 0.0), duration / 3)
    raw.update(changes)
    return parse_case(raw, ROOT / "cases" / f"{name}.toml")


def messages(path: Path) -> dict[str, list[tuple[int, dict]]]:
    out: dict[str, list[tuple[int, dict]]] = {}
    for topic, log_time, obj in decoded_messages(path):
        out.setdefault(topic, []).append((log_time, obj))
    return out


@pytest.fixture(scope="module")
def planar_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    case = short_case("planar_insertion_idv")
    return case, run_case(case, out, progress=False, figures=True)


def test_run_writes_mcap_metrics_and_figures(planar_run):
    case, res = planar_run
    assert res.out_dir.name == case.name
    assert res.mcap.is_file() and (res.out_dir / "metrics.json").is_file()
    assert res.figures and all(p.stat().st_size > 0 for p in res.figures)
    metrics = json.loads((res.out_dir / "metrics.json").read_text())
    assert metrics["steps"] == case.steps + 1
    assert metrics["failed_steps"]["count"] == 0


def test_kth_messages_describe_the_same_step(planar_run):
    case, res = planar_run
    msgs = messages(res.mcap)
    state, tasks, solver = (
        msgs["/analyzer/state"],
        msgs["/analyzer/tasks"],
        msgs["/analyzer/solver"],
    )
    assert len(state) == len(tasks) == len(solver) == case.steps + 1
    for k in (0, 1, len(state) // 2, len(state) - 1):
        assert state[k][0] == tasks[k][0] == solver[k][0] == round(k * case.dt * 1e9)
        assert state[k][1]["t"] == pytest.approx(k * case.dt)
    # velocity level: q_{k+1} = q_k + dt * command_k
    q0, q1 = np.array(state[3][1]["q"]), np.array(state[4][1]["q"])
    assert np.allclose(q1, q0 + case.dt * np.array(state[3][1]["command"]), atol=1e-12)
    assert {"/tf", "/scene", "/analyzer/events"} <= set(msgs)


def test_task_messages_match_the_model(planar_run):
    """The logged EE value is the forward kinematics of the logged q (Pinocchio)."""
    import pinocchio as pin

    case, res = planar_run
    model = pin.buildModelFromUrdf(str(case.robot))
    data = model.createData()
    fid = model.getFrameId("ee")
    msgs = messages(res.mcap)
    for k in (0, 100, 500):
        q = np.array(msgs["/analyzer/state"][k][1]["q"])
        pin.framesForwardKinematics(model, data, q)
        ee = next(t for t in msgs["/analyzer/tasks"][k][1]["tasks"] if t["name"] == "ee")
        assert np.allclose(ee["value"], data.oMf[fid].translation[:2], atol=1e-10)
        assert np.allclose(ee["error"], np.array(ee["target"]) - np.array(ee["value"]))


def test_codegen_and_interpreted_give_the_same_run(tmp_path):
    case = short_case("planar_insertion_idv", duration=0.05)
    a = simulate_logged(prepare(case, codegen=True), tmp_path / "a" / "run.mcap", progress=False)
    b = simulate_logged(prepare(case, codegen=False), tmp_path / "b" / "run.mcap", progress=False)
    qa = [m["q"] for _, m in messages(a.mcap)["/analyzer/state"]]
    qb = [m["q"] for _, m in messages(b.mcap)["/analyzer/state"]]
    assert np.allclose(qa, qb, atol=1e-12, rtol=0)


class FailingController:
    """Test double: fails from step ``fail_from`` on, or raises a RuntimeError."""

    levels: ClassVar[frozenset[str]] = frozenset({"velocity", "acceleration", "torque"})
    transitions: ClassVar[frozenset[str]] = frozenset({"abrupt", "idv"})

    def __init__(self, nq, level, transition, fail_from=5, crash=False):
        self.nq, self.k, self.fail_from, self.crash = nq, 0, fail_from, crash

    @classmethod
    def unsupported_event(cls, old, new, transition):
        return None

    def step(self, inp):
        self.k += 1
        if self.k > self.fail_from:
            if self.crash:
                raise RuntimeError("controller crashed")
            return StepResult(command=np.full(self.nq, np.nan), found=False, status="MAX_ITER")
        return StepResult(command=np.full(self.nq, 0.1), qp_count=1)


@pytest.fixture
def failing(monkeypatch):
    monkeypatch.setitem(CONTROLLERS, "failing", f"{__name__}:FailingController")


def test_failed_steps_are_flagged_counted_and_held(failing, tmp_path):
    case = short_case(
        "planar_insertion_idv",
        duration=0.01,
        controller="failing",
        on_failure="hold",
        controller_options={"fail_from": 5},
    )
    res = run_case(case, tmp_path, progress=False, figures=False)
    msgs = messages(res.mcap)
    solver = [m for _, m in msgs["/analyzer/solver"]]
    assert [m["found"] for m in solver[:5]] == [True] * 5
    assert all(not m["found"] and m["status"] == "MAX_ITER" for m in solver[5:])
    cmds = np.array([m["command"] for _, m in msgs["/analyzer/state"]])
    assert np.allclose(cmds[5:], 0.1), "the last good command is held"
    assert res.metrics["failed_steps"]["count"] == len(solver) - 5
    warnings = [m for _, m in msgs["/analyzer/events"] if m["level"] == 3]
    assert len(warnings) == len(solver) - 5


def test_stop_on_failure(failing, tmp_path):
    case = short_case(
        "planar_insertion_idv",
        duration=0.01,
        controller="failing",
        on_failure="stop",
        controller_options={"fail_from": 3},
    )
    res = run_case(case, tmp_path, progress=False, figures=False)
    assert res.stopped_early and res.steps == 4


def test_crash_leaves_a_readable_mcap(failing, tmp_path):
    case = short_case(
        "planar_insertion_idv",
        duration=0.01,
        controller="failing",
        controller_options={"fail_from": 7, "crash": True},
    )
    with pytest.raises(RuntimeError, match="crashed"):
        simulate_logged(prepare(case), tmp_path / "run.mcap", progress=False)
    msgs = messages(tmp_path / "run.mcap")
    assert len(msgs["/analyzer/state"]) == 7
    with open(tmp_path / "run.mcap", "rb") as f:
        assert make_reader(f).get_summary() is not None


@pytest.mark.parametrize(
    ("change", "key"),
    [
        (lambda r: r["tasks"][0].update(type="teleport"), "tasks[0].type"),
        (lambda r: r["tasks"][0].update(frame="nose"), "tasks[0].frame"),
        (lambda r: r["tasks"][0].update(target=[1.0, 2.0, 3.0]), "tasks[0].target"),
        (lambda r: r.update(controller="magic"), "controller"),
        (lambda r: r["initial"].update(q=[0.0, 0.0]), "initial.q"),
        (lambda r: r.update(controller_options={"dampnig": 0.1}), "controller_options"),
        (lambda r: r["paper"]["claims"][0].update(quantity="nope"), "paper.claims[0].quantity"),
        (
            lambda r: r["paper"]["claims"][1]["args"].update(inner="elbow"),
            "paper.claims[1].args.inner",
        ),
        (lambda r: r["paper"]["claims"][1]["args"].update(depth=3), "paper.claims[1].args"),
    ],
)
def test_bad_input_needing_the_model(change, key, tmp_path):
    path = ROOT / "cases" / "planar_insertion_idv.toml"
    raw = tomllib.loads(path.read_text())
    change(raw)
    with pytest.raises(CaseError) as info:
        prepare(parse_case(raw, path))
    assert info.value.key == key and str(path) in str(info.value)


@pytest.mark.parametrize("mode", ["step", "fused"])
@pytest.mark.parametrize("name", ["planar_insertion_hqp", "singularity_hqp"])
def test_non_finite_task_rows_never_reach_the_controller(tmp_path, mode, name):
    """Rows that turn NaN once the arm moves (dq != 0, from step 1 on): every such step
    fails with the task named, on the compiled step (the task Function counts the unusable
    numbers before any solve) and on the numpy path alike; no QP runs on them; a task
    split by its singular directions too (no QR of NaN rows, no crash)."""
    from dataclasses import replace

    import casadi as ca

    from analyzer.codegen import CompiledEvaluator
    from analyzer.tasks.model import unusable_count

    # "hold" keeps the arm moving after a failed step ("brake" at the velocity level stops
    # it, and the rows of a resting arm are finite again)
    case = short_case(name, duration=0.01, on_failure="hold").with_controller_options(mode=mode)
    setup = prepare(case)
    assert setup.layouts[0].name == "ee" and (name == "singularity_hqp") == bool(setup.split)
    f = setup.task_eval.function
    q, dq, p = (ca.MX.sym(n, f.size1_in(i)) for i, n in enumerate(("q", "dq", "p")))
    out = f(q, dq, p)
    moving = ca.if_else(ca.dot(dq, dq) > 0.0, np.nan, 0.0)
    A = ca.vertcat(ca.horzcat(out[0][0, 0] + moving, out[0][0, 1:]), out[0][1:, :])
    unusable = unusable_count(q, dq, A, out[1], out[2])  # as the task Function counts
    outputs = [A, *out[1:-1], unusable]
    poisoned = ca.Function("task_eval", [q, dq, p], outputs, f.name_in(), f.name_out())
    # what both paths evaluate: the loop, and the compiled step bound to the task model
    setup.task_model = replace(setup.task_model, evaluator=CompiledEvaluator(poisoned))
    setup.controller.bind(setup.task_model)
    res = simulate_logged(setup, tmp_path / "run.mcap", progress=False)
    solver = [m for _, m in messages(res.mcap)["/analyzer/solver"]]
    assert solver[0]["found"] and len(solver) > 3
    assert all(not m["found"] and "non-finite rows of task 'ee'" in m["status"] for m in solver[1:])
    assert all(m["qp_count"] == 0 for m in solver[1:])  # no QP was solved on them
    assert res.failed_steps == len(solver) - 1


def test_steps_that_build_a_plan_are_flagged_as_first_calls(tmp_path):
    import analyzer

    case = short_case("planar_insertion_hqp")
    run = analyzer.run(case)
    first = np.flatnonzero(run.data.first_call)
    assert first[0] == 0 and 1 < first.size <= 4  # k = 0 and the transition's plans
    assert all(run.t[k] >= case.schedule[1].t - 1e-9 for k in first[1:])
    assert run.metrics["timing"]["first_calls"] == first.size


def test_a_failed_hot_start_is_retried_cold_logged_and_counted(recovering_cold_start, tmp_path):
    from analyzer.log import read_run
    from analyzer.metrics import compute_metrics

    case = short_case(
        "joint_limit_hqp", duration=0.05, controller_options={"solver_options": {"nWSR": 1}}
    )
    res = run_case(case, tmp_path, progress=False, figures=False)
    solver = [m for _, m in messages(res.mcap)["/analyzer/solver"]]
    retried = [m["t"] for m in solver if m["qp_retries"]]
    assert retried and all(m["found"] for m in solver)  # every first attempt failed
    assert res.metrics["failed_steps"]["count"] == 0
    assert res.metrics["qp_retries"] == {
        "count": len(retried),
        "recovered": len(retried),
        "t": retried,
    }
    # one retry per plan met: the cold copy replaces the failed plan for the later steps
    assert retried == [m["t"] for m in solver if m["first_call"]]
    warnings = [m["message"] for _, m in messages(res.mcap)["/analyzer/events"] if m["level"] == 3]
    assert len(warnings) == len(retried) and all("retried cold: solved" in w for w in warnings)
    assert compute_metrics(read_run(res.mcap))["qp_retries"] == res.metrics["qp_retries"]


@pytest.mark.parametrize("name", ["singularity_hqp", "singularity_abrupt"])
def test_singularity_cases_run_on_qpoases_without_a_failed_step(name):
    """The shipped singularity cases on qpOASES: no failed step near the singularity; a
    hot start that fails there (on some machines, before t = 1 s: a rounding-level
    matter) is solved by its cold retry (Kim 2019 Sec. V-B)."""
    case = short_case(name, duration=1.2)
    assert case.controller_options["solver"] == "qpoases"
    metrics = run_case(case, None, progress=False, figures=False).metrics
    assert metrics["failed_steps"]["count"] == 0
    assert metrics["qp_retries"]["recovered"] == metrics["qp_retries"]["count"]


@pytest.mark.parametrize("name", sorted(p.stem for p in (ROOT / "cases").glob("*.toml")))
def test_parameter_cache_gives_the_parameters_of_every_time(name):
    """The run loop's cached task parameters equal task_parameters bit for bit, over a
    run's times in order (moving and steady targets) and at random times."""
    from analyzer.case import load_case
    from analyzer.simulation.setup import ParameterCache, task_parameters

    setup = prepare(load_case(ROOT / "cases" / f"{name}.toml"), codegen=False)
    cache = ParameterCache(setup)
    dt, end = setup.case.dt, setup.case.duration
    rng = np.random.default_rng(1)
    times = [*np.arange(0.0, min(end, 3.0), 7 * dt), *rng.uniform(0.0, end, 100)]
    for t in times:
        assert np.array_equal(cache(float(t)), task_parameters(setup, float(t))), t


def test_the_task_function_counts_the_numbers_no_solver_may_get():
    """``unusable``: NaN/inf in q, dq or A and NaN in a bound count, an infinite bound (a
    one-sided row) and a structural zero of A do not (generated C and CasADi alike)."""
    import casadi as ca

    from analyzer.tasks.model import unusable_count

    x = ca.SX.sym("x", 4)
    A = ca.SX(2, 2)  # A[0, 1] and A[1, 0] are structural zeros
    A[0, 0], A[1, 1] = x[0], 2.0
    count = ca.Function(
        "count",
        [x],
        [unusable_count(x[:1], x[1:2], A, ca.vertcat(x[2], -np.inf), ca.vertcat(x[3], np.inf))],
    )
    assert float(count([1.0, 2.0, 3.0, 4.0])) == 0.0
    assert float(count([np.nan, 2.0, 3.0, 4.0])) == 2.0  # q and A[0, 0]
    assert float(count([np.inf, 2.0, 3.0, 4.0])) == 2.0
    assert float(count([1.0, -np.inf, 3.0, 4.0])) == 1.0  # dq
    assert float(count([1.0, 2.0, np.nan, np.nan])) == 2.0  # the bounds
    assert float(count([1.0, 2.0, -np.inf, np.inf])) == 0.0  # infinite bounds are usable
    for codegen in (True, False):
        setup = prepare(short_case("planar_insertion_hqp", duration=0.01), codegen=codegen)
        q, dq = np.array(setup.case.initial_q), np.zeros(setup.model.nq)
        p = np.zeros(setup.task_eval.function.size1_in(2))
        counts = [
            float(setup.task_eval(*args)[-1][0])
            for args in ((q, dq, p), (q * np.nan, dq, p), (q, dq + np.inf, p), (q, dq, p * np.nan))
        ]
        assert counts[0] == 0.0 and min(counts[1:]) > 0.0, counts


def test_an_error_in_the_compiled_step_is_a_failed_step_not_a_crash(tmp_path, monkeypatch):
    """An exception of the compiled step's plan lookup (ValueError, AnalyzerError,
    LinAlgError) fails that step with its text; the run goes on to its end."""
    from analyzer.controllers.hqp import HQPController

    case = short_case("planar_insertion_hqp", duration=0.01)
    setup = prepare(case)
    calls = []
    plan = HQPController.plan

    def broken_once(self, inp):
        calls.append(1)
        if len(calls) == 5:
            raise ValueError("plan lookup broke")
        return plan(self, inp)

    monkeypatch.setattr(HQPController, "plan", broken_once)
    res = simulate_logged(setup, tmp_path / "run.mcap", progress=False)
    solver = [m for _, m in messages(res.mcap)["/analyzer/solver"]]
    assert len(solver) == case.steps + 1 and res.failed_steps == 1
    assert [m["status"] for m in solver if not m["found"]] == ["plan lookup broke"]


@pytest.mark.parametrize("on_failure", ["hold", "stop"])
def test_failed_steps_of_a_split_case_are_flagged_not_crashes(tmp_path, on_failure):
    """A case with a singular split whose QPs fail (qrqp allowed no iteration): on the
    compiled step every step fails naming its QP and the run goes on (``hold``) or stops
    after the first one (``stop``); the sub-tasks' residuals come from the held command."""
    case = short_case(
        "singularity_hqp",
        duration=0.01,
        on_failure=on_failure,
        controller_options={"solver": "qrqp", "solver_options": {"max_iter": 0}},
    )
    setup = prepare(case)
    assert setup.split
    res = simulate_logged(setup, tmp_path / "run.mcap", progress=False)
    solver = [m for _, m in messages(res.mcap)["/analyzer/solver"]]
    assert len(solver) == (case.steps + 1 if on_failure == "hold" else 1)
    assert res.failed_steps == len(solver) and not any(m["found"] for m in solver)
    assert all(m["status"].startswith("qrqp: ") and "level" in m["status"] for m in solver)
    run = read_run(res.mcap)
    for sub in ("ee.ns", "ee.s"):
        assert np.isfinite(run.tasks[sub].residual).all()
        assert np.isnan(run.tasks[sub].truncated_residual).all()  # no level solved


def test_a_one_row_split_task_logs_the_residuals_of_its_commands(tmp_path):
    """A split task of one row has an empty non-singular part: the compiled step's
    residuals (read as one dense buffer) still equal the numpy path's for every task."""
    raw = tomllib.loads((ROOT / "cases" / "singularity_hqp.toml").read_text())
    raw.update(duration=0.2, dt=0.0005)
    raw["tasks"] = [
        {"name": "posture", "type": "posture", "target": "initial", "kp": 25.0, "kd": 10.0},
        {
            "name": "ex",
            "type": "frame_position",
            "frame": "ee",
            "axes": "x",
            "target": {"type": "relative", "offset": [0.1], "start": 0.0, "duration": 0.2},
            "kp": 100.0,
            "kd": 20.0,
            "singular": {"w_min": 1e-4, "w_max": 2e-4},
        },
    ]
    raw["schedule"] = [
        {"t": 0.0, "stack": [["ex"], ["posture"]]},
        {"t": 0.1, "duration": 0.05, "stack": [["ex", "posture"]]},
    ]
    case = parse_case(raw, ROOT / "cases" / "singularity_hqp.toml")
    runs = {}
    for mode in ("step", "fused"):
        setup = prepare(case.with_controller_options(mode=mode))
        setup.plant = None  # the numpy τ and integrator in both: the same trajectory, bit
        # for bit (the fused plant moves it at rounding, tests/test_step.py)
        runs[mode] = read_run(simulate_logged(setup, tmp_path / f"{mode}.mcap").mcap)
    step, fused = runs["step"], runs["fused"]
    np.testing.assert_array_equal(step.command, fused.command)
    assert step.tasks["ex.ns"].value.shape[0] == step.steps
    for name, task in fused.tasks.items():
        for field in ("residual", "truncated_residual"):
            got, expected = getattr(step.tasks[name], field), getattr(task, field)
            np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-12, err_msg=name)


def test_a_run_without_splits_or_figures_imports_neither_scipy_nor_matplotlib(tmp_path):
    """Start-up is part of every run's cost: scipy (the singular split's QR, ≈ 0.25 s and
    15 MiB) and matplotlib (figures) are imported only by the runs that use them."""
    import subprocess
    import sys

    raw = (ROOT / "cases" / "joint_limit_hqp.toml").read_text()
    raw = raw.replace('robot = "robots/', f'robot = "{ROOT}/robots/')
    path = tmp_path / "short.toml"
    path.write_text(raw.replace("\nduration = ", "\nduration = 0.05\n# was: ", 1))
    assert tomllib.loads(path.read_text())["duration"] == 0.05
    code = (
        "import sys; from analyzer.cli import main; "
        f"main(['run', {str(path)!r}, '--quiet', '--no-figures', '--out', {str(tmp_path)!r}]); "
        "print(sorted(m for m in ('scipy', 'matplotlib') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "[]"
