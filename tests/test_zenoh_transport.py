"""The Zenoh adapter over real Zenoh on 127.0.0.1: real OS processes, killed and restarted by pid.

Each network test runs one or more helper processes (a small script written to
``tmp_path``, driven by a JSON config, reporting on stdout) against a
:class:`ZenohTransport` opened in the test process.  Every wait is bounded in
time and every helper is SIGKILLed by pid in ``finally``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from swarmrt.core.errors import UsageError
from swarmrt.runtime.zenoh_transport import (
    CONNECT_RETRY,
    ZenohOptions,
    ZenohTransport,
    add_cli_flags,
    free_tcp_ports,
    mesh,
    options_from_args,
    zenoh_config,
)

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.timeout(60)

# A helper process: one ZenohTransport doing what its JSON config says, reporting on stdout:
#   READY | P <key> <1|0> | S <key> <payload> | BURST <n>
NODE = r"""
import json, queue, sys, time
import zenoh
from swarmrt.runtime.zenoh_transport import ZenohOptions, ZenohTransport, zenoh_config

cfg = json.loads(sys.argv[1])
deadline = time.monotonic() + cfg.get("lifetime", 20)
opts = ZenohOptions(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg["opts"].items()})
events = queue.SimpleQueue()

def out(*parts):
    print(*parts, flush=True)

if cfg.get("router"):  # a Zenoh router standing in for zenohd
    conf = zenoh_config(opts)
    conf.insert_json5("mode", '"router"')
    session = zenoh.open(conf)
    out("READY")
    while time.monotonic() < deadline:
        time.sleep(0.05)
    session.close()
    sys.exit(0)

t = ZenohTransport(cfg["swarm"], opts)
for expr in cfg.get("sub", []):
    t.subscribe(expr, lambda k, p: events.put(("S", k, p.decode())))
for key in cfg.get("presence", []):
    t.declare_presence(key)
for expr in cfg.get("watch", []):
    t.watch_presence(expr, lambda k, a: events.put(("P", k, int(a))))
out("READY")
beats = cfg.get("heartbeat", [])  # [[key, payload], ...] every 50 ms
burst = cfg.get("burst")  # {"key", "count", "size", "after"}: after presence "after" is seen
next_beat, n = 0.0, 0
try:
    while time.monotonic() < deadline:
        now = time.monotonic()
        if beats and now >= next_beat:
            for key, payload in beats:
                t.publish(key, f"{payload}:{n}".encode())
            n += 1
            next_beat = now + 0.05
        try:
            ev = events.get(timeout=0.01)
        except queue.Empty:
            continue
        out(*ev)
        if burst and ev[0] == "P" and ev[1] == burst["after"] and ev[2] == 1:
            pad = b"x" * burst["size"]
            for i in range(burst["count"]):
                t.publish(burst["key"], b"%06d" % i + pad)
            out("BURST", burst["count"])
            burst = None
finally:
    t.close()
