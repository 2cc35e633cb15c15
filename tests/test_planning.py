"""The path finder: the approach pattern, the assignment, A*, and plan_paths on random scenes."""

from __future__ import annotations

import itertools
import math
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robots.grid import MAX_WAYPOINTS, WAYPOINT_SPACING, Grid, Point, astar, smooth
from robots.planning import (
    approach_points,
    approach_standoff,
    assign,
    path_from_wire,
    path_to_wire,
    plan_paths,
    scene_approach,
)
from swarmrt.core.consensus import Kind
from swarmrt.core.hlc import Hlc
from swarmrt.wire import PATH_LEAVES_MAX, Opener, Sealer, generate_key
from world.scene import DECOY_RGBS, ROBOT_RGB, TARGET_RGB, Pose, Scene, Thing, wrap_angle

R = 0.12  # robot radius
GOAL = (1.1, 1.1, 1.9, 1.9)

coords = st.floats(-2.0, 2.0, allow_nan=False)


def _mirror(p: Point, obj: Point, goal: Point) -> Point:
    """p reflected in the line through obj and goal."""
    ux, uy = goal[0] - obj[0], goal[1] - obj[1]
    L = math.hypot(ux, uy)
    ux, uy = ux / L, uy / L
    rx, ry = p[0] - obj[0], p[1] - obj[1]
    along = rx * ux + ry * uy
    fx, fy = obj[0] + along * ux, obj[1] + along * uy
    return 2 * fx - p[0], 2 * fy - p[1]


# --------------------------------------------------------------------------- approach pattern


@settings(max_examples=200)
@given(
    ox=coords,
    oy=coords,
    gx=coords,
    gy=coords,
    k=st.integers(1, 8),
    standoff=st.floats(0.2, 1.5),
    spread=st.floats(10.0, 180.0),
)
def test_approach_points_form_a_symmetric_arc_behind_the_object_facing_the_goal(
    ox: float, oy: float, gx: float, gy: float, k: int, standoff: float, spread: float
) -> None:
    obj, goal = (ox, oy), (gx, gy)
    if math.dist(obj, goal) < 0.05:
        return
    pts = approach_points(obj, goal, k, standoff=standoff, spread_deg=spread)
    assert len(pts) == k
    to_goal = math.atan2(gy - oy, gx - ox)
    angles = [math.atan2(p[1] - oy, p[0] - ox) for p in pts]
    for p, ang in zip(pts, angles, strict=True):
        assert math.dist(p[:2], obj) == pytest.approx(standoff, abs=1e-9)
        # on the far side: within spread / 2 of straight behind, so at least 90 degrees from the goal direction
        assert abs(wrap_angle(ang - (to_goal + math.pi))) <= math.radians(spread) / 2 + 1e-9
        assert math.dist(p[:2], goal) >= math.dist(obj, goal) - 1e-9 or spread > 179.0
        # faces the object, hence the goal side
        assert abs(wrap_angle(p[2] - math.atan2(oy - p[1], ox - p[0]))) < 1e-9
        assert math.cos(p[2] - to_goal) >= math.cos(math.radians(spread) / 2) - 1e-9
    for i in range(k):  # point i mirrors point k - 1 - i
        mx, my = _mirror(pts[i][:2], obj, goal)
        assert (mx, my) == pytest.approx(pts[k - 1 - i][:2], abs=1e-9)
        assert wrap_angle(pts[i][2] - to_goal) == pytest.approx(-wrap_angle(pts[k - 1 - i][2] - to_goal), abs=1e-9)
    if k == 1:
        assert abs(wrap_angle(angles[0] - to_goal - math.pi)) < 1e-9
    else:  # evenly spaced, spanning the spread
        gaps = [wrap_angle(b - a) for a, b in itertools.pairwise(angles)]
        for gap in gaps:
            assert gap == pytest.approx(math.radians(spread) / (k - 1), abs=1e-9)


