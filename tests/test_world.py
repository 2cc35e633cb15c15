"""The world: physics (world.sim), its wire protocol (world.protocol), its server and its snapshot."""

from __future__ import annotations

import json
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import msgpack
import numpy as np
import pytest

from swarmrt.core.clock import VirtualClock
from swarmrt.core.consensus import Kind
from swarmrt.core.errors import UsageError
from swarmrt.core.transport import MemoryBus, MemoryTransport
from swarmrt.wire import generate_key, write_key
from world._snapshot_legend import BAR_RGB, PANEL_PX, scale_bar
from world.protocol import (
    DOMAIN,
    MAX_JPEG,
    REASONS,
    WORLD,
    WorldOpener,
    WorldRejected,
    WorldSealer,
    command_body,
    command_of,
    wkeys,
)
from world.render import decode_frame, encode_frame, id_box, topdown_scale
from world.scene import GOAL_RGB, Command, WorldConfig, wrap_angle
from world.server import (
    COMMAND_TIMEOUT_S,
    MAX_CATCHUP,
    TOPDOWN_PX,
    VIDEO_FPS,
    VideoSink,
    WorldServer,
    main,
    state_body,
)
from world.sim import GOAL_CLEARANCE, World, in_rect
from world.snapshot import SNAPSHOT_PX, figure, snapshot

ROOT = Path(__file__).resolve().parent.parent
KEY = bytes(range(32))
SWARM = "w1"


# ------------------------------------------------------------------------------------------ helpers


def place(world: World, body: Any, x: float, y: float, theta: float = 0.0) -> None:
    """Put a body somewhere, at rest (test set-up only)."""
    body.position = (x, y)
    body.angle = theta
    body.velocity = (0.0, 0.0)
    body.angular_velocity = 0.0
    world.space.reindex_shapes_for_body(body)


def clear_arena(world: World) -> None:
    """Robots on a row along y = -1.6, the target and the decoys parked along y = 1.6."""
    for i, b in enumerate(world.robots):
        place(world, b, -1.6 + 0.4 * i, -1.6, math.pi / 2)
    place(world, world.target, -1.5, 1.6)
    for j, b in enumerate(world.decoys):
        place(world, b, -0.9 + 0.4 * j, 1.6)


def random_commands(rng: random.Random, k: int, kind: str = "diff") -> dict[int, Command]:
    return {i: Command(kind, rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-3, 3)) for i in range(k)}


def push_controller(world: World, lateral: tuple[float, ...] = (-0.09, 0.0, 0.09)) -> dict[int, Command]:
    """Line up behind the target opposite the goal, then drive it goal-wards, steering to keep it ahead."""
    c = world.config
    tx, ty, _ = world.target_pose()
    gx0, gy0, gx1, gy1 = c.goal
    ux, uy = (gx0 + gx1) / 2 - tx, (gy0 + gy1) / 2 - ty
    d = math.hypot(ux, uy) or 1.0
    ux, uy = ux / d, uy / d  # towards the goal
    nx, ny = -uy, ux  # to its left
    stand = 1.5 * c.target_half + c.robot_radius + 0.05
    cmds = {}
    for i, (x, y, th) in world.poses().items():
        off = lateral[i % len(lateral)]
        along = (x - tx) * ux + (y - ty) * uy  # < 0: behind the target
        side = (x - tx) * nx + (y - ty) * ny
        bx, by = tx - ux * stand + nx * off, ty - uy * stand + ny * off
        if along > -0.6 * stand:  # on the wrong side: go round it, clear of its corners
            s = 1.0 if side >= 0 else -1.0
            clear = stand + 0.1
            if abs(side) < 0.9 * clear and along > 0:
                aim = (tx + nx * s * clear, ty + ny * s * clear)
            else:
                aim = (tx + nx * s * clear - ux * 0.8 * stand, ty + ny * s * clear - uy * 0.8 * stand)
        elif math.hypot(x - bx, y - by) > 0.08 and abs(side - off) > 0.06:
            aim = (bx, by)  # to the staging point
        else:  # push through the target toward the goal, correcting the lateral error
            err = side - off
            aim = (tx + ux * 0.6 - nx * err * 2, ty + uy * 0.6 - ny * err * 2)
        e = wrap_angle(math.atan2(aim[1] - y, aim[0] - x) - th)
        w = max(-4.0, min(4.0, 3.0 * e))
        v = 0.0 if abs(e) > 1.2 else c.max_speed * math.cos(e) ** 2
        cmds[i] = Command("diff", v - w * c.wheel_base / 2, v + w * c.wheel_base / 2)
    return cmds


# ------------------------------------------------------------------------------------------ physics


def test_same_seed_and_commands_give_the_same_digest_and_another_seed_differs():
    def run(seed: int) -> str:
        w = World(WorldConfig(robots=4), seed)
        rng = random.Random(99)
        for _ in range(600):
            w.step(random_commands(rng, 4))
        return w.digest()

    assert run(5) == run(5)
    assert run(5) != run(6)
    assert World(WorldConfig(), 5).digest() != World(WorldConfig(), 6).digest()


