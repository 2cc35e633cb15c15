"""End to end: what a robot process keeps across a restart, against ``swarmrt up`` over real Zenoh.

(a) Frames sent to robot 1 are captured with a Zenoh session of the test's own, robot 1 is
restarted (``swarmrt inject restart 1``), the captured frames are put on the bus again: the
restarted robot refuses every one as a replay and counts it.  (b) Robot 1 is killed, one bit in
the middle of its durable record is flipped, it is restarted: it refuses to start from the
damaged record with one line naming the file and the byte offset, exits 2 without acting, and
``swarmrt up`` says so.  Every process is the launcher's and is stopped by it by pid; the test
kills the launcher's process group if it overruns, and closes its own session.
"""

from __future__ import annotations

import json
import os
import re
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from swarmrt.core.consensus import Kind
from swarmrt.core.transport import keys
from swarmrt.runtime.zenoh_transport import ZenohOptions, ZenohTransport
from swarmrt.wire import Opener, Rejected, load_key

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]

ROOT = Path(__file__).resolve().parent.parent
SPEC = str(ROOT / "robots" / "specs" / "paper_corrected.yaml")


def up(run_dir: Path, duration: float) -> subprocess.Popen[str]:
    args = ["up", "--spec", SPEC, "--duration", str(duration), "--seed", "3", "--run-dir", str(run_dir)]
    return subprocess.Popen(
        [sys.executable, "-m", "swarmrt", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def finish(p: subprocess.Popen[str], timeout: float) -> str:
    try:
        out, _ = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, _ = p.communicate(timeout=10)
        pytest.fail(f"swarmrt up overran {timeout} s:\n{out[-3000:]}")
    return out


def stop(p: subprocess.Popen[str]) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate(timeout=10)


def inject(run_dir: Path, *args: str) -> str:
    r = subprocess.run(
        [sys.executable, "-m", "swarmrt", "inject", "--run-dir", str(run_dir), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


def wait_until(what: str, ok: Any, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if ok():
            return
        time.sleep(0.1)
    pytest.fail(f"{what}: not within {timeout} s")


def read_json(path: Path) -> dict[str, Any] | None:
    try:
        obj: dict[str, Any] = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return obj


def record_offsets(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, head length, payload length) of every record of a durable log (today's, or the /2 log)."""
    head = 12 if data.startswith(b"swarmrt-durable/3\n") else 8 if data.startswith(b"swarmrt-durable/2\n") else 0
    out: list[tuple[int, int, int]] = []
    at = 18  # the magic's length
    while head and at + head <= len(data):
        n = struct.unpack_from("<I", data, at)[0]
        if at + head + n > len(data):
            break
        out.append((at, head, n))
        at += head + n
    return out


def test_a_restarted_robot_refuses_the_frames_captured_before_its_restart(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    swarm = up(run_dir, 40)
    session: ZenohTransport | None = None
    try:
        wait_until("run.json", lambda: (run_dir / "run.json").exists(), 30)
        run = json.loads((run_dir / "run.json").read_text())
        key = load_key(run_dir / "swarm.key", {})
        opts = ZenohOptions(connect=tuple(f"tcp/127.0.0.1:{p}" for p in run["ports"]))
        session = ZenohTransport(run["swarm"], opts)
        peek = Opener(key, run["swarm"], run["robots"])
        lock = threading.Lock()
        captured: list[tuple[str, bytes]] = []
        capturing = [True]
        beats: list[dict[str, Any]] = []  # robot 1's heartbeats

        def capture(k: str, payload: bytes) -> None:  # a Zenoh thread
            try:
                env = peek.open(payload)
            except Rejected:
                return
            with lock:
                if capturing[0] and env.sender != 1:
                    captured.append((k, payload))

        def heartbeat(k: str, payload: bytes) -> None:
            try:
                env = peek.open(payload)
            except Rejected:
                return
            if env.kind is Kind.STATS:
                with lock:
                    beats.append(dict(env.body))

        session.subscribe(keys.msg(1), capture)
        session.subscribe(keys.BCAST, capture)
        session.subscribe(keys.stats(1), heartbeat)
        wait_until("8 frames to robot 1", lambda: len(captured) >= 8, 25)
        with lock:
            capturing[0] = False
            frames = list(captured)
        time.sleep(1.5)  # robot 1 has them all by now: it received, opened and accepted them
        said = inject(run_dir, "restart", "1")
        assert "robot-1 restarted" in said, said
        stats_path = run_dir / "robot-1.1.json"  # the second incarnation's counters

        def restarted_and_running() -> bool:
            with lock:
                beating = any(b["restarts"] == 1 for b in beats)
            return beating and (read_json(stats_path) or {}).get("incarnation") == 1

        wait_until("robot 1's second incarnation on the bus", restarted_and_running, 40)
        before = read_json(stats_path) or {}
        replays_before = int(before.get("rejected", {}).get("replay", 0))
        for k, payload in frames:
            session.publish(k, payload)

        def counted() -> bool:
            s = read_json(stats_path) or {}
            return int(s.get("rejected", {}).get("replay", 0)) >= replays_before + len(frames)

        wait_until("the restarted robot counting the replays", counted, 20)
        after = read_json(stats_path) or {}
        assert int(after["rejected"]["replay"]) == replays_before + len(frames), (after["rejected"], len(frames))
        assert after["incarnation"] == 1
        assert after["restarts"] == 1
        time.sleep(1.5)  # a heartbeat after the replays: the counters go on the bus too
        with lock:
            last = [b for b in beats if b["restarts"] == 1][-1]
        assert last["rejected"] >= len(frames)
    finally:
        if session is not None:
            session.close()
        try:
            out = finish(swarm, 150)
        finally:
            stop(swarm)
    assert swarm.returncode == 0, out[-3000:]
    report = json.loads((run_dir / "report.json").read_text())
    assert report["illegal_meta_states"] == 0
    assert report["consensus_disagreements"] == 0


def test_a_robot_whose_durable_record_was_damaged_refuses_to_restart_and_up_says_so(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    swarm = up(run_dir, 30)
    try:
        wait_until("run.json", lambda: (run_dir / "run.json").exists(), 30)
        path = run_dir / "robot-1.durable"
        wait_until(
            "3 records in robot 1's durable log",
            lambda: path.exists() and len(record_offsets(path.read_bytes())) >= 3,
            40,
        )
        said = inject(run_dir, "kill", "1")
        assert "SIGKILL" in said, said
        data = bytearray(path.read_bytes())
        records = record_offsets(bytes(data))
        at, head, n = records[len(records) // 2]  # a record in the middle, followed by intact ones
        data[at + head + n // 2] ^= 0x08
        path.write_bytes(bytes(data))
        said = inject(run_dir, "restart", "1")
        assert "robot-1 restarted" in said, said
        out = finish(swarm, 150)
    finally:
        stop(swarm)
    assert swarm.returncode == 0, out[-3000:]
    line = re.search(r"^  robot-1 ended at [\d.]+ s, not by the launcher \(exit code 2\): (.*)$", out, re.M)
    assert line, out[-3000:]
    assert re.fullmatch(
        rf"robot 1: error: .*robot-1\.durable: the durable record is corrupt at byte {at}: .*", line.group(1)
    ), line.group(1)
    assert path.read_bytes() == bytes(data), "the damaged record was rewritten"
    assert not (run_dir / "robot-1.1.mcap").exists(), "it acted"
    assert not (run_dir / "robot-1.1.json").exists(), "it acted"
    log = (run_dir / "robot-1.log").read_text()
    assert "Traceback" not in log
