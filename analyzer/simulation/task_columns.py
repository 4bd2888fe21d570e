"""The task columns of a run's record: values, targets, errors, levels, activations and
residuals of every task (and of the sub-tasks of a singular split) at each step.

:class:`TaskColumns` stores one step (:class:`StepTasks`) into the
:class:`~analyzer.simulation.record.RunRecord`; residuals are the Euclidean distance of
A u to the box [lower, upper] in task units, of the command and of the cascade truncated
at each task's level (the priority-violation metric's quantity), computed for every task
at once.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from analyzer.controllers import StepResult
from analyzer.errors import AnalyzerError
from analyzer.schedule import StackState
from analyzer.simulation.record import RunRecord
from analyzer.simulation.setup import Setup
from analyzer.stack import Stack, schedule_weight, task_membership
from analyzer.tasks.model import TaskOutputs, box_violation
from analyzer.tasks.singular_split import manipulability, sub_tasks


def applied_activation(in_old: Any, in_new: Any, beta: float, h_state: Any, transition: str) -> Any:
    """The activation of a task as the controller applies it, for the log, from its stack
    membership (in the old / new stack) and its state-driven activation ``h_state``: of
    one task (bools and a float) or of many (arrays, elementwise).

    Continuous transitions: the schedule activation (beta when inserted, 1 - beta when
    removed, :func:`analyzer.stack.schedule_weight`) times the state-driven one.
    ``transition = "abrupt"``: what an abrupt controller does — a task of the new stack is
    fully active from the event on, and a state-driven task is fully active as soon as its
    activation is > 0 (Lee 2012 eq. (33)) — so the log shows the 0/1 switching that makes
    abrupt runs chatter.
    """
    if transition == "abrupt":
        return np.where(np.logical_and(in_new, np.greater(h_state, 0.0)), 1.0, 0.0)
    return schedule_weight(in_old, in_new, beta) * h_state


def logged_tasks(setup: Setup) -> list[tuple[str, int]]:
    """(name, dimension) of every logged task: each task, and after a split task ``n``
    its sub-tasks ``n.ns`` and ``n.s`` (value: the manipulability, dimension 1)."""
    out = []
    for lay in setup.layouts:
        out.append((lay.name, lay.dims.stop - lay.dims.start))
        if lay.name in setup.split:
            out += [(sub, 1) for sub in sub_tasks(lay.name)]
    return out


class StepTasks(NamedTuple):
    """What one step gives the task columns.

    Attributes:
        state: the schedule's state at the step (nominal stacks, β).
        stacks: the step's (old, new) stacks with split tasks expanded.
        outputs: the task Function's outputs at the step.
        rows: the task rows when the step had them in numpy, else None (the compiled
            step's residuals hold the sub-tasks' too).
        splits: each split task's :class:`~analyzer.tasks.singular_split.SplitTask` when the
            compiled step ran (None: from ``rows``).
        activation: the state-driven activations the controller got, by task.
        command: u applied (the fallback's after a failed step).
        result: the controller's step result.
    """

    state: StackState
    stacks: tuple[Stack, Stack]
    outputs: TaskOutputs
    rows: Mapping[str, Any] | None
    splits: Mapping[str, Any] | None
    activation: Mapping[str, float]
    command: np.ndarray
    result: StepResult


class TaskColumns:
    """Stores the task columns of one step into the record (residuals for all rows at once).

    Residuals (Euclidean distance of A u to the box [lower, upper], in task units: the
    row weights sqrt(w) cancel) of the command and of the cascade truncated at each
    task's level, for every task of the case in one product each; split sub-tasks (few,
    rows from the QR split) one by one.
    """

    def __init__(self, setup: Setup, record: RunRecord) -> None:
        self.setup, self.record = setup, record
        self.layouts = setup.layouts
        index = {n: i for i, n in enumerate(record.names)}
        self.columns = np.array([index[lay.name] for lay in self.layouts], dtype=int)
        self.row_starts = np.array([lay.rows.start for lay in self.layouts], dtype=int)
        if any(lay.rows.stop <= lay.rows.start for lay in self.layouts):
            raise AnalyzerError("every task must have at least one row")
        self.dim_starts = np.array([lay.dims.start for lay in self.layouts], dtype=int)
        # record columns of the task Function's values: one slice, unless split sub-tasks
        # sit between the tasks in the record (their values are not the Function's)
        value_cols = np.concatenate(
            [
                np.arange(record.dims[index[lay.name]].start, record.dims[index[lay.name]].stop)
                for lay in self.layouts
            ]
        )
        contiguous = np.array_equal(value_cols, np.arange(value_cols.size))
        self.value_cols = slice(0, value_cols.size) if contiguous else value_cols
        self.split = [
            (i, lay.name, *(index[sub] for sub in sub_tasks(lay.name)))
            for i, lay in enumerate(self.layouts)
            if lay.name in setup.split
        ]
        self.names = [lay.name for lay in self.layouts]
        self._levels: dict[tuple[Stack, Stack], tuple[np.ndarray, ...]] = {}
        self._weights: dict[tuple[Stack, Stack], tuple[float, np.ndarray]] = {}
        self._truncation: dict[tuple[Stack, Stack, int], tuple[np.ndarray, np.ndarray]] = {}
        # tasks with a state-driven activation (the others' h is 1): indices and names
        self.state_names = [n for n in self.names if setup.tasks[n].activation is not None]
        self.state_index = np.array([self.names.index(n) for n in self.state_names], dtype=int)
        self.nan_tasks = np.full(len(self.names), np.nan)
        self._subs: dict[tuple[Stack, Stack, str], tuple[int, bool, bool]] = {}

    def levels(self, old: Stack, new: Stack) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per task: its level (new stack first, else old, else -1), whether it is in the
        new stack and whether it is in the old one (cached per pair of stacks)."""
        key = (old, new)
        if key not in self._levels:
            rows = [task_membership(old, new, n) for n in self.names]
            self._levels[key] = (
                np.array([r[0] for r in rows], dtype=int),
                np.array([r[1] for r in rows], dtype=bool),
                np.array([r[2] for r in rows], dtype=bool),
            )
        return self._levels[key]

    def activations(
        self, old: Stack, new: Stack, beta: float, activation: Mapping[str, float]
    ) -> np.ndarray:
        """:func:`applied_activation` of every task at once.

        The schedule part is cached per pair of stacks for the last β (β is constant
        outside transitions); only the state-driven tasks' entries are computed per step.
        """
        transition = self.setup.case.transition
        _, in_new, in_old = self.levels(old, new)
        cached = self._weights.get((old, new))  # (β, weights): one entry per stack pair
        if cached is None or cached[0] != beta:
            ones = np.ones(len(self.names))
            cached = (beta, applied_activation(in_old, in_new, beta, ones, transition))
            self._weights[(old, new)] = cached
        out = cached[1].copy()
        if self.state_names:
            at = self.state_index
            h_state = np.array([activation.get(n, 1.0) for n in self.state_names], dtype=float)
            out[at] = applied_activation(in_old[at], in_new[at], beta, h_state, transition)
        return out

    def truncation(self, old: Stack, new: Stack, n_levels: int) -> tuple[np.ndarray, np.ndarray]:
        """The tasks whose truncated residual is defined (in the new stack, at a level the
        step solved) and the column of their level, cached per (stacks, levels solved)."""
        key = (old, new, n_levels)
        if key not in self._truncation:
            level, in_new, _ = self.levels(old, new)
            usable = np.flatnonzero(in_new & (level >= 0) & (level < n_levels))
            self._truncation[key] = (usable, level[usable])
        return self._truncation[key]

    def store(self, k: int, step: StepTasks) -> None:
        """Step k's task columns (:class:`StepTasks`: what the step evaluated and solved)."""
        state, stacks, rows, splits = step.state, step.stacks, step.rows, step.splits
        activation, u, res, out = step.activation, step.command, step.result, step.outputs
        A, lo, up, val, tgt, err = out.A, out.lower, out.upper, out.value, out.target, out.error
        rec = self.record
        cols_v = self.value_cols
        rec.values[k, cols_v] = val
        rec.targets[k, cols_v] = tgt
        rec.errors[k, cols_v] = err
        cols = self.columns
        rec.error_norms[k, cols] = np.sqrt(np.add.reduceat(err * err, self.dim_starts))
        level, _, _ = self.levels(state.old, state.new)
        rec.levels[k, cols] = level
        # per task: the residual of the command (column 0), then of each level's command
        per_column = res.task_residuals
        if per_column is None:  # one product for every column
            lc = res.level_commands
            commands = np.column_stack((u, *lc)) if lc else u[:, None]
            v = box_violation(A @ commands, lo[:, None], up[:, None])
            per_column = np.sqrt(np.add.reduceat(v * v, self.row_starts, axis=0))
        n_tasks, transition = len(self.names), self.setup.case.transition
        rec.residuals[k, cols] = per_column[:n_tasks, 0]
        trunc = self.nan_tasks.copy()
        usable, at = self.truncation(state.old, state.new, per_column.shape[1] - 1)
        if usable.size:
            trunc[usable] = per_column[usable, at + 1]
        rec.activations[k, cols] = self.activations(state.old, state.new, state.beta, activation)
        # the compiled step's residuals hold the sub-tasks' rows (not a failed step's)
        compiled = res.task_residuals is not None
        for j, (i, name, c_ns, c_s) in enumerate(self.split):
            trunc[i] = np.nan  # the controller sees only the sub-tasks
            if rows is None:  # the compiled step ran: the split of its input
                sp = splits[name]
                w, sub_rows = sp.manipulability, {sp.ns.name: sp.ns, sp.s.name: sp.s}
            else:
                w, sub_rows = manipulability(rows[name].A), rows
            for row, (sub, col) in enumerate(zip(sub_tasks(name), (c_ns, c_s), strict=True)):
                level, in_new, in_old = self._sub_task(*stacks, sub)
                if compiled:
                    at = n_tasks + 2 * j + row
                    solved = in_new and 0 <= level < per_column.shape[1] - 1
                    residual = per_column[at, 0]
                    truncated = per_column[at, level + 1] if solved else np.nan
                else:
                    residual, truncated = self._sub_residuals(
                        name, sub_rows[sub], level, in_new, u, res
                    )
                h = applied_activation(
                    in_old, in_new, state.beta, activation.get(sub, 1.0), transition
                )
                self._store_sub(k, name, col, w, level, residual, truncated, float(h))
        rec.truncated[k, cols] = trunc

    def _store_sub(self, k, name, col, w, level, residual, truncated, activation) -> None:
        """A sub-task ``n.ns`` or ``n.s`` of a split task ``n`` (Kim 2019 eq. (20)-(22)),
        whose value is the manipulability sqrt(det(A A^T)) of ``n`` (``w``) that drives the
        activation of ``n.s`` and whose target is the ``w_max`` above which ``n.s`` is full."""
        rec = self.record
        w_max = self.setup.split[name].w_max
        d = rec.dims[col]
        rec.values[k, d], rec.targets[k, d], rec.errors[k, d] = w, w_max, w_max - w
        rec.error_norms[k, col] = abs(w_max - w)
        rec.levels[k, col] = level
        rec.residuals[k, col] = residual
        rec.truncated[k, col] = truncated
        rec.activations[k, col] = activation

    def _sub_residuals(self, name, r, level, in_new, u, res) -> tuple[float, float]:
        """A sub-task's residual and truncated residual from its rows ``r`` in numpy (the
        controller's paths, with their level commands), in task units."""
        sw = self.setup.task_model.row_scales[name]
        residual = np.linalg.norm(box_violation(r.A @ u, r.lower, r.upper)) / sw
        truncated = np.nan
        if 0 <= level < len(res.level_commands) and in_new:
            v = box_violation(r.A @ res.level_commands[level], r.lower, r.upper)
            truncated = np.linalg.norm(v) / sw
        return residual, truncated

    def _sub_task(self, old: Stack, new: Stack, sub: str) -> tuple[int, bool, bool]:
        """A split sub-task's level (new stack first, else old, else -1) and whether it is
        in the new and in the old stack (cached per pair of stacks)."""
        key = (old, new, sub)
        if key not in self._subs:
            self._subs[key] = task_membership(old, new, sub)
        return self._subs[key]
