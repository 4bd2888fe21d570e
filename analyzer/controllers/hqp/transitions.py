"""From the nominal stacks, β and the activations to the set of cascades (Kim 2019 Sec. III).

Notation: S a stack, u*_S its plain cascade's solution (every level minimises its slack
only, the last one adds the damping ``ε‖D u + e‖²``, see :mod:`.cascade`). A transition
builds a final cascade C whose rows are the tasks of old ∪ new, each with a *role*:

=========  ====================================  =====================  ====================
role       bounds in C (Kim eq. (11))            at β = 0               at β = 1
=========  ====================================  =====================  ====================
keep       [l, u]                                full                   full
arrive     β [l, u] + (1 − β) A u*_old(β)        pinned to u*_old       full
leave      (1 − β) [l, u] + β A u*_new(β)        full                   pinned to u*_new
pin        A ((1 − β) u*_old(β) + β u*_new(β))   pinned to u*_old       pinned to u*_new
=========  ====================================  =====================  ====================

u*_old(β) / u*_new(β) are the two reference cascades (the paper's q*_{12i} / q*_{21i}):
the old stack with its leaving rows scaled by (1 − β) and the new stack with its arriving
rows scaled by β (no offsets, as eq. (14)–(15)); they equal u*_old at β = 0 and u*_new at
β = 1. Inserted tasks arrive, removed tasks leave, and the others keep, unless the event
reorders them (a swap, a non-consecutive swap, a cyclic reorder, several at once). Two
constructions of C exist for those, ``controller_options.swap``:

* ``"paper"`` (default, Kim eq. (13), (17)): C keeps the **old** level order, removed tasks
  in their old levels; inserted tasks are placed as low as the new order allows (right
  above their first inferior that is full at β = 1), so that a replaced task stays above
  the replacing one (eq. (13)). A kept task that *sinks* (some task that was below it, or
  an old mate, ends above it) leaves; one that only *rises* arrives. For the swap
  T1 ≺ T2 → T2 ≺ T1 this is eq. (17) exactly: T1 (leave) in the earlier QP with bounds
  (1 − β) b1 + β J1 q*_{21i}, then T2 (arrive) with β b2 + (1 − β) J2 q*_{12i}.
* ``"new_order"`` (the construction before issue 15): the same roles mirrored (a task that
  rises arrives, one that only sinks leaves) and C in the **new** level order, removed
  tasks placed as high as their old order allows. Same bounds as eq. (17) for a swap, but
  solved with T2 first, which moves the middle of a swap (not its ends); kept as an
  option for comparison (scripts/swap_constructions.py runs both on the shipped swap
  cases, results/swap_constructions/SWAP.md).

Both give the same plans, up to the order of the blocks inside a level, for every event
that does not reorder kept tasks (insertions, removals, replacements; tested over every
event of up to three tasks), and both are exact at β = 0 and β = 1 for every event of up
to four tasks (22350 pairs of stacks; tested for ``"paper"``, checked once for
``"new_order"``).

Paper decisions (where Kim 2019 Sec. III leaves the general case open):

* one progress β for all moved tasks: β1 = 1 − β for the task that leaves its place, β2 = β
  for the one that takes it (Fig. 3 uses two monotone profiles; we use one profile and its
  complement, which meet the paper's endpoint values β1 = 0, β2 = 1 at the end).
* eq. (17) offsets T1 by q*_{21i} and T2 by q*_{12i}, q*_{12i} the old order with T1 scaled
  by β1 and q*_{21i} the new order with T2 scaled by β2, taken as written. Levels below the
  pair are part of both references (the two-task formula has none).
* the paper's last QP minimises ‖w‖ alone; ours adds the damping ε ‖D u + e − t‖²
  (:mod:`.plan`). When an endpoint stack's last level is pinned in C (a swap of the last
  two levels: at β = 0 T2 is pinned to q*_{12i}, at β = 1 T1 to q*_{21i}), the damping
  targets that endpoint's reference, t = (1 − β) (D u*_old + e) + β (D u*_new + e);
  this makes eq. (17)'s last QP unique and exact at both ends (E2 (b) below).
* non-consecutive swaps, cyclic reorders and simultaneous events follow the same principle
  (old order kept, moved tasks blended towards the other order's β-scaled reference). A
  task that both rises and sinks (T3 in T1 ≺ T3 ≺ T2 → T2 ≺ T3 ≺ T1) leaves: in the old
  order it sits above a task (T2) that must be solved before it at β = 1, so it can only
  be pinned there. A rising task with an old mate that is full at β = 0 is kept (a pinned
  row next to a full mate would not reproduce the old stack, E1).

Endpoint lemma (why β = 0 gives u*_old and β = 1 gives u*_new exactly). Let S be the stack
of the endpoint, and call a row *pinned* when its bounds are ``A u*_S`` (a one-sided row
``A u >= A u*_S`` also qualifies: any extra constraint satisfied by u*_S with zero slack).
Suppose that at this endpoint

  E1. every full task X of C has all tasks S ranks above X in earlier levels of C (or
      pinned in X's level), and each S-level mate of X full in X's level or pinned in an
      earlier one; every row of C that is not an S task is pinned;
  E2. either (a) the last level L of S is full in C's last level and C damps towards 0 as
      S does, or (b) no task of L is full anywhere, and C damps towards the reference,
      ``t = D u*_S + e`` ("prox"); C's last level may then hold full rows (E1 makes them
      the tasks, or some of the tasks, of one pure level j of S).

Then the solution of C is u*_S. Proof by induction over C's levels: the feasible set of a
level of C is contained in the one S's level of the same task sees (E1: all of its
S-superiors are constrained at least as tightly, by their S-slacks or by pins), and it
contains u*_S (pins are satisfied by u*_S). A pure level's least slack is unique, so over
the subset it is attained at u*_S and equals S's; pinned rows have slack 0 at u*_S. At the
last level, in case (a) u*_S minimises ``‖w_L‖² + ε‖D u + e‖²`` over a superset and is
feasible, hence optimal, and unique by strict convexity. In case (b) every term is
minimal at u*_S: pinned rows and the prox term are 0 there; the full rows' slack is, over
the feasible set F of C's last level, at least S's least slack of level j (F is contained
in the set S's level j sees, the pinned mates' slacks are fixed on F), which u*_S attains;
so u*_S is a minimiser, unique because ε‖D (u − u*_S)‖² is strictly convex (D = I or M). □

The damping of S's last level is what makes E2 necessary: that slack is damped, not least,
so L may not be solved in a pure level of C (nor as a full row of a prox-damped level).
When the roles would leave L full in a pure level, L's tasks are pinned at that endpoint,
i.e. the last level transitions too ("keep" → "arrive" at β = 0 or "leave" at β = 1,
"leave"/"arrive" → "pin"). ``"new_order"`` also pins the rows that would be full in C's
last level in case (b) (a floating-point precaution of that construction: re-minimising
such a row in the last level, whose only curvature in the free directions is ε, was
measured before issue 15 to move u by 1e-6); ``"paper"`` keeps them full, as eq. (17)
does, and its endpoints reproduce both stacks to 1e-8 in the tests (random conflicting
stacks with inequalities, velocity and torque level, qpOASES). Every level but the last
minimises its slack alone (plus the solver's tiny proximal term, see :mod:`.solvers`).
:func:`endpoint_violation` checks E1/E2 on any construction.

QP counts (k = 1-based level; the old stack, the new stack and C share the levels above
the first changed one, which are solved once):

* insertion at level k of a stack that becomes n levels: 2n − k (old below the prefix:
  n − k, C: n − k + 1). Below a non-empty stack (k = n > 1) it costs n + 1: the old last
  level must arrive too (E2). Removal: the same with n the old size.
* replacement of level k of N levels: 3N − 2k + 3 (both references run from level k, C
  holds the removed and the new task as two levels); for two tasks (N = k = 1) this is
  the paper's "four". Paper decision: the paper's general count 2n − k + 1 contradicts its
  own two-task example when n = N (it gives 2). Read with n = N + 1 (the tasks of eq. (16),
  the replaced and the replacing one) it equals ours when the replaced task is the lowest
  (k = N). With N − k levels below the replaced task both references must contain them,
  else the rows pinned at one endpoint carry the offset of a truncated cascade and that
  endpoint is off; this costs N − k QPs more than the formula. Eq. (16) is garbled (both
  offsets read q*_{ki}); as in eq. (13) we offset the removed task by the new-stack
  reference and the inserted task by the old-stack one.
* swap of levels k and k + 1 of n: 3n − 2k + 2, the paper's count (6 for two tasks), in
  both constructions: the prefix k − 1, then n − k + 1 levels each for q*_{12i}, q*_{21i}
  and C. For a swap of the last two levels both references also serve as the damping
  target of C (E2 (b) at both ends).
* non-consecutive swaps, cyclic reorders and several simultaneous events use the same
  rule; the count is |prefix| + |old below it| + |new below it| + |C below it|, without
  the references that no row and no damping target uses.
* these counts solve every reference in full, as the paper does. A reference enters C
  only through ``A_X u*_ref`` of C's offset rows and through damping targets; for an
  equality task X that value is fixed at X's own level of the reference, so the engine
  stops a reference after the deepest such level (:func:`.cascade.solved_levels`): a
  swap of equality levels k, k + 1 of n then costs n + 4 (7 instead of 9 for k = 1 of
  n = 3; unchanged for the last two levels, whose references are damping targets), in
  both constructions (the moved tasks sit at level k + 1 of the reference they are offset
  by). Insertions and replacements are unchanged (the offset task is not in the reference
  it is offset by).

State-driven activations (joint-limit buffer, distance, manipulability) act on tasks that
stay in the stack. A task T with 0 < h < 1 is inserted with weight h relative to the same
cascade without T (Kim eq. (11) with β = h): for the set P of partial tasks, every subset
Q ⊆ P gets its own copy of the cascades with the tasks of Q inserted, each T blended
towards the copy for Q \\ {T}; by the lemma h_T = 0 reproduces the construction without T
whatever the other activations, so the plan can drop T there without a jump, and at h = 1
T is a plain row (no extra QPs). A partial task alone below every other level is handled
like a scheduled insertion at the bottom (the level above it is blended too, prox damping
of the last level); the nested case where that level holds another partial task would
need two blends of one row and is rejected as unsupported rather than approximated.
During a schedule event, state-driven tasks of both stacks that keep their priority are
inserted on top of the event's construction (built without them), also at h = 1, so that
their activation stays continuous; a partial task that the event moves is unsupported.
State-driven tasks that the event inserts, removes or moves while fully active enter the
event's construction as ordinary tasks (present iff h > 0).

Size: one construction (Kim 2019 Sec. III: roles, the last-level rule, the layout of C,
eq. (13)-(17), partial state-driven tasks, the endpoint check) whose steps refer to each
other; split up, a reader would follow one derivation across files.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from itertools import combinations

from analyzer.controllers.hqp.plan import (
    ZERO,
    Block,
    CascadeSpec,
    Offset,
    Plan,
    complement,
    weight,
)
from analyzer.stack import Stack, level_of, restrict, stack_tasks

BETA = "beta"
OLD = "old"
NEW = "new"
FINAL = "final"
KEEP, ARRIVE, LEAVE, PIN = "keep", "arrive", "leave", "pin"
FULL_AT_START = frozenset({KEEP, LEAVE})
FULL_AT_END = frozenset({KEEP, ARRIVE})
PAPER, NEW_ORDER = "paper", "new_order"
SWAPS = (PAPER, NEW_ORDER)
"""Values of ``controller_options.swap``: C in the old level order (Kim eq. (17), default) or
in the new one (the construction before issue 15)."""


class UnsupportedTransitionError(ValueError):
    """The requested change of stack has no construction with exact endpoints here."""


def activation_weight(task: str) -> str:
    """Name of the weight parameter carrying the state-driven activation of ``task``."""
    return f"h:{task}"


def _sign(x: int) -> int:
    return (x > 0) - (x < 0)


# --------------------------------------------------------------------------- roles


def schedule_roles(old: Stack, new: Stack, swap: str = PAPER) -> dict[str, str]:
    """Role of every task of old ∪ new before the last-level rule (see module docstring).

    A kept task *rises* if some kept task that was strictly above it is now at or below its
    level, or a mate of its old level is now strictly below it; it *sinks* in the mirrored
    case. Inserted tasks arrive, removed tasks leave.

    ``swap = "paper"`` (C in the old order): sinking tasks leave; tasks that only rise
    arrive, unless their old level also holds a task that is full at β = 0 (a pinned row
    next to a full mate of the same level would not reproduce the old stack, see E1), in
    which case they are kept. ``swap = "new_order"`` (C in the new order), the mirror image:
    rising tasks arrive; tasks that only sink leave, unless their new level also holds a
    task that is full at β = 1, in which case they are kept.
    """
    lo, ln = level_of(old), level_of(new)
    kept = [t for t in stack_tasks(new) if t in lo]

    def rises(t: str) -> bool:
        return any(
            (lo[y] < lo[t] and ln[y] >= ln[t]) or (lo[y] == lo[t] and ln[y] > ln[t])
            for y in kept
            if y != t
        )

    def sinks(t: str) -> bool:
        return any(
            (lo[y] > lo[t] and ln[y] <= ln[t]) or (lo[y] == lo[t] and ln[y] < ln[t])
            for y in kept
            if y != t
        )

    roles = {t: ARRIVE for t in stack_tasks(new) if t not in lo}
    roles.update({t: LEAVE for t in stack_tasks(old) if t not in ln})
    if swap == NEW_ORDER:
        for t in kept:
            roles[t] = ARRIVE if rises(t) else LEAVE if sinks(t) else KEEP
        return _keep_in_shared_levels(roles, new, LEAVE, lo)
    for t in kept:
        roles[t] = LEAVE if sinks(t) else ARRIVE if rises(t) else KEEP
    return _keep_in_shared_levels(roles, old, ARRIVE, ln)


def _keep_in_shared_levels(
    roles: dict[str, str], levels: Stack, moved: str, present: Mapping[str, int]
) -> dict[str, str]:
    """In every level of ``levels`` that holds a task whose role is not ``moved``, the
    tasks of role ``moved`` that are in ``present`` (the other stack) keep their rows
    (role KEEP); ``roles`` is updated and returned."""
    for level in levels:
        if any(roles[t] != moved for t in level):
            roles.update({t: KEEP for t in level if roles[t] == moved and t in present})
    return roles


def final_layout(
    old: Stack, new: Stack, roles: Mapping[str, str], swap: str = PAPER
) -> list[list[str]]:
    """Levels of the final cascade C (``swap``: ``"paper"`` old order, ``"new_order"`` new).

    ``"paper"`` (Kim eq. (13), (17)): the old stack's levels, removed tasks included, plus the
    inserted tasks. An inserted task joins the level of its new mates that are full at β = 1
    when they share one level of C; otherwise the inserted tasks of one new level form their
    own level, placed right above the first level holding a task that is below them in the
    new stack and full at β = 1, i.e. as low as the new order allows (eq. (13) puts the
    replaced task above the replacing one). Paper decision: the paper places only the two
    tasks of eq. (11)/(13)/(17); this placement is the one that keeps eq. (13) for
    replacements at any level and leaves the old stack's levels untouched.

    ``"new_order"``: the new stack's levels plus the removed tasks, mirrored: a removed task
    joins the level of its old mates that are full at β = 0 (they share one new level, else
    one of them would rise); without such mates the removed tasks of one old level form their
    own level, placed right below the last level holding a task that was above them (or an
    old mate), as high as the old order allows.

    Raises:
        UnsupportedTransitionError: a moved-in task cannot be placed between its superiors
            and its inferiors that are full at the endpoint where it is full.
    """
    if swap == NEW_ORDER:
        return _merged_layout(new, old, roles, FULL_AT_START, high=True)
    return _merged_layout(old, new, roles, FULL_AT_END, high=False)


def _merged_layout(
    base: Stack, other: Stack, roles: Mapping[str, str], full: frozenset[str], *, high: bool
) -> list[list[str]]:
    """``base``'s levels plus the tasks of ``other`` that ``base`` lacks (see final_layout).

    ``full``: the roles that are full at ``other``'s endpoint; ``high``: place a group of
    missing tasks as high as ``other``'s order allows (else as low).
    """
    rank_base, rank = level_of(base), level_of(other)
    levels = [list(level) for level in base]
    for j, other_level in enumerate(other):
        missing = [t for t in other_level if t not in rank_base]
        if not missing:
            continue
        mates = {t for t in other_level if t in rank_base and roles[t] in full}
        where = {i for i, level in enumerate(levels) for t in level if t in mates}
        if len(where) == 1:
            levels[where.pop()].extend(missing)
            continue
        above = [i for i, level in enumerate(levels) for t in level if rank.get(t, j + 1) <= j]
        below = [
            i
            for i, level in enumerate(levels)
            for t in level
            if rank.get(t, -1) > j and roles[t] in full
        ]
        first, last = min(below, default=len(levels)), max(above, default=-1) + 1
        if first < last:
            raise UnsupportedTransitionError(
                f"task(s) {missing} cannot be placed below their superiors and above their "
                "full inferiors"
            )
        levels.insert(last if high else first, missing)
    return levels


def last_level_rule(
    old: Stack,
    new: Stack,
    levels: list[list[str]],
    roles: dict[str, str],
    swap: str = PAPER,
) -> tuple[bool, bool]:
    """Apply E2 (module docstring) in place to ``roles``; return (zero target at β = 0, at 1).

    At each endpoint, either the last level of that endpoint's stack is full in C's last
    level (target: damping towards 0, as in the plain cascade), or it is pinned (target: prox
    towards the reference, E2 (b)). A full task of the stack's last level anywhere else is
    pinned at that endpoint ("keep" -> "arrive"/"leave", "leave"/"arrive" -> "pin").
    ``swap = "new_order"`` also pins, in case (b), every task that would be full in C's last
    level at that endpoint (the construction before issue 15, see the module docstring);
    ``"paper"`` leaves them full, as eq. (17) does.
    """
    where = level_of(levels)
    last = len(levels) - 1

    def endpoint(stack: Stack, full: frozenset[str], pin_as: Mapping[str, str]) -> bool:
        tail = stack[-1] if stack else ()
        full_tail = [t for t in tail if roles[t] in full]
        if (
            full_tail
            and all(where[t] == last for t in full_tail)
            and all(where[t] < last for t in tail if roles[t] not in full)
        ):
            return True
        bottom = levels[last] if swap == NEW_ORDER else []
        for t in [*full_tail, *bottom]:
            if roles[t] in full:
                roles[t] = pin_as[roles[t]]
        return False

    zero_start = endpoint(old, FULL_AT_START, {KEEP: ARRIVE, LEAVE: PIN})
    zero_end = endpoint(new, FULL_AT_END, {KEEP: LEAVE, ARRIVE: PIN})
    return zero_start, zero_end


# --------------------------------------------------------------------------- blocks

_C_BLOCK = {
    KEEP: lambda t: Block(t),
    ARRIVE: lambda t: Block(t, weight(BETA), ((complement(BETA), OLD),)),
    LEAVE: lambda t: Block(t, complement(BETA), ((weight(BETA), NEW),)),
    PIN: lambda t: Block(t, ZERO, ((complement(BETA), OLD), (weight(BETA), NEW))),
}


def _reference_block(task: str, role: str, side: str) -> Block:
    """A task's block in the old (``side=OLD``) or new reference cascade (eq. (14)–(15))."""
    if side == OLD and role in (LEAVE, PIN):
        return Block(task, complement(BETA))
    if side == NEW and role in (ARRIVE, PIN):
        return Block(task, weight(BETA))
    return Block(task)


