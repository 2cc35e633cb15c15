"""The world's shared vocabulary: what is in the arena, how it looks, how robots are driven.

Pure data (no pymunk, no OpenCV): the physics (:mod:`world.sim`), the renderer
(:mod:`world.render`), the server (:mod:`world.server`) and the robots'
perception and planning all speak in these terms.

Coordinates are metres in the arena frame, origin at the arena centre, x to the
east, y to the north; headings are radians counter-clockwise from +x.  Colours
are RGB tuples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

__all__ = [
    "DECOY_RGBS",
    "FLOOR_RGB",
    "GOAL_RGB",
    "ROBOT_RGB",
    "TARGET_RGB",
    "WALL_RGB",
    "CameraConfig",
    "Command",
    "Pose",
    "Scene",
    "Thing",
    "WorldConfig",
    "wrap_angle",
]

Pose = tuple[float, float, float]  # x (m), y (m), heading (rad)

TARGET_RGB = (220, 30, 30)  # the object the swarm looks for: a red box
DECOY_RGBS = ((30, 80, 220), (30, 170, 60), (230, 200, 30))  # blue, green, yellow decoys
ROBOT_RGB = (90, 90, 100)
WALL_RGB = (200, 200, 205)
FLOOR_RGB = (120, 110, 100)
GOAL_RGB = (150, 140, 120)  # the goal zone, a slightly lighter patch of floor


@dataclass(frozen=True)
class Thing:
    """One solid thing in the arena."""

    kind: Literal["robot", "target", "decoy"]  # what it is to the swarm
    ident: int  # robot id; decoy index; 0 for the target
    x: float  # m
    y: float  # m
    theta: float  # heading, rad
    shape: Literal["circle", "box"]  # how it is drawn and how it collides
    size: float  # circle: radius; box: half the side (boxes are square)
    rgb: tuple[int, int, int]  # its colour, which is how a camera tells what it is
    height: float = 0.15  # m, for the camera's apparent size


@dataclass(frozen=True)
class Scene:
    """A snapshot of the arena: enough to draw it from any camera or from above."""

    half: float  # the arena spans [-half, half] in x and y; walls stand on its border
    things: tuple[Thing, ...]  # everything solid but the walls
    goal: tuple[float, float, float, float]  # x0, y0, x1, y1 of the goal zone
    wall_height: float = 0.3  # m


@dataclass(frozen=True)
class CameraConfig:
    """A robot's forward camera."""

    width: int = 160  # pixels
    height: int = 120  # pixels
    fov_deg: float = 60.0  # horizontal field of view
    range_m: float = 2.5  # nothing beyond this is drawn
    mount_height: float = 0.1  # m above the floor


@dataclass(frozen=True)
class Command:
    """An actuator command: wheel speeds (differential drive) or body velocities (omnidirectional)."""

    kind: Literal["diff", "omni"]  # which drive it is for: a robot of the other drive ignores it
    a: float = 0.0  # diff: left wheel speed (m/s); omni: vx in the robot frame (m/s)
    b: float = 0.0  # diff: right wheel speed (m/s); omni: vy in the robot frame (m/s)
    c: float = 0.0  # omni only: yaw rate (rad/s)


@dataclass(frozen=True)
class WorldConfig:
    """The arena and its robots.  ``drive`` follows the substrate (Table II of the paper)."""

    robots: int = 3
    half: float = 2.0  # a 4 m x 4 m arena
    robot_radius: float = 0.12  # m
    wheel_base: float = 0.2  # differential drive
    max_speed: float = 0.4  # m/s, per wheel or per axis
    max_yaw_rate: float = 2.5  # rad/s (omnidirectional)
    target_half: float = 0.15  # the target is a 0.3 m box
    target_mass: float = 3.0  # kg, heavier than a robot
    robot_mass: float = 2.0  # kg
    decoys: int = 3  # how many decoys stand in the arena
    decoy_radius: float = 0.12  # m
    goal: tuple[float, float, float, float] = (1.1, 1.1, 1.9, 1.9)  # x0, y0, x1, y1 of the goal zone
    drive: Literal["diff", "omni"] = "diff"  # diff: simulation substrate; omni: physical
    physics_hz: float = 60.0  # physics steps per second of simulated time
    camera_hz: float = 30.0  # camera frames (and state messages) per second, at most physics_hz
    camera: CameraConfig = field(default_factory=CameraConfig)  # every robot's camera
    damping: float = 0.05  # fraction of velocity kept after one second: floor friction (pymunk space damping)

    @staticmethod
    def for_substrate(substrate: str, robots: int) -> WorldConfig:
        """The default arena for ``robots`` robots, with the drive of ``substrate`` (``physical``: omni)."""
        return WorldConfig(robots=robots, drive="omni" if substrate == "physical" else "diff")


def wrap_angle(a: float) -> float:
    """The angle in (-pi, pi]."""
    a = math.fmod(a + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi
