"""Tests of the HQP compiled step (analyzer.controllers.hqp.compiled_step), the open-loop
walks (analyzer.simulation.open_loop) and the step export of analyzer.export.

References: the run loop itself (the inputs it hands to the controller), the HQP
controller's per-QP Python reference path (``mode = "reference"``: one conic call per level
from Python), and the generated C compared with the interpreted CasADi Function.
"""

from __future__ import annotations

import re
import subprocess
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from analyzer import export
from analyzer.case import list_cases, load_case, parse_case
from analyzer.controllers.hqp.compiled_step import SplitInput, StepFunction
from analyzer.errors import AnalyzerError, CaseError, SolverError
from analyzer.log import read_run
from analyzer.simulation import prepare, simulate_logged
from analyzer.simulation.open_loop import (
    evaluate_open_loop,
    hqp_controller,
    open_loop,
    plan_and_weights,
    reference_commands,
    schedule_rows,
)
from analyzer.simulation.setup import step_input, task_parameters

ROOT = Path(__file__).resolve().parents[1]
STRICT = "-std=c99 -O1 -Wall -Wextra -Werror -Wno-unused-parameter"


def compressed_case(name: str, duration: float, **changes):
    """The case ``name`` with its whole timeline (events, durations) scaled into ``duration``
    (and top-level keys replaced by ``changes``)."""
    path = ROOT / "cases" / f"{name}.toml"
    raw = tomllib.loads(path.read_text())
    raw.update(changes)
    scale = duration / raw["duration"]
    raw["duration"] = duration
    for entry in raw["schedule"]:
        entry["t"] = entry["t"] * scale
        if "duration" in entry:
            entry["duration"] = entry["duration"] * scale
    return parse_case(raw, path)


def sample_steps(plan: np.ndarray, per_plan: int = 3) -> list[int]:
    """A few steps of every plan: first, middle and last occurrence."""
    out: set[int] = set()
    for j in np.unique(plan):
        where = np.flatnonzero(plan == j)
        out.update(int(where[i]) for i in np.linspace(0, where.size - 1, per_plan).astype(int))
    return sorted(out)


def held_plans(setup, controller) -> np.ndarray:
    """The plan (an index in order of first use) of every control step of the schedule,
    the state held at q0, dq0 (as :func:`open_loop`, also for cases with splits)."""
    q, dq = setup.initial()
    seen: dict[int, int] = {}
    plans = []
    for k in range(setup.case.steps + 1):
        compiled, _ = plan_and_weights(controller, step_input(setup, k * setup.case.dt, q, dq))
        plans.append(seen.setdefault(id(compiled), len(seen)))
    return np.array(plans)


# --------------------------------------------------------------------------- step_input


class Recorder:
    """Wraps a controller and keeps every StepInput the run loop hands to it."""

    def __init__(self, inner) -> None:
        self.inner, self.inputs = inner, []

    def step(self, inp):
        self.inputs.append(inp)
        return self.inner.step(inp)