def test_placement_is_seeded_and_nothing_overlaps():
    for seed in range(20):
        w = World(WorldConfig(robots=8), seed)
        c = w.config
        things = [(*p[:2], c.robot_radius) for p in w.poses().values()]
        things += [(*p[:2], c.decoy_radius) for p in w.decoy_poses()]
        things.append((*w.target_pose()[:2], c.target_half * math.sqrt(2)))
        for i, (x, y, r) in enumerate(things):
            assert abs(x) + r <= c.half
            assert abs(y) + r <= c.half
            for x2, y2, r2 in things[i + 1 :]:
                assert math.hypot(x - x2, y - y2) > r + r2
        tx, ty, _ = w.target_pose()
        assert not in_rect(tx, ty, c.goal)
    assert World(WorldConfig(), 3).poses() == World(WorldConfig(), 3).poses()


@pytest.mark.parametrize("drive", ["diff", "omni"])
def test_walls_hold_the_robots_in(drive):
    w = World(WorldConfig(robots=6, drive=drive), 2)
    c = w.config
    rng = random.Random(4)
    cmds = {i: Command(drive, 9.0, 9.0 if drive == "omni" else 8.5, 0.3) for i in range(c.robots)}
    for step in range(1200):
        if step % 120 == 0:
            cmds = random_commands(rng, c.robots, drive)
            cmds = {i: Command(drive, 5 * m.a, 5 * m.b, m.c) for i, m in cmds.items()}  # far beyond max_speed
        w.step(cmds)
        if step % 20 == 0:
            for x, y, _ in w.poses().values():
                assert abs(x) <= c.half - c.robot_radius + 0.01
                assert abs(y) <= c.half - c.robot_radius + 0.01
    for x, y, _ in [w.target_pose(), *w.decoy_poses()]:
        assert abs(x) < c.half
        assert abs(y) < c.half


def test_diff_drive_moves_along_the_heading_at_the_commanded_speed_and_turns_at_r_minus_l_over_the_base():
    w = World(WorldConfig(robots=1, decoys=0), 1)
    clear_arena(w)
    heading = 0.7
    place(w, w.robots[0], -0.5, -0.5, heading)
    for _ in range(61):  # the first step moves at the previous velocity (zero)
        w.step({0: Command("diff", 0.3, 0.3)})
    x, y, th = w.poses()[0]
    dist = math.hypot(x + 0.5, y + 0.5)
    assert dist == pytest.approx(0.3, rel=0.01)
    assert math.atan2(y + 0.5, x + 0.5) == pytest.approx(heading, abs=1e-6)
    assert th == pytest.approx(heading, abs=1e-9)
    # turning in place: w = (r - l) / wheel_base
    place(w, w.robots[0], 0.0, 0.0, 0.0)
    for _ in range(31):
        w.step({0: Command("diff", -0.1, 0.1)})
    assert w.poses()[0][2] == pytest.approx(0.5 * 0.2 / w.config.wheel_base, abs=1e-6)
    assert math.hypot(*w.poses()[0][:2]) < 1e-9
    # wheel speeds are clamped to max_speed
    place(w, w.robots[0], -0.5, -0.5, 0.0)
    for _ in range(31):
        w.step({0: Command("diff", 5.0, 5.0)})
    assert w.poses()[0][0] + 0.5 == pytest.approx(0.5 * w.config.max_speed, rel=0.01)


def test_omni_strafes_in_the_robot_frame_and_yaw_rate_is_clamped():
    w = World(WorldConfig(robots=1, decoys=0, drive="omni"), 1)
    clear_arena(w)
    place(w, w.robots[0], 0.0, -0.5, math.pi / 2)  # facing north: robot-frame +y is west
    for _ in range(61):
        w.step({0: Command("omni", 0.0, 0.3, 0.0)})
    x, y, th = w.poses()[0]
    assert x == pytest.approx(-0.3, rel=0.01)
    assert y == pytest.approx(-0.5, abs=1e-6)
    assert th == pytest.approx(math.pi / 2, abs=1e-9)
    place(w, w.robots[0], 0.0, 0.0, 0.0)
    for _ in range(31):
        w.step({0: Command("omni", 0.0, 0.0, 50.0)})
    assert w.poses()[0][2] == pytest.approx(wrap_angle(0.5 * w.config.max_yaw_rate), abs=1e-6)


def test_a_command_of_the_other_drive_is_ignored_and_counted():
    w = World(WorldConfig(robots=2, decoys=0), 1)
    clear_arena(w)
    before = w.poses()
    for _ in range(30):
        w.step({0: Command("omni", 0.3, 0.0, 0.0), 1: Command("omni", 0.0, 0.3, 0.0)})
    assert w.ignored_commands == 60
    for i in (0, 1):
        assert math.hypot(w.poses()[i][0] - before[i][0], w.poses()[i][1] - before[i][1]) < 1e-9


def test_bad_commands_and_configs_are_usage_errors():
    w = World(WorldConfig(robots=2), 1)
    with pytest.raises(UsageError, match="robot 5"):
        w.step({5: Command("diff", 0.1, 0.1)})
    with pytest.raises(UsageError, match="field a"):
        w.step({0: Command("diff", math.nan, 0.1)})
    with pytest.raises(UsageError, match=r"WorldConfig\.robots"):
        World(WorldConfig(robots=0), 1)
    with pytest.raises(UsageError, match=r"WorldConfig\.drive"):
        World(WorldConfig(drive="legs"), 1)  # type: ignore[arg-type]
    with pytest.raises(UsageError, match=r"WorldConfig\.goal"):
        World(WorldConfig(goal=(1.0, 1.0, 3.0, 3.0)), 1)
    with pytest.raises(UsageError, match="no free spot"):
        World(WorldConfig(robots=200, half=1.0, goal=(0.5, 0.5, 0.9, 0.9)), 1)


