"""The physics of the arena: a top-down pymunk space the robots drive and push things around in.

:class:`World` owns one :class:`pymunk.Space` (no gravity; floor friction is
the space's damping, ``WorldConfig.damping`` = the fraction of velocity a
sliding thing keeps after one second).  Static segment walls stand on the arena
border; the robots are dynamic circles; the target is a dynamic box, heavier
than a robot; the decoys are heavy dynamic circles that the floor holds hard
(they keep ``DECOY_KEEP`` of their velocity per second), so a robot nudges
them rather than shoves them.  The goal zone is no body, just a rectangle.

Driving.  :meth:`World.step` takes each robot's latest :class:`~world.scene.Command`
as a *velocity target*: a robot body's velocity is set to it at every step,
inside pymunk's velocity integration (the body's ``velocity_func``), so the
contact solver still acts on it in the same step -- a robot pushing the box
shares momentum with it and slows, the walls stop it, and at the next step its
motors set the target velocity again.  Robots keep no momentum of their own (no
floor damping on them): a robot in free space moves at exactly the commanded
speed.

* ``"diff"`` (differential drive, the simulation substrate): ``a``, ``b`` are the
  left and right wheel speeds, each clamped to ``max_speed``;
  ``v = (l + r) / 2`` along the heading and ``w = (r - l) / wheel_base``.
* ``"omni"`` (the physical substrate): ``a``, ``b`` are ``vx``, ``vy`` in the robot
  frame, each clamped to ``max_speed``, rotated into the arena frame; ``c`` is
  the yaw rate, clamped to ``max_yaw_rate``.

A robot with no command, or with a command of the other drive (counted in
:attr:`World.ignored_commands`), stands still for that step.

Determinism: one thread, a fixed ``dt = 1 / physics_hz``, bodies added and
commands applied in sorted order, one seeded :class:`random.Random` for every
placement.  The same seed and the same command sequence give a bit-identical
state (:meth:`World.digest`).

Episodes: when the target's centre is inside the goal rectangle, ``episode``
grows by one, ``(step, "transported", episode)`` goes into :attr:`World.events`
and the target is teleported, at rest, to a fresh seeded spot away from the
goal, the robots and the decoys.
"""

from __future__ import annotations

import hashlib
import math
import random
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import pymunk

from swarmrt.core.errors import UsageError
from world.scene import (
    DECOY_RGBS,
    ROBOT_RGB,
    TARGET_RGB,
    Command,
    Pose,
    Scene,
    Thing,
    WorldConfig,
    wrap_angle,
)

if TYPE_CHECKING:
    import numpy as np

__all__ = ["DECOY_KEEP", "DECOY_MASS_FACTOR", "GOAL_CLEARANCE", "MAX_DECOYS", "World", "check_config", "in_rect"]

WALL_RADIUS = 0.05  # m; a wall segment's half thickness (its inner face is on the arena border)
COLLISION_SLOP = 0.002  # m of overlap the solver tolerates (pymunk's default, 0.1, is 10 cm here)
DECOY_MASS_FACTOR = 10.0  # a decoy weighs this many robots
DECOY_KEEP = 1e-4  # fraction of a decoy's velocity kept after one second: the floor holds it hard
IR_QUERY_RADIUS = 0.01  # m; the infrared beam's half width for occlusion queries
GOAL_CLEARANCE = 0.6  # m; a (re)placed target's centre is at least this far from the goal zone
PLACEMENT_GAP = 0.1  # m of free space between things placed at random
PLACEMENT_TRIES = 10_000
MAX_ROBOTS = 256
MAX_DECOYS = 32  # as many as a state message carries

_CAT_WALL, _CAT_ROBOT, _CAT_TARGET, _CAT_DECOY = 1, 2, 4, 8


def in_rect(x: float, y: float, rect: tuple[float, float, float, float]) -> bool:
    """Whether (x, y) is inside the closed rectangle ``(x0, y0, x1, y1)``."""
    x0, y0, x1, y1 = rect
    return x0 <= x <= x1 and y0 <= y <= y1


