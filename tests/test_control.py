"""The kinematic controllers, integrated at 60 Hz by a tiny unicycle / omnidirectional integrator."""

from __future__ import annotations

import itertools
import math
import random

import pytest

from robots.control import Drive, WalkState, face, pure_pursuit, push, random_walk
from robots.planning import plan_paths
from world.scene import DECOY_RGBS, TARGET_RGB, Command, Pose, Scene, Thing, wrap_angle

DT = 1 / 60
WHEEL_BASE = 0.2
MAX_SPEED = 0.4
DRIVES: tuple[Drive, ...] = ("diff", "omni")


def step(pose: Pose, cmd: Command, dt: float = DT) -> Pose:
    """One Euler step of the drive's kinematics (the command in the robot frame for omni)."""
    x, y, th = pose
    if cmd.kind == "diff":
        assert abs(cmd.a) <= MAX_SPEED + 1e-9
        assert abs(cmd.b) <= MAX_SPEED + 1e-9
        v, w = (cmd.a + cmd.b) / 2, (cmd.b - cmd.a) / WHEEL_BASE
        return x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, wrap_angle(th + w * dt)
    assert abs(cmd.a) <= MAX_SPEED + 1e-9
    assert abs(cmd.b) <= MAX_SPEED + 1e-9
    assert abs(cmd.c) <= 2.5 + 1e-9
    c, s = math.cos(th), math.sin(th)
    return x + (c * cmd.a - s * cmd.b) * dt, y + (s * cmd.a + c * cmd.b) * dt, wrap_angle(th + cmd.c * dt)


