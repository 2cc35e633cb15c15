"""One robot at run time: the spec's FSM and the consensus core, driven by a clock and a transport.

:class:`RobotNode` is the engine that the robot process runs over Zenoh and
that the simulator runs over the in-memory bus on a virtual clock.  It holds
no protocol rules of its own: every decision is :class:`swarmrt.core.executor.Executor`'s,
the code the checker explored.  The node only supplies the world around it:

* **time** -- the substrate's timing matrix T (Table I) for the robot's internal
  work (identification, path computation, processing a received path), and the
  environment for what the world decides (when an object is located, what the
  detection says, when the transport is done);
* **messages** -- consensus effects become sealed envelopes on ``msg/<n>`` or
  ``bcast``; received frames are opened (forged, replayed or malformed ones are
  rejected and counted), then delayed or dropped by the substrate emulation
  on the receive side, then delivered to the core;
* **timers** -- the core's retry / wait / resync timers on the clock;
* **presence** -- liveliness of the peers becomes ``peer_down`` / ``peer_up``.
  With ``presence_timeout_s`` > 0 (what the robot process runs) a peer's token
  counts only while sealed frames from it (its heartbeats on ``robot/<n>/stats``,
  its protocol messages) keep arriving (:mod:`swarmrt.runtime.presence`): a token an
  outsider forges cannot make a dead peer look alive for longer than that, so
  a candidate deferring to a dead peer's ballot takes over after at most the
  timeout instead of waiting for ever.  (Safety never rested on presence: per
  round the consensus is Paxos, safe under any failure detector; presence only
  decides when a robot stops waiting.)  0 trusts tokens alone (the simulator's
  in-memory bus has no outsiders);
* **injected faults** -- ``FAULT`` commands on ``fault/net`` (:mod:`swarmrt.core.faults`)
  drop, delay, duplicate or hold back received messages after the substrate's
  emulation, hide the peers across a partition (they are seen down until it
  heals) and offset the robot's HLC (``skew``); duplicates are made past the
  replay window, so the protocol itself sees them;
* **heartbeat** -- about once a second a ``STATS`` envelope on ``robot/<n>/stats``:
  counters, per-sender delivery and loss, the faults in force.  It starts with
  the FSM, or at the boot when the FSM's start time is still ahead, so that a
  robot waiting for the swarm's start keeps proving its presence;
* **durability** -- ``Persist`` effects go to a :class:`DurableStore` before the
  sends that rely on them; a restarted robot resumes from it (:class:`Saved`
  says what it keeps, and why that is all a restart keeps);
* **observability** -- every transition is published on ``robot/<n>/state``
  (a sealed TRANSITION envelope) and handed to the local recorder, *before* the
  messages it causes are sent, so the supervisor's HLC order respects causality.
  While a robot has no transition to publish it sends a ``CLOCK`` pulse on the
  same key every ``pulse_s``: a watermark that tells the supervisor nothing
  stamped earlier is still to come from it (:class:`swarmrt.runtime.monitor.Monitor`'s
  ``hold_ns``), so a transition held up in the network is not judged out of order;
* **waiting for the supervisor** -- with ``await_supervisor_s``, the robot joins
  the bus (subscriptions and liveliness token) but publishes its boot and starts
  its FSM only once it sees the supervisor's liveliness token (or the wait is
  over): Zenoh keeps no history, so a transition published before the link to
  the supervisor is up would be lost to it.  A robot that starts late is only a
  slow robot to its peers, an interleaving the checker explored.

Within one robot every input runs to completion on the clock's thread; the
transport's handlers only post work to it.
"""

from __future__ import annotations

import logging
import random
from collections import Counter, deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any, Protocol

from swarmrt.core.clock import Clock, Handle
from swarmrt.core.consensus import Decision, Durable, Kind, Msg, Persist, Phase, Role, Send, SetTimer, Timer, Variant
from swarmrt.core.executor import ChanMsg, Executor, Moved, Robot
from swarmrt.core.faults import FaultError, FaultSet, parse_command
from swarmrt.core.hlc import HlcClock
from swarmrt.core.ratelog import RateLog
from swarmrt.core.spec import Action, ChannelKind, Spec, Transition
from swarmrt.core.transport import Transport, keys
from swarmrt.runtime.environment import Environment
from swarmrt.runtime.presence import Change, PresenceTracker
from swarmrt.runtime.substrate import Substrate
from swarmrt.wire import BROADCAST, Envelope, Opener, Rejected, Sealer, consensus_body, to_consensus

