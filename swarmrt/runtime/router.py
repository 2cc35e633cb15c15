"""``swarmrt router``: a Zenoh router in one process, the local stand-in for ``zenohd``.

The swarm's processes join it as clients (``SWARMRT_ZENOH_MODE=client
SWARMRT_ZENOH_CONNECT=tcp/<host>:7447``); the router forwards their samples and
liveliness tokens, as ``zenohd`` does in a deployment (see ``compose.yaml``).
It is a zenoh-python session in ``mode: router``: scouting and gossip off, so
it only links to the clients that connect to it.

``--listen`` takes endpoints (repeatable or comma-separated; default
``tcp/127.0.0.1:7447``: this machine only, so that a router started without
thought serves no other host; ``tcp/0.0.0.0:7447`` serves every interface).
A ``tls/`` endpoint needs ``--tls-cert`` and ``--tls-key`` (see ``swarmrt certs``);
``--mtls`` also makes every client show a certificate signed by ``--tls-root-ca``.

The router prints one line once it listens, and one per session it accepts and
closes (the client's Zenoh id, its address and, under mutual TLS, the name its
certificate bears), from Zenoh's link events.  A TLS session refused at the
handshake never becomes a link: only Zenoh's Rust log warns of it, on stdout, which
the router reads through a pipe and tells as one line saying what was refused and
why (:mod:`swarmrt.runtime.router_log`).  It runs until SIGINT or SIGTERM, and
closes its session.  A bad endpoint or a port in use is a one-line error and exit code 2.

:func:`tls_config_entries` gives the Zenoh 1.x json5 keys for TLS, for a
listener as well as for a client (``ZenohOptions`` has no TLS fields yet);
:func:`insert_entries` puts them into a ``zenoh.Config``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import zenoh

from swarmrt.core import argtypes
from swarmrt.core.errors import UsageError
from swarmrt.runtime.router_log import LOG_FILTER, ZenohLog, link_line
from swarmrt.runtime.zenoh_transport import RX_MAX_MESSAGE, parse_endpoints, zenoh_message

__all__ = ["DEFAULT_LISTEN", "insert_entries", "main", "parser", "router_config", "tls_config_entries"]

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"  # loopback: serving other hosts is asked for, never a default
_TLS_PROTOCOLS = ("tls", "quic")  # the links that take their certificates from transport/link/tls


def _file(path: str | os.PathLike[str], flag: str) -> str:
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"{flag} {os.fspath(path)!r}: no such file")
    if not os.access(p, os.R_OK):
        raise UsageError(f"{flag} {os.fspath(path)!r}: permission denied")
    return str(p.resolve())


def tls_config_entries(
    *,
    root_ca: str | os.PathLike[str] | None = None,
    listen_cert: str | os.PathLike[str] | None = None,
    listen_key: str | os.PathLike[str] | None = None,
    connect_cert: str | os.PathLike[str] | None = None,
    connect_key: str | os.PathLike[str] | None = None,
    mtls: bool = False,
) -> list[tuple[str, Any]]:
    """``(json5 key, value)`` pairs configuring Zenoh 1.x TLS links (``transport/link/tls/...``).

    * a listener (the router) needs ``listen_cert`` and ``listen_key``;
    * a client needs ``root_ca`` (the CA that signed the router's certificate;
      without it, the system's roots);
    * ``mtls``: the listener demands, and the client shows, a certificate --
      the listener verifies it against ``root_ca``, the client sends
      ``connect_cert``/``connect_key``.

    Paths are checked (a readable file) and made absolute.  Raises
    :class:`UsageError` naming the option.
    """
    entries: list[tuple[str, Any]] = []
    if root_ca is not None:
        entries.append(("transport/link/tls/root_ca_certificate", _file(root_ca, "--tls-root-ca")))
    for cert, key, role in ((listen_cert, listen_key, "listen"), (connect_cert, connect_key, "connect")):
        if (cert is None) != (key is None):
            raise UsageError(f"TLS {role}: a certificate needs its private key and the key its certificate")
        if cert is not None and key is not None:
            entries.append((f"transport/link/tls/{role}_certificate", _file(cert, "--tls-cert")))
            entries.append((f"transport/link/tls/{role}_private_key", _file(key, "--tls-key")))
    if mtls:
        if root_ca is None:
            raise UsageError("--mtls: needs --tls-root-ca (the CA the peer's certificate must be signed by)")
        if listen_cert is None and connect_cert is None:
            raise UsageError("--mtls: needs a certificate and key of this process (--tls-cert, --tls-key)")
        entries.append(("transport/link/tls/enable_mtls", True))
    return entries


def insert_entries(config: zenoh.Config, entries: Sequence[tuple[str, Any]]) -> zenoh.Config:
    """Insert ``entries`` (json5 key, JSON-able value) into ``config``; a rejected one is a :class:`UsageError`."""
    for key, value in entries:
        try:
            config.insert_json5(key, json.dumps(value))
        except zenoh.ZError as exc:
            raise UsageError(f"zenoh config {key}={value!r}: {zenoh_message(exc)}") from None
    return config


def router_config(
    listen: Sequence[str], tls: Sequence[tuple[str, Any]] = (), *, lease_ms: int = 1000, keep_alive: int = 4
) -> zenoh.Config:
    """A router's session config: ``listen`` endpoints, no scouting, no gossip, the ``tls`` entries.

    Like every swarmrt session it discards a message over ``RX_MAX_MESSAGE`` while it arrives, so a
    client cannot make the router reassemble a huge frame (see :mod:`swarmrt.runtime.zenoh_transport`).
    """
    entries: list[tuple[str, Any]] = [
        ("mode", "router"),
        ("listen/endpoints", list(listen)),
        ("connect/endpoints", []),
        ("scouting/multicast/enabled", False),
        ("scouting/gossip/enabled", False),
        ("transport/link/tx/lease", lease_ms),
        ("transport/link/tx/keep_alive", keep_alive),
        ("transport/link/rx/max_message_size", RX_MAX_MESSAGE),
        *tls,
    ]
    return insert_entries(zenoh.Config(), entries)


MAX_LEASE_MS = 3_600_000  # an hour: a lease beyond that never notices a dead link


def parser() -> argparse.ArgumentParser:
    """The command line of ``swarmrt router``."""
    p = argtypes.Parser(
        prog="swarmrt router", description="Run a Zenoh router (the local stand-in for zenohd) until signalled."
    )
    p.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINTS",
        help=f"endpoint(s) to listen on, repeatable or comma-separated (default {DEFAULT_LISTEN}: this machine "
        "only; tcp/0.0.0.0:7447 or tls/0.0.0.0:7447 serves other hosts)",
    )
    p.add_argument("--tls-root-ca", metavar="FILE", help="CA certificate that clients' certificates must chain to")
    p.add_argument("--tls-cert", metavar="FILE", help="the router's certificate, for tls/ endpoints")
    p.add_argument("--tls-key", metavar="FILE", help="the router's private key, for tls/ endpoints")
    p.add_argument("--mtls", action="store_true", help="demand a client certificate signed by --tls-root-ca")
    p.add_argument(
        "--lease-ms",
        type=argtypes.count(MAX_LEASE_MS),
        default=1000,
        help="link lease in ms (default 1000, as the clients')",
    )
    return p


def _listen_endpoints(values: Sequence[str] | None) -> tuple[str, ...]:
    eps: list[str] = []
    for value in values or [DEFAULT_LISTEN]:
        eps.extend(parse_endpoints(value, "--listen", listen=True))
    if not eps:
        raise UsageError("--listen: expected at least one endpoint like tcp/127.0.0.1:7447")
    return tuple(dict.fromkeys(eps))


def _open(args: argparse.Namespace) -> tuple[Any, tuple[str, ...]]:
    listen = _listen_endpoints(args.listen)
    if args.lease_ms < 100:
        raise UsageError(f"--lease-ms {args.lease_ms}: expected at least 100 ms")
    uses_tls = any(ep.partition("/")[0] in _TLS_PROTOCOLS for ep in listen)
    if uses_tls and (args.tls_cert is None or args.tls_key is None):
        raise UsageError("--listen tls/...: needs the router's certificate and key (--tls-cert, --tls-key)")
    if not uses_tls and (args.tls_cert or args.tls_key or args.mtls):
        raise UsageError("--tls-cert/--tls-key/--mtls: no tls/ endpoint in --listen to use them on")
    tls = tls_config_entries(
        root_ca=args.tls_root_ca, listen_cert=args.tls_cert, listen_key=args.tls_key, mtls=args.mtls
    )
    config = router_config(listen, tls, lease_ms=args.lease_ms)
    try:
        return zenoh.open(config), listen
    except zenoh.ZError as exc:
        text = zenoh_message(exc)
        for ep in listen:
            if ep in text or ep.partition("/")[2] in text:
                reason = "address already in use" if "in use" in text else text
                raise UsageError(f"--listen {ep}: cannot listen: {reason}") from None
        raise UsageError(f"cannot start the router on {', '.join(listen)}: {text}") from None


def _tell_link(event: Any) -> None:
    """Zenoh's link event: a session accepted (PUT) or closed (DELETE), told in one line."""
    link = event.link
    line = link_line(event.kind == zenoh.SampleKind.PUT, str(link.zid), str(link.dst), link.auth_identifier)
    print(line, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """``swarmrt router``: run the router until SIGINT or SIGTERM; the exit status (2: usage)."""
    args = parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    stop = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            session, listen = _open(args)
        except UsageError as exc:
            print(f"swarmrt router: error: {argtypes.one_line(exc)}", file=sys.stderr)
            return 2
        with contextlib.ExitStack() as logs:
            if any(ep.partition("/")[0] in _TLS_PROTOCOLS for ep in listen):
                # a refused handshake is told only in Zenoh's Rust log, on stdout: read it, cut to TLS warnings
                logs.enter_context(ZenohLog())
                zenoh.init_log_from_env_or(LOG_FILTER)
            try:
                mode = " (mutual TLS)" if args.mtls else ""
                print(f"swarmrt router: listening on {', '.join(listen)}{mode} (zid {session.info.zid()})", flush=True)
                links = session.info.declare_link_events_listener(_tell_link)
                while not stop.wait(0.5):
                    pass
                links.undeclare()
            finally:
                try:
                    session.close()
                except zenoh.ZError as exc:
                    print(f"swarmrt router: warning: close: {zenoh_message(exc)}", file=sys.stderr)
            print("swarmrt router: stopped", flush=True)
        return 0
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