def _cascade(name: str, levels: Iterable[Iterable[Block]], target=()) -> CascadeSpec:
    return CascadeSpec(name, tuple(tuple(level) for level in levels), tuple(target))


def plain_cascade(name: str, stack: Stack) -> CascadeSpec:
    """The plain cascade of ``stack`` (Kim eq. (5)/(8)): every row is its task."""
    return _cascade(name, ([Block(t) for t in level] for level in stack))


@dataclass(frozen=True)
class EventConstruction:
    """The construction of one schedule event, before state-driven insertions.

    Attributes:
        old, new: the stacks of the event (tasks absent at this step removed).
        roles: role of every task of old ∪ new (after the last-level rule).
        layout_roles: the roles the layout was computed with (before that rule).
        layout: levels (task names) of the final cascade C.
        cascades: the cascades, references first, C (named ``final``) last.
        swap: the construction, ``"paper"`` or ``"new_order"`` (:data:`SWAPS`).
    """

    old: Stack
    new: Stack
    roles: Mapping[str, str]
    layout_roles: Mapping[str, str]
    layout: tuple[tuple[str, ...], ...]
    cascades: tuple[CascadeSpec, ...]
    swap: str = PAPER


def check_swap(swap: str) -> str:
    """``swap`` if it names a construction of :data:`SWAPS`.

    Raises:
        ValueError: naming the option ``swap`` and the allowed values.
    """
    if swap not in SWAPS:
        raise ValueError(f"option 'swap': expected one of {sorted(SWAPS)}, got {swap!r}")
    return swap


