"""The supervisor process: checks live that the swarm stays legal, over Zenoh.

    swarmrt supervise --spec SPEC --swarm ID --key-file KEY [--robots K] [--run-dir DIR] ...

It subscribes to every robot's transitions (``robot/*/state``), heartbeats
(``robot/*/stats``) and liveliness tokens (``robot/*/alive``), opens and checks
each envelope (forged or replayed ones are rejected and counted), and feeds them to the pure
:class:`swarmrt.runtime.monitor.Monitor`, which orders them by HLC within a reorder
window -- holding each one, ``--hold-ms`` at most, until every live robot's
stream has passed it (the robots' ``CLOCK`` pulses on the same keys are the
watermarks) -- and checks the spec's invariants, the consensus (one master per round,
every follower on its master's path, consistent queues), stalls, crashes and
rejoins.  Each verdict is published on ``verdict`` (a sealed VERDICT envelope),
logged, and recorded in ``supervisor.mcap``; at the end (SIGINT/SIGTERM or
``--duration``) the run report goes to ``report.json``.

A tick is scheduled exactly when the oldest buffered event leaves the reorder
window, so the verdict delay is the window plus the time to apply the event.

Presence (:mod:`swarmrt.runtime.presence`): a robot is up while its liveliness token is
there *and* its sealed frames (transitions, CLOCK pulses, heartbeats) keep
coming; it is down when the token goes or its frames stop for
``--presence-timeout-s`` (a token anyone may forge cannot keep a dead robot up
longer than that).  Tokens on malformed keys or of robots never heard from are
ignored, counted (``presence`` in ``report.json``) and rate-logged.  Handling
one input never ends the supervisor: an exception in it is counted
(``handler_errors``) and logged.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

from swarmrt.core import argtypes
from swarmrt.core.clock import WallClock
from swarmrt.core.consensus import Kind
from swarmrt.core.errors import SwarmError, UsageError
from swarmrt.core.hlc import HlcClock
from swarmrt.core.ratelog import RateLog
from swarmrt.core.spec import load_spec
from swarmrt.core.transport import Transport, keys
from swarmrt.runtime.monitor import Monitor, Verdict, event_of, pulse_of
from swarmrt.runtime.presence import Change, PresenceTracker
from swarmrt.runtime.recording import EVENT_TOPIC, TRANSITION_TOPIC, VERDICT_TOPIC, open_supervisor_log
from swarmrt.runtime.zenoh_transport import ZenohTransport, add_cli_flags, options_from_args
from swarmrt.wire import BROADCAST, SUPERVISOR, Envelope, Opener, Rejected, Sealer, load_key

__all__ = ["Supervisor", "main", "parser"]

log = logging.getLogger("swarmrt.runtime.supervisor")

PRESENCE_TIMEOUT_S = 3.0  # a robot whose sealed frames stop this long is down, whatever its token says
_WHY_DOWN = {"token-lost": "liveliness lost", "restarted": "a newer incarnation's frames arrived"}


class Supervisor:
    """The adapter around :class:`Monitor`: transport in, verdicts out (runs on a :class:`WallClock`).

    ``monitor`` judges what arrives on ``transport``; ``clock`` is the loop every input runs on;
    ``opener`` opens and checks the robots' sealed frames and ``sealer`` seals the verdicts it
    publishes; ``robots`` is the swarm's size.  ``record`` (a supervisor log with a ``write``
    method, or None) keeps every transition, verdict and event; ``echo`` prints each verdict;
    ``presence_timeout_s`` is how long a robot's sealed frames may stop before it counts as down
    whatever its liveliness token says (0: trust tokens alone).
    """

    def __init__(
        self,
        monitor: Monitor,
        transport: Transport,
        clock: WallClock,
        opener: Opener,
        sealer: Sealer,
        robots: int,
        record: Any = None,
        echo: bool = True,
        presence_timeout_s: float = PRESENCE_TIMEOUT_S,
    ) -> None:
        self.monitor = monitor
        self.transport = transport
        self.clock = clock
        self.opener = opener
        self.sealer = sealer
        self.k = robots
        self.record = record
        self.echo = echo
        self.hlc = HlcClock(clock.wall_ns)
        self.verdicts: list[Verdict] = []
        self.counts: Counter[str] = Counter()
        self.log = RateLog(log)
        self.presence = PresenceTracker(robots, presence_timeout_s, who="supervisor", ratelog=self.log)
        self.tick_at: float | None = None
        self.expire_at: float | None = None
        self.window_s = monitor.window_ns / 1e9

    def start(self) -> None:
        """Subscribe to the robots' transitions, heartbeats and liveliness; declare the supervisor's token."""
        self.transport.subscribe(keys.ALL_STATES, lambda key, payload: self._post("frame", self.on_frame, payload))
        self.transport.subscribe(keys.ALL_STATS, lambda key, payload: self._post("stats", self.on_stats, payload))
        self.transport.watch_presence(
            keys.ALL_ALIVE, lambda key, alive: self._post("presence", lambda: self.on_presence(key, alive))
        )
        self.transport.declare_presence(keys.SUPERVISOR_ALIVE)
        self.clock.call_later(0.1, self.heartbeat)

    def _post(self, what: str, fn: Any, *args: Any) -> None:
        """Hand one input to the loop, guarded: an exception in handling it is counted and logged, not fatal."""

        def run() -> None:
            try:
                fn(*args)
            except Exception:
                self.counts["handler_errors"] += 1
                n = self.counts["handler_errors"]
                if n <= 10 or n % 100 == 0:
                    log.exception("supervisor: handling a %s raised (%d so far); carrying on", what, n)

        self.clock.post(run)

    def _open(self, frame: bytes) -> Envelope | None:
        try:
            return self.opener.open(frame)
        except Rejected as r:
            self.counts["rejected"] += 1
            if self.log.warning(r.reason, "supervisor rejected a message (%s): %s", r.reason, r.detail):
                self._event({"kind": "rejected", "reason": r.reason, "detail": r.detail[:200]})
            return None

    def on_stats(self, frame: bytes) -> None:
        """A robot's heartbeat: only evidence that it is alive (its counters are the dashboard's business)."""
        env = self._open(frame)
        if env is None:
            return
        if env.kind is not Kind.STATS or not (0 <= env.sender < self.k):
            self.counts["rejected"] += 1
            self.opener.rejected["not-a-heartbeat"] += 1
            self.log.warning(
                "not-a-heartbeat", "supervisor rejected a %s from %d on a stats key", env.kind.name, env.sender
            )
            return
        self._sealed(env)

    def _sealed(self, env: Envelope) -> None:
        self._apply(self.presence.sealed(env.sender, env.epoch, self.clock.now()))

    def on_frame(self, frame: bytes) -> None:
        """A frame on a robot's state key: a transition for the monitor, or a CLOCK pulse (its watermark)."""
        arrived = self.clock.wall_ns()
        env = self._open(frame)
        if env is None:
            return
        if 0 <= env.sender < self.k and env.kind in (Kind.CLOCK, Kind.TRANSITION):
            self._sealed(env)
        if env.kind is Kind.CLOCK and 0 <= env.sender < self.k:
            self.counts["pulses"] += 1
            self.monitor.clock(*pulse_of(env))
            pending = self.monitor.next_release_ns()
            if pending is not None:  # an item held for this robot's stream may go now
                self._schedule(pending)
            return
        if env.kind is not Kind.TRANSITION or not (0 <= env.sender < self.k):
            self.counts["rejected"] += 1
            self.opener.rejected["not-a-transition"] += 1
            self.log.warning(
                "not-a-transition", "supervisor rejected a %s from %d on a state key", env.kind.name, env.sender
            )
            return
        event = event_of(env, arrived)
        self.counts["transitions"] += 1
        if self.record is not None:
            self.record.write(
                TRANSITION_TOPIC,
                {
                    "robot": event.robot,
                    "src": event.src,
                    "dst": event.dst,
                    "label": event.label,
                    "round": event.round,
                    "hlc": list(event.hlc),
                    "seq": env.seq,
                    "step": event.step,
                    "master": event.master,
                    "restarts": event.restarts,
                    "wall_ns": arrived,
                },
                arrived,
            )
        self.monitor.submit(event)
        self._schedule(event.hlc[0])

    def on_presence(self, key: str, alive: bool) -> None:
        """A liveliness sample: counts only through :class:`PresenceTracker` (tokens need sealed frames)."""
        before = self.presence.counts["bad-key"]
        self._apply(self.presence.token(key, alive, self.clock.now()))
        if self.presence.counts["bad-key"] > before:
            self.counts["rejected_keys"] += 1

    def _apply(self, changes: list[Change]) -> None:
        """Tell the monitor what the presence tracker decided, and keep its expiry scheduled."""
        now = self.clock.wall_ns()
        for c in changes:
            if c.up:
                self.monitor.robot_up(c.robot, now)
            else:
                why = _WHY_DOWN.get(c.why, f"no sealed frame for {self.presence.timeout_s:g} s")
                self.monitor.robot_down(c.robot, now, why)
            self._event({"kind": "presence", "robot": c.robot, "alive": c.up, "why": c.why})
        if changes:
            self._schedule(now)
        self._schedule_expiry()

    def _schedule_expiry(self) -> None:
        due = self.presence.next_expiry()
        if due is None:
            return
        at = max(due, self.clock.now())
        if self.expire_at is not None and self.expire_at <= at:
            return  # an earlier check is pending; it reschedules
        self.expire_at = at
        self.clock.call_later(at - self.clock.now(), self._expire)

    def _expire(self) -> None:
        self.expire_at = None
        self._apply(self.presence.expire(self.clock.now()))

    def _schedule(self, wall_ns: int) -> None:
        delay = max(0.0, (wall_ns - self.clock.wall_ns()) / 1e9 + self.window_s)
        at = self.clock.now() + delay
        if self.tick_at is not None and self.tick_at <= at:
            return
        self.tick_at = at
        self.clock.call_later(delay, self.tick)

    def tick(self) -> None:
        """Let the monitor release what is due, publish its verdicts, and schedule the next release."""
        self.tick_at = None
        self.emit(self.monitor.tick(self.clock.wall_ns()))
        pending = self.monitor.next_release_ns()
        if pending is not None:
            self._schedule(pending)

    def heartbeat(self) -> None:
        """Tick the monitor every 0.1 s, so the time-based checks run when no input arrives."""
        self.emit(self.monitor.tick(self.clock.wall_ns()))
        self.clock.call_later(0.1, self.heartbeat)

    def finish(self) -> None:
        """The run is over: the monitor applies all it still holds, and its last verdicts are published."""
        self.emit(self.monitor.finish(self.clock.wall_ns()))

    def emit(self, verdicts: list[Verdict]) -> None:
        """Keep, print (with ``echo``), publish on the verdict key and record each of ``verdicts``."""
        for v in verdicts:
            self.verdicts.append(v)
            if self.echo:
                print(f"verdict {v.verdict}: {v.text}", flush=True)
            body = {
                "verdict": v.verdict,
                "text": v.text[:2048],
                "robots": list(v.robots),
                "round": v.round,
                "start": list(v.start),
                "end": list(v.end) if v.end is not None else None,
            }
            frame = self.sealer.seal(BROADCAST, Kind.VERDICT, v.round, self.hlc.now(), body)
            self.transport.publish(keys.VERDICT, frame)
            if self.record is not None:
                self.record.write(VERDICT_TOPIC, body, self.clock.wall_ns())

    def _event(self, record: dict[str, Any]) -> None:
        if self.record is not None:
            self.record.write(EVENT_TOPIC, record, self.clock.wall_ns())

    def report(self) -> dict[str, Any]:
        """The run's report (``report.json``): the monitor's summary, what was rejected, and every verdict."""
        out = dict(self.monitor.summary())
        out["rejected"] = dict(self.opener.rejected)
        out["presence"] = {"timeout_s": self.presence.timeout_s, **dict(self.presence.counts)}
        out["handler_errors"] = self.counts["handler_errors"]
        for name in ("oversize", "handler_errors"):  # what the transport dropped or caught before us
            value = getattr(self.transport, name, None)
            if isinstance(value, int):
                out[f"transport_{name}"] = value
        out["verdicts"] = [
            {
                "verdict": v.verdict,
                "text": v.text,
                "robots": list(v.robots),
                "round": v.round,
                "start": list(v.start),
                "end": list(v.end) if v.end else None,
            }
            for v in self.verdicts
        ]
        return out


