"""Hierarchical-QP controller with the continuous task transitions of Kim 2019."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from analyzer.controllers.base import StepInput, StepResult
from analyzer.controllers.hqp.cascade import CompiledPlan, PlanResult, Settings
from analyzer.controllers.hqp.plan import Plan
from analyzer.controllers.hqp.solvers import SOLVERS, solver_spec
from analyzer.controllers.hqp.transitions import (
    BETA,
    UnsupportedTransitionError,
    activation_weight,
    build_plan,
    schedule_construction,
)
from analyzer.stack import Stack, stack_tasks

MODES = frozenset({"fused", "reference"})
OPTIONS = frozenset(
    {"solver", "regularization", "proximal", "solver_options", "mode", "fused", "task_weights"}
)


def _restrict(stack: Stack, present: set[str]) -> Stack:
    levels = (tuple(t for t in level if t in present) for level in stack)
    return tuple(level for level in levels if level)


def _positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = float("nan")
    if not (number > 0.0 or (allow_zero and number == 0.0)):
        kind = "a non-negative" if allow_zero else "a positive"
        raise ValueError(f"option {name!r}: expected {kind} number, got {value!r}")
    return number


class HQPController:
    """Cascade of strictly prioritised QPs, one CasADi ``conic`` per level (Kim 2019).

    ``u = dq`` at the velocity level (Kim eq. (5)), ``u = ddq`` at the acceleration and
    torque levels (eq. (6)–(8)); acceleration rows come with J̇q̇ already subtracted (the
    paper's "J q̇" in eq. (7)–(17) is read as J̇ q̇). See :mod:`.cascade` for the level QPs
    and :mod:`.transitions` for the transition construction and its QP counts.

    Transitions: ``"abrupt"`` solves the plain cascade of ``StepInput.new`` (state-driven
    tasks included iff their activation is > 0); ``"hqp"`` solves Kim's continuous
    transition from ``old`` to ``new`` at progress β (exact at β = 0 and β = 1) and inserts
    state-driven tasks with their activation h.

    Options (the case's ``[controller_options]``; anything else raises ``ValueError``):
        solver: conic plugin, one of ``qpoases`` (default), ``qrqp``, ``osqp``, ``daqp``,
            ``proxqp`` (see :data:`~analyzer.controllers.hqp.solvers.SOLVERS`).
        regularization: ε > 0 (default 1e-6), damping of the last level: ε ‖u‖² at the
            velocity/acceleration levels, ε ‖M ddq + h‖² (torque) at the torque level.
        proximal: δ >= 0, proximal weight of the non-final levels; default per solver
            (1e-12 qpOASES, qrqp and DAQP; 0 OSQP and PROXQP). δ > 0 moves each
            level's slack by O(δ‖u‖) and the transition endpoints by as much.
        solver_options: dict merged into the plugin's options (nested tables merged too),
            e.g. ``{"max_iter": 50}`` for qrqp or ``{"osqp": {"max_iter": 100}}``.
        mode: ``"fused"`` (default: one MX Function per plan, called through its buffer)
            or ``"reference"`` (each level QP called from Python); same mathematics.
        fused: bool alias of ``mode`` (``fused = false`` is ``mode = "reference"``).
        task_weights: {task: weight > 0}, weight of a task's slack inside its level.

    Each step reports ``qp_count`` (conic solves), the cumulative command after each level
    of ``new`` in ``level_commands`` (the solution of the QP that finishes that level), and
    in ``extras`` the per-QP statuses, iteration counts and slack norms. A failed QP gives
    ``found=False`` with status ``"<plugin>: <return_status> at level k (cascade name)"``.
    """

    levels: ClassVar[frozenset[str]] = frozenset({"velocity", "acceleration", "torque"})
    transitions: ClassVar[frozenset[str]] = frozenset({"abrupt", "hqp"})

    def __init__(self, *, nq: int, level: str, transition: str, **options: Any) -> None:
        """Validate the options; nothing is built before the first step of a stack shape."""
        unknown = sorted(set(options) - OPTIONS)
        if unknown:
            raise ValueError(
                f"unknown option {unknown[0]!r} for controller 'hqp': expected one of "
                f"{sorted(OPTIONS)}"
            )
        if level not in self.levels:
            raise ValueError(f"level: expected one of {sorted(self.levels)}, got {level!r}")
        if transition not in self.transitions:
            raise ValueError(
                f"transition: expected one of {sorted(self.transitions)}, got {transition!r}"
            )
        self.nq = int(nq)
        self.level = level
        self.transition = transition
        self.solver = str(options.get("solver", "qpoases"))
        spec = solver_spec(self.solver)
        self.regularization = _positive("regularization", options.get("regularization", 1e-6))
        proximal = options.get("proximal")
        self.proximal = (
            spec.proximal if proximal is None else _positive("proximal", proximal, allow_zero=True)
        )
        solver_options = options.get("solver_options", {})
        if not isinstance(solver_options, Mapping):
            raise ValueError(f"option 'solver_options': expected a table, got {solver_options!r}")
        self.solver_options = dict(solver_options)
        self.mode = self._mode(options.get("mode"), options.get("fused"))
        weights = options.get("task_weights", {})
        if not isinstance(weights, Mapping):
            raise ValueError(f"option 'task_weights': expected a table, got {weights!r}")
        self.task_weights = tuple(
            sorted((str(k), _positive(f"task_weights.{k}", v)) for k, v in weights.items())
        )
        self._plans: dict[tuple, CompiledPlan | UnsupportedTransitionError] = {}

    @staticmethod
    def _mode(mode: Any, fused: Any) -> str:
        if fused is not None and not isinstance(fused, bool):
            raise ValueError(f"option 'fused': expected true or false, got {fused!r}")
        alias = None if fused is None else ("fused" if fused else "reference")
        if mode is not None and mode not in MODES:
            raise ValueError(f"option 'mode': expected one of {sorted(MODES)}, got {mode!r}")
        if mode is not None and alias is not None and mode != alias:
            raise ValueError(f"options 'mode' = {mode!r} and 'fused' = {fused!r} disagree")
        return mode or alias or "fused"

    @classmethod
    def unsupported_event(cls, old: Stack, new: Stack, transition: str) -> str | None:
        """Why ``old -> new`` has no exact continuous construction (None if it has one)."""
        if transition != "hqp" or old == new:
            return None
        try:
            schedule_construction(old, new)
        except UnsupportedTransitionError as exc:
            return f"hqp transition {old} -> {new}: {exc}"
        return None

    # ------------------------------------------------------------------ step

    def _structure(self, inp: StepInput) -> tuple[Stack, Stack, bool, frozenset, frozenset]:
        """Stacks of present tasks, whether an event is built, partial and full state tasks."""
        present = {t for t in stack_tasks(inp.old) + stack_tasks(inp.new) if self._h(inp, t) > 0}
        old, new = _restrict(inp.old, present), _restrict(inp.new, present)
        in_transition = self.transition == "hqp" and inp.beta < 1.0 and old != new
        if self.transition == "abrupt":
            return new, new, False, frozenset(), frozenset()
        both = set(stack_tasks(new)) & (set(stack_tasks(old)) if in_transition else present)
        state = {t for t in inp.activation if t in both}
        partial = frozenset(t for t in state if self._h(inp, t) < 1.0)
        return old, new, in_transition, partial, frozenset(state - partial)

    @staticmethod
    def _h(inp: StepInput, task: str) -> float:
        return float(np.clip(inp.activation_of(task), 0.0, 1.0))

    def _compiled(self, inp: StepInput) -> CompiledPlan | UnsupportedTransitionError:
        old, new, in_transition, partial, state_full = self._structure(inp)
        tasks = set(stack_tasks(old)) | set(stack_tasks(new))
        missing = sorted(tasks - set(inp.tasks))
        if missing:
            raise ValueError(f"step input: task {missing[0]!r} of the stack has no rows")
        dims = tuple(sorted((t, inp.tasks[t].dim) for t in tasks))
        key = (old, new, in_transition, partial, state_full, dims)
        if key not in self._plans:
            try:
                plan = build_plan(
                    old, new, in_transition=in_transition, partial=partial, state_full=state_full
                )
            except UnsupportedTransitionError as exc:
                self._plans[key] = exc
            else:
                self._plans[key] = CompiledPlan(
                    plan,
                    dict(dims),
                    self._settings(),
                    solver=self.solver,
                    solver_options=self.solver_options,
                    mode=self.mode,
                )
        return self._plans[key]

    def _settings(self) -> Settings:
        return Settings(
            self.nq, self.level == "torque", self.regularization, self.proximal, self.task_weights
        )

    def _metric(self, inp: StepInput) -> tuple[np.ndarray | None, np.ndarray | None]:
        if self.level != "torque":
            return None, None
        if inp.mass_matrix is None or inp.bias is None:
            raise ValueError("step input: the torque level needs mass_matrix and bias")
        return np.asarray(inp.mass_matrix, float), np.asarray(inp.bias, float)

    def plan(self, inp: StepInput) -> tuple[CompiledPlan | UnsupportedTransitionError, list[float]]:
        """The compiled plan this step solves and its weights (in ``plan.weights`` order):
        β clipped to [0, 1] and the activation h of every partial state-driven task.

        Returns the UnsupportedTransitionError (and no weights) when no construction exists.
        Used by :meth:`step` and by :mod:`analyzer.step` to build the one-Function step.
        """
        compiled = self._compiled(inp)
        if isinstance(compiled, UnsupportedTransitionError):
            return compiled, []
        values = {BETA: float(np.clip(inp.beta, 0.0, 1.0))}
        values.update({activation_weight(t): self._h(inp, t) for t in inp.activation})
        return compiled, [values[w] for w in compiled.plan.weights]

    def step(self, inp: StepInput) -> StepResult:
        """Solve one step's cascades (see the class docstring)."""
        compiled, weights = self.plan(inp)
        if isinstance(compiled, UnsupportedTransitionError):
            nan = np.full(self.nq, np.nan)
            return StepResult(nan, False, f"hqp: unsupported: {compiled}", 0)
        D, e = self._metric(inp)
        result = compiled.solve(
            {t: inp.tasks[t].A for t in compiled.tasks},
            {t: inp.tasks[t].lower for t in compiled.tasks},
            {t: inp.tasks[t].upper for t in compiled.tasks},
            weights,
            D,
            e,
        )
        found, status = self._status(compiled, result)
        return StepResult(
            command=result.command,
            found=found,
            status=status,
            qp_count=len(compiled.nodes),
            level_commands=self._level_commands(compiled, result, inp.new, D, e),
            extras=self._extras(compiled, result),
        )

    def _status(self, compiled: CompiledPlan, result: PlanResult) -> tuple[bool, str]:
        if result.error is not None:
            return False, f"{self.solver}: {result.error}"
        for node, status in zip(compiled.nodes, result.statuses, strict=True):
            if not status.success:
                return False, (
                    f"{self.solver}: {status.status} at level {node.level} "
                    f"(cascade {node.cascade!r})"
                )
        if not np.all(np.isfinite(result.command)):
            return False, f"{self.solver}: non-finite command"
        return True, "ok"

    def _level_commands(
        self,
        compiled: CompiledPlan,
        result: PlanResult,
        new: Stack,
        D: np.ndarray | None,
        e: np.ndarray | None,
    ) -> tuple[np.ndarray, ...]:
        """Command after each level of the nominal ``new`` stack (output cascade's QPs)."""
        plan: Plan = compiled.plan
        output = plan.cascade(plan.output)
        where = {b.task: i for i, level in enumerate(output.levels) for b in level}
        chain = compiled.engine.chains[plan.output]
        out, deepest = [], -1
        for level in new:
            deepest = max([deepest, *(where[t] for t in level if t in where)])
            if deepest >= 0:
                out.append(result.node_commands[chain[deepest]].copy())
            else:  # no level solved yet: the unconstrained minimiser of the damping
                out.append(np.zeros(self.nq) if D is None else np.linalg.solve(D, -np.asarray(e)))
        return tuple(out)

    def _extras(self, compiled: CompiledPlan, result: PlanResult) -> dict[str, Any]:
        return {
            "solver": self.solver,
            "mode": self.mode,
            "qp_cascades": [n.cascade for n in compiled.nodes],
            "qp_levels": [n.level for n in compiled.nodes],
            "qp_status": [s.status for s in result.statuses],
            "qp_iterations": [s.iterations for s in result.statuses],
            "qp_slack_norm": [float(np.linalg.norm(w)) for w in result.node_slacks],
            "slack": result.output_slack,
        }


__all__ = ["SOLVERS", "HQPController"]
