"""``run.mcap`` writer on the Foxglove SDK: zstd chunks, an index, optional live view.

Log and publish times of every message are the simulated time in ns from the start of
the run. Topics and schemas: :data:`analyzer.log.schemas.TOPICS`.

Decisions:

* **The SDK's MCAP writer** (``foxglove-sdk``: Rust, zstd chunks, chunk and message
  indexes, summary) with one :class:`foxglove.Context` per log, so channels of two logs in
  one process never mix. The ``analyzer.*`` topics are JSON with our JSON schemas;
  ``/tf``, ``/scene`` and ``/analyzer/events`` are the SDK's typed channels of Foxglove's
  own messages (protobuf, official schemas in the file).
* **One logger, every sink.** A live view (:mod:`analyzer.log.live`) is a second sink of
  the same context (the SDK's WebSocket server): the same channels carry the same
  messages to the file and to Foxglove, paced at (a multiple of) real time.
* **Encoding here, from arrays.** The run loop records steps in a columnar
  :class:`analyzer.simulation.record.RunRecord` and hands them over in batches
  (:meth:`RunLogger.write_steps`): each JSON message is encoded by orjson (numpy arrays
  natively, NaN/inf as ``null``, about 1 µs) and logged as bytes. All logging work
  happens between steps, on the caller's thread, measured in :attr:`RunLogger.log_time_s`
  (the live view's pacing waits excluded).
* **Events in time order.** An event is held until the steps up to its time are written,
  so the file and the live view carry every message in simulated-time order.
* **Crash safety.** Finished chunks are on disk; steps are handed over whole, so the file
  holds only complete steps. While the file is finished SIGINT is deferred
  (:func:`analyzer.signals.sigint_deferred`) so a Ctrl-C cannot leave it half-way through
  a record. ``__exit__`` always finishes the file (held events, summary, index, footer)
  and never swallows the exception.
* **Metadata values.** ``analyzer.case`` stores every value as a string: non-strings as
  JSON; a string is stored as is unless it would itself parse as JSON (``"123"``,
  ``"true"``), in which case it is stored JSON-quoted, so the reader's rule "JSON-decode
  when possible" restores every value exactly.

Size: one logger class; its lifecycle, the per-step messages of every topic (the optional
``/analyzer/contacts`` of runs with contacts included) and the held events share the
channels and the live pacing, which a split would pass around.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import foxglove as fg
import numpy as np
import orjson
from foxglove import channels as fc
from foxglove import messages as fm

import analyzer.log.foxglove as foxglove
from analyzer.errors import ModelError
from analyzer.log.live import LiveSession, LiveView
from analyzer.log.schemas import CASE_METADATA, ENVIRONMENT_METADATA, LOG_LEVELS, TOPICS
from analyzer.log.schemas import READ_TOPIC_REGISTRY as ALL_TOPICS
from analyzer.provenance import environment_info
from analyzer.signals import sigint_deferred

LIVE_BATCH_S = 1.0 / 30.0
"""Simulated time in s between two writes of a run served live (about one frame at 30 Hz)."""

CHUNK_SIZE = 1024 * 1024  # bytes of uncompressed messages per MCAP chunk
_TYPED_CHANNELS = {
    "tf": fc.FrameTransformsChannel,
    "scene": fc.SceneUpdateChannel,
    "events": fc.LogChannel,
}
"""The SDK's channel of each Foxglove-typed topic (protobuf, the official schema)."""
_LOG_LEVEL = {name: getattr(fm.LogLevel, name.capitalize()) for name in LOG_LEVELS}

__all__ = ["CHUNK_SIZE", "RunLogger", "environment_info", "metadata_value", "to_ns"]


