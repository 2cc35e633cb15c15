"""The live dashboard's pure core: a model of a running swarm and its rendering with rich.

``swarmrt dash`` (:mod:`swarmrt.ops.dash`) subscribes to a swarm's transitions, liveliness
tokens, verdicts, protocol messages, the robots' heartbeats (``STATS``), the
operator's fault commands and the world's state, and feeds them to a
:class:`Model`; a few times a second it takes a :class:`Snapshot` and draws it
with :func:`render`.  Nothing here does I/O or reads a clock: every input carries
its time (``now``, seconds on any one clock, e.g. the wall clock), so a test feeds
sealed envelopes and compares the text.

What the model derives
----------------------
* per robot: its state and how long it has been in it (pseudo-transitions such as
  ``boot`` keep the state and so the time), its round and its position in that
  round's circular queue (:func:`swarmrt.core.consensus.queue`), its role from the
  spec's consensus block (``master`` in the winner state, ``follower`` in the
  follower state, ``candidate`` in the consensus state, ``-`` otherwise), its pose
  when the world publishes one, the protocol messages seen on the bus from and to
  it, whether it is alive, crashed or stopped, and when it was last heard of;
* the meta-state (every live robot's state) and, for each of the spec's
  invariants, whether it holds there -- the supervisor's verdicts are the
  authority; this is the picture of the moment;
* the consensus rounds: when the first robot became a candidate (or follower),
  when the master entered the winner state (decided), when it sent the path;
* the world: robot poses, the target, the decoys, the goal zone, the episode;
* from the heartbeats (:meth:`Model.on_stats`, one a second per robot): the
  robot's own counters and clock skew (:class:`RobotStats`), the link matrix
  and the faults in force (below);
* the operator's last fault commands seen on ``fault/net``, with their age: what
  was asked, not what is in force.

Messages "in" count the frames addressed to a robot on the bus (its own key and
every broadcast of another robot), before the receiver's substrate emulation
drops or delays any: what was offered to it, not what it processed.

The link matrix and the faults
------------------------------
Each heartbeat of robot ``dst`` carries, per sender ``src``, counters since that
incarnation of ``dst`` started: messages delivered to it, lost by the substrate
emulation (range, cone, loss) and dropped by injected faults, and the mean
emulated delay of the delivered ones.  The model keeps a few seconds of these
samples per ordered pair; a :class:`LinkCell` holds the deltas between the newest
sample and the one ``link_window_s`` before it (or the oldest kept), so its
:attr:`~LinkCell.loss` is ``(lost + faulted) / (delivered + lost + faulted)``
over the recent past and its ``delay_ms`` the mean delay of the messages
delivered then.  With one sample only the totals count.  A robot that restarted
(its ``restarts`` grew, a new epoch, or a counter went down) starts its history
afresh, so no delta is ever negative.  The network panel draws the matrix next
to the message-rate sparklines: rows are senders, columns receivers, a cell
reads ``4ms 0%`` (``·``: no traffic; red from 20 % loss, yellow from 5 %; dim when
the receiver's heartbeat is older than ``stale_s`` or it is down).

The faults in force are the union of what the live robots with a fresh
heartbeat report (:class:`FaultRow`): each id once, with the robots reporting it
and the least time left among them (counted down since each report; None: until
healed).  The faults panel lists them ("none" when there are none), the robots
whose clock is skewed (``robot 2 clock +300 ms``) and the last commands seen.
Heartbeats from robots outside ``0..k-1`` are ignored and counted.

Presence
--------
Whether a robot is alive comes from :meth:`Model.on_presence`, which the adapter
calls with what its :class:`swarmrt.runtime.presence.PresenceTracker` decided: a
liveliness token counts only while sealed frames from that robot keep arriving,
so a forged token cannot show a killed robot alive for longer than the
tracker's timeout.  Tokens on malformed keys are counted (``bad keys`` in the
header, :attr:`Model.bad_keys`), and inputs whose handling raised are counted
(``errors``, :attr:`Model.errors`) instead of ending the dashboard.
"""

from __future__ import annotations

import math
import re
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from rich.console import Console, ConsoleOptions, Group, JustifyMethod, RenderableType, RenderResult
from rich.layout import Layout
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from swarmrt.core.consensus import Kind, queue
from swarmrt.core.spec import Spec
from swarmrt.runtime.monitor import Event, event_of
from swarmrt.wire import Envelope

__all__ = [
    "DEFAULT_GOAL",
    "DEFAULT_HALF",
    "FOOTER",
    "CommandRow",
    "FaultRow",
    "InvariantStatus",
    "LinkCell",
    "Model",
    "RobotRow",
    "RobotStats",
    "RoundRow",
    "Snapshot",
    "VerdictRow",
    "WorldView",
    "arena_map",
    "render",
    "sparkline",
]

Pose = tuple[float, float, float]

DEFAULT_HALF = 2.0  # the world's arena spans [-2, 2] m in x and y
DEFAULT_GOAL = (1.1, 1.1, 1.9, 1.9)  # x0, y0, x1, y1 of the world's goal zone
FOOTER = "q quit · p pause · 0-9 select"
SPARK = "▁▂▃▄▅▆▇█"
MAP_W = 36  # mini-map interior, in characters (a character is about twice as tall as wide)
MAP_H = 14
SIDE_W = MAP_W + 6  # the right-hand column (the arena with its border, in a panel), the faults
GOAL_CHAR = "░"
DECOY_CHAR = "o"
TARGET_CHAR = "T"
_PSEUDO = frozenset({"boot", "resync", "stop"})
_HISTORY_MAX = 64  # samples kept per link, whatever the heartbeat rate
LOSS_RED = 0.20  # a link cell is red from this loss fraction on
LOSS_YELLOW = 0.05