def _rect_distance(x: float, y: float, rect: tuple[float, float, float, float]) -> float:
    x0, y0, x1, y1 = rect
    dx = max(x0 - x, 0.0, x - x1)
    dy = max(y0 - y, 0.0, y - y1)
    return math.hypot(dx, dy)


def _positive(config: WorldConfig, name: str) -> float:
    value = getattr(config, name)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise UsageError(f"WorldConfig.{name}: expected a positive number, found {value!r}")
    return float(value)


def check_config(config: WorldConfig) -> None:
    """Raise :class:`UsageError` naming the first field of ``config`` that makes no arena."""
    if not isinstance(config, WorldConfig):
        raise UsageError(f"world config: expected a WorldConfig, found {type(config).__name__}")
    for name, low, high in (("robots", 1, MAX_ROBOTS), ("decoys", 0, MAX_DECOYS)):
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise UsageError(f"WorldConfig.{name}: expected a whole number in {low}..{high}, found {value!r}")
    for name in (
        "half",
        "robot_radius",
        "wheel_base",
        "max_speed",
        "max_yaw_rate",
        "target_half",
        "target_mass",
        "robot_mass",
        "decoy_radius",
        "physics_hz",
        "camera_hz",
    ):
        _positive(config, name)
    if config.drive not in ("diff", "omni"):
        raise UsageError(f"WorldConfig.drive: expected 'diff' or 'omni', found {config.drive!r}")
    if isinstance(config.damping, bool) or not isinstance(config.damping, int | float) or not 0 < config.damping <= 1:
        raise UsageError(f"WorldConfig.damping: expected a fraction in (0, 1], found {config.damping!r}")
    goal = config.goal
    if (
        not isinstance(goal, tuple)
        or len(goal) != 4
        or not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in goal)
    ):
        raise UsageError(f"WorldConfig.goal: expected (x0, y0, x1, y1) in metres, found {goal!r}")
    x0, y0, x1, y1 = goal
    h = config.half
    if not (-h <= x0 < x1 <= h and -h <= y0 < y1 <= h):
        raise UsageError(f"WorldConfig.goal: {goal!r} is not a rectangle inside the arena [-{h:g}, {h:g}]^2")
    if config.camera_hz > config.physics_hz:
        raise UsageError(
            f"WorldConfig.camera_hz: {config.camera_hz:g} Hz is faster than physics_hz {config.physics_hz:g} Hz"
        )