def time_msg(ns: int) -> dict[str, int]:
    """The ``timestamp`` field (``sec``, ``nsec``) of an ``analyzer.*`` JSON message."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def to_ns(t: float) -> int:
    """Simulated time in s -> integer ns (the MCAP log time).

    Raises:
        ValueError: ``t`` is negative or not finite.
    """
    t = float(t)
    if not (math.isfinite(t) and t >= 0.0):
        raise ValueError(f"t: expected a finite simulated time >= 0 s, got {t!r}")
    return round(t * 1e9)


def _metadata_default(obj: Any) -> Any:
    """numpy arrays/scalars -> Python numbers/lists; any other object (a TOML date, a
    Path) -> str (for ``json.dumps(default=...)``)."""
    if isinstance(obj, np.ndarray | np.generic):
        return obj.tolist()
    return str(obj)


def metadata_value(value: Any) -> str:
    """One ``analyzer.case`` metadata value as a string (see the module decisions).

    Objects JSON cannot represent (dates, paths) are stored as their ``str``.
    """
    if isinstance(value, str):
        try:
            json.loads(value)
        except ValueError:
            return value
        return json.dumps(value)
    return json.dumps(value, default=_metadata_default)


def _write_failure_errno(path: Path) -> int:
    """The likely errno of a failed write to ``path`` (the SDK reports none): EFBIG when
    the file reached the process's file-size limit, ENOSPC when its file system is full,
    else EIO."""
    import resource

    try:
        soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
        size = path.stat().st_size if path.exists() else 0
        if soft != resource.RLIM_INFINITY and size >= soft - 64 * 1024:
            return errno.EFBIG
        fs = os.statvfs(path.parent)
        if fs.f_bavail == 0:
            return errno.ENOSPC
    except OSError:
        pass
    return errno.EIO


class RunLogger:
    """Writes one run to ``run.mcap`` through the Foxglove SDK; use as a context manager.

    Example::

        with RunLogger(path, case=meta, environment=None, urdf_path=urdf,
                       link_names=links, link_poses=poses, visuals=visuals) as log:
            log.event(0.0, "start")                 # held until its step is written
            log.write_steps(record, start, stop)    # steps of a columnar RunRecord

    Each topic is an SDK channel of this logger's own :class:`foxglove.Context`, so two
    loggers in one process never share a channel; a ``live`` view adds the SDK's
    WebSocket server to that context. ``contact_frames`` (contact task -> its frame, a
    link) adds, at each /tf, the force arrow of every active contact to ``/scene``
    (:func:`analyzer.log.foxglove.force_update`); runs without contacts write none.

    Attributes:
        path: the MCAP file.
        log_time_s: wall time in s spent in the logger so far (setup, steps, events,
            finishing; the live view's pacing waits excluded), to be reported separately
            from the controller time.
        steps: number of steps logged.
        environment: the ``analyzer.environment`` record written (set on entry when not
            given).
    """

    def __init__(
        self,
        path: Path,
        *,
        case: Mapping[str, Any],
        environment: Mapping[str, Any] | None,
        urdf_path: Path | None,
        link_names: Sequence[str],
        link_poses: Callable[[np.ndarray], Mapping[str, np.ndarray]],
        visuals: Sequence[Any],
        extra_entities: Sequence[fm.SceneEntity] = (),
        contact_frames: Mapping[str, str] | None = None,
        tf_rate_hz: float = 100.0,
        chunk_size: int = CHUNK_SIZE,
        live: LiveView | None = None,
    ) -> None:
        if not tf_rate_hz > 0:
            raise ValueError(f"tf_rate_hz: expected a positive rate in Hz, got {tf_rate_hz!r}")
        self.path = Path(path)
        self._case = dict(case)
        self.environment = None if environment is None else dict(environment)
        self._urdf_path = None if urdf_path is None else Path(urdf_path)
        self._links = tuple(link_names)
        self._link_poses = link_poses
        base = None if self._urdf_path is None else self._urdf_path.parent
        # validate the scene now so a bad model fails before any file is written
        self._entities = foxglove.visual_entities(visuals, self._links, base)
        self._entities += list(extra_entities)
        self._contact_frames = dict(contact_frames or {})
        for name, frame in self._contact_frames.items():
            if frame not in self._links:
                raise ModelError(None, f"frame '{frame}' of contact '{name}'", "a logged link")
        self._drawn: set[str] = set()  # contacts whose force arrow is on /scene
        self._tf_period_ns = round(1e9 / tf_rate_hz)
        self._next_tf_ns = 0
        self._chunk_size = int(chunk_size)
        self._live_view = live
        self._live: LiveSession | None = None
        self._writer: Any = None
        self._context: Any = None
        self._channels: dict[str, Any] = {}
        self._events: list[tuple[int, fm.Log]] = []  # held until their step is written
        self._closed = False
        self.log_time_s = 0.0
        self.steps = 0

    def batch_steps(self, dt: float, default: int) -> int:
        """Steps the run loop records between two writes: ``default``, or about
        :data:`LIVE_BATCH_S` of simulated time when a live view is served, so the view moves
        smoothly instead of in jumps of ``default`` steps."""
        if self._live_view is None:
            return default
        return max(1, min(default, round(LIVE_BATCH_S / dt)))

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> RunLogger:
        t0 = time.perf_counter()
        if self._writer is not None or self._closed:
            raise RuntimeError(f"{self.path}: a RunLogger can be entered only once")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        urdf = self._read_urdf()
        context = self._context = fg.Context()  # channels close when it is collected
        self._channels = {key: self._channel(key, context) for key in TOPICS}
        if self._live_view is not None:  # serves the channels; may wait for a client
            self._live = self._live_view.open(context)
        options = fg.mcap.MCAPWriteOptions(
            compression=fg.mcap.MCAPCompression.Zstd, chunk_size=self._chunk_size, profile=""
        )
        try:
            with self._io("the file header"):
                self._writer = fg.open_mcap(
                    str(self.path), allow_overwrite=True, context=context, writer_options=options
                )
                self._write_header(urdf)
        except BaseException:
            self._stop_live()
            raise
        self.log_time_s += time.perf_counter() - t0 - self._waited_s()
        return self

    @staticmethod
    def _channel(key: str, context: Any) -> Any:
        """The SDK channel of topic ``key``: typed (protobuf) or JSON with our schema."""
        topic = ALL_TOPICS[key]
        if key in _TYPED_CHANNELS:
            return _TYPED_CHANNELS[key](topic.topic, context=context)
        schema = fg.Schema(
            name=topic.schema_name, encoding="jsonschema", data=topic.schema_json.encode()
        )
        return fg.Channel(topic.topic, schema=schema, message_encoding="json", context=context)

    def _write_header(self, urdf: bytes | None) -> None:
        """Metadata, the URDF attachment and the ``/scene`` at t = 0."""
        w = self._writer
        w.write_metadata(CASE_METADATA, {str(k): metadata_value(v) for k, v in self._case.items()})
        if self.environment is None:
            self.environment = {str(k): str(v) for k, v in environment_info().items()}
        env = self.environment
        w.write_metadata(ENVIRONMENT_METADATA, {str(k): str(v) for k, v in env.items()})
        if urdf is not None:
            w.attach(
                log_time=0,
                create_time=0,
                name=self._urdf_path.name,
                media_type="application/xml",
                data=urdf,
            )
        self._channels["scene"].log(foxglove.scene_update(self._entities), log_time=0)

    @contextlib.contextmanager
    def _io(self, what: str) -> Iterator[None]:
        """SDK write errors (``RuntimeError("FoxgloveError: ...")``) as an ``OSError`` that
        names the file and what was being written."""
        try:
            yield
        except RuntimeError as exc:
            if "FoxgloveError" not in str(exc):
                raise
            code = _write_failure_errno(self.path)
            reason = os.strerror(code) if code != errno.EIO else str(exc)
            raise OSError(code, f"{reason} (writing {what})", str(self.path)) from None

    def _read_urdf(self) -> bytes | None:
        if self._urdf_path is None:
            return None
        try:
            return self._urdf_path.read_bytes()
        except OSError as exc:
            raise ModelError(self._urdf_path, "URDF file", f"a readable file ({exc})") from None

    def _waited_s(self) -> float:
        """Wall time in s the live view spent waiting (for a client, for real time)."""
        return 0.0 if self._live is None else self._live.waited_s

    def _stop_live(self) -> None:
        if self._live is not None:
            self._live.close()

    def __exit__(self, *exc: Any) -> bool:
        """Finish the file (held events, summary, index) and let any exception through."""
        self.close()
        return False

    def close(self) -> None:
        """Finish the file and stop the live view (idempotent)."""
        if self._closed or self._writer is None:
            self._closed = True
            return
        t0, waited = time.perf_counter(), self._waited_s()
        self._closed = True
        try:
            with sigint_deferred(), self._io("the summary and index"):
                self._log_events_until(None)
                for channel in self._channels.values():
                    channel.close()
                self._writer.close()
        finally:
            self._stop_live()
        self.log_time_s += time.perf_counter() - t0 - (self._waited_s() - waited)

    # ------------------------------------------------------------------ writing
    def _check_open(self) -> None:
        if self._writer is None or self._closed:
            raise RuntimeError(f"{self.path}: log outside the 'with RunLogger(...)' block")

    def _tf_due(self, ns: int) -> bool:
        """True at most once per tf period of simulated time (the first step always)."""
        if ns < self._next_tf_ns:
            return False
        self._next_tf_ns = ns + self._tf_period_ns
        return True

    def _log_events_until(self, ns: int | None) -> None:
        """Log the held events up to ``ns`` (every one when None), in the order given."""
        events, channel = self._events, self._channels["events"]
        n = 0
        while n < len(events) and (ns is None or events[n][0] <= ns):
            channel.log(events[n][1], log_time=events[n][0])
            n += 1
        del events[:n]

    def write_steps(self, record: Any, start: int, stop: int) -> None:
        """Log steps ``start .. stop - 1`` of a columnar record (state, tasks, solver, /tf,
        and the held events up to each step), paced by the live view if any.

        The record (:class:`analyzer.simulation.record.RunRecord`) has already flagged steps
        with non-finite numbers (orjson writes them as ``null``).
        """
        t0, waited = time.perf_counter(), self._waited_s()
        self._check_open()
        dumps, opt = orjson.dumps, orjson.OPT_SERIALIZE_NUMPY
        level, channels = record.level, self._channels
        tf, links, poses = channels["tf"], self._links, self._link_poses
        pace = None if self._live is None else self._live.pace
        tasks = record.task_message_batches(start, stop)
        contacts = record.contact_message_batches(start, stop)
        if record.contact_names and "contacts" not in channels:  # first batch: its channel
            channels["contacts"] = self._channel("contacts", self._context)
        violated = record.violated_levels(start, stop).tolist()
        with self._io(f"the messages of steps {start} to {stop - 1}"):  # once per batch
            for k in range(start, stop):
                ns = int(record.ns[k])
                if pace is not None:
                    pace(ns)
                if self._events:
                    self._log_events_until(ns)
                for key, msg in step_messages(
                    ns,
                    float(record.t[k]),
                    record.q[k],
                    record.dq[k],
                    record.command[k],
                    level,
                    next(tasks),
                    record.stack_lists[k],
                    float(record.step_time_s[k]),
                    int(record.qp_count[k]),
                    record.status[k],
                    bool(record.found[k]),
                    bool(record.first_call[k]),
                    int(record.qp_retries[k]),
                    violated[k - start],
                ):
                    channels[key].log(dumps(msg, option=opt), log_time=ns)
                if record.contact_names:
                    msg = {"timestamp": time_msg(ns), "t": float(record.t[k]), **next(contacts)}
                    channels["contacts"].log(dumps(msg, option=opt), log_time=ns)
                if self._tf_due(ns):
                    at = poses(record.q[k])
                    tf.log(foxglove.frame_transforms(ns, at, links), log_time=ns)
                    if self._contact_frames:
                        channels["scene"].log(self._force_update(ns, record, k, at), log_time=ns)
        self.steps += stop - start
        self.log_time_s += time.perf_counter() - t0 - (self._waited_s() - waited)

    def _force_update(
        self, ns: int, record: Any, k: int, at: Mapping[str, np.ndarray]
    ) -> fm.SceneUpdate:
        """The ``/scene`` update of step ``k``: an arrow per active contact with a finite
        force (at its frame's position in ``at``), deletions of the arrows drawn before
        whose contact no longer qualifies."""
        arrows = {}
        for i, (name, d) in enumerate(zip(record.contact_names, record.contact_dims, strict=True)):
            f = record.forces[k, d][:3]
            if (
                name in self._contact_frames
                and record.contact_active[k, i]
                and np.isfinite(f).all()
            ):
                arrows[name] = (at[self._contact_frames[name]][:3, 3], f)
        removed = sorted(self._drawn - set(arrows))
        self._drawn = set(arrows)
        return foxglove.force_update(ns, arrows, removed)

    def event(self, t: float, message: str, *, level: str = "INFO", name: str = "schedule") -> None:
        """A ``foxglove.Log`` message on ``/analyzer/events``, logged with the first step
        written at or after ``t`` (or when the file is finished).

        Args:
            t: simulated time in s of the event.
            message: text shown in Foxglove's Log panel.
            level: one of ``UNKNOWN DEBUG INFO WARNING ERROR FATAL``.
            name: the source (``schedule``, ``solver``, ...).

        Raises:
            ValueError: unknown ``level`` or invalid ``t``.
        """
        t0 = time.perf_counter()
        self._check_open()
        if level not in LOG_LEVELS:
            raise ValueError(f"event level: expected one of {list(LOG_LEVELS)}, got {level!r}")
        ns = to_ns(t)
        msg = fm.Log(
            timestamp=foxglove.timestamp(ns),
            level=_LOG_LEVEL[level],
            message=str(message),
            name=str(name),
            file="",
            line=0,
        )
        self._events.append((ns, msg))
        self.log_time_s += time.perf_counter() - t0


def step_messages(
    ns: int,
    t: float,
    q: Any,
    dq: Any,
    command: Any,
    level: str,
    tasks: list[dict[str, Any]],
    stack: list[list[str]],
    step_time_s: float,
    qp_count: int,
    status: str,
    found: bool,
    first_call: bool = False,
    qp_retries: int = 0,
    violated_levels: int = 0,
) -> tuple[tuple[str, dict[str, Any]], ...]:
    """The ``state``, ``tasks`` and ``solver`` messages of one step (schemas in
    :mod:`analyzer.log.schemas`); arrays may be numpy (encoded by orjson)."""
    stamp = time_msg(ns)
    return (
        (
            "state",
            {"timestamp": stamp, "t": t, "q": q, "dq": dq, "command": command, "level": level},
        ),
        ("tasks", {"timestamp": stamp, "t": t, "tasks": tasks, "stack": stack}),
        (
            "solver",
            {
                "timestamp": stamp,
                "t": t,
                "step_time_s": step_time_s,
                "qp_count": qp_count,
                "status": status,
                "found": found,
                "first_call": first_call,
                "qp_retries": qp_retries,
                "violated_levels": violated_levels,
            },
        ),
    )