__all__ = [
    "DurableStore",
    "MemoryStore",
    "NodeConfig",
    "RobotNode",
    "Saved",
    "next_epoch",
    "saved_from_obj",
    "saved_to_obj",
]

log = logging.getLogger("swarmrt.runtime.node")


@dataclass(frozen=True)
class Saved:
    """What survives a crash: all a restarted robot knows of its earlier incarnations.

    * ``durable`` -- the consensus core's record (:class:`swarmrt.core.consensus.Durable`: round,
      promise, accepted ballot, the round it led and its path), saved at every ``Persist`` before
      the sends that rely on it.  It is exactly what the checker's crash model keeps
      (:mod:`swarmrt.verify.asyncsem`: a crashed robot is ``Down(durable)`` and restarts through
      :meth:`swarmrt.core.executor.Executor.restart` from it); everything else of the core, the FSM
      state, timers, mailboxes and faults in force is volatile, there and here.
    * ``restarts`` -- how many times it restarted (its incarnation number, on every transition).
    * ``epoch`` -- the epoch its frames were sealed under.  The next incarnation seals under a
      higher one (:func:`next_epoch`), so the peers' replay windows, which refuse an epoch below
      the highest seen, never refuse its frames as stale, even when the wall clock stepped back.
    * ``horizon_ns`` -- every frame the robot ever accepted was stamped (HLC wall) below it
      (:meth:`swarmrt.wire.Opener.resume`): the next incarnation refuses anything stamped
      below it as a replay, so a restart does not reopen the replay windows.

    The last two are below the checker's model, which takes the channels as authenticated and
    free of replays; they are what makes that assumption hold across a restart.  All four are as
    durable as the store makes them (:class:`robots.process.FileStore`: past a SIGKILL, and past a
    power loss with ``--fsync``).
    """

    durable: Durable
    restarts: int
    epoch: int = 0
    horizon_ns: int = 0


def next_epoch(saved: Saved | None, wall_ns: int) -> int:
    """The epoch of a new incarnation: its boot time, and above the last incarnation's in any case."""
    return wall_ns if saved is None else max(wall_ns, saved.epoch + 1)


class DurableStore(Protocol):
    def load(self) -> Saved | None: ...

    def save(self, saved: Saved) -> None:
        """Durably, before returning."""
        ...


class MemoryStore:
    """A :class:`DurableStore` in memory (simulator and tests): survives a node, not the process."""

    def __init__(self) -> None:
        self.saved: Saved | None = None

    def load(self) -> Saved | None:
        return self.saved

    def save(self, saved: Saved) -> None:
        self.saved = saved


@dataclass(frozen=True)
class NodeConfig:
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
        return {Timer.RETRY: self.retry_s, Timer.WAIT: self.wait_s, Timer.RESYNC: self.resync_s}[timer]


Sink = Callable[[dict[str, Any]], None]


