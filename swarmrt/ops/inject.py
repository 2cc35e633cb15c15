"""``swarmrt inject``: break a running swarm on purpose (the adapter around :mod:`swarmrt.core.faults`).

    swarmrt inject --run-dir DIR kill 1            # SIGKILL robot 1 (a crash)
    swarmrt inject --run-dir DIR stop 1            # SIGSTOP: a frozen robot ...
    swarmrt inject --run-dir DIR cont 1            # ... and SIGCONT
    swarmrt inject --run-dir DIR restart 1         # start it again from its durable record
    swarmrt inject --run-dir DIR partition '0,1|2' [--for S]
    swarmrt inject --run-dir DIR heal [ID]         # every network fault, or one
    swarmrt inject --run-dir DIR loss 50% --for 10 [--robots 0,2]
    swarmrt inject --run-dir DIR delay 200±50 --for 10
    swarmrt inject --run-dir DIR dup 0.2 [--for S]
    swarmrt inject --run-dir DIR reorder 0.3 [--for S]
    swarmrt inject --run-dir DIR skew 2 300        # robot 2's HLC runs 300 ms ahead
    swarmrt inject --run-dir DIR pause-world 5     # the world server hangs for 5 s
    swarmrt inject --compose compose.yaml kill 1   # the same process faults under docker-compose

Network and clock faults go to the robots as sealed ``FAULT`` envelopes on
``fault/net`` (``fault/world`` for the world); the tool then waits until every
live robot's heartbeat (``robot/<n>/stats``) lists the fault, resending the
command meanwhile (a robot applies a command it already has once), and says
which robots did not confirm.  Process faults are requests to the launcher of
the run (``swarmrt up``), which signals its own pids; under docker-compose,
``--compose FILE`` has the engine kill, pause, unpause or start the robot's
container (:mod:`swarmrt.ops.compose_faults`).  Exit codes: 0 done and confirmed, 1
done but not confirmed by every live robot, 2 a usage error.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarmrt.core import argtypes
from swarmrt.core.consensus import Kind
from swarmrt.core.errors import SwarmError, UsageError
from swarmrt.core.faults import (
    ID_RE,
    Fault,
    FaultError,
    Heal,
    command,
    parse_delay,
    parse_groups,
    parse_prob,
    parse_robots,
)
from swarmrt.core.hlc import HlcClock
from swarmrt.core.transport import Transport, keys
from swarmrt.ops import compose_faults
from swarmrt.ops.dash import resolve
from swarmrt.ops.dashboard._replay import read_run_json
from swarmrt.runtime.zenoh_transport import ZenohTransport, add_cli_flags
from swarmrt.wire import BROADCAST, OPERATOR, Opener, Rejected, Sealer

__all__ = ["Injector", "main", "parser", "request_process_fault"]

PROCESS = ("kill", "stop", "cont", "restart")
CONFIRM_S = 5.0
RESEND_S = 0.25


class Injector:
    """One operator's connection to a swarm: send fault commands and see the robots confirm them.

    Commands go out over ``transport``, sealed with the swarm ``key`` as the operator of
    swarm ``swarm``, whose ``robots`` robots' heartbeats say which faults they have.
    """

    def __init__(self, transport: Transport, key: bytes, swarm: str, robots: int) -> None:
        self.transport = transport
        self.robots = robots
        self.sealer = Sealer(key, swarm, OPERATOR, time.time_ns())
        self.opener = Opener(key, swarm, robots, now_ns=time.time_ns)
        self.hlc = HlcClock(time.time_ns)
        self.lock = threading.Lock()
        self.faults: dict[int, tuple[float, set[str]]] = {}  # robot -> (heard at, fault ids in force)
        self.alive: set[int] = set()
        self.rejected = 0
        self.changed = threading.Condition(self.lock)

    def start(self) -> Injector:
        """Subscribe to the robots' heartbeats and liveliness; ``self``, for chaining."""
        self.transport.subscribe(keys.ALL_STATS, self._on_stats)
        self.transport.watch_presence(keys.ALL_ALIVE, self._on_presence)
        return self

    def _on_stats(self, key: str, payload: bytes) -> None:  # a Zenoh thread
        try:
            env = self.opener.open(payload)
        except Rejected:
            with self.lock:
                self.rejected += 1
            return
        if env.kind is not Kind.STATS or keys.robot_of(key) != env.sender:
            return
        ids = {str(row[0]) for row in env.body["faults"]}
        with self.changed:
            self.faults[env.sender] = (time.monotonic(), ids)
            self.changed.notify_all()

    def _on_presence(self, key: str, alive: bool) -> None:
        robot = keys.robot_of(key)
        if robot is None or not 0 <= robot < self.robots:
            return
        with self.changed:
            (self.alive.add if alive else self.alive.discard)(robot)
            self.changed.notify_all()

    def wait_connected(self, timeout: float = 10.0, expect: set[int] | None = None) -> set[int]:
        """Until the heartbeat of every robot in ``expect`` was heard (default: every live one seen so far),
        or the timeout; the robots heard of.

        Pass ``expect`` when every robot should be there: a robot whose link to this process is not up
        yet is not seen live either, so the default does not wait for it.
        """
        deadline = time.monotonic() + timeout
        with self.changed:
            while time.monotonic() < deadline:
                heard = {r for r, (at, _) in self.faults.items() if time.monotonic() - at < 3.0}
                want = self.alive if expect is None else expect
                if want and want <= heard:
                    return heard
                self.changed.wait(min(0.1, max(0.0, deadline - time.monotonic())))
            return {r for r, (at, _) in self.faults.items() if time.monotonic() - at < 3.0}

    def publish(self, item: Fault | Heal, receiver: int = BROADCAST) -> None:
        """Send ``item`` once on ``fault/net``, to ``receiver`` (every robot by default), without waiting."""
        body = command(item)
        frame = self.sealer.seal(receiver, Kind.FAULT, -1, self.hlc.now(), body)
        self.transport.publish(keys.FAULT_NET, frame)

    def send(self, item: Fault | Heal, timeout: float = CONFIRM_S) -> list[int]:
        """Send ``item`` until every live robot confirms it; the live robots that did not (empty: all did)."""
        deadline = time.monotonic() + timeout
        sent_at = time.monotonic()
        targets: set[int] | None = None
        if isinstance(item, Fault) and item.kind == "skew":
            targets = set(item.robots or ())
        while True:
            self.publish(item)
            resend = time.monotonic() + RESEND_S
            with self.changed:
                while time.monotonic() < min(resend, deadline):
                    missing = self._unconfirmed(item, sent_at, targets)
                    if not missing:
                        return []
                    self.changed.wait(min(0.05, max(0.0, deadline - time.monotonic())))
                missing = self._unconfirmed(item, sent_at, targets)
            if not missing or time.monotonic() >= deadline:
                return missing

    def _unconfirmed(self, item: Fault | Heal, since: float, targets: set[int] | None) -> list[int]:
        live = self.alive if targets is None else (self.alive & targets)
        out = []
        for r in sorted(live):
            at, ids = self.faults.get(r, (0.0, set()))
            if isinstance(item, Fault):
                confirmed = at >= since and item.id in ids
            else:
                confirmed = at >= since and (item.id is None or item.id not in ids)
            if not confirmed:
                out.append(r)
        return out

    def pause_world(self, seconds: float) -> None:
        """Ask the world server to hang for ``seconds`` (on ``fault/world``; the world does not confirm)."""
        body = {"action": "pause", "args": {"for_s": float(seconds)}}
        self.transport.publish(keys.FAULT_WORLD, self.sealer.seal(BROADCAST, Kind.FAULT, -1, self.hlc.now(), body))


