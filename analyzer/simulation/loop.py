"""The closed loop: schedule -> task rows -> controller step -> record -> integrator.

Per step k (t_k = k dt), with q_k, dq_k the state:

1. targets -> parameter vector p_k (:class:`~analyzer.simulation.setup.ParameterCache`:
   evaluated again only where a target moves); one call of the compiled task Function
   gives every task's rows (A, lower, upper), values and activation signals, M, h at the
   acceleration/torque levels, and the count of unusable numbers (NaN/inf);
2. the controller is called once (timed alone with ``perf_counter_ns``). For the HQP
   controller in its default mode ``"step"`` that call is
   :meth:`analyzer.simulation.step.StepRunner.solve`: ONE Function per plan with the task
   model and every task's residuals inside, built on a plan's first use (that step's time
   includes the build), chosen from a :class:`~analyzer.controllers.base.PlanQuery`
   (stacks, activations, row shapes), so no rows are built in Python (a step whose rows
   hold unusable numbers does not reach it); other controllers and modes get the rows of
   step 1 as :class:`~analyzer.controllers.base.TaskRows`;
3. a failed or non-finite step is flagged, counted and replaced by the documented
   fallback (:mod:`analyzer.simulation.fallback`: ``on_failure = "brake"``, the default,
   a command that stops the joints; ``"hold"``: the last good command is held; ``"stop"``:
   the run ends after recording the step);
4. the step is stored in the columnar :class:`~analyzer.simulation.record.RunRecord` (residuals
   of every task for the priority-violation metric computed for all rows at once), and
   the state integrated (:mod:`analyzer.simulation.integrators`);
5. the new state is checked against the run's envelope (:mod:`analyzer.simulation.envelope`):
   a non-finite state, a joint far outside its URDF range or far too fast ends the run as
   *diverged* (ERROR event with the reason, ``stop_reason = "diverged"``, the log and the
   record hold every step before it, ``complete`` is false).

Every :data:`LOG_BATCH` steps the recorded steps are written to the MCAP
(:meth:`analyzer.log.RunLogger.write_steps`); the metrics and figures are computed from
the record, the file is never read back.

Stops: SIGINT and SIGTERM end the loop after the current step; the run is recorded up to
there, an ERROR event names the signal and the time, the log is finished (indexed), and
:class:`RunInterrupted` is raised for the caller (the CLI exits with 128 + the signal).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.controllers import StepInput, StepResult
from analyzer.controllers.base import PlanQuery, TaskShape
from analyzer.errors import STOP_SIGNALS, AnalyzerError, RunInterrupted
from analyzer.log.reader import LoggedEvent, decode_metadata_value
from analyzer.schedule import TIME_TOLERANCE
from analyzer.simulation.envelope import DIVERGED, Envelope
from analyzer.simulation.fallback import fallback_command
from analyzer.simulation.integrators import integrate
from analyzer.simulation.record import RunRecord, box_violation
from analyzer.simulation.setup import (
    ParameterCache,
    Setup,
    expand_stack,
    state_activations,
    sub_tasks,
    task_rows,
)
from analyzer.stack import Stack, level_of, schedule_weight
from analyzer.tasks import task_notes
from analyzer.tasks.singular_split import manipulability

LOG_BATCH = 512
"""Steps recorded between two writes of the MCAP (a killed run loses at most these)."""


@dataclass(frozen=True)
class RunResult:
    """What a finished (or stopped) run produced.

    Attributes:
        name: the case name.
        out_dir: the run folder (None for a run in memory).
        mcap: the log file (None when no log was written).
        steps: steps recorded.
        failed_steps: steps flagged as failed.
        wall_time_s: wall time of the loop in s.
        log_time_s: part of it spent writing the log, in s.
        stopped_early: ``on_failure = "stop"``, a divergence or a signal ended the run.
        run: the recorded run (:class:`analyzer.log.RunData`).
        metrics: the run's metrics (``metrics.json``), when computed.
        figures: the PNG files written.
        stop_reason: why the run ended before its end ("" when it did not;
            ``"diverged"`` when its state left the envelope, :attr:`divergence` says how).
        divergence: the reason of a divergence ("" when the run did not diverge).
    """

    name: str
    out_dir: Path | None
    mcap: Path | None
    steps: int
    failed_steps: int
    wall_time_s: float
    log_time_s: float
    stopped_early: bool
    run: Any = None
    metrics: Mapping[str, Any] | None = None
    figures: tuple[Path, ...] = ()
    stop_reason: str = ""
    divergence: str = ""

    @property
    def diverged(self) -> bool:
        """The run's state left its envelope (:mod:`analyzer.simulation.envelope`)."""
        return self.stop_reason == DIVERGED

    @property
    def steps_per_s(self) -> float:
        """Simulated steps per wall-clock second."""
        return self.steps / self.wall_time_s if self.wall_time_s > 0 else float("nan")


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


