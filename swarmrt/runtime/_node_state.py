"""What every part of a robot node shares: its settings, its wiring and the state they all read.

:class:`swarmrt.runtime.node.RobotNode` (documented there) is composed of parts that each own one
idea: the publisher (:mod:`swarmrt.runtime._node_publisher`), the driver
(:mod:`swarmrt.runtime._node_driver`), the planner (:mod:`swarmrt.runtime._node_planning`), the
inputs (:mod:`swarmrt.runtime._node_inputs`), the peers (:mod:`swarmrt.runtime._node_peers`) and
the injected faults (:mod:`swarmrt.runtime._node_faults`).  They all hold the same
:class:`NodeState`: what more than one of them reads or changes.  What only one part uses is that
part's own.
"""

from __future__ import annotations

import logging
import random
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from swarmrt.core.clock import Clock
from swarmrt.core.consensus import Timer, Variant
from swarmrt.core.executor import Executor, Robot
from swarmrt.core.faults import FaultSet
from swarmrt.core.hlc import HlcClock
from swarmrt.core.ratelog import RateLog
from swarmrt.core.spec import Spec
from swarmrt.core.transport import Transport
from swarmrt.runtime.durable import DurableStore
from swarmrt.runtime.environment import Environment
from swarmrt.runtime.substrate import Substrate
from swarmrt.wire import Opener, Sealer

__all__ = ["NodeConfig", "NodeState", "Sink", "log"]

log = logging.getLogger("swarmrt.runtime.node")  # one logger for the whole node, whichever part logs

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


class NodeState:
    """The state a robot node's parts share: the wiring they all use and the values more than one of them changes.

    The parameters are :class:`swarmrt.runtime.node.RobotNode`'s (documented there), less the
    ``sink``, which only the publisher uses: ``spec``, ``me``, ``robots``, ``clock``, ``transport``,
    ``sealer``, ``opener``, ``substrate``, ``environment``, ``store``, ``post``, ``variant``,
    ``config`` and ``seed``.  A presence timeout that heartbeats do not beat is a ValueError.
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
        self.skew_ns = 0  # the injected HLC offset in force (a ``skew`` fault)
        self.hlc = HlcClock(self.hlc_wall)
        self.robot: Robot = self.ex.start(me)
        self.restarts = 0
        self.step = 0  # transitions published by this incarnation
        self.booted = False  # the boot is published (not still waiting for the supervisor)
        self.started = False  # the FSM runs (the swarm's start time has come)
        self.t0 = 0.0  # clock time of the start
        self.stopped = False
        self.resyncing = False  # a restarted robot not yet back in a round
        self.stats: Counter[str] = Counter()
        self.ratelog = RateLog(log)
        self.links: dict[int, list[float]] = {}  # sender -> [delivered, lost, faulted, delay sum (s)]
        self.alive: dict[int, bool] = {}  # peer -> its liveliness
        # Optional recorder of every input the executor takes and every message sent (swarmrt.runtime.trace),
        # for checking the run against the model afterwards.  It changes nothing.
        self.trace: Sink | None = None

    def record(self, kind: str, **fields: Any) -> None:
        """Hand the trace record ``kind`` with ``fields`` (and the wall time) to ``trace``, if it is set."""
        if self.trace is not None:
            self.trace({"kind": kind, **fields, "wall_ns": self.clock.wall_ns()})

    def hlc_wall(self) -> int:
        """The wall time the HLC stamps with: the clock's, offset by the injected skew."""
        return self.clock.wall_ns() + self.skew_ns

    def _post_later(self, fn: Callable[[], None]) -> None:
        self.clock.call_later(0.0, fn)

    def round(self) -> int:
        """The consensus round the robot is in (-1 without a consensus block)."""
        return self.robot.core.round if self.robot.core else -1

    def state_name(self) -> str:
        """The name of the FSM state the robot is in."""
        return self.spec.states[self.robot.state]