def event_construction(old: Stack, new: Stack, swap: str = PAPER) -> EventConstruction:
    """Roles, layout and cascades of the event ``old -> new`` (see module docstring).

    Args:
        old, new: the stacks of the event.
        swap: ``"paper"`` (C in the old order, Kim eq. (17)) or ``"new_order"``.

    Raises:
        UnsupportedTransitionError: no construction satisfying E1/E2 was found.
        ValueError: ``swap`` is not one of :data:`SWAPS`.
    """
    check_swap(swap)
    layout_roles = schedule_roles(old, new, swap)
    layout = final_layout(old, new, layout_roles, swap)
    roles = dict(layout_roles)
    zero_start, zero_end = last_level_rule(old, new, layout, roles, swap)
    target: list[Offset] = []
    if not zero_start:
        target.append((complement(BETA), OLD))
    if not zero_end:
        target.append((weight(BETA), NEW))
    final = _cascade(FINAL, ([_C_BLOCK[roles[t]](t) for t in level] for level in layout), target)
    refs = final.references()
    cascades = [
        _cascade(side, ([_reference_block(t, roles[t], side) for t in level] for level in stack))
        for side, stack in ((OLD, old), (NEW, new))
        if side in refs
    ]
    construction = EventConstruction(
        old, new, roles, layout_roles, tuple(map(tuple, layout)), (*cascades, final), swap
    )
    for beta, stack, ref in ((0.0, old, OLD), (1.0, new, NEW)):
        reason = endpoint_violation(final, stack, {BETA: beta}, ref)
        if reason:
            raise UnsupportedTransitionError(f"at beta = {beta:g}: {reason}")
    return construction


