"""Cascades of level QPs with CasADi conic solvers (Kim 2019 eq. (4), (5), (8)).

Level k of a cascade solves, in x = [u; w_k],

    min  ‖Ω_k^{1/2} w_k‖²  (+ δ ‖u − u_{k−1}‖² on pure levels, see :mod:`.solvers`)
         (+ ε ‖D u + e − t‖² on the cascade's last level only)
    s.t. lower_k <= A_k u + w_k <= upper_k
         lower_i <= A_i u + w_i* <= upper_i            for the higher levels i < k

with Ω_k the optional per-task weights. u = dq at the velocity level (eq. (5)) and ddq at
the acceleration/torque levels (eq. (8)); the acceleration rows arrive with the drift J̇q̇
already subtracted by the runner. Paper decision: eq. (7)–(17) print ``J q̇`` where the drift
``J̇ q̇`` is meant (the task acceleration is J q̈ + J̇ q̇); we read J̇ q̇. At the torque level the
QP stays in ddq (τ = M ddq + h is implied, eq. (6)), and the damping acts on the torque:
D = M, e = h, so the last level adds ε ‖M ddq + h − t‖²; elsewhere D = I, e = 0.

Fixed slacks (Kanoun-style, inequality levels included). w_i* is the unique least slack of
level i. For any u of level i's optimal set, ``w_i(u) = clip(A_i u, lower_i, upper_i) −
A_i u`` equals w_i*, and the set ``{u : lower_i <= A_i u + w_i(u_i) <= upper_i}`` is that
optimal set. The engine therefore recomputes every higher level's w_i from the previous
level's solution u_{k−1} (which lies in all of them): the same numbers in exact arithmetic,
and the fixed constraints stay consistent to rounding even for linearly dependent rows
(singular Jacobians), where solver round-off would otherwise make them inconsistent.
Singular or conflicting levels are absorbed by their slack; nothing is rebuilt per step.

Crossed bounds (a level cannot fail on its own bounds). With ``lower <= upper`` on every
row, every level QP is feasible: the current level's slack is free and the fixed levels'
``[lower − w*, upper − w*]`` contain the previous level's solution. The blending of a
transition keeps the order (σ >= 0 scales both bounds, the offset ``A Σ c_j u*_j`` shifts
both), so a crossed row can only come from a task whose own bounds cross, and the task
Function never hands one over: each task type resolves a crossing by the rule its docstring
states (``joint_limit``: the push back into the range wins over the acceleration/velocity
bound; ``obstacle_distance`` has no upper bound), and as the last resort for any other
inequality row :func:`analyzer.tasks.base.consistent_bounds` makes a crossed row the
equality at its midpoint, the minimiser of the summed squared violations of both bounds.
So a level minimises its violation instead of failing, and what is left of a failed QP is a
solver failure; a level whose slack stays non-zero is *violated* (logged and counted, see
:func:`analyzer.metrics.violation.violated_levels`), not failed.

Regularisation design (the transition endpoints must be exact): the non-final levels
minimise only their slack (plus the solvers' tiny proximal term δ), the last level adds
the damping ε. Why this is exact: insert a row pinned to ``A u*_old`` above the old last
level. Level by level, the pinned cascade's feasible sets are subsets of the old
cascade's (it has one more constraint) and contain u*_old (the pin holds there); each pure
level's least slack is unique, so over the subset it is attained at u*_old and equals the
old one; the last level's objective is the old one and strictly convex, so its minimiser
over the subset is u*_old, the minimiser over the superset, which is feasible. A damped
intermediate level would break the argument: its optimum is a point, not a set, and a
pin placed above it may cut that point off. :mod:`.transitions` states the general
conditions (the last level moving, prox damping) and checks them on every construction.

Each level is solved in the shifted variable v = u − c, c the centre of its u-terms (the
damping target or the proximal centre), so the QP has no linear term. The reformulation
is exact; measured, qpOASES resolved an optimum that is set by a gradient of size ε (a
prox target) only to ~1e-6, and exactly after the shift.

Two execution paths run the same assembly code (:meth:`CascadeEngine.run`, written with
CasADi operations that accept numbers and symbols alike): ``reference`` calls one conic per
level from Python with numeric values; ``fused`` builds, once per plan, one MX Function of
all numeric inputs of a step (stacked A, lower, upper, the weights β and h, M and h of the
torque level) returning u, every QP's solution and slack, and calls it through
``Function.buffer()`` (the buffer object is kept alive with the Function). Each QP position
has its own conic instance (qpOASES hot-starts per instance), so the per-step work is
copying numbers in and reading each conic's statistics out (memory slot of the buffer). An
MX Function stops at a qpOASES QP that fails; the QPs after it report "not evaluated".
Both paths build nothing per step; plans are cached by the caller per stack shape.

Size: one engine: the level QP of every kind (equality/inequality rows, eliminated
slacks, proximal term, damping) and the cascade that chains them, symbolic and numeric
alike; the QP form and its chaining are read together.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from analyzer.controllers.hqp.plan import ONE, Block, Level, Offset, Plan
from analyzer.controllers.hqp.solvers import (
    QPStatus,
    cold_start_options,
    make_conic,
    read_status,
    stats_memory,
)


@dataclass(frozen=True)
class QPNode:
    """One conic solve of a plan (a level of a cascade; shared prefixes are one node).

    Attributes:
        index: position in the plan's solve order.
        cascade: the first cascade that uses it (for status messages).
        level: its level index (0 = highest) in that cascade.
        levels: that cascade's levels up to and including this one.
        final: True for a cascade's last (damped) level.
        target: the damping target of a final level.
        parent: the node of the same cascade's previous level (None at level 0).
    """

    index: int
    cascade: str
    level: int
    levels: tuple[Level, ...]
    final: bool
    target: tuple[Offset, ...]
    parent: int | None


def solved_levels(plan: Plan, equality: Mapping[str, bool] | None = None) -> dict[str, int]:
    """How many levels of each cascade the plan must solve (all of them without ``equality``).

    A reference cascade R enters the others only through its solution u*_R: in the row
    offsets ``A_X u*_R`` of the blocks that reference it, and in damping targets
    ``D u*_R + e``. When X is an equality task that sits in R at level ℓ, ``A_X u*_R`` is
    already fixed by R's levels up to ℓ: level ℓ's least slack w_X is unique, and every
    lower level of R keeps the pinned row ``A_X u = A_X u_ℓ`` among its fixed constraints
    (:meth:`CascadeEngine._fixed`), so ``A_X u*_R = A_X u_ℓ`` to solver precision for any
    u_ℓ the pure level ℓ returns. R is then solved only down to the deepest such level (its
    last solved level stays pure, undamped); a target, an inequality task or a task R does
    not hold needs all of R. This drops only QPs whose results are not used, so the command
    is the same (tests/test_hqp_transitions.py compares both). Paper decision: Kim 2019 counts
    full references (3n − 2k + 2 QPs for a swap of levels k, k + 1 of n); its eq. (17) uses
    them only through such offsets, so with equality tasks we solve fewer (:func:`qp_nodes`).

    Args:
        plan: the plan.
        equality: True for every equality task of the plan (``TaskRows.equality``); None
            solves every level of every cascade (the paper's construction and count).

    Returns:
        Number of levels to solve, by cascade name (0: the cascade is not used).
    """
    full = {c.name: len(c.levels) for c in plan.cascades}
    if equality is None:
        return full
    need = dict.fromkeys(full, 0)
    need[plan.output] = full[plan.output]

    def depth(reference: str, task: str) -> int:
        if equality.get(task, False):
            for i, level in enumerate(plan.cascade(reference).levels):
                if any(b.task == task for b in level):
                    return i + 1
        return full[reference]

    for cascade in reversed(plan.cascades):  # users come after their references
        solved = need[cascade.name]
        for level in cascade.levels[:solved]:
            for block in level:
                for _, reference in block.offsets:
                    need[reference] = max(need[reference], depth(reference, block.task))
        if solved == full[cascade.name]:
            for _, reference in cascade.target:
                need[reference] = full[reference]
    return need


def qp_nodes(
    plan: Plan, equality: Mapping[str, bool] | None = None
) -> tuple[tuple[QPNode, ...], dict[str, tuple[int, ...]]]:
    """The plan's unique QPs in solve order, and each cascade's node per solved level.

    Two cascades share a QP exactly when their levels agree up to it and it is not the last
    level of one of them (last levels are damped), so the common prefix of the old stack,
    the new stack and the transition cascade is solved once (Kim 2019 Sec. III-A counts).
    With ``equality`` the references are cut after the last level whose result is used
    (:func:`solved_levels`): a swap of levels k, k + 1 of n equality levels then costs
    (k − 1) + 2·2 + (n − k + 1) = n + 4 QPs (Kim: 3n − 2k + 2; equal for n = 2, 7 vs 9
    for k = 1 of n = 3).
    """
    depths = solved_levels(plan, equality)
    nodes: list[QPNode] = []
    by_key: dict[tuple, int] = {}
    chains: dict[str, tuple[int, ...]] = {}
    for cascade in plan.cascades:
        chain: list[int] = []
        n = len(cascade.levels)
        for k in range(depths[cascade.name]):
            final = k == n - 1
            key = (final, cascade.levels[: k + 1], cascade.target if final else ())
            if key not in by_key:
                by_key[key] = len(nodes)
                parent = chain[-1] if chain else None
                nodes.append(QPNode(len(nodes), cascade.name, k, key[1], final, key[2], parent))
            chain.append(by_key[key])
        chains[cascade.name] = tuple(chain)
    return tuple(nodes), chains


@dataclass(frozen=True)
class Settings:
    """Numeric settings baked into a compiled plan.

    Attributes:
        nq: size of u.
        torque: True at the torque level (damping on τ = M u + h).
        regularization: ε > 0, damping weight of every cascade's last level.
        proximal: δ >= 0, proximal weight of the pure levels.
        task_weights: (task, weight) pairs; the slack of a task's rows is weighted by it.
        eliminate_equality_slacks: solve equality rows as a least-squares objective instead
            of slack variables (:meth:`CascadeEngine._qp`; per plugin, :mod:`.solvers`).
    """

    nq: int
    torque: bool
    regularization: float
    proximal: float
    task_weights: tuple[tuple[str, float], ...] = ()
    eliminate_equality_slacks: bool = False


def slack(Au: Any, lower: Any, upper: Any) -> Any:
    """Least slack w with ``lower <= Au + w <= upper`` (componentwise projection)."""
    return ca.fmin(ca.fmax(Au, lower), upper) - Au


@dataclass(frozen=True)
class CascadeRun:
    """What :meth:`CascadeEngine.run` returns (numbers or symbols).

    Attributes:
        solutions: final solution of every cascade, by name.
        node_commands: the solution u of every QP node, in solve order.
        node_slacks: each node's own slack ``w_k(u_k)``.
        output_slack: slacks of the output cascade's rows at the command.
    """

    solutions: Mapping[str, Any]
    node_commands: tuple[Any, ...]
    node_slacks: tuple[Any, ...]
    output_slack: Any


SolveQP = Callable[[QPNode, Mapping[str, Any]], Any]


@dataclass(frozen=True)
class _Rows:
    """Stacked rows of one level: matrix, effective bounds, per-row slack weights, and which
    rows are equality rows (lower == upper by construction)."""

    A: Any
    lower: Any
    upper: Any
    omega: Any
    equality: tuple[bool, ...] = ()


class CascadeEngine:
    """The level QPs of one plan, assembled from task rows (numbers or CasADi symbols)."""

    def __init__(
        self, plan: Plan, settings: Settings, equality: Mapping[str, bool] | None = None
    ) -> None:
        """Index the plan's QPs (no CasADi objects are built here).

        ``equality`` marks the equality tasks, whose references can be cut short
        (:func:`solved_levels`); None solves every level of every cascade.
        """
        self.plan = plan
        self.settings = settings
        self.nodes, self.chains = qp_nodes(plan, equality)
        self._equality = dict(equality or {}) if settings.eliminate_equality_slacks else {}
        self._task_weights = dict(settings.task_weights)

    def run(
        self,
        A: Mapping[str, Any],
        lower: Mapping[str, Any],
        upper: Mapping[str, Any],
        weights: Mapping[str, Any],
        D: Any,
        e: Any,
        solve: SolveQP,
    ) -> CascadeRun:
        """Solve every node in order with ``solve(node, qp)`` and collect the results.

        Args:
            A, lower, upper: each task's rows, by name.
            weights: value of every weight named by the plan (β, activations).
            D, e: mass matrix and bias at the torque level (ignored at the other levels).
            solve: ``solve(node, {"h", "g", "a", "lba", "uba"}) -> x`` with x = [u; w].
        """
        nq = self.settings.nq
        solutions: dict[str, Any] = {}
        bounds_cache: dict[Block, tuple[Any, Any]] = {}

        def bounds(block: Block) -> tuple[Any, Any]:
            # plan.py: sigma [l, u] + A sum_j c_j u*_j on the finite entries, inf kept.
            if block not in bounds_cache:
                lo, up = lower[block.task], upper[block.task]
                shift = 0.0
                if block.offsets:
                    ref = sum(c.value(weights) * solutions[n] for c, n in block.offsets)
                    shift = ca.mtimes(A[block.task], ref)
                if block.offsets or block.sigma != ONE:
                    sigma = block.sigma.value(weights)
                    lo = ca.if_else(ca.fabs(lo) < ca.inf, sigma * lo + shift, lo)
                    up = ca.if_else(ca.fabs(up) < ca.inf, sigma * up + shift, up)
                bounds_cache[block] = (lo, up)
            return bounds_cache[block]

        def rows(level: Level) -> _Rows:
            pairs = [bounds(b) for b in level]
            omega = [
                ca.DM.ones(A[b.task].shape[0]) * self._task_weights.get(b.task, 1.0) for b in level
            ]
            equality = tuple(
                flag
                for b in level
                for flag in [self._equality.get(b.task, False)] * A[b.task].shape[0]
            )
            return _Rows(
                ca.vertcat(*[A[b.task] for b in level]),
                ca.vertcat(*[p[0] for p in pairs]),
                ca.vertcat(*[p[1] for p in pairs]),
                ca.vertcat(*omega),
                equality,
            )

        for cascade in self.plan.cascades:
            if not cascade.levels:
                solutions[cascade.name] = self._free_solution(D, e)
        owners: dict[int, list[str]] = {}
        for name, chain in self.chains.items():
            if chain:
                owners.setdefault(chain[-1], []).append(name)
        commands: list[Any] = []
        slacks: list[Any] = []
        for node in self.nodes:
            previous = None if node.parent is None else commands[node.parent]
            fixed = [self._fixed(rows(level), previous) for level in node.levels[:-1]]
            current = rows(node.levels[-1])
            hessian, centre = self._damping(node, previous, weights, D, e, solutions)
            x = solve(node, self._qp(fixed, current, hessian, centre))
            u = x[:nq] + centre
            commands.append(u)
            slacks.append(slack(ca.mtimes(current.A, u), current.lower, current.upper))
            for name in owners.get(node.index, ()):
                solutions[name] = u
        output = self.plan.cascade(self.plan.output)
        u = solutions[output.name]
        out_slack = [slack(ca.mtimes(r.A, u), r.lower, r.upper) for r in map(rows, output.levels)]
        return CascadeRun(solutions, tuple(commands), tuple(slacks), ca.vertcat(*out_slack))

    def _free_solution(self, D: Any, e: Any) -> Any:
        """Solution of an empty cascade: the minimiser of the damping alone."""
        if self.settings.torque:
            return -ca.solve(D, e)  # tau = M u + h = 0
        return ca.DM.zeros(self.settings.nq)

    @staticmethod
    def _fixed(level: _Rows, previous: Any) -> _Rows:
        """A higher level's rows with its least slack fixed (Kim eq. (5): A u + w* in bounds)."""
        w = slack(ca.mtimes(level.A, previous), level.lower, level.upper)
        return _Rows(level.A, level.lower - w, level.upper - w, level.omega)

    def _damping(
        self,
        node: QPNode,
        previous: Any,
        weights: Mapping[str, Any],
        D: Any,
        e: Any,
        solutions: Mapping[str, Any],
    ) -> tuple[Any, Any]:
        """Hessian in u of the node's u-terms and their centre c (the terms are ‖·(u − c)‖²).

        Final level: ε ‖D u + e − t‖² = ε ‖D (u − c)‖² with t = Σ_j c_j (D u*_j + e)
        (plan.py) and c = D⁻¹ (t − e); pure levels: δ ‖u − u_prev‖² (u_prev = 0 at level 0),
        or nothing when δ = 0.
        """
        s = self.settings
        nq = s.nq
        if not node.final:
            centre = ca.DM.zeros(nq) if previous is None else previous
            if s.proximal <= 0.0:
                return ca.DM(nq, nq), centre
            return 2.0 * s.proximal * ca.DM.eye(nq), centre
        eps = s.regularization
        if not s.torque:
            centre = ca.DM.zeros(nq)
            for coef, name in node.target:
                centre = centre + coef.value(weights) * solutions[name]
            return 2.0 * eps * ca.DM.eye(nq), centre
        t = ca.DM.zeros(nq)
        for coef, name in node.target:
            t = t + coef.value(weights) * (ca.mtimes(D, solutions[name]) + e)
        return 2.0 * eps * ca.mtimes(D.T, D), ca.solve(D, t - e)

    def _qp(self, fixed: Sequence[_Rows], current: _Rows, hessian: Any, centre: Any) -> dict:
        """The conic data {h, g, a, lba, uba} of one node in x = [u − c; w].

        Solving in the shifted variable v = u − c (exact) keeps the damping free of a
        linear term: measured, qpOASES resolved a prox optimum set by a gradient of size ε
        only to ~1e-6. With ``Settings.eliminate_equality_slacks`` the slack of an equality
        row (lower = upper = b) is eliminated, ``w = r − A v`` with r = b − A c: its
        ``‖w‖²_Ω`` enters the objective as ``vᵀ AᵀΩA v − 2 rᵀΩA v`` and the row leaves the
        constraints, so x = [v; w_I] holds only the inequality rows' slacks. Same problem,
        fewer variables and rows, but the explicit AᵀΩA squares the rows' conditioning
        (see :mod:`.solvers` for which plugin uses it and what it costs in accuracy).
        """
        nq = self.settings.nq
        flags = current.equality or (False,) * current.A.shape[0]
        eq = [i for i, flag in enumerate(flags) if flag]
        ineq = [i for i, flag in enumerate(flags) if not flag]
        m = len(ineq)
        A_f = ca.vertcat(ca.DM(0, nq), *[f.A for f in fixed])
        mf = A_f.shape[0]
        shifts = [ca.mtimes(r.A, centre) for r in fixed]
        if not eq:
            A_i, lower_i, upper_i, omega_i = current.A, current.lower, current.upper, current.omega
        elif ineq:
            A_i, lower_i = current.A[ineq, :], current.lower[ineq]
            upper_i, omega_i = current.upper[ineq], current.omega[ineq]
        else:  # an empty index list would give 1 x 0 vectors
            A_i, lower_i, upper_i, omega_i = ca.DM(0, nq), ca.DM(0, 1), ca.DM(0, 1), ca.DM(0, 1)
        shift_i = ca.mtimes(A_i, centre)
        hessian_u, gradient_u = hessian, ca.DM.zeros(nq)
        if eq:
            A_e = current.A[eq, :]
            residual = current.lower[eq] - ca.mtimes(A_e, centre)
            weighted = A_e * ca.repmat(2.0 * current.omega[eq], 1, nq)  # 2 Ω A_e
            hessian_u = hessian_u + ca.mtimes(A_e.T, weighted)
            gradient_u = -ca.mtimes(weighted.T, residual)
        return {
            "h": ca.diagcat(hessian_u, ca.diag(2.0 * omega_i)),
            "g": ca.vertcat(gradient_u, ca.DM.zeros(m)),
            "a": ca.vertcat(ca.horzcat(A_f, ca.DM(mf, m)), ca.horzcat(A_i, ca.DM.eye(m))),
            "lba": ca.vertcat(
                ca.DM(0, 1),
                *[r.lower - c for r, c in zip(fixed, shifts, strict=True)],
                lower_i - shift_i,
            ),
            "uba": ca.vertcat(
                ca.DM(0, 1),
                *[r.upper - c for r, c in zip(fixed, shifts, strict=True)],
                upper_i - shift_i,
            ),
        }


# --------------------------------------------------------------------------- compiled plan


@dataclass(frozen=True)
class PlanResult:
    """Numeric outcome of one step of a plan.

    Attributes:
        command: u, the output cascade's solution.
        node_commands: (n_nodes, nq) solution of every QP node, in solve order.
        node_slacks: each node's own least slack at its solution.
        output_slack: slacks of the output cascade's rows at the command.
        statuses: one :class:`QPStatus` per node (also after an exception, for the QPs
            that ran).
        error: a solver exception message, if one was raised.
    """

    command: np.ndarray
    node_commands: np.ndarray
    node_slacks: tuple[np.ndarray, ...]
    output_slack: np.ndarray
    statuses: tuple[QPStatus, ...]
    error: str | None = None


class CompiledPlan:
    """One plan's conics and, in fused mode, its single MX Function, built once.

    Args:
        plan: the plan.
        dims: number of rows of every task of the plan.
        settings: numeric settings.
        solver: key of :data:`~analyzer.controllers.hqp.solvers.SOLVERS`.
        solver_options: the user's options, merged into the registry's.
        mode: ``"fused"`` or ``"reference"``.
        equality: True for the equality tasks (:func:`solved_levels`); None solves the
            references in full.
    """

    def __init__(
        self,
        plan: Plan,
        dims: Mapping[str, int],
        settings: Settings,
        *,
        solver: str,
        solver_options: Mapping[str, Any],
        mode: str,
        equality: Mapping[str, bool] | None = None,
    ) -> None:
        self.engine = CascadeEngine(plan, settings, equality)
        self.equality = None if equality is None else dict(equality)
        self.plan = plan
        self.settings = settings
        self.solver = solver
        self.solver_options = dict(solver_options)
        self.mode = mode
        self.tasks = plan.tasks
        self.dims = {t: int(dims[t]) for t in self.tasks}
        offsets = np.cumsum([0, *(self.dims[t] for t in self.tasks)])
        self.slices = {t: slice(offsets[i], offsets[i + 1]) for i, t in enumerate(self.tasks)}
        self.rows = int(offsets[-1])
        self.conics: dict[int, ca.Function] = {}
        self._memory: dict[int, int] = {}  # conic stats slot per node (fused mode)
        if mode == "fused":
            self._build_fused()

    @property
    def nodes(self) -> tuple[QPNode, ...]:
        """The plan's QP nodes in solve order."""
        return self.engine.nodes

    def cold_copy(self) -> CompiledPlan | None:
        """The same plan with fresh conic instances built with the solver's ``cold_start``
        options (:func:`~analyzer.controllers.hqp.solvers.cold_start_options`), whose first
        solve initialises from scratch; None when the solver retries nothing."""
        options = cold_start_options(self.solver, self.solver_options)
        if options is None:
            return None
        return CompiledPlan(
            self.plan,
            self.dims,
            self.settings,
            solver=self.solver,
            solver_options=options,
            mode=self.mode,
            equality=self.equality,
        )

    def _conic(self, node: QPNode, qp: Mapping[str, Any]) -> ca.Function:
        if node.index not in self.conics:
            self.conics[node.index] = make_conic(
                self.solver,
                f"hqp_qp{node.index}",
                ca.Sparsity(qp["h"].sparsity()),
                ca.Sparsity(qp["a"].sparsity()),
                posdef=node.final or self.settings.proximal > 0.0,
                overrides=self.solver_options,
            )
        return self.conics[node.index]

    def _call(self, node: QPNode, qp: Mapping[str, Any]) -> Any:
        conic = self._conic(node, qp)
        result = conic(
            h=qp["h"], g=qp["g"], a=qp["a"], lba=qp["lba"], uba=qp["uba"], lbx=-ca.inf, ubx=ca.inf
        )
        return result["x"]

    def _build_fused(self) -> None:
        """One MX Function of all of a step's numbers, evaluated through a buffer."""
        nq, M = self.settings.nq, self.rows
        A_in = ca.MX.sym("A", M * nq)
        lo_in, up_in = ca.MX.sym("lower", M), ca.MX.sym("upper", M)
        w_in = ca.MX.sym("weights", len(self.plan.weights))
        D_in, e_in = ca.MX.sym("mass", nq * nq), ca.MX.sym("bias", nq)
        A_all = ca.reshape(A_in, M, nq)
        A = {t: A_all[s, :] for t, s in self.slices.items()}
        lower = {t: lo_in[s] for t, s in self.slices.items()}
        upper = {t: up_in[s] for t, s in self.slices.items()}
        weights = {name: w_in[i] for i, name in enumerate(self.plan.weights)}
        run = self.engine.run(A, lower, upper, weights, ca.reshape(D_in, nq, nq), e_in, self._call)
        outputs = [
            run.solutions[self.plan.output],
            ca.vec(ca.horzcat(*run.node_commands)),
            ca.vertcat(ca.DM(0, 1), *run.node_slacks),
            run.output_slack,
        ]
        self.function = ca.Function(
            "hqp_plan",
            [A_in, lo_in, up_in, w_in, D_in, e_in],
            outputs,
            ["A", "lower", "upper", "weights", "mass", "bias"],
            ["u", "node_u", "node_slack", "output_slack"],
        )
        self._inputs = [np.zeros(self.function.nnz_in(i)) for i in range(6)]
        self._outputs = [np.zeros(self.function.nnz_out(i)) for i in range(4)]
        self._buffer, self._evaluate = self.function.buffer()  # keep the buffer alive
        for i, array in enumerate(self._inputs):
            self._buffer.set_arg(i, memoryview(array))
        for i, array in enumerate(self._outputs):
            self._buffer.set_res(i, memoryview(array))

    def solve(
        self,
        A: Mapping[str, np.ndarray],
        lower: Mapping[str, np.ndarray],
        upper: Mapping[str, np.ndarray],
        weights: Sequence[float],
        D: np.ndarray | None,
        e: np.ndarray | None,
    ) -> PlanResult:
        """Evaluate the plan on one step's numbers (``weights`` in ``plan.weights`` order)."""
        solve = self._solve_fused if self.mode == "fused" else self._solve_reference
        self._statuses: dict[int, QPStatus] = {}
        try:
            return solve(A, lower, upper, weights, D, e)
        except RuntimeError as exc:  # e.g. CasADi's "Ill-posed problem detected"
            # often raised by the QP after a failed one (whose solution is not a number):
            # keep the statuses, so that the failed QP is the one reported
            if self.mode == "fused":
                statuses = tuple(self._fused_status(n) for n in self.nodes)
            else:
                missing = QPStatus(False, "not evaluated (an error stopped the cascade)")
                statuses = tuple(self._statuses.get(n.index, missing) for n in self.nodes)
            nq = self.settings.nq
            nan = np.full(nq, np.nan)
            nodes = np.full((len(self.nodes), nq), np.nan)
            return PlanResult(nan, nodes, (), nan, statuses, str(exc))

    def _solve_reference(self, A, lower, upper, weights, D, e) -> PlanResult:
        statuses = self._statuses

        def call(node: QPNode, qp: Mapping[str, Any]) -> Any:
            x = self._call(node, qp)
            statuses[node.index] = read_status(self.conics[node.index])
            return x

        nq = self.settings.nq
        run = self.engine.run(
            {t: ca.DM(np.asarray(A[t], float).reshape(-1, nq)) for t in self.tasks},
            {t: ca.DM(np.asarray(lower[t], float)) for t in self.tasks},
            {t: ca.DM(np.asarray(upper[t], float)) for t in self.tasks},
            dict(zip(self.plan.weights, map(float, weights), strict=True)),
            None if D is None else ca.DM(np.asarray(D, float)),
            None if e is None else ca.DM(np.asarray(e, float)),
            call,
        )
        return PlanResult(
            _flat(run.solutions[self.plan.output]),
            np.array([_flat(u) for u in run.node_commands]).reshape(len(self.nodes), nq),
            tuple(_flat(w) for w in run.node_slacks),
            _flat(run.output_slack),
            tuple(statuses[n.index] for n in self.nodes),
        )

    def _solve_fused(self, A, lower, upper, weights, D, e) -> PlanResult:
        nq = self.settings.nq
        A_in, lo_in, up_in, w_in, D_in, e_in = self._inputs
        view = A_in.reshape(nq, self.rows)  # column-major (M, nq) == row-major (nq, M)
        for t, s in self.slices.items():
            view[:, s] = np.asarray(A[t], float).reshape(-1, nq).T
            lo_in[s] = lower[t]
            up_in[s] = upper[t]
        w_in[:] = weights
        if D is not None:
            D_in[:] = np.asarray(D, float).ravel(order="F")
            e_in[:] = e
        self._evaluate()
        statuses = tuple(self._fused_status(n) for n in self.nodes)
        u, node_u, node_w, out_w = (array.copy() for array in self._outputs)
        split = np.cumsum([0, *(self._level_rows(n) for n in self.nodes)])
        return PlanResult(
            u,
            node_u.reshape(len(self.nodes), nq),
            tuple(node_w[split[i] : split[i + 1]] for i in range(len(self.nodes))),
            out_w,
            statuses,
        )

    def _fused_status(self, node: QPNode) -> QPStatus:
        """Status of a node after a fused call; a QP after a failed one may not have run."""
        conic = self.conics[node.index]
        if node.index not in self._memory:
            memory = stats_memory(conic)
            if memory is None:
                return QPStatus(False, "not evaluated (an earlier QP failed)")
            self._memory[node.index] = memory
        return read_status(conic, self._memory[node.index])

    def _level_rows(self, node: QPNode) -> int:
        return sum(self.dims[b.task] for b in node.levels[-1])


def _flat(x: Any) -> np.ndarray:
    return np.asarray(ca.DM(x).full(), float).ravel()