"""


class Node:
    """A helper process and the lines it printed (read on a thread, waited for with a timeout)."""

    def __init__(self, script: Path, cfg: dict[str, Any]) -> None:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        self.cfg = cfg
        self.proc = subprocess.Popen(
            [sys.executable, str(script), json.dumps(cfg)],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.pid = self.proc.pid
        self.lines: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def expect(self, pred: Callable[[str], bool], timeout: float = 5.0) -> str:
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            self.seen.append(line)
            if pred(line):
                return line
        raise AssertionError(f"pid {self.pid}: no matching line in {timeout} s; got {self.seen[-10:]}; {self._err()}")

    def _err(self) -> str:
        if self.proc.poll() is None:
            return "still running"
        assert self.proc.stderr is not None
        return f"exit {self.proc.returncode}, stderr: {self.proc.stderr.read()[-2000:]}"

    def kill(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)
        for f in (self.proc.stdout, self.proc.stderr):
            if f is not None:
                f.close()


@pytest.fixture
def spawn(tmp_path: Path) -> Iterator[Callable[[dict[str, Any]], Node]]:
    script = tmp_path / "zenoh_node.py"
    script.write_text(NODE)
    nodes: list[Node] = []

    def start(cfg: dict[str, Any]) -> Node:
        node = Node(script, cfg)
        nodes.append(node)
        return node

    try:
        yield start
    finally:
        for node in nodes:
            node.kill()


@pytest.fixture
def open_transport() -> Iterator[Callable[[str, ZenohOptions], ZenohTransport]]:
    opened: list[ZenohTransport] = []

    def make(swarm: str, opts: ZenohOptions) -> ZenohTransport:
        t = ZenohTransport(swarm, opts)
        opened.append(t)
        return t

    try:
        yield make
    finally:
        for t in opened:
            t.close()


class Inbox:
    """Handler events collected from Zenoh's threads, waited for with a timeout."""

    def __init__(self) -> None:
        self.q: queue.SimpleQueue[tuple[float, str, Any]] = queue.SimpleQueue()
        self.seen: list[tuple[float, str, Any]] = []

    def __call__(self, key: str, value: Any) -> None:
        self.q.put((time.monotonic(), key, value))

    def wait(self, pred: Callable[[str, Any], bool], timeout: float = 5.0) -> tuple[float, str, Any]:
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            try:
                ev = self.q.get(timeout=left)
            except queue.Empty:
                break
            self.seen.append(ev)
            if pred(ev[1], ev[2]):
                return ev
        raise AssertionError(f"no matching event in {timeout} s; last: {self.seen[-5:]}")

    def drain(self, seconds: float) -> list[tuple[float, str, Any]]:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                self.seen.append(self.q.get(timeout=left))
            except queue.Empty:
                break
        return self.seen


def opts_json(o: ZenohOptions) -> dict[str, Any]:
    return {"mode": o.mode, "listen": list(o.listen), "connect": list(o.connect), "lease_ms": o.lease_ms}


# ---------------------------------------------------------------------------------------------- network


@pytest.mark.e2e
def test_1000_reliable_messages_none_lost_in_order(spawn: Any, open_transport: Any) -> None:
    # 20 KB payloads in a burst: with CongestionControl.DROP about 300 of these 1000 arrived here
    a, b = mesh(free_tcp_ports(2))
    pub = spawn({"swarm": "s", "opts": opts_json(b), "watch": ["supervisor/alive"],
                 "burst": {"key": "msg/0", "count": 1000, "size": 20000, "after": "supervisor/alive"}})  # fmt: skip
    t = open_transport("s", a)
    got: list[bytes] = []
    done = threading.Event()

    def on(key: str, payload: bytes) -> None:
        got.append(payload)
        if len(got) >= 1000:
            done.set()

    t.subscribe("msg/0", on)
    t.declare_presence("supervisor/alive")
    pub.expect(lambda line: line == "BURST 1000", timeout=15)
    assert done.wait(10), f"received {len(got)} of 1000"
    time.sleep(0.1)
    assert [p[:6] for p in got] == [b"%06d" % i for i in range(1000)]
    assert all(len(p) == 20006 for p in got)


@pytest.mark.e2e
def test_wildcard_and_swarm_isolation(spawn: Any, open_transport: Any) -> None:
    a, ra, rb = mesh(free_tcp_ports(3))  # a full mesh of 3 by explicit endpoints, gossip off
    beats_a = [["robot/1/state", "a"], ["robot/2/state", "a"], ["robot/1/state/extra", "a"], ["msg/1", "a"]]
    spawn({"swarm": "alpha", "opts": opts_json(ra), "heartbeat": beats_a, "presence": ["robot/1/alive"]})
    spawn(
        {"swarm": "beta", "opts": opts_json(rb), "heartbeat": [["robot/1/state", "b"]], "presence": ["robot/9/alive"]}
    )
    sup = open_transport("alpha", a)
    states, alive = Inbox(), Inbox()
    sup.subscribe("robot/*/state", states)
    sup.watch_presence("robot/*/alive", alive)
    # an observer of swarm beta, connected to its robot only: proves beta's robot is up and publishing
    observer = open_transport("beta", ZenohOptions(connect=rb.listen))
    beta_states = Inbox()
    observer.subscribe("robot/*/state", beta_states)
    beta_states.wait(lambda k, p: k == "robot/1/state" and p.startswith(b"b:"))
    states.wait(lambda k, p: k == "robot/1/state")
    states.wait(lambda k, p: k == "robot/2/state")
    alive.wait(lambda k, up: k == "robot/1/alive" and up)
    deadline = time.monotonic() + 5
    while len(sup.peers()) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert len(sup.peers()) == 2  # connected to both robots, beta's included
    seen = states.drain(0.5)
    assert {k for _, k, _ in seen} == {"robot/1/state", "robot/2/state"}
    assert all(p.startswith(b"a:") for _, _, p in seen), "a sample of swarm beta leaked into alpha"
    assert [(k, up) for _, k, up in alive.drain(0.1)] == [("robot/1/alive", True)]


