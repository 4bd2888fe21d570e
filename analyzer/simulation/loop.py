"""The closed loop: schedule -> task rows -> controller step -> record -> integrator.

Per step k (t_k = k dt), with q_k, dq_k the state:

1. targets -> parameter vector p_k (:class:`~analyzer.simulation.setup.ParameterCache`:
   evaluated again only where a target moves); one call of the compiled task Function
   gives every task's rows (A, lower, upper), values and activation signals, M, h at the
   acceleration/torque levels, and the count of unusable numbers (NaN/inf);
2. the controller is called once, ``controller.step(inp)`` (timed alone with
   ``perf_counter_ns``; a call that builds a plan is a first call). A controller bound to
   the task model (the HQP controller in its default mode ``"step"``, ``needs_rows``
   false) gets the task parameters p and the rows' shapes, no rows built in Python but
   the sub-tasks' of a singular split (numpy QR): its compiled step
   (:mod:`analyzer.controllers.hqp.compiled_step`) evaluates the task model again inside
   ONE Function per plan with every task's residuals (the loop's own evaluation gives
   the values for the log, the signals, M, h and the unusable count; issue 24 will
   compile the whole loop). Other controllers and modes get the rows of step 1 as
   :class:`~analyzer.controllers.base.TaskRows`. A step whose rows hold unusable numbers
   fails without a call;
3. a failed or non-finite step is flagged, counted and replaced by the documented
   fallback (:mod:`analyzer.simulation.fallback`: ``on_failure = "brake"``, the default,
   a command that stops the joints; ``"hold"``: the last good command is held; ``"stop"``:
   the run ends after recording the step);
4. the step is stored in the columnar :class:`~analyzer.simulation.record.RunRecord` (residuals
   of every task for the priority-violation metric computed for all rows at once), and
   the state integrated (:mod:`analyzer.simulation.integrators`). A good step of the
   compiled HQP step on a fixed base without contacts brings its own next state and, at
   the torque level, its τ = M u + h, both computed inside its Function (the plant,
   :class:`~analyzer.simulation.integrators.FixedBasePlant`, fused by ``bind``); every
   other step (other controllers, contacts, a floating base, ``rk4`` at the torque
   level, a fallback command) is integrated in numpy;
5. the new state is checked against the run's envelope (:mod:`analyzer.simulation.envelope`):
   a non-finite state, a joint far outside its URDF range or far too fast ends the run as
   *diverged* (ERROR event with the reason, ``stop_reason = "diverged"``, the log and the
   record hold every step before it, ``complete`` is false).

Every :data:`LOG_BATCH` steps the recorded steps are written to the MCAP
(:meth:`analyzer.log.RunLogger.write_steps`); the metrics and figures are computed from
the record, the file is never read back.

The loop is a sequence of stages, each a method of :class:`ClosedLoop`: the task rows
(:meth:`~ClosedLoop.evaluate`), the controller call (:meth:`~ClosedLoop.solve`), the
fallback (:meth:`~ClosedLoop.command`), the record (:meth:`~ClosedLoop.record`, flags
and events in :meth:`~ClosedLoop.conclude`), the integrator and the envelope
(:meth:`~ClosedLoop.advance`).

Contacts (a torque-level case with ``contact`` tasks, fixed or floating base): the
controller gets the rows and ``StepInput.contacts`` (:func:`analyzer.tasks.model.
contact_rows`; the HQP binds no compiled step then), its ``StepResult.torque`` is the
logged command (the actuated joints' τ) while u, its v̇, drives the plant
(:mod:`analyzer.simulation.integrators`), and each step's forces, activity and dynamics
residual, the contact frames' positions and the CoM go to the record
(:mod:`analyzer.simulation.contact_columns`).

Size: the stages are the methods of one class, each short; the contact parts sit in the
stages they belong to (rows in, τ out, the record), so the module is over 450 lines.

Stops: SIGINT and SIGTERM end the loop after the current step; the run is recorded up to
there, an ERROR event names the signal and the time, the log is finished (indexed), and
:class:`RunInterrupted` is raised for the caller (the CLI exits with 128 + the signal).
"""

from __future__ import annotations