# --------------------------------------------------------------------------- the snapshot


@dataclass(frozen=True)
class RobotStats:
    """A robot's latest heartbeat: its own counters (this incarnation) and clock skew."""

    at: float  # ``now`` when it arrived
    state: str
    restarts: int
    step: int
    sent: int
    received: int
    rejected: int
    skew_ms: float  # the robot's injected HLC offset
    stale: bool  # older than the model's ``stale_s``, or the robot is down since


@dataclass(frozen=True)
class RobotRow:
    id: int
    state: str | None  # None: not heard of yet
    in_state_s: float | None  # seconds in ``state``
    round: int | None
    role: str  # master | follower | candidate | -
    queue_pos: int | None  # index in queue(round, k); 0 is the head
    pose: Pose | None
    msgs_in: int | None  # None: no message seen on the bus yet
    msgs_out: int | None
    status: str  # alive | crashed | stopped | unknown
    last_seen: float | None  # ``now`` of the last transition or presence change
    label: str = ""  # the last transition's label
    restarts: int = 0
    stats: RobotStats | None = None  # None: no heartbeat yet

    @property
    def alive(self) -> bool:
        return self.status == "alive"

    @property
    def crashed(self) -> bool:
        return self.status == "crashed"

    @property
    def skew_ms(self) -> float | None:
        """The clock offset the robot last reported (None: no heartbeat yet)."""
        return None if self.stats is None else self.stats.skew_ms


@dataclass(frozen=True)
class LinkCell:
    """Messages from one robot to another over the recent past, as the receiver counted them."""

    delivered: int = 0
    lost: int = 0  # by the substrate emulation (range, cone, loss)
    faulted: int = 0  # by injected faults (partition, loss fault)
    delay_ms: float | None = None  # the mean emulated delay of the delivered ones (None: none delivered)
    stale: bool = False  # the receiver's heartbeat is old or it is down

    @property
    def dropped(self) -> int:
        return self.lost + self.faulted

    @property
    def loss(self) -> float | None:
        """The fraction dropped (lost or faulted); None without traffic."""
        total = self.delivered + self.dropped
        return self.dropped / total if total > 0 else None


@dataclass(frozen=True)
class FaultRow:
    """A fault in force at one or more robots."""

    id: str
    text: str
    left_s: float | None  # the least time left among the robots reporting it; None: until healed
    robots: tuple[int, ...]  # the robots reporting it, sorted


@dataclass(frozen=True)
class CommandRow:
    """A fault command seen on ``fault/net``."""

    at: float
    sender: int
    action: str
    args: tuple[tuple[str, Any], ...]

    @property
    def text(self) -> str:
        """``set f3 loss p=0.5 for_s=10``: the id and kind first, then the other arguments that are set."""
        args = dict(self.args)
        head = [str(args.pop(k)) for k in ("id", "kind") if args.get(k) is not None]
        rest = [f"{k}={_arg(v)}" for k, v in args.items() if v is not None]
        return " ".join([self.action, *head, *rest])


@dataclass(frozen=True)
class InvariantStatus:
    name: str
    at_most: int
    of: tuple[str, ...]
    robots: tuple[int, ...]  # the live robots in ``of`` now
    legal: bool


@dataclass(frozen=True)
class VerdictRow:
    at: float
    verdict: str
    text: str
    robots: tuple[int, ...]
    round: int
    ongoing: bool  # an interval verdict whose end is not known yet


@dataclass(frozen=True)
class RoundRow:
    round: int
    master: int | None
    started: float | None  # the first candidate (or follower) of the round
    decided: float | None  # the master entered the winner state
    path_sent: float | None

    @property
    def duration(self) -> float | None:
        if self.started is None or self.decided is None:
            return None
        return max(0.0, self.decided - self.started)


@dataclass(frozen=True)
class WorldView:
    robots: tuple[Pose, ...]
    target: Pose | None
    goal: tuple[float, float, float, float]
    half: float
    decoys: tuple[Pose, ...] = ()
    episode: int = 0
    time: float = 0.0
    in_goal: bool = False


@dataclass(frozen=True)
class Snapshot:
    """Everything the dashboard shows, at ``now``."""

    now: float
    t0: float  # the first input's time: times are shown relative to it
    design: str
    swarm: str
    k: int
    robots: tuple[RobotRow, ...]
    meta: tuple[str | None, ...]  # the meta-state: each live robot's state (None: down or unknown)
    invariants: tuple[InvariantStatus, ...]
    verdicts: tuple[VerdictRow, ...]  # the last ones, oldest first
    rounds: tuple[RoundRow, ...]  # the last ones, newest first
    world: WorldView | None
    rates_out: Mapping[int, tuple[int, ...]]  # robot -> messages per bucket, oldest first
    rates_in: Mapping[int, tuple[int, ...]]
    bucket_s: float
    faults: tuple[FaultRow, ...] = ()  # the faults in force, by id
    has_consensus: bool = True
    transitions: int = 0
    rejected: int = 0
    links: tuple[tuple[LinkCell, ...], ...] = ()  # links[src][dst], k x k; the diagonal is empty
    link_window_s: float = 5.0
    commands: tuple[CommandRow, ...] = ()  # the last fault commands seen, oldest first
    ignored: int = 0  # heartbeats from robots outside 0..k-1
    path_channel: str = "path"  # the consensus block's path channel, named as the spec names it
    bad_keys: int = 0  # liveliness tokens on keys that name no robot of 0..k-1
    errors: int = 0  # inputs whose handling raised (counted, not fatal)

    @property
    def legal(self) -> bool:
        return all(inv.legal for inv in self.invariants)

    @property
    def broken(self) -> tuple[InvariantStatus, ...]:
        return tuple(inv for inv in self.invariants if not inv.legal)

    def robot(self, robot: int) -> RobotRow | None:
        return self.robots[robot] if 0 <= robot < len(self.robots) else None

    def link(self, src: int, dst: int) -> LinkCell | None:
        """The cell of messages from ``src`` to ``dst`` (None: out of range)."""
        if 0 <= src < len(self.links) and 0 <= dst < len(self.links[src]):
            return self.links[src][dst]
        return None

    @property
    def skewed(self) -> tuple[RobotRow, ...]:
        """The robots whose fresh heartbeat reports a clock offset (of half a millisecond or more)."""
        return tuple(
            r for r in self.robots if r.stats is not None and not r.stats.stale and abs(r.stats.skew_ms) >= 0.5
        )