@pytest.mark.e2e
def test_presence_kill_and_restart(spawn: Any, open_transport: Any) -> None:
    a, b = mesh(free_tcp_ports(2))
    cfg = {"swarm": "s", "opts": opts_json(b), "presence": ["robot/1/alive"], "heartbeat": [["robot/1/state", "r1"]],
           "sub": ["msg/1"], "watch": ["supervisor/alive"]}  # fmt: skip
    robot = spawn(cfg)
    robot.expect(lambda line: line == "READY")
    t = open_transport("s", a)
    states, alive = Inbox(), Inbox()
    t.subscribe("robot/1/state", states)
    states.wait(lambda k, p: True)  # connected: the robot's token is known here before we watch
    t.watch_presence("robot/*/alive", alive)
    alive.wait(lambda k, up: k == "robot/1/alive" and up, timeout=1.0)  # history: declared before we watched
    t.declare_presence("supervisor/alive")
    robot.expect(lambda line: line == "P supervisor/alive 1")
    _roundtrip(t, robot, "hello-1")

    killed = time.monotonic()
    os.kill(robot.pid, signal.SIGKILL)
    when, _, _ = alive.wait(lambda k, up: k == "robot/1/alive" and not up, timeout=1.0)
    robot.kill()
    print(f"SIGKILL reported after {(when - killed) * 1000:.1f} ms")
    assert when - killed < 1.0

    robot2 = spawn({**cfg, "heartbeat": [["robot/1/state", "r2"]]})  # same port: reconnected both ways
    alive.wait(lambda k, up: k == "robot/1/alive" and up, timeout=5)
    robot2.expect(lambda line: line == "P supervisor/alive 1")
    states.wait(lambda k, p: p.startswith(b"r2:"))
    _roundtrip(t, robot2, "hello-2")


@pytest.mark.e2e
def test_frozen_process_is_reported_after_the_lease_and_back_when_thawed(spawn: Any, open_transport: Any) -> None:
    a, b = (
        ZenohOptions(mode=o.mode, listen=o.listen, connect=o.connect, lease_ms=500) for o in mesh(free_tcp_ports(2))
    )
    robot = spawn({"swarm": "s", "opts": opts_json(b), "presence": ["robot/1/alive"]})
    t = open_transport("s", a)
    alive = Inbox()
    t.watch_presence("robot/*/alive", alive)
    alive.wait(lambda k, up: k == "robot/1/alive" and up)
    stopped = time.monotonic()
    os.kill(robot.pid, signal.SIGSTOP)
    when, _, _ = alive.wait(lambda k, up: k == "robot/1/alive" and not up, timeout=3)
    print(f"SIGSTOP reported after {(when - stopped) * 1000:.0f} ms (lease 500 ms)")
    assert 0.2 < when - stopped < 1.0
    os.kill(robot.pid, signal.SIGCONT)
    alive.wait(lambda k, up: k == "robot/1/alive" and up, timeout=5)


def _roundtrip(t: ZenohTransport, robot: Node, word: str) -> None:
    """Publish ``word`` to robot 1 until it reports it (bounded)."""
    for _ in range(50):
        t.publish("msg/1", word.encode())
        try:
            robot.expect(lambda line: line == f"S msg/1 {word}", timeout=0.1)
            return
        except AssertionError:
            continue
    raise AssertionError(f"robot never received {word!r}: {robot.seen[-5:]}")