import signal
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from analyzer.controllers import StepInput, StepResult
from analyzer.controllers.base import TaskRows, TaskShape
from analyzer.errors import AnalyzerError, RunInterrupted
from analyzer.log.reader import LoggedEvent, decode_metadata_value
from analyzer.schedule import TIME_TOLERANCE, StackState
from analyzer.simulation.contact_columns import ContactColumns
from analyzer.simulation.envelope import DIVERGED, Envelope
from analyzer.simulation.fallback import contact_fallback, fallback_command
from analyzer.simulation.integrators import integrate
from analyzer.simulation.metadata import case_metadata, run_environment
from analyzer.simulation.native_output import native_stdout_filtered
from analyzer.simulation.progress import Progress
from analyzer.simulation.record import RunRecord
from analyzer.simulation.result import RunResult
from analyzer.simulation.setup import ParameterCache, Setup
from analyzer.simulation.signals import stop_requests
from analyzer.simulation.task_columns import StepTasks, TaskColumns, logged_tasks
from analyzer.stack import Stack, stack_text
from analyzer.tasks import task_notes
from analyzer.tasks.model import (
    TaskOutputs,
    contact_rows,
    singular_splits,
    state_activations,
    task_rows,
)
from analyzer.tasks.singular_split import expand_stack, sub_tasks

LOG_BATCH = 512
"""Steps recorded between two writes of the MCAP (a killed run loses at most these)."""


class Solved(NamedTuple):
    """The controller call of one step (:meth:`ClosedLoop.solve`).

    Attributes:
        result: the controller's result (a failed one for unusable inputs or an error).
        rows: the task rows when they were built in numpy, else None.
        splits: the split tasks' :class:`~analyzer.tasks.singular_split.SplitTask` when
            the controller got no rows on a case with singular splits, else None.
        activation: the state-driven activations the controller got, by task.
        time_s: the call's wall time in s (``perf_counter_ns``), the controller alone.
        plans_before: plans built before the call (a call that builds one is a first call).
        contacts: the step's ContactRows by contact task (a case with contacts), else None.
    """

    result: StepResult
    rows: Mapping[str, Any] | None
    splits: Mapping[str, Any] | None
    activation: dict[str, float]
    time_s: float
    plans_before: int
    contacts: Mapping[str, Any] | None = None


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


def needs_rows(controller: Any) -> bool:
    """Whether ``controller`` needs the rows in numpy (``needs_rows``, default True):
    False for one that evaluates them itself from the task parameters."""
    return bool(getattr(controller, "needs_rows", True))


