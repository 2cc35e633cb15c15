"""What reaches a robot node: frames, heartbeats, liveliness tokens and fault commands.

A part of :class:`swarmrt.runtime.node.RobotNode` (documented there): the transport's handlers
post each input to the clock's thread, guarded so that one that raises is counted and logged, not
fatal; there frames are opened and checked, passed through the substrate's emulation and the
injected faults, and delivered to the core.  What a sealed frame or a token says of a peer's
presence goes to the peers part (:mod:`swarmrt.runtime._node_peers`), a fault command to the
injected faults (:mod:`swarmrt.runtime._node_faults`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from swarmrt.core.consensus import Kind
from swarmrt.core.transport import keys
from swarmrt.runtime._node_driver import Driver
from swarmrt.runtime._node_faults import InjectedFaults
from swarmrt.runtime._node_peers import Peers
from swarmrt.runtime._node_planning import Planner
from swarmrt.runtime._node_state import NodeState, Sink, log
from swarmrt.runtime.trace import msg_to_obj
from swarmrt.wire import BROADCAST, Envelope, Rejected, to_consensus

__all__ = ["Inputs"]


class Inputs:
    """Takes in what reaches the robot -- frames, heartbeats, tokens, fault commands -- and routes each on.

    ``state`` is the node's shared :class:`swarmrt.runtime._node_state.NodeState`; ``driver``
    steps the core with what is delivered; ``planner`` keeps the plain channels' mailboxes;
    ``peers`` hears what says a peer is alive; ``faults`` applies the fault commands.
    """

    def __init__(
        self, state: NodeState, driver: Driver, planner: Planner, peers: Peers, faults: InjectedFaults
    ) -> None:
        self.st = state
        self.driver = driver
        self.planner = planner
        self.peers = peers
        self.injected = faults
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
            self.st.post(self.guarded("liveliness token", lambda: self.peers.token(key, alive)))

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
        self.peers.sealed(env.sender, env.epoch)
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
        for copy, d in enumerate(extra):
            st.clock.call_later(at - now + d, functools.partial(self._deliver, env, copy, len(extra)))

    def _deliver(self, env: Envelope, copy: int = 0, copies: int = 1) -> None:
        st = self.st
        if st.stopped:
            return
        if env.kind is Kind.PLAIN:
            self.planner.on_plain(env, copy)
            return
        if st.robot.core is None or env.kind > Kind.STATUS:
            st.stats["unexpected"] += 1
            st.ratelog.warning("unexpected", "robot %d got an unexpected %s from %d", st.me, env.kind.name, env.sender)
            return
        msg = to_consensus(env)
        if st.trace is not None:
            who = {"sender": env.sender, "epoch": env.epoch, "seq": env.seq, "copy": copy, "copies": copies}
            st.record("deliver", **who, msg=msg_to_obj(msg))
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
        self.peers.sealed(env.sender, env.epoch)

    # ------------------------------------------------------------------ fault commands

    def _on_fault(self, frame: bytes) -> None:
        st = self.st
        env = self._open(frame, "fault command")
        if env is None:
            return
        if env.kind is not Kind.FAULT or env.receiver not in (st.me, BROADCAST):
            if env.kind is not Kind.FAULT:
                st.stats["unexpected"] += 1
            return
        self.injected.command(env)
