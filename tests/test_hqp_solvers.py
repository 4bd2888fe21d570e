"""Solver registry of the HQP controller: options, statuses, agreement with a scipy cascade."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import minimize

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


def _level_constraints(fixed, A, lo, up, nq):
    """Rows of one level in x = [u; w] as equalities C_e x = d_e and inequalities C_i x >= d_i."""
    m = A.shape[0]
    eq_rows, eq_rhs, in_rows, in_rhs = [], [], [], []
    blocks = [(Af, lf, uf, False) for Af, lf, uf in fixed] + [(A, lo, up, True)]
    for M, low, high, with_slack in blocks:
        for i in range(M.shape[0]):
            row = np.zeros(nq + m)
            row[:nq] = M[i]
            if with_slack:
                row[nq + i] = 1.0
            if low[i] == high[i]:
                eq_rows.append(row)
                eq_rhs.append(low[i])
                continue
            if np.isfinite(low[i]):
                in_rows.append(row)
                in_rhs.append(low[i])
            if np.isfinite(high[i]):
                in_rows.append(-row)
                in_rhs.append(-high[i])
    shape = (0, nq + m)
    return (
        np.array(eq_rows).reshape(-1, nq + m) if eq_rows else np.zeros(shape),
        np.array(eq_rhs),
        np.array(in_rows).reshape(-1, nq + m) if in_rows else np.zeros(shape),
        np.array(in_rhs),
    )


def _solve_level(H, Ce, de, Ci, di, x0):
    """SLSQP, then an exact KKT solve on the active set it found (kept if feasible, no worse)."""
    constraints = (
        [{"type": "eq", "fun": lambda x: Ce @ x - de, "jac": lambda x: Ce}] if len(de) else []
    )
    if len(di):
        constraints.append({"type": "ineq", "fun": lambda x: Ci @ x - di, "jac": lambda x: Ci})
    res = minimize(
        lambda x: 0.5 * x @ H @ x,
        x0,
        jac=lambda x: H @ x,
        constraints=constraints,
        method="SLSQP",
        options={"ftol": 1e-13, "maxiter": 1000},
    )
    x = res.x
    active = np.abs(Ci @ x - di) < 1e-7 if len(di) else np.zeros(0, bool)
    C = np.vstack([Ce, Ci[active]])
    d = np.r_[de, di[active]]
    n = len(x)
    kkt = np.block([[H, C.T], [C, np.zeros((len(d), len(d)))]])
    polished = np.linalg.lstsq(kkt, np.r_[np.zeros(n), d], rcond=None)[0][:n]
    feasible = np.allclose(Ce @ polished, de, atol=1e-9) and np.all(Ci @ polished >= di - 1e-9)
    if feasible and 0.5 * polished @ H @ polished <= 0.5 * x @ H @ x + 1e-12:
        return polished
    return x


def _scipy_cascade(tasks: dict[str, TaskRows], stack, nq: int) -> np.ndarray:
    """Kanoun/Kim cascade written independently with scipy/numpy, one problem per level."""
    fixed: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    u = np.zeros(nq)
    for k, (name,) in enumerate(stack):
        A, lo, up = tasks[name].A, tasks[name].lower, tasks[name].upper
        m = A.shape[0]
        H = np.zeros((nq + m, nq + m))
        H[nq:, nq:] = 2.0 * np.eye(m)
        if k == len(stack) - 1:
            H[:nq, :nq] = 2.0 * EPS * np.eye(nq)
        x0 = np.r_[u, np.clip(A @ u, lo, up) - A @ u]
        u = _solve_level(H, *_level_constraints(fixed, A, lo, up, nq), x0)[:nq]
        w = np.clip(A @ u, lo, up) - A @ u
        fixed.append((A, lo - w, up - w))
    return u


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
        assert not result.found
        assert re.fullmatch(rf"{plugin}: .+ at level \d+ \(cascade '\w+'\)", result.status)
        statuses.add(result.status)
    assert len(statuses) == 1  # same status read from the conic in both execution paths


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
