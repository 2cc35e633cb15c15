"""Trace validation: is each robot's recorded run a run of the model the checker explores?

``swarmrt conform RUN_DIR`` reads the recordings a run's robot processes left (one MCAP file per
incarnation of a robot: ``robot-N.mcap``, then ``robot-N.1.mcap`` after its first restart, ...)
and replays them, event by event, against the model: the same
:class:`swarmrt.core.executor.Executor` and consensus :class:`swarmrt.core.consensus.Core` that
:mod:`swarmrt.verify.asyncsem` explores, with its crash model (a crash keeps the core's
:class:`~swarmrt.core.consensus.Durable` and nothing else; a restart is
:meth:`Executor.restart` from it).  For each robot, in its order (:mod:`swarmrt.runtime.trace`):

* each input must be one the model allows where the replayed robot stands: an internal event the
  FSM has in that state, a send or receive it has there, a path only from the master in the
  winner state, a release only from a master holding its round, a timer only while the core has it
  set, a message only addressed to this robot;
* what the input caused must be what the model caused: the same transitions (state, label,
  round) and the same messages, in the same order (the last input of a killed incarnation may
  have been cut short);
* a restart must resume from what the crash model keeps: the durable record the model held when
  the last incarnation died (before or after its last input, when it was killed during it), with a
  higher restart count and epoch.

Across robots: every message a robot accepted must have been sent to it by its sender, as the
sender's trace records it (the frame's sender, epoch and seq name it), with the same content; and
no copy of a message may be accepted twice (an injected duplicate is another copy).

:func:`check` is pure: traces in, a :class:`Conformance` out.  :func:`load_run` reads a run
directory into traces; a missing directory, a run with no recordings, a corrupted file, or a
recording made before traces were kept is a :class:`swarmrt.core.errors.UsageError`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from swarmrt.core.argtypes import lookup
from swarmrt.core.consensus import Durable, Persist, Phase, Send, SetTimer, Timer, Variant
from swarmrt.core.errors import UsageError
from swarmrt.core.executor import ChanMsg, Executor, Moved, Robot
from swarmrt.core.spec import ChannelKind, Spec, Transition, load_spec
from swarmrt.runtime.recording import TRANSITION_TOPIC, read_records
from swarmrt.runtime.trace import TRACE_TOPIC, durable_from_obj, durable_to_obj, hashable, msg_from_obj, msg_to_obj

__all__ = ["Conformance", "Failure", "Incarnation", "Run", "check", "incarnations", "load_run"]

_MARKERS = frozenset({"boot", "stop", "resync"})  # transitions the node publishes by itself, not the executor's


@dataclass(frozen=True)
class Incarnation:
    """One incarnation of a robot: ``robot`` and its incarnation ``number``, its file's ``path``, its ``records``.

    The records are ``(topic, record)`` pairs, trace and transition channels, in file order.
    """

    robot: int
    number: int
    path: str
    records: Sequence[tuple[str, Mapping[str, Any]]]


@dataclass(frozen=True)
class Failure:
    """The first event no run of the model explains: where, what it is, what the model expected there.

    ``robot``, its ``incarnation`` and the ``event``'s index in that recording say where it is;
    ``wall_ns`` when it was recorded; ``what`` it is and what the model ``expected`` instead.
    """

    robot: int
    incarnation: int
    event: int  # its index among the incarnation's records (trace and transitions), from 0
    wall_ns: int
    what: str
    expected: str

    def text(self, t0_ns: int) -> str:
        """One line: the robot, the event's number and swarm time (seconds from ``t0_ns``), what, what was expected."""
        t = (self.wall_ns - t0_ns) / 1e9
        return (
            f"robot {self.robot}, incarnation {self.incarnation}, event {self.event} (t={t:.3f} s): "
            f"{self.what}; the model expected {self.expected}"
        )


