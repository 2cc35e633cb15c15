"""Which peers a robot node's core is told are up: presence, minus the partitions in force.

A part of :class:`swarmrt.runtime.node.RobotNode` (documented there).  The presence tracker
(:mod:`swarmrt.runtime.presence`) decides from liveliness tokens and, with a timeout, from the
sealed frames a peer keeps sending; a peer across an injected partition is seen down until it
heals.  Each change becomes the core's ``peer_up`` / ``peer_down``.
"""

from __future__ import annotations

from swarmrt.core.clock import Handle
from swarmrt.runtime._node_driver import Driver
from swarmrt.runtime._node_state import NodeState
from swarmrt.runtime.presence import Change, PresenceTracker

__all__ = ["Peers"]


class Peers:
    """Tells the core which peers are up, from the presence tracker's decisions and the partitions in force.

    ``state`` is the node's shared :class:`swarmrt.runtime._node_state.NodeState`; ``driver``
    steps the core with ``peer_up`` / ``peer_down``.
    """

    def __init__(self, state: NodeState, driver: Driver) -> None:
        self.st = state
        self.driver = driver
        self.seen_up: dict[int, bool] = {}  # peer -> what the core was told (liveliness, minus partitions)
        self.presence = PresenceTracker(
            state.k, state.config.presence_timeout_s, who=f"robot {state.me}", ratelog=state.ratelog
        )
        self.expire_timer: Handle | None = None
        self._expire_at: float | None = None

    def sealed(self, sender: int, epoch: int) -> None:
        """A sealed frame from ``sender`` (incarnation ``epoch``) arrived: evidence that it is alive."""
        self._presence_changed(self.presence.sealed(sender, epoch, self.st.clock.now()))

    def token(self, key: str, alive: bool) -> None:
        """The liveliness token ``key`` appeared (``alive``) or went away."""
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
        st.record("peer", peer=peer, up=up)
        if up:
            self.driver.step(st.ex.peer_up(st.robot, peer))
        else:
            self.driver.step(st.ex.peer_down(st.robot, peer))
