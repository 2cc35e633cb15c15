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

The modules (private; this package names the API):

* ``_options`` -- :class:`ZenohOptions` and how they come from the environment and the flags;
* ``_session`` -- the Zenoh config of the options, and opening the session;
* ``_refusal`` -- why a client's session did not open: its router's endpoint probed, in one sentence;
* ``_mesh``    -- loopback topologies: free ports, a full mesh of peers;
* ``_adapter`` -- :class:`ZenohTransport`: publishing, subscriptions and presence.
"""

from __future__ import annotations

from swarmrt.runtime.zenoh_transport._adapter import ZenohTransport
from swarmrt.runtime.zenoh_transport._mesh import free_tcp_ports, mesh
from swarmrt.runtime.zenoh_transport._options import (
    ENV_CONNECT,
    ENV_LEASE_MS,
    ENV_LISTEN,
    ENV_MODE,
    ENV_TLS_CERT,
    ENV_TLS_KEY,
    ENV_TLS_MTLS,
    ENV_TLS_ROOT_CA,
    MODES,
    ZenohOptions,
    add_cli_flags,
    options_from_args,
    parse_endpoints,
    tls_dir_options,
)
from swarmrt.runtime.zenoh_transport._session import (
    CONNECT_RETRY,
    RX_MAX_MESSAGE,
    tls_entries,
    zenoh_config,
    zenoh_message,
)

__all__ = [
    "CONNECT_RETRY",
    "ENV_CONNECT",
    "ENV_LEASE_MS",
    "ENV_LISTEN",
    "ENV_MODE",
    "ENV_TLS_CERT",
    "ENV_TLS_KEY",
    "ENV_TLS_MTLS",
    "ENV_TLS_ROOT_CA",
    "MODES",
    "RX_MAX_MESSAGE",
    "ZenohOptions",
    "ZenohTransport",
    "add_cli_flags",
    "free_tcp_ports",
    "mesh",
    "options_from_args",
    "parse_endpoints",
    "tls_dir_options",
    "tls_entries",
    "zenoh_config",
    "zenoh_message",
]
