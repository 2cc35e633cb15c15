"""End to end: forged liveliness tokens and oversized frames against real processes over real Zenoh.

An outsider on the Zenoh network (no swarm key) may declare any liveliness token and publish any
bytes.  Here a separate OS process declares tokens on ``robot/²/alive``, ``robot/99/alive``,
``robot/01/alive`` and on a real robot's key, ``robot/1/alive``; then robot 1 is killed with
SIGKILL.  The supervisor, a dashboard and the other robots must keep running, and must see robot
1 down within a bound although a token for it stays.  A second test sends a robot frames far over
the size limit and checks that they are rejected (and, up to Zenoh's own limit, counted) without
the robot's memory growing by their size.

Every process is started here or by :class:`swarmrt.runtime.launch.Swarm` and stopped by pid, pass or fail.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from swarmrt.core.consensus import Kind
from swarmrt.core.hlc import Hlc
from swarmrt.core.transport import keys
from swarmrt.runtime.launch import Swarm, UpOptions
from swarmrt.runtime.zenoh_transport import ZenohOptions, ZenohTransport, free_tcp_ports
from swarmrt.wire import BROADCAST, SUPERVISOR, Opener, Rejected, Sealer, generate_key, load_key

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]

ROOT = Path(__file__).resolve().parent.parent
CORRECTED = str(ROOT / "robots" / "specs" / "paper_corrected.yaml")
PRESENCE_TIMEOUT_S = 3.0  # the supervisor's, the robots' and the dashboard's default
DOWN_BOUND_S = PRESENCE_TIMEOUT_S + 3.5  # the timeout plus scheduling slack on a loaded machine
FORGED = ("robot/²/alive", "robot/99/alive", "robot/01/alive", "robot/1/alive")

# The outsider: joins the mesh (connects to every process, listens for the dashboard: Zenoh peers do not
# forward each other's declarations), holds the tokens until it is killed.
FORGER = """
import sys, time
from swarmrt.runtime.zenoh_transport import ZenohOptions, ZenohTransport
swarm, listen, eps, tokens = sys.argv[1], sys.argv[2], sys.argv[3].split(","), sys.argv[4:]
t = ZenohTransport(swarm, ZenohOptions(listen=(listen,), connect=tuple(eps)))
for key in tokens:
    t.declare_presence(key)
