"""Paper claims: quantities measured on a run to set beside what a paper reports.

Size: the registry of quantities (one small pure function each, with its label) and the
validation and judging of the claims that name them; they change together when a
quantity is added, so they stay in one module.

A case lists its claims in its ``[paper]`` table::

    [paper]
    source = "Kim 2019 Sec. V-B, Fig. 7"
    [[paper.claims]]
    claim = "max angle of joint 1 with the transition"
    quantity = "max_abs_joint_deg"
    args = { joint = 0 }
    paper = "9.1°"

Each quantity is a small pure function of the logged run (:class:`analyzer.log.RunData`)
and of its metrics, registered in :data:`QUANTITIES`; the measured values are stored in
``metrics.json`` under ``paper_claims`` so the report is rebuilt from those files alone.

A claim also declares its **criterion**, data judged by :func:`judge`::

    criterion = { op = ">=", value = 0.8 }                  # measured >= 0.8
    criterion = { op = ">", case = "joint_limit_abrupt" }   # measured > the same claim there
    criterion = { op = "<", value = 15.0, why = "d_ref" }   # why: shown after the bound

``op`` is one of :data:`OPS`; ``case`` compares with the measured value of the claim of
the same quantity and arguments in another case (e.g. "same ordering as the paper: with
the transition > without"). A claim without a criterion is reported, not judged.
"""

from __future__ import annotations

import inspect
import math
import operator
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


def _task(run: Any, name: str) -> Any:
    if name not in run.tasks:
        raise KeyError(f"task {name!r} not in the run (tasks: {sorted(run.tasks)})")
    return run.tasks[name]


def _joint_q(run: Any) -> np.ndarray:
    """(K, n) the actuated joints' positions (``joint`` args index them; a floating
    base's pose is not a joint)."""
    return getattr(run, "joint_q", run.q)


def max_abs_joint_deg(run: Any, metrics: Mapping[str, Any], joint: int) -> float:
    """Largest |q_joint| over the run, in degrees."""
    return float(np.degrees(np.max(np.abs(_joint_q(run)[:, joint]))))


def joint_range_deg(run: Any, metrics: Mapping[str, Any], joint: int) -> list[float]:
    """[min, max] of q_joint over the run, in degrees."""
    q = _joint_q(run)[:, joint]
    return [float(np.degrees(q.min())), float(np.degrees(q.max()))]


def min_joint(run: Any, metrics: Mapping[str, Any], joint: int) -> float:
    """Smallest q_joint over the run (rad)."""
    return float(_joint_q(run)[:, joint].min())


def min_task_value(
    run: Any, metrics: Mapping[str, Any], task: str, index: int = 0, scale: float = 1.0
) -> float:
    """Smallest component ``index`` of a task's value over the run, times ``scale``."""
    return float(scale * np.min(_task(run, task).value[:, index]))


def final_task_value(run: Any, metrics: Mapping[str, Any], task: str) -> list[float]:
    """The task's value at the last logged step."""
    return [float(x) for x in _task(run, task).value[-1]]


def closest_reachable_error(
    run: Any, metrics: Mapping[str, Any], outer: str, inner: str, radius: float
) -> float:
    """Lee 2012 Fig. 4: distance (m) from the final ``inner`` point to the point of the
    circle centred at the final ``outer`` point with ``radius`` that is closest to the
    ``inner`` task's target (0 when the lower-priority task ends at the closest point)."""
    center = _task(run, outer).value[-1]
    target = _task(run, inner).target[-1]
    d = target - center
    closest = center + radius * d / np.linalg.norm(d)
    return float(np.linalg.norm(_task(run, inner).value[-1] - closest))


def border_crossings(run: Any, metrics: Mapping[str, Any], task: str) -> int:
    """How often a task's activation switches between 0 and > 0 (chattering at a buffer)."""
    on = _task(run, task).activation > 0.0
    return int(np.count_nonzero(on[1:] != on[:-1]))


def max_abs_command(run: Any, metrics: Mapping[str, Any], joint: int | None = None) -> float:
    """Largest |command| (rad/s, rad/s² or N·m) over the run, of one joint or of all."""
    u = run.command if joint is None else getattr(run, "joint_command", run.command)[:, joint]
    return float(np.max(np.abs(u)))


