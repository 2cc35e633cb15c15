"""The Zenoh baseline: round trip and one-way throughput between two processes on loopback.

Run by hand: ``python tools/bench_zenoh.py [--rtt 2000] [--flood 20000] [--size 100] [--json]``.

Two OS processes, each a :class:`swarmrt.runtime.zenoh_transport.ZenohTransport` peer
(a two-process mesh on 127.0.0.1, RELIABLE + BLOCK publishers, as the runtime
uses them).  Handlers hand every sample to the main thread through a queue,
as the runtime's handlers post to its event loop, so the figures include that
hand-off and nothing else: no envelope, no protocol.

* round trip: this process publishes a ping, the echo child publishes it back;
  ``--rtt`` timed round trips after ``--warmup`` untimed ones;
* throughput: this process publishes ``--flood`` messages as fast as it can,
  then an end marker; the child replies with how many it received;
* sealed round trip (``--sealed N``): the round trip again, but as two robots
  exchange protocol messages: this process seals a SYNC envelope
  (:class:`swarmrt.wire.Sealer`), the child runs a robot's event loop
  (:class:`swarmrt.core.clock.WallClock`, the handler posts to it), opens and checks
  the frame (:class:`swarmrt.wire.Opener`) and answers with a sealed ACK,
  which this process opens.  Its excess over the raw round trip is what two
  message hops cost in the runtime's own code and hand-offs, without a protocol
  step, a durable write or a transition: the floor under a consensus round,
  which takes four such hops;
* bare round (``--round N``): a consensus round's message pattern among three
  processes in bare Zenoh (this process broadcasts, two children echo, twice),
  after an idle gap and back to back (:func:`measure_round`).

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

from swarmrt.core.clock import WallClock  # noqa: E402 -- runnable as a script
from swarmrt.core.consensus import Kind  # noqa: E402
from swarmrt.core.hlc import HlcClock  # noqa: E402
from swarmrt.runtime.zenoh_transport import ZenohTransport, free_tcp_ports, mesh  # noqa: E402
from swarmrt.wire import KEY_ENV, Opener, Rejected, Sealer, generate_key, load_key  # noqa: E402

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
        self.swarm = transport.swarm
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
def _echo_pair(time_limit: float, key: bytes | None = None) -> Iterator[_Pair]:
    """The echo child and our side of it; with ``key`` the child answers sealed SYNCs with sealed ACKs."""
    deadline = time.monotonic() + time_limit
    ports = free_tcp_ports(2)
    mine, _ = mesh(ports)
    swarm = "bench-" + uuid.uuid4().hex[:8]
    cmd = [sys.executable, str(Path(__file__).resolve()), "--echo", "--swarm", swarm]
    cmd += ["--ports", ",".join(map(str, ports)), "--time-limit", str(time_limit)]
    env = dict(os.environ)
    if key is not None:
        cmd.append("--echo-sealed")
        env[KEY_ENV] = key.hex()
    child = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, env=env)
    try:
        with ZenohTransport(swarm, mine) as t:
            pair = _Pair(t, child, deadline)
            t.subscribe(PONG, lambda k, p: pair.pongs.put(p))
            t.subscribe(DONE, lambda k, p: pair.done.put(p))
            t.watch_presence(ECHO_ALIVE + "/*", lambda k, up: pair.alive.set() if up else None)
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


SEALED_BODY = {
    "ballot": (7, 0),
    "master": -1,
    "path": None,
    "extra_ballot": (-1, -1),
    "last_round": -1,
    "last_master": -1,
    "restarted": False,
}


def measure_sealed_rtt(n: int = 2000, warmup: int = 200, time_limit: float = 60.0) -> dict[str, Any]:
    """Sealed SYNC -> opened, answered with a sealed ACK -> opened, in ms (see the module docstring)."""
    key = generate_key()
    with _echo_pair(time_limit, key) as pair:
        sealer = Sealer(key, pair.swarm, 0, time.time_ns())
        opener = Opener(key, pair.swarm, 2, now_ns=time.time_ns)
        hlc = HlcClock(time.time_ns)
        samples: list[float] = []
        for i in range(warmup + n + 200):  # the first ones also wait for the child's subscription
            start = time.perf_counter_ns()
            pair.t.publish(PING, sealer.seal(1, Kind.SYNC, i, hlc.now(), SEALED_BODY))
            try:
                while True:
                    env = opener.open(pair.pongs.get(timeout=pair.left(2.0 if samples else 0.05)))
                    if env.kind is Kind.ACK and env.round == i:
                        break
            except queue.Empty:
                continue
            if len(samples) < warmup + n:
                samples.append((time.perf_counter_ns() - start) / 1e6)
            if len(samples) == warmup + n:
                break
        timed = sorted(samples[warmup:])
        if len(timed) < n:
            raise TimeoutError("bench_zenoh: the sealed echo did not answer")
    return {
        "n": n,
        "frame_bytes": len(sealer.seal(1, Kind.SYNC, 0, hlc.now(), SEALED_BODY)),
        "p50_ms": round(statistics.median(timed), 4),
        "p99_ms": round(timed[min(len(timed) - 1, int(0.99 * len(timed)))], 4),
        "mean_ms": round(statistics.fmean(timed), 4),
        "min_ms": round(timed[0], 4),
    }


def measure_round(n: int = 100, idle_s: float = 0.1, time_limit: float = 60.0) -> dict[str, Any]:
    """A consensus round's message pattern in bare Zenoh: 3 processes, 4 hops, no envelope, no protocol.

    This process publishes a ping that both echo children receive (a broadcast), waits for the first
    echo, publishes a second ping and waits for its first echo: SYNC, ACK, ACCEPT, ACCEPTED, with the
    same fan-out and the same second, late answers.  Each round comes after ``idle_s`` of quiet, as a
    consensus round comes after the robots' own work; then ``n`` rounds back to back.  In ms.
    """
    deadline = time.monotonic() + time_limit
    ports = free_tcp_ports(3)
    swarm = "bench-" + uuid.uuid4().hex[:8]
    base = [sys.executable, str(Path(__file__).resolve()), "--echo", "--swarm", swarm, "--ports"]
    base += [",".join(map(str, ports)), "--time-limit", str(time_limit)]
    children = [subprocess.Popen([*base, "--index", str(i)], cwd=ROOT, stdin=subprocess.DEVNULL) for i in (1, 2)]
    try:
        with ZenohTransport(swarm, mesh(ports)[0]) as t:
            echoes: queue.SimpleQueue[bytes] = queue.SimpleQueue()
            up: set[str] = set()
            t.subscribe(PONG, lambda k, p: echoes.put(p))
            t.watch_presence(ECHO_ALIVE + "/*", lambda k, alive: up.add(k) if alive else None)

            def left() -> float:
                if time.monotonic() > deadline:
                    raise TimeoutError("bench_zenoh: time limit reached")
                return 2.0

            while len(up) < 2:
                time.sleep(0.01)
                left()

            def hop(tag: bytes) -> None:
                t.publish(PING, tag)
                while echoes.get(timeout=left()) != tag:
                    continue

            def drain() -> None:
                time.sleep(0.005)  # the second echo of each ping
                while True:
                    try:
                        echoes.get_nowait()
                    except queue.Empty:
                        return

            for i in range(200):  # until both children hear us (and a warm-up)
                t.publish(PING, b"hello")
                with contextlib.suppress(queue.Empty):
                    echoes.get(timeout=0.05)
                    if i >= 20:
                        break
            drain()
            idle: list[float] = []
            hot: list[float] = []
            for i in range(2 * n):
                if i < n:
                    time.sleep(idle_s)
                start = time.perf_counter_ns()
                hop(b"a%07d" % i)
                hop(b"b%07d" % i)
                (idle if i < n else hot).append((time.perf_counter_ns() - start) / 1e6)
                if i < n:
                    drain()
            t.publish(QUIT, b"")
    finally:
        for child in children:
            try:
                child.wait(timeout=2)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(child.pid, signal.SIGKILL)
                child.wait(timeout=10)
    idle.sort()
    hot.sort()
    return {
        "n": n,
        "idle_ms": idle_s * 1e3,
        "p50_ms": round(statistics.median(idle), 4),
        "p99_ms": round(idle[min(len(idle) - 1, int(0.99 * len(idle)))], 4),
        "mean_ms": round(statistics.fmean(idle), 4),
        "hot_p50_ms": round(statistics.median(hot), 4),
    }


def measure_throughput(n: int = 20000, size: int = 100, time_limit: float = 60.0) -> dict[str, Any]:
    """One-way burst: ``msgs_per_s``, ``mb_per_s``, ``received`` (== ``messages`` if none was lost)."""
    result: dict[str, Any] = measure(rtt=0, flood=n, size=size, time_limit=time_limit)["throughput"]
    return result


# ---------------------------------------------------------------------------------------------- the echo child


def _echo_sealed(swarm: str, ports: list[int], time_limit: float) -> int:
    """Robot 1: open each sealed SYNC on the event loop and answer robot 0 with a sealed ACK."""
    key = load_key(None, os.environ)
    clock = WallClock()
    sealer = Sealer(key, swarm, 1, time.time_ns())
    opener = Opener(key, swarm, 2, now_ns=time.time_ns)
    hlc = HlcClock(time.time_ns)
    with ZenohTransport(swarm, mesh(ports)[1]) as t:

        def on_ping(frame: bytes) -> None:
            try:
                env = opener.open(frame)
            except Rejected:
                return
            hlc.observe(env.hlc)
            t.publish(PONG, sealer.seal(0, Kind.ACK, env.round, hlc.now(), SEALED_BODY))

        t.subscribe(PING, lambda k, p: clock.post(lambda: on_ping(p)))
        t.subscribe(QUIT, lambda k, p: clock.stop())
        t.declare_presence(ECHO_ALIVE + "/1")
        clock.run(until=clock.now() + time_limit)
    return 0


def _echo(swarm: str, ports: list[int], time_limit: float, index: int = 1) -> int:
    inbox: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
    count = [0]

    def on_flood(key: str, payload: bytes) -> None:
        if payload == END:
            inbox.put((DONE, b"%d" % count[0]))
            count[0] = 0
        else:
            count[0] += 1

    deadline = time.monotonic() + time_limit
    with ZenohTransport(swarm, mesh(ports)[index]) as t:
        t.subscribe(PING, lambda k, p: inbox.put((PONG, p)))
        t.subscribe(FLOOD, on_flood)
        t.subscribe(QUIT, lambda k, p: inbox.put((QUIT, p)))
        t.declare_presence(f"{ECHO_ALIVE}/{index}")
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
    parser.add_argument("--sealed", type=int, default=0, help="timed sealed round trips, SYNC -> ACK (default 0: none)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--echo-sealed", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--swarm", help=argparse.SUPPRESS)
    parser.add_argument("--ports", help=argparse.SUPPRESS)
    parser.add_argument("--index", type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument(
        "--round", type=int, default=0, help="timed bare 4-hop rounds among 3 processes (default 0: none)"
    )
    args = parser.parse_args()
    if args.echo:
        ports = [int(p) for p in args.ports.split(",")]
        if args.echo_sealed:
            return _echo_sealed(args.swarm, ports, args.time_limit)
        return _echo(args.swarm, ports, args.time_limit, args.index)
    for name in ("rtt", "warmup", "flood", "size", "sealed"):
        if getattr(args, name) < 0:
            parser.error(f"--{name}: expected a number >= 0, found {getattr(args, name)}")
    try:
        r = measure(args.rtt, args.flood, args.size, args.warmup, args.time_limit)
        if args.sealed:
            r["sealed_rtt"] = measure_sealed_rtt(args.sealed, args.warmup, args.time_limit)
        if args.round:
            r["round"] = measure_round(args.round, time_limit=args.time_limit)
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
    if "sealed_rtt" in r:
        x = r["sealed_rtt"]
        print(
            f"sealed round trip ({x['n']} x {x['frame_bytes']} B, SYNC -> ACK): p50 {x['p50_ms']:.3f} ms  "
            f"p99 {x['p99_ms']:.3f} ms  mean {x['mean_ms']:.3f} ms  min {x['min_ms']:.3f} ms"
        )
    if "round" in r:
        x = r["round"]
        print(
            f"bare 4-hop round, 3 processes ({x['n']}, {x['idle_ms']:g} ms idle before each): "
            f"p50 {x['p50_ms']:.3f} ms  p99 {x['p99_ms']:.3f} ms  mean {x['mean_ms']:.3f} ms; "
            f"back to back: p50 {x['hot_p50_ms']:.3f} ms"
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
