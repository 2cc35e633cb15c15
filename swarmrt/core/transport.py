"""The transport port, its key-expression layout, and the in-memory adapter.

Every process of a swarm talks through a :class:`Transport`.  Keys are relative
to the swarm's prefix ``swarm/<id>/``; the adapter adds the prefix, so two
swarms on one bus never see each other's traffic.

Key-expression layout (relative to ``swarm/<id>/``)

==========================  ===========================================================
``msg/<n>``                 protocol messages to robot n (sealed envelopes, RELIABLE, BLOCK)
``bcast``                   protocol messages to every robot (sealed envelopes, RELIABLE, BLOCK)
``robot/<n>/state``         robot n's FSM transitions and CLOCK pulses (sealed envelopes), for the supervisor
``robot/<n>/alive``         robot n's liveliness token (presence: counted only with n's sealed frames, see
                            :mod:`swarmrt.runtime.presence`)
``robot/<n>/stats``         robot n's heartbeat, about once a second: counters, per-link delivery, faults in force
``supervisor/alive``        the supervisor's liveliness token
``verdict``                 the supervisor's verdicts (sealed envelopes)
``fault/net``               network and clock faults for the robots' substrate layer (sealed FAULT envelopes)
``fault/world``             faults for the world server (``pause``)
``world/...``               the world server (issue: the world)
==========================  ===========================================================

Handlers may be called on any thread (Zenoh calls them on its own); they must
not block and must not call back into the transport -- hand the payload to an
event loop (:meth:`swarmrt.core.clock.WallClock.post`) and return.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Protocol

__all__ = [
    "MemoryBus",
    "MemoryTransport",
    "PresenceHandler",
    "SampleHandler",
    "Transport",
    "keyexpr_matches",
    "keys",
    "parse_robot_id",
]

KEY_MAX = 256  # the longest relative key worth parsing (ours are under 20 characters)
ROBOT_ID_DIGITS = 6  # a robot id in a key has at most this many digits
_ROBOT_SUFFIXES = frozenset({"alive", "state", "stats"})

SampleHandler = Callable[[str, bytes], None]  # (relative key, payload)


def parse_robot_id(text: str, robots: int | None = None) -> int | None:
    """``text`` as a robot id, or None: 1..ROBOT_ID_DIGITS ASCII digits, no leading zero, below ``robots``.

    The one parser of robot ids found in keys (which anyone on the bus may choose); it never raises.
    """
    if not isinstance(text, str) or not 0 < len(text) <= ROBOT_ID_DIGITS:
        return None
    if not (text.isascii() and text.isdigit()) or (text[0] == "0" and text != "0"):
        return None
    n = int(text)
    if robots is not None and not n < robots:
        return None
    return n


PresenceHandler = Callable[[str, bool], None]  # (relative key of the token, alive?)


class keys:  # a namespace of key builders
    """The layout above, as functions (relative keys)."""

    BCAST = "bcast"
    VERDICT = "verdict"
    SUPERVISOR_ALIVE = "supervisor/alive"
    ALL_STATES = "robot/*/state"
    ALL_ALIVE = "robot/*/alive"
    ALL_MSG = "msg/*"
    ALL_STATS = "robot/*/stats"
    FAULT_NET = "fault/net"
    FAULT_WORLD = "fault/world"

    @staticmethod
    def msg(robot: int) -> str:
        """The key of ``robot``'s inbox: the consensus and channel messages addressed to it."""
        return f"msg/{robot}"

    @staticmethod
    def state(robot: int) -> str:
        """The key on which ``robot`` publishes its transitions (and its clock watermarks)."""
        return f"robot/{robot}/state"

    @staticmethod
    def alive(robot: int) -> str:
        """The key of ``robot``'s presence token."""
        return f"robot/{robot}/alive"

    @staticmethod
    def stats(robot: int) -> str:
        """The key on which ``robot`` publishes its heartbeat (its counters, links and faults)."""
        return f"robot/{robot}/stats"

    @staticmethod
    def robot_of(key: str, robots: int | None = None) -> int | None:
        """The robot number in ``robot/<n>/alive|state|stats`` or ``msg/<n>``, else None.

        Strict, because keys come from anyone on the Zenoh network: exactly those layouts
        (no extra chunk), ``n`` in ASCII digits without a leading zero (``"0"`` itself
        excepted), at most :data:`ROBOT_ID_DIGITS` of them, and below ``robots`` when given.
        ``str.isdigit`` alone would let ``"²"`` through to an ``int()`` that raises.
        """
        if not isinstance(key, str) or len(key) > KEY_MAX:
            return None
        parts = key.split("/", 3)
        if len(parts) == 3 and parts[0] == "robot" and parts[2] in _ROBOT_SUFFIXES:
            return parse_robot_id(parts[1], robots)
        if len(parts) == 2 and parts[0] == "msg":
            return parse_robot_id(parts[1], robots)
        return None


