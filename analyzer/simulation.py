"""The run loop: case -> model -> tasks + schedule -> controller step -> integrator -> log.

:func:`prepare` validates everything that needs the model (tasks, frames, controller
options, schedule events the controller cannot run) and builds the compiled task
evaluation; it writes nothing, so a bad case fails before any result folder exists.
:func:`simulate` runs the loop and writes ``run.mcap``; :func:`run_case` adds
``metrics.json`` and the figures.

Per step k (t_k = k dt), with q_k, dq_k the state:

1. targets -> parameter vector p_k; one call of the compiled task Function gives every
   task's rows (A, lower, upper), values and activation signals, and M, h at the
   acceleration/torque levels;
2. the controller is called once (timed alone with ``perf_counter_ns``). For the HQP
   controller in its default mode ``"step"`` that call is :class:`analyzer.step.
   StepRunner`: ONE Function per plan with the task model inside (so the model is
   evaluated again within the timed call), built on a plan's first use (that step's time
   includes the build); other controllers and modes get the rows of step 1;
3. a failed or non-finite step is flagged, counted and replaced by the documented
   fallback (``on_failure = "hold"``: the last good command is held; ``"stop"``: the run
   ends after logging the step);
4. the step is logged (state, tasks, solver) and the state integrated.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from analyzer.case import Case
from analyzer.controllers import CONTROLLERS, StepInput, StepResult, TaskRows, controller_class
from analyzer.errors import AnalyzerError, CaseError, ModelError
from analyzer.schedule import TIME_TOLERANCE, Schedule
from analyzer.stack import Stack, level_of, schedule_activation


@dataclass(frozen=True)
class TaskLayout:
    """Where one task's numbers sit in the outputs of the compiled task Function."""

    name: str
    rows: slice
    dims: slice
    signal: int | None
    equality: bool


@dataclass
class Setup:
    """Everything a run needs, built and validated by :func:`prepare`."""

    case: Case
    model: Any
    tasks: dict[str, Any]
    controller: Any
    schedule: Schedule
    task_eval: CompiledEvaluator
    layouts: tuple[TaskLayout, ...]
    link_poses: Callable[[np.ndarray], Mapping[str, np.ndarray]]
    dynamics: CompiledEvaluator | None
    x0: dict[str, np.ndarray]
    split: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class RunResult:
    """What a finished (or stopped) run produced."""

    name: str
    out_dir: Path
    mcap: Path
    steps: int
    failed_steps: int
    wall_time_s: float
    log_time_s: float
    stopped_early: bool
    metrics: Mapping[str, Any] | None = None
    figures: tuple[Path, ...] = ()

    @property
    def steps_per_s(self) -> float:
        """Simulated steps per wall-clock second."""
        return self.steps / self.wall_time_s if self.wall_time_s > 0 else float("nan")


class CompiledEvaluator:
    """A CasADi Function called through the buffer API into preallocated numpy arrays.

    The buffer API costs about 1 µs per call instead of about 25 µs for a call with numpy
    arguments (see the CasADi notes). Dense outputs are stored column-major by CasADi, so
    each output array is allocated transposed and exposed as a (rows, cols) view.
    """

    def __init__(self, f: ca.Function) -> None:
        self.function = f
        self._buf, self._eval = f.buffer()  # keep _buf alive: f_eval segfaults without it
        self.inputs = [np.zeros(f.size_in(i)[0] * f.size_in(i)[1]) for i in range(f.n_in())]
        self._raw_out = []
        self.outputs = []
        for i in range(f.n_out()):
            r, c = f.size_out(i)
            raw = np.zeros((c, r))
            self._raw_out.append(raw)
            self.outputs.append(raw.T if c > 1 else raw.reshape(r))
        for i, a in enumerate(self.inputs):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self._raw_out):
            self._buf.set_res(i, memoryview(a))

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """Evaluate; returns the (reused) output arrays."""
        for dst, src in zip(self.inputs, args, strict=True):
            dst[:] = np.ravel(src, order="F")
        self._eval()
        return self.outputs


