"""Durable MCAP recordings of robot transitions and supervisor verdicts.

Every robot logs each FSM transition to a local file, and the supervisor logs
its verdicts and events, so a run can be taken apart after the fact.  The files
are `MCAP <https://mcap.dev>`_ with JSON-schema channels (schema encoding
``jsonschema``, message encoding ``json``), so Foxglove and the ``mcap`` tools
open them as they are.

The point is durability under a hard kill.  An MCAP writer normally gathers
messages in chunks and writes the summary and footer only when it is closed; a
robot that gets SIGKILL would then leave a file with nothing readable in it.
:class:`Recorder` therefore writes without chunks: the schema and channel of a
topic, and then each message, go to the file as one top-level record, and every
:meth:`Recorder.write` ends with ``flush()`` and, unless turned off,
``os.fsync()``.  Once ``write`` has returned, the record is in the kernel (and,
with fsync, on the disk): a process killed after that loses nothing.

A file whose writer died has no summary and no footer, and its last record may
be cut short; the stock MCAP readers refuse such a file.  :func:`read_records`
walks the records one by one, checks that each one's declared length is really
there before it parses it, and stops quietly at the first incomplete record, so
it returns every complete record of a killed writer's file.  A complete record
that does not parse is corruption, not a kill, and is reported as such.
"""

from __future__ import annotations

import io
import json
import os
import threading
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from swarmrt.core.errors import UsageError

__all__ = [
    "EVENT_SCHEMA",
    "EVENT_TOPIC",
    "TRANSITION_SCHEMA",
    "TRANSITION_TOPIC",
    "VERDICT_SCHEMA",
    "VERDICT_TOPIC",
    "Recorder",
    "open_supervisor_log",
    "open_transition_log",
    "raw_records",
    "read_records",
    "summarize",
]

SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
_DRAFT = "https://json-schema.org/draft/2020-12/schema"
_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = 9  # opcode (1 byte) + record length (8 bytes, little-endian)
_U64 = 1 << 64

# A hybrid-logical-clock stamp: [physical, logical].
_HLC: dict[str, Any] = {"type": "array", "items": {"type": "integer"}, "minItems": 2, "maxItems": 2}

TRANSITION_TOPIC = "/robot/transition"
TRANSITION_SCHEMA: dict[str, Any] = {
    "$schema": _DRAFT,
    "title": "swarmrt.Transition",
    "description": "One FSM transition a robot took.",
    "type": "object",
    "properties": {
        "robot": {"type": "integer", "description": "id of the robot that took the transition"},
        "src": {"type": "string", "description": "FSM state before the transition"},
        "dst": {"type": "string", "description": "FSM state after the transition"},
        "label": {"type": "string", "description": "label of the transition taken"},
        "round": {"type": "integer", "description": "consensus round the robot was in"},
        "hlc": {**_HLC, "description": "hybrid logical clock at the transition: [physical, logical]"},
        "seq": {"type": "integer", "description": "the robot's transition sequence number"},
        "step": {"type": "integer", "description": "executor step of the robot"},
        "master": {"type": "integer", "description": "robot the transitioning robot takes as master"},
        "restarts": {"type": "integer", "description": "how many times this robot has been restarted"},
        "wall_ns": {"type": "integer", "description": "wall-clock time of the transition, ns since the epoch"},
    },
    "required": ["robot", "src", "dst", "label", "round", "hlc", "seq", "step", "master", "restarts", "wall_ns"],
}

VERDICT_TOPIC = "/supervisor/verdict"
VERDICT_SCHEMA: dict[str, Any] = {
    "$schema": _DRAFT,
    "title": "swarmrt.Verdict",
    "description": "A verdict of the supervisor about a window of the run.",
    "type": "object",
    "properties": {
        "verdict": {"type": "string", "description": "short verdict name"},
        "text": {"type": "string", "description": "the verdict explained in one line"},
        "robots": {"type": "array", "items": {"type": "integer"}, "description": "robots the verdict is about"},
        "round": {"type": "integer", "description": "consensus round the verdict is about"},
        "start": {**_HLC, "description": "hybrid logical clock where the window starts"},
        "end": {
            **_HLC,
            "type": ["array", "null"],
            "description": "hybrid logical clock where the window ends; null while it is open",
        },
    },
    "required": ["verdict", "text", "robots", "round", "start", "end"],
}