# --------------------------------------------------------------------------- the model


@dataclass
class _Robot:
    state: str | None = None
    entered: float | None = None
    round: int | None = None
    label: str = ""
    restarts: int = -1
    step: int = -1
    status: str = "unknown"
    last_seen: float | None = None
    stopping: bool = False
    msgs_in: int = 0
    msgs_out: int = 0
    seen_msgs: bool = False
    out_buckets: dict[int, int] = field(default_factory=dict)
    in_buckets: dict[int, int] = field(default_factory=dict)


@dataclass
class _Sample:
    """One heartbeat's counters for one sender."""

    at: float
    delivered: int
    lost: int
    faulted: int
    delay_ms: float

    def above(self, later: _Sample) -> bool:
        """Did a counter go down from this sample to ``later`` (a restart the body did not tell)?"""
        return later.delivered < self.delivered or later.lost < self.lost or later.faulted < self.faulted


_Fault = tuple[str, str, float | None]


@dataclass
class _Beat:
    """A robot's latest heartbeat and its links' recent history (this incarnation)."""

    epoch: int
    seq: int
    stats: RobotStats
    faults: tuple[_Fault, ...]
    links: dict[int, deque[_Sample]]


@dataclass
class _Round:
    master: int | None = None
    started: float | None = None
    decided: float | None = None
    path_sent: float | None = None