class RobotNode:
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
        self.mailbox: dict[str, deque[Envelope]] = {}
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

    def _hlc_wall(self) -> int:
        return self.clock.wall_ns() + self.skew_ns

    def _post_later(self, fn: Callable[[], None]) -> None:
        self.clock.call_later(0.0, fn)

    # ------------------------------------------------------------------ life cycle

    def start(self) -> None:
        saved = self.store.load()
        effects: tuple[Any, ...] = ()
        if saved is not None:
            if self.sealer.epoch <= saved.epoch:
                raise ValueError(
                    f"robot {self.me}: epoch {self.sealer.epoch} is not above the last incarnation's "
                    f"{saved.epoch}: its peers would refuse its frames as stale (see next_epoch)"
                )
            self.restarts = saved.restarts + 1
            self.horizon_ns = saved.horizon_ns
            self.robot, effects = self.ex.restart(self.me, saved.durable)
            self.resyncing = self.robot.core is not None and self.robot.core.phase is Phase.RESYNCING
        self._save()
        # what predates this incarnation is refused: what an earlier one accepted, and what no honest
        # peer's clock can still stamp (see swarmrt.wire, "Across the receiver's own restart")
        floor = max(self.horizon_ns, self.clock.wall_ns() - self.opener.max_skew_ns)
        lease = max(1, round(self.config.horizon_lease_s * 1e9))
        self.opener.resume(floor, self.horizon_ns, lease, self._reserve_horizon)
        self.transport.subscribe(keys.msg(self.me), self._on_sample, remote_only=True)
        self.transport.subscribe(keys.BCAST, self._on_sample, remote_only=True)
        self.transport.subscribe(keys.FAULT_NET, self._on_fault_sample)
        if self.config.presence_timeout_s > 0:  # the peers' heartbeats: what keeps their tokens counting
            self.transport.subscribe(keys.ALL_STATS, self._on_stats_sample, remote_only=True)
        self.transport.watch_presence(keys.ALL_ALIVE, self._on_presence)
        self.transport.declare_presence(keys.alive(self.me))
        self._boot_effects = effects
        if self.config.await_supervisor_s > 0:
            self.transport.watch_presence(keys.SUPERVISOR_ALIVE, self._on_supervisor)
            self._await_timer = self.clock.call_later(self.config.await_supervisor_s, self._no_supervisor)
        else:
            self._boot()

    def _on_supervisor(self, key: str, alive: bool) -> None:
        # anyone may declare this token: a forged one only makes the robot boot before the supervisor
        # listens (it may miss the first transitions), as the wait's timeout would anyway
        if alive:
            self.post(self._guarded("supervisor token", self._boot))

    def _no_supervisor(self) -> None:
        if not self._booted and not self.stopped:
            log.warning(
                "robot %d: no supervisor seen within %.1f s; starting without it (it may miss the first transitions)",
                self.me,
                self.config.await_supervisor_s,
            )
            self._boot()

    def _boot(self) -> None:
        if self._booted or self.stopped:
            return
        self._booted = True
        if self._await_timer is not None:
            self._await_timer.cancel()
        state = self.spec.states[self.robot.state]
        self._publish(Moved(state, state, "boot", self._round()))
        effects, self._boot_effects = self._boot_effects, ()
        self._effects(effects)
        for peer in sorted(self.alive):  # the peers seen while waiting
            self._tell_presence(peer)
        delay = max(0.0, (self.config.start_at_ns - self.clock.wall_ns()) / 1e9) if self.config.start_at_ns else 0.0
        self.clock.call_later(delay, self._begin)
        if delay > 0 and self.config.stats_s > 0:
            self._heartbeat()  # waiting for the start: the heartbeat proves this robot's presence meanwhile
        if self.config.pulse_s > 0:
            self._pulse_timer = self.clock.call_later(self.config.pulse_s, self._pulse)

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

    def _begin(self) -> None:
        if self.stopped:
            return
        self.started = True
        self.t0 = self.clock.now()
        self._plan()
        if self.config.stats_s > 0 and self._stats_timer is None:
            self._heartbeat()

    def stop(self, close: bool = True) -> None:
        """A clean shutdown: say so (the supervisor then counts no crash), cancel timers, leave the bus.

        ``close=False`` leaves closing the transport to the caller, who may first give the last
        word a moment to leave (the liveliness token goes with the session, on another path).
        """
        if self.stopped:
            return
        state = self.spec.states[self.robot.state]
        self._publish(Moved(state, state, "stop", self._round()))
        self.stopped = True
        for h in self.timers.values():
            h.cancel()
        self.timers.clear()
        for extra in (self._fault_timer, self._stats_timer, self._pulse_timer, self._await_timer, self._expire_timer):
            if extra is not None:
                extra.cancel()
        if close:
            self.transport.close()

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
        for d in extra:
            self.clock.call_later(at - now + d, lambda: self._deliver(env))

    def _deliver(self, env: Envelope) -> None:
        if self.stopped:
            return
        if env.kind is Kind.PLAIN:
            self._on_plain(env)
            return
        if self.robot.core is None or env.kind > Kind.STATUS:
            self.stats["unexpected"] += 1
            self.log.warning("unexpected", "robot %d got an unexpected %s from %d", self.me, env.kind.name, env.sender)
            return
        msg = to_consensus(env)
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

    # ------------------------------------------------------------------ heartbeat

    def _heartbeat(self) -> None:
        if self.stopped:
            return
        self._publish_stats()
        self._stats_timer = self.clock.call_later(self.config.stats_s, self._heartbeat)

    def stats_body(self) -> dict[str, Any]:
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
        frame = self.sealer.seal(BROADCAST, Kind.STATS, self._round(), self.hlc.now(), self.stats_body())
        self.transport.publish(keys.stats(self.me), frame)

    def _on_timer(self, timer: Timer, handle: Handle) -> None:
        if self.stopped or self.timers.get(timer) is not handle:
            return
        del self.timers[timer]
        self._step(self.ex.timeout(self.robot, timer))

    # ------------------------------------------------------------------ plain channels

    def _on_plain(self, env: Envelope) -> None:
        channel = str(env.body["channel"])
        if channel not in self.spec.channels or channel in self.ex.owned:
            self.stats["unexpected"] += 1
            self.log.warning(
                "unknown-channel", "robot %d got a message on channel %r it does not use", self.me, channel
            )
            return
        box = self.mailbox.setdefault(channel, deque())
        if len(box) >= self.config.mailbox:
            box.popleft()
            self.stats["mailbox-overflow"] += 1
            self.log.warning(
                "mailbox", "robot %d: mailbox of channel %r full, dropped its oldest message", self.me, channel
            )
        box.append(env)
        if self.started:
            self._plan_receive(channel)

    def _plan_receive(self, channel: str) -> None:
        if channel in self.pending_receive or not self.mailbox.get(channel):
            return
        options = self.ex.plain_receives(self.robot, channel)
        if not options:
            return
        t = options[0]
        self.pending_receive.add(channel)
        gen = self.gen
        self.clock.call_later(self._dwell(t, fallback=0.0), lambda: self._receive(gen, channel, t))

    def _receive(self, gen: int, channel: str, t: Transition) -> None:
        self.pending_receive.discard(channel)
        if self.stopped or gen != self.gen or not self.mailbox.get(channel):
            return
        env = self.mailbox[channel].popleft()
        robot, effects = self.ex.receive_plain(self.robot, t)
        self._step((robot, effects), master=env.sender, path=env.body.get("data"))

    # ------------------------------------------------------------------ planning the robot's own work

    def _dwell(self, t: Transition, fallback: float | None = None) -> float:
        d = self.substrate.dwell(t.src, t.dst)
        if d is not None:
            return d
        if fallback is not None:
            return fallback
        return self.env.delay(t.label, self._since_start())

    def _since_start(self) -> float:
        """Seconds since the swarm started: the environment's schedule is shared by every robot."""
        if self.config.start_at_ns:
            return max(0.0, (self.clock.wall_ns() - self.config.start_at_ns) / 1e9)
        return self.clock.now() - self.t0

    def _plan(self) -> None:
        """Schedule what the robot does by itself in its current state (called after every move)."""
        self.gen += 1
        self.pending_receive.clear()
        self.triggered.clear()
        gen = self.gen
        robot = self.robot
        if self.ex.can_send_path(robot):
            t = self._winner_send()
            self.clock.call_later(self._dwell(t, fallback=0.0), lambda: self._path_ready(gen))
        if self.ex.can_release(robot):
            t = self.ex.release_send(robot)
            self.clock.call_later(self._dwell(t, fallback=0.0), lambda: self._release(gen))
        sends = self.ex.plain_sends(robot)
        if sends:  # one send at a time
            send = sends[0]
            self.clock.call_later(self._dwell(send, fallback=0.0), lambda: self._send_plain(gen, send))
        events = self.ex.local_events(robot)
        if events:
            event = self.env.choose(events)  # None: the world will trigger() one when it happens
            if event is not None:
                self.clock.call_later(self._dwell(event), lambda: self._fire(gen, event))
        for channel in list(self.mailbox):
            self._plan_receive(channel)

    def _winner_send(self) -> Transition:
        cons = self.spec.consensus
        assert cons is not None
        for t in self.spec.transitions:
            if t.src == cons.winner and t.action is Action.SEND and t.label == cons.path:
                return t
        raise AssertionError("a consensus spec has a send of the path from the winner state")

    def trigger(self, label: str) -> bool:
        """The world says internal event ``label`` happened (e.g. the camera sees the target).

        It fires after the substrate's compute time for the transition (T), if
        the robot is still in the same state by then.  False when the current
        state has no such event (nothing happens).
        """
        if self.stopped or not self.started:
            return False
        match = [t for t in self.ex.local_events(self.robot) if t.label == label]
        if not match:
            return False
        if label not in self.triggered:
            self.triggered.add(label)
            t, gen = match[0], self.gen
            self.clock.call_later(self._dwell(t, fallback=0.0), lambda: self._fire(gen, t))
        return True

    def _fire(self, gen: int, t: Transition) -> None:
        if self.stopped or gen != self.gen:
            return
        self._step(self.ex.fire(self.robot, t))

    def _path_ready(self, gen: int) -> None:
        if self.stopped or gen != self.gen or not self.ex.can_send_path(self.robot):
            return
        assert self.robot.core is not None
        path = self.env.path_for(self.robot.core.round, self.me)
        self._step(self.ex.path_ready(self.robot, path), master=self.me, path=path)

    def _release(self, gen: int) -> None:
        if self.stopped or gen != self.gen or not self.ex.can_release(self.robot):
            return
        self._step(self.ex.release(self.robot), master=self.me)

    def _send_plain(self, gen: int, t: Transition) -> None:
        if self.stopped or gen != self.gen:
            return
        to = None if self.spec.channels[t.label] is ChannelKind.BROADCAST else self.env.peer()
        path = self.env.path_for(self.step, self.me)
        robot, effects = self.ex.send_plain(self.robot, t, self.me, to)
        self._step((robot, effects), master=self.me, path=path)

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
        self.transport.publish(keys.BCAST if msg.dst == BROADCAST else keys.msg(msg.dst), frame)
        self.stats["sent"] += 1

    def _send_chan(self, m: ChanMsg, path: Hashable) -> None:
        hlc = self.hlc.now()
        body = {"channel": m.channel, "data": path}
        frame = self.sealer.seal(m.dst, Kind.PLAIN, self._round(), hlc, body)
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
        return self.spec.states[self.robot.state]

    def snapshot(self) -> dict[str, Any]:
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


