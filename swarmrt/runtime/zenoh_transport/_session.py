"""The Zenoh session of a process: its config from :class:`ZenohOptions`, and opening it with errors in words."""

from __future__ import annotations

import json
import os
import re
from typing import Any

import zenoh

from swarmrt.core.errors import UsageError
from swarmrt.runtime.zenoh_transport._options import TLS_PROTOCOLS, ZenohOptions, check_file
from swarmrt.runtime.zenoh_transport._refusal import why_refused
from swarmrt.wire import MAX_FRAME

__all__ = [
    "CONNECT_RETRY",
    "RX_MAX_MESSAGE",
    "open_session",
    "tls_entries",
    "zenoh_config",
    "zenoh_message",
]


# How a peer retries a connect endpoint that is down (or went down): first after
# 250 ms, then doubling up to 1 s, forever.  Zenoh's default tops out at 4 s.
CONNECT_RETRY = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}

# The largest message Zenoh reassembles for this session (bigger ones are dropped as they come in, so a
# 132 MB forgery never occupies 132 MB here); well above every frame of ours (MAX_FRAME, 64 KiB), so those
# between the two reach the adapter's own size check and are counted.
RX_MAX_MESSAGE = 16 * MAX_FRAME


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
        return os.path.abspath(check_file(getattr(opts, name), f"ZenohOptions.{name}"))

    if opts.tls_root_ca:
        entries.append(("transport/link/tls/root_ca_certificate", path("tls_root_ca")))
        # Zenoh's default, stated: a peer's certificate must name the host connected to (the
        # certificates of ``swarmrt certs`` name localhost and 127.0.0.1 besides their host)
        entries.append(("transport/link/tls/verify_name_on_connect", True))
    if opts.tls_cert and opts.tls_key:
        cert, key = path("tls_cert"), path("tls_key")
        roles = ["connect"]
        if any(ep.partition("/")[0] in TLS_PROTOCOLS for ep in opts.listen):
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


def open_session(opts: ZenohOptions) -> Any:
    """A Zenoh session opened with :func:`zenoh_config` of ``opts``; a failure is a :class:`UsageError` in words.

    The words name a listen endpoint that cannot be bound, or the router a client cannot reach
    and why (:func:`~swarmrt.runtime.zenoh_transport._refusal.why_refused`: nothing listens, a
    certificate refused, and whose), or else the whole configuration.
    """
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
            # Zenoh says only "Unable to connect": probe each endpoint to name what was refused and why
            for ep in opts.connect:
                why = why_refused(
                    ep, root_ca=opts.tls_root_ca, cert=opts.tls_cert, key=opts.tls_key, mtls=opts.tls_mtls
                )
                if why is not None:
                    raise UsageError(f"zenoh connect endpoint {ep!r}: cannot open a session: {why}") from None
            raise UsageError(
                f"zenoh connect endpoints {list(opts.connect)!r}: cannot open a session with a Zenoh router "
                f"(it listens and the TLS handshake passes, if any): {text}"
            ) from None
        raise UsageError(
            f"zenoh session (mode {opts.mode}, listen {list(opts.listen)}, connect {list(opts.connect)}): "
            f"cannot open: {text}"
        ) from None
