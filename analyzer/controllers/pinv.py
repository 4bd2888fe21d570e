"""Shared pieces of the pseudo-inverse controllers of Lee 2012 (velocity level, u = dq).

Three groups of small pure functions, used by ``null_space``, ``linear``, ``idv`` and
``continuous_inverse``:

1. Linear algebra: the damped pseudo-inverse ``A^T (A A^T + λ² I)^-1`` computed from one SVD
   (:func:`damped_pinv`, :func:`pinv_pair`) and the prioritized cascade of
   Siciliano–Slotine (Lee 2012 eq. (14)–(16), (23)–(25)) in its recursive form
   (:func:`cascade`, whose level inverse is pluggable: :func:`plain_inverse` or the
   continuous inverse).
2. Stacks during a schedule event: the union of the old and new stacks
   (:func:`union_stack`), the schedule activation of a task (:func:`schedule_activation`),
   the total activation ``h = schedule × state`` (:func:`activations`) and the weights of
   the activation patterns ``prod h prod (1 - h)`` (:func:`subset_weights`).
3. Controller plumbing: option parsing (:func:`setup`), task validation
   (:func:`stack_problem`) and the :class:`~analyzer.controllers.base.StepResult` filling
   (:func:`step_result`).

Units: task Jacobians map dq (rad/s or m/s) to task velocities; every command is a joint
velocity in the model's joint order.

Size: the shared core of four controllers (the three groups above); each group is
small, and keeping them together keeps one formula per equation of Lee 2012.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np

from analyzer.controllers.base import StepInput, StepResult
from analyzer.stack import (
    Stack,
    cached_on_stacks,
    restrict,
    schedule_activation,
    stack_tasks,
    stack_text,
)

K = TypeVar("K")

RCOND = 1e-10
"""Default relative cutoff: singular values ``<= RCOND * scale`` are treated as zero.

``scale`` is the Frobenius norm of the *unprojected* rows of the level (see :func:`cascade`),
so that a level whose projected Jacobian ``J_k N_{k-1}`` is pure round-off (the level lies
in the row space of the higher levels) is recognised as rank-deficient; a cutoff relative to
the projected matrix itself would invert that round-off."""


# --------------------------------------------------------------------------------------
# Options and construction
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PinvOptions:
    """Options common to the pseudo-inverse controllers (``[controller_options]``).

    Attributes:
        damping: damping factor λ of ``J^T (J J^T + λ² I)^-1`` (same unit as the singular
            values of J; 0 = exact Moore–Penrose pseudo-inverse with the ``rcond`` cutoff).
        rcond: relative singular-value cutoff (see :data:`RCOND`).
    """

    damping: float = 0.0
    rcond: float = RCOND


def setup(
    controller: str,
    *,
    nq: int,
    level: str,
    transition: str,
    transitions: Iterable[str],
    options: Mapping[str, Any],
) -> PinvOptions:
    """Validate a pseudo-inverse controller's constructor arguments and parse its options.

    Args:
        controller: the controller's registry name, used in messages.
        nq: number of joints (> 0).
        level: must be ``"velocity"``.
        transition: the case's transition key, must be one of ``transitions``.
        transitions: the transitions the controller supports.
        options: the case's ``[controller_options]``: ``damping`` (>= 0) and ``rcond`` (> 0).

    Returns:
        The parsed options.

    Raises:
        ValueError: naming the offending argument or option and what was expected.
    """
    if int(nq) != nq or nq <= 0:
        raise ValueError(f"{controller}: nq must be a positive integer, got {nq!r}")
    if level != "velocity":
        raise ValueError(f"{controller}: level must be 'velocity', got {level!r}")
    allowed = sorted(transitions)
    if transition not in allowed:
        raise ValueError(f"{controller}: transition must be one of {allowed}, got {transition!r}")
    unknown = sorted(set(options) - {"damping", "rcond"})
    if unknown:
        raise ValueError(
            f"{controller}: unknown option(s) {unknown}; accepted options are 'damping', 'rcond'"
        )
    damping = _number(options.get("damping", 0.0), "damping", controller)
    rcond = _number(options.get("rcond", RCOND), "rcond", controller)
    if damping < 0.0:
        raise ValueError(f"{controller}: option 'damping' must be >= 0, got {damping!r}")
    if rcond <= 0.0:
        raise ValueError(f"{controller}: option 'rcond' must be > 0, got {rcond!r}")
    return PinvOptions(damping=damping, rcond=rcond)


def _number(value: Any, key: str, controller: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise ValueError(f"{controller}: option {key!r} must be a finite number, got {value!r}")
    return float(value)


# --------------------------------------------------------------------------------------
# Pseudo-inverses
# --------------------------------------------------------------------------------------


def pinv_pair(
    A: np.ndarray, damping: float, rcond: float, scale: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(damped, exact) pseudo-inverses of A from a single SVD.

    Singular values ``sigma <= rcond * scale`` get the filter factor 0; the others get
    ``sigma / (sigma² + λ²)`` (damped) and ``1 / sigma`` (exact). ``scale`` defaults to the
    largest singular value of A (numpy's ``pinv(A, rcond)`` convention). With
    ``damping = 0`` both entries are the same array.

    Args:
        A: (m, n) matrix.
        damping: λ >= 0.
        rcond: relative cutoff.
        scale: reference magnitude of the cutoff (None: largest singular value of A).

    Returns:
        The damped and the exact (n, m) pseudo-inverses.
    """
    m, n = A.shape
    if m == 0 or n == 0:
        zero = np.zeros((n, m))
        return zero, zero
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    keep = s > rcond * (s[0] if scale is None else scale)
    inv_s = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    exact = (Vt.T * inv_s) @ U.T
    if damping == 0.0:
        return exact, exact
    damped = (Vt.T * np.where(keep, s / (s * s + damping**2), 0.0)) @ U.T
    return damped, exact