# --------------------------------------------------------------------------- endpoint check


def endpoint_violation(
    cascade: CascadeSpec, stack: Stack, weights: Mapping[str, float], exact: str
) -> str | None:
    """Why ``cascade`` would not reproduce ``stack``'s solution at ``weights``, or None.

    Checks conditions E1 and E2 of the module docstring, where ``exact`` is the name of the
    cascade whose solution equals u*_stack at these weights (the pinning reference).
    """
    state: dict[str, str] = {}
    where: dict[str, int] = {}
    for i, level in enumerate(cascade.levels):
        for block in level:
            sigma = block.sigma.value(weights)
            offsets: dict[str, float] = {}
            for coef, name in block.offsets:
                offsets[name] = offsets.get(name, 0.0) + coef.value(weights)
            if abs(sigma - 1.0) < 1e-12 and all(abs(c) < 1e-12 for c in offsets.values()):
                state[block.task] = "full"
            elif (
                abs(sigma) < 1e-12
                and all(abs(c - (name == exact)) < 1e-12 for name, c in offsets.items())
                and exact in offsets
            ):
                state[block.task] = "pinned"
            else:
                return f"task {block.task!r} is neither full nor pinned to {exact!r}"
            where[block.task] = i
    rank = level_of(stack)
    for task in where:
        if task not in rank and state[task] != "pinned":
            return f"task {task!r} is not in the stack but is not pinned"
    for task in rank:
        if task not in where:
            return f"task {task!r} of the stack is missing"
    for x, c in where.items():
        if state[x] != "full":
            continue
        for y, r in rank.items():
            if y == x:
                continue
            if r < rank[x] and not (where[y] < c or (where[y] == c and state[y] == "pinned")):
                return f"task {y!r} ranks above {x!r} but is not solved before it"
            if r == rank[x] and not (
                (where[y] == c and state[y] == "full") or (where[y] < c and state[y] == "pinned")
            ):
                return f"task {y!r} shares a level with {x!r} but is not solved with it"
    prox = {name: 0.0 for _, name in cascade.target}
    for coef, name in cascade.target:
        prox[name] += coef.value(weights)
    toward_zero = all(abs(c) < 1e-12 for c in prox.values())
    toward_exact = abs(prox.get(exact, 0.0) - 1.0) < 1e-12 and all(
        abs(c) < 1e-12 for n, c in prox.items() if n != exact
    )
    if not stack:
        return None if toward_zero or toward_exact else "damping target is not exact"
    tail_full = [t for t in stack[-1] if state[t] == "full"]
    last = len(cascade.levels) - 1
    if tail_full:
        if any(where[t] != last for t in tail_full):
            return "the stack's last level is solved in a pure (undamped) level"
        return None if toward_zero else "damping target is not the plain one"
    # E2 (b): full rows of C's last level are tasks of one pure level of the stack (E1 above)
    return None if toward_exact else "damping target is not the reference solution"