# ------------------------------------------------------------------ native output


_QPOASES_BANNER = (
    "qpOASES -- An Implementation of the Online Active Set Strategy.",
    "Copyright (C) 2007-2015 by Hans Joachim Ferreau, Andreas Potschka,",
    "Christian Kirches et al. All rights reserved.",
    "qpOASES is distributed under the terms of the",
    "GNU Lesser General Public License 2.1 in the hope that it will be",
    "useful, but WITHOUT ANY WARRANTY; without even the implied warranty",
    "of MERCHANTABILITY or FITNESS FOR A PARTICULAR PURPOSE.",
    "See the GNU Lesser General Public License for more details.",
)
QPOASES_NOTICE = "qpOASES (LGPL-2.1), Ferreau, Potschka, Kirches et al. 2007-2015"
"""The licence notice of qpOASES, kept in the log's environment record and the README."""


@contextlib.contextmanager
def redirected_fd(fd: int, target: int) -> Iterator[None]:
    """File descriptor ``fd`` points at ``target`` inside the block (native code included).

    Python's buffered stdout and the C library's stdio buffers (qpOASES prints with
    printf) are flushed on entry and exit so that nothing crosses over.
    """
    sys.stdout.flush()
    _LIBC.fflush(None)
    saved = os.dup(fd)
    os.dup2(target, fd)
    try:
        yield
    finally:
        sys.stdout.flush()
        _LIBC.fflush(None)
        os.dup2(saved, fd)
        os.close(saved)


_LIBC = ctypes.CDLL(None)  # the process's C library (fflush of native stdio buffers)


@contextlib.contextmanager
def native_stdout_filtered() -> Iterator[None]:
    """Capture what native code (qpOASES, CasADi) prints on file descriptor 1 during a run.

    qpOASES prints its LGPL licence banner on the first solve of a process; the banner is
    dropped (stdout carries only the analyzer's own output; the notice is in the README
    and in the log's environment record, :data:`QPOASES_NOTICE`), and everything else the
    native code printed is passed on to stderr unchanged, so nothing is hidden.
    """
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        try:
            with redirected_fd(1, tmp.fileno()):
                yield
        finally:
            tmp.seek(0)
            text = tmp.read().decode(errors="replace")
            rest = "\n".join(
                ln for ln in text.splitlines() if ln.strip() and ln.strip() not in _QPOASES_BANNER
            )
            if rest:
                print(rest, file=sys.stderr)


# ------------------------------------------------------------------ progress and signals


