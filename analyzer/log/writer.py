"""``run.mcap`` writer on the Foxglove SDK: JSON messages, zstd chunks, an index.

Log and publish times of every message are the simulated time in ns from the start of
the run. Topics and schemas: :data:`analyzer.log.schemas.TOPICS`.

Decisions:

* **The SDK's MCAP writer** (``foxglove-sdk``: Rust, zstd chunks, chunk and message
  indexes, summary) with one :class:`foxglove.Context` per log, so channels of two logs in
  one process never mix. Every topic keeps the JSON schema it had (the ``analyzer.*``
  topics, and the ``foxglove.*`` types written as JSON against their published
  definitions), so the reader, Foxglove's Plot panel and the shipped layout read it as
  before.
* **Encoding here, from arrays.** The run loop records steps in a columnar
  :class:`analyzer.simulation.record.RunRecord` and hands them over in batches
  (:meth:`RunLogger.write_steps`): each message is encoded by orjson (numpy arrays
  natively, about 1 µs) and logged as bytes, which the SDK takes in about 8 µs against
  about 30 µs for ``json.dumps`` + the pure-Python ``mcap`` writer (measured). All
  logging work happens between steps, on the caller's thread, measured in
  :attr:`RunLogger.log_time_s`.
* **Crash safety.** Finished chunks are on disk; steps are handed over whole, so the file
  holds only complete steps. While the file is finished SIGINT is deferred (re-raised
  right after) so a Ctrl-C cannot leave it half-way through a record. ``__exit__`` always
  finishes the file (summary, index, footer) and never swallows the exception.
* **Non-finite numbers.** JSON has no NaN/inf and Foxglove cannot parse them: they are
  written as ``null``. :meth:`RunLogger.step` returns False when it had to (the field
  paths are in :attr:`RunLogger.last_sanitised`); the run loop checks its record itself
  (:meth:`~analyzer.simulation.record.RunRecord.step_finite`) and flags the step. ``None``
  given by the runner (e.g. a truncated residual the controller cannot provide) is a
  plain ``null``, not a failure.
* **Metadata values.** ``analyzer.case`` stores every value as a string: non-strings as
  JSON; a string is stored as is unless it would itself parse as JSON (``"123"``,
  ``"true"``), in which case it is stored JSON-quoted, so the reader's rule "JSON-decode
  when possible" restores every value exactly.
"""

from __future__ import annotations

import contextlib
import errno
import importlib.metadata
import json
import math
import os
import platform
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import foxglove as fg
import numpy as np
import orjson

from analyzer.errors import ModelError
from analyzer.log import foxglove
from analyzer.log.schemas import CASE_METADATA, ENVIRONMENT_METADATA, LOG_LEVELS, TOPICS

CHUNK_SIZE = 1024 * 1024  # bytes of uncompressed messages per MCAP chunk
TASK_FIELDS = (
    "name",
    "level",
    "activation",
    "value",
    "target",
    "error",
    "error_norm",
    "residual",
    "truncated_residual",
)