def request_process_fault(run_dir: Path, action: str, robot: int, timeout: float = 15.0) -> str:
    """Ask the launcher of ``run_dir`` to ``action`` robot ``robot``; its answer, or UsageError."""
    run = read_run_json(run_dir, "--run-dir")
    control, launcher = Path(run.control), run.launcher_pid
    if not control.is_dir():
        raise UsageError(f"{run_dir}: this run has no launcher control directory (is it a run of `swarmrt up`?)")
    try:
        os.kill(launcher, 0)
    except ProcessLookupError:
        raise UsageError(f"{run_dir}: its launcher (pid {launcher}) is not running; the swarm is over") from None
    except PermissionError:
        pass
    rid = f"{time.time_ns()}-{secrets.token_hex(4)}"
    req = control / f"{rid}.request.json"
    tmp = control / f"{rid}.tmp"
    tmp.write_text(json.dumps({"action": action, "robot": robot}))
    os.replace(tmp, req)
    done = control / f"{rid}.done.json"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if done.exists():
            answer: dict[str, Any] = json.loads(done.read_text())
            done.unlink(missing_ok=True)
            if not answer.get("ok"):
                raise UsageError(str(answer.get("text")))
            return str(answer.get("text"))
        time.sleep(0.05)
    req.unlink(missing_ok=True)
    raise UsageError(f"the launcher (pid {launcher}) did not answer within {timeout:g} s")


