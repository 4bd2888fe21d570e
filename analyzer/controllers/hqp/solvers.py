"""Registry of the CasADi conic plugins used for the level QPs, their options and statuses.

Measured with CasADi 3.8.2 (the facts below; ``tests/test_hqp_solvers.py`` checks the
ones the registry's options rely on), which the registry's options encode:

* A pure level ``min ‖w‖²`` has no curvature in u. qpOASES, qrqp and DAQP fail on it
  ("unboundedness", "Failed to calculate search direction", exit flag 0) as soon as u keeps
  a free direction; OSQP and PROXQP accept the semidefinite Hessian. The former get a
  proximal term ``δ ‖u − u_prev‖²`` on their pure levels (u_prev: the previous level's
  solution, 0 at the first level). It moves a level's slack by O(δ ‖u‖) and the transition
  endpoints by as much: up to 4e-8 with δ = 1e-10 for qpOASES, below 5e-9 with the default
  δ = 1e-12.
* qpOASES hot-starts every conic instance from its previous active set. With δ = 1e-12 that
  failed on some step sequences ("Maximum number of working set recalculations
  performed", independent of nWSR) unless its automatic Hessian regularisation is on,
  which the registry enables. A hot start from a far-away QP (e.g. β jumping from 0 to 1)
  is less accurate than a cold one, up to ~1e-6 on some compound events with merged or
  split levels; the single events of the tests stay below 5e-9.
* Cold retry (``cold_start`` below): measured on the singularity cases (QR split rotating
  near the stretched arm, shipped cases run with qpOASES), a hot start fails once
  ("Initialisation failed!" at t = 0.879 s of singularity_hqp) and every later hot start
  of that conic instance then fails too ("Unable to perform homotopy as previous QP is
  not solved": 3 562 of 16 001 steps). A cold start of a fresh instance with qpOASES's
  default initial status of the bounds fails on the same QP; with
  ``initialStatusBounds = "inactive"`` (as do ``enableFarBounds = false`` and
  ``enableEqualities = true``, which also change later solves) it succeeds. A failed
  step is therefore solved once more by a fresh instance of every QP of its plan built
  with the ``cold_start`` options, which then replaces the failed one (its later hot
  starts start from that good solve); only the initialisation differs, so the hot
  starts stay as before. Counted as ``qp_retries`` (:class:`analyzer.controllers.base.
  StepResult.retries`, ``/analyzer/solver``, metrics.json).
* OSQP needs tight tolerances, polishing and a tiny ``sigma`` (its own proximal weight,
  1e-6 by default, biases the damped last level), else it is off by 1e-4 to 1e-2. DAQP
  with its default tolerances returned "success" with commands off by up to 1; with
  1e-12 it agrees to 1e-8. The first-order solvers (OSQP, PROXQP) resolve the damped last
  level only to about tolerance / ε in u: with a small ε prefer the active-set plugins.
* qrqp and DAQP need linearly independent active constraints. A non-final level that
  cannot be met (more rows than free directions, a singular Jacobian, or a reference row
  scaled to zero during a transition) leaves the lower levels with linearly dependent
  fixed rows; both then stop ("Failed to calculate search direction", DAQP exit flags
  0/-1), and OSQP and PROXQP sometimes report them primal infeasible. The step then
  reports ``found=False`` with that status. qpOASES (the default) solves these cascades.
* Only qrqp and DAQP generate compilable C code (``codegen`` below); DAQP's needs the
  wheel's libdaqp at link time.
* Equality rows as a least-squares objective instead of slack variables
  (``eliminate_equality_slacks``, controller option ``equality_slacks``,
  :meth:`.cascade.CascadeEngine._qp`): the default for DAQP only. For DAQP it halves the
  variables and rows of most QPs; results/BENCH.md times the generated-C step both ways
  (rows "daqp" and "daqp (equality rows as slack variables)"), and DAQP's commands agree
  with qpOASES's to ~5e-9 on its windows (1e-5 with slack variables and full references,
  the BENCH.md of commit b905cab). qpOASES with it missed the transition endpoints by up
  to 1.4e-5 (the explicit AᵀA squares the conditioning and the damped last level
  amplifies the error by 1/ε), and qrqp returned "success" 0.4 away from the scipy
  cascade of tests/test_hqp_solvers.py, so both keep the slack form by default.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca


@dataclass(frozen=True)
class SolverSpec:
    """How one conic plugin is configured.

    Attributes:
        plugin: CasADi conic plugin name.
        options: base options (merged with the user's ``solver_options``).
        proximal: default proximal weight δ of the pure levels (0: semidefinite is fine).
        codegen: True if ``Function.generate`` produces compilable C with this plugin.
        eliminate_equality_slacks: equality rows as a least-squares objective, not slack
            variables (``Settings.eliminate_equality_slacks``).
        cold_start: options (over the merged ones) of the fresh solver instances that
            solve a failed step once more; None: the plugin keeps no state between solves
            worth discarding, a failed step is not retried.
    """

    plugin: str
    options: Mapping[str, Any] = field(default_factory=dict)
    proximal: float = 0.0
    codegen: bool = False
    eliminate_equality_slacks: bool = False
    cold_start: Mapping[str, Any] | None = None


SOLVERS: dict[str, SolverSpec] = {
    "qpoases": SolverSpec(
        "qpoases",
        {
            "printLevel": "none",
            "sparse": False,
            "enableRegularisation": True,
            "error_on_fail": False,
        },
        proximal=1e-12,
        cold_start={"initialStatusBounds": "inactive"},
    ),
    "qrqp": SolverSpec(
        "qrqp",
        {
            "print_iter": False,
            "print_header": False,
            "print_info": False,
            "error_on_fail": False,
            "constr_viol_tol": 1e-12,
            "dual_inf_tol": 1e-12,
        },
        proximal=1e-12,
        codegen=True,
    ),
    "osqp": SolverSpec(
        "osqp",
        {
            "osqp": {
                "eps_abs": 1e-10,
                "eps_rel": 1e-10,
                "sigma": 1e-12,
                "polish": True,
                "verbose": False,
                "max_iter": 20000,
            },
            "error_on_fail": False,
        },
    ),
    "daqp": SolverSpec(
        "daqp",
        {"daqp": {"primal_tol": 1e-12, "dual_tol": 1e-12}, "error_on_fail": False},
        proximal=1e-12,
        codegen=True,
        eliminate_equality_slacks=True,
    ),
    "proxqp": SolverSpec(
        "proxqp",
        {"proxqp": {"eps_abs": 1e-12, "eps_rel": 0.0, "verbose": False}, "error_on_fail": False},
    ),
}
"""Plugins selectable by the controller option ``solver`` (default ``qpoases``)."""


def solver_spec(name: str) -> SolverSpec:
    """The registry entry of ``name``.

    Raises:
        ValueError: ``name`` is not a key of :data:`SOLVERS`.
    """
    if name not in SOLVERS:
        raise ValueError(f"option 'solver': expected one of {sorted(SOLVERS)}, got {name!r}")
    return SOLVERS[name]


def merged(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` updated with ``overrides``, nested dicts (plugin option tables) merged too."""
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merged(out[key], value)
        else:
            out[key] = value
    return out


def conic_options(name: str, *, posdef: bool, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Options of one level QP of plugin ``name``.

    Args:
        name: registry key.
        posdef: True if the Hessian is positive definite (qpOASES ``hessian_type``).
        overrides: the user's ``solver_options`` (win over the registry's; a cold retry
            adds the registry's ``cold_start`` over them, see :func:`cold_start_options`).
    """
    options = dict(solver_spec(name).options)
    if name == "qpoases":
        options["hessian_type"] = "posdef" if posdef else "semidef"
    return merged(options, overrides)


def cold_start_options(name: str, options: Mapping[str, Any]) -> dict[str, Any] | None:
    """The ``solver_options`` of a cold retry: ``options`` with the registry's
    ``cold_start`` over them, or None when plugin ``name`` retries nothing."""
    cold = solver_spec(name).cold_start
    return None if cold is None else merged(options, cold)


def make_conic(
    name: str,
    label: str,
    h: ca.Sparsity,
    a: ca.Sparsity,
    *,
    posdef: bool,
    overrides: Mapping[str, Any],
) -> ca.Function:
    """One CasADi ``conic`` with the sparsity fixed at build time."""
    options = conic_options(name, posdef=posdef, overrides=overrides)
    return ca.conic(label, solver_spec(name).plugin, {"h": h, "a": a}, options)


@dataclass(frozen=True)
class QPStatus:
    """Outcome of one conic solve, read from ``Function.stats``.

    Attributes:
        success: the plugin's own success flag.
        status: its ``return_status`` (as a string; DAQP reports integers).
        iterations: ``iter_count`` when the plugin fills it in (else None).
    """

    success: bool
    status: str
    iterations: int | None = None


def read_status(conic: ca.Function, memory: int = 0) -> QPStatus:
    """The status of the last solve of ``conic`` in memory slot ``memory``.

    A conic evaluated inside an MX Function keeps its statistics in the memory that
    Function checked out (slot 1 for the first buffer), not in slot 0.
    """
    stats = conic.stats(memory)
    iterations = stats.get("iter_count")
    return QPStatus(
        bool(stats.get("success", False)),
        str(stats.get("return_status", "unknown")),
        int(iterations) if iterations is not None and iterations >= 0 else None,
    )


def stats_memory(conic: ca.Function) -> int | None:
    """The memory slot of ``conic`` that holds statistics, or None if none does yet."""
    for memory in range(4):
        try:
            conic.stats(memory)
        except RuntimeError:
            continue
        return memory
    return None
