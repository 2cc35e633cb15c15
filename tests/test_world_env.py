"""The robot's view of the world: events from perception, the beam's occlusion, paths from the master."""

from __future__ import annotations

from pathlib import Path

from robots.planning import path_to_wire
from robots.world_env import IR_BEAM_HEIGHT, WorldEnvironment
from swarmrt.core.clock import VirtualClock
from swarmrt.core.spec import load_spec
from swarmrt.core.transport import MemoryBus, MemoryTransport
from swarmrt.wire import generate_key
from world.render import encode_frame
from world.scene import WorldConfig

SPECS = Path(__file__).resolve().parent.parent / "robots" / "specs"
CORRECTED = load_spec(SPECS / "paper_corrected.yaml")


class Node:
    def __init__(self) -> None:
        self.triggered: list[str] = []

    def trigger(self, label: str) -> bool:
        self.triggered.append(label)
        return True


KEY = generate_key()


def env(me: int = 0) -> WorldEnvironment:
    clock = VirtualClock()
    return WorldEnvironment(
        spec=CORRECTED,
        me=me,
        robots=3,
        seed=1,
        config=WorldConfig(robots=3),
        transport=MemoryTransport(MemoryBus(), "t"),
        clock=clock,
        key=KEY,
        swarm="t",
        post=lambda fn: fn(),
    )


def world_state(robots, target=(0.0, 0.0, 0.0), decoys=(), episode=0):
    return {
        "robots": [list(r) for r in robots],
        "target": list(target),
        "decoys": [list(d) for d in decoys],
        "episode": episode,
        "time": 0.0,
        "step": 0,
        "in_goal": False,
    }


def test_detection_outcome_follows_the_camera():
    e = env()
    detection = [t for t in CORRECTED.transitions if t.src == "detection"]
    e.verdict = "target"
    assert e.choose(detection).label == "detect"
    e.verdict = "decoy"
    assert e.choose(detection).label == "reject"
    idle = [t for t in CORRECTED.transitions if t.src == "idle" and t.action.value == "event"]
    assert e.choose(idle) is None  # locate comes from the camera


def test_the_object_is_below_the_beam_but_a_tall_thing_blocks_it():
    e = env()
    e.world = world_state([(-1.0, 0.0, 0.0), (1.0, 0.0, 3.14), (0.0, 1.5, 0.0)])
    g = e.geometry(0, 1)
    assert g is not None
    assert not g.occluded  # the target between them is lower than the IR transceivers
    assert e.config.target_half > 0
    assert IR_BEAM_HEIGHT > 0.15
    from world.scene import Thing

    tall = Thing("decoy", 9, 0.0, 0.0, 0.0, "circle", 0.12, (0, 0, 255), height=0.5)
    scene = e.scene()
    assert scene is not None
    e.scene = lambda: scene.__class__(scene.half, (*scene.things, tall), scene.goal)  # type: ignore[method-assign]
    g = e.geometry(0, 1)
    assert g is not None
    assert g.occluded


def test_follower_takes_its_own_path_and_transported_fires_on_the_next_episode():
    e = env(me=2)
    node = Node()
    e.node = node
    e.world = world_state([(-1.0, -1.0, 0.0), (1.0, -1.0, 0.0), (0.0, -1.5, 0.0)], episode=4)
    paths = {0: [(-1.0, -1.0), (-0.5, -0.5)], 1: [(1.0, -1.0), (0.5, -0.5)], 2: [(0.0, -1.5), (0.0, -0.6)]}
    e.moved("path_following", 0, path_to_wire(paths))
    assert e.path == [(0.0, -1.5), (0.0, -0.6)]
    assert e.episode_at_follow == 4
    assert not e.pushing
    e.apply_state(dict(e.world))
    assert node.triggered == []  # the same episode: not yet
    e.apply_state(dict(e.world, episode=5))
    assert node.triggered == ["transported"]


def test_the_robot_looks_only_where_its_way_out_depends_on_the_camera_but_checks_every_frame():
    from world.protocol import WORLD, WorldSealer
    from world.render import render_camera
    from world.scene import TARGET_RGB, Scene, Thing

    e = env(me=0)
    node = Node()
    e.node = node
    assert e.looking_states == {"idle", "detection"}  # locate; detect / reject
    target = Thing("target", 0, 0.8, 0.0, 0.3, "box", 0.15, TARGET_RGB)  # 0.8 m ahead of robot 0
    cfg = WorldConfig(robots=3)
    scene = Scene(cfg.half, (target,), (1.2, 1.2, 1.8, 1.8))
    jpeg = encode_frame(render_camera(scene, (0.0, 0.0, 0.0), cfg.camera))
    sealer = WorldSealer(KEY, "t", WORLD, now_ns=e.clock.wall_ns)
    e._on_frame(sealer.seal("frame", {"robot": 0, "step": 1, "jpeg": jpeg}))
    assert node.triggered == ["locate"]
    assert e.frames == 1
    assert e.verdict == "target"
    node.triggered.clear()
    frames, verdict = e.frames, e.verdict
    e.moved("path_following", 1, None)
    assert not e.looking()
    e._on_frame(sealer.seal("frame", {"robot": 0, "step": 2, "jpeg": jpeg}))
    assert (e.frames, e.verdict, e.frames_ignored, node.triggered) == (frames, verdict, 1, [])
    forged = bytearray(sealer.seal("frame", {"robot": 0, "step": 2, "jpeg": jpeg}))
    forged[-1] ^= 1
    e._on_frame(bytes(forged))  # not looking, yet a forgery is still caught and counted
    assert e.opener.rejected["bad-mac"] == 1
    assert e.frames_ignored == 1
    # back to idle from path following (the object is home): no decoy memory; from rejecting a decoy: some
    e.moved("idle", 1, None)
    assert e.ignore_decoys_until == 0.0
    assert e.looking()
    e.moved("detection", 1, None)
    e.verdict = "decoy"
    e.moved("idle", 1, None)
    assert e.ignore_decoys_until > 0.0