print("ready", flush=True)
time.sleep(120)
"""


def _stop(p: subprocess.Popen[Any] | None) -> None:
    if p is None or p.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)


def _wait(cond: Any, timeout: float, what: str, step: float = 0.1) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = cond()
        if got:
            return got
        time.sleep(step)
    pytest.fail(f"{what}: not within {timeout} s")


def _json(path: Path) -> dict[str, Any] | None:
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for pid {pid}")


def _dash_row(text: str, robot: int) -> list[str]:
    for line in text.splitlines():
        cells = [c.strip() for c in line.split("│")]
        if len(cells) > 10 and cells[1] == str(robot):
            return cells[1:-1]
    raise AssertionError(f"no row for robot {robot} in the dashboard's frame:\n{text}")


def test_forged_tokens_neither_end_nor_fool_the_supervisor_the_dashboard_or_the_robots(tmp_path: Path) -> None:
    swarm = Swarm(UpOptions(spec=CORRECTED, duration=0, run_dir=str(tmp_path / "run")))
    forger: subprocess.Popen[str] | None = None
    dash: subprocess.Popen[str] | None = None
    obs: ZenohTransport | None = None
    lock = threading.Lock()
    verdicts: list[tuple[float, str, str, tuple[int, ...]]] = []
    heard: set[int] = set()
    try:
        swarm.start()
        assert swarm.ports is not None
        eps = [f"tcp/127.0.0.1:{p}" for p in swarm.ports]
        opener = Opener(load_key(swarm.key_file, {}), swarm.swarm, swarm.k)
        obs = ZenohTransport(swarm.swarm, ZenohOptions(connect=tuple(eps)))

        def on_verdict(key: str, payload: bytes) -> None:
            with contextlib.suppress(Rejected):
                env = opener.open(payload)
                if env.sender == SUPERVISOR and env.kind is Kind.VERDICT:
                    b = env.body
                    with lock:
                        verdicts.append((time.monotonic(), str(b["verdict"]), str(b["text"]), tuple(b["robots"])))

        state_keys = {keys.state(i): i for i in range(swarm.k)}

        def on_state(key: str, payload: bytes) -> None:
            robot = state_keys.get(key)
            if robot is not None:
                with lock:
                    heard.add(robot)

        obs.subscribe(keys.VERDICT, on_verdict)
        obs.subscribe(keys.ALL_STATES, on_state)
        swarm.wait_started(timeout=60)
        _wait(lambda: heard == {0, 1, 2}, 60, "every robot publishing its transitions")
        swarm.check_alive()

        (forger_port,) = free_tcp_ports(1)
        forger_ep = f"tcp/127.0.0.1:{forger_port}"
        forger = subprocess.Popen(
            [sys.executable, "-c", FORGER, swarm.swarm, forger_ep, ",".join(eps), *FORGED],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        assert forger.stdout is not None
        line = forger.stdout.readline()  # bounded: the test's timeout, and the forger sleeps 120 s at most
        assert line.strip() == "ready", line
        # a dashboard that hears the forger too; it renders one frame after --wait seconds
        dash_cmd = [sys.executable, "-m", "swarmrt.ops.dash", "--run-dir", str(swarm.run_dir), "--once", "--wait", "24"]
        dash_cmd += ["--width", "170", "--zenoh-connect", ",".join([*eps, forger_ep])]
        dash = subprocess.Popen(
            dash_cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
        )
        robot0 = swarm.run_dir / "robot-0.json"
        time.sleep(5.0)  # the tokens reach every process, the dashboard is up and has heard robot 1
        swarm.check_alive()  # the supervisor and the robots survived robot/²/alive and the rest
        assert dash.poll() is None, dash.stderr.read() if dash.stderr else ""
        _wait(lambda: (s := _json(robot0)) is not None and s.get("peers_up") == [1, 2], 10, "robot 0 sees 1 and 2 up")

        killed_at = time.monotonic()
        swarm.kill(1)

        def crash_of_1() -> tuple[float, str] | None:
            with lock:
                hits = [(t, text) for t, v, text, robots in verdicts if v == "crash" and 1 in robots]
            return hits[0] if hits else None

        seen_at, text = _wait(crash_of_1, 30, "the supervisor's crash verdict for robot 1")
        delay = seen_at - killed_at
        print(f"robot 1 killed under a forged token: the supervisor reported it down after {delay:.2f} s")
        assert delay <= DOWN_BOUND_S, (delay, text)
        # the token stayed (the forger holds it): the silence of its sealed frames is what told
        assert f"no sealed frame for {PRESENCE_TIMEOUT_S:g} s" in text, text
        assert swarm.procs["supervisor"].poll() is None

        # the other robots see it down too: a candidate waiting on robot 1 would take over
        _wait(lambda: (s := _json(robot0)) is not None and s.get("peers_up") == [2], 15, "robot 0 sees robot 1 down")

        # the dashboard kept running and shows robot 1 crashed, the others alive, and counts the bad keys
        out, err = dash.communicate(timeout=60)
        assert dash.returncode == 0, err[-2000:]
        assert _dash_row(out, 1)[8] == "crashed", out
        assert _dash_row(out, 0)[8] == "alive", out
        assert _dash_row(out, 2)[8] == "alive", out
        assert "bad keys 3" in out, out  # ², 99 and 01; robot/1/alive is well formed
        assert "Traceback" not in err, err
    finally:
        _stop(forger)
        _stop(dash)
        if obs is not None:
            obs.close()
        swarm.stop()
    report = _json(swarm.run_dir / "report.json")
    assert report is not None
    # each sample on a bad key is counted: the three tokens' appearance, and their withdrawal when the forger died
    assert 3 <= report["presence"]["bad-key"] <= 6, report["presence"]
    assert report["presence"]["silent"] >= 1, report["presence"]
    assert report["handler_errors"] == 0
    assert report["crashes"] >= 1
    assert report["consensus_disagreements"] == 0
    assert report["illegal_meta_states"] == 0
    assert swarm.stopped_by["supervisor"] in ("SIGINT", "exited"), swarm.stopped_by


def test_oversized_frames_are_rejected_without_the_receiver_holding_them(tmp_path: Path) -> None:
    """A robot sent 200 kB and 132 MB frames: the first is counted as oversize, neither is held in memory."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    key_file = run_dir / "swarm.key"
    key_file.write_text(generate_key().hex())
    swarm = f"big-{os.getpid()}"
    (port,) = free_tcp_ports(1)
    ep = f"tcp/127.0.0.1:{port}"
    cmd = [sys.executable, "-m", "robots", "--id", "0", "--robots", "2", "--spec", CORRECTED]
    cmd += ["--substrate", "physical", "--swarm", swarm, "--key-file", str(key_file), "--run-dir", str(run_dir)]
    cmd += ["--zenoh-mode", "peer", "--zenoh-listen", ep]
    log = open(run_dir / "robot-0.log", "wb")  # noqa: SIM115 - closed below
    robot = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    sender: ZenohTransport | None = None
    stats_path = run_dir / "robot-0.json"
    try:
        _wait(lambda: _json(stats_path) is not None, 60, "the robot's first stats file")
        sender = ZenohTransport(swarm, ZenohOptions(connect=(ep,)))
        forged = Sealer(generate_key(), swarm, 1, 1)  # another key: the robot rejects it (bad-mac)

        def bad_macs() -> int:
            s = _json(stats_path) or {}
            return int(s.get("rejected", {}).get("bad-mac", 0))

        def probe(n: int) -> None:
            """Until the robot has counted ``n`` forged frames: the path from us to it works."""

            def sent() -> bool:
                assert sender is not None
                frame = forged.seal(BROADCAST, Kind.PLAIN, 0, Hlc(time.time_ns(), 0), {"channel": "c", "data": 1})
                sender.publish(keys.BCAST, frame)
                return bad_macs() >= n

            _wait(sent, 30, f"the robot counting forged frame #{n}", step=1.0)

        probe(1)
        time.sleep(2.0)
        before = _rss_mb(robot.pid)
        sender.publish(keys.msg(0), b"\x00" * 200_000)  # over MAX_FRAME, under Zenoh's limit: counted
        _wait(lambda: (_json(stats_path) or {}).get("transport", {}).get("oversize") == 1, 20, "oversize counted")
        sender.publish(keys.BCAST, b"\x00" * 132_000_000)  # over Zenoh's limit: dropped while it comes in
        probe(bad_macs() + 1)  # sent after the big one on the same link: it came through, so the big one did too
        time.sleep(1.5)
        after = _rss_mb(robot.pid)
        grown = after - before
        print(f"robot RSS {before:.1f} MB -> {after:.1f} MB after 132 MB and 200 kB frames ({grown:+.1f} MB)")
        assert grown < 40.0, (before, after)  # the frame is 126 MiB; holding it once would be that much
        stats = _json(stats_path) or {}
        assert stats["transport"]["oversize"] == 1, stats
        assert stats["transport"]["oversize_bytes"] == 200_000, stats
        assert stats["transport"]["handler_errors"] == 0, stats
        assert stats["stats"].get("handler-errors", 0) == 0, stats
        assert robot.poll() is None, "the robot died"
    finally:
        if sender is not None:
            sender.close()
        if robot.poll() is None:
            robot.send_signal(signal.SIGINT)
            try:
                robot.wait(timeout=15)
            except subprocess.TimeoutExpired:
                _stop(robot)
        log.close()
    assert robot.returncode == 0, (run_dir / "robot-0.log").read_text()[-2000:]