def test_step_input_is_what_the_run_loop_builds(tmp_path: Path) -> None:
    setup = prepare(compressed_case("planar_insertion_hqp", 0.05))
    recorder = Recorder(setup.controller)
    setup.controller = recorder
    simulate_logged(setup, tmp_path / "run.mcap", progress=False)
    assert len(recorder.inputs) == setup.case.steps + 1
    for inp in recorder.inputs[:: max(1, len(recorder.inputs) // 15)]:
        mine = step_input(setup, inp.t, inp.q, inp.dq)
        assert (mine.old, mine.new) == (inp.old, inp.new)
        assert mine.beta == pytest.approx(inp.beta, abs=0.0)
        assert set(mine.tasks) == set(inp.tasks)
        for name, rows in inp.tasks.items():
            np.testing.assert_array_equal(mine.tasks[name].A, rows.A)
            np.testing.assert_array_equal(mine.tasks[name].lower, rows.lower)
            np.testing.assert_array_equal(mine.tasks[name].upper, rows.upper)
        assert dict(mine.activation) == dict(inp.activation)


# --------------------------------------------------------------------------- step Function

PAPER_HQP_CASES = sorted(
    p.stem
    for p in list_cases()
    if load_case(p).controller == "hqp" and load_case(p).paper and load_case(p).base == "fixed"
)  # the fixed-base paper cases: those the compiled step runs (a floating base and contacts
# take the numpy contact path; solo12_base_ik has no [paper]: at its held state every
# command is ~1e-9, the size of the two paths' solver tolerance, 1.2e-9 apart)


@pytest.mark.parametrize("name", PAPER_HQP_CASES)
def test_compiled_step_equals_the_reference_path(name: str) -> None:
    """ONE Function (model + every QP) == per-QP Python calls, same solver, on every plan."""
    setup = prepare(compressed_case(name, 0.4))
    if setup.split:
        pytest.skip("singular split (numpy QR): the open loop refuses it, see the refusal test")
    solver = setup.case.controller_options.get("solver", "qpoases")
    loop = open_loop(setup, solver=solver)
    steps = sample_steps(loop.plan)
    commands = evaluate_open_loop(loop)[steps]
    reference = reference_commands(setup, solver=solver, times=[k * loop.dt for k in steps])
    assert np.all(np.isfinite(reference))
    scale = max(1.0, float(np.abs(reference).max()))
    np.testing.assert_allclose(commands, reference, rtol=0.0, atol=1e-9 * scale)
    if setup.case.transition == "hqp" and len(setup.schedule.events):
        assert max(s.layout.nodes for s in loop.steps) > min(s.layout.nodes for s in loop.steps)


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_HQP_CASES)
def test_run_with_the_step_function_equals_the_reference_path(name: str, tmp_path: Path) -> None:
    """A closed-loop run through the compiled step (default) == one through per-QP Python
    calls."""
    case = compressed_case(name, 0.2)
    setup = prepare(case)
    assert not setup.controller.needs_rows  # the default of every HQP case, splits too
    runs = {}
    for mode in ("step", "reference"):
        path = tmp_path / f"{mode}.mcap"
        result = simulate_logged(
            prepare(case.with_controller_options(mode=mode)), path, progress=False
        )
        assert result.failed_steps == 0
        runs[mode] = read_run(path)
    step, reference = runs["step"], runs["reference"]
    assert set(step.status) == {"ok"}
    np.testing.assert_array_equal(step.qp_count, reference.qp_count)
    scale = max(1.0, float(np.abs(reference.command).max()))
    np.testing.assert_allclose(step.command, reference.command, rtol=0.0, atol=1e-9 * scale)
    # the compiled step's residuals (inside the Function) follow the reference path's
    # (numpy, from its command and level commands) up to the commands' difference
    for name_, task in reference.tasks.items():
        for field in ("residual", "truncated_residual"):
            expected, got = getattr(task, field), getattr(step.tasks[name_], field)
            np.testing.assert_array_equal(np.isnan(got), np.isnan(expected), err_msg=field)
            np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-7, err_msg=field)


@pytest.mark.parametrize("name", [*PAPER_HQP_CASES, "obstacle_hqp@acceleration"])
def test_step_runner_residuals_equal_the_box_distance_of_its_commands(name: str) -> None:
    """On every plan of the schedule (state held): the residuals the compiled step returns
    == |distance of A u to [lower, upper]| per task, computed here in numpy from the
    controller's command and level commands of the same step (scipy-free, by hand); at
    the acceleration level too (a level not yet solved: the minimiser of the acceleration
    damping, u = 0, not the torque's)."""
    name, _, level = name.partition("@")
    setup = prepare(compressed_case(name, 0.4, **({"level": level} if level else {})))
    q, dq = setup.initial()
    controller = hqp_controller(setup, mode="fused")
    bound = setup.controller  # mode "step": bound to the task model by prepare
    subs = SplitInput.of(setup.task_model).subs
    for k in sample_steps(held_plans(setup, controller)):
        t = k * setup.case.dt
        inp = step_input(setup, t, q, dq)
        got = bound.step(replace(inp, parameters=task_parameters(setup, t)))
        expected = controller.step(inp)
        assert got.found and expected.found and got.extras["mode"] == "step"
        out = setup.task_eval(q, dq, task_parameters(setup, t))
        A, lo, up = out[0], out[1], out[2]
        # the tasks' rows, unscaled, then the split sub-tasks' (rows of the scaled
        # task, so divided by sqrt(weight)), in the order of the step's residuals
        boxes = [(A[lay.rows], lo[lay.rows], up[lay.rows], 1.0) for lay in setup.layouts]
        for sub, task, _, _ in subs:
            r, sw = inp.tasks[sub], setup.task_model.row_scales[task]
            boxes.append((r.A, r.lower, r.upper, sw))
        for column, u in enumerate((expected.command, *expected.level_commands)):
            for i, (A_i, lo_i, up_i, scale) in enumerate(boxes):
                r = A_i @ u
                gap = np.maximum(lo_i - r, 0.0) + np.maximum(r - up_i, 0.0)
                distance = np.linalg.norm(gap) / scale
                assert abs(got.task_residuals[i, column] - distance) < 1e-8, (k, i, column)
        assert got.task_residuals.shape == (len(boxes), 1 + len(inp.new))
    assert bool(setup.split) == (len(boxes) > len(setup.layouts))