class Transport(Protocol):
    """Publish/subscribe plus presence, on keys relative to the swarm's prefix."""

    def publish(self, key: str, payload: bytes) -> None:
        """Send ``payload`` on ``key``.  Reliable and in order per publisher (it may block under congestion)."""
        ...

    def subscribe(self, keyexpr: str, handler: SampleHandler, *, remote_only: bool = False) -> None:
        """Call ``handler(key, payload)`` for every sample on keys matching ``keyexpr`` (``*``, ``**``).

        ``remote_only``: not for what this endpoint publishes itself (a robot need not open its own broadcasts).
        """
        ...

    def heard(self, key: str) -> bool:
        """Whether a publication on ``key`` could reach a subscriber now; an adapter that cannot tell says True.

        A publisher may skip building what no one would receive (the heartbeat of a robot whose
        peers do not listen to heartbeats, in the simulator).
        """
        ...

    def declare_presence(self, key: str) -> None:
        """Announce this process alive at ``key`` until :meth:`close` (or its death)."""
        ...

    def watch_presence(self, keyexpr: str, handler: PresenceHandler) -> None:
        """Call ``handler(key, alive)`` for presence tokens matching ``keyexpr``, those already alive included."""
        ...

    def close(self) -> None:
        """Withdraw presence and release the session.  Idempotent."""
        ...


@functools.lru_cache(maxsize=4096)
def keyexpr_matches(expr: str, key: str) -> bool:
    """Zenoh's matching for the wildcards we use: ``*`` one chunk, ``**`` zero or more chunks (memoised)."""
    return _match(expr.split("/"), key.split("/"))


def _match(e: list[str], k: list[str]) -> bool:
    if not e:
        return not k
    head = e[0]
    if head == "**":
        return any(_match(e[1:], k[i:]) for i in range(len(k) + 1))
    if not k:
        return False
    if head == "*" or head == k[0]:
        return _match(e[1:], k[1:])
    return False


_Sub = tuple["MemoryTransport", str, SampleHandler, bool]  # (endpoint, full key expression, handler, remote_only)


