"""The robot process: one robot of the swarm, as its own OS process, over Zenoh.

    python -m robots --id N --spec SPEC --substrate simulation|physical|PROFILE.yaml \\
        --swarm ID --key-file KEY [--robots K] [--seed S] [--run-dir DIR] [--start-at NS] ...

It wires the adapters around :class:`swarmrt.node.RobotNode`: the Zenoh
transport, the monotonic wall clock, a durable file for the consensus core's
record (an append-only log of CRC-checked records, :class:`FileStore`, written
before the sends that rely on it), and an MCAP log of every transition, written
through to the operating system at each one, so a killed process loses no
transition it had published.

Durability comes in two levels.  By default a write has returned once it is in
the kernel: it survives the robot process being killed (SIGKILL included),
which is the failure the protocol and the tests assume.  ``--fsync`` also syncs
both files to the disk at every write, to survive a power loss or a kernel
crash; an fsync costs 0.1 to 8 ms on this machine's disk, depending on the
moment (``python tools/bench_runtime.py --only consensus`` prints it), four
times on a consensus round's path.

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
import struct
import sys
import time
import zlib
from pathlib import Path
from typing import Any

import msgpack

from swarmrt import argtypes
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


DURABLE_MAGIC = b"swarmrt-durable/2\n"  # the first bytes of a durable log (the format before it: one msgpack map)
_RECORD = struct.Struct("<II")  # a record's head: payload length, CRC-32 of the payload


class FileStore:
    """The durable record in a file: an append-only log of msgpack records, each behind its length and CRC-32.

    :meth:`save` appends one record with one ``write(2)`` on a file kept open.  Once it has returned,
    the record is in the kernel's page cache and survives the process being killed (SIGKILL); with
    ``fsync=True`` it is also ``fdatasync``-ed, to survive a power loss.  A record costs about 10 µs
    (40 µs in a running swarm, caches cold); the rewrite-and-rename of the whole file it replaces cost
    0.1-0.3 ms, and 4 ms at the 99th percentile (ext4 starts writing a file back when it is renamed
    over another), four times on a consensus round's path.

    A writer killed in the middle of a ``write`` can leave a torn last record.  :meth:`load` returns
    the last record that is complete and whose CRC matches, and the first :meth:`save` of a process
    rewrites the file (to a temporary file, fsynced with ``fsync=True``, then renamed) with that record
    alone, so a torn tail is never followed by good records; the log is rewritten so too whenever it
    passes :data:`COMPACT_BYTES`.  A file of the format before the log (one msgpack map) is read too.
    """

    COMPACT_BYTES = 1 << 18

    def __init__(self, path: Path, fsync: bool = False) -> None:
        self.path = path
        self.fsync = fsync
        self._fd: int | None = None  # the log, open for appending, after the first save
        self._size = 0  # its length in bytes

    def load(self) -> Saved | None:
        if not self.path.exists():
            return None
        data = self.path.read_bytes()
        try:
            if not data.startswith(DURABLE_MAGIC):
                return saved_from_obj(msgpack.unpackb(data, raw=False))
            payload = _last_record(data)
            # no complete record: the first save was cut short, so nothing was ever acknowledged from it
            return None if payload is None else saved_from_obj(msgpack.unpackb(payload, raw=False))
        except (ValueError, msgpack.UnpackException, msgpack.ExtraData) as e:
            raise UsageError(
                f"{self.path}: the robot's durable record is unreadable ({e}); delete it to start afresh"
            ) from None

    def save(self, saved: Saved) -> None:
        payload = msgpack.packb(saved_to_obj(saved), use_bin_type=True)
        record = _RECORD.pack(len(payload), zlib.crc32(payload)) + payload
        fd = self._fd
        if fd is None or self._size + len(record) > self.COMPACT_BYTES:
            self._rewrite(record)
            return
        try:
            _write_all(fd, record)
            if self.fsync:
                os.fdatasync(fd)
        except BaseException:
            self.close()  # the next save rewrites the log: no record may follow a torn one
            raise
        self._size += len(record)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def _rewrite(self, record: bytes) -> None:
        self.close()
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "wb") as f:
            f.write(DURABLE_MAGIC + record)
            f.flush()
            if self.fsync:
                os.fsync(f.fileno())
        os.replace(tmp, self.path)
        if self.fsync:
            _fsync_dir(self.path.parent)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        self._size = len(DURABLE_MAGIC) + len(record)


def _last_record(data: bytes) -> bytes | None:
    """The payload of the last complete record with a matching CRC in a durable log (None: none)."""
    last = None
    at = len(DURABLE_MAGIC)
    while at + _RECORD.size <= len(data):
        n, crc = _RECORD.unpack_from(data, at)
        end = at + _RECORD.size + n
        if end > len(data):
            break  # torn: the writer was killed during this record
        payload = data[at + _RECORD.size : end]
        if zlib.crc32(payload) != crc:
            break
        last = payload
        at = end
    return last


def _write_all(fd: int, data: bytes) -> None:
    n = os.write(fd, data)
    if n < len(data):  # a regular file takes it all at once but in a corner (a signal, a full disk)
        view = memoryview(data)[n:]
        while view:
            view = view[os.write(fd, view) :]


def _fsync_dir(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def parser() -> argparse.ArgumentParser:
    p = argtypes.Parser(prog="python -m robots", description="Run one robot of a swarm over Zenoh.")
    p.add_argument("--id", type=argtypes.robot_id, required=True, help="this robot's id, 0..K-1")
    p.add_argument("--spec", required=True, help="the robot FSM (YAML)")
    p.add_argument("--robots", type=argtypes.robots, help="swarm size K (default: the spec's robots)")
    p.add_argument("--substrate", default="physical", help="simulation, physical, or a profile file")
    p.add_argument("--sub", action="append", default=[], metavar="KEY=VALUE", help="override a substrate setting")
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE", help="override the environment")
    p.add_argument("--seed", type=argtypes.seed, default=1)
    p.add_argument("--swarm", type=argtypes.swarm_name, default="swarm", help="swarm id (the key prefix swarm/<id>/)")
    p.add_argument("--key-file", help="the swarm key (hex); default: $SWARMRT_KEY")
    p.add_argument(
        "--run-dir",
        type=argtypes.output_dir,
        default=".",
        help="where the log, the durable record and the stats go",
    )
    p.add_argument(
        "--start-at",
        type=argtypes.count(argtypes.MAX_SEED),
        default=0,
        help="wall time (ns since epoch) at which the FSM starts",
    )
    p.add_argument("--variant", default="correct", choices=[v.value for v in Variant])
    p.add_argument(
        "--pulse-ms",
        type=argtypes.milliseconds(),
        default=20.0,
        help="while no transition is published, send a CLOCK pulse (the supervisor's watermark) this often (0: none)",
    )
    p.add_argument(
        "--await-supervisor",
        type=argtypes.seconds(),
        default=0.0,
        metavar="S",
        help="publish the boot and start the FSM only once the supervisor is seen, waiting at most S seconds",
    )
    p.add_argument(
        "--duration",
        type=argtypes.seconds(),
        default=0.0,
        help="stop after this many seconds (0: run until signalled)",
    )
    p.add_argument(
        "--fsync",
        action="store_true",
        help="fsync the log and the durable record at every write: survive power loss, not only a killed process",
    )
    p.add_argument("--world", action="store_true", help="live in the world server's arena (python -m world)")
    p.add_argument("--log-level", type=argtypes.log_level, default="WARNING")
    add_cli_flags(p)
    return p


def main(argv: list[str]) -> int:
    try:
        args = parser().parse_args(argv)
    except SystemExit as exc:  # a usage error: the line is printed, main returns its code
        return argtypes.exit_code(exc)
    logging.basicConfig(level=args.log_level.upper(), format=f"robot {args.id} %(levelname)s %(message)s")
    try:
        return run(args)
    except SwarmError as e:
        print(f"robot {args.id}: error: {argtypes.one_line(e)}", file=sys.stderr)
        return 2


def run(args: argparse.Namespace) -> int:
    spec = load_spec(args.spec)
    k = args.robots or spec.robots
    if not (0 <= args.id < k):
        raise UsageError(f"--id {args.id}: must be between 0 and {k - 1} for a swarm of {k}")
    for flag, value in (("--pulse-ms", args.pulse_ms), ("--await-supervisor", args.await_supervisor)):
        if not value >= 0:
            raise UsageError(f"{flag} {value}: must be >= 0")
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
        config=NodeConfig(
            start_at_ns=args.start_at, pulse_s=args.pulse_ms / 1000, await_supervisor_s=args.await_supervisor
        ),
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
        store.close()
        write_stats()
    return 0
