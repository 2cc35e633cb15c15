"""The Zenoh adapter of the transport port (:mod:`swarmrt.core.transport`): one Zenoh session per OS process.

The adapter only maps the port onto Zenoh; it holds no protocol logic.

* :meth:`ZenohTransport.publish` puts on a publisher declared once per key and
  cached, with ``Reliability.RELIABLE`` and ``CongestionControl.BLOCK``: under
  load the sender waits instead of dropping (Zenoh's default, DROP, silently
  lost up to half of a burst).  :meth:`ZenohTransport.publish_best_effort` is
  for bulky data that may be lost (camera frames): ``BEST_EFFORT`` + ``DROP``.
* Presence is a Zenoh liveliness token; :meth:`ZenohTransport.watch_presence`
  is a liveliness subscriber with ``history=True``, so tokens that were alive
  before it subscribed are reported too.  A token vanishes when its process
  closes, is killed (reported in milliseconds: the TCP link breaks) or stops
  answering for one link *lease* (``ZenohOptions.lease_ms``; a frozen process
  is reported after about one lease).
* Keys given to and by the adapter are relative to ``swarm/<id>/``: the adapter
  adds and strips the prefix, so swarms sharing a Zenoh network are isolated.
* Handlers run on Zenoh's threads.  Per the port they only post work to an
  event loop; an exception they raise (or one in reading the sample) is caught,
  counted in :attr:`ZenohTransport.handler_errors` and logged, never let into Zenoh.
* Size: a payload longer than ``max_payload`` (the envelope's ``MAX_FRAME``,
  64 KiB, by default) is rejected from its length alone, before it is copied
  out of Zenoh, counted in :attr:`ZenohTransport.oversize` and rate-logged; the
  handler never sees it.  Zenoh itself discards, while reassembling it, any
  message over :data:`RX_MAX_MESSAGE` (1 MiB: ``transport/link/rx/max_message_size``),
  so a huge frame is never assembled in memory (measured: a robot sent 132 MB grew
  by about 1 MB, against 97 MB with the copy and Zenoh's default limit of 1 GiB).
  Those drops happen inside Zenoh, silently: they are not counted here.  The link
  and everything else on it carry on.

Good to know

* Zenoh keeps no history: a sample published while no matching subscriber is
  connected is gone.  Declarations reach a peer in the order they were made
  (one link, one ordered stream; observed, not a documented guarantee),
  so a process that subscribes first and declares its presence last is
  subscribed by the time the others see it alive (the tests rely on this).
* Opening a peer session waits up to 0.5 s (Zenoh's ``scouting/delay``) for
  connect endpoints that are down; it does not fail.
* Sessions are opened in the process that uses them (after any fork) and
  closed by :meth:`ZenohTransport.close` (also at interpreter exit): an open
  session can keep the process from exiting.

Topologies (:class:`ZenohOptions`)

* **One machine** (the default for tests and demos): every process is a Zenoh
  *peer* that listens on its own loopback port and connects to every process
  started before it (:func:`mesh`: one link per pair).  Multicast scouting and gossip are off: the topology is
  exactly the endpoints given, nothing else on the LAN is found or joined.  A
  peer retries its connect endpoints in the background, so processes may start
  in any order, and a killed process that restarts on its port is reconnected.
* **Several machines**: run a Zenoh router (``zenohd``, listening on e.g.
  ``tcp/0.0.0.0:7447``) and start every process with
  ``SWARMRT_ZENOH_MODE=client SWARMRT_ZENOH_CONNECT=tcp/<router-host>:7447``
  (or ``--zenoh-mode client --zenoh-connect ...``).  Clients talk only through
  the router; peers (mode ``peer``) connected to the router work too and keep
  their own listen endpoints.  The router is how a swarm outgrows one machine;
  nothing else changes.
* **TLS** (what ``compose.yaml`` runs): the router listens on ``tls/...`` and
  every process connects ``tls/<router-host>:7447`` with the CA that signed the
  router's certificate (``SWARMRT_ZENOH_TLS_ROOT_CA``).  With mutual TLS
  (``SWARMRT_ZENOH_TLS_MTLS=1``) each process also shows its own certificate
  (``SWARMRT_ZENOH_TLS_CERT``/``SWARMRT_ZENOH_TLS_KEY``), which the router
  checks against the same CA.  A process's certificate and key serve both for
  its connect links and, if it listens on ``tls/``, for its listener.
  ``swarmrt certs`` makes the CA and the certificates; ``swarmrt router`` is a
  TLS router.  A client that does not trust the router (or, with mTLS, that
  the router does not trust) never joins: opening its session fails.
* **TLS between peers** (``swarmrt up --tls-dir DIR``, or ``--zenoh-tls-dir DIR``
  on each process): every process listens on ``tls/`` and connects ``tls/``, with
  mutual TLS.  A peer is a TLS server on its listener and a TLS client on its
  connect links, so it has both a listen and a connect certificate -- the same
  ``DIR/<name>.crt`` and ``.key`` -- and trusts ``DIR/ca.crt``.  Names are
  verified on connect (``verify_name_on_connect``): the certificates of
  ``swarmrt certs`` hold ``localhost`` and ``127.0.0.1``, so loopback verifies.
  Without a certificate signed by that CA a process cannot join, and a plain
  ``tcp/`` connection to a ``tls/`` listener gets no frame at all.

Configuration comes from ``SWARMRT_ZENOH_MODE``, ``SWARMRT_ZENOH_CONNECT``,
``SWARMRT_ZENOH_LISTEN`` (comma-separated endpoints such as
``tcp/127.0.0.1:7447``), ``SWARMRT_ZENOH_LEASE_MS``, ``SWARMRT_ZENOH_TLS_ROOT_CA``,
``SWARMRT_ZENOH_TLS_CERT``, ``SWARMRT_ZENOH_TLS_KEY`` (files) and
``SWARMRT_ZENOH_TLS_MTLS`` (1/true/yes or 0/false/no), or from the matching
command-line flags (:func:`add_cli_flags`), which win over the environment;
``--zenoh-tls-dir`` stands for the root CA, the certificate and key of the
process's name and mTLS at once (each flag given on its own wins).
Mistakes are :class:`~swarmrt.core.errors.UsageError` naming the variable or flag.
"""

