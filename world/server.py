"""The world server: the arena's physics in real time, its cameras and its map, over Zenoh.

    python -m world --robots K --substrate simulation|physical --seed S --swarm ID --key-file KEY
                    --run-dir DIR [--duration S] [--record-video FILE] [--zenoh-... flags]

:class:`WorldServer` runs on a :class:`swarmrt.core.clock.WallClock` loop (one
thread).  Every tick it steps :class:`world.sim.World` with the fixed
``dt = 1 / physics_hz`` as many times as real time asks -- catching up when a
tick came late, but never more than :data:`MAX_CATCHUP` steps in one tick (a
longer backlog is dropped and counted, so the world slows down rather than
spirals) -- then publishes what fell due during those steps:

* ``world/state`` (RELIABLE) and every robot's ``world/frame/<n>`` (BEST_EFFORT)
  at ``camera_hz``; a camera image is drawn and JPEG-encoded once per frame, and
  only when one is due;
* ``world/topdown`` (BEST_EFFORT) at :data:`TOPDOWN_HZ`, and, with
  ``--record-video``, an MP4 frame of the same map at :data:`VIDEO_FPS`.

What is due is counted in simulated steps, so the cadence is exact in sim time.
Commands arrive on ``world/cmd/<n>``; the Zenoh handler only posts them to the
loop, where :class:`world.protocol.WorldOpener` checks them (a forged, replayed
or misaddressed one is counted by reason and dropped).  Each robot drives on
its latest command; a robot whose latest command is older than
:data:`COMMAND_TIMEOUT_S` is stopped.  The ``world/alive`` token is declared
after the subscription.  At exit ``world.json`` in the run directory holds the
episodes, their end times, the steps, the rejections and the mean time a tick
spent stepping and drawing.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2

from swarmrt.core.clock import Clock, WallClock
from swarmrt.core.consensus import Kind
from swarmrt.core.errors import SwarmError, UsageError
from swarmrt.core.transport import Transport, keys
from swarmrt.wire import Opener, Rejected, load_key
from world.protocol import (
    MAX_JPEG,
    WORLD,
    WorldOpener,
    WorldRejected,
    WorldSealer,
    command_of,
    wkeys,
)
from world.render import encode_frame, render_camera, render_topdown
from world.scene import Command, WorldConfig
from world.sim import World

__all__ = [
    "COMMAND_TIMEOUT_S",
    "MAX_CATCHUP",
    "TOPDOWN_HZ",
    "VIDEO_FPS",
    "VideoSink",
    "WorldServer",
    "main",
    "parser",
    "state_body",
]

log = logging.getLogger("world")

MAX_CATCHUP = 5  # steps per tick at most
COMMAND_TIMEOUT_S = 0.5
TOPDOWN_HZ = 5.0
TOPDOWN_PX = 400
VIDEO_FPS = 10.0
JPEG_QUALITY = 80
TRAIL = 50  # positions per robot drawn on the map (one per map frame)
MAX_ROBOTS = 64


def state_body(world: World) -> dict[str, Any]:
    """The body of a ``world/state`` message for ``world`` now."""
    poses = world.poses()
    return {
        "time": float(world.time),
        "step": world.steps,
        "episode": world.episode,
        "robots": [list(poses[i]) for i in range(world.config.robots)],
        "target": list(world.target_pose()),
        "decoys": [list(p) for p in world.decoy_poses()],
        "in_goal": world.target_in_goal(),
    }


class VideoSink:
    """An MP4 (mp4v) of RGB frames of one size, via :class:`cv2.VideoWriter`.

    The file at ``path`` (whose directory must exist) holds square frames ``size_px``
    pixels wide, at ``fps`` frames a second.  Raises :exc:`UsageError` when it cannot be written.
    """

    def __init__(self, path: str | os.PathLike[str], size_px: int, fps: float = VIDEO_FPS) -> None:
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise UsageError(
                f"--record-video {str(self.path)!r}: the directory {str(self.path.parent)!r} does not exist"
            )
        fourcc = cv2.VideoWriter.fourcc(*"mp4v")
        self._writer = cv2.VideoWriter(str(self.path), fourcc, fps, (size_px, size_px))
        if not self._writer.isOpened():
            raise UsageError(f"--record-video {str(self.path)!r}: cannot write an MP4 there")
        self.frames = 0

    def write(self, rgb: Any) -> None:
        """Append one frame, an RGB image of the sink's size."""
        self._writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def close(self) -> None:
        """Finish the file."""
        self._writer.release()


