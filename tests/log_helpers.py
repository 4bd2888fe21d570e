"""Steps for RunLogger tests, written the way the run loop writes them: a columnar
RunRecord handed to RunLogger.write_steps."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from analyzer.log import RunLogger
from analyzer.log.writer import to_ns
from analyzer.simulation.record import RunRecord


def _nan(x: Any) -> Any:
    return np.nan if x is None else x


def record_of(steps: Sequence[Mapping[str, Any]]) -> RunRecord:
    """A RunRecord of ``steps``, each with the keys t, q, dq, command, level, tasks (dicts
    with name, level, activation, value, target, error, error_norm, residual,
    truncated_residual; None = not provided), stack, step_time_s, qp_count, status, found."""
    first = steps[0]
    shapes = [(task["name"], len(task["value"])) for task in first["tasks"]]
    rec = RunRecord(len(steps), len(first["q"]), shapes, first["level"])
    for k, s in enumerate(steps):
        stack = tuple(tuple(level) for level in s["stack"])
        rec.store_step(k, s["t"], to_ns(s["t"]), s["q"], s["dq"], s["command"], stack)
        for i, task in enumerate(s["tasks"]):
            d = rec.dims[i]
            rec.levels[k, i] = task["level"]
            rec.activations[k, i] = _nan(task["activation"])
            rec.values[k, d], rec.targets[k, d] = task["value"], task["target"]
            rec.errors[k, d] = task["error"]
            rec.error_norms[k, i] = _nan(task["error_norm"])
            rec.residuals[k, i] = _nan(task["residual"])
            rec.truncated[k, i] = _nan(task["truncated_residual"])
        rec.store_solver(
            k, s["step_time_s"], s["qp_count"], s["status"], s["found"], s.get("first_call", False)
        )
    return rec


def write_step(log: RunLogger, **step: Any) -> bool:
    """Write one step (keys of :func:`record_of`); False when it holds a non-finite number
    (written as null), as the run loop flags it."""
    rec = record_of([step])
    log.write_steps(rec, 0, 1)
    return rec.step_finite(0)


def decoded_messages(path: Any, topics: Sequence[str] | None = None) -> list[tuple[str, int, dict]]:
    """(topic, log time in ns, message as a dict) of every message of the MCAP at ``path``
    (of ``topics`` only, when given), in log order, decoded through the schemas the file
    carries by the official ``mcap`` reader: the JSON topics as they are, the protobuf ones
    (the Foxglove SDK's ``/tf``, ``/scene``, ``/analyzer/events``) with their field names
    and enums as integers (``level`` 3 = WARNING, 4 = ERROR, as ``foxglove.Log``)."""
    from google.protobuf.json_format import MessageToDict
    from mcap.reader import make_reader

    from analyzer.log.reader import LogDecoders

    out = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[LogDecoders()])
        for _schema, channel, msg, obj in reader.iter_decoded_messages(topics=topics):
            if not isinstance(obj, dict):
                obj = MessageToDict(
                    obj, preserving_proto_field_name=True, use_integers_for_enums=True
                )
            out.append((channel.topic, msg.log_time, obj))
    return out
