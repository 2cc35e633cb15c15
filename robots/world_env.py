"""The robot in the pymunk world: the environment port backed by the world server.

This replaces the abstract environment when a swarm runs with ``--world``.  The
robot subscribes to the world's state and to its own camera frames, and
publishes actuator commands; the FSM's internal events now come from what the
robot perceives and does:

* ``locate`` fires when the camera shows a potential object -- the target or a
  decoy (colour segmentation and contours, :mod:`robots.perception`); after
  rejecting a decoy a robot looks past decoys for a while;
* ``detect`` / ``reject`` is the classification of the latest frame, after the
  substrate's compute time for the transition (Table I's T);
* the path finder computes the symmetric approach pattern and a collision-free
  path per robot (:mod:`robots.planning`), and sends them in the path message;
* in ``path_following`` the robot follows its own path (pure pursuit), then
  pushes the object with the others; ``transported`` fires when the world
  reports the object inside the goal zone (a new episode begins).

Idle robots random-walk with obstacle avoidance; robots that identify, wait or
compute stand still.  Event names the world does not know fall back to the
abstract model's timing, so any spec still runs.
"""

from __future__ import annotations

import logging
import math
import random
from collections.abc import Hashable, Sequence
from typing import Any, Protocol

from robots.control import WalkState, pure_pursuit, push, random_walk
from robots.perception import classify, detect
from robots.planning import approach_points, approach_standoff, path_from_wire, path_to_wire, plan_paths
from swarmrt.core.clock import Clock
from swarmrt.core.ratelog import RateLog
from swarmrt.core.spec import Action, Spec, Transition
from swarmrt.core.transport import Transport
from swarmrt.runtime.environment import AbstractEnvironment, EnvModel
from swarmrt.runtime.substrate import Geometry
from world.protocol import WorldOpener, WorldRejected, WorldSealer
from world.render import decode_frame
from world.scene import DECOY_RGBS, ROBOT_RGB, TARGET_RGB, Command, Pose, Scene, Thing, WorldConfig

__all__ = ["WorldEnvironment"]

log = logging.getLogger("robots.world")

LOCATE, DETECT, REJECT, TRANSPORTED = "locate", "detect", "reject", "transported"

# The infrared transceivers sit on top of the robots, 0.2 m above the floor: only taller things block the beam.
# (With a beam at the objects' height, robots gathered around the object could not hear each other at all.)
IR_BEAM_HEIGHT = 0.2
DECOY_MEMORY_S = 8.0  # after rejecting a decoy, a robot looks past decoys for this long


class Trigger(Protocol):
    """What the world environment drives: a robot node, told when an internal event happens."""

    def trigger(self, label: str) -> bool:
        """Internal event ``label`` happened; False when the robot's state has no such event."""
        ...


