"""The Zenoh baseline: round trip and one-way throughput between two processes on loopback.

Run by hand: ``python tools/bench_zenoh.py [--rtt 2000] [--flood 20000] [--size 100] [--json]``.

Two OS processes, each a :class:`swarmrt.zenoh_transport.ZenohTransport` peer
(a two-process mesh on 127.0.0.1, RELIABLE + BLOCK publishers, as the runtime
uses them).  Handlers hand every sample to the main thread through a queue,
as the runtime's handlers post to its event loop, so the figures include that
hand-off and nothing else: no envelope, no protocol.

* round trip: this process publishes a ping, the echo child publishes it back;
  ``--rtt`` timed round trips after ``--warmup`` untimed ones;
* throughput: this process publishes ``--flood`` messages as fast as it can,
  then an end marker; the child replies with how many it received.

:func:`measure` (and :func:`measure_rtt`, :func:`measure_throughput`) are
importable so a runtime benchmark can print this as its baseline.  Everything
is bounded by ``--time-limit``; the child is killed by pid at the end.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import queue
import signal
import statistics
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from swarmrt.zenoh_transport import ZenohTransport, free_tcp_ports, mesh  # noqa: E402 -- runnable as a script

PING, PONG, FLOOD, DONE, QUIT, ECHO_ALIVE = (
    "bench/ping",
    "bench/pong",
    "bench/flood",
    "bench/done",
    "bench/quit",
    "bench/echo",
)
END = b"END"


class _Pair:
    """This process's transport, the echo child and the queues the handlers fill."""

    def __init__(self, transport: ZenohTransport, child: subprocess.Popen[bytes], deadline: float) -> None:
        self.t = transport
        self.child = child
        self.deadline = deadline
        self.pongs: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self.done: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self.alive = threading.Event()

    def left(self, cap: float) -> float:
        remaining = self.deadline - time.monotonic()
        if remaining <= 0:
            raise TimeoutError("bench_zenoh: time limit reached")
        return min(cap, remaining)


@contextlib.contextmanager
def _echo_pair(time_limit: float) -> Iterator[_Pair]:
    deadline = time.monotonic() + time_limit
    ports = free_tcp_ports(2)
    mine, _ = mesh(ports)
    swarm = "bench-" + uuid.uuid4().hex[:8]
    cmd = [sys.executable, str(Path(__file__).resolve()), "--echo", "--swarm", swarm]
    cmd += ["--ports", ",".join(map(str, ports)), "--time-limit", str(time_limit)]
    child = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL)
    try:
        with ZenohTransport(swarm, mine) as t:
            pair = _Pair(t, child, deadline)
            t.subscribe(PONG, lambda k, p: pair.pongs.put(p))
            t.subscribe(DONE, lambda k, p: pair.done.put(p))
            t.watch_presence(ECHO_ALIVE, lambda k, up: pair.alive.set() if up else None)
            if not pair.alive.wait(pair.left(15.0)):
                raise TimeoutError("bench_zenoh: the echo process did not come up")
            yield pair
            t.publish(QUIT, b"")
        child.wait(timeout=2)
    except subprocess.TimeoutExpired:
        pass
    finally:
        if child.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)


def _handshake(pair: _Pair) -> None:
    """Ping until the first pong: our subscriptions have reached the child and its ours."""
    for _ in range(200):
        pair.t.publish(PING, b"hello")
        try:
            pair.pongs.get(timeout=pair.left(0.05))
            break
        except queue.Empty:
            continue
    else:
        raise TimeoutError("bench_zenoh: no pong from the echo process")
    while True:  # drop the pongs of the other hellos
        try:
            pair.pongs.get(timeout=0.05)
        except queue.Empty:
            break


def _rtt(pair: _Pair, n: int, warmup: int, size: int) -> dict[str, Any]:
    pad = b"p" * max(0, size - 8)
    samples: list[float] = []
    for i in range(1, warmup + n + 1):
        ping = b"%08d" % i + pad
        start = time.perf_counter_ns()
        pair.t.publish(PING, ping)
        while pair.pongs.get(timeout=pair.left(2.0)) != ping:  # skip a late pong of an earlier ping
            continue
        if i > warmup:
            samples.append((time.perf_counter_ns() - start) / 1e6)
    samples.sort()
    return {
        "n": n,
        "payload_bytes": len(b"%08d" % 0 + pad),
        "p50_ms": round(statistics.median(samples), 4),
        "p99_ms": round(samples[min(len(samples) - 1, int(0.99 * len(samples)))], 4),
        "mean_ms": round(statistics.fmean(samples), 4),
        "min_ms": round(samples[0], 4),
        "max_ms": round(samples[-1], 4),
    }