def _dist_to_polyline(p: tuple[float, float], path: list[tuple[float, float]]) -> float:
    best = math.inf
    for a, b in itertools.pairwise(path):
        ex, ey = b[0] - a[0], b[1] - a[1]
        t = max(0.0, min(1.0, ((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / (ex * ex + ey * ey)))
        best = min(best, math.hypot(a[0] + t * ex - p[0], a[1] + t * ey - p[1]))
    return best


L_PATH = [(-1.0, -1.0), (0.0, -1.0), (1.0, -1.0), (1.0, 0.0), (1.0, 1.0)]


@pytest.mark.parametrize("drive", DRIVES)
@pytest.mark.parametrize("start_heading", [0.0, math.pi / 2, math.pi])
def test_pure_pursuit_follows_an_l_shaped_path_to_its_end(drive: Drive, start_heading: float) -> None:
    pose: Pose = (-1.0, -1.0, start_heading)
    index, done, t = 0, False, 0.0
    worst = 0.0
    indices = []
    while not done:
        cmd, index, done = pure_pursuit(
            pose, L_PATH, lookahead=0.3, speed=0.3, drive=drive, wheel_base=WHEEL_BASE, max_speed=MAX_SPEED, index=index
        )
        assert cmd.kind == drive
        indices.append(index)
        pose = step(pose, cmd)
        t += DT
        worst = max(worst, _dist_to_polyline(pose[:2], L_PATH))
        assert t < 25.0, f"not at the end after {t:.1f} s: {pose}"
    assert math.dist(pose[:2], L_PATH[-1]) <= 0.05 + 1e-9
    assert worst < 0.2  # it cuts the corner a little, no more
    assert indices == sorted(indices)  # never slips back along the path
    assert t < 4.0 / 0.3 + 6.0  # 4 m at 0.3 m/s, plus turning and the slow-down at the end
    if drive == "omni":
        assert abs(wrap_angle(pose[2] - math.pi / 2)) < 0.2  # turned to the last leg's heading


def test_pure_pursuit_turns_in_place_when_the_path_is_behind() -> None:
    path = [(0.0, 0.0), (1.0, 0.0)]
    cmd, index, done = pure_pursuit(
        (0.0, 0.0, math.pi), path, lookahead=0.3, speed=0.3, drive="diff", wheel_base=0.2, max_speed=0.4
    )
    assert not done
    assert index == 1
    assert cmd.a == pytest.approx(-cmd.b)
    assert cmd.a != 0.0


def test_pure_pursuit_at_the_end_reports_done_and_stops() -> None:
    for drive in DRIVES:
        cmd, index, done = pure_pursuit(
            (1.0, 1.0, 0.0), L_PATH, lookahead=0.3, speed=0.3, drive=drive, wheel_base=0.2, max_speed=0.4
        )
        assert done
        assert index == len(L_PATH) - 1
        assert (cmd.a, cmd.b, cmd.c) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("drive", DRIVES)
def test_face_turns_in_place_to_the_heading(drive: Drive) -> None:
    pose: Pose = (0.3, -0.2, 0.0)
    for _ in range(240):
        cmd = face(pose, 2.5, drive)
        pose = step(pose, cmd)
    assert pose[:2] == pytest.approx((0.3, -0.2), abs=1e-9)
    assert abs(wrap_angle(pose[2] - 2.5)) < 0.01


def _clearance(p: tuple[float, float], scene: Scene) -> float:
    """Distance from p to the nearest wall or thing."""
    best = scene.half - max(abs(p[0]), abs(p[1]))
    for t in scene.things:
        dx, dy = p[0] - t.x, p[1] - t.y
        c, s = math.cos(t.theta), math.sin(t.theta)
        qx, qy = abs(c * dx + s * dy) - t.size, abs(-s * dx + c * dy) - t.size
        box = math.hypot(max(qx, 0.0), max(qy, 0.0)) + min(max(qx, qy), 0.0)
        best = min(best, math.hypot(dx, dy) - t.size if t.shape == "circle" else box)
    return best


@pytest.mark.parametrize("seed", range(10))
def test_pure_pursuit_along_planned_paths_keeps_clear_of_everything(seed: int) -> None:
    rng = random.Random(seed)
    target = Thing(
        "target", 0, rng.uniform(-0.8, 0.5), rng.uniform(-0.8, 0.5), rng.uniform(-3, 3), "box", 0.15, TARGET_RGB
    )
    decoys: list[Thing] = []
    while len(decoys) < 3:
        x, y = rng.uniform(-1.4, 1.4), rng.uniform(-1.4, 1.4)
        if math.dist((x, y), (target.x, target.y)) > 0.85 and all(math.dist((x, y), (d.x, d.y)) > 0.7 for d in decoys):
            decoys.append(Thing("decoy", len(decoys), x, y, 0.0, "circle", 0.12, DECOY_RGBS[0]))
    scene = Scene(half=2.0, things=(target, *decoys), goal=(1.1, 1.1, 1.9, 1.9))
    robots: dict[int, Pose] = {}
    while len(robots) < 3:
        x, y = rng.uniform(-1.8, 1.8), rng.uniform(-1.8, 1.8)
        if _clearance((x, y), scene) > 0.2 and all(math.dist((x, y), p[:2]) > 0.3 for p in robots.values()):
            robots[len(robots)] = (x, y, rng.uniform(-math.pi, math.pi))
    paths = plan_paths(scene, robots, 0.12)
    for rid, path in paths.items():
        for drive in DRIVES:
            pose, index, done, t = robots[rid], 0, False, 0.0
            while not done:
                cmd, index, done = pure_pursuit(
                    pose,
                    path,
                    lookahead=0.25,
                    speed=0.3,
                    drive=drive,
                    wheel_base=WHEEL_BASE,
                    max_speed=MAX_SPEED,
                    index=index,
                )
                pose = step(pose, cmd)
                t += DT
                assert _clearance(pose[:2], scene) > 0.12, f"robot {rid} ({drive}) touches something at {pose}"
                assert t < 30.0
            assert math.dist(pose[:2], path[-1]) <= 0.05 + 1e-9


# --------------------------------------------------------------------------- push

OBJ = (0.0, 0.0)
GOAL = (1.5, 1.5)
UX, UY = 1 / math.sqrt(2), 1 / math.sqrt(2)  # towards the goal
NX, NY = -UY, UX
CONTACT = 0.3


def _frame(pose: Pose) -> tuple[float, float]:
    rx, ry = pose[0] - OBJ[0], pose[1] - OBJ[1]
    return rx * UX + ry * UY, rx * NX + ry * NY


def _world_velocity(pose: Pose, cmd: Command) -> tuple[float, float]:
    nxt = step(pose, cmd, 1.0)
    return nxt[0] - pose[0], nxt[1] - pose[1]


@pytest.mark.parametrize("drive", DRIVES)
@pytest.mark.parametrize("slot", [-0.25, 0.0, 0.25])
def test_push_drives_towards_the_goal_when_aligned_behind_the_object(drive: Drive, slot: float) -> None:
    heading = math.atan2(UY, UX)
    pose: Pose = (OBJ[0] - CONTACT * UX + slot * NX, OBJ[1] - CONTACT * UY + slot * NY, heading)
    cmd = _push(pose, OBJ, slot, drive)
    vx, vy = _world_velocity(pose, cmd)
    speed = math.hypot(vx, vy)
    assert speed > 0.25
    assert (vx * UX + vy * UY) / speed > 0.999  # straight at the goal
    if drive == "diff":
        assert cmd.a == pytest.approx(cmd.b)
    else:
        assert cmd.b == pytest.approx(0.0, abs=1e-9)
        assert cmd.c == pytest.approx(0.0, abs=1e-9)
    # slightly off the slot line (further back): it steers back towards it while still going forwards
    off: Pose = (pose[0] + 0.05 * NX - 0.2 * UX, pose[1] + 0.05 * NY - 0.2 * UY, heading)
    after = off
    for _ in range(30):
        after = step(after, _push(after, OBJ, slot, drive))
    assert _frame(after)[1] - slot < 0.045
    assert _frame(after)[0] > _frame(off)[0] + 0.1


def _push(pose: Pose, obj: tuple[float, float], slot: float, drive: Drive) -> Command:
    return push(pose, obj, GOAL, slot, speed=0.3, drive=drive, wheel_base=WHEEL_BASE, max_speed=MAX_SPEED)


@pytest.mark.parametrize("drive", DRIVES)
@pytest.mark.parametrize(
    "start",
    [
        (0.6, 0.6, math.pi / 4),  # between the object and the goal, facing the goal
        (0.5, -0.1, math.pi),  # beside it
        (-0.1, 0.6, -math.pi / 2),  # on the other side
        (-0.7, -0.2, 0.0),  # behind but off the slot
    ],
)
@pytest.mark.parametrize("slot", [-0.25, 0.0, 0.25])
def test_push_brings_an_unaligned_robot_behind_the_object(drive: Drive, start: Pose, slot: float) -> None:
    pose = start
    nearest = math.inf
    for _ in range(60 * 30):
        along, across = _frame(pose)
        if along < -CONTACT / 2 and abs(across - slot) <= 0.1:
            break
        pose = step(pose, _push(pose, OBJ, slot, drive))
        nearest = min(nearest, math.dist(pose[:2], OBJ))
    else:
        pytest.fail(f"not behind the object after 30 s: {pose}")
    assert nearest >= CONTACT  # went round the object, not through it
    # then it pushes: a crude box that its back face keeps CONTACT ahead of the robot, along the goal direction
    obj = OBJ
    for _ in range(5 * 60):
        pose = step(pose, _push(pose, obj, slot, drive))
        gap = (pose[0] - obj[0]) * UX + (pose[1] - obj[1]) * UY + CONTACT
        if gap > 0:
            obj = (obj[0] + gap * UX, obj[1] + gap * UY)
    rx, ry = pose[0] - obj[0], pose[1] - obj[1]
    assert abs(rx * NX + ry * NY - slot) < 0.05
    assert abs(wrap_angle(pose[2] - math.atan2(UY, UX))) < 0.1
    assert math.dist(obj, OBJ) > 1.0  # 5 s at up to 0.3 m/s, less the time to line up


@pytest.mark.parametrize("seed", range(40))
def test_push_from_random_starts_gets_behind_without_touching_the_object(seed: int) -> None:
    rng = random.Random(seed)
    drive, slot = rng.choice(DRIVES), rng.uniform(-0.3, 0.3)
    pose: Pose = (0.0, 0.0, 0.0)
    while math.dist(pose[:2], OBJ) <= CONTACT + 0.02:
        pose = (rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi))
    for _ in range(60 * 30):
        along, across = _frame(pose)
        if along < -CONTACT / 2 and abs(across - slot) <= 0.1:
            break
        pose = step(pose, _push(pose, OBJ, slot, drive))
        assert math.dist(pose[:2], OBJ) >= CONTACT
    else:
        pytest.fail(f"not behind the object after 30 s: {pose}")


# --------------------------------------------------------------------------- random walk


@pytest.mark.parametrize("drive", DRIVES)
@pytest.mark.parametrize("seed", range(3))
def test_random_walk_stays_inside_the_arena(drive: Drive, seed: int) -> None:
    half, radius = 2.0, 0.12
    rng = random.Random(seed)
    pose: Pose = (0.0, 0.0, 0.3)
    state = WalkState()
    obstacles = [(0.8, 0.8), (-1.0, 0.5)]
    seen_x, seen_y = set(), set()
    moved = 0.0
    for _ in range(10_000):
        cmd, state = random_walk(
            pose, rng, half, radius, state, obstacles=obstacles, obstacle_radius=0.12, speed=0.3, drive=drive
        )
        nxt = step(pose, cmd)
        moved += math.dist(nxt[:2], pose[:2])
        pose = nxt
        assert abs(pose[0]) <= half - radius, pose
        assert abs(pose[1]) <= half - radius, pose
        assert all(math.dist(pose[:2], o) >= radius + 0.12 for o in obstacles), pose
        seen_x.add(math.floor(pose[0]))
        seen_y.add(math.floor(pose[1]))
    assert moved > 10.0  # it wanders rather than spinning on the spot
    assert len(seen_x) >= 3
    assert len(seen_y) >= 3


def test_random_walk_is_reproducible_and_turns_away_from_a_wall() -> None:
    def run(seed: int) -> list[Command]:
        rng, state, pose = random.Random(seed), WalkState(), (0.0, 0.0, 0.0)
        out = []
        for _ in range(500):
            cmd, state = random_walk(pose, rng, 2.0, 0.12, state)
            pose = step(pose, cmd)
            out.append(cmd)
        return out

    assert run(5) == run(5)
    # facing a wall it is about to touch: it turns in place instead of driving on
    cmd, state = random_walk((1.8, 0.0, 0.0), random.Random(0), 2.0, 0.12, WalkState())
    assert cmd.a == pytest.approx(-cmd.b)
    assert cmd.a != 0.0
    assert state.heading is not None
    assert math.cos(state.heading) < 0  # it wants to head back in