class Model:
    """The dashboard's state, fed by the adapter; :meth:`snapshot` is what to draw."""

    def __init__(
        self,
        spec: Spec,
        k: int,
        *,
        swarm: str = "",
        verdicts: int = 8,
        rounds: int = 5,
        bucket_s: float = 1.0,
        buckets: int = 12,
        half: float = DEFAULT_HALF,
        goal: tuple[float, float, float, float] = DEFAULT_GOAL,
        link_window_s: float = 5.0,
        stale_s: float = 3.0,
        commands: int = 5,
    ) -> None:
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k!r}")
        if bucket_s <= 0 or buckets < 1:
            raise ValueError("bucket_s must be > 0 and buckets >= 1")
        if link_window_s <= 0 or stale_s <= 0:
            raise ValueError("link_window_s and stale_s must be > 0")
        self.spec = spec
        self.k = k
        self.swarm = swarm
        self.cons = spec.consensus
        self.bucket_s = bucket_s
        self.buckets = buckets
        self.half = half
        self.goal = goal
        self.max_rounds = rounds
        self.link_window_s = link_window_s
        self.stale_s = stale_s
        self.rejected = 0  # frames the adapter could not open
        self.ignored = 0  # heartbeats from robots outside 0..k-1
        self.bad_keys = 0  # liveliness tokens on keys naming no robot (set by the adapter)
        self.errors = 0  # inputs whose handling raised (set by the adapter)
        self.transitions = 0
        self._robots = [_Robot() for _ in range(k)]
        self._beats: list[_Beat | None] = [None] * k
        self._commands: deque[CommandRow] = deque(maxlen=commands)
        self._verdicts: deque[VerdictRow] = deque(maxlen=verdicts)
        self._rounds: dict[int, _Round] = {}
        self._world: WorldView | None = None
        self._t0: float | None = None

    # ------------------------------------------------------------------ inputs

    def _seen(self, now: float) -> None:
        if self._t0 is None or now < self._t0:
            self._t0 = now

    def on_transition(self, env: Envelope, now: float) -> None:
        """A robot's TRANSITION envelope (opened and checked), received at ``now``."""
        if env.kind is not Kind.TRANSITION or not 0 <= env.sender < self.k:
            return
        e = event_of(env, int(now * 1e9))
        r = self._robots[e.robot]
        if (e.restarts, e.step) <= (r.restarts, r.step):
            return  # a duplicate, or late from an incarnation already superseded
        self._seen(now)
        self.transitions += 1
        r.restarts, r.step = e.restarts, e.step
        if r.state != e.dst or r.entered is None:
            r.entered = now
        r.state = e.dst
        r.round = e.round if e.round >= 0 else None
        r.label = e.label
        r.last_seen = now
        if e.label == "stop":
            r.stopping = True
        elif e.label == "boot" or r.status != "alive":
            r.stopping = False
            if r.status in ("unknown", "crashed", "stopped"):
                r.status = "alive"
        self._track_round(e, now)

    def _track_round(self, e: Event, now: float) -> None:
        c = self.cons
        if c is None or e.round < 0 or e.label in _PSEUDO:
            return
        if e.src == e.dst or not ({e.src, e.dst} & {c.state, c.winner, c.follower}):
            return
        rnd = self._rounds.get(e.round)
        if rnd is None:
            rnd = self._rounds[e.round] = _Round()
            for old in sorted(self._rounds)[: -4 * self.max_rounds]:
                del self._rounds[old]
        if e.dst in (c.state, c.follower) and e.src != e.dst and rnd.started is None:
            rnd.started = now
        if e.dst == c.winner and e.src != c.winner:
            rnd.master = e.robot
            rnd.decided = now
            if rnd.started is None:
                rnd.started = now
        elif e.src == c.winner and e.dst != c.winner:
            rnd.master = e.robot
            rnd.path_sent = now
        elif e.src == c.follower and e.master >= 0 and rnd.master is None:
            rnd.master = e.master  # the path's sender, when the master's own transitions were missed

    def on_presence(self, robot: int, alive: bool, now: float) -> None:
        """Robot ``robot`` is up (``alive``) or down, as the adapter's presence tracker judged it."""
        if not 0 <= robot < self.k:
            return
        self._seen(now)
        r = self._robots[robot]
        r.last_seen = now
        if alive:
            r.status = "alive"
            r.stopping = False
        else:
            r.status = "stopped" if r.stopping else "crashed"

    def on_verdict(self, body: Mapping[str, Any], now: float) -> None:
        """A VERDICT envelope's body (``verdict``, ``text``, ``robots``, ``round``, ``start``, ``end``)."""
        self._seen(now)
        robots = body.get("robots", ())
        self._verdicts.append(
            VerdictRow(
                at=now,
                verdict=str(body.get("verdict", "?")),
                text=str(body.get("text", "")),
                robots=tuple(int(x) for x in robots) if isinstance(robots, Sequence) else (),
                round=int(body.get("round", -1)),
                ongoing=body.get("end") is None and str(body.get("verdict", "")) in ("illegal-meta-state", "stall"),
            )
        )

    def on_world_state(self, body: Mapping[str, Any], now: float) -> None:
        """A ``world/state`` body (``robots``, ``target``, ``decoys``, ``episode``, ``time``, ``in_goal``)."""
        self._seen(now)
        self._world = WorldView(
            robots=tuple(_pose(p) for p in body.get("robots", ())),
            target=_pose(body["target"]) if body.get("target") is not None else None,
            goal=self.goal,
            half=self.half,
            decoys=tuple(_pose(p) for p in body.get("decoys", ())),
            episode=int(body.get("episode", 0)),
            time=float(body.get("time", 0.0)),
            in_goal=bool(body.get("in_goal", False)),
        )

    def on_stats(self, env: Envelope, now: float) -> None:
        """A robot's STATS heartbeat (opened and checked), received at ``now``.

        Heartbeats are ordered by the envelope's (epoch, seq); an older or repeated one
        is dropped.  A new epoch or a grown ``restarts`` is a new incarnation: its
        links' history starts afresh.  Senders outside ``0..k-1`` are skipped.
        """
        if env.kind is not Kind.STATS or not 0 <= env.sender < self.k:
            self.ignored += 1
            return
        b = env.body
        old = self._beats[env.sender]
        if old is not None and (env.epoch, env.seq) <= (old.epoch, old.seq):
            return  # a duplicate, or late
        self._seen(now)
        restarts = int(b["restarts"])
        same = old is not None and old.epoch == env.epoch and old.stats.restarts == restarts
        cutoff = now - self.link_window_s
        links: dict[int, deque[_Sample]] = {}
        for src, delivered, lost, faulted, delay_ms in b["links"]:
            if not 0 <= src < self.k or src == env.sender or src in links:
                continue
            sample = _Sample(now, int(delivered), int(lost), int(faulted), float(delay_ms))
            hist = old.links.get(src) if old is not None and same else None
            if hist is None or (hist and hist[-1].above(sample)):
                hist = deque()
            hist.append(sample)
            while len(hist) > _HISTORY_MAX or (len(hist) > 1 and hist[1].at <= cutoff):
                hist.popleft()  # keep the newest sample at or before the cutoff: the baseline
            links[src] = hist
        stats = RobotStats(
            at=now,
            state=str(b["state"]),
            restarts=restarts,
            step=int(b["step"]),
            sent=int(b["sent"]),
            received=int(b["received"]),
            rejected=int(b["rejected"]),
            skew_ms=float(b["skew_ms"]),
            stale=False,
        )
        faults = tuple((str(f[0]), str(f[1]), None if f[2] is None else float(f[2])) for f in b["faults"])
        self._beats[env.sender] = _Beat(env.epoch, env.seq, stats, faults, links)

    def on_fault_command(self, env: Envelope, now: float) -> None:
        """An operator's FAULT envelope seen on ``fault/net`` (``action``, ``args``): logged, not applied."""
        if env.kind is not Kind.FAULT:
            return
        self._seen(now)
        args = env.body.get("args")
        pairs = tuple((str(k), v) for k, v in args.items()) if isinstance(args, Mapping) else ()
        self._commands.append(CommandRow(now, env.sender, str(env.body.get("action", "?")), pairs))

    def on_message(self, env: Envelope, now: float) -> None:
        """A protocol message seen on ``msg/<n>`` or ``bcast``: out for its sender, in for its receivers."""
        if env.kind in (Kind.TRANSITION, Kind.CLOCK, Kind.STATS, Kind.VERDICT, Kind.FAULT):
            return
        self._seen(now)
        bucket = math.floor(now / self.bucket_s)
        if 0 <= env.sender < self.k:
            self._count(self._robots[env.sender], bucket, out=True)
        receivers = [env.receiver] if env.receiver >= 0 else [i for i in range(self.k) if i != env.sender]
        for i in receivers:
            if 0 <= i < self.k:
                self._count(self._robots[i], bucket, out=False)

    def _count(self, r: _Robot, bucket: int, *, out: bool) -> None:
        r.seen_msgs = True
        buckets = r.out_buckets if out else r.in_buckets
        if out:
            r.msgs_out += 1
        else:
            r.msgs_in += 1
        buckets[bucket] = buckets.get(bucket, 0) + 1
        if len(buckets) > 2 * self.buckets:
            for old in sorted(buckets)[: -self.buckets]:
                del buckets[old]

    # ------------------------------------------------------------------ the snapshot

    def role(self, state: str | None) -> str:
        c = self.cons
        if c is None or state is None:
            return "-"
        if state == c.winner:
            return "master"
        if state == c.follower:
            return "follower"
        if state == c.state:
            return "candidate"
        return "-"

    def _stale(self, robot: int, beat: _Beat, now: float) -> bool:
        """Is ``beat`` too old, or did its robot go down after sending it?"""
        r = self._robots[robot]
        down = r.status in ("crashed", "stopped") and r.last_seen is not None and r.last_seen >= beat.stats.at
        return down or now - beat.stats.at > self.stale_s

    def _links(self, stale: Sequence[bool]) -> tuple[tuple[LinkCell, ...], ...]:
        cells = [[LinkCell() for _ in range(self.k)] for _ in range(self.k)]
        for dst, beat in enumerate(self._beats):
            if beat is None:
                continue
            for src, hist in beat.links.items():
                cells[src][dst] = _cell(hist, stale[dst])
        return tuple(tuple(row) for row in cells)

    def _faults(self, stale: Sequence[bool], now: float) -> tuple[FaultRow, ...]:
        seen: dict[str, tuple[str, list[float], list[int]]] = {}
        for robot, beat in enumerate(self._beats):
            if beat is None or stale[robot]:
                continue
            age = max(0.0, now - beat.stats.at)
            for fid, text, left in beat.faults:
                _, lefts, robots = seen.setdefault(fid, (text, [], []))
                if left is not None:
                    lefts.append(max(0.0, left - age))
                if robot not in robots:
                    robots.append(robot)
        return tuple(
            FaultRow(fid, text, min(lefts) if lefts else None, tuple(sorted(robots)))
            for fid, (text, lefts, robots) in sorted(seen.items(), key=lambda kv: _natural(kv[0]))
        )

    def snapshot(self, now: float) -> Snapshot:
        world = self._world
        stale = [beat is not None and self._stale(i, beat, now) for i, beat in enumerate(self._beats)]
        bucket = math.floor(now / self.bucket_s)
        span = range(bucket - self.buckets + 1, bucket + 1)
        rows: list[RobotRow] = []
        meta: list[str | None] = []
        for i, r in enumerate(self._robots):
            pos = queue(r.round, self.k).index(i) if r.round is not None else None
            pose = world.robots[i] if world is not None and i < len(world.robots) else None
            rows.append(
                RobotRow(
                    id=i,
                    state=r.state,
                    in_state_s=max(0.0, now - r.entered) if r.entered is not None else None,
                    round=r.round,
                    role=self.role(r.state) if r.status != "crashed" else "-",
                    queue_pos=pos,
                    pose=pose,
                    msgs_in=r.msgs_in if r.seen_msgs else None,
                    msgs_out=r.msgs_out if r.seen_msgs else None,
                    status=r.status,
                    last_seen=r.last_seen,
                    label=r.label,
                    restarts=max(0, r.restarts),
                    stats=None if (beat := self._beats[i]) is None else replace(beat.stats, stale=stale[i]),
                )
            )
            meta.append(r.state if r.status in ("alive", "unknown") else None)
        invariants = tuple(
            InvariantStatus(
                name=inv.name,
                at_most=inv.at_most,
                of=inv.of,
                robots=(inside := tuple(i for i, s in enumerate(meta) if s is not None and s in inv.of)),
                legal=len(inside) <= inv.at_most,
            )
            for inv in self.spec.invariants
        )
        rounds = tuple(
            RoundRow(n, rd.master, rd.started, rd.decided, rd.path_sent)
            for n, rd in sorted(self._rounds.items(), reverse=True)[: self.max_rounds]
        )
        return Snapshot(
            now=now,
            t0=self._t0 if self._t0 is not None else now,
            design=self.spec.name,
            swarm=self.swarm,
            k=self.k,
            robots=tuple(rows),
            meta=tuple(meta),
            invariants=invariants,
            verdicts=tuple(self._verdicts),
            rounds=rounds,
            world=world,
            rates_out={i: tuple(r.out_buckets.get(b, 0) for b in span) for i, r in enumerate(self._robots)},
            rates_in={i: tuple(r.in_buckets.get(b, 0) for b in span) for i, r in enumerate(self._robots)},
            bucket_s=self.bucket_s,
            faults=self._faults(stale, now),
            has_consensus=self.cons is not None,
            path_channel=self.cons.path if self.cons is not None else "path",
            transitions=self.transitions,
            rejected=self.rejected,
            links=self._links(stale),
            link_window_s=self.link_window_s,
            commands=tuple(self._commands),
            ignored=self.ignored,
            bad_keys=self.bad_keys,
            errors=self.errors,
        )


