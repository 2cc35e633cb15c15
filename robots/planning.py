"""The path finder's geometry: the approach pattern, the assignment, the paths and their wire format.

When a robot has found the object it becomes the path finder and computes, for
every robot of the swarm, a collision-free path to one point of a symmetric
*approach pattern* around the object, on its far side from the goal zone
(:func:`plan_paths`).  The paths travel in one message (:func:`path_to_wire`),
so they are kept short: at most 40 waypoints each and within the message
format's bound on a value (:data:`swarmrt.wire.PATH_LEAVES_MAX` scalars,
4 arrays deep, which this format is).

Each path is found by A* over a conservative occupancy grid and smoothed into
waypoints (:mod:`robots.grid`).

Everything here is pure and deterministic: no randomness, no clocks, ties
broken by index.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence

from robots.grid import MAX_WAYPOINTS, Grid, Point, astar, smooth
from swarmrt.wire import PATH_LEAVES_MAX
from world.scene import Pose, Scene, Thing, wrap_angle

__all__ = [
    "WirePaths",
    "approach_points",
    "approach_standoff",
    "assign",
    "path_from_wire",
    "path_to_wire",
    "plan_paths",
    "scene_approach",
]

WirePaths = tuple[tuple[int, tuple[tuple[float, float], ...]], ...]

WIRE_DECIMALS = 3  # waypoints travel rounded to the millimetre

_BRUTE_FORCE_MAX = 7  # assign(): k! permutations up to this many points, the Hungarian method above
_EPS = 1e-9


# --------------------------------------------------------------------------- approach pattern


def _arc_step(k: int, spread_deg: float) -> float:
    """The angle (rad) between neighbouring approach points; 0 for a single point."""
    if k <= 1:
        return 0.0
    if spread_deg >= 360.0:  # a full circle: the two ends would coincide
        return 2 * math.pi / k
    return math.radians(spread_deg) / (k - 1)


def approach_points(
    obj: tuple[float, float],
    goal: tuple[float, float],
    k: int,
    *,
    standoff: float,
    spread_deg: float = 120.0,
) -> list[Pose]:
    """``k`` poses evenly spaced on an arc of radius ``standoff`` around ``obj``, on its far side from ``goal``.

    The arc is centred on the goal -> object axis extended behind the object and
    spans ``spread_deg`` degrees (a full circle from 360 on); ``k == 1`` gives
    the single point straight behind.  The points run counter-clockwise around
    the object and each faces the object (so, with the object, the goal side).
    The pattern is symmetric about the object-goal axis: point ``i`` mirrors
    point ``k - 1 - i``.  When the object is on the goal point the axis is
    undefined and +x is taken as "behind".
    """
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ValueError(f"k must be an int >= 1, got {k!r}")
    if not (math.isfinite(standoff) and standoff > 0):
        raise ValueError(f"standoff must be a positive distance, got {standoff!r}")
    if not (math.isfinite(spread_deg) and spread_deg >= 0):
        raise ValueError(f"spread_deg must be >= 0, got {spread_deg!r}")
    ox, oy = float(obj[0]), float(obj[1])
    dx, dy = ox - float(goal[0]), oy - float(goal[1])
    behind = math.atan2(dy, dx) if math.hypot(dx, dy) > _EPS else 0.0
    step = _arc_step(k, spread_deg)
    points: list[Pose] = []
    for i in range(k):
        ang = behind + (i - (k - 1) / 2) * step  # half-integers times step: exactly antisymmetric
        px, py = ox + standoff * math.cos(ang), oy + standoff * math.sin(ang)
        points.append((px, py, wrap_angle(ang + math.pi)))
    return points


def _circumradius(thing: Thing) -> float:
    return thing.size * math.sqrt(2.0) if thing.shape == "box" else thing.size


def approach_standoff(
    target: Thing,
    robot_radius: float,
    k: int,
    *,
    spread_deg: float = 120.0,
    margin: float = 0.03,
    resolution: float = 0.05,
) -> float:
    """The smallest arc radius that keeps every approach point in a free cell.

    Free of the target (its circumradius + the robot radius + ``margin``) and of
    the neighbouring robots standing on the arc (two radii + ``margin`` apart),
    each with two cells of slack for the grid's conservative occupancy.
    """
    slack = 2 * resolution
    radius = _circumradius(target) + robot_radius + margin + slack
    step = _arc_step(k, spread_deg)
    if k > 1 and step > 0:
        chord = 2 * robot_radius + margin + slack
        radius = max(radius, chord / (2 * math.sin(min(step, math.pi) / 2)))
    return radius


# --------------------------------------------------------------------------- assignment


def _hungarian(cost: list[list[float]]) -> list[int]:
    """Column per row of a minimum-cost assignment of ``n`` rows to ``m >= n`` columns (potentials, O(n^2 m))."""
    n, m = len(cost), len(cost[0])
    inf = math.inf
    u = [0.0] * (n + 1)
    v = [0.0] * (m + 1)
    p = [0] * (m + 1)  # p[j]: the row (1-based) holding column j, 0 if none
    way = [0] * (m + 1)
    for i in range(1, n + 1):
        p[0] = i
        j0 = 0
        minv = [inf] * (m + 1)
        used = [False] * (m + 1)
        while True:
            used[j0] = True
            i0 = p[j0]
            delta = inf
            j1 = 0
            for j in range(1, m + 1):
                if not used[j]:
                    cur = cost[i0 - 1][j - 1] - u[i0] - v[j]
                    if cur < minv[j]:
                        minv[j] = cur
                        way[j] = j0
                    if minv[j] < delta:
                        delta = minv[j]
                        j1 = j
            for j in range(m + 1):
                if used[j]:
                    u[p[j]] += delta
                    v[j] -= delta
                else:
                    minv[j] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while True:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
            if j0 == 0:
                break
    cols = [-1] * n
    for j in range(1, m + 1):
        if p[j]:
            cols[p[j] - 1] = j - 1
    return cols


def assign(robots: Mapping[int, Pose], points: Sequence[Pose]) -> dict[int, Pose]:
    """A minimum-total-distance assignment of robots to distinct points (more points than robots is fine).

    Exhaustive (all permutations, the lexicographically first optimum of robots
    in id order) up to 7 points, the Hungarian method above.
    """
    ids = sorted(robots)
    n, m = len(ids), len(points)
    if n > m:
        raise ValueError(f"{n} robots but only {m} points to assign them to")
    if n == 0:
        return {}
    cost = [[math.hypot(robots[r][0] - p[0], robots[r][1] - p[1]) for p in points] for r in ids]
    if m <= _BRUTE_FORCE_MAX:
        best: tuple[int, ...] = ()
        best_cost = math.inf
        for perm in itertools.permutations(range(m), n):
            c = sum(cost[i][perm[i]] for i in range(n))
            if c < best_cost - _EPS:
                best, best_cost = perm, c
        cols = list(best)
    else:
        cols = _hungarian(cost)
    return {ids[i]: points[cols[i]] for i in range(n)}


# --------------------------------------------------------------------------- the path finder


def _target(scene: Scene) -> Thing:
    for thing in scene.things:
        if thing.kind == "target":
            return thing
    raise ValueError("the scene has no target to plan around")


def _goal_point(scene: Scene) -> Point:
    x0, y0, x1, y1 = scene.goal
    return (x0 + x1) / 2, (y0 + y1) / 2


def scene_approach(
    scene: Scene,
    k: int,
    robot_radius: float,
    *,
    spread_deg: float = 120.0,
    resolution: float = 0.05,
    margin: float = 0.03,
    grid: Grid | None = None,
) -> list[Pose]:
    """The approach pattern of :func:`plan_paths`: :func:`approach_points` around the target, facing the goal.

    The radius is :func:`approach_standoff`.  A point that falls in an occupied
    cell (a wall, a decoy, or too near a point already placed) moves to the
    nearest free cell centre, still facing the target.
    """
    target = _target(scene)
    static = grid if grid is not None else Grid.from_scene(scene, robot_radius, resolution=resolution, margin=margin)
    standoff = approach_standoff(
        target, robot_radius, k, spread_deg=spread_deg, margin=static.inflation - robot_radius, resolution=resolution
    )
    raw = approach_points((target.x, target.y), _goal_point(scene), k, standoff=standoff, spread_deg=spread_deg)
    placed: list[Pose] = []
    for p in raw:
        here = static.with_discs([(q[0], q[1]) for q in placed], robot_radius) if placed else static
        if here.point_free(p[0], p[1]):
            placed.append(p)
            continue
        c = here.nearest_free(*here.cell(p[0], p[1]))
        if c is None:
            c = static.nearest_free(*static.cell(p[0], p[1]))
        if c is None:
            raise ValueError("no free cell in the arena for an approach point")
        x, y = static.center(*c)
        placed.append((x, y, math.atan2(target.y - y, target.x - x)))
    return placed


def _waypoint_budget(k: int) -> int:
    """The most waypoints per path so that k paths fit the message bound (one id + 2 numbers a waypoint)."""
    return max(2, min(MAX_WAYPOINTS, (PATH_LEAVES_MAX - k) // (2 * max(k, 1))))


def plan_paths(
    scene: Scene,
    robots: Mapping[int, Pose],
    robot_radius: float,
    *,
    spread_deg: float = 120.0,
    resolution: float = 0.05,
    margin: float = 0.03,
) -> dict[int, list[Point]]:
    """Every robot's path to its point of the approach pattern (:func:`scene_approach`, :func:`assign`).

    Each path starts at the robot's position, ends exactly at its approach
    point and avoids the walls, the target and the decoys (robots' current
    positions are not obstacles: they move).  Robots are planned in id order;
    the approach points of those planned before are obstacles too, so paths
    prefer not to cross robots already standing in place (dropped for a robot
    that finds no path with them).  :class:`ValueError` if a robot has no path.
    """
    if not robots:
        return {}
    static = Grid.from_scene(scene, robot_radius, resolution=resolution, margin=margin)
    points = scene_approach(scene, len(robots), robot_radius, spread_deg=spread_deg, grid=static)
    chosen = assign(robots, points)
    budget = _waypoint_budget(len(robots))
    keep_clear = robot_radius + static.inflation + 2 * static.half_diagonal
    placed: list[Point] = []
    paths: dict[int, list[Point]] = {}
    for rid in sorted(robots):
        start = (float(robots[rid][0]), float(robots[rid][1]))
        end = (float(chosen[rid][0]), float(chosen[rid][1]))
        # others' final points, except any that would swallow this robot's own start or end cell
        others = [q for q in placed if math.dist(q, start) > keep_clear and math.dist(q, end) > keep_clear]
        grid = static.with_discs(others, robot_radius) if others else static
        raw = astar(grid, start, end)
        if raw is None and others:
            grid = static
            raw = astar(grid, start, end)
        if raw is None:
            raise ValueError(
                f"no collision-free path for robot {rid} from ({start[0]:.2f}, {start[1]:.2f})"
                f" to its approach point ({end[0]:.2f}, {end[1]:.2f})"
            )
        paths[rid] = smooth(raw, grid, max_points=budget)
        placed.append(end)
    return paths


# --------------------------------------------------------------------------- wire format


def path_to_wire(paths: Mapping[int, Sequence[Point]]) -> WirePaths:
    """``((robot, ((x, y), ...)), ...)`` in robot order, coordinates rounded to the millimetre.

    :class:`ValueError` if a coordinate is not finite or the value would break
    the message bound (``PATH_LEAVES_MAX`` scalars; it is 4 arrays deep).
    """
    out: list[tuple[int, tuple[tuple[float, float], ...]]] = []
    leaves = 0
    for rid in sorted(paths):
        if isinstance(rid, bool) or not isinstance(rid, int):
            raise ValueError(f"robot ids must be ints, got {rid!r}")
        wps: list[tuple[float, float]] = []
        for x, y in paths[rid]:
            fx, fy = float(x), float(y)
            if not (math.isfinite(fx) and math.isfinite(fy)):
                raise ValueError(f"robot {rid}: waypoint ({x!r}, {y!r}) is not finite")
            wps.append((round(fx, WIRE_DECIMALS), round(fy, WIRE_DECIMALS)))
        leaves += 1 + 2 * len(wps)
        out.append((int(rid), tuple(wps)))
    if leaves > PATH_LEAVES_MAX:
        raise ValueError(f"the paths need {leaves} numbers, more than a message holds ({PATH_LEAVES_MAX})")
    return tuple(out)


def _number(v: object, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{where}: expected a finite number, got {v!r}")
    return float(v)


def path_from_wire(value: object) -> dict[int, list[Point]]:
    """The paths in a :func:`path_to_wire` value (tuples or lists); :class:`ValueError` for anything else."""
    if not isinstance(value, tuple | list):
        raise ValueError(f"paths: expected an array of (robot, path) pairs, got {type(value).__name__}")
    paths: dict[int, list[Point]] = {}
    for n, entry in enumerate(value):
        if not isinstance(entry, tuple | list) or len(entry) != 2:
            raise ValueError(f"paths[{n}]: expected a (robot, path) pair, got {entry!r:.60}")
        rid, wps = entry
        if isinstance(rid, bool) or not isinstance(rid, int):
            raise ValueError(f"paths[{n}][0]: expected a robot id, got {rid!r}")
        if rid in paths:
            raise ValueError(f"paths[{n}]: robot {rid} appears twice")
        if not isinstance(wps, tuple | list):
            raise ValueError(f"paths[{n}][1]: expected an array of waypoints, got {type(wps).__name__}")
        pts: list[Point] = []
        for m, wp in enumerate(wps):
            if not isinstance(wp, tuple | list) or len(wp) != 2:
                raise ValueError(f"paths[{n}][1][{m}]: expected an (x, y) pair, got {wp!r:.60}")
            pts.append((_number(wp[0], f"paths[{n}][1][{m}][0]"), _number(wp[1], f"paths[{n}][1][{m}][1]")))
        paths[rid] = pts
    return paths
