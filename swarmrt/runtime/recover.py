"""Finishing the recording of a process that died, so that every MCAP tool opens it.

A :class:`~swarmrt.runtime.recording.Recorder` makes every record durable as it is
written, but only :meth:`~swarmrt.runtime.recording.Recorder.close` writes the
summary and the footer.  A robot killed with SIGKILL leaves a file without them,
perhaps with its last record cut short, which swarmrt's own reader reads and the
stock MCAP readers (and Foxglove) refuse.  :func:`recover` rewrites such a file as
a finished MCAP with the same header, schemas, channels and every complete message
(same channel, sequence number, log and publish times and bytes), then replaces the
original with it.  The original is kept beside it as ``NAME.unfinished`` (with the
cut-short tail, if any), so that nothing is lost; a finished file is left alone.
The new file is written to a temporary name, flushed and fsynced before any rename,
so a crash during recovery leaves the original where it was.
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Header, Message, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from swarmrt.core.errors import UsageError
from swarmrt.runtime.recording import raw_records

__all__ = ["Recovered", "recover", "recover_all"]

UNFINISHED = ".unfinished"  # the suffix the original of a recovered file is kept under


@dataclass(frozen=True)
class Recovered:
    """What :func:`recover` did to one file."""

    path: str  # the file
    finished: bool  # the file had its footer already: nothing was done
    messages: int  # messages in the (new) file
    torn_bytes: int  # bytes after the last complete record (a write cut short), kept in the original only
    original: str | None  # where the original was kept, when the file was rewritten

    def describe(self) -> str:
        """One line for the operator: what was done to the file, and where the original is."""
        if self.finished:
            return f"{self.path}: finished already ({self.messages} messages)"
        torn = f"; {self.torn_bytes} bytes of a record cut short stay in {self.original}" if self.torn_bytes else ""
        return f"{self.path}: finished, {self.messages} messages kept (original kept as {self.original}){torn}"


def _records(data: bytes, where: str) -> tuple[Header | None, list[Schema | Channel | Message], bool, int]:
    header: Header | None = None
    out: list[Schema | Channel | Message] = []
    finished = False
    end = 8 if data else 0
    for opcode, body, offset in raw_records(data, where):
        end = offset + 9 + len(body)
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.HEADER:
                header = Header.read(stream)
            elif opcode == Opcode.SCHEMA:
                out.append(Schema.read(stream))
            elif opcode == Opcode.CHANNEL:
                out.append(Channel.read(stream))
            elif opcode == Opcode.MESSAGE:
                out.append(Message.read(stream, len(body)))
            elif opcode == Opcode.CHUNK:
                out.extend(
                    r
                    for r in breakup_chunk(Chunk.read(stream), validate_crc=True)
                    if isinstance(r, Schema | Channel | Message)
                )
            elif opcode == Opcode.FOOTER:
                finished = True
        except (McapError, ValueError, LookupError) as exc:
            raise UsageError(f"recording {where!r} is corrupt: record at byte {offset}: {exc}") from None
    return header, out, finished, max(len(data) - end, 0)


def recover(path: str | Path) -> Recovered:
    """Finish ``path`` if its writer died (see the module docstring); a finished file is left as it is."""
    path = Path(path)
    where = str(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise UsageError(f"cannot read recording {where!r}: {exc.strerror or exc}") from None
    header, records, finished, torn = _records(data, where)
    messages = sum(isinstance(r, Message) for r in records)
    if finished:
        return Recovered(where, True, messages, 0, None)
    tmp = path.with_name(path.name + ".recovering")
    kept = path.with_name(path.name + UNFINISHED)
    try:
        with open(tmp, "wb") as f:
            _write(f, header, records, where)
            f.flush()
            os.fsync(f.fileno())
        os.replace(path, kept)
        os.replace(tmp, path)
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        raise UsageError(f"cannot finish recording {where!r}: {exc.strerror or exc}") from None
    return Recovered(where, False, messages, torn, str(kept))


def _write(f: io.BufferedWriter, header: Header | None, records: list[Schema | Channel | Message], where: str) -> None:
    writer = Writer(f, use_chunking=False, compression=CompressionType.NONE)
    writer.start(profile=header.profile if header else "", library=header.library if header else "swarmrt")
    schemas: dict[int, int] = {0: 0}  # old schema id -> new (0: no schema)
    channels: dict[int, int] = {}
    for r in records:
        if isinstance(r, Schema):
            if r.id not in schemas:
                schemas[r.id] = int(writer.register_schema(r.name, r.encoding, r.data))
        elif isinstance(r, Channel):
            if r.id not in channels:
                if r.schema_id not in schemas:
                    raise UsageError(
                        f"recording {where!r} is corrupt: channel {r.topic!r} has unknown schema {r.schema_id}"
                    )
                channels[r.id] = int(
                    writer.register_channel(r.topic, r.message_encoding, schemas[r.schema_id], r.metadata)
                )
        else:
            if r.channel_id not in channels:
                raise UsageError(f"recording {where!r} is corrupt: a message on unknown channel {r.channel_id}")
            writer.add_message(channels[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence)
    writer.finish()  # type: ignore[no-untyped-call]


def recover_all(paths: Iterable[str | Path]) -> list[Recovered]:
    """:func:`recover` each MCAP file given, or each ``*.mcap`` in a directory given (a run directory)."""
    out: list[Recovered] = []
    for p in paths:
        p = Path(p)
        files = sorted(p.rglob("*.mcap")) if p.is_dir() else [p]
        out.extend(recover(f) for f in files)
    return out