def _cell(hist: Sequence[_Sample], stale: bool) -> LinkCell:
    """The deltas from the oldest kept sample to the newest (from zero when there is only one)."""
    last = hist[-1]
    base = hist[0] if len(hist) > 1 else _Sample(last.at, 0, 0, 0, 0.0)
    delivered = max(0, last.delivered - base.delivered)
    delay = None
    if delivered > 0:
        delay = max(0.0, (last.delay_ms * last.delivered - base.delay_ms * base.delivered) / delivered)
    return LinkCell(
        delivered=delivered,
        lost=max(0, last.lost - base.lost),
        faulted=max(0, last.faulted - base.faulted),
        delay_ms=delay,
        stale=stale,
    )


def _natural(s: str) -> tuple[tuple[int, int, str], ...]:
    """A sort key putting ``f2`` before ``f10``."""
    return tuple((0, int(c), "") if c.isdigit() else (1, 0, c) for c in re.findall(r"\d+|\D+", s))


def _arg(v: object) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _pose(p: object) -> Pose:
    if not isinstance(p, Sequence) or len(p) < 2:
        raise ValueError(f"a pose is [x, y, heading], got {p!r}")
    heading = float(p[2]) if len(p) > 2 else 0.0
    return (float(p[0]), float(p[1]), heading)