# --------------------------------------------------------------------------- state-driven


def _subset_name(base: str, subset: frozenset[str]) -> str:
    return base if not subset else f"{base}[{','.join(sorted(subset))}]"


def _in_place(task: str, old: Stack, new: Stack) -> bool:
    lo, ln = level_of(old), level_of(new)
    return all(
        _sign(lo[y] - lo[task]) == _sign(ln[y] - ln[task]) for y in lo if y in ln and y != task
    )


def _insert_levels(
    base_levels: tuple[tuple[Block, ...], ...],
    layout: list[list[str]],
    blocks: Mapping[str, Block],
) -> list[list[Block]]:
    """Blocks laid out as ``layout``: base tasks from ``base_levels``, others from ``blocks``."""
    base = {b.task: b for level in base_levels for b in level}
    return [[base.get(t) or blocks[t] for t in level] for level in layout]


def _with_state_tasks(
    cascade: CascadeSpec,
    layout: list[list[str]],
    subset: frozenset[str],
    full: frozenset[str],
    names: Mapping[str, str],
) -> CascadeSpec:
    """Copy of ``cascade`` for the subset ``subset`` of partial tasks (module docstring).

    ``layout`` is the level layout with every task of ``subset`` ∪ ``full`` included;
    ``names`` maps base cascade names to their copies for this subset.

    Raises:
        UnsupportedTransitionError: a block would need two blends (nested bottom insertions).
    """
    name = _subset_name(cascade.name, subset)
    inserted = {t: Block(t) for t in full}
    for t in subset:
        reference = _subset_name(cascade.name, subset - {t})
        inserted[t] = Block(t).blended(activation_weight(t), reference)
    base_levels = tuple(tuple(b.renamed(names) for b in level) for level in cascade.levels)
    levels = _insert_levels(base_levels, layout, inserted)
    target = tuple((c, names.get(n, n)) for c, n in cascade.target)
    bottom = levels[-1][0].task if len(levels) > 1 and len(levels[-1]) == 1 else None
    if bottom in subset:
        above = levels[-2]
        if any(b.task in subset for b in above):
            raise UnsupportedTransitionError(
                f"partial task {bottom!r} is alone below another partial task's level"
            )
        reference = _subset_name(cascade.name, subset - {bottom})
        levels[-2] = [b.blended(activation_weight(bottom), reference) for b in above]
        target = ((complement(activation_weight(bottom)), reference),)
    return _cascade(name, levels, target)


