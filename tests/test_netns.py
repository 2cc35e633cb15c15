"""The network-namespace lab (:mod:`netns`) builds a real routed network, applies faults, and cleans up.

Every process is started with ``lab.popen`` (stopped by pid when the lab exits) or ``lab.run``
(bounded by a timeout); every loop is bounded in count and in time.
"""

from __future__ import annotations

import os
import selectors
import socket
import subprocess
import sys
import time
from typing import Any

import pytest
from harness.netns import LabError, NetemUnavailable, NetnsLab, available

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]


@pytest.fixture(autouse=True)
def _need_netns() -> None:
    """Skip (with the reason) where namespaces cannot be built; probed at run time, not at collection."""
    reason = available()
    if reason is not None:
        pytest.skip(reason)


PY = sys.executable

# TCP echo server: prints "ready", then echoes each connection until EOF. Exits by itself after 30 s idle.
ECHO_SERVER = """
import socket, sys
s = socket.socket(); s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("0.0.0.0", int(sys.argv[1]))); s.listen(8); s.settimeout(30)
print("ready", flush=True)
while True:
    c, _ = s.accept()
    c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1); c.settimeout(10)
    with c:
        while data := c.recv(65536):
            c.sendall(data)
"""

# TCP client: connects to argv[1]:argv[2], sends argv[3] and prints what comes back.
ECHO_CLIENT = """
import socket, sys
with socket.create_connection((sys.argv[1], int(sys.argv[2])), timeout=3) as c:
    c.sendall(sys.argv[3].encode()); c.shutdown(socket.SHUT_WR)
    got = b""
    while chunk := c.recv(65536):
        got += chunk
print(got.decode())
"""

# TCP round-trip timer: median of argv[3] one-byte round trips to argv[1]:argv[2], in ms.
RTT_CLIENT = """
import socket, statistics, sys, time
with socket.create_connection((sys.argv[1], int(sys.argv[2])), timeout=5) as c:
    c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    rtts = []
    for _ in range(int(sys.argv[3])):
        t0 = time.perf_counter(); c.sendall(b"x")
        if c.recv(1) != b"x":
            raise SystemExit("echo mismatch")
        rtts.append((time.perf_counter() - t0) * 1000)
print(statistics.median(rtts))
"""

# UDP receiver: prints "ready", counts datagrams until b"END" (or 10 s), prints the count.
UDP_RECEIVER = """
import socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
s.bind(("0.0.0.0", int(sys.argv[1]))); s.settimeout(0.5)
print("ready", flush=True)
seen, deadline = set(), time.monotonic() + 10
while time.monotonic() < deadline:
    try:
        data = s.recv(64)
    except TimeoutError:
        continue
    if data == b"END":
        break
    seen.add(data)
print(len(seen), flush=True)
"""

# UDP sender: argv[3] numbered datagrams to argv[1]:argv[2]; a drop in OUTPUT makes sendto fail with EPERM.
UDP_SENDER = """
import socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
refused = 0
for k in range(int(sys.argv[3])):
    try:
        s.sendto(b"%d" % k, (sys.argv[1], int(sys.argv[2])))
    except PermissionError:
        refused += 1
    time.sleep(0.001)
print(refused)
"""


def read_line(proc: subprocess.Popen[str], timeout: float) -> str:
    """One line of ``proc``'s stdout, waiting at most ``timeout`` seconds."""
    assert proc.stdout is not None
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        if not sel.select(timeout):
            raise AssertionError(f"no output from {proc.args} within {timeout}s (exit code {proc.poll()})")
    return proc.stdout.readline().strip()


def start(lab: NetnsLab, i: int, script: str, *args: Any) -> subprocess.Popen[str]:
    proc = lab.popen(i, [PY, "-c", script, *map(str, args)], stdout=subprocess.PIPE, text=True)
    assert read_line(proc, 10) == "ready"
    return proc


def run_ok(lab: NetnsLab, i: int, script: str, *args: Any) -> str:
    res = lab.run(i, [PY, "-c", script, *map(str, args)], timeout=15)
    assert res.returncode == 0, f"script in ns {i} failed: {res.stderr}"
    return res.stdout.strip()


def udp_round(lab: NetnsLab, port: int, count: int) -> int:
    """Send ``count`` datagrams from ns 0 to a fresh receiver in ns 1; return how many arrived."""
    receiver = start(lab, 1, UDP_RECEIVER, port)
    run_ok(lab, 0, UDP_SENDER, lab.host(1), port, count)
    time.sleep(0.2)  # let the last datagrams land before the END marker
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # from the root namespace: not faulted
        for _ in range(3):
            s.sendto(b"END", (lab.host(1), port))
    arrived = int(read_line(receiver, 15))
    assert lab.stop(receiver) is not None
    return arrived