# ---------------------------------------------------------------------- the durable record as plain data


def _tuples(v: Any) -> Any:
    return tuple(_tuples(x) for x in v) if isinstance(v, list | tuple) else v


def saved_to_obj(saved: Saved) -> dict[str, Any]:
    d = saved.durable
    return {
        "round": d.round,
        "promised": list(d.promised) if d.promised else None,
        "accepted": [list(d.accepted[0]), d.accepted[1]] if d.accepted else None,
        "led": d.led,
        "path": d.path,
        "restarts": saved.restarts,
        "epoch": saved.epoch,
        "horizon_ns": saved.horizon_ns,
    }


def saved_from_obj(obj: Any) -> Saved:
    """Inverse of :func:`saved_to_obj`; raises ValueError on anything else."""
    try:
        promised = obj["promised"]
        accepted = obj["accepted"]
        durable = Durable(
            round=int(obj["round"]),
            promised=(int(promised[0]), int(promised[1])) if promised is not None else None,
            accepted=((int(accepted[0][0]), int(accepted[0][1])), int(accepted[1])) if accepted is not None else None,
            led=int(obj["led"]),
            path=_tuples(obj["path"]),
        )
        # a record from before epochs and horizons were kept: neither known (0), as on a first boot
        return Saved(durable, int(obj["restarts"]), int(obj.get("epoch", 0)), int(obj.get("horizon_ns", 0)))
    except (KeyError, TypeError, IndexError, ValueError, AttributeError) as e:
        raise ValueError(f"not a durable record: {e}") from None