@pytest.mark.parametrize("seed", [1, 3])
def test_three_robots_push_the_target_into_the_goal_and_it_is_teleported(seed):
    w = World(WorldConfig(robots=3), seed)
    c = w.config
    start = w.target_pose()
    for _ in range(60 * 60):  # a simulated minute at most
        w.step(push_controller(w))
        if w.episode:
            break
    assert w.episode == 1, f"target still at {w.target_pose()} after {w.steps} steps (from {start})"
    assert w.events == [(w.steps, "transported", 1)]
    tx, ty, _ = w.target_pose()
    x0, y0, x1, y1 = c.goal
    assert math.hypot(max(x0 - tx, 0, tx - x1), max(y0 - ty, 0, ty - y1)) >= GOAL_CLEARANCE
    assert tuple(w.target.velocity) == (0.0, 0.0)
    assert w.target.angular_velocity == 0.0
    for x, y, _ in w.poses().values():
        assert math.hypot(x - tx, y - ty) > c.robot_radius + c.target_half * math.sqrt(2)
    assert not w.target_in_goal()


def test_ir_geometry_is_occluded_by_a_box_between_the_robots_but_not_by_the_robots_themselves():
    w = World(WorldConfig(robots=3), 1)
    clear_arena(w)
    place(w, w.robots[0], -1.0, 0.0, 0.0)
    place(w, w.robots[1], 1.0, 0.0, math.pi)
    place(w, w.target, 0.0, 0.05, 0.3)
    a, b, occluded = w.ir_geometry(0, 1)
    assert occluded
    assert a[:2] == pytest.approx((-1.0, 0.0))
    assert b[:2] == pytest.approx((1.0, 0.0))
    assert w.ir_geometry(1, 0)[2]
    place(w, w.target, 0.0, 0.6)
    assert not w.ir_geometry(0, 1)[2]
    place(w, w.robots[2], 0.3, -0.02)  # a third robot in the way occludes too
    assert w.ir_geometry(0, 1)[2]
    with pytest.raises(UsageError, match="both robot 1"):
        w.ir_geometry(1, 1)
    with pytest.raises(UsageError, match="robot 7"):
        w.ir_geometry(0, 7)


def test_scene_lists_every_thing_and_the_camera_leaves_its_own_robot_out():
    w = World(WorldConfig(robots=3), 1)
    s = w.scene()
    kinds = [t.kind for t in s.things]
    assert kinds == ["robot"] * 3 + ["target"] + ["decoy"] * 3
    assert s.goal == w.config.goal
    assert s.half == w.config.half
    img = w.camera(0)
    assert img.shape == (120, 160, 3)
    assert img.dtype.name == "uint8"


# ------------------------------------------------------------------------------------------ protocol


def jpeg_bytes() -> bytes:
    w = World(WorldConfig(), 1)
    return encode_frame(w.camera(0))


def raw_frame(payload: object, key: bytes = KEY) -> bytes:
    """Sign any msgpack payload (a genuine key holder sending garbage)."""
    import hashlib
    import hmac

    data = msgpack.packb(payload, use_bin_type=True)
    return hmac.new(key, DOMAIN + data, hashlib.sha256).digest() + data


def state_of(w: World) -> dict[str, Any]:
    return state_body(w)


def test_protocol_round_trips_every_kind():
    w = World(WorldConfig(robots=3), 1)
    server = WorldSealer(KEY, SWARM, WORLD, first_seq=1000)
    robot = WorldSealer(KEY, SWARM, 2)
    opener = WorldOpener(KEY, SWARM, 3)
    jpeg = jpeg_bytes()
    m = opener.open(server.seal("state", state_of(w), 5), wkeys.STATE)
    assert m.kind == "state"
    assert m.sender == WORLD
    assert m.seq == 1000
    assert m.t_ns == 5
    assert m.body["robots"] == tuple(w.poses()[i] for i in range(3))
    assert m.body["target"] == w.target_pose()
    assert m.body["in_goal"] is False
    m = opener.open(server.seal("frame", {"robot": 1, "step": 3, "jpeg": jpeg}, 6), wkeys.frame(1))
    assert m.body["jpeg"] == jpeg
    assert m.key() == "world/frame/1"
    assert decode_frame(m.body["jpeg"]).shape == (120, 160, 3)
    m = opener.open(server.seal("topdown", {"step": 3, "jpeg": jpeg}, 7), wkeys.TOPDOWN)
    assert m.body["step"] == 3
    cmd = Command("omni", 0.1, -0.2, 1)
    m = opener.open(robot.seal("cmd", command_body(cmd), 8), wkeys.cmd(2))
    assert command_of(m) == Command("omni", 0.1, -0.2, 1.0)
    assert m.sender == 2
    assert opener.accepted == 4
    assert not opener.rejected