from __future__ import annotations

import argparse
import atexit
import json
import logging
import os
import re
import socket
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import zenoh

from swarmrt.core.errors import UsageError
from swarmrt.core.ratelog import RateLog
from swarmrt.core.transport import PresenceHandler, SampleHandler
from swarmrt.wire import MAX_FRAME

__all__ = [
    "ENV_CONNECT",
    "ENV_LEASE_MS",
    "ENV_LISTEN",
    "ENV_MODE",
    "ENV_TLS_CERT",
    "ENV_TLS_KEY",
    "ENV_TLS_MTLS",
    "ENV_TLS_ROOT_CA",
    "RX_MAX_MESSAGE",
    "ZenohOptions",
    "ZenohTransport",
    "add_cli_flags",
    "free_tcp_ports",
    "mesh",
    "options_from_args",
    "tls_dir_options",
    "zenoh_config",
]

log = logging.getLogger(__name__)

ENV_MODE = "SWARMRT_ZENOH_MODE"
ENV_CONNECT = "SWARMRT_ZENOH_CONNECT"
ENV_LISTEN = "SWARMRT_ZENOH_LISTEN"
ENV_LEASE_MS = "SWARMRT_ZENOH_LEASE_MS"
ENV_TLS_ROOT_CA = "SWARMRT_ZENOH_TLS_ROOT_CA"
ENV_TLS_CERT = "SWARMRT_ZENOH_TLS_CERT"
ENV_TLS_KEY = "SWARMRT_ZENOH_TLS_KEY"
ENV_TLS_MTLS = "SWARMRT_ZENOH_TLS_MTLS"

MODES = ("peer", "client")

# How a peer retries a connect endpoint that is down (or went down): first after
# 250 ms, then doubling up to 1 s, forever.  Zenoh's default tops out at 4 s.
CONNECT_RETRY = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}

_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
_TLS_PROTOCOLS = ("tls", "quic")  # the links that take their certificates from transport/link/tls
_TRUE = ("1", "true", "yes")
_FALSE = ("0", "false", "no")
# option -> (flag, environment variable), for the TLS options
_TLS_FILES = {
    "tls_root_ca": ("--zenoh-tls-root-ca", ENV_TLS_ROOT_CA),
    "tls_cert": ("--zenoh-tls-cert", ENV_TLS_CERT),
    "tls_key": ("--zenoh-tls-key", ENV_TLS_KEY),
}
_OTHER_PROTOCOLS = ("unixsock-stream", "unixpipe", "vsock", "serial")
_HOST = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+)$")
_LOG_FIRST_ERRORS = 10  # handler exceptions logged with a traceback; after that one line every 100
# The largest message Zenoh reassembles for this session (bigger ones are dropped as they come in, so a
# 132 MB forgery never occupies 132 MB here); well above every frame of ours (MAX_FRAME, 64 KiB), so those
# between the two reach the adapter's own size check and are counted.
RX_MAX_MESSAGE = 16 * MAX_FRAME


# ---------------------------------------------------------------------------------------------- options