def _layouts(
    construction: EventConstruction, old: Stack, new: Stack, present: frozenset[str]
) -> dict[str, list[list[str]]]:
    """Level layouts of the old reference, new reference and C with ``present`` tasks."""
    roles = {**construction.layout_roles, **{t: KEEP for t in present}}
    old_q, new_q = restrict(old, set(construction.roles) | present), restrict(new, roles)
    layout = final_layout(old_q, new_q, roles, construction.swap)
    base = set(construction.roles)
    if [[t for t in level if t in base] for level in layout if set(level) & base] != [
        list(level) for level in construction.layout
    ]:
        raise UnsupportedTransitionError("state-driven tasks reorder the event's levels")
    return {OLD: [list(v) for v in old_q], NEW: [list(v) for v in new_q], FINAL: layout}


def build_plan(
    old: Stack,
    new: Stack,
    *,
    in_transition: bool,
    partial: Iterable[str] = (),
    state_full: Iterable[str] = (),
    swap: str = PAPER,
) -> Plan:
    """The plan of one step.

    Args:
        old, new: nominal stacks restricted to the tasks present at this step (activation > 0).
        in_transition: True to build the schedule event ``old -> new`` (transition "hqp"
            while 0 <= β < 1 and the stacks differ); False solves the plain cascade of ``new``.
        partial: state-driven tasks of both stacks with 0 < h < 1.
        state_full: state-driven tasks of both stacks with h = 1 (inserted on top of the
            event's construction during an event, plain rows otherwise).
        swap: the event's construction, ``"paper"`` (C in the old level order, Kim eq.
            (17), the default) or ``"new_order"`` (see the module docstring).

    Returns:
        The plan; the weight vector order is ``beta`` (if in transition) then one
        ``h:<task>`` per partial task, sorted by task name.

    Raises:
        UnsupportedTransitionError: the event or the activations have no exact construction here.
        ValueError: ``swap`` is not one of :data:`SWAPS`.
    """
    check_swap(swap)
    partial = frozenset(partial)
    state_full = frozenset(
        t for t in state_full if in_transition and _in_place(t, old, new)
    )  # a fully active task that the event moves is an ordinary task of the event
    outer = partial | state_full
    for t in sorted(outer):
        if in_transition and not _in_place(t, old, new):
            raise UnsupportedTransitionError(f"state-driven task {t!r} moves in the event")
    base_old = restrict(old, set(stack_tasks(old)) - outer)
    base_new = restrict(new, set(stack_tasks(new)) - outer)
    if in_transition and base_old != base_new:
        construction = event_construction(base_old, base_new, swap)
    else:
        roles = {t: KEEP for t in stack_tasks(base_new)}
        layout = tuple(base_new)
        cascades = (plain_cascade(FINAL, base_new),)
        construction = EventConstruction(base_new, base_new, roles, roles, layout, cascades, swap)
        old = new
    cascades: list[CascadeSpec] = []
    for size in range(len(partial) + 1):
        for subset in map(frozenset, combinations(sorted(partial), size)):
            present = subset | state_full
            layouts = _layouts(construction, old, new, present)
            names = {c.name: _subset_name(c.name, subset) for c in construction.cascades}
            cascades.extend(
                _with_state_tasks(c, layouts[c.name], subset, state_full, names)
                for c in construction.cascades
            )
    output = _subset_name(FINAL, partial)
    weights = ((BETA,) if len(construction.cascades) > 1 else ()) + tuple(
        activation_weight(t) for t in sorted(partial)
    )
    plan = Plan(tuple(cascades), output, weights)
    _check_full_activation(plan, construction, old, new, outer)
    return plan


