"""The state envelope of a run: where a simulated state stops being a result and is a divergence.

A run *diverges* when, after a step's integration, its state

* holds a NaN or an infinity, or
* has a joint beyond its URDF range by more than ``joint_margin`` (rad, or m for a prismatic
  joint; a joint without finite limits is not checked), or
* has a joint speed above ``velocity_factor`` times its URDF velocity limit (a joint
  whose URDF gives no positive, finite limit is not checked).

The margins are the case's ``[envelope]`` table (defaults
:data:`analyzer.case.DEFAULT_JOINT_MARGIN` = 0.2 rad and
:data:`analyzer.case.DEFAULT_VELOCITY_FACTOR` = 10). They judge the *URDF* range, the
mechanical one, not the tightened limits of a ``joint_limit`` task: a task limit that is
passed is a result to report (the claims and the robustness checks judge it), a joint far
outside its mechanism is a simulation that no longer means anything. The run loop stops
at the first state outside the envelope (:func:`analyzer.simulation.loop.simulate`):
ERROR event naming the reason, ``metrics.json`` ``complete: false`` and
``stop_reason = "diverged"``, ``analyzer run`` exits 1, a sweep row gets
``status = "diverged"``.

Floating base: the ranges and speeds are those of the actuated joints (``q[7:]``,
``dq[6:]``); the base pose and twist are free (a base far away is a result, not a
divergence), only a non-finite base state is one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

DIVERGED = "diverged"
"""The ``stop_reason`` of a run that left its envelope."""


@dataclass(frozen=True, eq=False)
class Envelope:
    """Bounds of a sane state (arrays of n joints; ±inf where a joint is not checked).

    Attributes:
        joint_names: the actuated joints, in the order of q.
        lower, upper: URDF range widened by the margin.
        speed: largest joint speed, ``velocity_factor`` x URDF velocity limit.
        joint_margin, velocity_factor: the case's settings (for the messages).
        q_offset, v_offset: where the joints start in q and dq (7 and 6 on a floating base).
    """

    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    speed: np.ndarray
    joint_margin: float
    velocity_factor: float
    q_offset: int = 0
    v_offset: int = 0

    @classmethod
    def of(cls, model: Any, joint_margin: float, velocity_factor: float) -> Envelope:
        """The envelope of ``model`` (a :class:`~analyzer.model.RobotModel`)."""
        limit = np.asarray(model.velocity_limit, dtype=float)
        speed = np.where(np.isfinite(limit) & (limit > 0), velocity_factor * limit, np.inf)
        return cls(
            tuple(model.joint_names),
            np.asarray(model.lower, dtype=float) - joint_margin,
            np.asarray(model.upper, dtype=float) + joint_margin,
            speed,
            float(joint_margin),
            float(velocity_factor),
            *(7, 6) if getattr(model, "floating", False) else (0, 0),
        )

    def violation(self, q: np.ndarray, dq: np.ndarray) -> str:
        """Why the state ``(q, dq)`` is outside the envelope, or "" when it is inside."""
        if not (np.isfinite(q).all() and np.isfinite(dq).all()):
            if not (
                np.isfinite(q[: self.q_offset]).all() and np.isfinite(dq[: self.v_offset]).all()
            ):
                return "non-finite state (floating base)"
            q, dq = q[self.q_offset :], dq[self.v_offset :]
            bad = [
                n
                for n, a, b in zip(self.joint_names, q, dq, strict=True)
                if not (np.isfinite(a) and np.isfinite(b))
            ]
            return f"non-finite state (joint {bad[0]})"
        q, dq = q[self.q_offset :], dq[self.v_offset :]
        if ((q >= self.lower) & (q <= self.upper) & (np.abs(dq) <= self.speed)).all():
            return ""
        out = np.flatnonzero((q < self.lower) | (q > self.upper))
        if out.size:
            j = int(out[0])
            low, up = self.lower[j] + self.joint_margin, self.upper[j] - self.joint_margin
            return (
                f"joint {self.joint_names[j]} at {q[j]:.6g}, beyond its URDF range "
                f"[{low:.6g}, {up:.6g}] by more than {self.joint_margin:g} "
                "(envelope.joint_margin)"
            )
        j = int(np.flatnonzero(np.abs(dq) > self.speed)[0])
        return (
            f"joint {self.joint_names[j]} moving at {dq[j]:.6g}/s, more than "
            f"{self.velocity_factor:g} x its URDF velocity limit "
            f"{self.speed[j] / self.velocity_factor:.6g}/s (envelope.velocity_factor)"
        )