EVENT_TOPIC = "/supervisor/event"
EVENT_SCHEMA: dict[str, Any] = {
    "$schema": _DRAFT,
    "title": "swarmrt.Event",
    "description": "Something the supervisor noticed or did; free-form apart from its kind.",
    "type": "object",
    "properties": {"kind": {"type": "string", "description": "what kind of event this is"}},
    "required": ["kind"],
    "additionalProperties": True,
}


# json.dumps(record, separators=(",", ":")), without making an encoder for every record
_ENCODER = json.JSONEncoder(separators=(",", ":"))


def _encode_schema(schema: Mapping[str, Any]) -> bytes:
    return json.dumps(schema, separators=(",", ":"), sort_keys=True).encode()


@dataclass(frozen=True)
class _Topic:
    channel_id: int
    schema_name: str
    schema_data: bytes


class Recorder:
    """An MCAP file written one durable record at a time (see the module docstring).

    ``path``'s directory is created if missing; a path that cannot be written raises
    :class:`UsageError` naming it.  An existing file at ``path`` is replaced.  All
    methods are thread-safe.  ``profile`` is the MCAP header's profile name.  With
    ``fsync`` (the default) every record is on the disk when its method returns;
    without it, in the kernel only (enough to survive a killed process, not a lost machine).
    """

    def __init__(self, path: str | Path, *, profile: str = "swarmrt", fsync: bool = True) -> None:
        self.path = Path(path)
        self._fsync = fsync
        self._lock = threading.Lock()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[tuple[str, bytes], int] = {}
        self._sequence: dict[int, int] = {}
        self._closed = False
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        except OSError as exc:
            raise UsageError(f"cannot write recording {str(self.path)!r}: {exc.strerror or exc}") from None
        try:
            self._writer = Writer(self._file, use_chunking=False, compression=CompressionType.NONE)
            self._writer.start(profile=profile, library="swarmrt")
            self._sync()
            if fsync:
                _fsync_dir(self.path.parent)
        except OSError as exc:
            self._file.close()
            raise UsageError(f"cannot write recording {str(self.path)!r}: {exc.strerror or exc}") from None

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run; nothing more can be written then."""
        return self._closed

    def channel(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> int:
        """Register a JSON-schema channel for ``topic`` and return its id.

        Registering a topic again with the same schema returns the same id; with a
        different schema it is a ``ValueError``.  The channel is on disk on return.
        """
        data = _encode_schema(schema)
        with self._lock:
            self._check_open()
            known = self._topics.get(topic)
            if known is not None:
                if (known.schema_name, known.schema_data) != (schema_name, data):
                    raise ValueError(
                        f"topic {topic!r} of recording {str(self.path)!r} is already registered "
                        f"with schema {known.schema_name!r}, not this {schema_name!r}"
                    )
                return known.channel_id
            try:
                schema_id = self._schemas.get((schema_name, data))
                if schema_id is None:
                    schema_id = int(self._writer.register_schema(schema_name, SCHEMA_ENCODING, data))
                    self._schemas[(schema_name, data)] = schema_id
                channel_id = int(self._writer.register_channel(topic, MESSAGE_ENCODING, schema_id))
                self._sync()
            except OSError as exc:
                raise UsageError(f"cannot write recording {str(self.path)!r}: {exc.strerror or exc}") from None
            self._topics[topic] = _Topic(channel_id, schema_name, data)
            self._sequence[channel_id] = 0
            return channel_id

    def write(
        self,
        topic: str,
        record: Mapping[str, Any],
        log_time_ns: int,
        publish_time_ns: int | None = None,
        *,
        flush: bool = True,
    ) -> None:
        """Append ``record`` (JSON-encoded) to ``topic``; it is flushed (and fsynced) on return.

        ``topic`` must have been registered with :meth:`channel`, otherwise ``ValueError``.
        ``publish_time_ns`` defaults to ``log_time_ns``.  With ``flush=False`` the record stays in
        the process until the next write that flushes, or :meth:`flush`: a kill before then loses it
        (and only it, and what was written after it: the file order holds).
        """
        publish = log_time_ns if publish_time_ns is None else publish_time_ns
        for name, value in (("log_time_ns", log_time_ns), ("publish_time_ns", publish)):
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < _U64:
                raise ValueError(f"{name} must be an integer in [0, 2**64), got {value!r}")
        data = _ENCODER.encode(record).encode()
        with self._lock:
            self._check_open()
            known = self._topics.get(topic)
            if known is None:
                raise ValueError(
                    f"topic {topic!r} has no channel in recording {str(self.path)!r}; register it with channel() first"
                )
            sequence = self._sequence[known.channel_id]
            self._sequence[known.channel_id] = (sequence + 1) & 0xFFFFFFFF
            try:
                self._writer.add_message(
                    channel_id=known.channel_id,
                    log_time=log_time_ns,
                    data=data,
                    publish_time=publish,
                    sequence=sequence,
                )
                if flush:
                    self._sync()
            except OSError as exc:
                raise UsageError(f"cannot write recording {str(self.path)!r}: {exc.strerror or exc}") from None

    def flush(self) -> None:
        """Flush (and fsync) what was written with ``flush=False``; nothing once closed."""
        with self._lock:
            if self._closed:
                return
            try:
                self._sync()
            except OSError as exc:
                raise UsageError(f"cannot write recording {str(self.path)!r}: {exc.strerror or exc}") from None

    def close(self) -> None:
        """Write the summary and footer and close the file; closing again does nothing."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()  # type: ignore[no-untyped-call]
                self._sync()
            except OSError as exc:
                raise UsageError(f"cannot write recording {str(self.path)!r}: {exc.strerror or exc}") from None
            finally:
                self._file.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"recording {str(self.path)!r} is closed")

    def _sync(self) -> None:
        self._writer.flush()  # type: ignore[no-untyped-call]  # writes the records built so far and flushes the Python buffer
        if self._fsync:
            os.fsync(self._file.fileno())