class World:
    """The arena's physics; see the module docstring.

    ``config`` (checked first: a bad one raises UsageError naming the field) sets the arena
    and its bodies; ``seed`` places them and every teleported target.
    """

    def __init__(self, config: WorldConfig, seed: int) -> None:
        check_config(config)
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise UsageError(f"world seed: expected an int, found {seed!r}")
        self.config = config
        self.seed = seed
        self.dt = 1.0 / config.physics_hz
        self.steps = 0
        self.episode = 0
        self.events: list[tuple[int, str, int]] = []
        self.ignored_commands = 0
        self._rng = random.Random(seed)
        self._targets: dict[int, tuple[float, float, float]] = {}  # robot -> (vx, vy, w) in the robot frame

        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = float(config.damping)
        space.collision_slop = COLLISION_SLOP
        space.iterations = 10
        self.space = space

        self._walls = self._add_walls()
        self.robots: list[pymunk.Body] = []
        self._robot_shapes: list[pymunk.Circle] = []
        placed: list[tuple[float, float, float]] = []  # (x, y, radius)
        margin = config.robot_radius + 0.02
        for i in range(config.robots):
            x, y = self._free_spot(placed, config.robot_radius, margin, what=f"robot {i}")
            theta = wrap_angle(self._rng.uniform(-math.pi, math.pi))
            body, shape = self._add_robot(i, x, y, theta)
            self.robots.append(body)
            self._robot_shapes.append(shape)
            placed.append((x, y, config.robot_radius))

        self.decoys: list[pymunk.Body] = []
        for j in range(config.decoys):
            x, y = self._free_spot(
                placed, config.decoy_radius, config.decoy_radius + 0.2, what=f"decoy {j}", avoid_goal=0.2
            )
            self.decoys.append(self._add_decoy(j, x, y))
            placed.append((x, y, config.decoy_radius))

        self.target = self._add_target()
        self._place_target()

    # ------------------------------------------------------------------------------------------ building

    def _add_walls(self) -> list[pymunk.Segment]:
        h = self.config.half + WALL_RADIUS  # the inner face of each wall is on the border
        corners = [(-h, -h), (h, -h), (h, h), (-h, h)]
        walls = []
        for i in range(4):
            seg = pymunk.Segment(self.space.static_body, corners[i], corners[(i + 1) % 4], WALL_RADIUS)
            seg.friction = 0.4
            seg.elasticity = 0.0
            seg.filter = pymunk.ShapeFilter(categories=_CAT_WALL)
            walls.append(seg)
        self.space.add(*walls)
        return walls

    def _add_robot(self, ident: int, x: float, y: float, theta: float) -> tuple[pymunk.Body, pymunk.Circle]:
        c = self.config
        moment = pymunk.moment_for_circle(c.robot_mass, 0.0, c.robot_radius)
        body = pymunk.Body(c.robot_mass, moment)
        body.position = (x, y)
        body.angle = theta
        body.velocity_func = self._robot_velocity(ident)
        shape = pymunk.Circle(body, c.robot_radius)
        shape.friction = 0.6
        shape.elasticity = 0.0
        shape.filter = pymunk.ShapeFilter(categories=_CAT_ROBOT)
        self.space.add(body, shape)
        return body, shape

    def _add_decoy(self, ident: int, x: float, y: float) -> pymunk.Body:
        c = self.config
        mass = DECOY_MASS_FACTOR * c.robot_mass
        body = pymunk.Body(mass, pymunk.moment_for_circle(mass, 0.0, c.decoy_radius))
        body.position = (x, y)
        keep = DECOY_KEEP

        def floor_holds(b: pymunk.Body, gravity: Any, damping: float, dt: float) -> None:
            pymunk.Body.update_velocity(b, (0.0, 0.0), keep**dt, dt)

        body.velocity_func = floor_holds
        shape = pymunk.Circle(body, c.decoy_radius)
        shape.friction = 1.0
        shape.elasticity = 0.0
        shape.filter = pymunk.ShapeFilter(categories=_CAT_DECOY)
        self.space.add(body, shape)
        return body

    def _add_target(self) -> pymunk.Body:
        c = self.config
        side = 2 * c.target_half
        body = pymunk.Body(c.target_mass, pymunk.moment_for_box(c.target_mass, (side, side)))
        shape = pymunk.Poly.create_box(body, (side, side))
        shape.friction = 0.5
        shape.elasticity = 0.0
        shape.filter = pymunk.ShapeFilter(categories=_CAT_TARGET)
        self.space.add(body, shape)
        self._target_shape = shape
        return body

    def _robot_velocity(self, ident: int) -> Any:
        targets = self._targets

        def motors(body: pymunk.Body, gravity: Any, damping: float, dt: float) -> None:
            # called inside Space.step after the positions moved: drive along the heading the robot has now
            vx, vy, w = targets.get(ident, (0.0, 0.0, 0.0))
            theta = body.angle
            c, s = math.cos(theta), math.sin(theta)
            body.velocity = (vx * c - vy * s, vx * s + vy * c)
            body.angular_velocity = w

        return motors

    def _free_spot(
        self,
        placed: list[tuple[float, float, float]],
        radius: float,
        wall_margin: float,
        *,
        what: str,
        avoid_goal: float | None = None,
        best_effort: bool = False,
    ) -> tuple[float, float]:
        """A seeded spot clear of ``placed`` (and the goal); with ``best_effort``, the clearest one tried."""
        lim = self.config.half - wall_margin
        if lim <= 0:
            raise UsageError(f"WorldConfig.half: {self.config.half:g} m leaves no room for {what}")
        best, best_gap = (0.0, 0.0), -math.inf
        for _ in range(PLACEMENT_TRIES):
            x = self._rng.uniform(-lim, lim)
            y = self._rng.uniform(-lim, lim)
            if avoid_goal is not None and _rect_distance(x, y, self.config.goal) < avoid_goal + radius:
                continue
            gap = min((math.hypot(x - px, y - py) - r - radius for px, py, r in placed), default=math.inf)
            if gap >= PLACEMENT_GAP:
                return x, y
            if gap > best_gap:
                best, best_gap = (x, y), gap
        if best_effort and best_gap > -math.inf:
            return best
        raise UsageError(
            f"WorldConfig: no free spot for {what} in a {2 * self.config.half:g} m arena after "
            f"{PLACEMENT_TRIES} tries (too many robots or decoys?)"
        )

    def _place_target(self, *, best_effort: bool = False) -> None:
        c = self.config
        t_radius = c.target_half * math.sqrt(2)
        occupied = [(b.position.x, b.position.y, c.robot_radius) for b in self.robots]
        occupied += [(b.position.x, b.position.y, c.decoy_radius) for b in self.decoys]
        # room behind it for a robot on every side, and well clear of the goal
        margin = c.target_half + 4.5 * c.robot_radius + 0.15  # the approach arc (~0.6 m) fits behind it
        x, y = self._free_spot(
            [(px, py, r + c.robot_radius) for px, py, r in occupied],
            t_radius,
            margin,
            what="the target",
            avoid_goal=GOAL_CLEARANCE,
            best_effort=best_effort,
        )
        body = self.target
        body.position = (x, y)
        body.angle = wrap_angle(self._rng.uniform(-math.pi, math.pi))
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(body)

    # ------------------------------------------------------------------------------------------ stepping

    def _velocity_target(self, robot: int, cmd: Command) -> tuple[float, float, float] | None:
        c = self.config
        if not isinstance(cmd, Command):
            raise UsageError(f"World.step: robot {robot}: expected a Command, found {type(cmd).__name__}")
        if cmd.kind != c.drive:
            self.ignored_commands += 1
            return None
        for name in ("a", "b", "c"):
            v = getattr(cmd, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise UsageError(f"World.step: robot {robot}: command field {name} is {v!r}, expected a finite number")
        s = c.max_speed
        if cmd.kind == "diff":
            left = min(max(float(cmd.a), -s), s)
            right = min(max(float(cmd.b), -s), s)
            return ((left + right) / 2, 0.0, (right - left) / c.wheel_base)
        vx = min(max(float(cmd.a), -s), s)
        vy = min(max(float(cmd.b), -s), s)
        return (vx, vy, min(max(float(cmd.c), -c.max_yaw_rate), c.max_yaw_rate))

    def step(self, commands: Mapping[int, Command]) -> None:
        """One fixed step of ``dt``; ``commands`` maps robot -> its latest command (absent: stand still)."""
        k = self.config.robots
        targets: dict[int, tuple[float, float, float]] = {}
        for robot in sorted(commands):
            if isinstance(robot, bool) or not isinstance(robot, int) or not 0 <= robot < k:
                raise UsageError(f"World.step: robot {robot!r} is not one of 0..{k - 1}")
            t = self._velocity_target(robot, commands[robot])
            if t is not None:
                targets[robot] = t
        self._targets.clear()
        self._targets.update(targets)
        self.space.step(self.dt)
        self.steps += 1
        tx, ty = self.target.position
        if in_rect(tx, ty, self.config.goal):
            self.episode += 1
            self.events.append((self.steps, "transported", self.episode))
            self._place_target(best_effort=True)  # a crowded arena must not stop the world

    # ------------------------------------------------------------------------------------------ views

    @property
    def time(self) -> float:
        """Simulated seconds: steps * dt."""
        return self.steps * self.dt

    @staticmethod
    def _pose(body: pymunk.Body) -> Pose:
        p = body.position  # a new Vec2d on every read: read it once
        return (float(p.x), float(p.y), wrap_angle(float(body.angle)))

    def poses(self) -> dict[int, Pose]:
        """Every robot's pose, by robot id."""
        return {i: self._pose(b) for i, b in enumerate(self.robots)}

    def target_pose(self) -> Pose:
        """Where the target is, and its heading."""
        return self._pose(self.target)

    def decoy_poses(self) -> list[Pose]:
        """Every decoy's pose, in the order they were placed."""
        return [self._pose(b) for b in self.decoys]

    def target_in_goal(self) -> bool:
        """Is the target's centre inside the goal zone (what ends an episode)?"""
        tx, ty, _ = self.target_pose()
        return in_rect(tx, ty, self.config.goal)

    def scene(self) -> Scene:
        """The things in the arena now, robots first (by id), then the target, then the decoys."""
        c = self.config
        things: list[Thing] = []
        for i, b in enumerate(self.robots):
            x, y, th = self._pose(b)
            things.append(Thing("robot", i, x, y, th, "circle", c.robot_radius, ROBOT_RGB))
        x, y, th = self.target_pose()
        things.append(Thing("target", 0, x, y, th, "box", c.target_half, TARGET_RGB))
        for j, b in enumerate(self.decoys):
            x, y, th = self._pose(b)
            things.append(Thing("decoy", j, x, y, th, "circle", c.decoy_radius, DECOY_RGBS[j % len(DECOY_RGBS)]))
        return Scene(half=c.half, things=tuple(things), goal=c.goal)

    def digest(self) -> str:
        """sha256 of every body's position, angle and velocities (and the counters): for determinism tests."""
        h = hashlib.sha256()
        h.update(repr((self.steps, self.episode, self.ignored_commands, self.events)).encode())
        for body in [*self.robots, self.target, *self.decoys]:
            p, v = body.position, body.velocity
            h.update(repr((p.x, p.y, body.angle, v.x, v.y, body.angular_velocity)).encode())
        return h.hexdigest()

    def _robot(self, robot: object, where: str) -> int:
        k = self.config.robots
        if isinstance(robot, bool) or not isinstance(robot, int) or not 0 <= robot < k:
            raise UsageError(f"{where}: robot {robot!r} is not one of 0..{k - 1}")
        return robot

    def ir_geometry(self, src: int, dst: int) -> tuple[Pose, Pose, bool]:
        """Both robots' poses and whether anything but the two of them lies on the segment between their centres."""
        s = self._robot(src, "World.ir_geometry src")
        d = self._robot(dst, "World.ir_geometry dst")
        if s == d:
            raise UsageError(f"World.ir_geometry: src and dst are both robot {s}")
        a, b = self.robots[s], self.robots[d]
        own = {self._robot_shapes[s], self._robot_shapes[d]}
        hits = self.space.segment_query(
            (a.position.x, a.position.y), (b.position.x, b.position.y), IR_QUERY_RADIUS, pymunk.ShapeFilter()
        )
        occluded = any(hit.shape is not None and hit.shape not in own for hit in hits)
        return self._pose(a), self._pose(b), occluded

    def camera(self, robot: int, scene: Scene | None = None) -> np.ndarray:
        """Robot ``robot``'s forward camera image (H x W x 3 RGB), itself left out of the scene.

        Pass ``scene`` (this step's :meth:`scene`) when drawing several cameras of one step.
        """
        from world.render import render_camera  # OpenCV only where pictures are drawn

        r = self._robot(robot, "World.camera")
        view = self.scene() if scene is None else scene
        return render_camera(view, self._pose(self.robots[r]), self.config.camera, exclude_robot=r)
