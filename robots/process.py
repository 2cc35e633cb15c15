"""The robot process: one robot of the swarm, as its own OS process, over Zenoh.

    python -m robots --id N --spec SPEC --substrate simulation|physical|PROFILE.yaml \\
        --swarm ID --key-file KEY [--robots K] [--seed S] [--run-dir DIR] [--start-at NS] ...

It wires the adapters around :class:`swarmrt.runtime.node.RobotNode`: the Zenoh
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

SIGINT, SIGTERM and SIGHUP stop it cleanly: the loop ends, the Zenoh session
closes (the liveliness token goes with it) and the log gets its footer.  A
signal during start-up, or a second one while it stops, ends it at once with
exit code 128 + the signal number (:mod:`robots.startup`).  ``--start-at``
must lie within the last 24 h or the next hour (0: now).  A restarted
robot (same ``--run-dir``) resumes from its durable record and re-synchronises
with its peers; it seals under an epoch above its last one and refuses, as
replays, the frames its earlier incarnations may have accepted
(:class:`swarmrt.runtime.durable.Saved`).  A durable record damaged other than by a torn
last write is refused (:class:`CorruptRecord`): one line naming the file and
the byte offset, exit code 2, before the robot joins the swarm or writes
anything.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import struct
import sys
import time
import zlib
from pathlib import Path

import msgpack

from robots.startup import Interrupted, StopSignals, check_start_at
from swarmrt.core import argtypes
from swarmrt.core.clock import WallClock
from swarmrt.core.consensus import Variant
from swarmrt.core.errors import SwarmError, UsageError
from swarmrt.core.spec import load_spec
from swarmrt.runtime.durable import Saved, next_epoch, saved_from_obj, saved_to_obj
from swarmrt.runtime.environment import AbstractEnvironment, Environment, EnvModel, parse_env_overrides
from swarmrt.runtime.node import NodeConfig, RobotNode
from swarmrt.runtime.recording import TRANSITION_TOPIC, Recorder, open_transition_log
from swarmrt.runtime.substrate import Substrate, load_profile
from swarmrt.runtime.trace import TRACE_SCHEMA, TRACE_TOPIC
from swarmrt.runtime.zenoh_transport import ZenohTransport, add_cli_flags, options_from_args
from swarmrt.wire import Opener, Sealer, load_key

log = logging.getLogger("robots")


DURABLE_MAGIC = b"swarmrt-durable/3\n"  # the first bytes of a durable log
DURABLE_MAGIC_2 = b"swarmrt-durable/2\n"  # the log before its heads carried their own check (still read)
_HEAD = struct.Struct("<III")  # a record's head: payload length, CRC-32 of the payload, CRC-32 of those 8 bytes
_HEAD_2 = struct.Struct("<II")  # a /2 record's head: payload length, CRC-32 of the payload
MAX_RECORD = 1 << 20  # a record's payload at most (a Saved is a few KB at worst: a path of 4096 scalars)


class CorruptRecord(SwarmError, ValueError):
    """The durable file is damaged somewhere a killed writer cannot have left it: refuse to start.

    Names the file and the byte offset where the damage starts.  Loading past it would start the
    robot from an older record than the one it last acknowledged -- its promises rolled back, the
    ``amnesia`` failure mode that the checker shows breaks agreement -- so no part of it is guessed.

    ``path`` is the file, ``offset`` the byte where the damage starts, and ``what`` says what is
    wrong there.
    """

    def __init__(self, path: Path, offset: int, what: str) -> None:
        self.path = path
        self.offset = offset
        super().__init__(
            f"{path}: the durable record is corrupt at byte {offset}: {what}; refusing to start from it "
            "(that would roll back the robot's promises): restore the file, or delete it to start the "
            "robot afresh, forgetting its promises"
        )


class FileStore:
    """The durable record in a file: an append-only log of msgpack records, each behind a checked head.

    :meth:`save` appends one record with one ``write(2)`` on a file kept open.  Once it has returned,
    the record is in the kernel's page cache and survives the process being killed (SIGKILL); with
    ``fsync=True`` it is also ``fdatasync``-ed, to survive a power loss.  A record costs about 10 µs
    (40 µs in a running swarm, caches cold); the rewrite-and-rename of the whole file it replaces cost
    0.1-0.3 ms, and 4 ms at the 99th percentile (ext4 starts writing a file back when it is renamed
    over another), four times on a consensus round's path.

    A record is ``length, crc32(payload), crc32(those 8 bytes)`` then the payload.  A writer killed
    in the middle of a ``write`` leaves a prefix of its last record: a head cut short, or a whole
    head (which passes its check) announcing more payload than the file holds.  That torn tail is
    the only damage :meth:`load` skips: it returns the record before it, which is the last one whose
    save returned.  Anything else -- a head that fails its check (a flipped bit in a length cannot
    pass for a torn tail), a length out of range, a payload whose CRC does not match (followed by
    more records or not: a complete record is never torn), an unknown header -- raises
    :class:`CorruptRecord` naming the file and the byte offset, and the robot process exits 2
    without acting.  The first :meth:`save` of a process rewrites the file (to a temporary file,
    fsynced with ``fsync=True``, then renamed) with its record alone, so a torn tail is never
    followed by good records; the log is rewritten so too whenever it passes :data:`COMPACT_BYTES`.
    The formats before it are read too: the ``/2`` log (whose heads have no check of their own, so
    there a flipped bit in a length may pass for a torn tail), and one msgpack map.

    ``path`` is the file; ``fsync`` makes every save survive a power loss too.
    """

    COMPACT_BYTES = 1 << 18

    def __init__(self, path: Path, fsync: bool = False) -> None:
        self.path = path
        self.fsync = fsync
        self._fd: int | None = None  # the log, open for appending, after the first save
        self._size = 0  # its length in bytes

    def load(self) -> Saved | None:
        """The last record saved (None: no file, or no record complete in it); :class:`CorruptRecord` if damaged."""
        try:
            data = self.path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as e:
            raise UsageError(f"{self.path}: cannot read the robot's durable record ({e.strerror})") from None
        if data.startswith(DURABLE_MAGIC):
            payload, at = _last_record(data, self.path, len(DURABLE_MAGIC), _HEAD)
        elif data.startswith(DURABLE_MAGIC_2):
            payload, at = _last_record(data, self.path, len(DURABLE_MAGIC_2), _HEAD_2)
        else:
            payload, at = data, 0  # the format before the log: one msgpack map
        if payload is None:
            return None  # no complete record: the first save was cut short, so nothing was acknowledged from it
        try:
            return saved_from_obj(msgpack.unpackb(payload, raw=False))
        except (ValueError, msgpack.UnpackException, msgpack.ExtraData) as e:
            what = "not a durable log and not the format before it" if at == 0 else f"the record there is not one ({e})"
            raise CorruptRecord(self.path, at, what) from None

    def save(self, saved: Saved) -> None:
        """Append ``saved`` as the last record, durably (see the class docstring) before returning."""
        payload = msgpack.packb(saved_to_obj(saved), use_bin_type=True)
        if len(payload) > MAX_RECORD:
            raise ValueError(f"a durable record of {len(payload)} bytes, more than MAX_RECORD={MAX_RECORD}")
        head = struct.pack("<II", len(payload), zlib.crc32(payload))
        record = head + struct.pack("<I", zlib.crc32(head)) + payload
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
        """Close the log (the next save rewrites it)."""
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


def _last_record(data: bytes, path: Path, start: int, head: struct.Struct) -> tuple[bytes | None, int]:
    """The payload of the last record of a durable log, and its offset (None, -1: no complete record).

    Skips a torn tail (the last record cut short); raises :class:`CorruptRecord` at any other damage.
    """
    checked = head.size == _HEAD.size  # a /3 head checks itself; a /2 head does not
    last: bytes | None = None
    last_at = -1
    at = start
    index = 0
    while at < len(data):
        if len(data) - at < head.size:
            break  # torn: the writer was killed while writing this head
        fields = head.unpack_from(data, at)
        n, crc = fields[0], fields[1]
        if checked and zlib.crc32(data[at : at + 8]) != fields[2]:
            raise CorruptRecord(path, at, f"the head of record {index} fails its check")
        if not 0 < n <= MAX_RECORD:
            raise CorruptRecord(path, at, f"record {index} claims {n} bytes, expected 1..{MAX_RECORD}")
        end = at + head.size + n
        if end > len(data):
            break  # torn: the writer was killed during this record
        payload = data[at + head.size : end]
        if zlib.crc32(payload) != crc:
            follows = f"{len(data) - end} more bytes follow it" if end < len(data) else "it is whole, not torn"
            raise CorruptRecord(path, at, f"the {n}-byte payload of record {index} does not match its CRC ({follows})")
        last, last_at = payload, at
        at = end
        index += 1
    return last, last_at


class TracedStore:
    """A :class:`FileStore` that flushes the robot's recording before each save: its trace is never behind its record.

    A restarted robot resumes from its durable record; ``swarmrt conform`` checks that record against
    the inputs the trace shows before the crash, so every input that led to a save is on file first.
    ``store`` keeps the record; ``recorder`` is the robot's recording.
    """

    def __init__(self, store: FileStore, recorder: Recorder) -> None:
        self.store = store
        self.recorder = recorder

    def load(self) -> Saved | None:
        """The store's last record."""
        return self.store.load()

    def save(self, saved: Saved) -> None:
        """Flush the recording, then save ``saved`` durably."""
        self.recorder.flush()
        self.store.save(saved)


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
    """The command line of ``python -m robots``."""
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
        help="wall time (ns since epoch) at which the FSM starts: within the last 24 h or the next hour (0: now)",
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
        "--presence-timeout",
        type=argtypes.seconds(),
        default=3.0,
        metavar="S",
        help="a peer whose sealed frames (heartbeats, messages) stop this long is down, even if a liveliness "
        "token for it remains (0: trust tokens alone)",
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
    """Run one robot with arguments ``argv``; the exit status (2 on a usage or setup error, 128 + N on signal N)."""
    guard = StopSignals()
    guard.install()  # before anything slow: a signal is honoured in every phase (see robots.startup)
    try:
        args = parser().parse_args(argv)
    except SystemExit as exc:  # a usage error: the line is printed, main returns its code
        return argtypes.exit_code(exc)
    logging.basicConfig(level=args.log_level.upper(), format=f"robot {args.id} %(levelname)s %(message)s")
    try:
        return run(args, guard)
    except SwarmError as e:
        guard.abort()
        print(f"robot {args.id}: error: {argtypes.one_line(e)}", file=sys.stderr)
        return 2
    except Interrupted as e:
        guard.abort()
        when = "while stopping" if guard.phase == "running" else "during start-up, before its FSM ran"
        print(f"robot {args.id}: stopped by {e.name} {when}", file=sys.stderr)
        return 128 + e.signum