def damped_pinv(
    A: np.ndarray, damping: float = 0.0, rcond: float = RCOND, scale: float | None = None
) -> np.ndarray:
    """Damped pseudo-inverse ``A^T (A A^T + λ² I)^-1`` via the SVD of A.

    With ``damping = 0`` this is the Moore–Penrose pseudo-inverse with the cutoff: singular
    values ``<= rcond * scale`` are treated as zero (``scale`` defaults to the largest
    singular value of A). With ``damping > 0`` the same cutoff is applied to the filter
    ``sigma / (sigma² + λ²)``; the dropped terms are at most ``rcond * scale / λ²``.

    Args:
        A: (m, n) matrix.
        damping: λ >= 0.
        rcond: relative cutoff.
        scale: reference magnitude of the cutoff (None: largest singular value of A).

    Returns:
        (n, m) pseudo-inverse.
    """
    return pinv_pair(np.asarray(A, dtype=float), damping, rcond, scale)[0]


# --------------------------------------------------------------------------------------
# Prioritized cascade
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CascadeLevel:
    """One priority level, its tasks stacked (eq. (4)).

    Attributes:
        names: task names of the level, in row order.
        A: (sum m_i, nq) stacked Jacobian J_k.
        target: (sum m_i,) stacked desired task velocity (Lee's ẋ_k, or the intermediate
            values ẋ_k^i for IDV).
        sizes: number of rows of each task.
        h: activation of each task in [0, 1] (read by the continuous inverse only).
    """

    names: tuple[str, ...]
    A: np.ndarray
    target: np.ndarray
    sizes: tuple[int, ...]
    h: tuple[float, ...]


@dataclass(frozen=True)
class LevelInverse:
    """Generalised inverses of one level's projected Jacobian ``A = J_k N_{k-1}``.

    Attributes:
        damped: (nq, m) inverse mapping the level's residual to the correction of dq
            (damped when ``damping > 0``).
        exact: (nq, m) undamped inverse used in the projector update ``N_k = N_{k-1} - exact A``.
        solves: number of SVD-based pseudo-inverses computed.
    """

    damped: np.ndarray
    exact: np.ndarray
    solves: int


LevelInverseFn = Callable[[np.ndarray, CascadeLevel, PinvOptions, float], LevelInverse]