def test_a_failed_qp_of_the_step_path_is_flagged_named_and_quiet(
    tmp_path: Path, capfd: pytest.CaptureFixture
) -> None:
    case = compressed_case("joint_limit_hqp", 0.05).with_controller_options(
        solver="qrqp", solver_options={"max_iter": 0}
    )
    setup = prepare(case)
    assert not setup.controller.needs_rows
    capfd.readouterr()
    result = simulate_logged(setup, tmp_path / "run.mcap", progress=False)
    captured = capfd.readouterr()
    run = read_run(tmp_path / "run.mcap")
    assert result.failed_steps == case.steps + 1 == int(np.sum(~run.found))
    for status in set(run.status):  # with no iteration allowed the first QP to run fails
        assert re.fullmatch(
            r"qrqp: Maximum number of iterations reached at level 0 \(cascade '\w+'\)", status
        ), status
    assert "Input 0" not in captured.err + captured.out  # CasADi's dump of the failing QP


def test_step_outputs_the_task_values_and_every_qp() -> None:
    setup = prepare(compressed_case("planar_insertion_hqp", 0.2))
    controller = hqp_controller(setup, solver="qpoases", mode="fused")
    q, dq = setup.initial()
    event = setup.schedule.events[0]
    t = event.t + 0.5 * event.duration  # inside the insertion
    inp = step_input(setup, t, q, dq)
    compiled, weights = plan_and_weights(controller, inp)
    step = StepFunction(setup.task_model, compiled, "probe")
    p = task_parameters(setup, t)
    out = {k: v.full() for k, v in step.function(q=q, dq=dq, p=p, weights=weights).items()}
    result = controller.step(inp)
    np.testing.assert_allclose(out["u"].ravel(), result.command, atol=1e-12)
    node_u = out["node_u"].reshape(-1, setup.model.nq)  # QP k at [k nq, (k + 1) nq)
    np.testing.assert_allclose(node_u[-1], result.command, atol=1e-12)  # output QP last
    assert node_u.shape[0] == result.qp_count
    assert step.layout.nodes == result.qp_count > 1
    assert 0.0 < inp.beta < 1.0
    task_out = setup.task_eval(q, dq, p)
    for k, name in zip((3, 4, 5), ("value", "target", "error"), strict=True):
        np.testing.assert_allclose(out[name].ravel(), task_out[k], atol=1e-14, err_msg=name)


def test_step_function_refuses_singular_split() -> None:
    setup = prepare(compressed_case("singularity_hqp", 0.2))
    controller = hqp_controller(setup, mode="fused")
    q, dq = setup.initial()
    compiled, _ = plan_and_weights(controller, step_input(setup, 0.0, q, dq))
    with pytest.raises(AnalyzerError, match="singular split"):
        StepFunction(setup.task_model, compiled, "split")


def test_step_needs_an_hqp_case() -> None:
    setup = prepare(compressed_case("planar_insertion_idv", 0.1))
    with pytest.raises(CaseError, match="expected 'hqp'"):
        open_loop(setup, solver="daqp")


def test_schedule_rows_expand_to_every_step() -> None:
    setup = prepare(compressed_case("planar_insertion_hqp", 0.2))
    loop = open_loop(setup, solver="qpoases")
    rows = schedule_rows(loop)
    assert rows.shape[0] < len(loop.plan)  # the held targets make runs of equal rows
    expanded = np.repeat(rows, rows[:, 0].astype(int), axis=0)
    assert expanded.shape[0] == len(loop.plan)
    np.testing.assert_array_equal(expanded[:, 1], loop.plan)
    np.testing.assert_array_equal(expanded[:, 2 + loop.max_weights :], loop.params)
    for k, w in enumerate(loop.weights):
        np.testing.assert_array_equal(expanded[k, 2 : 2 + w.size], w)


# --------------------------------------------------------------------------- C export