def _due(steps: int, rate_hz: float, physics_hz: float) -> int:
    """How many events at ``rate_hz`` have fallen due by step ``steps`` (event 0 at step 0)."""
    return int(steps * rate_hz / physics_hz + 1e-9)


class WorldServer:
    """One world on one transport; :meth:`start` it on a clock's loop, :meth:`stop` it, read :meth:`summary`.

    ``world`` is stepped on ``clock`` and published on ``transport``, each message sealed
    by ``sealer`` (whose sender must be the world); ``opener`` checks the robots'
    commands.  Optional: ``post`` runs a function on the clock's loop (the Zenoh
    handlers call it from their threads; default: at once), ``video`` records the
    top-down map, ``perf`` is the timer of the tick statistics, ``jpeg_quality`` the
    cameras' and map's JPEG quality, ``fault_opener`` opens operators' ``pause``
    commands on ``fault/world`` (None: not listened to), ``camera_wanted`` says whose
    camera to draw when frames fall due (None: every robot's), and ``topdown`` whether
    to publish ``world/topdown``.
    """

    def __init__(
        self,
        world: World,
        transport: Transport,
        clock: Clock,
        sealer: WorldSealer,
        opener: WorldOpener,
        *,
        post: Callable[[Callable[[], None]], None] | None = None,
        video: VideoSink | None = None,
        perf: Callable[[], float] = time.perf_counter,
        jpeg_quality: int = JPEG_QUALITY,
        fault_opener: Opener | None = None,
        camera_wanted: Callable[[int], bool] | None = None,
        topdown: bool = True,
    ) -> None:
        if sealer.sender != WORLD:
            raise UsageError(f"WorldServer: the sealer's sender is {sealer.sender}, expected WORLD ({WORLD})")
        self.world = world
        self.transport = transport
        self.clock = clock
        self.sealer = sealer
        self.opener = opener
        self.video = video
        self.fault_opener = fault_opener  # operators' FAULT envelopes (pause) on fault/world; None: not listened to
        # Which robots' cameras to draw when frames fall due (None: every robot's).  The simulator, which sees
        # every robot, passes "the robot is looking": a frame for a robot that would ignore it is not drawn.
        self.camera_wanted = camera_wanted
        self.topdown = topdown  # publish world/topdown (nobody subscribes to it in the simulator)
        self.paused_until: float | None = None
        self.pauses: list[dict[str, float]] = []
        self._post = post if post is not None else (lambda fn: fn())
        self._perf = perf
        self._quality = jpeg_quality
        self._best_effort: Callable[[str, bytes], None] = getattr(transport, "publish_best_effort", transport.publish)
        cfg = world.config
        self._hz = cfg.physics_hz
        self._latest: dict[int, tuple[Command, float]] = {}  # robot -> (command, received at)
        self._trails: dict[int, deque[tuple[float, float]]] = {i: deque(maxlen=TRAIL) for i in range(cfg.robots)}
        self._base = 0.0  # clock time of step self._base_steps
        self._base_steps = 0
        self._handle: Any = None
        self._running = False
        self.started_at: float | None = None
        self.started_wall_ns = 0
        self.stopped_at: float | None = None
        self.episode_wall: list[float] = []  # seconds since start at each episode's end
        self.stats = {
            "faults_rejected": 0,
            "ticks": 0,
            "dropped_steps": 0,
            "states": 0,
            "frames": 0,
            "frames_skipped": 0,
            "frames_unwanted": 0,
            "topdowns": 0,
            "video_frames": 0,
            "commands": 0,
            "stale_stops": 0,
        }
        self._tick_time = 0.0
        self._step_time = 0.0
        self._draw_time = 0.0

    # ------------------------------------------------------------------------------------ life cycle

    def start(self) -> None:
        """Subscribe to the commands (and faults), declare ``world/alive``, publish the first state, start ticking."""
        self.transport.subscribe(wkeys.ALL_CMD, self._on_sample)
        if self.fault_opener is not None:
            self.transport.subscribe(keys.FAULT_WORLD, lambda key, payload: self._post(lambda: self._on_fault(payload)))
        self.transport.declare_presence(wkeys.ALIVE)  # last: whoever sees it alive finds us subscribed
        now = self.clock.now()
        self.started_at = now
        self.started_wall_ns = self.clock.wall_ns()
        self._base, self._base_steps = now, self.world.steps
        self._running = True
        self._publish(self.world.steps, self.world.steps, first=True)
        self._handle = self.clock.call_later(1.0 / self._hz, self._tick)

    def stop(self) -> None:
        """Stop ticking and close the video (again: nothing)."""
        if not self._running:
            return
        self._running = False
        self.stopped_at = self.clock.now()
        if self._handle is not None:
            self._handle.cancel()
        if self.video is not None:
            self.video.close()

    # ------------------------------------------------------------------------------------ commands

    def _on_sample(self, key: str, payload: bytes) -> None:  # any thread
        self._post(lambda: self._on_command(key, payload))

    def _on_command(self, key: str, payload: bytes) -> None:
        if not self._running:
            return
        try:
            msg = self.opener.open(payload, key)
        except WorldRejected as r:
            log.debug("rejected a command on %s: %s", key, r)
            return
        if msg.kind != "cmd":  # a genuine world message on a command key is refused as wrong-key already
            return
        self._latest[msg.sender] = (command_of(msg), self.clock.now())
        self.stats["commands"] += 1

    def _on_fault(self, payload: bytes) -> None:
        """``pause`` (args ``for_s``): the physics and every publication stop for that long, as if the world hung."""
        if not self._running or self.fault_opener is None:
            return
        try:
            env = self.fault_opener.open(payload)
        except Rejected as r:
            self.stats["faults_rejected"] += 1
            log.warning("rejected a fault command (%s): %s", r.reason, r.detail)
            return
        for_s = env.body["args"].get("for_s") if env.kind is Kind.FAULT else None
        if (
            env.kind is not Kind.FAULT
            or env.body["action"] != "pause"
            or set(env.body["args"]) != {"for_s"}
            or (isinstance(for_s, bool) or not isinstance(for_s, int | float) or not 0 < for_s <= 3600)
        ):
            self.stats["faults_rejected"] += 1
            log.warning("rejected a fault command: expected pause with for_s in (0, 3600] s, got %r", env.body)
            return
        now = self.clock.now()
        self.paused_until = max(self.paused_until or now, now + float(for_s))
        start = now - self.started_at if self.started_at is not None else 0.0
        self.pauses.append({"at_s": round(start, 3), "for_s": float(for_s)})
        log.warning("world paused for %g s", for_s)

    def _commands(self, now: float) -> dict[int, Command]:
        out: dict[int, Command] = {}
        for robot in sorted(self._latest):
            cmd, at = self._latest[robot]
            if now - at <= COMMAND_TIMEOUT_S:
                out[robot] = cmd
            else:
                del self._latest[robot]
                self.stats["stale_stops"] += 1
        return out

    # ------------------------------------------------------------------------------------ the tick

    def _tick(self) -> None:
        if not self._running:
            return
        t0 = self._perf()
        now = self.clock.now()
        w = self.world
        if self.paused_until is not None:
            if now < self.paused_until:  # hung: no steps, nothing published; no catch-up afterwards either
                self._base, self._base_steps = now, w.steps
                self._handle = self.clock.call_later(min(1.0 / self._hz, self.paused_until - now), self._tick)
                return
            self.paused_until = None
            self._base, self._base_steps = now, w.steps
        behind = int((now - self._base) * self._hz + 1e-9) - (w.steps - self._base_steps)
        n = min(max(behind, 0), MAX_CATCHUP)
        if behind > MAX_CATCHUP:  # drop the backlog: the world runs slow rather than spiral
            self.stats["dropped_steps"] += behind - MAX_CATCHUP
            self._base, self._base_steps = now, w.steps + n
        before = w.steps
        episodes = w.episode
        if n:
            commands = self._commands(now)
            for _ in range(n):
                w.step(commands)
        t1 = self._perf()
        if w.episode > episodes and self.started_at is not None:
            self.episode_wall.extend([now - self.started_at] * (w.episode - episodes))
        self._publish(before, w.steps)
        t2 = self._perf()
        self.stats["ticks"] += 1
        self._step_time += t1 - t0
        self._draw_time += t2 - t1
        self._tick_time += t2 - t0
        nxt = self._base + (w.steps - self._base_steps + 1) / self._hz
        self._handle = self.clock.call_later(max(0.0, nxt - self.clock.now()), self._tick)

    def _publish(self, before: int, after: int, *, first: bool = False) -> None:
        """Publish what fell due between steps ``before`` (exclusive, unless ``first``) and ``after``."""
        cfg = self.world.config

        def due(rate: float) -> bool:
            return first or _due(after, rate, self._hz) > _due(before, rate, self._hz)

        cams, top = due(cfg.camera_hz), self.topdown and due(TOPDOWN_HZ)
        vid = self.video is not None and due(VIDEO_FPS)
        if not (cams or top or vid):
            return
        t_ns = self.clock.wall_ns()
        w = self.world
        scene = w.scene()
        if cams:
            self.transport.publish(wkeys.STATE, self.sealer.seal("state", state_body(w), t_ns))
            self.stats["states"] += 1
            poses = w.poses()
            for robot in range(cfg.robots):
                if self.camera_wanted is not None and not self.camera_wanted(robot):
                    self.stats["frames_unwanted"] += 1
                    continue
                img = render_camera(scene, poses[robot], cfg.camera, exclude_robot=robot)
                jpeg = encode_frame(img, self._quality)
                if len(jpeg) > MAX_JPEG:
                    jpeg = encode_frame(img, 40)
                    if len(jpeg) > MAX_JPEG:
                        self.stats["frames_skipped"] += 1
                        continue
                body = {"robot": robot, "step": w.steps, "jpeg": jpeg}
                self._best_effort(wkeys.frame(robot), self.sealer.seal("frame", body, t_ns))
                self.stats["frames"] += 1
        if top or vid:
            for robot, (x, y, _) in w.poses().items():
                self._trails[robot].append((x, y))
            img = render_topdown(scene, TOPDOWN_PX, paths={r: list(t) for r, t in self._trails.items()})
            if top:
                jpeg = encode_frame(img, self._quality)
                if len(jpeg) > MAX_JPEG:
                    jpeg = encode_frame(img, 40)
                if len(jpeg) <= MAX_JPEG:
                    self._best_effort(wkeys.TOPDOWN, self.sealer.seal("topdown", {"step": w.steps, "jpeg": jpeg}, t_ns))
                    self.stats["topdowns"] += 1
            if vid and self.video is not None:
                self.video.write(img)
                self.stats["video_frames"] += 1

    # ------------------------------------------------------------------------------------ report

    def summary(self) -> dict[str, Any]:
        """What ``world.json`` holds: the episodes, the steps, the rejections, the counters and the mean tick times."""
        w = self.world
        ticks = max(1, self.stats["ticks"])
        end = self.stopped_at if self.stopped_at is not None else self.clock.now()
        wall = 0.0 if self.started_at is None else end - self.started_at
        return {
            "robots": w.config.robots,
            "drive": w.config.drive,
            "seed": w.seed,
            "episodes": w.episode,
            "episode_end_steps": [step for step, _, _ in w.events],
            "episode_end_times": [step * w.dt for step, _, _ in w.events],
            "episode_end_wall_s": [round(t, 6) for t in self.episode_wall],
            "started_wall_ns": self.started_wall_ns,
            "pauses": list(self.pauses),
            "steps": w.steps,
            "sim_time_s": w.time,
            "wall_time_s": wall,
            "rejected": dict(sorted(self.opener.rejected.items())),
            "ignored_commands": w.ignored_commands,
            **self.stats,
            "mean_tick_ms": 1e3 * self._tick_time / ticks,
            "mean_step_ms": 1e3 * self._step_time / ticks,
            "mean_render_ms": 1e3 * self._draw_time / ticks,
            "video": None if self.video is None else str(self.video.path),
        }


