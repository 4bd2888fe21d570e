"""``run.mcap`` reader: the logged run as numpy arrays (:class:`RunData`).

A finished file is read through its index (``mcap.reader.make_reader``). A file without
a valid summary/footer (the process was killed) is scanned record by record up to the
first incomplete record, best effort; :attr:`RunData.complete` tells which case it was.
A step is kept only when its state, tasks and solver messages are all present (they
share the step's log time), so a file cut inside a step ends at the previous one.

``null`` numbers (non-finite values, unavailable residuals) read back as NaN.

Messages are decoded through the schemas the file carries (:class:`LogDecoders`, an
``mcap`` decoder factory): JSON topics by :func:`json.loads`, Foxglove's protobuf types
(``/analyzer/events`` is a ``foxglove.Log``) by ``google.protobuf`` from the
``FileDescriptorSet`` of the schema record, so logs whose events were JSON (older
writers) read the same.
"""

from __future__ import annotations

import functools
import json
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import zstandard
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import DecodeError
from mcap.decoder import DecoderFactory
from mcap.exceptions import InvalidMagic, McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from analyzer.errors import AnalyzerError
from analyzer.log.contacts import ContactSeries, com_series, contact_series
from analyzer.log.schemas import (
    CASE_METADATA,
    ENVIRONMENT_METADATA,
    LOG_LEVELS,
    READ_TOPIC_REGISTRY,
)
from analyzer.stack import Stack, as_stack

_LEVEL_NAMES = {v: k for k, v in LOG_LEVELS.items()}
RECORD_ERRORS = (McapError, EOFError, struct.error, ValueError, zstandard.ZstdError)
"""What the ``mcap`` readers raise on an incomplete or corrupt record (a truncated file)."""
READ_TOPICS = ("state", "tasks", "solver", "events", "contacts")
"""The topics :func:`read_run` reads (``/tf`` and ``/scene`` are for Foxglove)."""


class LoggedEvent(NamedTuple):
    """One ``/analyzer/events`` message: time (s), level name, source name, text."""

    t: float
    level: str
    name: str
    message: str


@dataclass(frozen=True, eq=False)
class TaskSeries:
    """One task over the K logged steps (NaN / level -1 where it was not logged).

    Attributes:
        level: (K,) int, 0 = highest, -1 = not in the stack.
        activation: (K,) in [0, 1].
        value, target, error: (K, d) in the task's units.
        error_norm, residual, truncated_residual: (K,).
    """

    level: np.ndarray
    activation: np.ndarray
    value: np.ndarray
    target: np.ndarray
    error: np.ndarray
    error_norm: np.ndarray
    residual: np.ndarray
    truncated_residual: np.ndarray

    @property
    def dim(self) -> int:
        """Dimension d of the task value."""
        return int(self.value.shape[1])