def _run_example(folder: Path, *args: str) -> list[str]:
    subprocess.run(["make", "-s", f"CFLAGS={STRICT}"], cwd=folder, check=True, capture_output=True)
    done = subprocess.run(
        ["./example", *args], cwd=folder, check=True, capture_output=True, text=True
    )
    return done.stdout.splitlines()


def _parse_steps(lines: list[str], nq: int) -> tuple[np.ndarray, np.ndarray]:
    steps = [line.split() for line in lines if line.startswith("step ")]
    plan = np.array([int(s[3]) for s in steps])
    command = np.array([[float(x) for x in s[7 : 7 + nq]] for s in steps])
    return plan, command


@pytest.mark.parametrize(
    ("name", "solver"), [("planar_insertion_hqp", "daqp"), ("joint_limit_hqp", "qrqp")]
)
def test_exported_step_builds_strict_and_prints_python_commands(
    name: str, solver: str, tmp_path: Path
) -> None:
    setup = prepare(compressed_case(name, 0.3))
    folder = export.export_step_package(setup, tmp_path / "pkg", solver=solver)
    for file in ("main.c", "Makefile", "README.md", "schedule.bin", f"{name}_case.h"):
        assert (folder / file).is_file(), file
    lines = _run_example(folder)
    loop = open_loop(setup, solver=solver)
    plan, command = _parse_steps(lines, setup.model.nq)
    np.testing.assert_array_equal(plan, loop.plan)
    python = evaluate_open_loop(loop)
    np.testing.assert_allclose(
        command, python, rtol=0.0, atol=1e-12 * max(1.0, np.abs(python).max())
    )
    steps = sample_steps(loop.plan)
    reference = reference_commands(setup, solver=solver, times=[k * loop.dt for k in steps])
    np.testing.assert_allclose(command[steps], reference, rtol=0.0, atol=1e-9)
    summary = [line.split()[1:] for line in lines if line.startswith("summary ")]
    summary = [dict(zip(s[::2], s[1::2], strict=True)) for s in summary]
    assert sorted(int(s["plan"]) for s in summary) == sorted(set(loop.plan.tolist()))
    for s in summary:
        median, p90, p99, worst = (int(s[k]) for k in ("median_ns", "p90_ns", "p99_ns", "max_ns"))
        assert 0 < median <= p90 <= p99 <= worst
        assert int(s["calls"]) == int(np.sum(loop.plan == int(s["plan"])))
        assert int(s["qps"]) == loop.steps[int(s["plan"])].layout.nodes


