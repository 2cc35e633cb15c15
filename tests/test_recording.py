"""Tests of swarmrt.runtime.recording: MCAP round trips, footer-less and truncated files, and a real SIGKILL."""

from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from swarmrt.core.errors import UsageError
from swarmrt.runtime.recording import (
    EVENT_SCHEMA,
    EVENT_TOPIC,
    TRANSITION_SCHEMA,
    TRANSITION_TOPIC,
    VERDICT_SCHEMA,
    VERDICT_TOPIC,
    Recorder,
    open_supervisor_log,
    open_transition_log,
    read_records,
    summarize,
)

REPO = Path(__file__).resolve().parent.parent


def transition(i: int, robot: int = 3) -> dict[str, Any]:
    return {
        "robot": robot,
        "src": f"s{i}",
        "dst": f"s{i + 1}",
        "label": "go" * (i % 5),  # records of varying length
        "round": i // 4,
        "hlc": [1_000_000 + i, i % 3],
        "seq": i,
        "step": 2 * i,
        "master": 0,
        "restarts": 0,
        "wall_ns": 1_700_000_000_000_000_000 + i,
    }


def verdict(i: int) -> dict[str, Any]:
    return {
        "verdict": "agree",
        "text": f"round {i} agreed",
        "robots": [0, 1, 2],
        "round": i,
        "start": [5, 0],
        "end": None,
    }


def conforms(value: Any, schema: dict[str, Any]) -> bool:
    """The subset of JSON Schema the swarmrt schemas use: type, properties, required, items, min/maxItems."""
    kinds = schema.get("type")
    if kinds is not None:
        names = [kinds] if isinstance(kinds, str) else kinds
        checks = {
            "object": lambda v: isinstance(v, dict),
            "array": lambda v: isinstance(v, list),
            "string": lambda v: isinstance(v, str),
            "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
            "null": lambda v: v is None,
        }
        if not any(checks[name](value) for name in names):
            return False
    if isinstance(value, dict):
        if any(key not in value for key in schema.get("required", [])):
            return False
        props = schema.get("properties", {})
        if any(not conforms(value[key], sub) for key, sub in props.items() if key in value):
            return False
    if isinstance(value, list):
        if not schema.get("minItems", 0) <= len(value) <= schema.get("maxItems", len(value)):
            return False
        if "items" in schema and not all(conforms(v, schema["items"]) for v in value):
            return False
    return True


def test_schemas_describe_the_records() -> None:
    for schema in (TRANSITION_SCHEMA, VERDICT_SCHEMA, EVENT_SCHEMA):
        assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
        assert set(schema["required"]) <= set(schema["properties"])
        json.dumps(schema)  # plain data
    assert set(TRANSITION_SCHEMA["required"]) == set(transition(0))
    assert conforms(transition(7), TRANSITION_SCHEMA)
    assert not conforms({**transition(7), "hlc": [1, 2, 3]}, TRANSITION_SCHEMA)
    assert not conforms({**transition(7), "round": "1"}, TRANSITION_SCHEMA)
    assert conforms(verdict(1), VERDICT_SCHEMA)
    assert conforms({**verdict(1), "end": [9, 1]}, VERDICT_SCHEMA)
    assert not conforms({**verdict(1), "end": [9]}, VERDICT_SCHEMA)
    assert conforms({"kind": "robot_lost", "robot": 2}, EVENT_SCHEMA)
    assert not conforms({"robot": 2}, EVENT_SCHEMA)


def test_round_trip_several_channels(tmp_path: Path) -> None:
    path = tmp_path / "deep" / "er" / "sup.mcap"  # missing directories are created
    expected: list[tuple[str, dict[str, Any], int]] = []
    with open_supervisor_log(path, fsync=False) as rec:
        assert rec.path == path
        for i in range(30):
            topic, record = [
                (TRANSITION_TOPIC, transition(i)),
                (VERDICT_TOPIC, verdict(i)),
                (EVENT_TOPIC, {"kind": "tick", "n": i, "nested": {"x": [1.5, None, "é"]}}),
            ][i % 3]
            rec.write(topic, record, log_time_ns=1000 + i)
            expected.append((topic, record, 1000 + i))
    assert rec.closed
    rec.close()  # idempotent
    assert read_records(path) == expected
    summary = summarize(path)
    assert summary["records"] == 30
    assert summary["topics"] == {TRANSITION_TOPIC: 10, VERDICT_TOPIC: 10, EVENT_TOPIC: 10}
    assert (summary["first_log_time_ns"], summary["last_log_time_ns"]) == (1000, 1029)
    assert summary["closed"] is True