@pytest.mark.e2e
def test_process_started_before_its_peer_connects_when_it_comes_up(spawn: Any, open_transport: Any) -> None:
    a, b = mesh(free_tcp_ports(2))
    early = spawn({"swarm": "s", "opts": opts_json(b), "presence": ["robot/1/alive"], "watch": ["supervisor/alive"]})
    early.expect(lambda line: line == "READY")  # its session opened although its peer is down
    time.sleep(3.0)  # past Zenoh's default retries (1, 3, 7 s after start): ours are at most 1 s apart
    late = ZenohOptions(listen=a.listen)  # listens only: the connection must come from the early process
    opened = time.monotonic()
    t = open_transport("s", late)
    alive = Inbox()
    t.watch_presence("robot/*/alive", alive)
    t.declare_presence("supervisor/alive")
    when, _, _ = alive.wait(lambda k, up: k == "robot/1/alive" and up, timeout=5)
    early.expect(lambda line: line == "P supervisor/alive 1")
    print(f"connected {(when - opened) * 1000:.0f} ms after the late peer opened")
    assert when - opened < CONNECT_RETRY["period_max_ms"] / 1000 + 0.5


@pytest.mark.e2e
def test_clients_through_a_router(spawn: Any, open_transport: Any) -> None:
    (port,) = free_tcp_ports(1)
    router = spawn({"router": True, "opts": {"listen": [f"tcp/127.0.0.1:{port}"]}})
    router.expect(lambda line: line == "READY")
    client = {"mode": "client", "connect": [f"tcp/127.0.0.1:{port}"]}
    robot = spawn({"swarm": "s", "opts": client, "presence": ["robot/1/alive"], "sub": ["msg/1"],
                   "heartbeat": [["robot/1/state", "r1"]]})  # fmt: skip
    t = open_transport("s", ZenohOptions.from_env({"SWARMRT_ZENOH_MODE": "client"}, connect=client["connect"]))
    states, alive = Inbox(), Inbox()
    t.subscribe("robot/*/state", states)
    t.watch_presence("robot/*/alive", alive)
    alive.wait(lambda k, up: k == "robot/1/alive" and up)
    states.wait(lambda k, p: k == "robot/1/state")
    _roundtrip(t, robot, "via-router")
    os.kill(robot.pid, signal.SIGKILL)
    alive.wait(lambda k, up: k == "robot/1/alive" and not up, timeout=2)


@pytest.mark.e2e
def test_handler_errors_are_counted_and_logged(open_transport: Any, caplog: pytest.LogCaptureFixture) -> None:
    a, b = mesh(free_tcp_ports(2))
    ta, tb = open_transport("s", a), open_transport("s", b)
    good = Inbox()
    calls = {"n": 0}

    def flaky(key: str, payload: bytes) -> None:
        calls["n"] += 1
        if calls["n"] <= 3:
            raise ValueError("boom")
        good(key, payload)

    def bad_watch(key: str, up: bool) -> None:
        raise RuntimeError("presence boom")

    tb.subscribe("robot/*/state", flaky)
    tb.watch_presence("robot/*/alive", bad_watch)
    frames = Inbox()
    tb.subscribe("camera/*", frames)
    caplog.set_level(logging.ERROR, logger="swarmrt.runtime.zenoh_transport")
    ta.declare_presence("robot/1/alive")
    for i in range(200):  # until the subscriptions have reached ta and samples got through the flaky handler
        ta.publish("robot/1/state", b"%d" % i)
        ta.publish_best_effort("camera/1", b"frame")
        if good.q.qsize() >= 1 and frames.q.qsize() >= 1:
            break
        time.sleep(0.01)
    good.wait(lambda k, p: k == "robot/1/state")
    frames.wait(lambda k, p: k == "camera/1" and p == b"frame")
    deadline = time.monotonic() + 2
    while tb.handler_errors < 4 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert tb.handler_errors == 4  # three sample handler calls and one presence handler call
    assert ta.handler_errors == 0
    assert sum("raised" in r.getMessage() for r in caplog.records) == 4
    assert any(r.exc_info and isinstance(r.exc_info[1], ValueError) for r in caplog.records)


@pytest.mark.e2e
def test_busy_listen_port_is_a_usage_error() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        ep = f"tcp/127.0.0.1:{s.getsockname()[1]}"
        with pytest.raises(UsageError, match=f"listen endpoint {re.escape(repr(ep))}.*address already in use"):
            ZenohTransport("s", ZenohOptions(listen=(ep,)))
    with pytest.raises(UsageError, match=r"tcp/10.254.254.1:7447"):
        ZenohTransport("s", ZenohOptions(listen=("tcp/10.254.254.1:7447",)))  # not an address of this host