# ---------------------------------------------------------------------------------------------- process


def parser() -> argparse.ArgumentParser:
    """The command line of ``python -m world``."""
    from swarmrt.core import argtypes
    from swarmrt.runtime.zenoh_transport import add_cli_flags

    p = argtypes.Parser(prog="python -m world", who="world", description="Run the arena's physics server over Zenoh.")
    p.add_argument("--robots", type=argtypes.robots, required=True, help=f"how many robots (K, at most {MAX_ROBOTS})")
    p.add_argument(
        "--substrate",
        default="simulation",
        choices=("simulation", "physical"),
        help="simulation (differential drive) or physical (omni)",
    )
    p.add_argument("--seed", type=argtypes.seed, default=1)
    p.add_argument("--swarm", type=argtypes.swarm_name, default="swarm", help="swarm id (the key prefix swarm/<id>/)")
    p.add_argument("--key-file", help="the swarm key (hex); default: $SWARMRT_KEY")
    p.add_argument("--run-dir", type=argtypes.output_dir, default=".", help="where world.json goes")
    p.add_argument(
        "--duration", type=argtypes.seconds(), default=0.0, help="stop after this many seconds (0: until signalled)"
    )
    p.add_argument("--record-video", metavar="FILE", help="write an MP4 of the top-down view")
    p.add_argument("--log-level", type=argtypes.log_level, default="WARNING")
    add_cli_flags(p)
    return p