def test_frames_of_one_sender_on_different_streams_may_overtake_each_other_but_never_replay():
    server = WorldSealer(KEY, SWARM, WORLD)
    opener = WorldOpener(KEY, SWARM, 3)
    jpeg = jpeg_bytes()
    f0 = server.seal("frame", {"robot": 0, "step": 1, "jpeg": jpeg}, 1)
    st = server.seal("state", state_of(World(WorldConfig(), 1)), 1)
    f1 = server.seal("frame", {"robot": 1, "step": 1, "jpeg": jpeg}, 1)
    opener.open(f1)
    opener.open(st)  # an older seq, but another stream
    opener.open(f0)
    for frame in (f0, f1, st):
        with pytest.raises(WorldRejected) as e:
            opener.open(frame)
        assert e.value.reason == "replay"
    assert opener.rejected == {"replay": 3}


def rejection(opener: WorldOpener, frame: object, key: str | None = None) -> str:
    with pytest.raises(WorldRejected) as e:
        opener.open(frame, key)  # type: ignore[arg-type]
    return e.value.reason


def test_protocol_rejections_name_their_reason():
    T = 10**18
    opener = WorldOpener(KEY, SWARM, 3, now_ns=lambda: T)
    good_cmd = {"kind": "diff", "a": 0.1, "b": 0.2, "c": 0.0}
    jpeg = jpeg_bytes()
    cases: list[tuple[str, object, str | None]] = [
        ("oversize", b"\0" * 70000, None),
        ("short", b"\0" * 32, None),
        ("malformed", "not bytes", None),
        ("bad-mac", WorldSealer(generate_key(random.Random(1)), SWARM, 0).seal("cmd", good_cmd, T), None),
        ("malformed", raw_frame(b"\xc1"), None),
        ("malformed", raw_frame({"a": 1}), None),
        ("bad-version", raw_frame([2, SWARM, "cmd", 0, 1, T, good_cmd]), None),
        ("malformed", raw_frame([1, SWARM, "cmd", 0, 1, 1]), None),
        ("malformed", raw_frame([1, SWARM, "cmd", 0, 0, T, good_cmd]), None),
        ("malformed", raw_frame([1, SWARM, "cmd", 0, 1.0, T, good_cmd]), None),
        ("wrong-swarm", raw_frame([1, "other", "cmd", 0, 1, T, good_cmd]), None),
        ("unknown-kind", raw_frame([1, SWARM, "teleport", 0, 1, T, good_cmd]), None),
        ("bad-sender", raw_frame([1, SWARM, "cmd", 3, 1, T, good_cmd]), None),
        ("bad-sender", raw_frame([1, SWARM, "cmd", WORLD, 1, T, good_cmd]), None),
        ("bad-sender", raw_frame([1, SWARM, "topdown", 0, 1, T, {"step": 1, "jpeg": jpeg}]), None),
        ("bad-body", raw_frame([1, SWARM, "cmd", 0, 1, T, {**good_cmd, "a": 1}]), None),
        ("bad-body", raw_frame([1, SWARM, "cmd", 0, 1, T, {**good_cmd, "a": math.inf}]), None),
        ("bad-body", raw_frame([1, SWARM, "cmd", 0, 1, T, {**good_cmd, "a": 1e9}]), None),
        ("bad-body", raw_frame([1, SWARM, "cmd", 0, 1, T, {**good_cmd, "kind": "legs"}]), None),
        ("bad-body", raw_frame([1, SWARM, "cmd", 0, 1, T, {**good_cmd, "extra": 1}]), None),
        ("bad-body", raw_frame([1, SWARM, "cmd", 0, 1, T, {"kind": "diff", "a": 0.1}]), None),
        ("bad-body", raw_frame([1, SWARM, "frame", WORLD, 1, T, {"robot": 3, "step": 1, "jpeg": jpeg}]), None),
        ("bad-body", raw_frame([1, SWARM, "frame", WORLD, 1, T, {"robot": 0, "step": 1, "jpeg": b"GIF89a"}]), None),
        ("bad-body", raw_frame([1, SWARM, "topdown", WORLD, 1, T, {"step": -1, "jpeg": jpeg}]), None),
        ("wrong-key", raw_frame([1, SWARM, "cmd", 1, 1, T, good_cmd]), wkeys.cmd(0)),
        (
            "wrong-key",
            raw_frame([1, SWARM, "frame", WORLD, 1, T, {"robot": 0, "step": 1, "jpeg": jpeg}]),
            "world/frame/2",
        ),
        ("stale", raw_frame([1, SWARM, "cmd", 0, 1, T - 6 * 10**9, good_cmd]), None),
        ("future-timestamp", raw_frame([1, SWARM, "cmd", 0, 1, T + 6 * 10**9, good_cmd]), None),
    ]
    for reason, frame, key in cases:
        assert rejection(opener, frame, key) == reason, (reason, frame if len(repr(frame)) < 200 else "...")
    # state bodies: exactly k robots, poses of three finite floats, at most 32 decoys
    state = state_of(World(WorldConfig(robots=3), 1))
    for bad in (
        {**state, "robots": state["robots"][:2]},
        {**state, "robots": [*state["robots"][:2], [0.0, 0.0]]},
        {**state, "target": [0.0, 0.0, math.nan]},
        {**state, "decoys": [[0.0, 0.0, 0.0]] * 33},
        {**state, "in_goal": 1},
        {**state, "step": True},
        {**state, "time": -1.0},
    ):
        assert rejection(opener, raw_frame([1, SWARM, "state", WORLD, 5, T, bad])) in ("bad-body", "malformed")
    assert sum(opener.rejected.values()) == len(cases) + 7
    assert opener.accepted == 0
    assert set(opener.rejected) <= set(REASONS)
    # nothing rejected changed what is accepted later: seq 1 of robot 0 is still fresh
    assert opener.open(raw_frame([1, SWARM, "cmd", 0, 1, T, good_cmd])).seq == 1