@dataclass(frozen=True, eq=False)
class RunData:
    """A logged run, one row per step.

    Attributes:
        path: the MCAP file.
        t: (K,) simulated time in s.
        q: (K, nq) (a floating base: base position, quaternion xyzw, then the joints).
        dq, command: (K, nv) (a floating base: base linear and angular velocity in the
            base frame, then the joints; ``nv == nq`` on a fixed base).
        step_time_s: (K,) wall time of each controller step in s.
        qp_count: (K,) int.
        found: (K,) bool.
        status: solver status per step.
        tasks: per task name, in the order of the first tasks message.
        stacks: nominal stack per step.
        events: ``/analyzer/events`` messages in time order.
        case: the ``analyzer.case`` metadata, JSON-decoded.
        environment: the ``analyzer.environment`` metadata.
        control_level: ``velocity`` | ``acceleration`` | ``torque`` (from the state messages,
            else the case's ``level``; ``""`` when unknown).
        complete: False when the file had no valid index (read by a best-effort scan).
        attachments: names of the attachments (the URDF).
        first_call: (K,) bool, True where the controller built a plan (its one-off
            initialisation call; kept out of the timing statistics); None: not logged.
        qp_retries: (K,) int, cold retries of each step after a failed solve (0 in logs
            written before they were logged); None: not known.
        joint_names: names of the actuated joints in the order of q (the ``joint_names``
            key of the ``analyzer.case`` metadata), empty when the log does not record them.
        contacts: per contact task, its :class:`ContactSeries` (empty without contacts).
        dynamics_residual: (K,) ``‖M v̇ + h − Sᵀ τ − Σ Jᵀ f‖∞`` of each step (N, N m) of
            a run with contacts, else None (:mod:`analyzer.simulation.contact_columns`).
        com: (K, 3) the centre of mass in the world (m) of a run with contacts, else None.
    """

    path: Path
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    command: np.ndarray
    step_time_s: np.ndarray
    qp_count: np.ndarray
    found: np.ndarray
    status: list[str]
    tasks: dict[str, TaskSeries]
    stacks: list[Stack]
    events: list[LoggedEvent]
    case: dict[str, Any]
    environment: dict[str, str]
    control_level: str = ""
    complete: bool = True
    attachments: tuple[str, ...] = field(default_factory=tuple)
    joint_names: tuple[str, ...] = ()
    first_call: np.ndarray | None = None
    qp_retries: np.ndarray | None = None
    contacts: dict[str, ContactSeries] = field(default_factory=dict)
    dynamics_residual: np.ndarray | None = None
    com: np.ndarray | None = None

    @property
    def steps(self) -> int:
        """Number K of logged steps."""
        return int(self.t.shape[0])

    @property
    def floating(self) -> bool:
        """True for a floating-base run: q holds 7 base numbers and dq 6 before the joints."""
        return self._offsets != (0, 0)

    @property
    def _offsets(self) -> tuple[int, int]:
        """Where the actuated joints start in q and in dq / command."""
        n = len(self.joint_names)
        if n and self.q.shape[1] - n == 7 and self.dq.shape[1] - n == 6:
            return 7, 6
        return 0, 0

    @property
    def joint_q(self) -> np.ndarray:
        """(K, n) positions of the actuated joints (q without a floating base's pose)."""
        return self.q[:, self._offsets[0] :]

    @property
    def joint_dq(self) -> np.ndarray:
        """(K, n) rates of the actuated joints (dq without a floating base's twist)."""
        return self.dq[:, self._offsets[1] :]

    @property
    def joint_command(self) -> np.ndarray:
        """(K, n) the command of the actuated joints (without a floating base's rows; a
        floating base's torque-level command is the joints' τ already)."""
        n = len(self.joint_names)
        if n and self.command.shape[1] == n:
            return self.command
        return self.command[:, self._offsets[1] :]

    @property
    def base_position(self) -> np.ndarray | None:
        """(K, 3) a floating base's position in the world (m), None on a fixed base."""
        return self.q[:, :3] if self.floating else None

    @property
    def name(self) -> str:
        """The case name (the file's parent folder name when the case has none)."""
        return str(self.case.get("name") or self.path.parent.name or self.path.stem)


@dataclass
class _Records:
    """Raw decoded content of a file."""

    messages: dict[str, list[tuple[int, Any]]]
    metadata: dict[str, dict[str, str]]
    attachments: list[str]
    complete: bool


@functools.lru_cache(maxsize=32)
def protobuf_class(name: str, descriptor_set: bytes) -> Any:
    """The message class of type ``name`` from a serialized ``FileDescriptorSet`` (the
    data of an MCAP schema record with encoding ``protobuf``).

    Raises:
        AnalyzerError: ``name`` is not in the set, or its files' dependencies are missing.
    """
    files = list(descriptor_pb2.FileDescriptorSet.FromString(descriptor_set).file)
    pool = descriptor_pool.DescriptorPool()
    added: set[str] = set()
    while files:  # dependencies first, whatever the order of the set
        ready = [f for f in files if set(f.dependency) <= added]
        if not ready:
            missing = sorted(set(files[0].dependency) - added)
            raise AnalyzerError(f"protobuf schema {name!r}: expected the files {missing}")
        for f in ready:
            pool.Add(f)
            added.add(f.name)
        files = [f for f in files if f.name not in added]
    try:
        return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
    except KeyError:
        raise AnalyzerError(f"protobuf schema: expected a message type {name!r}") from None


