"""The world's cost: physics steps, camera renders and delivered frames per second, for k = 3, 8, 16.

Run by hand: ``python tools/bench_world.py [--robots 3,8,16] [--seconds 10] [--json] [--time-limit 240]``.

* **in-process**: :class:`world.sim.World` steps (every robot driving, seeded),
  camera renders, JPEG encodes, sealing, the top-down map, each per CPU second
  of this process; from them the CPU fraction one core needs for ``physics_hz`` physics plus ``camera_hz`` cameras
  for k robots (plus the 5 Hz map and the state message);
* **a real server**: ``python -m world --robots k`` as its own OS process on
  loopback, driven by this process (a command per robot at 10 Hz) which counts
  the frames it receives per robot; the server's CPU use is read from
  ``/proc/<pid>/stat`` (utime + stime) over ``--seconds`` after a warm-up.

The target: 8 robots with 30 Hz cameras and 60 Hz physics using under half of
one core for the world server.  Every child is stopped by pid (SIGINT, then
SIGTERM, then SIGKILL) when its measurement ends, and the whole run is bounded
by ``--time-limit``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # runnable as a script; the imports below need it (E402)

from swarmrt.core.clock import VirtualClock  # noqa: E402
from swarmrt.core.errors import UsageError  # noqa: E402
from swarmrt.core.transport import MemoryBus, MemoryTransport  # noqa: E402
from swarmrt.runtime.launch import stop_process  # noqa: E402
from swarmrt.runtime.zenoh_transport import ZenohOptions, ZenohTransport, free_tcp_ports  # noqa: E402
from swarmrt.wire import generate_key, write_key  # noqa: E402
from world.protocol import WORLD, WorldOpener, WorldSealer, command_body, wkeys  # noqa: E402
from world.render import encode_frame, render_camera, render_topdown  # noqa: E402
from world.scene import Command, WorldConfig  # noqa: E402
from world.server import TOPDOWN_HZ, TOPDOWN_PX, WorldServer  # noqa: E402
from world.sim import World  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")
TARGET_K = 8
TARGET_CPU = 0.5


def _commands(rng: random.Random, k: int) -> dict[int, Command]:
    return {i: Command("diff", rng.uniform(-0.1, 0.4), rng.uniform(-0.1, 0.4)) for i in range(k)}


def _rate(fn: Any, budget: float, cap: int = 200_000) -> float:
    """Calls of ``fn(n)`` per CPU second (process time, so other load on the machine matters less)."""
    n, t0, c0 = 0, time.perf_counter(), time.process_time()
    while True:
        fn(n)
        n += 1
        if time.perf_counter() - t0 >= budget or n >= cap:
            return n / max(time.process_time() - c0, 1e-9)


def hot_path(k: int, sim_seconds: float) -> float:
    """CPU seconds per simulated second of the server's own loop (:class:`WorldServer` on a virtual clock and
    an in-memory bus, every robot commanded at 10 Hz): the core fraction it needs, Zenoh left out."""
    world = World(WorldConfig(robots=k), 1)
    bus = MemoryBus()
    clock = VirtualClock()
    key = bytes(32)
    server = WorldServer(
        world, MemoryTransport(bus, "bench"), clock, WorldSealer(key, "bench", WORLD), WorldOpener(key, "bench", k)
    )
    robots = MemoryTransport(bus, "bench")
    sealers = [WorldSealer(key, "bench", i) for i in range(k)]
    rng = random.Random(k)

    def drive() -> None:
        for i, c in _commands(rng, k).items():
            robots.publish(wkeys.cmd(i), sealers[i].seal("cmd", command_body(c), clock.wall_ns()))
        clock.call_later(0.1, drive)

    drive()
    server.start()
    clock.advance(1.0)  # warm-up
    c0 = time.process_time()
    clock.advance(sim_seconds)
    used = time.process_time() - c0
    server.stop()
    return used / sim_seconds


def in_process(k: int, seconds: float) -> dict[str, Any]:
    """Rates of the world's hot-path pieces in this process (about ``seconds`` each) and the hot path's CPU need."""
    cfg = WorldConfig(robots=k)
    world = World(cfg, 1)
    rng = random.Random(k)
    views: list[tuple[Any, Any]] = []  # (scene, poses) along a drive, so renders see varied views
    for n in range(600):
        if n % 60 == 0:
            cmds = _commands(rng, k)
        world.step(cmds)
        if n % 30 == 0:
            views.append((world.scene(), world.poses()))
    sealer = WorldSealer(bytes(32), "bench", WORLD)
    steps = _rate(lambda n: world.step(cmds), seconds)

    def render(n: int) -> Any:
        scene, poses = views[(n // k) % len(views)]
        return render_camera(scene, poses[n % k], cfg.camera, exclude_robot=n % k)

    renders = _rate(render, seconds)
    imgs = [render(n) for n in range(min(8 * k, 64))]
    encodes = _rate(lambda n: encode_frame(imgs[n % len(imgs)]), seconds / 2)
    jpeg = encode_frame(imgs[0])
    seals = _rate(lambda n: sealer.seal("frame", {"robot": 0, "step": n, "jpeg": jpeg}, n), seconds / 4)
    top = render_topdown(views[0][0], TOPDOWN_PX)
    topdowns = _rate(lambda n: encode_frame(render_topdown(views[n % len(views)][0], TOPDOWN_PX)), seconds / 2)
    per_frame = 1 / renders + 1 / encodes + 1 / seals
    estimate = cfg.physics_hz / steps + cfg.camera_hz * k * per_frame + TOPDOWN_HZ / topdowns
    return {
        "robots": k,
        "steps_per_s": steps,
        "renders_per_s": renders,
        "encodes_per_s": encodes,
        "seals_per_s": seals,
        "topdowns_per_s": topdowns,
        "jpeg_bytes_mean": sum(len(encode_frame(i)) for i in imgs) / len(imgs),
        "topdown_shape": list(top.shape),
        "cpu_fraction_estimate": estimate,  # from the rates above
        "cpu_fraction_hot_path": hot_path(k, max(2.0, 2 * seconds)),  # the server's loop, measured
    }


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime (fields 14, 15 of stat(5))


def through_server(k: int, seconds: float, deadline: float) -> dict[str, Any]:
    """A real ``python -m world`` process: its CPU fraction and the frames/s received per robot."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-world-"))
    key = generate_key(random.Random(k))
    write_key(tmp / "swarm.key", key)
    (port,) = free_tcp_ports(1)
    swarm = f"bench-world-{os.getpid()}-{k}"
    duration = seconds + 30
    cmd = [sys.executable, "-m", "world", "--robots", str(k), "--seed", "1", "--swarm", swarm]
    cmd += ["--key-file", str(tmp / "swarm.key"), "--run-dir", str(tmp), "--duration", str(duration)]
    cmd += ["--zenoh-mode", "peer", "--zenoh-listen", f"tcp/127.0.0.1:{port}"]
    log = open(tmp / "world.log", "wb")  # noqa: SIM115 -- closed in finally
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    bus: ZenohTransport | None = None
    lock = threading.Lock()
    counts: Counter[str] = Counter()
    last: dict[str, bytes] = {}
    alive = threading.Event()

    def on_sample(key_: str, payload: bytes) -> None:
        with lock:
            counts[key_] += 1
            last[key_] = payload

    try:
        bus = ZenohTransport(swarm, ZenohOptions(connect=(f"tcp/127.0.0.1:{port}",)))
        bus.subscribe(wkeys.ALL_FRAMES, on_sample)
        bus.subscribe(wkeys.STATE, on_sample)
        bus.watch_presence(wkeys.ALIVE, lambda _k, a: alive.set() if a else None)
        if not alive.wait(max(0.1, min(30.0, deadline - time.monotonic()))):
            raise TimeoutError(f"k={k}: the world server did not come alive")
        sealers = [WorldSealer(key, swarm, i) for i in range(k)]
        rng = random.Random(k)

        def drive(until: float) -> None:
            while time.monotonic() < min(until, deadline):
                for i, c in _commands(rng, k).items():
                    bus.publish(wkeys.cmd(i), sealers[i].seal("cmd", command_body(c)))
                time.sleep(0.1)

        drive(time.monotonic() + 1.5)  # warm-up
        with lock:
            counts.clear()
        cpu0, t0 = _cpu_seconds(proc.pid), time.monotonic()
        drive(t0 + seconds)
        cpu1, t1 = _cpu_seconds(proc.pid), time.monotonic()
        with lock:
            got = dict(counts)
            sample = dict(last)
        if proc.poll() is not None:
            raise RuntimeError(f"k={k}: the world server exited early ({proc.returncode})")
    finally:
        if bus is not None:
            bus.close()
        stop_process(proc)
        log.close()
        summary_path = tmp / "world.json"
        report: dict[str, Any] = json.loads(summary_path.read_text()) if summary_path.exists() else {}
        shutil.rmtree(tmp, ignore_errors=True)
    wall = t1 - t0
    opener = WorldOpener(key, swarm, k)
    verified = 0
    for key_, payload in sample.items():
        opener.open(payload, key_)
        verified += 1
    per_robot = [got.get(wkeys.frame(i), 0) / wall for i in range(k)]
    return {
        "robots": k,
        "seconds": wall,
        "server_cpu_fraction": (cpu1 - cpu0) / wall,
        "frames_per_s_per_robot_mean": sum(per_robot) / k,
        "frames_per_s_per_robot_min": min(per_robot),
        "states_per_s": got.get(wkeys.STATE, 0) / wall,
        "verified_samples": verified,
        "server_mean_tick_ms": report.get("mean_tick_ms"),
        "server_dropped_steps": report.get("dropped_steps"),
        "server_rejected": report.get("rejected"),
    }