def _compile(f: ca.Function, codegen: bool) -> ca.Function:
    from analyzer.codegen import maybe_compile

    return maybe_compile(f, codegen)


def prepare(case: Case, *, codegen: bool = True) -> Setup:
    """Build the model, tasks, controller and compiled evaluation of a case.

    Raises:
        CaseError: anything in the case that does not fit the model or the controller.
    """
    from analyzer.model import RobotModel
    from analyzer.tasks import task_from_table

    try:
        model = RobotModel.from_urdf(case.robot)
    except ModelError as exc:
        raise CaseError(case.file, "robot", f"a valid URDF ({exc})", str(case.robot)) from None
    if len(case.initial_q) != model.nq:
        raise case.error(
            "initial.q", f"{model.nq} numbers (joints {model.joint_names})", list(case.initial_q)
        )
    q0 = np.array(case.initial_q)
    if np.any(q0 < model.lower - 1e-12) or np.any(q0 > model.upper + 1e-12):
        raise case.error(
            "initial.q", "a configuration within the URDF joint limits", list(case.initial_q)
        )

    tasks = {}
    for i, table in enumerate(case.tasks):
        task = task_from_table(table, f"tasks[{i}]", case.file, model, case.level)
        tasks[task.name] = task

    if case.controller not in CONTROLLERS:
        raise case.error("controller", f"one of {sorted(CONTROLLERS)}", case.controller)
    cls = controller_class(case.controller)
    if case.level not in cls.levels:
        raise case.error(
            "level", f"one of {sorted(cls.levels)} for controller {case.controller!r}", case.level
        )
    if case.transition not in cls.transitions:
        raise case.error(
            "transition",
            f"one of {sorted(cls.transitions)} for controller {case.controller!r}",
            case.transition,
        )
    try:
        controller = cls(
            nq=model.nq,
            level=case.level,
            transition=case.transition,
            **dict(case.controller_options),
        )
    except (TypeError, ValueError) as exc:
        raise case.error(
            "controller_options",
            f"options accepted by {case.controller!r} ({exc})",
            dict(case.controller_options),
        ) from None
    if getattr(cls, "equality_only", False):
        for i, table in enumerate(case.tasks):
            if not tasks[table["name"]].equality:
                raise case.error(
                    f"tasks[{i}].type",
                    f"an equality task (controller {case.controller!r} takes equality tasks only)",
                    table.get("type"),
                )
    schedule = Schedule(case.schedule)
    for ev in schedule.events:
        reason = cls.unsupported_event(ev.old, ev.new, case.transition)
        if reason:
            raise case.error(
                f"schedule[{ev.index}].stack",
                f"a stack change that {case.controller!r} can run ({reason})",
                [list(level) for level in ev.new],
            )

    from analyzer.claims import check_claims

    check_claims(case, tasks, model.nq)
    task_eval, layouts, dynamics = _build_task_function(case, model, tasks, codegen)
    link_poses = _build_link_poses(case, model, codegen)
    dq0 = np.zeros(model.nq) if case.initial_dq is None else np.array(case.initial_dq)
    p0 = np.concatenate([np.zeros(t.n_params) for t in tasks.values()] or [np.zeros(0)])
    _, _, _, values, _, _, _ = task_eval(q0, dq0, p0)[:7]
    x0 = {lay.name: np.array(values[lay.dims]) for lay in layouts}
    split = {n: t.singular for n, t in tasks.items() if getattr(t, "singular", None)}
    return Setup(
        case,
        model,
        tasks,
        controller,
        schedule,
        task_eval,
        layouts,
        link_poses,
        dynamics,
        x0,
        split,
    )