def test_tcp_between_namespaces_and_loopback_is_private() -> None:
    port = 7401
    with NetnsLab(2) as lab:
        assert [lab.host(0), lab.host(1)] == ["10.231.0.2", "10.231.1.2"]
        start(lab, 1, ECHO_SERVER, port)
        assert run_ok(lab, 0, ECHO_CLIENT, lab.host(1), port, "hello across") == "hello across"
        # From the root namespace too (it routes between the hosts).
        with socket.create_connection((lab.host(1), port), timeout=3) as c:
            c.sendall(b"root")
            assert c.recv(16) == b"root"
        # The server listens on 0.0.0.0: reachable on 127.0.0.1 inside ns 1, but ns 0 has its own loopback.
        assert run_ok(lab, 1, ECHO_CLIENT, "127.0.0.1", port, "local") == "local"
        res = lab.run(0, [PY, "-c", ECHO_CLIENT, "127.0.0.1", str(port), "nope"], timeout=15)
        assert res.returncode != 0
        assert "ConnectionRefusedError" in res.stderr


def test_random_drop_loses_about_half_then_clear_restores() -> None:
    port, count = 7402, 200
    with NetnsLab(2) as lab:
        lab.drop(0, 0.5)
        arrived = udp_round(lab, port, count)
        assert count * 0.25 <= arrived <= count * 0.75, f"{arrived}/{count} arrived with 50% drop"
        assert lab.dropped(0) > 0
        assert lab.dropped(1) == 0
        lab.clear(0)
        assert lab.dropped(0) == 0
        assert udp_round(lab, port, count) == count


def test_netem_delay_raises_tcp_round_trip() -> None:
    if not NetnsLab(1).has_netem():
        with NetnsLab(1) as lab, pytest.raises(NetemUnavailable):
            lab.netem(0, delay_ms=50)
        pytest.skip("kernel has no sch_netem")
    port = 7403
    with NetnsLab(2) as lab:
        start(lab, 1, ECHO_SERVER, port)
        base = float(run_ok(lab, 0, RTT_CLIENT, lab.host(1), port, 5))
        lab.netem(0, delay_ms=50)
        delayed = float(run_ok(lab, 0, RTT_CLIENT, lab.host(1), port, 5))
        assert delayed > 45, f"round trip {delayed:.1f} ms with 50 ms netem delay (baseline {base:.1f} ms)"
        lab.clear(0)
        after = float(run_ok(lab, 0, RTT_CLIENT, lab.host(1), port, 5))
        assert after < delayed


def ip_output(*args: str) -> str:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10, check=True).stdout


def test_exit_removes_namespaces_veths_and_processes() -> None:
    with open("/proc/sys/net/ipv4/ip_forward") as fh:
        forward_before = fh.read()
    lab = NetnsLab(2)
    with pytest.raises(RuntimeError, match="boom"), lab:
        assert set(lab.names) <= set(ip_output("netns", "list").split())
        links = ip_output("-o", "link")
        assert all(name in links for name in lab.root_ifs)
        sleeper = lab.popen(1, [PY, "-c", "import time; time.sleep(60)"])
        lab.drop(0, 0.1)
        raise RuntimeError("boom")
    assert sleeper.poll() is not None, "the lab left a process running"
    with pytest.raises(ProcessLookupError):
        os.kill(sleeper.pid, 0)
    namespaces = ip_output("netns", "list").split()
    assert not set(lab.names) & set(namespaces)
    links = ip_output("-o", "link")
    assert not [name for name in (*lab.root_ifs, *lab.ns_ifs) if name in links]
    with open("/proc/sys/net/ipv4/ip_forward") as fh:
        assert fh.read() == forward_before


def test_second_lab_on_the_same_block_is_refused_cleanly() -> None:
    with NetnsLab(1) as lab:
        other = NetnsLab(1, prefix="srx")
        with pytest.raises(LabError, match=r"10\.231\.0\.0/16 is already in use"):
            other.start()
        assert lab.names[0] in ip_output("netns", "list")
        assert other.names[0] not in ip_output("netns", "list")
    with pytest.raises(ValueError, match="longer than 15"):
        NetnsLab(1, prefix="averyverylongprefix")
