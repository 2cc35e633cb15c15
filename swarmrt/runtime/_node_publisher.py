"""What a robot node puts on the bus, sealed: transitions, messages, CLOCK pulses and STATS heartbeats.

A part of :class:`swarmrt.runtime.node.RobotNode` (documented there).  Every frame is stamped by
the node's HLC; a transition goes to the local recorder before it is published, and both before
the messages it causes (the driver's order), so the supervisor's HLC order respects causality.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any

from swarmrt.core.clock import Handle
from swarmrt.core.consensus import Kind, Msg
from swarmrt.core.executor import ChanMsg, Moved
from swarmrt.core.transport import keys
from swarmrt.runtime._node_state import NodeState, Sink
from swarmrt.runtime.trace import msg_to_obj, plain
from swarmrt.wire import BROADCAST, consensus_body

__all__ = ["Publisher"]


class Publisher:
    """Seals and publishes everything a robot node sends, and keeps its pulse and heartbeat going.

    ``state`` is the node's shared :class:`swarmrt.runtime._node_state.NodeState`; ``sink``
    receives every transition as a record before it is published (None: none).
    """

    def __init__(self, state: NodeState, sink: Sink | None = None) -> None:
        self.st = state
        self.sink = sink
        self.stats_timer: Handle | None = None
        self.pulse_timer: Handle | None = None
        self.published_at = 0.0  # clock time of the last frame on the state key

    # ------------------------------------------------------------------ transitions and messages

    def publish(self, moved: Moved, master: int = -1, path: Hashable = None) -> None:
        """Publish the transition ``moved`` on ``robot/<n>/state`` (and hand it to the sink first)."""
        st = self.st
        hlc = st.hlc.now()
        body = {
            "src": moved.src,
            "dst": moved.dst,
            "label": moved.label,
            "master": master,
            "path": path,
            "restarts": st.restarts,
            "step": st.step,
        }
        round_ = moved.round if moved.round >= 0 else st.round()
        frame = st.sealer.seal(BROADCAST, Kind.TRANSITION, round_, hlc, body)
        if self.sink is not None:
            self.sink(
                {
                    "robot": st.me,
                    "src": moved.src,
                    "dst": moved.dst,
                    "label": moved.label,
                    "round": round_,
                    "hlc": [hlc.wall, hlc.logical],
                    "seq": st.sealer.seq,
                    "step": st.step,
                    "master": master,
                    "restarts": st.restarts,
                    "wall_ns": st.clock.wall_ns(),
                }
            )
        st.transport.publish(keys.state(st.me), frame)
        self.published_at = st.clock.now()
        st.step += 1
        st.stats["transitions"] += 1

    def send(self, msg: Msg) -> None:
        """Send the consensus message ``msg`` to its receiver (or broadcast it)."""
        st = self.st
        hlc = st.hlc.now()
        frame = st.sealer.seal(msg.dst, msg.kind, msg.round, hlc, consensus_body(msg))
        # recorded before it leaves: a peer may accept it before a kill could let its record be written
        if st.trace is not None:  # the record's conversion costs, where no one records (the simulator)
            st.record("send", seq=st.sealer.seq, msg=msg_to_obj(msg))
        st.transport.publish(keys.BCAST if msg.dst == BROADCAST else keys.msg(msg.dst), frame)
        st.stats["sent"] += 1

    def send_chan(self, m: ChanMsg, path: Hashable) -> None:
        """Send the plain-channel message ``m``, carrying ``path`` as its data."""
        st = self.st
        hlc = st.hlc.now()
        body = {"channel": m.channel, "data": path}
        frame = st.sealer.seal(m.dst, Kind.PLAIN, st.round(), hlc, body)
        if st.trace is not None:  # before it leaves
            st.record("send", seq=st.sealer.seq, channel=m.channel, dst=m.dst, data=plain(path))
        st.transport.publish(keys.msg(m.dst), frame)
        st.stats["sent"] += 1

    # ------------------------------------------------------------------ pulse and heartbeat

    def pulse(self) -> None:
        """A CLOCK pulse on the state key if nothing was published there for ``pulse_s``; and the next one."""
        st = self.st
        if st.stopped:
            return
        if st.clock.now() - self.published_at >= st.config.pulse_s:
            body = {"restarts": st.restarts, "step": st.step}
            frame = st.sealer.seal(BROADCAST, Kind.CLOCK, st.round(), st.hlc.now(), body)
            st.transport.publish(keys.state(st.me), frame)
            self.published_at = st.clock.now()
            st.stats["pulses"] += 1
        self.pulse_timer = st.clock.call_later(st.config.pulse_s, self.pulse)

    def heartbeat(self) -> None:
        """Publish a heartbeat now, and the next one ``stats_s`` later."""
        if self.st.stopped:
            return
        self.publish_stats()
        self.stats_timer = self.st.clock.call_later(self.st.config.stats_s, self.heartbeat)

    def publish_stats(self) -> None:
        """Publish one heartbeat (a sealed STATS frame on ``robot/<n>/stats``)."""
        st = self.st
        key = keys.stats(st.me)
        round_, hlc = st.round(), st.hlc.now()  # the clock ticks whether or not anyone listens
        if not st.transport.heard(key):
            # no one listens (the simulator, whose robots trust tokens alone): a beat of a swarm of k names k - 1
            # links, and building it cost O(k) per robot per second for nothing; its seq is used up all the same
            st.sealer.skip()
            return
        frame = st.sealer.seal(BROADCAST, Kind.STATS, round_, hlc, self.stats_body())
        st.transport.publish(key, frame)

    def stats_body(self) -> dict[str, Any]:
        """The heartbeat's body: state, incarnation, counters, per-sender links and the faults in force."""
        st = self.st
        now = st.clock.now()
        links = [
            [src, int(v[0]), int(v[1]), int(v[2]), (v[3] / v[0] * 1000.0) if v[0] else 0.0]
            for src, v in sorted(st.links.items())
        ]
        faults = [[f.id, f.text(), left] for f, left in st.faults.active(now)][:32]
        return {
            "state": st.state_name(),
            "restarts": st.restarts,
            "step": st.step,
            "sent": st.stats["sent"],
            "received": st.stats["received"],
            "rejected": st.stats["rejected"],
            "skew_ms": st.skew_ns / 1e6,
            "links": links,
            "faults": faults,
        }
