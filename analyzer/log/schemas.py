"""JSON schemas (``jsonschema`` encoding) of every topic of ``run.mcap``.

The ``analyzer.*`` schemas are ours; the ``foxglove.*`` schemas follow the field names,
types and enums of Foxglove's published JSON schemas (``@foxglove/schemas``), written from
their documentation, so Foxglove recognises the topics by schema name and opens them in
its 3D, Log and Plot panels without extensions.

Decisions:

* Foxglove's published schemas declare ``properties`` but no ``required`` list; we keep
  that (the schemas are meant to be *exactly* Foxglove's). Our own ``analyzer.*`` schemas
  list every field as required. The writer always emits every declared field of every
  message (tests check it).
* Numbers that may have been sanitised (non-finite -> ``null``, see
  :mod:`analyzer.log.writer`) are typed ``["number", "null"]`` in our schemas.

Schemas are built by small functions so the shared Foxglove types (time, pose, color, ...)
are written once; :data:`TOPICS` is the registry the writer, the reader and the layout use.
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


def _enum(title: str, description: str, names: dict[str, int]) -> Schema:
    return {
        "title": title,
        "description": description,
        "oneOf": [{"title": n, "const": v} for n, v in names.items()],
    }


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


def duration_schema(description: str) -> Schema:
    """Foxglove ``duration``: signed 32-bit seconds, non-negative nanoseconds."""
    return _obj(
        "duration",
        description,
        {
            "sec": {"type": "integer", "minimum": -2_147_483_648, "maximum": 2_147_483_647},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
    )


def _xyz(title: str, description: str, what: str) -> Schema:
    return _obj(title, description, {a: _num(f"{a} {what}") for a in "xyz"})


def vector3_schema(description: str) -> Schema:
    """``foxglove.Vector3`` (m or a scale factor, depending on the field)."""
    return _xyz("foxglove.Vector3", description, "coordinate length")


def point3_schema(description: str) -> Schema:
    """``foxglove.Point3`` (m)."""
    return _xyz("foxglove.Point3", description, "coordinate position")


def quaternion_schema(description: str) -> Schema:
    """``foxglove.Quaternion`` (x, y, z, w)."""
    return _obj("foxglove.Quaternion", description, {a: _num(f"{a} value") for a in "xyzw"})


def pose_schema(description: str) -> Schema:
    """``foxglove.Pose``: position (m) and orientation."""
    return _obj(
        "foxglove.Pose",
        description,
        {
            "position": vector3_schema("Point denoting position in 3D space"),
            "orientation": quaternion_schema("Quaternion denoting orientation in 3D space"),
        },
    )


def color_schema(description: str) -> Schema:
    """``foxglove.Color``: r, g, b, a in [0, 1]."""
    names = {"r": "Red", "g": "Green", "b": "Blue", "a": "Alpha"}
    return _obj(
        "foxglove.Color",
        description,
        {k: _num(f"{v} value between 0 and 1") for k, v in names.items()},
    )


def _primitive(title: str, description: str, fields: dict[str, Schema]) -> Schema:
    return _obj(title, description, {"pose": pose_schema("Position of the primitive"), **fields})


def _primitives() -> dict[str, Schema]:
    """Every ``foxglove.*Primitive`` keyed by its array name in ``foxglove.SceneEntity``."""
    color = color_schema("Color of the primitive")
    line_types = {"LINE_STRIP": 0, "LINE_LOOP": 1, "LINE_LIST": 2}
    return {
        "arrows": _primitive(
            "foxglove.ArrowPrimitive",
            "A primitive representing an arrow",
            {
                "shaft_length": _num("Length of the arrow shaft"),
                "shaft_diameter": _num("Diameter of the arrow shaft"),
                "head_length": _num("Length of the arrow head"),
                "head_diameter": _num("Diameter of the arrow head"),
                "color": color,
            },
        ),
        "cubes": _primitive(
            "foxglove.CubePrimitive",
            "A primitive representing a cube or rectangular prism",
            {"size": vector3_schema("Size of the cube along each axis"), "color": color},
        ),
        "spheres": _primitive(
            "foxglove.SpherePrimitive",
            "A primitive representing a sphere or ellipsoid",
            {
                "size": vector3_schema("Size (diameter) of the sphere along each axis"),
                "color": color,
            },
        ),
        "cylinders": _primitive(
            "foxglove.CylinderPrimitive",
            "A primitive representing a cylinder, elliptic cylinder, or truncated cone",
            {
                "size": vector3_schema("Size of the cylinder's bounding box"),
                "bottom_scale": _num("0-1, ratio of the diameter of the cylinder's bottom face"),
                "top_scale": _num("0-1, ratio of the diameter of the cylinder's top face"),
                "color": color,
            },
        ),
        "lines": _primitive(
            "foxglove.LinePrimitive",
            "A primitive representing a series of points connected by lines",
            {
                "type": _enum(
                    "foxglove.LineType", "Drawing primitive to use for lines", line_types
                ),
                "thickness": _num("Line thickness"),
                "scale_invariant": _bool("Indicates whether thickness is in pixels (not m)"),
                "points": _array(point3_schema("A point"), "Points along the line"),
                "color": color,
                "colors": _array(color_schema("A color"), "Per-point colors (optional)"),
                "indices": _array(
                    {"type": "integer", "minimum": 0}, "Indices into points and colors"
                ),
            },
        ),
        "triangles": _primitive(
            "foxglove.TriangleListPrimitive",
            "A primitive representing a set of triangles or a surface tiled by triangles",
            {
                "points": _array(point3_schema("A vertex"), "Vertices of the triangles"),
                "color": color,
                "colors": _array(color_schema("A color"), "Per-vertex colors (optional)"),
                "indices": _array({"type": "integer", "minimum": 0}, "Indices into points"),
            },
        ),
        "texts": _primitive(
            "foxglove.TextPrimitive",
            "A primitive representing a text label",
            {
                "billboard": _bool("Whether the text should respect pose.orientation"),
                "font_size": _num("Font size (height of one line of text)"),
                "scale_invariant": _bool("Indicates whether font_size is in pixels (not m)"),
                "color": color,
                "text": _str("Text"),
            },
        ),
        "models": _primitive(
            "foxglove.ModelPrimitive",
            "A primitive representing a 3D model file loaded from an external URL or embedded data",
            {
                "scale": vector3_schema("Scale factor to apply to the model along each axis"),
                "color": color_schema("Solid color to use for the whole model"),
                "override_color": _bool("Whether to use the color instead of the model's colors"),
                "url": _str("URL pointing to model file (either url or data should be provided)"),
                "media_type": _str("Media type of embedded model (e.g. model/gltf-binary)"),
                "data": {
                    "type": "string",
                    "contentEncoding": "base64",
                    "description": "Embedded model (either url or data should be provided)",
                },
            },
        ),
    }


PRIMITIVE_KINDS: tuple[str, ...] = tuple(_primitives())
"""Array names of the primitives of a ``foxglove.SceneEntity``, in schema order."""


def scene_entity_schema() -> Schema:
    """``foxglove.SceneEntity``."""
    prims = _primitives()
    return _obj(
        "foxglove.SceneEntity",
        "A visual element in a 3D scene",
        {
            "timestamp": time_schema("Timestamp of the entity"),
            "frame_id": _str("Frame of reference"),
            "id": _str("Identifier for the entity"),
            "lifetime": duration_schema("Length of time (0 = forever)"),
            "frame_locked": _bool("Whether the entity should keep its location in the frame"),
            "metadata": _array(
                _obj(
                    "foxglove.KeyValuePair",
                    "A key with its associated value",
                    {"key": _str("Key"), "value": _str("Value")},
                ),
                "Additional user-provided metadata",
            ),
            **{k: _array(v, f"{v['title']} elements") for k, v in prims.items()},
        },
    )


def scene_update_schema() -> Schema:
    """``foxglove.SceneUpdate``: deletions then entities."""
    deletion = _obj(
        "foxglove.SceneEntityDeletion",
        "Command to remove previously published entities",
        {
            "timestamp": time_schema("Timestamp of the deletion"),
            "type": _enum(
                "foxglove.SceneEntityDeletionType",
                "Type of deletion action to perform",
                {"MATCHING_ID": 0, "ALL": 1},
            ),
            "id": _str("Identifier which must match if type is MATCHING_ID"),
        },
    )
    return _obj(
        "foxglove.SceneUpdate",
        "An update to the entities displayed in a 3D scene",
        {
            "deletions": _array(deletion, "Scene entities to delete"),
            "entities": _array(scene_entity_schema(), "Scene entities to add or replace"),
        },
    )


def frame_transforms_schema() -> Schema:
    """``foxglove.FrameTransforms``: a list of ``foxglove.FrameTransform``."""
    transform = _obj(
        "foxglove.FrameTransform",
        "A transform between two reference frames in 3D space",
        {
            "timestamp": time_schema("Timestamp of transform"),
            "parent_frame_id": _str("Name of the parent frame"),
            "child_frame_id": _str("Name of the child frame"),
            "translation": vector3_schema("Translation component of the transform"),
            "rotation": quaternion_schema("Rotation component of the transform"),
        },
    )
    return _obj(
        "foxglove.FrameTransforms",
        "An array of FrameTransform messages",
        {"transforms": _array(transform, "Array of transforms")},
    )


def log_schema() -> Schema:
    """``foxglove.Log``."""
    return _obj(
        "foxglove.Log",
        "A log message",
        {
            "timestamp": time_schema("Timestamp of log message"),
            "level": _enum("foxglove.LogLevel", "Log level", LOG_LEVELS),
            "message": _str("Log message"),
            "name": _str("Process or node name"),
            "file": _str("Filename"),
            "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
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
                "q": _numbers("Joint positions (rad or m), model joint order"),
                "dq": _numbers("Joint velocities (rad/s or m/s)"),
                "command": _numbers(
                    "Command: dq (rad/s) at the velocity level, ddq (rad/s^2) at the "
                    "acceleration level, tau (N m) at the torque level"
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


@dataclass(frozen=True)
class Topic:
    """One channel of ``run.mcap``.

    Attributes:
        topic: the MCAP topic name.
        schema_name: the schema name Foxglove keys on.
        schema_json: the JSON schema text (``jsonschema`` encoding).
    """

    topic: str
    schema_name: str
    schema_json: str

    @property
    def schema(self) -> Schema:
        """The schema as a fresh dict."""
        return json.loads(self.schema_json)


def _topic(topic: str, schema: Schema) -> Topic:
    return Topic(topic, schema["title"], json.dumps(schema, separators=(",", ":")))


TOPICS: dict[str, Topic] = {
    "state": _topic("/analyzer/state", state_schema()),
    "tasks": _topic("/analyzer/tasks", tasks_schema()),
    "solver": _topic("/analyzer/solver", solver_schema()),
    "events": _topic("/analyzer/events", log_schema()),
    "tf": _topic("/tf", frame_transforms_schema()),
    "scene": _topic("/scene", scene_update_schema()),
}
"""Every topic by short key; the contract with the runner, the reader and the layout."""

CASE_METADATA = "analyzer.case"
ENVIRONMENT_METADATA = "analyzer.environment"