def run(args: argparse.Namespace, guard: StopSignals | None = None) -> int:
    """Run the robot that parsed ``args`` describe until signalled or ``--duration``; 0 when it stopped cleanly.

    ``guard`` is the stop-signal handling installed before start-up (default: a new one).
    """
    guard = guard or StopSignals()
    check_start_at(args.start_at, time.time_ns())
    spec = load_spec(args.spec)
    k = args.robots or spec.robots
    if not (0 <= args.id < k):
        raise UsageError(f"--id {args.id}: must be between 0 and {k - 1} for a swarm of {k}")
    for flag, value in (
        ("--pulse-ms", args.pulse_ms),
        ("--await-supervisor", args.await_supervisor),
        ("--presence-timeout", args.presence_timeout),
    ):
        if not 0 <= value < float("inf"):
            raise UsageError(f"{flag} {value}: must be >= 0")
    beat = NodeConfig.stats_s
    if 0 < args.presence_timeout <= beat:
        raise UsageError(
            f"--presence-timeout {args.presence_timeout:g}: must be 0 or more than the heartbeat period ({beat:g} s)"
        )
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
    epoch = next_epoch(saved, time.time_ns())  # above the last incarnation's, even if the clock stepped back
    recorder = open_transition_log(log_path, fsync=args.fsync)
    guard.on_abort(recorder.close)
    stats_path = run_dir / (f"robot-{args.id}.json" if incarnation == 0 else f"robot-{args.id}.{incarnation}.json")
    transport = ZenohTransport(args.swarm, options_from_args(args, os.environ, tls_name=f"robot-{args.id}"))
    guard.on_abort(transport.close)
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
        guard.on_abort(world_env.stop)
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
        store=TracedStore(store, recorder),
        post=clock.post,
        sink=lambda rec: recorder.write(TRANSITION_TOPIC, rec, rec["wall_ns"]),
        variant=Variant(args.variant),
        config=NodeConfig(
            start_at_ns=args.start_at,
            pulse_s=args.pulse_ms / 1000,
            await_supervisor_s=args.await_supervisor,
            presence_timeout_s=args.presence_timeout,
        ),
        seed=args.seed,
    )

    # what `swarmrt conform` needs to replay this robot against the model: the spec, the swarm, the variant
    recorder.channel(TRACE_TOPIC, TRACE_SCHEMA["title"], TRACE_SCHEMA)
    spec_file = Path(args.spec).resolve()
    header = {
        "kind": "run",
        "spec": str(spec_file),
        "sha256": hashlib.sha256(spec_file.read_bytes()).hexdigest(),
        "robots": k,
        "variant": args.variant,
        "robot": args.id,
        "incarnation": incarnation,
        "wall_ns": time.time_ns(),
    }
    recorder.write(TRACE_TOPIC, header, header["wall_ns"])
    # A trace record is flushed when something leaves the process that a peer or a restart could see:
    # a frame (its "send" record flushes, before the frame is published), a transition (flushed as it
    # is written), a durable record (the store flushes the recorder first). A kill loses only inputs
    # that had no such effect yet, which is a crash before them; one write(2) per input, not per record.
    node.trace = lambda rec: recorder.write(TRACE_TOPIC, rec, rec["wall_ns"], flush=rec["kind"] == "send")

    guard.on_abort(store.close)
    guard.running(clock.stop)  # from here on the finally below cleans up

    def write_stats() -> None:
        snap = node.snapshot()
        snap.update(incarnation=incarnation, recording=str(log_path), pid=os.getpid())
        snap["transport"] = {  # what the Zenoh adapter dropped before the node saw it
            "oversize": transport.oversize,
            "oversize_bytes": transport.oversize_bytes,
            "handler_errors": transport.handler_errors,
        }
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
