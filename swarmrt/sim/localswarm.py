"""A whole swarm in one process: robot nodes on the in-memory bus, on a virtual clock.

The same :class:`swarmrt.runtime.node.RobotNode` objects the robot processes run, with
the in-memory adapter of the transport port and the virtual clock: fast,
deterministic from the seed, and able to crash and restart a robot at an
exact instant.  Unit tests use it; the deterministic simulator builds on it.
It never stands in for an end-to-end claim -- those start real processes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from swarmrt.core.clock import VirtualClock
from swarmrt.core.consensus import Kind, Variant
from swarmrt.core.spec import Spec
from swarmrt.core.transport import MemoryBus, MemoryTransport, keys
from swarmrt.runtime.durable import MemoryStore
from swarmrt.runtime.environment import AbstractEnvironment, Environment, EnvModel
from swarmrt.runtime.monitor import Monitor, Verdict, event_of, pulse_of
from swarmrt.runtime.node import NodeConfig, RobotNode
from swarmrt.runtime.recording import TRANSITION_TOPIC
from swarmrt.runtime.substrate import Profile, Substrate
from swarmrt.runtime.trace import TRACE_TOPIC
from swarmrt.wire import Decoded, Opener, Sealer, generate_key

__all__ = ["LocalSwarm"]


class LocalSwarm:
    """``robots`` nodes of ``spec`` (default: the spec's count) on one bus and one virtual clock, under a monitor.

    ``profile`` is the substrate every robot emulates and ``seed`` seeds every source of
    randomness (substrates, environments, the key).  ``env`` sets the abstract environment's
    model (default: one at the profile's speed), ``variant`` the consensus protocol, ``config``
    the nodes' settings; ``window_ns`` and ``stall_ns`` are the monitor's reorder window and
    stall limit.  Verdicts collect in ``verdicts``, the nodes' records in ``records``.  With
    ``traces``, each robot's incarnations also collect in ``traces`` as the robot process records
    them (:mod:`swarmrt.runtime.trace`): ``(topic, record)`` lists, one per boot, for
    :func:`swarmrt.runtime.conform.check`.
    """

    def __init__(
        self,
        spec: Spec,
        profile: Profile,
        *,
        robots: int | None = None,
        seed: int = 1,
        env: EnvModel | None = None,
        variant: Variant = Variant.CORRECT,
        config: NodeConfig | None = None,
        window_ns: int = 5_000_000,
        stall_ns: int = 10_000_000_000,
        traces: bool = False,
    ) -> None:
        import random

        self.spec = spec
        self.profile = profile
        self.k = robots or spec.robots
        self.seed = seed
        self.env = env or EnvModel(speed=profile.speed)
        self.variant = variant
        self.clock = VirtualClock()
        self.config = config or NodeConfig(start_at_ns=self.clock.wall_ns())
        self.bus = MemoryBus()
        self.swarm = "local"
        self.key = generate_key(random.Random(seed))
        self.stores = [MemoryStore() for _ in range(self.k)]
        self.nodes: list[RobotNode | None] = [None] * self.k
        self.epochs = [0] * self.k
        self.monitor = Monitor(spec, self.k, window_ns=window_ns, stall_ns=stall_ns)
        self.verdicts: list[Verdict] = []
        self.watch = MemoryTransport(self.bus, self.swarm)
        # every opener here is one swarm's, so a frame is authenticated and decoded once, not once per receiver
        self.decoded = Decoded(self.key, self.swarm, self.k)
        self.opener = Opener(self.key, self.swarm, self.k, shared=self.decoded)
        self.watch.subscribe(keys.ALL_STATES, self._on_state)
        self.watch.watch_presence(keys.ALL_ALIVE, self._on_presence)
        self.records: list[dict[str, Any]] = []
        self.record_traces = traces
        self.traces: dict[int, list[list[tuple[str, dict[str, Any]]]]] = {}

    # ------------------------------------------------------------------ robots

    def boot(self, robot: int, environment: Environment | None = None) -> RobotNode:
        """Start robot ``robot`` (again, from its durable record); ``environment``: the abstract one if None."""
        self.epochs[robot] += 1
        sink: Callable[[dict[str, Any]], None] = self.records.append
        if self.record_traces:
            incarnations = self.traces.setdefault(robot, [])
            mine: list[tuple[str, dict[str, Any]]] = []
            incarnations.append(mine)
            mine.append((TRACE_TOPIC, {"kind": "run", "robot": robot, "incarnation": len(incarnations) - 1}))

            def sink(rec: dict[str, Any]) -> None:
                self.records.append(rec)
                mine.append((TRANSITION_TOPIC, rec))

        node = RobotNode(
            spec=self.spec,
            me=robot,
            robots=self.k,
            clock=self.clock,
            transport=MemoryTransport(self.bus, self.swarm),
            sealer=Sealer(self.key, self.swarm, robot, self.epochs[robot]),
            opener=Opener(self.key, self.swarm, self.k, shared=self.decoded),
            substrate=Substrate(self.profile, self.seed, robot),  # as the robot process: --seed
            environment=environment or AbstractEnvironment(self.seed, robot, self.k, self.env),
            store=self.stores[robot],
            sink=sink,
            variant=self.variant,
            config=self.config,
            seed=self.seed,
        )
        self.nodes[robot] = node
        if self.record_traces:
            node.trace = lambda rec: mine.append((TRACE_TOPIC, rec))
        node.start()
        return node

    def start(self) -> None:
        """Boot every robot, at the current virtual time."""
        for i in range(self.k):
            self.boot(i)

    def crash(self, robot: int) -> None:
        """The robot dies at once: no last word, its transport just goes away."""
        node = self.nodes[robot]
        if node is not None:
            node.stopped = True
            for h in node.timers.values():
                h.cancel()
            node.transport.close()
            self.nodes[robot] = None

    def run_for(self, seconds: float) -> None:
        """Move virtual time on by ``seconds``, letting the monitor look every 10 ms on the way."""
        end = self.clock.now() + seconds
        while self.clock.now() < end:
            self.clock.run(until=min(end, self.clock.now() + 0.01))
            self._tick()

    def at(self, when: float, fn: Callable[[], None]) -> None:
        """Call ``fn`` at virtual time ``when`` (or next, if that has passed): a crash or a boot on cue."""
        self.clock.call_later(max(0.0, when - self.clock.now()), fn)

    def finish(self) -> dict[str, Any]:
        """Release what the monitor still holds and return its summary of the run."""
        self.verdicts.extend(self.monitor.finish(self.clock.wall_ns()))
        return self.monitor.summary()

    # ------------------------------------------------------------------ the supervisor's view

    def _tick(self) -> None:
        self.verdicts.extend(self.monitor.tick(self.clock.wall_ns()))

    def _on_state(self, key: str, payload: bytes) -> None:
        env = self.opener.open(payload)
        if env.kind is Kind.CLOCK:
            self.monitor.clock(*pulse_of(env))
            return
        self.monitor.submit(event_of(env, self.clock.wall_ns()))

    def _on_presence(self, key: str, alive: bool) -> None:
        robot = keys.robot_of(key)
        if robot is None:
            return
        if alive:
            self.monitor.robot_up(robot, self.clock.wall_ns())
        else:
            self.monitor.robot_down(robot, self.clock.wall_ns())