def _write_json(path: Path, obj: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(obj, indent=1))
    os.replace(tmp, path)


def run(args: argparse.Namespace) -> int:
    """Serve the world ``args`` describes until its duration ends or a signal; write ``world.json``; 0."""
    from swarmrt.runtime.zenoh_transport import ZenohTransport, options_from_args

    if not 1 <= args.robots <= MAX_ROBOTS:
        raise UsageError(f"--robots {args.robots}: expected 1..{MAX_ROBOTS}")
    if args.substrate not in ("simulation", "physical"):
        raise UsageError(f"--substrate {args.substrate!r}: expected simulation or physical")
    if not args.duration >= 0:
        raise UsageError(f"--duration {args.duration:g}: must be >= 0 seconds")
    key = load_key(args.key_file, os.environ)
    opts = options_from_args(args, os.environ, tls_name="world")
    run_dir = Path(args.run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--run-dir {str(run_dir)!r}: cannot create it ({e.strerror})") from None
    world = World(WorldConfig.for_substrate(args.substrate, args.robots), args.seed)
    video = VideoSink(args.record_video, TOPDOWN_PX) if args.record_video else None
    clock = WallClock()
    try:
        transport = ZenohTransport(args.swarm, opts)
    except BaseException:
        if video is not None:
            video.close()
        raise
    server = WorldServer(
        world,
        transport,
        clock,
        WorldSealer(key, args.swarm, WORLD, now_ns=clock.wall_ns),
        WorldOpener(key, args.swarm, args.robots, now_ns=clock.wall_ns),
        fault_opener=Opener(key, args.swarm, args.robots, now_ns=clock.wall_ns),
        post=clock.post,
        video=video,
    )

    def on_signal(signum: int, _frame: Any) -> None:
        clock.stop()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        server.start()
        clock.run(until=clock.now() + args.duration if args.duration > 0 else None)
    finally:
        server.stop()
        transport.close()
        summary = server.summary()
        summary.update(substrate=args.substrate, swarm=args.swarm, pid=os.getpid())
        _write_json(run_dir / "world.json", summary)
    return 0


def main(argv: list[str]) -> int:
    """``python -m world``: 0 when done, 2 on an error (one line on stderr), 130 on an interrupt."""
    from swarmrt.core import argtypes

    try:
        args = parser().parse_args(argv)
    except SystemExit as exc:  # a usage error: the line is printed, main returns its code
        return argtypes.exit_code(exc)
    try:
        level = str(args.log_level).upper()
        if not isinstance(logging.getLevelName(level), int):
            raise UsageError(f"--log-level {args.log_level!r}: expected DEBUG, INFO, WARNING or ERROR")
        logging.basicConfig(level=level, format="world %(levelname)s %(message)s")
        return run(args)
    except SwarmError as e:
        print(f"world: error: {argtypes.one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