@dataclass(frozen=True)
class ZenohOptions:
    """How this process joins the Zenoh network.

    * ``mode``: ``"peer"`` talks directly to the peers it is connected to (and
      to a router if one is among ``connect``); ``"client"`` talks only through
      the router(s) in ``connect`` -- the multi-host setup.
    * ``listen``: endpoints this process accepts connections on, e.g.
      ``("tcp/127.0.0.1:7447",)``.  Empty: accept none (only connect out).
    * ``connect``: endpoints of peers or routers to connect to; a peer retries
      those that are down, a client fails to open if none answers.
    * ``scouting``: Zenoh's multicast scouting and gossip (find peers on the LAN
      by themselves).  Off by default: the topology is exactly the endpoints.
    * ``lease_ms``: a link that stays silent this long is closed, and the
      presence tokens of the process behind it vanish.  This bounds how late a
      frozen (not killed) process is reported; a killed one is reported at once.
    * ``keep_alive``: keep-alive messages sent per lease on an idle link.
    * ``tls_root_ca``: the CA certificate (a PEM file) that the certificates of
      the routers/peers this process connects to over ``tls/`` must chain to
      (and, with ``tls_mtls``, those of the processes connecting to it).
      Empty: the system's roots.
    * ``tls_cert`` / ``tls_key``: this process's certificate and private key
      (PEM files, both or neither): shown when it connects with mutual TLS, and
      used by its listener if it listens on ``tls/``.
    * ``tls_mtls``: mutual TLS: show ``tls_cert`` when connecting and demand a
      certificate signed by ``tls_root_ca`` from whoever connects.
    """

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    scouting: bool = False
    lease_ms: int = 1000
    keep_alive: int = 4
    tls_root_ca: str = ""
    tls_cert: str = ""
    tls_key: str = ""
    tls_mtls: bool = False

    def __post_init__(self) -> None:
        _check_mode(self.mode, "ZenohOptions.mode")
        for name in ("listen", "connect"):
            value = getattr(self, name)
            if not isinstance(value, tuple):
                raise UsageError(f"ZenohOptions.{name}: expected a tuple of endpoints, found {value!r}")
            for ep in value:
                _check_endpoint(ep, f"ZenohOptions.{name}", listen=name == "listen")
        _check_lease(self.lease_ms, "ZenohOptions.lease_ms")
        _check_keep_alive(self.keep_alive, self.lease_ms, "ZenohOptions.keep_alive")
        _check_client(self, "ZenohOptions.connect")
        for name in _TLS_FILES:
            value = getattr(self, name)
            if not isinstance(value, str):
                raise UsageError(f"ZenohOptions.{name}: expected a file path (str), found {value!r}")
        if not isinstance(self.tls_mtls, bool):
            raise UsageError(f"ZenohOptions.tls_mtls: expected True or False, found {self.tls_mtls!r}")
        where = {name: f"ZenohOptions.{name}" for name in (*_TLS_FILES, "tls_mtls", "listen")}
        _check_tls(lambda name: getattr(self, name), where)

    @classmethod
    def from_env(cls, env: Mapping[str, str], **overrides: Any) -> ZenohOptions:
        """Options from ``SWARMRT_ZENOH_*`` in ``env``; keyword ``overrides`` (not None) win over it.

        ``listen`` / ``connect`` overrides may be a sequence of endpoints or a
        comma-separated string.  Raises :class:`UsageError` naming the variable
        (or keyword) and the value.
        """
        unknown = sorted(set(overrides) - {f.name for f in fields(cls)})
        if unknown:
            raise UsageError(f"ZenohOptions.from_env: unknown option {unknown[0]!r}")
        given = {k: (v, k) for k, v in overrides.items() if v is not None}
        return _resolve(env, given)


