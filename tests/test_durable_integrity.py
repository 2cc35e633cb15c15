"""The durable log refuses damage that a killed writer cannot have left, naming the file and the offset.

A torn tail (the last record cut short, at any byte) is what a crash mid-write leaves: it is skipped
and the record before it comes back.  A flipped bit anywhere else -- in any record but the last, in
a head, in the last record when it is whole -- is not: loading past it would start the robot with
its promises rolled back, so the store raises :class:`robots.process.CorruptRecord` and the robot
process exits 2 with one line, before it joins the swarm.
"""

from __future__ import annotations

import os
import re
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import msgpack
import pytest

from robots.process import DURABLE_MAGIC, DURABLE_MAGIC_2, CorruptRecord, FileStore
from swarmrt.core.consensus import Durable
from swarmrt.runtime.durable import Saved, saved_to_obj

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "robots" / "specs" / "paper_corrected.yaml"


def saved(i: int) -> Saved:
    path = tuple((0.5 * i, float(j)) for j in range(i % 4))
    return Saved(Durable(round=i, promised=(i, 1), accepted=((i, 1), 2), led=i - 1, path=path), restarts=i % 3)


def write_log(path: Path, n: int) -> list[int]:
    """``n`` records saved through the store; the byte offset of each record, and the file's end."""
    store = FileStore(path)
    offsets = []
    for i in range(n):
        offsets.append(path.stat().st_size if i else len(DURABLE_MAGIC))
        store.save(saved(i))
    store.close()
    return [*offsets, path.stat().st_size]


def test_a_torn_tail_at_every_byte_of_the_last_record_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "r.durable"
    offsets = write_log(path, 6)
    data = path.read_bytes()
    last = offsets[-2]
    for cut in range(last, len(data)):
        path.write_bytes(data[:cut])
        assert FileStore(path).load() == saved(4), cut
    path.write_bytes(data)
    assert FileStore(path).load() == saved(5)


def test_a_flipped_bit_in_any_record_but_the_last_refuses_naming_file_and_offset(tmp_path: Path) -> None:
    path = tmp_path / "r.durable"
    offsets = write_log(path, 6)
    data = path.read_bytes()
    for rec in range(5):
        for byte in range(offsets[rec], offsets[rec + 1]):
            for bit in range(8):
                bad = bytearray(data)
                bad[byte] ^= 1 << bit
                path.write_bytes(bytes(bad))
                with pytest.raises(CorruptRecord) as e:
                    FileStore(path).load()
                assert e.value.offset == offsets[rec], (rec, byte, bit)
                text = str(e.value)
                assert f"{path}: the durable record is corrupt at byte {offsets[rec]}:" in text
                assert "\n" not in text


def test_a_flipped_bit_in_the_whole_last_record_refuses_too(tmp_path: Path) -> None:
    path = tmp_path / "r.durable"
    offsets = write_log(path, 3)
    data = path.read_bytes()
    for byte in range(offsets[2], offsets[3]):
        bad = bytearray(data)
        bad[byte] ^= 0x10
        path.write_bytes(bytes(bad))
        with pytest.raises(CorruptRecord, match=f"corrupt at byte {offsets[2]}:"):
            FileStore(path).load()


def test_the_refusal_says_what_is_wrong(tmp_path: Path) -> None:
    path = tmp_path / "r.durable"
    offsets = write_log(path, 4)
    data = bytearray(path.read_bytes())
    data[offsets[1] + 20] ^= 0x01  # a payload byte of record 1
    path.write_bytes(bytes(data))
    with pytest.raises(CorruptRecord, match=r"payload of record 1 does not match its CRC \(\d+ more bytes follow it\)"):
        FileStore(path).load()
    data[offsets[1] + 20] ^= 0x01
    data[offsets[2]] ^= 0x01  # the length of record 2
    path.write_bytes(bytes(data))
    with pytest.raises(CorruptRecord, match="the head of record 2 fails its check"):
        FileStore(path).load()
    path.write_bytes(b"\x00" * 40)
    with pytest.raises(CorruptRecord, match="corrupt at byte 0: not a durable log"):
        FileStore(path).load()


def test_the_log_before_checked_heads_is_still_read_and_refused_where_it_can_be(tmp_path: Path) -> None:
    path = tmp_path / "r.durable"
    records = []
    for i in range(3):
        payload = msgpack.packb(saved_to_obj(saved(i)), use_bin_type=True)
        records.append(struct.pack("<II", len(payload), zlib.crc32(payload)) + payload)
    path.write_bytes(DURABLE_MAGIC_2 + b"".join(records))
    assert FileStore(path).load() == saved(2)
    path.write_bytes(DURABLE_MAGIC_2 + b"".join(records)[:-3])  # torn
    assert FileStore(path).load() == saved(1)
    bad = bytearray(DURABLE_MAGIC_2 + b"".join(records))
    bad[len(DURABLE_MAGIC_2) + 8 + 3] ^= 0x04
    path.write_bytes(bytes(bad))
    with pytest.raises(CorruptRecord, match=f"corrupt at byte {len(DURABLE_MAGIC_2)}:"):
        FileStore(path).load()
    path.write_bytes(DURABLE_MAGIC_2 + b"".join(records))
    store = FileStore(path)
    assert store.load() == saved(2)
    store.save(saved(3))  # the first save rewrites the log in today's format
    store.close()
    assert path.read_bytes().startswith(DURABLE_MAGIC)
    assert FileStore(path).load() == saved(3)


def test_the_robot_process_refuses_a_corrupt_record_with_one_line_and_exit_2(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    path = run / "robot-1.durable"
    offsets = write_log(path, 6)
    data = bytearray(path.read_bytes())
    data[offsets[2] + 14] ^= 0x20
    path.write_bytes(bytes(data))
    env = {**os.environ, "SWARMRT_KEY": "ab" * 32, "PYTHONPATH": str(ROOT)}
    p = subprocess.run(
        [sys.executable, "-m", "robots", "--id", "1", "--spec", str(SPEC), "--run-dir", str(run), "--swarm", "t"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    want = rf"robot 1: error: {re.escape(str(path))}: the durable record is corrupt at byte {offsets[2]}: .*"
    assert re.fullmatch(want, lines[0]), lines[0]
    assert "Traceback" not in p.stderr
    assert path.read_bytes() == bytes(data), "the refused record was left as it was"
    assert not list(run.glob("robot-1*.mcap")), "the robot acted (opened its log) before refusing"