def plain_inverse(
    A: np.ndarray, level: CascadeLevel, options: PinvOptions, scale: float
) -> LevelInverse:
    """The level inverse of classical prioritized IK: one (damped) pseudo-inverse of A.

    Args:
        A: (m, nq) projected Jacobian ``J_k N_{k-1}``.
        level: the level (unused: classical levels are fully active).
        options: damping and cutoff.
        scale: cutoff reference (Frobenius norm of the unprojected rows).
    """
    damped, exact = pinv_pair(A, options.damping, options.rcond, scale)
    return LevelInverse(damped, exact, 1)


@dataclass(frozen=True)
class CascadeResult:
    """Output of one prioritized cascade.

    Attributes:
        command: dq after the last level (rad/s).
        level_commands: dq after each level (cumulative, highest level first).
        solves: number of SVD-based pseudo-inverses computed.
    """

    command: np.ndarray
    level_commands: tuple[np.ndarray, ...]
    solves: int


def cascade(
    levels: Sequence[CascadeLevel | None],
    nq: int,
    options: PinvOptions,
    level_inverse: LevelInverseFn = plain_inverse,
) -> CascadeResult:
    """Prioritized inverse kinematics over ``levels`` (highest first), recursive form.

    Lee 2012 eq. (23)–(25) (Siciliano–Slotine), written recursively::

        dq_k = dq_{k-1} + (J_k N_{k-1})^+ (x_k - J_k dq_{k-1}),   dq_0 = 0
        N_k  = N_{k-1} - (J_k N_{k-1})^+ (J_k N_{k-1}),            N_0 = I

    which equals eq. (24) because ``N_{k-1} (J_k N_{k-1})^+ = (J_k N_{k-1})^+`` for an
    orthogonal projector ``N_{k-1}``. With ``damping = 0`` the result is the minimum-norm
    lexicographic least-squares solution of the stack. With ``damping > 0`` the correction
    uses the damped inverse while ``N_k`` uses the exact one (Chiaverini's singularity-robust
    scheme), so lower levels still never act on the exact null space of higher ones.

    The cutoff of each level is ``rcond * ||J_k||_F`` (unprojected rows, see :data:`RCOND`).

    Args:
        levels: the levels; ``None`` (or a level without rows) leaves dq and N unchanged but
            still yields an entry in ``level_commands`` (so indices match the stack).
        nq: number of joints.
        options: damping and cutoff.
        level_inverse: inverse of a level's projected Jacobian: :func:`plain_inverse` for
            classical IK, the continuous inverse for ``continuous_inverse``.

    Returns:
        The command, the cumulative command after every level and the SVD count.
    """
    dq = np.zeros(nq)
    N = np.eye(nq)
    after: list[np.ndarray] = []
    solves = 0
    for level in levels:
        if level is not None and level.A.shape[0] > 0:
            J = level.A
            A = J @ N
            inv = level_inverse(A, level, options, float(np.linalg.norm(J)))
            dq = dq + inv.damped @ (level.target - J @ dq)  # Lee 2012 eq. (24)
            N = N - inv.exact @ A  # Lee 2012 eq. (25)
            solves += inv.solves
        after.append(dq)
    return CascadeResult(dq, tuple(after), solves)


# --------------------------------------------------------------------------------------
# Stacks and activations during a schedule event
# --------------------------------------------------------------------------------------


@cached_on_stacks
def reorder_reason(old: Stack, new: Stack) -> str | None:
    """Why ``old -> new`` is not a pure insertion/removal, or None if it is one.

    The tasks present in both stacks must keep their relative priorities (same grouping
    into levels, same order of the levels); anything else is a swap or a reorder.
    """
    common = set(stack_tasks(old)) & set(stack_tasks(new))
    before = [frozenset(level) for level in restrict(old, common)]
    after = [frozenset(level) for level in restrict(new, common)]
    if before == after:
        return None
    return (
        f"the tasks kept by the change {stack_text(old)} -> {stack_text(new)} change their "
        "relative priority (swap/reorder); only insertions and removals are supported"
    )


