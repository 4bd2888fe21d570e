"""Task types and their registry: one ``[[tasks]]`` table -> one frozen :class:`Task`.

Add a task type by writing one module with a :class:`~analyzer.tasks.base.Task` subclass
(its ``keys``, ``from_table``, ``expressions`` and, if it has a reference, ``parameters``)
and one line in :data:`TASK_TYPES`. The contract is described in
:mod:`analyzer.tasks.base`; references in :mod:`analyzer.targets`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from analyzer.case_table import CaseTable
from analyzer.errors import CaseError
from analyzer.tasks.base import LEVELS, Task, TaskExpressions, check_level
from analyzer.tasks.com import CenterOfMass
from analyzer.tasks.contact import Contact
from analyzer.tasks.frame_orientation import FrameOrientation
from analyzer.tasks.frame_pose import FramePose
from analyzer.tasks.frame_position import FramePosition
from analyzer.tasks.joint_limit import JointLimit
from analyzer.tasks.joint_position import JointPosition
from analyzer.tasks.keys import TYPE, TaskKey, check_task_keys
from analyzer.tasks.obstacle_distance import ObstacleDistance
from analyzer.tasks.posture import Posture
from analyzer.tasks.state_activation import Activation, Singular

TASK_TYPES: dict[str, type[Task]] = {
    "frame_position": FramePosition,
    "frame_orientation": FrameOrientation,
    "frame_pose": FramePose,
    "posture": Posture,
    "joint_position": JointPosition,
    "joint_limit": JointLimit,
    "obstacle_distance": ObstacleDistance,
    "contact": Contact,
    "com": CenterOfMass,
}
"""The case's ``type`` key -> task class."""


def task_from_table(
    table: Mapping[str, Any], key_path: str, case_file: Path | None, model: Any, level: str
) -> Task:
    """Parse one ``[[tasks]]`` table into a task.

    Args:
        table: the raw table.
        key_path: its key path, e.g. ``tasks[1]``.
        case_file: the case file (or None), for error messages.
        model: the :class:`~analyzer.model.RobotModel` (frames, joints, limits).
        level: velocity | acceleration | torque (selects which gains are allowed).

    Raises:
        CaseError: unknown key, missing required key, wrong type or shape, unknown task
            type (the message lists the known ones), unknown frame or joint, bad
            activation table; the key path names the offending entry.
    """
    if not isinstance(table, Mapping):
        raise CaseError(case_file, key_path, "a table [[tasks]]", table)
    reader = CaseTable(table, key_path, case_file)
    check_level(level, reader)
    cls = TASK_TYPES[reader.string(TYPE.name, choices=TASK_TYPES)]
    check_task_keys(reader, cls.table_keys())
    return cls.from_table(reader, model, level)


def task_notes(tasks: Iterable[Task] | Mapping[str, Task]) -> tuple[str, ...]:
    """The notes of every task (what defaults filled in), in order, for printing once.

    Args:
        tasks: tasks, or a mapping name -> task (e.g. ``Setup.tasks``).

    Returns:
        e.g. ``("tasks.ee: kp = gain = 5 1/s², kd defaults to 2*sqrt(kp) = 4.47 1/s",)``.
    """
    values = tasks.values() if isinstance(tasks, Mapping) else tasks
    return tuple(note for task in values for note in task.notes)


__all__ = [
    "LEVELS",
    "TASK_TYPES",
    "Activation",
    "Singular",
    "Task",
    "TaskExpressions",
    "TaskKey",
    "task_from_table",
    "task_notes",
]
