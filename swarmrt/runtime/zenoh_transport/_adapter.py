"""The adapter itself: :class:`ZenohTransport`, the transport port on one Zenoh session.

Publishing (a publisher per key, reliable or best effort), subscriptions and liveliness (presence),
each handler guarded so that nothing it raises reaches Zenoh; see :mod:`swarmrt.runtime.zenoh_transport`.
"""

from __future__ import annotations

import atexit
import logging
import re
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from swarmrt.core.errors import UsageError
from swarmrt.core.ratelog import RateLog
from swarmrt.core.transport import PresenceHandler, SampleHandler
from swarmrt.runtime.zenoh_transport._options import ZenohOptions
from swarmrt.runtime.zenoh_transport._session import open_session, zenoh_message
from swarmrt.wire import MAX_FRAME

__all__ = [
    "ZenohTransport",
]


# named for the package, the adapter's public module: the name log configurations (and the tests) use
log = logging.getLogger("swarmrt.runtime.zenoh_transport")

_LOG_FIRST_ERRORS = 10  # handler exceptions logged with a traceback; after that one line every 100

_SWARM_ID = re.compile(r"^[A-Za-z0-9_.-]+$")
_RELIABLE = {"reliability": zenoh.Reliability.RELIABLE, "congestion_control": zenoh.CongestionControl.BLOCK}
_BEST_EFFORT = {"reliability": zenoh.Reliability.BEST_EFFORT, "congestion_control": zenoh.CongestionControl.DROP}


class ZenohTransport:
    """A :class:`~swarmrt.core.transport.Transport` on one Zenoh session, under the prefix ``swarm/<id>/``.

    ``publish`` is meant for one thread (the event loop); handlers are called on
    Zenoh's threads.  After :meth:`close`, publishing is a silent no-op (like
    the in-memory adapter) and no handler is called any more.

    ``swarm`` is the swarm id (letters, digits, ``_``, ``-`` and ``.``), ``opts`` how the session
    joins the network (the session opens here, in this process); a sample longer than
    ``max_payload`` bytes is dropped unread and counted in :attr:`oversize`.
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
        self._session = open_session(opts)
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

    def heard(self, key: str) -> bool:
        """True: a subscriber anywhere on the network may join at any moment (a robot process builds every beat)."""
        return True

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
        """Whether :meth:`close` has been called."""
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