def metric(run: Any, metrics: Mapping[str, Any], path: str) -> Any:
    """A value of the metrics dict by dotted path, e.g. ``continuity.jump_ratio``; a part
    that is an integer indexes a list (``continuity.events.0.max_jump``)."""
    value: Any = metrics
    for part in path.split("."):
        value = (
            value[int(part)]
            if isinstance(value, list) and part.lstrip("-").isdigit()
            else value[part]
        )
    return value


def max_abs_joint_velocity(run: Any, metrics: Mapping[str, Any], joint: int) -> float:
    """Largest |dq_joint| (rad/s)."""
    return float(np.max(np.abs(getattr(run, "joint_dq", run.dq)[:, joint])))


ORDER_STATS = {"min": min, "max": max}


def continuity_order(run: Any, metrics: Mapping[str, Any], stat: str = "min") -> float:
    """``stat`` (min or max) over the event windows of ``continuity.order``, the step
    refinement order of the largest command jump (:mod:`analyzer.metrics.refinement`):
    min >= 0.8 says every event is continuous, max < 0.3 that every event jumps.

    Raises:
        KeyError: the metrics have no refinement (only ``analyzer reproduce`` runs at dt/2).
        ValueError: no event window has an order, or ``stat`` is not min or max.
    """
    if stat not in ORDER_STATS:
        raise ValueError(f"stat {stat!r}: expected one of {sorted(ORDER_STATS)}")
    refinement = metrics.get("continuity", {}).get("refinement")
    if refinement is None:
        raise KeyError("continuity.refinement (the run at dt/2 of `analyzer reproduce`)")
    orders = [e["order"] for e in refinement["events"] if e.get("order") is not None]
    if not orders:
        raise ValueError("no event window with a continuity order")
    return float(ORDER_STATS[stat](orders))


def contact_continuity_order(
    run: Any, metrics: Mapping[str, Any], contact: str | None = None, stat: str = "min"
) -> float:
    """``stat`` (min or max) over the event windows of the step refinement order of the
    largest jump of a contact's force (``contact``; every contact when None):
    ``continuity.refinement.contacts`` of :func:`analyzer.reproduce.add_refinement`.

    Raises:
        KeyError: no refinement of the contact forces (a run without contacts, or not
            run by ``analyzer reproduce``), or no contact named ``contact``.
        ValueError: no window has an order, or ``stat`` is not min or max.
    """
    if stat not in ORDER_STATS:
        raise ValueError(f"stat {stat!r}: expected one of {sorted(ORDER_STATS)}")
    refinement = metrics.get("continuity", {}).get("refinement") or {}
    forces = refinement.get("contacts")
    if forces is None:
        raise KeyError("continuity.refinement.contacts (contact forces at dt/2)")
    names = [contact] if contact is not None else sorted(forces)
    orders = [w["order"] for n in names for w in forces[n] if w.get("order") is not None]
    if not orders:
        raise ValueError("no event window with a contact-force continuity order")
    return float(ORDER_STATS[stat](orders))


def contact_normal_force_error(run: Any, metrics: Mapping[str, Any], value: float) -> float:
    """Largest ``|f_z − value|`` (N) over every contact and every step where it is active
    (world z: the normal of a flat ground), e.g. ``value = m g / 4`` for four feet at rest.

    Raises:
        ValueError: the run has no active contact.
    """
    errors = [np.abs(c.force[c.active, 2] - float(value)) for c in (run.contacts or {}).values()]
    errors = [e for e in errors if e.size]
    if not errors:
        raise ValueError("no active contact in the run")
    return float(np.nanmax(np.concatenate(errors)))


QUANTITIES: dict[str, Callable[..., Any]] = {
    "max_abs_joint_deg": max_abs_joint_deg,
    "joint_range_deg": joint_range_deg,
    "min_joint": min_joint,
    "min_task_value": min_task_value,
    "final_task_value": final_task_value,
    "closest_reachable_error": closest_reachable_error,
    "border_crossings": border_crossings,
    "max_abs_command": max_abs_command,
    "max_abs_joint_velocity": max_abs_joint_velocity,
    "metric": metric,
    "continuity_order": continuity_order,
    "contact_continuity_order": contact_continuity_order,
    "contact_normal_force_error": contact_normal_force_error,
}

