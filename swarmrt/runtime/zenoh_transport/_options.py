"""How a process joins the Zenoh network: :class:`ZenohOptions`, from the environment and the command line.

Every mistake is a :class:`~swarmrt.core.errors.UsageError` naming the variable, flag or keyword and the value.
"""

from __future__ import annotations

import argparse
import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

from swarmrt.core.errors import UsageError

__all__ = [
    "ENV_CONNECT",
    "ENV_LEASE_MS",
    "ENV_LISTEN",
    "ENV_MODE",
    "ENV_TLS_CERT",
    "ENV_TLS_KEY",
    "ENV_TLS_MTLS",
    "ENV_TLS_ROOT_CA",
    "MODES",
    "TLS_PROTOCOLS",
    "ZenohOptions",
    "add_cli_flags",
    "check_file",
    "options_from_args",
    "parse_endpoints",
    "tls_dir_options",
]


ENV_MODE = "SWARMRT_ZENOH_MODE"
ENV_CONNECT = "SWARMRT_ZENOH_CONNECT"
ENV_LISTEN = "SWARMRT_ZENOH_LISTEN"
ENV_LEASE_MS = "SWARMRT_ZENOH_LEASE_MS"
ENV_TLS_ROOT_CA = "SWARMRT_ZENOH_TLS_ROOT_CA"
ENV_TLS_CERT = "SWARMRT_ZENOH_TLS_CERT"
ENV_TLS_KEY = "SWARMRT_ZENOH_TLS_KEY"
ENV_TLS_MTLS = "SWARMRT_ZENOH_TLS_MTLS"

MODES = ("peer", "client")

_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
TLS_PROTOCOLS = ("tls", "quic")  # the links that take their certificates from transport/link/tls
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
            kwargs[name] = check_file(value, where)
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
    tls_listen = [ep for ep in get("listen") if ep.partition("/")[0] in TLS_PROTOCOLS]
    if tls_listen and not cert:
        raise UsageError(
            f"{where['listen']}: listening on {tls_listen[0]!r} needs this process's certificate and key "
            f"({where['tls_cert']}, {where['tls_key']}), found none"
        )


def check_file(value: Any, where: str) -> str:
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
    """Endpoints from a comma-separated str or a sequence, each checked; ``where`` names the source in errors.

    A ``listen`` endpoint may have port 0 (any free port); a connect endpoint may not.
    """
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
    plain = [ep for ep in (*opts.listen, *opts.connect) if ep.partition("/")[0] not in TLS_PROTOCOLS]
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
