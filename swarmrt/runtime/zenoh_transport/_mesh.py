"""Topologies on one machine: free loopback ports, and the options of a full mesh of peers."""

from __future__ import annotations

import socket
from collections.abc import Sequence

from swarmrt.core.errors import UsageError
from swarmrt.runtime.zenoh_transport._options import ZenohOptions

__all__ = [
    "free_tcp_ports",
    "mesh",
]


def free_tcp_ports(n: int) -> list[int]:
    """``n`` distinct TCP ports that are free on 127.0.0.1 now (all bound at once, then released)."""
    if n < 0:
        raise UsageError(f"free_tcp_ports: expected a count >= 0, found {n!r}")
    socks: list[socket.socket] = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            socks.append(s)
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def mesh(ports: Sequence[int], hosts: Sequence[str] = ()) -> list[ZenohOptions]:
    """Peer options for ``len(ports)`` processes in a full mesh on loopback.

    Process ``i`` listens on ``tcp/127.0.0.1:<ports[i]>`` and connects to the
    processes before it (``ports[:i]``), so each pair has exactly one link, opened
    by the later process.  (When both sides of a pair connect to each other at
    once, Zenoh 1.10 peers may drop one link and keep none: measured here, some
    pairs of a 4-process mesh never exchanged a sample.)  A restarted process
    reconnects to those before it; those after it retry their connect endpoint
    until it is back.  Any process may come up first.

    ``hosts`` (one address per process) puts the processes on other hosts, e.g. network
    namespaces; then two processes may share a port.
    """
    if hosts and len(hosts) != len(ports):
        raise UsageError(f"mesh: {len(hosts)} hosts for {len(ports)} processes")
    where = list(zip(hosts, ports, strict=True)) if hosts else [("127.0.0.1", p) for p in ports]
    if len(set(where)) != len(where):
        raise UsageError(f"mesh: expected distinct endpoints, found {where!r}")
    eps = [f"tcp/{h}:{p}" for h, p in where]
    return [ZenohOptions(mode="peer", listen=(ep,), connect=tuple(eps[:i])) for i, ep in enumerate(eps)]