def test_every_bad_pose_is_refused_and_named() -> None:
    # a pose is checked in one quick test; what fails is named only when it fails
    T = 10**18
    state = state_of(World(WorldConfig(robots=3), 1))
    cases = [
        ("robots", 1, 0, 1e5),
        ("robots", 2, 1, -math.inf),
        ("robots", 0, 2, math.nan),
        ("robots", 0, 2, 10.5),
        ("robots", 1, 1, 1),
        ("decoys", 0, 0, math.inf),
        ("decoys", 0, 1, 2),
    ]
    for field, i, j, value in cases:
        opener = WorldOpener(KEY, SWARM, 3, now_ns=lambda: T)
        poses = [list(p) for p in state[field]]
        poses[i][j] = value
        with pytest.raises(WorldRejected, match=rf"body\.{field}\[{i}\]\[{j}\]") as e:
            opener.open(raw_frame([1, SWARM, "state", WORLD, 5, T, {**state, field: poses}]))
        assert e.value.reason == "bad-body"
    good = WorldOpener(KEY, SWARM, 3, now_ns=lambda: T).open(raw_frame([1, SWARM, "state", WORLD, 5, T, state]))
    assert good.body["robots"] == tuple(tuple(p) for p in state["robots"])


def test_the_sealer_refuses_what_a_receiver_would_refuse():
    robot = WorldSealer(KEY, SWARM, 0, first_seq=1)
    server = WorldSealer(KEY, SWARM, WORLD)
    with pytest.raises(UsageError, match="may not send 'state'"):
        robot.seal("state", {}, 1)
    with pytest.raises(UsageError, match="may not send 'cmd'"):
        server.seal("cmd", {"kind": "diff", "a": 0.0, "b": 0.0, "c": 0.0}, 1)
    with pytest.raises(UsageError, match=r"body\.a"):
        robot.seal("cmd", {"kind": "diff", "a": math.nan, "b": 0.0, "c": 0.0}, 1)
    with pytest.raises(UsageError, match="kind"):
        robot.seal("move", {}, 1)
    with pytest.raises(UsageError, match=r"body\.jpeg"):
        server.seal("topdown", {"step": 1, "jpeg": b"\xff\xd8" + b"\0" * MAX_JPEG}, 1)
    with pytest.raises(UsageError, match="t_ns"):
        robot.seal("cmd", command_body(Command("diff")), -1)
    with pytest.raises(UsageError, match="sender"):
        WorldSealer(KEY, SWARM, -2)
    with pytest.raises(UsageError, match="swarm id"):
        WorldOpener(KEY, "no spaces", 3)
    assert robot.seq == 0  # nothing was sealed
    # by default the seq starts at the wall clock and t_ns is the clock's: a restarted sender is fresh
    opener = WorldOpener(KEY, SWARM, 1)
    first = WorldSealer(KEY, SWARM, 0, now_ns=lambda: 5_000).seal("cmd", command_body(Command("diff")))
    m = opener.open(first)
    assert (m.seq, m.t_ns) == (5_000, 5_000)
    restarted = WorldSealer(KEY, SWARM, 0, now_ns=lambda: 9_000)
    assert opener.open(restarted.seal("cmd", command_body(Command("diff")))).seq == 9_000
    with pytest.raises(WorldRejected, match="replay"):
        opener.open(first)