@pytest.mark.e2e
def test_client_without_router_is_a_usage_error() -> None:
    (port,) = free_tcp_ports(1)
    with pytest.raises(UsageError, match=re.escape(f"tcp/127.0.0.1:{port}") + ".*router"):
        ZenohTransport("s", ZenohOptions(mode="client", connect=(f"tcp/127.0.0.1:{port}",)))


@pytest.mark.e2e
def test_close_is_idempotent_and_publish_after_close_is_a_no_op() -> None:
    with ZenohTransport("s", ZenohOptions()) as t:
        t.publish("msg/1", b"x")
        t.publish("msg/1", b"y")
        t.publish_best_effort("camera/1", b"x")
        t.declare_presence("robot/1/alive")
        # one cached publisher per key and QoS (white box: DROP loses messages only under load)
        pubs = t._publishers
        assert sorted(pubs) == [("camera/1", True), ("msg/1", False)]
        assert str(pubs[("msg/1", False)].key_expr) == "swarm/s/msg/1"
        assert pubs[("msg/1", False)].reliability == zenoh.Reliability.RELIABLE
        assert pubs[("msg/1", False)].congestion_control == zenoh.CongestionControl.BLOCK
        assert pubs[("camera/1", True)].reliability == zenoh.Reliability.BEST_EFFORT
        assert pubs[("camera/1", True)].congestion_control == zenoh.CongestionControl.DROP
    assert t.closed
    t.close()
    t.publish("msg/1", b"x")
    t.publish_best_effort("camera/1", b"x")
    assert t.peers() == []
    with pytest.raises(RuntimeError, match="closed"):
        t.subscribe("msg/1", lambda k, p: None)


# ---------------------------------------------------------------------------------------------- options


def test_from_env_defaults_and_values() -> None:
    assert ZenohOptions.from_env({}) == ZenohOptions()
    o = ZenohOptions.from_env(
        {
            "SWARMRT_ZENOH_MODE": " Client ",
            "SWARMRT_ZENOH_CONNECT": "tcp/10.0.0.1:7447, tcp/[::1]:7448,",
            "SWARMRT_ZENOH_LISTEN": "",
            "SWARMRT_ZENOH_LEASE_MS": "3000",
        }
    )
    assert o == ZenohOptions(mode="client", connect=("tcp/10.0.0.1:7447", "tcp/[::1]:7448"), lease_ms=3000)
    o = ZenohOptions.from_env({"SWARMRT_ZENOH_LISTEN": "tcp/0.0.0.0:1"}, listen=["tcp/127.0.0.1:2"], mode=None)
    assert o.listen == ("tcp/127.0.0.1:2",)
    assert o.mode == "peer"


@pytest.mark.parametrize(
    ("env", "needle"),
    [
        ({"SWARMRT_ZENOH_MODE": "router"}, "SWARMRT_ZENOH_MODE: expected one of peer, client, found 'router'"),
        ({"SWARMRT_ZENOH_CONNECT": "127.0.0.1:7447"}, "SWARMRT_ZENOH_CONNECT: malformed endpoint '127.0.0.1:7447'"),
        ({"SWARMRT_ZENOH_CONNECT": "tcp/127.0.0.1"}, "SWARMRT_ZENOH_CONNECT: malformed endpoint 'tcp/127.0.0.1'"),
        ({"SWARMRT_ZENOH_LISTEN": "tcp/host:http"}, "SWARMRT_ZENOH_LISTEN: malformed endpoint 'tcp/host:http'"),
        ({"SWARMRT_ZENOH_LISTEN": "tpc/1.2.3.4:5"}, "unknown protocol 'tpc'"),
        ({"SWARMRT_ZENOH_LISTEN": "tcp/1.2.3.4:70000"}, "SWARMRT_ZENOH_LISTEN: endpoint 'tcp/1.2.3.4:70000' has port"),
        ({"SWARMRT_ZENOH_CONNECT": "tcp/1.2.3.4:0"}, "SWARMRT_ZENOH_CONNECT: endpoint 'tcp/1.2.3.4:0' has port 0"),
        ({"SWARMRT_ZENOH_MODE": "client"}, "SWARMRT_ZENOH_CONNECT: client mode needs the endpoint of a Zenoh router"),
        (
            {"SWARMRT_ZENOH_LEASE_MS": "1s"},
            "SWARMRT_ZENOH_LEASE_MS: expected a whole number of milliseconds, found '1s'",
        ),
        ({"SWARMRT_ZENOH_LEASE_MS": "5"}, "SWARMRT_ZENOH_LEASE_MS: expected a lease of at least 100 ms, found 5"),
    ],
)
def test_from_env_errors_name_the_variable_and_value(env: dict[str, str], needle: str) -> None:
    with pytest.raises(UsageError) as err:
        ZenohOptions.from_env(env)
    assert needle in str(err.value)