class WorldEnvironment:
    """One robot's senses and muscles in the world server's arena.

    It is robot ``me`` of ``robots`` running ``spec``, seeded by the swarm's ``seed``, in the arena
    ``config`` describes.  It talks to the world server over ``transport`` (the world's frames
    sealed with ``key`` for swarm ``swarm``), runs its control loop at ``control_hz`` on ``clock``,
    and hands the transport's inputs to the loop through ``post``.  ``env_model`` gives the
    durations and weights of the events the world does not decide (see :class:`EnvModel`).
    """

    def __init__(
        self,
        *,
        spec: Spec,
        me: int,
        robots: int,
        seed: int,
        config: WorldConfig,
        transport: Transport,
        clock: Clock,
        key: bytes,
        swarm: str,
        post: Any,
        control_hz: float = 20.0,
        env_model: EnvModel | None = None,
    ) -> None:
        self.spec = spec
        self.me = me
        self.k = robots
        self.config = config
        self.transport = transport
        self.clock = clock
        self.post = post
        self.period = 1.0 / control_hz
        self.abstract = AbstractEnvironment(seed, me, robots, env_model)
        self.rng = random.Random(f"{seed}/{me}/behaviour")
        self.sealer = WorldSealer(key, swarm, me, now_ns=clock.wall_ns)  # the clock's time: wall or virtual
        self.opener = WorldOpener(key, swarm, robots, now_ns=clock.wall_ns)
        self.node: Trigger | None = None
        self.state = spec.initial
        self.world: dict[str, Any] | None = None  # the latest world/state body
        self.verdict = "none"  # the latest frame's classification
        self.sees_target = False
        self.ignore_decoys_until = 0.0
        self.frames = 0  # frames classified (only while looking)
        self.frames_ignored = 0  # frames that arrived while the robot was not looking
        # The states whose way out depends on the camera: locate (something coloured in view) and the
        # detect / reject classification.  Elsewhere the robot does not look, so a frame changes nothing.
        self.looking_states = frozenset(
            t.src for t in spec.transitions if t.action is Action.EVENT and t.label in (LOCATE, DETECT, REJECT)
        )
        self.path: list[tuple[float, float]] = []
        self.path_index = 0
        self.slot = 0.0  # this robot's sideways offset while pushing
        self.pushing = False
        self.episode_at_follow = -1
        self.walk = WalkState()
        self.log = RateLog(log)
        self.stopped = False

    # ------------------------------------------------------------------ wiring

    def attach(self, node: Trigger) -> None:
        """Drive ``node`` from now on: subscribe to the world's state and camera frames, start the control loop."""
        self.node = node
        self.transport.subscribe("world/state", lambda key, payload: self.post(lambda: self._on_state(payload)))
        self.transport.subscribe(
            f"world/frame/{self.me}", lambda key, payload: self.post(lambda: self._on_frame(payload))
        )
        self.clock.call_later(self.period, self._control)

    def stop(self) -> None:
        """Stop the robot: no more control, and a stop command to the world."""
        self.stopped = True
        self._send(Command(self.config.drive))

    # ------------------------------------------------------------------ the environment port

    def choose(self, options: Sequence[Transition]) -> Transition | None:
        """The camera's classification for detect / reject; None for the events the world triggers itself."""
        labels = {t.label: t for t in options}
        if LOCATE in labels or TRANSPORTED in labels:
            return None  # the world will trigger them
        if DETECT in labels or REJECT in labels:
            want = DETECT if self.verdict == "target" else REJECT
            return labels.get(want) or next(iter(labels.values()))
        return self.abstract.choose(options)

    def delay(self, event: str, now: float = 0.0) -> float:
        """Seconds until ``event``, from ``now``: as in the abstract world."""
        return self.abstract.delay(event, now)

    def peer(self) -> int:
        """A peer for a unicast send on a plain channel: as in the abstract world."""
        return self.abstract.peer()

    def path_for(self, round_: int, master: int) -> Hashable:
        """The paths the master plans in the arena as it now stands, in wire form (None: no world state yet)."""
        scene = self.scene()
        poses = self.poses()
        if scene is None or not poses:
            return None
        try:
            paths = plan_paths(scene, poses, self.config.robot_radius)
        except ValueError as e:  # no collision-free path: go straight to the approach points
            self.log.warning("plan", "robot %d: planning failed (%s); straight paths", self.me, e)
            t = self.target()
            assert t is not None
            pts = approach_points((t[0], t[1]), self.goal_centre(), len(poses), standoff=self.standoff())
            paths = {r: [(poses[r][0], poses[r][1]), (p[0], p[1])] for r, p in zip(sorted(poses), pts, strict=False)}
        return path_to_wire(paths)

    def geometry(self, src: int, dst: int) -> Geometry | None:
        """Where robots ``src`` and ``dst`` stand and whether anything blocks the beam (None: not known)."""
        poses = self.poses()
        if src not in poses or dst not in poses:
            return None
        a, b = poses[src], poses[dst]
        return Geometry(a, b, self._occluded(a, b, (src, dst)))

    def looking(self) -> bool:
        """Whether the robot's camera matters now (a frame that arrives otherwise is ignored)."""
        return not self.stopped and self.state in self.looking_states

    def moved(self, state: str, master: int, path: Hashable) -> None:
        """The robot entered ``state``, following ``master``'s ``path`` (-1 and None when it follows none)."""
        came_back = self.state != self.spec.initial and state == self.spec.initial
        if came_back and self.state in self.looking_states and self.verdict != "target":
            self.ignore_decoys_until = self.clock.now() + DECOY_MEMORY_S  # back from rejecting a decoy
        self.state = state
        if state == self.following_state() and path is not None:
            try:
                paths = path_from_wire(path)
            except (ValueError, TypeError) as e:
                self.log.warning("path", "robot %d: unusable path from %d: %s", self.me, master, e)
                paths = {}
            self.path = list(paths.get(self.me, []))
            self.path_index = 0
            order = sorted(paths)
            i = order.index(self.me) if self.me in order else 0
            width = 0.14  # side by side behind a 0.3 m box: the outer robots still touch its back face
            self.slot = (i - (len(order) - 1) / 2) * width
            self.pushing = not self.path
            world = self.world
            self.episode_at_follow = int(world["episode"]) if world else -1

    # ------------------------------------------------------------------ what the world says

    def _on_state(self, payload: bytes) -> None:
        try:
            msg = self.opener.open(payload)
        except WorldRejected as r:
            self.log.warning(r.reason, "robot %d rejected a world message (%s)", self.me, r.reason)
            return
        if msg.kind == "state":
            self.apply_state(dict(msg.body))

    def apply_state(self, body: dict[str, Any]) -> None:
        """The world's latest state (decoded); the object reached the goal if the episode moved on."""
        self.world = body
        if (
            self.node is not None
            and self.state == self.following_state()
            and self.episode_at_follow >= 0
            and int(self.world["episode"]) > self.episode_at_follow
        ):
            self.node.trigger(TRANSPORTED)

    def _on_frame(self, payload: bytes) -> None:
        try:
            msg = self.opener.open(payload)  # checked even when unused: a forged frame is counted either way
            if not self.looking():
                self.frames_ignored += 1
                return
            frame = decode_frame(bytes(msg.body["jpeg"]))
        except WorldRejected as r:
            self.log.warning(r.reason, "robot %d rejected a world message (%s)", self.me, r.reason)
            return
        except ValueError:
            self.log.warning("frame", "robot %d: undecodable camera frame", self.me)
            return
        self.frames += 1
        blobs = detect(frame, self.config.camera)
        self.verdict = classify(blobs)
        self.sees_target = self.verdict == "target"
        if self.node is None:
            return
        # a potential object is anything coloured: identifying it (detection) tells the target from a decoy;
        # after a decoy was rejected, other decoys are ignored for a while so the robot searches on
        now = self.clock.now()
        if self.sees_target or (self.verdict == "decoy" and now >= self.ignore_decoys_until):
            self.node.trigger(LOCATE)

    # ------------------------------------------------------------------ behaviours

    def _control(self) -> None:
        if self.stopped:
            return
        self.clock.call_later(self.period, self._control)
        pose = self.poses().get(self.me)
        if pose is None:
            return
        cmd = self._behaviour(pose)
        self._send(cmd)

    def _behaviour(self, pose: Pose) -> Command:
        c = self.config
        if self.state == self.spec.initial:
            others = [(th.x, th.y) for th in self._others()]
            cmd, self.walk = random_walk(
                pose,
                self.rng,
                c.half,
                c.robot_radius,
                self.walk,
                obstacles=others,
                obstacle_radius=max(c.target_half * math.sqrt(2), c.decoy_radius, c.robot_radius),
                drive=c.drive,
                wheel_base=c.wheel_base,
                max_speed=c.max_speed,
            )
            return cmd
        if self.state != self.following_state():
            return Command(c.drive)  # identifying, waiting or computing: stand still
        target = self.target()
        if target is None:
            return Command(c.drive)
        if not self.pushing and self.path:
            cmd, self.path_index, done = pure_pursuit(
                pose,
                self.path,
                lookahead=0.2,
                speed=0.3,
                drive=c.drive,
                wheel_base=c.wheel_base,
                max_speed=c.max_speed,
                index=self.path_index,
            )
            if not done:
                return cmd
            self.pushing = True
        return push(
            pose,
            target,
            self.goal_centre(),
            self.slot,
            speed=0.25,
            drive=c.drive,
            wheel_base=c.wheel_base,
            max_speed=c.max_speed,
        )

    def _send(self, cmd: Command) -> None:
        body = {"kind": cmd.kind, "a": float(cmd.a), "b": float(cmd.b), "c": float(cmd.c)}
        self.transport.publish(f"world/cmd/{self.me}", self.sealer.seal("cmd", body))

    # ------------------------------------------------------------------ views of the latest world state

    def following_state(self) -> str:
        """The state in which the robot follows its path."""
        cons = self.spec.consensus
        if cons is not None:
            return cons.follows_to(self.spec)
        for t in self.spec.transitions:
            if t.label == TRANSPORTED:
                return t.src
        return "path_following"

    def poses(self) -> dict[int, Pose]:
        """Every robot's pose in the latest world state, by id (empty: none yet)."""
        if self.world is None:
            return {}
        return {i: (float(p[0]), float(p[1]), float(p[2])) for i, p in enumerate(self.world["robots"])}

    def target(self) -> Pose | None:
        """The target's pose in the latest world state (None: none yet)."""
        if self.world is None:
            return None
        t = self.world["target"]
        return (float(t[0]), float(t[1]), float(t[2]))

    def goal_centre(self) -> tuple[float, float]:
        """The centre of the goal area."""
        x0, y0, x1, y1 = self.config.goal
        return ((x0 + x1) / 2, (y0 + y1) / 2)

    def standoff(self) -> float:
        """How far from the target's centre the approach points lie."""
        t = self.scene()
        target = next(th for th in t.things if th.kind == "target") if t else None
        if target is None:
            return 0.5
        return approach_standoff(target, self.config.robot_radius, self.k)

    def _others(self) -> list[Thing]:
        scene = self.scene()
        if scene is None:
            return []
        return [th for th in scene.things if not (th.kind == "robot" and th.ident == self.me)]

    def scene(self) -> Scene | None:
        """The latest world state as a scene (robots, target, decoys), or None before the first."""
        if self.world is None:
            return None
        c = self.config
        things: list[Thing] = []
        for i, p in self.poses().items():
            things.append(Thing("robot", i, p[0], p[1], p[2], "circle", c.robot_radius, ROBOT_RGB))
        t = self.target()
        assert t is not None
        things.append(Thing("target", 0, t[0], t[1], t[2], "box", c.target_half, TARGET_RGB))
        for j, d in enumerate(self.world["decoys"]):
            rgb = DECOY_RGBS[j % len(DECOY_RGBS)]
            things.append(Thing("decoy", j, float(d[0]), float(d[1]), float(d[2]), "circle", c.decoy_radius, rgb))
        return Scene(c.half, tuple(things), c.goal)

    def _occluded(self, a: Pose, b: Pose, ends: tuple[int, int]) -> bool:
        """Does anything taller than the beam, but the two robots, cut the segment a-b (the infrared beam)?"""
        scene = self.scene()
        if scene is None:
            return False
        for th in scene.things:
            if (th.kind == "robot" and th.ident in ends) or th.height <= IR_BEAM_HEIGHT:
                continue
            radius = th.size * (math.sqrt(2) if th.shape == "box" else 1.0)
            if _segment_distance((th.x, th.y), (a[0], a[1]), (b[0], b[1])) < radius:
                return True
        return False


def _segment_distance(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    ax, ay = a
    bx, by = b
    dx, dy = bx - ax, by - ay
    n = dx * dx + dy * dy
    u = 0.0 if n == 0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / n))
    return math.hypot(ax + u * dx - p[0], ay + u * dy - p[1])
