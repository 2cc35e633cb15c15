"""The faults injected into a robot node: ``FAULT`` commands applied, expired, and what they change.

A part of :class:`swarmrt.runtime.node.RobotNode` (documented there).  A command
(:mod:`swarmrt.core.faults`) changes the faults in force; whenever they change, by a command or
by an expiry, what depends on them is derived again: the HLC's skew, which peers are reachable,
the next expiry, and a heartbeat that shows them.
"""

from __future__ import annotations

from typing import Any

from swarmrt.core.clock import Handle
from swarmrt.core.faults import FaultError, parse_command
from swarmrt.runtime._node_peers import Peers
from swarmrt.runtime._node_publisher import Publisher
from swarmrt.runtime._node_state import NodeState, log
from swarmrt.wire import Envelope

__all__ = ["InjectedFaults"]


class InjectedFaults:
    """Applies fault commands to the robot's faults in force, and keeps what depends on them up to date.

    ``state`` is the node's shared :class:`swarmrt.runtime._node_state.NodeState` (its ``faults``
    are the faults in force); ``peers`` is told again who is reachable; ``publisher`` sends the
    heartbeat that shows the change.
    """

    def __init__(self, state: NodeState, peers: Peers, publisher: Publisher) -> None:
        self.st = state
        self.peers = peers
        self.publisher = publisher
        self.fault_log: list[dict[str, Any]] = []
        self.fault_timer: Handle | None = None

    def command(self, env: Envelope) -> None:
        """Apply the fault command ``env`` (opened, and addressed to this robot); a bad one is counted."""
        st = self.st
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
        self._changed()

    def _changed(self) -> None:
        """Re-derive what depends on the faults in force: the clock skew, presence, the next expiry."""
        st = self.st
        now = st.clock.now()
        st.faults.expire(now)
        st.skew_ns = int(st.faults.skew_ms(now) * 1e6)
        for peer in range(st.k):
            if peer != st.me:
                self.peers.tell_presence(peer)
        if self.fault_timer is not None:
            self.fault_timer.cancel()
            self.fault_timer = None
        nxt = st.faults.next_expiry()
        if nxt is not None:
            self.fault_timer = st.clock.call_later(max(0.0, nxt - now), self._changed)
        if st.started and st.config.stats_s > 0:
            self.publisher.publish_stats()
