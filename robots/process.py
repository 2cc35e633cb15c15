"""The robot process: one robot of the swarm, as its own OS process, over Zenoh.

    python -m robots --id N --spec SPEC --substrate simulation|physical|PROFILE.yaml \\
        --swarm ID --key-file KEY [--robots K] [--seed S] [--run-dir DIR] [--start-at NS] ...

It wires the adapters around :class:`swarmrt.node.RobotNode`: the Zenoh
transport, the monotonic wall clock, a durable file for the consensus core's
record (written atomically before the sends that rely on it), and an MCAP log
of every transition, written through to the operating system at each one, so a
killed process loses no transition it had published.  ``--fsync`` also syncs
both to the disk at every write, to survive a power loss; it costs about a
millisecond per write on this machine's disk, on the consensus round's path.
SIGINT and SIGTERM stop it cleanly: the loop ends, the Zenoh session closes
(the liveliness token goes with it) and the log gets its footer.  A restarted
robot (same ``--run-dir``) resumes from its durable record and re-synchronises
with its peers.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import msgpack

from swarmrt.clock import WallClock
from swarmrt.consensus import Variant
from swarmrt.environment import AbstractEnvironment, Environment, EnvModel, parse_env_overrides
from swarmrt.errors import SwarmError, UsageError
from swarmrt.messages import Opener, Sealer, load_key
from swarmrt.node import NodeConfig, RobotNode, Saved, saved_from_obj, saved_to_obj
from swarmrt.recording import TRANSITION_TOPIC, open_transition_log
from swarmrt.spec import load_spec
from swarmrt.substrate import Substrate, load_profile
from swarmrt.zenoh_transport import ZenohTransport, add_cli_flags, options_from_args

log = logging.getLogger("robots")


class FileStore:
    """The durable record in a file: msgpack, written to a temporary file, fsynced, renamed."""

    def __init__(self, path: Path, fsync: bool = False) -> None:
        self.path = path
        self.fsync = fsync

    def load(self) -> Saved | None:
        if not self.path.exists():
            return None
        try:
            return saved_from_obj(msgpack.unpackb(self.path.read_bytes(), raw=False))
        except (ValueError, msgpack.UnpackException, msgpack.ExtraData) as e:
            raise UsageError(
                f"{self.path}: the robot's durable record is unreadable ({e}); delete it to start afresh"
            ) from None

    def save(self, saved: Saved) -> None:
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "wb") as f:
            f.write(msgpack.packb(saved_to_obj(saved), use_bin_type=True))
            f.flush()
            if self.fsync:
                os.fsync(f.fileno())
        os.replace(tmp, self.path)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m robots", description="Run one robot of a swarm over Zenoh.")
    p.add_argument("--id", type=int, required=True, help="this robot's id, 0..K-1")
    p.add_argument("--spec", required=True, help="the robot FSM (YAML)")
    p.add_argument("--robots", type=int, help="swarm size K (default: the spec's robots)")
    p.add_argument("--substrate", default="physical", help="simulation, physical, or a profile file")
    p.add_argument("--sub", action="append", default=[], metavar="KEY=VALUE", help="override a substrate setting")
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE", help="override the environment")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--swarm", default="swarm", help="swarm id (the key prefix swarm/<id>/)")
    p.add_argument("--key-file", help="the swarm key (hex); default: $SWARMRT_KEY")
    p.add_argument("--run-dir", default=".", help="where the log, the durable record and the stats go")
    p.add_argument("--start-at", type=int, default=0, help="wall time (ns since epoch) at which the FSM starts")
    p.add_argument("--variant", default="correct", choices=[v.value for v in Variant])
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: run until signalled)")
    p.add_argument(
        "--fsync",
        action="store_true",
        help="fsync the log and the durable record at every write: survive power loss, not only a killed process",
    )
    p.add_argument("--world", action="store_true", help="live in the world server's arena (python -m world)")
    p.add_argument("--log-level", default="WARNING")
    add_cli_flags(p)
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format=f"robot {args.id} %(levelname)s %(message)s")
    try:
        return run(args)
    except SwarmError as e:
        print(f"robot {args.id}: error: {e}", file=sys.stderr)
        return 2


def run(args: argparse.Namespace) -> int:
    spec = load_spec(args.spec)
    k = args.robots or spec.robots
    if not (0 <= args.id < k):
        raise UsageError(f"--id {args.id}: must be between 0 and {k - 1} for a swarm of {k}")
    profile = load_profile(args.substrate, spec, args.sub)
    env_model = parse_env_overrides(EnvModel(speed=profile.speed), args.env)
    key = load_key(args.key_file, os.environ)
    run_dir = Path(args.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    store = FileStore(run_dir / f"robot-{args.id}.durable", fsync=args.fsync)
    saved = store.load()
    incarnation = 0 if saved is None else saved.restarts + 1
    log_path = run_dir / (f"robot-{args.id}.mcap" if incarnation == 0 else f"robot-{args.id}.{incarnation}.mcap")
    clock = WallClock()
    epoch = time.time_ns()
    recorder = open_transition_log(log_path, fsync=args.fsync)
    stats_path = run_dir / (f"robot-{args.id}.json" if incarnation == 0 else f"robot-{args.id}.{incarnation}.json")
    transport = ZenohTransport(args.swarm, options_from_args(args, os.environ))
    environment: Environment = AbstractEnvironment(args.seed, args.id, k, env_model)
    world_env = None
    if args.world:
        from robots.world_env import WorldEnvironment
        from world.scene import WorldConfig

        world_env = WorldEnvironment(
            spec=spec,
            me=args.id,
            robots=k,
            seed=args.seed,
            config=WorldConfig.for_substrate(profile.substrate, k),
            transport=transport,
            clock=clock,
            key=key,
            swarm=args.swarm,
            post=clock.post,
            env_model=env_model,
        )
        environment = world_env
    node = RobotNode(
        spec=spec,
        me=args.id,
        robots=k,
        clock=clock,
        transport=transport,
        sealer=Sealer(key, args.swarm, args.id, epoch),
        opener=Opener(key, args.swarm, k, now_ns=time.time_ns),
        substrate=Substrate(profile, args.seed, args.id),
        environment=environment,
        store=store,
        post=clock.post,
        sink=lambda rec: recorder.write(TRANSITION_TOPIC, rec, rec["wall_ns"]),
        variant=Variant(args.variant),
        config=NodeConfig(start_at_ns=args.start_at),
        seed=args.seed,
    )

    def on_signal(signum: int, _frame: Any) -> None:
        clock.stop()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    def write_stats() -> None:
        snap = node.snapshot()
        snap.update(incarnation=incarnation, recording=str(log_path), pid=os.getpid())
        tmp = stats_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(snap))
        os.replace(tmp, stats_path)

    def every_second() -> None:
        write_stats()
        clock.call_later(1.0, every_second)

    try:
        node.start()
        if world_env is not None:
            world_env.attach(node)
        clock.call_later(1.0, every_second)
        clock.run(until=clock.now() + args.duration if args.duration > 0 else None)
    finally:
        if world_env is not None:
            world_env.stop()
        node.stop(close=False)
        time.sleep(0.05)  # let the "stop" transition reach the supervisor before the liveliness token goes
        transport.close()
        recorder.close()
        write_stats()
    return 0
