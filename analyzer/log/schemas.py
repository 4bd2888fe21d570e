"""Topics of ``run.mcap``: our JSON schemas and Foxglove's own protobuf types.

The ``analyzer.*`` topics are JSON (``jsonschema`` schemas written here). ``/tf``,
``/scene`` and ``/analyzer/events`` are Foxglove's own ``foxglove.FrameTransforms``,
``foxglove.SceneUpdate`` and ``foxglove.Log``, written by the Foxglove SDK
(``foxglove.messages``, ``foxglove.channels``) as protobuf with the official schema
(a ``FileDescriptorSet``) in the file, so Foxglove opens them in its 3D and Log panels
and any MCAP reader decodes them from the file alone.

Decisions:

* Our own ``analyzer.*`` schemas list every field as required; the writer always emits
  every declared field of every message (tests check it).
* Numbers that may be non-finite (written as ``null`` by orjson, see
  :mod:`analyzer.log.writer`) are typed ``["number", "null"]``.

:data:`TOPICS` is the registry the writer, the reader and the layout use;
:data:`OPTIONAL_TOPICS` the topics of some runs only (``/analyzer/contacts``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

Schema = dict[str, Any]

LOG_LEVELS: dict[str, int] = {
    "UNKNOWN": 0,
    "DEBUG": 1,
    "INFO": 2,
    "WARNING": 3,
    "ERROR": 4,
    "FATAL": 5,
}
"""``foxglove.LogLevel`` enum values by name."""

_NUMBER_OR_NULL: Schema = {"type": ["number", "null"]}


def _obj(title: str | None, description: str, properties: dict[str, Schema]) -> Schema:
    schema: Schema = {"type": "object"}
    if title:
        schema["title"] = title
    schema["description"] = description
    schema["properties"] = properties
    return schema


def _required(schema: Schema) -> Schema:
    """``schema`` with every property required (our own schemas only)."""
    return {**schema, "required": list(schema["properties"])}


def _num(description: str) -> Schema:
    return {"type": "number", "description": description}


def _str(description: str) -> Schema:
    return {"type": "string", "description": description}


def _bool(description: str) -> Schema:
    return {"type": "boolean", "description": description}


def _array(items: Schema, description: str) -> Schema:
    return {"type": "array", "items": items, "description": description}


def time_schema(description: str) -> Schema:
    """Foxglove ``time``: non-negative seconds and nanoseconds."""
    return _obj(
        "time",
        description,
        {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
    )


def _numbers(description: str) -> Schema:
    return _array(_NUMBER_OR_NULL, description)


def state_schema() -> Schema:
    """``analyzer.State``: the robot state and command of one step."""
    return _required(
        _obj(
            "analyzer.State",
            "Robot state and command at one control step",
            {
                "timestamp": time_schema("Simulated time since the start of the run"),
                "t": _num("Simulated time in s"),
                "q": _numbers(
                    "Joint positions (rad or m), model joint order; a floating base first "
                    "has 7 numbers: base position in the world (m), base orientation "
                    "quaternion qx qy qz qw"
                ),
                "dq": _numbers(
                    "Joint velocities (rad/s or m/s); a floating base first has 6 numbers: "
                    "base linear (m/s) and angular (rad/s) velocity in the base frame"
                ),
                "command": _numbers(
                    "Command: dq (rad/s) at the velocity level, ddq (rad/s^2) at the "
                    "acceleration level, tau (N m) at the torque level; as many numbers "
                    "as dq"
                ),
                "level": _str("Control level: velocity | acceleration | torque"),
            },
        )
    )


def tasks_schema() -> Schema:
    """``analyzer.Tasks``: every task of the case at one step, and the nominal stack."""
    task = _required(
        _obj(
            None,
            "One task at one step",
            {
                "name": _str("Task name"),
                "level": {
                    "type": "integer",
                    "minimum": -1,
                    "description": "Priority level, 0 = highest, -1 = not in the stack",
                },
                "activation": {**_NUMBER_OR_NULL, "description": "Activation in [0, 1]"},
                "value": _numbers("Task value (task units)"),
                "target": _numbers("Task target (task units)"),
                "error": _numbers("target - value (task units)"),
                "error_norm": {**_NUMBER_OR_NULL, "description": "Euclidean norm of error"},
                "residual": {**_NUMBER_OR_NULL, "description": "|A u - b| of the command"},
                "truncated_residual": {
                    **_NUMBER_OR_NULL,
                    "description": "|A u_i - b| of the cascade truncated at the task's level "
                    "(null when the controller cannot provide it)",
                },
            },
        )
    )
    return _required(
        _obj(
            "analyzer.Tasks",
            "Every task of the case at one control step",
            {
                "timestamp": time_schema("Simulated time since the start of the run"),
                "t": _num("Simulated time in s"),
                "tasks": _array(task, "Tasks in case order"),
                "stack": _array(
                    _array({"type": "string"}, "A level: task names of equal priority"),
                    "Nominal stack, highest level first",
                ),
            },
        )
    )


def solver_schema() -> Schema:
    """``analyzer.SolverStats``: timing and status of one controller step."""
    schema = _required(
        _obj(
            "analyzer.SolverStats",
            "Timing and status of one controller step",
            {
                "timestamp": time_schema("Simulated time since the start of the run"),
                "t": _num("Simulated time in s"),
                "step_time_s": {**_NUMBER_OR_NULL, "description": "Wall time of the step in s"},
                "qp_count": {"type": "integer", "minimum": 0, "description": "QPs solved"},
                "status": _str("Solver status"),
                "found": _bool("False when the step failed"),
                "first_call": _bool(
                    "True when the controller built a plan at this step (one-off "
                    "initialisation, kept out of the timing statistics)"
                ),
                "qp_retries": {
                    "type": "integer",
                    "minimum": 0,
                    "description": "Cold retries after a failed (hot-started) solve",
                },
                "violated_levels": {
                    "type": "integer",
                    "minimum": 0,
                    "description": "Levels whose fully active task misses its bounds at the "
                    "command (solved, not failed: analyzer.metrics.violation)",
                },
            },
        )
    )
    # optional: logs written before they existed do not have them
    optional = ("first_call", "qp_retries", "violated_levels")
    schema["required"] = [k for k in schema["required"] if k not in optional]
    return schema


def contacts_schema() -> Schema:
    """``analyzer.Contacts``: every contact task at one step (runs with contacts only)."""
    contact = _obj(
        None,
        "One contact task at one step",
        {
            "name": _str("Contact task name"),
            "force": _numbers("Contact force [fx, fy, fz] in world axes, N (0 when inactive)"),
            "torque": _numbers(
                "Surface contact only: torque about the frame origin, world axes, N m"
            ),
            "active": _bool("True when the contact is in the stack at this step"),
            "activation": {
                **_NUMBER_OR_NULL,
                "description": "Contact activation in [0, 1] (β or 1 − β in a transition)",
            },
            "friction_margin": {
                **_NUMBER_OR_NULL,
                "description": "mu n.f - |f_t| in N (null when inactive or failed)",
            },
            "position": _numbers("Contact frame origin [x, y, z] in the world, m"),
        },
    )
    # optional: torque (surface contacts only); position (logs written before it existed)
    contact["required"] = [k for k in contact["properties"] if k not in ("torque", "position")]
    schema = _required(
        _obj(
            "analyzer.Contacts",
            "Contact forces at one control step (torque level with contact tasks)",
            {
                "timestamp": time_schema("Simulated time since the start of the run"),
                "t": _num("Simulated time in s"),
                "contacts": _array(contact, "Contact tasks in case order"),
                "dynamics_residual": {
                    **_NUMBER_OR_NULL,
                    "description": "|M dv + h - S^T tau - sum J^T f|_inf of the step, N or N m "
                    "(null at a failed step)",
                },
                "com": _numbers("Centre of mass [x, y, z] in the world, m"),
            },
        )
    )
    schema["required"] = [k for k in schema["required"] if k != "com"]  # older logs: none
    return schema


@dataclass(frozen=True)
class Topic:
    """One channel of ``run.mcap``.

    Attributes:
        topic: the MCAP topic name.
        schema_name: the schema name Foxglove keys on.
        schema_json: the JSON schema text of a JSON topic (``jsonschema`` encoding);
            ``""`` for Foxglove's own types, whose protobuf schema the SDK writes.
    """

    topic: str
    schema_name: str
    schema_json: str = ""

    @property
    def message_encoding(self) -> str:
        """``json`` for our topics, ``protobuf`` for Foxglove's own types."""
        return "json" if self.schema_json else "protobuf"

    @property
    def schema(self) -> Schema:
        """The JSON schema as a fresh dict.

        Raises:
            ValueError: a protobuf topic (its schema is the SDK's, in the file).
        """
        if not self.schema_json:
            raise ValueError(f"{self.topic}: a protobuf topic has no JSON schema")
        return json.loads(self.schema_json)


def _topic(topic: str, schema: Schema) -> Topic:
    return Topic(topic, schema["title"], json.dumps(schema, separators=(",", ":")))


TOPICS: dict[str, Topic] = {
    "state": _topic("/analyzer/state", state_schema()),
    "tasks": _topic("/analyzer/tasks", tasks_schema()),
    "solver": _topic("/analyzer/solver", solver_schema()),
    "events": Topic("/analyzer/events", "foxglove.Log"),
    "tf": Topic("/tf", "foxglove.FrameTransforms"),
    "scene": Topic("/scene", "foxglove.SceneUpdate"),
}
"""Every topic by short key; the contract with the runner, the reader and the layout."""

OPTIONAL_TOPICS: dict[str, Topic] = {
    "contacts": _topic("/analyzer/contacts", contacts_schema()),
}
"""Topics written only by the runs that have them (``/analyzer/contacts``: a case with
contact tasks); a file without them reads the same."""

READ_TOPIC_REGISTRY: dict[str, Topic] = {**TOPICS, **OPTIONAL_TOPICS}
"""Every topic the reader knows, by short key."""

CASE_METADATA = "analyzer.case"
ENVIRONMENT_METADATA = "analyzer.environment"