def test_channel_is_idempotent_and_topics_must_be_registered(tmp_path: Path) -> None:
    with Recorder(tmp_path / "r.mcap", fsync=False) as rec:
        first = rec.channel("/a", "A", {"type": "object"})
        assert rec.channel("/a", "A", {"type": "object"}) == first
        assert rec.channel("/b", "A", {"type": "object"}) != first
        with pytest.raises(ValueError, match="already registered"):
            rec.channel("/a", "A", {"type": "array"})
        with pytest.raises(ValueError, match="'/nope'"):
            rec.write("/nope", {"x": 1}, 1)
        with pytest.raises(ValueError, match="log_time_ns"):
            rec.write("/a", {"x": 1}, -1)
    with pytest.raises(ValueError, match="closed"):
        rec.write("/a", {"x": 1}, 1)
    assert read_records(tmp_path / "r.mcap") == []


def test_footerless_file_reads_back_every_record(tmp_path: Path) -> None:
    path = tmp_path / "robot3.mcap"
    rec = open_transition_log(path, fsync=False)
    try:
        for i in range(40):
            rec.write(TRANSITION_TOPIC, transition(i), log_time_ns=i + 1)
            # each write is in the file at once, without close()
            assert len(read_records(path)) == i + 1
        with open(path, "rb") as f, pytest.raises(EndOfFile):  # the stock reader gives up on it
            list(StreamReader(f).records)
        assert read_records(path) == [(TRANSITION_TOPIC, transition(i), i + 1) for i in range(40)]
        assert summarize(path)["closed"] is False
    finally:
        rec.close()
    assert summarize(path)["closed"] is True


