"""Robustness scenarios: a task transition judged against the abrupt one, away from any tuning.

Kim 2019's continuous insertion must hold wherever the abrupt insertion does. This module
builds the scenarios that check it on any robot, joint, limit, buffer, gain and control
level, runs each with ``transition = "hqp"`` and ``"abrupt"``, and judges the pair
(:func:`judge`):

* **joint limit** (:class:`LimitScenario`): a ``joint_limit`` task (Kim eq. (19)) on one
  joint, a limit ``margin`` away from the initial angle on one ``side``; below it an
  end-effector position task holding its initial position, a ``joint_position`` task that
  pulls the joint past the limit (a quintic move of ``margin + overshoot`` over
  ``pull_time``), and a posture. The task always has its ``joint_limit_buffer``
  activation; the ``event`` is that state-driven insertion alone (``"state"``), or a
  schedule insertion (``"insert"``) or removal (``"remove"``, the joint may then pass the
  limit) of the task over 0.2 s from when the pull reaches the buffer's border.
* **obstacle** (:class:`ObstacleScenario`): the shipped ``obstacle_hqp`` case with its
  sphere, gains, buffer and level varied.

The properties of a pair (the abrupt run is the reference; where it fails itself, nothing
is claimed for the HQP run):

1. the HQP run does not diverge and has no failed step;
2. joint limit, state-driven insertion: the joint stays inside ``[lower, upper]`` (to
   :data:`LIMIT_TOLERANCE`); obstacle: the distance stays at least ``d_ref`` (to
   :data:`DISTANCE_TOLERANCE`). Not claimed for the schedule's insertions and removals:
   their duration is the user's, and a task inserted over 0.2 s while the joint runs into
   its limit cannot act faster than that (measured: 0.078 rad past it, where the abrupt
   insertion stops the joint inside; a removal lets the pull through by design);
3. state-driven insertion and obstacle: the largest command jump per step is no larger
   than the abrupt run's (to :data:`JUMP_SLACK` relative). Not claimed for the schedule's
   events either: where the task is barely active when the event starts (h ≈ 0), the
   abrupt event changes nothing while the continuous one spreads the same change over
   its duration, a larger per-step change that is not a jump (measured: 0.022 rad/s per
   step, constant over the removal, against the abrupt run's 0.0086 of the pull alone).

``tests/test_robustness.py`` runs a small seeded grid of short runs; ``python
scripts/robustness.py`` runs the long one and prints its table.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from scipy.optimize import brentq

from analyzer.activation import quintic
from analyzer.case import REPO_ROOT, Case, load_case, parse_case

ROBOTS = {
    "panda": ("robots/panda.urdf", (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785), "ee"),
    "planar3": ("robots/planar3.urdf", (0.3, 0.6, 0.6), "ee"),
}
"""Robot short name -> (URDF, initial q, end-effector frame) of the scenarios."""

LIMIT_TOLERANCE = 1e-3
"""rad: how far past its limit a joint may be judged inside (a few steps of rounding)."""
DISTANCE_TOLERANCE = 1e-3
"""m: how far below d_ref the obstacle distance may be judged above it."""
JUMP_SLACK = 0.05
"""Relative: the HQP run's largest command jump may exceed the abrupt one's by this much
(both include the jumps of the command's own motion, which are equal up to rounding)."""


@dataclass(frozen=True)
class LimitScenario:
    """A joint-limit transition on one joint (see the module docstring).

    Attributes:
        robot: a key of :data:`ROBOTS`.
        joint: 0-based joint index.
        side: ``"upper"`` or ``"lower"``: the limit the joint is pulled to.
        margin: rad between the initial angle and that limit.
        buffer: α of the task (and of its activation), rad.
        kp, kd: gains of the joint-limit task (kd None: critical, 2 sqrt(kp)).
        level: ``velocity``, ``acceleration`` or ``torque``.
        event: ``"state"``, ``"insert"`` or ``"remove"``.
        overshoot: rad the pull aims past the limit.
        pull_time: s the pull takes.
        duration, dt: of the run, s.
    """

    robot: str = "panda"
    joint: int = 0
    side: str = "upper"
    margin: float = 0.3
    buffer: float = 0.1
    kp: float = 400.0
    kd: float | None = None
    level: str = "torque"
    event: str = "state"
    overshoot: float = 0.4
    pull_time: float = 0.6
    duration: float = 1.5
    dt: float = 1e-3

    @property
    def limits(self) -> tuple[float, float]:
        """(lower, upper) of the task, rad."""
        q0 = ROBOTS[self.robot][1][self.joint]
        span = self.margin + 1.0
        if self.side == "upper":
            return q0 + self.margin - span, q0 + self.margin
        return q0 - self.margin, q0 - self.margin + span

    @property
    def border_time(self) -> float:
        """s: when the pull's reference reaches the buffer's border ``limit ∓ buffer``
        (the schedule events of ``"insert"`` and ``"remove"`` start there)."""
        share = max(self.margin - self.buffer, 0.0) / (self.margin + self.overshoot)
        s = float(brentq(lambda x: quintic(x) - share, 0.0, 1.0)) if share > 0 else 0.0
        return 0.1 + s * self.pull_time

    def case(self, transition: str) -> Case:
        """The scenario as a case with ``transition`` (``"hqp"`` or ``"abrupt"``)."""
        urdf, q0, frame = ROBOTS[self.robot]
        lower, upper = self.limits
        sign = 1.0 if self.side == "upper" else -1.0
        gains = {"gain": 5.0} if self.level == "velocity" else {"kp": 100.0, "kd": 20.0}
        jl: dict[str, Any] = {
            "name": "jl",
            "type": "joint_limit",
            "joint": self.joint,
            "lower": lower,
            "upper": upper,
            "buffer": self.buffer,
        }
        if self.level == "velocity":
            jl["gain"] = self.kp
        else:
            jl["kp"] = self.kp
            jl["kd"] = 2.0 * math.sqrt(self.kp) if self.kd is None else self.kd
        # every event keeps Kim's state-driven activation: it is 0 where eq. (19)'s bounds
        # switch branches, which a schedule event alone would turn into a command jump
        jl["activation"] = {"type": "joint_limit_buffer", "buffer": self.buffer}
        pull = {
            "name": "pull",
            "type": "joint_position",
            "joints": [self.joint],
            "target": {
                "type": "relative",
                "offset": [sign * (self.margin + self.overshoot)],
                "start": 0.1,
                "duration": self.pull_time,
                "profile": "quintic",
            },
            **gains,
        }
        low_gains = {"gain": 1.0} if self.level == "velocity" else {"kp": 25.0, "kd": 10.0}
        tasks = [
            jl,
            {"name": "ee", "type": "frame_position", "frame": frame, "target": "initial", **gains},
            pull,
            {"name": "posture", "type": "posture", "target": "initial", **low_gains},
        ]
        full = [["jl"], ["ee"], ["pull"], ["posture"]]
        without = full[1:]
        t_event = self.border_time
        schedule = {
            "state": [{"t": 0.0, "stack": full}],
            "insert": [
                {"t": 0.0, "stack": without},
                {"t": t_event, "duration": 0.2, "stack": full},
            ],
            "remove": [
                {"t": 0.0, "stack": full},
                {"t": t_event, "duration": 0.2, "stack": without},
            ],
        }[self.event]
        raw = {
            "name": f"robust_{self.robot}_j{self.joint}_{self.side}_{self.level}_{self.event}"
            f"_{transition}",
            "description": f"robustness scenario {asdict(self)}",
            "robot": str(REPO_ROOT / urdf),
            "level": self.level,
            "controller": "hqp",
            "transition": transition,
            "duration": self.duration,
            "dt": self.dt,
            "initial": {"q": list(q0)},
            "tasks": tasks,
            "schedule": schedule,
        }
        return parse_case(raw)


@dataclass(frozen=True)
class ObstacleScenario:
    """The shipped ``obstacle_hqp`` case with its numbers varied.

    Attributes:
        shift: m added to the sphere's centre (x, y, z).
        d_ref, buffer: the task's threshold and buffer (and its activation's), m.
        kp: gain of the obstacle task (kd critical, 2 sqrt(kp)).
        level: ``acceleration`` or ``torque`` (``velocity`` too: the gains become λ = kp/20).
        duration, dt: of the run, s.
    """

    shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    d_ref: float = 0.15
    buffer: float = 0.05
    kp: float = 400.0
    level: str = "torque"
    duration: float = 3.0
    dt: float = 1e-3

    def case(self, transition: str) -> Case:
        """The scenario as a case with ``transition``."""
        base = load_case("obstacle_hqp")
        center = [c + s for c, s in zip(_obstacle(base)["center"], self.shift, strict=True)]
        values: dict[str, Any] = {
            "name": f"robust_obstacle_{self.level}_{transition}",
            "transition": transition,
            "duration": self.duration,
            "dt": self.dt,
            "level": self.level,
            "tasks.obstacle.center": center,
            "tasks.obstacle.d_ref": self.d_ref,
            "tasks.obstacle.buffer": self.buffer,
            "tasks.obstacle.activation.d_ref": self.d_ref,
            "tasks.obstacle.activation.buffer": self.buffer,
        }
        case = base.with_values(values)
        raw = {**case.raw, "tasks": [_gains(t, self.level, self.kp) for t in case.raw["tasks"]]}
        return parse_case(raw, base.file)


def _obstacle(case: Case) -> dict[str, Any]:
    return next(t for t in case.raw["tasks"] if t["type"] == "obstacle_distance")


def _gains(task: dict[str, Any], level: str, kp: float) -> dict[str, Any]:
    """``task`` with gains fit for ``level``; the obstacle task gets ``kp``."""
    out = {k: v for k, v in task.items() if k not in ("kp", "kd", "gain")}
    stiffness = kp if task["type"] == "obstacle_distance" else float(task.get("kp", 100.0))
    if level == "velocity":
        out["gain"] = stiffness / 20.0
    else:
        out["kp"], out["kd"] = stiffness, 2.0 * math.sqrt(stiffness)
    return out


@dataclass(frozen=True)
class Outcome:
    """What one run of a scenario did.

    Attributes:
        transition: ``"hqp"`` or ``"abrupt"``.
        diverged: the run left its envelope.
        failed_steps: steps without a command.
        extreme: joint scenarios: the largest excursion past the task limit the joint was
            pulled to, rad (<= 0: inside); obstacle: d_ref minus the smallest distance, m.
        max_jump: largest command jump per step (rad/s, rad/s² or N m).
    """

    transition: str
    diverged: bool
    failed_steps: int
    extreme: float
    max_jump: float

    @property
    def sound(self) -> bool:
        """Finite, no failed step, and inside the limit (or above d_ref)."""
        tol = max(LIMIT_TOLERANCE, DISTANCE_TOLERANCE)
        return not self.diverged and self.failed_steps == 0 and self.extreme <= tol


def run_outcome(scenario: LimitScenario | ObstacleScenario, transition: str) -> Outcome:
    """Run ``scenario`` with ``transition`` in memory (interpreted CasADi: no compile per
    scenario) and measure it."""
    from analyzer.simulation import prepare, run_prepared

    case = scenario.case(transition)
    result = run_prepared(prepare(case, codegen=False), None, progress=False, figures=False)
    run = result.run
    if isinstance(scenario, LimitScenario):
        lower, upper = scenario.limits
        q = run.joint_q[:, scenario.joint]
        extreme = float(np.max(q - upper) if scenario.side == "upper" else np.max(lower - q))
    else:
        extreme = float(scenario.d_ref - np.min(run.tasks["obstacle"].value))
    jumps = np.max(np.abs(np.diff(run.command, axis=0)), axis=1, initial=0.0)
    return Outcome(
        transition,
        result.diverged,
        int(result.failed_steps),
        extreme,
        float(np.max(jumps, initial=0.0)),
    )


@dataclass(frozen=True)
class Verdict:
    """The judgement of one scenario (:func:`judge`).

    Attributes:
        scenario: what ran.
        hqp, abrupt: the two outcomes.
        applies: the abrupt run is sound (finite and without failed steps; inside the
            limit for the state-driven events), so the properties are claimed for the HQP
            run.
        problems: the properties the HQP run broke (empty: it holds).
    """

    scenario: LimitScenario | ObstacleScenario
    hqp: Outcome
    abrupt: Outcome
    applies: bool
    problems: tuple[str, ...]

    @property
    def holds(self) -> bool:
        """No property broken (or none claimed)."""
        return not self.problems


def judge(scenario: LimitScenario | ObstacleScenario) -> Verdict:
    """Run ``scenario`` with both transitions and judge the HQP run against the abrupt one."""
    hqp, abrupt = run_outcome(scenario, "hqp"), run_outcome(scenario, "abrupt")
    scheduled = isinstance(scenario, LimitScenario) and scenario.event != "state"
    applies = (not abrupt.diverged and abrupt.failed_steps == 0) if scheduled else abrupt.sound
    problems: list[str] = []
    if applies:
        if hqp.diverged:
            problems.append("the HQP run diverged")
        if hqp.failed_steps:
            problems.append(f"the HQP run has {hqp.failed_steps} failed steps")
        if not scheduled and hqp.extreme > max(LIMIT_TOLERANCE, DISTANCE_TOLERANCE):
            what = "past its limit" if isinstance(scenario, LimitScenario) else "below d_ref"
            problems.append(f"the HQP run went {hqp.extreme:.4g} {what}")
        if not scheduled and hqp.max_jump > (1.0 + JUMP_SLACK) * abrupt.max_jump:
            problems.append(
                f"the HQP run's largest command jump {hqp.max_jump:.4g} > the abrupt "
                f"one's {abrupt.max_jump:.4g}"
            )
    return Verdict(scenario, hqp, abrupt, applies, tuple(problems))


def limit_grid(seed: int, count: int, **fixed: Any) -> list[LimitScenario]:
    """``count`` joint-limit scenarios drawn with ``seed`` (robots, joints, sides, margins,
    buffers, gains, levels, events); ``fixed`` overrides any field for all of them."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        robot = str(rng.choice(list(ROBOTS)))
        n = len(ROBOTS[robot][1])
        level = str(rng.choice(["velocity", "acceleration", "torque"]))
        kp = (
            float(rng.choice([5.0, 10.0, 20.0]))
            if level == "velocity"
            else float(rng.choice([25.0, 100.0, 400.0, 1600.0]))
        )
        scenario = LimitScenario(
            robot=robot,
            joint=int(rng.integers(n)),
            side=str(rng.choice(["upper", "lower"])),
            margin=float(rng.uniform(0.15, 0.45)),
            buffer=float(rng.uniform(0.03, 0.14)),
            kp=kp,
            level=level,
            event=str(rng.choice(["state", "state", "insert", "remove"])),
            overshoot=float(rng.uniform(0.2, 0.8)),
            pull_time=float(rng.uniform(0.3, 0.9)),
        )
        out.append(replace(scenario, **fixed))
    return out


def obstacle_grid(seed: int, count: int, **fixed: Any) -> list[ObstacleScenario]:
    """``count`` obstacle scenarios drawn with ``seed`` (sphere shifts, d_ref, buffers,
    gains, levels); ``fixed`` overrides any field for all of them."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        scenario = ObstacleScenario(
            shift=tuple(float(x) for x in rng.uniform(-0.03, 0.03, 3)),
            d_ref=float(rng.uniform(0.10, 0.17)),
            buffer=float(rng.uniform(0.03, 0.08)),
            kp=float(rng.choice([100.0, 400.0, 1600.0])),
            level=str(rng.choice(["velocity", "acceleration", "torque"])),
        )
        out.append(replace(scenario, **fixed))
    return out