def test_overrides_and_direct_construction_are_checked() -> None:
    with pytest.raises(UsageError, match="connect: malformed endpoint 'nope'"):
        ZenohOptions.from_env({}, connect=["nope"])
    with pytest.raises(UsageError, match="unknown option 'lease'"):
        ZenohOptions.from_env({}, lease=5)
    with pytest.raises(UsageError, match=r"ZenohOptions.mode: expected one of peer, client, found 'router'"):
        ZenohOptions(mode="router")
    with pytest.raises(UsageError, match=r"ZenohOptions.listen: expected a tuple"):
        ZenohOptions(listen="tcp/127.0.0.1:1")  # type: ignore[arg-type]
    with pytest.raises(UsageError, match=r"ZenohOptions.keep_alive"):
        ZenohOptions(keep_alive=0)
    with pytest.raises(UsageError, match=r"swarm id: .* found 'a/b'"):
        ZenohTransport("a/b", ZenohOptions())


def test_cli_flags_win_over_env() -> None:
    parser = argparse.ArgumentParser()
    add_cli_flags(parser)
    env = {
        "SWARMRT_ZENOH_MODE": "peer",
        "SWARMRT_ZENOH_CONNECT": "tcp/10.0.0.1:1",
        "SWARMRT_ZENOH_LISTEN": "tcp/127.0.0.1:2",
    }
    args = parser.parse_args(["--zenoh-mode", "client", "--zenoh-connect", "tcp/10.0.0.9:7447"])
    o = options_from_args(args, env)
    assert o == ZenohOptions(mode="client", connect=("tcp/10.0.0.9:7447",), listen=("tcp/127.0.0.1:2",))
    assert options_from_args(parser.parse_args([]), {}) == ZenohOptions()
    with pytest.raises(UsageError, match="--zenoh-listen: malformed endpoint 'tcp/:7447'"):
        options_from_args(parser.parse_args(["--zenoh-listen", "tcp/:7447"]), env)
    with pytest.raises(UsageError, match=r"--zenoh-mode: .* found 'peers'"):
        options_from_args(parser.parse_args(["--zenoh-mode", "peers"]), env)
    with pytest.raises(UsageError, match=r"--zenoh-lease-ms: .* found 'x'"):
        options_from_args(parser.parse_args(["--zenoh-lease-ms", "x"]), env)


def test_zenoh_config_keys() -> None:
    o = ZenohOptions(listen=("tcp/127.0.0.1:7001",), connect=("tcp/127.0.0.1:7002",), lease_ms=2500, keep_alive=5)
    c = zenoh_config(o)

    def get(key: str) -> Any:
        return json.loads(c.get_json(key))

    assert get("mode") == "peer"
    assert get("listen/endpoints") == ["tcp/127.0.0.1:7001"]
    assert get("connect/endpoints") == ["tcp/127.0.0.1:7002"]
    assert get("transport/link/tx/lease") == 2500
    assert get("transport/link/tx/keep_alive") == 5
    assert get("scouting/multicast/enabled") is False
    assert get("scouting/gossip/enabled") is False
    assert get("connect/retry")["period_max_ms"] == CONNECT_RETRY["period_max_ms"]
    assert get("timestamping/enabled") is None  # our envelopes carry their own HLC
    assert json.loads(zenoh_config(ZenohOptions(scouting=True)).get_json("scouting/multicast/enabled")) is None
    assert isinstance(c, zenoh.Config)