def test_approach_points_examples() -> None:
    (p,) = approach_points((0.0, 0.0), (1.0, 0.0), 1, standoff=0.5)
    assert p == pytest.approx((-0.5, 0.0, 0.0))
    a, b, c = approach_points((0.0, 0.0), (0.0, 2.0), 3, standoff=1.0, spread_deg=180.0)
    assert a[:2] == pytest.approx((-1.0, 0.0), abs=1e-12)  # counter-clockwise around the object
    assert b[:2] == pytest.approx((0.0, -1.0), abs=1e-12)  # straight behind
    assert c[:2] == pytest.approx((1.0, 0.0), abs=1e-12)
    assert b[2] == pytest.approx(math.pi / 2)
    with pytest.raises(ValueError):
        approach_points((0.0, 0.0), (1.0, 0.0), 0, standoff=0.5)
    with pytest.raises(ValueError):
        approach_points((0.0, 0.0), (1.0, 0.0), 2, standoff=0.0)


# --------------------------------------------------------------------------- assignment


def _brute_cost(robots: dict[int, Pose], points: list[Pose]) -> float:
    ids = sorted(robots)
    return min(
        sum(math.dist(robots[r][:2], points[j][:2]) for r, j in zip(ids, perm, strict=True))
        for perm in itertools.permutations(range(len(points)), len(ids))
    )


def _cost(robots: dict[int, Pose], chosen: dict[int, Pose]) -> float:
    return sum(math.dist(robots[r][:2], chosen[r][:2]) for r in robots)


@pytest.mark.parametrize("seed", range(30))
def test_assignment_is_optimal_and_a_bijection(seed: int) -> None:
    rng = random.Random(seed)
    n = rng.randint(1, 8)
    m = n if n == 8 else n + rng.choice((0, 0, 1))  # brute force in the test: at most 8! permutations
    robots = {rng.randrange(100) * 10 + i: (rng.uniform(-2, 2), rng.uniform(-2, 2), 0.0) for i in range(n)}
    points = [(rng.uniform(-2, 2), rng.uniform(-2, 2), 0.0) for _ in range(m)]
    chosen = assign(robots, points)
    assert set(chosen) == set(robots)
    assert len({points.index(p) for p in chosen.values()}) == n  # distinct points
    assert _cost(robots, chosen) == pytest.approx(_brute_cost(robots, points), abs=1e-9)  # 8 robots: Hungarian
    assert assign(robots, points) == chosen  # deterministic


def test_assignment_examples() -> None:
    robots = {0: (0.0, 0.0, 0.0), 1: (10.0, 0.0, 0.0)}
    points = [(10.0, 1.0, 0.0), (0.0, 1.0, 0.0)]
    assert assign(robots, points) == {0: points[1], 1: points[0]}
    # a tie: the lexicographically first optimum
    tie = {0: (0.0, 0.0, 0.0), 1: (0.0, 0.0, 0.0)}
    assert assign(tie, points) == {0: points[0], 1: points[1]}
    assert assign({}, points) == {}
    with pytest.raises(ValueError):
        assign(robots, points[:1])


# --------------------------------------------------------------------------- grid and A*


def _empty_scene(*things: Thing) -> Scene:
    return Scene(half=2.0, things=things, goal=GOAL)


def _path_is_free(path: list[Point], grid: Grid, step: float = 0.005) -> bool:
    for a, b in itertools.pairwise(path):
        n = max(1, math.ceil(math.dist(a, b) / step))
        for t in np.linspace(0.0, 1.0, n + 1):
            if not grid.point_free(a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])):
                return False
    return True


def test_grid_from_scene_inflates_walls_and_things() -> None:
    box = Thing("target", 0, 0.0, 0.0, math.pi / 4, "box", 0.15, TARGET_RGB)
    robot = Thing("robot", 3, 1.0, 1.0, 0.0, "circle", R, ROBOT_RGB)
    grid = Grid.from_scene(_empty_scene(box, robot), R, margin=0.03)
    assert grid.n == 80
    assert not grid.point_free(0.0, 0.0)
    assert not grid.point_free(0.15 * math.sqrt(2) + R + 0.02, 0.0)  # the rotated box's corner, inflated
    assert grid.point_free(0.6, 0.0)
    assert not grid.point_free(-1.9, 0.0)
    assert not grid.point_free(0.0, 1.87)  # walls
    assert grid.point_free(-1.75, 0.0)
    assert not grid.point_free(2.5, 0.0)  # outside the arena
    assert grid.point_free(1.0, 1.0)  # robots are not obstacles by default
    with_robots = Grid.from_scene(_empty_scene(box, robot), R, include_robots=True)
    assert not with_robots.point_free(1.0, 1.0)
    assert Grid.from_scene(_empty_scene(box, robot), R, include_robots=True, ignore_robots=[3]).point_free(1.0, 1.0)