def parser() -> argparse.ArgumentParser:
    """The command line of ``swarmrt supervise``."""
    p = argtypes.Parser(prog="swarmrt supervise", description="Check a running swarm live.")
    p.add_argument("--spec", required=True)
    p.add_argument("--robots", type=argtypes.robots, help="swarm size K (default: the spec's robots)")
    p.add_argument("--swarm", type=argtypes.swarm_name, default="swarm")
    p.add_argument("--key-file", help="the swarm key (hex); default: $SWARMRT_KEY")
    p.add_argument("--run-dir", type=argtypes.output_dir, default=".")
    p.add_argument("--window-ms", type=argtypes.milliseconds(), default=5.0, help="HLC reorder window")
    p.add_argument(
        "--hold-ms",
        type=argtypes.milliseconds(),
        default=2000.0,
        help="hold a transition until every live robot's stream has passed it (their CLOCK pulses), "
        "for at most this long (0: the window alone)",
    )
    p.add_argument(
        "--stall-s",
        type=argtypes.seconds(strict=True),
        default=10.0,
        help="no progress for this long while robots live: stall",
    )
    p.add_argument(
        "--grace-s", type=argtypes.seconds(), default=2.0, help="how long a deferred consensus check may wait"
    )
    p.add_argument(
        "--presence-timeout-s",
        type=argtypes.seconds(),
        default=PRESENCE_TIMEOUT_S,
        help="a robot whose sealed frames stop this long is down even if a liveliness token for it remains "
        "(0: trust tokens alone)",
    )
    p.add_argument(
        "--duration", type=argtypes.seconds(), default=0.0, help="stop after this many seconds (0: until signalled)"
    )
    p.add_argument("--quiet", action="store_true", help="do not print verdicts")
    p.add_argument("--log-level", type=argtypes.log_level, default="WARNING")
    add_cli_flags(p)
    return p