METRICS_ONLY = frozenset({"metric", "continuity_order", "contact_continuity_order"})
"""Quantities of the metrics dict alone: re-measured when the metrics grow (refinement)."""


_TASK_ARGS = ("task", "outer", "inner")

OPS: dict[str, Callable[[Any, Any], bool]] = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
}
SYMBOLS = {"<": "<", "<=": "≤", ">": ">", ">=": "≥"}

_LABELS: dict[str, Callable[[Mapping[str, Any]], str]] = {
    "max_abs_joint_deg": lambda a: f"max |q{a['joint'] + 1}|",
    "joint_range_deg": lambda a: f"range of q{a['joint'] + 1}",
    "min_joint": lambda a: f"min q{a['joint'] + 1}",
    "min_task_value": lambda a: f"min {a['task']}",
    "final_task_value": lambda a: f"final {a['task']}",
    "closest_reachable_error": lambda a: f"distance of {a['inner']} to the closest point",
    "border_crossings": lambda a: f"border crossings of {a['task']}",
    "max_abs_command": lambda a: (
        "max |u|" if a.get("joint") is None else f"max |u{a['joint'] + 1}|"
    ),
    "max_abs_joint_velocity": lambda a: f"max |dq{a['joint'] + 1}|",
    "metric": lambda a: a["path"],
    "continuity_order": lambda a: f"continuity order ({a.get('stat', 'min')} over events)",
    "contact_normal_force_error": lambda a: f"max |f_z - {a['value']:g} N| over the contacts",
    "contact_continuity_order": lambda a: (
        f"force continuity order of {a.get('contact') or 'every contact'} "
        f"({a.get('stat', 'min')} over events)"
    ),
}
"""Short name of each quantity in a written-out criterion (joints 1-based as in papers)."""


@dataclass(frozen=True)
class Verdict:
    """The judgement of one claim.

    Attributes:
        criterion: the criterion written out, e.g. ``continuity order (min) ≥ 0.8``.
        holds: True / False, or None when it could not be judged (see ``reason``).
        reason: why it was not judged ('' when judged).
    """

    criterion: str
    holds: bool | None
    reason: str = ""

    @property
    def text(self) -> str:
        """``holds``, ``does not hold`` or ``not judged (reason)``."""
        if self.holds is None:
            return f"not judged ({self.reason})"
        return "holds" if self.holds else "does not hold"


def _check_criterion(case: Any, key: str, criterion: Any) -> None:
    if not isinstance(criterion, Mapping) or criterion.get("op") not in OPS:
        raise case.error(f"{key}.op", f"a table with op in {sorted(OPS)}", criterion)
    extra = set(criterion) - {"op", "value", "case", "why"}
    if extra:
        raise case.error(key, "keys op, value or case, why", sorted(extra))
    if ("value" in criterion) == ("case" in criterion):
        raise case.error(key, "exactly one of value (a number) or case (a case name)", criterion)
    value = criterion.get("value", 0.0)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise case.error(f"{key}.value", "a number", value)
    if not isinstance(criterion.get("case", ""), str):
        raise case.error(f"{key}.case", "a case name", criterion["case"])


