"""Finishing a killed writer's recording (:mod:`swarmrt.runtime.recover`, ``swarmrt recover``).

The file comes from a real process that writes with :class:`~swarmrt.runtime.recording.Recorder`
and is killed with SIGKILL; the stock MCAP reader (``mcap.reader.make_reader``) refuses it
before recovery and reads every message after it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from mcap.reader import make_reader

from swarmrt.cli import main
from swarmrt.runtime.recording import TRANSITION_TOPIC, open_transition_log, read_records
from swarmrt.runtime.recover import UNFINISHED, recover

ROOT = Path(__file__).resolve().parent.parent

WRITER = textwrap.dedent(
    """
    import sys, time
    from swarmrt.runtime.recording import open_transition_log, TRANSITION_TOPIC
    rec = open_transition_log(sys.argv[1], fsync=False)
    for i in range(40):
        rec.write(TRANSITION_TOPIC, {"robot": 1, "seq": i, "src": "idle", "dst": "detection", "event": "locate",
                                     "t_ns": 1000 + i, "hlc": [1000 + i, 0]}, 1000 + i)
    print("ready", flush=True)
    time.sleep(60)
    """
)


def _killed_file(tmp_path: Path) -> Path:
    path = tmp_path / "robot-1.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    return path


def _stock(path: Path) -> list[int]:
    with open(path, "rb") as f:
        return [m.log_time for _, _, m in make_reader(f).iter_messages()]


def test_a_killed_writers_file_is_refused_by_the_stock_reader_and_opens_after_recovery(tmp_path: Path) -> None:
    path = _killed_file(tmp_path)
    ours = read_records(path)
    if len(ours) == 0:
        pytest.fail("the writer recorded nothing before it was killed")
    with pytest.raises(Exception):  # noqa: B017 - the stock reader's own error type, whichever it raises
        _stock(path)
    done = recover(path)
    assert not done.finished
    assert done.messages == 40
    assert _stock(path) == [1000 + i for i in range(40)]
    assert read_records(path) == ours  # every record, the same
    assert (tmp_path / ("robot-1.mcap" + UNFINISHED)).read_bytes()[:8] == b"\x89MCAP0\r\n"


def test_a_record_cut_short_stays_in_the_original_and_the_rest_is_kept(tmp_path: Path) -> None:
    path = _killed_file(tmp_path)
    whole = path.read_bytes()
    path.write_bytes(whole + whole[-30:-3])  # a last record cut short
    done = recover(path)
    assert done.torn_bytes == 27
    assert len(_stock(path)) == 40
    assert Path(done.original or "").read_bytes() == whole + whole[-30:-3]


def test_a_finished_file_is_left_alone(tmp_path: Path) -> None:
    path = tmp_path / "closed.mcap"
    with open_transition_log(path, fsync=False) as rec:
        rec.write(TRANSITION_TOPIC, {"robot": 0, "seq": 0}, 5)
    before = path.read_bytes()
    done = recover(path)
    assert done.finished
    assert path.read_bytes() == before
    assert not (tmp_path / ("closed.mcap" + UNFINISHED)).exists()


def test_swarmrt_recover_on_a_run_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _killed_file(tmp_path)
    assert main(["recover", str(tmp_path)]) == 0
    assert "40 messages kept" in capsys.readouterr().out
    assert main(["recover", str(tmp_path / "nope.mcap")]) == 2