def _build_task_function(case: Case, model: Any, tasks: Mapping[str, Any], codegen: bool):
    """One SX Function (q, dq, p) -> (A, lower, upper, value, target, error, signal[, M, h]).

    The generated Functions have fixed names (``task_eval``, ``dynamics``, ``link_poses``):
    the compiled-library cache is keyed by the generated C, so two cases (or two runs of
    one case with another duration) with the same expressions share one library.
    """
    nq = model.nq
    q, dq = ca.SX.sym("q", nq), ca.SX.sym("dq", nq)
    n_params = sum(t.n_params for t in tasks.values())
    p = ca.SX.sym("p", n_params)
    A, lo, up, val, tgt, err, sig = [], [], [], [], [], [], []
    layouts = []
    row = dim = off = 0
    for name, task in tasks.items():
        ex = task.expressions(model, q, dq, p[off : off + task.n_params], case.level)
        off += task.n_params
        m, d = ex.A.shape[0], ex.value.shape[0]
        A.append(ex.A)
        lo.append(ex.lower)
        up.append(ex.upper)
        val.append(ex.value)
        tgt.append(ex.target)
        err.append(ex.error)
        signal = None
        if ex.signal is not None:
            signal = len(sig)
            sig.append(ex.signal)
        layouts.append(
            TaskLayout(name, slice(row, row + m), slice(dim, dim + d), signal, task.equality)
        )
        row += m
        dim += d
    outs = [
        ca.vertcat(*A),
        ca.vertcat(*lo),
        ca.vertcat(*up),
        ca.vertcat(*val),
        ca.vertcat(*tgt),
        ca.vertcat(*err),
        ca.vertcat(*sig) if sig else ca.SX.zeros(1),
    ]
    names = ["A", "lower", "upper", "value", "target", "error", "signal"]
    dynamics = None
    if case.level != "velocity":
        outs += [model.mass_matrix()(q), model.bias_forces()(q, dq)]
        names += ["M", "h"]
        dyn = ca.Function(
            "dynamics",
            [q, dq],
            [model.mass_matrix()(q), model.bias_forces()(q, dq)],
            ["q", "dq"],
            ["M", "h"],
        )
        dynamics = CompiledEvaluator(_compile(dyn, codegen))
    f = ca.Function(
        "task_eval",
        [q, dq, p],
        [ca.densify(o) for o in outs],
        ["q", "dq", "p"],
        names,
    )
    return CompiledEvaluator(_compile(f, codegen)), tuple(layouts), dynamics


def _build_link_poses(case: Case, model: Any, codegen: bool):
    q = ca.SX.sym("q", model.nq)
    links = list(model.link_names)
    f = ca.Function(
        "link_poses",
        [q],
        [ca.horzcat(*[model.frame_pose(n)(q) for n in links])],
        ["q"],
        ["poses"],
    )
    ev = CompiledEvaluator(_compile(f, codegen))

    def link_poses(qk: np.ndarray) -> dict[str, np.ndarray]:
        (out,) = ev(qk)
        return {n: out[:, 4 * i : 4 * i + 4].copy() for i, n in enumerate(links)}

    return link_poses