def test_fuzz_only_world_rejected_escapes_and_nothing_forged_is_accepted():
    rng = random.Random(20240601)
    opener = WorldOpener(KEY, SWARM, 3)
    server = WorldSealer(KEY, SWARM, WORLD)
    robots = [WorldSealer(KEY, SWARM, i) for i in range(3)]
    jpeg = jpeg_bytes()
    state = state_of(World(WorldConfig(robots=3), 1))
    genuine: list[bytes] = []
    for i in range(40):
        genuine.append(server.seal("state", state, i))
        genuine.append(server.seal("frame", {"robot": i % 3, "step": i, "jpeg": jpeg}, i))
        genuine.append(robots[i % 3].seal("cmd", command_body(Command("diff", 0.1 * (i % 4), 0.2)), i))
    genuine.append(server.seal("topdown", {"step": 1, "jpeg": jpeg}, 1))
    genuine_set = set(genuine)
    atoms: list[Callable[[], object]] = [
        lambda: rng.randint(-(2**63), 2**63 - 1),
        lambda: rng.random() * 10 ** rng.randint(-3, 12),
        lambda: rng.choice([math.nan, math.inf, -0.0, True, False, None]),
        lambda: rng.choice(["state", "frame", "topdown", "cmd", SWARM, "diff", "omni", "", "x" * 80]),
        lambda: rng.randbytes(rng.randint(0, 40)),
        lambda: rng.choice(["time", "step", "robots", "jpeg", "robot", "kind", "a", "b", "c"]),
    ]

    def value(depth: int = 0) -> object:
        r = rng.random()
        if depth < 3 and r < 0.2:
            return [value(depth + 1) for _ in range(rng.randint(0, 8))]
        if depth < 3 and r < 0.3:
            return {rng.choice(["time", "step", "robot", "jpeg", "a", "kind"]): value(depth + 1) for _ in range(3)}
        return rng.choice(atoms)()

    accepted_forged = 0
    for n in range(20_000):
        mode = n % 5
        base = rng.choice(genuine)
        key_hint: str | None = None
        if mode == 0:  # random bytes
            data: object = rng.randbytes(rng.randint(0, 200))
        elif mode == 1:  # a genuine frame with a few bytes flipped
            b = bytearray(base)
            for _ in range(rng.randint(1, 4)):
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            data = bytes(b)
        elif mode == 2:  # truncated or extended
            data = base[: rng.randrange(len(base))] if rng.random() < 0.5 else base + rng.randbytes(rng.randint(1, 9))
        elif mode == 3:  # signed with another key
            data = raw_frame([1, SWARM, rng.choice(["cmd", "state"]), rng.randint(-4, 3), n + 1, 1, value()], KEY[::-1])
        else:  # signed with the right key, structurally random (a buggy key holder): may be accepted if valid
            fields = [1, SWARM, rng.choice(["state", "frame", "topdown", "cmd"]), rng.randint(-5, 4), n + 1, 1]
            fields.append(value() if rng.random() < 0.5 else {k: value() for k in ("kind", "a", "b", "c")})
            if rng.random() < 0.2:
                fields[rng.randrange(len(fields))] = value()
            data = raw_frame(fields)
            key_hint = rng.choice([None, "world/cmd/0", "world/state"])
        try:
            opener.open(data, key_hint)  # type: ignore[arg-type]
        except WorldRejected as r:
            assert r.reason in REASONS
            continue
        if mode in (0, 1, 2, 3) and data not in genuine_set:  # (two flips of one bit give back a genuine frame)
            accepted_forged += 1
    assert accepted_forged == 0
    assert sum(opener.rejected.values()) + opener.accepted == 20_000
    assert opener.rejected["bad-mac"] > 10_000


# ------------------------------------------------------------------------------------------ server in-process


class Harness:
    def __init__(self, robots: int = 2) -> None:
        self.bus = MemoryBus()
        self.clock = VirtualClock()
        self.world = World(WorldConfig(robots=robots, decoys=0), 1)
        clear_arena(self.world)
        self.server_t = MemoryTransport(self.bus, SWARM)
        self.robot_t = MemoryTransport(self.bus, SWARM)
        self.server = WorldServer(
            self.world,
            self.server_t,
            self.clock,
            WorldSealer(KEY, SWARM, WORLD),
            WorldOpener(KEY, SWARM, robots),
        )
        self.seen: list[tuple[str, bytes]] = []
        self.robot_t.subscribe("world/**", lambda k, p: self.seen.append((k, p)))
        self.sealers = [WorldSealer(KEY, SWARM, i) for i in range(robots)]

    def command(self, robot: int, cmd: Command) -> None:
        self.robot_t.publish(wkeys.cmd(robot), self.sealers[robot].seal("cmd", command_body(cmd), 1))


def test_server_steps_in_real_time_drives_on_the_latest_command_and_stops_a_silent_robot():
    h = Harness()
    alive: list[tuple[str, bool]] = []
    h.robot_t.watch_presence(wkeys.ALIVE, lambda k, a: alive.append((k, a)))
    h.server.start()
    assert alive == [(wkeys.ALIVE, True)]
    x0 = h.world.poses()[0][1]
    for _ in range(10):  # commands at 10 Hz for 1 s
        h.command(0, Command("diff", 0.3, 0.3))
        h.clock.advance(0.1)
    assert h.world.steps == pytest.approx(60, abs=1)
    moved = h.world.poses()[0][1] - x0
    assert moved == pytest.approx(0.3 * 1.0, abs=0.02)
    # silence: the robot stops within COMMAND_TIMEOUT_S
    h.clock.advance(COMMAND_TIMEOUT_S + 0.05)
    y = h.world.poses()[0][1]
    h.clock.advance(0.5)
    assert h.world.poses()[0][1] == pytest.approx(y, abs=1e-9)
    assert h.server.stats["stale_stops"] == 1
    # a forged and a misaddressed command are counted, not applied
    h.robot_t.publish(wkeys.cmd(0), WorldSealer(KEY[::-1], SWARM, 0).seal("cmd", command_body(Command("diff")), 1))
    h.robot_t.publish(wkeys.cmd(1), h.sealers[0].seal("cmd", command_body(Command("diff", 0.3, 0.3)), 1))
    h.clock.advance(0.2)
    assert h.server.opener.rejected == {"bad-mac": 1, "wrong-key": 1}
    # what it published: state and frames at camera_hz, topdown at 5 Hz
    opener = WorldOpener(KEY, SWARM, 2)
    kinds: dict[str, int] = {}
    for key, payload in h.seen:
        if key.startswith("world/cmd/"):
            continue
        m = opener.open(payload, key)
        kinds[m.kind] = kinds.get(m.kind, 0) + 1
    sim = h.world.time
    assert kinds["state"] == pytest.approx(30 * sim, abs=2)
    assert kinds["frame"] == pytest.approx(2 * 30 * sim, abs=4)
    assert kinds["topdown"] == pytest.approx(5 * sim, abs=2)
    h.server.stop()
    summary = h.server.summary()
    assert summary["steps"] == h.world.steps
    assert summary["rejected"] == {"bad-mac": 1, "wrong-key": 1}
    assert summary["mean_tick_ms"] > 0
    assert summary["commands"] >= 10


