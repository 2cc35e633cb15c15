"""The robot's durable record as an append-only log: every save that returned survives a SIGKILL.

:class:`robots.process.FileStore` appends one CRC-checked record per save instead of rewriting and
renaming the file.  These tests cut the log at every byte, corrupt it, read the format before the log,
compact it, and kill a process that saves as fast as it can, then check that what comes back is the
last record whose save had returned.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import pytest

from robots.process import DURABLE_MAGIC, CorruptRecord, FileStore
from swarmrt.core.consensus import Durable
from swarmrt.runtime.durable import Saved, saved_to_obj

ROOT = Path(__file__).resolve().parent.parent


def saved(i: int, path: object = None) -> Saved:
    return Saved(Durable(round=i, promised=(i, 1), accepted=((i, 1), 2), led=i - 1, path=path), restarts=i % 3)


def test_round_trip_and_the_last_save_wins(tmp_path: Path) -> None:
    store = FileStore(tmp_path / "r.durable")
    assert store.load() is None
    for i in range(50):
        store.save(saved(i, ((0.1 * i, 0.2), (0.3, 0.4)) if i % 2 else None))
    assert store.load() == saved(49, ((4.9, 0.2), (0.3, 0.4)))
    assert FileStore(tmp_path / "r.durable").load() == saved(49, ((4.9, 0.2), (0.3, 0.4)))
    assert (tmp_path / "r.durable").read_bytes().startswith(DURABLE_MAGIC)
    store.close()


@pytest.mark.parametrize("fsync", [False, True])
def test_a_log_cut_anywhere_gives_the_last_whole_record(tmp_path: Path, fsync: bool) -> None:
    path = tmp_path / "r.durable"
    store = FileStore(path, fsync=fsync)
    store.save(saved(1))
    one = path.stat().st_size
    store.save(saved(2))
    data = path.read_bytes()
    store.close()
    for cut in range(len(DURABLE_MAGIC), len(data) + 1):  # the header and the first record go in one write
        path.write_bytes(data[:cut])
        want = None if cut < one else saved(1) if cut < len(data) else saved(2)
        assert FileStore(path).load() == want, cut
    for cut in (0, 1, len(DURABLE_MAGIC) - 1):  # never left by a killed writer (a rename puts the file there)
        path.write_bytes(data[:cut])
        with pytest.raises(CorruptRecord, match="corrupt at byte 0: not a durable log"):
            FileStore(path).load()


def test_a_torn_tail_ends_the_log_and_a_restarted_writer_starts_a_clean_one(tmp_path: Path) -> None:
    path = tmp_path / "r.durable"
    store = FileStore(path)
    for i in range(3):
        store.save(saved(i))
    store.close()
    data = path.read_bytes()[:-1]  # the last record cut short
    path.write_bytes(data)
    again = FileStore(path)
    assert again.load() == saved(1)
    again.save(saved(7))  # the first save of a process rewrites the log: nothing torn stays before it
    again.save(saved(8))
    assert FileStore(path).load() == saved(8)
    assert path.stat().st_size < len(data)
    again.close()


def test_the_format_before_the_log_is_read(tmp_path: Path) -> None:
    path = tmp_path / "r.durable"
    path.write_bytes(msgpack.packb(saved_to_obj(saved(4)), use_bin_type=True))
    store = FileStore(path)
    assert store.load() == saved(4)
    store.save(saved(5))
    assert FileStore(path).load() == saved(5)
    store.close()
    path.write_bytes(b"\xc1 not a record")
    with pytest.raises(CorruptRecord, match="corrupt at byte 0"):
        FileStore(path).load()


def test_the_log_is_compacted(tmp_path: Path) -> None:
    path = tmp_path / "r.durable"
    store = FileStore(path)
    store.COMPACT_BYTES = 2048
    for i in range(500):
        store.save(saved(i))
        assert path.stat().st_size <= 2048
    assert FileStore(path).load() == saved(499)
    store.close()


WRITER = """
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[3])
from robots.process import FileStore
from swarmrt.core.consensus import Durable
from swarmrt.runtime.durable import Saved
store = FileStore(Path(sys.argv[1]), fsync=sys.argv[2] == "1")
i = 0
while True:
    i += 1
    path = tuple((0.5, float(j)) for j in range(i % 300))  # records of every length, across pages
    store.save(Saved(Durable(round=i, promised=(i, 0), led=i - 1, path=path), 0))
    print(i, flush=True)  # acknowledged: the save returned
"""


@pytest.mark.parametrize("run", range(4))
def test_every_acknowledged_save_survives_sigkill(tmp_path: Path, run: int) -> None:
    path = tmp_path / "r.durable"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path), "0", str(ROOT)],
        stdout=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert first.strip() == b"1"
        time.sleep(0.05 + 0.07 * run)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=10)
    acknowledged = int(out.split()[-1]) if out.split() else 1
    got = FileStore(path).load()
    assert got is not None
    # the save after the last acknowledged one may have made it too, not more
    assert got.durable.round in (acknowledged, acknowledged + 1)
    assert got.durable.path == tuple((0.5, float(j)) for j in range(got.durable.round % 300))
