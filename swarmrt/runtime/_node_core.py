"""The state of a robot node and what it does to the world: stepping, effects, timers, publishing.

The lowest layer of :class:`swarmrt.runtime.node.RobotNode` (documented there): the node's
state, the core's effects applied in order (transitions and the durable record first, then the
messages they cause, then timers), the frames it publishes (transitions, CLOCK pulses, STATS
heartbeats) and its views.  What the robot does by itself in a state is the planning layer's
(:mod:`swarmrt.runtime._node_planning`), what arrives the inputs layer's
(:mod:`swarmrt.runtime._node_inputs`).
"""

from __future__ import annotations

import logging
import random
from collections import Counter, deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any

from swarmrt.core.clock import Clock, Handle
from swarmrt.core.consensus import Decision, Durable, Kind, Msg, Persist, Phase, Role, Send, SetTimer, Timer, Variant
from swarmrt.core.executor import ChanMsg, Executor, Moved, Robot
from swarmrt.core.faults import FaultSet
from swarmrt.core.hlc import HlcClock
from swarmrt.core.ratelog import RateLog
from swarmrt.core.spec import Spec
from swarmrt.core.transport import Transport, keys
from swarmrt.runtime.durable import DurableStore, Saved
from swarmrt.runtime.environment import Environment
from swarmrt.runtime.presence import PresenceTracker
from swarmrt.runtime.substrate import Substrate
from swarmrt.runtime.trace import msg_to_obj, plain
from swarmrt.wire import BROADCAST, Envelope, Opener, Sealer, consensus_body

__all__ = ["NodeConfig"]

log = logging.getLogger("swarmrt.runtime.node")  # one logger for the whole node, whichever layer logs

Sink = Callable[[dict[str, Any]], None]


@dataclass(frozen=True)
class NodeConfig:
    """A robot node's settings: its timers' periods, when it starts, its mailboxes, heartbeat and presence."""

    retry_s: float = 0.25  # a candidate retransmits SYNC / ACCEPT to who has not answered
    wait_s: float = 0.6  # a follower asks for a path it has not received
    resync_s: float = 0.4  # a restarted robot asks again where the swarm is
    start_at_ns: int = 0  # wall time at which the FSM starts (0: at once), so that a swarm starts together
    mailbox: int = 64  # plain-channel messages kept per channel while the robot cannot receive them
    stats_s: float = 1.0  # the heartbeat period (0: none)
    pulse_s: float = 0.0  # the CLOCK pulse period while no transition is published (0: none)
    await_supervisor_s: float = 0.0  # how long to wait for the supervisor before the boot (0: not at all)
    presence_timeout_s: float = 0.0  # a peer whose sealed frames stop this long is down (0: trust tokens alone)
    horizon_lease_s: float = 0.5  # the replay horizon moves this far past a frame's stamp: a durable write per lease

    def timer_s(self, timer: Timer) -> float:
        """The period of the core's timer ``timer``."""
        return {Timer.RETRY: self.retry_s, Timer.WAIT: self.wait_s, Timer.RESYNC: self.resync_s}[timer]