@cached_on_stacks
def union_stack(old: Stack, new: Stack) -> Stack:
    """The stack run during an insertion/removal event: every task of ``old`` and ``new``.

    Tasks keep their relative order. A level holding tasks present in both stacks (an
    "anchor") is merged with its counterpart: kept tasks, then removed ones (old order),
    then inserted ones (new order). Levels made only of removed tasks sit where they were in
    ``old`` and levels made only of inserted tasks where they are in ``new``; between two
    anchors, **removed levels come before inserted levels** (our decision: neither stack
    orders them, and a task that is leaving keeps the priority it had over the newcomer).

    Raises:
        ValueError: the change is a swap/reorder (see :func:`reorder_reason`).
    """
    reason = reorder_reason(old, new)
    if reason is not None:
        raise ValueError(reason)
    common = set(stack_tasks(old)) & set(stack_tasks(new))
    old_gaps, old_anchors = _split_at_anchors(old, common)
    new_gaps, new_anchors = _split_at_anchors(new, common)
    merged: list[tuple[str, ...]] = []
    for k, gap in enumerate(old_gaps):
        merged.extend(gap)
        merged.extend(new_gaps[k])
        if k < len(old_anchors):
            extra = tuple(n for n in new_anchors[k] if n not in old_anchors[k])
            merged.append(old_anchors[k] + extra)
    return tuple(merged)


def _split_at_anchors(
    stack: Stack, common: set[str]
) -> tuple[list[list[tuple[str, ...]]], list[tuple[str, ...]]]:
    """Levels with common tasks (anchors) and the runs of other levels around them."""
    gaps: list[list[tuple[str, ...]]] = [[]]
    anchors: list[tuple[str, ...]] = []
    for level in stack:
        if any(n in common for n in level):
            anchors.append(level)
            gaps.append([])
        else:
            gaps[-1].append(level)
    return gaps, anchors


def activations(inp: StepInput, stack: Stack) -> dict[str, float]:
    """``h_i = schedule activation × state-driven activation`` of every task of ``stack``.

    The product is clamped to [0, 1] (a state-driven activation slightly outside the
    interval from round-off must not extrapolate the blends).
    """
    return {
        name: _clamp01(schedule_activation(name, inp.old, inp.new, inp.beta))
        * _clamp01(inp.activation_of(name))
        for name in stack_tasks(stack)
    }


def _clamp01(x: float) -> float:
    return min(max(float(x), 0.0), 1.0)


def subset_weights(h: Mapping[K, float]) -> list[tuple[frozenset[K], float]]:
    """The subsets P of the keys of ``h`` with a non-zero weight, and their weights.

    ``w_P = prod_{i in P} h_i prod_{i not in P} (1 - h_i)`` (Lee 2012 eq. (I.7), Mansard–
    Khatib 2008): the weights of the blend over which tasks are present, summing to 1.
    Keys with ``h = 1`` are in every returned subset and keys with ``h = 0`` in none
    (the other subsets have weight exactly 0), so ``2^p`` subsets are returned for ``p``
    partially active keys (``0 < h < 1``).
    """
    full = frozenset(k for k, v in h.items() if v >= 1.0)
    partial = [k for k, v in h.items() if 0.0 < v < 1.0]
    out: list[tuple[frozenset[K], float]] = []
    for mask in range(1 << len(partial)):
        chosen = frozenset(k for j, k in enumerate(partial) if mask >> j & 1)
        weight = 1.0
        for k in partial:
            weight *= h[k] if k in chosen else 1.0 - h[k]
        out.append((full | chosen, weight))
    return out


@cached_on_stacks
def new_level_positions(new: Stack, stack: Stack) -> tuple[int, ...]:
    """For each level of ``new``, the index of the level of ``stack`` that holds it.

    ``stack`` is ``new`` itself or the union stack; every level of ``new`` lies inside one
    level of the union (see :func:`union_stack`).
    """
    where = {name: i for i, level in enumerate(stack) for name in level}
    return tuple(where[level[0]] for level in new if level)