class Progress:
    """A one-line progress bar on stderr with steps/s and ETA.

    Shown only on long runs and when stderr is a terminal (a piped run prints nothing).
    """

    def __init__(self, name: str, total: int, enabled: bool) -> None:
        self.name, self.total = name, total
        self.enabled = enabled and sys.stderr.isatty()
        self.start = self.last = time.perf_counter()

    def update(self, k: int) -> None:
        now = time.perf_counter()
        if not self.enabled or now - self.last < 0.5:
            return
        self.last = now
        rate = k / (now - self.start)
        eta = (self.total - k) / rate if rate > 0 else float("inf")
        bar = "#" * int(30 * k / self.total)
        sys.stderr.write(
            f"\r{self.name:<28} [{bar:<30}] {100 * k / self.total:5.1f}% "
            f"{rate:7.0f} steps/s ETA {eta:5.1f} s"
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.last > self.start:
            sys.stderr.write("\r" + " " * 100 + "\r")
            sys.stderr.flush()


class _StopHandler:
    """The SIGINT/SIGTERM handler of a :func:`stop_requests` block: records the signal."""

    def __init__(self) -> None:
        self.caught: list[int] = []

    def __call__(self, signum: int, frame: Any) -> None:
        self.caught.append(signum)


@contextlib.contextmanager
def stop_requests() -> Iterator[list[int]]:
    """SIGINT and SIGTERM append their number to the yielded list instead of stopping.

    The loop checks the list after each step. A block inside another one (``analyzer
    reproduce`` around its runs, a pool worker for its whole life) yields the outer
    block's list, so a signal caught before a run starts (or between two runs) still
    stops it. Outside the main thread (where Python cannot install handlers) the list
    stays empty and signals act as usual.
    """
    if threading.current_thread() is not threading.main_thread():
        yield []
        return
    outer = signal.getsignal(signal.SIGINT)
    if isinstance(outer, _StopHandler):
        yield outer.caught
        return
    handler = _StopHandler()
    previous = {s: signal.signal(s, handler) for s in STOP_SIGNALS}
    try:
        yield handler.caught
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


# ------------------------------------------------------------------ the loop


def case_metadata(case: Any, joint_names: Any = ()) -> dict[str, Any]:
    """The resolved case as logged in the ``analyzer.case`` metadata record (with the
    model's ``joint_names``, in the order of q, for the figures and readers)."""
    meta = dict(case.raw)
    meta["joint_names"] = list(joint_names)
    meta["robot"] = str(case.robot)
    meta["case_file"] = "" if case.file is None else str(case.file)
    meta["transition"] = case.transition
    meta["integrator"] = case.integrator
    meta["on_failure"] = case.on_failure
    meta["schedule"] = [
        {
            "t": e.t,
            "duration": e.duration,
            "stack": [list(lv) for lv in e.stack],
            "profile": e.profile,
        }
        for e in case.schedule
    ]
    return meta


def _fmt(stack: Stack) -> str:
    return " < ".join(
        "(" + ", ".join(level) + ")" if len(level) > 1 else level[0] for level in stack
    )


def _non_finite_task(
    rows: Mapping[str, Any], q: np.ndarray, dq: np.ndarray, A, lo, up, split: Mapping[str, Any]
) -> str:
    """Why the step's inputs are unusable (NaN state, NaN/inf Jacobian, NaN bound), or ''.

    The stacked rows of every task (``A``, ``lo``, ``up``) are checked at once; the tasks
    are looked at one by one only to name a culprit, or when a singular ``split`` gives
    some of them rows of their own.
    """
    if not (np.isfinite(q).all() and np.isfinite(dq).all()):
        return "non-finite state (q or dq)"
    finite = np.isfinite(A).all() and not np.isnan(lo).any() and not np.isnan(up).any()
    if finite and not split:
        return ""
    subs = {sub for n in split for sub in sub_tasks(n)}  # named after the tasks of the case
    for name in [*(n for n in rows if n not in subs), *(n for n in rows if n in subs)]:
        r = rows[name]
        if not np.all(np.isfinite(r.A)) or np.isnan(r.lower).any() or np.isnan(r.upper).any():
            return f"non-finite rows of task {name!r}"
    return ""


def plans_built(controller: Any) -> int:
    """How many plans (QP cascades, step Functions) ``controller`` has built so far (0 for
    controllers that build none): a step that builds one is a first call."""
    return int(getattr(controller, "plans_built", 0))


def logged_tasks(setup: Setup) -> list[tuple[str, int]]:
    """(name, dimension) of every logged task: each task, and after a split task ``n``
    its sub-tasks ``n.ns`` and ``n.s`` (value: the manipulability, dimension 1)."""
    out = []
    for lay in setup.layouts:
        out.append((lay.name, lay.dims.stop - lay.dims.start))
        if lay.name in setup.split:
            out += [(sub, 1) for sub in sub_tasks(lay.name)]
    return out


def membership(old: Stack, new: Stack, name: str) -> tuple[int, bool, bool]:
    """Task ``name``'s level in a step (in ``new`` first, else in ``old``, else -1), and
    whether it is in ``new`` and in ``old``."""
    ln, lo = level_of(new), level_of(old)
    return ln.get(name, lo.get(name, -1)), name in ln, name in lo


class _TaskBook:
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
            rows = [membership(old, new, n) for n in self.names]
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

    def store(
        self, k, state, stacks, rows, splits, activation, u, res, A, lo, up, val, tgt, err
    ) -> None:
        """Step k's task columns. ``stacks``: the step's (old, new) stacks with the split
        tasks expanded; ``rows``: the task rows when the step had them in numpy (else
        None: the compiled step's residuals hold the sub-tasks' too); ``splits``: each
        split task's :class:`~analyzer.simulation.setup.SplitTask` (None: from ``rows``)."""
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
        sw = self.setup.row_specs[name][1]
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
            self._subs[key] = membership(old, new, sub)
        return self._subs[key]


def simulate(setup: Setup, log: Any = None, *, progress: bool = True) -> RunResult:
    """Run the loop of a prepared case into a record, writing the steps to ``log``.

    Args:
        setup: a prepared case (:func:`analyzer.simulation.prepare`).
        log: an entered :class:`analyzer.log.RunLogger`, or None (run in memory).
        progress: show a progress bar on long runs (only on a terminal).

    Returns:
        The result with :attr:`RunResult.run` the recorded run (metrics not computed).

    Raises:
        RunInterrupted: SIGINT or SIGTERM; the record and the log hold every finished
            step, the result of the part that ran is attached.
    """
    from analyzer.log.writer import metadata_value, to_ns
    from analyzer.simulation.step import StepRunner

    case, model, ctrl = setup.case, setup.model, setup.controller
    nq, dt, steps = model.nq, case.dt, case.steps
    q = np.array(case.initial_q, dtype=float)
    dq = np.zeros(nq) if case.initial_dq is None else np.array(case.initial_dq, dtype=float)
    last_cmd = np.zeros(nq)
    failed = 0
    stopped, stop_reason, divergence = False, "", ""
    envelope = Envelope.of(model, case.joint_margin, case.velocity_factor)
    record = RunRecord(steps + 1, nq, logged_tasks(setup), case.level)
    book = _TaskBook(setup, record)
    task_parameters = ParameterCache(setup)
    expanded: dict[Stack, Stack] = {}
    written = 0

    def expand(s: Stack) -> Stack:
        if s not in expanded:
            expanded[s] = expand_stack(s, setup.split)
        return expanded[s]

    def event(t: float, message: str, level: str = "INFO", name: str = "schedule") -> None:
        record.events.append(LoggedEvent(to_ns(t) * 1e-9, level, name, message))
        if log is not None:
            log.event(t, message, level=level, name=name)

    def flush(upto: int) -> None:
        nonlocal written
        if log is not None and upto > written:
            log.write_steps(record, written, upto)
        written = upto

    def guarded(call: Any, *args: Any) -> StepResult:
        """The controller's step, or a failed step carrying the error's text."""
        try:
            return call(*args)
        except (AnalyzerError, ValueError, np.linalg.LinAlgError) as exc:
            return StepResult(np.full(nq, np.nan), found=False, status=str(exc))

    def conclude(k: int, t: float, res: StepResult, ok: bool, step_time: float, built: int) -> bool:
        """Flag and count step k (stored already), log its retries and failure; True when
        the run must stop here (``on_failure = "stop"`` or a signal)."""
        nonlocal failed, stopped, stop_reason, interrupted
        status = str(res.status)
        finite = record.step_finite(k)
        if ok and not finite:  # flag it in the log too, not only here
            ok, status = False, "non-finite task value (logged as null)"
        first = k == 0 or plans_built(runner or ctrl) > built
        retries = int(res.retries)
        record.store_solver(k, step_time, int(res.qp_count), status, ok, first, retries)
        if retries:
            hot = res.extras.get("hot_start_status", "a failed solve")
            outcome = "solved" if ok else "failed again"
            event(t, f"step {k}: {hot}; retried cold: {outcome}", "WARNING", "solver")
        if not ok or not finite:
            failed += 1
            why = status if not ok else "non-finite value in the log (replaced by null)"
            event(t, f"step {k} failed: {why}", level="WARNING", name="solver")
            if case.on_failure == "stop":
                event(t, "run stopped (on_failure = 'stop')", level="ERROR")
                stopped, stop_reason = True, "on_failure = 'stop'"
                return True
        if stop:
            interrupted = RunInterrupted(stop[0], t)
            name = signal.Signals(stop[0]).name
            event(t, f"run stopped by {name} at t = {t:g} s", level="ERROR", name="run")
            stopped, stop_reason = True, f"stopped by {name} at t = {t:g} s"
            return True
        return False

    bar = Progress(case.name, steps, progress and steps >= 2000)
    t_wall = time.perf_counter()
    torque, velocity = case.level == "torque", case.level == "velocity"
    interrupted = None
    k = -1
    with (
        native_stdout_filtered(),
        np.errstate(all="ignore"),  # a diverging state is reported as such, not as warnings
        stop_requests() as stop,
        # HQP default: task model and plan as ONE Function per step (analyzer.simulation.step)
        StepRunner(setup) if StepRunner.applies(setup) else contextlib.nullcontext() as runner,
    ):
        try:
            event(0.0, f"start: stack {_fmt(case.schedule[0].stack)}")
            for note in task_notes(setup.tasks):
                event(0.0, note, name="case")
            pending = list(setup.schedule.events)
            shapes = {
                lay.name: TaskShape(lay.rows.stop - lay.rows.start, lay.equality)
                for lay in setup.layouts
            }
            for sub, task, n_rows, _ in () if runner is None else runner.split_input.subs:
                shapes[sub] = TaskShape(n_rows, shapes[task].equality)  # split sub-tasks
            for k in range(steps + 1):
                t = k * dt
                state = setup.schedule.state(t)
                while pending and pending[0].t <= t + TIME_TOLERANCE:
                    ev = pending.pop(0)
                    event(
                        ev.t,
                        f"{ev.kind}: {_fmt(ev.old)} -> {_fmt(ev.new)} over "
                        f"{ev.duration:g} s ({ev.profile})",
                    )
                p = task_parameters(t)
                out = setup.task_eval(q, dq, p)
                A, lo, up, val, tgt, err, sig = out[:7]
                M, h = (None, None) if velocity else (out[7], out[8])
                if k == 0 and torque:
                    last_cmd = h.copy()  # fallback before any good step: hold u = 0 (tau = h)
                res, rows, splits = None, None, None  # a compiled step needs no rows in Python
                stacks = (expand(state.old), expand(state.new))
                if runner is not None and out[-1][0] == 0.0:  # usable rows: the compiled step
                    activation = state_activations(setup, sig)
                    split = None
                    if setup.split:  # the sub-tasks' rows (numpy QR), an input of the step
                        split, splits = runner.split(A, lo, up)
                        activation.update((sp.s.name, sp.activation) for sp in splits.values())
                    query = PlanQuery(*stacks, state.beta, activation, shapes)
                    built = plans_built(runner)
                    t0 = time.perf_counter_ns()
                    # the rows are evaluated inside its Function
                    res = guarded(runner.solve, query, q, dq, p, split)
                    step_time = (time.perf_counter_ns() - t0) * 1e-9
                if res is None:  # rows in numpy: other controllers, unusable rows
                    rows, activation = task_rows(setup, A, lo, up, sig)
                    inp = StepInput(
                        t=t,
                        q=q.copy(),
                        dq=dq.copy(),
                        tasks=rows,
                        old=stacks[0],
                        new=stacks[1],
                        beta=state.beta,
                        activation=activation,
                        mass_matrix=None if M is None else M.copy(),
                        bias=None if h is None else h.copy(),
                    )
                    bad = _non_finite_task(rows, q, dq, A, lo, up, setup.split)
                    built = plans_built(runner or ctrl)
                    t0 = time.perf_counter_ns()
                    if bad:  # never hand NaN to a solver: the step fails, the fallback applies
                        res = StepResult(command=np.full(nq, np.nan), found=False, status=bad)
                    elif runner is None:
                        res = guarded(ctrl.step, inp)
                    else:
                        res = guarded(runner, inp, p)
                    step_time = (time.perf_counter_ns() - t0) * 1e-9
                u = np.asarray(res.command, dtype=float)
                ok = bool(res.found) and u.shape == (nq,) and bool(np.isfinite(u).all())
                if ok:
                    cmd = M @ u + h if torque else u
                    last_cmd = cmd
                else:
                    u, cmd = fallback_command(case.on_failure, case.level, dq, last_cmd, M, h)
                record.store_step(k, t, to_ns(t), q, dq, cmd, state.new)
                book.store(
                    k, state, stacks, rows, splits, activation, u, res, A, lo, up, val, tgt, err
                )
                if conclude(k, t, res, ok, step_time, built) or k == steps:
                    break
                q, dq = integrate(setup, q, dq, u, cmd, dt, None if velocity else (M, h))
                divergence = envelope.violation(q, dq)
                if divergence:
                    why = f"run diverged after the step at t = {t:g} s: {divergence}"
                    event(t, why, "ERROR", "run")
                    stopped, stop_reason = True, DIVERGED
                    break
                if k + 1 - written >= LOG_BATCH:
                    flush(k + 1)
                bar.update(k)
        finally:
            flush(record.k)
            bar.close()
    meta = {
        k_: decode_metadata_value(metadata_value(v))
        for k_, v in case_metadata(case, model.joint_names).items()
    }
    # the log's record when there is a log (computed once per run: git, versions)
    environment = run_environment(case) if log is None else dict(log.environment or {})
    result = RunResult(
        case.name,
        None if log is None else log.path.parent,
        None if log is None else log.path,
        record.k,
        failed,
        time.perf_counter() - t_wall,
        0.0 if log is None else float(log.log_time_s),
        stopped,
        record.run_data(
            log.path if log is not None else Path(case.name) / "run.mcap",
            meta,
            environment,
            attachments=() if log is None else (Path(case.robot).name,),
            complete=interrupted is None and not divergence,
        ),
        stop_reason=stop_reason,
        divergence=divergence,
    )
    if interrupted is not None:
        interrupted.result = result
        raise interrupted
    return result


_ENVIRONMENT: dict[str, str] = {}


def run_environment(case: Any) -> dict[str, str]:
    """The ``analyzer.environment`` record of a run: versions and machine (computed once
    per process) and the provenance of the case's run (:func:`analyzer.provenance.
    provenance`: analyzer version, git commit, solver and its options, compiler flags)."""
    from analyzer.provenance import provenance

    if not _ENVIRONMENT:
        from analyzer.log.writer import environment_info

        _ENVIRONMENT.update({str(k): str(v) for k, v in environment_info().items()})
        _ENVIRONMENT["qpoases"] = QPOASES_NOTICE
    options = dict(case.controller_options)
    return {**_ENVIRONMENT, **provenance(options.get("solver"), options.get("solver_options"))}