class MemoryBus:
    """One in-process bus shared by :class:`MemoryTransport` endpoints (tests and the simulator).

    Delivery is synchronous and in publish order; with handlers that post to a
    :class:`swarmrt.core.clock.VirtualClock` loop a run is fully deterministic.
    """

    def __init__(self) -> None:
        # subscriptions in subscription order (the order handlers are called in); exact key expressions by key,
        # wildcard ones apart, so that a publish costs its receivers, not a scan of every subscription
        # (a swarm of k holds about 4k, nearly all exact: its robots' inboxes)
        self._exact: dict[str, list[tuple[int, _Sub]]] = {}
        self._wild: list[tuple[int, _Sub]] = []
        self._order = 0
        self._routes: dict[str, tuple[_Sub, ...]] = {}  # key -> its subscriptions, in order (closed ones included)
        self._watchers: list[tuple[MemoryTransport, str, PresenceHandler]] = []
        self._tokens: dict[str, int] = {}  # key -> how many endpoints hold it
        self.published = 0

    def _subscribe(self, sub: _Sub) -> None:
        self._order += 1
        expr = sub[1]
        if "*" in expr:
            self._wild.append((self._order, sub))
            self._routes.clear()
        else:
            self._exact.setdefault(expr, []).append((self._order, sub))
            self._routes.pop(expr, None)

    def _route(self, full_key: str) -> tuple[_Sub, ...]:
        route = self._routes.get(full_key)
        if route is None:
            found = [*self._exact.get(full_key, ()), *(w for w in self._wild if keyexpr_matches(w[1][1], full_key))]
            route = self._routes[full_key] = tuple(sub for _, sub in sorted(found, key=lambda x: x[0]))
        return route

    def _heard(self, origin: MemoryTransport, full_key: str) -> bool:
        return any(not t.closed and not (remote_only and t is origin) for t, _, _, remote_only in self._route(full_key))

    def _publish(self, origin: MemoryTransport, full_key: str, payload: bytes) -> None:
        self.published += 1
        for t, _, handler, remote_only in self._route(full_key):  # a snapshot: what subscribes meanwhile waits
            if t.closed or (remote_only and t is origin):
                continue
            handler(t.relative(full_key), payload)

    def _presence(self, full_key: str, alive: bool) -> None:
        n = self._tokens.get(full_key, 0) + (1 if alive else -1)
        if n > 0:
            self._tokens[full_key] = n
        else:
            self._tokens.pop(full_key, None)
        if (alive and n == 1) or (not alive and n <= 0):
            for t, expr, handler in list(self._watchers):
                if not t.closed and keyexpr_matches(expr, full_key):
                    handler(t.relative(full_key), alive)


class MemoryTransport:
    """The in-memory adapter of :class:`Transport`: one endpoint on ``bus``, under the prefix ``swarm/<swarm>/``."""

    def __init__(self, bus: MemoryBus, swarm: str) -> None:
        self.bus = bus
        self.prefix = f"swarm/{swarm}/"
        self.closed = False
        self._tokens: list[str] = []

    def relative(self, full_key: str) -> str:
        """``full_key`` without this endpoint's swarm prefix (unchanged if it has none)."""
        return full_key[len(self.prefix) :] if full_key.startswith(self.prefix) else full_key

    def publish(self, key: str, payload: bytes) -> None:
        """Deliver ``payload`` on ``key`` to every matching subscriber now, in order; a no-op once closed."""
        if not self.closed:
            self.bus._publish(self, self.prefix + key, payload)

    def heard(self, key: str) -> bool:
        """Whether a publication on ``key`` now would reach a handler (exactly: the bus knows its subscribers)."""
        return not self.closed and self.bus._heard(self, self.prefix + key)

    def subscribe(self, keyexpr: str, handler: SampleHandler, *, remote_only: bool = False) -> None:
        """Call ``handler(relative key, payload)`` for each sample matching ``keyexpr``.

        With ``remote_only``, samples this endpoint published itself are left out.
        """
        self.bus._subscribe((self, self.prefix + keyexpr, handler, remote_only))

    def declare_presence(self, key: str) -> None:
        """Hold a presence token on ``key`` until :meth:`close`."""
        self._tokens.append(self.prefix + key)
        self.bus._presence(self.prefix + key, True)

    def watch_presence(self, keyexpr: str, handler: PresenceHandler) -> None:
        """Call ``handler(relative key, alive)`` for tokens matching ``keyexpr``, those alive already included."""
        full = self.prefix + keyexpr
        self.bus._watchers.append((self, full, handler))
        for key in sorted(self.bus._tokens):
            if keyexpr_matches(full, key):
                handler(self.relative(key), True)

    def close(self) -> None:
        """Withdraw this endpoint's tokens and stop publishing; idempotent."""
        if self.closed:
            return
        for key in self._tokens:
            self.bus._presence(key, False)
        self._tokens.clear()
        self.closed = True