def box_residual(r: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Euclidean distance of ``r = A u`` to the box [lower, upper] (0 when inside)."""
    return float(np.linalg.norm(np.maximum(lower - r, 0.0) + np.maximum(r - upper, 0.0)))


def _expand(stack: Stack, split: Mapping[str, Any]) -> Stack:
    """Replace each split task ``n`` by its sub-tasks ``n.ns`` and ``n.s`` in the same level."""
    if not split:
        return stack
    return tuple(
        tuple(x for n in level for x in ((f"{n}.ns", f"{n}.s") if n in split else (n,)))
        for level in stack
    )


def logged_activation(
    name: str,
    old: Stack,
    new: Stack,
    beta: float,
    activation: Mapping[str, float],
    transition: str,
) -> float:
    """The activation of a task as the controller applies it, for the log.

    Continuous transitions: the schedule activation (beta when inserted, 1 - beta when
    removed) times the state-driven one. ``transition = "abrupt"``: what an abrupt
    controller does — a task of the new stack is fully active from the event on, and a
    state-driven task is fully active as soon as its activation is > 0 (Lee 2012
    eq. (33)) — so the log shows the 0/1 switching that makes abrupt runs chatter.
    """
    h_state = activation.get(name, 1.0)
    if transition == "abrupt":
        in_new = any(name in level for level in new)
        return 1.0 if in_new and h_state > 0.0 else 0.0
    return schedule_activation(name, old, new, beta) * h_state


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


@contextlib.contextmanager
def redirected_fd(fd: int, target: int) -> Iterator[None]:
    """File descriptor ``fd`` points at ``target`` inside the block (native code included).

    Python's buffered stdout is flushed on entry and exit so that nothing crosses over.
    """
    sys.stdout.flush()
    saved = os.dup(fd)
    os.dup2(target, fd)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, fd)
        os.close(saved)


@contextlib.contextmanager
def native_stdout_filtered() -> Iterator[None]:
    """Capture what native code (qpOASES, CasADi) prints on file descriptor 1 during a run.

    qpOASES prints its LGPL licence banner on the first solve of every solver instance,
    and a run builds dozens; afterwards the banner is printed once and everything else the
    native code printed is passed through unchanged, so nothing is hidden.
    """
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        try:
            with redirected_fd(1, tmp.fileno()):
                yield
        finally:
            tmp.seek(0)
            text = tmp.read().decode(errors="replace")
            lines = [ln for ln in text.splitlines() if ln.strip() not in _QPOASES_BANNER]
            if len(lines) != len(text.splitlines()) and not _BANNER_SHOWN:
                _BANNER_SHOWN.append(True)
                print("\n".join(_QPOASES_BANNER[:3]) + "\n" + " ".join(_QPOASES_BANNER[3:]))
            rest = "\n".join(ln for ln in lines if ln.strip())
            if rest:
                print(rest)


_BANNER_SHOWN: list[bool] = []


class _Progress:
    """A one-line progress bar on stderr with steps/s and ETA (only on long runs)."""

    def __init__(self, name: str, total: int, enabled: bool) -> None:
        self.name, self.total, self.enabled = name, total, enabled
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


def case_metadata(case: Case) -> dict[str, Any]:
    """The resolved case as logged in the ``analyzer.case`` metadata record."""
    meta = dict(case.raw)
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


def simulate(setup: Setup, mcap_path: Path, *, progress: bool = True) -> RunResult:
    """Run the loop of a prepared case and write ``mcap_path``.

    The MCAP file is finished (indexed) even if the loop raises or is interrupted.
    """
    from analyzer.log import RunLogger, environment_info
    from analyzer.step import StepRunner

    case, model, ctrl = setup.case, setup.model, setup.controller
    nq, dt, steps = model.nq, case.dt, case.steps
    q = np.array(case.initial_q, dtype=float)
    dq = np.zeros(nq) if case.initial_dq is None else np.array(case.initial_dq, dtype=float)
    last_cmd = np.zeros(nq)
    failed = 0
    stopped = False
    tasks = setup.tasks
    extra = [t.obstacle_geometry() for t in tasks.values() if hasattr(t, "obstacle_geometry")]
    expanded: dict[Stack, Stack] = {}

    def expand(s: Stack) -> Stack:
        if s not in expanded:
            expanded[s] = _expand(s, setup.split)
        return expanded[s]

    bar = _Progress(case.name, steps, progress and steps >= 2000)
    t_wall = time.perf_counter()
    mcap_path.parent.mkdir(parents=True, exist_ok=True)
    with (
        native_stdout_filtered(),
        RunLogger(
            mcap_path,
            case=case_metadata(case),
            environment=environment_info(),
            urdf_path=case.robot,
            link_names=model.link_names,
            link_poses=setup.link_poses,
            visuals=model.visuals,
            extra_entities=_scene_entities(extra),
            tf_rate_hz=case.tf_rate_hz,
        ) as log,
        # HQP default: the task model and the plan as ONE Function per step (analyzer.step)
        StepRunner(setup) if StepRunner.applies(setup) else contextlib.nullcontext() as runner,
    ):
        log.event(0.0, f"start: stack {_fmt(case.schedule[0].stack)}")
        pending = list(setup.schedule.events)
        for k in range(steps + 1):
            t = k * dt
            state = setup.schedule.state(t)
            while pending and pending[0].t <= t + TIME_TOLERANCE:
                ev = pending.pop(0)
                log.event(
                    ev.t,
                    f"{ev.kind}: {_fmt(ev.old)} -> {_fmt(ev.new)} over "
                    f"{ev.duration:g} s ({ev.profile})",
                )
            p = np.concatenate(
                [tasks[lay.name].parameters(t, setup.x0[lay.name]) for lay in setup.layouts]
                or [np.zeros(0)]
            )
            out = setup.task_eval(q, dq, p)
            A, lo, up, val, tgt, err, sig = out[:7]
            rows, activation = _task_rows(setup, A, lo, up, sig)
            M, h = (out[7], out[8]) if case.level != "velocity" else (None, None)
            if k == 0 and case.level == "torque":
                last_cmd = h.copy()  # fallback before any good step: hold u = 0 (tau = h)
            inp = StepInput(
                t=t,
                q=q.copy(),
                dq=dq.copy(),
                tasks=rows,
                old=expand(state.old),
                new=expand(state.new),
                beta=state.beta,
                activation=activation,
                mass_matrix=None if M is None else M.copy(),
                bias=None if h is None else h.copy(),
            )
            bad = _non_finite_task(rows, q, dq)
            t0 = time.perf_counter_ns()
            if bad:  # never hand NaN to a solver: the step fails, the fallback applies
                res = StepResult(command=np.full(nq, np.nan), found=False, status=bad)
            else:
                try:
                    res = ctrl.step(inp) if runner is None else runner(inp, p)
                except (AnalyzerError, ValueError, np.linalg.LinAlgError) as exc:
                    res = StepResult(command=np.full(nq, np.nan), found=False, status=str(exc))
            step_time = (time.perf_counter_ns() - t0) * 1e-9
            u = np.asarray(res.command, dtype=float)
            ok = bool(res.found) and u.shape == (nq,) and bool(np.all(np.isfinite(u)))
            if ok:
                cmd = u if case.level != "torque" else M @ u + h
                last_cmd = cmd
            else:
                cmd = last_cmd
                u = cmd if case.level != "torque" else np.linalg.solve(M, cmd - h)
            task_msgs = _task_messages(setup, state, inp, rows, u, res, val, tgt, err, activation)
            status = str(res.status)
            if ok and not _messages_finite(task_msgs):  # flag it in the log too, not only here
                ok, status = False, "non-finite task value (logged as null)"
            sane = log.step(
                t=t,
                q=q,
                dq=dq,
                command=cmd,
                level=case.level,
                tasks=task_msgs,
                stack=[list(lv) for lv in state.new],
                step_time_s=step_time,
                qp_count=int(res.qp_count),
                status=status,
                found=ok,
            )
            if not ok or not sane:
                failed += 1
                why = status if not ok else "non-finite value in the log (replaced by null)"
                log.event(t, f"step {k} failed: {why}", level="WARNING", name="solver")
                if case.on_failure == "stop":
                    log.event(t, "run stopped (on_failure = 'stop')", level="ERROR")
                    stopped = True
                    break
            if k == steps:
                break
            q, dq = _integrate(setup, q, dq, u, cmd, dt)
            bar.update(k)
        bar.close()
    return RunResult(
        case.name,
        mcap_path.parent,
        mcap_path,
        k + 1,
        failed,
        time.perf_counter() - t_wall,
        float(log.log_time_s),
        stopped,
    )


def _messages_finite(msgs: list[dict[str, Any]]) -> bool:
    """True when every number of the task messages is finite (JSON cannot hold NaN/inf)."""
    for m in msgs:
        nums = [
            *m["value"],
            *m["target"],
            *m["error"],
            m["error_norm"],
            m["residual"],
            m["activation"],
        ]
        if m["truncated_residual"] is not None:
            nums.append(m["truncated_residual"])
        if not np.all(np.isfinite(nums)):
            return False
    return True


def _non_finite_task(rows: Mapping[str, TaskRows], q: np.ndarray, dq: np.ndarray) -> str:
    """Why the step's inputs are unusable (NaN state, NaN/inf Jacobian, NaN bound), or ''."""
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
        return "non-finite state (q or dq)"
    for name, r in rows.items():
        if not np.all(np.isfinite(r.A)) or np.isnan(r.lower).any() or np.isnan(r.upper).any():
            return f"non-finite rows of task {name!r}"
    return ""


def _fmt(stack: Stack) -> str:
    return " < ".join(
        "(" + ", ".join(level) + ")" if len(level) > 1 else level[0] for level in stack
    )


def _task_rows(setup: Setup, A, lo, up, sig) -> tuple[dict[str, TaskRows], dict[str, float]]:
    rows: dict[str, TaskRows] = {}
    activation: dict[str, float] = {}
    for lay in setup.layouts:
        task = setup.tasks[lay.name]
        # a task weight w within its level scales its rows by sqrt(w): the level then
        # minimises sum_i w_i |slack_i|^2 while every row keeps its own feasible set
        sw = float(np.sqrt(task.weight))
        r = TaskRows(lay.name, sw * A[lay.rows], sw * lo[lay.rows], sw * up[lay.rows], lay.equality)
        if lay.signal is not None and task.activation is not None:
            activation[lay.name] = float(task.activation_value(float(sig[lay.signal])))
        if lay.name in setup.split:
            from analyzer.activation import manipulability_activation
            from analyzer.tasks.singular_split import manipulability, split_singular

            spec = setup.split[lay.name]
            (a_ns, l_ns, u_ns), (a_s, l_s, u_s) = split_singular(r.A, r.lower, r.upper)
            rows[f"{lay.name}.ns"] = TaskRows(f"{lay.name}.ns", a_ns, l_ns, u_ns, lay.equality)
            rows[f"{lay.name}.s"] = TaskRows(f"{lay.name}.s", a_s, l_s, u_s, lay.equality)
            activation[f"{lay.name}.s"] = float(
                manipulability_activation(manipulability(r.A), spec.w_min, spec.w_max)
            )
        rows[lay.name] = r
    return rows, activation


def _task_messages(setup, state, inp, rows, u, res, val, tgt, err, activation):
    """One ``/analyzer/tasks`` entry per task, plus the two sub-tasks of each split task.

    A split task ``n`` (Kim 2019 eq. (20)-(22)) is logged as itself and as ``n.ns`` and
    ``n.s``, whose value is the manipulability sqrt(det(A A^T)) of ``n`` that drives the
    activation of ``n.s`` and whose target is the ``w_max`` above which ``n.s`` is full.
    """
    msgs = []
    for lay in setup.layouts:
        name = lay.name
        e = np.asarray(err[lay.dims])
        entry = {
            "value": val[lay.dims].tolist(),
            "target": tgt[lay.dims].tolist(),
            "error": e.tolist(),
            "error_norm": float(np.linalg.norm(e)),
        }
        msgs.append(
            _task_entry(
                setup, name, state.old, state.new, state.beta, rows[name], u, res, activation, entry
            )
        )
        if name in setup.split:
            from analyzer.tasks.singular_split import manipulability

            msgs[-1]["truncated_residual"] = None  # the controller sees only the sub-tasks

            w, w_max = manipulability(rows[name].A), setup.split[name].w_max
            entry = {
                "value": [w],
                "target": [w_max],
                "error": [w_max - w],
                "error_norm": abs(w_max - w),
            }
            for sub in (f"{name}.ns", f"{name}.s"):
                msgs.append(
                    _task_entry(
                        setup,
                        sub,
                        inp.old,
                        inp.new,
                        inp.beta,
                        rows[sub],
                        u,
                        res,
                        activation,
                        entry,
                        weight_of=name,
                    )
                )
    return msgs


def _task_entry(setup, name, old, new, beta, r, u, res, activation, entry, weight_of=None):
    levels_new, levels_old = level_of(new), level_of(old)
    level = levels_new.get(name, levels_old.get(name, -1))
    sw = float(np.sqrt(setup.tasks[weight_of or name].weight))  # residuals in task units
    residual = box_residual(r.A @ u, r.lower, r.upper) / sw
    trunc = None
    if 0 <= level < len(res.level_commands) and name in levels_new:
        trunc = box_residual(r.A @ res.level_commands[level], r.lower, r.upper) / sw
    h = logged_activation(name, old, new, beta, activation, setup.case.transition)
    return {
        "name": name,
        "level": int(level),
        "activation": float(h),
        **entry,
        "residual": residual,
        "truncated_residual": trunc,
    }


def _integrate(setup: Setup, q, dq, u, cmd, dt):
    """Advance the state one period (zero-order hold of the command)."""
    case = setup.case
    if case.level == "velocity":
        return q + dt * u, u.copy()
    if case.level == "torque" and case.integrator == "rk4":
        return _rk4_torque(setup, q, dq, cmd, dt)
    if case.level == "torque":
        M, h = setup.dynamics(q, dq)
        u = np.linalg.solve(M, cmd - h)  # forward dynamics with the symbolic M, h
    if case.integrator == "euler":
        return q + dt * dq, dq + dt * u
    if case.integrator == "rk4":  # exact for a constant acceleration
        return q + dt * dq + 0.5 * dt * dt * u, dq + dt * u
    dq_next = dq + dt * u  # semi-implicit (symplectic) Euler
    return q + dt * dq_next, dq_next


def _rk4_torque(setup: Setup, q, dq, tau, dt):
    def f(qq, vv):
        M, h = setup.dynamics(qq, vv)
        return vv, np.linalg.solve(M, tau - h)

    k1q, k1v = f(q, dq)
    k2q, k2v = f(q + 0.5 * dt * k1q, dq + 0.5 * dt * k1v)
    k3q, k3v = f(q + 0.5 * dt * k2q, dq + 0.5 * dt * k2v)
    k4q, k4v = f(q + dt * k3q, dq + dt * k3v)
    return (
        q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q),
        dq + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v),
    )