def _fsync_dir(directory: Path) -> None:
    """Make the new file's directory entry durable too (where the platform allows it)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def open_transition_log(path: str | Path, fsync: bool = True) -> Recorder:
    """A robot's log: a :class:`Recorder` with the transition channel registered."""
    recorder = Recorder(path, fsync=fsync)
    recorder.channel(TRANSITION_TOPIC, TRANSITION_SCHEMA["title"], TRANSITION_SCHEMA)
    return recorder


def open_supervisor_log(path: str | Path, *, fsync: bool = True) -> Recorder:
    """The supervisor's log: verdict, event and transition channels registered."""
    recorder = Recorder(path, fsync=fsync)
    for topic, schema in ((VERDICT_TOPIC, VERDICT_SCHEMA), (EVENT_TOPIC, EVENT_SCHEMA)):
        recorder.channel(topic, schema["title"], schema)
    recorder.channel(TRANSITION_TOPIC, TRANSITION_SCHEMA["title"], TRANSITION_SCHEMA)
    return recorder


@dataclass
class _Scan:
    records: list[tuple[str, dict[str, Any], int]] = field(default_factory=list)
    closed: bool = False  # the footer was reached: the writer closed the file


def _read(path: str | Path) -> bytes:
    where = str(path)
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise UsageError(f"recording {where!r} does not exist") from None
    except OSError as exc:
        raise UsageError(f"cannot read recording {where!r}: {exc.strerror or exc}") from None