@dataclass
class Conformance:
    """What :func:`check` found: the counts of what it checked, and the first ``failure`` (None: the run conforms).

    The counts: ``robots``, their ``incarnations``, the ``events`` (records) replayed, of which
    ``transitions``, frames ``sent`` and messages ``accepted`` (each copy once).
    """

    robots: int = 0
    incarnations: int = 0
    events: int = 0
    transitions: int = 0
    sent: int = 0
    accepted: int = 0
    failure: Failure | None = None


@dataclass
class _Seen:
    """Across robots: every frame sent, by (sender, epoch, seq), and every copy accepted."""

    sent: dict[tuple[int, int, int], dict[str, Any]] = field(default_factory=dict)
    # (sender, epoch, seq, content, where it was accepted) of every copy accepted
    accepted: list[tuple[int, int, int, dict[str, Any], Failure]] = field(default_factory=list)


class _Stop(Exception):
    """The replay of one robot stops at this failure."""

    def __init__(self, failure: Failure) -> None:
        super().__init__(failure.what)
        self.failure = failure


def _moved_text(m: Mapping[str, Any]) -> str:
    return f"transition {m['src']} -> {m['dst']} ({m['label']}, round {m['round']})"


def _out_text(out: tuple[str, dict[str, Any]]) -> str:
    kind, body = out
    if kind == "move":
        return _moved_text(body)
    if "msg" in body:
        m = body["msg"]
        to = "every robot" if m["dst"] == -1 else f"robot {m['dst']}"
        return f"a send of {m['kind']} (round {m['round']}) to {to}"
    return f"a send on channel {body['channel']!r} to robot {body['dst']}"


def _t_text(ts: Sequence[Transition]) -> str:
    return ", ".join(f"{t.label} ({t.src} -> {t.dst})" for t in ts) or "nothing"