# --------------------------------------------------------------------------- the command line


def _fault_id(value: str) -> str:
    """A fault id (as :class:`swarmrt.core.faults.Fault` checks it): it names the fault in ``heal ID``."""
    if not ID_RE.fullmatch(value):
        raise argparse.ArgumentTypeError(
            "expected a fault id like op-1a2b3c (letters, digits, '_', '.', ':', '-'; at most 64)"
        )
    return value


fault_id = argtypes.typed("name", _fault_id)


def parser() -> argparse.ArgumentParser:
    """The command line of ``swarmrt inject``."""
    p = argtypes.Parser(
        prog="swarmrt inject",
        description="Inject a fault into a running swarm (see `swarmrt scenario` for whole timelines).",
    )
    p.add_argument("--run-dir", metavar="DIR", help="a run directory of `swarmrt up` (run.json, swarm.key)")
    p.add_argument(
        "--compose",
        metavar="FILE",
        help="a compose file of a running deployment: process faults go to the robot-N containers",
    )
    p.add_argument("--swarm", type=argtypes.swarm_name, help="the swarm id (default: the run's)")
    p.add_argument("--key-file", help="the swarm key (default: the run's, else $SWARMRT_KEY)")
    p.add_argument("--spec", help="the robot FSM (default: the run's)")
    p.add_argument("--robots", type=argtypes.robots, help="swarm size (default: the run's, else the spec's)")
    p.add_argument(
        "--for",
        dest="for_s",
        type=argtypes.seconds(strict=True),
        metavar="S",
        help="the fault ends by itself after S seconds",
    )
    p.add_argument("--only", dest="only", metavar="ROBOTS", help="only the links of these robots, e.g. 0,2")
    p.add_argument("--id", dest="fid", type=fault_id, help="the fault's id (default: a fresh one); `heal ID` ends it")
    p.add_argument(
        "--timeout",
        type=argtypes.seconds(strict=True, maximum=3600),
        default=CONFIRM_S,
        help="how long to wait for the robots' confirmation",
    )
    add_cli_flags(p)
    p.add_argument(
        "fault", choices=(*PROCESS, "partition", "heal", "loss", "delay", "dup", "reorder", "skew", "pause-world")
    )
    p.add_argument("args", nargs="*", help="the fault's arguments (see above)")
    return p


def _one(args: Sequence[str], what: str, fault: str) -> str:
    if len(args) != 1:
        raise UsageError(f"{fault} takes one argument, {what}; got {len(args)}: {' '.join(args) or '(none)'}")
    return args[0]


def _robot(text: str, robots: int, fault: str) -> int:
    if not text.isdigit() or int(text) >= robots:
        raise UsageError(f"{fault} {text}: not a robot of this swarm (ids 0..{robots - 1})")
    return int(text)


