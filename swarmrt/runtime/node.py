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
* **durability** -- ``Persist`` effects go to a :class:`swarmrt.runtime.durable.DurableStore`
  before the sends that rely on them; a restarted robot resumes from it
  (:class:`swarmrt.runtime.durable.Saved` says what it keeps, and why that is all a restart keeps);
* **observability** -- every transition is published on ``robot/<n>/state``
  (a sealed TRANSITION envelope) and handed to the local recorder, *before* the
  messages it causes are sent, so the supervisor's HLC order respects causality.
  While a robot has no transition to publish it sends a ``CLOCK`` pulse on the
  same key every ``pulse_s``: a watermark that tells the supervisor nothing
  stamped earlier is still to come from it (:class:`swarmrt.runtime.monitor.Monitor`'s
  ``hold_ns``), so a transition held up in the network is not judged out of order;
* **its trace** -- with ``trace`` set (the robot process sets it to its recorder), every input
  the executor takes and every frame the robot sends is handed to it as a record
  (:mod:`swarmrt.runtime.trace`), before its effects: what ``swarmrt conform`` replays against
  the model (:mod:`swarmrt.runtime.conform`);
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

from collections import Counter
from collections.abc import Callable
from typing import Any

from swarmrt.core.clock import Clock, Handle
from swarmrt.core.consensus import Phase, Timer, Variant
from swarmrt.core.executor import Moved, Robot
from swarmrt.core.faults import FaultSet
from swarmrt.core.hlc import HlcClock
from swarmrt.core.spec import Spec
from swarmrt.core.transport import Transport, keys
from swarmrt.runtime._node_driver import Driver
from swarmrt.runtime._node_faults import InjectedFaults
from swarmrt.runtime._node_inputs import Inputs
from swarmrt.runtime._node_peers import Peers
from swarmrt.runtime._node_planning import Planner
from swarmrt.runtime._node_publisher import Publisher
from swarmrt.runtime._node_state import NodeConfig, NodeState, Sink, log
from swarmrt.runtime.durable import DurableStore
from swarmrt.runtime.environment import Environment
from swarmrt.runtime.presence import PresenceTracker
from swarmrt.runtime.substrate import Substrate
from swarmrt.runtime.trace import durable_to_obj
from swarmrt.wire import Opener, Sealer

__all__ = ["NodeConfig", "RobotNode"]