def test_segment_cells_cover_the_segment() -> None:
    grid = Grid.from_scene(_empty_scene(), R)
    rng = random.Random(1)
    for _ in range(200):
        a = (rng.uniform(-2, 2), rng.uniform(-2, 2))
        b = (rng.uniform(-2, 2), rng.uniform(-2, 2))
        cells = grid.segment_cells(a, b)
        for t in np.linspace(0, 1, 2001):
            assert grid.cell(a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])) in cells


def _wall_scene() -> Scene:
    """A wall of decoys across x = 0 from y = -2 up to y = 1 (a gap at the top)."""
    decoys = tuple(Thing("decoy", i, 0.0, -2.0 + 0.1 * i, 0.0, "circle", 0.1, DECOY_RGBS[0]) for i in range(31))
    return _empty_scene(*decoys)


def test_astar_goes_around_a_wall() -> None:
    scene = _wall_scene()
    grid = Grid.from_scene(scene, R)
    start, goal = (-1.0, -1.0), (1.0, -1.0)
    raw = astar(grid, start, goal)
    assert raw is not None
    assert raw[0] == start
    assert raw[-1] == goal
    assert max(y for _, y in raw) > 1.0  # through the gap
    assert _path_is_free(raw, grid)
    path = smooth(raw, grid)
    assert path[0] == start
    assert path[-1] == goal
    assert _path_is_free(path, grid)
    assert len(path) <= MAX_WAYPOINTS
    assert all(math.dist(a, b) <= WAYPOINT_SPACING + 1e-9 for a, b in itertools.pairwise(path))
    length = sum(math.dist(a, b) for a, b in itertools.pairwise(path))
    raw_length = sum(math.dist(a, b) for a, b in itertools.pairwise(raw))
    assert length <= raw_length + 1e-9
    assert astar(grid, start, goal) == raw  # deterministic


def test_astar_returns_none_when_the_goal_is_enclosed() -> None:
    ring = tuple(
        Thing("decoy", i, 0.8 * math.cos(a), 0.8 * math.sin(a), 0.0, "circle", 0.1, DECOY_RGBS[1])
        for i, a in enumerate(np.linspace(0, 2 * math.pi, 40, endpoint=False))
    )
    grid = Grid.from_scene(_empty_scene(*ring), R)
    assert grid.point_free(0.0, 0.0)
    assert astar(grid, (-1.5, -1.5), (0.0, 0.0)) is None
    assert astar(grid, (0.0, 0.0), (-1.5, -1.5)) is None
    assert astar(grid, (0.1, 0.0), (-0.1, 0.1)) is not None  # inside the ring is fine


def test_astar_starts_from_the_nearest_free_cell_when_the_start_is_occupied() -> None:
    grid = Grid.from_scene(_wall_scene(), R)
    start = (0.0, -1.0)  # inside the wall
    raw = astar(grid, start, (1.0, -1.0))
    assert raw is not None
    assert raw[0] == start
    assert grid.point_free(*raw[1])
    assert _path_is_free(raw[1:], grid)


def test_smooth_limits_waypoints() -> None:
    grid = Grid.from_scene(_empty_scene(), R)
    path = smooth([(-1.8, -1.8), (1.8, 1.8)], grid, max_points=10)
    assert len(path) == 10
    assert path[0] == (-1.8, -1.8)
    assert path[-1] == (1.8, 1.8)
    assert len(smooth([(-1.8, -1.8), (1.8, 1.8)], grid)) == math.ceil(math.dist((-1.8, -1.8), (1.8, 1.8)) / 0.25) + 1


# --------------------------------------------------------------------------- plan_paths on random scenes