def test_mesh_and_free_ports() -> None:
    ports = free_tcp_ports(4)
    assert len(set(ports)) == 4
    for p in ports:  # free: each can be bound now
        with socket.socket() as s:
            s.bind(("127.0.0.1", p))
    m = mesh(ports)
    assert [o.listen for o in m] == [(f"tcp/127.0.0.1:{p}",) for p in ports]
    for i, o in enumerate(m):
        assert o.mode == "peer"
        assert not o.scouting
        assert o.connect == tuple(f"tcp/127.0.0.1:{p}" for p in ports[:i])  # one link per pair
    with pytest.raises(UsageError, match="distinct"):
        mesh([1, 1])
    assert free_tcp_ports(0) == []


# ---------------------------------------------------------------------------------------------- TLS options


@pytest.fixture
def pem(tmp_path: Path) -> dict[str, str]:
    """Three readable files standing in for a CA certificate, a certificate and a key (contents unchecked here)."""
    files = {}
    for name in ("ca.crt", "me.crt", "me.key"):
        (tmp_path / name).write_text("-----BEGIN PLACEHOLDER-----\n")
        files[name] = str(tmp_path / name)
    return files


def _tls_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    add_cli_flags(parser)
    return parser


def test_tls_options_default_off_and_change_nothing() -> None:
    o = ZenohOptions()
    assert (o.tls_root_ca, o.tls_cert, o.tls_key, o.tls_mtls) == ("", "", "", False)
    args = _tls_parser().parse_args([])
    assert args.zenoh_tls_mtls is None  # absent: the environment decides
    assert options_from_args(args, {}) == ZenohOptions()
    keys = json.loads(zenoh_config(o).get_json("transport/link/tls"))
    assert keys.get("root_ca_certificate") is None
    assert keys.get("connect_certificate") is None
    assert keys.get("enable_mtls") in (None, False)


def test_tls_from_env_and_flags_win(pem: dict[str, str], tmp_path: Path) -> None:
    env = {
        "SWARMRT_ZENOH_MODE": "client",
        "SWARMRT_ZENOH_CONNECT": "tls/router:7447",
        "SWARMRT_ZENOH_TLS_ROOT_CA": pem["ca.crt"],
        "SWARMRT_ZENOH_TLS_CERT": pem["me.crt"],
        "SWARMRT_ZENOH_TLS_KEY": pem["me.key"],
        "SWARMRT_ZENOH_TLS_MTLS": " Yes ",
    }
    o = options_from_args(_tls_parser().parse_args([]), env)
    assert o == ZenohOptions(
        mode="client",
        connect=("tls/router:7447",),
        tls_root_ca=pem["ca.crt"],
        tls_cert=pem["me.crt"],
        tls_key=pem["me.key"],
        tls_mtls=True,
    )
    assert ZenohOptions.from_env(env) == o
    for raw, expected in [("1", True), ("true", True), ("0", False), ("FALSE", False), ("no", False), ("", False)]:
        assert ZenohOptions.from_env({**env, "SWARMRT_ZENOH_TLS_MTLS": raw}).tls_mtls is expected, raw
    # flags win over the environment, one option at a time
    other = tmp_path / "other.crt"
    other.write_text("x")
    args = _tls_parser().parse_args(["--zenoh-tls-root-ca", str(other), "--zenoh-tls-mtls"])
    o = options_from_args(args, {**env, "SWARMRT_ZENOH_TLS_MTLS": "0"})
    assert (o.tls_root_ca, o.tls_cert, o.tls_mtls) == (str(other), pem["me.crt"], True)
    # the json5 entries: root CA, the certificate as the connect certificate, mTLS; no listener on tls/
    c = zenoh_config(o)

    def get(key: str) -> Any:
        return json.loads(c.get_json(key))

    assert get("transport/link/tls/root_ca_certificate") == str(other)
    assert get("transport/link/tls/connect_certificate") == pem["me.crt"]
    assert get("transport/link/tls/connect_private_key") == pem["me.key"]
    assert get("transport/link/tls/enable_mtls") is True
    assert get("transport/link/tls/listen_certificate") is None


def test_tls_listener_uses_the_same_certificate(pem: dict[str, str], tmp_path: Path, monkeypatch: Any) -> None:
    monkeypatch.chdir(tmp_path)
    o = ZenohOptions(listen=("tls/127.0.0.1:7001",), tls_cert="me.crt", tls_key="me.key")  # relative paths
    c = zenoh_config(o)
    for role in ("listen", "connect"):
        assert json.loads(c.get_json(f"transport/link/tls/{role}_certificate")) == pem["me.crt"]  # made absolute
        assert json.loads(c.get_json(f"transport/link/tls/{role}_private_key")) == pem["me.key"]


