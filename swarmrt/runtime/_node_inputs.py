"""What reaches a robot node: frames, heartbeats, liveliness tokens and fault commands.

A part of :class:`swarmrt.runtime.node.RobotNode` (documented there): the transport's handlers
post each input to the clock's thread, guarded so that one that raises is counted and logged, not
fatal; there frames are opened and checked, passed through the substrate's emulation and the
injected faults, and delivered to the core; presence becomes ``peer_up`` / ``peer_down``; fault
commands change the faults in force.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from swarmrt.core.clock import Handle
from swarmrt.core.consensus import Kind
from swarmrt.core.faults import FaultError, parse_command
from swarmrt.core.transport import keys
from swarmrt.runtime._node_driver import Driver
from swarmrt.runtime._node_planning import Planner
from swarmrt.runtime._node_publisher import Publisher
from swarmrt.runtime._node_state import NodeState, Sink, log
from swarmrt.runtime.presence import Change, PresenceTracker
from swarmrt.wire import BROADCAST, Envelope, Rejected, to_consensus

__all__ = ["Inputs"]


class Inputs:
    """Takes in what reaches the robot -- frames, heartbeats, tokens, fault commands -- and hands it to the core.

    ``state`` is the node's shared :class:`swarmrt.runtime._node_state.NodeState`; ``driver``
    steps the core with what is delivered; ``planner`` keeps the plain channels' mailboxes;
    ``publisher`` sends a heartbeat when the faults in force change.
    """

    def __init__(self, state: NodeState, driver: Driver, planner: Planner, publisher: Publisher) -> None:
        self.st = state
        self.driver = driver
        self.planner = planner
        self.publisher = publisher
        self.seen_up: dict[int, bool] = {}  # peer -> what the core was told (liveliness, minus partitions)
        self.presence = PresenceTracker(
            state.k, state.config.presence_timeout_s, who=f"robot {state.me}", ratelog=state.ratelog
        )
        self.expire_timer: Handle | None = None
        self._expire_at: float | None = None
        self.fault_log: list[dict[str, Any]] = []
        self.fault_timer: Handle | None = None
        # Optional observer of every received message that the substrate lets through (the simulator's trace):
        # when it arrived, when it becomes visible, and whether a stall held it.  It changes nothing.
        self.tap: Sink | None = None

    # ------------------------------------------------------------------ inputs from the transport (any thread)

    def on_sample(self, key: str, payload: bytes) -> None:
        """The transport's handler of protocol frames (``msg/<n>``, ``bcast``)."""
        self.st.post(self.guarded("message", lambda: self._on_frame(payload)))

    def on_fault_sample(self, key: str, payload: bytes) -> None:
        """The transport's handler of fault commands (``fault/net``)."""
        self.st.post(self.guarded("fault command", lambda: self._on_fault(payload)))

    def on_stats_sample(self, key: str, payload: bytes) -> None:
        """The transport's handler of the peers' heartbeats (``robot/*/stats``)."""
        self.st.post(self.guarded("heartbeat", lambda: self._on_stats_frame(payload)))

    def on_presence(self, key: str, alive: bool) -> None:
        """The transport's handler of the robots' liveliness tokens."""
        if keys.robot_of(key, self.st.k) != self.st.me:  # our own token proves nothing to us
            self.st.post(self.guarded("liveliness token", lambda: self._on_token(key, alive)))

    def guarded(self, what: str, fn: Callable[[], None]) -> Callable[[], None]:
        """``fn`` for the loop, such that an exception in handling one input is counted and logged, not fatal."""
        st = self.st

        def run() -> None:
            try:
                fn()
            except Exception:
                st.stats["handler-errors"] += 1
                n = st.stats["handler-errors"]
                if n <= 10 or n % 100 == 0:
                    log.exception("robot %d: handling a %s raised (%d so far); carrying on", st.me, what, n)

        return run

    # ------------------------------------------------------------------ inputs on the clock's thread

    def _open(self, frame: bytes, what: str) -> Envelope | None:
        """The frame opened and checked, or None (counted and logged) if it is forged, replayed or malformed."""
        st = self.st
        if st.stopped:
            return None
        try:
            return st.opener.open(frame)
        except Rejected as r:
            st.stats["rejected"] += 1
            st.ratelog.warning(r.reason, "robot %d rejected a %s (%s): %s", st.me, what, r.reason, r.detail)
            return None

    def _on_frame(self, frame: bytes) -> None:
        st = self.st
        if not st.booted:  # still waiting for the supervisor: as if not on the bus yet (peers retransmit)
            st.stats["before-boot"] += 1
            return
        env = self._open(frame, "message")
        if env is None:
            return
        if env.sender == st.me:
            # we never subscribe to our own publications: this is someone replaying one of our frames
            st.stats["rejected"] += 1
            st.opener.rejected["replay"] += 1
            st.ratelog.warning("own-replay", "robot %d rejected a replay of its own message", st.me)
            return
        if not (0 <= env.sender < st.k):
            st.stats["rejected"] += 1
            st.opener.rejected["not-a-peer"] += 1
            st.ratelog.warning("not-a-peer", "robot %d rejected a message from %d: not a peer", st.me, env.sender)
            return
        self._presence_changed(self.presence.sealed(env.sender, env.epoch, st.clock.now()))
        if env.receiver not in (st.me, BROADCAST):
            return  # someone else's (a misrouted unicast): not ours to count as received
        if env.hlc.wall - st.hlc_wall() > st.hlc.max_skew_ns:
            st.stats["rejected"] += 1
            st.opener.rejected["future-timestamp"] += 1
            return
        now = st.clock.now()
        link = st.links.setdefault(env.sender, [0, 0, 0, 0.0])
        geometry = st.env.geometry(env.sender, st.me)
        held = st.substrate.stats.held
        at = st.substrate.arrival(env.sender, len(frame), now, geometry)
        if at is not None and self.tap is not None:
            self.tap(
                {
                    "robot": st.me,
                    "sender": env.sender,
                    "msg": env.kind.name,
                    "channel": env.body.get("channel") if env.kind is Kind.PLAIN else None,
                    "at": at,
                    "delay": at - now,
                    "held": st.substrate.stats.held > held,
                }
            )
        if at is None:
            st.stats["lost"] += 1
            link[1] += 1
            return
        extra, why = st.faults.route(env.sender, now)
        if not extra:
            st.stats["faulted"] += 1
            st.stats[f"faulted-{why}"] += 1
            link[2] += 1
            return
        st.hlc.observe(env.hlc)  # only what arrives moves the clock (checked against the skew bound above)
        st.stats["received"] += 1
        link[0] += 1
        link[3] += at - now + extra[0]
        for d in extra:
            st.clock.call_later(at - now + d, lambda: self._deliver(env))

    def _deliver(self, env: Envelope) -> None:
        st = self.st
        if st.stopped:
            return
        if env.kind is Kind.PLAIN:
            self.planner.on_plain(env)
            return
        if st.robot.core is None or env.kind > Kind.STATUS:
            st.stats["unexpected"] += 1
            st.ratelog.warning("unexpected", "robot %d got an unexpected %s from %d", st.me, env.kind.name, env.sender)
            return
        msg = to_consensus(env)
        self.driver.step(st.ex.deliver(st.robot, msg))

    def _on_stats_frame(self, frame: bytes) -> None:
        """A peer's heartbeat: evidence, sealed with the swarm key, that the peer is alive."""
        st = self.st
        env = self._open(frame, "heartbeat")
        if env is None:
            return
        if env.kind is not Kind.STATS or not (0 <= env.sender < st.k) or env.sender == st.me:
            st.stats["rejected"] += 1
            st.opener.rejected["not-a-heartbeat"] += 1
            st.ratelog.warning(
                "not-a-heartbeat", "robot %d rejected a %s from %d on a stats key", st.me, env.kind.name, env.sender
            )
            return
        self._presence_changed(self.presence.sealed(env.sender, env.epoch, st.clock.now()))

    # ------------------------------------------------------------------ presence

    def _on_token(self, key: str, alive: bool) -> None:
        if not self.st.stopped:
            self._presence_changed(self.presence.token(key, alive, self.st.clock.now()))

    def _presence_changed(self, changes: list[Change]) -> None:
        """Apply what the presence tracker decided, and keep its expiry check scheduled."""
        st = self.st
        for c in changes:
            if c.robot != st.me:
                self._on_peer(c.robot, c.up)
        due = self.presence.next_expiry()
        if due is None or st.stopped or (self._expire_at is not None and self._expire_at <= due):
            return
        if self.expire_timer is not None:
            self.expire_timer.cancel()
        self._expire_at = due
        self.expire_timer = st.clock.call_later(max(0.0, due - st.clock.now()), self._expire)

    def _expire(self) -> None:
        self.expire_timer = self._expire_at = None
        if not self.st.stopped:
            self._presence_changed(self.presence.expire(self.st.clock.now()))

    def _on_peer(self, peer: int, alive: bool) -> None:
        st = self.st
        if st.stopped:
            return
        st.alive[peer] = alive
        if st.booted:
            self.tell_presence(peer)

    def tell_presence(self, peer: int) -> None:
        """Tell the core whether ``peer`` is up: alive by liveliness and not across a partition."""
        st = self.st
        up = st.alive.get(peer, False) and st.faults.reachable(peer, st.clock.now())
        if self.seen_up.get(peer) == up or (peer not in self.seen_up and not up and peer not in st.alive):
            return
        self.seen_up[peer] = up
        if up:
            self.driver.step(st.ex.peer_up(st.robot, peer))
        else:
            self.driver.step(st.ex.peer_down(st.robot, peer))

    # ------------------------------------------------------------------ injected faults

    def _on_fault(self, frame: bytes) -> None:
        st = self.st
        env = self._open(frame, "fault command")
        if env is None:
            return
        if env.kind is not Kind.FAULT or env.receiver not in (st.me, BROADCAST):
            if env.kind is not Kind.FAULT:
                st.stats["unexpected"] += 1
            return
        where = f"fault command {env.body['action']!r} from {env.sender} (seq {env.seq})"
        try:
            item = parse_command(str(env.body["action"]), env.body["args"], st.k, where)
        except (FaultError, ValueError, TypeError) as e:  # never a crash on a command, whatever it holds
            st.stats["rejected"] += 1
            st.opener.rejected["bad-fault"] += 1
            st.ratelog.warning("bad-fault", "robot %d rejected a fault command: %s", st.me, e)
            return
        now = st.clock.now()
        ended = st.faults.apply(item, now)
        text = item.text()
        st.stats["fault-commands"] += 1
        self.fault_log.append({"t": round(now - st.t0, 3), "command": text, "ended": [f.id for f in ended]})
        del self.fault_log[:-256]
        ends = f" (ends {', '.join(f.id for f in ended)})" if ended else ""
        log.warning("robot %d: fault command: %s%s", st.me, text, ends)
        self._faults_changed()

    def _faults_changed(self) -> None:
        """Re-derive what depends on the faults in force: the clock skew, presence, the next expiry."""
        st = self.st
        now = st.clock.now()
        st.faults.expire(now)
        st.skew_ns = int(st.faults.skew_ms(now) * 1e6)
        for peer in range(st.k):
            if peer != st.me:
                self.tell_presence(peer)
        if self.fault_timer is not None:
            self.fault_timer.cancel()
            self.fault_timer = None
        nxt = st.faults.next_expiry()
        if nxt is not None:
            self.fault_timer = st.clock.call_later(max(0.0, nxt - now), self._faults_changed)
        if st.started and st.config.stats_s > 0:
            self.publisher.publish_stats()
