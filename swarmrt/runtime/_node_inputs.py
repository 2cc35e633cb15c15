"""What reaches a robot node: frames, heartbeats, liveliness tokens and fault commands.

A layer of :class:`swarmrt.runtime.node.RobotNode`: the transport's handlers post each input to
the clock's thread, guarded so that one that raises is counted and logged, not fatal; there
frames are opened and checked, passed through the substrate's emulation and the injected faults,
and delivered to the core; presence becomes ``peer_up`` / ``peer_down``; fault commands change
the faults in force.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable

from swarmrt.core.consensus import Kind
from swarmrt.core.faults import FaultError, parse_command
from swarmrt.core.transport import keys
from swarmrt.runtime._node_planning import _NodePlanning
from swarmrt.runtime.presence import Change
from swarmrt.runtime.trace import msg_to_obj
from swarmrt.wire import BROADCAST, Envelope, Rejected, to_consensus

__all__: list[str] = []

log = logging.getLogger("swarmrt.runtime.node")  # one logger for the whole node, whichever layer logs


class _NodeInputs(_NodePlanning):
    """The inputs layer of :class:`swarmrt.runtime.node.RobotNode`."""

    # ------------------------------------------------------------------ inputs from the transport (any thread)

    def _on_sample(self, key: str, payload: bytes) -> None:
        self.post(self._guarded("message", lambda: self._on_frame(payload)))

    def _on_fault_sample(self, key: str, payload: bytes) -> None:
        self.post(self._guarded("fault command", lambda: self._on_fault(payload)))

    def _on_stats_sample(self, key: str, payload: bytes) -> None:
        self.post(self._guarded("heartbeat", lambda: self._on_stats_frame(payload)))

    def _on_presence(self, key: str, alive: bool) -> None:
        if keys.robot_of(key, self.k) != self.me:  # our own token proves nothing to us
            self.post(self._guarded("liveliness token", lambda: self._on_token(key, alive)))

    def _guarded(self, what: str, fn: Callable[[], None]) -> Callable[[], None]:
        """``fn`` for the loop, such that an exception in handling one input is counted and logged, not fatal."""

        def run() -> None:
            try:
                fn()
            except Exception:
                self.stats["handler-errors"] += 1
                n = self.stats["handler-errors"]
                if n <= 10 or n % 100 == 0:
                    log.exception("robot %d: handling a %s raised (%d so far); carrying on", self.me, what, n)

        return run

    # ------------------------------------------------------------------ inputs on the clock's thread

    def _open(self, frame: bytes, what: str) -> Envelope | None:
        """The frame opened and checked, or None (counted and logged) if it is forged, replayed or malformed."""
        if self.stopped:
            return None
        try:
            return self.opener.open(frame)
        except Rejected as r:
            self.stats["rejected"] += 1
            self.log.warning(r.reason, "robot %d rejected a %s (%s): %s", self.me, what, r.reason, r.detail)
            return None

    def _on_frame(self, frame: bytes) -> None:
        if not self._booted:  # still waiting for the supervisor: as if not on the bus yet (peers retransmit)
            self.stats["before-boot"] += 1
            return
        env = self._open(frame, "message")
        if env is None:
            return
        if env.sender == self.me:
            # we never subscribe to our own publications: this is someone replaying one of our frames
            self.stats["rejected"] += 1
            self.opener.rejected["replay"] += 1
            self.log.warning("own-replay", "robot %d rejected a replay of its own message", self.me)
            return
        if not (0 <= env.sender < self.k):
            self.stats["rejected"] += 1
            self.opener.rejected["not-a-peer"] += 1
            self.log.warning("not-a-peer", "robot %d rejected a message from %d: not a peer", self.me, env.sender)
            return
        self._presence_changed(self.presence.sealed(env.sender, env.epoch, self.clock.now()))
        if env.receiver not in (self.me, BROADCAST):
            return  # someone else's (a misrouted unicast): not ours to count as received
        if env.hlc.wall - self._hlc_wall() > self.hlc.max_skew_ns:
            self.stats["rejected"] += 1
            self.opener.rejected["future-timestamp"] += 1
            return
        now = self.clock.now()
        link = self.links.setdefault(env.sender, [0, 0, 0, 0.0])
        geometry = self.env.geometry(env.sender, self.me)
        held = self.substrate.stats.held
        at = self.substrate.arrival(env.sender, len(frame), now, geometry)
        if at is not None and self.tap is not None:
            self.tap(
                {
                    "robot": self.me,
                    "sender": env.sender,
                    "msg": env.kind.name,
                    "channel": env.body.get("channel") if env.kind is Kind.PLAIN else None,
                    "at": at,
                    "delay": at - now,
                    "held": self.substrate.stats.held > held,
                }
            )
        if at is None:
            self.stats["lost"] += 1
            link[1] += 1
            return
        extra, why = self.faults.route(env.sender, now)
        if not extra:
            self.stats["faulted"] += 1
            self.stats[f"faulted-{why}"] += 1
            link[2] += 1
            return
        self.hlc.observe(env.hlc)  # only what arrives moves the clock (checked against the skew bound above)
        self.stats["received"] += 1
        link[0] += 1
        link[3] += at - now + extra[0]
        for copy, d in enumerate(extra):
            self.clock.call_later(at - now + d, functools.partial(self._deliver, env, copy, len(extra)))

    def _deliver(self, env: Envelope, copy: int = 0, copies: int = 1) -> None:
        if self.stopped:
            return
        if env.kind is Kind.PLAIN:
            self._on_plain(env, copy)
            return
        if self.robot.core is None or env.kind > Kind.STATUS:
            self.stats["unexpected"] += 1
            self.log.warning("unexpected", "robot %d got an unexpected %s from %d", self.me, env.kind.name, env.sender)
            return
        msg = to_consensus(env)
        if self.trace is not None:
            who = {"sender": env.sender, "epoch": env.epoch, "seq": env.seq, "copy": copy, "copies": copies}
            self._trace("deliver", **who, msg=msg_to_obj(msg))
        self._step(self.ex.deliver(self.robot, msg))

    def _on_stats_frame(self, frame: bytes) -> None:
        """A peer's heartbeat: evidence, sealed with the swarm key, that the peer is alive."""
        env = self._open(frame, "heartbeat")
        if env is None:
            return
        if env.kind is not Kind.STATS or not (0 <= env.sender < self.k) or env.sender == self.me:
            self.stats["rejected"] += 1
            self.opener.rejected["not-a-heartbeat"] += 1
            self.log.warning(
                "not-a-heartbeat", "robot %d rejected a %s from %d on a stats key", self.me, env.kind.name, env.sender
            )
            return
        self._presence_changed(self.presence.sealed(env.sender, env.epoch, self.clock.now()))

    def _on_token(self, key: str, alive: bool) -> None:
        if not self.stopped:
            self._presence_changed(self.presence.token(key, alive, self.clock.now()))

    def _presence_changed(self, changes: list[Change]) -> None:
        """Apply what the presence tracker decided, and keep its expiry check scheduled."""
        for c in changes:
            if c.robot != self.me:
                self._on_peer(c.robot, c.up)
        due = self.presence.next_expiry()
        if due is None or self.stopped or (self._expire_at is not None and self._expire_at <= due):
            return
        if self._expire_timer is not None:
            self._expire_timer.cancel()
        self._expire_at = due
        self._expire_timer = self.clock.call_later(max(0.0, due - self.clock.now()), self._expire)

    def _expire(self) -> None:
        self._expire_timer = self._expire_at = None
        if not self.stopped:
            self._presence_changed(self.presence.expire(self.clock.now()))

    def _on_peer(self, peer: int, alive: bool) -> None:
        if self.stopped:
            return
        self.alive[peer] = alive
        if self._booted:
            self._tell_presence(peer)

    def _tell_presence(self, peer: int) -> None:
        """Tell the core whether ``peer`` is up: alive by liveliness and not across a partition."""
        up = self.alive.get(peer, False) and self.faults.reachable(peer, self.clock.now())
        if self.seen_up.get(peer) == up or (peer not in self.seen_up and not up and peer not in self.alive):
            return
        self.seen_up[peer] = up
        self._trace("peer", peer=peer, up=up)
        if up:
            self._step(self.ex.peer_up(self.robot, peer))
        else:
            self._step(self.ex.peer_down(self.robot, peer))

    # ------------------------------------------------------------------ injected faults

    def _on_fault(self, frame: bytes) -> None:
        env = self._open(frame, "fault command")
        if env is None:
            return
        if env.kind is not Kind.FAULT or env.receiver not in (self.me, BROADCAST):
            if env.kind is not Kind.FAULT:
                self.stats["unexpected"] += 1
            return
        where = f"fault command {env.body['action']!r} from {env.sender} (seq {env.seq})"
        try:
            item = parse_command(str(env.body["action"]), env.body["args"], self.k, where)
        except (FaultError, ValueError, TypeError) as e:  # never a crash on a command, whatever it holds
            self.stats["rejected"] += 1
            self.opener.rejected["bad-fault"] += 1
            self.log.warning("bad-fault", "robot %d rejected a fault command: %s", self.me, e)
            return
        now = self.clock.now()
        ended = self.faults.apply(item, now)
        text = item.text()
        self.stats["fault-commands"] += 1
        self.fault_log.append({"t": round(now - self.t0, 3), "command": text, "ended": [f.id for f in ended]})
        del self.fault_log[:-256]
        ends = f" (ends {', '.join(f.id for f in ended)})" if ended else ""
        log.warning("robot %d: fault command: %s%s", self.me, text, ends)
        self._faults_changed()

    def _faults_changed(self) -> None:
        """Re-derive what depends on the faults in force: the clock skew, presence, the next expiry."""
        now = self.clock.now()
        self.faults.expire(now)
        self.skew_ns = int(self.faults.skew_ms(now) * 1e6)
        for peer in range(self.k):
            if peer != self.me:
                self._tell_presence(peer)
        if self._fault_timer is not None:
            self._fault_timer.cancel()
            self._fault_timer = None
        nxt = self.faults.next_expiry()
        if nxt is not None:
            self._fault_timer = self.clock.call_later(max(0.0, nxt - now), self._faults_changed)
        if self.started and self.config.stats_s > 0:
            self._publish_stats()