class FrozenClock(VirtualClock):
    """A virtual clock that can also jump ahead without firing timers on the way (a stalled loop)."""

    def freeze_for(self, seconds: float) -> None:
        self._now += seconds


def test_server_catches_up_at_most_five_steps_per_tick_and_drops_the_rest():
    h = Harness()
    h.clock = FrozenClock()
    h.server.clock = h.clock
    h.server.start()
    h.clock.advance(0.05)
    steps = h.world.steps
    h.clock.freeze_for(1.0)
    h.clock.advance(0.0)  # the one late tick
    assert h.world.steps - steps == MAX_CATCHUP
    assert h.server.stats["dropped_steps"] == pytest.approx(60 - MAX_CATCHUP, abs=2)
    h.clock.advance(1.0)  # and then it runs in real time again
    assert h.world.steps - steps == pytest.approx(MAX_CATCHUP + 60, abs=2)


def test_record_video_writes_the_map_at_ten_frames_per_second(tmp_path):
    h = Harness()
    h.server.video = VideoSink(tmp_path / "map.mp4", TOPDOWN_PX)
    h.server.start()
    h.clock.advance(2.0)
    h.server.stop()
    cap = cv2.VideoCapture(str(tmp_path / "map.mp4"))
    frames = 0
    while frames < 1000:
        ok, img = cap.read()
        if not ok:
            break
        assert img.shape == (TOPDOWN_PX, TOPDOWN_PX, 3)
        frames += 1
    cap.release()
    assert frames == h.server.stats["video_frames"] == pytest.approx(VIDEO_FPS * 2.0, abs=1.5)
    with pytest.raises(UsageError, match="does not exist"):
        VideoSink(tmp_path / "no" / "map.mp4", TOPDOWN_PX)