def _table(rows_in: list[dict[str, Any]], rows_srv: list[dict[str, Any]]) -> str:
    lines = [
        "in-process (per CPU second of one core)",
        f"{'k':>3} {'steps/s':>9} {'renders/s':>10} {'encodes/s':>10} {'topdown/s':>10} "
        f"{'CPU for 60 Hz + 30 Hz: estimate, server loop':>45}",
    ]
    for r in rows_in:
        lines.append(
            f"{r['robots']:>3} {r['steps_per_s']:>9.0f} {r['renders_per_s']:>10.0f} {r['encodes_per_s']:>10.0f} "
            f"{r['topdowns_per_s']:>10.0f} {100 * r['cpu_fraction_estimate']:>34.1f}%, "
            f"{100 * r['cpu_fraction_hot_path']:>7.1f}%"
        )
    if rows_srv:
        lines += [
            "",
            "through a world server process (loopback Zenoh)",
            f"{'k':>3} {'server CPU':>11} {'frames/s/robot (mean, min)':>27} {'states/s':>9} "
            f"{'tick ms':>8} {'dropped':>8}",
        ]
        for r in rows_srv:
            tick = r["server_mean_tick_ms"]
            lines.append(
                f"{r['robots']:>3} {100 * r['server_cpu_fraction']:>10.1f}% "
                f"{r['frames_per_s_per_robot_mean']:>17.1f}, {r['frames_per_s_per_robot_min']:>7.1f} "
                f"{r['states_per_s']:>9.1f} {tick if tick is None else round(tick, 2)!s:>8} "
                f"{r['server_dropped_steps']!s:>8}"
            )
        target = next((r for r in rows_srv if r["robots"] == TARGET_K), None)
        if target is not None:
            ok = target["server_cpu_fraction"] < TARGET_CPU and target["frames_per_s_per_robot_min"] >= 27
            lines.append(
                f"target (k={TARGET_K}: 30 Hz cameras, 60 Hz physics, < {100 * TARGET_CPU:.0f}% of one core): "
                + ("met" if ok else "NOT met")
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robots", default="3,8,16", help="comma-separated swarm sizes")
    p.add_argument("--seconds", type=float, default=10.0, help="measurement window per server run")
    p.add_argument("--inproc-seconds", type=float, default=1.0, help="time per in-process rate")
    p.add_argument("--no-server", action="store_true", help="in-process figures only")
    p.add_argument("--time-limit", type=float, default=240.0, help="bound on the whole run (s)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    try:
        ks = [int(x) for x in args.robots.split(",") if x.strip()]
    except ValueError:
        print(f"bench_world: --robots {args.robots!r}: expected comma-separated whole numbers", file=sys.stderr)
        return 2
    if not ks or any(not 1 <= k <= 64 for k in ks) or not 0 < args.seconds <= 120 or args.inproc_seconds <= 0:
        print("bench_world: expected --robots in 1..64, 0 < --seconds <= 120, --inproc-seconds > 0", file=sys.stderr)
        return 2
    deadline = time.monotonic() + args.time_limit
    rows_in = [in_process(k, args.inproc_seconds) for k in ks]
    rows_srv: list[dict[str, Any]] = []
    if not args.no_server:
        try:
            for k in ks:
                if time.monotonic() + args.seconds + 5 > deadline:
                    print(f"bench_world: time limit reached before k={k}", file=sys.stderr)
                    break
                rows_srv.append(through_server(k, args.seconds, deadline))
        except (TimeoutError, RuntimeError, UsageError) as e:
            print(f"bench_world: {e}", file=sys.stderr)
    if args.json:
        print(json.dumps({"cpus": os.cpu_count(), "in_process": rows_in, "server": rows_srv}, indent=1))
    else:
        print(_table(rows_in, rows_srv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