class _NodeCore:
    """A robot node's state and effects (:class:`swarmrt.runtime.node.RobotNode` documents its parameters)."""

    def __init__(
        self,
        *,
        spec: Spec,
        me: int,
        robots: int,
        clock: Clock,
        transport: Transport,
        sealer: Sealer,
        opener: Opener,
        substrate: Substrate,
        environment: Environment,
        store: DurableStore,
        post: Callable[[Callable[[], None]], None] | None = None,
        sink: Sink | None = None,
        variant: Variant = Variant.CORRECT,
        config: NodeConfig | None = None,
        seed: int = 0,
    ) -> None:
        self.spec = spec
        self.me = me
        self.k = robots
        self.clock = clock
        self.transport = transport
        self.sealer = sealer
        self.opener = opener
        self.substrate = substrate
        self.env = environment
        self.store = store
        self.sink = sink
        self.config = config or NodeConfig()
        timeout, beat = self.config.presence_timeout_s, self.config.stats_s
        if timeout > 0 and not 0 < beat < timeout:
            raise ValueError(
                f"presence_timeout_s {timeout:g} needs heartbeats more often than that (stats_s {beat:g}): "
                "the peers' heartbeats are what keeps their liveliness tokens counting"
            )
        self.post = post or self._post_later
        self.ex = Executor(spec, robots, variant)
        self.faults = FaultSet(me, robots, random.Random(f"{seed}/{me}/faults"))
        self.skew_ns = 0
        self.hlc = HlcClock(self._hlc_wall)
        self.robot: Robot = self.ex.start(me)
        self.restarts = 0
        self.step = 0
        self.gen = 0  # bumped on every FSM move: plans made in an older state are void
        self.timers: dict[Timer, Handle] = {}
        self.mailbox: dict[str, deque[tuple[Envelope, int]]] = {}  # channel -> (message, which copy of it)
        self.pending_receive: set[str] = set()
        self.triggered: set[str] = set()  # world-triggered events pending in this state
        self.started = False
        self.t0 = 0.0
        self.stopped = False
        self.resyncing = False
        self.stats: Counter[str] = Counter()
        self.log = RateLog(log)
        self.links: dict[int, list[float]] = {}  # sender -> [delivered, lost, faulted, delay sum (s)]
        self.alive: dict[int, bool] = {}  # peer -> its liveliness
        self.seen_up: dict[int, bool] = {}  # peer -> what the core was told (liveliness, minus partitions)
        self.presence = PresenceTracker(robots, self.config.presence_timeout_s, who=f"robot {me}", ratelog=self.log)
        self._expire_timer: Handle | None = None
        self._expire_at: float | None = None
        self.fault_log: list[dict[str, Any]] = []
        self._fault_timer: Handle | None = None
        self._stats_timer: Handle | None = None
        self._pulse_timer: Handle | None = None
        self._published_at = 0.0  # clock time of the last frame on the state key
        self._booted = False
        self._await_timer: Handle | None = None
        self._boot_effects: tuple[Any, ...] = ()
        self._durable = Durable()  # the core's record as last saved
        self.horizon_ns = 0  # the replay horizon as last saved (see Saved)
        # Optional observer of every received message that the substrate lets through (the simulator's trace):
        # when it arrived, when it becomes visible, and whether a stall held it.  It changes nothing.
        self.tap: Sink | None = None
        # Optional recorder of every input the executor takes and every message sent (swarmrt.runtime.trace),
        # for checking the run against the model afterwards.  It changes nothing either.
        self.trace: Sink | None = None

    def _trace(self, kind: str, **fields: Any) -> None:
        if self.trace is not None:
            self.trace({"kind": kind, **fields, "wall_ns": self.clock.wall_ns()})

    def _hlc_wall(self) -> int:
        return self.clock.wall_ns() + self.skew_ns

    def _post_later(self, fn: Callable[[], None]) -> None:
        self.clock.call_later(0.0, fn)

    # ------------------------------------------------------------------ heartbeat

    def _heartbeat(self) -> None:
        if self.stopped:
            return
        self._publish_stats()
        self._stats_timer = self.clock.call_later(self.config.stats_s, self._heartbeat)

    def stats_body(self) -> dict[str, Any]:
        """The heartbeat's body: state, incarnation, counters, per-sender links and the faults in force."""
        now = self.clock.now()
        links = [
            [src, int(v[0]), int(v[1]), int(v[2]), (v[3] / v[0] * 1000.0) if v[0] else 0.0]
            for src, v in sorted(self.links.items())
        ]
        faults = [[f.id, f.text(), left] for f, left in self.faults.active(now)][:32]
        return {
            "state": self.state_name(),
            "restarts": self.restarts,
            "step": self.step,
            "sent": self.stats["sent"],
            "received": self.stats["received"],
            "rejected": self.stats["rejected"],
            "skew_ms": self.skew_ns / 1e6,
            "links": links,
            "faults": faults,
        }

    def _publish_stats(self) -> None:
        key = keys.stats(self.me)
        round_, hlc = self._round(), self.hlc.now()  # the clock ticks whether or not anyone listens
        if not self.transport.heard(key):
            # no one listens (the simulator, whose robots trust tokens alone): a beat of a swarm of k names k - 1
            # links, and building it cost O(k) per robot per second for nothing; its seq is used up all the same
            self.sealer.skip()
            return
        frame = self.sealer.seal(BROADCAST, Kind.STATS, round_, hlc, self.stats_body())
        self.transport.publish(key, frame)

    def _on_timer(self, timer: Timer, handle: Handle) -> None:
        if self.stopped or self.timers.get(timer) is not handle:
            return
        del self.timers[timer]
        self._trace("timer", timer=timer.name)
        self._step(self.ex.timeout(self.robot, timer))

    def _pulse(self) -> None:
        if self.stopped:
            return
        if self.clock.now() - self._published_at >= self.config.pulse_s:
            body = {"restarts": self.restarts, "step": self.step}
            frame = self.sealer.seal(BROADCAST, Kind.CLOCK, self._round(), self.hlc.now(), body)
            self.transport.publish(keys.state(self.me), frame)
            self._published_at = self.clock.now()
            self.stats["pulses"] += 1
        self._pulse_timer = self.clock.call_later(self.config.pulse_s, self._pulse)

    def _plan(self) -> None:
        """Schedule what the robot does by itself in its current state (the planning layer's)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ effects

    def _step(self, out: tuple[Robot, tuple[Any, ...]], master: int = -1, path: Hashable = None) -> None:
        before = self.robot.state
        self.robot = out[0]
        self._effects(out[1], master, path)
        if self.resyncing and self.robot.core is not None and self.robot.core.phase is not Phase.RESYNCING:
            self.resyncing = False
            state = self.spec.states[self.robot.state]
            self._publish(Moved(state, state, "resync", self._round()))
        if self.started and self.robot.state != before:
            self._plan()

    def _effects(self, effects: tuple[Any, ...], master: int = -1, path: Hashable = None) -> None:
        # transitions and the durable record first, then the messages they cause, then timers
        decision: Decision | None = None
        for e in effects:
            if isinstance(e, Decision):
                decision = e
            elif isinstance(e, Moved):
                m, p = master, path
                if decision is not None and decision.role in (Role.FOLLOWER, Role.RELEASED):
                    m, p = decision.master, decision.path
                self._publish(e, m, p)
                self.env.moved(e.dst, m, p)
            elif isinstance(e, Persist):
                self._save(e.durable)
        for e in effects:
            if isinstance(e, Send):
                self._send(e.msg)
            elif isinstance(e, ChanMsg):
                self._send_chan(e, path)
        for e in effects:
            if isinstance(e, SetTimer):
                old = self.timers.pop(e.timer, None)
                if old is not None:
                    old.cancel()
                if e.on:
                    self._set_timer(e.timer)

    def _set_timer(self, timer: Timer) -> None:
        holder: list[Handle] = []
        h = self.clock.call_later(self.config.timer_s(timer), lambda: self._on_timer(timer, holder[0]))
        holder.append(h)
        self.timers[timer] = h

    def _save(self, durable: Durable | None = None) -> None:
        if durable is None:
            durable = self.robot.core.durable if self.robot.core else Durable()
        self.store.save(Saved(durable, self.restarts, self.sealer.epoch, self.horizon_ns))
        self._durable = durable

    def _reserve_horizon(self, horizon_ns: int) -> None:
        """The opener is about to accept a frame stamped past the horizon: move it, durably, first."""
        self.store.save(Saved(self._durable, self.restarts, self.sealer.epoch, horizon_ns))
        self.horizon_ns = horizon_ns
        self.stats["horizon-saves"] += 1

    def _round(self) -> int:
        return self.robot.core.round if self.robot.core else -1

    def _send(self, msg: Msg) -> None:
        hlc = self.hlc.now()
        frame = self.sealer.seal(msg.dst, msg.kind, msg.round, hlc, consensus_body(msg))
        # recorded before it leaves: a peer may accept it before a kill could let its record be written
        self._trace("send", seq=self.sealer.seq, msg=msg_to_obj(msg))
        self.transport.publish(keys.BCAST if msg.dst == BROADCAST else keys.msg(msg.dst), frame)
        self.stats["sent"] += 1

    def _send_chan(self, m: ChanMsg, path: Hashable) -> None:
        hlc = self.hlc.now()
        body = {"channel": m.channel, "data": path}
        frame = self.sealer.seal(m.dst, Kind.PLAIN, self._round(), hlc, body)
        self._trace("send", seq=self.sealer.seq, channel=m.channel, dst=m.dst, data=plain(path))  # before it leaves
        self.transport.publish(keys.msg(m.dst), frame)
        self.stats["sent"] += 1

    def _publish(self, moved: Moved, master: int = -1, path: Hashable = None) -> None:
        hlc = self.hlc.now()
        body = {
            "src": moved.src,
            "dst": moved.dst,
            "label": moved.label,
            "master": master,
            "path": path,
            "restarts": self.restarts,
            "step": self.step,
        }
        round_ = moved.round if moved.round >= 0 else self._round()
        frame = self.sealer.seal(BROADCAST, Kind.TRANSITION, round_, hlc, body)
        if self.sink is not None:
            self.sink(
                {
                    "robot": self.me,
                    "src": moved.src,
                    "dst": moved.dst,
                    "label": moved.label,
                    "round": round_,
                    "hlc": [hlc.wall, hlc.logical],
                    "seq": self.sealer.seq,
                    "step": self.step,
                    "master": master,
                    "restarts": self.restarts,
                    "wall_ns": self.clock.wall_ns(),
                }
            )
        self.transport.publish(keys.state(self.me), frame)
        self._published_at = self.clock.now()
        self.step += 1
        self.stats["transitions"] += 1

    # ------------------------------------------------------------------ views

    def state_name(self) -> str:
        """The name of the FSM state the robot is in."""
        return self.spec.states[self.robot.state]

    def snapshot(self) -> dict[str, Any]:
        """Everything the node counts, as plain data (the robot process writes it to its stats file)."""
        core = self.robot.core
        return {
            "robot": self.me,
            "state": self.state_name(),
            "round": core.round if core else -1,
            "phase": core.phase.name if core else None,
            "restarts": self.restarts,
            "stats": dict(self.stats),
            "rejected": dict(self.opener.rejected),
            "peers_up": sorted(p for p, up in self.alive.items() if up),
            "presence": {"timeout_s": self.presence.timeout_s, **dict(self.presence.counts)},
            "substrate": self.substrate.stats.as_dict(),
            "links": {
                str(src): {"delivered": int(v[0]), "lost": int(v[1]), "faulted": int(v[2])}
                for src, v in sorted(self.links.items())
            },
            "faults": {
                "dropped": dict(self.faults.dropped),
                "duplicated": self.faults.duplicated,
                "commands": list(self.fault_log),
            },
        }
