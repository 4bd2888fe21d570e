"""``analyzer recover IN.mcap OUT.mcap``: an indexed MCAP from a truncated one.

A run killed before its logger finished (SIGKILL, power loss, a full disk) leaves an MCAP
without summary, index or footer. Foxglove and indexed readers refuse it; the records
written before the cut are intact. :func:`recover` reads the file sequentially with the
``mcap`` library's :class:`~mcap.stream_reader.StreamReader` (chunk CRCs checked) up to
the first incomplete or corrupt record and writes every schema, channel, message,
metadata record and attachment read so far to a new file with the ``mcap``
:class:`~mcap.writer.Writer`, which adds the summary and the index.

Decisions:

* What is recoverable is what the stream reader returns before its first error: whole
  chunks (a chunk cut in the middle cannot be decompressed and is dropped with its
  messages), metadata and attachments. Messages keep their channel, log and publish
  times, sequence number and bytes; channels and schemas keep their names, encodings
  and data (their ids are renumbered by the writer, as in any MCAP rewrite).
* The output is replaced atomically (:func:`analyzer.fileio.atomic_writer`): on any error
  it is left as it was; the input is only read, and the output may not be the input.
* "Nothing recoverable" means no message: an :class:`~analyzer.errors.AnalyzerError`
  naming the file and where the data stopped.
"""

from __future__ import annotations

import contextlib
import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.exceptions import InvalidMagic
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from analyzer.errors import AnalyzerError
from analyzer.fileio import atomic_writer
from analyzer.log.reader import RECORD_ERRORS
from analyzer.log.writer import CHUNK_SIZE


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover` read and wrote.

    Attributes:
        source: the input file.
        target: the written, indexed file.
        messages: per topic, the number of messages written.
        metadata: names of the metadata records written.
        attachments: names of the attachments written.
        complete: True when the input was a whole MCAP (footer reached): nothing was lost.
        stopped: why reading stopped (``footer`` or the reader's error).
        skipped: messages dropped because their channel record was never read.
    """

    source: Path
    target: Path
    messages: dict[str, int]
    metadata: tuple[str, ...]
    attachments: tuple[str, ...]
    complete: bool
    stopped: str
    skipped: int = 0

    @property
    def message_count(self) -> int:
        """Total number of messages written."""
        return sum(self.messages.values())


class _Copier:
    """Copies records read from a stream into an MCAP Writer, renumbering ids."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.started = False
        self.schemas: dict[int, int] = {0: 0}  # input id -> output id (0 = no schema)
        self.pending_schemas: dict[int, Schema] = {}
        self.channels: dict[int, tuple[int, str]] = {}  # input id -> (output id, topic)
        self.counts: Counter[str] = Counter()
        self.metadata: list[str] = []
        self.attachments: list[str] = []
        self.skipped = 0

    def start(self, header: Header | None) -> None:
        if not self.started:
            self.writer.start(
                profile="" if header is None else header.profile,
                library="analyzer recover" if header is None else header.library,
            )
            self.started = True

    def add(self, record: Any) -> None:
        """Copy one record (summary-section repeats of schemas/channels are ignored)."""
        if isinstance(record, Header):
            self.start(record)
            return
        self.start(None)
        if isinstance(record, Schema):
            if record.id not in self.schemas:
                self.schemas[record.id] = self.writer.register_schema(
                    name=record.name, encoding=record.encoding, data=record.data
                )
        elif isinstance(record, Channel):
            if record.id not in self.channels and record.schema_id in self.schemas:
                out = self.writer.register_channel(
                    topic=record.topic,
                    message_encoding=record.message_encoding,
                    schema_id=self.schemas[record.schema_id],
                    metadata=dict(record.metadata),
                )
                self.channels[record.id] = (out, record.topic)
        elif isinstance(record, Message):
            if record.channel_id not in self.channels:
                self.skipped += 1
                return
            out, topic = self.channels[record.channel_id]
            self.writer.add_message(
                channel_id=out,
                log_time=record.log_time,
                data=record.data,
                publish_time=record.publish_time,
                sequence=record.sequence,
            )
            self.counts[topic] += 1
        elif isinstance(record, Metadata):
            self.writer.add_metadata(record.name, dict(record.metadata))
            self.metadata.append(record.name)
        elif isinstance(record, Attachment):
            self.writer.add_attachment(
                create_time=record.create_time,
                log_time=record.log_time,
                name=record.name,
                media_type=record.media_type,
                data=record.data,
            )
            self.attachments.append(record.name)


def _check_paths(source: Path, target: Path) -> None:
    if not source.is_file():
        raise AnalyzerError(f"{source}: expected an existing MCAP file")
    if target.exists() and os.path.samefile(source, target):
        raise AnalyzerError(f"{target}: expected an output file other than the input")
    if not target.parent.is_dir():
        raise AnalyzerError(f"{target}: expected an output file in an existing folder")


def recover(source: str | Path, target: str | Path) -> Recovery:
    """Write every recoverable record of ``source`` to an indexed MCAP ``target``.

    Args:
        source: an MCAP file, finished or truncated.
        target: the output file (replaced atomically; never the input).

    Returns:
        What was recovered.

    Raises:
        AnalyzerError: ``source`` is missing, not an MCAP file, or holds no complete
            message (``target`` is then not written).
        OSError: ``source`` cannot be read or ``target`` cannot be written (naming it).
    """
    source, target = Path(source), Path(target)
    _check_paths(source, target)
    with contextlib.ExitStack() as files:
        try:
            src = files.enter_context(open(source, "rb"))
        except OSError as exc:
            raise AnalyzerError(f"{source}: expected a readable file ({exc.strerror})") from None
        out = files.enter_context(atomic_writer(target))
        writer = Writer(out, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        copier = _Copier(writer)
        stopped, complete = "end of file", False
        records = StreamReader(src, validate_crcs=True).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except InvalidMagic:
                raise AnalyzerError(
                    f"{source}: expected an MCAP file (bad magic bytes), nothing to recover"
                ) from None
            except RECORD_ERRORS as exc:
                why = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                stopped = f"an incomplete or corrupt record ({why})"
                break
            if isinstance(record, Footer):
                stopped, complete = "footer", True
                break
            copier.add(record)
        if not copier.counts:
            raise AnalyzerError(
                f"{source}: expected at least one complete MCAP message, found none "
                f"(reading stopped at {stopped}); nothing to recover"
            )
        writer.finish()
    return Recovery(
        source=source,
        target=target,
        messages=dict(copier.counts),
        metadata=tuple(copier.metadata),
        attachments=tuple(copier.attachments),
        complete=complete,
        stopped=stopped,
        skipped=copier.skipped,
    )