def _random_scene(seed: int) -> tuple[Scene, dict[int, Pose]]:
    rng = random.Random(seed)
    k = rng.randint(1, 5)
    while True:
        tx, ty = rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)
        if math.dist((tx, ty), (1.5, 1.5)) > 1.0:
            break
    target = Thing("target", 0, tx, ty, rng.uniform(-math.pi, math.pi), "box", 0.15, TARGET_RGB)
    decoys: list[Thing] = []
    while len(decoys) < 3:
        dx, dy = rng.uniform(-1.4, 1.4), rng.uniform(-1.4, 1.4)
        if math.dist((dx, dy), (tx, ty)) > 0.85 and all(math.dist((dx, dy), (d.x, d.y)) > 0.7 for d in decoys):
            decoys.append(Thing("decoy", len(decoys), dx, dy, 0.0, "circle", 0.12, DECOY_RGBS[len(decoys)]))
    scene = _empty_scene(target, *decoys)
    grid = Grid.from_scene(scene, R)
    robots: dict[int, Pose] = {}
    while len(robots) < k:
        x, y = rng.uniform(-1.85, 1.85), rng.uniform(-1.85, 1.85)
        if grid.point_free(x, y) and all(math.dist((x, y), p[:2]) > 2 * R + 0.05 for p in robots.values()):
            robots[len(robots) * 2 + 1] = (x, y, rng.uniform(-math.pi, math.pi))
    return scene, robots


def _clearance(p: Point, things: tuple[Thing, ...]) -> float:
    """Distance from p to the nearest wall or thing (exact geometry, not the grid)."""
    best = 2.0 - max(abs(p[0]), abs(p[1]))
    for t in things:
        dx, dy = p[0] - t.x, p[1] - t.y
        if t.shape == "circle":
            d = math.hypot(dx, dy) - t.size
        else:
            c, s = math.cos(t.theta), math.sin(t.theta)
            qx, qy = abs(c * dx + s * dy) - t.size, abs(-s * dx + c * dy) - t.size
            d = math.hypot(max(qx, 0.0), max(qy, 0.0)) + min(max(qx, qy), 0.0)
        best = min(best, d)
    return best


@pytest.mark.parametrize("seed", range(40))
def test_plan_paths_on_random_scenes(seed: int) -> None:
    scene, robots = _random_scene(seed)
    paths = plan_paths(scene, robots, R)
    assert set(paths) == set(robots)
    expected = assign(robots, scene_approach(scene, len(robots), R))
    target = next(t for t in scene.things if t.kind == "target")
    goal = ((GOAL[0] + GOAL[2]) / 2, (GOAL[1] + GOAL[3]) / 2)
    standoff = approach_standoff(target, R, len(robots))
    raw = approach_points((target.x, target.y), goal, len(robots), standoff=standoff)
    static = Grid.from_scene(scene, R)
    if all(static.point_free(p[0], p[1]) for p in raw):  # room for the whole pattern: nothing moved
        assert sorted(expected.values()) == sorted(raw)
    ends = [p[-1] for p in paths.values()]
    assert all(math.dist(a, b) > 2 * R for a, b in itertools.combinations(ends, 2))  # nobody shares an end
    plain = Grid.from_scene(scene, R, margin=0.0)  # inflated by the robot radius only
    for rid, path in paths.items():
        assert path[0] == robots[rid][:2]
        assert path[-1] == expected[rid][:2]
        assert 2 <= len(path) <= MAX_WAYPOINTS or path[0] == path[-1]
        assert all(math.dist(a, b) <= WAYPOINT_SPACING + 1e-9 for a, b in itertools.pairwise(path))
        assert _path_is_free(path, plain), f"robot {rid}'s path leaves the free space"
        for a, b in itertools.pairwise(path):
            for t in np.linspace(0.0, 1.0, 20):
                p = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
                assert _clearance(p, scene.things) >= R
    wire = path_to_wire(paths)
    assert sum(1 + 2 * len(p) for _, p in wire) <= PATH_LEAVES_MAX
    back = path_from_wire(wire)
    assert set(back) == set(paths)
    for rid, path in paths.items():
        assert len(back[rid]) == len(path)
        assert all(math.dist(a, b) <= 1e-3 for a, b in zip(path, back[rid], strict=True))
    assert plan_paths(scene, robots, R) == paths  # deterministic