class RobotNode:
    """One robot at run time: the module docstring says what it does; this, how it is built.

    The constructor's parameters, all keyword-only:

    * ``spec`` -- the robot FSM (with its consensus block, if any); ``me`` is this robot's id
      among ``robots`` robots;
    * ``clock`` -- the time and the loop every input runs on (wall or virtual);
    * ``transport`` -- the bus (Zenoh, or the simulator's in-memory bus);
    * ``sealer`` and ``opener`` -- seal what the robot sends (under its incarnation's epoch,
      :func:`swarmrt.runtime.durable.next_epoch`) and open and check what it receives;
    * ``substrate`` -- the testbed's timing matrix T and link emulation, applied on receive;
    * ``environment`` -- the world: when events happen, what the detection says, the paths;
    * ``store`` -- where the durable record is kept (:class:`swarmrt.runtime.durable.DurableStore`);
      :meth:`start` resumes from it when it holds one;
    * ``post`` -- hands work from the transport's threads to the clock's loop (default: a
      zero-delay call on the clock, for a single-threaded bus);
    * ``sink`` -- receives every transition as a record, before the messages it causes are
      sent (the local recorder; None: none);
    * ``variant`` -- the consensus variant to run (the correct one, or a flawed one for the checker's
      counterexamples);
    * ``config`` -- the :class:`NodeConfig` (default: its defaults); a presence timeout needs
      heartbeats more often than it (ValueError otherwise);
    * ``seed`` -- seeds the injected faults' randomness (with the robot's id).

    The node is composed of parts that each own one idea and share one
    :class:`swarmrt.runtime._node_state.NodeState` (the wiring and what more than one part
    changes): the publisher seals and sends (:mod:`swarmrt.runtime._node_publisher`), the driver
    applies the core's effects, timers and durable record (:mod:`swarmrt.runtime._node_driver`),
    the planner schedules what the robot does by itself in a state
    (:mod:`swarmrt.runtime._node_planning`), the inputs open what reaches it and route it on
    (:mod:`swarmrt.runtime._node_inputs`), the peers tell the core who is up
    (:mod:`swarmrt.runtime._node_peers`), and the injected faults apply the fault commands
    (:mod:`swarmrt.runtime._node_faults`).  This class wires them and owns the life cycle; its
    attributes are views of the parts.
    """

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
        self._state = NodeState(
            spec=spec,
            me=me,
            robots=robots,
            clock=clock,
            transport=transport,
            sealer=sealer,
            opener=opener,
            substrate=substrate,
            environment=environment,
            store=store,
            post=post,
            variant=variant,
            config=config,
            seed=seed,
        )
        self._publisher = Publisher(self._state, sink)
        self._driver = Driver(self._state, self._publisher)
        self._planner = Planner(self._state, self._driver)
        self._driver.on_move = self._planner.plan
        self._peers = Peers(self._state, self._driver)
        self._faults = InjectedFaults(self._state, self._peers, self._publisher)
        self._inputs = Inputs(self._state, self._driver, self._planner, self._peers, self._faults)
        self._await_timer: Handle | None = None
        self._boot_effects: tuple[Any, ...] = ()

    # ------------------------------------------------------------------ life cycle

    def start(self) -> None:
        """Resume from the durable record (if any), join the bus and boot (or wait for the supervisor first)."""
        st, driver, inputs = self._state, self._driver, self._inputs
        saved = st.store.load()
        effects: tuple[Any, ...] = ()
        if saved is not None:
            if st.sealer.epoch <= saved.epoch:
                raise ValueError(
                    f"robot {st.me}: epoch {st.sealer.epoch} is not above the last incarnation's "
                    f"{saved.epoch}: its peers would refuse its frames as stale (see next_epoch)"
                )
            st.restarts = saved.restarts + 1
            driver.horizon_ns = saved.horizon_ns
            st.robot, effects = st.ex.restart(st.me, saved.durable)
            st.resyncing = st.robot.core is not None and st.robot.core.phase is Phase.RESYNCING
        if st.trace is not None:
            durable = durable_to_obj(saved.durable) if saved is not None else None
            st.record("start", durable=durable, restarts=st.restarts, epoch=st.sealer.epoch)
        driver.save()
        # what predates this incarnation is refused: what an earlier one accepted, and what no honest
        # peer's clock can still stamp (see swarmrt.wire, "Across the receiver's own restart")
        floor = max(driver.horizon_ns, st.clock.wall_ns() - st.opener.max_skew_ns)
        lease = max(1, round(st.config.horizon_lease_s * 1e9))
        st.opener.resume(floor, driver.horizon_ns, lease, driver.reserve_horizon)
        st.transport.subscribe(keys.msg(st.me), inputs.on_sample, remote_only=True)
        st.transport.subscribe(keys.BCAST, inputs.on_sample, remote_only=True)
        st.transport.subscribe(keys.FAULT_NET, inputs.on_fault_sample)
        if st.config.presence_timeout_s > 0:  # the peers' heartbeats: what keeps their tokens counting
            st.transport.subscribe(keys.ALL_STATS, inputs.on_stats_sample, remote_only=True)
        st.transport.watch_presence(keys.ALL_ALIVE, inputs.on_presence)
        st.transport.declare_presence(keys.alive(st.me))
        self._boot_effects = effects
        if st.config.await_supervisor_s > 0:
            st.transport.watch_presence(keys.SUPERVISOR_ALIVE, self._on_supervisor)
            self._await_timer = st.clock.call_later(st.config.await_supervisor_s, self._no_supervisor)
        else:
            self._boot()

    def _on_supervisor(self, key: str, alive: bool) -> None:
        # anyone may declare this token: a forged one only makes the robot boot before the supervisor
        # listens (it may miss the first transitions), as the wait's timeout would anyway
        if alive:
            self._state.post(self._inputs.guarded("supervisor token", self._boot))

    def _no_supervisor(self) -> None:
        st = self._state
        if not st.booted and not st.stopped:
            log.warning(
                "robot %d: no supervisor seen within %.1f s; starting without it (it may miss the first transitions)",
                st.me,
                st.config.await_supervisor_s,
            )
            self._boot()

    def _boot(self) -> None:
        st = self._state
        if st.booted or st.stopped:
            return
        st.booted = True
        if self._await_timer is not None:
            self._await_timer.cancel()
        state = st.spec.states[st.robot.state]
        self._publisher.publish(Moved(state, state, "boot", st.round()))
        effects, self._boot_effects = self._boot_effects, ()
        self._driver.effects(effects)
        for peer in sorted(st.alive):  # the peers seen while waiting
            self._peers.tell_presence(peer)
        delay = max(0.0, (st.config.start_at_ns - st.clock.wall_ns()) / 1e9) if st.config.start_at_ns else 0.0
        st.clock.call_later(delay, self._begin)
        if delay > 0 and st.config.stats_s > 0:
            self._publisher.heartbeat()  # waiting for the start: the heartbeat proves this robot's presence meanwhile
        if st.config.pulse_s > 0:
            self._publisher.pulse_timer = st.clock.call_later(st.config.pulse_s, self._publisher.pulse)

    def _begin(self) -> None:
        st = self._state
        if st.stopped:
            return
        st.started = True
        st.t0 = st.clock.now()
        self._planner.plan()
        if st.config.stats_s > 0 and self._publisher.stats_timer is None:
            self._publisher.heartbeat()

    def stop(self, close: bool = True) -> None:
        """A clean shutdown: say so (the supervisor then counts no crash), cancel timers, leave the bus.

        ``close=False`` leaves closing the transport to the caller, who may first give the last
        word a moment to leave (the liveliness token goes with the session, on another path).
        """
        st = self._state
        if st.stopped:
            return
        state = st.spec.states[st.robot.state]
        self._publisher.publish(Moved(state, state, "stop", st.round()))
        st.stopped = True
        for h in self._driver.timers.values():
            h.cancel()
        self._driver.timers.clear()
        pub = self._publisher
        for extra in (
            self._faults.fault_timer,
            pub.stats_timer,
            pub.pulse_timer,
            self._await_timer,
            self._peers.expire_timer,
        ):
            if extra is not None:
                extra.cancel()
        if close:
            st.transport.close()

    # ------------------------------------------------------------------ what the world and the callers use

    def trigger(self, label: str) -> bool:
        """The world says internal event ``label`` happened (e.g. the camera sees the target).

        It fires after the substrate's compute time for the transition (T), if
        the robot is still in the same state by then.  False when the current
        state has no such event (nothing happens).
        """
        return self._planner.trigger(label)

    def state_name(self) -> str:
        """The name of the FSM state the robot is in."""
        return self._state.state_name()

    def stats_body(self) -> dict[str, Any]:
        """The heartbeat's body: state, incarnation, counters, per-sender links and the faults in force."""
        return self._publisher.stats_body()

    def snapshot(self) -> dict[str, Any]:
        """Everything the node counts, as plain data (the robot process writes it to its stats file)."""
        st, peers = self._state, self._peers
        core = st.robot.core
        return {
            "robot": st.me,
            "state": st.state_name(),
            "round": core.round if core else -1,
            "phase": core.phase.name if core else None,
            "restarts": st.restarts,
            "stats": dict(st.stats),
            "rejected": dict(st.opener.rejected),
            "peers_up": sorted(p for p, up in st.alive.items() if up),
            "presence": {"timeout_s": peers.presence.timeout_s, **dict(peers.presence.counts)},
            "substrate": st.substrate.stats.as_dict(),
            "links": {
                str(src): {"delivered": int(v[0]), "lost": int(v[1]), "faulted": int(v[2])}
                for src, v in sorted(st.links.items())
            },
            "faults": {
                "dropped": dict(st.faults.dropped),
                "duplicated": st.faults.duplicated,
                "commands": list(self._faults.fault_log),
            },
        }

    # ------------------------------------------------------------------ views of the parts

    @property
    def spec(self) -> Spec:
        """The robot FSM the node runs."""
        return self._state.spec

    @property
    def me(self) -> int:
        """This robot's id."""
        return self._state.me

    @property
    def k(self) -> int:
        """How many robots the swarm has."""
        return self._state.k

    @property
    def config(self) -> NodeConfig:
        """The node's settings."""
        return self._state.config

    @property
    def clock(self) -> Clock:
        """The clock every input runs on."""
        return self._state.clock

    @property
    def transport(self) -> Transport:
        """The bus the node is on."""
        return self._state.transport

    @property
    def sealer(self) -> Sealer:
        """Seals what the robot sends, under its incarnation's epoch."""
        return self._state.sealer

    @property
    def opener(self) -> Opener:
        """Opens and checks what the robot receives (its ``rejected`` counts the refused frames)."""
        return self._state.opener

    @property
    def robot(self) -> Robot:
        """The robot's FSM state and consensus core, as the executor last left them."""
        return self._state.robot

    @property
    def restarts(self) -> int:
        """This incarnation's number: how many times the robot restarted from its durable record."""
        return self._state.restarts

    @property
    def step(self) -> int:
        """How many transitions this incarnation has published."""
        return self._state.step

    @property
    def started(self) -> bool:
        """Whether the FSM runs (the swarm's start time has come)."""
        return self._state.started

    @property
    def stopped(self) -> bool:
        """Whether the node has stopped: it then ignores every input and timer.

        Setting it stops the node without a last word (the simulator's crash).
        """
        return self._state.stopped

    @stopped.setter
    def stopped(self, value: bool) -> None:
        self._state.stopped = value

    @property
    def stats(self) -> Counter[str]:
        """The node's counters (sent, received, rejected, transitions, ...)."""
        return self._state.stats

    @property
    def links(self) -> dict[int, list[float]]:
        """Per sender: [delivered, lost, faulted, delay sum (s)]."""
        return self._state.links

    @property
    def alive(self) -> dict[int, bool]:
        """Per peer: whether presence says it is alive."""
        return self._state.alive

    @property
    def seen_up(self) -> dict[int, bool]:
        """Per peer: what the core was told (liveliness, minus partitions)."""
        return self._peers.seen_up

    @property
    def presence(self) -> PresenceTracker:
        """The tracker that decides from tokens and sealed frames whether a peer is up."""
        return self._peers.presence

    @property
    def faults(self) -> FaultSet:
        """The injected faults in force, and what they did."""
        return self._state.faults

    @property
    def fault_log(self) -> list[dict[str, Any]]:
        """The latest fault commands received (at most 256): when, what, and which faults they ended."""
        return self._faults.fault_log

    @property
    def skew_ns(self) -> int:
        """The injected offset of the robot's HLC (a ``skew`` fault), in nanoseconds."""
        return self._state.skew_ns

    @property
    def hlc(self) -> HlcClock:
        """The robot's hybrid logical clock, which stamps every frame it sends."""
        return self._state.hlc

    @property
    def timers(self) -> dict[Timer, Handle]:
        """The core's timers that are set, by kind."""
        return self._driver.timers

    @property
    def horizon_ns(self) -> int:
        """The replay horizon as last saved in the durable record."""
        return self._driver.horizon_ns

    @property
    def tap(self) -> Sink | None:
        """An observer of every received message the substrate lets through (the simulator's trace), or None.

        It changes nothing: it is told when a message arrived, when it becomes visible, and whether a
        stall held it.
        """
        return self._inputs.tap

    @tap.setter
    def tap(self, fn: Sink | None) -> None:
        self._inputs.tap = fn

    @property
    def trace(self) -> Sink | None:
        """The recorder of every input the executor takes and every frame the robot sends, or None.

        Each record (:mod:`swarmrt.runtime.trace`) is handed to it before its effects: what
        ``swarmrt conform`` replays against the model (:mod:`swarmrt.runtime.conform`). It changes
        nothing.
        """
        return self._state.trace

    @trace.setter
    def trace(self, fn: Sink | None) -> None:
        self._state.trace = fn