class _Replay:
    """One robot's incarnations replayed against the model, in order."""

    def __init__(self, ex: Executor, me: int, seen: _Seen, result: Conformance) -> None:
        self.ex, self.me, self.seen, self.result = ex, me, seen, result
        self.robot: Robot = ex.start(me)
        self.timers: set[Timer] = set()
        self.expected: list[tuple[str, dict[str, Any]]] = []
        self.resyncing = False
        self.keeps: list[Durable] | None = None  # what the crash model keeps, for the next incarnation
        self.restarts = -1
        self.epoch = -1
        self.accepted: dict[tuple[int, int, int, int], int] = {}  # (sender, epoch, seq, copy) -> event
        self.inc = 0
        self.begun = False  # this incarnation's start was replayed
        self.event = 0
        self.wall = 0

    def fail(self, what: str, expected: str) -> _Stop:
        return _Stop(Failure(self.me, self.inc, self.event, self.wall, what, expected))

    def _round(self) -> int:
        return self.robot.core.round if self.robot.core else -1

    def _outputs(self, effects: Sequence[Any]) -> None:
        """What the node does with the executor's effects, in its order: moves, then messages, then timers."""
        moves: list[tuple[str, dict[str, Any]]] = []
        sends: list[tuple[str, dict[str, Any]]] = []
        for e in effects:
            if isinstance(e, Moved):
                round_ = e.round if e.round >= 0 else self._round()
                moves.append(("move", {"src": e.src, "dst": e.dst, "label": e.label, "round": round_}))
            elif isinstance(e, Send):
                sends.append(("send", {"msg": msg_to_obj(e.msg)}))
            elif isinstance(e, ChanMsg):
                sends.append(("send", {"channel": e.channel, "dst": e.dst}))
            elif isinstance(e, SetTimer):
                (self.timers.add if e.on else self.timers.discard)(e.timer)
            elif isinstance(e, Persist):
                pass  # the core's durable is what a crash keeps (see run()); the node saves it here
        self.expected.extend(moves + sends)
        if self.resyncing and self.robot.core is not None and self.robot.core.phase is not Phase.RESYNCING:
            self.resyncing = False
            state = self.ex.spec.states[self.robot.state]
            self.expected.append(("move", {"src": state, "dst": state, "label": "resync", "round": self._round()}))

    def run(self, incs: Sequence[Incarnation]) -> None:
        """Replay every incarnation in turn; raises :class:`_Stop` at the first event the model does not explain."""
        for inc in incs:
            self.inc = inc.number
            self.expected = []
            self.begun = False
            stopped = False
            last_send_seen = False
            before: Durable | None = None
            for self.event, (topic, rec) in enumerate(inc.records):
                self.wall = int(rec.get("wall_ns", self.wall))
                if stopped:
                    raise self.fail(f"a record after the stop: {rec.get('kind') or rec.get('label')}", "nothing")
                if topic == TRANSITION_TOPIC:
                    self.result.transitions += 1
                    stopped = self._transition(rec)
                    continue
                kind = rec["kind"]
                if kind == "run":
                    continue
                if kind == "send":
                    self._send(rec)
                    last_send_seen = True
                    continue
                if self.expected:
                    raise self.fail(
                        f"input {kind} while the last input's effects were not all recorded",
                        _out_text(self.expected[0]),
                    )
                before = self.robot.core.durable if self.robot.core else Durable()
                last_send_seen = False
                self._input(kind, rec)
            if self.expected and stopped:
                raise self.fail("the incarnation stopped before its last input's effects", _out_text(self.expected[0]))
            after = self.robot.core.durable if self.robot.core else Durable()
            killed = not stopped
            # killed during its last input: the crash may have come before that input's record was saved,
            # unless a message it caused was sent (the node sends only after saving)
            self.keeps = [after] if not killed or before is None or last_send_seen else [after, before]

    def _transition(self, rec: Mapping[str, Any]) -> bool:
        got = {k: rec.get(k) for k in ("src", "dst", "label", "round")}
        label = rec.get("label")
        if label in ("boot", "stop") and not self.expected:
            state = self.ex.spec.states[self.robot.state]
            marker = {"src": state, "dst": state, "label": label, "round": self._round()}
            if got != marker:
                raise self.fail(f"recorded {_moved_text(got)}", _moved_text(marker))
            return bool(label == "stop")
        if not self.expected or self.expected[0][0] != "move":
            instead = _out_text(self.expected[0]) if self.expected else "no transition (no input caused one)"
            raise self.fail(f"recorded {_moved_text(got)}", instead)
        want = self.expected.pop(0)[1]
        if got != want:
            raise self.fail(f"recorded {_moved_text(got)}", _moved_text(want))
        return False

    def _send(self, rec: Mapping[str, Any]) -> None:
        key = (self.me, self.epoch, int(rec["seq"]))
        body = {"msg": rec["msg"]} if "msg" in rec else {"channel": rec["channel"], "dst": rec["dst"]}
        what = _out_text(("send", body))
        self.seen.sent[key] = body
        self.result.sent += 1
        if not self.expected or self.expected[0][0] != "send":
            raise self.fail(f"recorded {what}", _out_text(self.expected[0]) if self.expected else "no send")
        want = self.expected.pop(0)[1]
        if body != want:
            raise self.fail(f"recorded {what}: {json.dumps(body)}", f"{_out_text(('send', want))}: {json.dumps(want)}")

    def _accept(self, rec: Mapping[str, Any], body: dict[str, Any], what: str) -> None:
        sender, epoch, seq, copy = (int(rec[k]) for k in ("sender", "epoch", "seq", "copy"))
        copies = int(rec.get("copies", 1))
        if not 0 <= copy < copies:
            raise self.fail(f"{what} as copy {copy} of {copies}", f"a copy between 0 and {copies - 1}")
        first = self.accepted.get((sender, epoch, seq, copy))
        if first is not None:
            raise self.fail(f"{what} accepted twice (first as event {first})", "each copy of a message accepted once")
        self.accepted[(sender, epoch, seq, copy)] = self.event
        self.result.accepted += 1
        here = Failure(self.me, self.inc, self.event, self.wall, what, "")
        self.seen.accepted.append((sender, epoch, seq, body, here))

    def _input(self, kind: str, rec: Mapping[str, Any]) -> None:
        ex, robot = self.ex, self.robot
        state = ex.spec.states[robot.state]
        if kind == "start":
            if self.begun:
                raise self.fail("a second start in one incarnation", "one start per incarnation, first")
            self.begun = True
            self._start(rec)
            return
        if not self.begun:
            raise self.fail(f"input {kind} before the incarnation started", "a start first")
        if kind == "fire":
            events = ex.local_events(robot)
            t = _pick(events, rec)
            if t is None:
                raise self.fail(
                    f"event {rec['label']} ({rec['src']} -> {rec['dst']}) in state {state}",
                    f"one the FSM allows there: {_t_text(events)}",
                )
            out = ex.fire(robot, t)
        elif kind == "send_plain":
            sends = ex.plain_sends(robot)
            t = _pick(sends, rec)
            if t is None:
                raise self.fail(
                    f"send {rec['label']}! ({rec['src']} -> {rec['dst']}) in state {state}",
                    f"one the FSM allows there: {_t_text(sends)}",
                )
            unicast = ex.spec.channels[t.label] is ChannelKind.UNICAST
            to = rec.get("to")
            if unicast and (not isinstance(to, int) or not 0 <= to < ex.k or to == self.me):
                raise self.fail(f"unicast send {t.label}! to {to!r}", "a peer to send to")
            out = ex.send_plain(robot, t, self.me, to if unicast else None)
        elif kind == "receive":
            channel = str(rec["channel"])
            receives = ex.plain_receives(robot, channel)
            t = _pick(receives, {"label": channel, **rec})
            what = f"receive {channel}? from robot {rec['sender']} (epoch {rec['epoch']}, seq {rec['seq']})"
            if t is None:
                raise self.fail(f"{what} in state {state}", f"one the FSM allows there: {_t_text(receives)}")
            self._accept(rec, {"channel": channel, "dst": self.me}, what)
            out = ex.receive_plain(robot, t)
        elif kind == "path":
            if not ex.can_send_path(robot):
                raise self.fail(f"a path sent in state {state}", "a path only from the master in the winner state")
            out = ex.path_ready(robot, hashable(rec["path"]))
        elif kind == "release":
            if not ex.can_release(robot):
                raise self.fail(f"a release in state {state}", "a release only from a master holding its round")
            out = ex.release(robot)
        elif kind == "deliver":
            msg = msg_from_obj(rec["msg"])
            who = f"robot {rec['sender']} (epoch {rec['epoch']}, seq {rec['seq']})"
            what = f"{msg.kind.name} (round {msg.round}) from {who}"
            if robot.core is None or msg.src != rec["sender"] or msg.dst not in (self.me, -1):
                raise self.fail(f"{what} to robot {msg.dst}", f"a consensus message from its sender to robot {self.me}")
            self._accept(rec, {"msg": rec["msg"]}, what)
            out = ex.deliver(robot, msg)
        elif kind == "timer":
            timer = Timer[str(rec["timer"])]
            if timer not in self.timers:
                raise self.fail(
                    f"timer {timer.name} fired",
                    f"one the core had set: {sorted(t.name for t in self.timers) or 'none'}",
                )
            self.timers.discard(timer)
            out = ex.timeout(robot, timer)
        elif kind == "peer":
            peer = int(rec["peer"])
            if not 0 <= peer < ex.k or peer == self.me:
                raise self.fail(f"peer {peer} reported {'up' if rec['up'] else 'down'}", "a peer's id")
            out = ex.peer_up(robot, peer) if rec["up"] else ex.peer_down(robot, peer)
        else:
            raise self.fail(f"an input of unknown kind {kind!r}", "a kind of swarmrt.runtime.trace")
        self.robot = out[0]
        self._outputs(out[1])

    def _start(self, rec: Mapping[str, Any]) -> None:
        restarts, epoch = int(rec["restarts"]), int(rec["epoch"])
        if rec["durable"] is None:
            if self.keeps is not None:
                raise self.fail(
                    "a first boot after an incarnation (no durable record)",
                    f"a restart from {durable_to_obj(self.keeps[0])}",
                )
            effects: tuple[Any, ...] = ()
            self.robot = self.ex.start(self.me)
        else:
            loaded = durable_from_obj(rec["durable"])
            if self.keeps is None:
                raise self.fail(f"a restart from {rec['durable']} with no incarnation before it", "a first boot")
            if loaded not in self.keeps:
                raise self.fail(
                    f"a restart from the durable record {json.dumps(rec['durable'])}",
                    " or ".join(json.dumps(durable_to_obj(d)) for d in self.keeps) + " (what the crash model keeps)",
                )
            if restarts <= self.restarts or epoch <= self.epoch:
                raise self.fail(
                    f"restart {restarts} under epoch {epoch}",
                    f"a restart count above {self.restarts} and an epoch above {self.epoch}",
                )
            self.robot, effects = self.ex.restart(self.me, loaded)
        self.restarts, self.epoch = restarts, epoch
        self.timers.clear()
        self.resyncing = self.robot.core is not None and self.robot.core.phase is Phase.RESYNCING
        state = self.ex.spec.states[self.robot.state]
        self.expected = [("move", {"src": state, "dst": state, "label": "boot", "round": self._round()})]
        self._outputs(effects)
        self.keeps = None


