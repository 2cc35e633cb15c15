"""Kinematic controllers: follow a path, turn to a heading, push the object, wander.

Each controller maps a pose (and what the robot knows) to one
:class:`world.scene.Command` for the robot's drive:

* ``"diff"``: ``Command("diff", left, right)``, wheel speeds in m/s, each at
  most ``max_speed``; forward speed ``(left + right) / 2``, yaw rate
  ``(right - left) / wheel_base``.  Scaling keeps the ratio of the wheels, so
  a clamped command still drives the same curve.
* ``"omni"``: ``Command("omni", vx, vy, yaw_rate)``, velocities in the robot
  frame, each axis at most ``max_speed``, the yaw rate at most ``max_yaw_rate``.

They are stateless functions of their inputs (the random walk threads a small
:class:`WalkState` and a caller-seeded :class:`random.Random`).
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from world.scene import Command, Pose, wrap_angle

__all__ = [
    "Drive",
    "WalkState",
    "face",
    "pure_pursuit",
    "push",
    "random_walk",
    "stop",
]

Drive = Literal["diff", "omni"]
Point = tuple[float, float]

_TURN_GAIN = 3.0  # rad/s of yaw rate per rad of heading error
_EPS = 1e-9


def stop(drive: Drive) -> Command:
    """Stand still."""
    return Command(drive, 0.0, 0.0, 0.0)


def _check_drive(drive: str) -> None:
    if drive not in ("diff", "omni"):
        raise ValueError(f"drive must be 'diff' or 'omni', got {drive!r}")


def _wheels(v: float, omega: float, wheel_base: float, max_speed: float) -> Command:
    left, right = v - omega * wheel_base / 2, v + omega * wheel_base / 2
    peak = max(abs(left), abs(right))
    if peak > max_speed > 0:
        left, right = left * max_speed / peak, right * max_speed / peak
    return Command("diff", left, right, 0.0)


def _omni(vx: float, vy: float, yaw_rate: float, max_speed: float, max_yaw_rate: float) -> Command:
    peak = max(abs(vx), abs(vy))
    if peak > max_speed > 0:
        vx, vy = vx * max_speed / peak, vy * max_speed / peak
    return Command("omni", vx, vy, max(-max_yaw_rate, min(max_yaw_rate, yaw_rate)))


def _max_turn(drive: Drive, wheel_base: float, max_speed: float, max_yaw_rate: float) -> float:
    return min(max_yaw_rate, 2 * max_speed / wheel_base) if drive == "diff" else max_yaw_rate


def face(
    pose: Pose,
    heading: float,
    drive: Drive,
    *,
    wheel_base: float = 0.2,
    max_speed: float = 0.4,
    max_yaw_rate: float = 2.5,
    gain: float = _TURN_GAIN,
) -> Command:
    """Turn in place towards ``heading`` (proportional, saturated)."""
    _check_drive(drive)
    limit = _max_turn(drive, wheel_base, max_speed, max_yaw_rate)
    omega = max(-limit, min(limit, gain * wrap_angle(heading - pose[2])))
    if drive == "diff":
        return _wheels(0.0, omega, wheel_base, max_speed)
    return _omni(0.0, 0.0, omega, max_speed, max_yaw_rate)


def _towards(
    pose: Pose,
    target: Point,
    v: float,
    drive: Drive,
    *,
    wheel_base: float,
    max_speed: float,
    max_yaw_rate: float,
    heading: float | None = None,
    turn_first: float = math.pi / 2,
) -> Command:
    """One step towards ``target`` at speed ``v``.

    diff: the pure-pursuit arc through the target (curvature ``2 sin(alpha) / d``),
    or a turn in place when the target is more than ``turn_first`` off the
    heading (by default: behind).  omni: straight at the target in the robot
    frame, turning meanwhile to ``heading`` (default: towards the target).
    """
    x, y, th = pose
    dx, dy = target[0] - x, target[1] - y
    d = math.hypot(dx, dy)
    if d < _EPS:
        if heading is None:
            return stop(drive)
        return face(pose, heading, drive, wheel_base=wheel_base, max_speed=max_speed, max_yaw_rate=max_yaw_rate)
    bearing = math.atan2(dy, dx)
    alpha = wrap_angle(bearing - th)
    if drive == "diff":
        if abs(alpha) > turn_first:
            return face(pose, bearing, drive, wheel_base=wheel_base, max_speed=max_speed, max_yaw_rate=max_yaw_rate)
        curvature = 2 * math.sin(alpha) / d
        return _wheels(v, v * curvature, wheel_base, max_speed)
    c, s = math.cos(th), math.sin(th)
    vx, vy = (c * dx + s * dy) / d * v, (-s * dx + c * dy) / d * v
    want = bearing if heading is None else heading
    return _omni(vx, vy, _TURN_GAIN * wrap_angle(want - th), max_speed, max_yaw_rate)


# --------------------------------------------------------------------------- path following


def _project(p: Point, a: Point, b: Point) -> tuple[float, float]:
    """(t in [0, 1], distance) of the point of segment a-b nearest to p."""
    ex, ey = b[0] - a[0], b[1] - a[1]
    L2 = ex * ex + ey * ey
    t = 0.0 if L2 < _EPS else max(0.0, min(1.0, ((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / L2))
    return t, math.hypot(a[0] + t * ex - p[0], a[1] + t * ey - p[1])


def _final_heading(path: Sequence[Point], fallback: float) -> float:
    end = path[-1]
    for q in reversed(path[:-1]):
        if math.hypot(end[0] - q[0], end[1] - q[1]) > _EPS:
            return math.atan2(end[1] - q[1], end[0] - q[0])
    return fallback


def pure_pursuit(
    pose: Pose,
    path: Sequence[Point],
    *,
    lookahead: float,
    speed: float,
    drive: Drive,
    wheel_base: float,
    max_speed: float,
    max_yaw_rate: float = 2.5,
    tolerance: float = 0.05,
    index: int = 0,
    final_heading: float | None = None,
    turn_first: float = 0.6,
) -> tuple[Command, int, bool]:
    """The command to follow ``path``, the index of the waypoint being driven to, and whether the end is reached.

    The robot's nearest point on the path is searched from segment ``index - 1``
    on (pass back the index returned, so the robot never slips back along the
    path); the lookahead point is ``lookahead`` further along the path (the end,
    once less remains).  The speed ramps down over the last ``lookahead`` metres.
    ``done`` (with a stop command) once within ``tolerance`` of the end.
    ``"diff"``: the classic pure-pursuit arc to the lookahead point, or a turn
    in place when that point is more than ``turn_first`` rad off the heading
    (so always when it is behind; a wide arc would cut the path's corners
    further than the planner's margin allows).  ``"omni"``: straight at the
    lookahead point, turning meanwhile to ``final_heading`` (default: the
    direction of the path's last leg).
    """
    _check_drive(drive)
    if not path:
        raise ValueError("the path is empty")
    if not (lookahead > 0 and speed >= 0):
        raise ValueError(f"lookahead must be positive and speed >= 0, got {lookahead!r}, {speed!r}")
    pts = [(float(p[0]), float(p[1])) for p in path]
    here = (pose[0], pose[1])
    end = pts[-1]
    d_end = math.hypot(end[0] - here[0], end[1] - here[1])
    last = len(pts) - 1
    if d_end <= tolerance:
        return stop(drive), last, True
    target = end
    nxt = last
    if len(pts) > 1:
        first = min(max(index - 1, 0), last - 1)
        seg, t, best = first, 0.0, math.inf
        for s in range(first, last):
            ts, ds = _project(here, pts[s], pts[s + 1])
            if ds < best - _EPS:
                seg, t, best = s, ts, ds
        nxt = seg + 1
        remaining = lookahead
        a, b = pts[seg], pts[seg + 1]
        left = math.dist(a, b) * (1 - t)
        pos = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
        while remaining > left and seg < last - 1:
            remaining -= left
            seg += 1
            pos = pts[seg]
            left = math.dist(pts[seg], pts[seg + 1])
        if remaining <= left and left > _EPS:
            a, b = pos, pts[seg + 1]
            f = remaining / left
            target = (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]))
    v = speed * max(0.25, min(1.0, d_end / lookahead))
    heading = final_heading if final_heading is not None else _final_heading(pts, pose[2])
    cmd = _towards(
        pose,
        target,
        v,
        drive,
        wheel_base=wheel_base,
        max_speed=max_speed,
        max_yaw_rate=max_yaw_rate,
        heading=heading if drive == "omni" else None,
        turn_first=turn_first,
    )
    return cmd, nxt, False


# --------------------------------------------------------------------------- transport


def push(
    pose: Pose,
    obj: Pose | Point,
    goal: Point,
    slot_offset: float,
    *,
    speed: float,
    drive: Drive,
    wheel_base: float,
    max_speed: float,
    max_yaw_rate: float = 2.5,
    contact: float = 0.3,
    lateral_tol: float = 0.1,
    lookahead: float = 0.4,
) -> Command:
    """The transport behaviour: stay on the slot line behind the object and drive through it towards the goal.

    In the frame of the object with ``u`` pointing at the goal and ``n`` to its
    left, the robot's slot line is ``obj + slot_offset n + s u``.  Behind the
    object (more than ``contact / 2`` back along ``u``) and within
    ``lateral_tol`` of the line, the robot drives along it towards the goal,
    steering to stay on it so the object stays ahead.  Anywhere else it goes to
    the staging point ``contact + 0.1`` behind the object on its slot line,
    circling the object (at ``contact + 0.15``) when the straight way would
    pass closer than ``contact + 0.08``.  ``contact``: the distance from the
    object's centre to a pushing robot's centre.  A differential robot more
    than 0.4 rad off the way it should go turns on the spot first.
    """
    _check_drive(drive)
    x, y, _ = pose
    ox, oy = float(obj[0]), float(obj[1])
    gx, gy = goal[0] - ox, goal[1] - oy
    dist_goal = math.hypot(gx, gy)
    if dist_goal < _EPS:
        return stop(drive)
    ux, uy = gx / dist_goal, gy / dist_goal
    nx, ny = -uy, ux
    rx, ry = x - ox, y - oy
    along, across = rx * ux + ry * uy, rx * nx + ry * ny
    goal_heading = math.atan2(uy, ux)
    if along < -contact / 2 and abs(across - slot_offset) <= lateral_tol:
        s = along + lookahead
        target = (ox + slot_offset * nx + s * ux, oy + slot_offset * ny + s * uy)
    else:
        back = contact + 0.1
        stage = (ox + slot_offset * nx - back * ux, oy + slot_offset * ny - back * uy)
        _, clearance = _project((ox, oy), (x, y), stage)
        if clearance < contact + 0.08:  # the straight way passes too near the object: circle round it
            phi = math.atan2(ry, rx)
            turn = wrap_angle(math.atan2(stage[1] - oy, stage[0] - ox) - phi)
            phi += math.copysign(min(abs(turn), 0.6), turn)
            radius = contact + 0.15
            target = (ox + radius * math.cos(phi), oy + radius * math.sin(phi))
        else:
            target = stage
    return _towards(
        pose,
        target,
        speed,
        drive,
        wheel_base=wheel_base,
        max_speed=max_speed,
        max_yaw_rate=max_yaw_rate,
        heading=goal_heading,
        turn_first=0.4,  # line up on the spot rather than swing wide (into the object, or off the slot line)
    )


# --------------------------------------------------------------------------- idle behaviour


@dataclass(frozen=True)
class WalkState:
    """The random walk's memory: the heading it wants (None: the current one) and the steps until it changes."""

    heading: float | None = None
    steps_left: int = 0  # control steps until the walk picks a new heading


def random_walk(
    pose: Pose,
    rng: random.Random,
    scene_half: float,
    robot_radius: float,
    state: WalkState,
    *,
    obstacles: Sequence[Point] = (),
    obstacle_radius: float = 0.0,
    speed: float = 0.2,
    drive: Drive = "diff",
    wheel_base: float = 0.2,
    max_speed: float = 0.4,
    max_yaw_rate: float = 2.5,
    clearance: float = 0.15,
    turn_every: tuple[int, int] = (60, 240),
) -> tuple[Command, WalkState]:
    """One step of wandering: straight ahead, a new random heading every ``turn_every`` steps, away from hazards.

    A hazard is a wall, or a point of ``obstacles`` (things of ``obstacle_radius``),
    nearer than ``robot_radius + clearance`` to the robot's edge-to-centre.  When
    the wanted heading points into one, a new heading is drawn about the
    direction away from them all.  The robot drives only when its actual heading
    does not close on any hazard (and on none at all within ``clearance / 3``);
    otherwise it turns in place, so it never reaches a wall.
    """
    _check_drive(drive)
    x, y, th = pose
    heading = th if state.heading is None else state.heading
    steps = state.steps_left - 1
    reach = robot_radius + clearance
    hazards: list[tuple[float, float, float]] = []  # unit direction to the hazard, its distance past contact
    for d, hx, hy in (
        (scene_half - x, 1.0, 0.0),
        (x + scene_half, -1.0, 0.0),
        (scene_half - y, 0.0, 1.0),
        (y + scene_half, 0.0, -1.0),
    ):
        if d < reach:
            hazards.append((hx, hy, d - robot_radius))
    for px, py in obstacles:
        d = math.hypot(px - x, py - y)
        if _EPS < d < reach + obstacle_radius:
            hazards.append(((px - x) / d, (py - y) / d, d - robot_radius - obstacle_radius))

    def closes(h: float, slack: float) -> bool:
        c, s = math.cos(h), math.sin(h)
        return any(c * hx + s * hy > (0.0 if gap < clearance / 3 else slack) for hx, hy, gap in hazards)

    if hazards and closes(heading, -0.2):
        ax = -sum(hx * (1 + (reach - gap)) for hx, _, gap in hazards)
        ay = -sum(hy * (1 + (reach - gap)) for _, hy, gap in hazards)
        away = math.atan2(ay, ax) if math.hypot(ax, ay) > _EPS else wrap_angle(th + math.pi / 2)
        heading = wrap_angle(away + rng.uniform(-0.6, 0.6))
        if closes(heading, -0.2):
            heading = away
        steps = rng.randint(*turn_every)
    elif steps <= 0:
        heading = wrap_angle(heading + rng.uniform(-math.pi / 2, math.pi / 2))
        steps = rng.randint(*turn_every)
    new_state = WalkState(heading, steps)
    err = wrap_angle(heading - th)
    if abs(err) > 0.6 or (hazards and closes(th, 0.05)):
        cmd = face(pose, heading, drive, wheel_base=wheel_base, max_speed=max_speed, max_yaw_rate=max_yaw_rate)
        return cmd, new_state
    omega = _TURN_GAIN * err
    if drive == "diff":
        return _wheels(speed, omega, wheel_base, max_speed), new_state
    return _omni(speed, 0.0, omega, max_speed, max_yaw_rate), new_state