def test_plan_paths_raises_when_a_robot_is_walled_in() -> None:
    ring = tuple(
        Thing("decoy", i, -1.0 + 0.5 * math.cos(a), -1.0 + 0.5 * math.sin(a), 0.0, "circle", 0.1, DECOY_RGBS[2])
        for i, a in enumerate(np.linspace(0, 2 * math.pi, 30, endpoint=False))
    )
    target = Thing("target", 0, 0.5, 0.0, 0.0, "box", 0.15, TARGET_RGB)
    scene = _empty_scene(target, *ring)
    with pytest.raises(ValueError, match="robot 4"):
        plan_paths(scene, {4: (-1.0, -1.0, 0.0), 5: (1.0, -1.0, 0.0)}, R)
    with pytest.raises(ValueError, match="no target"):
        plan_paths(_empty_scene(), {0: (0.0, 0.0, 0.0)}, R)


def test_approach_points_near_a_wall_move_into_free_cells() -> None:
    target = Thing("target", 0, -1.7, -1.7, 0.0, "box", 0.15, TARGET_RGB)  # in a corner, opposite the goal
    scene = _empty_scene(target)
    grid = Grid.from_scene(scene, R)
    pts = scene_approach(scene, 3, R)
    assert all(grid.point_free(p[0], p[1]) for p in pts)
    assert all(math.dist(a[:2], b[:2]) > 2 * R for a, b in itertools.combinations(pts, 2))
    paths = plan_paths(scene, {0: (1.0, -1.0, 0.0), 1: (0.0, 0.0, 0.0), 2: (-1.0, 1.0, 0.0)}, R)
    assert all(_path_is_free(p, Grid.from_scene(scene, R, margin=0.0)) for p in paths.values())


# --------------------------------------------------------------------------- the wire


def test_wire_round_trip_and_bounds() -> None:
    paths = {2: [(0.12345, -1.98765), (1.0, 1.0)], 0: [(-0.0004, 0.5)]}
    wire = path_to_wire(paths)
    assert wire == ((0, ((-0.0, 0.5),)), (2, ((0.123, -1.988), (1.0, 1.0))))
    assert path_from_wire(wire) == {0: [(-0.0, 0.5)], 2: [(0.123, -1.988), (1.0, 1.0)]}
    assert path_from_wire([[1, [[0, 1]]]]) == {1: [(0.0, 1.0)]}  # lists (and ints) are accepted too
    # the message layer accepts it as a value
    key = generate_key(random.Random(0))
    frame = Sealer(key, "s", 0, 1).seal(-1, Kind.PLAIN, -1, Hlc(1, 0), {"channel": "path", "data": wire})
    env = Opener(key, "s", 3).open(frame)
    assert path_from_wire(env.body["data"]) == path_from_wire(wire)
    with pytest.raises(ValueError):
        path_to_wire({0: [(0.0, 0.0)] * 2048})  # 1 + 4096 numbers
    with pytest.raises(ValueError):
        path_to_wire({0: [(math.nan, 0.0)]})
    for bad in (None, ((0, ((1.0,),)),), ((True, ()),), ((0, ()), (0, ())), ((0, ((1.0, "x"),)),)):
        with pytest.raises(ValueError):
            path_from_wire(bad)


def test_many_robots_fit_one_message() -> None:
    scene = _empty_scene(Thing("target", 0, -0.3, -0.3, 0.0, "box", 0.15, TARGET_RGB))
    rng = random.Random(7)
    robots: dict[int, Pose] = {}
    while len(robots) < 12:
        x, y = rng.uniform(-1.8, 1.8), rng.uniform(-1.8, 1.8)
        if math.dist((x, y), (-0.3, -0.3)) > 1.5 and all(math.dist((x, y), p[:2]) > 0.3 for p in robots.values()):
            robots[len(robots)] = (x, y, 0.0)
    paths = plan_paths(scene, robots, R, spread_deg=300.0)
    wire = path_to_wire(paths)
    assert sum(1 + 2 * len(p) for _, p in wire) <= PATH_LEAVES_MAX
