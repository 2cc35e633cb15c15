"""What mutual TLS costs a peer link: round trip and throughput over ``tls/`` against ``tcp/``, same run.

Run by hand: ``python tools/bench_tls.py [--rtt 1000] [--flood 10000] [--size 200] [--json]``.

Two Zenoh peer sessions in this process, one listening on 127.0.0.1 and one connecting to it,
configured as ``swarmrt up`` configures its processes (:func:`swarmrt.runtime.zenoh_transport.zenoh_config`,
RELIABLE + BLOCK publishers); first over plain TCP (the baseline), then over TLS with the
certificates of ``swarmrt certs`` (a fresh CA in a temporary directory), mutual TLS and name
verification on, alternating the two ``--repeat`` times (so that neither profits from going
second).  It prints the median of each figure over the repeats and the TLS/TCP ratio.  Both sessions share one process
and its two cores, so the absolute figures are lower bounds of a two-process link; the ratio is
what to read.  Every wait is bounded by ``--time-limit``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402 -- runnable as a script

from swarmrt.runtime.certs import generate  # noqa: E402
from swarmrt.runtime.zenoh_transport import ZenohOptions, free_tcp_ports, zenoh_config  # noqa: E402

_RELIABLE = {"reliability": zenoh.Reliability.RELIABLE, "congestion_control": zenoh.CongestionControl.BLOCK}


def _pair(protocol: str, certs_dir: Path | None) -> tuple[Any, Any]:
    port = free_tcp_ports(1)[0]
    ep = f"{protocol}/127.0.0.1:{port}"

    def opts(name: str, listen: tuple[str, ...], connect: tuple[str, ...]) -> ZenohOptions:
        if certs_dir is None:
            return ZenohOptions(listen=listen, connect=connect)
        return ZenohOptions(
            listen=listen,
            connect=connect,
            tls_root_ca=str(certs_dir / "ca.crt"),
            tls_cert=str(certs_dir / f"{name}.crt"),
            tls_key=str(certs_dir / f"{name}.key"),
            tls_mtls=True,
        )

    a = zenoh.open(zenoh_config(opts("robot-0", (ep,), ())))
    b = zenoh.open(zenoh_config(opts("robot-1", (), (ep,))))
    return a, b


def _measure(
    protocol: str, certs_dir: Path | None, n_rtt: int, n_flood: int, size: int, limit: float
) -> dict[str, Any]:
    a, b = _pair(protocol, certs_dir)
    try:
        got = threading.Event()
        count = [0]
        flood_done = threading.Event()

        def on_pong(_s: Any) -> None:
            got.set()

        def on_flood(_s: Any) -> None:
            count[0] += 1
            if count[0] == n_flood:
                flood_done.set()

        pong_pub = b.declare_publisher("bench/pong", **_RELIABLE)
        b.declare_subscriber("bench/ping", lambda s: pong_pub.put(s.payload.to_bytes()))
        b.declare_subscriber("bench/flood", on_flood)
        a.declare_subscriber("bench/pong", on_pong)
        ping = a.declare_publisher("bench/ping", **_RELIABLE)
        flood = a.declare_publisher("bench/flood", **_RELIABLE)
        payload = b"x" * size
        deadline = time.monotonic() + limit
        while True:  # until the link is up and the subscriptions have crossed it
            got.clear()
            ping.put(payload)
            if got.wait(0.2):
                break
            if time.monotonic() > deadline:
                raise SystemExit(f"bench_tls: the {protocol} link did not come up within {limit:g} s")
        rtts = []
        for _ in range(n_rtt):
            got.clear()
            t0 = time.perf_counter()
            ping.put(payload)
            if not got.wait(max(0.0, deadline - time.monotonic())):
                raise SystemExit(f"bench_tls: a {protocol} round trip took past the {limit:g} s limit")
            rtts.append((time.perf_counter() - t0) * 1e6)
        t0 = time.perf_counter()
        for _ in range(n_flood):
            flood.put(payload)
        if not flood_done.wait(max(0.0, deadline - time.monotonic())):
            raise SystemExit(f"bench_tls: {protocol}: {count[0]} of {n_flood} messages within {limit:g} s")
        secs = time.perf_counter() - t0
        rtts.sort()
        return {
            "rtt_p50_us": round(statistics.median(rtts), 1),
            "rtt_p99_us": round(rtts[int(0.99 * (len(rtts) - 1))], 1),
            "msgs_per_s": round(n_flood / secs),
        }
    finally:
        b.close()
        a.close()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rtt", type=int, default=1000, help="timed round trips per protocol")
    p.add_argument("--flood", type=int, default=10000, help="messages for the throughput figure")
    p.add_argument("--size", type=int, default=200, help="payload bytes (a sealed frame is about 200)")
    p.add_argument("--repeat", type=int, default=3, help="alternating measurements per protocol")
    p.add_argument("--time-limit", type=float, default=120.0, help="seconds per measurement, at most")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-tls-") as tmp:
        certs = generate(tmp, "robot-0,robot-1")
        runs: dict[str, list[dict[str, Any]]] = {"tcp": [], "tls": []}
        for _ in range(max(1, args.repeat)):
            for protocol, where in (("tcp", None), ("tls", certs.out)):
                runs[protocol].append(_measure(protocol, where, args.rtt, args.flood, args.size, args.time_limit))
    tcp, tls = ({k: statistics.median(r[k] for r in runs[proto]) for k in runs[proto][0]} for proto in ("tcp", "tls"))
    ratio = {k: round(tls[k] / tcp[k], 2) for k in tcp}
    if args.json:
        print(json.dumps({"tcp": tcp, "tls": tls, "tls_over_tcp": ratio}, indent=2))
        return 0
    print(f"{'':<12} {'tcp (baseline)':>15} {'tls (mTLS)':>12} {'tls/tcp':>8}")
    for k, label in (("rtt_p50_us", "rtt p50 µs"), ("rtt_p99_us", "rtt p99 µs"), ("msgs_per_s", "msgs/s")):
        print(f"{label:<12} {tcp[k]:>15} {tls[k]:>12} {ratio[k]:>8}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