@pytest.mark.parametrize(
    ("argv", "env", "needle"),
    [
        (["--zenoh-tls-root-ca", "/nonexistent/ca.crt"], {}, "--zenoh-tls-root-ca '/nonexistent/ca.crt': no such file"),
        ([], {"SWARMRT_ZENOH_TLS_ROOT_CA": "/no/ca.crt"}, "SWARMRT_ZENOH_TLS_ROOT_CA '/no/ca.crt': no such file"),
        ([], {"SWARMRT_ZENOH_TLS_CERT": "/no/me.crt"}, "SWARMRT_ZENOH_TLS_CERT '/no/me.crt': no such file"),
        (["--zenoh-tls-key", "/no/me.key"], {}, "--zenoh-tls-key '/no/me.key': no such file"),
        ([], {"SWARMRT_ZENOH_TLS_MTLS": "maybe"},
         "SWARMRT_ZENOH_TLS_MTLS: expected 1, true, yes, 0, false or no, found 'maybe'"),
        (["--zenoh-tls-cert", "{me.crt}"], {}, "--zenoh-tls-cert: a certificate needs its private key"),
        ([], {"SWARMRT_ZENOH_TLS_KEY": "{me.key}"}, "SWARMRT_ZENOH_TLS_KEY: a private key needs its certificate"),
        (["--zenoh-tls-mtls", "--zenoh-tls-cert", "{me.crt}", "--zenoh-tls-key", "{me.key}"], {},
         "--zenoh-tls-mtls: mutual TLS needs the CA"),
        ([], {"SWARMRT_ZENOH_TLS_MTLS": "1", "SWARMRT_ZENOH_TLS_ROOT_CA": "{ca.crt}"},
         "SWARMRT_ZENOH_TLS_MTLS: mutual TLS needs this process's certificate and key"),
        (["--zenoh-listen", "tls/127.0.0.1:7001"], {}, "--zenoh-listen: listening on 'tls/127.0.0.1:7001' needs"),
    ],
)  # fmt: skip
def test_tls_errors_name_the_flag_or_variable(
    argv: list[str], env: dict[str, str], needle: str, pem: dict[str, str]
) -> None:
    def fill(text: str) -> str:
        return re.sub(r"\{([^}]+)\}", lambda m: pem[m.group(1)], text)

    args = _tls_parser().parse_args([fill(a) for a in argv])
    with pytest.raises(UsageError) as err:
        options_from_args(args, {k: fill(v) for k, v in env.items()})
    assert needle in str(err.value), str(err.value)


def test_tls_direct_construction_is_checked(pem: dict[str, str]) -> None:
    with pytest.raises(UsageError, match=r"ZenohOptions.tls_cert: a certificate needs its private key"):
        ZenohOptions(tls_cert=pem["me.crt"])
    with pytest.raises(UsageError, match=r"ZenohOptions.tls_mtls: mutual TLS needs the CA"):
        ZenohOptions(tls_cert=pem["me.crt"], tls_key=pem["me.key"], tls_mtls=True)
    with pytest.raises(UsageError, match=r"ZenohOptions.tls_mtls: mutual TLS needs this process's certificate"):
        ZenohOptions(tls_root_ca=pem["ca.crt"], tls_mtls=True)
    with pytest.raises(UsageError, match=r"ZenohOptions.tls_mtls: expected True or False"):
        ZenohOptions(tls_mtls="yes")  # type: ignore[arg-type]
    with pytest.raises(UsageError, match=r"ZenohOptions.tls_root_ca: expected a file path"):
        ZenohOptions(tls_root_ca=None)  # type: ignore[arg-type]
    # a file that vanished after the options were made: named when the session config is built
    with pytest.raises(UsageError, match=r"ZenohOptions.tls_root_ca '/gone/ca.crt': no such file"):
        zenoh_config(ZenohOptions(tls_root_ca="/gone/ca.crt"))
    with pytest.raises(UsageError, match=r"tls_root_ca '/gone/ca.crt': no such file"):
        ZenohOptions.from_env({}, tls_root_ca="/gone/ca.crt")