def test_cli_mistakes_are_one_line_usage_errors(tmp_path, capsys):
    assert main(["--robots", "0", "--run-dir", str(tmp_path)]) == 2
    assert main(["--robots", "3", "--substrate", "mars", "--run-dir", str(tmp_path)]) == 2
    assert main(["--robots", "3", "--key-file", str(tmp_path / "nope"), "--run-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3
    assert all(line.startswith("world: error: ") for line in err)
    assert "--robots 0" in err[0]
    assert "mars" in err[1]
    assert "no such file" in err[2]


def test_snapshot_writes_a_png_and_refuses_an_unwritable_path(tmp_path):
    out = snapshot(tmp_path / "arena.png", robots=4, seed=2, substrate="physical")
    img = cv2.imread(str(out))
    assert img is not None
    assert img.shape == (SNAPSHOT_PX, SNAPSHOT_PX + PANEL_PX, 3)  # the map, and its legend beside it
    assert np.array_equal(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), figure(4, 2, "physical"))
    with pytest.raises(UsageError, match="does not exist"):
        snapshot(tmp_path / "missing" / "arena.png")
    with pytest.raises(UsageError, match=r"\.png"):
        snapshot(tmp_path / "arena.txt")
    with pytest.raises(UsageError, match="substrate"):
        snapshot(tmp_path / "a.png", substrate="mars")


def test_the_snapshot_has_a_legend_of_its_marks_a_true_scale_bar_and_robot_ids_clear_of_their_ticks():
    scene = World(WorldConfig.for_substrate("simulation", 5), 3).scene()
    img = figure(5, 3, "simulation")
    arena, panel = img[:, :SNAPSHOT_PX], img[:, SNAPSHOT_PX:]
    margin, px_per_m = topdown_scale(scene.half, SNAPSHOT_PX)
    robots = [t for t in scene.things if t.kind == "robot"]
    assert len(robots) == 5
    for r in robots:  # each id is written beside its disc, where neither the disc nor its tick reaches
        x0, y0, x1, y1 = id_box(r, scene.half, SNAPSHOT_PX)
        cx, cy = margin + (r.x + scene.half) * px_per_m, margin + (scene.half - r.y) * px_per_m
        assert math.hypot(min(max(cx, x0), x1) - cx, min(max(cy, y0), y1) - cy) > r.size * px_per_m
        assert (arena[y0 : y1 + 1, x0 : x1 + 1] == 255).all(axis=-1).any(), r.ident
    # the legend shows each kind of thing in the colour the map drew it
    for rgb in {t.rgb for t in scene.things} | {GOAL_RGB}:
        assert (panel == rgb).all(axis=-1).any(), rgb
        assert (arena == rgb).all(axis=-1).any(), rgb
    # the scale bar is a round length at the map's own scale: 1 m here, 142.5 px at 600 px for 4 m
    metres, px = scale_bar(px_per_m, PANEL_PX - 24)
    assert (metres, px) == (1.0, round(px_per_m))
    runs = [int((row == BAR_RGB).all(axis=-1).sum()) for row in panel]
    assert max(runs) == px
    with pytest.raises(ValueError, match="no scale bar fits"):
        scale_bar(1000.0, 20)


# ------------------------------------------------------------------------------------------ a real process


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_world_process_over_zenoh_moves_robot_0_and_streams_frames(tmp_path):
    from swarmrt.runtime.zenoh_transport import ZenohOptions, ZenohTransport, free_tcp_ports

    key = generate_key(random.Random(7))
    key_file = tmp_path / "swarm.key"
    write_key(key_file, key)
    (port,) = free_tcp_ports(1)
    swarm = f"world-e2e-{os.getpid()}"
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "world", "--robots", "3", "--seed", "1", "--swarm", swarm]
    cmd += ["--key-file", str(key_file), "--run-dir", str(run_dir), "--duration", "40"]
    cmd += ["--zenoh-mode", "peer", "--zenoh-listen", f"tcp/127.0.0.1:{port}"]
    log = open(tmp_path / "world.log", "wb")  # noqa: SIM115 -- closed in finally
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    bus = None
    try:
        bus = ZenohTransport(swarm, ZenohOptions(connect=(f"tcp/127.0.0.1:{port}",)))
        lock = threading.Lock()
        got: list[tuple[str, bytes]] = []
        alive = threading.Event()

        def on_sample(k: str, p: bytes) -> None:
            with lock:
                got.append((k, p))

        bus.subscribe(wkeys.STATE, on_sample)
        bus.subscribe(wkeys.frame(0), on_sample)
        bus.watch_presence(wkeys.ALIVE, lambda k, a: alive.set() if a else None)
        assert alive.wait(20), "the world server never came alive"
        opener = WorldOpener(key, swarm, 3)
        sealer = WorldSealer(key, swarm, 0)

        def states() -> list[Any]:
            with lock:
                items = list(got)
                got.clear()
            out = []
            for k, p in items:
                m = opener.open(p, k)
                out.append(m)
            return out

        deadline = time.monotonic() + 10
        first = None
        while first is None and time.monotonic() < deadline:
            first = next((m for m in states() if m.kind == "state"), None)
            time.sleep(0.05)
        assert first is not None, "no state received"
        start = first.body["robots"][0]
        frames = []
        last = first
        bus.publish(wkeys.cmd(0), WorldSealer(generate_key(), swarm, 0).seal("cmd", command_body(Command("diff")), 1))
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:
            bus.publish(wkeys.cmd(0), sealer.seal("cmd", command_body(Command("diff", 0.3, 0.3)), time.time_ns()))
            for m in states():
                if m.kind == "state":
                    last = m
                else:
                    frames.append(m)
            time.sleep(0.05)
        time.sleep(0.2)
        for m in states():
            last = m if m.kind == "state" else last
            if m.kind == "frame":
                frames.append(m)
        end = last.body["robots"][0]
        assert math.hypot(end[0] - start[0], end[1] - start[1]) > 0.2, (start, end)
        assert last.body["robots"][1] == pytest.approx(first.body["robots"][1], abs=1e-6)  # robot 1 had no command
        assert len(frames) >= 20
        img = decode_frame(frames[-1].body["jpeg"])
        assert img.shape == (120, 160, 3)
    finally:
        if bus is not None:
            bus.close()
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)
        log.close()
    assert proc.returncode == 0, (tmp_path / "world.log").read_text()
    summary = json.loads((run_dir / "world.json").read_text())
    assert summary["commands"] >= 10
    assert summary["rejected"] == {"bad-mac": 1}
    assert summary["steps"] > 60
    assert summary["frames"] > 0


def test_pause_world_hangs_physics_and_publications_then_resumes_without_catching_up():
    from swarmrt.core.hlc import Hlc
    from swarmrt.core.transport import keys
    from swarmrt.wire import BROADCAST, OPERATOR, Opener, Sealer

    h = Harness()
    h.server.fault_opener = Opener(KEY, SWARM, 2, now_ns=lambda: 10**18)
    h.server.start()
    op = Sealer(KEY, SWARM, OPERATOR, 1)
    h.clock.advance(1.0)
    steps, published = h.world.steps, len(h.seen)
    assert steps == pytest.approx(60, abs=1)

    def fault(action: str, args: dict) -> None:
        body = {"action": action, "args": args}
        h.robot_t.publish(keys.FAULT_WORLD, op.seal(BROADCAST, Kind.FAULT, -1, Hlc(10**18, 0), body))

    fault("pause", {"for_s": 2.0})
    h.clock.advance(1.9)
    assert h.world.steps == steps
    assert len(h.seen) == published  # hung: no step, no publication
    h.clock.advance(1.1)  # 1 s after the pause ended: one second of steps, not three (no catch-up)
    assert h.world.steps - steps == pytest.approx(60, abs=2)
    assert len(h.seen) > published
    # bad commands are counted and change nothing
    fault("pause", {"for_s": -1.0})
    fault("pause", {"for_s": 1.0, "extra": 1})
    fault("freeze", {"for_s": 1.0})
    h.robot_t.publish(keys.FAULT_WORLD, b"junk")
    before = h.world.steps
    h.clock.advance(0.5)
    assert h.world.steps > before
    assert h.server.stats["faults_rejected"] == 4
    h.server.stop()
    assert h.server.summary()["pauses"] == [{"at_s": 1.0, "for_s": 2.0}]
