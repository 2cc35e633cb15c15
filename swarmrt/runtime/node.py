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

from typing import Any

from swarmrt.core.consensus import Phase
from swarmrt.core.executor import Moved
from swarmrt.core.transport import keys
from swarmrt.runtime._node_core import NodeConfig, log
from swarmrt.runtime._node_inputs import _NodeInputs
from swarmrt.runtime.trace import durable_to_obj

__all__ = ["NodeConfig", "RobotNode"]


class RobotNode(_NodeInputs):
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

    The node is built in three layers below this one, each in its own module: the state,
    effects and publishing (:mod:`swarmrt.runtime._node_core`), what the robot does by itself in
    a state (:mod:`swarmrt.runtime._node_planning`), and what reaches it
    (:mod:`swarmrt.runtime._node_inputs`); this class adds the life cycle.
    """

    # ------------------------------------------------------------------ life cycle

    def start(self) -> None:
        """Resume from the durable record (if any), join the bus and boot (or wait for the supervisor first)."""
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
        durable = durable_to_obj(saved.durable) if saved is not None else None
        self._trace("start", durable=durable, restarts=self.restarts, epoch=self.sealer.epoch)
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