def _pick(ts: Sequence[Transition], rec: Mapping[str, Any]) -> Transition | None:
    for t in ts:
        if (t.label, t.src, t.dst) == (rec.get("label"), rec.get("src"), rec.get("dst")):
            return t
    return None


def incarnations(
    traces: Mapping[int, Sequence[Sequence[tuple[str, Mapping[str, Any]]]]],
) -> dict[int, list[Incarnation]]:
    """Traces held in memory (the simulator's: robot -> one record list per boot) as :class:`Incarnation` s."""
    return {
        me: [Incarnation(me, n, f"robot {me}, incarnation {n}", recs) for n, recs in enumerate(incs)]
        for me, incs in traces.items()
    }


def check(spec: Spec, k: int, variant: Variant, robots: Mapping[int, Sequence[Incarnation]]) -> Conformance:
    """Replay every robot's incarnations against the model and fit the traces together (module docstring)."""
    result = Conformance(robots=len(robots))
    seen = _Seen()
    failures: list[Failure] = []
    ex = Executor(spec, k, variant)
    for me in sorted(robots):
        incs = robots[me]
        result.incarnations += len(incs)
        result.events += sum(len(i.records) for i in incs)
        replay = _Replay(ex, me, seen, result)
        try:
            replay.run(incs)
        except _Stop as stop:
            failures.append(stop.failure)
        except (KeyError, TypeError, ValueError, AttributeError) as e:  # a record without its fields: bad input
            where = next((i.path for i in incs if i.number == replay.inc), f"robot {me}")
            raise UsageError(f"{where!r}: trace record {replay.event} is malformed ({e!r})") from None
    for sender, epoch, seq, body, here in seen.accepted:
        sent = seen.sent.get((sender, epoch, seq))
        if sent is None:
            failures.append(
                replace(here, what=f"{here.what} was never sent", expected=f"a send in robot {sender}'s trace")
            )
        elif sent != body:  # content, and for a plain message its receiver
            what = f"{here.what} is not what robot {sender} sent: {json.dumps(body)}"
            failures.append(replace(here, what=what, expected=json.dumps(sent)))
    if failures:
        result.failure = min(failures, key=lambda f: (f.wall_ns, f.robot, f.incarnation, f.event))
    return result