def test_codegen_main_exports_a_case(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "step"
    assert export.codegen_main(["planar_insertion_hqp", "--out", str(out), "--steps", "20"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    header = (out / "planar_insertion_hqp_case.h").read_text()
    assert "#define STEP_NQ 3" in header and "res[1] command" in header
    raw = np.fromfile(out / "schedule.bin", dtype=np.float64)
    rows, width = int(raw[0]), int(raw[1])
    assert raw.size == export.STEP_FILE_HEADER + rows * width
    assert raw[export.STEP_FILE_HEADER :].reshape(rows, width)[:, 0].sum() == 20


def test_case_argument_tells_cases_from_robots(tmp_path: Path) -> None:
    assert export.case_argument("planar3") is None
    assert export.case_argument(str(ROOT / "robots" / "panda.urdf")) is None
    assert export.case_argument("planar_insertion_hqp") == ROOT / "cases/planar_insertion_hqp.toml"
    assert export.case_argument(str(tmp_path / "x.toml")) == tmp_path / "x.toml"
    assert export.case_argument("no_such_thing") is None


def test_export_refuses_a_plan_the_solver_cannot_solve(tmp_path: Path) -> None:
    """The paper's swap puts the posture (7 rows) above other tasks: a conflicting non-final
    level, whose dependent fixed rows stop DAQP; nothing may be written then."""
    setup = prepare(compressed_case("swap_three_tasks_hqp", 0.4))
    with pytest.raises(SolverError, match=r"daqp.*plan"):
        export.export_step_package(setup, tmp_path / "x", solver="daqp")
    assert not (tmp_path / "x").exists()


def test_qpoases_step_cannot_be_exported(tmp_path: Path) -> None:
    setup = prepare(compressed_case("planar_insertion_hqp", 0.05))
    with pytest.raises(SolverError, match="qpoases"):
        export.export_step_package(setup, tmp_path / "x", solver="qpoases")
    assert not (tmp_path / "x").exists()


def test_the_compiled_step_leaves_a_later_redirect_of_stderr_alone(tmp_path: Path) -> None:
    """The step's stderr capture restores fd 2 as it was at each call (a redirect made after
    the first step is not undone by the next one)."""
    import os

    setup = prepare(load_case("planar_insertion_hqp"))
    q, dq = setup.initial()
    bound = setup.controller
    assert not bound.needs_rows
    inp = replace(step_input(setup, 0.0, q, dq), parameters=task_parameters(setup, 0.0))
    assert bound.step(inp).found  # the first step opens the capture
    target = tmp_path / "stderr.txt"
    saved = os.dup(2)
    with open(target, "wb") as f:
        os.dup2(f.fileno(), 2)
        try:
            assert bound.step(inp).found
            os.write(2, b"written after the step\n")
        finally:
            os.dup2(saved, 2)
            os.close(saved)
    assert "written after the step" in target.read_text()


def test_a_setup_run_twice_starts_from_fresh_plans() -> None:
    """Each run builds its own compiled step (as each run had its own before): the second
    run of one Setup flags the same first calls and gives the same commands."""
    from analyzer.simulation import run_prepared

    setup = prepare(compressed_case("planar_insertion_hqp", 0.5))
    runs = [run_prepared(setup, None, progress=False, figures=False).run for _ in range(2)]
    first = [np.flatnonzero(r.first_call) for r in runs]
    assert first[0].size > 1  # the plans of the event were built during the run
    np.testing.assert_array_equal(first[0], first[1])
    np.testing.assert_array_equal(runs[0].command, runs[1].command)


# --------------------------------------------------------------------------- fused plant

FUSED = [
    ("joint_limit_hqp", "torque", "euler"),
    ("joint_limit_hqp", "torque", "semi_implicit_euler"),
    ("obstacle_hqp", "acceleration", "euler"),
    ("obstacle_hqp", "acceleration", "semi_implicit_euler"),
    ("planar_insertion_hqp", "velocity", "euler"),
]


@pytest.mark.parametrize(("name", "level", "integrator"), FUSED)
def test_compiled_step_integrates_as_numpy_and_its_torque_is_pinocchios(
    name: str, level: str, integrator: str
) -> None:
    """On random states and times of the schedule: the step Function's next state == the
    numpy integrator's on its command (1e-12), and at the torque level its τ == M u + h
    of Pinocchio's ``rnea(q, dq, u)`` (1e-9 relative)."""
    import pinocchio as pin

    from analyzer.simulation.integrators import integrate

    setup = prepare(compressed_case(name, 0.4, level=level, integrator=integrator))
    assert setup.plant is not None and setup.plant.integrator == integrator
    pm = pin.buildModelFromUrdf(str(setup.model.path))
    data = pm.createData()
    rng = np.random.default_rng(24)
    q0, _ = setup.initial()
    for t in rng.uniform(0.0, setup.case.duration, 6):
        q, dq = q0 + rng.normal(0.0, 0.2, q0.size), rng.normal(0.0, 0.5, q0.size)
        inp = step_input(setup, t, q, dq)
        got = setup.controller.step(replace(inp, parameters=task_parameters(setup, t)))
        assert got.found and got.next_state is not None, got.status
        u = got.command
        if level == "torque":
            tau = pin.rnea(pm, data, q, dq, u)
            np.testing.assert_allclose(got.torque, tau, rtol=0.0, atol=1e-9 * max(1.0, *abs(tau)))
            command = inp.mass_matrix @ u + inp.bias  # the numpy path's τ
        else:
            assert got.torque is None
            command = u
        dynamics = None if level == "velocity" else (inp.mass_matrix, inp.bias)
        expected = integrate(setup, q, dq, u, command, setup.case.dt, dynamics)
        for mine, numpy_ in zip(got.next_state, expected, strict=True):
            np.testing.assert_allclose(mine, numpy_, rtol=1e-12, atol=1e-12)


def test_a_case_the_loop_integrates_in_numpy_has_no_fused_plant() -> None:
    """rk4 at the torque level (M, h at intermediate states) and contacts keep the numpy
    integrator: no plant, no next state from the step."""
    setup = prepare(compressed_case("joint_limit_hqp", 0.05, integrator="rk4"))
    assert setup.plant is None
    q, dq = setup.initial()
    inp = step_input(setup, 0.0, q, dq)
    got = setup.controller.step(replace(inp, parameters=task_parameters(setup, 0.0)))
    assert got.found and got.next_state is None and got.torque is None  # numpy: M u + h