# --------------------------------------------------------------------------------------
# Task rows and step results
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StackProblem:
    """The equality tasks of a stack, ready for the cascades.

    Attributes:
        stack: the stack (levels of task names, highest first).
        J: (m_i, nq) Jacobian of each task.
        xdot: (m_i,) desired velocity of each task.
        h: activation of each task in [0, 1].
    """

    stack: Stack
    J: Mapping[str, np.ndarray]
    xdot: Mapping[str, np.ndarray]
    h: Mapping[str, float]

    def levels(
        self, included: Iterable[str], targets: Mapping[str, np.ndarray] | None = None
    ) -> tuple[CascadeLevel | None, ...]:
        """The cascade levels restricted to ``included`` tasks (one entry per stack level).

        Args:
            included: the task names to keep.
            targets: desired values to use instead of ``xdot`` (IDV intermediate values).
        """
        keep = set(included)
        goal = self.xdot if targets is None else targets
        out: list[CascadeLevel | None] = []
        for level in self.stack:
            names = tuple(n for n in level if n in keep)
            out.append(
                CascadeLevel(
                    names,
                    np.vstack([self.J[n] for n in names]),
                    np.concatenate([goal[n] for n in names]),
                    tuple(int(self.J[n].shape[0]) for n in names),
                    tuple(self.h[n] for n in names),
                )
                if names
                else None
            )
        return tuple(out)


def stack_problem(
    inp: StepInput, stack: Stack, h: Mapping[str, float], nq: int, controller: str
) -> StackProblem:
    """Collect and validate the rows of every task of ``stack``.

    Raises:
        ValueError: a task is missing from ``inp.tasks``, is an inequality task (the Lee
            controllers accept equality tasks only), or its Jacobian is not (m, nq).
    """
    J: dict[str, np.ndarray] = {}
    xdot: dict[str, np.ndarray] = {}
    for name in stack_tasks(stack):
        rows = inp.tasks.get(name)
        if rows is None:
            raise ValueError(f"{controller}: task {name!r} of the stack has no evaluated rows")
        if not rows.equality:
            raise ValueError(
                f"{controller}: task {name!r} is an inequality task; this controller accepts "
                "equality tasks only (lower == upper)"
            )
        A = np.asarray(rows.A, dtype=float)
        if A.ndim != 2 or A.shape[1] != nq or rows.desired.shape != (A.shape[0],):
            raise ValueError(
                f"{controller}: task {name!r} has A of shape {A.shape} and desired value of "
                f"shape {rows.desired.shape}; expected (m, {nq}) and (m,)"
            )
        J[name] = A
        xdot[name] = np.asarray(rows.desired, dtype=float)
    return StackProblem(stack, J, xdot, dict(h))


def step_result(
    command: np.ndarray,
    level_commands: Sequence[np.ndarray],
    qp_count: int,
    extras: Mapping[str, Any],
) -> StepResult:
    """A :class:`StepResult` with ``found = False`` when the command is not finite."""
    ok = bool(np.all(np.isfinite(command)))
    return StepResult(
        command=command,
        found=ok,
        status="ok" if ok else "non-finite command",
        qp_count=qp_count,
        level_commands=tuple(level_commands),
        extras=dict(extras),
    )


def failed_result(nq: int, exc: Exception) -> StepResult:
    """The result of a step whose linear algebra failed (e.g. SVD on non-finite rows)."""
    return StepResult(
        command=np.full(nq, np.nan), found=False, status=f"linear algebra failed: {exc}"
    )


class PinvController:
    """What the Lee 2012 pseudo-inverse controllers share: velocity level, equality tasks,
    the constructor contract of :class:`~analyzer.controllers.base.Controller` and option
    parsing by :func:`setup`. Subclasses set ``name`` and ``transitions`` and write ``step``.
    """

    name: ClassVar[str]
    levels: ClassVar[frozenset[str]] = frozenset({"velocity"})
    transitions: ClassVar[frozenset[str]]
    equality_only: ClassVar[bool] = True

    def __init__(self, *, nq: int, level: str, transition: str, **options: Any) -> None:
        """Validate the arguments (ValueError naming the offending one) and parse options."""
        self.nq = int(nq)
        self.options = setup(
            self.name,
            nq=nq,
            level=level,
            transition=transition,
            transitions=self.transitions,
            options=options,
        )

    @classmethod
    def unsupported_event(cls, old: Stack, new: Stack, transition: str) -> str | None:
        """None: every stack change is supported unless a subclass says otherwise."""
        return None

    def event_problem(self, inp: StepInput) -> tuple[Stack, StackProblem]:
        """The stack of the current event (the union of old and new during an insertion or
        removal, ``new`` otherwise) and its problem with every task's activation."""
        stack = inp.new if inp.old == inp.new else union_stack(inp.old, inp.new)
        return stack, stack_problem(inp, stack, activations(inp, stack), self.nq, self.name)