class ClosedLoop:
    """The closed loop of one prepared case, as its stages (module docstring).

    Args:
        setup: a prepared case (:func:`analyzer.simulation.prepare`).
        log: an entered :class:`analyzer.log.RunLogger`, or None (run in memory).
        stop: the stop requests list (:func:`~analyzer.simulation.signals.stop_requests`).
    """

    def __init__(self, setup: Setup, log: Any, stop: list[int]) -> None:
        case, model = setup.case, setup.model
        self.setup, self.case, self.log, self.stop = setup, case, log, stop
        self.controller = setup.controller
        self.needs_rows = needs_rows(self.controller)
        self.nq = model.nv  # the controller's u: one number per velocity coordinate
        self.torque, self.velocity = case.level == "torque", case.level == "velocity"
        # the logged command: nv numbers, the actuated joints' τ at the torque level
        self.nu = len(model.joint_names) if self.torque and model.floating else model.nv
        self.contacts = tuple(getattr(setup, "contacts", ()))
        self.com = getattr(setup, "com", None)  # the compiled CoM of a case with contacts
        self.envelope = Envelope.of(model, case.joint_margin, case.velocity_factor)
        dims = {lay.name: lay.rows.stop - lay.rows.start for lay in setup.layouts}
        self.record = RunRecord(
            case.steps + 1,
            model.nq,
            logged_tasks(setup),
            case.level,
            nv=model.nv,
            nu=self.nu,
            contacts=[(name, dims[name]) for name in self.contacts],
        )
        self.columns = TaskColumns(setup, self.record)
        self.contact_columns = ContactColumns(self.record)
        self.task_parameters = ParameterCache(setup)
        self.pending = list(setup.schedule.events)
        self.shapes = self._shapes()
        self._expanded: dict[Stack, Stack] = {}
        self.last_command = np.zeros(self.nu)
        self.last_u = np.zeros(model.nv)  # the last good v̇ (hold, with contacts)
        self.failed = 0
        self.written = 0
        # steps between two writes of the log (fewer when it is served live)
        self.batch = LOG_BATCH if log is None else log.batch_steps(case.dt, LOG_BATCH)
        self.stop_reason, self.divergence = "", ""
        self.interrupted: RunInterrupted | None = None

    def _shapes(self) -> dict[str, TaskShape]:
        """Row counts and kinds of every task (the plans' shapes, for a controller that
        gets no rows; the split sub-tasks' come with their rows)."""
        return {
            lay.name: TaskShape(lay.rows.stop - lay.rows.start, lay.equality)
            for lay in self.setup.layouts
        }

    # ------------------------------------------------------------------ bookkeeping

    def event(self, t: float, message: str, level: str = "INFO", name: str = "schedule") -> None:
        """An event in the record and in the log."""
        from analyzer.log.writer import to_ns

        self.record.events.append(LoggedEvent(to_ns(t) * 1e-9, level, name, message))
        if self.log is not None:
            self.log.event(t, message, level=level, name=name)

    def flush(self, upto: int) -> None:
        """Write the recorded steps up to ``upto`` (excluded) to the log."""
        if self.log is not None and upto > self.written:
            self.log.write_steps(self.record, self.written, upto)
        self.written = upto

    def expand(self, stack: Stack) -> Stack:
        """``stack`` with its split tasks replaced by their sub-tasks (cached)."""
        if stack not in self._expanded:
            self._expanded[stack] = expand_stack(stack, self.setup.split)
        return self._expanded[stack]

    def announce(self, t: float) -> None:
        """Events for the schedule's stack changes that start at or before t."""
        while self.pending and self.pending[0].t <= t + TIME_TOLERANCE:
            ev = self.pending.pop(0)
            self.event(
                ev.t,
                f"{ev.kind}: {stack_text(ev.old)} -> {stack_text(ev.new)} over "
                f"{ev.duration:g} s ({ev.profile})",
            )

    # ------------------------------------------------------------------ stages

    def evaluate(self, t: float, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, TaskOutputs]:
        """Stage 1: the task parameters at t and the task Function at (q, dq)."""
        p = self.task_parameters(t)
        return p, self.setup.evaluate_tasks(q, dq, p)

    def solve(self, t, q, dq, p, out: TaskOutputs, state: StackState, stacks) -> Solved:
        """Stage 2: the controller's ONE call of the step, ``controller.step(inp)``.

        A controller that does not need rows (``needs_rows`` false) gets, when the rows are
        usable, the task parameters p and the rows' shapes (and the split sub-tasks' rows,
        numpy QR), the others the rows in numpy; inputs a solver must not get (NaN/inf)
        fail the step without a call.
        """
        task_model = self.setup.task_model
        rows = splits = None
        if not self.needs_rows and out.usable:
            activation = state_activations(task_model, out.signal)
            tasks: dict[str, TaskRows | TaskShape] = dict(self.shapes)
            if task_model.split:  # the sub-tasks' rows (numpy QR), an input of the step
                splits = singular_splits(task_model, out.A, out.lower, out.upper)
                for sp in splits.values():
                    tasks[sp.ns.name], tasks[sp.s.name] = sp.ns, sp.s
                activation.update((sp.s.name, sp.activation) for sp in splits.values())
            parameters = p
        else:
            rows, activation = task_rows(task_model, out.A, out.lower, out.upper, out.signal)
            tasks, parameters = rows, None
            bad = _non_finite_task(rows, q, dq, out.A, out.lower, out.upper, task_model.split)
            if bad:  # never hand NaN to a solver: the step fails, the fallback applies
                failed = StepResult(command=np.full(self.nq, np.nan), found=False, status=bad)
                return Solved(failed, rows, None, activation, 0.0, plans_built(self.controller))
        contacts = contact_rows(task_model, out.A, out.lower) if self.contacts else {}
        inp = StepInput(
            t=t,
            q=q.copy(),
            dq=dq.copy(),
            tasks=tasks,
            old=stacks[0],
            new=stacks[1],
            beta=state.beta,
            activation=activation,
            mass_matrix=None if out.M is None else out.M.copy(),
            bias=None if out.h is None else out.h.copy(),
            parameters=parameters,
            contacts=contacts,
        )
        before = plans_built(self.controller)
        t0 = time.perf_counter_ns()
        try:
            result = self.controller.step(inp)
        except (AnalyzerError, ValueError, np.linalg.LinAlgError) as exc:
            result = StepResult(np.full(self.nq, np.nan), found=False, status=str(exc))
        elapsed = (time.perf_counter_ns() - t0) * 1e-9
        return Solved(result, rows, splits, activation, elapsed, before, contacts or None)

    def command(self, res: StepResult, out: TaskOutputs, dq: np.ndarray):
        """Stage 3: (u, command, ok): the controller's, or the fallback's of a failed step
        (:mod:`analyzer.simulation.fallback`).

        A result with a ``torque`` (contacts, a floating base, the compiled HQP step)
        logs that τ (the actuated joints) while u stays its v̇ (nv); else the torque level
        logs M u + h (numpy)."""
        u = np.asarray(res.command, dtype=float)
        ok = bool(res.found) and u.shape == (self.nq,) and bool(np.isfinite(u).all())
        tau = None if res.torque is None else np.asarray(res.torque, dtype=float)
        if tau is not None:
            ok = ok and tau.shape == (self.nu,) and bool(np.isfinite(tau).all())
        if ok:
            cmd = tau if tau is not None else (out.M @ u + out.h if self.torque else u)
            self.last_command, self.last_u = cmd, u
            return u, cmd, True
        if self.contacts and self.torque:
            u, cmd = contact_fallback(
                self.case.on_failure, dq, self.last_u, self.last_command, out.M, out.h, self.nu
            )
            return u, cmd, False
        u, cmd = fallback_command(
            self.case.on_failure, self.case.level, dq, self.last_command, out.M, out.h
        )
        return u, cmd, False

    def record_step(
        self, k, t, q, dq, state, stacks, out, solved: Solved, u, cmd, ok: bool = True
    ) -> None:
        """Stage 4: step k's state, command, task and contact columns in the record."""
        from analyzer.log.writer import to_ns

        self.record.store_step(k, t, to_ns(t), q, dq, cmd, state.new)
        step = StepTasks(
            state, stacks, out, solved.rows, solved.splits, solved.activation, u, solved.result
        )
        self.columns.store(k, step)
        if self.contacts:
            forces = solved.result.forces if ok else None
            rows = solved.contacts or {}
            com = None if self.com is None else self.com(q)[0]
            activation = solved.result.contact_activation
            self.contact_columns.store(
                k, rows, forces, stacks, out.M, out.h, u, cmd, com, activation
            )

    def conclude(self, k: int, t: float, solved: Solved, ok: bool) -> bool:
        """Flag and count step k (stored already), log its retries and failure; True when
        the run must stop here (``on_failure = "stop"`` or a signal)."""
        res, record = solved.result, self.record
        status = str(res.status)
        finite = record.step_finite(k)
        if ok and not finite:  # flag it in the log too, not only here
            ok, status = False, "non-finite task value (logged as null)"
        first = k == 0 or plans_built(self.controller) > solved.plans_before
        retries = int(res.retries)
        record.store_solver(k, solved.time_s, int(res.qp_count), status, ok, first, retries)
        if retries:
            hot = res.extras.get("hot_start_status", "a failed solve")
            outcome = "solved" if ok else "failed again"
            self.event(t, f"step {k}: {hot}; retried cold: {outcome}", "WARNING", "solver")
        if not ok or not finite:
            self.failed += 1
            why = status if not ok else "non-finite value in the log (replaced by null)"
            self.event(t, f"step {k} failed: {why}", level="WARNING", name="solver")
            if self.case.on_failure == "stop":
                self.event(t, "run stopped (on_failure = 'stop')", level="ERROR")
                self.stop_reason = "on_failure = 'stop'"
                return True
        if self.stop:
            self.interrupted = RunInterrupted(self.stop[0], t)
            name = signal.Signals(self.stop[0]).name
            self.event(t, f"run stopped by {name} at t = {t:g} s", level="ERROR", name="run")
            self.stop_reason = f"stopped by {name} at t = {t:g} s"
            return True
        return False

    def advance(self, t, q, dq, u, cmd, out: TaskOutputs, after=None):
        """Stage 5: the state after one control period, or None when it left the envelope
        (the run diverged: an ERROR event says how).

        ``after``: the step's own (q⁺, dq⁺) (``StepResult.next_state`` of a good step:
        the compiled HQP step integrates inside its Function), else the numpy integrator
        (:mod:`analyzer.simulation.integrators`) on u and the command."""
        if after is not None:
            q, dq = after
        else:
            dynamics = None if self.velocity else (out.M, out.h)
            q, dq = integrate(self.setup, q, dq, u, cmd, self.case.dt, dynamics)
        self.divergence = self.envelope.violation(q, dq)
        if self.divergence:
            why = f"run diverged after the step at t = {t:g} s: {self.divergence}"
            self.event(t, why, "ERROR", "run")
            self.stop_reason = DIVERGED
            return None
        return q, dq

    # ------------------------------------------------------------------ the loop

    def run(self, progress: bool) -> None:
        """Every step until the end, a stop or a divergence; the log is flushed at the end."""
        case = self.case
        q, dq = self.setup.initial()
        bar = Progress(case.name, case.steps, progress and case.steps >= 2000)
        try:
            self.event(0.0, f"start: stack {stack_text(case.schedule[0].stack)}")
            for note in task_notes(self.setup.tasks):
                self.event(0.0, note, name="case")
            for k in range(case.steps + 1):
                t = k * case.dt
                state = self.setup.schedule.state(t)
                self.announce(t)
                p, out = self.evaluate(t, q, dq)
                if k == 0 and self.torque:  # before any good step: u = 0 (τ = h)
                    self.last_command = out.h[len(out.h) - self.nu :].copy()
                stacks = (self.expand(state.old), self.expand(state.new))
                solved = self.solve(t, q, dq, p, out, state, stacks)
                u, cmd, ok = self.command(solved.result, out, dq)
                self.record_step(k, t, q, dq, state, stacks, out, solved, u, cmd, ok)
                if self.conclude(k, t, solved, ok) or k == case.steps:
                    break
                after = solved.result.next_state if ok else None  # a fallback: numpy
                advanced = self.advance(t, q, dq, u, cmd, out, after)
                if advanced is None:
                    break
                q, dq = advanced
                if k + 1 - self.written >= self.batch:
                    self.flush(k + 1)
                bar.update(k)
        finally:
            self.flush(self.record.k)
            bar.close()

    def result(self, wall_time_s: float) -> RunResult:
        """The run's result (its record as :class:`analyzer.log.RunData`)."""
        from analyzer.log.writer import metadata_value

        case, log = self.case, self.log
        meta = {
            key: decode_metadata_value(metadata_value(v))
            for key, v in case_metadata(case, self.setup.model.joint_names).items()
        }
        # the log's record when there is a log (computed once per run: git, versions)
        environment = run_environment(case) if log is None else dict(log.environment or {})
        run = self.record.run_data(
            log.path if log is not None else Path(case.name) / "run.mcap",
            meta,
            environment,
            attachments=() if log is None else (Path(case.robot).name,),
            complete=self.interrupted is None and not self.divergence,
        )
        return RunResult(
            case.name,
            None if log is None else log.path.parent,
            None if log is None else log.path,
            self.record.k,
            self.failed,
            wall_time_s,
            0.0 if log is None else float(log.log_time_s),
            bool(self.stop_reason),
            run,
            stop_reason=self.stop_reason,
            divergence=self.divergence,
        )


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
    setup.bind()  # a fresh compiled step per run: no plan or hot start carried over
    t_wall = time.perf_counter()
    with (
        native_stdout_filtered(),
        np.errstate(all="ignore"),  # a diverging state is reported as such, not as warnings
        stop_requests() as stop,
    ):
        loop = ClosedLoop(setup, log, stop)
        loop.run(progress)
    result = loop.result(time.perf_counter() - t_wall)
    if loop.interrupted is not None:
        loop.interrupted.result = result
        raise loop.interrupted
    return result