def test_truncated_at_every_byte_reads_a_prefix_and_never_raises(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    rec = open_transition_log(path, fsync=False)
    try:
        for i in range(5):
            rec.write(TRANSITION_TOPIC, transition(i), log_time_ns=i)
        last_start = path.stat().st_size
        rec.write(TRANSITION_TOPIC, transition(5), log_time_ns=5)
        data = path.read_bytes()
    finally:
        rec.close()
    full = [(TRANSITION_TOPIC, transition(i), i) for i in range(6)]
    assert len(data) > last_start + 100
    cut = tmp_path / "cut.mcap"
    for size in range(len(data) + 1):
        cut.write_bytes(data[:size])
        got = read_records(cut)
        assert got == full[: len(got)], size
        if last_start <= size < len(data):
            assert got == full[:5], size  # inside the last record: every earlier one, nothing partial
    assert read_records(cut) == full


def test_package_reader_opens_a_closed_file(tmp_path: Path) -> None:
    path = tmp_path / "sup.mcap"
    with open_supervisor_log(path) as rec:
        rec.write(TRANSITION_TOPIC, transition(1), log_time_ns=10)
        rec.write(VERDICT_TOPIC, verdict(1), log_time_ns=20, publish_time_ns=15)
        rec.write(EVENT_TOPIC, {"kind": "start"}, log_time_ns=30)
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "swarmrt"
        summary = reader.get_summary()
        assert summary is not None
        assert summary.statistics is not None
        assert summary.statistics.message_count == 3
        seen = []
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            assert schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            seen.append(
                (channel.topic, json.loads(schema.data)["title"], json.loads(message.data), message.publish_time)
            )
    assert seen == [
        (TRANSITION_TOPIC, "swarmrt.Transition", transition(1), 10),
        (VERDICT_TOPIC, "swarmrt.Verdict", verdict(1), 15),
        (EVENT_TOPIC, "swarmrt.Event", {"kind": "start"}, 30),
    ]
    schemas = {s.name: json.loads(s.data) for s in summary.schemas.values()}
    assert schemas == {
        "swarmrt.Transition": TRANSITION_SCHEMA,
        "swarmrt.Verdict": VERDICT_SCHEMA,
        "swarmrt.Event": EVENT_SCHEMA,
    }


def test_concurrent_writers_interleave_whole_records(tmp_path: Path) -> None:
    path = tmp_path / "t.mcap"
    with open_transition_log(path, fsync=False) as rec:

        def work(robot: int) -> None:
            for i in range(100):
                rec.write(TRANSITION_TOPIC, transition(i, robot=robot), log_time_ns=i)

        threads = [threading.Thread(target=work, args=(r,)) for r in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=10)
    records = read_records(path)
    for robot in range(4):
        assert [r for _, r, _ in records if r["robot"] == robot] == [transition(i, robot=robot) for i in range(100)]


def test_errors_name_the_file(tmp_path: Path) -> None:
    missing = tmp_path / "missing.mcap"
    with pytest.raises(UsageError, match=r"missing.mcap.*does not exist"):
        read_records(missing)
    text = tmp_path / "notes.txt"
    text.write_text("hello, this is not an MCAP file\n")
    with pytest.raises(UsageError, match=r"notes.txt.*not an MCAP"):
        read_records(text)
    with pytest.raises(UsageError, match=r"notes.txt.*not an MCAP"):
        summarize(text)
    tiny = tmp_path / "tiny"
    tiny.write_bytes(b"MC")
    with pytest.raises(UsageError, match=r"tiny.*not an MCAP"):
        read_records(tiny)
    blocked = tmp_path / "notes.txt" / "robot.mcap"  # its "directory" is a file
    with pytest.raises(UsageError, match=r"cannot write recording .*notes.txt/robot.mcap"):
        Recorder(blocked)
    with pytest.raises(UsageError, match="cannot write recording"):
        Recorder(tmp_path)  # a directory


CHILD = """
import sys
from swarmrt.runtime.recording import TRANSITION_TOPIC, open_transition_log
rec = open_transition_log(sys.argv[1], fsync=sys.argv[2] == "1")
for i in range(1_000_000):
    rec.write(TRANSITION_TOPIC, {"seq": i, "pad": "x" * (i % 300)}, log_time_ns=i + 1)
    sys.stdout.write(f"{i}\\n")
    sys.stdout.flush()
"""


@pytest.mark.parametrize("fsync", [True, False], ids=["fsync", "nofsync"])
def test_sigkill_loses_no_reported_record(tmp_path: Path, fsync: bool) -> None:
    path = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), "1" if fsync else "0"], stdout=subprocess.PIPE, cwd=REPO, env=env
    )
    assert proc.stdout is not None
    reported: list[int] = []
    buffer = b""
    try:
        fd = proc.stdout.fileno()
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            deadline = time.monotonic() + 20
            while len(reported) < 50 and time.monotonic() < deadline:
                if not sel.select(timeout=0.5):
                    continue
                chunk = os.read(fd, 65536)
                if not chunk:
                    break
                buffer += chunk
                *lines, buffer = buffer.split(b"\n")
                reported += [int(line) for line in lines]
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
            # whatever the child reported before it died counts too
            for _ in range(10_000):
                chunk = os.read(fd, 65536)
                if not chunk:
                    break
                buffer += chunk
        reported += [int(line) for line in buffer.split(b"\n")[:-1]]
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    assert len(reported) >= 50
    assert reported == list(range(len(reported)))
    seqs = [record["seq"] for _, record, _ in read_records(path)]
    assert seqs == list(range(len(seqs)))
    # every reported record is there; at most the one written but not yet reported is extra
    assert len(reported) <= len(seqs) <= len(reported) + 1
    assert summarize(path)["closed"] is False


def test_a_record_written_without_flush_reaches_the_file_at_the_next_flush_in_order(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    rec = open_transition_log(path, fsync=False)
    rec.write(TRANSITION_TOPIC, transition(0), 1, flush=False)
    rec.write(TRANSITION_TOPIC, transition(1), 2, flush=False)
    assert read_records(path) == []  # still in the process: a kill now loses both, and nothing after them
    rec.flush()
    assert read_records(path) == [(TRANSITION_TOPIC, transition(0), 1), (TRANSITION_TOPIC, transition(1), 2)]
    rec.write(TRANSITION_TOPIC, transition(2), 3, flush=False)
    rec.write(TRANSITION_TOPIC, transition(3), 4)  # a flushing write takes the earlier one with it
    assert [r[2] for r in read_records(path)] == [1, 2, 3, 4]
    rec.close()
    rec.flush()  # closed: nothing to do


def test_the_robots_durable_store_flushes_its_recording_before_each_save(tmp_path: Path) -> None:
    from robots.process import FileStore, TracedStore
    from swarmrt.core.consensus import Durable
    from swarmrt.runtime.durable import Saved

    rec = open_transition_log(tmp_path / "r.mcap", fsync=False)
    store = TracedStore(FileStore(tmp_path / "d.durable"), rec)
    rec.write(TRANSITION_TOPIC, transition(0), 1, flush=False)
    store.save(Saved(Durable(round=2), 0))
    assert read_records(tmp_path / "r.mcap") == [(TRANSITION_TOPIC, transition(0), 1)]
    assert store.load() == Saved(Durable(round=2), 0)
    store.store.close()
    rec.close()