# --------------------------------------------------------------------------- rendering


def sparkline(values: Sequence[int | float], top: float | None = None) -> str:
    """``values`` as unicode bars, scaled to ``top`` (default: their maximum); zero is a space."""
    peak = top if top is not None else max(values, default=0)
    if peak <= 0:
        return " " * len(values)
    out = []
    for v in values:
        if v <= 0:
            out.append(" ")
        else:
            out.append(SPARK[min(len(SPARK) - 1, int(v / peak * (len(SPARK) - 1) + 0.5))])
    return "".join(out)


def arena_map(world: WorldView, width: int = MAP_W, height: int = MAP_H) -> list[str]:
    """The arena from above, border included: robots as digits, target ``T``, decoys ``o``, goal ``░``."""
    h = world.half
    grid = [[" "] * width for _ in range(height)]

    def cell(x: float, y: float) -> tuple[int, int]:
        col = int((x + h) / (2 * h) * width)
        row = int((h - y) / (2 * h) * height)
        return min(max(row, 0), height - 1), min(max(col, 0), width - 1)

    x0, y0, x1, y1 = world.goal
    (r_top, c_left), (r_bot, c_right) = cell(x0, y1), cell(x1, y0)
    for row in range(r_top, r_bot + 1):
        for col in range(c_left, c_right + 1):
            grid[row][col] = GOAL_CHAR
    for x, y, _ in world.decoys:
        row, col = cell(x, y)
        grid[row][col] = DECOY_CHAR
    if world.target is not None:
        row, col = cell(world.target[0], world.target[1])
        grid[row][col] = TARGET_CHAR
    for i, (x, y, _) in enumerate(world.robots):
        row, col = cell(x, y)
        grid[row][col] = str(i % 10)
    border = "+" + "-" * width + "+"
    return [border, *("|" + "".join(line) + "|" for line in grid), border]


def _secs(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}s"


def _rel(snap: Snapshot, t: float | None) -> str:
    return "-" if t is None else f"{t - snap.t0:.2f}s"


_STATUS_STYLE = {"alive": "green", "crashed": "bold red", "stopped": "yellow", "unknown": "dim"}
_ROLE_STYLE = {"master": "bold magenta", "follower": "cyan", "candidate": "yellow"}


def _robots_table(snap: Snapshot, selected: int | None) -> Table:
    t = Table(title="robots", expand=True, title_justify="left")
    columns: tuple[tuple[str, JustifyMethod], ...] = (
        ("id", "right"),
        ("state", "left"),
        ("in state", "right"),
        ("round", "right"),
        ("role", "left"),
        ("queue", "right"),
        ("pose (x, y, θ)", "right"),
        ("msgs in/out", "right"),
        ("status", "left"),
        ("last seen", "right"),
    )
    for name, justify in columns:
        t.add_column(name, justify=justify)
    for r in snap.robots:
        pose = "-" if r.pose is None else f"{r.pose[0]:+.2f} {r.pose[1]:+.2f} {math.degrees(r.pose[2]):+4.0f}°"
        msgs = "-" if r.msgs_in is None else f"{r.msgs_in}/{r.msgs_out}"
        ago = "-" if r.last_seen is None else f"{max(0.0, snap.now - r.last_seen):.1f}s ago"
        t.add_row(
            str(r.id),
            r.state or "?",
            _secs(r.in_state_s),
            "-" if r.round is None else str(r.round),
            Text(r.role, style=_ROLE_STYLE.get(r.role, "")),
            "-" if r.queue_pos is None else str(r.queue_pos),
            pose,
            msgs,
            Text(r.status, style=_STATUS_STYLE.get(r.status, "")),
            ago,
            style="reverse" if r.id == selected else None,
        )
    return t