def check_claims(case: Any, tasks: Mapping[str, Any], nq: int) -> None:
    """Validate ``[[paper.claims]]`` before a run: known quantity, fitting arguments,
    existing task names and joint indices, a well-formed criterion.

    Raises:
        CaseError: naming ``paper.claims[i]`` and what was expected.
    """
    claims = (case.paper or {}).get("claims", [])
    if not isinstance(claims, list):
        raise case.error("paper.claims", "an array of tables [[paper.claims]]", claims)
    for i, claim in enumerate(claims):
        key = f"paper.claims[{i}]"
        if not isinstance(claim, Mapping) or claim.get("quantity") not in QUANTITIES:
            got = claim.get("quantity") if isinstance(claim, Mapping) else claim
            raise case.error(f"{key}.quantity", f"one of {sorted(QUANTITIES)}", got)
        args = claim.get("args", {})
        if not isinstance(args, Mapping):
            raise case.error(f"{key}.args", "a table of arguments", args)
        try:
            inspect.signature(QUANTITIES[claim["quantity"]]).bind(None, None, **args)
        except TypeError as exc:
            raise case.error(
                f"{key}.args", f"arguments of {claim['quantity']} ({exc})", dict(args)
            ) from None
        for name in _TASK_ARGS:
            if name in args and args[name] not in tasks:
                raise case.error(f"{key}.args.{name}", f"a task name ({sorted(tasks)})", args[name])
        joint = args.get("joint")
        if joint is not None and not (isinstance(joint, int) and 0 <= joint < nq):
            raise case.error(f"{key}.args.joint", f"a joint index in [0, {nq})", joint)
        if "criterion" in claim:
            _check_criterion(case, f"{key}.criterion", claim["criterion"])


def _measure(claim: Mapping[str, Any], run: Any, metrics: Mapping[str, Any]) -> dict[str, Any]:
    """One claim measured: its fields, ``measured`` and ``error`` ('' when measured)."""
    out = {
        "claim": claim.get("claim", claim["quantity"]),
        "quantity": claim["quantity"],
        "args": dict(claim.get("args", {})),
        "paper": claim.get("paper", ""),
        "unit": claim.get("unit", ""),
        "criterion": dict(claim.get("criterion", {})),
        "measured": None,
        "error": "",
    }
    try:
        out["measured"] = QUANTITIES[claim["quantity"]](run, metrics, **out["args"])
    except (KeyError, IndexError, ValueError) as exc:
        out["error"] = f"{type(exc).__name__}: {exc}"
    return out