def _resolve(env: Mapping[str, str], given: Mapping[str, tuple[Any, str]]) -> ZenohOptions:
    """Build options from ``given`` (value, where) first, then the environment, then the defaults."""
    kwargs: dict[str, Any] = {}
    where_connect = ENV_CONNECT

    def source(name: str, var: str) -> tuple[Any, str] | None:
        if name in given:
            return given[name]
        raw = env.get(var, "").strip()
        return (raw, var) if raw else None

    if (m := source("mode", ENV_MODE)) is not None:
        value, where = m
        kwargs["mode"] = _check_mode(value.strip().lower() if isinstance(value, str) else value, where)
    for name, var in (("listen", ENV_LISTEN), ("connect", ENV_CONNECT)):
        if (s := source(name, var)) is not None:
            value, where = s
            kwargs[name] = parse_endpoints(value, where, listen=name == "listen")
            if name == "connect":
                where_connect = where
    if (lease := source("lease_ms", ENV_LEASE_MS)) is not None:
        value, where = lease
        kwargs["lease_ms"] = _check_lease(_parse_int(value, where), where)
    for name in ("scouting", "keep_alive"):
        if name in given:
            kwargs[name] = given[name][0]
    where_tls: dict[str, str] = {"listen": ENV_LISTEN if "listen" not in given else given["listen"][1]}
    for name, (flag, var) in _TLS_FILES.items():
        if (f := source(name, var)) is not None:
            value, where = f
            kwargs[name] = _check_file(value, where)
            where_tls[name] = where
        else:
            where_tls[name] = f"{flag}/{var}"
    if (mt := source("tls_mtls", ENV_TLS_MTLS)) is not None:
        value, where = mt
        kwargs["tls_mtls"] = _parse_bool(value, where)
        where_tls["tls_mtls"] = where
    else:
        where_tls["tls_mtls"] = f"--zenoh-tls-mtls/{ENV_TLS_MTLS}"
    mode = kwargs.get("mode", ZenohOptions.mode)
    if mode == "client" and not kwargs.get("connect") and not kwargs.get("scouting", False):
        raise UsageError(
            f"{where_connect}: client mode needs the endpoint of a Zenoh router to connect to "
            f"(e.g. tcp/192.168.1.10:7447), found none"
        )
    _check_tls(lambda name: kwargs.get(name, getattr(ZenohOptions, name)), where_tls)
    return ZenohOptions(**kwargs)


def _check_tls(get: Callable[[str], Any], where: Mapping[str, str]) -> None:
    """Cert and key together; mTLS needs a root CA and a certificate; a ``tls/`` listener needs a certificate.

    ``get(option)`` is the option's value; ``where`` names each option in messages.
    """
    cert, key = get("tls_cert"), get("tls_key")
    if bool(cert) != bool(key):
        given, missing = ("tls_cert", "tls_key") if cert else ("tls_key", "tls_cert")
        what = "a certificate needs its private key" if cert else "a private key needs its certificate"
        raise UsageError(f"{where[given]}: {what} ({where[missing]}), found none")
    if get("tls_mtls"):
        if not get("tls_root_ca"):
            raise UsageError(
                f"{where['tls_mtls']}: mutual TLS needs the CA that certificates must be signed by "
                f"({where['tls_root_ca']}), found none"
            )
        if not cert:
            raise UsageError(
                f"{where['tls_mtls']}: mutual TLS needs this process's certificate and key "
                f"({where['tls_cert']}, {where['tls_key']}), found none"
            )
    tls_listen = [ep for ep in get("listen") if ep.partition("/")[0] in _TLS_PROTOCOLS]
    if tls_listen and not cert:
        raise UsageError(
            f"{where['listen']}: listening on {tls_listen[0]!r} needs this process's certificate and key "
            f"({where['tls_cert']}, {where['tls_key']}), found none"
        )


def _check_file(value: Any, where: str) -> str:
    """A readable file; returns the path as given (a str)."""
    if not isinstance(value, (str, os.PathLike)) or not os.fspath(value).strip():
        raise UsageError(f"{where}: expected a file path, found {value!r}")
    path = os.fspath(value).strip()
    if not os.path.isfile(path):
        raise UsageError(f"{where} {path!r}: no such file")
    if not os.access(path, os.R_OK):
        raise UsageError(f"{where} {path!r}: permission denied")
    return str(path)


def _parse_bool(value: Any, where: str) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    raise UsageError(f"{where}: expected 1, true, yes, 0, false or no, found {value!r}")


def _check_mode(value: Any, where: str) -> str:
    if value not in MODES:
        raise UsageError(f"{where}: expected one of {', '.join(MODES)}, found {value!r}")
    return str(value)


def _parse_int(value: Any, where: str) -> int:
    if isinstance(value, bool):
        raise UsageError(f"{where}: expected a whole number of milliseconds, found {value!r}")
    if isinstance(value, int):
        return value
    try:
        return int(str(value).strip())
    except ValueError:
        raise UsageError(f"{where}: expected a whole number of milliseconds, found {value!r}") from None


def _check_lease(lease_ms: Any, where: str) -> int:
    if isinstance(lease_ms, bool) or not isinstance(lease_ms, int) or lease_ms < 100:
        raise UsageError(f"{where}: expected a lease of at least 100 ms, found {lease_ms!r}")
    return lease_ms


def _check_keep_alive(keep_alive: Any, lease_ms: int, where: str) -> None:
    if isinstance(keep_alive, bool) or not isinstance(keep_alive, int) or not 1 <= keep_alive <= lease_ms:
        raise UsageError(f"{where}: expected 1..{lease_ms} keep-alives per lease, found {keep_alive!r}")


def _check_client(opts: ZenohOptions, where: str) -> None:
    if opts.mode == "client" and not opts.connect and not opts.scouting:
        raise UsageError(f"{where}: client mode needs the endpoint of a Zenoh router to connect to, found none")


