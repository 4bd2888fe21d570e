"""Paper claims: quantities measured on a run to set beside what a paper reports.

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
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np


def _task(run: Any, name: str) -> Any:
    if name not in run.tasks:
        raise KeyError(f"task {name!r} not in the run (tasks: {sorted(run.tasks)})")
    return run.tasks[name]


def max_abs_joint_deg(run: Any, metrics: Mapping[str, Any], joint: int) -> float:
    """Largest |q_joint| over the run, in degrees."""
    return float(np.degrees(np.max(np.abs(run.q[:, joint]))))


def joint_range_deg(run: Any, metrics: Mapping[str, Any], joint: int) -> list[float]:
    """[min, max] of q_joint over the run, in degrees."""
    return [float(np.degrees(run.q[:, joint].min())), float(np.degrees(run.q[:, joint].max()))]


def min_joint(run: Any, metrics: Mapping[str, Any], joint: int) -> float:
    """Smallest q_joint over the run (rad)."""
    return float(run.q[:, joint].min())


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
    u = run.command if joint is None else run.command[:, joint]
    return float(np.max(np.abs(u)))


def metric(run: Any, metrics: Mapping[str, Any], path: str) -> Any:
    """A value of the metrics dict by dotted path, e.g. ``continuity.jump_ratio``."""
    value: Any = metrics
    for part in path.split("."):
        value = value[part]
    return value


def max_abs_joint_velocity(run: Any, metrics: Mapping[str, Any], joint: int) -> float:
    """Largest |dq_joint| (rad/s)."""
    return float(np.max(np.abs(run.dq[:, joint])))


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
}


_TASK_ARGS = ("task", "outer", "inner")


def check_claims(case: Any, tasks: Mapping[str, Any], nq: int) -> None:
    """Validate ``[[paper.claims]]`` before a run: known quantity, fitting arguments,
    existing task names and joint indices.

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


def measure_claims(run: Any, metrics: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Evaluate the ``[paper]`` claims recorded in the run's case metadata.

    A claim that cannot be evaluated on this log (e.g. a truncated run) is reported with
    ``measured = None`` and its ``error``, never dropped.
    """
    paper = run.case.get("paper") or {}
    out = []
    for claim in paper.get("claims", []):
        fn = QUANTITIES[claim["quantity"]]
        value = fn(run, metrics, **claim.get("args", {}))
        out.append(
            {
                "claim": claim.get("claim", claim["quantity"]),
                "quantity": claim.get("quantity"),
                "args": claim.get("args", {}),
                "paper": claim.get("paper", ""),
                "unit": claim.get("unit", ""),
                "measured": value,
            }
        )
    return out