def _check_full_activation(
    plan: Plan, construction: EventConstruction, old: Stack, new: Stack, outer: frozenset[str]
) -> None:
    """E1/E2 at β ∈ {0, 1} with every state-driven task fully active (h = 1).

    Raises:
        UnsupportedTransitionError: an endpoint would not be reproduced.
    """
    if len(construction.cascades) == 1:
        return
    final = plan.cascade(plan.output)
    ones = {w: 1.0 for w in plan.weights}
    present = set(construction.roles) | outer
    exact = {OLD: plan.output.replace(FINAL, OLD, 1), NEW: plan.output.replace(FINAL, NEW, 1)}
    for beta, stack, ref in ((0.0, old, OLD), (1.0, new, NEW)):
        stack = restrict(stack, present)
        reason = endpoint_violation(final, stack, {**ones, BETA: beta}, exact[ref])
        if reason:
            raise UnsupportedTransitionError(f"at beta = {beta:g} with activations 1: {reason}")


__all__ = [
    "BETA",
    "FINAL",
    "NEW",
    "NEW_ORDER",
    "OLD",
    "PAPER",
    "SWAPS",
    "EventConstruction",
    "UnsupportedTransitionError",
    "activation_weight",
    "build_plan",
    "check_swap",
    "endpoint_violation",
    "event_construction",
    "final_layout",
    "last_level_rule",
    "plain_cascade",
    "schedule_roles",
]