def main(argv: list[str]) -> int:
    """Run ``swarmrt supervise`` with arguments ``argv``; the exit status (2 on a usage or setup error)."""
    args = parser().parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="supervisor %(levelname)s %(message)s")
    try:
        return run(args)
    except SwarmError as e:
        print(f"supervisor: error: {argtypes.one_line(e)}", file=sys.stderr)
        return 2


def run(args: argparse.Namespace) -> int:
    """Supervise the swarm that parsed ``args`` name until signalled or ``--duration``; write ``report.json``.

    The exit status is 1 when the run saw an illegal meta-state or a consensus disagreement, else 0.
    """
    spec = load_spec(args.spec)
    k = args.robots or spec.robots
    key = load_key(args.key_file, os.environ)
    run_dir = Path(args.run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--run-dir {argtypes.quote(args.run_dir)}: cannot create it ({e.strerror})") from None
    for flag, value in (("--window-ms", args.window_ms), ("--hold-ms", args.hold_ms)):
        if not value >= 0:
            raise UsageError(f"{flag} {value}: must be a number of milliseconds >= 0")
    if not (0 <= args.presence_timeout_s < float("inf")):
        raise UsageError(f"--presence-timeout-s {args.presence_timeout_s}: must be a number of seconds >= 0")
    clock = WallClock()
    monitor = Monitor(
        spec,
        k,
        window_ns=int(args.window_ms * 1e6),
        hold_ns=int(args.hold_ms * 1e6),
        stall_ns=int(args.stall_s * 1e9),
        grace_ns=int(args.grace_s * 1e9),
    )
    # written through at each record, not fsynced: the robots' own logs are the durable ones, and a sync
    # on the supervisor's loop would delay every verdict behind the disk
    record = open_supervisor_log(run_dir / "supervisor.mcap", fsync=False)
    transport = ZenohTransport(args.swarm, options_from_args(args, os.environ, tls_name="supervisor"))
    sup = Supervisor(
        monitor,
        transport,
        clock,
        Opener(key, args.swarm, k, now_ns=time.time_ns),
        Sealer(key, args.swarm, SUPERVISOR, time.time_ns()),
        k,
        record=record,
        echo=not args.quiet,
        presence_timeout_s=args.presence_timeout_s,
    )
    signal.signal(signal.SIGINT, lambda *_: clock.stop())
    signal.signal(signal.SIGTERM, lambda *_: clock.stop())
    try:
        sup.start()
        clock.run(until=clock.now() + args.duration if args.duration > 0 else None)
        sup.finish()
    finally:
        transport.close()
        record.close()
        report = sup.report()
        report["recording"] = str(run_dir / "supervisor.mcap")
        tmp = run_dir / "report.tmp"
        tmp.write_text(json.dumps(report, indent=2, default=str))
        os.replace(tmp, run_dir / "report.json")
    return 1 if report.get("illegal_meta_states") or report.get("consensus_disagreements") else 0