class LogDecoders(DecoderFactory):
    """``mcap`` decoder factory of the log's encodings: ``json`` (a dict) and
    ``protobuf`` (a message of the class built from the file's schema)."""

    def decoder_for(
        self, message_encoding: str, schema: Schema | None
    ) -> Callable[[bytes], Any] | None:
        if message_encoding == "json":
            return json.loads
        if message_encoding == "protobuf" and schema is not None:
            return protobuf_class(schema.name, bytes(schema.data)).FromString
        return None


DECODE_ERRORS = (ValueError, DecodeError)
"""What a decoder raises on bytes that do not match their schema (a corrupt message)."""


def _indexed(path: Path) -> _Records | None:
    """Read through the summary; None when the file has no usable index."""
    topics = {READ_TOPIC_REGISTRY[k].topic: k for k in READ_TOPICS}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[LogDecoders()])
        try:
            summary = reader.get_summary()
        except RECORD_ERRORS:
            return None
        if summary is None or not summary.chunk_indexes:
            return None
        msgs: dict[str, list[tuple[int, Any]]] = {k: [] for k in READ_TOPICS}
        # file order (no heap merge): messages are keyed by log time afterwards
        for _, channel, message, decoded in reader.iter_decoded_messages(
            topics=list(topics), log_time_order=False
        ):
            msgs[topics[channel.topic]].append((message.log_time, decoded))
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        atts = [a.name for a in reader.iter_attachments()]
    return _Records(msgs, meta, atts, True)


def _scan(path: Path) -> _Records:
    """Read record by record until the first incomplete one (truncated file)."""
    topics = {READ_TOPIC_REGISTRY[k].topic: k for k in READ_TOPICS}
    msgs: dict[str, list[tuple[int, Any]]] = {k: [] for k in READ_TOPICS}
    meta: dict[str, dict[str, str]] = {}
    atts: list[str] = []
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[str, Callable[[bytes], Any] | None]] = {}
    factory = LogDecoders()
    with open(path, "rb") as f:
        records = StreamReader(f).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except RECORD_ERRORS:
                break
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel) and record.topic in topics:
                decode = factory.decoder_for(record.message_encoding, schemas.get(record.schema_id))
                channels[record.id] = (topics[record.topic], decode)
            elif isinstance(record, Message) and record.channel_id in channels:
                key, decode = channels[record.channel_id]
                try:
                    data = decode(record.data) if decode is not None else None
                except DECODE_ERRORS:
                    break
                if data is not None:
                    msgs[key].append((record.log_time, data))
            elif isinstance(record, Metadata):
                meta[record.name] = dict(record.metadata)
            elif isinstance(record, Attachment):
                atts.append(record.name)
    return _Records(msgs, meta, atts, False)


def _event(ns: int, m: Any) -> LoggedEvent:
    """A logged event from a ``foxglove.Log`` message (protobuf, or a dict from JSON)."""
    fields = m if isinstance(m, dict) else {f.name: v for f, v in m.ListFields()}
    return LoggedEvent(
        ns * 1e-9,
        _LEVEL_NAMES.get(fields.get("level", 0), "UNKNOWN"),
        str(fields.get("name", "")),
        str(fields.get("message", "")),
    )


def decode_metadata_value(s: str) -> Any:
    """Inverse of :func:`analyzer.log.writer.metadata_value`: JSON when it parses."""
    try:
        return json.loads(s)
    except ValueError:
        return s


def _floats(rows: Iterable[Any], width: int | None = None) -> np.ndarray:
    """(K, n) float array from lists of numbers/None (None -> NaN, short rows NaN-padded)."""
    rows = [[np.nan if x is None else x for x in (r or [])] for r in rows]
    n = max((len(r) for r in rows), default=0) if width is None else width
    out = np.full((len(rows), n), np.nan)
    for i, r in enumerate(rows):
        m = min(len(r), n)
        out[i, :m] = r[:m]
    return out