def raw_records(data: bytes, where: str) -> Iterator[tuple[int, bytes, int]]:
    """Every complete top-level record of an MCAP file's bytes as ``(opcode, body, offset)``, up to the footer.

    Stops quietly at an incomplete last record (a killed writer's); the footer is yielded, and
    nothing after it.  A file that is not MCAP raises :class:`UsageError` naming ``where``.
    """
    if len(data) < len(_MAGIC):
        if _MAGIC.startswith(data):  # the writer died before it wrote the magic: no records
            return
        raise UsageError(f"{where!r} is not an MCAP recording (no MCAP magic at its start)")
    if data[: len(_MAGIC)] != _MAGIC:
        raise UsageError(f"{where!r} is not an MCAP recording (no MCAP magic at its start)")
    offset = len(_MAGIC)
    first = True
    while offset + _RECORD_HEAD <= len(data):
        opcode = data[offset]
        length = int.from_bytes(data[offset + 1 : offset + _RECORD_HEAD], "little")
        end = offset + _RECORD_HEAD + length
        if end > len(data):
            return  # the last record is incomplete: its writer was killed while writing it
        if first and opcode != Opcode.HEADER:
            raise UsageError(f"{where!r} is not an MCAP recording (its first record is not a header)")
        first = False
        yield opcode, data[offset + _RECORD_HEAD : end], offset
        if opcode == Opcode.FOOTER:
            return
        offset = end


def _scan(path: str | Path) -> _Scan:
    where = str(path)
    scan = _Scan()
    state = _State(where)
    for opcode, body, offset in raw_records(_read(path), where):
        if opcode == Opcode.FOOTER:
            scan.closed = True
            break
        state.record(opcode, body, offset, scan.records)
    return scan


class _State:
    """Schemas and channels seen so far; turns complete records into (topic, record, log time)."""

    def __init__(self, where: str) -> None:
        self.where = where
        self.channels: dict[int, Channel] = {}

    def record(self, opcode: int, body: bytes, offset: int, out: list[tuple[str, dict[str, Any], int]]) -> None:
        if opcode not in (Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK):
            return  # schemas are not needed to decode JSON; indexes and summary records neither
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.CHANNEL:
                channel = Channel.read(stream)
                self.channels[channel.id] = channel
            elif opcode == Opcode.MESSAGE:
                self.message(Message.read(stream, len(body)), offset, out)
            else:  # a chunk, as other MCAP writers produce
                for inner in breakup_chunk(Chunk.read(stream), validate_crc=True):
                    if isinstance(inner, Channel):
                        self.channels[inner.id] = inner
                    elif isinstance(inner, Message):
                        self.message(inner, offset, out)
        except UsageError:
            raise
        except (McapError, ValueError, LookupError, UnicodeDecodeError) as exc:
            raise UsageError(f"recording {self.where!r} is corrupt: record at byte {offset}: {exc}") from None

    def message(self, message: Message, offset: int, out: list[tuple[str, dict[str, Any], int]]) -> None:
        channel = self.channels.get(message.channel_id)
        if channel is None:
            raise UsageError(
                f"recording {self.where!r} is corrupt: message at byte {offset} is on unknown channel "
                f"{message.channel_id}"
            )
        if channel.message_encoding != MESSAGE_ENCODING:
            raise UsageError(
                f"recording {self.where!r}: topic {channel.topic!r} is encoded as "
                f"{channel.message_encoding!r}; only {MESSAGE_ENCODING!r} can be read"
            )
        try:
            record = json.loads(message.data)
        except ValueError as exc:
            raise UsageError(f"recording {self.where!r} is corrupt: message at byte {offset}: {exc}") from None
        if not isinstance(record, dict):
            raise UsageError(
                f"recording {self.where!r}: message at byte {offset} on {channel.topic!r} is not a JSON object"
            )
        out.append((channel.topic, record, int(message.log_time)))


def read_records(path: str | Path) -> list[tuple[str, dict[str, Any], int]]:
    """Every complete record of ``path`` as ``(topic, record, log_time_ns)``, in file order.

    Works on a file whose writer was killed (no footer, perhaps a partial last
    record): it stops at the last complete record.  A missing file or one that is
    not MCAP raises :class:`UsageError` naming it.
    """
    return _scan(path).records


def summarize(path: str | Path) -> dict[str, Any]:
    """For run reports: record counts per topic, first and last log time, and whether the file was closed."""
    scan = _scan(path)
    topics: dict[str, int] = {}
    for topic, _, _ in scan.records:
        topics[topic] = topics.get(topic, 0) + 1
    times = [log_time for _, _, log_time in scan.records]
    return {
        "path": str(path),
        "records": len(scan.records),
        "topics": topics,
        "first_log_time_ns": min(times) if times else None,
        "last_log_time_ns": max(times) if times else None,
        "closed": scan.closed,
    }