def build(ns: argparse.Namespace, robots: int) -> Fault | Heal | float | tuple[str, int]:
    """The fault the command line asks for: a Fault/Heal, seconds of pause-world, or (process fault, robot)."""
    f, a = ns.fault, list(ns.args)
    fid = ns.fid or f"op-{secrets.token_hex(3)}"
    only = None if ns.only is None else parse_robots(ns.only, robots, "--only")
    if f in PROCESS:
        return f, _robot(_one(a, "ROBOT", f), robots, f)
    if f == "pause-world":
        secs = _one(a, "SECONDS", f)
        try:
            value = float(secs)
        except ValueError:
            raise UsageError(f"pause-world {secs!r}: expected seconds") from None
        if not 0 < value <= 3600:
            raise UsageError(f"pause-world {secs}: expected 0 < SECONDS <= 3600")
        return value
    if f == "heal":
        if len(a) > 1:
            raise UsageError("heal takes at most one argument, a fault id or kind")
        if not a:
            return Heal()
        return Heal(kind=a[0]) if a[0] in ("partition", "loss", "delay", "dup", "reorder", "skew") else Heal(id=a[0])
    if f == "partition":
        return Fault(fid, "partition", groups=parse_groups(_one(a, "GROUPS like 0,1|2", f), robots), for_s=ns.for_s)
    if f == "delay":
        ms, jitter = parse_delay(_one(a, "MS or MS±J", f))
        return Fault(fid, "delay", ms=ms, jitter_ms=jitter, robots=only, for_s=ns.for_s)
    if f == "skew":
        if len(a) != 2:
            raise UsageError("skew takes two arguments: ROBOT MS")
        try:
            ms = float(a[1])
        except ValueError:
            raise UsageError(f"skew {a[1]!r}: expected milliseconds") from None
        return Fault(fid, "skew", ms=ms, robots=frozenset({_robot(a[0], robots, f)}), for_s=ns.for_s)
    return Fault(fid, f, p=parse_prob(_one(a, "P like 0.5 or 50%", f), f), robots=only, for_s=ns.for_s)


def main(argv: list[str]) -> int:
    """``swarmrt inject``: the exit code of :func:`run`, or 2 with one line on stderr for an error."""
    ns = parser().parse_args(argv)
    try:
        return run(ns)
    except (SwarmError, FaultError) as e:
        print(f"swarmrt inject: error: {argtypes.one_line(e)}", file=sys.stderr)
        return 2


def _under_compose(ns: argparse.Namespace) -> int:
    """A process fault to a robot's container of the compose deployment ``ns.compose``."""
    if ns.fault not in PROCESS:
        raise UsageError(
            f"--compose takes the process faults ({', '.join(PROCESS)}); {ns.fault} goes to the robots over "
            "Zenoh: drop --compose and join the router (--key-file, --zenoh-connect and the TLS flags)"
        )
    if ns.run_dir:
        raise UsageError("--compose and --run-dir: give one (a compose deployment, or a run of `swarmrt up`)")
    program = compose_faults.compose_program()
    compose = Path(ns.compose)
    ids = compose_faults.robot_services(compose, program)
    what = build(ns, max(ids) + 1)
    assert isinstance(what, tuple)  # a process fault, checked above
    print(compose_faults.process_fault(compose, *what, program))
    return 0


def run(ns: argparse.Namespace) -> int:
    """Inject the fault ``ns`` asks for: 0 when done and confirmed, 1 when not every live robot confirmed it."""
    if ns.compose is not None:
        return _under_compose(ns)
    target = resolve(ns, dict(os.environ), tls_name="inject")
    from swarmrt.core.spec import load_spec

    robots = target.robots or load_spec(target.spec_path).robots
    what = build(ns, robots)
    if isinstance(what, tuple):
        if not ns.run_dir:
            raise UsageError(f"{what[0]} needs --run-dir of a `swarmrt up` run (its launcher signals the robots)")
        print(request_process_fault(Path(ns.run_dir), *what))
        return 0
    transport = ZenohTransport(target.swarm, target.zenoh)
    try:
        inj = Injector(transport, target.key, target.swarm, robots).start()
        heard = inj.wait_connected(timeout=min(10.0, ns.timeout + 3.0))
        if isinstance(what, float):
            inj.pause_world(what)
            time.sleep(0.3)  # let it leave before the session closes
            print(f"pause-world {what:g} s sent")
            return 0
        if not heard:
            raise UsageError("no robot of the swarm was heard from (is it running? are --swarm and the key right?)")
        missing = inj.send(what, timeout=ns.timeout)
    finally:
        transport.close()
    label = what.text() + (f" [{what.id}]" if isinstance(what, Fault) else "")
    if missing:
        print(f"{label}: not confirmed by robot(s) {', '.join(map(str, missing))} within {ns.timeout:g} s")
        return 1
    print(f"{label}: confirmed by robot(s) {', '.join(map(str, sorted(inj.alive)))}")
    return 0