def parse_endpoints(value: Any, where: str, *, listen: bool) -> tuple[str, ...]:
    items: list[Any]
    if isinstance(value, str):
        items = [part.strip() for part in value.split(",")]
        items = [part for part in items if part]
    elif isinstance(value, Sequence):
        items = list(value)
    else:
        raise UsageError(f"{where}: expected comma-separated endpoints like tcp/127.0.0.1:7447, found {value!r}")
    return tuple(_check_endpoint(ep, where, listen=listen) for ep in items)


def _check_endpoint(ep: Any, where: str, *, listen: bool) -> str:
    """``<proto>/<address>[?metadata][#config]``; for IP protocols the address is ``host:port``."""
    example = "expected <protocol>/<host>:<port> like tcp/127.0.0.1:7447"
    if not isinstance(ep, str) or "/" not in ep:
        raise UsageError(f"{where}: malformed endpoint {ep!r} ({example})")
    proto, _, rest = ep.partition("/")
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    if proto in _OTHER_PROTOCOLS:
        if not address:
            raise UsageError(f"{where}: malformed endpoint {ep!r} (no address after {proto}/)")
        return ep
    if proto not in _IP_PROTOCOLS:
        known = ", ".join(_IP_PROTOCOLS + _OTHER_PROTOCOLS)
        raise UsageError(f"{where}: malformed endpoint {ep!r} (unknown protocol {proto!r}; known: {known})")
    host, sep, port = address.rpartition(":")
    if not sep or not _HOST.match(host) or not port.isdigit():
        raise UsageError(f"{where}: malformed endpoint {ep!r} ({example})")
    low = 0 if listen else 1
    if not low <= int(port) <= 65535:
        raise UsageError(f"{where}: endpoint {ep!r} has port {int(port)}, expected {low}..65535")
    return ep


def add_cli_flags(parser: argparse.ArgumentParser) -> None:
    """Add ``--zenoh-mode``, ``--zenoh-connect``, ``--zenoh-listen``, ``--zenoh-lease-ms`` and the
    ``--zenoh-tls-*`` flags (they win over env), ``--zenoh-tls-dir``/``--zenoh-tls-name`` included."""
    group = parser.add_argument_group("zenoh", "how this process joins the Zenoh network (default: env, then peer)")
    group.add_argument("--zenoh-mode", metavar="MODE", help=f"peer or client (env {ENV_MODE})")
    group.add_argument(
        "--zenoh-connect", metavar="ENDPOINTS", help=f"comma-separated, e.g. tcp/10.0.0.1:7447 (env {ENV_CONNECT})"
    )
    group.add_argument(
        "--zenoh-listen", metavar="ENDPOINTS", help=f"comma-separated, e.g. tcp/127.0.0.1:7447 (env {ENV_LISTEN})"
    )
    group.add_argument("--zenoh-lease-ms", metavar="MS", help=f"link lease in ms (env {ENV_LEASE_MS}; default 1000)")
    group.add_argument(
        "--zenoh-tls-root-ca",
        metavar="FILE",
        help=f"CA certificate the router's (and, with mTLS, peers') certificates chain to (env {ENV_TLS_ROOT_CA})",
    )
    group.add_argument(
        "--zenoh-tls-cert", metavar="FILE", help=f"this process's TLS certificate, with its key (env {ENV_TLS_CERT})"
    )
    group.add_argument("--zenoh-tls-key", metavar="FILE", help=f"this process's TLS private key (env {ENV_TLS_KEY})")
    group.add_argument(
        "--zenoh-tls-mtls",
        action="store_true",
        default=None,
        help=f"mutual TLS: show --zenoh-tls-cert to the router (env {ENV_TLS_MTLS}=1)",
    )
    group.add_argument(
        "--zenoh-tls-dir",
        metavar="DIR",
        help="TLS from a directory of `swarmrt certs`: trust DIR/ca.crt, show DIR/NAME.crt (listen and connect), "
        "mutual TLS; every endpoint must then be tls/",
    )
    group.add_argument(
        "--zenoh-tls-name",
        metavar="NAME",
        help="with --zenoh-tls-dir: whose certificate (default: this process's name, e.g. robot-0, supervisor)",
    )