def _meta_panel(snap: Snapshot) -> Panel:
    meta = ", ".join("✗" if s is None else s for s in snap.meta)
    lines: list[Text] = []
    if not snap.invariants:
        lines.append(Text(f"({meta}): no invariants in this design", style="bold"))
    elif snap.legal:
        names = ", ".join(inv.name for inv in snap.invariants)
        verb = "holds" if len(snap.invariants) == 1 else "hold"
        lines.append(Text(f"LEGAL ({meta}): {names} {verb}", style="bold green"))
    else:
        for inv in snap.broken:
            robots = ", ".join(map(str, inv.robots))
            of = ", ".join(inv.of)
            text = f"ILLEGAL ({meta}): {inv.name} broken by robots {robots} in {{{of}}}, at most {inv.at_most}"
            lines.append(Text(text, style="bold white on red"))
        for inv in snap.invariants:
            if inv.legal:
                lines.append(Text(f"{inv.name} holds", style="green"))
    return Panel(Group(*lines), title="meta-state", title_align="left")


_BAD_VERDICTS = frozenset({"illegal-meta-state", "two-masters", "foreign-path", "queue-regression", "crash"})
_WARN_VERDICTS = frozenset({"stall", "unconfirmed-path", "round-without-master", "lost-event", "bad-event"})


def _verdicts_panel(snap: Snapshot) -> Panel:
    lines: list[Text] = []
    if not snap.verdicts:
        lines.append(Text("(none yet)", style="dim"))
    for v in snap.verdicts:
        style = "red" if v.verdict in _BAD_VERDICTS else ("yellow" if v.verdict in _WARN_VERDICTS else "")
        lines.append(
            Text(f"{_rel(snap, v.at):>7} {v.verdict}: {v.text}", style=style, no_wrap=True, overflow="ellipsis")
        )
    return Panel(Group(*lines), title="verdicts", title_align="left")


def _rounds_table(snap: Snapshot) -> RenderableType:
    if not snap.has_consensus:
        return Panel(Text("no consensus block in this design", style="dim"), title="consensus", title_align="left")
    t = Table(title="consensus rounds", expand=True, title_justify="left")
    for name in ("round", "master", "started", "decided", "duration", f"{snap.path_channel} sent"):
        t.add_column(name, justify="right")
    for rd in snap.rounds:
        dur = rd.duration
        t.add_row(
            str(rd.round),
            "?" if rd.master is None else str(rd.master),
            _rel(snap, rd.started),
            _rel(snap, rd.decided),
            "-" if dur is None else f"{dur * 1000:.0f} ms",
            _rel(snap, rd.path_sent),
        )
    if not snap.rounds:
        t.add_row("-", "-", "-", "-", "-", "-")
    return t


def _map_panel(snap: Snapshot) -> Panel:
    w = snap.world
    if w is None:
        return Panel(Text("no world: no world/state seen", style="dim"), title="arena", title_align="left")
    body = Text("\n".join(arena_map(w)))
    for ch, style in ((TARGET_CHAR, "bold red"), (GOAL_CHAR, "green"), (DECOY_CHAR, "blue")):
        body.highlight_words([ch], style=style)
    title = f"arena · episode {w.episode} · t {w.time:.1f}s" + (" · in goal" if w.in_goal else "")
    return Panel(body, title=title, title_align="left", expand=False)


def _recent_rate(counts: Sequence[int], bucket_s: float, n: int = 5) -> float:
    """Messages per second over the last ``n`` buckets (the current one is still filling)."""
    recent = counts[-n:]
    return sum(recent) / (len(recent) * bucket_s) if recent else 0.0


def _link_text(cell: LinkCell | None, diagonal: bool) -> Text:
    """``4ms 0%``: the mean delay and the loss; ``·`` without traffic, ``—`` on the diagonal."""
    if diagonal:
        return Text("—", style="dim")
    loss = None if cell is None else cell.loss
    if cell is None or loss is None:
        return Text("·", style="dim")
    delay = "-" if cell.delay_ms is None else f"{cell.delay_ms:.0f}ms"
    style = "red" if loss >= LOSS_RED else ("yellow" if loss >= LOSS_YELLOW else "")
    if cell.stale:
        style = f"{style} dim".strip()
    return Text(f"{delay} {loss:.0%}", style=style)


def _network_panel(snap: Snapshot) -> Panel:
    """Per robot: its message rates (sparklines) and, as a sender, its row of the link matrix."""
    width = len(next(iter(snap.rates_out.values()), ()))
    t = Table.grid(padding=(0, 1))
    t.add_column(justify="right", no_wrap=True)
    t.add_column(no_wrap=True, min_width=width)
    t.add_column(justify="right", no_wrap=True)
    t.add_column(no_wrap=True, min_width=width)
    t.add_column(justify="right", no_wrap=True)
    t.add_column(no_wrap=True)  # the rule between the rates and the matrix
    for _ in range(snap.k):
        t.add_column(justify="right", no_wrap=True)
    top = max((max(v, default=0) for v in (*snap.rates_out.values(), *snap.rates_in.values())), default=0)
    rule = Text("│", style="dim")
    t.add_row(
        Text("id", style="bold"),
        Text("out", style="bold"),
        "",
        Text("in", style="bold"),
        "",
        rule,
        *(Text(f"to {j}", style="bold") for j in range(snap.k)),
    )
    for i in range(snap.k):
        out = snap.rates_out.get(i, ())
        inn = snap.rates_in.get(i, ())
        t.add_row(
            str(i),
            Text(sparkline(out, top), style="magenta"),
            f"{_recent_rate(out, snap.bucket_s):.1f}/s",
            Text(sparkline(inn, top), style="cyan"),
            f"{_recent_rate(inn, snap.bucket_s):.1f}/s",
            rule,
            *(_link_text(snap.link(i, j), i == j) for j in range(snap.k)),
        )
    span = width * snap.bucket_s
    return Panel(
        t,
        title=f"network · msgs per {snap.bucket_s:g}s, last {span:g}s",
        title_align="left",
        subtitle=f"links row → column: delay, loss · last {snap.link_window_s:g}s",
        subtitle_align="right",
        expand=False,
    )


