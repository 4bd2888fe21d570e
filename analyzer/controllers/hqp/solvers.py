"""Registry of the CasADi conic plugins used for the level QPs, their options and statuses.

Measured on this machine (see /work/shared/notes/casadi-3.8-measurements.md and the module
tests): a pure level ``min ‖w‖²`` has no curvature in u; qpOASES, qrqp and DAQP then fail
("unboundedness", "Failed to calculate search direction", status 0) as soon as u keeps a
free direction, while OSQP and PROXQP accept the semidefinite Hessian. The former get a
proximal term ``δ ‖u − u_prev‖²`` on their pure levels (u_prev: the previous level's
solution, 0 at the first level); it changes a level's slack by O(δ ‖u‖) and so the
exactness of the transition endpoints by the same amount (1e-10 relative for the defaults
below, far inside the 1e-8 the tests ask for). OSQP needs tight tolerances and polishing,
else its solutions are off by ~1e-4.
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
    """

    plugin: str
    options: Mapping[str, Any] = field(default_factory=dict)
    proximal: float = 0.0
    codegen: bool = False


SOLVERS: dict[str, SolverSpec] = {
    "qpoases": SolverSpec(
        "qpoases",
        {"printLevel": "none", "sparse": False, "error_on_fail": False},
        proximal=1e-10,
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
                "polish": True,
                "verbose": False,
                "max_iter": 20000,
            },
            "error_on_fail": False,
        },
    ),
    "daqp": SolverSpec("daqp", {"error_on_fail": False}, proximal=1e-12, codegen=True),
    "proxqp": SolverSpec(
        "proxqp",
        {"proxqp": {"eps_abs": 1e-10, "verbose": False}, "error_on_fail": False},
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
        overrides: the user's ``solver_options`` (win over the registry's).
    """
    options = dict(solver_spec(name).options)
    if name == "qpoases":
        options["hessian_type"] = "posdef" if posdef else "semidef"
    return merged(options, overrides)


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