def _scalars(values: Iterable[Any]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _task_series(steps: list[list[dict[str, Any]]]) -> dict[str, TaskSeries]:
    """Per-task arrays from the ``tasks`` field of each step."""
    names: list[str] = []
    for step in steps:
        names += [t["name"] for t in step if t["name"] not in names]
    by_step = [{t["name"]: t for t in step} for step in steps]
    missing: dict[str, Any] = {"level": -1}
    out = {}
    for name in names:
        recs = [s.get(name, missing) for s in by_step]
        dim = max((len(r.get("value") or []) for r in recs), default=0)
        out[name] = TaskSeries(
            level=np.array([int(r.get("level", -1)) for r in recs], dtype=int),
            activation=_scalars(r.get("activation") for r in recs),
            value=_floats((r.get("value") for r in recs), dim),
            target=_floats((r.get("target") for r in recs), dim),
            error=_floats((r.get("error") for r in recs), dim),
            error_norm=_scalars(r.get("error_norm") for r in recs),
            residual=_scalars(r.get("residual") for r in recs),
            truncated_residual=_scalars(r.get("truncated_residual") for r in recs),
        )
    return out


def read_run(path: Path) -> RunData:
    """Read a ``run.mcap`` written by :class:`analyzer.log.RunLogger`.

    Args:
        path: the MCAP file (finished, or truncated by a killed process).

    Returns:
        The run as arrays; steps are those whose state, tasks and solver messages are all
        in the file.
    """
    path = Path(path)
    try:
        rec = _indexed(path) or _scan(path)
    except InvalidMagic:
        raise AnalyzerError(f"{path}: expected an MCAP file (bad magic bytes)") from None
    except (McapError, EOFError, ValueError) as exc:
        raise AnalyzerError(f"{path}: expected a readable MCAP file ({exc})") from None
    for v in rec.messages.values():
        v.sort(key=lambda m: m[0])  # stable: equal times keep their file order
    by_time = {k: dict(rec.messages[k]) for k in ("state", "tasks", "solver")}
    times = sorted(set(by_time["state"]) & set(by_time["tasks"]) & set(by_time["solver"]))
    state = [by_time["state"][ns] for ns in times]
    tasks = [by_time["tasks"][ns] for ns in times]
    solver = [by_time["solver"][ns] for ns in times]
    case = {k: decode_metadata_value(v) for k, v in rec.metadata.get(CASE_METADATA, {}).items()}
    events = [_event(ns, m) for ns, m in rec.messages["events"]]
    level = state[0].get("level", "") if state else str(case.get("level", ""))
    contact_msgs = dict(rec.messages["contacts"])
    contact_steps = [contact_msgs.get(ns, {}) for ns in times]
    return RunData(
        path=path,
        t=_scalars(s["t"] for s in state),
        q=_floats(s["q"] for s in state),
        dq=_floats(s["dq"] for s in state),
        command=_floats(s["command"] for s in state),
        step_time_s=_scalars(s["step_time_s"] for s in solver),
        qp_count=np.array([int(s["qp_count"]) for s in solver], dtype=int),
        found=np.array([bool(s["found"]) for s in solver], dtype=bool),
        first_call=np.array([bool(s.get("first_call", False)) for s in solver], dtype=bool),
        qp_retries=np.array([int(s.get("qp_retries", 0)) for s in solver], dtype=int),
        status=[str(s["status"]) for s in solver],
        tasks=_task_series([m["tasks"] for m in tasks]),
        stacks=[as_stack(m["stack"]) for m in tasks],
        events=events,
        case=case,
        environment=dict(rec.metadata.get(ENVIRONMENT_METADATA, {})),
        control_level=str(level),
        complete=rec.complete,
        attachments=tuple(rec.attachments),
        joint_names=logged_joint_names(case),
        contacts=contact_series(contact_steps) if contact_msgs else {},
        dynamics_residual=(
            _scalars(m.get("dynamics_residual") for m in contact_steps) if contact_msgs else None
        ),
        com=com_series(contact_steps) if contact_msgs else None,
    )


def logged_joint_names(case: dict[str, Any]) -> tuple[str, ...]:
    """The ``joint_names`` of the ``analyzer.case`` metadata; () when absent or not a list of
    strings (logs written before the key existed)."""
    names = case.get("joint_names")
    if isinstance(names, list) and all(isinstance(n, str) for n in names):
        return tuple(names)
    return ()