def _json_default(obj: Any) -> Any:
    """numpy scalars/arrays -> Python numbers/lists (for ``json.dumps(default=...)``)."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot log a {type(obj).__name__} as JSON: {obj!r}")


def sanitise(obj: Any, path: str = "", found: list[str] | None = None) -> tuple[Any, list[str]]:
    """``obj`` with every non-finite float replaced by None, and the paths replaced.

    Args:
        obj: a JSON-like value (dicts, lists, numbers, numpy arrays/scalars, strings).
        path: the path of ``obj`` for the report (e.g. ``state.q``).
        found: list the paths are appended to (a new one when None).
    """
    found = [] if found is None else found
    if isinstance(obj, np.ndarray | np.generic):
        obj = _json_default(obj)
    if isinstance(obj, float):
        if math.isfinite(obj):
            return obj, found
        found.append(path)
        return None, found
    if isinstance(obj, Mapping):
        return {
            k: sanitise(v, f"{path}.{k}" if path else str(k), found)[0] for k, v in obj.items()
        }, found
    if isinstance(obj, list | tuple):
        return [sanitise(v, f"{path}[{i}]", found)[0] for i, v in enumerate(obj)], found
    return obj, found


# built once: json.dumps with non-default options builds a new encoder on every call
_ENCODER = json.JSONEncoder(allow_nan=False, separators=(",", ":"), default=_json_default)


def encode(msg: Mapping[str, Any], path: str = "") -> tuple[bytes, list[str]]:
    """Compact JSON of ``msg`` without NaN/inf, and the paths that had to be sanitised."""
    try:
        return _ENCODER.encode(msg).encode(), []
    except ValueError:
        clean, bad = sanitise(msg, path)
        return _ENCODER.encode(clean).encode(), bad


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
    """Like :func:`_json_default`, but any other object (a TOML date, a Path) -> str."""
    try:
        return _json_default(obj)
    except TypeError:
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


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def environment_info() -> dict[str, str]:
    """Versions and machine of the run (``analyzer.environment`` metadata)."""
    return {
        "python": platform.python_version(),
        "casadi": _version("casadi"),
        "pinocchio": _version("pin"),
        "numpy": _version("numpy"),
        "mcap": _version("mcap"),
        "platform": platform.platform(),
        "cpu": _cpu_model(),
        "cores": str(os.cpu_count() or 0),
    }


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Delay SIGINT (Ctrl-C) until the block is done; then deliver it as usual."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[tuple[int, Any]] = []
    previous = signal.signal(signal.SIGINT, lambda sig, frame: caught.append((sig, frame)))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught:
            if callable(previous):
                previous(*caught[0])
            elif previous == signal.SIG_DFL:
                raise KeyboardInterrupt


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
            for k in ...:
                ok = log.step(t=t, q=q, ...)        # one step from its numbers, or
            log.write_steps(record, start, stop)    # steps of a columnar RunRecord

    The MCAP writer is the SDK's (Rust, zstd chunks, indexed summary); each topic is an
    SDK channel of this logger's own :class:`foxglove.Context`, so two loggers in one
    process never share a channel. Messages are JSON encoded here (orjson, about 1 µs a
    message, numpy arrays natively; NaN/inf become ``null``) and handed over as bytes.

    Attributes:
        path: the MCAP file.
        log_time_s: wall time in s spent in the logger so far (setup, steps, events,
            finishing), to be reported separately from the controller time.
        last_sanitised: field paths of the last :meth:`step` whose non-finite values were
            written as null (empty when the step was clean).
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
        extra_entities: Sequence[Mapping[str, Any]] = (),
        tf_rate_hz: float = 100.0,
        chunk_size: int = CHUNK_SIZE,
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
        self._entities = foxglove.visual_entities(visuals, self._links, base) + [
            foxglove.complete_entity(e) for e in extra_entities
        ]
        self._tf_period_ns = round(1e9 / tf_rate_hz)
        self._next_tf_ns = 0
        self._chunk_size = int(chunk_size)
        self._writer: Any = None
        self._context: Any = None
        self._channels: dict[str, Any] = {}
        self._closed = False
        self.log_time_s = 0.0
        self.last_sanitised: tuple[str, ...] = ()
        self.steps = 0

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> RunLogger:
        t0 = time.perf_counter()
        if self._writer is not None or self._closed:
            raise RuntimeError(f"{self.path}: a RunLogger can be entered only once")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        urdf = self._read_urdf()
        context = self._context = fg.Context()  # channels close when it is collected
        self._channels = {
            key: fg.Channel(
                topic.topic,
                schema=fg.Schema(
                    name=topic.schema_name, encoding="jsonschema", data=topic.schema_json.encode()
                ),
                message_encoding="json",
                context=context,
            )
            for key, topic in TOPICS.items()
        }
        options = fg.mcap.MCAPWriteOptions(
            compression=fg.mcap.MCAPCompression.Zstd, chunk_size=self._chunk_size, profile=""
        )
        with self._io("the file header"):
            self._writer = fg.open_mcap(
                str(self.path), allow_overwrite=True, context=context, writer_options=options
            )
            w = self._writer
            w.write_metadata(
                CASE_METADATA, {str(k): metadata_value(v) for k, v in self._case.items()}
            )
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
            scene, _ = encode(foxglove.scene_update_msg(self._entities), "scene")
            self._channels["scene"].log(scene, log_time=0)
        self.log_time_s += time.perf_counter() - t0
        return self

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

    def __exit__(self, *exc: Any) -> bool:
        """Finish the file (summary, index) and let any exception through."""
        t0 = time.perf_counter()
        self.close()
        self.log_time_s += time.perf_counter() - t0
        return False

    def close(self) -> None:
        """Finish the file (idempotent)."""
        if self._closed or self._writer is None:
            self._closed = True
            return
        self._closed = True
        with _sigint_deferred(), self._io("the summary and index"):
            for channel in self._channels.values():
                channel.close()
            self._writer.close()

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

    def _log(self, key: str, data: bytes, ns: int) -> None:
        with self._io(f"a {TOPICS[key].topic} message"):
            self._channels[key].log(data, log_time=ns)

    def step(
        self,
        *,
        t: float,
        q: Any,
        dq: Any,
        command: Any,
        level: str,
        tasks: Sequence[Mapping[str, Any]],
        stack: Sequence[Sequence[str]],
        step_time_s: float,
        qp_count: int,
        status: str,
        found: bool,
        first_call: bool = False,
        qp_retries: int = 0,
    ) -> bool:
        """Log one control step (state, tasks, solver, and /tf when due).

        Args:
            t: simulated time in s (>= 0).
            q, dq: joint positions and velocities (nq,).
            command: the logged command (dq, ddq or tau), (nq,).
            level: control level (``velocity`` | ``acceleration`` | ``torque``).
            tasks: one mapping per task with the keys of :data:`TASK_FIELDS`.
            stack: nominal stack, highest level first.
            step_time_s: wall time of the controller step in s.
            qp_count: QPs solved in the step.
            status: solver status.
            found: False when the step failed.
            first_call: True when the controller built a plan in this step.
            qp_retries: cold retries of the step after a failed solve.

        Returns:
            False when a non-finite number had to be written as null (see
            :attr:`last_sanitised`), True otherwise.

        Raises:
            ValueError: ``t`` invalid or a task mapping lacks a key.
        """
        t0 = time.perf_counter()
        self._check_open()
        ns = to_ns(t)
        task_list = [_task_record(task, i) for i, task in enumerate(tasks)]
        messages = step_messages(
            ns,
            float(t),
            np.asarray(q, dtype=float).ravel(),
            np.asarray(dq, dtype=float).ravel(),
            np.asarray(command, dtype=float).ravel(),
            str(level),
            task_list,
            [[str(n) for n in lv] for lv in stack],
            float(step_time_s),
            int(qp_count),
            str(status),
            bool(found),
            bool(first_call),
            int(qp_retries),
        )
        bad: list[str] = []
        for key, msg in messages:
            data, b = encode(msg, key)
            bad += b
            self._log(key, data, ns)
        bad += self._write_tf(ns, np.asarray(q, dtype=float))
        self.steps += 1
        self.last_sanitised = tuple(bad)
        self.log_time_s += time.perf_counter() - t0
        return not bad

    def _write_tf(self, ns: int, q: np.ndarray, encoder: Any = encode) -> list[str]:
        """Log /tf at ``ns`` when due, encoded by ``encoder(msg, path) -> (bytes, the
        sanitised paths)``; the sanitised paths."""
        if not self._tf_due(ns):
            return []
        poses = self._link_poses(q)
        data, bad = encoder(foxglove.frame_transforms_msg(ns, poses, self._links), "tf")
        self._log("tf", data, ns)
        return bad

    def write_steps(self, record: Any, start: int, stop: int) -> None:
        """Log steps ``start .. stop - 1`` of a columnar record (state, tasks, solver, /tf).

        The record (:class:`analyzer.simulation.record.RunRecord`) has already flagged steps with
        non-finite numbers (they are written as ``null``).
        """
        t0 = time.perf_counter()
        self._check_open()
        dumps, opt = orjson.dumps, orjson.OPT_SERIALIZE_NUMPY

        def encoder(msg: Mapping[str, Any], path: str) -> tuple[bytes, list[str]]:
            return dumps(msg, option=opt), []  # the record flagged non-finite steps

        level, channels = record.level, self._channels
        tasks = record.task_message_batches(start, stop)
        violated = record.violated_levels(start, stop).tolist()
        with self._io(f"the messages of steps {start} to {stop - 1}"):  # once per batch
            for k in range(start, stop):
                ns = int(record.ns[k])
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
                self._write_tf(ns, record.q[k], encoder)
        self.steps += stop - start
        self.log_time_s += time.perf_counter() - t0

    def event(self, t: float, message: str, *, level: str = "INFO", name: str = "schedule") -> None:
        """Log one ``foxglove.Log`` message on ``/analyzer/events``.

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
        msg = {
            "timestamp": foxglove.time_msg(ns),
            "level": LOG_LEVELS[level],
            "message": str(message),
            "name": str(name),
            "file": "",
            "line": 0,
        }
        data, _ = encode(msg, "event")
        self._log("events", data, ns)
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
    :mod:`analyzer.log.schemas`); arrays may be numpy (encoded by orjson or :func:`encode`)."""
    stamp = foxglove.time_msg(ns)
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


def _task_record(task: Mapping[str, Any], index: int) -> dict[str, Any]:
    """One entry of ``analyzer.Tasks.tasks`` in schema order.

    Raises:
        ValueError: a key of :data:`TASK_FIELDS` is missing.
    """
    missing = [k for k in TASK_FIELDS if k not in task]
    if missing:
        raise ValueError(f"tasks[{index}]: expected keys {list(TASK_FIELDS)}, missing {missing}")
    return {
        "name": str(task["name"]),
        "level": int(task["level"]),
        "activation": task["activation"],
        "value": task["value"],
        "target": task["target"],
        "error": task["error"],
        "error_norm": task["error_norm"],
        "residual": task["residual"],
        "truncated_residual": task["truncated_residual"],
    }