def _throughput(pair: _Pair, n: int, size: int) -> dict[str, Any]:
    payload = b"f" * size
    start = time.perf_counter()
    for _ in range(n):
        pair.t.publish(FLOOD, payload)
    sent = time.perf_counter()
    pair.t.publish(FLOOD, END)
    received = int(pair.done.get(timeout=pair.left(30.0)))
    seconds = time.perf_counter() - start
    return {
        "messages": n,
        "payload_bytes": size,
        "received": received,
        "seconds": round(seconds, 4),
        "msgs_per_s": round(n / seconds),
        "mb_per_s": round(n * size / seconds / 1e6, 2),
        "send_msgs_per_s": round(n / (sent - start)),
    }


def measure(
    rtt: int = 2000, flood: int = 20000, size: int = 100, warmup: int = 200, time_limit: float = 60.0
) -> dict[str, Any]:
    """Round trip and throughput over one pair of processes; see the module docstring."""
    with _echo_pair(time_limit) as pair:
        _handshake(pair)
        result: dict[str, Any] = {"transport": "zenoh peer, tcp 127.0.0.1, RELIABLE + BLOCK"}
        if rtt:
            result["rtt"] = _rtt(pair, rtt, warmup, size)
        if flood:
            result["throughput"] = _throughput(pair, flood, size)
        return result


def measure_rtt(n: int = 2000, size: int = 100, warmup: int = 200, time_limit: float = 60.0) -> dict[str, Any]:
    """Ping-pong round trips in ms: ``n``, ``p50_ms``, ``p99_ms``, ``mean_ms``, ``min_ms``, ``max_ms``."""
    result: dict[str, Any] = measure(rtt=n, flood=0, size=size, warmup=warmup, time_limit=time_limit)["rtt"]
    return result


def measure_throughput(n: int = 20000, size: int = 100, time_limit: float = 60.0) -> dict[str, Any]:
    """One-way burst: ``msgs_per_s``, ``mb_per_s``, ``received`` (== ``messages`` if none was lost)."""
    result: dict[str, Any] = measure(rtt=0, flood=n, size=size, time_limit=time_limit)["throughput"]
    return result


# ---------------------------------------------------------------------------------------------- the echo child


def _echo(swarm: str, ports: list[int], time_limit: float) -> int:
    inbox: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
    count = [0]

    def on_flood(key: str, payload: bytes) -> None:
        if payload == END:
            inbox.put((DONE, b"%d" % count[0]))
            count[0] = 0
        else:
            count[0] += 1

    deadline = time.monotonic() + time_limit
    with ZenohTransport(swarm, mesh(ports)[1]) as t:
        t.subscribe(PING, lambda k, p: inbox.put((PONG, p)))
        t.subscribe(FLOOD, on_flood)
        t.subscribe(QUIT, lambda k, p: inbox.put((QUIT, p)))
        t.declare_presence(ECHO_ALIVE)
        while time.monotonic() < deadline:
            try:
                key, payload = inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            if key == QUIT:
                break
            t.publish(key, payload)
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rtt", type=int, default=2000, help="timed round trips (default 2000)")
    parser.add_argument("--warmup", type=int, default=200, help="untimed round trips first (default 200)")
    parser.add_argument("--flood", type=int, default=20000, help="messages in the throughput burst (default 20000)")
    parser.add_argument("--size", type=int, default=100, help="payload bytes (default 100, an envelope's size)")
    parser.add_argument("--time-limit", type=float, default=60.0, help="seconds for everything (default 60)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--swarm", help=argparse.SUPPRESS)
    parser.add_argument("--ports", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.echo:
        return _echo(args.swarm, [int(p) for p in args.ports.split(",")], args.time_limit)
    for name in ("rtt", "warmup", "flood", "size"):
        if getattr(args, name) < 0:
            parser.error(f"--{name}: expected a number >= 0, found {getattr(args, name)}")
    try:
        r = measure(args.rtt, args.flood, args.size, args.warmup, args.time_limit)
    except TimeoutError as exc:
        print(exc, file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(r))
        return 0
    print(r["transport"])
    if "rtt" in r:
        x = r["rtt"]
        print(
            f"round trip ({x['n']} x {x['payload_bytes']} B): p50 {x['p50_ms']:.3f} ms  p99 {x['p99_ms']:.3f} ms  "
            f"mean {x['mean_ms']:.3f} ms  min {x['min_ms']:.3f} ms  max {x['max_ms']:.3f} ms"
        )
    if "throughput" in r:
        x = r["throughput"]
        print(
            f"one way ({x['messages']} x {x['payload_bytes']} B): {x['msgs_per_s']:,} msg/s  {x['mb_per_s']} MB/s  "
            f"received {x['received']}/{x['messages']}  (sender alone: {x['send_msgs_per_s']:,} msg/s)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