def _scene_entities(geometries) -> list[dict[str, Any]]:
    """Foxglove scene entities (translucent red spheres/capsules) for obstacles."""
    from analyzer.log.foxglove import obstacle_entity

    return [obstacle_entity(g) for g in geometries]


def run_metrics(run: Any) -> dict[str, Any]:
    """Metrics of a logged run, from the log alone (used by ``run`` and ``report``).

    :func:`analyzer.metrics.compute_metrics` plus the case's identity, the machine, and
    the paper claims of the case (:mod:`analyzer.claims`).
    """
    from analyzer.claims import measure_claims
    from analyzer.metrics import compute_metrics

    metrics = compute_metrics(run)
    case = run.case
    paper = case.get("paper") or {}
    metrics["case"] = {
        key: case.get(key, "")
        for key in ("name", "description", "controller", "transition", "level", "robot")
    }
    metrics["case"]["robot"] = Path(str(case.get("robot", ""))).name
    metrics["case"]["paper_source"] = paper.get("source", "")
    metrics["environment"] = dict(run.environment)
    metrics["paper_claims"] = measure_claims(run, metrics)
    return metrics


def run_prepared(
    setup: Setup, out_root: Path, *, progress: bool = True, figures: bool = True
) -> RunResult:
    """Simulate a prepared case into ``out_root/<name>/``: MCAP, metrics.json, figures."""
    from analyzer.log import read_run
    from analyzer.report import write_figures

    out_dir = Path(out_root) / setup.case.name
    result = simulate(setup, out_dir / "run.mcap", progress=progress)
    run = read_run(result.mcap)
    metrics = run_metrics(run)
    metrics["wall_time_s"] = result.wall_time_s
    metrics["log_time_s"] = result.log_time_s
    metrics["stopped_early"] = result.stopped_early
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
    figs = tuple(write_figures(run, out_dir)) if figures else ()
    return RunResult(
        result.name,
        out_dir,
        result.mcap,
        result.steps,
        result.failed_steps,
        result.wall_time_s,
        result.log_time_s,
        result.stopped_early,
        metrics,
        figs,
    )


def run_case(
    case: Case, out_root: Path, *, codegen: bool = True, progress: bool = True, figures: bool = True
) -> RunResult:
    """Prepare and run one case into ``out_root/<name>/`` (see :func:`run_prepared`)."""
    return run_prepared(
        prepare(case, codegen=codegen), out_root, progress=progress, figures=figures
    )
