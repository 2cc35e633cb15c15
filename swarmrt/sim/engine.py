"""The deterministic simulator: the real robot, consensus and supervisor code on a discrete-event kernel.

:class:`Sim` runs the :class:`swarmrt.runtime.node.RobotNode` objects the robot processes run
(and so the executor and the consensus core the checker explored), the supervisor's
:class:`swarmrt.runtime.monitor.Monitor` and, with ``world=True``, the pymunk world server
and each robot's :class:`robots.world_env.WorldEnvironment`, on three things:

* a virtual clock (:class:`swarmrt.core.clock.VirtualClock`): a discrete-event kernel
  whose timers fire in time order, ties broken by the order they were set -- so
  one run has one order of events;
* the in-memory transport (:class:`swarmrt.core.transport.MemoryBus`), with each
  robot's substrate model (:mod:`swarmrt.runtime.substrate`) and fault set
  (:mod:`swarmrt.core.faults`) applied on receive exactly as in the robot process;
* one seed: the swarm key, every substrate stream, the environment's schedule,
  the fault draws and the nemesis all derive from it.

Faults come as in the live system: network and clock faults as sealed ``FAULT``
envelopes from the operator on ``fault/net`` (``fault/world`` for the world),
crashes and restarts of a node at an exact instant (its durable record survives),
all from a :class:`swarmrt.sim.scenario.Scenario` played by the same
:class:`~swarmrt.sim.scenario.Timeline` the live runner uses.  Process signals that
need a process (``stop``/``cont``) are refused: use ``kill`` here.

A run's :attr:`SimResult.events` is its full event log (every transition of
every robot, every fault carried out, every verdict), in order, on virtual time;
:meth:`SimResult.digest` hashes it.  The same seed, scenario and code give the
same digest, whatever the process's hash seed: a failing run replays from its
seed (and the git commit, which the callers record).  ``trace=True`` adds a
``deliver`` event for every received message the substrate lets through (when it
was received, when it becomes visible, whether a WiFi stall held it): what
:mod:`swarmrt.lab.race` needs to say why a race happened.  It is off by default,
so the digests of untraced runs are what they were.

With the world, the server draws a robot's camera frame only while that robot is
looking (:meth:`robots.world_env.WorldEnvironment.looking`: it is in a state whose
way out depends on the camera); a robot process ignores frames in the other
states just the same, so nothing the robots do changes.  The map
(``world/topdown``), which only the dashboard reads, is not drawn.

It never stands in for an end-to-end claim; those start real processes.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from swarmrt.core.consensus import Kind, Variant
from swarmrt.core.errors import UsageError
from swarmrt.core.faults import Fault, Heal, command
from swarmrt.core.hlc import Hlc
from swarmrt.core.spec import Spec
from swarmrt.core.transport import MemoryTransport, keys
from swarmrt.runtime.environment import Environment, EnvModel
from swarmrt.runtime.judge import is_safety_verdict
from swarmrt.runtime.monitor import Verdict
from swarmrt.runtime.node import NodeConfig, RobotNode
from swarmrt.runtime.substrate import Profile
from swarmrt.runtime.summary import RunCounts
from swarmrt.sim.localswarm import LocalSwarm
from swarmrt.sim.scenario import Action, Scenario, Timeline
from swarmrt.wire import BROADCAST, OPERATOR, Opener, Sealer

__all__ = ["Sim", "SimResult", "check_world_robots"]

TICK_S = 0.01  # how often the supervisor's monitor is told the time, and the timeline asked what is due


def check_world_robots(robots: int, what: str = "robots") -> None:
    """Refuse, as :class:`UsageError` naming ``what``, a swarm larger than the world server takes."""
    from world.server import MAX_ROBOTS

    if robots > MAX_ROBOTS:
        raise UsageError(f"{what} {robots} with the world: the world server takes at most {MAX_ROBOTS} robots")


@dataclass
class SimResult:
    """One simulated run."""

    seed: int  # the seed of every random choice of the run
    design: str  # the spec's name
    substrate: str  # the substrate profile's name
    robots: int  # robots in the swarm
    variant: str  # the consensus variant's value
    sim_s: float  # seconds of virtual (swarm) time run
    wall_s: float  # seconds of wall-clock time it took
    summary: dict[str, Any]  # the run's summary, in the layout of `swarmrt up`'s summary.json
    verdicts: list[dict[str, Any]]  # the supervisor's verdict lines, in order
    events: list[dict[str, Any]]  # the event log (boots, crashes, faults, records, verdicts): what digest hashes
    last_fault_end_s: float = 0.0  # when the last fault of the timeline ended (0: none)
    progress_s: list[float] = field(default_factory=list)  # the times of the spec's progress labels
    unfired: list[str] = field(default_factory=list)  # the timeline's steps that never fired

    @property
    def counts(self) -> RunCounts:
        """What the simulated supervisor counted, typed (the counts of :attr:`summary`)."""
        return RunCounts.from_mapping(self.summary, "the simulator's summary")

    @property
    def speedup(self) -> float:
        """Virtual seconds run per wall-clock second."""
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.inf

    @property
    def safety_violations(self) -> list[dict[str, Any]]:
        """The verdict lines that are safety violations."""
        return [v for v in self.verdicts if is_safety_verdict(v["verdict"])]

    @property
    def safe(self) -> bool:
        """No safety violation."""
        return not self.safety_violations

    def live_after(self, t: float, within_s: float) -> bool:
        """Some progress label within ``within_s`` after ``t``."""
        return any(t <= p <= t + within_s for p in self.progress_s)

    def digest(self) -> str:
        """SHA-256 of the event log (canonical JSON): equal digests, equal runs."""
        h = hashlib.sha256()
        for e in self.events:
            h.update(json.dumps(e, sort_keys=True, separators=(",", ":"), default=str).encode())
            h.update(b"\n")
        return h.hexdigest()


class Sim(LocalSwarm):
    """A swarm in one process on virtual time; see the module docstring.

    ``spec``, ``profile``, ``robots``, ``seed``, ``env``, ``variant``, ``config``, ``window_ns`` and
    ``stall_ns`` are :class:`~swarmrt.sim.localswarm.LocalSwarm`'s; ``world`` puts the robots in the
    pymunk world; ``trace`` logs every delivered message as an event too; ``traces`` records each
    robot's trace for :mod:`swarmrt.runtime.conform` (LocalSwarm's).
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
        world: bool = False,
        window_ns: int = 5_000_000,
        stall_ns: int = 10_000_000_000,
        trace: bool = False,
        traces: bool = False,
    ) -> None:
        super().__init__(
            spec,
            profile,
            robots=robots,
            seed=seed,
            env=env,
            variant=variant,
            config=config,
            window_ns=window_ns,
            stall_ns=stall_ns,
            traces=traces,
        )
        self.world = world
        self.trace = trace
        self.events: list[dict[str, Any]] = []
        self._seen_records = 0
        self._seen_verdicts = 0
        self.operator = MemoryTransport(self.bus, self.swarm)
        self._op = Sealer(self.key, self.swarm, OPERATOR, 1)
        self._op_hlc = 0
        self.world_server: Any = None
        self.world_envs: dict[int, Any] = {}
        self.t0 = 0.0
        self.started = False
        if world:
            check_world_robots(self.k)
            self._start_world()

    def _post(self, fn: Callable[[], None]) -> None:
        self.clock.call_later(0.0, fn)

    # ------------------------------------------------------------------ the world

    def _start_world(self) -> None:
        from world.protocol import WORLD, WorldOpener, WorldSealer
        from world.scene import WorldConfig
        from world.server import WorldServer
        from world.sim import World

        cfg = WorldConfig.for_substrate(self.profile.substrate, self.k)
        self.world_server = WorldServer(
            World(cfg, self.seed),
            MemoryTransport(self.bus, self.swarm),
            self.clock,
            WorldSealer(self.key, self.swarm, WORLD, now_ns=self.clock.wall_ns),
            WorldOpener(self.key, self.swarm, self.k, now_ns=self.clock.wall_ns),
            post=self._post,
            fault_opener=Opener(self.key, self.swarm, self.k, now_ns=self.clock.wall_ns),
            camera_wanted=self._looking,
            topdown=False,
        )
        self.world_server.start()

    def _looking(self, robot: int) -> bool:
        """Whether ``robot``'s camera matters now: frames for a robot that would ignore them are not drawn."""
        env = self.world_envs.get(robot)
        return env is not None and bool(env.looking())

    def _environment(self, robot: int) -> Environment | None:
        if not self.world:
            return None
        from robots.world_env import WorldEnvironment
        from world.scene import WorldConfig

        env = WorldEnvironment(
            spec=self.spec,
            me=robot,
            robots=self.k,
            seed=self.seed,
            config=WorldConfig.for_substrate(self.profile.substrate, self.k),
            transport=MemoryTransport(self.bus, self.swarm),
            clock=self.clock,
            key=self.key,
            swarm=self.swarm,
            post=self._post,
            env_model=self.env,
        )
        self.world_envs[robot] = env
        return env

    # ------------------------------------------------------------------ robots

    def boot(self, robot: int, environment: Environment | None = None) -> RobotNode:
        """Start robot ``robot`` (in ``environment``; default: its own, or the world's) and log it."""
        env = environment or self._environment(robot)
        node = super().boot(robot, env)
        if self.trace:
            node.tap = self._delivered
        attach = getattr(env, "attach", None)
        if attach is not None:
            attach(node)  # the world environment drives the robot once its node is up
        self._log("boot", robot=robot, restarts=node.restarts)
        return node

    def _delivered(self, d: dict[str, Any]) -> None:
        """A received message the substrate let through (``trace=True``): its arrival, delay and stall."""
        at = round(float(d["at"]) - self.t0, 9)
        self._log("deliver", **{**d, "at": at, "delay": round(float(d["delay"]), 9)})

    def crash(self, robot: int) -> None:
        """Crash robot ``robot`` (its world link too) and log it; a robot that is down stays down."""
        if self.nodes[robot] is None:
            return
        env = self.world_envs.pop(robot, None)
        if env is not None:
            env.stopped = True
            env.transport.close()
        super().crash(robot)
        self._log("crash", robot=robot)

    def start(self) -> None:
        """Start the swarm now: virtual time 0 of the run."""
        self.t0 = self.clock.now()
        self.started = True
        super().start()

    # ------------------------------------------------------------------ faults

    def inject(self, item: Fault | Heal) -> None:
        """Send a network or clock fault now, as the operator does (a sealed FAULT on fault/net)."""
        self._op_hlc = max(self._op_hlc + 1, self.clock.wall_ns())
        frame = self._op.seal(BROADCAST, Kind.FAULT, -1, Hlc(self._op_hlc, 0), command(item))
        self._log("fault", what=item.text(), id=item.id if isinstance(item, Fault) else None)
        self.operator.publish(keys.FAULT_NET, frame)

    def pause_world(self, seconds: float) -> None:
        """Pause the world's physics for ``seconds``, as the operator does (needs ``world=True``)."""
        if self.world_server is None:
            raise UsageError("pause-world needs the world (Sim(world=True))")
        self._op_hlc = max(self._op_hlc + 1, self.clock.wall_ns())
        body = {"action": "pause", "args": {"for_s": float(seconds)}}
        self._log("fault", what=f"pause-world {seconds:g} s", id=None)
        self.operator.publish(keys.FAULT_WORLD, self._op.seal(BROADCAST, Kind.FAULT, -1, Hlc(self._op_hlc, 0), body))

    def carry_out(self, a: Action) -> None:
        """Do a timeline's action ``a``: a fault, a world pause, a kill or a restart."""
        if a.item is not None:
            self.inject(a.item)
        elif a.do == "pause-world":
            self.pause_world(float(a.for_s or 0.0))
        elif a.do == "kill":
            assert a.robot is not None
            self.crash(a.robot)
        elif a.do == "restart":
            assert a.robot is not None
            self.crash(a.robot)
            self.boot(a.robot)
        else:
            raise UsageError(f"{a.step.id}: {a.do} needs a real process (in the simulator use kill, for: S)")

    # ------------------------------------------------------------------ running

    def play(self, scenario: Scenario | None, duration: float) -> SimResult:
        """Start, play ``scenario`` (if any) for ``duration`` s of virtual time, finish; the result."""
        for s in scenario.steps if scenario else ():
            if s.do in ("stop", "cont"):
                raise UsageError(
                    f"{scenario.path if scenario else ''}: step {s.id}: {s.do} needs a real process; "
                    "in the simulator use kill (with for: S to restart)"
                )
        timeline = Timeline(scenario, self.k) if scenario is not None else None
        wall0 = time.perf_counter()
        if not self.started:
            self.start()
        end = self.t0 + duration
        while self.clock.now() < end - 1e-12:
            self.clock.run(until=min(end, self.clock.now() + TICK_S))
            self._tick()
            t = self.clock.now() - self.t0
            self._drain(timeline, t)
            if timeline is not None:
                for a in timeline.due(t):
                    self.carry_out(a)
        summary = self.finish()
        self._drain(timeline, self.clock.now() - self.t0)
        wall = time.perf_counter() - wall0
        return SimResult(
            seed=self.seed,
            design=self.spec.name,
            substrate=self.profile.substrate,
            robots=self.k,
            variant=self.variant.value,
            sim_s=duration,
            wall_s=wall,
            summary=summary,
            verdicts=[e for e in self.events if e["kind"] == "verdict"],
            events=self.events,
            last_fault_end_s=timeline.last_fault_end if timeline else 0.0,
            progress_s=[e["t"] for e in self.events if e["kind"] == "transition" and e["label"] in self.spec.progress],
            unfired=[s.id for s in timeline.waiting()] if timeline else [],
        )

    def _drain(self, timeline: Timeline | None, t: float) -> None:
        """Move new transitions and verdicts into the event log (and the timeline's triggers)."""
        while self._seen_records < len(self.records):
            r = self.records[self._seen_records]
            self._seen_records += 1
            rt = round((r["wall_ns"] - self.clock.wall_ns()) / 1e9 + t, 9)
            self.events.append({"kind": "transition", "t": rt, **{k: v for k, v in r.items() if k != "wall_ns"}})
            if timeline is not None:
                timeline.saw(t, int(r["robot"]), str(r["dst"]))
        while self._seen_verdicts < len(self.verdicts):
            v: Verdict = self.verdicts[self._seen_verdicts]
            self._seen_verdicts += 1
            self.events.append({"kind": "verdict", "t": round(t, 9), **v.as_dict()})

    def _log(self, kind: str, **fields: Any) -> None:
        self.events.append({"kind": kind, "t": round(self.clock.now() - self.t0, 9), **fields})