def _faults_panel(snap: Snapshot) -> Panel:
    """The faults in force (from the robots' heartbeats), the skewed clocks, the last commands seen."""
    lines: list[RenderableType] = []
    if not snap.faults:
        lines.append(Text("none", style="dim"))
    else:
        t = Table.grid(padding=(0, 1), expand=True)
        t.add_column(ratio=1)
        t.add_column(justify="right", no_wrap=True)
        t.add_column(no_wrap=True)
        t.add_row(*(Text(h, style="dim") for h in ("in force", "left", "robots")))
        for f in snap.faults:
            robots = "all" if len(f.robots) == snap.k > 1 else ",".join(map(str, f.robots))
            t.add_row(
                Text.assemble((f.id, "bold"), " ", (f.text, "yellow")),
                "∞" if f.left_s is None else f"{f.left_s:.1f}s",
                robots,
            )
        lines.append(t)
    for r in snap.skewed:
        assert r.stats is not None
        lines.append(Text(f"robot {r.id} clock {r.stats.skew_ms:+.0f} ms", style="yellow"))
    if snap.commands:
        lines.append(Text("commands seen", style="dim"))
    for c in snap.commands:
        age = max(0.0, snap.now - c.at)
        lines.append(Text(f"{age:.1f}s ago {c.text}", no_wrap=True, overflow="ellipsis"))
    title = f"faults · {len(snap.faults)} in force" if snap.faults else "faults"
    return Panel(Group(*lines), title=title, title_align="left")


def _detail_panel(snap: Snapshot, r: RobotRow) -> Panel:
    q = "-" if r.round is None else " ".join(map(str, queue(r.round, snap.k)))
    pose = "-" if r.pose is None else f"{r.pose[0]:+.3f}, {r.pose[1]:+.3f} m, {math.degrees(r.pose[2]):+.1f}°"
    lines = [
        f"state {r.state or '?'} for {_secs(r.in_state_s)}",
        f"last event {r.label or '-'}",
        f"round {'-' if r.round is None else r.round} · role {r.role}",
        f"queue position {'-' if r.queue_pos is None else r.queue_pos} of [{q}]",
        f"pose {pose}",
        f"messages in {'-' if r.msgs_in is None else r.msgs_in} · out {'-' if r.msgs_out is None else r.msgs_out}",
        f"{r.status} · restarts {r.restarts} · seen at {_rel(snap, r.last_seen)}",
    ]
    st = r.stats
    if st is None:
        lines.append("no heartbeat yet")
    else:
        ago = max(0.0, snap.now - st.at)
        lines.append(f"heartbeat {ago:.1f}s ago{', stale' if st.stale else ''} · {st.state}")
        lines.append(f"clock {st.skew_ms:+.0f} ms · rejected {st.rejected}")
        lines.append(f"sent {st.sent} · received {st.received}")
    return Panel(Text("\n".join(lines)), title=f"robot {r.id}", title_align="left", width=SIDE_W)


def render(
    snap: Snapshot, *, selected: int | None = None, paused: bool = False, height: int | None = None
) -> RenderableType:
    """The whole dashboard for ``snap``, top to bottom.

    Below the robots and the meta-state, the left column holds the network panel
    (rates and the link matrix), the verdicts and the consensus rounds; the right one
    the arena -- or the selected robot's detail in its place -- and the faults.
    With ``height`` (a terminal's) the frame is exactly that tall: what does not fit
    is cut from the bottom of the columns (the oldest rounds, the last commands) and
    the footer stays on the last line.  Without it, the frame is as tall as it needs.
    """
    head = Text.assemble(
        ("swarmrt dash", "bold"),
        f" · design {snap.design}",
        f" · swarm {snap.swarm}" if snap.swarm else "",
        f" · k={snap.k} · t={snap.now - snap.t0:.1f}s · transitions {snap.transitions}",
        f" · rejected {snap.rejected}" if snap.rejected else "",
        f" · ignored {snap.ignored}" if snap.ignored else "",
        f" · bad keys {snap.bad_keys}" if snap.bad_keys else "",
        f" · errors {snap.errors}" if snap.errors else "",
    )
    robot = snap.robot(selected) if selected is not None else None
    columns = Table.grid(expand=True, padding=(0, 1))
    columns.add_column(ratio=1)
    columns.add_column(max_width=SIDE_W)
    columns.add_row(
        Group(_network_panel(snap), _verdicts_panel(snap), _rounds_table(snap)),
        Group(_map_panel(snap) if robot is None else _detail_panel(snap, robot), _faults_panel(snap)),
    )
    footer = Text(FOOTER, style="dim")
    if paused:
        footer = Text.assemble(("PAUSED", "bold black on yellow"), " ", footer)
    body = Group(head, _robots_table(snap, selected), _meta_panel(snap), columns)
    if height is None:
        return Group(body, footer)
    frame = Layout()
    frame.split_column(Layout(body, name="body"), Layout(footer, name="footer", size=1))
    return _Sized(frame, max(2, height))


class _Sized:
    """``renderable`` drawn exactly ``height`` lines tall (a :class:`Layout` fills the height it is given)."""

    def __init__(self, renderable: RenderableType, height: int) -> None:
        self.renderable = renderable
        self.height = height

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        yield from console.render(self.renderable, options.update(height=self.height))