def measure_claims(run: Any, metrics: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Evaluate the ``[paper]`` claims recorded in the run's case metadata.

    A claim that cannot be evaluated on this log (e.g. a truncated run, or a continuity
    order before the refined run exists) is reported with ``measured = None`` and its
    ``error``, never dropped.
    """
    paper = run.case.get("paper") or {}
    return [_measure(claim, run, metrics) for claim in paper.get("claims", [])]


def remeasure_claims(
    claims: Sequence[Mapping[str, Any]], metrics: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """``claims`` (as measured) with the :data:`METRICS_ONLY` ones evaluated again on
    ``metrics`` (e.g. after the refinement orders were added); the others unchanged."""
    return [
        _measure(c, None, metrics) if c["quantity"] in METRICS_ONLY else dict(c) for c in claims
    ]


def criterion_text(claim: Mapping[str, Any]) -> str:
    """The criterion of a measured claim written out, e.g. ``min obstacle > 15 cm (d_ref)``."""
    crit = claim.get("criterion") or {}
    if not crit:
        return ""
    name = _LABELS[claim["quantity"]](claim.get("args", {}))
    if "case" in crit:
        bound = f"{crit['case']}'s"
    else:
        unit = f" {claim['unit']}" if claim.get("unit") else ""
        bound = f"{crit['value']:g}{unit}"
    why = f" ({crit['why']})" if crit.get("why") else ""
    return f"{name} {SYMBOLS[crit['op']]} {bound}{why}"


def _number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and np.isfinite(x)


def judge(claim: Mapping[str, Any], reference: Mapping[str, Any] | None = None) -> Verdict:
    """Verdict of a measured claim against its criterion.

    Args:
        claim: a measured claim (:func:`measure_claims`), with its ``criterion``.
        reference: for a ``case`` criterion, the same claim measured in that case (None
            when that case was not run).
    """
    crit, text = claim.get("criterion") or {}, criterion_text(claim)
    if not crit:
        return Verdict("", None, "no criterion")
    measured = claim.get("measured")
    if not _number(measured):
        return Verdict(text, None, claim.get("error") or f"not a number: {measured!r}")
    if "case" in crit:
        if reference is None:
            return Verdict(text, None, f"{crit['case']} not in this report")
        if not _number(reference.get("measured")):
            return Verdict(text, None, f"{crit['case']}: not measured")
        bound = reference["measured"]
        text = f"{text} ({_fmt_number(bound)}{' ' + claim['unit'] if claim.get('unit') else ''})"
    else:
        bound = crit["value"]
    return Verdict(text, bool(OPS[crit["op"]](measured, bound)))


def _fmt_number(x: float) -> str:
    return f"{x:.4g}"


def _same_claim(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    return a["quantity"] == b["quantity"] and dict(a.get("args", {})) == dict(b.get("args", {}))


def judge_all(
    claims_by_case: Mapping[str, Sequence[Mapping[str, Any]]],
) -> dict[str, list[Verdict]]:
    """The verdict of every claim of every case (cross-case criteria look up the claim of
    the same quantity and arguments in the named case)."""
    out = {}
    for name, claims in claims_by_case.items():
        verdicts = []
        for c in claims:
            other = (c.get("criterion") or {}).get("case")
            ref = next((r for r in claims_by_case.get(other, []) if _same_claim(c, r)), None)
            verdicts.append(judge(c, ref))
        out[name] = verdicts
    return out


REFINEMENT_QUANTITIES = ("continuity_order", "contact_continuity_order")
"""Quantities measured only with the runs at dt/2 (``analyzer reproduce`` without
``--no-refine``)."""


def failing(claim: Mapping[str, Any], verdict: Verdict, refined: bool = True) -> bool:
    """True when a claim does not hold, or has a criterion but could not be measured
    (no value, or a value that is not a finite number: a NaN measurement, e.g. a
    degenerate geometry, fails rather than passing unjudged).

    Without the refinement runs (``refined`` False) a claim on a quantity of
    :data:`REFINEMENT_QUANTITIES` is left unjudged, not failed: nothing measured it.
    """
    if not refined and claim.get("quantity") in REFINEMENT_QUANTITIES:
        return False
    measured = claim.get("measured")
    unmeasured = measured is None or (
        isinstance(measured, float | int) and not math.isfinite(measured)
    )
    return verdict.holds is False or (bool(claim.get("criterion")) and unmeasured)


def _swapped_levels(old: Sequence[Sequence[str]], new: Sequence[Sequence[str]]) -> list[int]:
    return [i for i, (a, b) in enumerate(zip(old, new, strict=True)) if set(a) != set(b)]


def kim_qp_count(
    kind: str, old: Sequence[Sequence[str]], new: Sequence[Sequence[str]]
) -> tuple[str, int | None]:
    """Kim 2019's count of QPs per step during a transition, for the stacks of an event.

    The paper states two general counts, both with n = tasks (levels) of the SoT and k
    the 1-based level: replacing the k-th task, 2n − k + 1 (Sec. III-A, eq. (16); "four"
    for eq. (13), two tasks), and swapping the k-th and (k+1)-th, 3n − 2k + 2
    (Sec. III-B; "six" for eq. (17), two tasks). It states none for an insertion or a
    removal (eq. (11)), a non-consecutive swap or a reorder.

    Args:
        kind: event kind (:data:`analyzer.schedule.EVENT_KINDS`).
        old, new: the stacks before and after, levels highest first.

    Returns:
        (the formula with its numbers, or why there is none; its value or None).
    """
    n = len(old)
    diff = _swapped_levels(old, new) if len(old) == len(new) else []
    if kind == "replacement" and len(diff) == 1:
        k = diff[0] + 1
        return f"2n − k + 1, n = {n}, k = {k} (eq. (16))", 2 * n - k + 1
    if kind == "swap" and len(diff) == 2 and diff[1] == diff[0] + 1:
        k = diff[0] + 1
        return f"3n − 2k + 2, n = {n}, k = {k} (Sec. III-B)", 3 * n - 2 * k + 2
    if kind == "swap":
        return f"not stated (levels {diff[0] + 1} ↔ {diff[1] + 1}, not consecutive)", None
    stated_as = {"insertion": "eq. (11)", "removal": "eq. (11)", "activation": "eq. (11)"}
    where = f", {stated_as[kind]}" if kind in stated_as else ""
    return f"not stated ({kind}{where})", None