def options_from_args(args: argparse.Namespace, env: Mapping[str, str], tls_name: str = "") -> ZenohOptions:
    """Options from the flags of :func:`add_cli_flags`, falling back to ``env`` per option.

    ``tls_name`` is this process's certificate name in a ``--zenoh-tls-dir`` (``--zenoh-tls-name`` wins).
    """
    given: dict[str, tuple[Any, str]] = {}
    for name, flag in (
        ("mode", "--zenoh-mode"),
        ("connect", "--zenoh-connect"),
        ("listen", "--zenoh-listen"),
        ("lease_ms", "--zenoh-lease-ms"),
        ("tls_root_ca", "--zenoh-tls-root-ca"),
        ("tls_cert", "--zenoh-tls-cert"),
        ("tls_key", "--zenoh-tls-key"),
        ("tls_mtls", "--zenoh-tls-mtls"),
    ):
        value = getattr(args, "zenoh_" + name, None)
        if value is not None:
            given[name] = (value, flag)
    tls_dir = getattr(args, "zenoh_tls_dir", None)
    if tls_dir is None:
        if getattr(args, "zenoh_tls_name", None) is not None:
            raise UsageError("--zenoh-tls-name: only means something with --zenoh-tls-dir DIR")
        return _resolve(env, given)
    name = getattr(args, "zenoh_tls_name", None) or tls_name
    for opt, value in tls_dir_options(tls_dir, name).items():
        given.setdefault(opt, (value, f"--zenoh-tls-dir {tls_dir}"))
    opts = _resolve(env, given)
    plain = [ep for ep in (*opts.listen, *opts.connect) if ep.partition("/")[0] not in _TLS_PROTOCOLS]
    if plain:
        raise UsageError(
            f"--zenoh-tls-dir {tls_dir}: endpoint {plain[0]!r} is not tls/ (nor quic/): its frames would go "
            f"unencrypted, readable by any process that connects; use tls/{plain[0].partition('/')[2]}"
        )
    return opts


def tls_dir_options(tls_dir: str, name: str, where: str = "--zenoh-tls-dir") -> dict[str, Any]:
    """The TLS options a directory made by ``swarmrt certs`` gives process ``name``: its CA, cert, key; mTLS.

    A missing file is a :class:`UsageError` that names it, ``where`` the directory came from, and
    the ``swarmrt certs`` command that makes it.
    """
    if not name:
        raise UsageError(
            f"{where} {tls_dir}: this program has no certificate name of its own; "
            "add --zenoh-tls-name NAME (NAME.crt and NAME.key in the directory)"
        )
    if not os.path.isdir(tls_dir):
        raise UsageError(f"{where} {tls_dir!r}: no such directory (make one with swarmrt certs --out DIR)")
    files = {"tls_root_ca": "ca.crt", "tls_cert": f"{name}.crt", "tls_key": f"{name}.key"}
    for file in files.values():
        if not os.path.isfile(os.path.join(tls_dir, file)):
            raise UsageError(
                f"{where} {tls_dir}: no {file} there; make it with: swarmrt certs --out {tls_dir} --hosts {name}"
            )
    options: dict[str, Any] = {opt: os.path.abspath(os.path.join(tls_dir, f)) for opt, f in files.items()}
    options["tls_mtls"] = True
    return options


# ---------------------------------------------------------------------------------------------- config


def zenoh_config(opts: ZenohOptions) -> zenoh.Config:
    """The Zenoh session config for ``opts`` (json5 keys of Zenoh 1.x)."""
    config = zenoh.Config()
    entries: list[tuple[str, Any]] = [
        ("mode", opts.mode),
        ("listen/endpoints", list(opts.listen)),
        ("connect/endpoints", list(opts.connect)),
        ("connect/retry", CONNECT_RETRY),
        ("transport/link/tx/lease", opts.lease_ms),
        ("transport/link/tx/keep_alive", opts.keep_alive),
    ]
    if not opts.scouting:
        entries += [("scouting/multicast/enabled", False), ("scouting/gossip/enabled", False)]
    entries += tls_entries(opts)
    entries.append(("transport/link/rx/max_message_size", RX_MAX_MESSAGE))
    for key, value in entries:
        try:
            config.insert_json5(key, json.dumps(value))
        except zenoh.ZError as exc:
            raise UsageError(f"zenoh config {key}={value!r}: {zenoh_message(exc)}") from None
    return config


