"""Hierarchical-QP controller with the continuous task transitions of Kim 2019.

Size: the controller's options (validated, each with its error), its plan lookup and its
three paths (fused, compiled step, reference) behind one ``step``; the mathematics is in
:mod:`.cascade` and :mod:`.transitions`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any, ClassVar

import numpy as np

from analyzer.controllers.base import PlanQuery, StepInput, StepResult
from analyzer.controllers.hqp.cascade import CompiledPlan, PlanResult, Settings
from analyzer.controllers.hqp.contact_transitions import (
    ABRUPT,
    CONTACT_TRANSITIONS,
    FORCE_RAMP,
    NO_CONTACT_EVENT,
    ContactEvent,
    blended_rows,
    contact_event,
    normal_force,
    ramped_rows,
    tasks_also_change,
    with_rows,
)
from analyzer.controllers.hqp.contacts import (
    CONTACT_LEVEL,
    FLOATING_BASE,
    contact_input,
    contact_problem,
    lifted,
)
from analyzer.controllers.hqp.failures import qp_failure, unsupported_result
from analyzer.controllers.hqp.plan import Plan
from analyzer.controllers.hqp.solvers import SOLVERS, solver_spec
from analyzer.controllers.hqp.transitions import (
    BETA,
    PAPER,
    UnsupportedTransitionError,
    activation_weight,
    build_plan,
    check_swap,
    event_construction,
)
from analyzer.stack import Stack, restrict, stack_tasks

MODES = frozenset({"step", "fused", "reference"})
OPTIONS = frozenset(
    {
        "solver",
        "regularization",
        "proximal",
        "solver_options",
        "mode",
        "fused",
        "task_weights",
        "equality_slacks",
        "swap",
    }
)
EQUALITY_SLACKS = frozenset({"keep", "eliminate"})


def _unit(x: float) -> float:
    """``x`` clipped to [0, 1] (NaN stays NaN); np.clip costs ≈ 5 µs on a scalar."""
    x = float(x)
    return 0.0 if x < 0.0 else 1.0 if x > 1.0 else x


def fold_state_event(inp: StepInput | PlanQuery) -> StepInput | PlanQuery:
    """A schedule event that only inserts or only removes tasks with a state-driven
    activation, as the stack that holds them, each with activation ``h · w``.

    ``w`` is the task's schedule weight (β for an insertion, 1 − β for a removal,
    :func:`analyzer.stack.schedule_weight`) and ``h`` its state-driven activation. Why: the
    construction of an event (:mod:`.transitions`) blends the moving task's *full* bounds,
    while before (removal) or after (insertion) the event the plan blends it by its
    activation h (Kim eq. (11) with β = h). For h < 1 the two disagree at the event's
    start (removal) or end (insertion): measured, a joint-limit task at h ≈ 1e-4 removed
    over 0.2 s made the velocity command jump from 1.56 rad/s to 0. Folding the event into
    the activation is exact at both ends (at β = 0 the weight is h, at β = 1 it is 0 or
    h, and a task at weight 0 is dropped from the plan without a jump, :mod:`.transitions`)
    and continuous in between (the product of two continuous weights). Any other event
    (a reorder, a mixed insertion and removal, tasks without a state activation) is
    returned unchanged.
    """
    if not 0.0 <= inp.beta < 1.0 or inp.old == inp.new:
        return inp
    old, new = set(stack_tasks(inp.old)), set(stack_tasks(inp.new))
    moving = old ^ new
    if not moving <= set(inp.activation) or not (old <= new or new <= old):
        return inp
    holding, other = (inp.old, inp.new) if new <= old else (inp.new, inp.old)
    if restrict(holding, old & new) != other:
        return inp  # the kept tasks move too
    weight = (1.0 - inp.beta) if new <= old else inp.beta
    activation = {**inp.activation, **{t: inp.activation[t] * weight for t in moving}}
    return replace(inp, old=holding, new=holding, beta=1.0, activation=activation)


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
        mode: ``"step"`` (default), ``"fused"`` or ``"reference"``; same mathematics.
            ``fused``: one MX Function per plan of the step's numbers, called through its
            buffer, every QP's status read each step. ``step``: once bound to the case's
            task model (:meth:`bind`, by :func:`analyzer.simulation.prepare`), a step input
            that carries the task parameters is solved by the task model and the plan as
            ONE Function per plan (:class:`~.compiled_step.CompiledStep`, statuses read
            only when a QP fails); an input with rows (or an unbound controller) runs as
            ``fused``. ``reference``: each level QP called from Python, the readable path
            the others are tested against.
        fused: bool alias of ``mode`` (``fused = false`` is ``mode = "reference"``).
        task_weights: {task: weight > 0}, weight of a task's slack inside its level.
        equality_slacks: ``"keep"`` (slack variables for every row) or ``"eliminate"``
            (equality rows as a least-squares objective, fewer variables and rows); default
            per solver, ``"eliminate"`` for DAQP only (measured, see :mod:`.solvers`).
        swap: construction of the final cascade of an event that reorders kept tasks
            (swaps, cyclic reorders, compound events): ``"paper"`` (default, Kim eq. (17):
            C keeps the old level order, the moved tasks' bounds blend towards the other
            order's β-scaled reference) or ``"new_order"`` (the same blended bounds solved
            in the new level order). Insertions, removals and replacements are the same in
            both. See :mod:`.transitions`.

    Each step reports ``qp_count`` (conic solves), the cumulative command after each level
    of ``new`` in ``level_commands`` (the solution of the QP that finishes that level), and
    in ``extras`` the per-QP statuses, iteration counts and slack norms. A failed QP gives
    ``found=False`` with status ``"<plugin>: <return_status> at level k (cascade name)"``,
    after one cold retry for the solvers that keep a hot start (qpOASES, :meth:`retry_cold`;
    ``retries`` 1 and ``extras["hot_start_status"]`` the first attempt's status).
    """

    levels: ClassVar[frozenset[str]] = frozenset({"velocity", "acceleration", "torque"})
    transitions: ClassVar[frozenset[str]] = frozenset(CONTACT_TRANSITIONS)
    """``abrupt``, ``hqp`` (Kim 2019) and ``force_ramp`` (tasks abrupt, a removed
    contact's normal force ramped to f_min first: TSID's baseline, :mod:`.contact_transitions`)."""

    def __init__(
        self, *, nq: int, level: str, transition: str, floating: bool = False, **options: Any
    ) -> None:
        """Validate the options; nothing is built before the first step of a stack shape.

        ``nq`` is the size of the command u (nv, the velocity coordinates, for a floating
        base); ``floating`` (not a case option: the model's) makes the first 6 of them the
        unactuated base (torque level only, :mod:`.contacts`). Why from the construction,
        not the step input: like nq it is a property of the robot, fixed for the run, and
        it decides the structure of every plan (the contact level is always there), which
        the controller caches.
        """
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
        if floating and level != "torque":
            raise ValueError(f"floating: a floating base needs the torque level, got {level!r}")
        self.nq = int(nq)
        self.unactuated = FLOATING_BASE if floating else 0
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
        slacks = options.get("equality_slacks")
        if slacks is not None and slacks not in EQUALITY_SLACKS:
            raise ValueError(
                f"option 'equality_slacks': expected one of {sorted(EQUALITY_SLACKS)}, "
                f"got {slacks!r}"
            )
        self.eliminate_equality_slacks = (
            spec.eliminate_equality_slacks if slacks is None else slacks == "eliminate"
        )
        self.swap = check_swap(options.get("swap", PAPER))
        self._options = dict(options)
        self._compiled_step: Any = None  # the run's step, once bound (mode "step")
        self._plans: dict[tuple, CompiledPlan | UnsupportedTransitionError] = {}
        self._fast: dict[tuple, tuple[Any, tuple[tuple[str, int, bool], ...]]] = {}
        self._level_nodes: dict[tuple, tuple[int | None, ...]] = {}  # (plan, new stack)
        self._built = 0  # plans built, cold retries included
        self._contact_tasks: frozenset[str] = frozenset()  # the bound task model's contacts
        self._last_forces: dict[str, np.ndarray] = {}  # the last solved step's forces
        self._ramp_start: dict[tuple, float] = {}  # force_ramp: n·f at each removal's start

    @staticmethod
    def _mode(mode: Any, fused: Any) -> str:
        if fused is not None and not isinstance(fused, bool):
            raise ValueError(f"option 'fused': expected true or false, got {fused!r}")
        alias = None if fused is None else ("fused" if fused else "reference")
        if mode is not None and mode not in MODES:
            raise ValueError(f"option 'mode': expected one of {sorted(MODES)}, got {mode!r}")
        if mode is not None and alias is not None and mode != alias:
            raise ValueError(f"options 'mode' = {mode!r} and 'fused' = {fused!r} disagree")
        return mode or alias or "step"

    supports_contacts: ClassVar[bool] = True
    """Contact tasks (:mod:`analyzer.tasks.contact`) are handled (:mod:`.contacts`)."""

    @classmethod
    def unsupported_event(
        cls,
        old: Stack,
        new: Stack,
        transition: str,
        swap: str = PAPER,
        contacts: frozenset[str] = frozenset(),
    ) -> str | None:
        """Why ``old -> new`` has no exact continuous construction (None if it has one).

        Both values of ``swap`` support the same events (every pair of stacks over up to
        four tasks: tested for ``"paper"``, checked once for ``"new_order"``), so a check
        without the option also holds for ``"new_order"`` there. ``contacts`` names the
        case's contact tasks: contact insertions and removals have their own construction
        (:mod:`.contact_transitions`; the schedule runs an entry's contact change and its
        task change as two events, :mod:`analyzer.schedule`); the task changes are checked
        on the stacks the cascade solves, the contacts lifted into the contact level.
        """
        if transition != "hqp" or old == new:
            return None
        if contacts:
            held = tuple(t for s in (old, new) for level in s for t in level if t in contacts)
            if held:
                old, new = lifted(old, held), lifted(new, held)
                if old == new:
                    return None
        try:
            event_construction(old, new, swap)
        except UnsupportedTransitionError as exc:
            return f"hqp transition {old} -> {new}: {exc}"
        return None

    # ------------------------------------------------------------------ step

    def _structure(
        self, inp: StepInput | PlanQuery
    ) -> tuple[Stack, Stack, bool, frozenset, frozenset]:
        """Stacks of present tasks, whether an event is built, partial and full state tasks."""
        present = {
            t for t in stack_tasks(inp.old) + stack_tasks(inp.new) if self._activation(inp, t) > 0
        }
        old, new = restrict(inp.old, present), restrict(inp.new, present)
        in_transition = self.transition == "hqp" and inp.beta < 1.0 and old != new
        if self.transition != "hqp":  # abrupt, force_ramp: the tasks change at once
            return new, new, False, frozenset(), frozenset()
        both = set(stack_tasks(new)) & (set(stack_tasks(old)) if in_transition else present)
        state = {t for t in inp.activation if t in both}
        partial = frozenset(t for t in state if self._activation(inp, t) < 1.0)
        return old, new, in_transition, partial, frozenset(state - partial)

    @staticmethod
    def _activation(inp: StepInput | PlanQuery, task: str) -> float:
        """Task ``task``'s state-driven activation h, clipped to [0, 1] (1 when it has none)."""
        return _unit(inp.activation_of(task))

    def _compiled(self, inp: StepInput | PlanQuery) -> CompiledPlan | UnsupportedTransitionError:
        """The plan of ``inp``, looked up first by what :meth:`_structure` depends on.

        The stacks, whether β < 1 and each activation's class (absent, partial, full)
        determine the structure; the task shapes are checked against the plan found, so a
        step with other row counts or kinds takes the full lookup.
        """
        classes = tuple(
            (t, 0 if not h > 0.0 else 1 if h < 1.0 else 2)
            for t, h in ((t, _unit(v)) for t, v in inp.activation.items())
        )
        fast = (inp.old, inp.new, inp.beta < 1.0, classes, self._columns(inp))
        hit = self._fast.get(fast)
        if hit is not None:
            compiled, shape = hit
            rows = inp.tasks
            if all(t in rows and rows[t].dim == d and rows[t].equality == e for t, d, e in shape):
                return compiled
        compiled, shape = self._lookup(inp)
        self._fast[fast] = (compiled, shape)
        return compiled

    def _lookup(
        self, inp: StepInput | PlanQuery
    ) -> tuple[CompiledPlan | UnsupportedTransitionError, tuple[tuple[str, int, bool], ...]]:
        old, new, in_transition, partial, state_full = self._structure(inp)
        tasks = set(stack_tasks(old)) | set(stack_tasks(new))
        missing = sorted(tasks - set(inp.tasks))
        if missing:
            raise ValueError(f"step input: task {missing[0]!r} of the stack has no rows")
        shape = tuple(sorted((t, inp.tasks[t].dim, bool(inp.tasks[t].equality)) for t in tasks))
        columns = self._columns(inp)
        key = (old, new, in_transition, partial, state_full, shape, columns)
        if key not in self._plans:
            self._built += 1
            try:
                plan = build_plan(
                    old,
                    new,
                    in_transition=in_transition,
                    partial=partial,
                    state_full=state_full,
                    swap=self.swap,
                )
            except UnsupportedTransitionError as exc:
                self._plans[key] = exc
            else:
                self._plans[key] = CompiledPlan(
                    plan,
                    {t: dim for t, dim, _ in shape},
                    self._settings(columns),
                    solver=self.solver,
                    solver_options=self.solver_options,
                    mode="reference" if self.mode == "reference" else "fused",
                    equality={t: equality for t, _, equality in shape},
                )
        return self._plans[key], shape

    def _columns(self, inp: StepInput | PlanQuery) -> int:
        """Size of the cascade's variable: nq, or nv + nf with the contact level."""
        top = inp.tasks.get(CONTACT_LEVEL)
        return self.nq if top is None else int(top.A.shape[1])

    def _settings(self, columns: int) -> Settings:
        return Settings(
            columns,
            self.level == "torque",
            self.regularization,
            self.proximal,
            self.task_weights,
            self.eliminate_equality_slacks,
        )

    def _metric(self, inp: StepInput) -> tuple[np.ndarray | None, np.ndarray | None]:
        if self.level != "torque":
            return None, None
        if inp.mass_matrix is None or inp.bias is None:
            raise ValueError("step input: the torque level needs mass_matrix and bias")
        return np.asarray(inp.mass_matrix, float), np.asarray(inp.bias, float)

    @property
    def plans_built(self) -> int:
        """Plans built so far: compiled cascades (or the error of an unsupported one) of the
        fused and reference paths, and step Functions of the compiled step (one per plan
        met there), the cold copies of :meth:`retry_cold` included."""
        step = self._compiled_step
        return self._built + (0 if step is None else step.plans_built)

    @property
    def needs_rows(self) -> bool:
        """False once bound in mode ``"step"``: a run hands :meth:`step` the task
        parameters (``StepInput.parameters``), not the rows."""
        return self._compiled_step is None

    def bind(self, task_model: Any, plant: Any = None) -> None:
        """Compile this controller's run step on the case's task model (mode ``"step"``;
        nothing in the other modes): a :class:`~.compiled_step.CompiledStep` whose plans
        are those of a private fused copy of this controller with the solver option
        ``error_on_fail = true`` (a failed QP stops the evaluation; its status is read
        then only). Binding again replaces the step. ``plant``: the run's state update
        over one period, evaluated inside the step Function (its result's
        ``next_state``; :func:`analyzer.simulation.integrators.fused_plant`), or None.

        A task model with contact tasks (layouts marked ``contact``), or a floating base,
        binds no compiled step (the contact level is built in numpy, :mod:`.contacts`; the
        compiled step does not hold it yet): the run then hands :meth:`step` the rows and
        the :class:`~analyzer.controllers.base.ContactRows` (fused path), and a step whose
        stack holds one of these contacts without its ContactRows is refused.

        Raises:
            ValueError: the task model's level or joints are not the controller's.
        """
        self._contact_tasks = frozenset(
            lay.name for lay in task_model.layouts if getattr(lay, "contact", False)
        )
        if self.mode != "step" or self._contact_tasks or self.unactuated:
            return
        if (task_model.level, task_model.nv) != (self.level, self.nq):
            raise ValueError(
                f"bind: expected a task model at the {self.level} level with {self.nq} "
                f"velocity coordinates, got {task_model.level} with {task_model.nv}"
            )
        from analyzer.controllers.hqp.compiled_step import CompiledStep

        options = {k: v for k, v in self._options.items() if k not in ("mode", "fused")}
        strict = {**self.solver_options, "error_on_fail": True}
        plans = HQPController(
            nq=self.nq,
            level=self.level,
            transition=self.transition,
            **{**options, "mode": "fused", "solver_options": strict},
        )
        self._compiled_step = CompiledStep(plans, task_model, plant)

    def plan(
        self, inp: StepInput | PlanQuery
    ) -> tuple[CompiledPlan | UnsupportedTransitionError, list[float]]:
        """The compiled plan this step solves and its weights (in ``plan.weights`` order):
        β clipped to [0, 1] and the activation h of every partial state-driven task.

        Only the stacks, β, the activations and the shapes of the rows are read, so a
        :class:`~analyzer.controllers.base.PlanQuery` (shapes, no numbers) does as well.

        Returns the UnsupportedTransitionError (and no weights) when no construction exists.
        Used by :meth:`step`, the compiled step (:mod:`.compiled_step`) and the open-loop
        walks (:mod:`analyzer.simulation.open_loop`).
        """
        if self.transition == "hqp":
            inp = fold_state_event(inp)
        compiled = self._compiled(inp)
        if isinstance(compiled, UnsupportedTransitionError):
            return compiled, []
        values = {BETA: _unit(inp.beta)}
        values.update({activation_weight(t): self._activation(inp, t) for t in inp.activation})
        return compiled, [values[w] for w in compiled.plan.weights]

    def retry_cold(self, compiled: CompiledPlan) -> CompiledPlan | None:
        """Replace ``compiled`` by its :meth:`~.cascade.CompiledPlan.cold_copy` (fresh
        solver instances, the solver's cold-start options) for every later step of its
        plan; the copy, or None when the solver retries nothing (``cold_start`` None).

        Measured with qpOASES: once a hot start failed, every later hot start of the same
        instance fails too, so the failed instances are discarded, not only bypassed
        (see :mod:`.solvers`).
        """
        fresh = compiled.cold_copy()
        if fresh is None:
            return None
        self._built += 1
        for key, value in self._plans.items():
            if value is compiled:
                self._plans[key] = fresh
        for key, (value, shape) in self._fast.items():
            if value is compiled:
                self._fast[key] = (fresh, shape)
        for key in [k for k in self._level_nodes if k[0] is compiled]:
            del self._level_nodes[key]
        return fresh

    def step(self, inp: StepInput) -> StepResult:
        """Solve one step's cascades (see the class docstring); a failed step is solved
        once more from a cold start (:meth:`retry_cold`, counted in ``retries``).

        An input with task parameters (``inp.parameters``) runs the compiled step of
        :meth:`bind` (rows evaluated inside its Function); any other the fused or
        reference path on ``inp.tasks``' rows.

        Raises:
            ValueError: task parameters given to a controller that is not bound.
        """
        if inp.parameters is not None:
            if self._compiled_step is None:
                raise ValueError("step input with task parameters: the controller is not bound")
            return self._compiled_step.solve(inp)
        if self.unactuated or self._holds_contacts(inp):
            return self._contact_step(inp)
        compiled, weights = self.plan(inp)
        if isinstance(compiled, UnsupportedTransitionError):
            return unsupported_result(self.nq, compiled)
        D, e = self._metric(inp)
        compiled, result, found, status, retry = self._solve_retried(compiled, inp, weights, D, e)
        return StepResult(
            command=result.command,
            found=found,
            status=status,
            qp_count=len(compiled.nodes),
            level_commands=self.level_commands(compiled, result.node_commands, inp.new, D, e),
            extras={**self._extras(compiled, result), **retry},
            retries=len(retry),
        )

    def _solve_retried(
        self,
        compiled: CompiledPlan,
        inp: StepInput,
        weights: list[float],
        D: np.ndarray | None,
        e: np.ndarray | None,
    ) -> tuple[CompiledPlan, PlanResult, bool, str, dict[str, Any]]:
        """Solve, and once more from a cold start when that failed (:meth:`retry_cold`):
        the plan solved last, its result, found, status and the retry's record (the first
        attempt's status, empty without a retry)."""
        result = self._solve(compiled, inp, weights, D, e)
        found, status = self._status(compiled, result)
        retry: dict[str, Any] = {}
        if not found and (fresh := self.retry_cold(compiled)) is not None:
            retry["hot_start_status"] = status
            compiled, result = fresh, self._solve(fresh, inp, weights, D, e)
            found, status = self._status(compiled, result)
        return compiled, result, found, status, retry

    def _holds_contacts(self, inp: StepInput) -> bool:
        """True when a stack of the step holds a contact task.

        Raises:
            ValueError: a contact task of the bound task model is in a stack without its
                ContactRows (it would be solved as an ordinary task, without forces).
        """
        tasks = {t for stack in (inp.old, inp.new) for level in stack for t in level}
        missing = sorted((tasks & self._contact_tasks) - set(inp.contacts))
        if missing:
            raise ValueError(f"step input: contact task {missing[0]!r} has no ContactRows")
        return bool(tasks & set(inp.contacts))

    def _contact_step(self, inp: StepInput) -> StepResult:
        """One step in x = [v̇; f] with the contact level on top (:mod:`.contacts`):
        ``command`` is v̇ (nv), ``torque`` τ, ``forces`` each contact's force; a step of
        an event that inserts or removes contacts follows the case's contact transition
        (:mod:`.contact_transitions`)."""
        if self.level != "torque":
            raise ValueError(f"step input: contacts need the torque level, not {self.level!r}")
        if self.transition == ABRUPT and inp.in_transition:
            inp = replace(inp, old=inp.new)  # contacts change with the tasks, at once
        event = contact_event(inp)
        if not (event.removed and self.transition == FORCE_RAMP):
            self._ramp_start.clear()
        if not event:
            result = self._solved_contact_step(inp)
        elif tasks_also_change(inp):
            result = unsupported_result(
                self.nq,
                UnsupportedTransitionError(
                    f"the event {inp.old} -> {inp.new} changes contacts and tasks at once: "
                    "a schedule runs them as two events (analyzer.schedule, contact phases)"
                ),
            )
        elif self.transition == FORCE_RAMP:
            result = self._ramp_step(inp, event)
        else:
            result = self._blended_step(inp, event)
        if result.found:
            self._last_forces = dict(result.forces)
        return result

    def _ramp_step(self, inp: StepInput, event: ContactEvent) -> StepResult:
        """``force_ramp``: the removed contacts' normal-force bound ramped from their force
        at the event's start (the last solved step's, else the old stack's now) to f_min;
        inserted contacts are in from the start (:mod:`.contact_transitions`)."""
        rows = {}
        for c in event.removed:
            key = (inp.old, inp.new, c)
            if key not in self._ramp_start:
                force = self._last_forces.get(c)
                if force is None:
                    old = self._solved_contact_step(replace(inp, new=inp.old))
                    force = old.forces.get(c, np.zeros(inp.contacts[c].dim))
                self._ramp_start[key] = normal_force(inp.contacts[c], force)
            rows[c] = ramped_rows(inp.contacts[c], inp.beta, self._ramp_start[key])
        return self._solved_contact_step(with_rows(inp, rows), event)

    def _blended_step(self, inp: StepInput, event: ContactEvent) -> StepResult:
        """``hqp``: the references of the old and the new stack, then the final cascade
        with each moved contact's rows blended (Kim eq. (11), :mod:`.contact_transitions`)."""
        refs = {
            "old stack": self._solved_contact_step(replace(inp, new=inp.old)),
            "new stack": self._solved_contact_step(replace(inp, old=inp.new)),
        }
        count = sum(r.qp_count for r in refs.values())
        for name, ref in refs.items():
            if not ref.found:
                return replace(ref, status=f"{ref.status} (reference: {name})", qp_count=count)
        x_old, x_new = refs["old stack"], refs["new stack"]
        rows = {}
        for c in event.inserted:
            rows[c] = blended_rows(inp.contacts[c], inp.beta, x_old.command, x_new.forces[c])
        for c in event.removed:
            rows[c] = blended_rows(inp.contacts[c], 1.0 - inp.beta, x_new.command, x_old.forces[c])
        final = self._solved_contact_step(with_rows(inp, rows), event)
        return replace(
            final,
            qp_count=final.qp_count + count,
            retries=final.retries + sum(r.retries for r in refs.values()),
        )

    def _solved_contact_step(
        self, inp: StepInput, event: ContactEvent = NO_CONTACT_EVENT
    ) -> StepResult:
        """The contact level and the tasks of ``inp`` solved as one plain plan (the
        contacts of old ∪ new, each with the rows ``inp`` gives); ``event`` names the
        moved contacts, for their activations."""
        problem = contact_problem(inp, self.nq, self.unactuated)
        lifted_inp = contact_input(inp, problem)
        compiled, weights = self.plan(lifted_inp)
        if isinstance(compiled, UnsupportedTransitionError):
            return unsupported_result(self.nq, compiled)
        M, h = self._metric(inp)
        D, e = problem.metric(M, h)
        compiled, result, found, status, retry = self._solve_retried(
            compiled, lifted_inp, weights, D, e
        )
        x = result.command
        aliases = {c.name: CONTACT_LEVEL for c in problem.contacts}
        nodes = self.level_nodes(compiled, inp.new, aliases)
        return StepResult(
            command=x[: self.nq].copy(),
            found=found,
            status=status,
            qp_count=len(compiled.nodes),
            level_commands=tuple(result.node_commands[n, : self.nq].copy() for n in nodes),
            extras={**self._extras(compiled, result), **retry},
            retries=len(retry),
            torque=problem.torque(x, M, h),
            forces=problem.forces(x),
            contact_activation={
                c.name: event.activation(c.name, inp.beta, self.transition)
                for c in problem.contacts
            },
        )

    @staticmethod
    def _solve(
        compiled: CompiledPlan,
        inp: StepInput,
        weights: list[float],
        D: np.ndarray | None,
        e: np.ndarray | None,
    ) -> PlanResult:
        return compiled.solve(
            {t: inp.tasks[t].A for t in compiled.tasks},
            {t: inp.tasks[t].lower for t in compiled.tasks},
            {t: inp.tasks[t].upper for t in compiled.tasks},
            weights,
            D,
            e,
        )

    def _status(self, compiled: CompiledPlan, result: PlanResult) -> tuple[bool, str]:
        """The first failed QP in solve order, else the exception, else a non-finite command.

        A failed QP's solution is not a number, so the next QP often raises CasADi's
        "Ill-posed problem" on its bounds: the QP reported is the one that failed first.
        """
        for node, status in zip(compiled.nodes, result.statuses, strict=False):
            if not status.success and not status.status.startswith("not evaluated"):
                return False, qp_failure(self.solver, node, status)
        if result.error is not None:
            return False, f"{self.solver}: {result.error}"
        if not np.all(np.isfinite(result.command)):
            return False, f"{self.solver}: non-finite command"
        return True, "ok"

    def level_nodes(
        self, compiled: CompiledPlan, new: Stack, aliases: Mapping[str, str] | None = None
    ) -> tuple[int | None, ...]:
        """For each level of the nominal ``new`` stack, the QP (index in solve order) whose
        solution is the command truncated at that level; None before any level is solved
        (the unconstrained minimiser of the damping). ``aliases`` maps the contact tasks
        to the contact level that holds their rows (which is solved first, so no level
        is None then). Cached per (plan, stack, aliases)."""
        aliases = dict(aliases or {})
        key = (compiled, new, frozenset(aliases.items()))
        if key not in self._level_nodes:
            plan: Plan = compiled.plan
            output = plan.cascade(plan.output)
            where = {b.task: i for i, level in enumerate(output.levels) for b in level}
            chain = compiled.engine.chains[plan.output]
            nodes, deepest = [], 0 if CONTACT_LEVEL in where else -1
            for level in new:
                level = [aliases.get(t, t) for t in level]
                deepest = max([deepest, *(where[t] for t in level if t in where)])
                nodes.append(chain[deepest] if deepest >= 0 else None)
            self._level_nodes[key] = tuple(nodes)
        return self._level_nodes[key]

    def level_commands(
        self,
        compiled: CompiledPlan,
        node_commands: np.ndarray,
        new: Stack,
        D: np.ndarray | None,
        e: np.ndarray | None,
    ) -> tuple[np.ndarray, ...]:
        """Command after each level of the nominal ``new`` stack (output cascade's QPs).

        Args:
            compiled: the plan solved.
            node_commands: (n_nodes, nq) solution of every QP, in solve order.
            new: the nominal new stack of the step.
            D, e: mass matrix and bias at the torque level (None elsewhere).
        """
        free = None  # no level solved yet: the unconstrained minimiser of the damping
        out = []
        for node in self.level_nodes(compiled, new):
            if node is not None:
                out.append(node_commands[node].copy())
            else:
                if free is None:
                    free = np.zeros(self.nq) if D is None else np.linalg.solve(D, -np.asarray(e))
                out.append(free.copy())
        return tuple(out)

    def _extras(self, compiled: CompiledPlan, result: PlanResult) -> dict[str, Any]:
        return {
            "solver": self.solver,
            "mode": compiled.mode,  # the path that ran ("step" runs this one outside a case run)
            "qp_cascades": [n.cascade for n in compiled.nodes],
            "qp_levels": [n.level for n in compiled.nodes],
            "qp_status": [s.status for s in result.statuses],
            "qp_iterations": [s.iterations for s in result.statuses],
            "qp_slack_norm": [float(np.linalg.norm(w)) for w in result.node_slacks],
            "slack": result.output_slack,
        }


__all__ = ["SOLVERS", "HQPController"]
