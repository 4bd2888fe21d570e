"""Solver registry of the HQP controller: options, statuses, agreement with a scipy cascade."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from cascade_reference import scipy_cascade

from analyzer.controllers.base import StepInput, TaskRows
from analyzer.controllers.hqp import HQPController
from analyzer.controllers.hqp.solvers import SOLVERS, conic_options

PLUGINS = ("qpoases", "qrqp", "osqp", "daqp", "proxqp")
EPS = 1e-3  # damping of the last level, large enough for the first-order solvers


def _step(controller: HQPController, tasks: dict, stack) -> object:
    nq = controller.nq
    return controller.step(StepInput(0.0, np.zeros(nq), np.zeros(nq), tasks, stack, stack, 1.0))


def _random_cascade(seed: int) -> tuple[int, dict[str, TaskRows], tuple]:
    """Equality and inequality levels; non-final levels feasible, the last one conflicting."""
    rng = np.random.default_rng(seed)
    nq = int(rng.integers(4, 8))
    a = rng.standard_normal((2, nq))
    b = rng.standard_normal((2, nq))
    centre, half = rng.standard_normal(2), 0.5 * rng.random(2)
    upper = centre + half if seed % 2 else np.full(2, np.inf)  # bilateral or one-sided
    c = rng.standard_normal((nq - 1, nq))
    tasks = {
        "eq": TaskRows("eq", a, (t := rng.standard_normal(2)), t.copy(), True),
        "ineq": TaskRows("ineq", b, centre - half, upper, False),
        "last": TaskRows("last", c, (s := rng.standard_normal(nq - 1)), s.copy(), True),
    }
    stack = (("eq",), ("ineq",), ("last",)) if seed % 3 else (("ineq",), ("last",))
    return nq, tasks, stack


def _scipy_cascade(tasks: dict[str, TaskRows], stack, nq: int) -> np.ndarray:
    """Kanoun/Kim cascade written independently with scipy/numpy, one problem per level."""
    levels = [[(tasks[t].A, tasks[t].lower, tasks[t].upper) for t in level] for level in stack]
    return scipy_cascade(levels, nq, EPS)


def test_registry_holds_the_five_plugins_and_casadi_has_them():
    assert set(SOLVERS) == set(PLUGINS)
    for name, spec in SOLVERS.items():
        assert ca.has_conic(spec.plugin), name


def test_user_options_merge_into_nested_plugin_tables():
    options = conic_options("osqp", posdef=True, overrides={"osqp": {"max_iter": 7}})
    assert options["osqp"]["max_iter"] == 7
    assert options["osqp"]["eps_abs"] == SOLVERS["osqp"].options["osqp"]["eps_abs"]
    assert conic_options("qpoases", posdef=False, overrides={})["hessian_type"] == "semidef"
    assert conic_options("qpoases", posdef=True, overrides={})["hessian_type"] == "posdef"


def test_unknown_solver_is_rejected_with_its_name():
    with pytest.raises(ValueError, match="solver"):
        HQPController(nq=3, level="velocity", transition="hqp", solver="gurobi")


@pytest.mark.parametrize("seed", range(8))
def test_every_plugin_agrees_with_an_independent_scipy_cascade(seed):
    nq, tasks, stack = _random_cascade(seed)
    reference = _scipy_cascade(tasks, stack, nq)
    for plugin in PLUGINS:
        result = _step(
            HQPController(
                nq=nq, level="velocity", transition="hqp", solver=plugin, regularization=EPS
            ),
            tasks,
            stack,
        )
        assert result.found, (plugin, result.status)
        np.testing.assert_allclose(result.command, reference, atol=1e-6, err_msg=plugin)


@pytest.mark.parametrize(
    ("plugin", "options"),
    [
        ("qrqp", {"max_iter": 1}),
        ("osqp", {"osqp": {"max_iter": 1}}),
        ("qpoases", {"nWSR": 1}),
        ("daqp", {"daqp": {"iter_limit": 1}}),
        ("proxqp", {"proxqp": {"max_iter": 1}}),
    ],
)
def test_a_solve_forced_to_fail_is_reported_with_the_plugin_status(plugin, options):
    nq, tasks, stack = _random_cascade(1)
    statuses = set()
    for mode in ("reference", "fused"):
        result = _step(
            HQPController(
                nq=nq,
                level="velocity",
                transition="hqp",
                solver=plugin,
                solver_options=options,
                mode=mode,
            ),
            tasks,
            stack,
        )
        assert not result.found and result.retries == (plugin == "qpoases")  # cold, failed too
        assert re.fullmatch(rf"{plugin}: .+ at level \d+ \(cascade '\w+'\)", result.status)
        statuses.add(result.status)
    assert len(statuses) == 1  # same status read from the conic in both execution paths


@pytest.mark.parametrize("mode", ["reference", "fused"])
def test_a_failed_qpoases_step_is_retried_cold_and_the_copy_replaces_the_plan(
    recovering_cold_start, mode
):
    nq, tasks, stack = _random_cascade(1)
    reference = _scipy_cascade(tasks, stack, nq)
    controller = HQPController(
        nq=nq,
        level="velocity",
        transition="hqp",
        solver_options={"nWSR": 1},
        mode=mode,
        regularization=EPS,
    )
    first = _step(controller, tasks, stack)
    assert first.found and first.retries == 1
    assert re.fullmatch(
        r"qpoases: .+ at level \d+ \(cascade '\w+'\)", first.extras["hot_start_status"]
    )
    np.testing.assert_allclose(first.command, reference, atol=1e-6)
    second = _step(controller, tasks, stack)  # the cold copy, now hot, solves on its own
    assert second.found and second.retries == 0
    np.testing.assert_allclose(second.command, reference, atol=1e-6)
    assert controller.plans_built == 2  # the plan and its cold copy


@pytest.mark.parametrize("plugin", ["qrqp", "daqp"])
def test_solvers_without_hot_starts_are_not_retried(plugin):
    nq, tasks, stack = _random_cascade(1)
    options = {"qrqp": {"max_iter": 1}, "daqp": {"daqp": {"iter_limit": 1}}}[plugin]
    controller = HQPController(
        nq=nq, level="velocity", transition="hqp", solver=plugin, solver_options=options
    )
    result = _step(controller, tasks, stack)
    assert not result.found and result.retries == 0 and controller.plans_built == 1


def _fused_function(plugin: str) -> tuple[ca.Function, list[np.ndarray]]:
    nq, tasks, _ = _random_cascade(2)
    controller = HQPController(nq=nq, level="velocity", transition="hqp", solver=plugin)
    old, new = (("eq",), ("ineq",), ("last",)), (("ineq",), ("eq",), ("last",))
    controller.step(StepInput(0.0, np.zeros(nq), np.zeros(nq), tasks, old, new, 0.4))
    (compiled,) = controller._plans.values()
    return compiled.function, [a.copy() for a in compiled._inputs]


@pytest.mark.parametrize("plugin", ["qrqp", "daqp"])
def test_fused_function_generates_c_code(plugin, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    function, _ = _fused_function(plugin)
    path = Path(function.generate(f"hqp_{plugin}.c"))
    marker = {"qrqp": "casadi_qrqp_iterate", "daqp": "daqp_solve"}[plugin]
    assert marker in path.read_text()  # the solver itself is in the C code, not a callback


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")
def test_generated_qrqp_cascade_compiles_and_matches_the_interpreted_one(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    function, inputs = _fused_function("qrqp")
    source = Path(function.generate("hqp_plan.c")).resolve()
    library = tmp_path / "hqp_plan.so"
    include = Path(ca.__file__).parent / "include"
    subprocess.run(
        [
            "gcc",
            "-O0",
            "-shared",
            "-fPIC",
            "-Wno-unused-parameter",
            str(source),
            f"-I{include}",
            "-lm",
            "-o",
            str(library),
        ],
        check=True,
    )
    external = ca.external("hqp_plan", str(library))
    for expected, got in zip(function(*inputs), external(*inputs), strict=True):
        np.testing.assert_allclose(np.asarray(got), np.asarray(expected), atol=1e-12)