# ---------------------------------------------------------------------- reading a run directory

_FILE = re.compile(r"robot-(\d+)(?:\.(\d+))?\.mcap")


@dataclass(frozen=True)
class Run:
    """A run directory read for :func:`check`: the ``spec``, the swarm's size ``k``, the ``variant``, and ``robots``.

    ``robots`` maps each robot to its incarnations, in order.
    """

    spec: Spec
    k: int
    variant: Variant
    robots: dict[int, list[Incarnation]]
    t0_ns: int  # the swarm's start (run.json's start_at_ns), or the first record's time


def load_run(run_dir: str | Path) -> Run:
    """The recordings of ``run_dir``, checked to be readable and whole; :class:`UsageError` otherwise."""
    if str(run_dir) == "":  # Path("") is the working directory, which the user did not name
        raise UsageError("'' is not a run directory (an empty name)")
    d = Path(run_dir)
    if not lookup(d.is_dir, f"{str(d)[:200]!r} is not a run directory"):
        why = "a file, not a directory" if d.exists() else "no such directory"
        raise UsageError(f"{str(d)[:200]!r} is not a run directory ({why})")
    files: dict[int, dict[int, Path]] = {}
    for p in sorted(d.glob("robot-*.mcap")):
        m = _FILE.fullmatch(p.name)
        if m:
            files.setdefault(int(m[1]), {})[int(m[2] or 0)] = p
    if not files:
        raise UsageError(f"{str(d)!r} holds no robot recordings (robot-N.mcap)")
    robots: dict[int, list[Incarnation]] = {}
    headers: list[tuple[Path, Mapping[str, Any]]] = []
    for me, by_number in sorted(files.items()):
        missing = sorted(set(range(max(by_number) + 1)) - set(by_number))
        if missing:
            raise UsageError(f"{str(d)!r}: robot {me}'s recording of incarnation {missing[0]} is missing")
        incs = []
        for n, p in sorted(by_number.items()):
            records = [(t, r) for t, r, _ in read_records(p) if t in (TRACE_TOPIC, TRANSITION_TOPIC)]
            if records and not any(t == TRACE_TOPIC for t, _ in records):
                raise UsageError(f"{str(p)!r} has no {TRACE_TOPIC} channel: recorded before traces were kept")
            if records:
                first = next(r for t, r in records if t == TRACE_TOPIC)
                if first.get("kind") != "run" or first.get("robot") != me or first.get("incarnation") != n:
                    raise UsageError(f"{str(p)!r}: its trace does not begin with robot {me}'s incarnation {n}")
                headers.append((p, first))
            incs.append(Incarnation(me, n, str(p), records))
        robots[me] = incs
    if not headers:
        raise UsageError(f"{str(d)!r}: no robot recording holds a trace")
    p0, h0 = headers[0]
    for p, h in headers:
        for key in ("spec", "sha256", "robots", "variant"):
            if h.get(key) != h0.get(key):
                raise UsageError(f"{str(p)!r}: {key} {h.get(key)!r} differs from {str(p0)!r}'s {h0.get(key)!r}")
    spec_path = Path(str(h0["spec"]))
    try:
        digest = hashlib.sha256(spec_path.read_bytes()).hexdigest()
    except OSError as e:
        raise UsageError(f"{str(p0)!r}: its spec {str(spec_path)!r} cannot be read ({e.strerror or e})") from None
    if digest != h0["sha256"]:
        raise UsageError(f"{str(spec_path)!r} changed since the run recorded it (SHA-256 differs)")
    try:
        variant = Variant(str(h0["variant"]))
    except ValueError:
        raise UsageError(f"{str(p0)!r}: unknown variant {h0['variant']!r}") from None
    k = h0["robots"]
    if not isinstance(k, int) or not 0 <= max(robots) < k:
        raise UsageError(f"{str(p0)!r}: a swarm of {k!r} robots cannot have a robot {max(robots)}")
    t0 = (
        min(int(r.get("wall_ns", 0)) for incs in robots.values() for i in incs for _, r in i.records[:1])
        if headers
        else 0
    )
    # a run dir without run.json (robots started by hand): swarm time from the first record
    with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
        t0 = int(json.loads((d / "run.json").read_text())["start_at_ns"]) or t0
    return Run(load_spec(spec_path), k, variant, robots, t0)