def tls_entries(opts: ZenohOptions) -> list[tuple[str, Any]]:
    """The ``transport/link/tls/...`` json5 entries for ``opts`` (none without TLS options).

    The certificate and key are the connect certificate (shown with mTLS) and, if
    the process listens on ``tls/``, the listen certificate.  Paths are checked
    (a readable file, else :class:`UsageError` naming the option) and made absolute.
    (``swarmrt.runtime.router.tls_config_entries`` builds the same keys; it is not used
    here because ``swarmrt.runtime.router`` imports this module.)
    """
    entries: list[tuple[str, Any]] = []

    def path(name: str) -> str:
        return os.path.abspath(_check_file(getattr(opts, name), f"ZenohOptions.{name}"))

    if opts.tls_root_ca:
        entries.append(("transport/link/tls/root_ca_certificate", path("tls_root_ca")))
        # Zenoh's default, stated: a peer's certificate must name the host connected to (the
        # certificates of ``swarmrt certs`` name localhost and 127.0.0.1 besides their host)
        entries.append(("transport/link/tls/verify_name_on_connect", True))
    if opts.tls_cert and opts.tls_key:
        cert, key = path("tls_cert"), path("tls_key")
        roles = ["connect"]
        if any(ep.partition("/")[0] in _TLS_PROTOCOLS for ep in opts.listen):
            roles.insert(0, "listen")
        for role in roles:
            entries.append((f"transport/link/tls/{role}_certificate", cert))
            entries.append((f"transport/link/tls/{role}_private_key", key))
    if opts.tls_mtls:
        entries.append(("transport/link/tls/enable_mtls", True))
    return entries


def zenoh_message(exc: BaseException) -> str:
    """Zenoh's error text without the source locations of its Rust code."""
    text = re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(exc))
    return text.strip().strip("'\"")


# ---------------------------------------------------------------------------------------------- helpers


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


# ---------------------------------------------------------------------------------------------- adapter


_SWARM_ID = re.compile(r"^[A-Za-z0-9_.-]+$")
_RELIABLE = {"reliability": zenoh.Reliability.RELIABLE, "congestion_control": zenoh.CongestionControl.BLOCK}
_BEST_EFFORT = {"reliability": zenoh.Reliability.BEST_EFFORT, "congestion_control": zenoh.CongestionControl.DROP}


class ZenohTransport:
    """A :class:`~swarmrt.core.transport.Transport` on one Zenoh session, under the prefix ``swarm/<id>/``.

    ``publish`` is meant for one thread (the event loop); handlers are called on
    Zenoh's threads.  After :meth:`close`, publishing is a silent no-op (like
    the in-memory adapter) and no handler is called any more.
    """

    def __init__(self, swarm: str, opts: ZenohOptions, *, max_payload: int = MAX_FRAME) -> None:
        if not isinstance(swarm, str) or not _SWARM_ID.match(swarm):
            raise UsageError(f"swarm id: expected letters, digits, '_', '-' or '.', found {swarm!r}")
        if isinstance(max_payload, bool) or not isinstance(max_payload, int) or max_payload < 1:
            raise UsageError(f"max_payload: expected a number of bytes >= 1, found {max_payload!r}")
        self.swarm = swarm
        self.opts = opts
        self.prefix = f"swarm/{swarm}/"
        self.max_payload = max_payload
        self.handler_errors = 0
        self.oversize = 0  # samples rejected by their length, before any copy
        self.oversize_bytes = 0  # their total length
        self._ratelog = RateLog(log)
        self._closed = False
        self._lock = threading.Lock()  # guards the declarations below, never held while calling a handler
        self._errors_lock = threading.Lock()
        self._publishers: dict[tuple[str, bool], Any] = {}  # (relative key, best effort?) -> zenoh.Publisher
        self._subscribers: list[Any] = []
        self._tokens: list[Any] = []
        self._session = _open_session(opts)
        atexit.register(self.close)

    # -- port ------------------------------------------------------------------------------------------

    def publish(self, key: str, payload: bytes) -> None:
        """Put ``payload`` on ``key`` reliably and in order (blocks while the link is congested)."""
        self._put(key, payload, best_effort=False)

    def publish_best_effort(self, key: str, payload: bytes) -> None:
        """Put ``payload`` on ``key`` best effort: dropped rather than waited for under congestion."""
        self._put(key, payload, best_effort=True)

    def subscribe(self, keyexpr: str, handler: SampleHandler, *, remote_only: bool = False) -> None:
        """Call ``handler(relative key, payload)`` for every sample matching ``keyexpr``."""
        prefix_len = len(self.prefix)

        def on_sample(sample: Any) -> None:
            try:
                if self._closed or sample.kind != zenoh.SampleKind.PUT:
                    return
                key = str(sample.key_expr)[prefix_len:]
                payload = sample.payload
                size = len(payload)  # ZBytes knows its length without being copied
                if size > self.max_payload:
                    self._reject_oversize(key, size)
                    return
                data = payload.to_bytes()
            except Exception:
                self._error(handler, "?")
                return
            self._call(handler, key, data)

        origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        self._declare(
            self._subscribers,
            lambda s: s.declare_subscriber(self.prefix + keyexpr, on_sample, allowed_origin=origin),
        )

    def declare_presence(self, key: str) -> None:
        """Hold a liveliness token on ``key`` until :meth:`close` or this process dies."""
        self._declare(self._tokens, lambda s: s.liveliness().declare_token(self.prefix + key))

    def watch_presence(self, keyexpr: str, handler: PresenceHandler) -> None:
        """Call ``handler(relative key, alive)`` for tokens matching ``keyexpr``, those alive already included."""
        prefix_len = len(self.prefix)

        def on_sample(sample: Any) -> None:
            try:
                if self._closed:
                    return
                key = str(sample.key_expr)[prefix_len:]
                alive = sample.kind == zenoh.SampleKind.PUT
            except Exception:
                self._error(handler, "?")
                return
            self._call(handler, key, alive)

        self._declare(
            self._subscribers,
            lambda s: s.liveliness().declare_subscriber(self.prefix + keyexpr, on_sample, history=True),
        )

    def close(self) -> None:
        """Withdraw the tokens, undeclare everything and close the session.  Idempotent, any thread."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            entities = [*self._tokens, *self._subscribers, *self._publishers.values()]
            self._tokens.clear()
            self._subscribers.clear()
            self._publishers.clear()
        for entity in entities:
            try:
                entity.undeclare()
            except zenoh.ZError as exc:  # the session may already be gone; closing it is what matters
                log.debug("undeclare failed: %s", zenoh_message(exc))
        try:
            self._session.close()
        except zenoh.ZError as exc:
            log.debug("session close failed: %s", zenoh_message(exc))
        atexit.unregister(self.close)

    # -- extras ----------------------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._closed

    def peers(self) -> list[str]:
        """Zenoh ids of the peers and routers this session is connected to now (diagnostics)."""
        if self._closed:
            return []
        info = self._session.info
        return [str(z) for z in [*info.peers_zid(), *info.routers_zid()]]

    def __enter__(self) -> ZenohTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"ZenohTransport(swarm={self.swarm!r}, mode={self.opts.mode!r}, {state})"

    # -- internals -------------------------------------------------------------------------------------

    def _put(self, key: str, payload: bytes, *, best_effort: bool) -> None:
        with self._lock:
            if self._closed:
                return
            pub = self._publishers.get((key, best_effort))
            if pub is None:
                qos = _BEST_EFFORT if best_effort else _RELIABLE
                pub = self._session.declare_publisher(self.prefix + key, **qos)
                self._publishers[(key, best_effort)] = pub
        try:
            pub.put(payload)  # outside the lock: BLOCK may wait, and close() must not wait for it
        except zenoh.ZError:
            if not self._closed:
                raise

    def _declare(self, into: list[Any], make: Callable[[Any], Any]) -> None:
        with self._lock:
            if self._closed:
                raise RuntimeError(f"{self!r}: cannot declare on a closed transport")
            into.append(make(self._session))

    def _call(self, handler: Callable[[str, Any], None], key: str, arg: Any) -> None:
        try:
            handler(key, arg)
        except Exception:
            self._error(handler, key)

    def _error(self, handler: Callable[[str, Any], None], key: str) -> None:
        """Count and log the exception being handled (called from an ``except`` block)."""
        with self._errors_lock:
            self.handler_errors += 1
            n = self.handler_errors
        if n <= _LOG_FIRST_ERRORS:
            log.exception("swarm %s: handler %r raised on %s", self.swarm, handler, key[:120])
        elif n % 100 == 0:
            log.error("swarm %s: %d handler exceptions so far (latest on %s)", self.swarm, n, key[:120])

    def _reject_oversize(self, key: str, size: int) -> None:
        with self._errors_lock:  # Zenoh calls from several threads; the rate log counts too
            self.oversize += 1
            self.oversize_bytes += size
            self._ratelog.warning(
                "oversize",
                "swarm %s: rejected a %d-byte sample on %s unread: more than %d bytes",
                self.swarm,
                size,
                key[:120],
                self.max_payload,
            )


def _open_session(opts: ZenohOptions) -> Any:
    config = zenoh_config(opts)
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        text = zenoh_message(exc)
        for ep in opts.listen:
            if ep in text or ep.split("?")[0].split("#")[0] in text:
                reason = "address already in use" if "in use" in text else text
                raise UsageError(f"zenoh listen endpoint {ep!r}: cannot listen: {reason}") from None
        if opts.mode == "client":
            hint = "is zenohd running there?"
            if any(ep.partition("/")[0] in _TLS_PROTOCOLS for ep in opts.connect):
                hint += " does the TLS root CA sign its certificate" + (", and it ours?" if opts.tls_mtls else "?")
            raise UsageError(
                f"zenoh connect endpoints {list(opts.connect)!r}: cannot reach a Zenoh router ({hint}): {text}"
            ) from None
        raise UsageError(
            f"zenoh session (mode {opts.mode}, listen {list(opts.listen)}, connect {list(opts.connect)}): "
            f"cannot open: {text}"
        ) from None
